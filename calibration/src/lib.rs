//! Calibration and validation of the EVDP twin from rig recordings (issue 5).
//!
//! * [`steady`]: settled set points detected from the data, averaged with their spread.
//! * [`frf`]: stepped-sine correlation over whole periods and Welch H1 with coherence.
//! * [`pump`], [`motor`], [`sn`], [`wear`]: least-squares refits (`levenberg-marquardt`) with
//!   positivity by reparametrisation, standard errors from the Jacobian, before/after residuals.
//! * [`calibrate`]: every fit the inputs support and the fitted overlay for `--config`.
//! * [`report`]: the validation report (self-contained HTML with SVG plots, summary JSON).
// `!(x > 0.0)` is used on purpose: it is also true for NaN.
#![allow(
    clippy::neg_cmp_op_on_partial_ord,
    clippy::manual_is_multiple_of,
    clippy::needless_range_loop
)]

pub mod calibrate;
pub mod data;
pub mod error;
pub mod fit;
pub mod forms;
pub mod frf;
pub mod motor;
pub mod motor_uq;
pub mod pump;
pub mod report;
pub mod sn;
pub mod steady;
pub mod wear;
pub use error::CalibError;

/// The bundled ball-screw fatigue campaign used by `evdp demo` (synthetic, see the file).
pub const DEMO_FATIGUE_TOML: &str = include_str!("../fixtures/ballscrew-fatigue.toml");
