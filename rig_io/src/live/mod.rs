//! The one live loop: the twin beside a running rig, whatever the bus (issue 14).
//!
//! [`LiveLoop`] owns everything a live run does above the wire: it takes rig samples from a
//! [`Link`] as they arrive (the rig's samples pace the twin), runs each through the
//! [`Runner`] shared with `replay`, hands the prediction and residual back to the link at once,
//! and keeps the run's books:
//!
//! - **resync**: a jump of the sample stamps by more than [`LiveConfig::resync_gap_ns`]
//!   (default 1 s), forward or back (a rig restarted, a new protocol run, a clock reset),
//!   restarts the twin from that sample instead of integrating across the jump; a model
//!   failure restarts it too. Smaller steps back are rejected by the runner and counted.
//! - **gaps**: a link event ([`LinkEvent::Gap`]: interface down or gone, bus-off) or no
//!   samples for `100 x` the sample period (0.1 to 1 s) starts a gap; it is said on stderr and
//!   in the diagnostics when it starts and when samples resume (with the samples missed). A
//!   sample the link received before the gap was detected (a backlog the twin had not read
//!   yet) moves the gap's start instead of ending it.
//! - **counters** (received, answered, rejected, resyncs, overruns, late, gaps, alarms, warnings)
//!   and duration histograms (step time, compute per sample, latency from the link's receive
//!   time to the answer's publication).
//! - **alarms** with hysteresis are the runner's (`--alarms`); across a resync their count goes
//!   on. With [`LiveConfig::stop_on_alarm`], the first alarm asks the link to stop the rig.
//! - **diagnostics** (`evdp_msgs/msg/Diagnostics`) once a second, at every gap start and end,
//!   and at the stop; published on the link and offered to the taps.
//! - **stop**: a [`StopSignal`] (SIGINT/SIGTERM, or set by the program) or
//!   [`LiveConfig::duration`]: stop reading, run through the twin every sample the link had
//!   received before the stop (the drain), final diagnostics, the [`LiveSummary`].
//! - **taps**: every message the run produces (samples, predictions, residuals, diagnostics
//!   and the link's raw frames) is offered to [`MessageSink`]s (the recorder, a Foxglove
//!   server, a test): see [`Taps`]. A sink must not block.
//!
//! Time comes from an injected [`Clock`]: [`SystemClock`] in the program, [`ManualClock`] in
//! tests, so that gaps, resyncs and the stop are tested without a kernel, a DDS or a wait
//! ([`memory::MemoryLink`]).
//!
//! Links: [`memory::MemoryLink`] (a Vec of samples and events, or a recording), and behind the
//! `bus` feature [`can::CanLink`] (SocketCAN through the rig's DBC) and [`ros2::Ros2Link`].

pub mod memory;
#[cfg(test)]
mod tests;

#[cfg(feature = "bus")]
pub mod can;
#[cfg(feature = "bus")]
pub mod ros2;

use crate::runner::{Runner, RunnerError, RunnerOptions, TWIN_FRAME_ID};
use crate::stats::Durations;
use crate::stop::StopSignal;
use recordings::msgs::{CanFrame, Diagnostics, Header, Residual, RigSample, TwinPrediction};
use recordings::RosMessage;
use serde::Serialize;
use std::collections::BTreeMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use twin::params::ModelParams;

/// A stamp jump (forward or back) larger than this restarts the twin, ns.
pub const RESYNC_GAP_NS: u64 = 1_000_000_000;
/// Warnings said on stderr before the rest are only counted.
pub const WARNING_CAP: u32 = 20;
/// Receive-to-publish budget for the `late_samples` counter, s.
pub const LATE_BUDGET_S: f64 = 1e-3;

// ------------------------------------------------------------------------------ clock

/// Where the loop (and a link) reads time.
pub trait Clock {
    /// Monotonic time since an arbitrary origin.
    fn mono(&self) -> Duration;
    /// Wall time, ns since the Unix epoch.
    fn wall_ns(&self) -> u64;
    /// Waits `d` (a manual clock advances by it).
    fn sleep(&self, d: Duration);
}

/// The system's clocks: [`Instant`] and the Unix wall clock.
#[derive(Clone, Copy, Debug)]
pub struct SystemClock {
    origin: Instant,
}

impl SystemClock {
    pub fn new() -> Self {
        SystemClock {
            origin: Instant::now(),
        }
    }
}

impl Default for SystemClock {
    fn default() -> Self {
        Self::new()
    }
}

impl Clock for SystemClock {
    fn mono(&self) -> Duration {
        self.origin.elapsed()
    }
    fn wall_ns(&self) -> u64 {
        crate::clock::now_ns()
    }
    fn sleep(&self, d: Duration) {
        std::thread::sleep(d)
    }
}

/// A clock that moves only when told (shared by its clones): wall = `epoch_ns` + mono.
#[derive(Clone, Debug)]
pub struct ManualClock {
    epoch_ns: u64,
    mono_ns: Arc<AtomicU64>,
}

impl ManualClock {
    /// Starts at wall time `epoch_ns` (ns since the Unix epoch), mono 0.
    pub fn new(epoch_ns: u64) -> Self {
        ManualClock {
            epoch_ns,
            mono_ns: Arc::new(AtomicU64::new(0)),
        }
    }

    /// Moves the clock on by `d`.
    pub fn advance(&self, d: Duration) {
        let ns = u64::try_from(d.as_nanos()).unwrap_or(u64::MAX);
        self.mono_ns.fetch_add(ns, Ordering::SeqCst);
    }

    /// Moves the clock to wall time `wall_ns` (never back).
    pub fn advance_to_wall(&self, wall_ns: u64) {
        let target = wall_ns.saturating_sub(self.epoch_ns);
        self.mono_ns.fetch_max(target, Ordering::SeqCst);
    }
}

impl Clock for ManualClock {
    fn mono(&self) -> Duration {
        Duration::from_nanos(self.mono_ns.load(Ordering::SeqCst))
    }
    fn wall_ns(&self) -> u64 {
        self.epoch_ns
            .saturating_add(self.mono_ns.load(Ordering::SeqCst))
    }
    fn sleep(&self, d: Duration) {
        self.advance(d)
    }
}

// ------------------------------------------------------------------------------ taps

/// A message of the run, offered to the taps.
#[derive(Debug, Clone, Copy)]
pub enum Tapped<'a> {
    Sample(&'a RigSample),
    Prediction(&'a TwinPrediction),
    Residual(&'a Residual),
    Diagnostics(&'a Diagnostics),
    /// A raw bus frame (`/can/rx`, `/can/tx`).
    Frame(&'a CanFrame),
}

impl Tapped<'_> {
    /// The ROS 2 type name, e.g. `evdp_msgs/msg/RigSample`.
    pub fn type_name(&self) -> &'static str {
        match self {
            Tapped::Sample(_) => RigSample::TYPE_NAME,
            Tapped::Prediction(_) => TwinPrediction::TYPE_NAME,
            Tapped::Residual(_) => Residual::TYPE_NAME,
            Tapped::Diagnostics(_) => Diagnostics::TYPE_NAME,
            Tapped::Frame(_) => CanFrame::TYPE_NAME,
        }
    }

    /// The `ros2msg` schema text (the same as the recording's).
    pub fn schema_text(&self) -> String {
        match self {
            Tapped::Sample(_) => RigSample::schema_text(),
            Tapped::Prediction(_) => TwinPrediction::schema_text(),
            Tapped::Residual(_) => Residual::schema_text(),
            Tapped::Diagnostics(_) => Diagnostics::schema_text(),
            Tapped::Frame(_) => CanFrame::schema_text(),
        }
    }

    /// The CDR payload (encapsulation header + body), as in the recording, into `buf`.
    pub fn encode_into(&self, buf: &mut Vec<u8>) -> Result<(), recordings::msgs::EncodeError> {
        match self {
            Tapped::Sample(m) => m.encode_into(buf),
            Tapped::Prediction(m) => m.encode_into(buf),
            Tapped::Residual(m) => m.encode_into(buf),
            Tapped::Diagnostics(m) => m.encode_into(buf),
            Tapped::Frame(m) => m.encode_into(buf),
        }
    }
}

/// One message offered to a sink: topic, log time (when the run saw or made it, ns since the
/// Unix epoch), publish time (the sample's stamp, ns), the message.
#[derive(Debug, Clone, Copy)]
pub struct TapMessage<'a> {
    pub topic: &'a str,
    pub log_ns: u64,
    pub stamp_ns: u64,
    pub msg: Tapped<'a>,
    /// The run is stopping (the final diagnostics): a sink may wait for room.
    pub last: bool,
}

/// Where the run's messages go besides the link: the recorder, a Foxglove server, a test.
/// `offer` is called on the twin's thread for every message, so it must not block: queue and
/// drop (and count) when full.
pub trait MessageSink: Send {
    /// A short name for the summary (`recording`, `foxglove`, ...).
    fn name(&self) -> &str;
    /// Takes (a copy of) one message.
    fn offer(&mut self, m: &TapMessage<'_>);
    /// Messages dropped so far (queue full, peer gone).
    fn dropped(&self) -> u64 {
        0
    }
}

/// The sinks of a run (none: nothing is copied or encoded).
#[derive(Default)]
pub struct Taps {
    sinks: Vec<Box<dyn MessageSink>>,
}

impl Taps {
    pub fn new(sinks: Vec<Box<dyn MessageSink>>) -> Self {
        Taps { sinks }
    }

    pub fn push(&mut self, s: Box<dyn MessageSink>) {
        self.sinks.push(s);
    }

    /// Whether any sink listens (links skip building raw-frame messages otherwise).
    pub fn active(&self) -> bool {
        !self.sinks.is_empty()
    }

    /// Offers `msg` to every sink.
    pub fn offer(&mut self, topic: &str, log_ns: u64, stamp_ns: u64, msg: Tapped<'_>, last: bool) {
        if self.sinks.is_empty() {
            return;
        }
        let m = TapMessage {
            topic,
            log_ns,
            stamp_ns,
            msg,
            last,
        };
        for s in &mut self.sinks {
            s.offer(&m);
        }
    }

    /// Drops per sink name.
    pub fn dropped(&self) -> BTreeMap<String, u64> {
        self.sinks
            .iter()
            .map(|s| (s.name().to_string(), s.dropped()))
            .collect()
    }
}

// ------------------------------------------------------------------------------ log

/// What the run says on stderr: notes always (unless quiet), warnings up to [`WARNING_CAP`].
/// Tests capture the lines.
#[derive(Debug, Default)]
pub struct Log {
    prefix: String,
    quiet: bool,
    warned: u32,
    suppressed: u64,
    captured: Option<Vec<String>>,
}

impl Log {
    /// Lines start with `prefix` (e.g. `live: can:vcan0: `); `quiet`: nothing on stderr.
    pub fn new(prefix: impl Into<String>, quiet: bool) -> Self {
        Log {
            prefix: prefix.into(),
            quiet,
            ..Log::default()
        }
    }

    /// Keeps every line (also when quiet) for [`Log::lines`].
    pub fn capturing(mut self) -> Self {
        self.captured = Some(Vec::new());
        self
    }

    /// The lines kept (with [`Log::capturing`]).
    pub fn lines(&self) -> &[String] {
        self.captured.as_deref().unwrap_or(&[])
    }

    fn emit(&mut self, msg: String) {
        if !self.quiet {
            eprintln!("{}{msg}", self.prefix);
        }
        if let Some(c) = self.captured.as_mut() {
            c.push(msg);
        }
    }

    /// Something the operator should know (gaps, commands): always said.
    pub fn note(&mut self, msg: String) {
        self.emit(msg);
    }

    /// A problem that may repeat (rejected samples, bad frames): the first [`WARNING_CAP`]
    /// are said, the rest counted.
    pub fn warn(&mut self, msg: String) {
        if self.warned < WARNING_CAP {
            self.warned += 1;
            let tail = if self.warned == WARNING_CAP {
                " (further warnings suppressed; see the summary)"
            } else {
                ""
            };
            self.emit(format!("{msg}{tail}"));
        } else {
            self.suppressed += 1;
        }
    }

    /// Warnings not said because of the cap.
    pub fn suppressed(&self) -> u64 {
        self.suppressed
    }
}

/// What a link's methods may use: the taps (raw frames) and the log.
pub struct Ctx {
    pub taps: Taps,
    pub log: Log,
}

// ------------------------------------------------------------------------------ link

/// One rig sample as the link received it.
#[derive(Debug, Clone)]
pub struct Incoming {
    pub sample: RigSample,
    /// When the link received it (the last frame of it), ns since the Unix epoch: the start of
    /// the latency measurement.
    pub rx_ns: u64,
    /// Samples the link knows went missing just before this one (counter or sequence gaps).
    pub missing_before: u64,
    /// The link's tag for the answer (the CAN sample counter; 0 elsewhere).
    pub counter: u8,
}

/// What a link hands the loop.
#[derive(Debug, Clone)]
pub enum LinkEvent {
    /// A rig sample.
    Sample(Incoming),
    /// The link lost the rig (interface down or gone, bus-off): a gap starts (or, already in
    /// one, gets this more specific cause).
    Gap(String),
}

/// The loop's state as a link may report it (the CAN link's `TwinStatus` frame).
#[derive(Debug, Clone, Copy)]
pub struct LoopStatus {
    /// `Starting`, `Running`, `Gap` or `Stopping`.
    pub state: &'static str,
    pub alarm_count: u64,
    pub overruns: u64,
    pub samples_dropped: u64,
    /// Longest compute for one sample since the last tick, s.
    pub step_time_max_s: f64,
}

/// A link's counters for the diagnostics.
#[derive(Debug, Clone, Default)]
pub struct LinkStatus {
    /// Samples lost on the bus (counter or sequence gaps).
    pub lost: u64,
    /// Bus frames or messages that could not be read as anything the twin knows.
    pub unknown_frames: u64,
    /// Error frames (CAN).
    pub error_frames: u64,
    /// Other problems (read or send errors) that make the run `degraded`.
    pub problems: u64,
    /// The link's part of the status text (e.g. `frames rx 12 tx 8, ...`).
    pub text: String,
}

/// A value in a link's part of the summary.
#[derive(Debug, Clone, Serialize)]
#[serde(untagged)]
pub enum Extra {
    U64(u64),
    F64(Option<f64>),
    Text(String),
    Bool(bool),
}

/// A bus end of the live loop. Every method is called on the loop's (the twin's) thread.
pub trait Link {
    /// The bus as the user names it: `can:vcan0`, `ros2:0`, `memory`.
    fn name(&self) -> String;
    /// Waits up to `timeout` for the next event; `None`: nothing (yet). A link whose bus is
    /// gone returns `None` after the timeout and tries to get it back.
    fn recv(&mut self, timeout: Duration, cx: &mut Ctx) -> Option<LinkEvent>;
    /// The next event the link had received at or before `stop_ns` (ns since the Unix epoch),
    /// without waiting: the drain at the stop.
    fn drain(&mut self, stop_ns: u64, cx: &mut Ctx) -> Option<LinkEvent>;
    /// Publishes the twin's answer to `inc` (counting what could not be sent).
    fn publish(&mut self, inc: &Incoming, pred: &TwinPrediction, res: &Residual, cx: &mut Ctx);
    /// Publishes diagnostics (where the link has a place for them).
    fn publish_diagnostics(&mut self, _d: &Diagnostics, _cx: &mut Ctx) {}
    /// Called every [`Link::tick_period`] with the loop's state (status frames, reconnects).
    fn tick(&mut self, _st: &LoopStatus, _cx: &mut Ctx) {}
    /// How often [`Link::tick`] runs (also how often idleness is checked).
    fn tick_period(&self) -> Duration {
        Duration::from_millis(100)
    }
    /// No sample for `idle`: the gap's cause (a link may look at its interface here).
    fn idle_cause(&mut self, idle: Duration) -> String {
        format!("no rig samples for {:.0} ms", idle.as_secs_f64() * 1e3)
    }
    /// The rig's sample period as the link knows it, s (else the loop estimates it).
    fn period_s(&self) -> Option<f64> {
        None
    }
    /// Asks the rig to stop (`--stop-on-alarm`); `false`: this link cannot.
    fn stop_rig(&mut self, _cx: &mut Ctx) -> bool {
        false
    }
    /// Called once at the stop, before the final diagnostics.
    fn stopping(&mut self, _st: &LoopStatus, _cx: &mut Ctx) {}
    /// Counters for the diagnostics.
    fn status(&self) -> LinkStatus;
    /// The link's fields of the summary (flattened beside the loop's).
    fn summary(&self) -> BTreeMap<&'static str, Extra> {
        BTreeMap::new()
    }
}

// ------------------------------------------------------------------------------ the loop

/// Settings of a live run.
#[derive(Debug, Clone)]
pub struct LiveConfig {
    pub runner: RunnerOptions,
    /// A stamp jump larger than this (either way) restarts the twin, ns.
    pub resync_gap_ns: u64,
    /// Ask the link to stop the rig at the first residual alarm.
    pub stop_on_alarm: bool,
    /// Stop after this much (monotonic) time, as a signal would.
    pub duration: Option<Duration>,
    /// The longest the loop waits in [`Link::recv`] before looking at the stop and the tick.
    pub poll: Duration,
    /// Diagnostics period.
    pub diagnostics_period: Duration,
}

impl Default for LiveConfig {
    fn default() -> Self {
        LiveConfig {
            runner: RunnerOptions::default(),
            resync_gap_ns: RESYNC_GAP_NS,
            stop_on_alarm: false,
            duration: None,
            poll: Duration::from_millis(20),
            diagnostics_period: Duration::from_secs(1),
        }
    }
}

/// Errors of the loop itself (the link's problems are counted, never fatal).
#[derive(Debug, thiserror::Error)]
pub enum LiveError {
    /// The twin could not be built (or rebuilt at a resync) from the parameters.
    #[error("the twin: {0}")]
    Runner(#[source] RunnerError),
}

#[derive(Debug, Clone)]
struct Gap {
    /// Stamp of the last sample before the gap, ns (0 before any).
    start_ns: u64,
    started: Duration,
    cause: String,
    /// When the gap was detected, ns since the Unix epoch: a sample received before this was
    /// queued before the gap (a backlog), so it moves the gap's start instead of ending it.
    detected_ns: u64,
    missed: u64,
}

/// One gap of the run, in the summary.
#[derive(Debug, Clone, Serialize)]
pub struct GapRecord {
    pub start_ns: u64,
    pub duration_s: f64,
    pub cause: String,
    pub samples_missed: u64,
}

/// Count, mean, p50, p99 and max, s (null where undefined).
#[derive(Debug, Clone, Serialize)]
pub struct Histogram {
    pub count: u64,
    pub mean: Option<f64>,
    pub p50: Option<f64>,
    pub p99: Option<f64>,
    pub max: Option<f64>,
}

impl Histogram {
    pub fn of(h: &Durations) -> Self {
        let f = |x: f64| x.is_finite().then_some(x);
        Histogram {
            count: h.count(),
            mean: f(h.mean_s()),
            p50: f(h.quantile_s(0.5)),
            p99: f(h.quantile_s(0.99)),
            max: f(h.max_s()),
        }
    }
}

/// What a live run did (`--summary`, and the `summary:` line on stderr).
#[derive(Debug, Clone, Serialize)]
pub struct LiveSummary {
    pub bus: String,
    /// `SIGINT`, `SIGTERM`, `stop requested` or `--duration`.
    pub stop_reason: String,
    pub wall_s: f64,
    /// Rig samples received.
    pub samples: u64,
    /// Samples the link says were lost on the bus.
    pub samples_missing: u64,
    /// Samples the twin refused (non-finite inputs, stamps going back) or failed on.
    pub samples_rejected: u64,
    /// Samples answered by a prediction and a residual.
    pub answered: u64,
    pub drained_at_stop: u64,
    pub steps: u64,
    pub resyncs: u64,
    pub overruns: u64,
    /// Answers published more than [`LATE_BUDGET_S`] after the sample was received.
    pub late_samples: u64,
    pub alarms_raised: u64,
    /// `--stop-on-alarm`: the rig was asked to stop.
    pub stop_sent_on_alarm: bool,
    pub warnings_suppressed: u64,
    pub gaps: Vec<GapRecord>,
    pub latency_s: Histogram,
    pub step_time_s: Histogram,
    pub compute_per_sample_s: Histogram,
    pub period_s: Option<f64>,
    /// Messages the recorder dropped (its queue was full).
    pub recording_dropped: u64,
    /// Drops of every sink by name.
    pub sink_dropped: BTreeMap<String, u64>,
    #[serde(flatten)]
    pub link: BTreeMap<&'static str, Extra>,
}

/// What [`LiveLoop::run`] gives back: the summary, the link (to shut down) and the context
/// (its log, e.g. the captured lines).
pub struct LiveOutcome<L> {
    pub summary: LiveSummary,
    pub link: L,
    pub cx: Ctx,
    /// The last diagnostics published.
    pub last_diagnostics: Diagnostics,
}

/// The live loop; see the [module docs](self).
pub struct LiveLoop<'a, L: Link, C: Clock> {
    mp: &'a ModelParams,
    cfg: LiveConfig,
    runner: Runner,
    link: L,
    clock: C,
    cx: Ctx,
    steps_before: u64,
    alarms_before: u64,
    last_stamp: Option<u64>,
    received: u64,
    answered: u64,
    rejected: u64,
    resyncs: u64,
    overruns: u64,
    late: u64,
    stop_sent: bool,
    step_times: Durations,
    compute: Durations,
    latency: Durations,
    period_sim_ns: u64,
    period_start: Duration,
    last_diag: Duration,
    wall0: Duration,
    last_sample_at: Option<Duration>,
    tick_step_max: f64,
    min_period_ns: Option<u64>,
    gap: Option<Gap>,
    gaps: Vec<GapRecord>,
    pred: TwinPrediction,
    res: Residual,
    last_diagnostics: Diagnostics,
}

impl<'a, L: Link, C: Clock> LiveLoop<'a, L, C> {
    /// A loop of the twin built from `mp` on `link`, reading `clock`; `cx` holds the taps and
    /// the log.
    pub fn new(
        mp: &'a ModelParams,
        cfg: LiveConfig,
        link: L,
        clock: C,
        cx: Ctx,
    ) -> Result<Self, LiveError> {
        let runner = Runner::new(mp, cfg.runner).map_err(LiveError::Runner)?;
        let now = clock.mono();
        Ok(LiveLoop {
            mp,
            cfg,
            runner,
            link,
            clock,
            cx,
            steps_before: 0,
            alarms_before: 0,
            last_stamp: None,
            received: 0,
            answered: 0,
            rejected: 0,
            resyncs: 0,
            overruns: 0,
            late: 0,
            stop_sent: false,
            step_times: Durations::default(),
            compute: Durations::default(),
            latency: Durations::default(),
            period_sim_ns: 0,
            period_start: now,
            last_diag: now,
            wall0: now,
            last_sample_at: None,
            tick_step_max: 0.0,
            min_period_ns: None,
            gap: None,
            gaps: Vec::new(),
            pred: TwinPrediction::default(),
            res: Residual::default(),
            last_diagnostics: Diagnostics::default(),
        })
    }

    /// The link, e.g. to send start-up commands before [`LiveLoop::run`].
    pub fn link_mut(&mut self) -> (&mut L, &mut Ctx) {
        (&mut self.link, &mut self.cx)
    }

    fn steps(&self) -> u64 {
        self.steps_before + self.runner.stats().steps
    }

    fn alarms(&self) -> u64 {
        self.alarms_before + u64::from(self.runner.stats().alarms_raised)
    }

    fn dropped(&self) -> u64 {
        self.link.status().lost + self.rejected
    }

    fn period_s(&self) -> Option<f64> {
        self.link
            .period_s()
            .or_else(|| self.min_period_ns.map(|p| p as f64 / 1e9))
    }

    fn resync(&mut self) -> Result<(), LiveError> {
        self.steps_before += self.runner.stats().steps;
        self.alarms_before += u64::from(self.runner.stats().alarms_raised);
        self.runner = Runner::new(self.mp, self.cfg.runner).map_err(LiveError::Runner)?;
        self.resyncs += 1;
        self.last_stamp = None;
        Ok(())
    }

    fn state_name(&self) -> &'static str {
        if self.gap.is_some() {
            "Gap"
        } else if self.received == 0 {
            "Starting"
        } else {
            "Running"
        }
    }

    fn loop_status(&self, state: &'static str) -> LoopStatus {
        LoopStatus {
            state,
            alarm_count: self.alarms(),
            overruns: self.overruns,
            samples_dropped: self.dropped(),
            step_time_max_s: self.tick_step_max,
        }
    }

    /// Runs until `stop` is set or [`LiveConfig::duration`] has passed; then drains, publishes
    /// the final diagnostics and returns the summary.
    pub fn run(mut self, stop: &StopSignal) -> Result<LiveOutcome<L>, LiveError> {
        let t0 = self.clock.mono();
        let end = self.cfg.duration.map(|d| t0 + d);
        let tick = self.link.tick_period();
        let mut next_tick = t0 + tick;
        let stop_reason = loop {
            if let Some(r) = stop.reason() {
                break r.to_string();
            }
            let now = self.clock.mono();
            if end.is_some_and(|t| now >= t) {
                break "--duration".to_string();
            }
            if now >= next_tick {
                next_tick = (next_tick + tick).max(now);
                self.on_tick();
            }
            // never wait past the next tick or the end
            let mut wait = self.cfg.poll.min(next_tick.saturating_sub(now));
            if let Some(t) = end {
                wait = wait.min(t.saturating_sub(now));
            }
            if let Some(ev) = self
                .link
                .recv(wait.max(Duration::from_micros(1)), &mut self.cx)
            {
                self.on_event(ev)?;
            }
        };
        // stop reading: what the link received before the stop still goes through the twin
        let stop_ns = self.clock.wall_ns();
        let mut drained = 0u64;
        while let Some(ev) = self.link.drain(stop_ns, &mut self.cx) {
            if matches!(ev, LinkEvent::Sample(_)) {
                drained += 1;
            }
            self.on_event(ev)?;
        }
        let st = self.loop_status("Stopping");
        self.link.stopping(&st, &mut self.cx);
        if self.gap.is_some() {
            self.end_gap(0, None);
        }
        self.diagnostics(true);
        let summary = self.summary(stop_reason, drained);
        Ok(LiveOutcome {
            summary,
            link: self.link,
            cx: self.cx,
            last_diagnostics: self.last_diagnostics,
        })
    }

    fn on_event(&mut self, ev: LinkEvent) -> Result<(), LiveError> {
        match ev {
            LinkEvent::Sample(inc) => self.on_sample(inc),
            LinkEvent::Gap(cause) => {
                self.start_gap(cause);
                Ok(())
            }
        }
    }

    fn start_gap(&mut self, cause: String) {
        let now = self.clock.mono();
        match &mut self.gap {
            Some(g) => {
                if g.cause.starts_with("no rig samples") && !cause.starts_with("no rig samples") {
                    // a more specific cause: said too, so that the log names it
                    let since = (now.saturating_sub(g.started)).as_secs_f64();
                    g.cause = cause.clone();
                    self.cx.log.note(format!(
                        "gap: {cause} (the gap continues, last sample {since:.3} s ago)"
                    ));
                }
            }
            None => {
                // the gap runs from the last sample (or from now, before any)
                let since = self
                    .last_sample_at
                    .map_or(0.0, |t| now.saturating_sub(t).as_secs_f64());
                self.cx.log.note(format!("gap: {cause} (last sample {since:.3} s ago); the twin keeps running and waits for the rig"));
                let wall = self.clock.wall_ns();
                self.gap = Some(Gap {
                    start_ns: self
                        .last_stamp
                        .unwrap_or_else(|| wall.saturating_sub((since * 1e9) as u64)),
                    started: self.last_sample_at.unwrap_or(now),
                    cause,
                    detected_ns: wall,
                    missed: 0,
                });
                self.diagnostics(false);
            }
        }
    }

    /// Ends the gap at the sample stamped `stamp_ns` (None: at the stop): its duration is in
    /// the rig's time (stamps), which a backlog of queued samples cannot distort.
    fn end_gap(&mut self, missed: u64, stamp_ns: Option<u64>) {
        if let Some(g) = self.gap.take() {
            let missed = missed + g.missed;
            let d = match stamp_ns {
                Some(t) if g.start_ns > 0 && t > g.start_ns => (t - g.start_ns) as f64 * 1e-9,
                _ => self.clock.mono().saturating_sub(g.started).as_secs_f64(),
            };
            self.cx.log.note(format!(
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

    fn on_sample(&mut self, inc: Incoming) -> Result<(), LiveError> {
        self.received += 1;
        let stamp = inc.sample.header.stamp.to_nanos();
        self.cx.taps.offer(
            crate::live::SAMPLE_TOPIC,
            inc.rx_ns,
            stamp,
            Tapped::Sample(&inc.sample),
            false,
        );
        match self.gap.as_mut() {
            Some(g) if inc.rx_ns <= g.detected_ns => {
                // received before the gap was detected: the gap starts after this sample
                g.start_ns = g.start_ns.max(stamp);
                g.missed += inc.missing_before;
            }
            Some(_) => self.end_gap(inc.missing_before, Some(stamp)),
            None => {}
        }
        self.last_sample_at = Some(self.clock.mono());
        if let Some(prev) = self.last_stamp {
            let gap = self.cfg.resync_gap_ns;
            if stamp > prev.saturating_add(gap) || stamp.saturating_add(gap) < prev {
                self.cx.log.warn(format!(
                    "sample stamps jumped by {:.3} s: the twin restarts from this sample",
                    (stamp as f64 - prev as f64) * 1e-9
                ));
                self.resync()?;
            } else if stamp > prev {
                let d = stamp - prev;
                self.min_period_ns = Some(self.min_period_ns.map_or(d, |p| p.min(d)));
            }
        }
        let steps0 = self.runner.stats().steps;
        let t0 = self.clock.mono();
        let out = self
            .runner
            .on_sample_into(&inc.sample, &mut self.pred, &mut self.res);
        let compute = self.clock.mono().saturating_sub(t0).as_secs_f64();
        if let Err(e) = out {
            self.rejected += 1;
            let model_failed = matches!(e, RunnerError::Model(_));
            self.cx.log.warn(format!("sample rejected: {e}"));
            if model_failed {
                self.resync()?;
            }
            return Ok(());
        }
        let steps = self.runner.stats().steps - steps0;
        let advanced = self
            .last_stamp
            .map_or((self.runner.dt() * 1e9) as u64, |p| stamp.saturating_sub(p));
        self.last_stamp = Some(stamp);
        self.period_sim_ns += advanced;
        self.compute.add(compute);
        if steps > 0 {
            self.step_times.add(compute / steps as f64);
            self.tick_step_max = self.tick_step_max.max(compute);
        }
        if compute > advanced as f64 * 1e-9 {
            self.overruns += 1;
        }
        // the alarm count goes on across resyncs
        self.res.alarm_count = u32::try_from(self.alarms()).unwrap_or(u32::MAX);
        self.link.publish(&inc, &self.pred, &self.res, &mut self.cx);
        let t_out = self.clock.wall_ns();
        self.answered += 1;
        let lat = t_out.saturating_sub(inc.rx_ns) as f64 * 1e-9;
        self.latency.add(lat);
        if lat > LATE_BUDGET_S {
            self.late += 1;
        }
        self.cx.taps.offer(
            PREDICTION_TOPIC,
            t_out,
            stamp,
            Tapped::Prediction(&self.pred),
            false,
        );
        self.cx.taps.offer(
            RESIDUAL_TOPIC,
            t_out,
            stamp,
            Tapped::Residual(&self.res),
            false,
        );
        if self.cfg.stop_on_alarm && !self.stop_sent && self.alarms() > 0 {
            self.stop_sent = true;
            self.cx.log.note(format!(
                "residual alarm raised (count {}): --stop-on-alarm sends Stop",
                self.alarms()
            ));
            if !self.link.stop_rig(&mut self.cx) {
                self.cx
                    .log
                    .note("--stop-on-alarm: this link cannot command the rig".into());
            }
        }
        Ok(())
    }

    fn on_tick(&mut self) {
        // no samples for a while: a gap (the rig stopped sending, or frames are lost)
        let timeout = self.period_s().map_or(0.1, |p| (100.0 * p).clamp(0.1, 1.0));
        if let Some(t) = self.last_sample_at {
            let idle = self.clock.mono().saturating_sub(t);
            if idle.as_secs_f64() > timeout {
                let cause = self.link.idle_cause(idle);
                self.start_gap(cause);
            }
        }
        let st = self.loop_status(self.state_name());
        self.link.tick(&st, &mut self.cx);
        self.tick_step_max = 0.0;
        if self.clock.mono().saturating_sub(self.last_diag) >= self.cfg.diagnostics_period {
            self.diagnostics(false);
        }
    }

    fn counters(&self) -> String {
        let ls = self.link.status();
        let head = if ls.text.is_empty() {
            String::new()
        } else {
            format!("{}, ", ls.text)
        };
        format!(
            "{head}samples {}, missing {}, rejected {}, answered {}, recording drops {}, gaps {}, resyncs {}, overruns {}, late {}, alarms {}",
            self.received,
            ls.lost,
            self.rejected,
            self.answered,
            self.cx.taps.dropped().get("recording").copied().unwrap_or(0),
            self.gaps.len() + usize::from(self.gap.is_some()),
            self.resyncs,
            self.overruns,
            self.late,
            self.alarms()
        )
    }

    fn latency_text(&self) -> String {
        if self.latency.count() == 0 {
            "no samples yet".into()
        } else {
            format!(
                "receive-to-publish latency p50 {:.0} us, p99 {:.0} us, max {:.0} us",
                self.latency.quantile_s(0.5) * 1e6,
                self.latency.quantile_s(0.99) * 1e6,
                self.latency.max_s() * 1e6
            )
        }
    }

    fn diagnostics(&mut self, final_: bool) {
        let now = self.clock.mono();
        let period = now.saturating_sub(self.period_start).as_secs_f64();
        let rtf = if self.period_sim_ns > 0 && period > 0.0 {
            self.period_sim_ns as f64 * 1e-9 / period
        } else {
            f64::NAN
        };
        let ls = self.link.status();
        let what = format!(
            "{}; {}; {}",
            self.link.name(),
            self.counters(),
            self.latency_text()
        );
        let status = if final_ {
            format!(
                "stopped: {} samples in {:.1} s; {what}",
                self.received,
                now.saturating_sub(self.wall0).as_secs_f64()
            )
        } else if let Some(g) = &self.gap {
            format!(
                "gap: {} for {:.3} s; {what}",
                g.cause,
                now.saturating_sub(g.started).as_secs_f64()
            )
        } else if self.received == 0 {
            format!("waiting: no complete rig sample yet; {what}")
        } else if self.overruns > 0
            || self.dropped() > 0
            || ls.problems + ls.unknown_frames + ls.error_frames > 0
        {
            format!(
                "degraded: {} overruns, {} dropped; {what}",
                self.overruns,
                self.dropped()
            )
        } else {
            format!("ok: {what}")
        };
        let t = self.clock.wall_ns();
        let d = Diagnostics {
            header: Header::new(t, TWIN_FRAME_ID),
            steps: self.steps(),
            step_time_mean_s: self.step_times.mean_s(),
            step_time_max_s: self.step_times.max_s(),
            step_time_p99_s: self.step_times.quantile_s(0.99),
            overruns: self.overruns,
            samples_received: self.received,
            samples_dropped: self.dropped(),
            unknown_frames: ls.unknown_frames,
            error_frames: ls.error_frames,
            real_time_factor: rtf,
            status,
        };
        self.cx
            .taps
            .offer(DIAGNOSTICS_TOPIC, t, t, Tapped::Diagnostics(&d), final_);
        self.link.publish_diagnostics(&d, &mut self.cx);
        self.last_diagnostics = d;
        self.period_start = now;
        self.period_sim_ns = 0;
        self.last_diag = now;
    }

    fn summary(&self, stop_reason: String, drained: u64) -> LiveSummary {
        let sink_dropped = self.cx.taps.dropped();
        LiveSummary {
            bus: self.link.name(),
            stop_reason,
            wall_s: self.clock.mono().saturating_sub(self.wall0).as_secs_f64(),
            samples: self.received,
            samples_missing: self.link.status().lost,
            samples_rejected: self.rejected,
            answered: self.answered,
            drained_at_stop: drained,
            steps: self.steps(),
            resyncs: self.resyncs,
            overruns: self.overruns,
            late_samples: self.late,
            alarms_raised: self.alarms(),
            stop_sent_on_alarm: self.stop_sent,
            warnings_suppressed: self.cx.log.suppressed(),
            gaps: self.gaps.clone(),
            latency_s: Histogram::of(&self.latency),
            step_time_s: Histogram::of(&self.step_times),
            compute_per_sample_s: Histogram::of(&self.compute),
            period_s: self.period_s(),
            recording_dropped: sink_dropped.get("recording").copied().unwrap_or(0),
            sink_dropped,
            link: self.link.summary(),
        }
    }
}

/// The topics the loop offers its messages on (those of the recordings).
pub const SAMPLE_TOPIC: &str = recordings::msgs::topics::RIG_SAMPLE;
pub const PREDICTION_TOPIC: &str = recordings::msgs::topics::TWIN_PREDICTION;
pub const RESIDUAL_TOPIC: &str = recordings::msgs::topics::TWIN_RESIDUAL;
pub const DIAGNOSTICS_TOPIC: &str = recordings::msgs::topics::TWIN_DIAGNOSTICS;

impl LiveSummary {
    /// One line for stderr: the counters of the run.
    pub fn counters_text(&self) -> String {
        let mut s = format!(
            "{} samples ({} drained at stop), {} answered, {} rejected, {} missing on the bus, {} resyncs, {} gaps, {} overruns, {} late, {} alarms",
            self.samples,
            self.drained_at_stop,
            self.answered,
            self.samples_rejected,
            self.samples_missing,
            self.resyncs,
            self.gaps.len(),
            self.overruns,
            self.late_samples,
            self.alarms_raised
        );
        for (k, v) in &self.link {
            if let Extra::U64(n) = v {
                s += &format!(", {} {n}", k.replace('_', " "));
            }
        }
        s
    }
}
