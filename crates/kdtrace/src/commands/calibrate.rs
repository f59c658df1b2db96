//! placeholder
/// tmp
#[derive(Clone, Debug, clap::Args)]
pub struct CalibrateArgs {}
/// tmp
pub fn run(_: &CalibrateArgs) -> anyhow::Result<()> {
    Ok(())
}
