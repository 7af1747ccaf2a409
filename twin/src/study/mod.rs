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

mod cases;
mod sizing;
mod statistics;
#[cfg(test)]
mod tests;
mod uncertainty;

pub use cases::{
    aggregate, check_case, run_case, sweep_accel_demand_rad_s2, CaseMetrics, CaseRuns, MetricDef,
    CURRENT_LIMITED_FRACTION, METRICS,
};
pub use sizing::{
    capability, highest_crossing, log_maximiser, lowest_crossing, nominal_load_moment_nm,
    size_motor, Capability, LowestCrossing, Sizing, SizingCriterion, SIZING_RTOL,
};
pub use statistics::{deviation, percentile_sorted, stats, Deviation, Stats};
pub use uncertainty::{
    corner_cases, monte_carlo_cases, names_compact, perturb, perturbation_header,
    perturbation_label, perturbation_reaches_model, resolve_param_name, Perturbation,
    PARAM_ALIASES,
};

use crate::model::ModelError;
use crate::params::{config_toml, ActiveParams, Config, ModelParams, ParamError};
use crate::sim::SimError;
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
