//! evdp-twin model crate: parameter generation (seed Steps 1-2) and the coupled
//! electric / mechanical / hydraulic / thermal EVDP model (seed Step 3). No I/O.
#![forbid(unsafe_code)]

pub mod catalogue;
pub mod duty;
pub mod fluid;
pub mod life;
pub mod model;
pub mod params;
pub mod rainflow;
pub mod sim;
pub mod study;
