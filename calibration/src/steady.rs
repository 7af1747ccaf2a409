//! Steady-state extraction (seed Step 4.2.3-4.2.4) from the data themselves: no protocol
//! markers are used, so recordings made by other tools work.
//!
//! Method: the signals that define an operating point (measured swash angle, the high-side
//! port pressure, the delivered flow, and the angle command where the recording has one) are
//! averaged over blocks of about 10 ms. A block is *settled* when, over the trailing window of
//! [`SteadyOptions::window_s`], every block mean of every channel stays within
//! `k_sigma` standard errors (from the channel's own sample-to-sample noise, estimated by the
//! median absolute first difference) plus a small absolute tolerance of the window's mean.
//! Runs of settled blocks at least [`SteadyOptions::min_duration_s`] long are the set points;
//! each is averaged (measured and predicted), with the spread of its block means as the
//! uncertainty of each mean.

use crate::data::{Prediction, RigData};
use serde::Serialize;

/// Options of the detector.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SteadyOptions {
    /// Block length for averaging, s.
    pub block_s: f64,
    /// Trailing window that must be flat, s.
    pub window_s: f64,
    /// Shortest accepted set point, s.
    pub min_duration_s: f64,
    /// Allowed excursion of a block mean from the window mean, in standard errors of a block
    /// mean.
    pub k_sigma: f64,
    /// Absolute tolerances (angle rad, pressure Pa, flow m^3/s) added to the noise band.
    pub tol_angle_rad: f64,
    pub tol_pressure_pa: f64,
    pub tol_flow_m3_s: f64,
}

impl Default for SteadyOptions {
    fn default() -> Self {
        SteadyOptions {
            block_s: 0.01,
            window_s: 0.15,
            min_duration_s: 0.2,
            k_sigma: 5.0,
            tol_angle_rad: 0.01f64.to_radians(),
            tol_pressure_pa: 0.02e6,
            tol_flow_m3_s: 0.05 / 60_000.0,
        }
    }
}

/// Mean with its uncertainty.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Default)]
pub struct Stat {
    pub mean: f64,
    /// Standard deviation of the samples (the spread).
    pub sd: f64,
    /// Standard error of the mean, from the scatter of the block means.
    pub se: f64,
}

/// One settled operating point.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SteadyPoint {
    /// Recording it came from.
    pub recording: String,
    /// Window, s from the first sample of the recording.
    pub t_start_s: f64,
    pub t_end_s: f64,
    pub samples: usize,
    /// Index range `[i0, i1)` in the recording.
    #[serde(skip)]
    pub i0: usize,
    #[serde(skip)]
    pub i1: usize,
    pub angle_cmd_rad: f64,
    pub angle_rad: Stat,
    pub pressure_a_pa: Stat,
    pub pressure_b_pa: Stat,
    pub shaft_speed_rad_s: Stat,
    pub case_temperature_k: Stat,
    /// Measured flow out of the delivering (high-pressure) port, m^3/s.
    pub flow_m3_s: Stat,
    /// Measured shaft torque (NaN mean where not measured), N m.
    pub torque_nm: Stat,
    pub current_a: Stat,
    /// Delivering port: 'A' (angle > 0) or 'B'.
    pub port: char,
    /// Predicted (twin) means over the same window, where a prediction was given.
    pub predicted: Option<PredictedPoint>,
}

/// The twin's means over a settled window.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PredictedPoint {
    pub flow_m3_s: f64,
    pub torque_nm: f64,
    pub angle_rad: f64,
    pub pressure_a_pa: f64,
    pub pressure_b_pa: f64,
    pub pressure_drain_pa: f64,
    pub temperature_drain_k: f64,
    pub current_a: f64,
}

impl PredictedPoint {
    /// All NaN (no prediction).
    pub fn nan() -> Self {
        PredictedPoint {
            flow_m3_s: f64::NAN,
            torque_nm: f64::NAN,
            angle_rad: f64::NAN,
            pressure_a_pa: f64::NAN,
            pressure_b_pa: f64::NAN,
            pressure_drain_pa: f64::NAN,
            temperature_drain_k: f64::NAN,
            current_a: f64::NAN,
        }
    }
}

impl SteadyPoint {
    /// High-side port pressure, Pa.
    pub fn p_high_pa(&self) -> f64 {
        self.pressure_a_pa.mean.max(self.pressure_b_pa.mean)
    }
    /// Low-side port pressure, Pa.
    pub fn p_low_pa(&self) -> f64 {
        self.pressure_a_pa.mean.min(self.pressure_b_pa.mean)
    }
}

/// Robust noise standard deviation of a signal from its second differences (insensitive to
/// slow trends and steps): median |x[i+1] - 2 x[i] + x[i-1]| / (0.6745 sqrt 6).
pub fn noise_sd(x: &[f64]) -> f64 {
    let mut d: Vec<f64> = x
        .windows(3)
        .map(|w| (w[2] - 2.0 * w[1] + w[0]).abs())
        .filter(|v| v.is_finite())
        .collect();
    if d.is_empty() {
        return 0.0;
    }
    let m = d.len() / 2;
    d.select_nth_unstable_by(m, |a, b| a.total_cmp(b));
    d[m] / (0.6745 * 6f64.sqrt())
}

fn stat(x: &[f64], block: usize) -> Stat {
    let v: Vec<f64> = x.iter().copied().filter(|v| v.is_finite()).collect();
    if v.is_empty() {
        return Stat {
            mean: f64::NAN,
            sd: f64::NAN,
            se: f64::NAN,
        };
    }
    let n = v.len() as f64;
    let mean = v.iter().sum::<f64>() / n;
    let sd = if v.len() > 1 {
        (v.iter().map(|a| (a - mean) * (a - mean)).sum::<f64>() / (n - 1.0)).sqrt()
    } else {
        0.0
    };
    let bm: Vec<f64> = v
        .chunks(block.max(1))
        .filter(|c| c.len() == block.max(1))
        .map(|c| c.iter().sum::<f64>() / c.len() as f64)
        .collect();
    let se = if bm.len() > 2 {
        let mb = bm.iter().sum::<f64>() / bm.len() as f64;
        (bm.iter().map(|a| (a - mb) * (a - mb)).sum::<f64>() / (bm.len() - 1) as f64).sqrt()
            / (bm.len() as f64).sqrt()
    } else {
        sd / n.sqrt()
    };
    Stat { mean, sd, se }
}

/// Delivered flow of a sample: the flow out of the higher-pressure port.
pub fn delivered_flow(s: &recordings::msgs::RigSample) -> f64 {
    if s.pressure_a >= s.pressure_b {
        s.flow_a
    } else {
        s.flow_b
    }
}

/// Detect the settled set points of a recording; `pred` (same length) adds the twin's means.
pub fn detect(d: &RigData, pred: Option<&Prediction>, opts: &SteadyOptions) -> Vec<SteadyPoint> {
    let n = d.len();
    let dt = d.sample_interval_s();
    if n < 20 || !(dt > 0.0) {
        return Vec::new();
    }
    let block = ((opts.block_s / dt).round() as usize).max(1);
    let nb = n / block;
    let win = ((opts.window_s / (block as f64 * dt)).round() as usize).max(3);
    let angle = d.column(crate::data::Signal::Angle);
    let p_high: Vec<f64> = d
        .samples
        .iter()
        .map(|s| s.pressure_a.max(s.pressure_b))
        .collect();
    let flow: Vec<f64> = d.samples.iter().map(delivered_flow).collect();
    let cmd = d.column(crate::data::Signal::AngleCmd);
    let has_cmd = cmd.iter().all(|v| v.is_finite());
    // (signal, absolute tolerance, noise-based tolerance?) - the command is a set value, not a
    // measurement: it must hold exactly
    let chans: Vec<(&[f64], f64, bool)> = {
        let mut c: Vec<(&[f64], f64, bool)> = vec![
            (&angle, opts.tol_angle_rad, true),
            (&p_high, opts.tol_pressure_pa, true),
            (&flow, opts.tol_flow_m3_s, true),
        ];
        if has_cmd {
            c.push((&cmd, 1e-9, false));
        }
        c
    };
    // block means and per-channel thresholds
    let means: Vec<Vec<f64>> = chans
        .iter()
        .map(|(x, _, _)| {
            (0..nb)
                .map(|b| x[b * block..(b + 1) * block].iter().sum::<f64>() / block as f64)
                .collect()
        })
        .collect();
    let thr: Vec<f64> = chans
        .iter()
        .map(|(x, tol, noisy)| {
            if *noisy {
                opts.k_sigma * noise_sd(x) / (block as f64).sqrt() + tol
            } else {
                *tol
            }
        })
        .collect();
    let mut settled = vec![false; nb];
    for b in win - 1..nb {
        let mut ok = true;
        for (c, m) in means.iter().enumerate() {
            let w = &m[b + 1 - win..=b];
            if w.iter().any(|v| !v.is_finite()) {
                ok = false;
                break;
            }
            let mu = w.iter().sum::<f64>() / win as f64;
            if w.iter().any(|v| (v - mu).abs() > thr[c]) {
                ok = false;
                break;
            }
        }
        settled[b] = ok;
    }
    // runs: a settled block b certifies the window [b-win+1, b]; overlapping windows form one
    // set point, windows that only touch (a change between them) do not
    let mut runs: Vec<(usize, usize)> = Vec::new();
    for b in 0..nb {
        if !settled[b] {
            continue;
        }
        let w0 = b + 1 - win;
        match runs.last_mut() {
            Some(r) if w0 <= r.1 => r.1 = b,
            _ => runs.push((w0, b)),
        }
    }
    let mut out = Vec::new();
    for (b0, b1) in runs {
        // drop one block at each end (a change may begin inside it)
        let (s0, s1) = (b0 + 1, b1);
        if s1 <= s0 {
            continue;
        }
        let (i0, i1) = (s0 * block, s1 * block);
        if (i1 - i0) as f64 * dt < opts.min_duration_s {
            continue;
        }
        out.push(point(d, pred, i0, i1, block));
    }
    out
}

fn point(
    d: &RigData,
    pred: Option<&Prediction>,
    i0: usize,
    i1: usize,
    block: usize,
) -> SteadyPoint {
    let s = &d.samples[i0..i1];
    let col =
        |f: fn(&recordings::msgs::RigSample) -> f64| -> Vec<f64> { s.iter().map(f).collect() };
    let angle = stat(&col(|x| x.swash_angle), block);
    let pa = stat(&col(|x| x.pressure_a), block);
    let pb = stat(&col(|x| x.pressure_b), block);
    let port = if pa.mean >= pb.mean { 'A' } else { 'B' };
    let flow_v: Vec<f64> = s
        .iter()
        .map(|x| if port == 'A' { x.flow_a } else { x.flow_b })
        .collect();
    let flow = stat(&flow_v, block);
    let predicted = pred.filter(|p| p.len() >= i1).map(|p| {
        let m = |v: &[f64]| {
            let w: Vec<f64> = v[i0..i1]
                .iter()
                .copied()
                .filter(|x| x.is_finite())
                .collect();
            w.iter().sum::<f64>() / w.len().max(1) as f64
        };
        PredictedPoint {
            flow_m3_s: if port == 'A' {
                m(&p.flow_a)
            } else {
                m(&p.flow_b)
            },
            torque_nm: m(&p.shaft_torque),
            angle_rad: m(&p.swash_angle),
            pressure_a_pa: m(&p.pressure_a),
            pressure_b_pa: m(&p.pressure_b),
            pressure_drain_pa: m(&p.pressure_drain),
            temperature_drain_k: m(&p.temperature_drain),
            current_a: m(&p.servo_current),
        }
    });
    SteadyPoint {
        recording: d.name.clone(),
        t_start_s: d.t_s[i0],
        t_end_s: d.t_s[i1 - 1],
        samples: i1 - i0,
        i0,
        i1,
        angle_cmd_rad: s[s.len() / 2].swash_angle_cmd,
        angle_rad: angle,
        pressure_a_pa: pa,
        pressure_b_pa: pb,
        shaft_speed_rad_s: stat(&col(|x| x.shaft_speed), block),
        case_temperature_k: stat(&col(|x| x.case_temperature), block),
        flow_m3_s: flow,
        torque_nm: stat(&col(|x| x.shaft_torque), block),
        current_a: stat(&col(|x| x.servo_current), block),
        port,
        predicted,
    }
}
