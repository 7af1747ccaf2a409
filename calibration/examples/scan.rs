use calibration::data::*;
use calibration::frf::*;
use std::path::Path;
use twin::params::{estimate, Config};
fn resp(t: &[f64], x: &[f64], y: &[f64], d: &Dwell, ns: usize) -> rustfft::num_complex::Complex64 {
    let (t0, t1) = (d.crossings_s[ns], d.crossings_s[d.periods()]);
    let (i0, i1) = (index_at(t, t0), index_at(t, t1));
    let fx = fit_sine(&t[i0..i1], &x[i0..i1], d.freq_hz, 1).unwrap();
    let fy = fit_sine(&t[i0..i1], &y[i0..i1], d.freq_hz, 1).unwrap();
    fy.c / fx.c
}
fn main() {
    let a: Vec<String> = std::env::args().collect();
    let d = RigData::load(Path::new(&a[1]), None).unwrap();
    let tstart: f64 = a[2].parse().unwrap();
    let t = &d.t_s;
    let cmd = d.column(Signal::AngleCmd);
    let meas = [d.column(Signal::Angle), d.column(Signal::MotorSpeed), d.column(Signal::Current)];
    let dw: Vec<Dwell> = detect_dwells(t, &cmd).into_iter().filter(|w| w.t_start_s() >= tstart + 0.3).collect();
    let ns: Vec<usize> = dw.iter().map(|w| settle_periods(t, &cmd, &meas[0], w, &SteppedSineOptions::default())).collect();
    let hm: Vec<Vec<_>> = dw.iter().zip(&ns).map(|(w, &n)| meas.iter().map(|m| resp(t, &cmd, m, w, n)).collect()).collect();
    let cfg = Config::from_toml_str(d.params_toml.as_ref().unwrap(), "p").unwrap();
    let mp = estimate(&cfg).unwrap();
    let i0 = index_at(t, tstart);
    let kts = [0.8, 0.85, 0.9, 0.95, 1.0];
    let js = [1.0, 1.15, 1.25, 1.35, 1.5];
    let bs: Vec<f64> = a.get(3).map(|s| s.split(',').map(|x| x.parse().unwrap()).collect()).unwrap_or(vec![1.0]);
    for &bf in &bs {
    println!("b factor {bf}");
    for &kf in &kts {
        let mut line = format!("kt {kf:.2}:");
        for &jf in &js {
            let mut p = mp.clone();
            p.set("motor.kt", mp.get("motor.kt").unwrap() * kf, "x").unwrap();
            p.set("motor.inertia_kgm2", mp.get("motor.inertia_kgm2").unwrap() * jf, "x").unwrap();
            for n in ["gear.viscous_nms_rad", "screw.viscous_ns_m", "swash.viscous_nms_rad"] { p.set(n, mp.get(n).unwrap() * bf, "x").unwrap(); }
            let rate: f64 = std::env::var("RATE").ok().map(|s| s.parse().unwrap()).unwrap_or(1000.0); let pred = replay_resampled(&p, &d.samples[i0..], rate, "x").unwrap();
            let pad = |v: &Vec<f64>| { let mut x = vec![f64::NAN; i0]; x.extend(v.iter()); x };
            let sims = [pad(&pred.swash_angle), pad(&pred.servo_speed), pad(&pred.servo_current)];
            let mut cost = 0.0;
            for (k, w) in dw.iter().enumerate() {
                for s in 0..(if std::env::var("NOCUR").is_ok() {2} else {3}) {
                    let h = resp(t, &cmd, &sims[s], w, ns[k]);
                    let e = (h - hm[k][s]) / hm[k][s].norm();
                    cost += e.norm_sqr();
                    if std::env::var("V").is_ok() && (kf-0.9f64).abs()<1e-9 && (jf-1.25f64).abs()<1e-9 { println!("  f {:.2} s {} meas {:.4} {:.1}deg sim {:.4} {:.1}deg", w.freq_hz, s, hm[k][s].norm(), hm[k][s].arg().to_degrees(), h.norm(), h.arg().to_degrees()); }
                }
            }
            line += &format!(" {:9.5}", cost);
        }
        println!("{line}");
    }
    }
}
