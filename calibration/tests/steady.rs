//! Steady-state detection on noisy data, without protocol markers.
use calibration::data::RigData;
use calibration::steady::{detect, noise_sd, SteadyOptions};
use recordings::msgs::{Header, RigSample};

struct Gen {
    seed: u64,
}
impl Gen {
    fn gauss(&mut self) -> f64 {
        let mut u = || {
            self.seed = self
                .seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((self.seed >> 11) as f64 + 0.5) / (1u64 << 53) as f64
        };
        let (a, b) = (u(), u());
        (-2.0 * a.ln()).sqrt() * (2.0 * std::f64::consts::PI * b).cos()
    }
}

/// Set points (angle deg, pressure MPa, dwell s), then a 2 s ramp and a 2 s sine: first-order
/// responses (angle 25 ms, pressure 5 ms), noise like the rig's sensors.
fn synthetic(with_cmd: bool) -> (RigData, Vec<(f64, f64, f64, f64)>) {
    let sets = [
        (5.0, 3.5, 1.0),
        (5.0, 10.0, 0.8),
        (5.0, 21.0, 0.8),
        (12.0, 21.0, 1.2),
        (12.0, 8.0, 0.6),
        (-9.0, 8.0, 1.0),
    ];
    let mut g = Gen { seed: 42 };
    let dt = 1e-3;
    let (mut a, mut p) = (0.0f64, 0.5f64);
    let mut samples = Vec::new();
    let mut truth = Vec::new(); // (t0, t1, angle, pressure)
    let mut t = 0.0;
    let flow =
        |a: f64, p: f64| (51.8 * a.to_radians().tan() / 18f64.to_radians().tan()).abs() - 0.03 * p;
    let mut push = |t: f64, cmd: f64, a: f64, p: f64, g: &mut Gen| {
        let q = flow(a, p) / 60_000.0;
        let (pa, pb, qa, qb) = if a >= 0.0 {
            (p * 1e6, 0.5e6, q, -q)
        } else {
            (0.5e6, p * 1e6, -q, q)
        };
        samples.push(RigSample {
            header: Header::new((t * 1e9).round() as u64 + 1_000_000, "rig"),
            swash_angle_cmd: if with_cmd { cmd.to_radians() } else { f64::NAN },
            swash_angle: (a + 0.005 * g.gauss()).to_radians(),
            shaft_speed: 733.0 + 0.1 * g.gauss(),
            shaft_torque: 5.0 + 0.05 * g.gauss(),
            pressure_a: pa + 0.01e6 * g.gauss(),
            pressure_b: pb + 0.01e6 * g.gauss(),
            flow_a: qa + 0.05 / 60_000.0 * g.gauss(),
            flow_b: qb + 0.05 / 60_000.0 * g.gauss(),
            servo_current: 0.5 + 0.02 * g.gauss(),
            servo_speed: 0.5 * g.gauss(),
            case_temperature: 313.15 + 0.05 * g.gauss(),
        });
    };
    for &(ac, pc, dwell) in &sets {
        truth.push((t, t + dwell, ac, pc));
        let n = (dwell / dt) as usize;
        for _ in 0..n {
            a += (ac - a) * dt / 0.025;
            p += (pc - p) * dt / 0.005;
            push(t, ac, a, p, &mut g);
            t += dt;
        }
    }
    // ramp and sine: never steady
    for k in 0..4000 {
        let cmd = if k < 2000 {
            -9.0 + 9.0 * k as f64 / 2000.0
        } else {
            3.0 * (2.0 * std::f64::consts::PI * 1.0 * (k - 2000) as f64 * dt).sin()
        };
        a += (cmd - a) * dt / 0.025;
        push(t, cmd, a, p, &mut g);
        t += dt;
    }
    (RigData::from_samples("synthetic", samples, None), truth)
}

#[test]
fn settled_windows_are_found_from_noisy_data_alone() {
    for with_cmd in [true, false] {
        let (d, truth) = synthetic(with_cmd);
        let pts = detect(&d, None, &SteadyOptions::default());
        assert_eq!(
            pts.len(),
            truth.len(),
            "with_cmd {with_cmd}: {:?}",
            pts.iter()
                .map(|p| (p.t_start_s, p.t_end_s))
                .collect::<Vec<_>>()
        );
        for (k, (p, (t0, t1, a, pr))) in pts.iter().zip(&truth).enumerate() {
            // settled: after 4 time constants of what changed (angle 25 ms, pressure 5 ms),
            // inside the dwell
            let angle_changed = k == 0 || truth[k - 1].2 != *a;
            let min_settle = if angle_changed { 0.1 } else { 0.02 };
            assert!(
                p.t_start_s >= t0 + min_settle && p.t_start_s <= t0 + 0.3,
                "start {} for dwell {t0}-{t1}",
                p.t_start_s
            );
            // without the command a slow ramp's first milliseconds look settled
            let late = if with_cmd { 0.0 } else { 0.02 };
            assert!(
                p.t_end_s <= t1 + late && p.t_end_s >= t1 - 0.05,
                "with_cmd {with_cmd}: end {} for dwell {t0}-{t1}",
                p.t_end_s
            );
            assert!(
                (p.angle_rad.mean.to_degrees() - a).abs()
                    < 4.0 * p.angle_rad.se.to_degrees() + 1e-3,
                "angle {} vs {a}",
                p.angle_rad.mean.to_degrees()
            );
            assert!(
                (p.p_high_pa() / 1e6 - pr).abs() < 0.002,
                "pressure {} vs {pr}",
                p.p_high_pa() / 1e6
            );
            // the spread is the sensor noise; the standard error is much smaller
            assert!(
                (p.flow_m3_s.sd * 60_000.0 - 0.05).abs() < 0.01,
                "flow spread {}",
                p.flow_m3_s.sd * 60_000.0
            );
            assert!(
                p.flow_m3_s.se < 0.2 * p.flow_m3_s.sd,
                "se {} sd {}",
                p.flow_m3_s.se,
                p.flow_m3_s.sd
            );
            assert_eq!(p.port, if *a >= 0.0 { 'A' } else { 'B' });
        }
    }
}

#[test]
fn noise_estimate_ignores_trends_and_steps() {
    let mut g = Gen { seed: 1 };
    let x: Vec<f64> = (0..20000)
        .map(|i| 0.001 * i as f64 + if i > 10000 { 5.0 } else { 0.0 } + 0.1 * g.gauss())
        .collect();
    let s = noise_sd(&x);
    assert!((s - 0.1).abs() < 0.005, "{s}");
}
