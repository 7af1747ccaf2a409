//! `evdp import` end to end (issue 16 item 1): traces written by python-can's writers (candump
//! `.log`, `.asc`, `.blf`, `.trc` 2.1 and 1.0) from frames that cantools encoded from our DBC;
//! the imported RigSamples equal cantools' values, counts and stamps match what python-can's
//! own reader finds in the file; damaged traces exit 3 and keep what came before the damage;
//! a file that is not a trace exits 2 and writes nothing; an emulated flow sweep made into a
//! candump log goes through import, replay and calibrate.
//!
//! Python: `EVDP_PYTHON` (with python-can and cantools); a missing module skips the fixture
//! tests unless `EVDP_REQUIRE_PYTHON=1` (scripts/test.sh sets it).

mod common;

use common::{emulate, evdp, s};
use recordings::msgs::{topics, CanFrame, RigSample};
use recordings::reader::{read_all, ReadOptions, Recording};
use rig_io::can::{RawFrame, RigCodec};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("evdp-import-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("tmp");
    d
}

fn dbc_path() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("rig_io/dbc/evdp_rig.dbc")
}

/// Writes `dir/NAME` with tests/py/can_trace_fixture.py; the fixture's JSON, or None when
/// skipped.
fn fixture(
    dir: &Path,
    name: &str,
    n: usize,
    extra: &[&str],
) -> Option<(PathBuf, serde_json::Value)> {
    let py = std::env::var("EVDP_PYTHON").unwrap_or_else(|_| "python3".into());
    let required = std::env::var("EVDP_REQUIRE_PYTHON").is_ok_and(|v| v == "1");
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/py/can_trace_fixture.py");
    let out = dir.join(name);
    let o = Command::new(&py)
        .arg(&script)
        .arg(dbc_path())
        .arg(&out)
        .arg(n.to_string())
        .args(extra)
        .env("TZ", "UTC") // python-can's ASC writer writes local time
        .output();
    match o {
        Ok(o) if o.status.code() == Some(3) => {
            assert!(
                !required,
                "python modules missing for {py}: {}",
                String::from_utf8_lossy(&o.stderr)
            );
            eprintln!("skipped: python modules missing ({py})");
            None
        }
        Ok(o) => {
            assert!(
                o.status.success(),
                "fixture {name}: {}",
                String::from_utf8_lossy(&o.stderr)
            );
            Some((
                out,
                serde_json::from_slice(&o.stdout).expect("fixture json"),
            ))
        }
        Err(e) => {
            assert!(!required, "cannot run {py}: {e}");
            eprintln!("skipped: cannot run {py}: {e}");
            None
        }
    }
}

fn import(args: &[&str]) -> std::process::Output {
    let mut a = vec!["import", "--quiet"];
    a.extend_from_slice(args);
    evdp(&a)
}

fn read(p: &Path) -> Recording {
    read_all(p, ReadOptions::default()).expect("read recording")
}

const FIELDS: [&str; 11] = [
    "swash_angle_cmd",
    "swash_angle",
    "shaft_speed",
    "shaft_torque",
    "pressure_a",
    "pressure_b",
    "flow_a",
    "flow_b",
    "servo_current",
    "servo_speed",
    "case_temperature",
];

fn field(s: &RigSample, f: &str) -> f64 {
    match f {
        "swash_angle_cmd" => s.swash_angle_cmd,
        "swash_angle" => s.swash_angle,
        "shaft_speed" => s.shaft_speed,
        "shaft_torque" => s.shaft_torque,
        "pressure_a" => s.pressure_a,
        "pressure_b" => s.pressure_b,
        "flow_a" => s.flow_a,
        "flow_b" => s.flow_b,
        "servo_current" => s.servo_current,
        "servo_speed" => s.servo_speed,
        "case_temperature" => s.case_temperature,
        _ => panic!("{f}"),
    }
}

/// Imports a python-can fixture and compares with what cantools encoded; `stamp_tol_ns` is
/// the time resolution the format keeps.
fn check_format(
    name: &str,
    n: usize,
    stamp_tol_ns: u64,
    extra_fixture: &[&str],
    extra_import: &[&str],
) {
    let d = tmp(name);
    let Some((trace, fx)) = fixture(&d, name, n, extra_fixture) else {
        return;
    };
    let out = d.join("out.mcap");
    let mut args = vec![s(&trace), "--out", s(&out), "--preset", "prototype"];
    args.extend_from_slice(extra_import);
    let o = import(&args);
    assert!(
        o.status.success(),
        "{name}: exit {:?}: {}",
        o.status.code(),
        String::from_utf8_lossy(&o.stderr)
    );
    let rec = read(&out);
    let samples: Vec<RigSample> = rec.decode_topic(topics::RIG_SAMPLE).expect("samples");
    let expected = fx["samples"].as_array().expect("samples");
    assert_eq!(samples.len(), expected.len(), "{name}: sample count");
    let mut worst_dt = 0u64;
    for (k, (got, want)) in samples.iter().zip(expected).enumerate() {
        let stamp = want["stamp_ns"].as_u64().expect("stamp");
        let dt = got.header.stamp.to_nanos().abs_diff(stamp);
        worst_dt = worst_dt.max(dt);
        assert!(
            dt <= stamp_tol_ns,
            "{name}: sample {k}: stamp {} vs {stamp}",
            got.header.stamp.to_nanos()
        );
        for f in FIELDS {
            let w = want[f].as_f64().expect("value");
            let g = field(got, f);
            assert!(
                (g - w).abs() <= 1e-9 * w.abs().max(1e-6),
                "{name}: sample {k}: {f} {g} vs cantools {w}"
            );
        }
    }
    eprintln!(
        "{name}: {} samples equal cantools' values; worst stamp difference {worst_dt} ns",
        samples.len()
    );
    // every frame python-can's reader finds is on /can/rx, by kind
    let frames: Vec<CanFrame> = rec.decode_topic(topics::CAN_RX).expect("frames");
    let c = &fx["frames"];
    let count = |p: &dyn Fn(&CanFrame) -> bool| frames.iter().filter(|f| p(f)).count() as u64;
    assert_eq!(
        count(&|f| !f.is_rtr && !f.is_error),
        c["data"].as_u64().expect("d"),
        "{name}: data frames"
    );
    assert_eq!(
        count(&|f| f.is_rtr),
        c["remote"].as_u64().expect("r"),
        "{name}: remote frames"
    );
    assert_eq!(
        count(&|f| f.is_error),
        c["error"].as_u64().expect("e"),
        "{name}: error frames"
    );
    // the first frame's time: the fixture starts on a whole second
    let start_ns = (fx["start_s"].as_f64().expect("start") * 1e9).round() as u64;
    assert!(
        frames[0].header.stamp.to_nanos().abs_diff(start_ns) <= stamp_tol_ns,
        "{name}: first frame"
    );
    let m = rec
        .metadata_named("evdp_import")
        .expect("evdp_import metadata");
    assert_eq!(m["samples"], expected.len().to_string());
    assert_eq!(m["samples_missing"], "0");
    assert_eq!(
        m["unknown_frames"],
        (n / 250).to_string(),
        "{name}: the 0x7F0 frames"
    );
    let e = rec.metadata_named("evdp").expect("evdp metadata");
    assert_eq!(e["dbc"], "evdp_rig.dbc");
    assert!(e["trace_times"].len() > 10);
    assert!(rec.attachment("params.toml").is_some() && rec.attachment("evdp_rig.dbc").is_some());
    // the same input gives the same file
    let again = d.join("again.mcap");
    let mut args2 = vec![s(&trace), "--out", s(&again), "--preset", "prototype"];
    args2.extend_from_slice(extra_import);
    assert!(import(&args2).status.success());
    assert_eq!(
        std::fs::read(&out).expect("a"),
        std::fs::read(&again).expect("b"),
        "{name}: deterministic output"
    );
}

#[test]
fn candump_log_from_python_can() {
    check_format("trace.log", 1000, 0, &[], &[]);
}

#[test]
fn asc_from_python_can() {
    check_format("trace.asc", 1000, 0, &[], &[]);
}

#[test]
fn blf_from_python_can() {
    // python-can truncates (t - start) * 1e9 to whole ns: float error below 1 us
    check_format("trace.blf", 1000, 1000, &[], &[]);
}

#[test]
fn trc_2_1_from_python_can() {
    // offsets in ms with 3 decimals, $STARTTIME a float number of days: 1 us
    check_format("trace.trc", 1000, 1000, &[], &[]);
}

#[test]
fn trc_1_0_from_python_can_with_a_time_origin() {
    // version 1.0: whole ms offsets, no start time: --time-origin gives it; the sample
    // stamps (the group's first frame, on whole ms) are exact, the later frames of a group
    // rounded to the ms
    check_format(
        "trace10.trc",
        500,
        0,
        &["--trc-version", "1.0"],
        &["--time-origin", "1797000000"],
    );
}

/// A candump log of `n` sample groups (our codec), one line per frame.
fn candump_text(samples: &[RigSample], iface: &str) -> String {
    let codec = RigCodec::builtin().expect("codec");
    let mut out = String::new();
    let mut buf: Vec<RawFrame> = Vec::new();
    let mut next_latest = 0u64;
    for (k, smp) in samples.iter().enumerate() {
        let t = smp.header.stamp.to_nanos() / 1000; // us
        buf.clear();
        let mut times = Vec::new();
        if t * 1000 >= next_latest {
            codec.rig_latest_frames(smp, &mut buf);
            next_latest = t * 1000 + 100_000_000;
            times.resize(buf.len(), t - 5); // slow frames just before the group
        }
        codec.rig_group_frames(smp, k as u64, "Running", Some(0), &mut buf);
        // the group's first frame at the sample's time, the others 10 us apart
        times.extend((0..buf.len() - times.len()).map(|j| t + j as u64 * 10));
        for (f, &tj) in buf.iter().zip(&times) {
            let _ = write!(
                out,
                "({}.{:06}) {iface} {:03X}#",
                tj / 1_000_000,
                tj % 1_000_000,
                f.id
            );
            for b in f.bytes() {
                let _ = write!(out, "{b:02X}");
            }
            out.push('\n');
        }
    }
    out
}

#[test]
fn damaged_traces_exit_3_and_keep_what_came_before() {
    let d = tmp("damaged");
    let samples: Vec<RigSample> = (0..200u64)
        .map(|k| RigSample {
            header: recordings::msgs::Header::new(1_797_000_000_000_000_000 + k * 1_000_000, "rig"),
            swash_angle: 0.1,
            case_temperature: 320.0,
            ..Default::default()
        })
        .collect();
    let text = candump_text(&samples, "can0");
    let lines: Vec<&str> = text.lines().collect();
    // line 302 broken: the 100 samples of lines 1..=301 (RigThermal + 3 per sample) come first
    let mut broken = lines[..301].join("\n");
    broken.push_str("\n(1797000000.100000) can0 1O0#00\n");
    broken.push_str(&lines[301..].join("\n"));
    let trace = d.join("broken.log");
    std::fs::write(&trace, broken).expect("write");
    let out = d.join("out.mcap");
    let o = import(&[s(&trace), "--out", s(&out)]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(3), "{err}");
    assert!(
        err.contains("broken.log: line 302") && err.contains("invalid CAN frame"),
        "{err}"
    );
    let rec = read(&out);
    let got: Vec<RigSample> = rec.decode_topic(topics::RIG_SAMPLE).expect("samples");
    assert_eq!(got.len(), 100, "the samples before the damaged line");
    assert!(rec.metadata_named("evdp_import").expect("m")["damage"].contains("line 302"));

    // a BLF cut inside a log container: the byte offset is named
    let blf_src = d.join("whole.blf");
    let fixture_ok = fixture(&d, "whole.blf", 3000, &[]).is_some();
    if fixture_ok {
        let bytes = std::fs::read(&blf_src).expect("blf");
        let cut = d.join("cut.blf");
        std::fs::write(&cut, &bytes[..bytes.len() * 2 / 3]).expect("cut");
        let out2 = d.join("cut.mcap");
        let o = import(&[s(&cut), "--out", s(&out2)]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(3), "{err}");
        assert!(err.contains("cut.blf: byte offset "), "{err}");
        let n = read(&out2)
            .decode_topic::<RigSample>(topics::RIG_SAMPLE)
            .expect("s")
            .len();
        assert!(n > 0 && n < 3000, "{n} samples kept of 3000");
    }

    // not a trace at all: exit 2, nothing written
    let junk = d.join("notes.txt");
    std::fs::write(&junk, "hello\nworld\n").expect("junk");
    let out3 = d.join("junk.mcap");
    let o = import(&[s(&junk), "--out", s(&out3)]);
    assert_eq!(
        o.status.code(),
        Some(2),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(!out3.exists());
    let o = import(&[s(&junk), "--out", s(&out3), "--format", "blf"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("not a Vector BLF trace"), "{err}");
    assert!(!out3.exists());
    // the output may not be the input
    let before = std::fs::read(&trace).expect("trace");
    let o = import(&[s(&trace), "--out", s(&trace)]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert_eq!(
        std::fs::read(&trace).expect("kept"),
        before,
        "the input is untouched"
    );
}

#[test]
fn an_emulated_flow_sweep_as_a_candump_log_goes_through_replay_and_calibrate() {
    let d = tmp("e2e");
    let mut imported = Vec::new();
    for protocol in ["flow-angle", "flow-pressure"] {
        let orig = emulate(&d, protocol, &[]);
        let samples: Vec<RigSample> = read(&orig)
            .decode_topic(topics::RIG_SAMPLE)
            .expect("samples");
        let trace = d.join(format!("{protocol}.log"));
        std::fs::write(&trace, candump_text(&samples, "can0")).expect("trace");
        let out = d.join(format!("{protocol}-imported.mcap"));
        let o = import(&[s(&trace), "--out", s(&out), "--preset", "prototype"]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let got: Vec<RigSample> = read(&out)
            .decode_topic(topics::RIG_SAMPLE)
            .expect("imported");
        assert_eq!(got.len(), samples.len(), "{protocol}: every sample");
        let codec = RigCodec::builtin().expect("codec");
        let db = codec.database();
        // within half a scaling step of the DBC (values in range)
        let step = |sig: &str| {
            db.messages
                .iter()
                .find_map(|m| m.signal(sig))
                .map_or(0.0, |s| s.factor.abs())
        };
        for (a, b) in samples.iter().zip(&got) {
            assert_eq!(
                a.header.stamp.to_nanos() / 1000,
                b.header.stamp.to_nanos() / 1000
            );
            for (f, sig) in [
                ("swash_angle", "SwashAngle"),
                ("flow_a", "FlowA"),
                ("pressure_a", "PressureA"),
                ("shaft_speed", "ShaftSpeed"),
            ] {
                let (x, y) = (field(a, f), field(b, f));
                assert!(
                    (x - y).abs() <= 0.5 * step(sig) + 1e-12 || (x.is_nan() && y.is_nan()),
                    "{protocol}: {f} {x} vs {y}"
                );
            }
        }
        imported.push(out);
    }
    // replay: the imported recording gives the original's sample count and residuals (the
    // DBC's quantisation moves them a little)
    let replay = |input: &Path, name: &str| -> serde_json::Value {
        let sum = d.join(name);
        let o = evdp(&["replay", s(input), "--summary", s(&sum), "--quiet"]);
        assert!(
            o.status.success(),
            "replay: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        serde_json::from_str(&std::fs::read_to_string(&sum).expect("s")).expect("json")
    };
    let (a, b) = (
        replay(&d.join("flow-angle.mcap"), "orig.json"),
        replay(&imported[0], "imp.json"),
    );
    assert_eq!(a["samples"], b["samples"], "{a} / {b}");
    assert!(a["samples"].as_u64() > Some(1000));
    let rms = a["rms"].as_object().expect("rms");
    assert!(!rms.is_empty());
    for (k, x) in rms {
        let (x, y) = (x.as_f64().expect("x"), b["rms"][k].as_f64().expect("y"));
        // the followed case temperature's residual is the thermal observer's innovation (about
        // the sensor noise, 0.05 K): the DBC's 0.01 K steps and the trace's stamps move it by
        // about a tenth; every other residual within 5 %
        let tol = if k.starts_with("case_temperature") {
            0.2 * x.abs() + 0.01
        } else {
            0.05 * x.abs() + 1e-9
        };
        assert!(
            (x - y).abs() <= tol,
            "residual rms {k}: original {x}, imported {y}"
        );
    }
    // calibrate: the default truth (leakage x1.30, friction x0.80) found from the imported traces
    let (fitted, csum) = (d.join("fitted.toml"), d.join("calib.json"));
    let o = evdp(&[
        "calibrate",
        s(&imported[0]),
        s(&imported[1]),
        "--out",
        s(&fitted),
        "--summary",
        s(&csum),
        "--quiet",
    ]);
    assert!(
        o.status.success(),
        "calibrate: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&csum).expect("s")).expect("json");
    let ratio = |c: &str| {
        v["pump"][c]["value"].as_f64().expect("v") / v["pump"][c]["before"].as_f64().expect("b")
    };
    assert!(
        (ratio("leakage_coefficient_m3") / 1.30 - 1.0).abs() < 0.03,
        "leakage {}",
        ratio("leakage_coefficient_m3")
    );
    assert!(
        (ratio("friction_coefficient_m3") / 0.80 - 1.0).abs() < 0.03,
        "friction {}",
        ratio("friction_coefficient_m3")
    );
}

#[test]
fn help_names_the_formats_times_and_exit_codes() {
    let o = evdp(&["import", "--help"]);
    let h = String::from_utf8_lossy(&o.stdout);
    for w in [
        "candump",
        "ASC",
        "BLF",
        "TRC 1.0, 1.1, 1.3, 2.0, 2.1",
        "--time-origin",
        "Exit codes",
        "3 the trace is damaged",
        "--map",
    ] {
        assert!(h.contains(w), "import --help lacks {w}");
    }
}

const FOREIGN_DBC: &str = r#"VERSION ""

NS_ :

BS_:

BU_: Daq Pc

BO_ 1280 PumpFast: 8 Daq
 SG_ Cnt : 0|8@1+ (1,0) [0|255] "" Pc
 SG_ AngleDeg : 8|16@1- (0.001,0) [-30|30] "deg" Pc
 SG_ PaBar : 24|16@1+ (0.01,0) [0|600] "bar" Pc

BO_ 1281 PumpSlow: 2 Daq
 SG_ OilC : 0|16@1- (0.01,0) [-40|200] "degC" Pc
"#;

const FOREIGN_MAP: &str = r#"
[[signal]]
message = "PumpFast"
signal = "Cnt"
field = "sample_counter"
[[signal]]
message = "PumpFast"
signal = "AngleDeg"
field = "swash_angle"
scale = 0.017453292519943295
[[signal]]
message = "PumpFast"
signal = "PaBar"
field = "pressure_a"
scale = 1e5
[[signal]]
message = "PumpSlow"
signal = "OilC"
field = "case_temperature"
offset = 273.15
"#;

#[test]
fn a_rig_dbc_with_its_own_names_through_a_map() {
    let d = tmp("map");
    let (dbc, map) = (d.join("rig.dbc"), d.join("map.toml"));
    std::fs::write(&dbc, FOREIGN_DBC).expect("dbc");
    std::fs::write(&map, FOREIGN_MAP).expect("map");
    // 50 samples at 2 ms: angle k*0.1 deg, pressure (10 + k) bar; oil 40 degC first
    let mut log = String::from("(1797000000.000000) can0 501#A00F\n");
    for k in 0..50u64 {
        let t = 1_797_000_000_001_000u64 + 2000 * k;
        let angle = (k as i16 * 100).to_le_bytes();
        let p = ((10 + k as u16) * 100).to_le_bytes();
        let _ = writeln!(
            log,
            "({}.{:06}) can0 500#{:02X}{:02X}{:02X}{:02X}{:02X}000000",
            t / 1_000_000,
            t % 1_000_000,
            k % 256,
            angle[0],
            angle[1],
            p[0],
            p[1]
        );
    }
    let trace = d.join("rig.log");
    std::fs::write(&trace, log).expect("log");
    let out = d.join("out.mcap");
    let o = import(&[
        s(&trace),
        "--out",
        s(&out),
        "--dbc",
        s(&dbc),
        "--map",
        s(&map),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let rec = read(&out);
    let got: Vec<RigSample> = rec.decode_topic(topics::RIG_SAMPLE).expect("samples");
    assert_eq!(got.len(), 50);
    for (k, smp) in got.iter().enumerate() {
        assert!(
            (smp.swash_angle - (0.1 * k as f64).to_radians()).abs() < 1e-12,
            "{k}: {}",
            smp.swash_angle
        );
        assert!((smp.pressure_a - (10.0 + k as f64) * 1e5).abs() < 1e-6);
        assert!((smp.case_temperature - 313.15).abs() < 1e-9);
        assert!(smp.flow_a.is_nan(), "not mapped: NaN");
        assert_eq!(
            smp.header.stamp.to_nanos(),
            1_797_000_000_001_000_000 + 2_000_000 * k as u64
        );
    }
    assert!(rec.attachment("rig.dbc").is_some() && rec.attachment("dbc_map.toml").is_some());
    assert_eq!(rec.metadata_named("evdp").expect("m")["dbc"], "rig.dbc");
    // a mapping naming a field that does not exist: exit 2, the entry named
    std::fs::write(&map, FOREIGN_MAP.replace("\"pressure_a\"", "\"pressure\"")).expect("map");
    let o = import(&[
        s(&trace),
        "--out",
        s(&d.join("x.mcap")),
        "--dbc",
        s(&dbc),
        "--map",
        s(&map),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("map.toml: signal mapping 3 (PumpFast.PaBar -> pressure)"),
        "{err}"
    );
}
