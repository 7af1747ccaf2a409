//! End-to-end tests of the `evdp` binary: the CONTRACT.md commands and keys, and bad input.

mod common;

use common::evdp;
use std::path::PathBuf;
use std::process::Output;

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("evdp-cli-{}", std::process::id()));
    std::fs::create_dir_all(&d).expect("tmp dir");
    d.join(name)
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).to_string()
}

#[test]
fn params_json_has_the_contract_fields() {
    let o = evdp(&["params", "--preset", "evdp37kw", "--format", "json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("json");
    let params = v["params"].as_array().expect("params array");
    assert!(params.len() > 100);
    for p in params {
        for k in ["name", "value", "unit", "class", "source"] {
            assert!(p.get(k).is_some(), "entry lacks {k}: {p}");
        }
        let class = p["class"].as_str().expect("class");
        assert!(
            ["active", "driven", "empirical"].contains(&class),
            "{class}"
        );
    }
    let m = v["mass_total_kg"].as_f64().expect("mass");
    assert!((m / 10.82 - 1.0).abs() < 0.10, "mass {m}");
    assert!(v["mass"]["pump_kg"].as_f64().expect("pump mass") > 5.0);
    // every class occurs, and the seed's ball screw is selected from the catalogue
    for c in ["active", "driven", "empirical"] {
        assert!(params.iter().any(|p| p["class"] == c), "no {c} entry");
    }
    let ca = params
        .iter()
        .find(|p| p["name"] == "screw.ca_n")
        .expect("screw.ca_n");
    assert!(ca["source"].as_str().expect("src").contains("R12-05K4"));
}

#[test]
fn params_toml_round_trips_through_config() {
    let o = evdp(&["params", "--preset", "prototype", "--format", "toml"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let f = tmp("proto.toml");
    std::fs::write(&f, &o.stdout).expect("write");
    let a = evdp(&[
        "params",
        "--config",
        f.to_str().expect("path"),
        "--format",
        "json",
    ]);
    let b = evdp(&["params", "--preset", "prototype", "--format", "json"]);
    assert!(a.status.success(), "{}", stderr(&a));
    let (va, vb): (serde_json::Value, serde_json::Value) = (
        serde_json::from_slice(&a.stdout).expect("a"),
        serde_json::from_slice(&b.stdout).expect("b"),
    );
    let vals = |v: &serde_json::Value| {
        v["params"]
            .as_array()
            .expect("p")
            .iter()
            .map(|p| (p["name"].to_string(), p["value"].as_f64().expect("v")))
            .collect::<Vec<_>>()
    };
    let (xa, xb) = (vals(&va), vals(&vb));
    assert_eq!(xa.len(), xb.len());
    for ((na, a), (nb, b)) in xa.iter().zip(&xb) {
        assert_eq!(na, nb);
        assert!(
            (a - b).abs() <= 1e-9 * b.abs().max(1e-300),
            "{na}: {a} vs {b}"
        );
    }
}

#[test]
fn table_format_lists_units_and_sources() {
    let o = evdp(&["params", "--preset", "evdp37kw"]);
    assert!(o.status.success());
    let s = String::from_utf8_lossy(&o.stdout);
    assert!(s.contains("motor.kt") && s.contains("N m/A") && s.contains("scaling law"));
    assert!(s.contains("mass_total_kg"));
}

#[test]
fn simulate_sweep_writes_the_contract_summary() {
    let f = tmp("sweep.json");
    let csv = tmp("sweep.csv");
    let o = evdp(&[
        "simulate",
        "--preset",
        "evdp37kw",
        "--duty",
        "sweep-8-20hz",
        "--summary",
        f.to_str().expect("p"),
        "--csv",
        csv.to_str().expect("p"),
        "--quiet",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&f).expect("read")).expect("json");
    for k in [
        "duration_s",
        "step_s",
        "mass_total_kg",
        "efficiency_total",
        "losses_w",
        "temperature_peak_k",
        "tracking",
        "frf",
        "life_h",
        "reliability_at_50000h",
    ] {
        assert!(v.get(k).is_some(), "summary lacks {k}");
    }
    for k in ["worst_gain_db", "worst_phase_deg", "bandwidth_hz"] {
        assert!(v["frf"][k].is_number(), "frf.{k} missing: {}", v["frf"]);
    }
    assert!(v["frf"]["bandwidth_hz"].as_f64().expect("bw") > 20.0);
    for n in [
        "drain",
        "heat_sink",
        "winding",
        "port_a",
        "port_b",
        "transmission",
        "motor_volume",
        "motor_shell",
        "pump_housing",
    ] {
        assert!(
            v["temperature_peak_k"][n].is_number(),
            "no peak temperature for {n}"
        );
    }
    for k in ["max_abs_error_rad", "rms_error_rad"] {
        assert!(v["tracking"].get(k).is_some());
    }
    let text = std::fs::read_to_string(&csv).expect("csv");
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().expect("header").split(',').collect();
    assert!(
        header.contains(&"flow_a_m3_s")
            && header.contains(&"efficiency_total")
            && header.contains(&"t_drain_k")
    );
    let row: Vec<&str> = lines.next().expect("row").split(',').collect();
    assert_eq!(row.len(), header.len());
    assert!(lines.count() > 500);
}

#[test]
fn simulate_reference_duty_summary_has_full_and_part_load() {
    let f = tmp("ref.json");
    let o = evdp(&[
        "simulate",
        "--preset",
        "evdp37kw",
        "--duty",
        "evdp37kw-reference",
        "--duration",
        "20",
        "--summary",
        f.to_str().expect("p"),
        "--quiet",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&f).expect("read")).expect("json");
    for k in ["full_load", "part_load"] {
        assert!(v["efficiency_total"][k].as_f64().expect("eff") > 0.3, "{k}");
        assert!(v["losses_w"][k].as_f64().expect("loss") > 100.0);
    }
    assert!(v["life_h"]["ball_screw"].is_number() && v["life_h"]["pump"].is_number());
    assert!(v["reliability_at_50000h"]["evdp"].as_f64().expect("r") <= 1.0);
}

fn expect_bad(args: &[&str], needles: &[&str]) {
    let o = evdp(args);
    assert_eq!(
        o.status.code(),
        Some(2),
        "{args:?} should exit 2; stderr: {}",
        stderr(&o)
    );
    let e = stderr(&o);
    assert!(!e.contains("panicked"), "{e}");
    for n in needles {
        assert!(e.contains(n), "{args:?}: stderr `{e}` lacks `{n}`");
    }
}

fn write_config(name: &str, from: &str, to: &str) -> String {
    let base = "name = \"t\"\n[active]\npistons = 9\ndisplacement_max_m3_per_rev = 12.3e-6\nswash_angle_max_deg = 18.0\nspeed_nominal_rpm = 7000.0\npressure_nominal_pa = 28e6\nmotor_torque_nominal_nm = 0.386\nmotor_voltage_nominal_v = 28.0\ngear_ratio = 1.0\nballscrew_lead_m = 0.005\n";
    assert!(base.contains(from), "{from}");
    let f = tmp(name);
    std::fs::write(&f, base.replacen(from, to, 1)).expect("write");
    f.to_str().expect("p").to_string()
}

#[test]
fn bad_parameter_files_exit_2_naming_field_value_unit() {
    let c = write_config(
        "unknown.toml",
        "pistons = 9\n",
        "pistons = 9\npistonz = 3\n",
    );
    expect_bad(&["params", "--config", &c], &["unknown.toml", "pistonz"]);
    let c = write_config("missing.toml", "gear_ratio = 1.0\n", "");
    expect_bad(&["params", "--config", &c], &["gear_ratio", "missing"]);
    let c = write_config(
        "negdisp.toml",
        "displacement_max_m3_per_rev = 12.3e-6",
        "displacement_max_m3_per_rev = -12.3e-6",
    );
    expect_bad(
        &["params", "--config", &c],
        &["displacement_max_m3_per_rev", "-0.0000123", "m^3/rev"],
    );
    let c = write_config(
        "angle90.toml",
        "swash_angle_max_deg = 18.0",
        "swash_angle_max_deg = 90.0",
    );
    expect_bad(
        &["params", "--config", &c],
        &["swash_angle_max_deg", "90", "deg", "< 90"],
    );
    let c = write_config("gear.toml", "gear_ratio = 1.0", "gear_ratio = 0.8");
    expect_bad(&["params", "--config", &c], &["gear_ratio", "0.8", ">= 1"]);
    let c = write_config(
        "override.toml",
        "ballscrew_lead_m = 0.005\n",
        "ballscrew_lead_m = 0.005\n[overrides]\n\"motor.kkt\" = 1.0\n",
    );
    expect_bad(&["params", "--config", &c], &["motor.kkt", "motor.kt"]);
    expect_bad(
        &["params", "--config", "/nonexistent/x.toml"],
        &["/nonexistent/x.toml"],
    );
    expect_bad(
        &["params", "--preset", "nosuch"],
        &["nosuch", "evdp37kw", "prototype"],
    );
}

#[test]
fn bad_duty_files_exit_2_naming_the_segment() {
    let f = tmp("negdur.toml");
    let text = String::from_utf8(evdp(&["duty", "flow-angle"]).stdout).expect("utf8");
    assert!(
        text.contains("dwell_s = 1.5"),
        "flow-angle template changed"
    );
    let seg = "{ kind = \"constant\", duration_s = -1.5, angle_deg = 3.0 },\n  { kind = \"steps\"";
    std::fs::write(&f, text.replacen("{ kind = \"steps\"", seg, 1)).expect("write");
    expect_bad(
        &[
            "simulate",
            "--preset",
            "prototype",
            "--duty",
            f.to_str().expect("p"),
        ],
        &["negdur.toml", "duration_s", "-1.5", "s"],
    );
    expect_bad(
        &[
            "simulate",
            "--preset",
            "prototype",
            "--duty",
            "no-such-duty",
        ],
        &["no-such-duty", "evdp37kw-reference"],
    );
    // a duty beyond the pump's maximum angle
    let f = tmp("toofar.toml");
    std::fs::write(&f, text.replacen("15.0, 18.0]", "15.0, 25.0]", 1)).expect("write");
    expect_bad(
        &[
            "simulate",
            "--preset",
            "prototype",
            "--duty",
            f.to_str().expect("p"),
        ],
        &["25"],
    );
    expect_bad(
        &[
            "simulate",
            "--preset",
            "prototype",
            "--duty",
            "flow-angle",
            "--duration=-3",
        ],
        &["--duration", "-3"],
    );
    // a duty with no load
    let f = tmp("noload.toml");
    std::fs::write(&f, text.replacen("load_pressure_mpa = 3.5\n", "", 1)).expect("write");
    expect_bad(
        &[
            "simulate",
            "--preset",
            "prototype",
            "--duty",
            f.to_str().expect("p"),
        ],
        &["noload.toml", "load_pressure"],
    );
}

#[test]
fn rainflow_cli_counts_the_astm_example() {
    let f = tmp("astm.txt");
    std::fs::write(&f, "-2\n1\n-3\n5\n-1\n3\n-4\n4\n-2\n").expect("write");
    let o = evdp(&["rainflow", f.to_str().expect("p")]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: Vec<serde_json::Value> = serde_json::from_slice(&o.stdout).expect("json");
    let mut by_range = std::collections::BTreeMap::<i64, f64>::new();
    for c in &v {
        *by_range
            .entry(c["range"].as_f64().expect("r") as i64)
            .or_default() += c["count"].as_f64().expect("c");
    }
    let expected: std::collections::BTreeMap<i64, f64> =
        [(3, 0.5), (4, 1.5), (6, 0.5), (8, 1.0), (9, 0.5)]
            .into_iter()
            .collect();
    assert_eq!(by_range, expected);
    let e = tmp("empty.txt");
    std::fs::write(&e, "").expect("write");
    expect_bad(&["rainflow", e.to_str().expect("p")], &["empty"]);
    let n = tmp("nonnum.txt");
    std::fs::write(&n, "1\n2\nabc\n").expect("write");
    expect_bad(&["rainflow", n.to_str().expect("p")], &["line 3", "abc"]);
}

#[test]
fn help_explains_every_command() {
    let o = evdp(&["--help"]);
    let s = String::from_utf8_lossy(&o.stdout);
    for c in [
        "params",
        "simulate",
        "study",
        "rainflow",
        "seed-table",
        "duty",
    ] {
        assert!(s.contains(c), "--help lacks {c}");
    }
    let o = evdp(&["simulate", "--help"]);
    let s = String::from_utf8_lossy(&o.stdout);
    assert!(s.contains("--duty") && s.contains("--summary") && s.contains("--csv"));
}
