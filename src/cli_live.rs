//! `evdp live` and `evdp rig emulate --bus can:IFACE|ros2[:ID]` (being written).

use crate::{bad_input, CliResult};
use clap::Args;
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct LiveArgs {
    /// Bus: `can:IFACE` (SocketCAN, e.g. can:vcan0), `ros2` or `ros2:DOMAIN_ID`.
    #[arg(long)]
    pub bus: String,
    /// Record measured, predicted and residual signals to this MCAP file.
    #[arg(long)]
    pub record: Option<PathBuf>,
    /// The twin's model (default: preset evdp37kw).
    #[command(flatten)]
    pub model: crate::ModelSource,
    /// Stop after this much wall time, s (as SIGINT would).
    #[arg(long)]
    pub duration: Option<f64>,
    /// Print nothing but errors.
    #[arg(long)]
    pub quiet: bool,
    /// SocketCAN: allow the twin to send RigCommand frames (it is passive otherwise: only its
    /// own prediction, residual and status frames).
    #[arg(long)]
    pub allow_commands: bool,
    /// SocketCAN, with --allow-commands: send this protocol command at start-up: `stop`,
    /// `start`, `start:PROTOCOL` or `start:PROTOCOL:SECONDS` (repeatable).
    #[arg(long, value_name = "COMMAND")]
    pub send_command: Vec<String>,
    /// SocketCAN, with --allow-commands: send Stop when a residual alarm is raised.
    #[arg(long)]
    pub stop_on_alarm: bool,
    /// Residual alarm thresholds and hysteresis (TOML: `debounce = N` and tables `swash_angle`,
    /// `flow`, `pressure`, `current`, `temperature` with `raise` and `clear`, SI units).
    #[arg(long, value_name = "FILE")]
    pub alarms: Option<PathBuf>,
    /// Write the run's summary (counters, gaps, latency, step timing) as JSON.
    #[arg(long, value_name = "FILE")]
    pub summary: Option<PathBuf>,
    #[command(flatten)]
    pub follow: crate::cli_follow::FollowArgs,
}

/// The longest `live --duration`, s (a year: longer runs are stopped by a signal, and a
/// larger value would not fit the clock's `Duration`).
pub const MAX_LIVE_DURATION_S: f64 = 365.0 * 86_400.0;

pub fn cmd_live(a: &LiveArgs) -> CliResult<()> {
    if let Some(d) = a.duration {
        if !(d.is_finite() && d > 0.0 && d <= MAX_LIVE_DURATION_S) {
            return Err(bad_input(anyhow::anyhow!(
                "--duration {d} s: expected > 0 s and at most {MAX_LIVE_DURATION_S} s (one year)"
            )));
        }
    }
    {
        let mut inputs = crate::cli_output::model_inputs(&a.model);
        inputs.extend(a.alarms.as_deref());
        crate::cli_output::refuse_inputs(
            &[
                ("--record", a.record.as_deref()),
                ("--summary", a.summary.as_deref()),
            ],
            &inputs,
        )?;
    }
    // ros2 | ros2:ID (domain: the suffix, else ROS_DOMAIN_ID, else 0)
    if let Some(domain) = rig_io::ros2::domain_for_bus_env(&a.bus).map_err(bad_input)? {
        return crate::live_ros2::live(a, domain);
    }
    if let Some(iface) =
        rig_io::can::iface_for_bus(&a.bus).map_err(|e| bad_input(anyhow::anyhow!(e)))?
    {
        return crate::live_can::live(a, iface);
    }
    Err(bad_input(anyhow::anyhow!(
        "--bus {}: live mode is not available in this build yet",
        a.bus
    )))
}

pub fn emulate_on_bus(a: &crate::cli_rig::EmulateArgs) -> CliResult<()> {
    // ros2 | ros2:ID (domain: the suffix, else ROS_DOMAIN_ID, else 0)
    if let Some(domain) = rig_io::ros2::domain_for_bus_env(&a.bus).map_err(bad_input)? {
        return crate::live_ros2::emulate(a, domain);
    }
    if let Some(iface) =
        rig_io::can::iface_for_bus(&a.bus).map_err(|e| bad_input(anyhow::anyhow!(e)))?
    {
        return crate::live_can::emulate(a, iface);
    }
    Err(bad_input(anyhow::anyhow!(
        "--bus {}: only `none` is available in this build yet",
        a.bus
    )))
}
