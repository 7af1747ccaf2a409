//! `evdp rig emulate` on a bus: SocketCAN ([`can`]) or ROS 2 ([`ros2`]); `--bus none` is
//! `cli_rig::cmd_emulate`.

mod can;
mod ros2;

use crate::bus_arg::BusArg;
use crate::cli_rig::EmulateArgs;
use crate::{bad_input, CliResult, Failure};
use anyhow::anyhow;
use recordings::writer::Recorder;
use recordings::ThreadedRecorder;
use rig_io::can::{RigCodec, DBC_TEXT};
use std::fs::File;
use std::io::BufWriter;

/// Recorder queue bound (messages); beyond it messages are dropped and counted.
pub const RECORD_QUEUE: usize = 200_000;

pub type FileRecorder = ThreadedRecorder<BufWriter<File>>;

/// The recorder on its own thread (compression and chunk flushes never delay the bus loop),
/// behind a bounded queue: when it is full a message is dropped and counted.
pub fn start_recorder(rec: Recorder<BufWriter<File>>) -> CliResult<FileRecorder> {
    ThreadedRecorder::start(rec, 1, RECORD_QUEUE).map_err(|e| fail(anyhow::Error::from(e)))
}

pub fn fail(e: impl Into<anyhow::Error>) -> Failure {
    Failure::from(e.into())
}

pub fn dbc_sha256() -> String {
    crate::run_record::params_hash(DBC_TEXT)
}

pub fn codec() -> CliResult<RigCodec> {
    RigCodec::builtin().map_err(|e| fail(anyhow!("the built-in DBC: {e}")))
}

/// A SocketCAN interface that does not open, with a hint for the usual causes.
pub fn open_error(iface: &str, e: &std::io::Error) -> Failure {
    let hint = match e.raw_os_error() {
        Some(97) => " (this kernel has no SocketCAN support: EAFNOSUPPORT)",
        Some(19) => " (no such interface; for a virtual bus: ip link add dev IFACE type vcan && ip link set IFACE up)",
        _ => "",
    };
    fail(anyhow!(
        "cannot open SocketCAN interface can:{iface}: {e}{hint}"
    ))
}

/// `evdp rig emulate`, every bus.
pub fn cmd_emulate(a: &EmulateArgs) -> CliResult<()> {
    match &a.bus {
        BusArg::None => crate::cli_rig::cmd_emulate(a),
        BusArg::Can(iface) => {
            refuse(a)?;
            can::emulate(a, iface)
        }
        BusArg::Ros2(domain) => {
            refuse(a)?;
            ros2::emulate(a, *domain)
        }
        BusArg::Mcap(_) => Err(bad_input(anyhow!(
            "--bus {}: a recording is a bus for `live` only (rig emulate: none, can:IFACE, ros2[:ID])",
            a.bus
        ))),
    }
}

fn refuse(a: &EmulateArgs) -> CliResult<()> {
    if crate::cli_foxglove::check(&a.foxglove)?.is_some() {
        return Err(bad_input(anyhow!(
            "--foxglove applies to `rig emulate --bus none` (--bus {}: not yet; the samples are on the bus, see `evdp live --foxglove`)",
            a.bus
        )));
    }
    crate::cli_output::refuse_inputs(
        &[("--record", a.record.as_deref())],
        &crate::cli_rig::emulate_inputs(a),
    )
}
