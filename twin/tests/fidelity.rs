//! Fidelity tests (issue 12): the loss laws of the running model against their closed forms,
//! convergence under step halving. Run in release mode (`cargo test --release`).

use std::f64::consts::PI;
use twin::model::{Evdp, Inputs, Outputs, State};
use twin::params::{estimate, Config, ModelParams};

fn params(preset: &str, overrides: &[(&str, f64)]) -> ModelParams {
    let mut cfg = Config::preset(preset).expect("preset");
    for (k, v) in overrides {
        cfg.overrides.insert(k.to_string(), *v);
    }
    estimate(&cfg).expect("estimate")
}

fn inputs(angle_deg: f64, load_pa: f64, ambient_k: f64) -> Inputs {
    Inputs {
        angle_cmd_rad: angle_deg.to_radians(),
        shaft_speed_rad_s: 7000.0 * PI / 30.0,
        load_pressure_pa: load_pa,
        boost_pressure_pa: 0.5e6,
        ambient_k,
        hold_temperatures: true,
    }
}

/// Runs `secs` and returns the mean leakage flow (m^3/s) and the mean outputs of interest over
/// the last `avg_s`.
fn run(m: &Evdp, st: &mut State, inp: &Inputs, secs: f64, avg_s: f64) -> Outputs {
    let n = (secs / m.dt).round() as usize;
    let n_avg = (avg_s / m.dt).round() as usize;
    let mut acc = Outputs::default();
    for k in 0..n {
        let o = m.step(inp, st).expect("step");
        if k >= n - n_avg {
            acc.flow_leak_m3_s += o.flow_leak_m3_s / n_avg as f64;
            acc.p_a_pa += o.p_a_pa / n_avg as f64;
            acc.p_b_pa += o.p_b_pa / n_avg as f64;
            acc.p_drain_pa += o.p_drain_pa / n_avg as f64;
        }
    }
    acc
}

/// E_pt that makes the turbulent term carry half the running model's leakage at the nominal
/// point.
fn half_turbulent(p: &ModelParams) -> f64 {
    let g = |n: &str| p.get(n).expect(n);
    let m = Evdp::new(p).expect("model");
    let q_nom = m.nominal_point(p).expect("nominal").flow_leak_m3_s;
    let rho = p
        .fluid_model()
        .density(g("pump.pressure_nominal_pa"), g("pump.fit_temperature_k"));
    0.5 * q_nom / (2.0 * g("pump.pressure_nominal_pa") / rho).sqrt()
}

#[test]
fn turbulent_leakage_follows_its_law_in_the_running_model() {
    // at a steady state the step's secant conductance is exact: the leakage the running model
    // reports equals the closed form E_pv dp/mu + E_pt sqrt(2 dp / rho) of both ports
    let base = params("evdp37kw", &[]);
    let e_pt = half_turbulent(&base);
    assert!(e_pt > 0.0);
    // E_pv held at the fit without the turbulent term (else the fit on the running model
    // takes the turbulent share out of the laminar one)
    let e_pv = base.get("pump.leakage_coefficient_m3").expect("e_pv");
    let p = params(
        "evdp37kw",
        &[
            ("pump.turbulent_leakage_coefficient_m2", e_pt),
            ("pump.leakage_coefficient_m3", e_pv),
        ],
    );
    let m = Evdp::new(&p).expect("model");
    let t = 323.15;
    let inp = inputs(18.0, 28e6, t);
    let mut st = m.initial_state(&inp, t);
    let o = run(&m, &mut st, &inp, 0.4, 0.1);
    let f = p.fluid_model();
    let port = |pp: f64| {
        let mu = f.viscosity(0.5 * (pp + o.p_drain_pa), t);
        m.leakage_flow_m3_s(1.0, pp - o.p_drain_pa, mu, f.density(pp, t))
    };
    let expected = port(o.p_a_pa) + port(o.p_b_pa);
    let rel = (o.flow_leak_m3_s - expected).abs() / expected;
    assert!(
        rel < 2e-3,
        "leakage {:e} m^3/s vs the closed form {expected:e} ({:.4} %)",
        o.flow_leak_m3_s,
        100.0 * rel
    );
    // and the term is really there: without it the leakage is about half
    let m0 = Evdp::new(&base).expect("model");
    let mut st0 = m0.initial_state(&inp, t);
    let o0 = run(&m0, &mut st0, &inp, 0.4, 0.1);
    let ratio = o.flow_leak_m3_s / o0.flow_leak_m3_s;
    assert!(
        (1.3..1.7).contains(&ratio),
        "leakage with E_pt / without: {ratio}"
    );
}

#[test]
fn turbulent_leakage_converges_under_step_halving() {
    // a load step 28 -> 1 MPa with the angle through centre (the transient the secant lags
    // over): the mean leakage over 10-50 ms after the step at dt, dt/2 and dt/4 converges
    // (measured: 0.26 % dt vs dt/2, 0.03 % dt/2 vs dt/4; the first 10 ms after the step differ by
    // 7-13 % with or without the turbulent term, the pressure collapse of the existing model)
    let base = params("evdp37kw", &[]);
    let e_pt = half_turbulent(&base);
    let mut res = Vec::new();
    for dt in [100e-6, 50e-6, 25e-6] {
        let p = params(
            "evdp37kw",
            &[
                ("pump.turbulent_leakage_coefficient_m2", e_pt),
                ("numerics.step_s", dt),
            ],
        );
        let m = Evdp::new(&p).expect("model");
        let t = 343.15;
        let full = inputs(18.0, 28e6, t);
        let mut st = m.initial_state(&full, t);
        run(&m, &mut st, &full, 0.2, 0.01);
        let unloaded = inputs(-4.0, 1e6, t);
        run(&m, &mut st, &unloaded, 0.01, 0.01);
        res.push(run(&m, &mut st, &unloaded, 0.04, 0.04).flow_leak_m3_s);
    }
    let rel = |a: f64, b: f64| (a - b).abs() / b.abs();
    let (d1, d2) = (rel(res[0], res[1]), rel(res[1], res[2]));
    assert!(
        d1 < 5e-3 && d2 < 0.5 * d1,
        "leakage after the step {res:?} m^3/s at dt, dt/2, dt/4: {:.3} %, {:.3} %",
        100.0 * d1,
        100.0 * d2
    );
}

/// eta_v = flow_a / flow_ideal and eta_m = D (p_a - p_b) / (2 pi T_shaft) of the full model at
/// the seed's nominal point (full displacement, the nominal pressure as load, the nominal speed,
/// boost 0.5 MPa), every temperature held at the fit temperature; means over 0.3-0.5 s.
fn nominal_efficiencies(p: &ModelParams) -> (f64, f64) {
    let g = |n: &str| p.get(n).expect(n);
    efficiencies_at(
        p,
        1.0,
        g("pump.pressure_nominal_pa"),
        g("pump.fit_temperature_k"),
    )
}

/// [`nominal_efficiencies`] at relative displacement `x`, load pressure `load_pa` and every
/// temperature held at `t`.
fn efficiencies_at(p: &ModelParams, x: f64, load_pa: f64, t: f64) -> (f64, f64) {
    let g = |n: &str| p.get(n).expect(n);
    let m = Evdp::new(p).expect("model");
    let a_max = g("pump.swash_angle_max_rad");
    let inp = Inputs {
        angle_cmd_rad: (x * a_max.tan()).atan(),
        shaft_speed_rad_s: g("pump.speed_nominal_rad_s"),
        load_pressure_pa: load_pa,
        boost_pressure_pa: 0.5e6,
        ambient_k: t,
        hold_temperatures: true,
    };
    let mut st = m.initial_state(&inp, t);
    let n = (0.5 / m.dt).round() as usize;
    let (mut q_a, mut q_i, mut t_th, mut t_sh) = (0.0, 0.0, 0.0, 0.0);
    for k in 0..n {
        let o = m.step(&inp, &mut st).expect("step");
        if k >= 3 * n / 5 {
            q_a += o.flow_a_m3_s;
            q_i += o.flow_ideal_m3_s;
            t_th += o.displacement_m3_rev * (o.p_a_pa - o.p_b_pa) / (2.0 * PI);
            t_sh += o.shaft_torque_nm;
        }
    }
    (q_a / q_i, t_th / t_sh)
}

#[test]
fn running_model_gives_the_seed_efficiencies_at_the_nominal_point() {
    // MODEL.md 2.3: eta_v = 0.95, eta_m = 0.90 at the nominal point, compressibility included,
    // in the model that runs (not the steady characteristic pump_point)
    for preset in ["evdp37kw", "prototype"] {
        let p = params(preset, &[]);
        let (eta_v, eta_m) = nominal_efficiencies(&p);
        println!("{preset}: eta_v {eta_v:.5} eta_m {eta_m:.5}");
        assert!((eta_v - 0.95).abs() < 0.002, "{preset} eta_v {eta_v}");
        assert!((eta_m - 0.90).abs() < 0.002, "{preset} eta_m {eta_m}");
    }
}

#[test]
fn wilson_loss_terms_keep_the_hot_oil_efficiency_plausible() {
    // issue 12 item 2: with only the viscous friction term the hydro-mechanical efficiency at
    // full load in 140 degC oil was about 0.97 (viscous friction 0.23-0.25x nominal); with the
    // pressure-proportional and constant terms on it stays well below that, and it falls at part
    // displacement (the loss does not shrink with the ideal torque)
    let p = params("evdp37kw", &[]);
    assert!(p.get("pump.friction_pressure_coeff").expect("c_f") > 0.0);
    assert!(p.get("pump.friction_constant_nm").expect("t_c") > 0.0);
    let viscous_only = params(
        "evdp37kw",
        &[
            ("pump.friction_pressure_coeff", 0.0),
            ("pump.friction_constant_nm", 0.0),
            ("pump.friction_displacement_slope", 0.0),
        ],
    );
    let hot = 413.15;
    let (_, eta_m) = efficiencies_at(&p, 1.0, 28e6, hot);
    let (_, eta_m0) = efficiencies_at(&viscous_only, 1.0, 28e6, hot);
    let (_, eta_m_part) = efficiencies_at(&p, 0.3, 10e6, hot);
    println!(
        "hot oil eta_m: Wilson {eta_m:.4}, viscous only {eta_m0:.4}, part load {eta_m_part:.4}"
    );
    assert!(eta_m0 > 0.96, "viscous-only hot-oil eta_m {eta_m0}");
    assert!((0.90..0.95).contains(&eta_m), "hot-oil eta_m {eta_m}");
    assert!(
        eta_m_part < eta_m - 0.05,
        "part-load hot-oil eta_m {eta_m_part}"
    );
    // and both sets still give the seed's values at the nominal point
    for q in [&p, &viscous_only] {
        let (v, m) = nominal_efficiencies(q);
        assert!(
            (v - 0.95).abs() < 0.002 && (m - 0.90).abs() < 0.002,
            "{v} {m}"
        );
    }
}

#[test]
fn reference_duty_2_to_3_s_is_unloaded_fast_control() {
    // MODEL.md 5 (revised): over 2.2-2.9 s of the first cycle the seed has shaft and servo
    // powers each about 1 kW and the efficiency outside 0-100 %. The corrected duty (0 +- 4 deg
    // at 5 Hz, 1 MPa) gives the shaft power (measured 1542 W; the first reconstruction drew
    // 22.4 kW); the servo power is NOT reproduced (measured: mean 53 W, positive part 71 W,
    // |P| 89 W, copper 43 W) and the instantaneous efficiency stays in -0.000..0.139 (issue 12
    // item 3, open). This test holds what is reproduced and the servo figure's order, so that a
    // change that reaches the seed's 0.5-2 kW shows here.
    use twin::duty::DutyCycle;
    use twin::sim::{simulate, RunOptions};
    let p = params("evdp37kw", &[]);
    let m = Evdp::new(&p).expect("model");
    let d = DutyCycle::builtin("evdp37kw-reference").expect("duty");
    let opts = RunOptions {
        max_time_s: Some(3.0),
        record_every: 1,
        probe_bandwidth: false,
        ..Default::default()
    };
    let (mut shaft, mut servo, mut n) = (0.0, 0.0, 0.0);
    let mut eff_max = f64::NEG_INFINITY;
    simulate(
        &m,
        &p,
        &d,
        opts,
        &mut |o: &Outputs| {
            if (2.2..2.9).contains(&o.t_s) {
                shaft += o.power_shaft_w;
                servo += o.power_electric_w;
                n += 1.0;
                let p_in = o.power_shaft_w + o.power_electric_w;
                if p_in.abs() > 1.0 {
                    eff_max = eff_max.max(o.power_hydraulic_w / p_in);
                }
            }
        },
        &mut |_, _| true,
    )
    .expect("run");
    let (shaft, servo) = (shaft / n, servo / n);
    println!("2.2-2.9 s: shaft {shaft:.0} W, servo {servo:.0} W, efficiency max {eff_max:.3}");
    assert!(n > 1000.0);
    assert!(
        (500.0..2000.0).contains(&shaft),
        "mean shaft power {shaft} W"
    );
    assert!((10.0..500.0).contains(&servo), "mean servo power {servo} W");
    assert!(eff_max < 0.3, "unloaded: efficiency up to {eff_max}");
}
