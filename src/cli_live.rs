//! `evdp live`: the twin beside a running rig. The arguments become checked [`LiveOptions`]
//! before anything starts; the run itself is the one live loop of `rig_io::live` on the link
//! `--bus` names (SocketCAN, ROS 2, or a recording fed in real time), on its own thread
//! (`evdp-twin`, with the `--rt-priority`/`--cpu`/`--mlock` settings), apart from the bus
//! runtime's threads. See `rig_io::live` for resync, gaps, counters, alarms, diagnostics and
//! the drain at the stop.

use crate::bus_arg::BusArg;
use crate::emulate_bus::{codec, dbc_sha256, fail, open_error, start_recorder, FileRecorder};
use crate::rt::{RtArgs, RtOptions};
use crate::run_record::{finish_threaded, open_recorder, run_info};
use crate::{bad_input, CliResult};
use anyhow::anyhow;
use clap::Args;
use recordings::msgs::RigSample;
use rig_io::can::{Command, CommandKind, DBC_FILE_NAME, DBC_TEXT};
use rig_io::live::can::CanLink;
use rig_io::live::memory::MemoryLink;
use rig_io::live::ros2::Ros2Link;
use rig_io::live::{
    Ctx, Link, LiveConfig, LiveLoop, LiveOutcome, Log, MessageSink, SystemClock, TapMessage,
    Tapped, Taps,
};
use rig_io::runner::{AlarmConfig, RunnerOptions};
use rig_io::stop::StopSignal;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::Duration;
use twin::params::{Config, ModelParams};

#[derive(Args, Debug)]
pub struct LiveArgs {
    /// Bus: `can:IFACE` (SocketCAN, e.g. can:vcan0), `ros2` or `ros2:DOMAIN_ID`, or
    /// `mcap:FILE` (a recording's rig samples in real time: a rig without a bus).
    #[arg(long, value_parser = crate::bus_arg::parse_bus)]
    pub bus: BusArg,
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
    #[command(flatten)]
    pub rt: RtArgs,
    #[command(flatten)]
    pub foxglove: crate::cli_foxglove::FoxgloveArgs,
}

/// The longest `live --duration`, s (a year: longer runs are stopped by a signal, and a
/// larger value would not fit the clock's `Duration`).
pub const MAX_LIVE_DURATION_S: f64 = 365.0 * 86_400.0;

type StartCommand = (CommandKind, Option<String>, Option<f64>);

/// `live`'s arguments, checked.
struct LiveOptions {
    bus: BusArg,
    cfg: Config,
    mp: ModelParams,
    live: LiveConfig,
    commands: Vec<StartCommand>,
    allow_commands: bool,
    record: Option<PathBuf>,
    summary: Option<PathBuf>,
    quiet: bool,
    rt: RtOptions,
    foxglove: Option<rig_io::foxglove::FoxgloveOptions>,
    foxglove_args: crate::cli_foxglove::FoxgloveArgs,
}

/// One `--send-command` value: `stop`, `start`, `start:PROTOCOL` or `start:PROTOCOL:SECONDS`.
fn parse_command(s: &str) -> CliResult<StartCommand> {
    let mut it = s.split(':');
    let bad = || {
        bad_input(anyhow!("--send-command {s}: expected `stop`, `start`, `start:PROTOCOL` or `start:PROTOCOL:SECONDS` (protocols: flow-angle, flow-pressure, frequency-sweep, all)"))
    };
    match it.next() {
        Some("stop") if it.next().is_none() => Ok((CommandKind::Stop, None, None)),
        Some("start") => {
            let p = it.next().map(str::to_string);
            let d = match it.next() {
                None => None,
                Some(x) => match x.parse::<f64>() {
                    Ok(v) if v.is_finite() && v > 0.0 => Some(v),
                    _ => return Err(bad()),
                },
            };
            if it.next().is_some() {
                return Err(bad());
            }
            Ok((CommandKind::Start, p, d))
        }
        _ => Err(bad()),
    }
}

fn load_alarms(path: Option<&Path>) -> CliResult<AlarmConfig> {
    let Some(p) = path else {
        return Ok(AlarmConfig::default());
    };
    let text = std::fs::read_to_string(p).map_err(|e| {
        bad_input(anyhow!(
            "cannot read alarm configuration {}: {e}",
            p.display()
        ))
    })?;
    let a: AlarmConfig =
        toml::from_str(&text).map_err(|e| bad_input(anyhow!("{}: {e}", p.display())))?;
    for (name, t) in [
        ("swash_angle", a.swash_angle),
        ("flow", a.flow),
        ("pressure", a.pressure),
        ("current", a.current),
        ("temperature", a.temperature),
    ] {
        if !(t.raise.is_finite()
            && t.clear.is_finite()
            && t.raise >= 0.0
            && t.clear >= 0.0
            && t.clear <= t.raise)
        {
            return Err(bad_input(anyhow!("{}: [{name}] raise = {}, clear = {}: expected 0 <= clear <= raise (SI units; raise = 0 turns the alarm off)", p.display(), t.raise, t.clear)));
        }
    }
    Ok(a)
}

impl LiveArgs {
    /// Every argument checked, before any bus is opened or file written.
    fn options(&self) -> CliResult<LiveOptions> {
        if let Some(d) = self.duration {
            if !(d.is_finite() && d > 0.0 && d <= MAX_LIVE_DURATION_S) {
                return Err(bad_input(anyhow!(
                    "--duration {d} s: expected > 0 s and at most {MAX_LIVE_DURATION_S} s (one year)"
                )));
            }
        }
        {
            let mut inputs = crate::cli_output::model_inputs(&self.model);
            inputs.extend(self.alarms.as_deref());
            if let BusArg::Mcap(p) = &self.bus {
                inputs.push(p.as_path());
            }
            crate::cli_output::refuse_inputs(
                &[
                    ("--record", self.record.as_deref()),
                    ("--summary", self.summary.as_deref()),
                ],
                &inputs,
            )?;
        }
        match &self.bus {
            BusArg::None => {
                return Err(bad_input(anyhow!(
                    "--bus none: live needs a rig (can:IFACE, ros2[:ID] or mcap:FILE)"
                )))
            }
            BusArg::Can(_) => {}
            other => {
                if self.allow_commands {
                    return Err(bad_input(anyhow!(
                        "--allow-commands: over --bus {other} the twin cannot command the rig (RigCommand frames exist on SocketCAN only)"
                    )));
                }
            }
        }
        if !self.allow_commands && (!self.send_command.is_empty() || self.stop_on_alarm) {
            return Err(bad_input(anyhow!(
                "{}: the twin is passive unless --allow-commands is given (it then may send RigCommand frames)",
                if self.stop_on_alarm { "--stop-on-alarm" } else { "--send-command" }
            )));
        }
        let commands = self
            .send_command
            .iter()
            .map(|c| parse_command(c))
            .collect::<CliResult<Vec<_>>>()?;
        if !commands.is_empty() {
            let codec = codec()?;
            for (_, p, _) in &commands {
                if let Some(p) = p {
                    codec
                        .command_frame(&Command {
                            counter: 0,
                            kind: CommandKind::Start,
                            protocol: Some(p.clone()),
                            duration_s: None,
                        })
                        .map_err(bad_input)?;
                }
            }
        }
        let (cfg, mp) = self.model.params()?;
        let runner = RunnerOptions {
            alarms: load_alarms(self.alarms.as_deref())?,
            follow: self.follow.options()?,
            ..RunnerOptions::default()
        };
        // the twin builds from these parameters (else exit 2 before any bus is opened)
        rig_io::runner::Runner::new(&mp, runner).map_err(bad_input)?;
        Ok(LiveOptions {
            bus: self.bus.clone(),
            cfg,
            mp,
            live: LiveConfig {
                runner,
                stop_on_alarm: self.stop_on_alarm,
                duration: self.duration.map(Duration::from_secs_f64),
                ..LiveConfig::default()
            },
            commands,
            allow_commands: self.allow_commands,
            record: self.record.clone(),
            summary: self.summary.clone(),
            quiet: self.quiet,
            rt: self.rt.options()?,
            foxglove: crate::cli_foxglove::check(&self.foxglove)?,
            foxglove_args: self.foxglove.clone(),
        })
    }
}

pub fn cmd_live(a: &LiveArgs) -> CliResult<()> {
    let o = a.options()?;
    crate::rt::apply_process(&o.rt)?;
    // the live view starts (and waits for a client, --foxglove-wait) before the link opens, so
    // that a recording fed in real time starts when the viewer is there
    let fox = crate::cli_foxglove::start(
        &o.foxglove_args,
        o.foxglove.clone(),
        &live_channels(),
        &|| false,
    )?
    .map(Arc::new);
    match o.bus.clone() {
        BusArg::Can(iface) => live_can(&o, &iface, fox),
        BusArg::Ros2(domain) => live_ros2(&o, domain, fox),
        BusArg::Mcap(path) => live_mcap(&o, &path, fox),
        BusArg::None => Err(bad_input(anyhow!("--bus none: live needs a rig"))),
    }
}

// ------------------------------------------------------------------------------ recording

/// The recorder as a tap of the loop: every message queued without waiting (a full queue
/// drops and counts), the final diagnostics waiting for room.
struct RecorderSink(Arc<Mutex<Option<FileRecorder>>>);

impl MessageSink for RecorderSink {
    fn name(&self) -> &str {
        "recording"
    }

    fn offer(&mut self, m: &TapMessage<'_>) {
        let Ok(mut g) = self.0.lock() else { return };
        let Some(r) = g.as_mut() else { return };
        let (t, l, p, w) = (m.topic, m.log_ns, m.stamp_ns, m.last);
        // an encoding failure would be a bug in a message type: counted like a drop
        let _ = match m.msg {
            Tapped::Sample(x) => r.queue(t, l, p, x, w),
            Tapped::Prediction(x) => r.queue(t, l, p, x, w),
            Tapped::Residual(x) => r.queue(t, l, p, x, w),
            Tapped::Diagnostics(x) => r.queue(t, l, p, x, w),
            Tapped::Frame(x) => r.queue(t, l, p, x, w),
        };
    }

    fn dropped(&self) -> u64 {
        self.0
            .lock()
            .ok()
            .and_then(|g| g.as_ref().map(|r| r.dropped()))
            .unwrap_or(0)
    }
}

/// The Foxglove server as a tap of the loop: each message encoded to the recording's CDR
/// bytes and handed to the server's bounded queue (never waits; full queue: dropped, counted).
struct FoxgloveTap {
    sink: Arc<rig_io::foxglove::FoxgloveSink>,
}

impl MessageSink for FoxgloveTap {
    fn name(&self) -> &str {
        "foxglove"
    }

    fn offer(&mut self, m: &TapMessage<'_>) {
        // encoded only while a client is subscribed to the topic
        self.sink
            .publish_encoded(m.topic, m.log_ns, |buf| m.msg.encode_into(buf).is_ok());
    }

    fn dropped(&self) -> u64 {
        self.sink.stats().dropped
    }
}

/// The channels `live` serves over Foxglove: those of its recording.
fn live_channels() -> Vec<rig_io::foxglove::ChannelSpec> {
    use recordings::msgs::{CanFrame, Diagnostics, Residual, TwinPrediction};
    use rig_io::foxglove::ChannelSpec;
    use rig_io::live::{DIAGNOSTICS_TOPIC, PREDICTION_TOPIC, RESIDUAL_TOPIC, SAMPLE_TOPIC};
    vec![
        ChannelSpec::of::<RigSample>(SAMPLE_TOPIC),
        ChannelSpec::of::<TwinPrediction>(PREDICTION_TOPIC),
        ChannelSpec::of::<Residual>(RESIDUAL_TOPIC),
        ChannelSpec::of::<Diagnostics>(DIAGNOSTICS_TOPIC),
        ChannelSpec::of::<CanFrame>("/can/rx"),
        ChannelSpec::of::<CanFrame>("/can/tx"),
    ]
}

/// Opens the recording (`extra` metadata, `attach` files) if `--record`.
fn recorder(
    o: &LiveOptions,
    extra: &[(&str, String)],
    attach: &[(&str, &str)],
) -> CliResult<Option<Arc<Mutex<Option<FileRecorder>>>>> {
    let Some(p) = &o.record else {
        return Ok(None);
    };
    let mut extra = extra.to_vec();
    if o.rt.any() {
        extra.push(("realtime", o.rt.describe()));
    }
    let info = run_info(&o.cfg, &o.mp, false, &extra)?;
    let mut r = open_recorder(p, &info, false)?;
    for (name, text) in attach {
        r.attach(name, "text/plain", text.as_bytes())
            .map_err(|e| fail(anyhow::Error::from(e)))?;
    }
    Ok(Some(Arc::new(Mutex::new(Some(start_recorder(r)?)))))
}

// ------------------------------------------------------------------------------ the run

/// Runs the loop on the `evdp-twin` thread (real-time settings applied there), returns its
/// outcome.
fn run_loop<L: Link + Send + 'static>(
    o: &LiveOptions,
    link: L,
    rec: Option<&Arc<Mutex<Option<FileRecorder>>>>,
    stop: &StopSignal,
    name: &str,
    fox: Option<Arc<rig_io::foxglove::FoxgloveSink>>,
) -> CliResult<(LiveOutcome<L>, Option<rig_io::foxglove::FoxgloveStats>)> {
    let mut taps = Taps::default();
    if let Some(r) = rec {
        taps.push(Box::new(RecorderSink(Arc::clone(r))));
    }
    if let Some(f) = &fox {
        taps.push(Box::new(FoxgloveTap {
            sink: Arc::clone(f),
        }));
    }
    let cx = Ctx {
        taps,
        log: Log::new(format!("live: {name}: "), o.quiet),
    };
    let commands = o.commands.clone();
    std::thread::scope(|s| {
        let h = std::thread::Builder::new()
            .name("evdp-twin".into())
            .stack_size(2 << 20)
            .spawn_scoped(s, move || -> CliResult<LiveOutcome<L>> {
                crate::rt::apply_thread(&o.rt)?;
                let mut lp = LiveLoop::new(&o.mp, o.live.clone(), link, SystemClock::new(), cx)
                    .map_err(bad_input)?;
                if !commands.is_empty() {
                    let (link, cx) = lp.link_mut();
                    send_commands(link, cx, &commands)?;
                }
                lp.run(stop).map_err(|e| fail(anyhow::Error::from(e)))
            })
            .map_err(|e| fail(anyhow!("cannot start the twin thread: {e}")))?;
        h.join()
            .map_err(|_| fail(anyhow!("the twin thread panicked")))?
    })
    .map(|out| {
        // the loop (and its taps) are gone: the server is ours alone again
        let stats = fox.map(|f| match Arc::try_unwrap(f) {
            Ok(sink) => crate::cli_foxglove::finish(Some(sink), o.quiet).unwrap_or_default(),
            Err(shared) => shared.stats(),
        });
        (out, stats)
    })
}

/// Start-up commands: only the CAN link carries them (checked in `options`).
fn send_commands<L: Link + 'static>(
    link: &mut L,
    cx: &mut Ctx,
    cmds: &[StartCommand],
) -> CliResult<()> {
    let Some(can) = (link as &mut dyn std::any::Any).downcast_mut::<CanLink>() else {
        return Ok(());
    };
    for (k, p, d) in cmds {
        can.send_command(*k, p.clone(), *d, cx).map_err(bad_input)?;
    }
    Ok(())
}

/// Prints the end of the run, writes `--summary`, finishes the recording.
fn finish<L>(
    o: &LiveOptions,
    (out, fox): &(LiveOutcome<L>, Option<rig_io::foxglove::FoxgloveStats>),
    rec: Option<Arc<Mutex<Option<FileRecorder>>>>,
) -> CliResult<()> {
    let s = &out.summary;
    let mut v = serde_json::to_value(s).map_err(|e| fail(anyhow::Error::from(e)))?;
    if let Some(m) = v.as_object_mut() {
        m.insert("realtime".into(), serde_json::json!(o.rt.describe()));
        if let Some(f) = fox {
            m.insert("foxglove".into(), serde_json::json!(f));
        }
    }
    if !o.quiet {
        let lat = if s.latency_s.count == 0 {
            "no samples".to_string()
        } else {
            format!(
                "receive-to-publish latency p50 {:.0} us, p99 {:.0} us, max {:.0} us",
                s.latency_s.p50.unwrap_or(f64::NAN) * 1e6,
                s.latency_s.p99.unwrap_or(f64::NAN) * 1e6,
                s.latency_s.max.unwrap_or(f64::NAN) * 1e6
            )
        };
        eprintln!(
            "live: stopped ({}): {}; {lat}",
            s.stop_reason,
            s.counters_text()
        );
        if s.step_time_s.count > 0 {
            eprintln!(
                "live: twin step {:.2} us mean, {:.2} us p99, {:.2} us max; {} overruns",
                s.step_time_s.mean.unwrap_or(f64::NAN) * 1e6,
                s.step_time_s.p99.unwrap_or(f64::NAN) * 1e6,
                s.step_time_s.max.unwrap_or(f64::NAN) * 1e6,
                s.overruns
            );
        }
        eprintln!("summary: {v}");
    }
    if let Some(p) = &o.summary {
        crate::cli_output::write_output(
            p,
            serde_json::to_string_pretty(&v).unwrap_or_default() + "\n",
        )?;
    }
    let taken = rec.and_then(|r| r.lock().ok().and_then(|mut g| g.take()));
    match (taken, &o.record) {
        (Some(r), Some(p)) => finish_threaded(r, p, o.quiet),
        _ => Ok(()),
    }
}

fn recording_note(o: &LiveOptions) -> String {
    o.record
        .as_ref()
        .map_or(String::new(), |p| format!("; recording to {}", p.display()))
}

fn rt_note(o: &LiveOptions) -> String {
    if o.rt.any() {
        format!("; real time: {}", o.rt.describe())
    } else {
        String::new()
    }
}

// ------------------------------------------------------------------------------ the buses

fn live_can(
    o: &LiveOptions,
    iface: &str,
    fox: Option<Arc<rig_io::foxglove::FoxgloveSink>>,
) -> CliResult<()> {
    let bus_name = format!("can:{iface}");
    let link =
        CanLink::open(iface, codec()?, o.allow_commands).map_err(|e| open_error(iface, &e))?;
    let ts = link.timestamps();
    let rec = recorder(
        o,
        &[
            ("source", format!("evdp live --bus {bus_name}")),
            ("bus", bus_name.clone()),
            ("dbc", DBC_FILE_NAME.to_string()),
            ("dbc_sha256", dbc_sha256()),
            ("can_timestamps", ts.describe().to_string()),
            ("sample_assembly", "one sample per RigAngle/RigHydraulic/RigDrive group with the same SampleCounter; stamp = kernel receive time of RigAngle; RigThermal latest value".into()),
            ("passive", (!o.allow_commands).to_string()),
        ],
        &[(DBC_FILE_NAME, DBC_TEXT)],
    )?;
    let signals = rig_io::signals::SignalWatch::start()
        .map_err(|e| fail(anyhow!("cannot handle signals: {e}")))?;
    let stop = signals.stop_signal();
    if !o.quiet {
        eprintln!(
            "live: twin on {bus_name} ({DBC_FILE_NAME}, {} timestamps, {}){}{}: SIGINT/SIGTERM to stop",
            if matches!(ts, rig_io::can::TimestampSource::Kernel) { "kernel" } else { "user-space" },
            if o.allow_commands { "commands allowed" } else { "passive" },
            recording_note(o),
            rt_note(o)
        );
    }
    let out = run_loop(o, link, rec.as_ref(), &stop, &bus_name, fox);
    signals.finish();
    let out = out?;
    finish(o, &out, rec)
}

fn live_ros2(
    o: &LiveOptions,
    domain_id: u16,
    fox: Option<Arc<rig_io::foxglove::FoxgloveSink>>,
) -> CliResult<()> {
    let bus = format!("ros2:{domain_id}");
    let rec = recorder(
        o,
        &[
            ("source", format!("evdp live --bus {bus}")),
            ("bus", bus.clone()),
        ],
        &[],
    )?;
    // the node (and its runtime's threads) start here, before the twin thread, so that they
    // keep the normal scheduling policy and every CPU
    let ros = rig_io::ros2::Ros2Options::new(domain_id);
    let node = rig_io::ros2::TwinNode::start(&ros).map_err(|e| fail(anyhow::Error::from(e)))?;
    let stop = node.stop_signal();
    if !o.quiet {
        let t = node.topics();
        eprintln!(
            "live: twin on ROS 2 domain {domain_id}: {} -> {}, {}, {}{}{} (SIGINT/SIGTERM to stop)",
            t.rig_sample,
            t.twin_prediction,
            t.twin_residual,
            t.twin_diagnostics,
            recording_note(o),
            rt_note(o)
        );
    }
    let out = run_loop(
        o,
        Ros2Link::new(node, domain_id),
        rec.as_ref(),
        &stop,
        &bus,
        fox,
    );
    let mut out = out?;
    out.0.link.shutdown();
    finish(o, &out, rec)
}

fn live_mcap(
    o: &LiveOptions,
    path: &Path,
    fox: Option<Arc<rig_io::foxglove::FoxgloveSink>>,
) -> CliResult<()> {
    let r = recordings::read_all(
        path,
        recordings::ReadOptions::default().topics([recordings::msgs::topics::RIG_SAMPLE]),
    )
    .map_err(|e| bad_input(anyhow::Error::from(e)))?;
    let samples: Vec<RigSample> = r
        .decode_topic(recordings::msgs::topics::RIG_SAMPLE)
        .map_err(|e| bad_input(anyhow::Error::from(e)))?;
    if samples.is_empty() {
        return Err(bad_input(anyhow!(
            "--bus mcap:{}: no RigSample on {}",
            path.display(),
            recordings::msgs::topics::RIG_SAMPLE
        )));
    }
    let bus = format!("mcap:{}", path.display());
    let rec = recorder(
        o,
        &[
            ("source", format!("evdp live --bus {bus}")),
            ("bus", bus.clone()),
        ],
        &[],
    )?;
    let signals = rig_io::signals::SignalWatch::start()
        .map_err(|e| fail(anyhow!("cannot handle signals: {e}")))?;
    let stop = signals.stop_signal();
    if !o.quiet {
        eprintln!(
            "live: twin on {bus}: {} samples in real time{}{}: SIGINT/SIGTERM to stop",
            samples.len(),
            recording_note(o),
            rt_note(o)
        );
    }
    let link = MemoryLink::paced(samples, SystemClock::new())
        .named(bus.clone())
        .counting_only()
        .stop_at_end(stop.clone());
    let out = run_loop(o, link, rec.as_ref(), &stop, &bus, fox);
    signals.finish();
    let out = out?;
    finish(o, &out, rec)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn send_command_values() {
        assert!(matches!(
            parse_command("stop"),
            Ok((CommandKind::Stop, None, None))
        ));
        assert!(
            matches!(parse_command("start:flow-angle:2.5"), Ok((CommandKind::Start, Some(p), Some(d))) if p == "flow-angle" && d == 2.5)
        );
        assert!(parse_command("stop:x").is_err());
        assert!(parse_command("start:flow-angle:-1").is_err());
        assert!(parse_command("go").is_err());
    }
}
