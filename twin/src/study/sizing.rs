//! Motor re-sizing for the gear-ratio sensitivity (see the module documentation of
//! [`crate::study`]).

use super::StudyError;
use crate::model::Evdp;
use crate::params::{estimate, Config, ModelParams, ParamError};
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// What the re-sized motor keeps equal to the baseline (see the module documentation).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum SizingCriterion {
    /// Equal peak actuator moment at the swashplate, N m.
    #[default]
    Moment,
    /// Equal peak swash angular acceleration at the nominal load moment, rad/s^2.
    Acceleration,
    /// No re-sizing: the motor is kept.
    None,
}

impl SizingCriterion {
    /// Unit of the criterion's value.
    pub fn unit(self) -> &'static str {
        match self {
            Self::Moment => "N m",
            Self::Acceleration => "rad/s^2",
            Self::None => "-",
        }
    }
    /// One-line statement of the criterion (for reports).
    pub fn statement(self) -> &'static str {
        match self {
            Self::Moment => "equal peak actuator moment at the swashplate, M_pk = eta_g eta_s (Kt I_max - T_0) / k0 with k0 = lead/(2 pi i L_arm) (load-holding capacity and current-saturation margin against the swash load moment kept equal)",
            Self::Acceleration => "equal peak swash angular acceleration at the nominal load, a_pk = (M_pk - |M_load|) k0^2 / J_tot, M_load at alpha_max/2, p_nom, omega_nom; of the two motors meeting it, the one on the baseline's side of the acceleration-maximising motor (the smallest if the baseline is below it, the largest if above), so that the sizing is continuous in the ratio and gives the baseline motor at the baseline ratio (when unreachable: the acceleration-maximising motor, flagged met = false)",
            Self::None => "no re-sizing (motor kept)",
        }
    }
}

/// Actuation capability of a parameter set, evaluated at rest at swash angle 0.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Capability {
    /// Kt x drive current limit, N m (motor shaft).
    pub torque_peak_nm: f64,
    /// Rotor friction torque T_0, N m.
    pub friction_nm: f64,
    pub gear_efficiency: f64,
    pub screw_efficiency: f64,
    /// Swash rad per motor rad at alpha = 0.
    pub k0: f64,
    /// Motor-side inertia of the plant (J_m + J_g + J_s/i^2 + (m_nut + m_bar) k_lin^2 + J_sw k0^2), kg m^2.
    pub inertia_total_kgm2: f64,
    /// Peak actuator moment at the swashplate, N m.
    pub moment_peak_nm: f64,
    /// Magnitude of the load moment used for the acceleration, N m.
    pub load_moment_nm: f64,
    /// Peak swash angular acceleration against that load, rad/s^2.
    pub accel_peak_rad_s2: f64,
}

impl Capability {
    /// Value of a criterion.
    pub fn value(&self, c: SizingCriterion) -> f64 {
        match c {
            SizingCriterion::Moment => self.moment_peak_nm,
            SizingCriterion::Acceleration => self.accel_peak_rad_s2,
            SizingCriterion::None => f64::NAN,
        }
    }
}

/// Capability of a parameter set against a load moment of magnitude `load_moment_nm`.
pub fn capability(mp: &ModelParams, load_moment_nm: f64) -> Result<Capability, ParamError> {
    let g = |n: &str| mp.get(n);
    let kt = g("motor.kt")?;
    let i_lim = g("controller.current_limit_a")?;
    let t0 = g("motor.friction_torque_nm")?;
    let eta_g = g("gear.max_efficiency")?;
    let eta_s = g("screw.max_efficiency")?;
    let i_g = g("gear.ratio")?;
    let lead = g("screw.lead_m")?;
    let l_arm = g("swash.lever_arm_m")?;
    let k_lin = lead / (2.0 * PI * i_g);
    let k0 = k_lin / l_arm;
    let j = g("motor.inertia_kgm2")?
        + g("gear.inertia_input_kgm2")?
        + g("screw.shaft_inertia_kgm2")? / (i_g * i_g)
        + (g("screw.nut_mass_kg")? + g("swash.bar_mass_kg")?) * k_lin * k_lin
        + g("swash.inertia_kgm2")? * k0 * k0;
    let torque_peak = kt * i_lim;
    let m_pk = eta_g * eta_s * (torque_peak - t0).max(0.0) / k0;
    let m_load = load_moment_nm.abs();
    Ok(Capability {
        torque_peak_nm: torque_peak,
        friction_nm: t0,
        gear_efficiency: eta_g,
        screw_efficiency: eta_s,
        k0,
        inertia_total_kgm2: j,
        moment_peak_nm: m_pk,
        load_moment_nm: m_load,
        accel_peak_rad_s2: (m_pk - m_load) * k0 * k0 / j,
    })
}

/// Magnitude of the revolution-averaged swashplate load moment at the nominal operating point
/// (alpha = alpha_max / 2, p_a - p_b = p_nom, omega_p = omega_nom), N m. Depends on the pump
/// only, not on the motor or gear.
pub fn nominal_load_moment_nm(mp: &ModelParams) -> Result<f64, StudyError> {
    let m = Evdp::new(mp)?;
    let alpha = 0.5 * mp.get("pump.swash_angle_max_rad")?;
    let p = mp.get("pump.pressure_nominal_pa")?;
    let w = mp.get("pump.speed_nominal_rad_s")?;
    Ok(m.load_moment_averaged(alpha, p, 0.0, w).abs())
}

/// Result of a 1-D search for the smallest `x` where `f(x) >= 0`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LowestCrossing {
    /// The returned abscissa.
    pub x: f64,
    /// f at `x`.
    pub f: f64,
    /// True when `f(x) >= 0` was found (else `x` maximises f over the search).
    pub met: bool,
    pub evaluations: u32,
}

/// `grid` log-spaced points from `lo` to `hi` (both included).
fn log_grid(lo: f64, hi: f64, grid: usize) -> Vec<f64> {
    let (llo, lhi) = (lo.ln(), hi.ln());
    (0..grid)
        .map(|k| (llo + (lhi - llo) * k as f64 / (grid - 1) as f64).exp())
        .collect()
}

/// Golden-section refinement (in log x, to a bracket width `rtol`) of the maximum of `eval`
/// between the grid neighbours of `xs[best.2]`, the best grid point `(x, f, index)`. Returns the
/// best point seen.
fn refine_log_max<E>(
    eval: &mut impl FnMut(f64) -> Result<f64, E>,
    xs: &[f64],
    best: GridPoint,
    rtol: f64,
) -> Result<(f64, f64), E> {
    let k = best.2;
    let (mut a, mut b) = (
        xs[k.saturating_sub(1)].ln(),
        xs[(k + 1).min(xs.len() - 1)].ln(),
    );
    let gr = (5f64.sqrt() - 1.0) / 2.0;
    let mut c = b - gr * (b - a);
    let mut d = a + gr * (b - a);
    let mut fc = eval(c.exp())?;
    let mut fd = eval(d.exp())?;
    let mut bx = (best.0, best.1);
    for _ in 0..200 {
        if (b - a).abs() < rtol {
            break;
        }
        if fc > fd {
            b = d;
            d = c;
            fd = fc;
            c = b - gr * (b - a);
            fc = eval(c.exp())?;
        } else {
            a = c;
            c = d;
            fc = fd;
            d = a + gr * (b - a);
            fd = eval(d.exp())?;
        }
    }
    for (x, v) in [(c.exp(), fc), (d.exp(), fd)] {
        if v > bx.1 {
            bx = (x, v);
        }
    }
    Ok(bx)
}

/// Bisect in log x the bracket `a < b` with f(a) < 0 <= f(b) = `fb` to a relative width `rtol`;
/// returns the upper end and f there (the smallest x found with f >= 0).
fn bisect_log<E>(
    eval: &mut impl FnMut(f64) -> Result<f64, E>,
    mut a: f64,
    mut b: f64,
    mut fb: f64,
    rtol: f64,
) -> Result<(f64, f64), E> {
    while (b - a) > rtol * b {
        let m = (a.ln() + 0.5 * (b.ln() - a.ln())).exp();
        if m <= a || m >= b {
            break;
        }
        let fm = eval(m)?;
        if fm >= 0.0 {
            b = m;
            fb = fm;
        } else {
            a = m;
        }
    }
    Ok((b, fb))
}

/// `f` with its calls counted and NaN mapped to -inf (a failed evaluation never wins a maximum
/// nor counts as a crossing): the evaluation the log searches below share.
struct Counted<F> {
    f: F,
    evaluations: u32,
}

impl<F> Counted<F> {
    fn new(f: F) -> Self {
        Counted { f, evaluations: 0 }
    }

    fn eval<E>(&mut self, x: f64) -> Result<f64, E>
    where
        F: FnMut(f64) -> Result<f64, E>,
    {
        self.evaluations += 1;
        let v = (self.f)(x)?;
        Ok(if v.is_nan() { f64::NEG_INFINITY } else { v })
    }
}

/// A grid point `(x, f(x), index)`.
type GridPoint = (f64, f64, usize);

/// Evaluate `eval` on the grid `xs` in order. Returns the best point and, when
/// `stop_at_crossing`, the first index with `f >= 0` and f there (the scan stops there).
fn scan_grid<E>(
    eval: &mut impl FnMut(f64) -> Result<f64, E>,
    xs: &[f64],
    stop_at_crossing: bool,
) -> Result<(GridPoint, Option<(usize, f64)>), E> {
    let mut best = (xs[0], f64::NEG_INFINITY, 0usize);
    for (k, &x) in xs.iter().enumerate() {
        let v = eval(x)?;
        if v > best.1 {
            best = (x, v, k);
        }
        if stop_at_crossing && v >= 0.0 {
            return Ok((best, Some((k, v))));
        }
    }
    Ok((best, None))
}

/// The log searches' precondition (their callers pass constants and sizing bounds, never user
/// input): `0 < lo < hi`, at least two grid points, a positive tolerance.
fn check_bracket(search: &str, lo: f64, hi: f64, grid: usize, rtol: f64) {
    assert!(
        lo > 0.0 && hi > lo && grid >= 2 && rtol > 0.0,
        "{search}: bad bracket [{lo}, {hi}], grid {grid}, rtol {rtol}"
    );
}

/// Smallest `x` in `[lo, hi]` (logarithmic search, `0 < lo < hi`) with `f(x) >= 0`: scan `grid`
/// log-spaced points, then bisect the first sign change to a relative bracket width `rtol` and
/// return its upper end. When f < 0 at every grid point, refine the maximiser of f (golden
/// section between the best grid point's neighbours): if f >= 0 there (a feasible interval
/// narrower than the grid step, as near the fold where a target stops being reachable), bisect
/// from the grid point below it as above; else return the maximiser with `met = false`.
pub fn lowest_crossing<E>(
    f: impl FnMut(f64) -> Result<f64, E>,
    lo: f64,
    hi: f64,
    grid: usize,
    rtol: f64,
) -> Result<LowestCrossing, E> {
    check_bracket("lowest_crossing", lo, hi, grid, rtol);
    let mut c = Counted::new(f);
    let mut eval = |x: f64| c.eval(x);
    let xs = log_grid(lo, hi, grid);
    let (best, crossing) = scan_grid(&mut eval, &xs, true)?;
    let (x, f, met) = match crossing {
        Some((0, v)) => (xs[0], v, true),
        Some((k, v)) => {
            let (x, f) = bisect_log(&mut eval, xs[k - 1], xs[k], v, rtol)?;
            (x, f, true)
        }
        None => {
            // not met on the grid: refine the maximum by golden-section search between the
            // grid neighbours
            let (x, v) = refine_log_max(&mut eval, &xs, best, rtol)?;
            // the maximum may reach 0 between two grid points (a feasible interval narrower
            // than the grid step, near a fold): bisect from the grid point below it, where f < 0
            match xs.iter().rev().find(|&&g| g < x) {
                Some(&xa) if v >= 0.0 => {
                    let (x, f) = bisect_log(&mut eval, xa, x, v, rtol)?;
                    (x, f, true)
                }
                _ => (x, v, false),
            }
        }
    };
    Ok(LowestCrossing {
        x,
        f,
        met,
        evaluations: c.evaluations,
    })
}

/// Largest `x` in `[lo, hi]` with `f(x) >= 0`: [`lowest_crossing`] of `y -> f(1/y)` on
/// `[1/hi, 1/lo]` (the same log grid, scanned from `hi` down), so the last sign change is
/// bisected and the lower end of the final bracket (where `f >= 0`) is returned. When f < 0
/// everywhere, the maximiser of f with `met = false`.
pub fn highest_crossing<E>(
    mut f: impl FnMut(f64) -> Result<f64, E>,
    lo: f64,
    hi: f64,
    grid: usize,
    rtol: f64,
) -> Result<LowestCrossing, E> {
    check_bracket("highest_crossing", lo, hi, grid, rtol);
    let r = lowest_crossing(|y| f(1.0 / y), 1.0 / hi, 1.0 / lo, grid, rtol)?;
    Ok(LowestCrossing { x: 1.0 / r.x, ..r })
}

/// Maximiser of `f` over `[lo, hi]` (`0 < lo < hi`): the best of `grid` log-spaced points, refined
/// by golden-section search in log x between its neighbours to a bracket width `rtol`. Returns
/// `(x, f(x), evaluations)`.
pub fn log_maximiser<E>(
    f: impl FnMut(f64) -> Result<f64, E>,
    lo: f64,
    hi: f64,
    grid: usize,
    rtol: f64,
) -> Result<(f64, f64, u32), E> {
    check_bracket("log_maximiser", lo, hi, grid, rtol);
    let mut c = Counted::new(f);
    let mut eval = |x: f64| c.eval(x);
    let xs = log_grid(lo, hi, grid);
    let (best, _) = scan_grid(&mut eval, &xs, false)?;
    let (x, v) = refine_log_max(&mut eval, &xs, best, rtol)?;
    Ok((x, v, c.evaluations))
}

/// Relative tolerance to which [`size_motor`] satisfies its criterion.
pub const SIZING_RTOL: f64 = 1e-6;

/// Outcome of re-sizing the motor for one gear ratio.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Sizing {
    pub criterion: SizingCriterion,
    pub gear_ratio: f64,
    pub baseline_gear_ratio: f64,
    pub baseline_motor_torque_nm: f64,
    /// Chosen nominal motor torque T_mn, N m.
    pub motor_torque_nominal_nm: f64,
    /// Criterion value of the baseline (unit: `unit`).
    pub target: f64,
    /// Criterion value of the re-sized drive.
    pub achieved: f64,
    /// (achieved - target) / |target|.
    pub rel_error: f64,
    /// True when |rel_error| <= [`SIZING_RTOL`].
    pub met: bool,
    pub unit: String,
    /// Calls of [`estimate`].
    pub evaluations: u32,
    pub note: String,
}

/// Re-size the motor of `base` for `gear_ratio` by `criterion` (see the module
/// documentation). Returns the sizing and the configuration to run (gear ratio and T_mn set).
/// `load_moment_nm` is the load moment magnitude used by the acceleration criterion
/// ([`nominal_load_moment_nm`] of the baseline).
pub fn size_motor(
    base: &Config,
    gear_ratio: f64,
    criterion: SizingCriterion,
    load_moment_nm: f64,
) -> Result<(Sizing, Config), StudyError> {
    if !(gear_ratio.is_finite() && gear_ratio > 0.0) {
        // (the search brackets below are built from it: reject it before they are)
        return Err(StudyError::Input(format!(
            "gear ratio {gear_ratio} (-): must be a finite number > 0"
        )));
    }
    let i_base = base.active.gear_ratio;
    let t_base = base.active.motor_torque_nominal_nm;
    let with = |t: f64| {
        let mut c = base.clone();
        c.active.gear_ratio = gear_ratio;
        c.active.motor_torque_nominal_nm = t;
        c
    };
    let value = |t: f64| -> Result<f64, StudyError> {
        Ok(capability(&estimate(&with(t))?, load_moment_nm)?.value(criterion))
    };
    let target = if criterion == SizingCriterion::None {
        f64::NAN
    } else {
        capability(&estimate(base)?, load_moment_nm)?.value(criterion)
    };
    let mut s = Sizing {
        criterion,
        gear_ratio,
        baseline_gear_ratio: i_base,
        baseline_motor_torque_nm: t_base,
        motor_torque_nominal_nm: t_base,
        target,
        achieved: target,
        rel_error: 0.0,
        met: true,
        unit: criterion.unit().to_string(),
        evaluations: 1,
        note: String::new(),
    };
    if criterion == SizingCriterion::None {
        s.note = "motor kept (no re-sizing)".into();
        s.evaluations = 0;
        return Ok((s, with(t_base)));
    }
    if !(target.is_finite() && target > 0.0) {
        return Err(StudyError::Input(format!(
            "sizing criterion `{criterion:?}` of the baseline is {target} {}: not positive, cannot size against it",
            criterion.unit()
        )));
    }
    if (gear_ratio - i_base).abs() <= 1e-12 * i_base {
        s.note = "baseline ratio: baseline motor".into();
        return Ok((s, with(t_base)));
    }
    // Branch of the baseline (acceleration only; the moment is monotone in T_mn): the baseline
    // motor lies below (rising branch) or above (falling branch) the acceleration-maximising
    // motor at the baseline ratio, and the re-sized motor is the crossing on the same branch.
    let mut branch_evals = 0;
    let mut falling = None;
    if criterion == SizingCriterion::Acceleration {
        let (t_star, _, n) = log_maximiser(
            |t: f64| -> Result<f64, StudyError> {
                let mut c = base.clone();
                c.active.motor_torque_nominal_nm = t;
                Ok(capability(&estimate(&c)?, load_moment_nm)?.accel_peak_rad_s2)
            },
            t_base / 30.0,
            t_base * 30.0,
            41,
            1e-9,
        )?;
        branch_evals = n;
        falling = Some((t_base > t_star, t_star));
    }
    let guess = t_base * i_base / gear_ratio;
    let f = |t: f64| Ok::<f64, StudyError>(value(t)? / target - 1.0);
    let (lo, hi) = (guess / 30.0, guess * 30.0);
    let r = match falling {
        Some((true, _)) => highest_crossing(f, lo, hi, 41, 1e-12)?,
        _ => lowest_crossing(f, lo, hi, 41, 1e-12)?,
    };
    let achieved = value(r.x)?;
    s.motor_torque_nominal_nm = r.x;
    s.achieved = achieved;
    s.rel_error = (achieved - target) / target.abs();
    s.evaluations = r.evaluations + branch_evals + 2;
    s.met = r.met && s.rel_error.abs() <= SIZING_RTOL;
    s.note = if !r.met {
        format!(
            "criterion unreachable at ratio {gear_ratio}: the best motor (T_mn = {:.4} N m) reaches {:.4e} of the baseline's {:.4e} {} ({:+.1} %)",
            r.x,
            achieved,
            target,
            criterion.unit(),
            100.0 * s.rel_error
        )
    } else if !s.met {
        format!(
            "catalogue step at T_mn = {:.4} N m: the {} motor meeting the criterion exceeds it by {:+.3} %",
            r.x,
            if matches!(falling, Some((true, _))) {
                "largest"
            } else {
                "smallest"
            },
            100.0 * s.rel_error
        )
    } else {
        format!("solved: |rel. error| {:.1e}", s.rel_error.abs())
    };
    if let Some((fall, t_star)) = falling {
        s.note.push_str(&format!(
            "; baseline motor on the {} branch (acceleration-maximising T_mn = {t_star:.4} N m at the baseline ratio)",
            if fall { "falling" } else { "rising" }
        ));
    }
    Ok((s, with(r.x)))
}
