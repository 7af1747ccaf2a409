//! `evdp rig emulate` (offline bus `none`; the buses: `emulate_bus`) and `evdp replay`.

use crate::{bad_input, CliResult, Failure, ModelSource};
use anyhow::{anyhow, Context};
use clap::Args;
use recordings::msgs::{topics, Diagnostics, Header, RigSample};
use recordings::reader::{inspect, ReadOptions, Reader};
use rig_io::emulator::{protocol_duties, Emulator, Truth, DEFAULT_EPOCH_NS};
use rig_io::runner::{Resampler, Runner, RunnerOptions};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};
use twin::params::{self, Config, ModelParams};

// re-exported for cli_calib
pub use crate::run_record::{finish_recorder, open_recorder, run_info};

// ------------------------------------------------------------------------------ rig emulate

#[derive(Args, Debug)]
pub struct EmulateArgs {
    #[command(flatten)]
    pub model: ModelSource,
    /// Bus to drive: `none` (offline, as fast as possible), `can:IFACE`, `ros2[:DOMAIN_ID]`.
    #[arg(long, default_value = "none", value_parser = crate::bus_arg::parse_bus)]
    pub bus: crate::bus_arg::BusArg,
    /// Test protocol (seed Step 4.2): flow-angle, flow-pressure, frequency-sweep, or all.
    #[arg(long, default_value = "all")]
    pub protocol: String,
    /// Run this duty cycle (built-in name or TOML file) instead of a protocol.
    #[arg(long)]
    pub duty: Option<String>,
    /// TOML describing the "true" plant (`[scale]`, `[set]`, `[sensors]`); default: leakage
    /// +30 %, friction -20 %, Kt -10 %, rotor inertia +25 %, typical rig sensors. Use
    /// `--truth nominal` for a plant equal to the generated parameters.
    #[arg(long)]
    pub truth: Option<String>,
    /// Plant variant: structure the virtual rig has and the twin lacks (`default`: none;
    /// `bench`: bench oil controller at 40 degC; `issue13`: bench + displacement gain +1.5 %,
    /// angle offset 0.15 deg, turbulent leakage, 30 ms flow-meter lag; `prototype`: issue13 +
    /// piston ripple with pre-compression, Coulomb/Stribeck friction, backlash and compliance,
    /// 200 Hz pressure transducers, 1 ms transport delay). Recorded in truth.toml. Default: the
    /// truth file's `[variant]`, else `default`.
    #[arg(long, value_name = "NAME")]
    pub variant: Option<String>,
    /// Inject a fault (repeatable): KIND:MAGNITUDE@START_S[+RAMP_S], times in s of emulated
    /// time, a step or (with +RAMP_S) a linear ramp. KIND: pump.leakage, pump.friction,
    /// motor.kt (MAGNITUDE a relative change in %, e.g. +60%); sensor.<field>.bias (an offset
    /// in SI: rad, m^3/s, Pa), sensor.<field>.drift (SI per second), sensor.<field>.stuck (no
    /// magnitude: sensor.swash_angle.stuck@90) with <field> swash_angle, flow_a, flow_b,
    /// pressure_a, pressure_b. E.g. `pump.leakage:+60%@120+300`, `sensor.flow_a.bias:+2e-5@60`.
    /// Listed in truth.toml.
    #[arg(long = "fault", value_name = "SPEC")]
    pub faults: Vec<String>,
    /// Record the emulated rig's samples to this MCAP file.
    #[arg(long)]
    pub record: Option<PathBuf>,
    /// Override the sensor noise seed.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Override the rig's sampling rate, Hz (default 1000, or the truth file's).
    #[arg(long)]
    pub rate_hz: Option<f64>,
    /// Stop after this much emulated time, s.
    #[arg(long)]
    pub duration: Option<f64>,
    /// Epoch of the emulated clock, ns since 1970 (default 2026-01-01T00:00:00Z, so files are
    /// reproducible).
    #[arg(long)]
    pub epoch_ns: Option<u64>,
    /// With `--bus none`: pacing, a factor of real time (1 = real time, from 0.001 to
    /// 1000000) or `max` (as fast as possible, the default). The other buses run in real time.
    #[arg(long)]
    pub speed: Option<String>,
    /// With `--bus none`: the emulated rig samples live in Foxglove.
    #[command(flatten)]
    pub foxglove: crate::cli_foxglove::FoxgloveArgs,
    #[arg(long)]
    pub quiet: bool,
}

/// Slowest and fastest pacing `--speed` accepts (factors of real time).
pub const SPEED_RANGE: (f64, f64) = (1e-3, 1e6);

/// A `--speed` value: `max` (`None`) or a factor of real time within [`SPEED_RANGE`].
pub fn parse_speed(s: &str) -> CliResult<Option<f64>> {
    let (lo, hi) = SPEED_RANGE;
    match s {
        "max" => Ok(None),
        s => match s.parse::<f64>() {
            Ok(x) if x.is_finite() && (lo..=hi).contains(&x) => Ok(Some(x)),
            _ => Err(bad_input(anyhow!(
                "--speed {s}: expected a factor of real time from {lo} to {hi} (e.g. 1, 10) or `max`"
            ))),
        },
    }
}

/// Sleeps until `log_ns` (since the first message) is due at `speed` times real time.
fn pace(speed: f64, log_ns: u64, wall0: Instant) {
    let due = Duration::try_from_secs_f64(log_ns as f64 * 1e-9 / speed).unwrap_or(Duration::MAX);
    let el = wall0.elapsed();
    if due > el {
        // at most a second at a time, so a stop request is seen within a second
        std::thread::sleep((due - el).min(Duration::from_secs(1)));
    }
}

/// Load the truth for `emulate`.
pub fn load_truth(arg: Option<&str>) -> CliResult<(Truth, String)> {
    match arg {
        None => Ok((Truth::default(), "default".into())),
        Some("nominal") => Ok((Truth::nominal(), "nominal".into())),
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("cannot read truth file {path}"))
                .map_err(bad_input)?;
            Ok((
                Truth::from_toml_str(&text, path).map_err(bad_input)?,
                path.to_string(),
            ))
        }
    }
}

/// What every `rig emulate` bus needs: the generated model, the truth and the duties.
pub struct EmulationSetup {
    pub cfg: Config,
    pub mp: ModelParams,
    pub truth: Truth,
    pub truth_params: ModelParams,
    pub duties: Vec<twin::duty::DutyCycle>,
    /// The protocol or duty name.
    pub what: String,
}

/// Parse and check the emulator's arguments (shared by every bus).
pub fn prepare_emulation(a: &EmulateArgs) -> CliResult<EmulationSetup> {
    let (cfg, mp) = a.model.params()?;
    let (mut truth, truth_origin) = load_truth(a.truth.as_deref())?;
    if let Some(s) = a.seed {
        truth.sensors.seed = s;
    }
    if let Some(r) = a.rate_hz {
        if !(r.is_finite() && (1.0..=10_000.0).contains(&r)) {
            return Err(bad_input(anyhow!(
                "--rate-hz {r}: expected from 1 to 10000 Hz (the twin steps at 10 kHz)"
            )));
        }
        truth.sensors.rate_hz = r;
    }
    if let Some(d) = a.duration {
        let max = twin::duty::MAX_DURATION_S;
        if !(d.is_finite() && d > 0.0 && d <= max) {
            return Err(bad_input(anyhow!(
                "--duration {d} s: expected > 0 s and at most {max} s"
            )));
        }
    }
    if let Some(v) = &a.variant {
        truth.variant = rig_io::variant::Variant::named(v).map_err(bad_input)?;
    }
    for f in &a.faults {
        truth.faults.push(
            rig_io::faults::FaultSpec::parse(f)
                .map_err(|e| bad_input(anyhow!("--fault {f}: {e}")))?,
        );
    }
    if a.speed.is_some() && a.bus != crate::bus_arg::BusArg::None {
        return Err(bad_input(anyhow!(
            "--speed applies to --bus none only (--bus {} runs in real time)",
            a.bus
        )));
    }
    let truth_params = truth.apply(&mp, &truth_origin).map_err(bad_input)?;
    let duties = match &a.duty {
        Some(d) => vec![crate::cli_sim::load_duty(d)?],
        None => protocol_duties(&a.protocol).map_err(bad_input)?,
    };
    let what = a.duty.clone().unwrap_or_else(|| a.protocol.clone());
    if let Some(epoch) = a.epoch_ns {
        // the stamps of the whole run (and a day of margin for repeated bus protocols) must
        // fit in 64 bits of ns: refused, not saturated or wrapped
        let run_s: f64 = duties.iter().map(|d| d.duration_s()).sum::<f64>() + 86_400.0;
        let max = u64::MAX - (run_s * 1e9).ceil().min(u64::MAX as f64) as u64;
        if epoch > max {
            return Err(bad_input(anyhow!(
                "--epoch-ns {epoch} ns: expected at most {max} ns (the stamps of a {run_s} s run must fit in 64 bits)"
            )));
        }
    }
    Ok(EmulationSetup {
        cfg,
        mp,
        truth,
        truth_params,
        duties,
        what,
    })
}

/// The files `rig emulate` reads (configuration, truth, duty).
pub fn emulate_inputs(a: &EmulateArgs) -> Vec<&Path> {
    let mut v = crate::cli_output::model_inputs(&a.model);
    v.extend(a.truth.as_deref().map(Path::new).filter(|p| p.is_file()));
    v.extend(a.duty.as_deref().and_then(crate::cli_output::duty_input));
    v
}

/// What `replay_through` hands on for each answered sample: the recorded message, its payload
/// (when kept), the prediction, the residual and the fault decisions made at that sample.
pub type ReplaySink<'a> = dyn FnMut(
        &Recorded,
        Option<Vec<u8>>,
        &recordings::msgs::TwinPrediction,
        &recordings::msgs::Residual,
        &[rig_io::faults::FaultDecision],
    ) -> CliResult<()>
    + 'a;

/// A recorded message and, when kept, its payload bytes.
type RecordedPayload = (Recorded, Option<Vec<u8>>);

pub fn cmd_emulate(a: &EmulateArgs) -> CliResult<()> {
    crate::cli_output::refuse_inputs(&[("--record", a.record.as_deref())], &emulate_inputs(a))?;
    let fox_opts = crate::cli_foxglove::check(&a.foxglove)?;
    let EmulationSetup {
        cfg,
        mp,
        truth,
        truth_params,
        duties,
        what,
    } = prepare_emulation(a)?;
    let mut em = Emulator::for_truth(
        &truth,
        &truth_params,
        duties,
        a.epoch_ns.unwrap_or(DEFAULT_EPOCH_NS),
    )
    .map_err(bad_input)?;
    let total = a
        .duration
        .map_or(em.duration_s(), |d| d.min(em.duration_s()));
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
            ("bus", "none".into()),
        ],
    )?;
    let mut rec = match &a.record {
        Some(p) => {
            let mut r = open_recorder(p, &info, true)?;
            r.attach(
                "truth.toml",
                "application/toml",
                truth.to_toml_string().as_bytes(),
            )
            .map_err(|e| Failure::from(anyhow::Error::from(e)))?;
            Some(r)
        }
        None => None,
    };
    let speed = parse_speed(a.speed.as_deref().unwrap_or("max"))?;
    // SIGINT/SIGTERM stop the run; the recording is finished and the counts printed (exit 0)
    let signals = rig_io::signals::SignalWatch::start()
        .map_err(|e| Failure::from(anyhow!("cannot handle signals: {e}")))?;
    let stop = signals.stop_signal();
    let fox = crate::cli_foxglove::start(
        &a.foxglove,
        fox_opts,
        &[rig_io::foxglove::ChannelSpec::of::<RigSample>(
            topics::RIG_SAMPLE,
        )],
        &|| stop.is_set(),
    )?;
    let pb = crate::cli_sim::progress_bar(total, a.quiet, &format!("emulate {what}"));
    let mut n = 0u64;
    let wall0 = Instant::now();
    while let Some(e) = em
        .next_sample()
        .map_err(|e| Failure::from(anyhow::Error::from(e)))?
    {
        if em.time_s() > total + 1e-9 || stop.is_set() {
            break;
        }
        if let Some(x) = speed {
            pace(x, (em.time_s() * 1e9) as u64, wall0);
        }
        if let Some(f) = &fox {
            f.publish_message(topics::RIG_SAMPLE, e.log_time_ns, &e.sample);
        }
        if let Some(r) = rec.as_mut() {
            r.write(
                topics::RIG_SAMPLE,
                e.log_time_ns,
                e.sample.header.stamp.to_nanos(),
                &e.sample,
            )
            .map_err(|e| Failure::from(anyhow::Error::from(e)))?;
        }
        n += 1;
        if n.is_multiple_of(1000) {
            pb.set_position((em.time_s() * 1000.0) as u64);
        }
    }
    pb.finish_and_clear();
    crate::cli_foxglove::finish(fox, a.quiet);
    let stopped_by = signals.received();
    signals.finish();
    let (produced, dropped) = em.counts();
    if !a.quiet {
        eprintln!(
            "emulated {:.1} s of `{what}`: {produced} samples ({dropped} dropped) [synthetic]{}",
            em.time_s().min(total),
            stopped_by.map_or(String::new(), |r| format!("; stopped by {r}"))
        );
    }
    if let (Some(r), Some(p)) = (rec, &a.record) {
        finish_recorder(r, p, a.quiet)?;
    }
    Ok(())
}

// ------------------------------------------------------------------------------ replay

#[derive(Args, Debug)]
pub struct ReplayArgs {
    /// Recording with RigSample messages on /evdp/rig/sample.
    pub input: PathBuf,
    /// Model: default from the recording's `params.toml` attachment; these override it.
    #[command(flatten)]
    pub model: ModelSource,
    /// Replay speed: a factor of real time (1 = real time) or `max` (as fast as possible).
    #[arg(long, default_value = "max")]
    pub speed: String,
    /// Write the rig samples, the twin's predictions, residuals and diagnostics here.
    #[arg(long)]
    pub record: Option<PathBuf>,
    /// Topic of the rig samples.
    #[arg(long, default_value = topics::RIG_SAMPLE)]
    pub topic: String,
    /// Write the replay's summary (sample count, residual RMS and max per signal, `damage`:
    /// what was damaged or lost in the input) as JSON.
    #[arg(long)]
    pub summary: Option<PathBuf>,
    /// Replay from this time on: s after the first RigSample message of --topic (log time).
    #[arg(long)]
    pub start: Option<f64>,
    /// Replay up to this time (inclusive): s after the first RigSample message of --topic.
    #[arg(long)]
    pub end: Option<f64>,
    /// Include wall-clock step timing in the diagnostics channel (output is then not
    /// byte-reproducible).
    #[arg(long)]
    pub timing: bool,
    #[command(flatten)]
    pub follow: crate::cli_follow::FollowArgs,
    /// The rig samples, predictions, residuals and diagnostics live in Foxglove.
    #[command(flatten)]
    pub foxglove: crate::cli_foxglove::FoxgloveArgs,
    #[command(flatten)]
    pub faults: FaultArgs,
    #[arg(long)]
    pub quiet: bool,
}

/// The fault detector's options (`replay`; issue 15).
#[derive(Args, Debug, Clone)]
pub struct FaultArgs {
    /// Configured false-alarm rate of the fault detector, all its tests together, per hour of
    /// operation (0 < rate <= 3600; default 0.01, one false alarm in 100 h): the CUSUM
    /// thresholds are derived from it and from the healthy warm-up's statistics.
    #[arg(long, value_name = "PER_HOUR", default_value_t = 0.01)]
    pub false_alarm_per_hour: f64,
    /// Healthy warm-up of the fault detector, s from the first sample (at least 10 s; default
    /// 90 s: two cycles of the flow-pressure protocol): baseline, noise and thresholds. No
    /// decision before its end.
    #[arg(long, value_name = "S", default_value_t = 90.0)]
    pub fault_warmup: f64,
}

impl FaultArgs {
    /// The detector configuration (exit 2 naming the option, the value and its unit).
    pub fn config(&self) -> CliResult<rig_io::faults::DetectorConfig> {
        let c = rig_io::faults::DetectorConfig {
            false_alarm_per_hour: self.false_alarm_per_hour,
            warmup_s: self.fault_warmup,
            ..Default::default()
        };
        c.validate().map_err(|e| {
            bad_input(anyhow!(
                "--false-alarm-per-hour {} /h, --fault-warmup {} s: {e}",
                self.false_alarm_per_hour,
                self.fault_warmup
            ))
        })?;
        Ok(c)
    }
}

/// The model of a recording: `--preset`/`--config` when given, else its `params.toml`.
pub fn model_of_recording(
    input: &Path,
    model: &ModelSource,
) -> CliResult<(Config, ModelParams, bool)> {
    let info = inspect(input, ReadOptions::default()).map_err(bad_input)?;
    let synthetic = info
        .metadata
        .iter()
        .find(|m| m.name == "evdp")
        .and_then(|m| m.entries.get("synthetic"))
        .is_some_and(|v| v == "true");
    if model.preset.is_some() || model.config.is_some() {
        let (c, p) = model.params()?;
        return Ok((c, p, synthetic));
    }
    let att = info.attachments.iter().find(|a| a.name == "params.toml").ok_or_else(|| {
        bad_input(anyhow!(
            "{}: no params.toml attachment (a recording made by another tool): give --preset or --config",
            input.display()
        ))
    })?;
    let text = String::from_utf8(att.data.clone()).map_err(|_| {
        bad_input(anyhow!(
            "{}: params.toml attachment is not UTF-8",
            input.display()
        ))
    })?;
    let (cfg, mp) = model_of_params_toml(&text, input)?;
    Ok((cfg, mp, synthetic))
}

/// The configuration and generated parameters of a recording's `params.toml` attachment
/// (`text`), errors naming the recording `origin`.
pub fn model_of_params_toml(text: &str, origin: &Path) -> CliResult<(Config, ModelParams)> {
    let cfg = Config::from_toml_str(
        text,
        &format!("{} (params.toml attachment)", origin.display()),
    )
    .map_err(bad_input)?;
    let mp = params::estimate(&cfg).map_err(bad_input)?;
    Ok((cfg, mp))
}

/// Per-signal residual statistics of a replay.
#[derive(Debug, Default, Clone, serde::Serialize)]
pub struct ResidualStats {
    pub samples: u64,
    pub rms: BTreeMap<String, f64>,
    pub max_abs: BTreeMap<String, f64>,
    pub alarms_raised: u32,
    /// What was damaged or lost in the input (empty: nothing); exit code 3 when not empty.
    pub damage: Vec<recordings::DamageEntry>,
    /// The signal that stopped the replay early (`SIGINT`, `SIGTERM`); absent when it ran to
    /// the end.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub stopped_by: Option<String>,
    /// The `--foxglove` server's counters (absent without it).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub foxglove: Option<rig_io::foxglove::FoxgloveStats>,
    /// Faults detected and isolated (CONTRACT 5), the parameters tracked online and how the
    /// detector decided (absent: no detector ran).
    #[serde(flatten, skip_serializing_if = "Option::is_none")]
    pub fault_detection: Option<rig_io::faults::FaultSummary>,
}

/// `evdp replay` resamples recordings slower than this (Hz) before the runner, as the
/// calibration does.
pub const RESAMPLE_MIN_RATE_HZ: f64 = 1000.0;

/// Times of one recorded RigSample message, ns (what the sinks need of it besides its payload).
#[derive(Debug, Clone, Copy)]
pub struct Recorded {
    pub log_time: u64,
    pub publish_time: u64,
}

/// Replay `input` through a runner on `mp`, calling `sink` for every recorded (sample,
/// prediction, residual). Used by `evdp replay`; `calibrate`, `report` and `demo` replay
/// loaded recordings through `calibration::data::replay_resampled_with`, with the same
/// [`Resampler`].
// the replay's settings are each independent and named at the call sites; a struct would only
// rename them
#[allow(clippy::too_many_arguments)]
pub fn replay_through(
    input: &Path,
    topic: &str,
    mp: &ModelParams,
    opts: RunnerOptions,
    speed: Option<f64>,
    stop: &rig_io::signals::StopSignal,
    quiet: bool,
    keep_payloads: bool,
    range_ns: Option<(u64, u64)>,
    detector: Option<rig_io::faults::DetectorConfig>,
    sink: &mut ReplaySink<'_>,
) -> CliResult<ResidualStats> {
    let mut read_options = ReadOptions::default().topics([topic.to_string()]);
    if let Some((a, b)) = range_ns {
        read_options = read_options.time_range(a, b);
    }
    let reader = Reader::open(input, read_options).map_err(bad_input)?;
    let size = std::fs::metadata(input).map(|m| m.len()).unwrap_or(1);
    let mut runner = Runner::new(mp, opts).map_err(bad_input)?;
    if let Some(c) = detector {
        runner.set_fault_detector(
            rig_io::faults::FaultDetector::new(c).map_err(|e| bad_input(anyhow!("{e}")))?,
        );
    }
    let pb = if quiet {
        indicatif::ProgressBar::hidden()
    } else {
        indicatif::ProgressBar::new(size)
    };
    pb.set_style(
        indicatif::ProgressStyle::with_template(
            "replay [{bar:40}] {percent:>3}% {bytes}/{total_bytes}, eta {eta}",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    let mut stats = ResidualStats::default();
    let mut sums = [0.0f64; 8];
    let mut maxs = [0.0f64; 8];
    let mut counts = [0u64; 8];
    let wall0 = Instant::now();
    let mut first_log: Option<u64> = None;
    let mut idx = 0u64;
    let bytes = std::sync::atomic::AtomicU64::new(0);
    // reading and decoding run on a second thread (bounded queue: memory stays bounded), the
    // runner and the sinks on this one; order is preserved, so the output is deterministic.
    // The recorded message itself is dropped on the reader thread unless the sink wants its
    // payload (`keep_payloads`): the twin's thread then frees nothing the reader allocated.
    type Item = recordings::Result<(Recorded, Option<Vec<u8>>, RigSample)>;
    let (tx, rx) = std::sync::mpsc::sync_channel::<Vec<Item>>(16);
    let damaged = std::thread::scope(|scope| -> CliResult<recordings::DamageLog> {
        let bytes = &bytes;
        let handle = scope.spawn(move || {
            let mut reader = reader;
            let mut batch: Vec<Item> = Vec::with_capacity(256);
            let mut log = recordings::DamageLog::new(input.display().to_string());
            // fields the recorded schema lacks are NaN by design, not damage
            let mut missing: Option<Vec<String>> = None;
            while let Some(item) = reader.next_message() {
                // a payload that does not decode, or a sample outside the physical limits,
                // is damage: counted, reported and dropped (a schema that cannot be followed
                // stops the replay with its error)
                let item = match item {
                    Err(e) => Err(e),
                    Ok(m) => match m.decode::<RigSample>() {
                        Err(recordings::Error::Decode { source, .. }) => {
                            log.undecodable(m.log_time, &source.to_string());
                            continue;
                        }
                        Err(e) => Err(e),
                        Ok(mut s) => {
                            let missing = missing.get_or_insert_with(|| {
                                m.schema_report::<RigSample>()
                                    .ok()
                                    .flatten()
                                    .map(|r| r.missing)
                                    .unwrap_or_default()
                            });
                            if let Some(why) = s.implausible(&|f| missing.iter().any(|x| x == f)) {
                                log.implausible(m.log_time, &why);
                                continue;
                            }
                            // the twin answers with its own frame_id: free the rig's here, on
                            // the thread that allocated it (a free on the twin's thread cost
                            // it 1.5 % of its instructions)
                            drop(std::mem::take(&mut s.header.frame_id));
                            let meta = Recorded {
                                log_time: m.log_time,
                                publish_time: m.publish_time,
                            };
                            Ok((meta, keep_payloads.then_some(m.data), s))
                        }
                    },
                };
                let stop = item.is_err();
                batch.push(item);
                if batch.len() == 256 || stop {
                    bytes.store(reader.bytes_read(), std::sync::atomic::Ordering::Relaxed);
                    if tx
                        .send(std::mem::replace(&mut batch, Vec::with_capacity(256)))
                        .is_err()
                        || stop
                    {
                        break;
                    }
                }
            }
            if !batch.is_empty() {
                let _ = tx.send(batch);
            }
            log.reader_damages(reader.damages());
            log
        });
        // recordings slower than 1 kHz are resampled (cubic command, one sample of look-ahead)
        // as the calibration does (same Resampler); at 1 kHz and faster they pass unchanged
        let mut resampler = Resampler::new(RESAMPLE_MIN_RATE_HZ);
        let mut ready: Vec<(RigSample, Option<RecordedPayload>)> = Vec::with_capacity(16);
        let (mut pred, mut res) = (
            recordings::msgs::TwinPrediction::default(),
            recordings::msgs::Residual::default(),
        );
        let mut items = rx.into_iter().flatten();
        let mut exhausted = false;
        let (mut prev_stamp, mut read_count): (Option<u64>, u64) = (None, 0);
        while !exhausted {
            if stop.is_set() {
                // stop reading: the reader thread ends when its queue is dropped below
                break;
            }
            ready.clear();
            match items.next() {
                Some(item) => {
                    let (m, data, s) = item.map_err(bad_input)?;
                    let stamp = s.header.stamp.to_nanos();
                    rig_io::runner::check_recorded_stamp(prev_stamp, stamp).map_err(|e| {
                        bad_input(anyhow!(
                            "{}: channel {topic}, message {}: {e}",
                            input.display(),
                            read_count
                        ))
                    })?;
                    prev_stamp = Some(stamp);
                    read_count += 1;
                    resampler.push(s, (m, data), &mut ready);
                }
                None => {
                    resampler.finish(&mut ready);
                    exhausted = true;
                }
            }
            for (s, tag) in ready.drain(..) {
                let Some((m, data)) = tag else {
                    runner.advance(&s).map_err(|e| {
                        bad_input(anyhow!(
                            "{}: between messages {} and {} of channel {topic} (stamp {} ns, interpolated): {e}",
                            input.display(),
                            idx.saturating_sub(1),
                            idx,
                            s.header.stamp.to_nanos()
                        ))
                    })?;
                    continue;
                };
                runner
                    .on_sample_into(&s, &mut pred, &mut res)
                    .map_err(|e| {
                        bad_input(anyhow!(
                            "{}: channel {topic}, message {} (log time {} ns): {e}",
                            input.display(),
                            idx,
                            m.log_time
                        ))
                    })?;
                if let Some(x) = speed {
                    let t0 = *first_log.get_or_insert(m.log_time);
                    pace(x, m.log_time.saturating_sub(t0), wall0);
                }
                let vals = [
                    res.swash_angle,
                    res.flow_a,
                    res.flow_b,
                    res.pressure_a,
                    res.pressure_b,
                    res.shaft_torque,
                    res.servo_current,
                    res.case_temperature,
                ];
                for (i, v) in vals.iter().enumerate() {
                    if v.is_finite() {
                        sums[i] += v * v;
                        maxs[i] = maxs[i].max(v.abs());
                        counts[i] += 1;
                    }
                }
                let new = runner
                    .fault_detector_mut()
                    .map_or(&[][..], |d| d.take_new());
                sink(&m, data, &pred, &res, new)?;
                idx += 1;
                if idx.is_multiple_of(2000) {
                    pb.set_position(bytes.load(std::sync::atomic::Ordering::Relaxed));
                }
            }
        }
        drop(items);
        handle
            .join()
            .map_err(|_| Failure::from(anyhow!("the reader thread failed")))
    })?;
    pb.finish_and_clear();
    // stopped before the first sample (e.g. during `--foxglove-wait`): an empty replay, not a
    // recording without samples
    if idx == 0 && !stop.is_set() {
        let chans: Vec<String> = Reader::open(input, ReadOptions::default())
            .map(|mut r| {
                let _ = r.read_to_end();
                r.channels()
                    .into_iter()
                    .map(|c| format!("{} ({})", c.topic, c.schema_name))
                    .collect()
            })
            .unwrap_or_default();
        return Err(bad_input(anyhow!(
            "{}: no RigSample messages on {topic}{}",
            input.display(),
            if chans.is_empty() {
                String::new()
            } else {
                format!(" (channels: {})", chans.join(", "))
            }
        )));
    }
    if !quiet {
        for d in damaged.entries() {
            eprintln!("warning: {}", d.message);
        }
    }
    stats.damage = damaged.entries();
    let names = [
        "swash_angle_rad",
        "flow_a_m3_s",
        "flow_b_m3_s",
        "pressure_a_pa",
        "pressure_b_pa",
        "shaft_torque_nm",
        "servo_current_a",
        "case_temperature_k",
    ];
    for (i, n) in names.iter().enumerate() {
        if counts[i] > 0 {
            stats
                .rms
                .insert(n.to_string(), (sums[i] / counts[i] as f64).sqrt());
            stats.max_abs.insert(n.to_string(), maxs[i]);
        }
    }
    stats.samples = idx;
    stats.alarms_raised = runner.stats().alarms_raised;
    stats.fault_detection = runner.fault_detector().map(|d| d.summary());
    stats.stopped_by = stop.reason().map(str::to_string);
    Ok(stats)
}

/// The `/evdp/twin/faults` message of a decision.
pub fn fault_event(
    f: &rig_io::faults::FaultDecision,
    stamp: recordings::msgs::Time,
) -> recordings::msgs::FaultEvent {
    recordings::msgs::FaultEvent {
        header: Header {
            stamp,
            frame_id: rig_io::runner::TWIN_FRAME_ID.into(),
        },
        kind: f.kind.clone(),
        detected_at_s: f.detected_at_s,
        isolated_as: f.isolated_as.clone(),
        isolated_at_s: f.isolated_at_s,
        change_at_s: f.change_at_s,
        estimate: f.estimate,
        unit: f.unit.clone(),
        statistic: f.statistic,
        threshold: f.threshold,
    }
}

/// The diagnostics status of new fault decisions: `fault: KIND (estimate UNIT) at T s; ...`.
pub fn fault_status(faults: &[rig_io::faults::FaultDecision]) -> String {
    let v: Vec<String> = faults
        .iter()
        .map(|f| {
            format!(
                "fault: {} ({:.4e} {}) detected at {:.1} s",
                f.isolated_as, f.estimate, f.unit, f.detected_at_s
            )
        })
        .collect();
    v.join("; ")
}

pub fn cmd_replay(a: &ReplayArgs) -> CliResult<()> {
    let speed = parse_speed(&a.speed)?;
    let fox_opts = crate::cli_foxglove::check(&a.foxglove)?;
    {
        let mut inputs = crate::cli_output::model_inputs(&a.model);
        inputs.push(&a.input);
        crate::cli_output::refuse_inputs(
            &[
                ("--record", a.record.as_deref()),
                ("--summary", a.summary.as_deref()),
            ],
            &inputs,
        )?;
    }
    let (cfg, mp, synthetic) = model_of_recording(&a.input, &a.model)?;
    let runner_opts = RunnerOptions {
        follow: a.follow.options()?,
        ..RunnerOptions::default()
    };
    let input_name = a
        .input
        .file_name()
        .map(|n| n.to_string_lossy().to_string())
        .unwrap_or_default();
    let info = run_info(
        &cfg,
        &mp,
        synthetic,
        &[
            ("source", format!("evdp replay of {input_name}")),
            ("replay_input", input_name.clone()),
        ],
    )?;
    // the recorder (CDR encoding, chunking, zstd) runs on its own thread, fed in batches
    // through a bounded queue (memory stays bounded; order is preserved, so the file is the
    // same byte for byte as a single-threaded write)
    let mut writer = match &a.record {
        Some(p) => Some(
            recordings::ThreadedRecorder::start(open_recorder(p, &info, !a.timing)?, 768, 8)
                .map_err(|e| Failure::from(anyhow::Error::from(e)))?,
        ),
        None => None,
    };
    let rig_schema = <RigSample as recordings::msgs::RosMessage>::schema_text();
    // SIGINT/SIGTERM stop the replay; the recording is finished and the summary written
    // (`stopped_by`), exit 0
    let signals = rig_io::signals::SignalWatch::start()
        .map_err(|e| Failure::from(anyhow!("cannot handle signals: {e}")))?;
    let fox = {
        use recordings::msgs::{Residual, TwinPrediction};
        use rig_io::foxglove::ChannelSpec;
        let stop = signals.stop_signal();
        crate::cli_foxglove::start(
            &a.foxglove,
            fox_opts,
            &[
                ChannelSpec::of::<RigSample>(&a.topic),
                ChannelSpec::of::<TwinPrediction>(topics::TWIN_PREDICTION),
                ChannelSpec::of::<Residual>(topics::TWIN_RESIDUAL),
                ChannelSpec::of::<Diagnostics>(topics::TWIN_DIAGNOSTICS),
                ChannelSpec::of::<recordings::msgs::FaultEvent>(topics::TWIN_FAULTS),
            ],
            &|| stop.is_set(),
        )?
    };
    let mut last_diag_ns: Option<u64> = None;
    let mut n = 0u64;
    let mut step_wall = Duration::ZERO;
    let mut step_max = Duration::ZERO;
    let mut t_prev = Instant::now();
    let timing = a.timing;
    let quiet = a.quiet;
    let mut sink = |m: &Recorded,
                    data: Option<Vec<u8>>,
                    pred: &recordings::msgs::TwinPrediction,
                    res: &recordings::msgs::Residual,
                    faults: &[rig_io::faults::FaultDecision]|
     -> CliResult<()> {
        for f in faults {
            if !quiet {
                eprintln!(
                    "fault: {} isolated at {:.1} s (detected at {:.1} s by the {} test), estimate {:.4e} {}",
                    f.isolated_as, f.isolated_at_s, f.detected_at_s, f.kind, f.estimate, f.unit
                );
            }
        }
        n += 1;
        if timing {
            let now = Instant::now();
            let d = now - t_prev;
            t_prev = now;
            step_wall += d;
            step_max = step_max.max(d);
        }
        // the live view first: it takes the payloads by reference, the recorder by value
        if let Some(f) = &fox {
            f.publish(&a.topic, m.log_time, data.as_deref().unwrap_or_default());
            f.publish_message(topics::TWIN_PREDICTION, m.log_time, pred);
            f.publish_message(topics::TWIN_RESIDUAL, m.log_time, res);
        }
        if writer.is_some() || fox.is_some() {
            let stamp = pred.header.stamp.to_nanos();
            let fail = |e: recordings::Error| Failure::from(anyhow::Error::from(e));
            if let Some(w) = writer.as_mut() {
                w.push_serialized_wait(
                    &a.topic,
                    <RigSample as recordings::msgs::RosMessage>::TYPE_NAME,
                    &rig_schema,
                    m.log_time,
                    m.publish_time,
                    data.unwrap_or_default(),
                );
                w.push_wait(topics::TWIN_PREDICTION, m.log_time, stamp, pred)
                    .map_err(fail)?;
                w.push_wait(topics::TWIN_RESIDUAL, m.log_time, stamp, res)
                    .map_err(fail)?;
            }
            for f in faults {
                let ev = fault_event(f, pred.header.stamp);
                if let Some(fx) = &fox {
                    fx.publish_message(topics::TWIN_FAULTS, m.log_time, &ev);
                }
                if let Some(w) = writer.as_mut() {
                    w.push_wait(topics::TWIN_FAULTS, m.log_time, stamp, &ev)
                        .map_err(fail)?;
                }
            }
            if !faults.is_empty() || last_diag_ns.is_none_or(|t| m.log_time >= t + 1_000_000_000) {
                last_diag_ns = Some(m.log_time);
                let d = Diagnostics {
                    header: Header {
                        stamp: pred.header.stamp,
                        frame_id: rig_io::runner::TWIN_FRAME_ID.into(),
                    },
                    steps: n,
                    step_time_mean_s: if timing {
                        step_wall.as_secs_f64() / n as f64
                    } else {
                        f64::NAN
                    },
                    step_time_max_s: if timing {
                        step_max.as_secs_f64()
                    } else {
                        f64::NAN
                    },
                    step_time_p99_s: f64::NAN,
                    overruns: 0,
                    samples_received: n,
                    samples_dropped: 0,
                    unknown_frames: 0,
                    error_frames: 0,
                    real_time_factor: f64::NAN,
                    // without --foxglove and faults exactly "replay" (recordings stay byte-identical)
                    status: {
                        let base = if faults.is_empty() {
                            "replay".to_string()
                        } else {
                            fault_status(faults)
                        };
                        match &fox {
                            None => base,
                            Some(f) => {
                                format!("{base}; {}", crate::cli_foxglove::status(&f.stats()))
                            }
                        }
                    },
                };
                if let Some(f) = &fox {
                    f.publish_message(topics::TWIN_DIAGNOSTICS, m.log_time, &d);
                }
                if let Some(w) = writer.as_mut() {
                    w.push_wait(topics::TWIN_DIAGNOSTICS, m.log_time, stamp, &d)
                        .map_err(fail)?;
                }
            }
        }
        Ok(())
    };
    let range_ns = match (a.start, a.end) {
        (None, None) => None,
        (s, e) => {
            let r = crate::cli_recording::seconds_range(s, e)?;
            let t0 = crate::cli_recording::first_log_time(&a.input, Some(&a.topic))?.ok_or_else(
                || bad_input(anyhow!("{}: no messages on {}", a.input.display(), a.topic)),
            )?;
            Some(crate::cli_recording::absolute_range_ns(t0, r))
        }
    };
    let t0 = Instant::now();
    let result = replay_through(
        &a.input,
        &a.topic,
        &mp,
        runner_opts,
        speed,
        &signals.stop_signal(),
        a.quiet,
        a.record.is_some() || fox.is_some(),
        range_ns,
        Some(a.faults.config()?),
        &mut sink,
    );
    // the writer's own error (disk full, ...) comes first: it is why a push failed
    let rec = match writer {
        Some(w) => {
            let (rec, dropped) = w.finish().context("writing the replay recording")?;
            if dropped > 0 {
                // push_wait never drops; a writer that stopped early reports its error above
                return Err(Failure::from(anyhow!(
                    "the replay recording lost {dropped} messages"
                )));
            }
            Some(rec)
        }
        None => None,
    };
    signals.finish();
    let wall = t0.elapsed().as_secs_f64();
    // after the wall time: the server gives its clients half a second to read their backlog
    let fox_stats = crate::cli_foxglove::finish(fox, a.quiet);
    let mut stats = result?;
    stats.foxglove = fox_stats;
    if let (Some(r), Some(p)) = (rec, &a.record) {
        finish_recorder(r, p, a.quiet)?;
    }
    let json = serde_json::to_string_pretty(&stats).context("summary")?;
    match &a.summary {
        Some(p) => crate::cli_output::write_output(p, json + "\n")?,
        None if a.quiet => {}
        None => eprintln!("{json}"),
    }
    if !a.quiet {
        eprintln!(
            "replayed {} samples in {wall:.2} s ({:.0} samples/s)",
            stats.samples,
            stats.samples as f64 / wall.max(1e-9)
        );
    }
    if !stats.damage.is_empty() {
        return Err(crate::data_lost(&stats.damage));
    }
    Ok(())
}
