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
}

pub fn cmd_live(a: &LiveArgs) -> CliResult<()> {
    Err(bad_input(anyhow::anyhow!("--bus {}: live mode is not available in this build yet", a.bus)))
}

pub fn emulate_on_bus(a: &crate::cli_rig::EmulateArgs) -> CliResult<()> {
    Err(bad_input(anyhow::anyhow!("--bus {}: only `none` is available in this build yet", a.bus)))
}
