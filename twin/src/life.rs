//! Lifetime and reliability of the EVDP's critical items (MODEL.md 3.7, seed Step 3.4).
//!
//! * Ball screw fatigue, MODEL.md Eq. 17: rainflow cycles of the axial force
//!   ([`crate::rainflow`]), Goodman mean-load correction, an S-N line ([`SnLine`]) and the
//!   Palmgren-Miner sum ([`ball_screw_damage`]), and the ISO 3408-5 cubic-mean rated life
//!   ([`ball_screw_life_cubic_mean_h`]). The run summary reports the ISO life as the primary
//!   ball-screw life (`life_h.ball_screw`) and Eq. 17 as its cross-check
//!   (`life_h.ball_screw_eq17`): Eq. 17 weights each counted cycle by its amplitude, so a
//!   steady load carried over travel, which ISO 3408-5 counts revolution by revolution, adds
//!   nothing to it.
//! * Pump wear, MODEL.md Eq. 18: a bearing-life style law in pressure and speed, evaluated
//!   either in the time domain ([`pump_wear_damage_time_domain`], the default) or over
//!   rainflow cycles of the pressure ([`pump_wear_damage_rainflow`]).
//! * Reliability at a specified time, MODEL.md Eq. 19: two-parameter Weibull anchored at
//!   L10 ([`weibull_reliability`], [`reliability_life_factor`]).
//!
//! Units are SI (N, m, Pa, rad/s, s); hours only where a name ends in `_h`. Every constant is
//! a documented field whose `Default` is the `[life]` table of `reference-components.toml`
//! (all `[estimate]` unless stated). Damage is the dimensionless Miner sum accumulated over
//! the history given; a life is the history duration divided by that damage.
//!
//! Functions returning `Result` reject empty, mismatched or non-finite input with a
//! [`LifeError`] naming the series and sample. The few functions whose contract returns a
//! bare `f64` return NaN for invalid input (documented on each) and never panic.

use crate::rainflow::{count_cycles, Cycle, RainflowError, ResiduePolicy};
use serde::{Deserialize, Serialize};

/// Seconds per hour.
pub const SECONDS_PER_HOUR: f64 = 3600.0;

/// Load cycles assigned to the dynamic rating `Ca` by the seed-literal two-point S-N line
/// ([`SnLine::TwoPoint`]): the ISO 3408-5 10^6 figure reused as load cycles [assumption,
/// MODEL.md 3.7].
pub const TWO_POINT_CA_CYCLES: f64 = 1.0e6;

/// Errors of the life and reliability computations.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LifeError {
    /// A series has no sample.
    #[error("empty series {name}")]
    Empty {
        /// Name of the series (argument name).
        name: &'static str,
    },
    /// Two series that must be sampled together differ in length.
    #[error("length mismatch: {a_name} has {a_len} samples but {b_name} has {b_len}")]
    LengthMismatch {
        /// First series.
        a_name: &'static str,
        /// Its length.
        a_len: usize,
        /// Second series.
        b_name: &'static str,
        /// Its length.
        b_len: usize,
    },
    /// A sample is NaN or infinite.
    #[error("non-finite value {value} at {name}[{index}]")]
    NonFinite {
        /// Name of the series.
        name: &'static str,
        /// 0-based sample index.
        index: usize,
        /// The offending value.
        value: f64,
    },
    /// A model parameter or scalar argument is outside its domain.
    #[error("invalid {name} = {value}: {reason}")]
    InvalidParameter {
        /// Parameter name (field or argument).
        name: &'static str,
        /// The offending value.
        value: f64,
        /// The required domain.
        reason: &'static str,
    },
    /// The Goodman correction `F_amp / (1 - |F_mean| / F_max)` is undefined: the mean load
    /// of a counted cycle reaches the limit (static overload).
    #[error(
        "cycle between samples {i_start} and {i_end}: |mean force| {mean_n} N reaches the \
         Goodman limit {limit_n} N (static overload, Eq. 17 undefined)"
    )]
    GoodmanLimitExceeded {
        /// First sample of the cycle.
        i_start: usize,
        /// Last sample of the cycle.
        i_end: usize,
        /// Cycle mean force, N.
        mean_n: f64,
        /// Goodman limit `F_max`, N.
        limit_n: f64,
    },
    /// Rainflow counting failed (not expected after validation; kept for completeness).
    #[error("rainflow counting of {signal}: {source}")]
    Rainflow {
        /// Name of the counted series.
        signal: &'static str,
        /// The rainflow error.
        source: RainflowError,
    },
}

// ---------------------------------------------------------------- validation helpers

fn check_series(name: &'static str, s: &[f64]) -> Result<(), LifeError> {
    if s.is_empty() {
        return Err(LifeError::Empty { name });
    }
    match s.iter().position(|v| !v.is_finite()) {
        Some(index) => Err(LifeError::NonFinite {
            name,
            index,
            value: s[index],
        }),
        None => Ok(()),
    }
}

fn check_pair(
    a_name: &'static str,
    a: &[f64],
    b_name: &'static str,
    b: &[f64],
) -> Result<(), LifeError> {
    check_series(a_name, a)?;
    check_series(b_name, b)?;
    if a.len() != b.len() {
        return Err(LifeError::LengthMismatch {
            a_name,
            a_len: a.len(),
            b_name,
            b_len: b.len(),
        });
    }
    Ok(())
}

fn check_positive(name: &'static str, value: f64) -> Result<(), LifeError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(LifeError::InvalidParameter {
            name,
            value,
            reason: "must be finite and > 0",
        })
    }
}

fn count(signal: &'static str, s: &[f64], policy: ResiduePolicy) -> Result<Vec<Cycle>, LifeError> {
    count_cycles(s, policy).map_err(|source| LifeError::Rainflow { signal, source })
}

/// Range minimum/maximum queries over a fixed series (iterative segment tree, O(n) memory,
/// O(log n) per query), so per-cycle nut travel stays O(n log n) for long histories.
struct MinMaxTree {
    n: usize,
    min: Vec<f64>,
    max: Vec<f64>,
}

impl MinMaxTree {
    fn new(s: &[f64]) -> Self {
        let n = s.len();
        let mut min = vec![f64::INFINITY; 2 * n];
        let mut max = vec![f64::NEG_INFINITY; 2 * n];
        min[n..].copy_from_slice(s);
        max[n..].copy_from_slice(s);
        for i in (1..n).rev() {
            min[i] = min[2 * i].min(min[2 * i + 1]);
            max[i] = max[2 * i].max(max[2 * i + 1]);
        }
        Self { n, min, max }
    }

    /// `max - min` over the inclusive index range `[lo, hi]` (clamped to the series).
    fn span(&self, lo: usize, hi: usize) -> f64 {
        if self.n == 0 || lo > hi {
            return 0.0;
        }
        let (mut l, mut r) = (lo + self.n, hi.min(self.n.saturating_sub(1)) + self.n + 1);
        let (mut mn, mut mx) = (f64::INFINITY, f64::NEG_INFINITY);
        while l < r {
            if l & 1 == 1 {
                mn = mn.min(self.min[l]);
                mx = mx.max(self.max[l]);
                l += 1;
            }
            if r & 1 == 1 {
                r -= 1;
                mn = mn.min(self.min[r]);
                mx = mx.max(self.max[r]);
            }
            l /= 2;
            r /= 2;
        }
        if mx >= mn {
            mx - mn
        } else {
            0.0
        }
    }
}

// ---------------------------------------------------------------- ball screw (Eq. 17)

/// S-N line of the ball screw, MODEL.md Eq. 17 `N_i = N_ref (F_eq,i / F_ref)^(-k)`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum SnLine {
    /// ISO 3408-5 consistent line (the default) \[assumption\]: `F_ref = Ca`, `k = exponent`,
    /// `N_ref = reference_revolutions` screw revolutions. A cycle's load cycles are converted
    /// to revolutions by the nut travel (see [`ball_screw_damage`]).
    Iso3408 {
        /// Life exponent k, - (`[life] ballscrew_sn_exponent` = 3, ISO 3408-5).
        exponent: f64,
        /// Revolutions at `F_eq = Ca`, rev (`[life] ballscrew_sn_reference_revolutions` = 1e6).
        reference_revolutions: f64,
    },
    /// Seed-literal two-point line in load cycles through `(C0a, n_min_cycles)` and
    /// `(Ca, TWO_POINT_CA_CYCLES = 1e6)`: `k = ln(1e6 / N_min) / ln(C0a / Ca)` (≈ 10 for
    /// C0a/Ca = 2 and N_min = 1e3). Needs `C0a > Ca` and `N_min < 1e6`. Kept as an option.
    TwoPoint {
        /// Cycles to failure at the static rating C0a, cycles \[estimate: 1e3, not published\].
        n_min_cycles: f64,
    },
}

impl Default for SnLine {
    fn default() -> Self {
        SnLine::Iso3408 {
            exponent: 3.0,
            reference_revolutions: 1.0e6,
        }
    }
}

impl SnLine {
    /// Exponent k of the seed-literal two-point line through `(c0a_n, n_min_cycles)` and
    /// `(ca_n, 1e6)`. NaN for degenerate inputs (`c0a_n == ca_n`, non-positive values).
    pub fn two_point_exponent(ca_n: f64, c0a_n: f64, n_min_cycles: f64) -> f64 {
        if !(ca_n > 0.0 && c0a_n > 0.0 && n_min_cycles > 0.0) || c0a_n == ca_n {
            return f64::NAN;
        }
        (TWO_POINT_CA_CYCLES / n_min_cycles).ln() / (c0a_n / ca_n).ln()
    }
}

/// Ball-screw fatigue parameters for MODEL.md Eq. 17.
///
/// Default: HIWIN R12-05K4-FSCDIN, the lead-5-mm equivalent of the seed screw
/// (`[ballscrew_design_estimate]`; Ca = 5500 N, C0a = 12000 N, catalogue), the ISO line and
/// the Goodman limit at C0a (`[life] ballscrew_goodman_limit = "C0a"`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BallScrewLife {
    /// Basic dynamic axial load rating Ca, N.
    pub ca_n: f64,
    /// Basic static axial load rating C0a, N.
    pub c0a_n: f64,
    /// Screw lead l, m per revolution.
    pub lead_m: f64,
    /// S-N line.
    pub sn: SnLine,
    /// Goodman limit `F_max` of the mean-load correction, N (default C0a \[assumption\];
    /// `f64::INFINITY` disables the correction).
    pub goodman_limit_n: f64,
}

impl Default for BallScrewLife {
    fn default() -> Self {
        Self::from_ratings(5500.0, 12000.0, 0.005)
    }
}

impl BallScrewLife {
    /// Parameters from catalogue ratings with the default ISO line and `F_max = C0a`.
    pub fn from_ratings(ca_n: f64, c0a_n: f64, lead_m: f64) -> Self {
        Self {
            ca_n,
            c0a_n,
            lead_m,
            sn: SnLine::default(),
            goodman_limit_n: c0a_n,
        }
    }

    /// Check every field's domain.
    pub fn validate(&self) -> Result<(), LifeError> {
        check_positive("ca_n", self.ca_n)?;
        check_positive("c0a_n", self.c0a_n)?;
        check_positive("lead_m", self.lead_m)?;
        if self.goodman_limit_n.is_nan() || self.goodman_limit_n <= 0.0 {
            return Err(LifeError::InvalidParameter {
                name: "goodman_limit_n",
                value: self.goodman_limit_n,
                reason: "must be > 0 (may be +inf to disable the correction)",
            });
        }
        match self.sn {
            SnLine::Iso3408 {
                exponent,
                reference_revolutions,
            } => {
                check_positive("sn.exponent", exponent)?;
                check_positive("sn.reference_revolutions", reference_revolutions)?;
            }
            SnLine::TwoPoint { n_min_cycles } => {
                check_positive("sn.n_min_cycles", n_min_cycles)?;
                if n_min_cycles >= TWO_POINT_CA_CYCLES {
                    return Err(LifeError::InvalidParameter {
                        name: "sn.n_min_cycles",
                        value: n_min_cycles,
                        reason: "must be < 1e6 (the cycles at Ca) for a falling S-N line",
                    });
                }
                if self.c0a_n <= self.ca_n {
                    return Err(LifeError::InvalidParameter {
                        name: "c0a_n",
                        value: self.c0a_n,
                        reason: "the two-point S-N line needs C0a > Ca",
                    });
                }
            }
        }
        Ok(())
    }

    /// Goodman-corrected equivalent force of a cycle, MODEL.md Eq. 17:
    /// `F_eq = F_amp / (1 - |F_mean| / F_max)` with `F_amp = range / 2`.
    ///
    /// The absolute mean is used: the nut carries axial load on either flank, so a
    /// compressive mean reduces life exactly like a tensile one. Errors with
    /// [`LifeError::GoodmanLimitExceeded`] when `|F_mean| >= F_max` (also for a zero-range
    /// cycle: a mean load at or above C0a is a static overload).
    pub fn equivalent_force_n(&self, cycle: &Cycle) -> Result<f64, LifeError> {
        let ratio = cycle.mean.abs() / self.goodman_limit_n;
        if ratio.is_nan() || ratio >= 1.0 {
            return Err(LifeError::GoodmanLimitExceeded {
                i_start: cycle.i_start,
                i_end: cycle.i_end,
                mean_n: cycle.mean,
                limit_n: self.goodman_limit_n,
            });
        }
        Ok(cycle.amplitude() / (1.0 - ratio))
    }

    /// Miner damage `n_i / N_i` of one counted cycle, MODEL.md Eq. 17, given the nut travel
    /// `span_m` of the cycle (ignored by the two-point line). See [`ball_screw_damage`].
    pub fn cycle_damage(&self, cycle: &Cycle, span_m: f64) -> Result<f64, LifeError> {
        let f_eq = self.equivalent_force_n(cycle)?;
        if f_eq == 0.0 {
            return Ok(0.0);
        }
        let load_ratio = f_eq / self.ca_n;
        Ok(match self.sn {
            SnLine::Iso3408 {
                exponent,
                reference_revolutions,
            } => {
                let n_rev = 2.0 * cycle.count * span_m / self.lead_m;
                n_rev * load_ratio.powf(exponent) / reference_revolutions
            }
            SnLine::TwoPoint { n_min_cycles } => {
                let k = SnLine::two_point_exponent(self.ca_n, self.c0a_n, n_min_cycles);
                cycle.count * load_ratio.powf(k) / TWO_POINT_CA_CYCLES
            }
        })
    }
}

/// Per-cycle Miner damage of a ball-screw history (the terms of MODEL.md Eq. 17), in the
/// order of [`count_cycles`]. See [`ball_screw_damage`] for the definitions.
pub fn ball_screw_damage_by_cycle(
    force_n: &[f64],
    nut_position_m: &[f64],
    p: &BallScrewLife,
    policy: ResiduePolicy,
) -> Result<Vec<(Cycle, f64)>, LifeError> {
    p.validate()?;
    check_pair("force_n", force_n, "nut_position_m", nut_position_m)?;
    let cycles = count("force_n", force_n, policy)?;
    let tree = MinMaxTree::new(nut_position_m);
    cycles
        .into_iter()
        .map(|c| {
            let span = tree.span(c.i_start, c.i_end);
            p.cycle_damage(&c, span).map(|d| (c, d))
        })
        .collect()
}

/// Miner damage `D_cyc = sum_i n_i / N_i` of a ball-screw axial force history,
/// MODEL.md Eq. 17 (life `L_bs = T_cyc / D_cyc`, see [`ball_screw_life_h`]).
///
/// * Cycles: ASTM E1049-85 rainflow of `force_n` ([`count_cycles`]), residue per `policy`.
/// * Load: `F_eq,i = F_amp,i / (1 - |F_mean,i| / F_max)` ([`BallScrewLife::equivalent_force_n`]).
/// * ISO line (default): a cycle's damage is `n_rev,i (F_eq,i / Ca)^k / N_ref` with
///   `n_rev,i = 2 count_i span_i / lead`, where `span_i = max - min` of `nut_position_m`
///   over the samples `[i_start, i_end]` (the travel of the half-cycle between the two
///   reversals; a full cycle rolls it twice, a half cycle once).
/// * Two-point line: `count_i (F_eq,i / Ca)^k / 1e6` (load cycles; travel not used).
///
/// Eq. 17 weights each counted cycle by its *amplitude*: a constant load moved over a long
/// stroke gives no damage here, whereas ISO 3408-5 ([`ball_screw_life_cubic_mean_h`]) does.
///
/// Errors: empty, non-finite or mismatched series; invalid parameters;
/// [`LifeError::GoodmanLimitExceeded`] for a cycle whose `|F_mean| >= F_max`.
pub fn ball_screw_damage(
    force_n: &[f64],
    nut_position_m: &[f64],
    p: &BallScrewLife,
    policy: ResiduePolicy,
) -> Result<f64, LifeError> {
    Ok(
        ball_screw_damage_by_cycle(force_n, nut_position_m, p, policy)?
            .iter()
            .map(|(_, d)| d)
            .sum(),
    )
}

/// Life in hours from the damage of one duty cycle, MODEL.md Eq. 17
/// `L = T_cyc / D_cyc / 3600`. `+inf` when the damage is 0; NaN when the damage is negative
/// or NaN or the duration is not finite and positive.
pub fn ball_screw_life_h(damage_per_cycle: f64, cycle_duration_s: f64) -> f64 {
    life_from_damage_h(damage_per_cycle, cycle_duration_s)
}

/// `T / D / 3600` with `+inf` for zero damage (shared by Eq. 17 and Eq. 18).
pub fn life_from_damage_h(damage: f64, duration_s: f64) -> f64 {
    if !(duration_s.is_finite() && duration_s > 0.0) || damage.is_nan() || damage < 0.0 {
        return f64::NAN;
    }
    if damage == 0.0 {
        return f64::INFINITY;
    }
    duration_s / damage / SECONDS_PER_HOUR
}

/// Checked form of [`ball_screw_life_cubic_mean_h`]; errors name the offending input.
pub fn try_ball_screw_life_cubic_mean_h(
    force_n: &[f64],
    nut_position_m: &[f64],
    dt_s: f64,
    ca_n: f64,
    lead_m: f64,
) -> Result<f64, LifeError> {
    check_pair("force_n", force_n, "nut_position_m", nut_position_m)?;
    check_positive("dt_s", dt_s)?;
    check_positive("ca_n", ca_n)?;
    check_positive("lead_m", lead_m)?;
    // sum over intervals of (|F|/Ca)^3 weighted by the revolutions rolled in the interval;
    // |F|^3 by the trapezoidal rule.
    let cube = |f: f64| (f.abs() / ca_n).powi(3);
    let weighted: f64 = force_n
        .windows(2)
        .zip(nut_position_m.windows(2))
        .map(|(f, x)| 0.5 * (cube(f[0]) + cube(f[1])) * (x[1] - x[0]).abs() / lead_m)
        .sum();
    let duration_s = dt_s * (force_n.len() - 1) as f64;
    if weighted == 0.0 {
        return Ok(f64::INFINITY);
    }
    // L10 = (Ca/Fm)^3 1e6 rev, Fm^3 = weighted Ca^3 / revs; at revs/duration rev/s:
    // L10_h = 1e6 duration / weighted / 3600 (the revolutions cancel).
    Ok(1.0e6 * duration_s / weighted / SECONDS_PER_HOUR)
}

/// ISO 3408-5 rated life (90 % reliability) of a ball screw under a force history, hours:
/// `L10 = (Ca / F_m)^3 10^6` revolutions with the revolution-weighted cubic mean load
/// `F_m = (sum |F|^3 n / sum n)^(1/3)` (n = revolutions per sample interval,
/// `|dx| / lead`, `|F|^3` trapezoidal), converted to hours at the history's average
/// revolution rate (history duration `(len - 1) dt_s`). The primary ball-screw life of the run
/// summary (Eq. 17, [`ball_screw_damage`], is its cross-check).
///
/// `+inf` when the nut does not move or the load is zero; NaN for invalid input (see
/// [`try_ball_screw_life_cubic_mean_h`] for the error).
pub fn ball_screw_life_cubic_mean_h(
    force_n: &[f64],
    nut_position_m: &[f64],
    dt_s: f64,
    ca_n: f64,
    lead_m: f64,
) -> f64 {
    try_ball_screw_life_cubic_mean_h(force_n, nut_position_m, dt_s, ca_n, lead_m)
        .unwrap_or(f64::NAN)
}

// ---------------------------------------------------------------- pump wear (Eq. 18)

/// Pump wear-life law of MODEL.md Eq. 18 in its hour form
/// `L_h(dp, S) = L_ref (dp / dp_ref)^(-alpha) (S / S_ref)^(-beta)`
/// (equivalent to `N = p dp^(-alpha) S^(-beta)` with `p` fixed by the reference point).
/// Constants are not published; defaults are the `[life]` estimates.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PumpWearLife {
    /// Pressure exponent alpha, - (10/3, roller-bearing analogy; `[life]` lists 3.333).
    pub alpha: f64,
    /// Speed exponent beta, - (1).
    pub beta: f64,
    /// Life at the reference point, h (5000 h, aerospace high-speed pump).
    pub reference_life_h: f64,
    /// Reference pressure difference dp_ref, Pa (28 MPa).
    pub reference_pressure_pa: f64,
    /// Reference shaft speed S_ref, rad/s (7000 rpm = 733.04 rad/s).
    pub reference_speed_rad_s: f64,
}

impl Default for PumpWearLife {
    fn default() -> Self {
        Self {
            alpha: 10.0 / 3.0,
            beta: 1.0,
            reference_life_h: 5000.0,
            reference_pressure_pa: 28.0e6,
            reference_speed_rad_s: 7000.0 * 2.0 * std::f64::consts::PI / 60.0,
        }
    }
}

impl PumpWearLife {
    /// Check every field's domain.
    pub fn validate(&self) -> Result<(), LifeError> {
        check_positive("alpha", self.alpha)?;
        if !(self.beta.is_finite() && self.beta >= 0.0) {
            return Err(LifeError::InvalidParameter {
                name: "beta",
                value: self.beta,
                reason: "must be finite and >= 0",
            });
        }
        check_positive("reference_life_h", self.reference_life_h)?;
        check_positive("reference_pressure_pa", self.reference_pressure_pa)?;
        check_positive("reference_speed_rad_s", self.reference_speed_rad_s)
    }

    /// Damage rate `1 / (3600 L_h(dp, S))`, 1/s. Zero when `dp <= 0` (no load, no wear) or
    /// the speed is zero; the speed enters as `|S|` (either direction of rotation wears).
    pub fn damage_rate_per_s(&self, dp_pa: f64, speed_rad_s: f64) -> f64 {
        if dp_pa.is_nan() || dp_pa <= 0.0 || speed_rad_s == 0.0 {
            return 0.0;
        }
        (dp_pa / self.reference_pressure_pa).powf(self.alpha)
            * (speed_rad_s.abs() / self.reference_speed_rad_s).powf(self.beta)
            / (self.reference_life_h * SECONDS_PER_HOUR)
    }

    /// Wear life at a constant operating point, h (`+inf` when there is no wear).
    pub fn life_h(&self, dp_pa: f64, speed_rad_s: f64) -> f64 {
        let r = self.damage_rate_per_s(dp_pa, speed_rad_s);
        if r == 0.0 {
            f64::INFINITY
        } else {
            1.0 / (r * SECONDS_PER_HOUR)
        }
    }
}

fn check_pump_inputs(
    dp_pa: &[f64],
    speed_rad_s: &[f64],
    dt_s: f64,
    p: &PumpWearLife,
) -> Result<(), LifeError> {
    p.validate()?;
    check_positive("dt_s", dt_s)?;
    check_pair("dp_pa", dp_pa, "speed_rad_s", speed_rad_s)
}

/// Pump wear damage, time-domain variant of MODEL.md Eq. 18 (the default):
/// `D = integral dt / L_h(dp(t), S(t))`, by the trapezoidal rule over the `len - 1` sample
/// intervals (history duration `(len - 1) dt_s`), `L_h` from [`PumpWearLife`]. Samples with
/// `dp <= 0` contribute no wear. A single sample has zero duration and gives 0.
pub fn pump_wear_damage_time_domain(
    dp_pa: &[f64],
    speed_rad_s: &[f64],
    dt_s: f64,
    p: &PumpWearLife,
) -> Result<f64, LifeError> {
    check_pump_inputs(dp_pa, speed_rad_s, dt_s, p)?;
    let rates: Vec<f64> = dp_pa
        .iter()
        .zip(speed_rad_s)
        .map(|(&dp, &s)| p.damage_rate_per_s(dp, s))
        .collect();
    Ok(rates.windows(2).map(|w| 0.5 * (w[0] + w[1]) * dt_s).sum())
}

/// Exposure time of one counted cycle, s: `2 count (i_end - i_start) dt_s`.
///
/// `(i_end - i_start) dt` is the time between the cycle's two reversals, i.e. half a load
/// period; a full cycle (count 1) is therefore charged one whole period and a half cycle
/// (count 0.5) its own duration. For histories without nested cycles (constant, a pure
/// sine) the exposures sum to the history duration; a cycle nested inside a larger half
/// cycle is charged again inside the larger one, so in general the sum exceeds the
/// duration (conservative).
pub fn cycle_exposure_s(cycle: &Cycle, dt_s: f64) -> f64 {
    2.0 * cycle.count * cycle.i_end.abs_diff(cycle.i_start) as f64 * dt_s
}

/// Pump wear damage over rainflow cycles of the pressure, MODEL.md Eq. 18
/// `D = sum_i n_i / N_i`.
///
/// Each cycle `i` of the rainflow count of `dp_pa` (ASTM E1049-85, residue per `policy`)
/// is charged at its mean pressure `dp_mean,i` and its mean speed `S_i` (mean of `|S|` over
/// the samples `[i_start, i_end]`) for its exposure time `t_i` ([`cycle_exposure_s`]):
/// `n_i / N_i = t_i / (3600 L_h(dp_mean,i, S_i))`. This is Eq. 18 with the cycles-to-failure
/// `N_i = 3600 L_h / t_i`, i.e. the constant `p` expressed through the reference life and
/// each cycle's period. Cycles with `dp_mean <= 0` give no wear.
///
/// Because only the *mean* pressure of a cycle enters, a pressure oscillation adds no wear
/// beyond its mean level, whereas the time-domain variant (convex in `dp` for alpha > 1)
/// does; see the tests for the ratio on a sinusoidal history.
pub fn pump_wear_damage_rainflow(
    dp_pa: &[f64],
    speed_rad_s: &[f64],
    dt_s: f64,
    p: &PumpWearLife,
    policy: ResiduePolicy,
) -> Result<f64, LifeError> {
    check_pump_inputs(dp_pa, speed_rad_s, dt_s, p)?;
    let cycles = count("dp_pa", dp_pa, policy)?;
    // prefix sums of |S| for O(1) mean speed per cycle
    let mut prefix = Vec::with_capacity(speed_rad_s.len() + 1);
    prefix.push(0.0);
    let mut acc = 0.0;
    for s in speed_rad_s {
        acc += s.abs();
        prefix.push(acc);
    }
    let mut damage = 0.0;
    for c in &cycles {
        let (a, b) = (c.i_start.min(c.i_end), c.i_start.max(c.i_end));
        let (Some(hi), Some(lo)) = (prefix.get(b + 1), prefix.get(a)) else {
            continue; // indices come from the same series; unreachable
        };
        let mean_speed = (hi - lo) / (b + 1 - a) as f64;
        damage += cycle_exposure_s(c, dt_s) * p.damage_rate_per_s(c.mean, mean_speed);
    }
    Ok(damage)
}

// ---------------------------------------------------------------- reliability (Eq. 19)

/// Weibull reliability parameters of MODEL.md Eq. 19; defaults from `[life]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WeibullReliability {
    /// Reliability at t = L10, - (0.90, seed).
    pub r_ref: f64,
    /// Weibull slope beta_w, - (1.5 for rolling-contact items \[estimate\]).
    pub slope: f64,
    /// Specified evaluation time, h (50 000 h, seed).
    pub eval_time_h: f64,
}

impl Default for WeibullReliability {
    fn default() -> Self {
        Self {
            r_ref: 0.90,
            slope: 1.5,
            eval_time_h: 50_000.0,
        }
    }
}

impl WeibullReliability {
    /// Reliability at `eval_time_h` of an item with life `l10_h` (Eq. 19).
    pub fn at_eval_time(&self, l10_h: f64) -> f64 {
        weibull_reliability(self.eval_time_h, l10_h, self.r_ref, self.slope)
    }
}

/// Two-parameter Weibull reliability anchored at L10, MODEL.md Eq. 19:
/// `R(t) = R_ref^((t / L10)^beta_w) = exp(ln R_ref (t / L10)^beta_w)`.
///
/// Returns exactly `r_ref` at `t_h == l10_h`, 1 at `t_h == 0` or `l10_h == +inf`, 0 for
/// `l10_h == 0 < t_h`. NaN for invalid arguments (NaN, negative times, `r_ref` outside
/// (0, 1), non-positive slope).
pub fn weibull_reliability(t_h: f64, l10_h: f64, r_ref: f64, slope: f64) -> f64 {
    let valid = t_h >= 0.0
        && t_h.is_finite()
        && l10_h >= 0.0
        && r_ref > 0.0
        && r_ref < 1.0
        && slope > 0.0
        && slope.is_finite();
    if !valid {
        return f64::NAN;
    }
    if t_h == 0.0 {
        return 1.0;
    }
    if l10_h == 0.0 {
        return 0.0;
    }
    let x = (t_h / l10_h).powf(slope);
    if x == 1.0 {
        return r_ref;
    }
    r_ref.powf(x)
}

/// Life factor for a reliability other than `r_ref`, the inverse of Eq. 19:
/// `L_R / L10 = (ln R / ln R_ref)^(1 / beta_w)` (the ISO/HIWIN reliability factor).
/// 1 exactly at `r == r_ref`, 0 at `r == 1`. NaN for arguments outside
/// `0 < r <= 1`, `0 < r_ref < 1`, `slope > 0`.
pub fn reliability_life_factor(r: f64, r_ref: f64, slope: f64) -> f64 {
    if !(r > 0.0 && r <= 1.0 && r_ref > 0.0 && r_ref < 1.0 && slope > 0.0 && slope.is_finite()) {
        return f64::NAN;
    }
    if r == r_ref {
        return 1.0;
    }
    (r.ln() / r_ref.ln()).powf(1.0 / slope)
}

/// EVDP life, MODEL.md 3.7: the smaller of the ball-screw and the pump life \[seed\], h.
pub fn evdp_life_h(ball_screw_life_h: f64, pump_life_h: f64) -> f64 {
    ball_screw_life_h.min(pump_life_h)
}

/// Series-system reliability `prod R_i` (the stricter alternative of MODEL.md 3.7).
pub fn series_reliability(items: &[f64]) -> f64 {
    items.iter().product()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rel_close(a: f64, b: f64, rtol: f64) -> bool {
        (a - b).abs() <= rtol * a.abs().max(b.abs())
    }

    #[test]
    fn defaults_match_life_table() {
        // [life] of reference-components.toml
        let bs = BallScrewLife::default();
        assert_eq!(
            bs.sn,
            SnLine::Iso3408 {
                exponent: 3.0,
                reference_revolutions: 1.0e6
            }
        );
        assert_eq!(bs.goodman_limit_n, bs.c0a_n);
        assert_eq!((bs.ca_n, bs.c0a_n, bs.lead_m), (5500.0, 12000.0, 0.005));
        let pw = PumpWearLife::default();
        assert!((pw.alpha - 3.333).abs() < 1e-3);
        assert_eq!(pw.beta, 1.0);
        assert_eq!(pw.reference_life_h, 5000.0);
        assert_eq!(pw.reference_pressure_pa, 28.0e6);
        assert!(
            (pw.reference_speed_rad_s * 60.0 / (2.0 * std::f64::consts::PI) - 7000.0).abs() < 1e-9
        );
        let w = WeibullReliability::default();
        assert_eq!((w.r_ref, w.slope, w.eval_time_h), (0.9, 1.5, 50_000.0));
        bs.validate().unwrap();
        pw.validate().unwrap();
    }

    #[test]
    fn params_from_toml() {
        let bs: BallScrewLife = toml::from_str(
            "ca_n = 5460.0\ngoodman_limit_n = 1e4\n[sn]\nkind = \"two-point\"\nn_min_cycles = 1000.0\n",
        )
        .unwrap();
        assert_eq!(bs.ca_n, 5460.0);
        assert_eq!(bs.c0a_n, 12000.0);
        assert_eq!(
            bs.sn,
            SnLine::TwoPoint {
                n_min_cycles: 1000.0
            }
        );
        let pw: PumpWearLife = toml::from_str("alpha = 3.0").unwrap();
        assert_eq!(pw.alpha, 3.0);
        assert_eq!(pw.reference_life_h, 5000.0);
        assert!(toml::from_str::<PumpWearLife>("alpah = 3.0").is_err());
    }

    /// HIWIN table 3.17 reliability factors ([ballscrew_family] reliability_factor).
    const HIWIN: [(f64, f64); 6] = [
        (0.90, 1.00),
        (0.95, 0.63),
        (0.96, 0.53),
        (0.97, 0.44),
        (0.98, 0.33),
        (0.99, 0.21),
    ];

    #[test]
    fn hiwin_reliability_factors() {
        let mut worst: (f64, f64) = (0.0, 0.0);
        for (r, table) in HIWIN {
            let f = reliability_life_factor(r, 0.9, 1.5);
            let err = (f - table).abs();
            if err > worst.1 {
                worst = (r, err);
            }
        }
        // Measured: worst deviation 0.0112 at R = 95 % (0.6188 vs 0.63); all other rows
        // within 0.0029. MODEL.md's +-0.01 holds except at 95 %, so the table is met to
        // +-0.012. (ISO 281's older a1 = 0.62 at 95 % is the same Weibull-1.5 value rounded.)
        assert_eq!(worst.0, 0.95);
        assert!(worst.1 > 0.011 && worst.1 < 0.012, "worst {worst:?}");
        for (r, table) in HIWIN {
            if r != 0.95 {
                assert!((reliability_life_factor(r, 0.9, 1.5) - table).abs() < 0.003);
            }
        }
        assert_eq!(reliability_life_factor(0.9, 0.9, 1.5), 1.0);
        assert_eq!(reliability_life_factor(1.0, 0.9, 1.5), 0.0);
        assert!(reliability_life_factor(0.0, 0.9, 1.5).is_nan());
        assert!(reliability_life_factor(0.95, 1.0, 1.5).is_nan());
        assert!(reliability_life_factor(f64::NAN, 0.9, 1.5).is_nan());
    }

    #[test]
    fn weibull_anchor_and_inverse() {
        for l10 in [1.0, 123.4, 5000.0, 5.0e4, 1.0e7] {
            assert_eq!(weibull_reliability(l10, l10, 0.9, 1.5), 0.9);
            assert_eq!(weibull_reliability(0.0, l10, 0.9, 1.5), 1.0);
            // inverse relation: R(factor(R) * L10) == R
            for r in [0.5, 0.9, 0.95, 0.99, 0.999] {
                let t = reliability_life_factor(r, 0.9, 1.5) * l10;
                assert!((weibull_reliability(t, l10, 0.9, 1.5) - r).abs() < 1e-12);
            }
            assert!(
                weibull_reliability(2.0 * l10, l10, 0.9, 1.5)
                    < weibull_reliability(l10, l10, 0.9, 1.5)
            );
        }
        // closed form: exp(ln 0.9 * 2^1.5)
        let r = weibull_reliability(100.0, 50.0, 0.9, 1.5);
        assert!((r - (0.9f64.ln() * 2f64.powf(1.5)).exp()).abs() < 1e-15);
        assert_eq!(weibull_reliability(1.0, f64::INFINITY, 0.9, 1.5), 1.0);
        assert_eq!(weibull_reliability(1.0, 0.0, 0.9, 1.5), 0.0);
        assert!(weibull_reliability(f64::NAN, 1.0, 0.9, 1.5).is_nan());
        assert!(weibull_reliability(1.0, 1.0, 1.2, 1.5).is_nan());
        assert!(weibull_reliability(-1.0, 1.0, 0.9, 1.5).is_nan());
        let w = WeibullReliability::default();
        assert_eq!(w.at_eval_time(50_000.0), 0.9);
        assert_eq!(series_reliability(&[0.9, 0.5]), 0.45);
        assert_eq!(evdp_life_h(1.0e4, f64::INFINITY), 1.0e4);
    }

    /// `periods` of a cosine sampled `m` points per period (m even), starting and ending at
    /// a peak: force `f_mean + f_amp cos`, nut `x_amp cos` (in phase).
    fn sine_history(
        f_mean: f64,
        f_amp: f64,
        x_amp: f64,
        periods: usize,
        m: usize,
    ) -> (Vec<f64>, Vec<f64>) {
        let n = periods * m + 1;
        let th = |k: usize| 2.0 * std::f64::consts::PI * (k % m) as f64 / m as f64;
        let f = (0..n).map(|k| f_mean + f_amp * th(k).cos()).collect();
        let x = (0..n).map(|k| x_amp * th(k).cos()).collect();
        (f, x)
    }

    #[test]
    fn ball_screw_closed_form_iso() {
        let p = BallScrewLife::default();
        let (f_mean, f_amp, x_amp, periods) = (1500.0, 2000.0, 0.004, 20);
        let (f, x) = sine_history(f_mean, f_amp, x_amp, periods, 200);
        let d = ball_screw_damage(&f, &x, &p, ResiduePolicy::HalfCycles).unwrap();
        // By hand: per period the nut rolls 4 x_amp / lead revolutions at
        // F_eq = F_amp / (1 - F_mean / C0a); ISO line k = 3, N_ref = 1e6 rev.
        let f_eq = f_amp / (1.0 - f_mean / 12000.0);
        let per_period = 4.0 * x_amp / 0.005 * (f_eq / 5500.0).powi(3) / 1.0e6;
        assert!(
            rel_close(d, periods as f64 * per_period, 1e-9),
            "{d} vs {}",
            periods as f64 * per_period
        );
        // numbers: F_eq = 2285.714 N, 3.2 rev/period, d = 20 * 3.2 * 0.071775 / 1e6
        assert!(rel_close(d, 4.5936e-6, 1e-4), "{d}");
        // life for a 1 s period: 1 s / (d / 20) in hours
        let life = ball_screw_life_h(d / periods as f64, 1.0);
        assert!(rel_close(life, 1.0 / per_period / 3600.0, 1e-9));
        // Goodman uses |mean|: the mirrored history gives the same damage
        let fneg: Vec<f64> = f.iter().map(|v| -v).collect();
        let dn = ball_screw_damage(&fneg, &x, &p, ResiduePolicy::HalfCycles).unwrap();
        assert!(rel_close(d, dn, 1e-12));
        // no Goodman correction
        let p_inf = BallScrewLife {
            goodman_limit_n: f64::INFINITY,
            ..p
        };
        let d_inf = ball_screw_damage(&f, &x, &p_inf, ResiduePolicy::HalfCycles).unwrap();
        let expect = periods as f64 * 4.0 * x_amp / 0.005 * (f_amp / 5500.0).powi(3) / 1.0e6;
        assert!(rel_close(d_inf, expect, 1e-9));
        // by-cycle terms sum to the total
        let terms = ball_screw_damage_by_cycle(&f, &x, &p, ResiduePolicy::HalfCycles).unwrap();
        let s: f64 = terms.iter().map(|t| t.1).sum();
        assert_eq!(s, d);
    }

    #[test]
    fn ball_screw_closed_form_two_point() {
        let p = BallScrewLife {
            sn: SnLine::TwoPoint {
                n_min_cycles: 1.0e3,
            },
            ..BallScrewLife::default()
        };
        let (f, x) = sine_history(0.0, 3000.0, 0.001, 10, 100);
        let d = ball_screw_damage(&f, &x, &p, ResiduePolicy::HalfCycles).unwrap();
        let k = (1.0e6f64 / 1.0e3).ln() / (12000.0f64 / 5500.0).ln();
        assert!(rel_close(
            k,
            SnLine::two_point_exponent(5500.0, 12000.0, 1.0e3),
            1e-15
        ));
        assert!((k - 8.85).abs() < 0.01, "k = {k}");
        // 10 load cycles at F_eq = 3000 N; N = 1e6 (3000/5500)^-k
        let expect = 10.0 / (1.0e6 * (3000.0f64 / 5500.0).powf(-k));
        assert!(rel_close(d, expect, 1e-9), "{d} vs {expect}");
        // the line passes through (C0a, N_min): one cycle of amplitude C0a (no Goodman) = 1e-3
        let p2 = BallScrewLife {
            goodman_limit_n: f64::INFINITY,
            ..p
        };
        let one = [12000.0, -12000.0, 12000.0];
        let d1 = ball_screw_damage(&one, &[0.0; 3], &p2, ResiduePolicy::HalfCycles).unwrap();
        assert!(rel_close(d1, 1.0e-3, 1e-12), "{d1}");
        // C0a <= Ca is rejected for the two-point line
        let bad = BallScrewLife { c0a_n: 5000.0, ..p };
        assert!(matches!(
            bad.validate(),
            Err(LifeError::InvalidParameter { name: "c0a_n", .. })
        ));
    }

    #[test]
    fn ball_screw_residue_policy_and_constant_load() {
        let p = BallScrewLife::default();
        // one half cycle 0 -> 2000 N over 10 mm: n_rev = 2 * 0.5 * 0.01 / 0.005 = 2
        let f = [0.0, 1000.0, 2000.0];
        let x = [0.0, 0.005, 0.01];
        let f_eq = 1000.0 / (1.0 - 1000.0 / 12000.0);
        let one_rev = (f_eq / 5500.0f64).powi(3) / 1.0e6;
        let d = ball_screw_damage(&f, &x, &p, ResiduePolicy::HalfCycles).unwrap();
        assert!(rel_close(d, 2.0 * one_rev, 1e-12));
        let d = ball_screw_damage(&f, &x, &p, ResiduePolicy::FullCycles).unwrap();
        assert!(rel_close(d, 4.0 * one_rev, 1e-12));
        assert_eq!(
            ball_screw_damage(&f, &x, &p, ResiduePolicy::Discard).unwrap(),
            0.0
        );
        // constant load moved over a stroke: no cycle, no Eq. 17 damage
        let d = ball_screw_damage(
            &[3000.0; 5],
            &[0.0, 0.01, 0.02, 0.03, 0.04],
            &p,
            ResiduePolicy::HalfCycles,
        )
        .unwrap();
        assert_eq!(d, 0.0);
        assert_eq!(ball_screw_life_h(0.0, 10.0), f64::INFINITY);
        assert!(ball_screw_life_h(-1.0, 10.0).is_nan());
        assert!(ball_screw_life_h(1.0, 0.0).is_nan());
    }

    #[test]
    fn ball_screw_goodman_limit_error() {
        let p = BallScrewLife::default();
        let f = [11000.0, 14000.0, 11000.0];
        match ball_screw_damage(&f, &[0.0; 3], &p, ResiduePolicy::HalfCycles) {
            Err(e @ LifeError::GoodmanLimitExceeded { .. }) => {
                assert!(e.to_string().contains("12000"), "{e}");
            }
            other => panic!("unexpected {other:?}"),
        }
    }

    #[test]
    fn cubic_mean_constant_load() {
        // constant F over a stroke at constant speed: L10 = (Ca/F)^3 1e6 rev
        let (ca, lead, force, dt) = (5500.0, 0.005, 2500.0, 1.0e-3);
        let n = 1001;
        let v = 0.05; // m/s
        let x: Vec<f64> = (0..n).map(|k| v * dt * k as f64).collect();
        let f = vec![force; n];
        let l_h = ball_screw_life_cubic_mean_h(&f, &x, dt, ca, lead);
        let rev_per_s = v / lead;
        let l10_rev = l_h * 3600.0 * rev_per_s;
        let expect = (ca / force).powi(3) * 1.0e6;
        assert!(rel_close(l10_rev, expect, 1e-9), "{l10_rev} vs {expect}");
        // sign of the load does not matter; direction of travel does not matter
        let fneg: Vec<f64> = f.iter().map(|v| -v).collect();
        let xrev: Vec<f64> = x.iter().rev().cloned().collect();
        assert!(rel_close(
            ball_screw_life_cubic_mean_h(&fneg, &xrev, dt, ca, lead),
            l_h,
            1e-12
        ));
        // no travel: infinite life
        assert_eq!(
            ball_screw_life_cubic_mean_h(&f, &vec![0.1; n], dt, ca, lead),
            f64::INFINITY
        );
        // invalid input: NaN, and the checked form names it
        assert!(ball_screw_life_cubic_mean_h(&f, &x[..10], dt, ca, lead).is_nan());
        assert!(matches!(
            try_ball_screw_life_cubic_mean_h(&f, &x, -1.0, ca, lead),
            Err(LifeError::InvalidParameter { name: "dt_s", .. })
        ));
    }

    #[test]
    fn eq17_versus_cubic_mean_on_sine() {
        // In-phase cosine force (zero mean) and nut travel. Eq. 17 charges every revolution of
        // a half cycle with the peak amplitude: per period 4 A/l rev at F_a. ISO weights each
        // revolution with its instantaneous |F|^3: integral |cos|^3 |sin| over a period = 1,
        // i.e. A/l rev at F_a. Eq. 17 damage is therefore 4x the ISO damage here.
        let (ca, lead, fa, xa, periods, m) = (5500.0, 0.005, 2000.0, 0.004, 10, 2000);
        let (f, x) = sine_history(0.0, fa, xa, periods, m);
        let p = BallScrewLife {
            goodman_limit_n: f64::INFINITY,
            ..BallScrewLife::default()
        };
        let dt = 1.0e-4;
        let duration = dt * (f.len() - 1) as f64;
        let d17 = ball_screw_damage(&f, &x, &p, ResiduePolicy::HalfCycles).unwrap();
        let l17 = ball_screw_life_h(d17, duration);
        let liso = ball_screw_life_cubic_mean_h(&f, &x, dt, ca, lead);
        assert!(rel_close(liso / l17, 4.0, 1e-4), "ratio {}", liso / l17);
    }

    #[test]
    fn ball_screw_input_errors() {
        let p = BallScrewLife::default();
        assert!(matches!(
            ball_screw_damage(&[], &[], &p, ResiduePolicy::HalfCycles),
            Err(LifeError::Empty { name: "force_n" })
        ));
        assert!(matches!(
            ball_screw_damage(&[1.0, 2.0], &[0.0], &p, ResiduePolicy::HalfCycles),
            Err(LifeError::LengthMismatch {
                a_len: 2,
                b_len: 1,
                ..
            })
        ));
        match ball_screw_damage(&[1.0, 2.0], &[0.0, f64::NAN], &p, ResiduePolicy::HalfCycles) {
            Err(
                e @ LifeError::NonFinite {
                    name: "nut_position_m",
                    index: 1,
                    ..
                },
            ) => {
                assert!(e.to_string().contains("nut_position_m[1]"), "{e}");
            }
            other => panic!("unexpected {other:?}"),
        }
        let bad = BallScrewLife { lead_m: 0.0, ..p };
        assert!(matches!(
            ball_screw_damage(&[1.0, 2.0], &[0.0, 1.0], &bad, ResiduePolicy::HalfCycles),
            Err(LifeError::InvalidParameter { name: "lead_m", .. })
        ));
    }

    const RAD_S_7000RPM: f64 = 7000.0 * 2.0 * std::f64::consts::PI / 60.0;

    #[test]
    fn pump_constant_nominal() {
        let p = PumpWearLife::default();
        let dt = 0.01;
        let n = 36_001; // T = 360 s
        let t = dt * (n - 1) as f64;
        let dp = vec![28.0e6; n];
        let s = vec![RAD_S_7000RPM; n];
        let expect = t / (5000.0 * 3600.0);
        let d_td = pump_wear_damage_time_domain(&dp, &s, dt, &p).unwrap();
        let d_rf = pump_wear_damage_rainflow(&dp, &s, dt, &p, ResiduePolicy::HalfCycles).unwrap();
        assert!(rel_close(d_td, expect, 1e-9), "{d_td} vs {expect}");
        assert!(rel_close(d_rf, expect, 1e-9), "{d_rf} vs {expect}");
        assert!(rel_close(life_from_damage_h(d_td, t), 5000.0, 1e-9));
        // scaling laws: 2x pressure -> 2^(10/3) damage, half speed -> half damage
        let dp2 = vec![56.0e6; n];
        let d2 = pump_wear_damage_time_domain(&dp2, &s, dt, &p).unwrap();
        assert!(rel_close(d2 / d_td, 2f64.powf(10.0 / 3.0), 1e-12));
        let s_half = vec![0.5 * RAD_S_7000RPM; n];
        let dh = pump_wear_damage_time_domain(&dp, &s_half, dt, &p).unwrap();
        assert!(rel_close(dh / d_td, 0.5, 1e-12));
        // negative speed wears like positive, zero/negative dp does not wear
        let s_neg = vec![-RAD_S_7000RPM; n];
        let dneg = pump_wear_damage_time_domain(&dp, &s_neg, dt, &p).unwrap();
        assert!(rel_close(dneg, d_td, 1e-15));
        let dz = pump_wear_damage_time_domain(&vec![-1.0e6; n], &s, dt, &p).unwrap();
        assert_eq!(dz, 0.0);
        let dz = pump_wear_damage_rainflow(&vec![0.0; n], &s, dt, &p, ResiduePolicy::HalfCycles)
            .unwrap();
        assert_eq!(dz, 0.0);
        assert_eq!(p.life_h(0.0, RAD_S_7000RPM), f64::INFINITY);
        assert!(rel_close(p.life_h(28.0e6, RAD_S_7000RPM), 5000.0, 1e-12));
        // single sample: zero duration
        assert_eq!(
            pump_wear_damage_time_domain(&[28e6], &[700.0], dt, &p).unwrap(),
            0.0
        );
    }

    /// E[(1 + e cos th)^a] over a period, by the binomial series (independent of the
    /// trapezoidal integration under test): sum_k C(a, 2k) e^(2k) (2k)! / (4^k (k!)^2).
    fn mean_power_of_cosine(e: f64, a: f64) -> f64 {
        let mut sum = 1.0;
        let mut binom = 1.0; // C(a, j)
        let mut central = 1.0; // (2k)! / (4^k (k!)^2)
        for j in 1..200 {
            binom *= (a - (j - 1) as f64) / j as f64;
            if j % 2 == 0 {
                let k = (j / 2) as f64;
                central *= (2.0 * k - 1.0) / (2.0 * k);
                sum += binom * e.powi(j) * central;
            }
        }
        sum
    }

    #[test]
    fn pump_cyclic_history_rainflow_vs_time_domain() {
        let p = PumpWearLife::default();
        let (p0, eps, m, periods, dt) = (14.0e6, 0.3, 400usize, 50usize, 1.0e-3);
        let n = m * periods + 1;
        let th = |k: usize| 2.0 * std::f64::consts::PI * (k % m) as f64 / m as f64;
        let dp: Vec<f64> = (0..n).map(|k| p0 * (1.0 + eps * th(k).cos())).collect();
        let s = vec![RAD_S_7000RPM; n];
        let t = dt * (n - 1) as f64;
        let at_mean = t * p.damage_rate_per_s(p0, RAD_S_7000RPM);
        let d_rf = pump_wear_damage_rainflow(&dp, &s, dt, &p, ResiduePolicy::HalfCycles).unwrap();
        let d_td = pump_wear_damage_time_domain(&dp, &s, dt, &p).unwrap();
        // Rainflow: every cycle has mean p0 and the exposures add up to T.
        let cycles = count_cycles(&dp, ResiduePolicy::HalfCycles).unwrap();
        let exposure: f64 = cycles.iter().map(|c| cycle_exposure_s(c, dt)).sum();
        assert!(rel_close(exposure, t, 1e-12), "{exposure} vs {t}");
        assert!(rel_close(d_rf, at_mean, 1e-9), "{d_rf} vs {at_mean}");
        // Time domain: the mean of (dp/p0)^alpha over a period.
        let factor = mean_power_of_cosine(eps, 10.0 / 3.0);
        // 1 + C(a,2) e^2/2 + 3 C(a,4) e^4/8 + ... = 1.1754 for e = 0.3, a = 10/3
        assert!((factor - 1.17544).abs() < 1e-4, "factor {factor}");
        assert!(
            rel_close(d_td, at_mean * factor, 1e-6),
            "{d_td} vs {}",
            at_mean * factor
        );
        // FullCycles charges the residue half cycles twice
        let d_full = pump_wear_damage_rainflow(&dp, &s, dt, &p, ResiduePolicy::FullCycles).unwrap();
        assert!(d_full >= d_rf);
    }

    #[test]
    fn pump_input_errors() {
        let p = PumpWearLife::default();
        assert!(matches!(
            pump_wear_damage_time_domain(&[], &[], 0.1, &p),
            Err(LifeError::Empty { name: "dp_pa" })
        ));
        assert!(matches!(
            pump_wear_damage_time_domain(&[1.0, 2.0], &[1.0], 0.1, &p),
            Err(LifeError::LengthMismatch {
                a_name: "dp_pa",
                a_len: 2,
                b_name: "speed_rad_s",
                b_len: 1
            })
        ));
        assert!(matches!(
            pump_wear_damage_rainflow(
                &[1.0, f64::NAN],
                &[1.0, 1.0],
                0.1,
                &p,
                ResiduePolicy::HalfCycles
            ),
            Err(LifeError::NonFinite {
                name: "dp_pa",
                index: 1,
                ..
            })
        ));
        assert!(matches!(
            pump_wear_damage_rainflow(
                &[1.0, 2.0],
                &[1.0, f64::INFINITY],
                0.1,
                &p,
                ResiduePolicy::HalfCycles
            ),
            Err(LifeError::NonFinite {
                name: "speed_rad_s",
                index: 1,
                ..
            })
        ));
        assert!(matches!(
            pump_wear_damage_time_domain(&[1.0], &[1.0], f64::NAN, &p),
            Err(LifeError::InvalidParameter { name: "dt_s", .. })
        ));
        let bad = PumpWearLife {
            reference_life_h: -1.0,
            ..p
        };
        assert!(matches!(
            pump_wear_damage_time_domain(&[1.0], &[1.0], 0.1, &bad),
            Err(LifeError::InvalidParameter {
                name: "reference_life_h",
                ..
            })
        ));
    }

    #[test]
    fn min_max_tree_matches_naive() {
        let s: Vec<f64> = (0..37).map(|k| ((k * 7919) % 101) as f64 - 50.0).collect();
        let t = MinMaxTree::new(&s);
        for lo in 0..s.len() {
            for hi in lo..s.len() {
                let w = &s[lo..=hi];
                let mx = w.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
                let mn = w.iter().cloned().fold(f64::INFINITY, f64::min);
                assert_eq!(t.span(lo, hi), mx - mn);
            }
        }
        assert_eq!(MinMaxTree::new(&[3.0]).span(0, 0), 0.0);
    }
}
