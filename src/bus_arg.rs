//! `--bus`, parsed once (by clap) into a typed value for `live` and `rig emulate`.

use std::fmt;
use std::path::PathBuf;

/// Where the rig is.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum BusArg {
    /// No bus (`rig emulate` offline).
    None,
    /// SocketCAN interface (`can:IFACE`).
    Can(String),
    /// ROS 2 domain (`ros2:ID`, or `ros2` with `ROS_DOMAIN_ID` or 0).
    Ros2(u16),
    /// An MCAP recording's RigSamples, fed to the live loop in real time (`mcap:FILE`; `live`
    /// only: a rig without a bus, for tests and the latency bench).
    Mcap(PathBuf),
}

impl fmt::Display for BusArg {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            BusArg::None => write!(f, "none"),
            BusArg::Can(i) => write!(f, "can:{i}"),
            BusArg::Ros2(d) => write!(f, "ros2:{d}"),
            BusArg::Mcap(p) => write!(f, "mcap:{}", p.display()),
        }
    }
}

/// The clap value parser of `--bus` (its error names the value and what is expected; exit 2).
pub fn parse_bus(s: &str) -> Result<BusArg, String> {
    if s == "none" {
        return Ok(BusArg::None);
    }
    if let Some(p) = s.strip_prefix("mcap:") {
        if p.is_empty() {
            return Err(format!("--bus {s}: expected mcap:FILE (a recording)"));
        }
        return Ok(BusArg::Mcap(PathBuf::from(p)));
    }
    if let Some(d) = rig_io::ros2::domain_for_bus_env(s).map_err(|e| e.to_string())? {
        return Ok(BusArg::Ros2(d));
    }
    if let Some(i) = rig_io::can::iface_for_bus(s)? {
        return Ok(BusArg::Can(i.to_string()));
    }
    Err(format!(
        "--bus {s}: expected none, can:IFACE (e.g. can:vcan0), ros2, ros2:DOMAIN_ID or mcap:FILE"
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bus_values() {
        assert_eq!(parse_bus("none"), Ok(BusArg::None));
        assert_eq!(parse_bus("can:vcan0"), Ok(BusArg::Can("vcan0".into())));
        assert_eq!(parse_bus("ros2:7"), Ok(BusArg::Ros2(7)));
        assert_eq!(parse_bus("mcap:a.mcap"), Ok(BusArg::Mcap("a.mcap".into())));
        assert!(parse_bus("ros2:300").is_err_and(|e| e.contains("300")));
        assert!(parse_bus("can:").is_err());
        assert!(parse_bus("usb").is_err_and(|e| e.contains("usb")));
    }
}
