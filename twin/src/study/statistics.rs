//! Statistics of case results: percentiles, summaries, deviations from a reference.

use serde::{Deserialize, Serialize};

/// Percentile of sorted finite data, `q` in [0, 1] (type 7, linear interpolation).
pub fn percentile_sorted(sorted: &[f64], q: f64) -> f64 {
    match sorted.len() {
        0 => f64::NAN,
        1 => sorted[0],
        n => {
            let h = (n - 1) as f64 * q.clamp(0.0, 1.0);
            let lo = h.floor() as usize;
            let hi = (lo + 1).min(n - 1);
            sorted[lo] + (h - lo as f64) * (sorted[hi] - sorted[lo])
        }
    }
}

/// Distribution of one metric.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Stats {
    /// Finite values used.
    pub n: usize,
    pub min: f64,
    pub p5: f64,
    pub p50: f64,
    pub p95: f64,
    pub max: f64,
    pub mean: f64,
    /// Sample standard deviation (n - 1), 0 for one value.
    pub std: f64,
}

/// Statistics of the finite values (None when there are none).
pub fn stats(values: &[f64]) -> Option<Stats> {
    let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    let constant = v[0] == v[n - 1];
    let mean = if constant {
        v[0]
    } else {
        v.iter().sum::<f64>() / n as f64
    };
    let var = if n > 1 && !constant {
        v.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / (n - 1) as f64
    } else {
        0.0
    };
    Some(Stats {
        n,
        min: v[0],
        p5: percentile_sorted(&v, 0.05),
        p50: percentile_sorted(&v, 0.50),
        p95: percentile_sorted(&v, 0.95),
        max: v[n - 1],
        mean,
        std: var.sqrt(),
    })
}

/// Spread of cases around a reference value.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Deviation {
    pub reference: f64,
    pub min: f64,
    pub max: f64,
    /// min and max relative to |reference| (NaN when the reference is 0).
    pub min_rel: f64,
    pub max_rel: f64,
    /// Largest |value - reference| / |reference|.
    pub max_abs_rel: f64,
}

/// Deviation of the finite `values` from `reference`.
pub fn deviation(reference: f64, values: &[f64]) -> Option<Deviation> {
    let v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    if v.is_empty() || !reference.is_finite() {
        return None;
    }
    let min = v.iter().copied().fold(f64::INFINITY, f64::min);
    let max = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let rel = |x: f64| {
        if reference != 0.0 {
            (x - reference) / reference.abs()
        } else {
            f64::NAN
        }
    };
    Some(Deviation {
        reference,
        min,
        max,
        min_rel: rel(min),
        max_rel: rel(max),
        max_abs_rel: rel(min).abs().max(rel(max).abs()),
    })
}
