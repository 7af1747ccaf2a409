//! Faults beside the rig (issue 15): the fault specifications the virtual rig injects
//! ([`spec`]), and the online detector that estimates the parameters faults move and decides,
//! with a stated false-alarm rate, which fault is present ([`detector`]). Pure: no I/O; `live`
//! and `replay` run the detector through the [`crate::runner::Runner`].
pub mod detector;
pub mod spec;

pub use detector::{DetectorConfig, FaultDecision, FaultDetector, FaultSummary};
pub use spec::{FaultKind, FaultSpec, FaultSpecError, SensorField};
