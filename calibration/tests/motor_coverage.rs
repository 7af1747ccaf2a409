//! Issue 13 items 4-5 for the motor fit: over 20 seeds, each with its own truth (Kt and rotor
//! inertia drawn around the default truth's -10 % / +25 %) and one of the emulator's plant
//! variants (default, bench, issue13, prototype in turn: the prototype adds ball-screw
//! backlash and compliance and a 1 ms transport delay, structure the twin lacks), the motor
//! fit's 95 % intervals cover the truth of the parameters the variant shares with the twin
//! (Kt, J, and the drivetrain damping where it is fitted) in at least 90 % of the cases. The
//! summary keys of CONTRACT.md section 5 are checked on every case.
mod common;

use calibration::motor::{fit_motor, MotorFitOptions};
use common::*;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use rig_io::emulator::Truth;
use rig_io::variant::{Variant, VARIANTS};

#[test]
fn motor_intervals_cover_the_truth_over_seeds_and_variants() {
    let (_, mp) = prototype();
    let mut cases = 0usize;
    let mut covered = 0usize;
    let mut lines = Vec::new();
    let mut walls = Vec::new();
    let mut flagged_default = 0;
    for seed in 0..20u64 {
        let vname = VARIANTS[seed as usize % VARIANTS.len()];
        let mut rng = StdRng::seed_from_u64(1000 + seed);
        let mut truth = Truth::default();
        truth
            .scale
            .insert("motor.kt".into(), rng.gen_range(0.85..0.95));
        truth
            .scale
            .insert("motor.inertia_kgm2".into(), rng.gen_range(1.15..1.35));
        truth.variant = Variant::named(vname).expect("variant");
        let (sweep, tp) = emulate("short-sweep", SHORT_SWEEP, &truth, 1000.0, 77 + seed);
        let m = fit_motor(&sweep, &mp, &MotorFitOptions::default()).expect("motor fit");
        walls.push(m.wall_time_s);
        // CONTRACT.md section 5 keys
        let v = serde_json::to_value(&m).expect("json");
        for p in ["kt", "inertia", "damping"] {
            for k in ["value", "std_error", "ci95", "ci_method", "before", "after"] {
                assert!(!v[p][k].is_null(), "{p}.{k} missing");
            }
        }
        assert!(v["model_selection"]["chosen"].is_array());
        assert_eq!(
            v["model_selection"]["candidates"]
                .as_array()
                .map(|a| a.len()),
            Some(2)
        );
        assert!(v["correlation"]["names"].is_array() && v["correlation"]["matrix"].is_array());
        for k in ["flagged", "p_value", "pattern", "message"] {
            assert!(!v["lack_of_fit"][k].is_null(), "lack_of_fit.{k}");
        }
        assert!(
            m.bootstrap_replicates >= 400,
            "{} replicates",
            m.bootstrap_replicates
        );
        if vname == "default" && m.lack_of_fit.flagged {
            flagged_default += 1;
        }
        let b_truth = calibration::motor::equivalent_damping(
            &tp,
            sweep.column(calibration::data::Signal::AngleCmd)[0],
        )
        .expect("b");
        let mut one = |name: &str, p: &calibration::motor::ServoParam, t: f64| {
            if p.held.is_some() {
                return;
            }
            assert_eq!(p.ci_method, "bootstrap-blocks");
            assert!(p.ci95[0] <= p.value && p.value <= p.ci95[1]);
            cases += 1;
            let ok = p.ci95[0] <= t && t <= p.ci95[1];
            covered += ok as usize;
            lines.push(format!(
                "seed {seed:2} {vname:9} {name:8} fit {:+.2} % truth, ci [{:+.2}, {:+.2}] %, se {:.2} % (Jacobian {:.2} %) {}",
                100.0 * (p.value / t - 1.0),
                100.0 * (p.ci95[0] / t - 1.0),
                100.0 * (p.ci95[1] / t - 1.0),
                100.0 * p.std_error / p.value,
                100.0 * p.std_error_jacobian / p.value,
                if ok { "" } else { "MISSED" }
            ));
        };
        one("Kt", &m.kt, tp.get("motor.kt").expect("kt"));
        one("J", &m.inertia, tp.get("motor.inertia_kgm2").expect("j"));
        one("damping", &m.damping, b_truth);
        lines.push(format!(
            "seed {seed:2} {vname:9} chosen {:?}, lack of fit {} p {:.2e} ({}), {} unidentified replicates, {:.2} s",
            m.model_selection.chosen, m.lack_of_fit.flagged, m.lack_of_fit.p_value, m.lack_of_fit.pattern, m.bootstrap_unidentified, m.wall_time_s
        ));
    }
    for l in &lines {
        eprintln!("{l}");
    }
    let frac = covered as f64 / cases as f64;
    eprintln!(
        "coverage {covered}/{cases} = {:.1} %; motor fit wall time median {:.2} s",
        100.0 * frac,
        {
            walls.sort_by(|a, b| a.total_cmp(b));
            walls[walls.len() / 2]
        }
    );
    assert!(cases >= 40, "{cases} cases");
    assert!(frac >= 0.9, "coverage {covered}/{cases}");
    assert!(
        flagged_default <= 1,
        "lack of fit flagged on {flagged_default} of 5 default-variant recordings (the twin's own structure)"
    );
}
