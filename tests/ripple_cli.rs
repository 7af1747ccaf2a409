//! Per-piston ripple (issue 12 item 5) end to end: `evdp simulate` with the per-piston option at
//! the prototype's nominal point (18 deg, 21 MPa, 7000 rpm, temperatures held), the CSV at every
//! mechanical step (5 kHz), and numpy's FFT of it (tests/py/ripple_fft.py) as the independent
//! reference: the flow, the port pressure and the swashplate moment ripple at 2 z n (z = 7 is odd:
//! the pistons entering and leaving the kidneys alternate, so the ripple period is half the piston
//! pitch; the z n component vanishes by symmetry), and their amplitudes converge under halving
//! of `numerics.piston_substep_s` (40, 20, 10 us). Two circuits: the default one (port volume
//! against the stiff load valve, time constant about 1 us: the pressure follows the flow
//! quasi-statically) and a compliant line (1 L at port A, a 2 MPa load-valve override: time
//! constant about 1.5 ms, longer than the 0.61 ms ripple period), where the mechanical step alone
//! (one sub-step of 200 us) misses the pressure amplitude by more than 5 %.
//!
//! Python is `$EVDP_PYTHON` (default `python3`); without numpy the test prints `skipped` and
//! passes, unless `EVDP_REQUIRE_PYTHON=1`.

mod common;

use common::{evdp, s};
use std::path::{Path, PathBuf};
use std::process::Command;

fn tmp() -> PathBuf {
    let d = std::env::temp_dir().join(format!("evdp-ripple-cli-{}", std::process::id()));
    std::fs::create_dir_all(&d).expect("tmp dir");
    d
}

const DUTY: &str = r#"name = "ripple-point"
label = "per-piston ripple point"
description = "Prototype nominal point: 18 deg, 21 MPa, 7000 rpm, temperatures held at 50 degC."
assumptions = []
initial_temperature_degc = 50.0
hold_temperatures = true
shaft_speed_rpm = 7000
boost_pressure_mpa = 0.5
ambient_temperature_degc = 50.0
angle = [ { kind = "constant", duration_s = 0.7, angle_deg = 18.0 } ]
load_pressure = [ { kind = "constant", duration_s = 0.7, pressure_mpa = 21.0 } ]
"#;

/// Run the point with sub-step `sub_us` and the extra overrides; returns the CSV path.
fn run(dir: &Path, tag: &str, sub_us: f64, extra: &str) -> PathBuf {
    let cfg = dir.join(format!("{tag}-{sub_us}.toml"));
    std::fs::write(
        &cfg,
        format!(
            "preset = \"prototype\"\n[options]\nload_moment = \"per_piston\"\n[overrides]\n\
             \"numerics.piston_substep_s\" = {:e}\n{extra}",
            sub_us * 1e-6
        ),
    )
    .expect("write config");
    let duty = dir.join("duty.toml");
    std::fs::write(&duty, DUTY).expect("write duty");
    let csv = dir.join(format!("{tag}-{sub_us}.csv"));
    let o = evdp(&[
        "simulate",
        "--config",
        s(&cfg),
        "--duty",
        s(&duty),
        "--csv",
        s(&csv),
        "--csv-interval",
        "0.0002",
        "--summary",
        s(&dir.join(format!("{tag}-{sub_us}.json"))),
        "--no-bandwidth-probe",
        "--quiet",
    ]);
    assert!(
        o.status.success(),
        "simulate {tag} {sub_us} us: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    csv
}

/// numpy's analysis of the CSVs over 0.4-0.7 s (490 periods of 2 z n, 35 revolutions);
/// None = skipped.
fn fft(files: &[PathBuf], f1: f64, f2: f64) -> Option<Vec<serde_json::Value>> {
    let py = std::env::var("EVDP_PYTHON").unwrap_or_else(|_| "python3".into());
    let required = std::env::var("EVDP_REQUIRE_PYTHON").is_ok_and(|v| v == "1");
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/py/ripple_fft.py");
    let mut c = Command::new(&py);
    c.arg(&script)
        .args(["--t0", "0.4", "--duration", "0.3"])
        .args(["--f1", &f1.to_string(), "--f2", &f2.to_string()])
        .args(files);
    match c.output() {
        Ok(o) if o.status.code() == Some(3) => {
            assert!(!required, "numpy missing for {py}");
            eprintln!("skipped: numpy missing ({py})");
            None
        }
        Ok(o) => {
            assert!(
                o.status.success(),
                "ripple_fft.py: {}",
                String::from_utf8_lossy(&o.stderr)
            );
            Some(serde_json::from_slice(&o.stdout).expect("json"))
        }
        Err(e) => {
            assert!(!required, "cannot run {py}: {e}");
            eprintln!("skipped: cannot run {py}: {e}");
            None
        }
    }
}

fn col(r: &serde_json::Value, c: &str, k: &str) -> f64 {
    r["columns"][c][k].as_f64().unwrap_or(f64::NAN)
}

#[test]
fn per_piston_ripple_is_at_2zn_and_converges_under_substep_halving() {
    let dir = tmp();
    let z = 7.0;
    let n_rev_s = 7000.0 / 60.0;
    let (f1, f2) = (z * n_rev_s, 2.0 * z * n_rev_s);
    let compliant = "\"hyd.volume_port_a_m3\" = 1e-3\n\"hyd.load_valve_override_pa\" = 2e6\n";
    let subs = [200.0, 40.0, 20.0, 10.0];
    for (tag, extra) in [("default", ""), ("compliant", compliant)] {
        let files: Vec<PathBuf> = subs.iter().map(|&u| run(&dir, tag, u, extra)).collect();
        let Some(res) = fft(&files, f1, f2) else {
            return;
        };
        for c in ["p_a_pa", "flow_ideal_m3_s", "flow_a_m3_s", "load_moment_nm"] {
            let amp: Vec<f64> = res.iter().map(|r| col(r, c, "peak_amplitude")).collect();
            for (r, u) in res.iter().zip(subs) {
                let df = r["resolution_hz"].as_f64().unwrap_or(f64::NAN);
                let fp = col(r, c, "peak_hz");
                assert!(
                    (fp - f2).abs() <= df,
                    "{tag} {c} at {u} us: peak {fp} Hz, 2 z n = {f2} Hz (resolution {df} Hz)"
                );
                let a1 = col(r, c, "f1_amplitude");
                assert!(
                    a1 < 1e-3 * col(r, c, "f2_amplitude"),
                    "{tag} {c} at {u} us: z n component {a1} against {}",
                    col(r, c, "f2_amplitude")
                );
            }
            // 40 / 20 / 10 us: the two finest within 2 %, the coarsest pair no worse than 2 %
            let d_fine = ((amp[2] - amp[3]) / amp[3]).abs();
            let d_coarse = ((amp[1] - amp[3]) / amp[3]).abs();
            println!(
                "{tag} {c}: amplitude at 200/40/20/10 us = {:.6e} {:.6e} {:.6e} {:.6e} \
                 (20 vs 10 us {:.3} %)",
                amp[0],
                amp[1],
                amp[2],
                amp[3],
                100.0 * d_fine
            );
            assert!(d_fine < 0.02, "{tag} {c}: 20 vs 10 us differ by {d_fine}");
            assert!(
                d_coarse < 0.02,
                "{tag} {c}: 40 vs 10 us differ by {d_coarse}"
            );
            if tag == "compliant" && c == "p_a_pa" {
                // the mechanical step alone does not resolve the line's pressure ripple
                let d_mech = ((amp[0] - amp[3]) / amp[3]).abs();
                assert!(
                    d_mech > 0.05,
                    "200 us vs 10 us only {d_mech}: the test is blind"
                );
            }
        }
        // the pressure ripple is a real ripple of the twin, not noise: well above zero
        let pa = col(&res[3], "p_a_pa", "peak_amplitude");
        assert!(pa > 100.0, "{tag}: pressure ripple {pa} Pa");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
