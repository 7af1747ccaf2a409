//! Calibration and validation of the EVDP twin (issue 5).
pub mod data;
pub mod error;
pub mod fit;
pub mod frf;
pub mod pump;
pub mod steady;
pub use error::CalibError;
