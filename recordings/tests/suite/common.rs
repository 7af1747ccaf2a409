//! Shared fixtures: sample messages of every type and a recording holding all of them.
#![allow(dead_code)]
#![allow(unknown_lints, clippy::manual_is_multiple_of)] // is_multiple_of is newer than the MSRV

use std::collections::BTreeMap;
use std::io::Cursor;
use std::time::Duration;

use recordings::msgs::{
    topics, CanFrame, Diagnostics, Header, Residual, RigSample, TwinPrediction,
};
use recordings::writer::{EvdpMetadata, Recorder, RecorderOptions, RecorderStats};
use recordings::RosMessage;

/// 2023-11-14T22:13:20Z, a plausible rig clock.
pub const T0: u64 = 1_700_000_000_000_000_000;

pub fn rig_sample(i: u64) -> RigSample {
    let x = i as f64;
    RigSample {
        header: Header::new(T0 + i * 1_000_000, "rig"),
        swash_angle_cmd: 0.15 + 1e-4 * x,
        swash_angle: 0.149 + 1e-4 * x,
        shaft_speed: 157.0,
        shaft_torque: if i % 7 == 0 { f64::NAN } else { 120.0 + x },
        pressure_a: 28e6 + x,
        pressure_b: 0.5e6,
        flow_a: 1.2e-3,
        flow_b: -1.2e-3,
        servo_current: 3.5 + 0.01 * x,
        servo_speed: 300.0,
        case_temperature: 323.15,
    }
}

pub fn prediction(i: u64) -> TwinPrediction {
    let x = i as f64;
    TwinPrediction {
        header: Header::new(T0 + i * 1_000_000, "twin"),
        swash_angle: 0.148 + x * 1e-5,
        pressure_a: 27.9e6,
        temperature_winding: 350.0 + x,
        efficiency_total: 0.82,
        load_moment: -12.5,
        ..Default::default()
    }
}

pub fn residual(i: u64) -> Residual {
    Residual {
        header: Header::new(T0 + i * 1_000_000, "twin"),
        swash_angle: 1e-3,
        pressure_a: -1e5 * i as f64,
        alarm_pressure: i % 3 == 0,
        alarm_count: (i / 3) as u32,
        ..Default::default()
    }
}

pub fn diagnostics(i: u64) -> Diagnostics {
    Diagnostics {
        header: Header::new(T0 + i * 1_000_000, ""),
        steps: i * 10,
        step_time_mean_s: 2e-6,
        step_time_max_s: 1e-5,
        step_time_p99_s: 5e-6,
        overruns: 0,
        samples_received: i,
        samples_dropped: 0,
        unknown_frames: 1,
        error_frames: 0,
        real_time_factor: 1.0,
        status: format!("ok {i}"),
    }
}

pub fn can_frame(i: u64) -> CanFrame {
    let b = (i % 256) as u8;
    CanFrame::new(
        Header::new(T0 + i * 1_000_000, "can0"),
        0x100 + (i % 16) as u32,
        i % 2 == 0,
        &[b, b ^ 0xFF, 3],
    )
}

/// One message as written: topic, schema name, log time, publish time, payload.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Written {
    pub topic: String,
    pub schema: &'static str,
    pub log_time: u64,
    pub publish_time: u64,
    pub data: Vec<u8>,
}

pub struct Fixture {
    pub bytes: Vec<u8>,
    pub written: Vec<Written>,
    /// `RecorderStats` right after each flush, in order.
    pub flush_points: Vec<RecorderStats>,
}

pub fn evdp_metadata() -> EvdpMetadata {
    EvdpMetadata {
        program_version: "evdp 0.1.0 (test)".into(),
        parameter_hash: "sha256:0123abcd".into(),
        step_size_s: 1e-4,
        integrator: "rosenbrock-euler".into(),
        synthetic: true,
        extra: BTreeMap::from([("duty_cycle".to_string(), "sweep-8-20hz".to_string())]),
    }
}

pub const PARAMS_TOML: &[u8] = b"[pump]\ndisplacement_m3 = 2.8e-5\n";
pub const DBC: &[u8] = b"VERSION \"\"\n\nBO_ 256 RigSample: 8 Rig\n";

/// Options with log-time flushing only, so the output is reproducible.
pub fn deterministic_options() -> RecorderOptions {
    RecorderOptions {
        flush_wall_interval: None,
        ..RecorderOptions::default()
    }
}

fn push<M: RosMessage>(
    rec: &mut Recorder<Cursor<Vec<u8>>>,
    written: &mut Vec<Written>,
    flush_points: &mut Vec<RecorderStats>,
    topic: &str,
    log_time: u64,
    msg: &M,
) {
    let before = rec.stats().flushes;
    let publish_time = log_time - 250_000;
    rec.write(topic, log_time, publish_time, msg).unwrap();
    let stats = rec.stats();
    if stats.flushes != before {
        flush_points.push(stats);
    }
    written.push(Written {
        topic: topic.to_string(),
        schema: M::TYPE_NAME,
        log_time,
        publish_time,
        data: msg.encode().unwrap(),
    });
}

/// A recording with every message type: `steps` steps `dt_ns` apart, each step one RigSample,
/// one TwinPrediction, one Residual, one CAN rx and tx frame, and every 10th step a
/// Diagnostics; `params.toml` and the DBC attached at the start.
pub fn all_types(steps: u64, dt_ns: u64, options: RecorderOptions) -> Fixture {
    let mut rec = Recorder::new(
        Cursor::new(Vec::new()),
        "fixture.mcap",
        &evdp_metadata(),
        options,
    )
    .unwrap();
    rec.attach("params.toml", "application/toml", PARAMS_TOML)
        .unwrap();
    rec.attach("evdp_rig.dbc", "text/plain", DBC).unwrap();
    let mut written = Vec::new();
    let mut flush_points = Vec::new();
    for i in 0..steps {
        let t = T0 + i * dt_ns;
        push(
            &mut rec,
            &mut written,
            &mut flush_points,
            topics::RIG_SAMPLE,
            t,
            &rig_sample(i),
        );
        push(
            &mut rec,
            &mut written,
            &mut flush_points,
            topics::CAN_RX,
            t + 1,
            &can_frame(i),
        );
        push(
            &mut rec,
            &mut written,
            &mut flush_points,
            topics::TWIN_PREDICTION,
            t + 2,
            &prediction(i),
        );
        push(
            &mut rec,
            &mut written,
            &mut flush_points,
            topics::TWIN_RESIDUAL,
            t + 3,
            &residual(i),
        );
        push(
            &mut rec,
            &mut written,
            &mut flush_points,
            topics::CAN_TX,
            t + 4,
            &can_frame(i + 1000),
        );
        if i % 10 == 0 {
            push(
                &mut rec,
                &mut written,
                &mut flush_points,
                topics::TWIN_DIAGNOSTICS,
                t + 5,
                &diagnostics(i),
            );
        }
    }
    let (_, cursor) = rec.finish_into_inner().unwrap();
    Fixture {
        bytes: cursor.into_inner(),
        written,
        flush_points,
    }
}

/// A small all-types fixture spanning 3.5 s of log time (flushes at 1 s, 2 s, 3 s).
pub fn small_fixture() -> Fixture {
    all_types(70, 50_000_000, deterministic_options())
}

pub fn secs(s: f64) -> Duration {
    Duration::from_secs_f64(s)
}
