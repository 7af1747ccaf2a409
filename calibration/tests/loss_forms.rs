//! Issue 13 items 3-5 against an independent generator: settled points of flow sweeps written
//! here with physics of their own (ideal flow with a displacement gain and an angle-sensor
//! offset, laminar leakage, turbulent leakage, compressibility by a constant bulk modulus or
//! none at all, point noise), the twin's prediction at the same points beside them, as the
//! calibration's replay would give it. Checks: the 95 % intervals cover the truth in at least
//! 90 % of (seed, variant, shared parameter) cases over 20 seeds; the reproduction
//! (the other tool without compressibility) either covers E_pv or flags lack of fit with
//! pattern "angle"; a form the fit lacks is flagged; a seed-sized fit stays well under 1 s.

use calibration::pump::{fit_flow, fit_torque};
use calibration::steady::{PredictedPoint, Stat, SteadyPoint};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use std::f64::consts::PI;
use twin::params::{estimate, Config, ModelParams};

#[derive(Clone, Copy, Debug)]
struct Truth {
    e_pv: f64,
    e_pt: f64,
    gain: f64,
    offset_rad: f64,
    /// None: no compressibility (the other tool); Some(K): delivered = geo (1 - dp/K).
    bulk_pa: Option<f64>,
    /// Quadratic flow defect in the relative angle the fit has no term for (lack-of-fit check).
    angle_defect: f64,
    temperatures_c: &'static [f64],
}

fn gauss(rng: &mut StdRng) -> f64 {
    // Box-Muller
    let (u, v): (f64, f64) = (rng.gen::<f64>().max(1e-300), rng.gen());
    (-2.0 * u.ln()).sqrt() * (2.0 * PI * v).cos()
}

fn sweep(mp: &ModelParams, t: &Truth, seed: u64) -> Vec<SteadyPoint> {
    let g = |n: &str| mp.get(n).expect(n);
    let (d_max, a_max) = (
        g("pump.displacement_max_m3_per_rev"),
        g("pump.swash_angle_max_rad"),
    );
    let w = g("pump.speed_nominal_rad_s");
    let e0 = g("pump.leakage_coefficient_m3");
    let e_pm0 = g("pump.friction_coefficient_m3");
    let fluid = mp.fluid_model();
    let mut rng = StdRng::seed_from_u64(seed);
    let p_case = 0.15e6;
    let p_low = 0.6e6;
    let mut out = Vec::new();
    for &tc in t.temperatures_c {
        let tk = 273.15 + tc;
        for &fa in &[0.25, 0.45, 0.65, 0.85, 1.0] {
            for &p_mpa in &[5.0, 10.0, 15.0, 20.0, 25.0] {
                let p_hi = p_mpa * 1e6;
                let a_meas = fa * a_max;
                let a_true = a_meas - t.offset_rad;
                let geo = t.gain * d_max * a_true.tan() / a_max.tan() * w / (2.0 * PI);
                let dp = p_hi - p_case;
                let mu = fluid.viscosity(0.5 * (p_hi + p_case), tk);
                let rho = fluid.density(p_hi, tk);
                // bulk modulus falling linearly with temperature (0.55 %/K, a coefficient of
                // this generator's own)
                let comp = t.bulk_pa.map_or(0.0, |k| {
                    geo * (p_hi - p_low) / (k * (1.0 - 0.0055 * (tk - 313.15)))
                });
                let q_true = geo
                    - comp
                    - t.e_pv * dp / mu
                    - t.e_pt * (2.0 * dp / rho).sqrt()
                    - t.angle_defect * geo * (fa - 0.6).powi(2);
                let se = 2e-7; // m^3/s, standard error of a point's mean
                let q_meas = q_true + se * gauss(&mut rng);
                // the twin at the same conditions with its generated parameters
                let geo0 = d_max * a_meas.tan() / a_max.tan() * w / (2.0 * PI);
                let q_pred = geo0 * fluid.density(p_low, tk) / rho - e0 * dp / mu;
                // torque: E_pm (true = 1.1 E_pm0) plus a pressure term the twin lacks
                let mu_pm = fluid.viscosity(0.5 * (p_low + p_case), tk);
                let d_true = t.gain * d_max * a_true.tan() / a_max.tan();
                let tq = d_true * (p_hi - p_low) / (2.0 * PI)
                    + 1.1 * e_pm0 * mu_pm * w
                    + 0.01 * d_true * (p_hi - p_low) / (2.0 * PI)
                    + 0.02 * gauss(&mut rng);
                let tq_pred = d_max * a_meas.tan() / a_max.tan() * (p_hi - p_low) / (2.0 * PI)
                    + e_pm0 * mu_pm * w;
                let st = |m: f64, se: f64| Stat {
                    mean: m,
                    sd: se * 20.0,
                    se,
                };
                out.push(SteadyPoint {
                    recording: format!("indep-{seed}"),
                    t_start_s: 0.0,
                    t_end_s: 1.0,
                    samples: 400,
                    i0: 0,
                    i1: 400,
                    angle_cmd_rad: a_meas,
                    angle_rad: st(a_meas, 1e-6),
                    pressure_a_pa: st(p_hi, 1e3),
                    pressure_b_pa: st(p_low, 1e3),
                    shaft_speed_rad_s: st(w, 0.01),
                    case_temperature_k: st(tk, 0.01),
                    flow_m3_s: st(q_meas, se),
                    torque_nm: st(tq, 0.02),
                    current_a: st(0.0, 0.0),
                    port: 'A',
                    predicted: Some(PredictedPoint {
                        flow_m3_s: q_pred,
                        torque_nm: tq_pred,
                        angle_rad: a_meas,
                        pressure_a_pa: p_hi,
                        pressure_b_pa: p_low,
                        pressure_drain_pa: p_case,
                        temperature_drain_k: tk,
                        current_a: 0.0,
                    }),
                });
            }
        }
    }
    out
}

/// The prototype with a viscous-only torque loss (the Wilson pressure, constant and
/// displacement terms off), the twin this generator's torque predictions are written for: the
/// pressure term C_f = 0.01 of the truth is then one the twin lacks.
fn mp() -> ModelParams {
    let cfg = Config::from_toml_str(
        "preset = \"prototype\"\n[overrides]\n\"pump.friction_pressure_coeff\" = 0.0\n\"pump.friction_constant_nm\" = 0.0\n\"pump.friction_displacement_slope\" = 0.0\n",
        "loss_forms test",
    )
    .expect("config");
    estimate(&cfg).expect("params")
}

#[test]
fn intervals_cover_the_truth_over_seeds_and_variants() {
    let mp = mp();
    let e0 = mp.get("pump.leakage_coefficient_m3").expect("e0");
    let g = |n: &str| mp.get(n).expect(n);
    let q_max = g("pump.displacement_max_m3_per_rev") * g("pump.speed_nominal_rad_s") / (2.0 * PI);
    let v_nom = (2.0 * 25e6 / 870.0f64).sqrt();
    let mut cases = 0;
    let mut covered = 0;
    let mut misses = Vec::new();
    let mut worst_time = 0.0f64;
    for seed in 0..20u64 {
        let mut rng = StdRng::seed_from_u64(1000 + seed);
        let u = |rng: &mut StdRng, a: f64| 1.0 + a * (2.0 * rng.gen::<f64>() - 1.0);
        let e_pv = e0 * u(&mut rng, 0.15);
        let variants = [
            (
                "issue-no-compressibility",
                Truth {
                    e_pv,
                    e_pt: 0.0,
                    gain: 1.0,
                    offset_rad: 0.0,
                    bulk_pa: None,
                    angle_defect: 0.0,
                    temperatures_c: &[40.0],
                },
            ),
            (
                "real-pump",
                Truth {
                    e_pv,
                    e_pt: 0.004 * q_max / v_nom * u(&mut rng, 0.3),
                    gain: 1.015,
                    offset_rad: 0.15f64.to_radians(),
                    bulk_pa: Some(1.7e9),
                    angle_defect: 0.0,
                    temperatures_c: &[40.0],
                },
            ),
            (
                "real-pump-three-temperatures",
                Truth {
                    e_pv,
                    e_pt: 0.004 * q_max / v_nom * u(&mut rng, 0.3),
                    gain: 0.99,
                    offset_rad: -0.1f64.to_radians(),
                    bulk_pa: Some(1.5e9),
                    angle_defect: 0.0,
                    temperatures_c: &[30.0, 45.0, 60.0],
                },
            ),
        ];
        for (name, t) in variants {
            let pts = sweep(&mp, &t, seed * 7 + name.len() as u64);
            let t0 = std::time::Instant::now();
            let (lf, _) = fit_flow(&pts, &mp).expect("flow fit");
            worst_time = worst_time.max(t0.elapsed().as_secs_f64());
            let truth = [
                ("pump.leakage_coefficient_m3", t.e_pv),
                ("pump.displacement_gain", t.gain),
                ("swash.angle_sensor_offset_rad", t.offset_rad),
                ("pump.turbulent_leakage_coefficient_m2", t.e_pt),
            ];
            for (p, v) in truth {
                // shared with the twin: a fitted parameter (a held one is at its generated
                // value; counted as covered only if that is the truth)
                let (ok, shown) = match lf.get(p) {
                    Some(f) => (
                        f.ci95[0] <= v && v <= f.ci95[1],
                        format!("{:.4e} [{:.4e}, {:.4e}]", f.value, f.ci95[0], f.ci95[1]),
                    ),
                    None => match lf.held.iter().find(|h| h.parameter == p) {
                        // held: the bootstrap interval with the selection repeated
                        Some(h) => (
                            h.ci95[0] <= v && v <= h.ci95[1],
                            format!(
                                "held at {:.4e} [{:.4e}, {:.4e}]",
                                h.value, h.ci95[0], h.ci95[1]
                            ),
                        ),
                        None => (false, "missing".into()),
                    },
                };
                cases += 1;
                if ok {
                    covered += 1;
                } else {
                    misses.push(format!(
                        "seed {seed} {name} {p}: truth {v:.4e}, {shown}; chosen {:?}",
                        lf.model_selection.chosen
                    ));
                }
            }
        }
    }
    let frac = covered as f64 / cases as f64;
    eprintln!(
        "coverage {covered}/{cases} = {frac:.3}; slowest fit {worst_time:.3} s; misses:\n{}",
        misses.join("\n")
    );
    assert!(
        frac >= 0.90,
        "coverage {covered}/{cases}:\n{}",
        misses.join("\n")
    );
    assert!(worst_time < 1.0, "a flow fit took {worst_time:.3} s");
}

#[test]
fn a_form_the_fit_lacks_is_flagged_with_its_variable() {
    let mp = mp();
    let e0 = mp.get("pump.leakage_coefficient_m3").expect("e0");
    let t = Truth {
        e_pv: e0,
        e_pt: 0.0,
        gain: 1.0,
        offset_rad: 0.0,
        bulk_pa: Some(1.7e9),
        angle_defect: 0.03,
        temperatures_c: &[40.0],
    };
    let (lf, _) = fit_flow(&sweep(&mp, &t, 5), &mp).expect("fit");
    assert!(lf.lack_of_fit.flagged, "{:?}", lf.lack_of_fit);
    assert_eq!(lf.lack_of_fit.pattern, "angle", "{:?}", lf.lack_of_fit);
    // and an adequate model is not flagged
    let t = Truth {
        angle_defect: 0.0,
        ..t
    };
    let (lf, _) = fit_flow(&sweep(&mp, &t, 5), &mp).expect("fit");
    assert!(!lf.lack_of_fit.flagged, "{:?}", lf.lack_of_fit);
}

#[test]
fn the_torque_fit_finds_the_pressure_term() {
    let mp = mp();
    let e0 = mp.get("pump.leakage_coefficient_m3").expect("e0");
    let e_pm0 = mp.get("pump.friction_coefficient_m3").expect("e_pm");
    let t = Truth {
        e_pv: e0,
        e_pt: 0.0,
        gain: 1.0,
        offset_rad: 0.0,
        bulk_pa: Some(1.7e9),
        angle_defect: 0.0,
        temperatures_c: &[30.0, 50.0],
    };
    let mut cover = [0; 2];
    for seed in 0..10 {
        let pts = sweep(&mp, &t, 900 + seed);
        let (lf, _) = fit_torque(&pts, &mp, None).expect("torque fit");
        assert!(
            lf.model_selection
                .chosen
                .iter()
                .any(|c| c == "pump.friction_pressure_coeff"),
            "{:?}",
            lf.model_selection
        );
        let cf = lf.get("pump.friction_pressure_coeff").expect("C_f");
        cover[0] += (cf.ci95[0] <= 0.01 && 0.01 <= cf.ci95[1]) as usize;
        let epm = lf.get("pump.friction_coefficient_m3").expect("E_pm");
        cover[1] += (epm.ci95[0] <= 1.1 * e_pm0 && 1.1 * e_pm0 <= epm.ci95[1]) as usize;
        assert_eq!(lf.correlation.names.len(), lf.correlation.matrix.len());
    }
    eprintln!("torque coverage C_f {}/10, E_pm {}/10", cover[0], cover[1]);
    assert!(cover[0] >= 8 && cover[1] >= 8, "{cover:?}");
}
