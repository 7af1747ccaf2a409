//! Pump leakage and friction coefficients (MODEL.md Eq. 4 and Eq. 5; E_pv and E_pm) from the
//! settled points of flow sweeps.
//!
//! Method (grey-box, equation error around the twin): at each settled point `i` the twin's
//! prediction with the generated parameters (`Q_pred`, `T_pred`, from the same replay as
//! `evdp replay`) already carries everything the rig does not measure (drain pressure,
//! compressibility of the delivered flow, the ideal flow and torque). The coefficient enters
//! linearly, so the rig's delivered flow and shaft torque are modelled as
//!
//! ```text
//! Q_i(E_pv) = Q_pred,i + E_pv,0 dp_i g_v / mu(T_twin,i) - E_pv dp_i g_v / mu(T_case,i)
//! T_i(E_pm) = T_pred,i - E_pm,0 mu_pm(T_twin,i) |w| h_m + E_pm mu_pm(T_case,i) |w| h_m
//! ```
//!
//! with `dp_i` the delivering port's pressure above the (predicted) drain pressure, `mu` the
//! gap viscosity at the mean gap pressure and the *measured* case temperature for the rig's
//! term (the twin's own case temperature for the twin's term: the generated friction heats the
//! twin's case by a few kelvin more than the rig's, and leakage goes with 1/mu). Each
//! coefficient is `E = E_0 exp(theta)` (positive) and fitted by Levenberg-Marquardt with the
//! analytic Jacobian; the standard error comes from the residual scatter.

use crate::error::CalibError;
use crate::fit::{least_squares, rms, LsqOptions};
use crate::steady::SteadyPoint;
use nalgebra::DMatrix;
use serde::Serialize;
use twin::params::ModelParams;

/// One point's residual before and after the fit.
#[derive(Debug, Clone, Serialize)]
pub struct PointResidual {
    pub recording: String,
    pub angle_rad: f64,
    pub pressure_pa: f64,
    pub measured: f64,
    pub before: f64,
    pub after: f64,
}

/// A fitted coefficient with its uncertainty and before/after residuals (CONTRACT.md
/// `calibrate` keys: `value`, `std_error`, `before`, `after`, residual RMS before and after).
#[derive(Debug, Clone, Serialize)]
pub struct CoefficientFit {
    /// Parameter name in the parameter set.
    pub parameter: String,
    pub unit: String,
    /// Fitted value (= `after`).
    pub value: f64,
    pub std_error: f64,
    /// Value before the fit (the generated parameter).
    pub before: f64,
    /// Value after the fit.
    pub after: f64,
    /// after / before - 1.
    pub relative_change: f64,
    /// RMS of the residuals (measured - model) with the value before and after the fit.
    pub residual_rms_before: f64,
    pub residual_rms_after: f64,
    pub residual_max_before: f64,
    pub residual_max_after: f64,
    /// Unit of the residuals.
    pub residual_unit: String,
    pub points: usize,
    pub method: String,
    pub evaluations: usize,
    pub termination: String,
    pub residuals: Vec<PointResidual>,
}

fn fit_linear(
    what: &str,
    parameter: &str,
    unit: &str,
    residual_unit: &str,
    e0: f64,
    pts: &[(&SteadyPoint, f64, f64, f64)], // (point, measured, base = pred + e0*b, a)
    method: &str,
) -> Result<CoefficientFit, CalibError> {
    // r_i(theta) = y_i - (base_i - s E0 e^theta a_i) with s folded into a_i
    let model = |th: &[f64]| -> Option<Vec<f64>> {
        Some(
            pts.iter()
                .map(|(_, y, base, a)| y - (base - e0 * th[0].exp() * a))
                .collect(),
        )
    };
    let jac = |th: &[f64]| -> Option<DMatrix<f64>> {
        let e = e0 * th[0].exp();
        Some(DMatrix::from_iterator(
            pts.len(),
            1,
            pts.iter().map(|(_, _, _, a)| e * a),
        ))
    };
    let out = least_squares(&model, Some(&jac), &[0.0], &LsqOptions::default()).map_err(|reason| CalibError::NotConverged {
        fit: what.to_string(),
        reason,
        fix: "check that the steady points come from the pump delivering flow (angle away from 0) at several pressures".into(),
    })?;
    let value = e0 * out.theta[0].exp();
    if !(0.2..=5.0).contains(&(value / e0)) {
        return Err(CalibError::NotConverged {
            fit: what.to_string(),
            reason: format!("the best fit is {:.2} times the generated value, outside the plausible 0.2-5 range", value / e0),
            fix: "check that the recording's params.toml is the twin the rig was built from and that the flow and torque sensors are scaled in SI units".into(),
        });
    }
    let before_r = model(&[0.0]).unwrap_or_default();
    let after_r = out.residuals.clone();
    let maxabs = |v: &[f64]| v.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    Ok(CoefficientFit {
        parameter: parameter.to_string(),
        unit: unit.to_string(),
        value,
        std_error: value * out.se_theta[0],
        before: e0,
        after: value,
        relative_change: value / e0 - 1.0,
        residual_rms_before: rms(&before_r),
        residual_rms_after: rms(&after_r),
        residual_max_before: maxabs(&before_r),
        residual_max_after: maxabs(&after_r),
        residual_unit: residual_unit.to_string(),
        points: pts.len(),
        method: method.to_string(),
        evaluations: out.evaluations,
        termination: out.termination,
        residuals: pts
            .iter()
            .zip(before_r.iter().zip(&after_r))
            .map(|((p, y, _, _), (b, a))| PointResidual {
                recording: p.recording.clone(),
                angle_rad: p.angle_rad.mean,
                pressure_pa: p.p_high_pa(),
                measured: *y,
                before: *b,
                after: *a,
            })
            .collect(),
    })
}

/// Settled points usable for the pump fits: delivering flow (|angle| >= 1 deg, the high-side
/// port is the delivering one), with a twin prediction.
pub fn usable(points: &[SteadyPoint]) -> Vec<&SteadyPoint> {
    points
        .iter()
        .filter(|p| {
            let a = p.angle_rad.mean;
            p.predicted.is_some()
                && a.abs() >= 1f64.to_radians()
                && ((a > 0.0) == (p.port == 'A'))
                && p.flow_m3_s.mean.is_finite()
                && p.flow_m3_s.mean > 0.0
        })
        .collect()
}

/// Fit the leakage coefficient E_pv (Eq. 4) from settled flow points.
pub fn fit_leakage(points: &[SteadyPoint], mp: &ModelParams) -> Result<CoefficientFit, CalibError> {
    const WHAT: &str = "pump.leakage_coefficient_m3 (E_pv, Eq. 4)";
    let g = |n: &str| {
        mp.get(n).map_err(|e| CalibError::BadInput {
            what: "parameters".into(),
            message: e.to_string(),
        })
    };
    let e0 = g("pump.leakage_coefficient_m3")?;
    let k_v = g("pump.leakage_displacement_slope")?;
    let tan_max = g("pump.swash_angle_max_rad")?.tan();
    let fluid = mp.fluid_model();
    let pts: Vec<&SteadyPoint> = usable(points);
    let fix = "record a flow-pressure sweep (seed Step 4.2.4: steady flow at several swash angles and load pressures, e.g. `evdp rig emulate --protocol flow-pressure`)";
    if pts.len() < 4 {
        return Err(CalibError::MissingData {
            fit: WHAT.into(),
            missing: format!(
                "{} settled points with delivered flow were found (at least 4 are needed)",
                pts.len()
            ),
            fix: fix.into(),
        });
    }
    let (pmin, pmax) = pts.iter().fold((f64::INFINITY, 0.0f64), |(a, b), p| {
        (a.min(p.p_high_pa()), b.max(p.p_high_pa()))
    });
    if pmax - pmin < 5.0e6 {
        return Err(CalibError::MissingData {
            fit: WHAT.into(),
            missing: format!("the settled points span only {:.1}-{:.1} MPa; leakage grows with pressure and cannot be told from a flow offset without a pressure range of at least 5 MPa", pmin / 1e6, pmax / 1e6),
            fix: fix.into(),
        });
    }
    let rows: Vec<(&SteadyPoint, f64, f64, f64)> = pts
        .iter()
        .map(|p| {
            let pr = p
                .predicted
                .unwrap_or_else(crate::steady::PredictedPoint::nan);
            let p_hi = p.p_high_pa();
            let p_dr = pr.pressure_drain_pa;
            let x = p.angle_rad.mean.tan().abs() / tan_max;
            let gv = 1.0 + k_v * (x - 1.0);
            let dp = p_hi - p_dr;
            let mu_rig = fluid.viscosity(0.5 * (p_hi + p_dr), p.case_temperature_k.mean);
            // the twin's own leakage at its own port pressure and case temperature
            let p_hi_twin = pr.pressure_a_pa.max(pr.pressure_b_pa);
            let mu_twin = fluid.viscosity(0.5 * (p_hi_twin + p_dr), pr.temperature_drain_k);
            let a = dp * gv / mu_rig;
            let b = (p_hi_twin - p_dr) * gv / mu_twin;
            (*p, p.flow_m3_s.mean, pr.flow_m3_s + e0 * b, a)
        })
        .collect();
    if rows.iter().any(|r| !(r.2.is_finite() && r.3.is_finite())) {
        return Err(CalibError::MissingData { fit: WHAT.into(), missing: "a settled point lacks a finite measured pressure, case temperature or twin prediction".into(), fix: fix.into() });
    }
    fit_linear(
        WHAT,
        "pump.leakage_coefficient_m3",
        "m^3",
        "m^3/s",
        e0,
        &rows,
        "Levenberg-Marquardt on E_pv = E0 exp(theta): delivered flow at the settled points = twin prediction with the generated E_pv, minus the change of the Eq. 4 leakage E dp/mu at the measured case temperature",
    )
}

/// Fit the friction coefficient E_pm (Eq. 5) from settled points with measured shaft torque.
pub fn fit_friction(
    points: &[SteadyPoint],
    mp: &ModelParams,
) -> Result<CoefficientFit, CalibError> {
    const WHAT: &str = "pump.friction_coefficient_m3 (E_pm, Eq. 5)";
    let g = |n: &str| {
        mp.get(n).map_err(|e| CalibError::BadInput {
            what: "parameters".into(),
            message: e.to_string(),
        })
    };
    let e0 = g("pump.friction_coefficient_m3")?;
    let k_m = g("pump.friction_displacement_slope")?;
    let mp_dmax = g("pump.displacement_max_m3_per_rev")?;
    let tan_max = g("pump.swash_angle_max_rad")?.tan();
    let fluid = mp.fluid_model();
    let pts: Vec<&SteadyPoint> = usable(points)
        .into_iter()
        .filter(|p| {
            p.torque_nm.mean.is_finite() && p.predicted.is_some_and(|x| x.torque_nm.is_finite())
        })
        .collect();
    if pts.len() < 3 {
        let any_torque = points.iter().any(|p| p.torque_nm.mean.is_finite());
        return Err(CalibError::MissingData {
            fit: WHAT.into(),
            missing: if any_torque {
                format!("only {} settled points with measured shaft torque (at least 3 are needed)", pts.len())
            } else {
                "the recordings have no shaft torque (shaft_torque is NaN: the rig has no torque meter)".into()
            },
            fix: "record the flow sweeps with a shaft torque meter (RigSample.shaft_torque), or give the friction coefficient in the configuration".into(),
        });
    }
    let rows: Vec<(&SteadyPoint, f64, f64, f64)> = pts
        .iter()
        .map(|p| {
            let pr = p
                .predicted
                .unwrap_or_else(crate::steady::PredictedPoint::nan);
            let (pa, pb, p_dr) = (
                p.pressure_a_pa.mean,
                p.pressure_b_pa.mean,
                pr.pressure_drain_pa,
            );
            let mu_pm = |pa: f64, pb: f64, t: f64| {
                fluid
                    .viscosity(0.5 * (pa + p_dr), t)
                    .min(fluid.viscosity(0.5 * (pb + p_dr), t))
            };
            let w = p.shaft_speed_rad_s.mean.abs();
            let x = p.angle_rad.mean.tan().abs() / tan_max;
            let hm = 1.0 + k_m * (x - 1.0);
            let sgn = p.shaft_speed_rad_s.mean.signum();
            let a_rig = sgn * mu_pm(pa, pb, p.case_temperature_k.mean) * w * hm;
            let b_twin =
                sgn * mu_pm(pr.pressure_a_pa, pr.pressure_b_pa, pr.temperature_drain_k) * w * hm;
            // ideal torque D dp / 2 pi at the rig's measured port pressures instead of the
            // twin's (a replay sets the twin's load valve to the measured pressure, so the
            // twin's delivery pressure sits above it by its own load-valve override)
            let d_p = mp_dmax * p.angle_rad.mean.tan() / tan_max;
            let ideal_fix = d_p * ((pa - pb) - (pr.pressure_a_pa - pr.pressure_b_pa))
                / (2.0 * std::f64::consts::PI);
            // T = T_pred + fix - E0 b + E a  ->  base = T_pred + fix - E0 b, "a" enters negated
            (
                *p,
                p.torque_nm.mean,
                pr.torque_nm + ideal_fix - e0 * b_twin,
                -a_rig,
            )
        })
        .collect();
    fit_linear(
        WHAT,
        "pump.friction_coefficient_m3",
        "m^3",
        "N m",
        e0,
        &rows,
        "Levenberg-Marquardt on E_pm = E0 exp(theta): shaft torque at the settled points = twin prediction with the generated E_pm, plus the change of the Eq. 5 loss torque E mu w at the measured case temperature",
    )
}
