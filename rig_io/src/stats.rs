//! Duration statistics for the live paths' diagnostics (step times, compute, latency).

/// Durations in a fixed-size histogram: 1 us bins to 10 ms, 100 us bins to 1 s, 10 ms bins to
/// 100 s, and an overflow count (the maximum is exact). Bounded memory whatever the run length,
/// and percentiles cost no allocation.
#[derive(Debug, Clone)]
pub struct Durations {
    fine: Vec<u64>,
    coarse: Vec<u64>,
    slow: Vec<u64>,
    over: u64,
    count: u64,
    sum_s: f64,
    max_s: f64,
}

impl Default for Durations {
    fn default() -> Self {
        Durations {
            fine: vec![0; 10_000],
            coarse: vec![0; 10_000],
            slow: vec![0; 10_000],
            over: 0,
            count: 0,
            sum_s: 0.0,
            max_s: 0.0,
        }
    }
}

impl Durations {
    /// Add one duration, s (negative or non-finite values are ignored).
    pub fn add(&mut self, s: f64) {
        if !s.is_finite() || s < 0.0 {
            return;
        }
        self.count += 1;
        self.sum_s += s;
        self.max_s = self.max_s.max(s);
        let us = s * 1e6;
        if us < 10_000.0 {
            self.fine[us as usize] += 1;
        } else if us < 1_000_000.0 {
            self.coarse[(us / 100.0) as usize] += 1;
        } else if us < 100_000_000.0 {
            self.slow[(us / 10_000.0) as usize] += 1;
        } else {
            self.over += 1;
        }
    }

    pub fn count(&self) -> u64 {
        self.count
    }

    /// Mean, s (NaN when empty).
    pub fn mean_s(&self) -> f64 {
        if self.count == 0 {
            f64::NAN
        } else {
            self.sum_s / self.count as f64
        }
    }

    /// Maximum, s (NaN when empty).
    pub fn max_s(&self) -> f64 {
        if self.count == 0 {
            f64::NAN
        } else {
            self.max_s
        }
    }

    /// The `q` quantile (0..=1), s: the upper edge of the bin holding it, capped by the
    /// maximum (NaN when empty).
    pub fn quantile_s(&self, q: f64) -> f64 {
        if self.count == 0 {
            return f64::NAN;
        }
        let rank = ((q.clamp(0.0, 1.0) * self.count as f64).ceil() as u64).max(1);
        let mut seen = 0u64;
        for (bins, width_s) in [(&self.fine, 1e-6), (&self.coarse, 1e-4), (&self.slow, 1e-2)] {
            for (i, n) in bins.iter().enumerate() {
                seen += n;
                if seen >= rank {
                    return ((i + 1) as f64 * width_s).min(self.max_s);
                }
            }
        }
        self.max_s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_in_every_range() {
        let mut t = Durations::default();
        assert!(t.quantile_s(0.99).is_nan() && t.mean_s().is_nan() && t.max_s().is_nan());
        for i in 1..=1000 {
            t.add(i as f64 * 1e-6);
        }
        assert!(
            (t.quantile_s(0.99) - 990e-6).abs() < 1.5e-6,
            "{}",
            t.quantile_s(0.99)
        );
        assert!((t.quantile_s(0.5) - 500e-6).abs() < 1.5e-6);
        assert!((t.mean_s() - 500.5e-6).abs() < 1e-9);
        assert_eq!(t.max_s(), 1e-3);
        // coarse (100 us) and slow (10 ms) ranges, and the overflow
        for _ in 0..1000 {
            t.add(0.5);
        }
        assert!(
            (t.quantile_s(0.75) - 0.5).abs() <= 1e-4,
            "{}",
            t.quantile_s(0.75)
        );
        for _ in 0..2000 {
            t.add(42.0);
        }
        assert!(
            (t.quantile_s(0.6) - 42.0).abs() <= 1e-2,
            "{}",
            t.quantile_s(0.6)
        );
        t.add(500.0);
        assert_eq!(t.max_s(), 500.0);
        assert_eq!(t.quantile_s(1.0), 500.0);
        t.add(f64::NAN);
        t.add(-1.0);
        assert_eq!(t.count(), 4001);
    }
}
