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

//! Pump loss forms (MODEL.md Eq. 4 and Eq. 5 with the forms agreed in issue 13) from the
//! settled points of flow sweeps.
//!
//! Method (grey-box, equation error around the twin): at each settled point `i` the twin's
//! prediction with the generated parameters (`Q_pred`, `T_pred`, from the same replay as
//! `evdp replay`) already carries everything the rig does not measure (drain pressure,
//! compressibility of the delivered flow, the ideal flow and torque). It is first moved to the
//! rig's measured conditions (angle, port pressures, case temperature for the viscosity), then
//! every loss term enters linearly around its generated value:
//!
//! ```text
//! Q_i = Q_base,i + (g - 1) Q_geo,i - dalpha s_i D' |w|/2pi - (E_pv - E_pv,0) dp g_v/mu(T_case)
//!       - E_pv,0 dp (k_v - k_v,0)(x - 1)/mu - (E_pt - E_pt,0) sqrt(2 dp/rho) - (kappa - 1) Q_comp,i
//! T_i = T_base,i + (E_pm - E_pm,0) mu_pm |w| h_m + E_pm,0 mu_pm |w| (k_m - k_m,0)(x - 1)
//!       + (C_f - C_f,0) |D| |dp|/2pi + (T_c - T_c,0) sgn w
//! ```
//!
//! with `g` = `pump.displacement_gain`, `dalpha` = `swash.angle_sensor_offset_rad` (the sensor
//! reads the true angle plus this offset), `E_pt` = `pump.turbulent_leakage_coefficient_m2`,
//! `kappa` a factor on the twin's own compressibility loss `Q_comp = Q_geo (1 - rho_low/rho_high)`
//! (a diagnostic with no twin parameter: it is reported, never put in the overlay; with a
//! temperature slope `kappa_T (T - T_mean)` where several temperatures identify it), `dp` the
//! delivering port's pressure above the drain, `mu` the gap viscosity at the *measured* case
//! temperature (so recordings at several oil temperatures tell the laminar term, which goes
//! with 1/mu, from the turbulent one, which does not). [`crate::forms`] chooses the terms
//! (AICc over every subset, E_pv and E_pm always in), gives each a block-bootstrap interval and
//! tests the residuals for lack of fit. The torque fit starts from the flow fit's displacement
//! gain and angle offset (they change the ideal torque the same way).

use crate::error::CalibError;
use crate::fit::rms;
use crate::forms::{self, LinearFit, LinearProblem, Term};
use crate::steady::SteadyPoint;
use serde::Serialize;
use std::f64::consts::PI;
use twin::params::ModelParams;

/// One point's residual before and after the fit.
#[derive(Debug, Clone, Serialize)]
pub struct PointResidual {
    pub recording: String,
    pub angle_rad: f64,
    pub pressure_pa: f64,
    pub case_temperature_k: f64,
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
    /// Larger of the bootstrap's standard deviation and the Jacobian standard error.
    pub std_error: f64,
    /// 95 % interval and how it was made (CONTRACT.md section 5).
    pub ci95: [f64; 2],
    pub ci_method: String,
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

fn param(mp: &ModelParams, n: &str) -> Result<f64, CalibError> {
    mp.get(n).map_err(|e| CalibError::BadInput {
        what: "parameters".into(),
        message: e.to_string(),
    })
}

/// A parameter the twin may not have yet (a newer loss form): its value, or `default` and
/// false when absent.
fn param_or(mp: &ModelParams, n: &str, default: f64) -> (f64, bool) {
    match mp.get(n) {
        Ok(v) => (v, true),
        Err(_) => (default, false),
    }
}

fn coefficient_fit(
    lf: &LinearFit,
    name: &str,
    residual_unit: &str,
    pts: &[&SteadyPoint],
    measured: &[f64],
    method: &str,
) -> Result<CoefficientFit, CalibError> {
    let f = lf.get(name).ok_or_else(|| CalibError::NotConverged {
        fit: name.into(),
        reason: "the required term is missing from the chosen model".into(),
        fix: "internal".into(),
    })?;
    let maxabs = |v: &[f64]| v.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    Ok(CoefficientFit {
        parameter: name.into(),
        unit: f.unit.clone(),
        value: f.value,
        std_error: f.std_error,
        ci95: f.ci95,
        ci_method: f.ci_method.clone(),
        before: f.before,
        after: f.after,
        relative_change: f.value / f.before - 1.0,
        residual_rms_before: rms(&lf.residuals_before),
        residual_rms_after: rms(&lf.residuals),
        residual_max_before: maxabs(&lf.residuals_before),
        residual_max_after: maxabs(&lf.residuals),
        residual_unit: residual_unit.into(),
        points: lf.points,
        method: method.into(),
        evaluations: lf.model_selection.candidates.len() * (1 + lf.bootstrap_replicates),
        termination: "linear least squares (normal equations, Cholesky)".into(),
        residuals: pts
            .iter()
            .zip(measured)
            .zip(lf.residuals_before.iter().zip(&lf.residuals))
            .map(|((p, y), (b, a))| PointResidual {
                recording: p.recording.clone(),
                angle_rad: p.angle_rad.mean,
                pressure_pa: p.p_high_pa(),
                case_temperature_k: p.case_temperature_k.mean,
                measured: *y,
                before: *b,
                after: *a,
            })
            .collect(),
    })
}

fn seed_of(pts: &[&SteadyPoint]) -> u64 {
    // deterministic for the same data, independent of thread count
    pts.iter().fold(0xC0FFEE_u64, |h, p| {
        h.rotate_left(7) ^ p.flow_m3_s.mean.to_bits() ^ p.angle_rad.mean.to_bits()
    })
}

/// Fit the flow loss forms (E_pv always; gain, angle offset, E_pt, k_v and the compressibility
/// factor where the data identify them) from settled flow points.
pub fn fit_flow(
    points: &[SteadyPoint],
    mp: &ModelParams,
) -> Result<(LinearFit, CoefficientFit), CalibError> {
    fit_flow_forms(points, mp, false)
}

/// [`fit_flow`], or with `leakage_only` E_pv alone (every other form held at the model's value).
fn fit_flow_forms(
    points: &[SteadyPoint],
    mp: &ModelParams,
    leakage_only: bool,
) -> Result<(LinearFit, CoefficientFit), CalibError> {
    const WHAT: &str = "pump flow forms (E_pv, Eq. 4)";
    let e0 = param(mp, "pump.leakage_coefficient_m3")?;
    let k_v = param(mp, "pump.leakage_displacement_slope")?;
    let tan_max = param(mp, "pump.swash_angle_max_rad")?.tan();
    let d_max = param(mp, "pump.displacement_max_m3_per_rev")?;
    let (ept0, has_ept) = param_or(mp, "pump.turbulent_leakage_coefficient_m2", 0.0);
    let (g0, has_g) = param_or(mp, "pump.displacement_gain", 1.0);
    let (da0, has_da) = param_or(mp, "swash.angle_sensor_offset_rad", 0.0);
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
    let d_per_tan = d_max / tan_max;
    let n = pts.len();
    let (mut z, mut y) = (Vec::with_capacity(n), Vec::with_capacity(n));
    let mut cols: [Vec<f64>; 7] = Default::default();
    let mut se = Vec::with_capacity(n);
    let mut q_ref = 0.0f64;
    let mut v_ref = 0.0f64;
    for p in &pts {
        let pr = p
            .predicted
            .unwrap_or_else(crate::steady::PredictedPoint::nan);
        let p_hi = p.p_high_pa();
        let p_lo = p.p_low_pa();
        let p_dr = pr.pressure_drain_pa;
        let t_case = p.case_temperature_k.mean;
        let a_m = p.angle_rad.mean;
        let w = p.shaft_speed_rad_s.mean.abs();
        // the twin's geometric flow at the measured angle (its sensor reading) and at its own
        let geo = |a: f64| g0 * d_per_tan * (a - da0).tan().abs() * w / (2.0 * PI);
        let q_geo = geo(a_m);
        let x = (a_m - da0).tan().abs() / tan_max;
        let gv = 1.0 + k_v * (x - 1.0);
        let dp = p_hi - p_dr;
        let mu_rig = fluid.viscosity(0.5 * (p_hi + p_dr), t_case);
        let p_hi_twin = pr.pressure_a_pa.max(pr.pressure_b_pa);
        let mu_twin = fluid.viscosity(0.5 * (p_hi_twin + p_dr), pr.temperature_drain_k);
        let rho_hi = fluid.density(p_hi, t_case);
        let turb = |dp: f64, rho: f64| (2.0 * dp.max(0.0) / rho).sqrt();
        let rho_twin = fluid.density(p_hi_twin, pr.temperature_drain_k);
        let x_twin = (pr.angle_rad - da0).tan().abs() / tan_max;
        let gv_twin = 1.0 + k_v * (x_twin - 1.0);
        // the twin moved to the rig's conditions
        let base = pr.flow_m3_s
            + (q_geo - geo(pr.angle_rad))
            + e0 * ((p_hi_twin - p_dr) * gv_twin / mu_twin - dp * gv / mu_rig)
            + ept0 * (turb(p_hi_twin - p_dr, rho_twin) - turb(dp, rho_hi));
        let q_comp = q_geo * (1.0 - fluid.density(p_lo, t_case) / rho_hi);
        let yi = p.flow_m3_s.mean;
        y.push(yi);
        z.push(yi - base);
        cols[0].push(-dp * gv / mu_rig);
        cols[1].push(q_geo / g0);
        cols[2].push(-a_m.signum() * g0 * d_per_tan * w / (2.0 * PI) / (a_m - da0).cos().powi(2));
        cols[3].push(-turb(dp, rho_hi));
        cols[4].push(-e0 * dp * (x - 1.0) / mu_rig);
        cols[5].push(-q_comp);
        cols[6].push(-q_comp * t_case);
        se.push(p.flow_m3_s.se);
        q_ref = q_ref.max(q_geo);
        v_ref = v_ref.max(turb(dp, rho_hi));
    }
    if z.iter()
        .chain(cols.iter().flatten())
        .any(|v| !v.is_finite())
    {
        return Err(CalibError::MissingData { fit: WHAT.into(), missing: "a settled point lacks a finite measured pressure, case temperature or twin prediction".into(), fix: fix.into() });
    }
    let [c0, c1, c2, c3, c4, c5, mut c6] = cols;
    // the compressibility loss's temperature slope about the mean case temperature
    let t_mean = pts.iter().map(|p| p.case_temperature_k.mean).sum::<f64>() / n as f64;
    for (v, c) in c6.iter_mut().zip(&c5) {
        *v -= c * t_mean;
    }
    let t = |name: &str,
             unit: &str,
             before: f64,
             column: Vec<f64>,
             required: bool,
             plausible: (f64, f64),
             in_twin: bool| Term {
        parameter: name.into(),
        unit: unit.into(),
        before,
        column,
        required,
        plausible,
        in_twin,
    };
    let mut terms = vec![t(
        "pump.leakage_coefficient_m3",
        "m^3",
        e0,
        c0,
        true,
        (0.2 * e0, 5.0 * e0),
        true,
    )];
    if has_g {
        terms.push(t(
            "pump.displacement_gain",
            "-",
            g0,
            c1,
            false,
            (0.8, 1.2),
            true,
        ));
    }
    if has_da {
        terms.push(t(
            "swash.angle_sensor_offset_rad",
            "rad",
            da0,
            c2,
            false,
            (-2f64.to_radians(), 2f64.to_radians()),
            true,
        ));
    }
    // up to a fifth of the largest geometric flow at the largest pressure; identified also
    // where the twin has no turbulent term (then reported, not put into the overlay)
    terms.push(t(
        "pump.turbulent_leakage_coefficient_m2",
        "m^2",
        ept0,
        c3,
        false,
        (0.0, 0.2 * q_ref / v_ref.max(1e-9)),
        has_ept,
    ));
    terms.push(t(
        "pump.leakage_displacement_slope",
        "-",
        k_v,
        c4,
        false,
        (-2.0, 0.95),
        true,
    ));
    terms.push(t(
        "flow.compressibility_factor",
        "-",
        1.0,
        c5,
        false,
        (-1.0, 3.0),
        false,
    ));
    terms.push(t(
        "flow.compressibility_temperature_slope_per_k",
        "1/K",
        0.0,
        c6,
        false,
        (-0.05, 0.05),
        false,
    ));
    if leakage_only {
        terms.retain(|t| t.required);
    }
    let problem = LinearProblem {
        fit: "flow".into(),
        z,
        terms,
        pure_se: se,
        covariates: vec![
            (
                "angle".into(),
                pts.iter().map(|p| p.angle_rad.mean.abs()).collect(),
            ),
            (
                "pressure".into(),
                pts.iter().map(|p| p.p_high_pa()).collect(),
            ),
            (
                "temperature".into(),
                pts.iter().map(|p| p.case_temperature_k.mean).collect(),
            ),
        ],
        seed: seed_of(&pts),
    };
    // pure-error floor: 1e-4 of the largest flow (a flow meter's resolution)
    let lf = forms::fit(&problem, 1e-4 * q_ref).map_err(|reason| CalibError::NotConverged {
        fit: WHAT.into(),
        reason,
        fix: format!("{fix}; check that the recording's params.toml is the twin the rig was built from and that the flow sensors are scaled in SI units"),
    })?;
    let cf = coefficient_fit(&lf, "pump.leakage_coefficient_m3", "m^3/s", &pts, &y, "linear least squares around the twin on the flow loss forms chosen by AICc (E_pv always; displacement gain, angle-sensor offset, turbulent leakage, leakage displacement slope, compressibility factor where identified); 95 % interval by a bootstrap over set points with the selection repeated in each replicate")?;
    Ok((lf, cf))
}

/// Fit the leakage coefficient E_pv (Eq. 4) alone from settled flow points, every other flow
/// form held at the model's value: the wear series tracks the growth of E_pv from recording to
/// recording, which the optional forms (chosen per recording) would otherwise absorb.
pub fn fit_leakage(points: &[SteadyPoint], mp: &ModelParams) -> Result<CoefficientFit, CalibError> {
    fit_flow_forms(points, mp, true).map(|x| x.1)
}

/// Fit the torque loss forms (E_pm always; C_f, T_c and k_m where identified) from settled
/// points with measured shaft torque; `flow` (the flow fit) supplies the displacement gain and
/// angle offset the ideal torque follows.
pub fn fit_torque(
    points: &[SteadyPoint],
    mp: &ModelParams,
    flow: Option<&LinearFit>,
) -> Result<(LinearFit, CoefficientFit), CalibError> {
    const WHAT: &str = "pump torque forms (E_pm, Eq. 5)";
    let e0 = param(mp, "pump.friction_coefficient_m3")?;
    let k_m = param(mp, "pump.friction_displacement_slope")?;
    let cf0 = param(mp, "pump.friction_pressure_coeff")?;
    let tc0 = param(mp, "pump.friction_constant_nm")?;
    let d_max = param(mp, "pump.displacement_max_m3_per_rev")?;
    let tan_max = param(mp, "pump.swash_angle_max_rad")?.tan();
    let (g0, _) = param_or(mp, "pump.displacement_gain", 1.0);
    let (da0, _) = param_or(mp, "swash.angle_sensor_offset_rad", 0.0);
    let g1 = flow
        .and_then(|f| f.value("pump.displacement_gain"))
        .unwrap_or(g0);
    let da1 = flow
        .and_then(|f| f.value("swash.angle_sensor_offset_rad"))
        .unwrap_or(da0);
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
    let d_per_tan = d_max / tan_max;
    let n = pts.len();
    let (mut z, mut y, mut se) = (
        Vec::with_capacity(n),
        Vec::with_capacity(n),
        Vec::with_capacity(n),
    );
    let mut cols: [Vec<f64>; 4] = Default::default();
    let mut t_ref = 0.0f64;
    for p in &pts {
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
        let sgn = p.shaft_speed_rad_s.mean.signum();
        let disp = |g: f64, da: f64, a: f64| g * d_per_tan * (a - da).tan();
        let d_rig = disp(g1, da1, p.angle_rad.mean);
        let d_twin = disp(g0, da0, pr.angle_rad);
        let x = (d_rig / d_max).abs();
        let x_twin = (d_twin / d_max).abs();
        let hm = 1.0 + k_m * (x - 1.0);
        let hm_twin = 1.0 + k_m * (x_twin - 1.0);
        let mu_r = mu_pm(pa, pb, p.case_temperature_k.mean);
        let mu_t = mu_pm(pr.pressure_a_pa, pr.pressure_b_pa, pr.temperature_drain_k);
        let (dp_r, dp_t) = (pa - pb, pr.pressure_a_pa - pr.pressure_b_pa);
        // the twin moved to the rig's measured angle, pressures, temperature and to the flow
        // fit's displacement: ideal torque, E_pm and C_f terms
        let base = pr.torque_nm
            + (d_rig * dp_r - d_twin * dp_t) / (2.0 * PI)
            + sgn * e0 * (mu_r * w * hm - mu_t * w * hm_twin)
            + sgn * cf0 * (d_rig.abs() * dp_r.abs() - d_twin.abs() * dp_t.abs()) / (2.0 * PI);
        let yi = p.torque_nm.mean;
        y.push(yi);
        z.push(yi - base);
        cols[0].push(sgn * mu_r * w * hm);
        cols[1].push(sgn * d_rig.abs() * dp_r.abs() / (2.0 * PI));
        cols[2].push(sgn);
        cols[3].push(sgn * e0 * mu_r * w * (x - 1.0));
        se.push(p.torque_nm.se);
        t_ref = t_ref.max((d_rig * dp_r / (2.0 * PI)).abs());
    }
    if z.iter()
        .chain(cols.iter().flatten())
        .any(|v| !v.is_finite())
    {
        return Err(CalibError::MissingData { fit: WHAT.into(), missing: "a settled point lacks a finite measured torque, pressure, case temperature or twin prediction".into(), fix: "check the recording's shaft_torque and pressures".into() });
    }
    let [c0, c1, c2, c3] = cols;
    let t = |name: &str,
             unit: &str,
             before: f64,
             column: Vec<f64>,
             required: bool,
             plausible: (f64, f64)| Term {
        parameter: name.into(),
        unit: unit.into(),
        before,
        column,
        required,
        plausible,
        in_twin: true,
    };
    let problem = LinearProblem {
        fit: "torque".into(),
        z,
        terms: vec![
            t(
                "pump.friction_coefficient_m3",
                "m^3",
                e0,
                c0,
                true,
                (0.2 * e0, 5.0 * e0),
            ),
            t(
                "pump.friction_pressure_coeff",
                "-",
                cf0,
                c1,
                false,
                (0.0, 0.2),
            ),
            t(
                "pump.friction_constant_nm",
                "N m",
                tc0,
                c2,
                false,
                (0.0, 0.2 * t_ref.max(1e-9)),
            ),
            t(
                "pump.friction_displacement_slope",
                "-",
                k_m,
                c3,
                false,
                (-2.0, 0.95),
            ),
        ],
        pure_se: se,
        covariates: vec![
            (
                "angle".into(),
                pts.iter().map(|p| p.angle_rad.mean.abs()).collect(),
            ),
            (
                "pressure".into(),
                pts.iter().map(|p| p.p_high_pa()).collect(),
            ),
            (
                "temperature".into(),
                pts.iter().map(|p| p.case_temperature_k.mean).collect(),
            ),
        ],
        seed: seed_of(&pts) ^ 0x7042,
    };
    let lf = forms::fit(&problem, 1e-4 * t_ref).map_err(|reason| CalibError::NotConverged {
        fit: WHAT.into(),
        reason,
        fix: "check that the recording's params.toml is the twin the rig was built from and that the torque sensor is scaled in N m".into(),
    })?;
    let cf = coefficient_fit(&lf, "pump.friction_coefficient_m3", "N m", &pts, &y, "linear least squares around the twin on the torque loss forms chosen by AICc (E_pm always; pressure-proportional C_f, Coulomb T_c, friction displacement slope where identified); 95 % interval by a bootstrap over set points with the selection repeated in each replicate")?;
    Ok((lf, cf))
}

/// Fit the friction coefficient E_pm (Eq. 5) from settled points with measured shaft torque.
pub fn fit_friction(
    points: &[SteadyPoint],
    mp: &ModelParams,
) -> Result<CoefficientFit, CalibError> {
    fit_torque(points, mp, None).map(|x| x.1)
}
