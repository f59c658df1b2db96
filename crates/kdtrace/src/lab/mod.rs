//! The trade-off laboratory behind `kdtrace sweep` and `kdtrace calibrate`: which build option
//! is swept and over what values ([`params`]), what one setting costs in build and render time
//! and what its rays do ([`measure`]), the charts ([`plot`]) and the least-squares fit of the
//! SAH's costs ([`fit`]).

pub mod fit;
pub mod measure;
pub mod params;
pub mod plot;
