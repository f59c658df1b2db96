//! The trade-off laboratory behind `kdtrace sweep` and `kdtrace calibrate`: which build option
//! is swept and over what values ([`params`]), what one setting costs in build and render time
//! and what its rays do ([`measure`]) on which clock ([`clock`]), the charts ([`plot`]) and the
//! least-squares fits of the SAH's costs ([`fit`]).

pub mod calibration;
pub mod clock;
pub mod fit;
pub mod measure;
pub mod minimum;
pub mod params;
pub mod plot;
