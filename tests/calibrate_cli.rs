//! `evdp calibrate`, `evdp report` and `evdp demo` end to end (issue 5): CONTRACT.md keys, the
//! fitted overlay is a configuration `--config` accepts, bad input exits 2 with a message that
//! names what is missing and which data fixes it.

mod common;

use common::{emulate, evdp, s};
use std::path::PathBuf;

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("evdp-calib-cli-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&d).expect("tmp");
    d
}

#[test]
fn calibrate_writes_the_contract_keys_and_an_overlay_config_accepts() {
    let d = tmp("calibrate");
    let fa = emulate(&d, "flow-angle", &[]);
    let fp = emulate(&d, "flow-pressure", &[]);
    let (out, sum) = (d.join("fitted.toml"), d.join("summary.json"));
    let o = evdp(&[
        "calibrate",
        s(&fa),
        s(&fp),
        "--out",
        s(&out),
        "--summary",
        s(&sum),
        "--quiet",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&sum).expect("summary")).expect("json");
    for c in ["leakage_coefficient_m3", "friction_coefficient_m3"] {
        let e = &v["pump"][c];
        for k in [
            "value",
            "std_error",
            "before",
            "after",
            "residual_rms_before",
            "residual_rms_after",
        ] {
            assert!(e[k].is_number(), "pump.{c}.{k} in {e}");
        }
        assert!(e["residual_rms_after"].as_f64() < e["residual_rms_before"].as_f64());
    }
    // default truth: leakage x1.30, friction x0.80
    let ratio = |c: &str| {
        v["pump"][c]["value"].as_f64().expect("v") / v["pump"][c]["before"].as_f64().expect("b")
    };
    assert!(
        (ratio("leakage_coefficient_m3") / 1.30 - 1.0).abs() < 0.03,
        "{}",
        ratio("leakage_coefficient_m3")
    );
    assert!(
        (ratio("friction_coefficient_m3") / 0.80 - 1.0).abs() < 0.03,
        "{}",
        ratio("friction_coefficient_m3")
    );
    assert!(v["not_fitted"]
        .as_array()
        .expect("list")
        .iter()
        .any(|n| n["fit"] == "motor"));
    // the overlay is a configuration every command accepts
    let o = evdp(&["params", "--config", s(&out), "--format", "json"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let p: serde_json::Value = serde_json::from_slice(&o.stdout).expect("params json");
    let e = p["params"]
        .as_array()
        .expect("params")
        .iter()
        .find(|x| x["name"] == "pump.leakage_coefficient_m3")
        .expect("E_pv");
    assert_eq!(
        e["value"].as_f64(),
        v["pump"]["leakage_coefficient_m3"]["value"].as_f64()
    );
    let text = std::fs::read_to_string(&out).expect("fitted");
    assert!(
        !text.lines().any(|l| l.starts_with("preset")),
        "preset-free overlay"
    );
    // without --out the overlay goes to stdout
    let o = evdp(&["calibrate", s(&fa), s(&fp), "--quiet"]);
    assert!(o.status.success() && String::from_utf8_lossy(&o.stdout).contains("[overrides]"));
    // report with that overlay
    let rep = d.join("report");
    let o = evdp(&[
        "report",
        s(&fa),
        s(&fp),
        "--fitted",
        s(&out),
        "--out",
        s(&rep),
        "--quiet",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(rep.join("summary.json")).expect("summary"))
            .expect("json");
    assert_eq!(
        r["verdict"]["flow"], "pass",
        "{}",
        r["flow"]["max_error_fraction_of_full_flow"]
    );
    assert!(
        r["flow"]["max_error_fraction_of_full_flow"]
            .as_f64()
            .expect("f")
            < 0.01
    );
    assert!(rep.join("index.html").is_file());
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn bad_input_exits_2_and_says_what_is_missing() {
    let d = tmp("bad");
    let fa = emulate(&d, "flow-angle", &[]);
    // leakage from flow-angle alone: no pressure range
    let o = evdp(&["calibrate", s(&fa), "--fit", "leakage"]);
    assert_eq!(o.status.code(), Some(2));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("leakage") && e.contains("flow-pressure"), "{e}");
    // the motor fit without a sweep
    let o = evdp(&["calibrate", s(&fa), "--fit", "motor"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("frequency-sweep"));
    // a sweep cut before the upper dwells is too short
    let fs = emulate(
        &d,
        "frequency-sweep",
        &["--duration", "170", "--rate-hz", "250"],
    );
    let o = evdp(&["calibrate", s(&fs), "--fit", "motor"]);
    assert_eq!(
        o.status.code(),
        Some(2),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("motor.kt") && e.contains("frequency sweep"),
        "{e}"
    );
    // unknown fit names, missing files, files that are not MCAP
    let o = evdp(&["calibrate", s(&fa), "--fit", "lekage"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("leakage"));
    let o = evdp(&["calibrate", "/nonexistent/x.mcap"]);
    assert_eq!(o.status.code(), Some(2));
    let junk = d.join("junk.mcap");
    std::fs::write(&junk, b"not an mcap").expect("junk");
    let o = evdp(&["calibrate", s(&junk)]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("junk.mcap"));
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn demo_runs_on_the_bundled_samples_and_says_where_the_report_is() {
    let samples = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("recordings/samples");
    if !samples.join("frequency-sweep.mcap").is_file() {
        panic!("recordings/samples/*.mcap are missing (see recordings/samples/README.md)");
    }
    let d = tmp("demo");
    let o = evdp(&["demo", "--out", s(&d), "--quiet"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let out = String::from_utf8_lossy(&o.stdout);
    let page = d.join("report").join("index.html");
    assert!(
        out.contains(&format!("report: {}", page.display())),
        "{out}"
    );
    for f in [
        "fitted.toml",
        "calibration.json",
        "report/summary.json",
        "replay-generated/frequency-sweep.mcap",
        "replay-refitted/flow-pressure.mcap",
    ] {
        assert!(d.join(f).is_file(), "{f}");
    }
    let r: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(d.join("report/summary.json")).expect("summary"),
    )
    .expect("json");
    assert_eq!(
        (r["verdict"]["flow"].as_str(), r["verdict"]["frf"].as_str()),
        (Some("pass"), Some("pass")),
        "{}",
        r["verdict"]
    );
    let c: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("calibration.json")).expect("cal"))
            .expect("json");
    assert!(c["motor"]["kt"]["value"].is_number() && c["ball_screw_sn"]["slope"].is_number());
    let _ = std::fs::remove_dir_all(&d);
}
