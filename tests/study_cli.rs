//! End-to-end tests of `evdp study` (the built binary). Each case runs a 7.4 s sweep and a 10 s
//! reference cycle (about 0.1-0.3 s of CPU), so the studies here are kept to a few cases.

mod common;

use common::evdp;
use serde_json::Value;
use std::path::PathBuf;
use std::process::Output;

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("evdp-study-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("tmp dir");
    d
}

fn ok(o: &Output) -> String {
    assert!(
        o.status.success(),
        "exit {:?}\nstdout:\n{}\nstderr:\n{}",
        o.status.code(),
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn read_json(p: &std::path::Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(p).expect("read json")).expect("parse json")
}

fn metric(case: &Value, key: &str) -> f64 {
    case["metrics"][key]
        .as_f64()
        .unwrap_or_else(|| panic!("metric {key} in {case}"))
}

#[test]
fn sensitivity_gear_ratio_resizes_the_motor_and_writes_table_json_and_html() {
    let d = tmp("sens");
    let out = d.join("out");
    let json = d.join("s.json");
    let o = evdp(&[
        "study",
        "sensitivity",
        "--preset",
        "evdp37kw",
        "--param",
        "gear_ratio",
        "--values",
        "1,2",
        "--out",
        out.to_str().expect("p"),
        "--json",
        json.to_str().expect("p"),
        "--quiet",
    ]);
    let stdout = ok(&o);
    for needle in [
        "Sensitivity study",
        "gear ratio [-]",
        "motor nominal torque T_mn [N m]",
        "EVDP mass [kg]",
        "worst gain 8-20 Hz [dB]",
        "moment criterion, met",
    ] {
        assert!(
            stdout.contains(needle),
            "stdout lacks `{needle}`:\n{stdout}"
        );
    }
    let v = read_json(&json);
    assert_eq!(
        v,
        read_json(&out.join("summary.json")),
        "--json and DIR/summary.json differ"
    );
    assert_eq!(v["study"], "sensitivity");
    assert_eq!(v["sizing_criterion"]["name"], "moment");
    let cases = v["cases"].as_array().expect("cases");
    assert_eq!(cases.len(), 2);
    assert_eq!(cases[0]["kind"], "baseline");
    assert_eq!(
        cases[0]["sizing"]["motor_torque_nominal_nm"].as_f64(),
        Some(0.386)
    );
    let s1 = &cases[1]["sizing"];
    assert_eq!(s1["met"], true, "{s1}");
    assert!(s1["rel_error"].as_f64().expect("rel").abs() <= 1e-6, "{s1}");
    let t1 = s1["motor_torque_nominal_nm"].as_f64().expect("t");
    assert!(t1 > 0.15 && t1 < 0.3, "ratio 2 motor {t1} N m");
    // equal peak actuator moment, re-derived and re-run
    let (m0, m1) = (
        metric(&cases[0], "moment_peak_nm"),
        metric(&cases[1], "moment_peak_nm"),
    );
    assert!(((m1 - m0) / m0).abs() <= 1e-6, "{m0} vs {m1}");
    assert_eq!(metric(&cases[1], "gear_ratio"), 2.0);
    assert!(metric(&cases[1], "mass_motor_kg") < metric(&cases[0], "mass_motor_kg"));
    assert!(metric(&cases[1], "mass_gear_kg") > 0.0);
    for c in cases {
        let e = metric(c, "efficiency_full_load");
        assert!(e > 0.5 && e < 1.0, "{e}");
        assert!(metric(c, "sweep_worst_gain_db") < 1.0);
        assert!(c["metrics"]["tracking_max_rad"].is_number());
    }
    assert!(v["aggregates"]["mass_total_kg"]["deviation_from_reference"]["reference"].is_number());
    let html = std::fs::read_to_string(out.join("index.html")).expect("html");
    assert!(
        html.starts_with("<!DOCTYPE html>") && html.matches("<svg").count() >= 10,
        "html"
    );
    assert!(html.contains("worst gain 8-20 Hz") && html.contains("[dB]"));
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn sensitivity_plain_sweep_of_another_active_key() {
    let o = evdp(&[
        "study",
        "sensitivity",
        "--param",
        "motor_torque_nominal_nm",
        "--values",
        "0.386",
        "--no-bandwidth-probe",
        "--quiet",
    ]);
    let stdout = ok(&o);
    assert!(stdout.contains("motor_torque_nominal_nm"), "{stdout}");
}

#[test]
fn uncertainty_corners_with_alias() {
    let d = tmp("corners");
    let json = d.join("u.json");
    let o = evdp(&[
        "study",
        "uncertainty",
        "--param",
        "motor.inertia",
        "--spread",
        "0.2",
        "--no-bandwidth-probe",
        "--json",
        json.to_str().expect("p"),
        "--quiet",
    ]);
    let stdout = ok(&o);
    assert!(
        stdout.contains("P1-") && stdout.contains("P1+") && stdout.contains("nom"),
        "{stdout}"
    );
    let v = read_json(&json);
    assert_eq!(v["mode"], "corners");
    assert_eq!(v["params"][0], "motor.inertia_kgm2");
    let cases = v["cases"].as_array().expect("cases");
    assert_eq!(cases.len(), 3);
    let heads: Vec<&str> = cases
        .iter()
        .map(|c| c["header"].as_str().expect("h"))
        .collect();
    assert_eq!(heads, ["nom", "P1-", "P1+"]);
    let j: Vec<f64> = cases
        .iter()
        .map(|c| metric(c, "motor_inertia_kgm2"))
        .collect();
    assert!(
        (j[1] / j[0] - 0.8).abs() < 1e-12 && (j[2] / j[0] - 1.2).abs() < 1e-12,
        "{j:?}"
    );
    // the controller stays nominal: the mass budget and the motor torque rating do not move
    for c in cases {
        assert_eq!(
            metric(c, "mass_total_kg"),
            metric(&cases[0], "mass_total_kg")
        );
    }
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn monte_carlo_same_seed_gives_identical_json_whatever_the_thread_count() {
    let d = tmp("mc");
    let (a, b) = (d.join("a.json"), d.join("b.json"));
    let run = |p: &PathBuf, jobs: &str| {
        ok(&evdp(&[
            "study",
            "uncertainty",
            "--param",
            "motor.kt,motor.inertia",
            "--spread",
            "0.2",
            "--samples",
            "4",
            "--seed",
            "11",
            "--no-bandwidth-probe",
            "--jobs",
            jobs,
            "--json",
            p.to_str().expect("p"),
            "--quiet",
        ]))
    };
    let stdout = run(&a, "1");
    run(&b, "2");
    let (ta, tb) = (
        std::fs::read_to_string(&a).expect("a"),
        std::fs::read_to_string(&b).expect("b"),
    );
    assert_eq!(ta, tb, "same seed, different JSON");
    for needle in ["Monte Carlo", "p5", "p50", "p95", "std"] {
        assert!(stdout.contains(needle), "stdout lacks {needle}:\n{stdout}");
    }
    let v: Value = serde_json::from_str(&ta).expect("json");
    assert_eq!(v["seed"], 11);
    let cases = v["cases"].as_array().expect("cases");
    assert_eq!(cases.len(), 5);
    assert_eq!(cases[0]["kind"], "nominal");
    for c in &cases[1..] {
        for f in c["factors"].as_array().expect("f") {
            let f = f.as_f64().expect("f");
            assert!((0.8..1.2).contains(&f), "{f}");
        }
    }
    let st = &v["aggregates"]["motor_kt_nm_a"]["stats"];
    assert_eq!(st["n"], 4);
    for k in ["min", "p5", "p50", "p95", "max", "mean", "std"] {
        assert!(st[k].is_number(), "{k}: {st}");
    }
    let _ = std::fs::remove_dir_all(&d);
}

fn bad(args: &[&str], needles: &[&str]) {
    let o = evdp(args);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(
        o.status.code(),
        Some(2),
        "{args:?}: exit {:?}, stderr: {err}",
        o.status.code()
    );
    for n in needles {
        assert!(err.contains(n), "{args:?}: stderr lacks `{n}`:\n{err}");
    }
}

#[test]
fn bad_inputs_exit_2_with_a_message_naming_the_input() {
    bad(
        &[
            "study",
            "sensitivity",
            "--param",
            "gear_ratioo",
            "--values",
            "1,2",
        ],
        &[
            "gear_ratioo",
            "gear_ratio",
            "ballscrew_lead_m",
            "motor_torque_nominal_nm",
        ],
    );
    bad(
        &[
            "study",
            "sensitivity",
            "--param",
            "gear_ratio",
            "--values",
            "1,two,3",
        ],
        &["`two`", "not a finite number"],
    );
    bad(
        &[
            "study",
            "sensitivity",
            "--param",
            "gear_ratio",
            "--values",
            "",
        ],
        &["--values", "empty"],
    );
    bad(
        &[
            "study",
            "sensitivity",
            "--param",
            "gear_ratio",
            "--values",
            "1,,2",
        ],
        &["empty item"],
    );
    bad(
        &[
            "study",
            "sensitivity",
            "--param",
            "gear_ratio",
            "--values",
            "0.5",
        ],
        &["gear_ratio", "0.5", ">= 1"],
    );
    bad(
        &[
            "study",
            "sensitivity",
            "--param",
            "ballscrew_lead_m",
            "--values",
            "0.005",
            "--sizing",
            "moment",
        ],
        &["--sizing", "gear_ratio"],
    );
    bad(
        &["study", "uncertainty", "--param", "motor.ktt"],
        &["motor.ktt", "motor.kt", "valid names", "controller.{"],
    );
    bad(
        &["study", "uncertainty", "--param", "motor.kt,"],
        &["empty name"],
    );
    bad(
        &[
            "study",
            "uncertainty",
            "--param",
            "motor.kt",
            "--spread",
            "1.5",
        ],
        &["--spread 1.5", "0 < spread < 1"],
    );
    bad(
        &[
            "study",
            "uncertainty",
            "--param",
            "motor.kt",
            "--spread",
            "0",
        ],
        &["--spread 0"],
    );
    bad(
        &[
            "study",
            "uncertainty",
            "--param",
            "motor.kt",
            "--spread",
            "-0.2",
        ],
        &["--spread -0.2"],
    );
    bad(
        &[
            "study",
            "uncertainty",
            "--param",
            "motor.kt",
            "--samples",
            "0",
        ],
        &["--samples 0"],
    );
    bad(
        &[
            "study",
            "uncertainty",
            "--param",
            "motor.kt",
            "--samples",
            "many",
        ],
        &["--samples"],
    );
    bad(
        &["study", "uncertainty", "--param", "motor.kt,motor.kt"],
        &["twice"],
    );
    bad(
        &[
            "study",
            "uncertainty",
            "--param",
            "motor.kt",
            "--preset",
            "nope",
        ],
        &["nope", "evdp37kw"],
    );
}
