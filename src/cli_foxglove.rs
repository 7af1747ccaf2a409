//! `--foxglove [HOST:PORT]` of `replay` and `rig emulate`: the live view in the Foxglove app
//! (CONTRACT.md section 5) through [`rig_io::foxglove::FoxgloveSink`]. The same topics, schemas
//! and CDR payloads as the command's `--record` file, log times and server time from the
//! recording's stamps.

use crate::{bad_input, CliResult, Failure};
use anyhow::anyhow;
use clap::Args;
use rig_io::foxglove::{ChannelSpec, FoxgloveOptions, FoxgloveSink, FoxgloveStats, DEFAULT_ADDR};
use std::time::Duration;

/// Longest `--foxglove-wait`, s.
pub const MAX_WAIT_S: f64 = 86_400.0;

#[derive(Args, Debug, Clone, Default)]
pub struct FoxgloveArgs {
    /// Serve a live view on the Foxglove WebSocket protocol at HOST:PORT (default
    /// 127.0.0.1:8765 when given without a value; port 0 picks a free port, printed on
    /// stderr): the same topics, ros2msg schemas and CDR payloads as the --record file, stamped
    /// with the recording's times. In the Foxglove app: Open connection > Foxglove WebSocket >
    /// ws://HOST:PORT. The run never waits for the server: messages a full queue cannot take
    /// are dropped and counted (`foxglove` in the summary and the diagnostics). Give it after
    /// the input file (a value right after it is taken as HOST:PORT).
    #[arg(long, value_name = "HOST:PORT", num_args = 0..=1, default_missing_value = DEFAULT_ADDR)]
    pub foxglove: Option<String>,
    /// With --foxglove: before the first sample, wait up to this long (s, at most 86400) for a
    /// client to subscribe (to every channel, or for 1 s after its first subscription), so a
    /// fast replay is seen from its start. SIGINT/SIGTERM end the wait.
    #[arg(long, value_name = "S", requires = "foxglove")]
    pub foxglove_wait: Option<f64>,
}

/// Check the arguments before any work: the address and the wait.
pub fn check(a: &FoxgloveArgs) -> CliResult<Option<FoxgloveOptions>> {
    if let Some(w) = a.foxglove_wait {
        if !(w.is_finite() && (0.0..=MAX_WAIT_S).contains(&w)) {
            return Err(bad_input(anyhow!(
                "--foxglove-wait {w} s: expected from 0 to {MAX_WAIT_S} s"
            )));
        }
    }
    a.foxglove
        .as_deref()
        .map(FoxgloveOptions::parse)
        .transpose()
        .map_err(bad_input)
}

/// Start the server (when asked), print where it listens, and wait for a client if asked.
pub fn start(
    a: &FoxgloveArgs,
    opts: Option<FoxgloveOptions>,
    channels: &[ChannelSpec],
    stopped: &dyn Fn() -> bool,
) -> CliResult<Option<FoxgloveSink>> {
    let Some(opts) = opts else {
        return Ok(None);
    };
    let sink =
        FoxgloveSink::start(&opts, channels).map_err(|e| Failure::from(anyhow::Error::from(e)))?;
    // printed even under --quiet: with port 0 it is the only way to learn the port
    eprintln!("foxglove: serving ws://{}", sink.local_addr());
    if let Some(w) = a.foxglove_wait {
        let seen = sink.wait_for_subscriber(
            Some(Duration::from_secs_f64(w)),
            Duration::from_secs(1),
            stopped,
        );
        if !seen {
            eprintln!("foxglove: no client subscribed within {w} s; going on");
        }
    }
    Ok(Some(sink))
}

/// The counters in one line, for the diagnostics' `status` and stderr.
pub fn status(s: &FoxgloveStats) -> String {
    format!(
        "foxglove clients {} (max {}), sent {}, dropped {}",
        s.clients, s.clients_max, s.sent, s.dropped
    )
}

/// Stop the server (clients get half a second to read their backlog); the final counters.
pub fn finish(sink: Option<FoxgloveSink>, quiet: bool) -> Option<FoxgloveStats> {
    let s = sink?.finish(Duration::from_millis(500));
    if !quiet {
        eprintln!("{}", status(&s));
    }
    if s.dropped > 0 {
        eprintln!(
            "warning: foxglove: {} of {} messages dropped (the queue to the server was full)",
            s.dropped, s.published
        );
    }
    Some(s)
}
