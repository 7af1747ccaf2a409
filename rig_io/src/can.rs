//! The rig over SocketCAN: the rig's CAN database (`rig_io/dbc/evdp_rig.dbc`, embedded as
//! [`DBC_TEXT`]), a DBC codec ([`dbc`]), the rig's signal set on it ([`rig`]), and the socket
//! layer ([`bus`]). `evdp live --bus can:IFACE` and `evdp rig emulate --bus can:IFACE` are
//! built on these (`rig_io::live::can`, the live loop's SocketCAN link, and src/emulate_bus/can.rs).
//!
//! # Only through the DBC
//! Frames are decoded and encoded only through the DBC: identifiers, lengths, bit layout,
//! scaling, ranges, cycle times and NotAvailable values are read from it at start-up; the code
//! knows messages and signals by name and role ([`rig`] lists the rules). Editing the DBC (a
//! different scaling, another identifier) changes the program's behaviour without a rebuild of
//! anything but the embedded text. The DBC is attached to every CAN recording.
//!
//! # Sample assembly
//! The rig sends one **sample group** per sample (1 kHz): `RigAngle`, `RigHydraulic`,
//! `RigDrive`, each with the same 4-bit `SampleCounter`. A sample is complete when every group
//! message with that counter has arrived; it is emitted on the frame that completes it (so the
//! twin answers as soon as the last measurement is in). Its stamp is the kernel receive time of
//! the group's first frame (`RigAngle`, the frame closest to the sampling instant), made
//! strictly increasing. A group whose counter changes before it is complete is abandoned and
//! counted (`incomplete_groups`). Missing samples are counted exactly from `RigDrive`'s 16-bit
//! `SampleSequence` (losses shorter than 65,536 samples); with a DBC without it, from counter
//! jumps resolved against the time between samples (exact below 16 samples, approximate beyond
//! when the sender's timing is irregular). Slow signals (`RigThermal`, 10 Hz: case temperature) are **latest-value**: every sample
//! carries the last value received; samples are held back until every latest-value message has
//! been seen once, for at most 10 of its cycle times, so the twin does not start from an
//! unknown temperature.
//!
//! # Timestamps
//! Kernel receive timestamps (`SO_TIMESTAMPNS`, see [`bus`]) for every frame. In recordings,
//! raw frames on `/can/rx` have `publish_time` = header stamp = kernel receive time and
//! `log_time` = when the twin read them; a `RigSample` has stamp = `publish_time` = the kernel
//! receive time of its first frame and `log_time` = when it was assembled.
//!
//! # What the twin sends
//! Passive by default (CONTRACT.md section 3): `TwinPrediction` and `TwinResidual` for every
//! sample (echoing its `SampleCounter`), `TwinPredictionSlow`/`TwinResidualSlow` every 10 ms of
//! sample time, `TwinStatus` every 100 ms of wall time (also during gaps: state `Gap`). The
//! protocol command `RigCommand` only with `--allow-commands`.

#[cfg(feature = "bus")]
pub mod bus;
pub mod dbc;
pub mod mapping;
pub mod rig;

#[cfg(feature = "bus")]
pub use bus::{AsyncBus, BusEvent, ErrorClass, LinkProblem, SyncBus, TimestampSource};
pub use rig::{
    Assembled, Command, CommandKind, FrameClass, Quantity, RawFrame, RigCodec, Role,
    SampleAssembler, TwinStatusValues,
};
/// The socket layer and its runtime, re-exported for the CLI and tests (same versions).
#[cfg(feature = "bus")]
pub use socketcan;
#[cfg(feature = "bus")]
pub use tokio;

/// The rig's CAN database (the repository's `rig_io/dbc/evdp_rig.dbc`).
pub const DBC_TEXT: &str = include_str!("../dbc/evdp_rig.dbc");
/// File name of the DBC (attachment name in recordings).
pub const DBC_FILE_NAME: &str = "evdp_rig.dbc";

/// The interface of a `can:IFACE` bus argument (`None` for other buses). An empty or overlong
/// name is an error naming the argument.
pub fn iface_for_bus(bus: &str) -> Result<Option<&str>, String> {
    let Some(iface) = bus.strip_prefix("can:") else {
        return Ok(None);
    };
    if iface.is_empty() || iface.len() > 15 || iface.contains(['/', ' ', ':']) {
        return Err(format!("--bus {bus}: `{iface}` is not a network interface name (expected e.g. can:vcan0, at most 15 characters)"));
    }
    Ok(Some(iface))
}

#[cfg(test)]
mod cantools_check;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bus_argument() {
        assert_eq!(iface_for_bus("can:vcan0"), Ok(Some("vcan0")));
        assert_eq!(iface_for_bus("ros2"), Ok(None));
        assert!(iface_for_bus("can:").is_err());
        assert!(iface_for_bus("can:abcdefghijklmnopq").is_err());
    }
}
