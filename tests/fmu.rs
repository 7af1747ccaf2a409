//! End-to-end tests of `evdp fmu export` (issue 17) against independent FMU importers:
//! FMPy (`validate_fmu`, `simulate_fmu`, its FMU2Slave class) and libcosimpy (the Open
//! Simulation Platform's libcosim, a second importer; see the README for why not OMSimulator).
//! The Python side is `fmu/py/check_fmu.py`; `EVDP_PYTHON` names the interpreter, and under
//! `EVDP_REQUIRE_PYTHON=1` a missing module is a failure, otherwise a skip.
//!
//! How the same inputs reach both: the test writes the reference duty's inputs at every twin
//! step (`twin::sim::inputs_at` at t = k dt, exactly what `evdp simulate` feeds the model) to a
//! CSV; FMPy's `simulate_fmu` drives the FMU with it at a communication step of one twin step
//! (its linear interpolation returns a row's value exactly at the row's time), and its output
//! at t = (k+1) dt is compared with `evdp simulate --csv --csv-interval <dt>` row k.

mod common;

use common::{evdp, s};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("evdp-fmu-{}-{name}", std::process::id()));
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

fn export(d: &Path, extra: &[&str]) -> PathBuf {
    let f = d.join("evdp.fmu");
    let mut args = vec!["fmu", "export", "--out", s(&f)];
    args.extend_from_slice(extra);
    ok(&evdp(&args));
    f
}

/// Run `check_fmu.py ARGS`; its JSON, or None when skipped.
fn check(args: &[&str]) -> Option<serde_json::Value> {
    let py = std::env::var("EVDP_PYTHON").unwrap_or_else(|_| "python3".into());
    let required = std::env::var("EVDP_REQUIRE_PYTHON").is_ok_and(|v| v == "1");
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("fmu/py/check_fmu.py");
    match Command::new(&py).arg(&script).args(args).output() {
        Ok(o) if o.status.code() == Some(3) || o.status.code().is_none() => {
            assert!(
                !required,
                "python modules missing for {py} (exit {:?}): {}",
                o.status.code(),
                String::from_utf8_lossy(&o.stderr)
            );
            eprintln!("skipped: {}", String::from_utf8_lossy(&o.stderr));
            None
        }
        Ok(o) => {
            let out = String::from_utf8_lossy(&o.stdout);
            assert!(
                o.status.success(),
                "check_fmu.py {args:?} failed: {out}\n{}",
                String::from_utf8_lossy(&o.stderr)
                    .lines()
                    .filter(|l| !l.contains("[debug]") && !l.contains("[info]"))
                    .collect::<Vec<_>>()
                    .join("\n")
            );
            // the importers may print their own lines: the result is the last JSON line
            let last = out
                .lines()
                .rfind(|l| l.starts_with("{\"ok\""))
                .unwrap_or("");
            Some(serde_json::from_str(last).expect("checker JSON"))
        }
        Err(e) => {
            assert!(!required, "cannot run {py}: {e}");
            eprintln!("skipped: cannot run {py}: {e}");
            None
        }
    }
}

/// The reference duty's inputs at every twin step, as FMPy reads them.
fn write_inputs(path: &Path, duration_s: f64) -> (f64, usize) {
    use twin::duty::DutyCycle;
    let duty = DutyCycle::load("evdp37kw-reference").expect("duty");
    let cfg = twin::params::Config::preset("evdp37kw").expect("preset");
    let mp = twin::params::estimate(&cfg).expect("params");
    let model = twin::model::Evdp::new(&mp).expect("model");
    let dt = model.dt;
    let n = (duration_s / dt).round() as usize;
    let mut t = String::with_capacity(n * 120);
    t.push_str(&format!(
        "#{{\"initial_temperature_k\": {:e}, \"hold_temperatures\": {}}}\n",
        duty.initial_temperature_k(),
        duty.hold_temperatures()
    ));
    t.push_str("time,angle_cmd_rad,shaft_speed_rad_s,load_pressure_pa,boost_pressure_pa,ambient_temperature_k\n");
    for k in 0..n {
        let tk = k as f64 * dt;
        let i = twin::sim::inputs_at(&duty, tk);
        t.push_str(&format!(
            "{tk:e},{:e},{:e},{:e},{:e},{:e}\n",
            i.angle_cmd_rad,
            i.shaft_speed_rad_s,
            i.load_pressure_pa,
            i.boost_pressure_pa,
            i.ambient_k
        ));
    }
    std::fs::write(path, t).expect("write inputs");
    (dt, n)
}

#[test]
fn fmpy_validates_and_simulates_the_reference_duty_as_evdp_simulate_does() {
    let d = dir("compare");
    let fmu = export(&d, &["--preset", "evdp37kw"]);
    // 0-2.3 s: the full-load start, three edges of the 5 Hz square wave and the load ramp
    let duration = 2.3;
    let inputs = d.join("inputs.csv");
    let (dt, n) = write_inputs(&inputs, duration);
    let sim = d.join("sim.csv");
    ok(&evdp(&[
        "simulate",
        "--preset",
        "evdp37kw",
        "--duty",
        "evdp37kw-reference",
        "--duration",
        &duration.to_string(),
        "--csv",
        s(&sim),
        "--csv-interval",
        &format!("{dt:e}"),
        "--no-bandwidth-probe",
        "--quiet",
        "--summary",
        s(&d.join("summary.json")),
    ]));
    let Some(r) = check(&["compare", s(&fmu), s(&inputs), s(&sim)]) else {
        let _ = std::fs::remove_dir_all(&d);
        return;
    };
    assert_eq!(r["ok"], true, "{r}");
    assert_eq!(r["instants"].as_u64(), Some(n as u64), "{r}");
    assert_eq!(r["fields"].as_u64(), Some(39), "{r}");
    let e = r["max_rel_err"].as_f64().expect("max_rel_err");
    assert!(e <= 1e-9, "{r}");
    eprintln!("FMPy vs evdp simulate over {n} instants: max relative difference {e:e}");
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn fmu_state_save_run_restore_rerun_is_identical() {
    let d = dir("state");
    let fmu = export(&d, &["--preset", "evdp37kw"]);
    if let Some(r) = check(&["state", s(&fmu)]) {
        assert_eq!(r["ok"], true, "{r}");
    }
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn two_instances_in_one_process_stay_independent() {
    let d = dir("instances");
    let fmu = export(&d, &["--preset", "evdp37kw"]);
    if let Some(r) = check(&["instances", s(&fmu)]) {
        assert_eq!(r["ok"], true, "{r}");
    }
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn fmi_errors_go_to_the_logger_and_the_status() {
    let d = dir("errors");
    let fmu = export(&d, &["--preset", "evdp37kw"]);
    if let Some(r) = check(&["errors", s(&fmu)]) {
        assert_eq!(r["ok"], true, "{r}");
    }
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn libcosim_runs_the_fmu_as_a_second_importer() {
    let d = dir("libcosim");
    let fmu = export(&d, &["--preset", "prototype"]);
    if let Some(r) = check(&["libcosim", s(&fmu)]) {
        assert_eq!(r["ok"], true, "{r}");
    }
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn export_from_a_config_file_and_bad_input() {
    let d = dir("cli");
    let cfg = d.join("c.toml");
    std::fs::write(&cfg, "preset = \"prototype\"\n[active]\ngear_ratio = 2.0\n").unwrap();
    let f = export(&d, &["--config", s(&cfg)]);
    let bytes = std::fs::read(&f).unwrap();
    assert!(bytes.starts_with(b"PK"), "a zip archive");
    // the configuration travels verbatim
    assert!(bytes.windows(16).any(|w| w == b"resources/config"));
    // bad input: exit 2 with the message of `evdp params`
    std::fs::write(&cfg, "preset = \"prototype\"\n[active]\ngear_ratio = 0.5\n").unwrap();
    let o = evdp(&[
        "fmu",
        "export",
        "--config",
        s(&cfg),
        "--out",
        s(&d.join("x.fmu")),
    ]);
    assert_eq!(o.status.code(), Some(2));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("gear_ratio") && e.contains(">= 1"), "{e}");
    assert!(!d.join("x.fmu").exists());
    let o = evdp(&["fmu", "export", "--out", s(&d.join("x.fmu")), "--fmi", "3"]);
    assert_eq!(o.status.code(), Some(2));
    let o = evdp(&[
        "fmu",
        "export",
        "--out",
        s(&d.join("x.fmu")),
        "--library",
        s(&cfg),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("not the FMU library"));
    // the output may not replace an input
    std::fs::write(&cfg, "preset = \"prototype\"\n[active]\ngear_ratio = 2.0\n").unwrap();
    let o = evdp(&["fmu", "export", "--config", s(&cfg), "--out", s(&cfg)]);
    assert_ne!(o.status.code(), Some(0));
    assert!(std::fs::read_to_string(&cfg)
        .unwrap()
        .contains("gear_ratio"));
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn a_missing_library_is_a_clear_error() {
    // the program copied away from its target directory finds no libevdp_fmu.so beside it
    let d = dir("nolib");
    let exe = d.join("evdp");
    std::fs::copy(env!("CARGO_BIN_EXE_evdp"), &exe).expect("copy evdp");
    let o = Command::new(&exe)
        .args(["fmu", "export", "--preset", "prototype", "--out"])
        .arg(d.join("x.fmu"))
        .env_remove("EVDP_FMU_LIBRARY")
        .output()
        .expect("run evdp");
    assert_eq!(o.status.code(), Some(1));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("libevdp_fmu.so was not found") && e.contains("--library"),
        "{e}"
    );
    assert!(!d.join("x.fmu").exists());
    let _ = std::fs::remove_dir_all(&d);
}
