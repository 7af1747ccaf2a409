//! The per-piston pump node (issue 12 item 5) against closed forms: the classical flow
//! non-uniformity of an odd piston count, `(Q_max - Q_min) / Q_mean = pi / (2 z) tan(pi / (4 z))`
//! (ideal kinematic pump: instantaneous kidney switch at the dead centres, no compressibility),
//! and the revolution mean of the kinematic flow with the valve-plate timing delta and linear
//! transitions tau, `D w / (2 pi) cos(delta) sin(tau/2) / (tau/2)` (derived in
//! twin/src/model/ripple.rs). The end-to-end convergence under sub-step halving, with numpy's
//! FFT of `evdp simulate`'s CSV, is tests/ripple_cli.rs.

use std::f64::consts::PI;
use twin::model::Evdp;
use twin::params::{estimate, Config, LoadMomentModel};

fn per_piston(preset: &str, overrides: &[(&str, f64)]) -> (Evdp, twin::params::ModelParams) {
    let mut cfg = Config::preset(preset).expect("preset");
    cfg.options.load_moment = LoadMomentModel::PerPiston;
    for (k, v) in overrides {
        cfg.overrides.insert(k.to_string(), *v);
    }
    let p = estimate(&cfg).expect("estimate");
    (Evdp::new(&p).expect("model"), p)
}

#[test]
fn kinematic_flow_non_uniformity_is_the_odd_piston_closed_form() {
    for (preset, z_expect) in [("prototype", 7.0), ("evdp37kw", 9.0)] {
        let (m, p) = per_piston(
            preset,
            &[
                ("pump.timing_delta_rad", 0.0),
                ("pump.port_transition_rad", 1e-9),
            ],
        );
        let z = p.get("pump.pistons").expect("z");
        assert_eq!(z, z_expect, "{preset}");
        let alpha = 15f64.to_radians();
        let w = 7000.0 * PI / 30.0;
        let n = 400_000;
        let (mut lo, mut hi, mut sum) = (f64::INFINITY, f64::NEG_INFINITY, 0.0);
        for k in 0..n {
            let phi = 2.0 * PI * (k as f64 + 0.5) / n as f64;
            let q = m.piston_flow_a_m3_s(alpha, w, phi);
            lo = lo.min(q);
            hi = hi.max(q);
            sum += q;
        }
        let mean = sum / n as f64;
        let q_geo = m.displacement(alpha) * w / (2.0 * PI);
        assert!(
            ((mean - q_geo) / q_geo).abs() < 1e-6,
            "{preset}: mean {mean} vs D w / 2 pi {q_geo}"
        );
        let delta = (hi - lo) / mean;
        let classical = PI / (2.0 * z) * (PI / (4.0 * z)).tan();
        println!("{preset}: z = {z}, non-uniformity {delta:.6} (closed form {classical:.6})");
        assert!(
            ((delta - classical) / classical).abs() < 1e-3,
            "{preset}: {delta} vs {classical}"
        );
    }
    // hand numbers: z = 7 gives 2.529 %, z = 9 1.525 %
    assert!((PI / 14.0 * (PI / 28.0).tan() - 0.025290).abs() < 1e-5);
    assert!((PI / 18.0 * (PI / 36.0).tan() - 0.015270).abs() < 1e-5);
}

#[test]
fn kinematic_flow_mean_carries_the_port_timing_and_the_transitions() {
    let (m, p) = per_piston("prototype", &[]);
    let delta = p.get("pump.timing_delta_rad").expect("delta");
    let tau = p.get("pump.port_transition_rad").expect("tau");
    assert!(delta > 0.0 && tau > 0.0);
    let alpha = 18f64.to_radians();
    let w = 7000.0 * PI / 30.0;
    let n = 200_000;
    let sum: f64 = (0..n)
        .map(|k| m.piston_flow_a_m3_s(alpha, w, 2.0 * PI * (k as f64 + 0.5) / n as f64))
        .sum();
    let mean = sum / n as f64;
    let expect =
        m.displacement(alpha) * w / (2.0 * PI) * delta.cos() * (tau / 2.0).sin() / (tau / 2.0);
    assert!(
        ((mean - expect) / expect).abs() < 1e-6,
        "mean {mean} vs {expect} (factor {})",
        expect / (m.displacement(alpha) * w / (2.0 * PI))
    );
    // the default circuit splits the mechanical step into 10 sub-steps of 20 us
    assert_eq!(m.piston_substeps(), 10);
}

#[test]
fn substep_parameter_exists_only_with_the_option_and_is_checked() {
    let p = estimate(&Config::preset("prototype").expect("preset")).expect("estimate");
    assert!(p.get("numerics.piston_substep_s").is_err());
    assert_eq!(Evdp::new(&p).expect("model").piston_substeps(), 0);
    for bad in [0.0, -1e-6, 1e-3, f64::NAN] {
        let mut cfg = Config::preset("prototype").expect("preset");
        cfg.options.load_moment = LoadMomentModel::PerPiston;
        cfg.overrides
            .insert("numerics.piston_substep_s".into(), bad);
        // the loss fit runs the model; with a bad sub-step it keeps the closed forms, and the
        // model's own construction names the parameter
        let p = estimate(&cfg).expect("estimate");
        let e = Evdp::new(&p).expect_err("bad sub-step").to_string();
        assert!(
            e.contains("numerics.piston_substep_s") && e.contains(" s"),
            "{e}"
        );
    }
    let (m, _) = per_piston("prototype", &[("numerics.piston_substep_s", 30e-6)]);
    assert_eq!(
        m.piston_substeps(),
        7,
        "200 us / 30 us -> 7 sub-steps of 28.6 us"
    );
}
