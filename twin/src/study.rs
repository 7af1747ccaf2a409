//! Design studies of seed Step 5.1.4: the gear-ratio sensitivity with the servo motor
//! re-sized (seed Table 4) and the motor Kt / rotor-inertia uncertainty (seed Table 5).
//!
//! Pure computation, no I/O, no threads, no random source of its own: the caller supplies
//! uniform draws (the CLI uses `rand::rngs::StdRng::seed_from_u64`) and runs cases in parallel.
//!
//! # Motor re-sizing (sensitivity on `gear_ratio`)
//!
//! For each gear ratio `i` the nominal motor torque `T_mn` is solved numerically so that one
//! capability of the re-sized drive equals the baseline's (the configuration's own ratio and
//! motor). Every evaluation calls [`estimate`], so the motor follows the scaling laws of
//! MODEL.md 2.1.1 (mass ~ T*^(3/3.5), rotor inertia ~ T*^(5/3.5), Kt, R, L, I_max...), the
//! gearhead and ball screw are re-selected from the catalogue, and the controller is re-derived.
//! Both capabilities are evaluated at the swashplate, at rest, at swash angle 0 (where the
//! linkage ratio is `k0 = lead / (2 pi i L_arm)`, swash rad per motor rad):
//!
//! * peak actuator moment (default, [`SizingCriterion::Moment`]):
//!   `M_pk = eta_g eta_s (Kt I_max - T_0) / k0` (N m), with `I_max` the drive's current limit,
//!   `T_0` the rotor friction torque, `eta_g` the gearhead's catalogue maximum efficiency (1
//!   without a gearbox) and `eta_s` the screw's. Equal `M_pk` keeps the load-holding capacity
//!   and the current-saturation margin against the swashplate load moment (about 12 N m at
//!   28 MPa), i.e. the static stiffness of the position loop at saturation. `M_pk` increases
//!   monotonically with `T_mn` (up to catalogue steps), so the root is unique.
//! * peak swash angular acceleration ([`SizingCriterion::Acceleration`]):
//!   `a_pk = (M_pk - |M_load|) k0^2 / J_tot` (rad/s^2), with `J_tot` the motor-side inertia
//!   (motor, gearhead input, screw / i^2, nut + bar (l/2 pi i)^2, swash k0^2) and `M_load` the
//!   revolution-averaged load moment at the nominal point (alpha = alpha_max/2, dp = p_nom,
//!   omega_p = omega_nom). `a_pk(T_mn)` rises and then falls (the rotor inertia grows as
//!   T*^1.43, faster than the torque), so it has a maximum at some `T*(i)`, and a reachable
//!   target is met by two motors, one on each branch. The re-sized motor is the one on the
//!   **baseline's branch**: the baseline's `T_base` is compared with `T*(i_base)` (the
//!   acceleration-maximising motor at the baseline ratio, found by a log-grid scan and golden
//!   section); below it (rising branch) the smallest motor that reaches the target is taken,
//!   above it (falling branch) the largest. This is the only choice that is continuous in `i`
//!   and gives the baseline motor at `i -> i_base` (the other crossing is a different drive,
//!   not the baseline re-geared), and it keeps what the baseline designer traded: on the
//!   rising branch the motor is acceleration-limited and the smallest one reaching the target
//!   is the natural size; on the falling branch the baseline was chosen larger than the
//!   acceleration optimum (for torque: its `M_pk` is well above that of `T*`), and the
//!   falling-branch crossing keeps the most peak moment that still gives the baseline's
//!   acceleration, whereas the rising-branch one would roughly halve the peak moment. The
//!   evdp37kw baseline (`T_mn` = 0.386 N m, direct drive) is on the falling branch:
//!   `T*` = 0.254 N m reaches 1.04 times its acceleration, and the rising-branch motor with the
//!   same acceleration, 0.179 N m, is 54 % smaller. When the baseline's value exceeds the
//!   maximum the criterion cannot be met at any motor size: the solver then returns the
//!   acceleration-maximising motor and flags `met = false` (continuous with the met case: both
//!   crossings merge into `T*` as the target reaches the maximum). With the evdp37kw preset
//!   this is the case for every ratio with a gearbox (> 1 + 1e-9; the 37 kW direct drive is
//!   dominated by its own rotor inertia, and a gearhead adds input inertia and losses, so a
//!   reduction gear only costs acceleration: at ratio 1 + 2e-9 the best motor reaches 17 %
//!   less). Appearing at ratio 1 + 1e-9, the gearhead is a step of the drive itself, so the
//!   sized motor steps there too (0.386 N m -> 0.341 N m, the best with a gearhead).
//! * [`SizingCriterion::None`]: the motor is kept (a plain sweep).
//!
//! The solver scans `T_mn` on a logarithmic grid (41 points over `guess/30 .. 30 guess`)
//! around the closed-form guess `T_base i_base / i`, then bisects (in log T) the bracket where
//! the criterion starts being met: the lowest bracket, returning its upper end (the smallest
//! motor that meets it), or for a falling-branch acceleration baseline the highest, returning
//! its lower end (the largest). A target met only between two grid points, near the maximum,
//! is found from the refined maximiser ([`lowest_crossing`]).
//!
//! # Uncertainty
//!
//! The plant is perturbed with [`ModelParams::set`] *after* generation, so the controller
//! stays tuned to the nominal parameters. Corners: the nominal, each parameter at `1 - s` and
//! `1 + s` separately (seed Table 5) and, for two or more parameters, all `2^k` combinations.
//! Monte Carlo: each factor independently **uniform** in `[1 - s, 1 + s]`.
//!
//! # Percentiles
//!
//! Linear interpolation between order statistics (Hyndman-Fan type 7, the default of numpy
//! and R): `h = (n - 1) q`, `x = x[floor h] + (h - floor h) (x[floor h + 1] - x[floor h])`.

use crate::duty::DutyCycle;
use crate::model::{Evdp, ModelError, Outputs};
use crate::params::{
    config_toml, estimate, suggest, ActiveParams, Config, ModelParams, ParamError,
};
use crate::sim::{self, RunOptions, SimError, Summary};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::f64::consts::PI;

/// Errors of a study.
#[derive(Debug, thiserror::Error)]
pub enum StudyError {
    #[error(transparent)]
    Param(#[from] ParamError),
    #[error(transparent)]
    Model(#[from] ModelError),
    #[error(transparent)]
    Sim(#[from] SimError),
    #[error("{0}")]
    Input(String),
}

// ------------------------------------------------------------------------------------ actives

/// The `[active]` keys of a configuration, as written in TOML (the unit is in the name).
pub const ACTIVE_KEYS: [&str; 10] = [
    "pistons",
    "displacement_max_m3_per_rev",
    "swash_angle_max_deg",
    "speed_nominal_rpm",
    "pressure_nominal_pa",
    "motor_torque_nominal_nm",
    "motor_voltage_nominal_v",
    "gear_ratio",
    "ballscrew_lead_m",
    "ballscrew_force_nominal_n",
];

/// Value of an `[active]` key in its TOML unit (deg, rpm, ...). `None` for an unknown key or
/// an unset optional value.
pub fn active_get(a: &ActiveParams, key: &str) -> Option<f64> {
    Some(match key {
        "pistons" => a.pistons as f64,
        "displacement_max_m3_per_rev" => a.displacement_max_m3_per_rev,
        "swash_angle_max_deg" => a.swash_angle_max_rad.to_degrees(),
        "speed_nominal_rpm" => a.speed_nominal_rad_s * 30.0 / PI,
        "pressure_nominal_pa" => a.pressure_nominal_pa,
        "motor_torque_nominal_nm" => a.motor_torque_nominal_nm,
        "motor_voltage_nominal_v" => a.motor_voltage_nominal_v,
        "gear_ratio" => a.gear_ratio,
        "ballscrew_lead_m" => a.ballscrew_lead_m,
        "ballscrew_force_nominal_n" => return a.ballscrew_force_nominal_n,
        _ => return None,
    })
}

/// Set an `[active]` key from a value in its TOML unit. Range checks are those of
/// configuration loading ([`validate_config`]).
pub fn active_set(a: &mut ActiveParams, key: &str, v: f64) -> Result<(), StudyError> {
    match key {
        "pistons" => {
            if !(v.is_finite() && v.fract() == 0.0 && v >= 0.0 && v <= u32::MAX as f64) {
                return Err(StudyError::Input(format!(
                    "pistons = {v}: must be a whole number from 3 to 15"
                )));
            }
            a.pistons = v as u32;
        }
        "displacement_max_m3_per_rev" => a.displacement_max_m3_per_rev = v,
        "swash_angle_max_deg" => a.swash_angle_max_rad = v.to_radians(),
        "speed_nominal_rpm" => a.speed_nominal_rad_s = v * PI / 30.0,
        "pressure_nominal_pa" => a.pressure_nominal_pa = v,
        "motor_torque_nominal_nm" => a.motor_torque_nominal_nm = v,
        "motor_voltage_nominal_v" => a.motor_voltage_nominal_v = v,
        "gear_ratio" => a.gear_ratio = v,
        "ballscrew_lead_m" => a.ballscrew_lead_m = v,
        "ballscrew_force_nominal_n" => a.ballscrew_force_nominal_n = Some(v),
        _ => {
            return Err(StudyError::Input(format!(
                "unknown [active] key `{key}` (valid: {})",
                ACTIVE_KEYS.join(", ")
            )))
        }
    }
    Ok(())
}

/// Check a modified configuration with the same rules (and messages) as loading a
/// configuration file: the configuration is written as TOML with [`config_toml`] and parsed
/// back. `mp` is any parameter set (only used to list the commented-out values).
pub fn validate_config(cfg: &Config, mp: &ModelParams, origin: &str) -> Result<(), ParamError> {
    Config::from_toml_str(&config_toml(cfg, mp), origin).map(|_| ())
}

// ------------------------------------------------------------------------------------ sizing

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

// ------------------------------------------------------------------------------------ uncertainty

/// Short aliases accepted for generated-parameter names.
pub const PARAM_ALIASES: [(&str, &str); 3] = [
    ("motor.inertia", "motor.inertia_kgm2"),
    ("motor.j", "motor.inertia_kgm2"),
    ("motor.resistance", "motor.resistance_ohm"),
];

/// Resolve a generated-parameter name: exact, an alias of [`PARAM_ALIASES`], or the unique
/// name that extends it with a unit suffix (`name_...`). The error lists close names.
pub fn resolve_param_name(mp: &ModelParams, name: &str) -> Result<String, StudyError> {
    let name = name.trim();
    if mp.entry(name).is_some() {
        return Ok(name.to_string());
    }
    if let Some((_, full)) = PARAM_ALIASES.iter().find(|(a, _)| *a == name) {
        if mp.entry(full).is_some() {
            return Ok(full.to_string());
        }
    }
    let pre = format!("{name}_");
    let ext: Vec<&str> = mp.names().filter(|n| n.starts_with(&pre)).collect();
    if ext.len() == 1 {
        return Ok(ext[0].to_string());
    }
    let hint = if ext.len() > 1 {
        format!(" (ambiguous: {})", ext.join(", "))
    } else {
        suggest(name, mp.names())
    };
    Err(StudyError::Input(format!(
        "unknown parameter `{name}`{hint}"
    )))
}

/// All names of a parameter set grouped by their component prefix, one line per group:
/// `motor: kt, inertia_kgm2, ...`.
pub fn names_compact(mp: &ModelParams) -> String {
    let mut groups: Vec<(String, Vec<String>)> = Vec::new();
    for n in mp.names() {
        let (g, rest) = n.split_once('.').unwrap_or(("", n));
        match groups.iter_mut().find(|(k, _)| k == g) {
            Some((_, v)) => v.push(rest.to_string()),
            None => groups.push((g.to_string(), vec![rest.to_string()])),
        }
    }
    groups
        .iter()
        .map(|(g, v)| format!("  {g}.{{{}}}", v.join(", ")))
        .collect::<Vec<_>>()
        .join("\n")
}

/// One perturbed plant: a factor per parameter.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Perturbation {
    /// `nominal`, `one_at_a_time`, `combination` or `sample`.
    pub kind: String,
    /// Multiplicative factor per parameter (same order as the study's names).
    pub factors: Vec<f64>,
}

/// Corner cases for `k` parameters at spread `s`: the nominal, then each parameter at `1 - s`
/// and `1 + s` alone (parameter order, low first), then for `k >= 2` all `2^k` combinations
/// (binary order, parameter 0 the most significant, low = 0). Count: `1 + 2k + (k >= 2) 2^k`.
pub fn corner_cases(k: usize, spread: f64) -> Vec<Perturbation> {
    let mut v = vec![Perturbation {
        kind: "nominal".into(),
        factors: vec![1.0; k],
    }];
    for j in 0..k {
        for f in [1.0 - spread, 1.0 + spread] {
            let mut factors = vec![1.0; k];
            factors[j] = f;
            v.push(Perturbation {
                kind: "one_at_a_time".into(),
                factors,
            });
        }
    }
    if k >= 2 {
        for m in 0..(1usize << k) {
            let factors = (0..k)
                .map(|j| {
                    if (m >> (k - 1 - j)) & 1 == 1 {
                        1.0 + spread
                    } else {
                        1.0 - spread
                    }
                })
                .collect();
            v.push(Perturbation {
                kind: "combination".into(),
                factors,
            });
        }
    }
    v
}

/// Monte Carlo cases: the nominal first, then `n` samples with each factor independently
/// uniform in `[1 - s, 1 + s]`, drawn in sample-major order (sample 0 parameters 0..k, then
/// sample 1, ...) from `uniform01` (values in [0, 1)). The first `m` samples are the same for
/// any `n >= m`.
pub fn monte_carlo_cases(
    k: usize,
    spread: f64,
    n: usize,
    uniform01: &mut dyn FnMut() -> f64,
) -> Vec<Perturbation> {
    let mut v = Vec::with_capacity(n + 1);
    v.push(Perturbation {
        kind: "nominal".into(),
        factors: vec![1.0; k],
    });
    for _ in 0..n {
        let factors = (0..k)
            .map(|_| 1.0 - spread + 2.0 * spread * uniform01())
            .collect();
        v.push(Perturbation {
            kind: "sample".into(),
            factors,
        });
    }
    v
}

/// Short column header of a perturbation: `nom`, `P1-`, `P2+`, `P1-P2+`, or `#7` for a sample.
pub fn perturbation_header(p: &Perturbation, index: usize) -> String {
    match p.kind.as_str() {
        "nominal" => "nom".into(),
        "sample" => format!("#{index}"),
        _ => p
            .factors
            .iter()
            .enumerate()
            .filter(|(_, f)| **f != 1.0)
            .map(|(j, f)| format!("P{}{}", j + 1, if *f < 1.0 { '-' } else { '+' }))
            .collect::<String>(),
    }
}

/// Human label of a perturbation: `motor.kt x0.800, motor.inertia_kgm2 x1.200`.
pub fn perturbation_label(p: &Perturbation, names: &[String]) -> String {
    if p.kind == "nominal" {
        return "nominal".into();
    }
    names
        .iter()
        .zip(&p.factors)
        .filter(|(_, f)| p.kind == "sample" || **f != 1.0)
        .map(|(n, f)| format!("{n} x{f:.3}"))
        .collect::<Vec<_>>()
        .join(", ")
}

/// The nominal parameter set with each named value multiplied by its factor (nothing
/// downstream is re-derived: the controller stays tuned to the nominal).
pub fn perturb(
    nominal: &ModelParams,
    names: &[String],
    factors: &[f64],
) -> Result<ModelParams, ParamError> {
    let mut mp = nominal.clone();
    for (n, f) in names.iter().zip(factors) {
        let v = nominal.get(n)?;
        mp.set(
            n,
            v * f,
            &format!("uncertainty study: nominal {v:.6e} x {f:.6}"),
        )?;
    }
    Ok(mp)
}

/// True when the model built from `mp` differs from the one built from `nominal`, i.e. the
/// perturbed names are read by the model (some names only feed parameter generation).
pub fn perturbation_reaches_model(
    nominal: &ModelParams,
    mp: &ModelParams,
) -> Result<bool, ModelError> {
    Ok(Evdp::new(nominal)? != Evdp::new(mp)?)
}

// ------------------------------------------------------------------------------------ statistics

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

// ------------------------------------------------------------------------------------ case runs

/// What one case runs.
#[derive(Debug, Clone, Copy)]
pub struct CaseRuns<'a> {
    /// Stepped-sine duty (`sweep-8-20hz`): worst gain/phase over its frequencies, bandwidth probe beyond.
    pub sweep: &'a DutyCycle,
    /// Reference duty (`evdp37kw-reference`): efficiency, losses and tracking over `reference_time_s`.
    pub reference: &'a DutyCycle,
    /// Simulated time of the reference duty, s (one 10 s cycle).
    pub reference_time_s: f64,
    /// Probe beyond the sweep's frequencies for the -3 dB / -90 deg bandwidth.
    pub probe_bandwidth: bool,
}

/// Fraction of the drive current limit above which a step counts as current-limited.
pub const CURRENT_LIMITED_FRACTION: f64 = 0.98;

/// Figures of one case (SI units; None when the run does not define the figure).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct CaseMetrics {
    pub gear_ratio: Option<f64>,
    pub motor_torque_nominal_nm: Option<f64>,
    pub motor_kt_nm_a: Option<f64>,
    pub motor_inertia_kgm2: Option<f64>,
    pub inertia_total_kgm2: Option<f64>,
    pub moment_peak_nm: Option<f64>,
    pub accel_peak_rad_s2: Option<f64>,
    pub mass_total_kg: Option<f64>,
    pub mass_motor_kg: Option<f64>,
    pub mass_gear_kg: Option<f64>,
    pub mass_motor_gear_kg: Option<f64>,
    /// Max |angle error| over the reference cycle's settled windows, rad.
    pub tracking_max_rad: Option<f64>,
    /// RMS angle error over the settled windows, rad.
    pub tracking_rms_rad: Option<f64>,
    /// RMS angle error over the whole reference cycle (includes the 5 Hz square-wave steps), rad.
    pub tracking_rms_cycle_rad: Option<f64>,
    pub sweep_worst_gain_db: Option<f64>,
    pub sweep_worst_phase_deg: Option<f64>,
    pub bandwidth_hz: Option<f64>,
    /// Fraction of the sweep's steps with |current| >= 0.98 x current limit.
    pub sweep_current_limited_fraction: Option<f64>,
    pub efficiency_full_load: Option<f64>,
    pub efficiency_part_load: Option<f64>,
    pub losses_full_load_w: Option<f64>,
    pub losses_part_load_w: Option<f64>,
}

/// Description of one metric for tables and plots.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MetricDef {
    pub key: &'static str,
    pub label: &'static str,
    pub unit_si: &'static str,
    /// Engineering unit of tables and plots.
    pub unit: &'static str,
    /// Engineering value = SI value x scale.
    pub scale: f64,
    pub decimals: usize,
}

const RAD2DEG: f64 = 180.0 / PI;

/// Every metric of [`CaseMetrics`], in table order.
pub const METRICS: [MetricDef; 22] = [
    MetricDef {
        key: "gear_ratio",
        label: "gear ratio",
        unit_si: "-",
        unit: "-",
        scale: 1.0,
        decimals: 3,
    },
    MetricDef {
        key: "motor_torque_nominal_nm",
        label: "motor nominal torque T_mn",
        unit_si: "N m",
        unit: "N m",
        scale: 1.0,
        decimals: 4,
    },
    MetricDef {
        key: "motor_kt_nm_a",
        label: "motor Kt",
        unit_si: "N m/A",
        unit: "mN m/A",
        scale: 1e3,
        decimals: 2,
    },
    MetricDef {
        key: "motor_inertia_kgm2",
        label: "motor rotor inertia",
        unit_si: "kg m^2",
        unit: "g cm^2",
        scale: 1e7,
        decimals: 1,
    },
    MetricDef {
        key: "inertia_total_kgm2",
        label: "inertia at motor (total)",
        unit_si: "kg m^2",
        unit: "g cm^2",
        scale: 1e7,
        decimals: 1,
    },
    MetricDef {
        key: "moment_peak_nm",
        label: "peak actuator moment at swash",
        unit_si: "N m",
        unit: "N m",
        scale: 1.0,
        decimals: 2,
    },
    MetricDef {
        key: "accel_peak_rad_s2",
        label: "peak swash acceleration (nominal load)",
        unit_si: "rad/s^2",
        unit: "rad/s^2",
        scale: 1.0,
        decimals: 0,
    },
    MetricDef {
        key: "mass_total_kg",
        label: "EVDP mass",
        unit_si: "kg",
        unit: "kg",
        scale: 1.0,
        decimals: 3,
    },
    MetricDef {
        key: "mass_motor_kg",
        label: "motor mass",
        unit_si: "kg",
        unit: "kg",
        scale: 1.0,
        decimals: 3,
    },
    MetricDef {
        key: "mass_gear_kg",
        label: "gearhead mass",
        unit_si: "kg",
        unit: "kg",
        scale: 1.0,
        decimals: 3,
    },
    MetricDef {
        key: "mass_motor_gear_kg",
        label: "motor + gearhead mass",
        unit_si: "kg",
        unit: "kg",
        scale: 1.0,
        decimals: 3,
    },
    MetricDef {
        key: "tracking_max_rad",
        label: "accuracy: max error, settled (ref. cycle)",
        unit_si: "rad",
        unit: "deg",
        scale: RAD2DEG,
        decimals: 4,
    },
    MetricDef {
        key: "tracking_rms_rad",
        label: "accuracy: rms error, settled (ref. cycle)",
        unit_si: "rad",
        unit: "deg",
        scale: RAD2DEG,
        decimals: 4,
    },
    MetricDef {
        key: "tracking_rms_cycle_rad",
        label: "rms error, whole ref. cycle (incl. steps)",
        unit_si: "rad",
        unit: "deg",
        scale: RAD2DEG,
        decimals: 4,
    },
    MetricDef {
        key: "sweep_worst_gain_db",
        label: "worst gain 8-20 Hz",
        unit_si: "dB",
        unit: "dB",
        scale: 1.0,
        decimals: 3,
    },
    MetricDef {
        key: "sweep_worst_phase_deg",
        label: "worst phase 8-20 Hz",
        unit_si: "deg",
        unit: "deg",
        scale: 1.0,
        decimals: 2,
    },
    MetricDef {
        key: "bandwidth_hz",
        label: "bandwidth (-3 dB or -90 deg)",
        unit_si: "Hz",
        unit: "Hz",
        scale: 1.0,
        decimals: 1,
    },
    MetricDef {
        key: "sweep_current_limited_fraction",
        label: "sweep time at current limit",
        unit_si: "-",
        unit: "%",
        scale: 100.0,
        decimals: 2,
    },
    MetricDef {
        key: "efficiency_full_load",
        label: "total efficiency, full load",
        unit_si: "-",
        unit: "%",
        scale: 100.0,
        decimals: 2,
    },
    MetricDef {
        key: "efficiency_part_load",
        label: "total efficiency, part load",
        unit_si: "-",
        unit: "%",
        scale: 100.0,
        decimals: 2,
    },
    MetricDef {
        key: "losses_full_load_w",
        label: "losses, full load",
        unit_si: "W",
        unit: "kW",
        scale: 1e-3,
        decimals: 3,
    },
    MetricDef {
        key: "losses_part_load_w",
        label: "losses, part load",
        unit_si: "W",
        unit: "kW",
        scale: 1e-3,
        decimals: 3,
    },
];

impl CaseMetrics {
    /// Value by [`MetricDef::key`].
    pub fn get(&self, key: &str) -> Option<f64> {
        match key {
            "gear_ratio" => self.gear_ratio,
            "motor_torque_nominal_nm" => self.motor_torque_nominal_nm,
            "motor_kt_nm_a" => self.motor_kt_nm_a,
            "motor_inertia_kgm2" => self.motor_inertia_kgm2,
            "inertia_total_kgm2" => self.inertia_total_kgm2,
            "moment_peak_nm" => self.moment_peak_nm,
            "accel_peak_rad_s2" => self.accel_peak_rad_s2,
            "mass_total_kg" => self.mass_total_kg,
            "mass_motor_kg" => self.mass_motor_kg,
            "mass_gear_kg" => self.mass_gear_kg,
            "mass_motor_gear_kg" => self.mass_motor_gear_kg,
            "tracking_max_rad" => self.tracking_max_rad,
            "tracking_rms_rad" => self.tracking_rms_rad,
            "tracking_rms_cycle_rad" => self.tracking_rms_cycle_rad,
            "sweep_worst_gain_db" => self.sweep_worst_gain_db,
            "sweep_worst_phase_deg" => self.sweep_worst_phase_deg,
            "bandwidth_hz" => self.bandwidth_hz,
            "sweep_current_limited_fraction" => self.sweep_current_limited_fraction,
            "efficiency_full_load" => self.efficiency_full_load,
            "efficiency_part_load" => self.efficiency_part_load,
            "losses_full_load_w" => self.losses_full_load_w,
            "losses_part_load_w" => self.losses_part_load_w,
            _ => None,
        }
    }

    /// The static part (parameters and capability), without running anything.
    pub fn static_part(mp: &ModelParams, load_moment_nm: f64) -> Result<CaseMetrics, StudyError> {
        let cap = capability(mp, load_moment_nm)?;
        let g = |n: &str| mp.get(n).ok();
        let (mm, mg) = (g("mass.motor_kg"), g("mass.gear_kg"));
        Ok(CaseMetrics {
            gear_ratio: g("gear.ratio"),
            motor_torque_nominal_nm: g("motor.torque_nominal_nm"),
            motor_kt_nm_a: g("motor.kt"),
            motor_inertia_kgm2: g("motor.inertia_kgm2"),
            inertia_total_kgm2: Some(cap.inertia_total_kgm2),
            moment_peak_nm: Some(cap.moment_peak_nm),
            accel_peak_rad_s2: Some(cap.accel_peak_rad_s2),
            mass_total_kg: g("mass.total_kg"),
            mass_motor_kg: mm,
            mass_gear_kg: mg,
            mass_motor_gear_kg: mm.zip(mg).map(|(a, b)| a + b),
            ..Default::default()
        })
    }

    /// Fill the run figures from the two summaries.
    pub fn add_runs(
        &mut self,
        sweep: &Summary,
        reference: &Summary,
        rms_cycle_rad: f64,
        limited_fraction: f64,
    ) {
        let frf = sweep.frf.as_ref();
        self.tracking_max_rad = reference.tracking.max_abs_error_rad;
        self.tracking_rms_rad = reference.tracking.rms_error_rad;
        self.tracking_rms_cycle_rad = Some(rms_cycle_rad);
        self.sweep_worst_gain_db = frf.map(|f| f.worst_gain_db);
        self.sweep_worst_phase_deg = frf.map(|f| f.worst_phase_deg);
        self.bandwidth_hz = frf.and_then(|f| f.bandwidth_hz);
        self.sweep_current_limited_fraction = Some(limited_fraction);
        self.efficiency_full_load = reference.efficiency_total.full_load;
        self.efficiency_part_load = reference.efficiency_total.part_load;
        self.losses_full_load_w = reference.losses_w.full_load;
        self.losses_part_load_w = reference.losses_w.part_load;
    }
}

/// Check that a parameter set can run the case (model builds, duties fit the swash range).
pub fn check_case(mp: &ModelParams, runs: &CaseRuns) -> Result<(), StudyError> {
    Evdp::new(mp)?;
    let a = mp.get("pump.swash_angle_max_rad")?;
    runs.sweep.validate_against(a).map_err(SimError::from)?;
    runs.reference.validate_against(a).map_err(SimError::from)?;
    Ok(())
}

/// Run one case: the sweep (temperatures held, bandwidth probe) and `reference_time_s` of the
/// reference duty, both from their own initial states; no life evaluation.
pub fn run_case(
    mp: &ModelParams,
    runs: &CaseRuns,
    load_moment_nm: f64,
) -> Result<CaseMetrics, StudyError> {
    let mut m = CaseMetrics::static_part(mp, load_moment_nm)?;
    let model = Evdp::new(mp)?;
    let i_lim = mp.get("controller.current_limit_a")?;
    let (mut n_lim, mut n_sw) = (0u64, 0u64);
    let mut rec_sweep = |o: &Outputs| {
        n_sw += 1;
        if o.current_a.abs() >= CURRENT_LIMITED_FRACTION * i_lim {
            n_lim += 1;
        }
    };
    let opts_sweep = RunOptions {
        record_every: 1,
        progress_every: 0,
        probe_bandwidth: runs.probe_bandwidth,
        life: false,
        max_time_s: None,
    };
    let s_sweep = sim::simulate(
        &model,
        mp,
        runs.sweep,
        opts_sweep,
        &mut rec_sweep,
        &mut |_, _| true,
    )?;
    let (mut sq, mut n) = (0.0f64, 0u64);
    let mut rec_ref = |o: &Outputs| {
        let e = o.angle_cmd_rad - o.angle_rad;
        sq += e * e;
        n += 1;
    };
    let opts_ref = RunOptions {
        record_every: 1,
        progress_every: 0,
        probe_bandwidth: false,
        life: false,
        max_time_s: Some(runs.reference_time_s),
    };
    let s_ref = sim::simulate(
        &model,
        mp,
        runs.reference,
        opts_ref,
        &mut rec_ref,
        &mut |_, _| true,
    )?;
    let rms = if n > 0 {
        (sq / n as f64).sqrt()
    } else {
        f64::NAN
    };
    let frac = if n_sw > 0 {
        n_lim as f64 / n_sw as f64
    } else {
        f64::NAN
    };
    m.add_runs(&s_sweep, &s_ref, rms, frac);
    Ok(m)
}

/// Peak swash angular acceleration a stepped sine demands, amplitude x (2 pi f_max)^2, rad/s^2.
pub fn sweep_accel_demand_rad_s2(duty: &DutyCycle) -> Option<f64> {
    let s = duty.stepped_sine()?;
    let f = s.frequencies.iter().map(|f| f.freq_hz).fold(0.0, f64::max);
    Some(s.amplitude_rad * (2.0 * PI * f).powi(2))
}

/// Aggregates of a list of cases: per metric, the statistics of `cases` and the deviation
/// from `reference` (the baseline / nominal case).
pub fn aggregate(
    reference: Option<&CaseMetrics>,
    cases: &[&CaseMetrics],
) -> BTreeMap<String, (Option<Stats>, Option<Deviation>)> {
    let mut out = BTreeMap::new();
    for d in METRICS.iter() {
        let vals: Vec<f64> = cases.iter().filter_map(|c| c.get(d.key)).collect();
        let st = stats(&vals);
        let dev = reference
            .and_then(|r| r.get(d.key))
            .and_then(|r| deviation(r, &vals));
        out.insert(d.key.to_string(), (st, dev));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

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
        assert!(
            (p.get("motor.kt").expect("kt") / mp.get("motor.kt").expect("kt") - 0.8).abs() < 1e-12
        );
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
}
