//! Frequency-response estimation (seed Step 4.2.5, anchors.md section 4).
//!
//! * **Stepped sine** ([`detect_dwells`], [`stepped_sine_frf`]): the sinusoidal dwells of the
//!   command are found from the command signal itself (upward mean crossings, then runs of equal
//!   periods), the settling periods of each dwell are discarded where the per-period response
//!   still changes, and the response is correlated with sin and cos over the remaining whole
//!   periods (a least-squares sine fit with a constant and a linear trend, which equals
//!   synchronous demodulation over whole periods and stays exact when the window is not a whole
//!   number of samples). Coherence of a dwell = power of the fundamental over the total AC power
//!   of the response in the window (noise and harmonic distortion lower it).
//! * **Welch H1** ([`welch`], [`h1`]): for continuous sweeps. Hann window, constant detrend,
//!   one-sided density scaling, H1 = Pxy/Pxx and coherence |Pxy|^2/(Pxx Pyy), the
//!   `scipy.signal.csd`/`welch`/`coherence` conventions (tested against scipy fixtures).

use rustfft::num_complex::Complex64;
use rustfft::FftPlanner;
use serde::Serialize;
use std::f64::consts::PI;

/// Least-squares sine fit `x(t) = m + s (t - tc) + Re(c e^{j w t}) + residual`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SineFit {
    pub freq_hz: f64,
    /// Complex amplitude (peak), phase referred to t = 0 of the time base.
    #[serde(skip)]
    pub c: Complex64,
    /// Complex amplitudes of the harmonics 1..=3 (zero above the fitted order).
    #[serde(skip)]
    pub harmonics: [Complex64; 3],
    pub mean: f64,
    pub trend_per_s: f64,
    /// RMS of the residual.
    pub resid_rms: f64,
    /// Power of the fundamental (|c|^2/2) over the AC power (fundamental + residual).
    pub fundamental_fraction: f64,
    pub n: usize,
}

/// Solve a small dense symmetric positive system by Cholesky (n <= 8); None if singular.
fn solve_spd(a: &mut [f64], b: &mut [f64], n: usize) -> Option<()> {
    for j in 0..n {
        let mut d = a[j * n + j];
        for k in 0..j {
            d -= a[j * n + k] * a[j * n + k];
        }
        if !(d > 1e-300) {
            return None;
        }
        let d = d.sqrt();
        a[j * n + j] = d;
        for i in j + 1..n {
            let mut s = a[i * n + j];
            for k in 0..j {
                s -= a[i * n + k] * a[j * n + k];
            }
            a[i * n + j] = s / d;
        }
    }
    for i in 0..n {
        let mut s = b[i];
        for k in 0..i {
            s -= a[i * n + k] * b[k];
        }
        b[i] = s / a[i * n + i];
    }
    for i in (0..n).rev() {
        let mut s = b[i];
        for k in i + 1..n {
            s -= a[k * n + i] * b[k];
        }
        b[i] = s / a[i * n + i];
    }
    Some(())
}

/// Least-squares fit of a sine at `freq_hz` (plus constant and linear trend) to samples
/// `(t, x)`. `harmonics` > 1 adds cos/sin at 2f..harmonics*f to the regression (they do not
/// count as fundamental power). None when the samples do not determine the fit.
pub fn fit_sine(t: &[f64], x: &[f64], freq_hz: f64, harmonics: usize) -> Option<SineFit> {
    let n = t.len().min(x.len());
    let h = harmonics.clamp(1, 3);
    let p = 2 + 2 * h;
    if n < p + 2 {
        return None;
    }
    let tc = t[..n].iter().sum::<f64>() / n as f64;
    let w = 2.0 * PI * freq_hz;
    let mut ata = vec![0.0; p * p];
    let mut atb = vec![0.0; p];
    let mut row = vec![0.0; p];
    for i in 0..n {
        let ti = t[i];
        row[0] = 1.0;
        row[1] = ti - tc;
        for k in 0..h {
            let (s, c) = (w * (k + 1) as f64 * ti).sin_cos();
            row[2 + 2 * k] = c;
            row[3 + 2 * k] = s;
        }
        for a in 0..p {
            atb[a] += row[a] * x[i];
            for b in 0..=a {
                ata[a * p + b] += row[a] * row[b];
            }
        }
    }
    for a in 0..p {
        for b in a + 1..p {
            ata[a * p + b] = ata[b * p + a];
        }
    }
    let mut coef = atb.clone();
    solve_spd(&mut ata, &mut coef, p)?;
    // x = a cos + b sin = Re((a - j b) e^{jwt})
    let c = Complex64::new(coef[2], -coef[3]);
    let mut ss = 0.0;
    let mut ac = 0.0;
    for i in 0..n {
        let ti = t[i];
        let mut fit = coef[0] + coef[1] * (ti - tc);
        for k in 0..h {
            let (s, cc) = (w * (k + 1) as f64 * ti).sin_cos();
            fit += coef[2 + 2 * k] * cc + coef[3 + 2 * k] * s;
        }
        let r = x[i] - fit;
        ss += r * r;
        let d = x[i] - coef[0] - coef[1] * (ti - tc);
        ac += d * d;
    }
    let resid_rms = (ss / n as f64).sqrt();
    let fund = 0.5 * c.norm_sqr();
    let ac_power = ac / n as f64;
    let mut harm = [Complex64::new(0.0, 0.0); 3];
    for k in 0..h {
        harm[k] = Complex64::new(coef[2 + 2 * k], -coef[3 + 2 * k]);
    }
    Some(SineFit {
        freq_hz,
        c,
        harmonics: harm,
        mean: coef[0],
        trend_per_s: coef[1],
        resid_rms,
        fundamental_fraction: if ac_power > 0.0 {
            (fund / ac_power).min(1.0)
        } else {
            0.0
        },
        n,
    })
}

/// One sinusoidal dwell of a command signal.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Dwell {
    pub freq_hz: f64,
    /// Start times of each whole period (upward mean crossings), s; `periods + 1` entries.
    pub crossings_s: Vec<f64>,
    pub mean: f64,
    pub amplitude: f64,
}

impl Dwell {
    /// Number of whole periods.
    pub fn periods(&self) -> usize {
        self.crossings_s.len().saturating_sub(1)
    }
    pub fn t_start_s(&self) -> f64 {
        self.crossings_s.first().copied().unwrap_or(0.0)
    }
    pub fn t_end_s(&self) -> f64 {
        self.crossings_s.last().copied().unwrap_or(0.0)
    }
}

/// Turning points of `x` with hysteresis `h`: (index, is_max).
fn turning_points(x: &[f64], h: f64) -> Vec<(usize, bool)> {
    let mut out = Vec::new();
    if x.is_empty() {
        return out;
    }
    // state: 0 unknown, 1 rising (tracking a max), -1 falling (tracking a min)
    let (mut dir, mut ext_i, mut lo_i, mut hi_i) = (0i8, 0usize, 0usize, 0usize);
    for i in 1..x.len() {
        let v = x[i];
        match dir {
            0 => {
                if v > x[hi_i] {
                    hi_i = i;
                }
                if v < x[lo_i] {
                    lo_i = i;
                }
                if x[hi_i] - x[lo_i] > h {
                    if hi_i > lo_i {
                        out.push((lo_i, false));
                        dir = 1;
                        ext_i = hi_i;
                    } else {
                        out.push((hi_i, true));
                        dir = -1;
                        ext_i = lo_i;
                    }
                }
            }
            1 => {
                if v >= x[ext_i] {
                    ext_i = i;
                } else if x[ext_i] - v > h {
                    out.push((ext_i, true));
                    dir = -1;
                    ext_i = i;
                }
            }
            _ => {
                if v <= x[ext_i] {
                    ext_i = i;
                } else if v - x[ext_i] > h {
                    out.push((ext_i, false));
                    dir = 1;
                    ext_i = i;
                }
            }
        }
    }
    out
}

/// Find the sinusoidal dwells of a command signal from the data alone: upward crossings of
/// the local mean level (midpoint of the neighbouring min and max), grouped into runs of equal
/// periods (within 0.2 % + 5 % of a sample interval: the periods of a stepped sine are equal,
/// those of a chirp drift), each run confirmed by a sine fit that explains
/// at least 95 % of its variance. Dwells with fewer than one whole period are not returned.
pub fn detect_dwells(t: &[f64], cmd: &[f64]) -> Vec<Dwell> {
    let n = t.len().min(cmd.len());
    if n < 8 {
        return Vec::new();
    }
    let finite: Vec<f64> = cmd[..n].iter().copied().filter(|v| v.is_finite()).collect();
    if finite.len() < n {
        return Vec::new();
    }
    let (mn, mx) = finite
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
            (a.min(v), b.max(v))
        });
    let range = mx - mn;
    if !(range > 0.0) {
        return Vec::new();
    }
    let h = (range * 0.02).max(1e-9);
    let tp = turning_points(&cmd[..n], h);
    // upward crossings: one per rising edge (min -> max), at the level of the max and the
    // following min (that half period lies inside the dwell, also for the first edge after a
    // constant lead-in and for dwells of a single period)
    let mut cross: Vec<(f64, f64)> = Vec::new(); // (time, level)
    for w in tp.windows(3) {
        let ((i0, is_max0), (i1, is_max1), (i2, _)) = (w[0], w[1], w[2]);
        if is_max0 || !is_max1 {
            continue;
        }
        // extremum values refined by a parabola through the extreme sample and its neighbours
        // (a sampled peak sits below the true one by up to A (1 - cos(pi f dt)), which would
        // move each crossing by a different amount)
        let peak = |i: usize| -> f64 {
            if i == 0 || i + 1 >= n {
                return cmd[i];
            }
            let (y0, y1, y2) = (cmd[i - 1], cmd[i], cmd[i + 1]);
            let den = y0 - 2.0 * y1 + y2;
            if den.abs() < 1e-300 {
                y1
            } else {
                y1 - (y0 - y2) * (y0 - y2) / (8.0 * den)
            }
        };
        let level = 0.5 * (peak(i1) + peak(i2));
        let mut i = i1;
        while i > i0 && cmd[i - 1] > level {
            i -= 1;
        }
        if i == 0 || cmd[i] < level {
            continue;
        }
        let (a, b) = (cmd[i - 1], cmd[i]);
        let f = if b > a {
            ((level - a) / (b - a)).clamp(0.0, 1.0)
        } else {
            1.0
        };
        cross.push((t[i - 1] + f * (t[i] - t[i - 1]), level));
    }
    let dt = (t[n - 1] - t[0]) / (n - 1) as f64;
    let mut dwells = Vec::new();
    let mut k = 0;
    while k + 1 < cross.len() {
        // reference: the second period where there is one (the first crossing of a dwell sits
        // on the kink where the frequency steps, so the first period may be off by a fraction
        // of a sample; it is accepted within 0.5 % + one sample interval)
        let tol = |p: f64| 0.002 * p + 0.05 * dt;
        let first = cross[k + 1].0 - cross[k].0;
        let p0 = if k + 2 < cross.len() {
            let second = cross[k + 2].0 - cross[k + 1].0;
            if (first - second).abs() <= 0.005 * second + 1.01 * dt {
                second
            } else {
                first
            }
        } else {
            first
        };
        let mut j = k + 1;
        while j + 1 < cross.len() {
            let p = cross[j + 1].0 - cross[j].0;
            if (p - p0).abs() > tol(p0) {
                break;
            }
            j += 1;
        }
        // periods k..j (crossings k..=j)
        let crossings: Vec<f64> = cross[k..=j].iter().map(|c| c.0).collect();
        let np = crossings.len() - 1;
        let period = (crossings[np] - crossings[0]) / np as f64;
        let f = 1.0 / period;
        let (i0, i1) = (index_at(t, crossings[0]), index_at(t, crossings[np]));
        // a dwell of one or two periods is told from a stretch of a continuous sweep by a clear
        // step of at least 25 % to the periods around it
        let stepped = |q: Option<f64>| q.is_none_or(|q| (q / period - 1.0).abs() >= 0.25);
        let prev = (k >= 1).then(|| cross[k].0 - cross[k - 1].0);
        let next = (j + 1 < cross.len()).then(|| cross[j + 1].0 - cross[j].0);
        let isolated = np >= 3 || (stepped(prev) && stepped(next));
        if i1 > i0 + 8 && isolated {
            if let Some(fit) = fit_sine(&t[i0..i1], &cmd[i0..i1], f, 1) {
                if fit.fundamental_fraction > 0.95 {
                    dwells.push(Dwell {
                        freq_hz: f,
                        crossings_s: crossings,
                        mean: fit.mean,
                        amplitude: fit.c.norm(),
                    });
                }
            }
        }
        k = j;
    }
    dwells
}

/// First index with `t[i] >= x` (binary search on sorted times).
pub fn index_at(t: &[f64], x: f64) -> usize {
    t.partition_point(|&v| v < x)
}

/// One point of a frequency response.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct FrfPoint {
    pub freq_hz: f64,
    pub gain_db: f64,
    pub phase_deg: f64,
    pub coherence: f64,
    /// Periods discarded as settling, and correlated.
    pub settle_periods: usize,
    pub estimate_periods: usize,
    /// Standard error of the gain (dB) and phase (deg) from the period-to-period scatter
    /// (NaN with fewer than 2 estimation periods).
    pub gain_se_db: f64,
    pub phase_se_deg: f64,
}

/// Options of the stepped-sine estimate.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SteppedSineOptions {
    /// A period is settled when its response differs from the mean of the later periods by
    /// less than this fraction (plus the period-to-period noise).
    pub settle_tolerance: f64,
    /// At least this much time is discarded at the start of each dwell (if more than one
    /// period is left), s.
    pub min_settle_s: f64,
}

impl Default for SteppedSineOptions {
    fn default() -> Self {
        SteppedSineOptions {
            settle_tolerance: 0.002,
            min_settle_s: 0.15,
        }
    }
}

/// Complex response of `y` relative to `x` at the dwell frequency over `[t0, t1)`.
fn ratio(t: &[f64], x: &[f64], y: &[f64], f: f64, t0: f64, t1: f64) -> Option<(Complex64, f64)> {
    let (i0, i1) = (index_at(t, t0), index_at(t, t1));
    if i1 <= i0 + 6 {
        return None;
    }
    let fx = fit_sine(&t[i0..i1], &x[i0..i1], f, 1)?;
    let fy = fit_sine(&t[i0..i1], &y[i0..i1], f, 1)?;
    if fx.c.norm() == 0.0 {
        return None;
    }
    Some((fy.c / fx.c, fy.fundamental_fraction))
}

/// Number of settling periods of a dwell: the first period from which every later period's
/// response stays within the tolerance of their mean, and at least `min_settle_s`.
pub fn settle_periods(
    t: &[f64],
    x: &[f64],
    y: &[f64],
    d: &Dwell,
    opts: &SteppedSineOptions,
) -> usize {
    let np = d.periods();
    if np <= 1 {
        return 0;
    }
    let per: Vec<Option<Complex64>> = (0..np)
        .map(|k| ratio(t, x, y, d.freq_hz, d.crossings_s[k], d.crossings_s[k + 1]).map(|r| r.0))
        .collect();
    let min_k = ((opts.min_settle_s * d.freq_hz).ceil() as usize).min(np - 1);
    // noise: scatter of the last half
    let tail: Vec<Complex64> = per[np / 2..].iter().flatten().copied().collect();
    let m_tail = tail.iter().sum::<Complex64>() / tail.len().max(1) as f64;
    let sd = if tail.len() > 1 {
        (tail.iter().map(|c| (c - m_tail).norm_sqr()).sum::<f64>() / (tail.len() - 1) as f64).sqrt()
    } else {
        0.0
    };
    for k in min_k..np {
        let later: Vec<Complex64> = per[k..].iter().flatten().copied().collect();
        if later.is_empty() {
            return k.min(np - 1);
        }
        let m = later.iter().sum::<Complex64>() / later.len() as f64;
        let tol = opts.settle_tolerance * m.norm() + 3.0 * sd;
        if per[k..]
            .iter()
            .all(|c| c.is_some_and(|c| (c - m).norm() <= tol))
        {
            return k;
        }
    }
    np - 1
}

/// Stepped-sine frequency response of `y` to `x` over the dwells (see the module docs).
pub fn stepped_sine_frf(
    t: &[f64],
    x: &[f64],
    y: &[f64],
    dwells: &[Dwell],
    opts: &SteppedSineOptions,
) -> Vec<FrfPoint> {
    stepped_sine_frf_settled(t, x, y, dwells, opts).0
}

/// [`stepped_sine_frf`], also returning the [`settle_periods`] of every dwell (one per entry of
/// `dwells`, in order, including dwells that gave no point; 0 for a dwell without a period).
pub fn stepped_sine_frf_settled(
    t: &[f64],
    x: &[f64],
    y: &[f64],
    dwells: &[Dwell],
    opts: &SteppedSineOptions,
) -> (Vec<FrfPoint>, Vec<usize>) {
    let mut out = Vec::new();
    let mut settle = Vec::with_capacity(dwells.len());
    for d in dwells {
        let np = d.periods();
        if np == 0 {
            settle.push(0);
            continue;
        }
        let ns = settle_periods(t, x, y, d, opts);
        settle.push(ns);
        let (t0, t1) = (d.crossings_s[ns], d.crossings_s[np]);
        let Some((h, coh)) = ratio(t, x, y, d.freq_hz, t0, t1) else {
            continue;
        };
        // period-to-period scatter for standard errors
        let per: Vec<Complex64> = (ns..np)
            .filter_map(|k| {
                ratio(t, x, y, d.freq_hz, d.crossings_s[k], d.crossings_s[k + 1]).map(|r| r.0)
            })
            .collect();
        let (gse, pse) = if per.len() >= 2 {
            let nk = per.len() as f64;
            let g: Vec<f64> = per.iter().map(|c| 20.0 * c.norm().log10()).collect();
            let p: Vec<f64> = per.iter().map(|c| (c / h).arg().to_degrees()).collect();
            let sd = |v: &[f64]| {
                let m = v.iter().sum::<f64>() / nk;
                (v.iter().map(|a| (a - m) * (a - m)).sum::<f64>() / (nk - 1.0)).sqrt()
            };
            (sd(&g) / nk.sqrt(), sd(&p) / nk.sqrt())
        } else {
            (f64::NAN, f64::NAN)
        };
        out.push(FrfPoint {
            freq_hz: d.freq_hz,
            gain_db: 20.0 * h.norm().log10(),
            phase_deg: h.arg().to_degrees(),
            coherence: coh,
            settle_periods: ns,
            estimate_periods: np - ns,
            gain_se_db: gse,
            phase_se_deg: pse,
        });
    }
    unwrap_phase(&mut out);
    (out, settle)
}

/// Unwrap phases along frequency (starting near 0 deg at the lowest frequency).
pub fn unwrap_phase(points: &mut [FrfPoint]) {
    let mut prev: Option<f64> = None;
    for p in points.iter_mut() {
        let mut ph = p.phase_deg;
        if let Some(q) = prev {
            while ph - q > 180.0 {
                ph -= 360.0;
            }
            while ph - q < -180.0 {
                ph += 360.0;
            }
        } else {
            while ph > 90.0 {
                ph -= 360.0;
            }
        }
        p.phase_deg = ph;
        prev = Some(ph);
    }
}

// ------------------------------------------------------------------------------ Welch

/// Welch cross- and auto-spectra (one-sided densities, scipy conventions).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Spectra {
    pub freq_hz: Vec<f64>,
    pub pxx: Vec<f64>,
    pub pyy: Vec<f64>,
    #[serde(skip)]
    pub pxy: Vec<Complex64>,
    pub nperseg: usize,
    pub noverlap: usize,
    pub segments: usize,
    pub window: &'static str,
    pub detrend: &'static str,
}

/// Periodic Hann window of length n (scipy `get_window('hann', n)`, the default of
/// `welch`/`csd`, which is the periodic form).
pub fn hann(n: usize) -> Vec<f64> {
    (0..n)
        .map(|i| 0.5 - 0.5 * (2.0 * PI * i as f64 / n as f64).cos())
        .collect()
}

/// Welch estimate with a periodic Hann window, constant detrend per segment, `noverlap`
/// samples of overlap, one-sided density scaling (`scipy.signal.csd(x, y, fs, nperseg=...,
/// noverlap=...)`: `Pxy = mean_k conj(X_k) Y_k * 2 / (fs sum w^2)`, DC and Nyquist not doubled).
/// None when there is not one whole segment.
pub fn welch(x: &[f64], y: &[f64], fs: f64, nperseg: usize, noverlap: usize) -> Option<Spectra> {
    let n = x.len().min(y.len());
    if nperseg < 4 || nperseg > n || noverlap >= nperseg || !(fs > 0.0) {
        return None;
    }
    let step = nperseg - noverlap;
    let win = hann(nperseg);
    let scale = 1.0 / (fs * win.iter().map(|w| w * w).sum::<f64>());
    let nf = nperseg / 2 + 1;
    let mut pxx = vec![0.0; nf];
    let mut pyy = vec![0.0; nf];
    let mut pxy = vec![Complex64::new(0.0, 0.0); nf];
    let mut planner = FftPlanner::<f64>::new();
    let fft = planner.plan_fft_forward(nperseg);
    let mut bx = vec![Complex64::new(0.0, 0.0); nperseg];
    let mut by = vec![Complex64::new(0.0, 0.0); nperseg];
    let mut segs = 0usize;
    let mut start = 0;
    while start + nperseg <= n {
        let sx = &x[start..start + nperseg];
        let sy = &y[start..start + nperseg];
        let mxv = sx.iter().sum::<f64>() / nperseg as f64;
        let myv = sy.iter().sum::<f64>() / nperseg as f64;
        for i in 0..nperseg {
            bx[i] = Complex64::new((sx[i] - mxv) * win[i], 0.0);
            by[i] = Complex64::new((sy[i] - myv) * win[i], 0.0);
        }
        fft.process(&mut bx);
        fft.process(&mut by);
        for k in 0..nf {
            pxx[k] += bx[k].norm_sqr();
            pyy[k] += by[k].norm_sqr();
            pxy[k] += bx[k].conj() * by[k];
        }
        segs += 1;
        start += step;
    }
    let even = nperseg % 2 == 0;
    for k in 0..nf {
        let mut s = scale / segs as f64;
        let nyq = even && k == nf - 1;
        if k != 0 && !nyq {
            s *= 2.0;
        }
        pxx[k] *= s;
        pyy[k] *= s;
        pxy[k] *= s;
    }
    let freq_hz = (0..nf).map(|k| k as f64 * fs / nperseg as f64).collect();
    Some(Spectra {
        freq_hz,
        pxx,
        pyy,
        pxy,
        nperseg,
        noverlap,
        segments: segs,
        window: "hann (periodic)",
        detrend: "constant",
    })
}

/// H1 estimate and coherence from Welch spectra: `(H1 = Pxy/Pxx, gamma^2)` per bin.
pub fn h1(s: &Spectra) -> Vec<(Complex64, f64)> {
    s.pxx
        .iter()
        .zip(&s.pyy)
        .zip(&s.pxy)
        .map(|((&xx, &yy), &xy)| {
            if xx > 0.0 && yy > 0.0 {
                (xy / xx, (xy.norm_sqr() / (xx * yy)).min(1.0))
            } else {
                (Complex64::new(f64::NAN, f64::NAN), 0.0)
            }
        })
        .collect()
}

/// FRF points from Welch H1 between `f_lo` and `f_hi`, keeping bins with coherence at least
/// `min_coherence` (the `tfestimate`/`mscohere` convention of masking incoherent bins).
pub fn welch_frf(s: &Spectra, f_lo: f64, f_hi: f64, min_coherence: f64) -> Vec<FrfPoint> {
    let mut out: Vec<FrfPoint> = h1(s)
        .into_iter()
        .zip(&s.freq_hz)
        .filter(|((h, c), &f)| {
            f >= f_lo && f <= f_hi && *c >= min_coherence && h.norm().is_finite() && h.norm() > 0.0
        })
        .map(|((h, c), &f)| FrfPoint {
            freq_hz: f,
            gain_db: 20.0 * h.norm().log10(),
            phase_deg: h.arg().to_degrees(),
            coherence: c,
            settle_periods: 0,
            estimate_periods: s.segments,
            gain_se_db: f64::NAN,
            phase_se_deg: f64::NAN,
        })
        .collect();
    unwrap_phase(&mut out);
    out
}

/// -3 dB or -90 deg bandwidth, whichever comes first (CONTRACT.md), by linear interpolation;
/// None when neither is crossed.
pub fn bandwidth_hz(points: &[FrfPoint]) -> Option<f64> {
    let interp = |x0: f64, x1: f64, y0: f64, y1: f64, y: f64| {
        if (y1 - y0).abs() < 1e-12 {
            x1
        } else {
            x0 + (x1 - x0) * (y - y0) / (y1 - y0)
        }
    };
    if let Some(p) = points.first() {
        if p.gain_db <= -3.0 || p.phase_deg <= -90.0 {
            return Some(p.freq_hz);
        }
    }
    for w in points.windows(2) {
        let (a, b) = (w[0], w[1]);
        let g =
            (b.gain_db <= -3.0).then(|| interp(a.freq_hz, b.freq_hz, a.gain_db, b.gain_db, -3.0));
        let p = (b.phase_deg <= -90.0)
            .then(|| interp(a.freq_hz, b.freq_hz, a.phase_deg, b.phase_deg, -90.0));
        match (g, p) {
            (Some(g), Some(p)) => return Some(g.min(p)),
            (Some(g), None) => return Some(g),
            (None, Some(p)) => return Some(p),
            _ => {}
        }
    }
    None
}

/// `x` (deg) shifted by whole turns to lie within 180 deg of `r` (deg).
pub fn unwrap_near(x: f64, r: f64) -> f64 {
    let mut v = x;
    while v - r > 180.0 {
        v -= 360.0;
    }
    while v - r < -180.0 {
        v += 360.0;
    }
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sine_fit_is_exact_on_a_window_that_is_not_whole_samples() {
        let t: Vec<f64> = (0..137).map(|i| i as f64 * 0.004 + 0.0013).collect();
        let x: Vec<f64> = t
            .iter()
            .map(|&t| 9.0 + 0.3 * t + 2.5 * (2.0 * PI * 3.3 * t + 0.7).cos())
            .collect();
        let f = fit_sine(&t, &x, 3.3, 1).expect("fit");
        assert!(
            (f.c.norm() - 2.5).abs() < 1e-9 && (f.c.arg() - 0.7).abs() < 1e-9,
            "{}",
            f.c
        );
        assert!(
            (f.trend_per_s - 0.3).abs() < 1e-9
                && f.resid_rms < 1e-9
                && (f.fundamental_fraction - 1.0).abs() < 1e-9
        );
        // third harmonic in the regression
        let y: Vec<f64> = t
            .iter()
            .map(|&t| (2.0 * PI * 3.3 * t).sin() + 0.2 * (3.0 * 2.0 * PI * 3.3 * t).sin())
            .collect();
        let f3 = fit_sine(&t, &y, 3.3, 3).expect("fit");
        assert!(
            (f3.harmonics[2].norm() - 0.2).abs() < 1e-9
                && (f3.harmonics[0].norm() - 1.0).abs() < 1e-9
        );
    }

    #[test]
    fn dwells_of_a_stepped_sine_are_found_from_the_command() {
        let fs = 500.0;
        let mut t = Vec::new();
        let mut x = Vec::new();
        let mut tt = 0.0;
        // 1 s constant, then 2 Hz x 5 periods, 7 Hz x 12 periods (phase 0 starts, duty format)
        while tt < 1.0 {
            t.push(tt);
            x.push(0.2);
            tt += 1.0 / fs;
        }
        for (f, n) in [(2.0, 5.0), (7.0, 12.0)] {
            let t0 = t.last().copied().unwrap_or(0.0) + 1.0 / fs;
            let mut k = 0;
            loop {
                let tau = k as f64 / fs;
                if tau >= n / f {
                    break;
                }
                t.push(t0 + tau);
                x.push(0.2 + 0.05 * (2.0 * PI * f * tau).sin());
                k += 1;
            }
        }
        let d = detect_dwells(&t, &x);
        assert_eq!(d.len(), 2, "{d:?}");
        assert!(
            (d[0].freq_hz - 2.0).abs() < 1e-3 && d[0].periods() == 5,
            "{:?}",
            d[0]
        );
        assert!(
            (d[1].freq_hz - 7.0).abs() < 1e-2 && d[1].periods() >= 11,
            "{:?}",
            d[1]
        );
        assert!((d[0].mean - 0.2).abs() < 1e-6 && (d[0].amplitude - 0.05).abs() < 1e-4);
        // a constant or a ramp has none
        assert!(detect_dwells(&t[..400], &x[..400]).is_empty());
    }

    #[test]
    fn bandwidth_is_the_first_of_minus_3_db_and_minus_90_deg() {
        let p = |f: f64, g: f64, ph: f64| FrfPoint {
            freq_hz: f,
            gain_db: g,
            phase_deg: ph,
            coherence: 1.0,
            settle_periods: 0,
            estimate_periods: 1,
            gain_se_db: 0.0,
            phase_se_deg: 0.0,
        };
        assert_eq!(
            bandwidth_hz(&[
                p(1.0, 0.0, -10.0),
                p(2.0, -1.0, -60.0),
                p(4.0, -5.0, -120.0)
            ]),
            Some(3.0)
        );
        let b = bandwidth_hz(&[p(1.0, 0.0, -10.0), p(3.0, -2.0, -110.0)]).expect("bw");
        assert!((b - 2.6).abs() < 1e-9, "{b}");
        assert_eq!(
            bandwidth_hz(&[p(1.0, 0.0, -10.0), p(3.0, -1.0, -30.0)]),
            None
        );
    }
}
