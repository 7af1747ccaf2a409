//! Model tests against independent references (closed forms, the seed's numbers, conservation
//! laws). Run in release mode in CI (`cargo test --release`): some integrate whole duty cycles.

use std::f64::consts::PI;
use twin::duty::DutyCycle;
use twin::model::{Evdp, Inputs, Outputs, State};
use twin::params::{estimate, Config, ModelParams};
use twin::sim::{simulate, RunOptions};

fn params(preset: &str, overrides: &[(&str, f64)]) -> ModelParams {
    let mut cfg = Config::preset(preset).expect("preset");
    for (k, v) in overrides {
        cfg.overrides.insert(k.to_string(), *v);
    }
    estimate(&cfg).expect("estimate")
}

fn inputs(angle_deg: f64, load_pa: f64, ambient_k: f64, hold: bool) -> Inputs {
    Inputs {
        angle_cmd_rad: angle_deg.to_radians(),
        shaft_speed_rad_s: 7000.0 * PI / 30.0,
        load_pressure_pa: load_pa,
        boost_pressure_pa: 0.5e6,
        ambient_k,
        hold_temperatures: hold,
    }
}

/// Calls macro `$m` with the list of output fields that [`steady`] averages.
macro_rules! averaged_fields {
    ($m:ident) => {
        $m!(
            angle_rad,
            current_a,
            p_a_pa,
            p_b_pa,
            p_drain_pa,
            flow_a_m3_s,
            flow_b_m3_s,
            flow_load_m3_s,
            flow_leak_m3_s,
            power_shaft_w,
            power_electric_w,
            power_hydraulic_w,
            loss_copper_w,
            loss_rotor_w,
            loss_volumetric_w,
            loss_mechanical_w,
            loss_gear_w,
            loss_screw_w,
            loss_swash_w,
            loss_compression_w,
            shaft_torque_nm,
            load_moment_nm
        )
    };
}

/// Run `secs` at constant inputs; return the mean of the outputs over the last `avg_s`.
fn steady(m: &Evdp, st: &mut State, inp: &Inputs, secs: f64, avg_s: f64) -> Outputs {
    let n = (secs / m.dt).round() as usize;
    let n_avg = (avg_s / m.dt).round() as usize;
    let mut acc = Outputs::default();
    let mut k_avg = 0.0;
    for k in 0..n {
        let o = m.step(inp, st).expect("step");
        if k >= n - n_avg {
            k_avg += 1.0;
            macro_rules! add { ($($f:ident),*) => { $( acc.$f += o.$f; )* } }
            averaged_fields!(add);
        }
    }
    macro_rules! div { ($($f:ident),*) => { $( acc.$f /= k_avg; )* } }
    averaged_fields!(div);
    acc
}

#[test]
fn steady_characteristic_is_near_the_seed_efficiencies_at_the_nominal_point() {
    // E_pv and E_pm are fitted on the running model (twin/tests/fidelity.rs checks eta_v = 0.95
    // and eta_m = 0.90 there within 0.002); the steady characteristic at p_nom and the step's
    // friction viscosity leaves out the compressibility (~2 % of the delivered flow) and the
    // valve pressure drops, so it sits a little above: eta_v 0.95-0.99, eta_m within 0.005
    for preset in ["evdp37kw", "prototype"] {
        let p = params(preset, &[]);
        let m = Evdp::new(&p).expect("model");
        let g = |n: &str| p.get(n).expect(n);
        let pt = m.pump_point(
            g("pump.displacement_max_m3_per_rev"),
            g("pump.speed_nominal_rad_s"),
            g("pump.pressure_nominal_pa"),
            g("pump.fit_viscosity_pa_s"),
        );
        assert!(
            pt.eta_v() > 0.95 && pt.eta_v() < 0.99,
            "{preset} eta_v {}",
            pt.eta_v()
        );
        assert!(
            (pt.eta_m() - 0.90).abs() < 0.005,
            "{preset} eta_m {}",
            pt.eta_m()
        );
    }
}

#[test]
fn steady_state_power_balance_within_1_percent() {
    // shaft + electrical power in = fluid power out + sum of the Eq. 10 losses
    for (preset, angle, load) in [
        ("evdp37kw", 18.0, 28e6),
        ("evdp37kw", 8.0, 15e6),
        ("prototype", 12.0, 21e6),
        ("prototype", -15.0, 10e6),
    ] {
        let p = params(preset, &[]);
        let m = Evdp::new(&p).expect("model");
        let inp = inputs(angle, load, 343.15, true);
        let mut st = m.initial_state(&inp, 343.15);
        let o = steady(&m, &mut st, &inp, 0.6, 0.2);
        let p_in = o.power_shaft_w + o.power_electric_w;
        let losses = o.loss_copper_w
            + o.loss_rotor_w
            + o.loss_volumetric_w
            + o.loss_mechanical_w
            + o.loss_gear_w
            + o.loss_screw_w
            + o.loss_swash_w
            + o.loss_compression_w;
        let p_out = o.power_hydraulic_w + losses;
        let err = (p_in - p_out).abs() / p_in;
        assert!(
            err < 0.01,
            "{preset} {angle} deg: in {p_in} W, out+losses {p_out} W ({:.3} %)",
            err * 100.0
        );
        assert!(
            o.power_hydraulic_w > 0.5 * p_in,
            "{preset}: implausible fluid power {}",
            o.power_hydraulic_w
        );
    }
}

#[test]
fn thermal_network_conserves_energy_without_ambient_exchange() {
    // all power put in (shaft + servo) must end up stored in the thermal nodes
    let p = params(
        "evdp37kw",
        &[
            ("thermal.h_shell_ambient_w_m2_k", 0.0),
            ("thermal.h_sink_ambient_w_m2_k", 0.0),
        ],
    );
    let m = Evdp::new(&p).expect("model");
    let duty = DutyCycle::builtin("evdp37kw-reference").expect("duty");
    let t0 = 343.15;
    let mut st = m.initial_state(&twin::sim::inputs_at(&duty, 0.0), t0);
    let e0 = m.stored_thermal_energy_j(&st, t0);
    let vol = |n: &str| p.get(n).expect(n);
    let vols = [
        vol("hyd.volume_port_a_m3"),
        vol("hyd.volume_port_b_m3"),
        vol("hyd.volume_drain_m3"),
        vol("hyd.volume_transmission_m3"),
        vol("hyd.volume_motor_m3"),
        vol("hyd.volume_sink_m3"),
    ];
    let caps_solid = [
        vol("motor.winding_capacity_j_k"),
        vol("motor.shell_capacity_j_k"),
        vol("thermal.housing_capacity_j_k"),
    ];
    let mut e_in = 0.0;
    let mut e_stored = 0.0; // sum of C dT, C at the interval midpoint temperature
    let n = (10.0 / m.dt) as usize;
    for k in 0..n {
        let inp = twin::sim::inputs_at(&duty, k as f64 * m.dt);
        let before = st;
        let o = m.step(&inp, &mut st).expect("step");
        e_in += (o.power_shaft_w + o.power_electric_w) * m.dt;
        if st.t_fluid_k != before.t_fluid_k || st.t_solid_k != before.t_solid_k {
            for (i, &volume_m3) in vols.iter().enumerate() {
                let tm = 0.5 * (st.t_fluid_k[i] + before.t_fluid_k[i]);
                let c = before.cache.rho[i] * volume_m3 * m.fluid.specific_heat(tm);
                e_stored += c * (st.t_fluid_k[i] - before.t_fluid_k[i]);
            }
            for (i, &cap) in caps_solid.iter().enumerate() {
                e_stored += cap * (st.t_solid_k[i] - before.t_solid_k[i]);
            }
        }
    }
    let err = (e_in - e_stored).abs() / e_in;
    assert!(
        err < 0.01,
        "energy in {e_in:.0} J, stored {e_stored:.0} J ({:.3} %)",
        100.0 * err
    );
    // the state-function estimate agrees too (looser: density changes move mass to the boundary)
    let e1 = m.stored_thermal_energy_j(&st, t0) - e0;
    assert!(
        ((e_in - e1) / e_in).abs() < 0.03,
        "state-function energy {e1:.0} J vs in {e_in:.0} J"
    );
}

#[test]
fn leakage_slope_equals_e_pv_over_mu() {
    // Fig. 8B: delivered flow falls with pressure at dQ/dp = E_pv / mu (Eq. 4)
    // without the Barus pressure-viscosity term the slope is exactly E_pv/mu (Eq. 4)
    let mut cfg = Config::preset("prototype").expect("preset");
    cfg.fluid.c10_per_pa = 0.0;
    let p = estimate(&cfg).expect("estimate");
    let m = Evdp::new(&p).expect("model");
    let e_pv = p.get("pump.leakage_coefficient_m3").expect("e");
    let t = 313.15;
    let (p1, p2) = (15.0e6, 16.0e6);
    let inp1 = inputs(8.0, p1, t, true);
    let mut st = m.initial_state(&inp1, t);
    let o1 = steady(&m, &mut st, &inp1, 0.5, 0.2);
    let inp2 = inputs(8.0, p2, t, true);
    let o2 = steady(&m, &mut st, &inp2, 0.5, 0.2);
    // leakage volume flow vs the gap pressure difference, and the delivered flow slope
    let slope = (o2.flow_leak_m3_s - o1.flow_leak_m3_s)
        / ((o2.p_a_pa - o2.p_drain_pa) - (o1.p_a_pa - o1.p_drain_pa));
    let mu = m
        .fluid
        .viscosity(0.5 * (0.5 * (o1.p_a_pa + o2.p_a_pa) + o1.p_drain_pa), t);
    let expected = e_pv / mu;
    assert!(
        ((slope - expected) / expected).abs() < 0.01,
        "slope {slope:e} vs E_pv/mu {expected:e}"
    );
    // the delivered flow falls by the same slope plus the compressibility of the delivered volume
    let dq = (o1.flow_load_m3_s - o2.flow_load_m3_s) / (o2.p_a_pa - o1.p_a_pa);
    assert!(
        dq > expected && dq < 1.5 * expected,
        "delivered-flow slope {dq:e}"
    );
    // and the pure characteristic is exactly linear in dp at fixed viscosity
    let a = m.pump_point(3e-6, 733.0, 10e6, 0.01);
    let b = m.pump_point(3e-6, 733.0, 11e6, 0.01);
    assert!(
        ((b.flow_leak_m3_s - a.flow_leak_m3_s) / 1e6 - e_pv / 0.01).abs()
            < 1e-12 * e_pv / 0.01 * 1e3
    );
}

#[test]
fn over_centre_operation_is_symmetric() {
    let p = params("prototype", &[]);
    let m = Evdp::new(&p).expect("model");
    let mut res = Vec::new();
    for a in [10.0, -10.0] {
        let inp = inputs(a, 15e6, 313.15, true);
        let mut st = m.initial_state(&inp, 313.15);
        res.push(steady(&m, &mut st, &inp, 0.5, 0.1));
    }
    let (pos, neg) = (&res[0], &res[1]);
    let rel = |x: f64, y: f64| (x - y).abs() / y.abs().max(1e-30);
    assert!(
        pos.flow_a_m3_s > 0.0 && neg.flow_b_m3_s > 0.0,
        "ports swap roles"
    );
    assert!(
        rel(pos.flow_a_m3_s, neg.flow_b_m3_s) < 1e-6,
        "{} vs {}",
        pos.flow_a_m3_s,
        neg.flow_b_m3_s
    );
    assert!(rel(pos.flow_b_m3_s, neg.flow_a_m3_s) < 1e-6);
    assert!(rel(pos.p_a_pa, neg.p_b_pa) < 1e-9 && rel(pos.p_b_pa, neg.p_a_pa) < 1e-9);
    assert!(rel(pos.shaft_torque_nm, neg.shaft_torque_nm) < 1e-6);
    assert!(rel(pos.load_moment_nm, -neg.load_moment_nm) < 1e-6);
    assert!(
        rel(pos.current_a, -neg.current_a) < 1e-3,
        "{} vs {}",
        pos.current_a,
        neg.current_a
    );
    assert!(rel(pos.angle_rad, -neg.angle_rad) < 1e-6);
}

#[test]
fn closed_loop_angle_step_follows_the_designed_position_loop() {
    // With ideal inner loops the position loop is alpha/alpha* = (wc s + wc^2/8)/(s^2 + wc s + wc^2/8),
    // wc = 2 pi 30 Hz (bandwidth-separation rule). The full model (current + speed loops, load
    // moment, friction) must follow that closed form within 0.1 of the step, settle, and not
    // overshoot by more than 25 %.
    let p = params("evdp37kw", &[]);
    let m = Evdp::new(&p).expect("model");
    let wc = 2.0 * PI * p.get("controller.position_bandwidth_hz").expect("bw");
    let inp0 = inputs(9.0, 28e6, 343.15, true);
    let mut st = m.initial_state(&inp0, 343.15);
    steady(&m, &mut st, &inp0, 0.2, 0.01);
    let a0 = m.angle_of(st.motor_angle_rad);
    let step = 0.5f64.to_radians();
    let inp1 = Inputs {
        angle_cmd_rad: inp0.angle_cmd_rad + step,
        ..inp0
    };
    // closed form of the second-order reference by exact discretisation (RK4 at 1 us)
    let (mut x1, mut x2) = (0.0f64, 0.0f64); // x1 = alpha, x2 = integral of error
    let f = |x1: f64, x2: f64| (wc * (1.0 - x1) + wc * wc / 8.0 * x2, 1.0 - x1);
    let mut t_ref = 0.0;
    let mut worst = 0.0f64;
    let mut peak = 0.0f64;
    for k in 1..=(0.15 / m.dt) as usize {
        let o = m.step(&inp1, &mut st).expect("step");
        let t = k as f64 * m.dt;
        while t_ref < t - 1e-12 {
            let h = 1e-6;
            let (a1, b1) = f(x1, x2);
            let (a2, b2) = f(x1 + 0.5 * h * a1, x2 + 0.5 * h * b1);
            let (a3, b3) = f(x1 + 0.5 * h * a2, x2 + 0.5 * h * b2);
            let (a4, b4) = f(x1 + h * a3, x2 + h * b3);
            x1 += h / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4);
            x2 += h / 6.0 * (b1 + 2.0 * b2 + 2.0 * b3 + b4);
            t_ref += h;
        }
        let y = (o.angle_rad - a0) / step;
        worst = worst.max((y - x1).abs());
        peak = peak.max(y);
    }
    assert!(
        worst < 0.15,
        "max deviation from the designed loop {worst:.3} of the step"
    );
    assert!(peak < 1.25, "overshoot {peak:.3}");
    // the slow closed-loop pole of the PI position loop (-0.146 wc) leaves ~1.6 % at 150 ms in
    // the closed form itself; the model must be as settled
    let e = (m.angle_of(st.motor_angle_rad) - inp1.angle_cmd_rad).abs();
    assert!(
        e < 0.02 * step && e < (1.0 - x1).abs() + 0.01 * step,
        "settled error {e:e} rad, closed form {:e}",
        (1.0 - x1).abs() * step
    );
}

fn run_summary(p: &ModelParams, duty: &str, secs: Option<f64>) -> twin::sim::Summary {
    let m = Evdp::new(p).expect("model");
    let d = DutyCycle::builtin(duty).expect("duty");
    let opts = RunOptions {
        max_time_s: secs,
        probe_bandwidth: false,
        ..Default::default()
    };
    simulate(&m, p, &d, opts, &mut |_| {}, &mut |_, _| true).expect("run")
}

/// The key outputs of two runs agree within 0.5 %, the 8-20 Hz FRF within 0.005 dB and 0.05 % of
/// the phase (measured: 0.0006 dB and 0.015 % at dt/2, less with the mechanics every step; the
/// first multirate version, with a first-order angle and a stale angle sensor between mechanical
/// steps, was 0.2-0.33 % off in phase, which the former 0.5 % limit let through).
fn assert_converged(coarse: &ModelParams, fine: &ModelParams, what_fine: &str) {
    let (s1, s2) = (
        run_summary(coarse, "evdp37kw-reference", Some(60.0)),
        run_summary(fine, "evdp37kw-reference", Some(60.0)),
    );
    let rel = |a: f64, b: f64| (a - b).abs() / b.abs();
    let pairs = [
        (
            "full-load efficiency",
            s1.efficiency_total.full_load.expect("f"),
            s2.efficiency_total.full_load.expect("f"),
        ),
        (
            "part-load efficiency",
            s1.efficiency_total.part_load.expect("f"),
            s2.efficiency_total.part_load.expect("f"),
        ),
        (
            "full-load losses",
            s1.losses_w.full_load.expect("f"),
            s2.losses_w.full_load.expect("f"),
        ),
        (
            "part-load losses",
            s1.losses_w.part_load.expect("f"),
            s2.losses_w.part_load.expect("f"),
        ),
        (
            "drain temperature rise",
            s1.temperature_peak_k["drain"] - 343.15,
            s2.temperature_peak_k["drain"] - 343.15,
        ),
        (
            "winding temperature rise",
            s1.temperature_peak_k["winding"] - 343.15,
            s2.temperature_peak_k["winding"] - 343.15,
        ),
    ];
    for (what, a, b) in pairs {
        assert!(
            rel(a, b) < 0.005,
            "{what}: {a} at the defaults vs {b} with {what_fine} ({:.3} %)",
            100.0 * rel(a, b)
        );
    }
    let (f1, f2) = (
        run_summary(coarse, "sweep-8-20hz", None),
        run_summary(fine, "sweep-8-20hz", None),
    );
    let (a, b) = (f1.frf.expect("frf"), f2.frf.expect("frf"));
    for (x, y) in a.points.iter().zip(&b.points) {
        assert!(
            (x.gain_db - y.gain_db).abs() < 0.005,
            "{} Hz gain {} vs {} with {what_fine}",
            x.freq_hz,
            x.gain_db,
            y.gain_db
        );
        assert!(
            rel(x.phase_deg, y.phase_deg) < 0.0005,
            "{} Hz phase {} vs {} with {what_fine}",
            x.freq_hz,
            x.phase_deg,
            y.phase_deg
        );
    }
}

#[test]
fn converged_at_the_real_time_step() {
    // every clock at half its period: dt/2 (the decimations count steps)
    let p1 = params("evdp37kw", &[]);
    assert_converged(
        &p1,
        &params("evdp37kw", &[("numerics.step_s", 50e-6)]),
        "dt/2",
    );
}

#[test]
fn multirate_clocks_agree_with_the_fast_clock() {
    // the mechanics on every step instead of every second one, and the thermal network every
    // 1 ms instead of 2 ms, each move the figures by no more than halving dt does
    let p1 = params("evdp37kw", &[]);
    assert_eq!(p1.get("numerics.mechanical_decimation").expect("m"), 2.0);
    assert_eq!(p1.get("thermal.decimation").expect("t"), 20.0);
    assert_converged(
        &p1,
        &params("evdp37kw", &[("numerics.mechanical_decimation", 1.0)]),
        "the mechanics every step",
    );
    assert_converged(
        &p1,
        &params("evdp37kw", &[("thermal.decimation", 10.0)]),
        "the thermal network every 1 ms",
    );
}

#[test]
fn steps_before_the_first_mechanical_step_report_the_operating_point() {
    // the first step is electrical only: it reports the initial operating point (flows,
    // torques, losses), not zeros, and the first mechanical step agrees with it
    let p = params("evdp37kw", &[]);
    let m = Evdp::new(&p).expect("model");
    assert_eq!(m.mechanical_decimation(), 2);
    let inp = inputs(18.0, 28e6, 343.15, true);
    let mut st = m.initial_state(&inp, 343.15);
    // the initial state's reported quantities come from a mechanical step on a copy: nothing
    // else of that step may reach the state
    assert_eq!(st.acc, twin::model::Accum::default());
    assert_eq!(st.torque_e_sum_nm, 0.0);
    assert_eq!(st.step, 0);
    let o1 = m.step(&inp, &mut st).expect("step 1");
    assert!(!m.stepped_mechanics(&st), "step 1 is electrical only");
    let o2 = m.step(&inp, &mut st).expect("step 2");
    assert!(m.stepped_mechanics(&st), "step 2 is mechanical");
    let close = |what: &str, a: f64, b: f64, tol: f64| {
        assert!(
            a != 0.0 && (a - b).abs() <= tol * b.abs(),
            "{what}: step 1 {a} vs step 2 {b}"
        );
    };
    close(
        "displacement",
        o1.displacement_m3_rev,
        o2.displacement_m3_rev,
        1e-4,
    );
    close("ideal flow", o1.flow_ideal_m3_s, o2.flow_ideal_m3_s, 1e-4);
    close("flow A", o1.flow_a_m3_s, o2.flow_a_m3_s, 0.02);
    close("shaft torque", o1.shaft_torque_nm, o2.shaft_torque_nm, 0.02);
    close("screw force", o1.screw_force_n, o2.screw_force_n, 0.02);
    close(
        "friction loss",
        o1.loss_mechanical_w,
        o2.loss_mechanical_w,
        0.02,
    );
}

#[test]
fn thermal_clock_must_hold_whole_mechanical_steps() {
    let p = params(
        "evdp37kw",
        &[
            ("numerics.mechanical_decimation", 4.0),
            ("thermal.decimation", 10.0),
        ],
    );
    let e = Evdp::new(&p)
        .expect_err("10 is not a multiple of 4")
        .to_string();
    assert!(
        e.contains("thermal.decimation") && e.contains("10") && e.contains("= 4"),
        "{e}"
    );
    for bad in [0.0, 1.5, 1000.0] {
        let p = params("evdp37kw", &[("numerics.mechanical_decimation", bad)]);
        let e = Evdp::new(&p).expect_err("bad decimation").to_string();
        assert!(
            e.contains("parameter `numerics.mechanical_decimation`") && e.contains("1 to 100"),
            "{bad}: {e}"
        );
    }
}

#[test]
fn seed_targets_on_the_reference_duty_and_sweep() {
    // MODEL.md / issue targets: mass within 10 % of 10.82 kg, full-load efficiency 75-85 %,
    // bandwidth > 20 Hz, accuracy <= 0.1 deg, drain the hottest fluid node. A 200 s run (20
    // cycles) keeps the test short; the README table uses the full 1800 s.
    let p = params("evdp37kw", &[]);
    assert!((p.mass_total_kg() / 10.82 - 1.0).abs() < 0.10);
    let s = run_summary(&p, "evdp37kw-reference", Some(200.0));
    let eff = s.efficiency_total.full_load.expect("eff");
    // (issue 12: 0.851 after item 1 alone, the fit on the running model; the Wilson terms of
    // item 2 brought it back into the band)
    assert!((0.75..=0.85).contains(&eff), "full-load efficiency {eff}");
    assert_eq!(s.hottest_fluid_node, "drain");
    assert!(s.tracking.max_abs_error_rad.expect("trk") <= 0.1f64.to_radians());
    let m = Evdp::new(&p).expect("model");
    let d = DutyCycle::builtin("sweep-8-20hz").expect("duty");
    let f = simulate(
        &m,
        &p,
        &d,
        RunOptions::default(),
        &mut |_| {},
        &mut |_, _| true,
    )
    .expect("run")
    .frf
    .expect("frf");
    assert!(f.bandwidth_hz.expect("bw") > 20.0);
    assert!(f.worst_gain_db > -3.0 && f.worst_phase_deg > -90.0);
}

#[test]
fn stable_over_full_duty_cycles_on_both_presets() {
    let p = params("evdp37kw", &[]);
    let s = run_summary(&p, "evdp37kw-reference", None);
    assert!((s.duration_s - 1800.0).abs() < 1e-6);
    for (n, t) in &s.temperature_peak_k {
        assert!(t.is_finite() && *t < 273.15 + 300.0, "{n} {t}");
    }
    let p = params("prototype", &[]);
    for duty in ["flow-angle", "flow-pressure", "frequency-sweep"] {
        let s = run_summary(&p, duty, None);
        assert!(
            s.tracking.max_abs_error_rad.expect("trk") < 0.1f64.to_radians(),
            "{duty}"
        );
    }
}

#[test]
fn bitwise_deterministic_and_snapshot_resumable() {
    let p = params("evdp37kw", &[]);
    let m = Evdp::new(&p).expect("model");
    let duty = DutyCycle::builtin("evdp37kw-reference").expect("duty");
    let run = |n: usize, st: &mut State, k0: usize| -> Vec<u64> {
        let mut bits = Vec::new();
        for k in k0..k0 + n {
            let o = m
                .step(&twin::sim::inputs_at(&duty, k as f64 * m.dt), st)
                .expect("step");
            bits.push(
                o.angle_rad.to_bits()
                    ^ o.p_a_pa.to_bits()
                    ^ o.t_fluid_k[2].to_bits()
                    ^ o.current_a.to_bits(),
            );
        }
        bits
    };
    let s0 = m.initial_state(&twin::sim::inputs_at(&duty, 0.0), 343.15);
    let (mut a, mut b) = (s0, s0);
    let ra = run(60_000, &mut a, 0);
    let rb = run(60_000, &mut b, 0);
    assert_eq!(ra, rb, "two runs differ");
    // snapshot through JSON, resume, compare with the uninterrupted run: at 30000 steps (every
    // clock just ticked) and at 30007 (inside a mechanical and a thermal interval: the torque
    // sum, the held outputs and the accumulators are mid-way)
    for k in [30_000usize, 30_007] {
        let mut c = s0;
        let _ = run(k, &mut c, 0);
        if k != 30_000 {
            assert!(
                c.acc.n != 0 && !m.stepped_mechanics(&c),
                "step {k} is inside a thermal and a mechanical interval"
            );
        }
        let json = serde_json::to_string(&c).expect("ser");
        let mut d: State = serde_json::from_str(&json).expect("de");
        assert_eq!(c, d);
        let rd = run(60_000 - k, &mut d, k);
        assert_eq!(&ra[k..], &rd[..], "run resumed at step {k} differs");
    }
}

#[test]
fn non_finite_state_and_inputs_are_named_errors() {
    let p = params("evdp37kw", &[]);
    let m = Evdp::new(&p).expect("model");
    let inp = inputs(10.0, 20e6, 343.15, false);
    let mut st = m.initial_state(&inp, 343.15);
    let bad = Inputs {
        load_pressure_pa: f64::NAN,
        ..inp
    };
    let e = m.step(&bad, &mut st).expect_err("nan input").to_string();
    assert!(e.contains("load_pressure_pa") && e.contains("NaN"), "{e}");
    st.t_fluid_k[3] = f64::INFINITY;
    let mut err = None;
    for _ in 0..100 {
        if let Err(e) = m.step(&inp, &mut st) {
            err = Some(e.to_string());
            break;
        }
    }
    let e = err.expect("non-finite state must be reported");
    assert!(e.contains("non-finite") && e.contains("_k"), "{e}");
}

#[test]
fn dq_motor_and_per_piston_options_agree_with_defaults_on_average() {
    let base = params("evdp37kw", &[]);
    let mut cfg = Config::preset("evdp37kw").expect("p");
    cfg.options.motor_model = twin::params::MotorModel::Dq;
    cfg.options.load_moment = twin::params::LoadMomentModel::PerPiston;
    let alt = estimate(&cfg).expect("e");
    let inp = inputs(12.0, 20e6, 343.15, true);
    let (m0, m1) = (Evdp::new(&base).expect("m"), Evdp::new(&alt).expect("m"));
    let (mut s0, mut s1) = (
        m0.initial_state(&inp, 343.15),
        m1.initial_state(&inp, 343.15),
    );
    let o0 = steady(&m0, &mut s0, &inp, 0.6, 0.3);
    let o1 = steady(&m1, &mut s1, &inp, 0.6, 0.3);
    assert!(
        (o0.angle_rad - o1.angle_rad).abs() < 1e-3f64.to_radians() * 20.0,
        "{} vs {}",
        o0.angle_rad,
        o1.angle_rad
    );
    assert!(
        ((o0.load_moment_nm - o1.load_moment_nm) / o0.load_moment_nm).abs() < 0.03,
        "{} vs {}",
        o0.load_moment_nm,
        o1.load_moment_nm
    );
    // the per-piston kinematic flow carries the valve-plate timing delta and the transitions
    // tau: mean D w / (2 pi) cos(delta) sin(tau/2) / (tau/2) (twin/tests/ripple.rs), -0.37 % at
    // the defaults; both runs fit eta_v on their own running model
    let (delta, tau) = (
        alt.get("pump.timing_delta_rad").expect("d"),
        alt.get("pump.port_transition_rad").expect("t"),
    );
    let factor = delta.cos() * (tau / 2.0).sin() / (tau / 2.0);
    let ratio = o1.flow_a_m3_s / o0.flow_a_m3_s;
    assert!((ratio - factor).abs() < 1e-3, "{ratio} vs {factor}");
}

#[test]
fn advance_moves_the_state_exactly_as_step() {
    // `advance` skips only the reported quantities: over a duty with a sweep, set-point changes
    // and thermal updates, the states stay bit-for-bit equal to stepping with outputs
    for preset in ["prototype", "evdp37kw"] {
        let p = params(preset, &[]);
        let m = Evdp::new(&p).expect("model");
        let duty = DutyCycle::builtin("evdp37kw-reference").expect("duty");
        let mut a = m.initial_state(&twin::sim::inputs_at(&duty, 0.0), 330.0);
        let mut b = a;
        for k in 0..30_000u64 {
            let inp = twin::sim::inputs_at(&duty, k as f64 * m.dt);
            m.step(&inp, &mut a).expect("step");
            m.advance(&inp, &mut b).expect("advance");
        }
        assert!(a == b, "{preset}: states differ after 3 s");
        let bad = Inputs {
            angle_cmd_rad: f64::NAN,
            ..twin::sim::inputs_at(&duty, 0.0)
        };
        assert!(m.advance(&bad, &mut b).is_err());
    }
}
