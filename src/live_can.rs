//! `evdp live --bus can:IFACE` (the twin beside a rig on SocketCAN) and
//! `evdp rig emulate --bus can:IFACE` (the virtual rig driving the bus in real time).
//!
//! Frames are decoded and encoded only through the rig's DBC (`rig_io/dbc/evdp_rig.dbc`, see
//! `rig_io::can` for the sample-assembly and timestamp rules).
//!
//! # Live
//! One thread reads frames with their kernel receive timestamps (blocking `recvmsg`, one system
//! call per frame; tokio's readiness model needs three, which costs under emulation; tokio
//! catches SIGINT/SIGTERM on a helper thread), assembles samples, runs each through the shared
//! [`Runner`] as soon as its last frame is in (the rig's samples pace the twin) and sends the
//! twin's `TwinPrediction` + `TwinResidual` frames at once
//! (`*Slow` every 10 ms of sample time, `TwinStatus` every 100 ms of wall time). Passive by
//! default: `RigCommand` frames only with `--allow-commands` (`--send-command`,
//! `--stop-on-alarm`). With `--record`, a recorder thread writes (bounded queue; a full queue
//! drops and counts rather than stalling the twin): `/can/rx` and `/can/tx` (every raw frame,
//! `can_msgs/msg/Frame`, unknown and wrong-length ones included), `/evdp/rig/sample`,
//! `/evdp/twin/prediction`, `/evdp/twin/residual`, `/evdp/twin/diagnostics` (once a second and
//! at every gap start and end), with `params.toml` and the DBC attached.
//!
//! Never fatal: unknown identifiers, wrong data lengths, remote and error frames (counted, logged
//! raw, a few reported on stderr); the interface going down (`ENETDOWN`), disappearing
//! (`ENODEV`: reopened every 200 ms) or the bus going off (bus-off error frame); no samples for
//! 100 ms. Each is a **gap**: reported on stderr and in the diagnostics (`status` `gap: ...`,
//! TwinStatus `Gap`) when it starts and when samples resume (with the samples missed; samples the
//! kernel had queued before the gap was detected, a backlog of a loaded twin, move its start
//! instead of ending it, so a gap spans the whole silence on the bus whatever the load); the twin
//! restarts from the first sample after a gap longer than 1 s instead of integrating across it.
//!
//! Diagnostics (`evdp_msgs/msg/Diagnostics`, same meanings as `--bus ros2`): `steps` = twin
//! steps taken; `step_time_*` = wall time per twin step (a sample's compute time over its
//! steps; mean, max, p99 over the run); `overruns` = samples whose compute took longer than the
//! sample time they advanced (the twin fell behind real time); `samples_dropped` = samples
//! missing on the bus (counter gaps) + samples the twin rejected; `unknown_frames`,
//! `error_frames`; `real_time_factor` over the last period; `status` starts with `ok`,
//! `waiting`, `gap`, `degraded` or `stopped` and lists the other counters and the
//! frame-in to frame-out latency (kernel receive time of the sample's last frame to the
//! prediction frame's send).
//!
//! SIGINT/SIGTERM (or `--duration`): stop reading; frames the kernel had received before the
//! signal still go through the twin; final diagnostics and `TwinStatus` `Stopping`; the file is
//! finished; exit 0. A summary (JSON) goes to stderr and to `--summary FILE`.
//!
//! # Emulate
//! The emulator's samples are sent at their own pace in real time (absolute deadlines from the
//! start; a sender more than 200 ms late re-anchors and counts it), one sample group per
//! sample and `RigThermal` every 100 ms; stamps are wall-clock times (the emulated clock starts
//! at start-up unless `--epoch-ns`). `RigCommand` frames: `Start` restarts the run from now with
//! the given protocol (and duration), `Stop` ends it. Send errors (interface down, full queue)
//! are counted, never fatal. SIGINT/SIGTERM end the run; exit 0.

use crate::cli_live::LiveArgs;
use crate::cli_rig::{finish_threaded, open_recorder, run_info, EmulateArgs};
use crate::{bad_input, CliResult, Failure};
use anyhow::anyhow;
use recordings::msgs::{
    topics, CanFrame, Diagnostics, Header, Residual, RigSample, TwinPrediction,
};
use recordings::writer::Recorder;
use recordings::ThreadedRecorder;
use rig_io::can::bus::{iface_up, link_problem, now_ns, LinkProblem};
use rig_io::can::{
    Assembled, BusEvent, Command, CommandKind, FrameClass, RawFrame, RigCodec, Role,
    SampleAssembler, SyncBus, TwinStatusValues, DBC_FILE_NAME, DBC_TEXT,
};
use rig_io::emulator::{protocol_duties, Emulator};
use rig_io::runner::{AlarmConfig, Runner, RunnerError, RunnerOptions};
use rig_io::stats::Durations;
use serde_json::json;
use std::fs::File;
use std::io::BufWriter;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc};
use std::time::{Duration, Instant};
use twin::params::ModelParams;

/// A stamp jump larger than this restarts the twin from the new sample, ns.
const RESYNC_GAP_NS: u64 = 1_000_000_000;
/// Recorder queue bound (messages); beyond it messages are dropped and counted.
const RECORD_QUEUE: usize = 200_000;
/// Frame-in to frame-out budget for the `late` counter, s.
const LATE_BUDGET_S: f64 = 1e-3;

fn fail(e: impl Into<anyhow::Error>) -> Failure {
    Failure::from(e.into())
}

fn dbc_sha256() -> String {
    crate::cli_rig::params_hash(DBC_TEXT)
}

fn codec() -> CliResult<RigCodec> {
    RigCodec::builtin().map_err(|e| fail(anyhow!("the built-in DBC: {e}")))
}

fn open_error(iface: &str, e: &std::io::Error) -> Failure {
    let hint = match e.raw_os_error() {
        Some(97) => " (this kernel has no SocketCAN support: EAFNOSUPPORT)",
        Some(19) => " (no such interface; for a virtual bus: ip link add dev IFACE type vcan && ip link set IFACE up)",
        _ => "",
    };
    fail(anyhow!(
        "cannot open SocketCAN interface can:{iface}: {e}{hint}"
    ))
}

// ------------------------------------------------------------------------------ statistics

/// Count, mean, p50, p99 and max of `h` (s; null where undefined).
fn hist_json(h: &Durations) -> serde_json::Value {
    let f = |x: f64| {
        if x.is_finite() {
            json!(x)
        } else {
            serde_json::Value::Null
        }
    };
    json!({"count": h.count(), "mean": f(h.mean_s()), "p50": f(h.quantile_s(0.5)), "p99": f(h.quantile_s(0.99)), "max": f(h.max_s())})
}

// ------------------------------------------------------------------------------ recorder thread

enum Rec {
    Sample(u64, u64, RigSample),
    Prediction(u64, u64, Box<TwinPrediction>),
    Residual(u64, u64, Residual),
    Diagnostics(u64, u64, Diagnostics),
    Frame(&'static str, u64, u64, CanFrame),
}

type FileRecorder = ThreadedRecorder<BufWriter<File>>;

/// The recorder on its own thread (compression and chunk flushes never delay the bus loop),
/// behind a bounded queue: when it is full a message is dropped and counted, so memory stays
/// bounded under any burst.
fn start_recorder(rec: Recorder<BufWriter<File>>) -> CliResult<FileRecorder> {
    ThreadedRecorder::start(rec, 1, RECORD_QUEUE).map_err(|e| fail(anyhow::Error::from(e)))
}

/// Queue one message (`wait`: for room, at shutdown; otherwise dropped and counted when full).
/// An encoding failure would be a bug in a message type; it is counted like a drop.
fn push_rec(r: &mut FileRecorder, m: Rec, wait: bool) {
    let _ = match &m {
        Rec::Sample(l, p, x) => r.queue(topics::RIG_SAMPLE, *l, *p, x, wait),
        Rec::Prediction(l, p, x) => r.queue(topics::TWIN_PREDICTION, *l, *p, x.as_ref(), wait),
        Rec::Residual(l, p, x) => r.queue(topics::TWIN_RESIDUAL, *l, *p, x, wait),
        Rec::Diagnostics(l, p, x) => r.queue(topics::TWIN_DIAGNOSTICS, *l, *p, x, wait),
        Rec::Frame(t, l, p, f) => r.queue(t, *l, *p, f, wait),
    };
}

fn ros_frame(f: &RawFrame, stamp_ns: u64, is_error: bool, is_rtr: bool) -> CanFrame {
    CanFrame {
        header: Header::new(stamp_ns, "can"),
        id: f.id,
        is_rtr,
        is_extended: f.extended,
        is_error,
        dlc: f.len,
        data: f.data,
    }
}

/// Strictly increasing wall clock (ns since the epoch) for log times.
struct LogClock(u64);

impl LogClock {
    fn now(&mut self) -> u64 {
        let t = now_ns().max(self.0 + 1);
        self.0 = t;
        t
    }
}

// ------------------------------------------------------------------------------ live

#[derive(Debug, Clone)]
struct Gap {
    /// Stamp of the last sample before the gap (kernel receive time), ns; 0 before any.
    start_ns: u64,
    started: Instant,
    cause: String,
    /// When the gap was detected, ns since the Unix epoch: a sample whose last frame the kernel
    /// received before this was queued before the gap (a backlog the twin had not read yet,
    /// e.g. behind the `ENETDOWN` error, which the kernel reports first), so it moves the
    /// gap's start instead of ending it.
    detected_ns: u64,
    /// Samples missing before such backlog samples.
    missed: u64,
}

struct GapRecord {
    start_ns: u64,
    duration_s: f64,
    cause: String,
    samples_missed: u64,
}

struct CanLive<'a> {
    iface: String,
    quiet: bool,
    mp: &'a ModelParams,
    opts: RunnerOptions,
    runner: Runner,
    codec: RigCodec,
    asm: SampleAssembler,
    rec: Option<FileRecorder>,
    clock: LogClock,
    // commands
    allow_commands: bool,
    stop_on_alarm: bool,
    command_counter: u8,
    commands_sent: u64,
    stop_sent: bool,
    // counters
    frames_rx: u64,
    frames_tx: u64,
    unknown: u64,
    malformed: u64,
    remote: u64,
    error_frames: u64,
    bus_off_events: u64,
    foreign_twin_frames: u64,
    foreign_commands: u64,
    read_errors: u64,
    tx_errors: u64,
    rejected: u64,
    resyncs: u64,
    overruns: u64,
    late: u64,
    steps_before: u64,
    alarms_before: u32,
    warned: u32,
    // timing
    step_times: Durations,
    compute: Durations,
    latency: Durations,
    period_sim_ns: u64,
    period_start: Instant,
    last_diag: Instant,
    wall0: Instant,
    last_stamp: Option<u64>,
    next_slow_ns: u64,
    last_sample_at: Option<Instant>,
    period_step_max: f64,
    // gaps
    gap: Option<Gap>,
    gaps: Vec<GapRecord>,
    tx_buf: Vec<RawFrame>,
}

impl<'a> CanLive<'a> {
    fn warn(&mut self, msg: String) {
        if !self.quiet && self.warned < 20 {
            self.warned += 1;
            eprintln!(
                "live: can:{}: {msg}{}",
                self.iface,
                if self.warned == 20 {
                    " (further warnings suppressed; see the summary)"
                } else {
                    ""
                }
            );
        }
    }

    fn note(&self, msg: String) {
        if !self.quiet {
            eprintln!("live: can:{}: {msg}", self.iface);
        }
    }

    fn steps(&self) -> u64 {
        self.steps_before + self.runner.stats().steps
    }

    fn alarms(&self) -> u64 {
        u64::from(self.alarms_before) + u64::from(self.runner.stats().alarms_raised)
    }

    fn dropped(&self) -> u64 {
        self.asm.stats().missing + self.rejected
    }

    fn resync(&mut self) -> CliResult<()> {
        self.steps_before += self.runner.stats().steps;
        self.alarms_before += self.runner.stats().alarms_raised;
        self.runner = Runner::new(self.mp, self.opts).map_err(bad_input)?;
        self.resyncs += 1;
        self.last_stamp = None;
        Ok(())
    }

    fn record(&mut self, m: Rec) {
        if let Some(r) = self.rec.as_mut() {
            push_rec(r, m, false);
        }
    }

    fn record_frame(
        &mut self,
        topic: &'static str,
        f: &RawFrame,
        stamp_ns: u64,
        is_error: bool,
        is_rtr: bool,
    ) {
        if self.rec.is_some() {
            let log = self.clock.now();
            let m = Rec::Frame(
                topic,
                log,
                stamp_ns,
                ros_frame(f, stamp_ns, is_error, is_rtr),
            );
            self.record(m);
        }
    }

    fn send(&mut self, bus: Option<&SyncBus>, f: &RawFrame) {
        let Some(bus) = bus else {
            self.tx_errors += 1;
            return;
        };
        match bus.send(f) {
            Ok(()) => {
                self.frames_tx += 1;
                let t = now_ns();
                self.record_frame(topics::CAN_TX, f, t, false, false);
            }
            Err(e) => {
                self.tx_errors += 1;
                if self.tx_errors <= 3 {
                    let what = match link_problem(&e) {
                        LinkProblem::Down => "interface down",
                        LinkProblem::QueueFull => "transmit queue full",
                        _ => "send failed",
                    };
                    self.warn(format!("{what}: frame {:#x} not sent ({e}); counted", f.id));
                }
            }
        }
    }

    fn send_command(
        &mut self,
        bus: Option<&SyncBus>,
        kind: CommandKind,
        protocol: Option<String>,
        duration_s: Option<f64>,
    ) -> CliResult<()> {
        if !self.allow_commands {
            return Ok(()); // passive: never a command frame
        }
        self.command_counter = self.command_counter.wrapping_add(1);
        let c = Command {
            counter: self.command_counter,
            kind,
            protocol,
            duration_s,
        };
        let f = self.codec.command_frame(&c).map_err(bad_input)?;
        self.send(bus, &f);
        self.commands_sent += 1;
        self.note(format!(
            "sent command {:?}{} (counter {})",
            c.kind,
            c.protocol
                .as_deref()
                .map_or(String::new(), |p| format!(" {p}")),
            c.counter
        ));
        Ok(())
    }

    fn start_gap(&mut self, cause: String) {
        match &mut self.gap {
            Some(g) => {
                if g.cause.starts_with("no rig samples") && !cause.starts_with("no rig samples") {
                    // a more specific cause: said too, so that the log names it
                    let since = g.started.elapsed().as_secs_f64();
                    g.cause = cause.clone();
                    self.note(format!(
                        "gap: {cause} (the gap continues, last sample {since:.3} s ago)"
                    ));
                }
            }
            None => {
                // the gap runs from the last sample (or from now, before any)
                let since = self
                    .last_sample_at
                    .map_or(0.0, |t| t.elapsed().as_secs_f64());
                self.note(format!("gap: {cause} (last sample {since:.3} s ago); the twin keeps running and waits for the rig"));
                let started = self.last_sample_at.unwrap_or_else(Instant::now);
                let start_ns = self
                    .last_stamp
                    .unwrap_or_else(|| now_ns().saturating_sub((since * 1e9) as u64));
                self.gap = Some(Gap {
                    start_ns,
                    started,
                    cause,
                    detected_ns: now_ns(),
                    missed: 0,
                });
                self.diagnostics(false);
            }
        }
    }

    /// Ends the gap at the sample stamped `stamp_ns` (None: at the stop): its duration is in
    /// the rig's time (stamps), which a backlog of queued frames cannot distort.
    fn end_gap(&mut self, missed: u64, stamp_ns: Option<u64>) {
        if let Some(g) = self.gap.take() {
            let missed = missed + g.missed;
            let d = match stamp_ns {
                Some(t) if g.start_ns > 0 && t > g.start_ns => (t - g.start_ns) as f64 * 1e-9,
                _ => g.started.elapsed().as_secs_f64(),
            };
            self.note(format!(
                "rig samples resumed after a {d:.3} s gap ({}); {missed} samples missed",
                g.cause
            ));
            self.gaps.push(GapRecord {
                start_ns: g.start_ns,
                duration_s: d,
                cause: g.cause,
                samples_missed: missed,
            });
            self.diagnostics(false);
        }
    }

    fn on_event(
        &mut self,
        ev: std::io::Result<BusEvent>,
        bus: Option<&SyncBus>,
    ) -> CliResult<Option<LinkProblem>> {
        let ev = match ev {
            Ok(ev) => ev,
            Err(e) => {
                let p = link_problem(&e);
                if matches!(p, LinkProblem::Down | LinkProblem::Gone) {
                    self.asm.mark_boundary(now_ns());
                }
                match p {
                    LinkProblem::Down => {
                        self.start_gap(format!("interface {} down ({e})", self.iface))
                    }
                    LinkProblem::Gone => {
                        self.start_gap(format!("interface {} gone ({e}); reopening", self.iface))
                    }
                    _ => {
                        self.read_errors += 1;
                        self.warn(format!("read error: {e}; counted"));
                    }
                }
                return Ok(Some(p));
            }
        };
        self.frames_rx += 1;
        match ev {
            BusEvent::Data { frame, rx_ns } => {
                self.record_frame(topics::CAN_RX, &frame, rx_ns, false, false);
                match self.codec.classify(&frame) {
                    FrameClass::Unknown => {
                        self.unknown += 1;
                        if self.unknown <= 5 {
                            self.warn(format!("unknown frame id {:#x}{} (dlc {}): not in {DBC_FILE_NAME}; counted and logged", frame.id, if frame.extended { " (extended)" } else { "" }, frame.len));
                        }
                    }
                    FrameClass::WrongLength { message, expected } => {
                        self.malformed += 1;
                        if self.malformed <= 5 {
                            let name = self
                                .codec
                                .database()
                                .messages
                                .get(message)
                                .map_or("?", |m| m.name.as_str())
                                .to_string();
                            self.warn(format!("frame {name} ({:#x}) with {} data bytes, the DBC says {expected}: not decoded; counted and logged", frame.id, frame.len));
                        }
                    }
                    FrameClass::Known { message, role } => match role {
                        Role::RigGroup(_) | Role::RigLatest(_) => {
                            if let Some(a) = self.asm.feed(&self.codec, message, &frame, rx_ns) {
                                self.on_sample(a, bus)?;
                            }
                        }
                        Role::Command => self.foreign_commands += 1,
                        Role::TwinSample | Role::TwinSlow | Role::TwinStatus => {
                            self.foreign_twin_frames += 1;
                            if self.foreign_twin_frames == 1 {
                                self.warn(format!("another node sends twin frames ({:#x}): is a second twin on the bus?", frame.id));
                            }
                        }
                        Role::Other => {}
                    },
                }
            }
            BusEvent::Remote { frame, rx_ns } => {
                self.remote += 1;
                self.record_frame(topics::CAN_RX, &frame, rx_ns, false, true);
            }
            BusEvent::Error {
                class,
                frame,
                rx_ns,
            } => {
                self.error_frames += 1;
                self.record_frame(topics::CAN_RX, &frame, rx_ns, true, false);
                if class.bus_off() {
                    self.asm.mark_boundary(rx_ns);
                    self.bus_off_events += 1;
                    self.start_gap(format!("bus-off ({})", class.describe()));
                } else if self.error_frames <= 5 {
                    self.warn(format!("error frame: {}; counted", class.describe()));
                }
            }
        }
        Ok(None)
    }

    fn on_sample(&mut self, a: Assembled, bus: Option<&SyncBus>) -> CliResult<()> {
        let t_log = self.clock.now();
        let stamp = a.sample.header.stamp.to_nanos();
        match self.gap.as_mut() {
            Some(g) if a.completed_rx_ns <= g.detected_ns => {
                // received before the gap was detected: the gap starts after this sample
                g.start_ns = g.start_ns.max(stamp);
                g.missed += a.missing_before;
            }
            Some(_) => self.end_gap(a.missing_before, Some(stamp)),
            None => {}
        }
        self.last_sample_at = Some(Instant::now());
        if let Some(prev) = self.last_stamp {
            if stamp > prev + RESYNC_GAP_NS {
                self.warn(format!(
                    "sample stamps jumped by {:.3} s: the twin restarts from this sample",
                    (stamp - prev) as f64 * 1e-9
                ));
                self.resync()?;
            }
        }
        let steps0 = self.runner.stats().steps;
        let t0 = Instant::now();
        let out = self.runner.on_sample(&a.sample);
        let compute = t0.elapsed().as_secs_f64();
        let (pred, res) = match out {
            Ok(x) => x,
            Err(e) => {
                self.rejected += 1;
                let model_failed = matches!(e, RunnerError::Model(_));
                self.warn(format!("sample rejected: {e}"));
                self.record(Rec::Sample(t_log, stamp, a.sample));
                if model_failed {
                    self.resync()?;
                }
                return Ok(());
            }
        };
        let steps = self.runner.stats().steps - steps0;
        let advanced = self
            .last_stamp
            .map_or((self.runner.dt() * 1e9) as u64, |p| stamp.saturating_sub(p));
        self.last_stamp = Some(stamp);
        self.period_sim_ns += advanced;
        self.compute.add(compute);
        if steps > 0 {
            let per = compute / steps as f64;
            self.step_times.add(per);
            self.period_step_max = self.period_step_max.max(compute);
        }
        if compute > advanced as f64 * 1e-9 {
            self.overruns += 1;
        }
        // the twin's frames for this sample
        let mut buf = std::mem::take(&mut self.tx_buf);
        buf.clear();
        self.codec
            .twin_sample_frames(a.counter, &pred, &res, &mut buf);
        if stamp >= self.next_slow_ns {
            self.codec.twin_slow_frames(&pred, &res, &mut buf);
            self.next_slow_ns = stamp + (self.codec.twin_slow_period_s() * 1e9) as u64;
        }
        for f in &buf {
            self.send(bus, f);
        }
        self.tx_buf = buf;
        let t_out = now_ns();
        let lat = t_out.saturating_sub(a.completed_rx_ns) as f64 * 1e-9;
        self.latency.add(lat);
        if lat > LATE_BUDGET_S {
            self.late += 1;
        }
        if self.stop_on_alarm && !self.stop_sent && self.alarms() > 0 {
            self.stop_sent = true;
            self.note(format!(
                "residual alarm raised (count {}): --stop-on-alarm sends Stop",
                self.alarms()
            ));
            self.send_command(bus, CommandKind::Stop, None, None)?;
        }
        if self.rec.is_some() {
            let alarms_offset = self.alarms_before;
            let mut res = res;
            res.alarm_count += alarms_offset;
            self.record(Rec::Sample(t_log, stamp, a.sample));
            self.record(Rec::Prediction(t_out, stamp, Box::new(pred)));
            self.record(Rec::Residual(t_out, stamp, res));
        }
        Ok(())
    }

    fn state_name(&self) -> &'static str {
        if self.gap.is_some() {
            "Gap"
        } else if self.asm.stats().samples == 0 {
            "Starting"
        } else {
            "Running"
        }
    }

    fn on_tick(&mut self, bus: Option<&SyncBus>) {
        // no samples for a while: a gap (the rig stopped sending, or frames are lost)
        let timeout = self
            .asm
            .period_s()
            .map_or(0.1, |p| (100.0 * p).clamp(0.1, 1.0));
        if let Some(t) = self.last_sample_at {
            if t.elapsed().as_secs_f64() > timeout {
                let link = iface_up(&self.iface);
                if link != Some(true) {
                    self.asm.mark_boundary(now_ns());
                }
                let cause = match link {
                    Some(false) => format!("interface {} down", self.iface),
                    None => format!("interface {} gone", self.iface),
                    Some(true) => format!(
                        "no rig samples for {:.0} ms",
                        t.elapsed().as_secs_f64() * 1e3
                    ),
                };
                self.start_gap(cause);
            }
        }
        let st = TwinStatusValues {
            state: self.state_name(),
            alarm_count: self.alarms(),
            overruns: self.overruns,
            samples_dropped: self.dropped(),
            step_time_max_s: self.period_step_max,
        };
        if let Some(f) = self.codec.twin_status_frame(&st) {
            self.send(bus, &f);
        }
        self.period_step_max = 0.0;
        if self.last_diag.elapsed() >= Duration::from_secs(1) {
            self.diagnostics(false);
        }
    }

    fn counters(&self) -> String {
        let a = self.asm.stats();
        format!(
            "frames rx {} tx {}, unknown {}, malformed {}, remote {}, error {}, samples {}, missing {}, out of order {}, incomplete groups {}, rejected {}, tx errors {}, recording drops {}, gaps {}, resyncs {}, late {}",
            self.frames_rx,
            self.frames_tx,
            self.unknown,
            self.malformed,
            self.remote,
            self.error_frames,
            a.samples,
            a.missing,
            a.late,
            a.incomplete_groups,
            self.rejected,
            self.tx_errors,
            self.rec.as_ref().map_or(0, |r| r.dropped()),
            self.gaps.len() + usize::from(self.gap.is_some()),
            self.resyncs,
            self.late
        )
    }

    fn latency_text(&self) -> String {
        if self.latency.count() == 0 {
            "no samples yet".into()
        } else {
            format!(
                "frame-in to frame-out p50 {:.0} us, p99 {:.0} us, max {:.0} us",
                self.latency.quantile_s(0.5) * 1e6,
                self.latency.quantile_s(0.99) * 1e6,
                self.latency.max_s() * 1e6
            )
        }
    }

    fn diagnostics(&mut self, final_: bool) {
        let now = Instant::now();
        let period = now.duration_since(self.period_start).as_secs_f64();
        let rtf = if self.period_sim_ns > 0 && period > 0.0 {
            self.period_sim_ns as f64 * 1e-9 / period
        } else {
            f64::NAN
        };
        let what = format!(
            "can:{}; {}; {}",
            self.iface,
            self.counters(),
            self.latency_text()
        );
        let status = if final_ {
            format!(
                "stopped: {} samples in {:.1} s; {what}",
                self.asm.stats().samples,
                self.wall0.elapsed().as_secs_f64()
            )
        } else if let Some(g) = &self.gap {
            format!(
                "gap: {} for {:.3} s; {what}",
                g.cause,
                g.started.elapsed().as_secs_f64()
            )
        } else if self.asm.stats().samples == 0 {
            format!("waiting: no complete rig sample yet; {what}")
        } else if self.overruns > 0
            || self.dropped() > 0
            || self.tx_errors > 0
            || self.read_errors > 0
            || self.unknown + self.malformed + self.error_frames > 0
        {
            format!(
                "degraded: {} overruns, {} dropped; {what}",
                self.overruns,
                self.dropped()
            )
        } else {
            format!("ok: {what}")
        };
        let t = self.clock.now();
        let d = Diagnostics {
            header: Header::new(t, rig_io::runner::TWIN_FRAME_ID),
            steps: self.steps(),
            step_time_mean_s: self.step_times.mean_s(),
            step_time_max_s: self.step_times.max_s(),
            step_time_p99_s: self.step_times.quantile_s(0.99),
            overruns: self.overruns,
            samples_received: self.asm.stats().samples,
            samples_dropped: self.dropped(),
            unknown_frames: self.unknown + self.malformed,
            error_frames: self.error_frames,
            real_time_factor: rtf,
            status,
        };
        if let Some(r) = self.rec.as_mut() {
            push_rec(r, Rec::Diagnostics(t, t, d), final_);
        }
        self.period_start = now;
        self.period_sim_ns = 0;
        self.last_diag = now;
    }

    fn summary(&self, stop_reason: &str, drained: u64) -> serde_json::Value {
        let a = self.asm.stats();
        json!({
            "bus": format!("can:{}", self.iface),
            "stop_reason": stop_reason,
            "wall_s": self.wall0.elapsed().as_secs_f64(),
            "frames_received": self.frames_rx,
            "frames_sent": self.frames_tx,
            "samples": a.samples,
            "samples_missing": a.missing,
            "incomplete_groups": a.incomplete_groups,
            "duplicate_frames": a.duplicates,
            "samples_waiting_for_slow_frames": a.waiting,
            "samples_late": a.late,
            "samples_rejected": self.rejected,
            "unknown_frames": self.unknown,
            "malformed_frames": self.malformed,
            "remote_frames": self.remote,
            "error_frames": self.error_frames,
            "bus_off_events": self.bus_off_events,
            "foreign_twin_frames": self.foreign_twin_frames,
            "foreign_commands": self.foreign_commands,
            "read_errors": self.read_errors,
            "tx_errors": self.tx_errors,
            "commands_sent": self.commands_sent,
            "recording_dropped": self.rec.as_ref().map_or(0, |r| r.dropped()),
            "drained_at_stop": drained,
            "steps": self.steps(),
            "resyncs": self.resyncs,
            "overruns": self.overruns,
            "late_samples": self.late,
            "alarms_raised": self.alarms(),
            "gaps": self.gaps.iter().map(|g| json!({"start_ns": g.start_ns, "duration_s": g.duration_s, "cause": g.cause, "samples_missed": g.samples_missed})).collect::<Vec<_>>(),
            "latency_s": hist_json(&self.latency),
            "step_time_s": hist_json(&self.step_times),
            "compute_per_sample_s": hist_json(&self.compute),
            "period_s": self.asm.period_s(),
        })
    }
}

/// One `--send-command` value: `stop`, `start`, `start:PROTOCOL` or `start:PROTOCOL:SECONDS`.
fn parse_command(s: &str) -> CliResult<(CommandKind, Option<String>, Option<f64>)> {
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

/// `evdp live --bus can:IFACE`.
pub fn live(a: &LiveArgs, iface: &str) -> CliResult<()> {
    // --duration is checked by cli_live::cmd_live
    if !a.allow_commands && (!a.send_command.is_empty() || a.stop_on_alarm) {
        return Err(bad_input(anyhow!(
            "{}: the twin is passive unless --allow-commands is given (it then may send RigCommand frames)",
            if a.stop_on_alarm { "--stop-on-alarm" } else { "--send-command" }
        )));
    }
    let commands = a
        .send_command
        .iter()
        .map(|c| parse_command(c))
        .collect::<CliResult<Vec<_>>>()?;
    let (cfg, mp) = a.model.params()?;
    let opts = RunnerOptions {
        alarms: load_alarms(a.alarms.as_deref())?,
        follow: a.follow.options()?,
        ..RunnerOptions::default()
    };
    let runner = Runner::new(&mp, opts).map_err(bad_input)?;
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
    let bus_name = format!("can:{iface}");
    let bus = SyncBus::open(iface, POLL).map_err(|e| open_error(iface, &e))?;
    let ts = bus.timestamps();
    let info = run_info(
        &cfg,
        &mp,
        false,
        &[
            ("source", format!("evdp live --bus {bus_name}")),
            ("bus", bus_name.clone()),
            ("dbc", DBC_FILE_NAME.to_string()),
            ("dbc_sha256", dbc_sha256()),
            ("can_timestamps", ts.describe().to_string()),
            ("sample_assembly", "one sample per RigAngle/RigHydraulic/RigDrive group with the same SampleCounter; stamp = kernel receive time of RigAngle; RigThermal latest value".into()),
            ("passive", (!a.allow_commands).to_string()),
        ],
    )?;
    let rec = match &a.record {
        Some(p) => {
            let mut r = open_recorder(p, &info, false)?;
            r.attach(DBC_FILE_NAME, "text/plain", DBC_TEXT.as_bytes())
                .map_err(|e| fail(anyhow::Error::from(e)))?;
            Some(start_recorder(r)?)
        }
        None => None,
    };
    let signals = Signals::start()?;
    let now = Instant::now();
    let asm = SampleAssembler::new(&codec);
    let mut st = CanLive {
        iface: iface.to_string(),
        quiet: a.quiet,
        mp: &mp,
        opts,
        runner,
        codec,
        asm,
        rec,
        clock: LogClock(0),
        allow_commands: a.allow_commands,
        stop_on_alarm: a.stop_on_alarm,
        command_counter: 0,
        commands_sent: 0,
        stop_sent: false,
        frames_rx: 0,
        frames_tx: 0,
        unknown: 0,
        malformed: 0,
        remote: 0,
        error_frames: 0,
        bus_off_events: 0,
        foreign_twin_frames: 0,
        foreign_commands: 0,
        read_errors: 0,
        tx_errors: 0,
        rejected: 0,
        resyncs: 0,
        overruns: 0,
        late: 0,
        steps_before: 0,
        alarms_before: 0,
        warned: 0,
        step_times: Durations::default(),
        compute: Durations::default(),
        latency: Durations::default(),
        period_sim_ns: 0,
        period_start: now,
        last_diag: now,
        wall0: now,
        last_stamp: None,
        next_slow_ns: 0,
        last_sample_at: None,
        period_step_max: 0.0,
        gap: None,
        gaps: Vec::new(),
        tx_buf: Vec::with_capacity(8),
    };
    if !a.quiet {
        eprintln!(
            "live: twin on {bus_name} ({DBC_FILE_NAME}, {} timestamps, {}){}: SIGINT/SIGTERM to stop",
            if matches!(ts, rig_io::can::TimestampSource::Kernel) { "kernel" } else { "user-space" },
            if a.allow_commands { "commands allowed" } else { "passive" },
            a.record.as_ref().map_or(String::new(), |p| format!("; recording to {}", p.display()))
        );
    }
    let mut bus = Some(bus);
    for (k, p, d) in commands {
        st.send_command(bus.as_ref(), k, p, d)?;
    }
    let tick = Duration::from_secs_f64(st.codec.twin_status_period_s());
    let mut next_tick = Instant::now() + tick;
    let end = a
        .duration
        .map(|d| Instant::now() + Duration::from_secs_f64(d));
    let stop_reason = loop {
        if let Some(r) = signals.received() {
            break r;
        }
        let now = Instant::now();
        if end.is_some_and(|t| now >= t) {
            break "--duration";
        }
        if now >= next_tick {
            next_tick = (next_tick + tick).max(now);
            if bus.is_none() {
                if let Ok(b) = SyncBus::open(iface, POLL) {
                    st.note("interface back: socket reopened".into());
                    bus = Some(b);
                }
            }
            st.on_tick(bus.as_ref());
        }
        let ev = match bus.as_ref() {
            Some(b) => match b.recv() {
                Ok(None) => continue,
                Ok(Some(ev)) => Ok(ev),
                Err(e) => Err(e),
            },
            None => {
                std::thread::sleep(POLL);
                continue;
            }
        };
        match st.on_event(ev, bus.as_ref())? {
            Some(LinkProblem::Gone) => bus = None,
            Some(LinkProblem::Other) => std::thread::sleep(Duration::from_millis(10)),
            _ => {}
        }
    };
    // stop reading: what the kernel received before the stop still goes through the twin
    let stop_ns = now_ns();
    let mut drained = 0u64;
    while let Some(b) = bus.as_ref() {
        match b.recv() {
            Ok(Some(ev)) if ev.rx_ns() <= stop_ns => {
                drained += 1;
                st.on_event(Ok(ev), bus.as_ref())?;
            }
            _ => break,
        }
    }
    signals.finish();
    if let Some(f) = st.codec.twin_status_frame(&TwinStatusValues {
        state: "Stopping",
        alarm_count: st.alarms(),
        overruns: st.overruns,
        samples_dropped: st.dropped(),
        step_time_max_s: st.period_step_max,
    }) {
        st.send(bus.as_ref(), &f);
    }
    if st.gap.is_some() {
        st.end_gap(0, None);
    }
    st.diagnostics(true);
    let summary = st.summary(stop_reason, drained);
    if !a.quiet {
        eprintln!(
            "live: stopped ({stop_reason}): {}; {}",
            st.counters(),
            st.latency_text()
        );
        if st.step_times.count() > 0 {
            eprintln!(
                "live: twin step {:.2} us mean, {:.2} us p99, {:.2} us max (step size {:.0} us); {} overruns",
                st.step_times.mean_s() * 1e6,
                st.step_times.quantile_s(0.99) * 1e6,
                st.step_times.max_s() * 1e6,
                st.runner.dt() * 1e6,
                st.overruns
            );
        }
        eprintln!("summary: {summary}");
    }
    if let Some(p) = &a.summary {
        crate::cli_output::write_output(
            p,
            serde_json::to_string_pretty(&summary).unwrap_or_default() + "\n",
        )?;
    }
    match (st.rec.take(), &a.record) {
        (Some(r), Some(p)) => finish_threaded(r, p, a.quiet),
        _ => Ok(()),
    }
}

/// Read timeout of the receive loop: the longest it waits before looking at signals and the
/// 100 ms status tick.
const POLL: Duration = Duration::from_millis(20);

/// SIGINT/SIGTERM, caught on a helper thread (installed before the program says it is ready,
/// so a signal never kills it half-way): [`rig_io::signals::SignalWatch`], shared with
/// `replay` and `rig emulate --bus none`.
struct Signals(rig_io::signals::SignalWatch);

impl Signals {
    fn start() -> CliResult<Signals> {
        rig_io::signals::SignalWatch::start()
            .map(Signals)
            .map_err(|e| fail(anyhow!("cannot handle signals: {e}")))
    }

    /// The signal received, if any.
    fn received(&self) -> Option<&'static str> {
        self.0.received()
    }

    /// The stop flag, for loops on other threads.
    fn flag(&self) -> Arc<AtomicBool> {
        self.0.stop_signal().flag()
    }

    /// Sets the stop flag (threads that watch it end, as before this type was shared) and
    /// ends the helper thread.
    fn finish(self) {
        self.0.stop_signal().set();
        self.0.finish()
    }
}

// ------------------------------------------------------------------------------ emulate

enum EmuCommand {
    Start(Option<String>, Option<f64>, u8),
    Stop(u8),
}

/// `evdp rig emulate --bus can:IFACE`.
pub fn emulate(a: &EmulateArgs, iface: &str) -> CliResult<()> {
    let crate::cli_rig::EmulationSetup {
        cfg,
        mp,
        truth,
        truth_params,
        duties,
        what,
    } = crate::cli_rig::prepare_emulation(a)?;
    let duties_for = |protocol: &str| -> CliResult<Vec<twin::duty::DutyCycle>> {
        match &a.duty {
            Some(d) if protocol == a.protocol => Ok(vec![crate::cli_sim::load_duty(d)?]),
            _ => protocol_duties(protocol).map_err(bad_input),
        }
    };
    let codec = codec()?;
    let epoch = a.epoch_ns.unwrap_or_else(now_ns);
    let mut em = Emulator::for_truth(&truth, &truth_params, duties, epoch).map_err(bad_input)?;
    let mut total = a
        .duration
        .map_or(em.duration_s(), |d| d.min(em.duration_s()));
    let bus_name = format!("can:{iface}");
    let tx = SyncBus::open_sender(iface).map_err(|e| open_error(iface, &e))?;
    let rx = SyncBus::open(iface, Duration::from_millis(100)).map_err(|e| open_error(iface, &e))?;
    if let Some((id, _)) = codec.command_id() {
        rx.only(&[id])
            .map_err(|e| fail(anyhow!("can:{iface}: cannot set the command filter: {e}")))?;
    }
    let info = run_info(
        &cfg,
        &mp,
        true,
        &[
            (
                "source",
                format!("evdp rig emulate --bus {bus_name} (synthetic data, not a real rig)"),
            ),
            ("protocol", what.clone()),
            ("truth", truth.description.clone()),
            ("bus", bus_name.clone()),
            ("dbc", DBC_FILE_NAME.to_string()),
            ("dbc_sha256", dbc_sha256()),
        ],
    )?;
    let mut rec = match &a.record {
        Some(p) => {
            let mut r = open_recorder(p, &info, false)?;
            r.attach(
                "truth.toml",
                "application/toml",
                truth.to_toml_string().as_bytes(),
            )
            .map_err(|e| fail(anyhow::Error::from(e)))?;
            r.attach(DBC_FILE_NAME, "text/plain", DBC_TEXT.as_bytes())
                .map_err(|e| fail(anyhow::Error::from(e)))?;
            Some(start_recorder(r)?)
        }
        None => None,
    };
    // signals and commands on helper threads; the paced sender runs here
    let signals = Signals::start()?;
    let stop = signals.flag();
    let (cmd_tx, cmd_rx) = mpsc::channel::<EmuCommand>();
    let cmd_thread = {
        let stop = Arc::clone(&stop);
        let codec = codec.clone();
        std::thread::Builder::new()
            .name("evdp-commands".into())
            .spawn(move || {
                let mut last_counter = None;
                while !stop.load(Ordering::Relaxed) {
                    match rx.recv() {
                        Ok(Some(BusEvent::Data { frame, .. })) => {
                            if let Some(c) = codec.decode_command(&frame) {
                                if last_counter == Some(c.counter) {
                                    continue; // a repeated command
                                }
                                last_counter = Some(c.counter);
                                let m = match c.kind {
                                    CommandKind::Start => {
                                        EmuCommand::Start(c.protocol, c.duration_s, c.counter)
                                    }
                                    CommandKind::Stop => EmuCommand::Stop(c.counter),
                                    _ => continue,
                                };
                                if cmd_tx.send(m).is_err() {
                                    break;
                                }
                            }
                        }
                        Ok(_) => {}
                        Err(_) => std::thread::sleep(Duration::from_millis(100)), // interface down: keep listening
                    }
                }
            })
            .map_err(|e| fail(anyhow!("cannot start the command thread: {e}")))?
    };
    if !a.quiet {
        eprintln!("emulate: rig on {bus_name} ({DBC_FILE_NAME}): `{what}`, {total:.1} s at {} Hz [synthetic]; SIGINT/SIGTERM to stop", truth.sensors.rate_hz);
    }
    let mut clock = LogClock(0);
    let latest_period_ns = (codec.latest_period_s().unwrap_or(0.1) * 1e9) as u64;
    let mut index: u64 = 0;
    let mut next_latest_ns = 0u64;
    let mut anchor = (Instant::now(), epoch);
    let (
        mut sent,
        mut tx_errors,
        mut down_errors,
        mut queue_full,
        mut samples,
        mut late_events,
        mut commands,
    ) = (0u64, 0u64, 0u64, 0u64, 0u64, 0u64, 0u64);
    let mut down_reported = false;
    let mut buf: Vec<RawFrame> = Vec::with_capacity(8);
    let mut end_reason = "protocol complete";
    let mut current = what.clone();
    let mut result: CliResult<()> = Ok(());
    'run: loop {
        if stop.load(Ordering::Relaxed) {
            end_reason = "signal";
            break;
        }
        while let Ok(c) = cmd_rx.try_recv() {
            commands += 1;
            match c {
                EmuCommand::Stop(n) => {
                    if !a.quiet {
                        eprintln!("emulate: command Stop (counter {n}): run ended");
                    }
                    end_reason = "Stop command";
                    break 'run;
                }
                EmuCommand::Start(p, d, n) => {
                    let p = p.unwrap_or_else(|| a.protocol.clone());
                    let t0 = now_ns();
                    match duties_for(&p).and_then(|duties| {
                        Emulator::for_truth(&truth, &truth_params, duties, t0).map_err(bad_input)
                    }) {
                        Ok(new) => {
                            em = new;
                            total = d.map_or(em.duration_s(), |d| d.min(em.duration_s()));
                            anchor = (Instant::now(), t0);
                            current = p.clone();
                            if !a.quiet {
                                eprintln!("emulate: command Start (counter {n}): `{p}` from now, {total:.1} s");
                            }
                        }
                        Err(e) => {
                            if !a.quiet {
                                eprintln!(
                                    "emulate: command Start (counter {n}) `{p}` ignored: {:#}",
                                    e.err
                                );
                            }
                        }
                    }
                }
            }
        }
        let e = match em.next_sample() {
            Ok(Some(e)) => e,
            Ok(None) => break,
            Err(e) => {
                result = Err(fail(anyhow::Error::from(e)));
                break;
            }
        };
        if em.time_s() > total + 1e-9 {
            break;
        }
        let stamp = e.sample.header.stamp.to_nanos();
        // real-time pacing on absolute deadlines
        let due = anchor.0 + Duration::from_nanos(stamp.saturating_sub(anchor.1));
        let now = Instant::now();
        if due > now {
            std::thread::sleep(due - now);
        } else if now - due > Duration::from_millis(200) {
            late_events += 1;
            anchor = (now, stamp);
        }
        buf.clear();
        if stamp >= next_latest_ns {
            codec.rig_latest_frames(&e.sample, &mut buf);
            next_latest_ns = stamp + latest_period_ns;
        }
        codec.rig_group_frames(
            &e.sample,
            index,
            "Running",
            u8::try_from(e.protocol).ok(),
            &mut buf,
        );
        index += 1;
        for f in &buf {
            match tx.send(f) {
                Ok(()) => {
                    sent += 1;
                    down_reported = false;
                    if let Some(r) = rec.as_mut() {
                        let t = clock.now();
                        push_rec(
                            r,
                            Rec::Frame(topics::CAN_TX, t, t, ros_frame(f, t, false, false)),
                            false,
                        );
                    }
                }
                Err(err) => {
                    tx_errors += 1;
                    match link_problem(&err) {
                        LinkProblem::Down | LinkProblem::Gone => {
                            down_errors += 1;
                            if !down_reported && !a.quiet {
                                eprintln!("emulate: {bus_name}: {err}: frames not sent (the rig keeps running)");
                            }
                            down_reported = true;
                        }
                        _ => queue_full += 1,
                    }
                }
            }
        }
        samples += 1;
        if let Some(r) = rec.as_mut() {
            let t = clock.now();
            push_rec(r, Rec::Sample(t, stamp, e.sample), false);
        }
    }
    if end_reason == "signal" {
        end_reason = signals.received().unwrap_or("signal");
    }
    signals.finish();
    let _ = cmd_thread.join();
    let summary = json!({
        "bus": bus_name,
        "protocol": current,
        "end": end_reason,
        "samples": samples,
        "frames_sent": sent,
        "tx_errors": tx_errors,
        "tx_errors_link_down": down_errors,
        "tx_errors_queue_full": queue_full,
        "late_reanchors": late_events,
        "commands_received": commands,
        "emulated_s": em.time_s(),
        "recording_dropped": rec.as_ref().map_or(0, |r| r.dropped()),
    });
    if !a.quiet {
        eprintln!("emulate: {end_reason}: {samples} samples, {sent} frames sent, {tx_errors} send errors [synthetic]");
        eprintln!("summary: {summary}");
    }
    let fin = match (rec, &a.record) {
        (Some(r), Some(p)) => finish_threaded(r, p, a.quiet),
        _ => Ok(()),
    };
    result?;
    fin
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
