//! Test support: emulator recordings in memory (the rig emulator with a known truth).
#![allow(dead_code)]

use calibration::data::RigData;
use rig_io::emulator::{Emulator, SensorModels, Truth, DEFAULT_EPOCH_NS};
use twin::duty::DutyCycle;
use twin::params::{config_toml, estimate, Config, ModelParams};

/// The prototype's generated parameters and their configuration.
pub fn prototype() -> (Config, ModelParams) {
    let cfg = Config::preset("prototype").expect("preset");
    let mp = estimate(&cfg).expect("params");
    (cfg, mp)
}

/// Emulate `duty` (a built-in name or TOML text) on the plant `truth` applied to the
/// prototype, sampled at `rate_hz`; the recording carries the generated `params.toml`.
pub fn emulate(
    name: &str,
    duty: &str,
    truth: &Truth,
    rate_hz: f64,
    seed: u64,
) -> (RigData, ModelParams) {
    let (cfg, mp) = prototype();
    let tp = truth.apply(&mp, "test truth").expect("truth");
    let d = if duty.contains('=') {
        DutyCycle::from_toml_str(duty, name).expect("duty")
    } else {
        DutyCycle::builtin(duty).expect("builtin")
    };
    let sensors = SensorModels {
        rate_hz,
        seed,
        ..truth.sensors
    };
    let mut em = Emulator::new(&tp, vec![d], sensors, DEFAULT_EPOCH_NS).expect("emulator");
    let mut samples = Vec::new();
    while let Some(e) = em.next_sample().expect("sample") {
        samples.push(e.sample);
    }
    (
        RigData::from_samples(name, samples, Some(config_toml(&cfg, &mp))),
        tp,
    )
}

/// A short stepped sine like the upper part of the seed's sweep (2.83-20.5 Hz, 3 + 10 periods,
/// 9 +- 2.5 deg, 3.5 MPa) after a 1 s lead-in.
pub const SHORT_SWEEP: &str = r#"
name = "short-sweep"
label = "test"
description = "upper part of the prototype frequency sweep"
initial_temperature_degc = 40.0
hold_temperatures = false
load_pressure_mpa = 3.5
shaft_speed_rpm = 7000.0
boost_pressure_mpa = 0.5
ambient_temperature_degc = 40.0
angle = [
  { kind = "constant", duration_s = 1.0, angle_deg = 9.0 },
  { kind = "stepped_sine", mean_deg = 9.0, amplitude_deg = 2.5, freq_hz = [2.83, 4.64, 7.61, 12.5, 20.5], settle_periods = 3, estimate_periods = 10 },
]
"#;

/// A short flow-pressure sweep: 3 angles x 5 pressures, 0.6 s each.
pub const SHORT_FLOW: &str = r#"
name = "short-flow"
label = "test"
description = "short flow-pressure sweep"
initial_temperature_degc = 40.0
hold_temperatures = false
shaft_speed_rpm = 7000.0
boost_pressure_mpa = 0.5
ambient_temperature_degc = 40.0
angle = [ { kind = "steps", levels_deg = [5.0, 10.0, 18.0], dwell_s = 3.0 } ]
load_pressure = [
  { kind = "steps", levels_mpa = [3.5, 8.0, 12.0, 16.0, 21.0], dwell_s = 0.6 },
  { kind = "steps", levels_mpa = [3.5, 8.0, 12.0, 16.0, 21.0], dwell_s = 0.6 },
  { kind = "steps", levels_mpa = [3.5, 8.0, 12.0, 16.0, 21.0], dwell_s = 0.6 },
]
"#;

/// Relative error.
pub fn rel(a: f64, b: f64) -> f64 {
    (a / b - 1.0).abs()
}

/// Write a recording to an MCAP file (RigSamples + `params.toml`), as `evdp rig emulate` does.
pub fn write_mcap(d: &RigData, path: &std::path::Path) {
    use recordings::writer::{EvdpMetadata, Recorder, RecorderOptions};
    let meta = EvdpMetadata {
        program_version: "test".into(),
        parameter_hash: "test".into(),
        step_size_s: 5e-5,
        integrator: "test".into(),
        synthetic: true,
        extra: Default::default(),
    };
    let opts = RecorderOptions {
        flush_wall_interval: None,
        ..Default::default()
    };
    let mut rec = Recorder::create(path, &meta, opts).expect("create");
    if let Some(p) = &d.params_toml {
        rec.attach("params.toml", "application/toml", p.as_bytes())
            .expect("attach");
    }
    for s in &d.samples {
        let t = s.header.stamp.to_nanos();
        rec.write(recordings::msgs::topics::RIG_SAMPLE, t, t, s)
            .expect("write");
    }
    rec.finish().expect("finish");
}
