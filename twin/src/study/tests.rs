use super::*;
use crate::params::{estimate, Config};

fn base() -> Config {
    Config::preset("evdp37kw").expect("preset")
}

fn splitmix(seed: u64) -> impl FnMut() -> f64 {
    let mut s = seed;
    move || {
        s = s.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = s;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        (z >> 11) as f64 / (1u64 << 53) as f64
    }
}

#[test]
fn sizing_returns_baseline_for_ratio_1_exactly() {
    let b = base();
    let ml = nominal_load_moment_nm(&estimate(&b).expect("e")).expect("m");
    for c in [
        SizingCriterion::Moment,
        SizingCriterion::Acceleration,
        SizingCriterion::None,
    ] {
        let (s, cfg) = size_motor(&b, 1.0, c, ml).expect("size");
        assert_eq!(
            s.motor_torque_nominal_nm, b.active.motor_torque_nominal_nm,
            "{c:?}"
        );
        assert_eq!(
            cfg.active.motor_torque_nominal_nm,
            b.active.motor_torque_nominal_nm
        );
        assert!(s.met);
        // the ratio-1 case above is the early return; just past it (1 + 1e-9: still no
        // gearbox) the solver runs and must land on the baseline motor too (the sizing is
        // continuous in the ratio). For Acceleration this needs the baseline's branch: the
        // lowest crossing would be a motor 54 % smaller with the same acceleration.
        if c != SizingCriterion::None {
            let (s, cfg) = size_motor(&b, 1.0 + 1e-9, c, ml).expect("size");
            let rel = s.motor_torque_nominal_nm / b.active.motor_torque_nominal_nm - 1.0;
            assert!(
                s.met && s.evaluations > 1,
                "{c:?}: solver did not run: {s:?}"
            );
            assert!(
                rel.abs() < 1e-5,
                "{c:?}: torque off the baseline by {rel:e}: {s:?}"
            );
            let got = capability(&estimate(&cfg).expect("e"), ml)
                .expect("c")
                .value(c);
            assert!(
                ((got - s.target) / s.target).abs() <= SIZING_RTOL,
                "{c:?}: {s:?}"
            );
        }
    }
    // why the branch matters: the baseline is past the acceleration maximum (falling
    // branch), and a much smaller motor reaches the same acceleration
    let accel = |t: f64| {
        let mut c = b.clone();
        c.active.motor_torque_nominal_nm = t;
        capability(&estimate(&c).expect("e"), ml)
            .expect("c")
            .accel_peak_rad_s2
    };
    let t0 = b.active.motor_torque_nominal_nm;
    assert!(accel(0.99 * t0) > accel(t0) && accel(0.66 * t0) > accel(t0));
    assert!(accel(0.45 * t0) < accel(t0) && accel(0.5 * t0) > accel(t0));
}

/// Acceleration-sized T_mn over a fine ratio sweep around `i_base` for a baseline
/// `(i_base, t_base)` of the evdp37kw drive: met at every point (checked independently),
/// on the baseline's branch, and without a jump beyond what the ratio step explains.
fn check_acceleration_sizing_sweep(i_base: f64, t_base: f64, ratios: &[f64]) {
    let mut b = base();
    b.active.gear_ratio = i_base;
    b.active.motor_torque_nominal_nm = t_base;
    let ml = nominal_load_moment_nm(&estimate(&b).expect("e")).expect("m");
    let accel = |i: f64, t: f64| {
        let mut c = b.clone();
        c.active.gear_ratio = i;
        c.active.motor_torque_nominal_nm = t;
        capability(&estimate(&c).expect("e"), ml)
            .expect("c")
            .accel_peak_rad_s2
    };
    let target = accel(i_base, t_base);
    // branch of the baseline: sign of d a / d T_mn there
    let falling = accel(i_base, 1.01 * t_base) < target;
    let mut prev: Option<(f64, f64)> = None;
    let mut seen_base = false;
    for &i in ratios {
        let (s, cfg) = size_motor(&b, i, SizingCriterion::Acceleration, ml).expect("size");
        let t = s.motor_torque_nominal_nm;
        seen_base |= i == i_base;
        assert!(s.met, "({i_base}, {t_base}) at ratio {i}: {s:?}");
        assert_eq!(cfg.active.motor_torque_nominal_nm, t);
        let got = capability(&estimate(&cfg).expect("e"), ml)
            .expect("c")
            .accel_peak_rad_s2;
        assert!(
            ((got - target) / target).abs() <= SIZING_RTOL,
            "({i_base}, {t_base}) at ratio {i}: {got} vs {target}"
        );
        // on the baseline's branch
        assert_eq!(
            accel(i, 1.01 * t) < got,
            falling,
            "({i_base}, {t_base}) at ratio {i}: T_mn = {t} off the baseline's branch"
        );
        // continuity: |d ln T / d ln i| is about 1 to 7 on these sweeps (it grows towards
        // the fold where the target stops being reachable); a jump to the other branch is
        // ln 2 or more for a ratio step of 0.25 %, i.e. a slope of several hundred
        if let Some((ip, tp)) = prev {
            let (dt, di) = ((t / tp).ln(), (i / ip).ln());
            assert!(
                dt.abs() <= 12.0 * di.abs(),
                "({i_base}, {t_base}): T_mn {tp} -> {t} for ratio {ip} -> {i}"
            );
        }
        prev = Some((i, t));
    }
    assert!(seen_base, "the sweep must cross the baseline ratio");
}

#[test]
fn acceleration_sizing_is_continuous_in_the_ratio_on_the_baselines_branch() {
    let ratios: Vec<f64> = (0..=60).map(|k| 1.8 + 0.005 * k as f64).collect();
    assert!(ratios.contains(&2.0));
    // the evdp37kw gear-less baseline is on the falling branch, but ratios > 1 + 1e-9 have
    // a gearhead (unreachable target) and ratios < 1 are not valid: geared baselines with
    // the preset's pump, one on each branch (T*(2) = 0.213 N m), reachable over 1.8 .. 2.1
    check_acceleration_sizing_sweep(2.0, 0.35, &ratios);
    check_acceleration_sizing_sweep(2.0, 0.12, &ratios);
    // the preset itself, just past ratio 1 (still without a gearbox)
    check_acceleration_sizing_sweep(1.0, 0.386, &[1.0, 1.0 + 5e-10, 1.0 + 1e-9]);
}

#[test]
fn acceleration_sizing_unreachable_motor_is_continuous_in_the_ratio() {
    // evdp37kw with a gearhead: unreachable at every ratio, the best motor varies smoothly
    let b = base();
    let ml = nominal_load_moment_nm(&estimate(&b).expect("e")).expect("m");
    let mut prev: Option<(f64, f64)> = None;
    for k in 0..=20 {
        let i = 1.0 + 2e-9 + 0.005 * k as f64;
        let (s, _) = size_motor(&b, i, SizingCriterion::Acceleration, ml).expect("size");
        assert!(!s.met && s.note.contains("unreachable"), "{s:?}");
        let t = s.motor_torque_nominal_nm;
        if let Some((ip, tp)) = prev {
            let (dt, di) = ((t / tp).ln(), (i / ip).ln());
            assert!(
                dt.abs() <= 2.0 * di.abs(),
                "T_mn {tp} -> {t} for ratio {ip} -> {i}"
            );
        }
        prev = Some((i, t));
    }
}

#[test]
fn moment_sizing_meets_criterion_for_ratios_2_and_3() {
    let b = base();
    let mp0 = estimate(&b).expect("e");
    let ml = nominal_load_moment_nm(&mp0).expect("m");
    let target = capability(&mp0, ml).expect("c").moment_peak_nm;
    let mut prev = b.active.motor_torque_nominal_nm;
    for i in [2.0, 3.0] {
        let (s, cfg) = size_motor(&b, i, SizingCriterion::Moment, ml).expect("size");
        assert!(s.met, "{s:?}");
        // independent check: regenerate and evaluate
        let mp = estimate(&cfg).expect("e");
        assert_eq!(mp.get("gear.ratio").expect("r"), i);
        let got = capability(&mp, ml).expect("c").moment_peak_nm;
        assert!(
            ((got - target) / target).abs() <= 1e-6,
            "ratio {i}: {got} vs {target}"
        );
        // a smaller motor for a larger ratio, roughly T_base / (i eta_g)
        assert!(s.motor_torque_nominal_nm < prev, "{s:?}");
        let eta = mp.get("gear.max_efficiency").expect("eta");
        let approx = b.active.motor_torque_nominal_nm / (i * eta);
        assert!(
            (s.motor_torque_nominal_nm / approx - 1.0).abs() < 0.1,
            "{} vs {approx}",
            s.motor_torque_nominal_nm
        );
        prev = s.motor_torque_nominal_nm;
    }
}

#[test]
fn acceleration_sizing_flags_unreachable_target_and_returns_the_best_motor() {
    let b = base();
    let mp0 = estimate(&b).expect("e");
    let ml = nominal_load_moment_nm(&mp0).expect("m");
    assert!(ml > 5.0 && ml < 30.0, "load moment {ml}");
    let (s, cfg) = size_motor(&b, 2.0, SizingCriterion::Acceleration, ml).expect("size");
    let best = capability(&estimate(&cfg).expect("e"), ml)
        .expect("c")
        .accel_peak_rad_s2;
    if !s.met {
        // it is a maximum: +-1 % motor torque gives less
        for k in [0.99, 1.01] {
            let mut c = cfg.clone();
            c.active.motor_torque_nominal_nm *= k;
            let a = capability(&estimate(&c).expect("e"), ml)
                .expect("c")
                .accel_peak_rad_s2;
            assert!(a <= best * (1.0 + 1e-9), "{k}: {a} > {best}");
        }
        assert!(s.note.contains("unreachable"), "{}", s.note);
    } else {
        assert!(s.rel_error.abs() <= 1e-6);
    }
}

#[test]
fn acceleration_sizing_meets_a_reachable_target() {
    // a baseline with a gear of ratio 2: going back to ratio 1.5 is reachable
    let mut b = base();
    b.active.gear_ratio = 2.0;
    b.active.motor_torque_nominal_nm = 0.2;
    let ml = nominal_load_moment_nm(&estimate(&b).expect("e")).expect("m");
    let (s, _) = size_motor(&b, 1.5, SizingCriterion::Acceleration, ml).expect("size");
    assert!(s.met, "{s:?}");
    assert!(s.rel_error.abs() <= 1e-6);
}

#[test]
fn the_module_docs_evdp37kw_branch_figures_hold() {
    // module docs: T_mn = 0.386 N m on the falling branch, T* = 0.254 N m reaches 1.04
    // times its acceleration, the rising-branch motor with the same acceleration is
    // 0.179 N m (54 % smaller), and 17 % less acceleration at ratio 1 + 2e-9
    let b = base();
    let t0 = b.active.motor_torque_nominal_nm;
    assert!((t0 - 0.386).abs() < 5e-4, "{t0}");
    let ml = nominal_load_moment_nm(&estimate(&b).expect("e")).expect("m");
    let accel = |t: f64, i: f64| -> Result<f64, StudyError> {
        let mut c = b.clone();
        c.active.motor_torque_nominal_nm = t;
        c.active.gear_ratio = i;
        Ok(capability(&estimate(&c)?, ml)?.accel_peak_rad_s2)
    };
    let a0 = accel(t0, 1.0).expect("a0");
    let (t_star, a_star, _) =
        log_maximiser(|t| accel(t, 1.0), t0 / 30.0, t0 * 30.0, 41, 1e-9).expect("max");
    assert!((t_star - 0.254).abs() < 5e-4, "T* = {t_star}");
    assert!(((a_star / a0) - 1.04).abs() < 5e-3, "{}", a_star / a0);
    let r = lowest_crossing(
        |t| Ok::<f64, StudyError>(accel(t, 1.0)? / a0 - 1.0),
        t0 / 30.0,
        t0,
        41,
        1e-12,
    )
    .expect("rising");
    assert!(
        r.met && (r.x - 0.179).abs() < 5e-4,
        "rising-branch motor {}",
        r.x
    );
    assert!(((1.0 - r.x / t0) - 0.54).abs() < 5e-3);
    let (_, a_geared, _) =
        log_maximiser(|t| accel(t, 1.0 + 2e-9), t0 / 30.0, t0 * 30.0, 41, 1e-9).expect("max");
    assert!(
        ((1.0 - a_geared / a0) - 0.17).abs() < 5e-3,
        "{}",
        1.0 - a_geared / a0
    );
}

#[test]
fn sizing_rejects_a_bad_gear_ratio_instead_of_panicking() {
    // before the check, ratio 0 made an infinite search bracket and the search's
    // precondition panicked
    let b = base();
    let ml = nominal_load_moment_nm(&estimate(&b).expect("e")).expect("m");
    for bad in [0.0, -2.0, f64::NAN, f64::INFINITY] {
        for c in [SizingCriterion::Acceleration, SizingCriterion::Moment] {
            let e = size_motor(&b, bad, c, ml).expect_err("bad ratio");
            assert!(e.to_string().contains("gear ratio"), "{bad}: {e}");
        }
    }
}

#[test]
fn lowest_crossing_on_known_functions() {
    // monotone: x^2 - 2 on [0.1, 10]
    let r = lowest_crossing(|x| Ok::<f64, ()>(x * x - 2.0), 0.1, 10.0, 11, 1e-13).expect("ok");
    assert!(r.met && (r.x - 2f64.sqrt()).abs() < 1e-12, "{r:?}");
    // two roots: -(x-1)^2 + 0.25 (roots 0.5 and 1.5): the lower one
    let r = lowest_crossing(
        |x| Ok::<f64, ()>(0.25 - (x - 1.0) * (x - 1.0)),
        0.01,
        100.0,
        41,
        1e-13,
    )
    .expect("ok");
    assert!(r.met && (r.x - 0.5).abs() < 1e-12, "{r:?}");
    // unreachable: max of -(x-3)^2 - 1 at x = 3
    let r = lowest_crossing(
        |x| Ok::<f64, ()>(-(x - 3.0) * (x - 3.0) - 1.0),
        0.01,
        100.0,
        41,
        1e-10,
    )
    .expect("ok");
    assert!(
        !r.met && (r.x - 3.0).abs() < 1e-4 && (r.f + 1.0).abs() < 1e-8,
        "{r:?}"
    );
    // a feasible interval narrower than the grid step ([2.99, 3.01] between the grid
    // points 2.51 and 3.98): found from the refined maximiser, the lower root
    let bump = |x: f64| Ok::<f64, ()>(1e-4 - (x - 3.0) * (x - 3.0));
    let r = lowest_crossing(bump, 0.01, 100.0, 41, 1e-13).expect("ok");
    assert!(r.met && r.f >= 0.0 && (r.x - 2.99).abs() < 1e-10, "{r:?}");
    // highest crossing: the upper root, the lower end of the final bracket
    let r = highest_crossing(
        |x| Ok::<f64, ()>(0.25 - (x - 1.0) * (x - 1.0)),
        0.01,
        100.0,
        41,
        1e-13,
    )
    .expect("ok");
    assert!(r.met && r.f >= 0.0 && (r.x - 1.5).abs() < 1e-12, "{r:?}");
    let r = highest_crossing(bump, 0.01, 100.0, 41, 1e-13).expect("ok");
    assert!(r.met && r.f >= 0.0 && (r.x - 3.01).abs() < 1e-10, "{r:?}");
    let r = highest_crossing(
        |x| Ok::<f64, ()>(-(x - 3.0) * (x - 3.0) - 1.0),
        0.01,
        100.0,
        41,
        1e-10,
    )
    .expect("ok");
    assert!(!r.met && (r.x - 3.0).abs() < 1e-4, "{r:?}");
    // maximiser
    let (x, v, n) = log_maximiser(
        |x| Ok::<f64, ()>(-(x - 3.0) * (x - 3.0)),
        0.01,
        100.0,
        41,
        1e-10,
    )
    .expect("ok");
    assert!((x - 3.0).abs() < 1e-4 && v <= 0.0 && n > 41, "{x} {v} {n}");
    // errors propagate
    assert!(lowest_crossing(|_| Err::<f64, &str>("boom"), 1.0, 2.0, 3, 1e-6).is_err());
    assert!(highest_crossing(|_| Err::<f64, &str>("boom"), 1.0, 2.0, 3, 1e-6).is_err());
}

#[test]
fn percentiles_of_a_known_sample() {
    let v = [1.0, 2.0, 3.0, 4.0, 5.0];
    assert_eq!(percentile_sorted(&v, 0.5), 3.0);
    assert!((percentile_sorted(&v, 0.05) - 1.2).abs() < 1e-12);
    assert!((percentile_sorted(&v, 0.95) - 4.8).abs() < 1e-12);
    assert_eq!(percentile_sorted(&v, 0.0), 1.0);
    assert_eq!(percentile_sorted(&v, 1.0), 5.0);
    // unsorted input, NaN ignored; 1..=100: p5 = 5.95, p95 = 95.05 (numpy)
    let mut w: Vec<f64> = (1..=100).rev().map(f64::from).collect();
    w.push(f64::NAN);
    let s = stats(&w).expect("stats");
    assert_eq!(s.n, 100);
    assert!(
        (s.p5 - 5.95).abs() < 1e-12
            && (s.p50 - 50.5).abs() < 1e-12
            && (s.p95 - 95.05).abs() < 1e-12,
        "{s:?}"
    );
    assert_eq!((s.min, s.max, s.mean), (1.0, 100.0, 50.5));
    assert!((s.std - 29.011491975882016).abs() < 1e-9, "{}", s.std);
    assert!(stats(&[f64::NAN]).is_none());
    let c = stats(&[0.1; 7]).expect("const");
    assert_eq!((c.mean, c.std, c.p5), (0.1, 0.0, 0.1));
    let one = stats(&[7.0]).expect("one");
    assert_eq!((one.p5, one.p95, one.std), (7.0, 7.0, 0.0));
}

#[test]
fn corner_counts_and_order() {
    assert_eq!(corner_cases(1, 0.2).len(), 3);
    assert_eq!(corner_cases(2, 0.2).len(), 1 + 4 + 4);
    assert_eq!(corner_cases(3, 0.2).len(), 1 + 6 + 8);
    let c = corner_cases(2, 0.2);
    assert_eq!(c[0].factors, vec![1.0, 1.0]);
    assert_eq!(c[1].factors, vec![0.8, 1.0]);
    assert_eq!(c[2].factors, vec![1.2, 1.0]);
    assert_eq!(c[3].factors, vec![1.0, 0.8]);
    assert_eq!(c[5].factors, vec![0.8, 0.8]);
    assert_eq!(c[6].factors, vec![0.8, 1.2]);
    assert_eq!(c[8].factors, vec![1.2, 1.2]);
    let heads: Vec<String> = c
        .iter()
        .enumerate()
        .map(|(i, p)| perturbation_header(p, i))
        .collect();
    assert_eq!(
        heads,
        ["nom", "P1-", "P1+", "P2-", "P2+", "P1-P2-", "P1-P2+", "P1+P2-", "P1+P2+"]
    );
    let names = vec!["motor.kt".to_string(), "motor.inertia_kgm2".to_string()];
    assert_eq!(perturbation_label(&c[2], &names), "motor.kt x1.200");
}

#[test]
fn monte_carlo_is_reproducible_and_in_range() {
    let a = monte_carlo_cases(2, 0.2, 50, &mut splitmix(7));
    let b = monte_carlo_cases(2, 0.2, 50, &mut splitmix(7));
    let c = monte_carlo_cases(2, 0.2, 50, &mut splitmix(8));
    assert_eq!(a, b);
    assert_ne!(a, c);
    assert_eq!(a.len(), 51);
    assert_eq!(a[0].kind, "nominal");
    for p in &a[1..] {
        assert!(p.factors.iter().all(|f| (0.8..1.2).contains(f)), "{p:?}");
    }
    // prefix property
    let short = monte_carlo_cases(2, 0.2, 10, &mut splitmix(7));
    assert_eq!(&a[..11], &short[..]);
    // the mean of many uniform factors is near 1
    let big = monte_carlo_cases(1, 0.2, 20000, &mut splitmix(1));
    let m = big[1..].iter().map(|p| p.factors[0]).sum::<f64>() / 20000.0;
    assert!((m - 1.0).abs() < 0.005, "{m}");
}

#[test]
fn names_resolve_with_aliases_and_unknown_names_list_close_ones() {
    let mp = estimate(&base()).expect("e");
    assert_eq!(resolve_param_name(&mp, "motor.kt").expect("kt"), "motor.kt");
    assert_eq!(
        resolve_param_name(&mp, "motor.inertia").expect("j"),
        "motor.inertia_kgm2"
    );
    assert_eq!(
        resolve_param_name(&mp, "motor.inertia_kgm2").expect("j"),
        "motor.inertia_kgm2"
    );
    let e = resolve_param_name(&mp, "motor.ktt")
        .expect_err("unknown")
        .to_string();
    assert!(e.contains("motor.ktt") && e.contains("motor.kt"), "{e}");
    let listing = names_compact(&mp);
    assert!(
        listing.contains("motor.{") && listing.contains("inertia_kgm2"),
        "{listing}"
    );
}

#[test]
fn perturbation_keeps_the_controller_and_reaches_the_model() {
    let mp = estimate(&base()).expect("e");
    let names = vec!["motor.kt".to_string(), "motor.inertia_kgm2".to_string()];
    let p = perturb(&mp, &names, &[0.8, 1.2]).expect("p");
    assert!((p.get("motor.kt").expect("kt") / mp.get("motor.kt").expect("kt") - 0.8).abs() < 1e-12);
    assert_eq!(
        p.get("controller.kp_speed_a_s_rad").expect("k"),
        mp.get("controller.kp_speed_a_s_rad").expect("k")
    );
    assert!(perturbation_reaches_model(&mp, &p).expect("m"));
    let q = perturb(&mp, &["motor.length_ratio".to_string()], &[1.2]).expect("q");
    assert!(!perturbation_reaches_model(&mp, &q).expect("m"));
}

#[test]
fn active_keys_round_trip_and_validation_uses_config_rules() {
    let b = base();
    let mp = estimate(&b).expect("e");
    for k in ACTIVE_KEYS {
        let mut a = b.active;
        let v = active_get(&a, k).unwrap_or(5460.0);
        active_set(&mut a, k, v).expect(k);
        let back = active_get(&a, k).expect(k);
        assert!((back - v).abs() <= 1e-12 * v.abs(), "{k}: {back} vs {v}");
    }
    let mut c = b.clone();
    active_set(&mut c.active, "gear_ratio", 0.5).expect("set");
    let e = validate_config(&c, &mp, "--values 0.5")
        .expect_err("bad")
        .to_string();
    assert!(e.contains("gear_ratio") && e.contains("0.5"), "{e}");
    assert!(validate_config(&b, &mp, "ok").is_ok());
    assert!(active_set(&mut c.active, "pistons", 7.5).is_err());
    assert!(active_set(&mut c.active, "nope", 1.0).is_err());
}

#[test]
fn aggregate_and_deviation() {
    let mk = |x: f64| CaseMetrics {
        mass_total_kg: Some(x),
        ..Default::default()
    };
    let (a, b, c) = (mk(10.0), mk(9.0), mk(11.5));
    let agg = aggregate(Some(&a), &[&a, &b, &c]);
    let (st, dev) = agg["mass_total_kg"];
    let dev = dev.expect("dev");
    assert_eq!(st.expect("st").n, 3);
    assert!(
        (dev.min_rel + 0.1).abs() < 1e-12
            && (dev.max_rel - 0.15).abs() < 1e-12
            && (dev.max_abs_rel - 0.15).abs() < 1e-12
    );
    assert!(agg["bandwidth_hz"].0.is_none());
    // METRICS lists every field of CaseMetrics, in field order, and get() knows each key
    let v = serde_json::to_value(CaseMetrics::default()).expect("json");
    let keys: Vec<&str> = v
        .as_object()
        .expect("obj")
        .keys()
        .map(|k| k.as_str())
        .collect();
    let mut want: Vec<&str> = METRICS.iter().map(|d| d.key).collect();
    want.sort_unstable();
    let mut got = keys.clone();
    got.sort_unstable();
    assert_eq!(got, want);
    let full: CaseMetrics = serde_json::from_value(serde_json::Value::Object(
        keys.iter()
            .map(|k| (k.to_string(), serde_json::json!(1.0)))
            .collect(),
    ))
    .expect("full");
    for d in METRICS {
        assert_eq!(full.get(d.key), Some(1.0), "{}", d.key);
    }
}
