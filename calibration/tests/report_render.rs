//! The validation report: CONTRACT.md keys in summary.json, the page's numbers equal the
//! summary's, the page is self-contained, and headless Chromium renders it (not blank).
mod common;

use calibration::calibrate::{apply_overrides, calibrate, replay_all, CalibrateOptions};
use calibration::data::Prediction;
use calibration::report::{build, write, ReportInput, Tolerances};
use common::*;
use rig_io::emulator::Truth;
use std::process::Command;

fn get<'a>(v: &'a serde_json::Value, path: &str) -> &'a serde_json::Value {
    let mut cur = v;
    for part in path.split('.') {
        if let Some((name, idx)) = part.strip_suffix(']').and_then(|p| p.split_once('[')) {
            cur = &cur[name][idx.parse::<usize>().expect("index")];
        } else {
            cur = &cur[part];
        }
    }
    cur
}

#[test]
fn report_has_the_contract_keys_equal_numbers_and_renders() {
    let truth = Truth::default();
    let (flow, _) = emulate("short-flow", SHORT_FLOW, &truth, 1000.0, 21);
    let (angle, _) = emulate("flow-angle", "flow-angle", &truth, 1000.0, 22);
    let (sweep, _) = emulate("short-sweep", SHORT_SWEEP, &truth, 250.0, 23);
    let (_, mp) = prototype();
    let rep = replay_all(vec![flow, angle, sweep], &mp, 1000.0).expect("replay");
    let cal = calibrate(&rep, &mp, &CalibrateOptions::default()).expect("calibrate");
    let fitted = apply_overrides(&mp, &cal.overrides).expect("fitted");
    let data: Vec<_> = rep.iter().map(|r| r.data.clone()).collect();
    let gen: Vec<Prediction> = rep.iter().map(|r| r.pred.clone()).collect();
    let refit: Vec<Prediction> = replay_all(data.clone(), &fitted, 1000.0)
        .expect("replay")
        .into_iter()
        .map(|r| r.pred)
        .collect();
    let input = ReportInput {
        recordings: &data,
        generated: &gen,
        refitted: Some(&refit),
        mp: &mp,
        calibration: Some(&cal),
        tolerances: Tolerances::default(),
        refitted_label: "test".into(),
    };
    let s = build(&input).expect("build");
    let dir = std::env::temp_dir().join(format!("evdp-report-{}", std::process::id()));
    write(&dir, &s, Some(&cal)).expect("write");
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).expect("summary"))
            .expect("json");
    // CONTRACT.md report keys
    for k in [
        "angle_rad",
        "pressure_pa",
        "measured_m3_s",
        "predicted_m3_s",
    ] {
        assert!(
            json["flow"]["points"][0][k].is_number(),
            "flow.points[].{k}"
        );
    }
    for k in ["max_abs_error_m3_s", "max_error_fraction_of_full_flow"] {
        assert!(json["flow"][k].is_number(), "flow.{k}");
    }
    for k in [
        "freq_hz",
        "measured_gain_db",
        "measured_phase_deg",
        "predicted_gain_db",
        "predicted_phase_deg",
        "coherence",
    ] {
        assert!(json["frf"]["points"][0][k].is_number(), "frf.points[].{k}");
    }
    assert!(
        json["frf"]["bandwidth_hz"]["measured"].is_number()
            && json["frf"]["bandwidth_hz"]["predicted"].is_number(),
        "frf.bandwidth_hz"
    );
    assert!(json["verdict"]["tolerances"].is_object());
    // the refitted twin passes, the generated one does not (seed: 4.35 % of full flow, Fig. 9A)
    assert_eq!(
        json["verdict"]["flow"], "pass",
        "{}",
        json["flow"]["max_error_fraction_of_full_flow"]
    );
    assert_eq!(
        json["verdict"]["frf"], "pass",
        "{} dB {} deg",
        json["frf"]["worst_gain_error_db_in_band"], json["frf"]["worst_phase_error_deg_in_band"]
    );
    assert_eq!(json["verdict"]["generated_flow"], "fail");
    assert_eq!(json["verdict"]["generated_frf"], "fail");
    // every number the page shows in a keyed cell equals the summary's
    let html = std::fs::read_to_string(dir.join("index.html")).expect("html");
    let mut n = 0;
    for part in html.split("data-key=\"").skip(1) {
        let key = &part[..part.find('"').expect("key end")];
        let vpos = part.find("data-value=\"").expect("value") + 12;
        let val: f64 = part[vpos..vpos + part[vpos..].find('"').expect("value end")]
            .parse()
            .expect("number");
        if let Some(name) = key.strip_prefix("calibration.") {
            assert_eq!(
                cal.overrides.get(name).copied().or_else(|| cal
                    .motor
                    .as_ref()
                    .filter(|m| m.damping.parameter == name)
                    .map(|m| m.damping.value)),
                Some(val),
                "{key}"
            );
        } else {
            let j = get(&json, key)
                .as_f64()
                .unwrap_or_else(|| panic!("summary lacks {key}"));
            assert_eq!(j, val, "{key}: page {val} vs summary {j}");
        }
        n += 1;
    }
    assert!(n > 50, "only {n} keyed numbers in the page");
    // self-contained: no scripts, links or external resources
    for bad in ["<script", "<link", " src=", "url(", "<img"] {
        assert!(!html.contains(bad), "page contains {bad}");
    }
    assert!(
        html.matches("<svg").count() >= 7,
        "plots: {}",
        html.matches("<svg").count()
    );
    render(&dir);
    let _ = std::fs::remove_dir_all(&dir);
}

/// Headless Chromium screenshot; a missing browser is a failure when the oracles are required
/// (EVDP_REQUIRE_PYTHON=1, as scripts/test.sh sets, or EVDP_REQUIRE_CHROMIUM=1).
fn render(dir: &std::path::Path) {
    let browser = ["chromium", "chromium-browser", "google-chrome"]
        .into_iter()
        .find(|b| {
            Command::new(b)
                .arg("--version")
                .output()
                .map(|o| o.status.success())
                .unwrap_or(false)
        });
    let Some(browser) = browser else {
        if std::env::var("EVDP_REQUIRE_PYTHON").as_deref() == Ok("1")
            || std::env::var("EVDP_REQUIRE_CHROMIUM").as_deref() == Ok("1")
        {
            panic!("headless Chromium is required to render the report (scripts/deps/30-calibration.sh installs `chromium`)");
        }
        eprintln!("SKIP: chromium not found, the report was not rendered");
        return;
    };
    let png = dir.join("shot.png");
    let profile = dir.join("profile");
    let out = Command::new(browser)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
        ])
        .arg(format!("--user-data-dir={}", profile.display()))
        .arg(format!("--screenshot={}", png.display()))
        .arg("--window-size=1200,2400")
        .arg(format!("file://{}", dir.join("index.html").display()))
        .output()
        .expect("run chromium");
    assert!(
        png.is_file(),
        "no screenshot: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let dec = png::Decoder::new(std::fs::File::open(&png).expect("png"));
    let mut reader = dec.read_info().expect("png info");
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).expect("frame");
    let ch = info.color_type.samples();
    let px: Vec<&[u8]> = buf[..info.buffer_size()].chunks(ch).collect();
    let non_white = px
        .iter()
        .filter(|p| p[0] < 240 || p[1] < 240 || p[2] < 240)
        .count();
    let frac = non_white as f64 / px.len() as f64;
    assert!(
        frac > 0.03,
        "screenshot is blank ({:.2} % non-white pixels)",
        100.0 * frac
    );
    // the verdict badges (green PASS, red FAIL) and the twins' colours are on the page
    let near = |c: (u8, u8, u8)| {
        px.iter()
            .filter(|p| {
                (p[0] as i32 - c.0 as i32).abs() < 25
                    && (p[1] as i32 - c.1 as i32).abs() < 25
                    && (p[2] as i32 - c.2 as i32).abs() < 25
            })
            .count()
    };
    assert!(near((26, 127, 55)) > 200, "no green PASS badge");
    assert!(near((198, 40, 40)) > 200, "no red FAIL badge");
    assert!(
        near((214, 95, 0)) > 50 && near((0, 90, 180)) > 50,
        "the generated (orange) and refitted (blue) twins are not drawn"
    );
    eprintln!(
        "rendered {} ({}x{}, {:.1} % non-white)",
        png.display(),
        info.width,
        info.height,
        100.0 * frac
    );
}

#[test]
fn a_continuous_sweep_is_reported_with_welch_h1_and_coherence() {
    let chirp = r#"
name = "chirp"
label = "test"
description = "logarithmic chirp 0.5-15 Hz"
initial_temperature_degc = 40.0
hold_temperatures = false
load_pressure_mpa = 3.5
shaft_speed_rpm = 7000.0
boost_pressure_mpa = 0.5
ambient_temperature_degc = 40.0
angle = [
  { kind = "constant", duration_s = 0.5, angle_deg = 9.0 },
  { kind = "swept_sine", duration_s = 40.0, mean_deg = 9.0, amplitude_deg = 1.0, f0_hz = 0.5, f1_hz = 15.0, law = "log" },
]
"#;
    let (d, _) = emulate("chirp", chirp, &Truth::nominal(), 1000.0, 31);
    let (_, mp) = prototype();
    let rep = replay_all(vec![d], &mp, 1000.0).expect("replay");
    let data: Vec<_> = rep.iter().map(|r| r.data.clone()).collect();
    let gen: Vec<Prediction> = rep.iter().map(|r| r.pred.clone()).collect();
    let input = ReportInput {
        recordings: &data,
        generated: &gen,
        refitted: None,
        mp: &mp,
        calibration: None,
        tolerances: Tolerances::default(),
        refitted_label: String::new(),
    };
    let s = build(&input).expect("build");
    let f = s.frf.as_ref().expect("frf from the chirp");
    assert!(f.method.contains("Welch"), "{}", f.method);
    assert!(f.points.len() > 20, "{} points", f.points.len());
    // nominal truth: the twin is the plant, the H1 estimates agree where coherent
    for p in f
        .points
        .iter()
        .filter(|p| p.freq_hz > 0.7 && p.freq_hz < 6.0)
    {
        assert!(p.coherence >= 0.8);
        assert!(
            (p.generated_gain_db - p.measured_gain_db).abs() < 0.3,
            "{} Hz: {} vs {} dB",
            p.freq_hz,
            p.generated_gain_db,
            p.measured_gain_db
        );
    }
    assert!(s.flow.is_none() || s.flow.as_ref().is_some_and(|f| f.points.len() <= 1));
}
