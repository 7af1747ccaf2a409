//! End-to-end tests of the recordings path: `simulate --out`, `rig emulate --record`,
//! `replay --record`; external readers, metadata and attachments, crash safety, determinism,
//! residuals at the noise level, and bad input.

use recordings::msgs::{topics, Residual, RigSample, TwinPrediction};
use recordings::reader::{read_all, ReadOptions, ReadStatus};
use recordings::writer::{EvdpMetadata, Recorder, RecorderOptions};
mod common;

use common::{emulate_to, evdp, s};
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("evdp-rec-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&d).expect("tmp dir");
    d
}

fn ok(o: &Output) {
    assert!(
        o.status.success(),
        "exit {:?}: {}",
        o.status.code(),
        String::from_utf8_lossy(&o.stderr)
    );
}

/// Run the Python checker (mcap + mcap_ros2 + rosbags) on a file; None when skipped.
fn python_check(file: &Path) -> Option<serde_json::Value> {
    let py = std::env::var("EVDP_PYTHON").unwrap_or_else(|_| "python3".into());
    let required = std::env::var("EVDP_REQUIRE_PYTHON").is_ok_and(|v| v == "1");
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("recordings/py/check_mcap.py");
    let out = Command::new(&py).arg(&script).arg(file).output();
    match out {
        Ok(o) if o.status.code() == Some(3) || o.status.code().is_none() => {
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
                "check_mcap.py failed on {}: {}\n{}",
                file.display(),
                String::from_utf8_lossy(&o.stdout),
                String::from_utf8_lossy(&o.stderr)
            );
            Some(serde_json::from_slice(&o.stdout).expect("checker json"))
        }
        Err(e) => {
            assert!(!required, "cannot run {py}: {e}");
            eprintln!("skipped: cannot run {py}: {e}");
            None
        }
    }
}

#[test]
fn simulate_emulate_replay_outputs_open_in_external_readers() {
    let d = dir("ext");
    let (sim, emu, rep) = (d.join("sim.mcap"), d.join("emu.mcap"), d.join("rep.mcap"));
    ok(&evdp(&[
        "simulate",
        "--preset",
        "evdp37kw",
        "--duty",
        "sweep-8-20hz",
        "--out",
        s(&sim),
        "--quiet",
        "--summary",
        s(&d.join("s.json")),
    ]));
    emulate_to(&emu, "flow-angle", &["--duration", "3"]);
    ok(&evdp(&["replay", s(&emu), "--record", s(&rep), "--quiet"]));
    // our own reader: counts, metadata, attachments
    let r = read_all(&emu, ReadOptions::default()).expect("read emu");
    assert_eq!(r.status, ReadStatus::Complete);
    let evdp_meta = r.metadata_named("evdp").expect("evdp metadata");
    assert_eq!(evdp_meta.get("synthetic").map(String::as_str), Some("true"));
    assert!(
        evdp_meta.contains_key("parameter_hash")
            && evdp_meta.contains_key("integrator")
            && evdp_meta.contains_key("step_size_s")
    );
    assert!(r.metadata_named("rosbag2").is_some());
    let params = r.attachment("params.toml").expect("params.toml");
    let cfg = twin::params::Config::from_toml_str(
        std::str::from_utf8(&params.data).expect("utf8"),
        "att",
    )
    .expect("params.toml parses");
    let mp = twin::params::estimate(&cfg).expect("estimate");
    let base =
        twin::params::estimate(&twin::params::Config::preset("prototype").expect("p")).expect("e");
    assert_eq!(
        mp.get("motor.kt").expect("kt"),
        base.get("motor.kt").expect("kt"),
        "params.toml holds the generated (not the true) parameters"
    );
    assert!(r.attachment("truth.toml").is_some());
    let samples: Vec<RigSample> = r.decode_topic(topics::RIG_SAMPLE).expect("decode");
    assert_eq!(samples.len(), 3000);
    let rr = read_all(&rep, ReadOptions::default()).expect("read rep");
    let preds: Vec<TwinPrediction> = rr.decode_topic(topics::TWIN_PREDICTION).expect("pred");
    let res: Vec<Residual> = rr.decode_topic(topics::TWIN_RESIDUAL).expect("res");
    assert_eq!(preds.len(), 3000);
    assert_eq!(res.len(), 3000);
    assert_eq!(rr.counts().get(topics::RIG_SAMPLE), Some(&3000));
    let sm = read_all(&sim, ReadOptions::default()).expect("read sim");
    assert!(
        sm.counts()
            .get(topics::TWIN_PREDICTION)
            .copied()
            .unwrap_or(0)
            > 700
    );
    // external readers decode every message
    for (f, topic, n) in [
        (&sim, topics::TWIN_PREDICTION, 0u64),
        (&emu, topics::RIG_SAMPLE, 3000),
        (&rep, topics::TWIN_RESIDUAL, 3000),
    ] {
        if let Some(v) = python_check(f) {
            let c_mcap = v["mcap"]["counts"][topic].as_u64().expect("mcap count");
            let c_rosbags = v["rosbags"]["counts"][topic]
                .as_u64()
                .expect("rosbags count");
            assert_eq!(c_mcap, c_rosbags, "{}", f.display());
            if n > 0 {
                assert_eq!(c_mcap, n, "{}", f.display());
            }
            assert!(
                v["problems"].as_array().is_some_and(|p| p.is_empty()),
                "{}: {}",
                f.display(),
                v["problems"]
            );
        }
    }
}

#[test]
fn replay_is_byte_identical_twice_and_nominal_truth_gives_noise_level_residuals() {
    let d = dir("det");
    let emu = d.join("nominal.mcap");
    emulate_to(&emu, "flow-angle", &["--truth", "nominal"]);
    let (a, b) = (dir("det-a").join("out.mcap"), dir("det-b").join("out.mcap"));
    let sum = d.join("sum.json");
    ok(&evdp(&[
        "replay",
        s(&emu),
        "--record",
        s(&a),
        "--quiet",
        "--summary",
        s(&sum),
    ]));
    ok(&evdp(&["replay", s(&emu), "--record", s(&b), "--quiet"]));
    assert_eq!(
        std::fs::read(&a).expect("a"),
        std::fs::read(&b).expect("b"),
        "replay output differs between runs"
    );
    // residual RMS: the default sensors add 0.005 deg of angle noise and 0.05 L/min of flow
    // noise; transients add the rig's 1 ms command sampling. No alarm with the nominal plant.
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&sum).expect("sum")).expect("json");
    let flow_rms_lpm = v["rms"]["flow_a_m3_s"].as_f64().expect("flow") * 60_000.0;
    assert!(
        flow_rms_lpm < 0.5,
        "flow residual rms {flow_rms_lpm} L/min with the nominal truth"
    );
    assert_eq!(v["alarms_raised"].as_u64(), Some(0));
    // the default (perturbed) truth gives a clearly larger flow residual
    let pert = d.join("pert.mcap");
    emulate_to(&pert, "flow-pressure", &[]);
    let sum2 = d.join("sum2.json");
    ok(&evdp(&[
        "replay",
        s(&pert),
        "--quiet",
        "--summary",
        s(&sum2),
    ]));
    let v2: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&sum2).expect("sum")).expect("json");
    assert!(v2["max_abs"]["flow_a_m3_s"].as_f64().expect("f") * 60_000.0 > 0.5);
}

#[test]
fn sigkill_mid_recording_loses_at_most_the_last_second() {
    let d = dir("kill");
    let f = d.join("killed.mcap");
    let full = d.join("full.mcap");
    emulate_to(&full, "all", &["--duration", "40"]);
    // real-time pacing is not available offline, so throttle with replay --speed 4 (40 s of rig
    // time in 10 s) and kill it after 3 s of wall time: about 12 s of log time were written
    let mut child = Command::new(env!("CARGO_BIN_EXE_evdp"))
        .args([
            "replay",
            s(&full),
            "--speed",
            "4",
            "--record",
            s(&f),
            "--quiet",
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("spawn");
    std::thread::sleep(std::time::Duration::from_secs(3));
    child.kill().expect("SIGKILL");
    let _ = child.wait();
    // an unfinished recording never appears at its destination: what a crash leaves is
    // `killed.mcap.partial` with every flushed chunk (issue 19, item 1)
    assert!(!f.exists(), "a killed run must not leave {}", f.display());
    let partial = d.join("killed.mcap.partial");
    let r = read_all(&partial, ReadOptions::default()).expect("recover");
    assert!(
        matches!(r.status, ReadStatus::Damaged(_)),
        "a killed recording has no footer: {:?}",
        r.status
    );
    let got: Vec<TwinPrediction> = r.decode_topic(topics::TWIN_PREDICTION).expect("decode");
    // at 4x real time, 3 s of wall time is ~12 s of log time; chunks close every 1 s of log
    // time, so at least ~9 s (allowing for start-up) must have been recovered
    assert!(
        got.len() >= 9000,
        "recovered only {} predictions",
        got.len()
    );
    // the recovered prefix equals the same messages of an uninterrupted replay
    let whole = d.join("whole.mcap");
    ok(&evdp(&[
        "replay",
        s(&full),
        "--record",
        s(&whole),
        "--quiet",
    ]));
    let all: Vec<TwinPrediction> = read_all(&whole, ReadOptions::default())
        .expect("read")
        .decode_topic(topics::TWIN_PREDICTION)
        .expect("decode");
    assert_eq!(
        &all[..got.len()],
        &got[..],
        "recovered messages differ from the uninterrupted run"
    );
}

fn expect_exit2(args: &[&str], needles: &[&str]) {
    let o = evdp(args);
    let e = String::from_utf8_lossy(&o.stderr).to_string();
    assert_eq!(o.status.code(), Some(2), "{args:?}: {e}");
    assert!(!e.contains("panicked"), "{e}");
    for n in needles {
        assert!(e.contains(n), "{args:?}: `{e}` lacks `{n}`");
    }
}

fn write_file(path: &Path, f: impl FnOnce(&mut Recorder<std::io::BufWriter<std::fs::File>>)) {
    let meta = EvdpMetadata {
        program_version: "test".into(),
        ..Default::default()
    };
    let mut r = Recorder::create(path, &meta, RecorderOptions::default()).expect("create");
    f(&mut r);
    r.finish().expect("finish");
}

/// Five RigSamples `interval_ns` apart, the fourth (message 3) with a NaN port pressure.
fn write_nan_recording(path: &Path, interval_ns: u64) {
    write_file(path, |r| {
        for k in 0..5u64 {
            let t = 1_000_000_000 + k * interval_ns;
            let smp = RigSample {
                header: recordings::msgs::Header::new(t, "rig"),
                swash_angle_cmd: 0.1,
                swash_angle: 0.1,
                shaft_speed: 733.0,
                pressure_a: if k == 3 { f64::NAN } else { 3.5e6 },
                pressure_b: 0.5e6,
                case_temperature: 313.0,
                ..Default::default()
            };
            r.write(topics::RIG_SAMPLE, t, t, &smp).expect("write");
        }
    });
}

#[test]
fn replay_bad_inputs_exit_2_naming_file_channel_and_offset() {
    let d = dir("bad");
    let junk = d.join("junk.mcap");
    std::fs::write(&junk, b"this is not an mcap file at all").expect("write");
    expect_exit2(
        &["replay", s(&junk), "--preset", "prototype"],
        &["junk.mcap", "not an MCAP"],
    );
    // an MCAP without a RigSample channel (a simulate output)
    let sim = d.join("sim.mcap");
    ok(&evdp(&[
        "simulate",
        "--preset",
        "prototype",
        "--duty",
        "flow-angle",
        "--duration",
        "1",
        "--out",
        s(&sim),
        "--quiet",
        "--summary",
        s(&d.join("x.json")),
    ]));
    expect_exit2(
        &["replay", s(&sim)],
        &["sim.mcap", "no RigSample", "/evdp/twin/prediction"],
    );
    // a RigSample with a NaN pressure: damage (issue 19 item 3), counted, reported and
    // dropped; the replay finishes with exit 3 and names the file, the field and the value
    for (name, period) in [("nan.mcap", 1_000_000), ("nan250.mcap", 4_000_000)] {
        let nan = d.join(name);
        write_nan_recording(&nan, period);
        let o = evdp(&["replay", s(&nan), "--preset", "prototype"]);
        let e = String::from_utf8_lossy(&o.stderr).to_string();
        assert_eq!(o.status.code(), Some(3), "{name}: {e}");
        for n in [
            name,
            "1 implausible sample dropped",
            "pressure_a is NaN",
            "exit 3",
        ] {
            assert!(e.contains(n), "{name}: `{e}` lacks `{n}`");
        }
    }
    let nan = d.join("nan.mcap");
    // a channel with the RigSample topic but another schema
    let wrong = d.join("wrong.mcap");
    write_file(&wrong, |r| {
        let res = Residual::default();
        r.write(topics::RIG_SAMPLE, 5, 5, &res).expect("write");
    });
    expect_exit2(
        &["replay", s(&wrong), "--preset", "prototype"],
        &[
            "wrong.mcap",
            "/evdp/rig/sample",
            "evdp_msgs/msg/Residual",
            "RigSample",
        ],
    );
    // a recording without params.toml and no --preset
    expect_exit2(
        &["replay", s(&nan)],
        &["nan.mcap", "params.toml", "--preset"],
    );
    expect_exit2(
        &[
            "replay",
            s(&nan),
            "--preset",
            "prototype",
            "--speed",
            "fast",
        ],
        &["--speed", "fast"],
    );
    expect_exit2(
        &["rig", "emulate", "--protocol", "nope"],
        &["nope", "flow-angle"],
    );
}

/// The samples README says its commands reproduce the bundled files byte for byte: the small
/// ones are regenerated here (the sweep takes the same path with `--rate-hz`).
#[test]
fn bundled_samples_are_reproduced_by_their_commands() {
    let samples = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("recordings/samples");
    for name in ["flow-angle", "flow-pressure"] {
        // same file name: the rosbag2 metadata record names the file
        let d = dir(&format!("sample-{name}"));
        let out = d.join(format!("{name}.mcap"));
        emulate_to(&out, name, &[]);
        let want = std::fs::read(samples.join(format!("{name}.mcap"))).expect("bundled sample");
        let got = std::fs::read(&out).expect("regenerated");
        assert!(
            got == want,
            "{name}.mcap differs from `evdp rig emulate ... --protocol {name}` ({} vs {} bytes): regenerate the samples (recordings/samples/README.md)",
            got.len(),
            want.len()
        );
    }
}
