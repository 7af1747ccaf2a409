//! Welch H1 and coherence against scipy.signal (fixtures made by calibration/py/frf_fixtures.py
//! at test time), and the stepped-sine and Welch estimates against an analytic second-order
//! system.

use calibration::frf::{detect_dwells, h1, stepped_sine_frf, welch, SteppedSineOptions};
use rustfft::num_complex::Complex64;
use std::f64::consts::PI;
use std::path::PathBuf;
use std::process::Command;

/// Python with scipy, or None (skip) unless EVDP_REQUIRE_PYTHON=1 (then a missing oracle fails).
fn python() -> Option<String> {
    let py = std::env::var("EVDP_PYTHON").unwrap_or_else(|_| "python3".into());
    let ok = Command::new(&py)
        .args(["-c", "import scipy, numpy"])
        .output()
        .map(|o| o.status.success())
        .unwrap_or(false);
    if ok {
        return Some(py);
    }
    if std::env::var("EVDP_REQUIRE_PYTHON").as_deref() == Ok("1") {
        panic!("EVDP_REQUIRE_PYTHON=1 but `{py}` cannot import scipy and numpy (scripts/test.sh installs them from scripts/requirements-test.txt)");
    }
    eprintln!("SKIP: `{py}` with scipy/numpy not found (set EVDP_PYTHON, or EVDP_REQUIRE_PYTHON=1 to make this a failure)");
    None
}

fn vec_of(v: &serde_json::Value, k: &str) -> Vec<f64> {
    v[k].as_array()
        .unwrap_or_else(|| panic!("fixture lacks {k}"))
        .iter()
        .map(|x| x.as_f64().unwrap_or(f64::NAN))
        .collect()
}

fn close(a: f64, b: f64, rel: f64, abs: f64) -> bool {
    (a - b).abs() <= rel * a.abs().max(b.abs()) + abs
}

#[test]
fn welch_csd_and_coherence_match_scipy() {
    let Some(py) = python() else { return };
    let dir = std::env::temp_dir().join(format!("evdp-frf-fixtures-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("py/frf_fixtures.py");
    let out = Command::new(&py)
        .arg(&script)
        .arg(&dir)
        .output()
        .expect("run fixture script");
    assert!(
        out.status.success(),
        "frf_fixtures.py failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    for name in ["biquad_noise", "delay_noise", "odd_nperseg"] {
        let text = std::fs::read_to_string(dir.join(format!("{name}.json"))).expect("fixture");
        let v: serde_json::Value = serde_json::from_str(&text).expect("json");
        let (x, y) = (vec_of(&v, "x"), vec_of(&v, "y"));
        let fs = v["fs"].as_f64().expect("fs");
        let nper = v["nperseg"].as_u64().expect("nperseg") as usize;
        let nov = v["noverlap"].as_u64().expect("noverlap") as usize;
        let s = welch(&x, &y, fs, nper, nov).expect("welch");
        let (f, pxx, pyy, re, im, coh) = (
            vec_of(&v, "f"),
            vec_of(&v, "pxx"),
            vec_of(&v, "pyy"),
            vec_of(&v, "pxy_re"),
            vec_of(&v, "pxy_im"),
            vec_of(&v, "coherence"),
        );
        assert_eq!(s.freq_hz.len(), f.len(), "{name}: bins");
        let scale = pxx.iter().fold(0.0f64, |m, v| m.max(*v));
        let hc = h1(&s);
        for k in 0..f.len() {
            assert!(close(s.freq_hz[k], f[k], 1e-12, 1e-12), "{name}: f[{k}]");
            assert!(
                close(s.pxx[k], pxx[k], 1e-9, 1e-12 * scale),
                "{name}: Pxx[{k}] {} vs scipy {}",
                s.pxx[k],
                pxx[k]
            );
            assert!(
                close(s.pyy[k], pyy[k], 1e-9, 1e-12 * scale),
                "{name}: Pyy[{k}]"
            );
            assert!(
                close(s.pxy[k].re, re[k], 1e-9, 1e-12 * scale)
                    && close(s.pxy[k].im, im[k], 1e-9, 1e-12 * scale),
                "{name}: Pxy[{k}] {} vs scipy {}+{}j",
                s.pxy[k],
                re[k],
                im[k]
            );
            assert!(
                close(hc[k].1, coh[k], 1e-8, 1e-10),
                "{name}: coherence[{k}] {} vs scipy {}",
                hc[k].1,
                coh[k]
            );
        }
        if name == "biquad_noise" {
            // H1 of the noise-free biquad equals its transfer function where the input has power
            let (b, a) = (vec_of(&v, "b"), vec_of(&v, "a"));
            for k in 1..f.len() - 1 {
                let z = Complex64::from_polar(1.0, -2.0 * PI * f[k] / fs);
                let num: Complex64 = b
                    .iter()
                    .enumerate()
                    .map(|(i, c)| c * z.powu(i as u32))
                    .sum();
                let den: Complex64 = a
                    .iter()
                    .enumerate()
                    .map(|(i, c)| c * z.powu(i as u32))
                    .sum();
                let h = num / den;
                let e = (hc[k].0 - h).norm() / h.norm().max(1e-3);
                assert!(e < 0.08, "{name}: H1 at {} Hz off the biquad by {e}", f[k]);
            }
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// y'' + 2 zeta wn y' + wn^2 y = wn^2 u, integrated by RK4 at 20 kHz with u evaluated exactly.
fn second_order(
    u: &dyn Fn(f64) -> f64,
    t_end: f64,
    fs: f64,
    wn: f64,
    zeta: f64,
) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let h = 5e-5;
    let f = |t: f64, s: [f64; 2]| [s[1], wn * wn * (u(t) - s[0]) - 2.0 * zeta * wn * s[1]];
    let mut s = [u(0.0), 0.0];
    let (mut ts, mut us, mut ys) = (Vec::new(), Vec::new(), Vec::new());
    let sub = (1.0 / (fs * h)).round() as usize;
    let n = (t_end * fs) as usize;
    for i in 0..n {
        let t0 = i as f64 / fs;
        ts.push(t0);
        us.push(u(t0));
        ys.push(s[0]);
        for j in 0..sub {
            let t = t0 + j as f64 * h;
            let k1 = f(t, s);
            let k2 = f(
                t + h / 2.0,
                [s[0] + h / 2.0 * k1[0], s[1] + h / 2.0 * k1[1]],
            );
            let k3 = f(
                t + h / 2.0,
                [s[0] + h / 2.0 * k2[0], s[1] + h / 2.0 * k2[1]],
            );
            let k4 = f(t + h, [s[0] + h * k3[0], s[1] + h * k3[1]]);
            s = [
                s[0] + h / 6.0 * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0]),
                s[1] + h / 6.0 * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1]),
            ];
        }
    }
    (ts, us, ys)
}

fn analytic(f: f64, wn: f64, zeta: f64) -> Complex64 {
    let s = Complex64::new(0.0, 2.0 * PI * f);
    wn * wn / (s * s + 2.0 * zeta * wn * s + wn * wn)
}

#[test]
fn stepped_sine_matches_an_analytic_second_order_system() {
    let (wn, zeta) = (2.0 * PI * 8.0, 0.5);
    let freqs = [1.0, 2.5, 5.0, 8.0, 12.0, 20.0];
    // the stepped sine of the duty format: constant lead-in, then per frequency 4 settle + 10
    // estimate whole periods starting at phase 0, around a mean of 9 with amplitude 2.5
    let mut starts = vec![0.5];
    for f in freqs {
        let last = *starts.last().expect("start");
        starts.push(last + 14.0 / f);
    }
    let st = starts.clone();
    let u = move |t: f64| {
        if t < st[0] {
            return 9.0;
        }
        for (k, f) in freqs.iter().enumerate() {
            if t < st[k + 1] {
                return 9.0 + 2.5 * (2.0 * PI * f * (t - st[k])).sin();
            }
        }
        9.0
    };
    for fs in [1000.0, 250.0] {
        let (t, x, y) = second_order(&u, starts[freqs.len()] + 0.2, fs, wn, zeta);
        // noise on the response: coherence below 1 but the estimate unbiased
        let mut seed = 7u64;
        let mut noise = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 0.02
        };
        let yn: Vec<f64> = y.iter().map(|v| v + noise()).collect();
        let dw = detect_dwells(&t, &x);
        assert_eq!(
            dw.len(),
            freqs.len(),
            "fs {fs}: dwells {:?}",
            dw.iter().map(|d| d.freq_hz).collect::<Vec<_>>()
        );
        let pts = stepped_sine_frf(&t, &x, &yn, &dw, &SteppedSineOptions::default());
        for (p, f) in pts.iter().zip(freqs) {
            assert!(
                (p.freq_hz - f).abs() < 1e-3 * f,
                "fs {fs}: frequency {} vs {f}",
                p.freq_hz
            );
            let h = analytic(f, wn, zeta);
            let (g, ph) = (20.0 * h.norm().log10(), h.arg().to_degrees());
            eprintln!(
                "fs {fs} {f} Hz: gain {:.4} vs {g:.4}, phase {:.3} vs {ph:.3}, settle {} est {}",
                p.gain_db, p.phase_deg, p.settle_periods, p.estimate_periods
            );
            assert!(
                (p.gain_db - g).abs() < 0.05,
                "fs {fs}, {f} Hz: gain {} dB vs analytic {g}",
                p.gain_db
            );
            assert!(
                (p.phase_deg - ph).abs() < 0.3,
                "fs {fs}, {f} Hz: phase {} vs analytic {ph}",
                p.phase_deg
            );
            assert!(
                p.coherence > 0.99 && p.coherence <= 1.0,
                "coherence {}",
                p.coherence
            );
            assert!(
                p.settle_periods >= 1 && p.estimate_periods >= 8,
                "{f} Hz: {} + {}",
                p.settle_periods,
                p.estimate_periods
            );
        }
    }
}

#[test]
fn welch_h1_of_a_chirp_matches_the_analytic_second_order_system() {
    let (wn, zeta) = (2.0 * PI * 8.0, 0.5);
    let (f0, f1, dur) = (0.5f64, 30.0f64, 120.0f64);
    // logarithmic chirp, phase-continuous (the duty format's `swept_sine`)
    let k = (f1 / f0).ln() / dur;
    let u = move |t: f64| 2.5 * (2.0 * PI * f0 * ((k * t).exp() - 1.0) / k).sin();
    let fs = 500.0;
    let (_, x, y) = second_order(&u, dur, fs, wn, zeta);
    let s = welch(&x, &y, fs, 2048, 1024).expect("welch");
    let hc = h1(&s);
    let mut checked = 0;
    for (i, f) in s.freq_hz.iter().enumerate() {
        if *f < 1.0 || *f > 25.0 || hc[i].1 < 0.9 {
            continue;
        }
        let h = analytic(*f, wn, zeta);
        let e = (hc[i].0 - h).norm() / h.norm();
        assert!(e < 0.03, "{f} Hz: H1 {} vs analytic {h} ({e})", hc[i].0);
        checked += 1;
    }
    assert!(checked > 50, "only {checked} coherent bins");
}
