//! `evdp live --bus ros2[:ID]` (the twin beside a rig on ROS 2 topics) and
//! `evdp rig emulate --bus ros2[:ID]` (the virtual rig publishing its samples in real time).
//!
//! Live: every RigSample received on `/evdp/rig/sample` goes through the same
//! [`Runner`] as `replay`, as soon as it arrives (the rig's samples pace the twin); the
//! prediction and residual are published at once, diagnostics once a second. With `--record`,
//! a recorder thread writes the received samples (log time = DDS receive time, publish time =
//! the sample's stamp), the predictions and residuals (log time = when they were published) and
//! the diagnostics; `params.toml` is attached. SIGINT/SIGTERM (or `--duration`): stop reading,
//! run every sample DDS had already delivered through the twin, publish final diagnostics,
//! tear the node down in order, finish the file, exit 0.
//!
//! Diagnostics (`evdp_msgs/msg/Diagnostics`): `steps` = twin steps taken; `step_time_*` =
//! wall time per twin step (a sample's compute time over the steps it took; mean, max and p99
//! over the run); `overruns` = samples whose steps took longer than the twin step size on
//! average, i.e. where the twin fell behind real time; `samples_dropped` = samples lost on
//! the bus (DDS sequence gaps) + samples the twin rejected (non-finite inputs, stamps going
//! back); `real_time_factor` = twin time advanced / wall time over the last period; `status`
//! starts with `ok`, `waiting`, `degraded` or `stopped` and carries the receive-to-publish
//! latency.
//!
//! A jump of the sample stamps by more than [`RESYNC_GAP_NS`] (a rig restarted, a new
//! protocol run) restarts the twin from that sample instead of integrating across the gap.

use crate::cli_live::LiveArgs;
use crate::cli_rig::{finish_threaded, open_recorder, run_info, EmulateArgs};
use crate::{bad_input, CliResult, Failure};
use recordings::msgs::{topics, Diagnostics, Header};
use recordings::writer::Recorder;
use recordings::ThreadedRecorder;
use rig_io::emulator::{protocol_duties, Emulator};
use rig_io::ros2::{now_ns, Received, RigCommand, RigNode, Ros2Options, TwinNode};
use rig_io::runner::{Runner, RunnerError, RunnerOptions};
use rig_io::stats::Durations;
use std::fs::File;
use std::io::BufWriter;
use std::time::{Duration, Instant};
use twin::params::ModelParams;

/// How long `rig emulate --bus ros2` waits for a first subscriber before starting the protocol.
pub const SUBSCRIBER_WAIT: Duration = Duration::from_secs(2);

/// A stamp jump (forward, or back) larger than this restarts the twin, ns.
pub const RESYNC_GAP_NS: u64 = 1_000_000_000;

// ------------------------------------------------------------------------------ recorder thread

type FileRecorder = ThreadedRecorder<BufWriter<File>>;

fn start_recorder(rec: Recorder<BufWriter<File>>) -> CliResult<FileRecorder> {
    ThreadedRecorder::start(rec, 1, LIVE_RECORD_QUEUE)
        .map_err(|e| Failure::from(anyhow::Error::from(e)))
}

/// Messages the live recorder queue holds before it drops (and counts) new ones: 20 s at
/// 1 kHz with sample, prediction and residual each.
pub const LIVE_RECORD_QUEUE: usize = 65_536;

/// Queue without blocking; an encoding failure (a bug) is counted like a drop.
fn record<M: recordings::RosMessage>(
    rec: &mut Option<FileRecorder>,
    topic: &str,
    l: u64,
    p: u64,
    m: &M,
) {
    if let Some(r) = rec.as_mut() {
        let _ = r.push(topic, l, p, m);
    }
}

fn ros2_failure(e: rig_io::ros2::Ros2Error) -> Failure {
    Failure::from(anyhow::Error::from(e))
}

// ------------------------------------------------------------------------------ live

/// Bookkeeping of a live run.
struct Live<'a> {
    mp: &'a ModelParams,
    opts: RunnerOptions,
    runner: Runner,
    rec: Option<FileRecorder>,
    sample_topic: String,
    domain_id: u16,
    /// twin steps of runners replaced by a resync
    steps_before: u64,
    last_stamp: Option<u64>,
    received: u64,
    answered: u64,
    rejected: u64,
    resyncs: u64,
    overruns: u64,
    reported: u32,
    step_times: Durations,
    latency: Durations,
    period_sim_ns: u64,
    period_start: Instant,
    last_diag: Instant,
    wall0: Instant,
}

impl<'a> Live<'a> {
    fn steps(&self) -> u64 {
        self.steps_before + self.runner.stats().steps
    }

    fn resync(&mut self) -> CliResult<()> {
        self.steps_before += self.runner.stats().steps;
        self.runner = Runner::new(self.mp, self.opts).map_err(bad_input)?;
        self.resyncs += 1;
        self.last_stamp = None;
        Ok(())
    }

    fn warn(&mut self, quiet: bool, msg: String) {
        if !quiet && self.reported < 10 {
            self.reported += 1;
            eprintln!(
                "live: {msg}{}",
                if self.reported == 10 {
                    " (further warnings suppressed)"
                } else {
                    ""
                }
            );
        }
    }

    fn handle(&mut self, node: &mut TwinNode, r: Received, quiet: bool) -> CliResult<()> {
        self.received += 1;
        let stamp = r.sample.header.stamp.to_nanos();
        record(
            &mut self.rec,
            &self.sample_topic,
            r.receive_time_ns,
            stamp,
            &r.sample,
        );
        if let Some(prev) = self.last_stamp {
            if stamp > prev + RESYNC_GAP_NS || stamp + RESYNC_GAP_NS < prev {
                self.warn(
                    quiet,
                    format!(
                        "sample stamps jumped by {:.3} s: twin restarted from this sample",
                        (stamp as f64 - prev as f64) * 1e-9
                    ),
                );
                self.resync()?;
            }
        }
        let steps0 = self.runner.stats().steps;
        let t0 = Instant::now();
        let out = self.runner.on_sample(&r.sample);
        let compute = t0.elapsed().as_secs_f64();
        let (pred, res) = match out {
            Ok(x) => x,
            Err(e) => {
                self.rejected += 1;
                let model_failed = matches!(e, RunnerError::Model(_));
                self.warn(quiet, format!("sample rejected: {e}"));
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
        if steps > 0 {
            self.step_times.add(compute / steps as f64);
        }
        if compute > advanced as f64 * 1e-9 {
            self.overruns += 1;
        }
        let (pred_copy, res_copy) = if self.rec.is_some() {
            (Some(pred.clone()), Some(res.clone()))
        } else {
            (None, None)
        };
        node.publish_prediction(pred);
        node.publish_residual(res);
        let t_pub = now_ns();
        self.answered += 1;
        self.latency
            .add(t_pub.saturating_sub(r.receive_time_ns) as f64 * 1e-9);
        if let (Some(p), Some(q)) = (pred_copy, res_copy) {
            record(&mut self.rec, topics::TWIN_PREDICTION, t_pub, stamp, &p);
            record(&mut self.rec, topics::TWIN_RESIDUAL, t_pub, stamp, &q);
        }
        Ok(())
    }

    fn dropped(&self, node: &TwinNode) -> u64 {
        node.samples_lost() + self.rejected
    }

    fn diagnostics(&mut self, node: &mut TwinNode, final_: bool) {
        let now = Instant::now();
        let period = now.duration_since(self.period_start).as_secs_f64();
        let rtf = if self.period_sim_ns > 0 && period > 0.0 {
            self.period_sim_ns as f64 * 1e-9 / period
        } else {
            f64::NAN
        };
        let lat = if self.latency.count() > 0 {
            format!(
                "latency p50 {:.3} ms, p99 {:.3} ms",
                self.latency.quantile_s(0.5) * 1e3,
                self.latency.quantile_s(0.99) * 1e3
            )
        } else {
            "no samples yet".into()
        };
        let dropped = self.dropped(node);
        let what = format!(
            "ros2 domain {}, {} rig publisher(s), {lat}",
            self.domain_id,
            node.sample_publishers()
        );
        let status = if final_ {
            format!(
                "stopped: {} samples in {:.1} s; {what}",
                self.received,
                self.wall0.elapsed().as_secs_f64()
            )
        } else if self.received == 0 {
            format!("waiting: {what}")
        } else if self.overruns > 0
            || dropped > 0
            || node.read_errors() > 0
            || node.publish_errors() > 0
        {
            format!(
                "degraded: {} overruns, {dropped} dropped, {} unreadable, {} publish errors, {} resyncs; {what}",
                self.overruns,
                node.read_errors(),
                node.publish_errors(),
                self.resyncs
            )
        } else {
            format!("ok: {what}")
        };
        let t = now_ns();
        let d = Diagnostics {
            header: Header::new(t, rig_io::runner::TWIN_FRAME_ID),
            steps: self.steps(),
            step_time_mean_s: self.step_times.mean_s(),
            step_time_max_s: self.step_times.max_s(),
            step_time_p99_s: self.step_times.quantile_s(0.99),
            overruns: self.overruns,
            samples_received: self.received,
            samples_dropped: dropped,
            unknown_frames: 0,
            error_frames: 0,
            real_time_factor: rtf,
            status,
        };
        record(&mut self.rec, topics::TWIN_DIAGNOSTICS, t, t, &d);
        node.publish_diagnostics(d);
        self.period_start = now;
        self.period_sim_ns = 0;
        self.last_diag = now;
    }
}

/// `evdp live --bus ros2[:ID]`.
pub fn live(a: &LiveArgs, domain_id: u16) -> CliResult<()> {
    // --duration is checked by cli_live::cmd_live
    let (cfg, mp) = a.model.params()?;
    let opts = RunnerOptions {
        follow: a.follow.options()?,
        ..RunnerOptions::default()
    };
    let runner = Runner::new(&mp, opts).map_err(bad_input)?;
    let bus = format!("ros2:{domain_id}");
    let info = run_info(
        &cfg,
        &mp,
        false,
        &[
            ("source", format!("evdp live --bus {bus}")),
            ("bus", bus.clone()),
        ],
    )?;
    let rec = match &a.record {
        Some(p) => Some(start_recorder(open_recorder(p, &info, false)?)?),
        None => None,
    };
    let ros = Ros2Options::new(domain_id);
    let mut node = TwinNode::start(&ros).map_err(ros2_failure)?;
    let stop = node.stop_signal();
    if !a.quiet {
        let t = node.topics();
        eprintln!(
            "live: twin on ROS 2 domain {domain_id}: {} -> {}, {}, {}{} (SIGINT/SIGTERM to stop)",
            t.rig_sample,
            t.twin_prediction,
            t.twin_residual,
            t.twin_diagnostics,
            a.record
                .as_ref()
                .map_or(String::new(), |p| format!("; recording to {}", p.display()))
        );
    }
    let now = Instant::now();
    let mut st = Live {
        mp: &mp,
        opts,
        runner,
        rec,
        sample_topic: ros.topics.rig_sample.clone(),
        domain_id,
        steps_before: 0,
        last_stamp: None,
        received: 0,
        answered: 0,
        rejected: 0,
        resyncs: 0,
        overruns: 0,
        reported: 0,
        step_times: Durations::default(),
        latency: Durations::default(),
        period_sim_ns: 0,
        period_start: now,
        last_diag: now,
        wall0: now,
    };
    let end = a.duration.map(|d| now + Duration::from_secs_f64(d));
    let mut result = Ok(());
    while !stop.is_set() && end.is_none_or(|t| Instant::now() < t) {
        if let Some(r) = node.recv(Duration::from_millis(100)) {
            if let Err(e) = st.handle(&mut node, r, a.quiet) {
                result = Err(e);
                break;
            }
        }
        if st.last_diag.elapsed() >= Duration::from_secs(1) {
            st.diagnostics(&mut node, false);
        }
    }
    // stop reading; everything DDS already delivered still goes through the twin
    let mut drained = 0u64;
    while result.is_ok() {
        let Some(r) = node.try_recv() else { break };
        drained += 1;
        if let Err(e) = st.handle(&mut node, r, a.quiet) {
            result = Err(e);
        }
    }
    st.diagnostics(&mut node, true);
    let (lost, unreadable, pub_err) = (
        node.samples_lost(),
        node.read_errors(),
        node.publish_errors(),
    );
    node.shutdown();
    let fin = match (st.rec.take(), &a.record) {
        (Some(r), Some(p)) => finish_threaded(r, p, a.quiet),
        _ => Ok(()),
    };
    if !a.quiet {
        eprintln!(
            "live: {} samples received ({drained} drained at stop), {} answered, {} rejected, {lost} lost on the bus, {unreadable} unreadable, {pub_err} publish errors, {} resyncs",
            st.received, st.answered, st.rejected, st.resyncs
        );
        if st.step_times.count() > 0 {
            eprintln!(
                "live: twin step {:.2} us mean, {:.2} us p99, {:.2} us max (step size {:.2} us); {} overruns; receive-to-publish latency p50 {:.3} ms, p99 {:.3} ms, max {:.3} ms",
                st.step_times.mean_s() * 1e6,
                st.step_times.quantile_s(0.99) * 1e6,
                st.step_times.max_s() * 1e6,
                st.runner.dt() * 1e6,
                st.overruns,
                st.latency.quantile_s(0.5) * 1e3,
                st.latency.quantile_s(0.99) * 1e3,
                st.latency.max_s() * 1e3
            );
        }
    }
    result?;
    fin
}

// ------------------------------------------------------------------------------ emulate

/// `evdp rig emulate --bus ros2[:ID]`: the emulator's samples published in real time, from the
/// moment a subscriber matched (at most [`SUBSCRIBER_WAIT`] later). Stamps are wall-clock times
/// (the emulated clock starts then, unless `--epoch-ns` is given). Commands on
/// `/evdp/rig/command` (`std_msgs/msg/String`): `start PROTOCOL` restarts the run with that
/// protocol from now, `stop` ends it.
pub fn emulate(a: &EmulateArgs, domain_id: u16) -> CliResult<()> {
    let crate::cli_rig::EmulationSetup {
        cfg,
        mp,
        truth,
        truth_params,
        duties,
        what,
    } = crate::cli_rig::prepare_emulation(a)?;
    let mut what = what;
    let mut epoch = a.epoch_ns.unwrap_or_else(now_ns);
    let mut em = Emulator::for_truth(&truth, &truth_params, duties, epoch).map_err(bad_input)?;
    let limit = |em: &Emulator| {
        a.duration
            .map_or(em.duration_s(), |d| d.min(em.duration_s()))
    };
    let mut total = limit(&em);
    let bus = format!("ros2:{domain_id}");
    let info = run_info(
        &cfg,
        &mp,
        true,
        &[
            (
                "source",
                "evdp rig emulate (synthetic data, not a real rig)".into(),
            ),
            ("protocol", what.clone()),
            ("truth", truth.description.clone()),
            ("bus", bus.clone()),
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
            .map_err(|e| Failure::from(anyhow::Error::from(e)))?;
            Some(start_recorder(r)?)
        }
        None => None,
    };
    let ros = Ros2Options::new(domain_id);
    let mut node = RigNode::start(&ros).map_err(ros2_failure)?;
    let stop = node.stop_signal();
    if !a.quiet {
        eprintln!(
            "emulate: rig on ROS 2 domain {domain_id}: `{what}` ({total:.1} s) -> {} in real time; commands on {} (SIGINT/SIGTERM to stop) [synthetic]",
            ros.topics.rig_sample, ros.topics.rig_command
        );
    }
    // the protocol starts once a subscriber matched (a twin started at the same time then sees
    // its beginning), or after SUBSCRIBER_WAIT without one
    let t_wait = Instant::now();
    while node.sample_subscribers() == 0 && t_wait.elapsed() < SUBSCRIBER_WAIT {
        if node.sleep(Duration::from_millis(10)) {
            break;
        }
    }
    if !a.quiet && node.sample_subscribers() == 0 {
        eprintln!(
            "emulate: no subscriber after {:.1} s; starting anyway",
            SUBSCRIBER_WAIT.as_secs_f64()
        );
    }
    if a.epoch_ns.is_none() {
        epoch = now_ns();
        em = Emulator::for_truth(&truth, &truth_params, em.duties().to_vec(), epoch)
            .map_err(bad_input)?;
    }
    let mut wall0 = Instant::now();
    let (mut sent, mut late, mut runs) = (0u64, 0u64, 1u32);
    let mut result: CliResult<()> = Ok(());
    let mut k = 0u64;
    'run: loop {
        k += 1;
        if k.is_multiple_of(20) {
            while let Some(cmd) = node.try_command() {
                match cmd {
                    RigCommand::Stop => {
                        if !a.quiet {
                            eprintln!("emulate: `stop` received");
                        }
                        break 'run;
                    }
                    RigCommand::Start(p) => match protocol_duties(&p)
                        .map_err(|e| e.to_string())
                        .and_then(|d| {
                            let e0 = now_ns();
                            Emulator::for_truth(&truth, &truth_params, d, e0)
                                .map(|em| (em, e0))
                                .map_err(|e| e.to_string())
                        }) {
                        Ok((new_em, e0)) => {
                            em = new_em;
                            epoch = e0;
                            wall0 = Instant::now();
                            total = limit(&em);
                            what = p;
                            runs += 1;
                            if !a.quiet {
                                eprintln!("emulate: `start {what}` received: running it from now ({total:.1} s)");
                            }
                        }
                        Err(e) => {
                            if !a.quiet {
                                eprintln!("emulate: command `start {p}` ignored: {e}");
                            }
                        }
                    },
                    RigCommand::Unknown(t) => {
                        if !a.quiet {
                            eprintln!(
                                "emulate: command `{t}` ignored (known: `start PROTOCOL`, `stop`)"
                            );
                        }
                    }
                }
            }
        }
        let e = match em.next_sample() {
            Ok(Some(e)) => e,
            Ok(None) => break,
            Err(e) => {
                result = Err(Failure::from(anyhow::Error::from(e)));
                break;
            }
        };
        if em.time_s() > total + 1e-9 {
            break;
        }
        let due = wall0 + Duration::from_nanos(e.log_time_ns.saturating_sub(epoch));
        let now = Instant::now();
        if due > now {
            if node.sleep(due - now) {
                break;
            }
        } else if now - due > Duration::from_millis(5) {
            late += 1;
        }
        if stop.is_set() {
            break;
        }
        let stamp = e.sample.header.stamp.to_nanos();
        record(&mut rec, &ros.topics.rig_sample, now_ns(), stamp, &e.sample);
        node.publish_sample(e.sample);
        sent += 1;
    }
    let (subs, pub_err) = (node.sample_subscribers(), node.publish_errors());
    node.shutdown();
    let fin = match (rec, &a.record) {
        (Some(r), Some(p)) => finish_threaded(r, p, a.quiet),
        _ => Ok(()),
    };
    if !a.quiet {
        let (_, dropped) = em.counts();
        eprintln!(
            "emulate: published {sent} samples of {runs} run(s), last `{what}` at {:.1} s ({dropped} dropped by the sensor model, {late} sent over 5 ms late, {pub_err} publish errors; {subs} subscriber(s) at the end) [synthetic]",
            em.time_s().min(total)
        );
    }
    result?;
    fin
}
