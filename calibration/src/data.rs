//! Rig data in memory: the RigSamples of a recording as columns, and the twin's predictions
//! for them (from a replay through [`rig_io::runner::Runner`], the same code path as
//! `evdp replay`).

use crate::error::CalibError;
use recordings::msgs::{topics, RigSample, TwinPrediction};
use recordings::reader::{ReadOptions, Reader};
use rig_io::runner::{Resampler, Runner, RunnerOptions};
use std::path::Path;
use twin::params::ModelParams;

/// One recording's rig samples (the twin's inputs and the measured outputs), SI units.
#[derive(Debug, Clone, Default)]
pub struct RigData {
    /// Name used in messages and reports (file stem).
    pub name: String,
    /// Where it came from (path or "in memory").
    pub origin: String,
    /// The samples, in time order.
    pub samples: Vec<RigSample>,
    /// Sample times from the first sample, s.
    pub t_s: Vec<f64>,
    /// `params.toml` attachment (the generated parameters of the twin), if any.
    pub params_toml: Option<String>,
    /// `truth.toml` attachment (emulator recordings only; for tests, never used by the fits).
    pub truth_toml: Option<String>,
    /// Entries of the `evdp` metadata record.
    pub metadata: std::collections::BTreeMap<String, String>,
    /// What was damaged or lost reading the file (damaged chunks skipped, undecodable or
    /// implausible samples dropped); empty when nothing was.
    pub damage: Vec<recordings::DamageEntry>,
}

/// A column of [`RigSample`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Signal {
    AngleCmd,
    Angle,
    ShaftSpeed,
    ShaftTorque,
    PressureA,
    PressureB,
    FlowA,
    FlowB,
    Current,
    MotorSpeed,
    CaseTemperature,
}

impl Signal {
    /// Value of this signal in a sample.
    pub fn of(self, s: &RigSample) -> f64 {
        match self {
            Signal::AngleCmd => s.swash_angle_cmd,
            Signal::Angle => s.swash_angle,
            Signal::ShaftSpeed => s.shaft_speed,
            Signal::ShaftTorque => s.shaft_torque,
            Signal::PressureA => s.pressure_a,
            Signal::PressureB => s.pressure_b,
            Signal::FlowA => s.flow_a,
            Signal::FlowB => s.flow_b,
            Signal::Current => s.servo_current,
            Signal::MotorSpeed => s.servo_speed,
            Signal::CaseTemperature => s.case_temperature,
        }
    }
    /// RigSample field name.
    pub fn field(self) -> &'static str {
        match self {
            Signal::AngleCmd => "swash_angle_cmd",
            Signal::Angle => "swash_angle",
            Signal::ShaftSpeed => "shaft_speed",
            Signal::ShaftTorque => "shaft_torque",
            Signal::PressureA => "pressure_a",
            Signal::PressureB => "pressure_b",
            Signal::FlowA => "flow_a",
            Signal::FlowB => "flow_b",
            Signal::Current => "servo_current",
            Signal::MotorSpeed => "servo_speed",
            Signal::CaseTemperature => "case_temperature",
        }
    }
}

impl RigData {
    /// Samples already in memory (tests, the emulator).
    pub fn from_samples(name: &str, samples: Vec<RigSample>, params_toml: Option<String>) -> Self {
        let t0 = samples
            .first()
            .map(|s| s.header.stamp.to_nanos())
            .unwrap_or(0);
        let t_s = samples
            .iter()
            .map(|s| (s.header.stamp.to_nanos().saturating_sub(t0)) as f64 * 1e-9)
            .collect();
        RigData {
            name: name.to_string(),
            origin: "in memory".into(),
            samples,
            t_s,
            params_toml,
            truth_toml: None,
            metadata: Default::default(),
            damage: Vec::new(),
        }
    }

    /// Read the RigSamples of `topic` (default `/evdp/rig/sample`) from an MCAP file.
    pub fn load(path: &Path, topic: Option<&str>) -> Result<Self, CalibError> {
        let topic = topic.unwrap_or(topics::RIG_SAMPLE);
        let file = path.display().to_string();
        let rd = |e: recordings::Error| CalibError::Read {
            file: file.clone(),
            message: e.to_string(),
        };
        let mut reader =
            Reader::open(path, ReadOptions::default().topics([topic.to_string()])).map_err(rd)?;
        let mut samples = Vec::new();
        let mut log = recordings::DamageLog::new(file.clone());
        let mut missing: Option<Vec<String>> = None;
        while let Some(item) = reader.next_message() {
            let m = item.map_err(rd)?;
            // an undecodable payload or an implausible sample is damage: counted and dropped
            let s: RigSample = match m.decode() {
                Ok(s) => s,
                Err(recordings::Error::Decode { source, .. }) => {
                    log.undecodable(m.log_time, &source.to_string());
                    continue;
                }
                Err(e) => return Err(rd(e)),
            };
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
            // the same stamp rule as `replay` (no silent sorting)
            let prev = samples
                .last()
                .map(|p: &RigSample| p.header.stamp.to_nanos());
            rig_io::runner::check_recorded_stamp(prev, s.header.stamp.to_nanos()).map_err(
                |message| CalibError::BadInput {
                    what: format!("{file}: channel {topic}, message {}", samples.len()),
                    message,
                },
            )?;
            samples.push(s);
        }
        log.reader_damages(reader.damages());
        if samples.is_empty() {
            let chans: Vec<String> = reader
                .channels()
                .into_iter()
                .map(|c| format!("{} ({})", c.topic, c.schema_name))
                .collect();
            return Err(CalibError::NoSamples {
                file,
                topic: topic.to_string(),
                channels: chans.join(", "),
            });
        }
        let name = path
            .file_stem()
            .map(|s| s.to_string_lossy().to_string())
            .unwrap_or_else(|| file.clone());
        let mut d = RigData::from_samples(&name, samples, None);
        d.origin = file;
        let text = |n: &str| {
            reader
                .attachment(n)
                .and_then(|a| String::from_utf8(a.data.clone()).ok())
        };
        d.params_toml = text("params.toml");
        d.truth_toml = text("truth.toml");
        if let Some(m) = reader.metadata_named("evdp") {
            d.metadata = m.clone();
        }
        d.damage = log.entries();
        Ok(d)
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.samples.len()
    }

    /// No samples.
    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }

    /// One column.
    pub fn column(&self, s: Signal) -> Vec<f64> {
        self.samples.iter().map(|x| s.of(x)).collect()
    }

    /// Mean sample interval, s.
    pub fn sample_interval_s(&self) -> f64 {
        if self.t_s.len() < 2 {
            return f64::NAN;
        }
        (self.t_s[self.t_s.len() - 1] - self.t_s[0]) / (self.t_s.len() - 1) as f64
    }

    /// Duration, s.
    pub fn duration_s(&self) -> f64 {
        self.t_s.last().copied().unwrap_or(0.0)
    }

    /// Whether a signal is measured (finite in most samples).
    pub fn has(&self, s: Signal) -> bool {
        let n = self.samples.iter().filter(|x| s.of(x).is_finite()).count();
        n * 10 >= self.samples.len() * 9 && n > 0
    }

    /// Samples `[i0, i1)` as a new recording (times re-based).
    pub fn slice(&self, i0: usize, i1: usize) -> RigData {
        let i1 = i1.min(self.samples.len());
        let i0 = i0.min(i1);
        let mut d = RigData::from_samples(
            &self.name,
            self.samples[i0..i1].to_vec(),
            self.params_toml.clone(),
        );
        d.origin = self.origin.clone();
        d.metadata = self.metadata.clone();
        d
    }
}

/// The twin's predictions for a recording, the columns the calibration and the report use.
#[derive(Debug, Clone, Default)]
pub struct Prediction {
    pub swash_angle: Vec<f64>,
    pub flow_a: Vec<f64>,
    pub flow_b: Vec<f64>,
    pub shaft_torque: Vec<f64>,
    pub servo_current: Vec<f64>,
    pub servo_speed: Vec<f64>,
    pub pressure_a: Vec<f64>,
    pub pressure_b: Vec<f64>,
    pub pressure_drain: Vec<f64>,
    pub temperature_drain: Vec<f64>,
    pub temperature_port_a: Vec<f64>,
    pub temperature_port_b: Vec<f64>,
    pub screw_force: Vec<f64>,
}

impl Prediction {
    /// Append one prediction.
    pub fn push(&mut self, p: &TwinPrediction) {
        self.swash_angle.push(p.swash_angle);
        self.flow_a.push(p.flow_a);
        self.flow_b.push(p.flow_b);
        self.shaft_torque.push(p.shaft_torque);
        self.servo_current.push(p.servo_current);
        self.servo_speed.push(p.servo_speed);
        self.pressure_a.push(p.pressure_a);
        self.pressure_b.push(p.pressure_b);
        self.pressure_drain.push(p.pressure_drain);
        self.temperature_drain.push(p.temperature_drain);
        self.temperature_port_a.push(p.temperature_port_a);
        self.temperature_port_b.push(p.temperature_port_b);
        self.screw_force.push(p.screw_force);
    }

    /// Number of predictions.
    pub fn len(&self) -> usize {
        self.flow_a.len()
    }

    /// None yet.
    pub fn is_empty(&self) -> bool {
        self.flow_a.is_empty()
    }
}

/// Replay of samples resampled to at least `min_rate_hz` (as `evdp replay` does:
/// [`rig_io::runner::Resampler`]); predictions at the recorded sample times.
pub fn replay_resampled(
    params: &ModelParams,
    samples: &[RigSample],
    min_rate_hz: f64,
    what: &str,
) -> Result<Prediction, CalibError> {
    replay_resampled_opts(params, samples, min_rate_hz, what, RunnerOptions::default())
}

/// [`replay_resampled`] with the given follow options (`--follow`: which measured signals the
/// twin follows, [`rig_io::follow`]), as `evdp replay --follow` runs it.
pub fn replay_resampled_follow(
    params: &ModelParams,
    samples: &[RigSample],
    min_rate_hz: f64,
    what: &str,
    follow: rig_io::follow::FollowOptions,
) -> Result<Prediction, CalibError> {
    replay_resampled_opts(
        params,
        samples,
        min_rate_hz,
        what,
        RunnerOptions {
            follow,
            ..RunnerOptions::default()
        },
    )
}

/// [`replay_resampled`] with the runner's options (e.g. the initial node temperatures of a
/// segment cut from a longer recording, [`thermal_state_after`]).
pub fn replay_resampled_opts(
    params: &ModelParams,
    samples: &[RigSample],
    min_rate_hz: f64,
    what: &str,
    opts: RunnerOptions,
) -> Result<Prediction, CalibError> {
    let mut out = Prediction::default();
    let mut runner = new_runner(params, opts, what)?;
    run_resampled(&mut runner, samples, min_rate_hz, what, &mut |_, p, _| {
        out.push(p);
        Ok(())
    })?;
    Ok(out)
}

/// The twin's node temperatures and ambient ([`RunnerOptions::thermal_start`]) after a
/// replay of `samples`: the thermal
/// state a replay of the whole recording has where a segment that follows them starts. The
/// rig measures the case temperature only; a segment replayed on its own would start every
/// node, the motor winding included, at that temperature.
pub fn thermal_state_after(
    params: &ModelParams,
    samples: &[RigSample],
    min_rate_hz: f64,
    what: &str,
    follow: rig_io::follow::FollowOptions,
) -> Result<Option<rig_io::runner::ThermalState>, CalibError> {
    let opts = RunnerOptions {
        follow,
        ..RunnerOptions::default()
    };
    let mut runner = new_runner(params, opts, what)?;
    // the same replay as every other (a recorded sample's step computes its outputs, which
    // leaves the state bit for bit as `advance` would)
    run_resampled(&mut runner, samples, min_rate_hz, what, &mut |_, _, _| {
        Ok(())
    })?;
    Ok(runner.thermal_state())
}

fn new_runner(params: &ModelParams, opts: RunnerOptions, what: &str) -> Result<Runner, CalibError> {
    Runner::new(params, opts).map_err(|e| CalibError::Twin {
        what: what.to_string(),
        message: e.to_string(),
    })
}

/// What a resampled replay calls at every recorded sample: `(index of the recorded sample,
/// prediction, residual)`.
pub type SampleSink<'a> =
    dyn FnMut(usize, &TwinPrediction, &recordings::msgs::Residual) -> Result<(), CalibError> + 'a;

/// Like [`replay_resampled`], calling `sink` at every recorded sample.
pub fn replay_resampled_with(
    params: &ModelParams,
    samples: &[RigSample],
    min_rate_hz: f64,
    what: &str,
    sink: &mut SampleSink<'_>,
) -> Result<(), CalibError> {
    let mut runner = new_runner(params, RunnerOptions::default(), what)?;
    run_resampled(&mut runner, samples, min_rate_hz, what, sink)
}

fn run_resampled(
    runner: &mut Runner,
    samples: &[RigSample],
    min_rate_hz: f64,
    what: &str,
    sink: &mut SampleSink<'_>,
) -> Result<(), CalibError> {
    let twin_err = |i: usize, e: rig_io::runner::RunnerError| CalibError::Twin {
        what: format!("{what}, sample {i}"),
        message: e.to_string(),
    };
    // the same resampling as `evdp replay` (rig_io::runner::Resampler): recorded samples carry
    // their index, interpolated ones only advance the twin
    let mut rs = Resampler::new(min_rate_hz);
    let mut ready: Vec<(RigSample, Option<usize>)> = Vec::with_capacity(16);
    let mut last = 0usize;
    // one prediction and residual message, reused (no allocation per sample)
    let (mut p, mut r) = (
        TwinPrediction::default(),
        recordings::msgs::Residual::default(),
    );
    for k in 0..=samples.len() {
        ready.clear();
        match samples.get(k) {
            // (the twin needs the values, not the rig's frame name: no allocation per sample)
            Some(s) => rs.push(s.without_frame_id(), k, &mut ready),
            None => rs.finish(&mut ready),
        }
        for (s, tag) in ready.drain(..) {
            match tag {
                Some(i) => {
                    runner
                        .on_sample_into(&s, &mut p, &mut r)
                        .map_err(|e| twin_err(i, e))?;
                    sink(i, &p, &r)?;
                    last = i;
                }
                None => runner.advance(&s).map_err(|e| twin_err(last, e))?,
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use recordings::msgs::Header;

    #[test]
    fn resampling_keeps_the_recorded_samples_and_interpolates_the_command_smoothly() {
        let samples: Vec<RigSample> = (0..100)
            .map(|i| {
                let t = i as f64 * 0.004;
                RigSample {
                    header: Header::new(1_000_000_000 + i * 4_000_000, "rig"),
                    swash_angle_cmd: (2.0 * std::f64::consts::PI * 12.5 * t).sin(),
                    pressure_a: 3e6 + i as f64,
                    ..Default::default()
                }
            })
            .collect();
        let resample = |min_rate_hz: f64| {
            let mut rs = Resampler::new(min_rate_hz);
            let mut up = Vec::new();
            for (k, s) in samples.iter().enumerate() {
                rs.push(s.clone(), k, &mut up);
            }
            rs.finish(&mut up);
            up
        };
        let up = resample(1000.0);
        assert_eq!(up.len(), 99 * 4 + 1);
        let idx: Vec<usize> = (0..up.len()).filter(|&i| up[i].1.is_some()).collect();
        for (k, &i) in idx.iter().enumerate() {
            assert_eq!(up[i].0, samples[k]);
            assert_eq!(up[i].1, Some(k));
        }
        // cubic interpolation of a 12.5 Hz sine sampled at 250 Hz: error below 1 % of amplitude
        let mut worst: f64 = 0.0;
        for (s, _) in &up[8..up.len() - 8] {
            let t = (s.header.stamp.to_nanos() - 1_000_000_000) as f64 * 1e-9;
            worst = worst
                .max((s.swash_angle_cmd - (2.0 * std::f64::consts::PI * 12.5 * t).sin()).abs());
        }
        assert!(worst < 0.01, "{worst}");
        assert!(
            (up[2].0.pressure_a - (3e6 + 0.5)).abs() < 1e-6,
            "linear for the rest"
        );
        assert_eq!(resample(250.0).len(), 100);
    }
}
