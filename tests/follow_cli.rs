//! End-to-end tests of issue 13 items 1 and 2: the twin follows measured signals (`--follow`),
//! the virtual rig's plant variants (`rig emulate --variant`), and a recording written by an
//! independent implementation (tests/py/indep_rig.py) replayed and reported on.

mod common;

use common::{evdp, s};
use recordings::reader::{read_all, ReadOptions};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("evdp-follow-{}-{name}", std::process::id()));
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

fn json(p: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(p).expect("read json")).expect("json")
}

/// The independent writer's recording at `out`; false when Python or its modules are missing
/// (a failure under the test script, EVDP_REQUIRE_PYTHON=1).
fn indep_recording(out: &Path) -> bool {
    let py = std::env::var("EVDP_PYTHON").unwrap_or_else(|_| "python3".into());
    let required = std::env::var("EVDP_REQUIRE_PYTHON").is_ok_and(|v| v == "1");
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/py/indep_rig.py");
    match Command::new(&py).arg(&script).arg(out).output() {
        Ok(o) if o.status.code() == Some(3) => {
            assert!(
                !required,
                "python modules missing for {py}: {}",
                String::from_utf8_lossy(&o.stderr)
            );
            eprintln!("skipped: python modules missing ({py})");
            false
        }
        Ok(o) => {
            assert!(
                o.status.success(),
                "indep_rig.py failed: {}",
                String::from_utf8_lossy(&o.stderr)
            );
            true
        }
        Err(e) => {
            assert!(!required, "cannot run {py}: {e}");
            eprintln!("skipped: cannot run {py}: {e}");
            false
        }
    }
}

#[test]
fn independent_recording_is_followed_and_the_refit_is_no_worse() {
    let d = dir("indep");
    let rec = d.join("indep.mcap");
    if !indep_recording(&rec) {
        return;
    }
    // replay: following the bench-held case temperature, the residual is the observer's
    // innovation (the 0.05 K sensor noise); predicting it open-loop, the twin's oil climbs
    let (fol, pre) = (d.join("follow.json"), d.join("predict.json"));
    for (out, extra) in [(&fol, None), (&pre, Some("case_temperature=predict"))] {
        let mut args = vec![
            "replay",
            s(&rec),
            "--preset",
            "prototype",
            "--quiet",
            "--summary",
            s(out),
        ];
        if let Some(e) = extra {
            args.extend(["--follow", e]);
        }
        ok(&evdp(&args));
    }
    let t = |p: &Path| {
        let j = json(p);
        (
            j["rms"]["case_temperature_k"].as_f64().expect("rms"),
            j["max_abs"]["case_temperature_k"].as_f64().expect("max"),
        )
    };
    let ((rms_f, max_f), (rms_p, max_p)) = (t(&fol), t(&pre));
    eprintln!("case temperature residual: follow rms {rms_f} max {max_f} K; predict rms {rms_p} max {max_p} K");
    // (measured: rms 0.066 K, max 0.52 K at the pressure steps, where the leakage heat jumps)
    assert!(
        rms_f < 0.1 && max_f < 1.0,
        "followed: rms {rms_f} K, max {max_f} K"
    );
    assert!(max_p > 5.0, "predicted open-loop: max {max_p} K");
    // the report (calibrate, replay generated and refitted, all with the same default follow
    // options): the refitted twin is no worse than the generated one (issue 13, first bullet)
    let rep = d.join("report");
    ok(&evdp(&[
        "report",
        s(&rec),
        "--preset",
        "prototype",
        "--out",
        s(&rep),
        "--quiet",
    ]));
    let j = json(&rep.join("summary.json"));
    let f = &j["flow"];
    let (refit, gen) = (
        f["max_error_fraction_of_full_flow"]
            .as_f64()
            .expect("refit"),
        f["generated_max_error_fraction_of_full_flow"]
            .as_f64()
            .expect("gen"),
    );
    eprintln!("report: flow max error {refit} (refitted) vs {gen} (generated) of full flow");
    assert!(refit <= gen, "refitted {refit} worse than generated {gen}");
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn variants_are_recorded_and_the_default_is_unchanged() {
    let d = dir("variant");
    let emulate = |out: &Path, extra: &[&str]| {
        let mut args = vec![
            "rig",
            "emulate",
            "--preset",
            "prototype",
            "--protocol",
            "flow-angle",
            "--duration",
            "3",
            "--record",
            s(out),
            "--quiet",
        ];
        args.extend_from_slice(extra);
        evdp(&args)
    };
    // the same file name (the rosbag2 metadata names the file)
    for sub in ["a", "b"] {
        std::fs::create_dir_all(d.join(sub)).expect("dir");
    }
    let (plain, def, bench) = (d.join("a/x.mcap"), d.join("b/x.mcap"), d.join("bench.mcap"));
    ok(&emulate(&plain, &[]));
    ok(&emulate(&def, &["--variant", "default"]));
    ok(&emulate(&bench, &["--variant", "prototype"]));
    assert_eq!(
        std::fs::read(&plain).expect("plain"),
        std::fs::read(&def).expect("def"),
        "--variant default changes nothing"
    );
    let truth = |p: &Path| {
        let r = read_all(p, ReadOptions::default()).expect("read");
        let a = r.attachment("truth.toml").expect("truth.toml");
        String::from_utf8(a.data.clone()).expect("utf-8")
    };
    assert!(!truth(&plain).contains("[variant]"));
    let t = truth(&bench);
    assert!(
        t.contains("[variant]")
            && t.contains("name = \"prototype\"")
            && t.contains("flow_lag_s = 0.03"),
        "{t}"
    );
    // the variant's samples differ from the default's
    assert_ne!(
        std::fs::read(&plain).expect("plain"),
        std::fs::read(&bench).expect("bench")
    );
    let o = emulate(&d.join("x.mcap"), &["--variant", "realistic"]);
    assert_eq!(o.status.code(), Some(2));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("realistic") && e.contains("prototype"), "{e}");
    // bad follow specifications are bad usage, naming the part
    for (spec, word) in [
        ("flow_a=follow", "flow_a"),
        ("case_temperature=maybe", "maybe"),
        ("case_temperature", "SIGNAL=follow|predict"),
    ] {
        let o = evdp(&["replay", s(&plain), "--quiet", "--follow", spec]);
        assert_eq!(o.status.code(), Some(2), "{spec}");
        let e = String::from_utf8_lossy(&o.stderr);
        assert!(e.contains(word), "{spec}: {e}");
    }
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn report_and_calibrate_follow_the_same_signals_as_replay() {
    // issue 13 item 1: "the same in replay, live and the calibration's replays, so calibrate,
    // replay and report agree": with the same --follow, the report's replay residuals are
    // replay's, and they change when the follow options change
    let d = dir("agree");
    let rec = d.join("bench.mcap");
    ok(&evdp(&[
        "rig",
        "emulate",
        "--preset",
        "prototype",
        "--protocol",
        "flow-angle",
        "--duration",
        "6",
        "--variant",
        "bench",
        "--record",
        s(&rec),
        "--quiet",
    ]));
    let replay_rms = |follow: &[&str]| {
        let out = d.join(format!("replay{}.json", follow.len()));
        let mut args = vec![
            "replay",
            s(&rec),
            "--preset",
            "prototype",
            "--quiet",
            "--summary",
            s(&out),
        ];
        args.extend_from_slice(follow);
        ok(&evdp(&args));
        let j = json(&out);
        (
            j["rms"]["flow_a_m3_s"].as_f64().expect("rms"),
            j["max_abs"]["flow_a_m3_s"].as_f64().expect("max"),
        )
    };
    let report_rms = |follow: &[&str]| {
        let out = d.join(format!("report{}", follow.len()));
        let mut args = vec![
            "report",
            s(&rec),
            "--preset",
            "prototype",
            "--no-refit",
            "--quiet",
            "--out",
            s(&out),
        ];
        args.extend_from_slice(follow);
        ok(&evdp(&args));
        let j = json(&out.join("summary.json"));
        let g = j["replay"]["generated"].as_object().expect("replay block");
        assert_eq!(g.len(), 1);
        let f = &g.values().next().expect("one")["flow_a_m3_s"];
        (
            f["rms"].as_f64().expect("rms"),
            f["max_abs"].as_f64().expect("max"),
            j["replay"]["follow"]["case_temperature"].clone(),
        )
    };
    let predict = ["--follow", "case_temperature=predict"];
    let (rp, mp) = replay_rms(&predict);
    let (qp, np, fp) = report_rms(&predict);
    let (rf, mf) = replay_rms(&[]);
    let (qf, nf, ff) = report_rms(&[]);
    eprintln!("flow_a residual rms: replay {rp:e} / report {qp:e} (predicted case temperature), replay {rf:e} / report {qf:e} (followed)");
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-9 * a.abs().max(b.abs());
    assert!(
        close(rp, qp) && close(mp, np),
        "predict: replay {rp} {mp}, report {qp} {np}"
    );
    assert!(
        close(rf, qf) && close(mf, nf),
        "follow: replay {rf} {mf}, report {qf} {nf}"
    );
    assert!(
        rp != rf,
        "the follow mode must change the residuals: {rp} vs {rf}"
    );
    assert_eq!(fp, serde_json::json!("predict"));
    assert_eq!(ff, serde_json::json!("follow"));
    // calibrate takes the same option (and rejects a bad one naming it)
    let o = evdp(&[
        "calibrate",
        s(&rec),
        "--preset",
        "prototype",
        "--follow",
        "flow_a=follow",
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("flow_a"));
    let _ = std::fs::remove_dir_all(&d);
}
