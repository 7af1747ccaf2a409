//! The fits recover the emulator's known truth (leakage, friction, Kt, inertia within 3 %).
mod common;

use calibration::calibrate::{
    apply_overrides, calibrate, fitted_config, replay_all, CalibrateOptions, FitKind,
};
use calibration::CalibError;
use common::*;
use rig_io::emulator::Truth;
use twin::params::{estimate, Config};

/// Options that run only the fits `kinds`.
fn only(kinds: &[FitKind]) -> CalibrateOptions {
    CalibrateOptions {
        fits: Some(kinds.to_vec()),
        ..Default::default()
    }
}

#[test]
fn flow_and_sweep_fits_recover_the_default_truth() {
    let truth = Truth::default();
    let (flow, tp) = emulate("short-flow", SHORT_FLOW, &truth, 1000.0, 11);
    let (angle, _) = emulate("flow-angle", "flow-angle", &truth, 1000.0, 12);
    let (sweep, _) = emulate("short-sweep", SHORT_SWEEP, &truth, 1000.0, 13);
    let (cfg, mp) = prototype();
    let t0 = std::time::Instant::now();
    let flow_rep = replay_all(vec![flow.clone(), angle.clone()], &mp, 1000.0).expect("replay");
    let c = calibrate(
        &flow_rep,
        &mp,
        &only(&[FitKind::Leakage, FitKind::Friction]),
    )
    .expect("flow fits");
    let t_flow = t0.elapsed().as_secs_f64();
    let l = c.pump.leakage_coefficient_m3.as_ref().expect("leakage");
    let f = c.pump.friction_coefficient_m3.as_ref().expect("friction");
    let tv = |n: &str| tp.get(n).expect(n);
    assert!(
        rel(l.value, tv("pump.leakage_coefficient_m3")) < 0.03,
        "leakage {} vs truth {}",
        l.value,
        tv("pump.leakage_coefficient_m3")
    );
    assert!(
        rel(f.value, tv("pump.friction_coefficient_m3")) < 0.03,
        "friction {} vs truth {}",
        f.value,
        tv("pump.friction_coefficient_m3")
    );
    // the standard errors come from the bootstrap over set points with the model selection
    // repeated (issue 13: honest under model-form error), so they are a few per cent, not the
    // Jacobian's 0.04 %; the 95 % intervals must cover the truth
    for (fit, name) in [
        (l, "pump.leakage_coefficient_m3"),
        (f, "pump.friction_coefficient_m3"),
    ] {
        let t = tv(name);
        assert!(
            fit.ci95[0] <= t && t <= fit.ci95[1],
            "{name}: interval {:?} misses the truth {t}",
            fit.ci95
        );
    }
    assert!(
        l.std_error > 0.0 && l.std_error < 0.05 * l.value && f.std_error > 0.0,
        "std errors {} {}",
        l.std_error,
        f.std_error
    );
    assert!(
        l.residual_rms_after < 0.1 * l.residual_rms_before,
        "flow residual {} -> {}",
        l.residual_rms_before,
        l.residual_rms_after
    );
    assert!(
        f.residual_rms_after < 0.1 * f.residual_rms_before,
        "torque residual {} -> {}",
        f.residual_rms_before,
        f.residual_rms_after
    );
    assert_eq!(
        (l.before, l.after),
        (mp.get("pump.leakage_coefficient_m3").expect("e"), l.value)
    );
    eprintln!("flow fits (replay + detection + LM) in {t_flow:.2} s");
    // the sweep alone: motor only
    let rep = replay_all(vec![sweep], &mp, 1000.0).expect("replay");
    let c = calibrate(&rep, &mp, &only(&[FitKind::Motor])).expect("motor fit");
    let m = c.motor.as_ref().expect("motor");
    assert!(
        rel(m.kt.value, tv("motor.kt")) < 0.03,
        "Kt {} vs truth {} (before {})",
        m.kt.value,
        tv("motor.kt"),
        m.kt.before
    );
    assert!(
        rel(m.inertia.value, tv("motor.inertia_kgm2")) < 0.03,
        "J {} vs truth {}",
        m.inertia.value,
        tv("motor.inertia_kgm2")
    );
    assert!(
        m.residual_rms_after < 0.2 * m.residual_rms_before,
        "{} -> {}",
        m.residual_rms_before,
        m.residual_rms_after
    );
    // the refitted twin closes the gap above 10 Hz (seed Fig. 9A -> 9B)
    for p in m.frf.iter().filter(|p| p.freq_hz > 10.0) {
        assert!(
            (p.after_gain_db - p.measured.gain_db).abs() < 1.0
                && (p.after_phase_deg - p.measured.phase_deg).abs() < 5.0,
            "{} Hz: after {} dB {} deg vs measured {} {}",
            p.freq_hz,
            p.after_gain_db,
            p.after_phase_deg,
            p.measured.gain_db,
            p.measured.phase_deg
        );
    }
    assert!(
        m.frf.iter().any(|p| p.freq_hz > 10.0
            && ((p.before_gain_db - p.measured.gain_db).abs() > 1.0
                || (p.before_phase_deg - p.measured.phase_deg).abs() > 5.0)),
        "the generated parameters should miss the response above 10 Hz"
    );
    // the overlay reproduces the fitted set and keeps the rig's controller
    let (text, back) = fitted_config(&cfg, &mp, &c.overrides, "# test\n").expect("overlay");
    let target = apply_overrides(&mp, &c.overrides).expect("target");
    for p in &target.params {
        assert_eq!(
            back.get(&p.name).expect("p").to_bits(),
            p.value.to_bits(),
            "{}",
            p.name
        );
    }
    assert_eq!(
        back.get("controller.kp_speed_a_s_rad").expect("k"),
        mp.get("controller.kp_speed_a_s_rad").expect("k"),
        "controller gains stay the rig's"
    );
    assert!(!text.contains("preset ="), "preset-free overlay");
    let again =
        estimate(&Config::from_toml_str(&text, "fitted.toml").expect("parse")).expect("estimate");
    assert_eq!(again.get("motor.kt").expect("kt"), m.kt.value);
}

#[test]
fn the_whole_prototype_sweep_recovers_kt_and_inertia_within_half_a_percent() {
    // the bundled sample's recording (`evdp rig emulate --protocol frequency-sweep --rate-hz
    // 250`): its upper dwells, which the fit replays on their own, start after 181 s, when the
    // measured case (drain) temperature is ~75 degC and the motor winding ~53 degC. Started
    // with every node at the case temperature, the segment's winding resistance was ~8 % high
    // and the fit returned Kt and J both ~1 % low (Kt/J right); the segment must start from
    // the thermal state of a replay of the lead-up
    let truth = Truth::default();
    let (sweep, tp) = emulate(
        "frequency-sweep",
        "frequency-sweep",
        &truth,
        250.0,
        20_221_105,
    );
    let (_, mp) = prototype();
    let m =
        calibration::motor::fit_motor(&sweep, &mp, &calibration::motor::MotorFitOptions::default())
            .expect("motor fit");
    assert!(m.segment_s[0] > 150.0, "a late segment: {:?}", m.segment_s);
    let (kt, j) = (
        tp.get("motor.kt").expect("kt"),
        tp.get("motor.inertia_kgm2").expect("j"),
    );
    assert!(
        rel(m.kt.value, kt) < 0.005 && rel(m.inertia.value, j) < 0.005,
        "Kt {:+.2} %, J {:+.2} % against the truth",
        100.0 * (m.kt.value / kt - 1.0),
        100.0 * (m.inertia.value / j - 1.0)
    );
}

#[test]
fn a_250_hz_sweep_also_recovers_kt_and_inertia() {
    let truth = Truth::default();
    let (sweep, tp) = emulate("short-sweep", SHORT_SWEEP, &truth, 250.0, 17);
    let (_, mp) = prototype();
    let rep = replay_all(vec![sweep], &mp, 1000.0).expect("replay");
    let c = calibrate(&rep, &mp, &only(&[FitKind::Motor])).expect("motor fit");
    let m = c.motor.as_ref().expect("motor");
    assert!(
        rel(m.kt.value, tp.get("motor.kt").expect("kt")) < 0.03,
        "Kt {} vs {}",
        m.kt.value,
        tp.get("motor.kt").expect("kt")
    );
    assert!(
        rel(m.inertia.value, tp.get("motor.inertia_kgm2").expect("j")) < 0.03,
        "J {} vs {}",
        m.inertia.value,
        tp.get("motor.inertia_kgm2").expect("j")
    );
}

#[test]
fn missing_segments_are_named_with_the_data_that_would_fix_them() {
    let truth = Truth::default();
    let (angle, _) = emulate("flow-angle", "flow-angle", &truth, 1000.0, 3);
    let (_, mp) = prototype();
    let rep = replay_all(vec![angle], &mp, 1000.0).expect("replay");
    // flow-angle alone: all points at 3.5 MPa, leakage cannot be told from a flow offset
    let e =
        calibrate(&rep, &mp, &only(&[FitKind::Leakage])).expect_err("leakage needs pressure range");
    let msg = e.to_string();
    assert!(
        matches!(e, CalibError::MissingData { .. })
            && msg.contains("MPa")
            && msg.contains("flow-pressure"),
        "{msg}"
    );
    assert_eq!(e.exit_code(), 2);
    // the motor fit needs a sweep
    let e = calibrate(&rep, &mp, &only(&[FitKind::Motor])).expect_err("no sweep");
    assert!(e.to_string().contains("frequency-sweep"), "{e}");
    // auto: friction is still fitted, the rest is listed as not fitted with reasons
    let c = calibrate(&rep, &mp, &CalibrateOptions::default()).expect("auto");
    assert!(c.pump.friction_coefficient_m3.is_some() && c.pump.leakage_coefficient_m3.is_none());
    assert!(
        c.not_fitted.iter().any(|n| n.fit == "leakage")
            && c.not_fitted.iter().any(|n| n.fit == "motor")
    );
    // a sweep that stops at 5 Hz is too short for Kt and J
    let short = SHORT_SWEEP.replace("[2.83, 4.64, 7.61, 12.5, 20.5]", "[2.83, 4.64]");
    let (s, _) = emulate("too-short", &short, &truth, 1000.0, 4);
    let rep = replay_all(vec![s], &mp, 1000.0).expect("replay");
    let e = calibrate(&rep, &mp, &only(&[FitKind::Motor])).expect_err("too short");
    let msg = e.to_string();
    assert!(
        msg.contains("motor.kt")
            && (msg.contains("dwells") || msg.contains("not separately determined"))
            && msg.contains("frequency sweep"),
        "{msg}"
    );
    // nothing fittable at all: a constant segment
    let constant = SHORT_SWEEP.replace("  { kind = \"stepped_sine\", mean_deg = 9.0, amplitude_deg = 2.5, freq_hz = [2.83, 4.64, 7.61, 12.5, 20.5], settle_periods = 3, estimate_periods = 10 },\n", "");
    let (s, _) = emulate("constant", &constant, &truth, 1000.0, 5);
    let rep = replay_all(vec![s], &mp, 1000.0).expect("replay");
    let e = calibrate(&rep, &mp, &CalibrateOptions::default()).expect_err("nothing");
    assert!(e.to_string().contains("none of the fits"), "{e}");
}
