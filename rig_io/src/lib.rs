//! The rig side: its signal set, the rig emulator (offline), SocketCAN and ROS 2 sources and sinks, and the runner that puts the twin beside the rig.
#![forbid(unsafe_code)]
/// Wall-clock time stamps (one definition for the CAN and ROS 2 paths).
pub mod clock {
    use std::time::{SystemTime, UNIX_EPOCH};

    /// Nanoseconds since the Unix epoch of a system time (0 before the epoch, saturating).
    pub fn unix_ns(t: SystemTime) -> u64 {
        t.duration_since(UNIX_EPOCH)
            .map_or(0, |d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX))
    }

    /// Now, in ns since the Unix epoch.
    pub fn now_ns() -> u64 {
        unix_ns(SystemTime::now())
    }
}
pub mod can;
pub mod emulator;
pub mod faults;
pub mod follow;
#[cfg(feature = "foxglove")]
pub mod foxglove;
pub mod live;
#[cfg(feature = "bus")]
pub mod ros2;
pub mod runner;
#[cfg(feature = "bus")]
pub mod signals;
pub mod stats;
pub mod stop;
#[cfg(feature = "bus")]
pub mod traces;
pub mod variant;
