//! Pump wear-life constants (MODEL.md Eq. 18: `alpha`, `beta`, and the reference life that
//! fixes `p`) from the drift of the refitted leakage coefficient across recordings taken at
//! different accumulated hours.
//!
//! Wear law (the same as the emulator's, `rig_io::emulator::Wear`): Miner damage over the
//! operating log `D = sum_k h_k / L_h(dp_k, S_k)`, Eq. 18 life
//! `L_h = L_ref (dp / dp_ref)^-alpha (S / S_ref)^-beta` with the twin's reference point
//! (`pump.pressure_nominal_pa`, `pump.speed_nominal_rad_s`), and leakage growing linearly with
//! damage, `E_pv = E_new (1 + (r_eol - 1) D)`, `r_eol` the leakage ratio that defines end of
//! life (the series file states it). Unknowns `E_new, alpha, beta, L_ref`, all positive
//! (log-parametrised), fitted by Levenberg-Marquardt to the leakage coefficients refitted on
//! each recording, weighted by their standard errors (floored at 0.2 %).

use crate::error::CalibError;
use crate::fit::{least_squares, rms, LsqOptions};
use serde::{Deserialize, Serialize};

/// A block of the operating log.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LogBlock {
    pub hours: f64,
    /// Pressure difference, Pa.
    pub pressure_pa: f64,
    /// Shaft speed, rad/s.
    pub speed_rad_s: f64,
}

/// One recording of the series and the operation since the previous one.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SeriesPoint {
    /// MCAP file (relative to the series file).
    pub recording: String,
    /// Operating log since the previous recording (empty for the first).
    #[serde(default)]
    pub since_previous: Vec<LogBlock>,
}

/// A wear series (TOML).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WearSeries {
    #[serde(default)]
    pub description: String,
    /// Leakage ratio at end of life (the definition of a worn-out pump), > 1.
    pub end_of_life_leakage_ratio: f64,
    #[serde(default)]
    pub point: Vec<SeriesPoint>,
}

impl WearSeries {
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, CalibError> {
        let s: WearSeries = toml::from_str(text).map_err(|e| CalibError::BadInput {
            what: origin.into(),
            message: e.to_string(),
        })?;
        if !(s.end_of_life_leakage_ratio.is_finite() && s.end_of_life_leakage_ratio > 1.0) {
            return Err(CalibError::BadInput {
                what: origin.into(),
                message: format!(
                    "end_of_life_leakage_ratio = {}: must be > 1",
                    s.end_of_life_leakage_ratio
                ),
            });
        }
        for p in &s.point {
            for b in &p.since_previous {
                if !(b.hours.is_finite()
                    && b.hours >= 0.0
                    && b.pressure_pa.is_finite()
                    && b.pressure_pa > 0.0
                    && b.speed_rad_s.is_finite()
                    && b.speed_rad_s != 0.0)
                {
                    return Err(CalibError::BadInput { what: origin.into(), message: format!("{}: since_previous block {b:?}: hours >= 0, pressure_pa > 0 and speed_rad_s != 0 are required", p.recording) });
                }
            }
        }
        Ok(s)
    }
}

/// One point of the fitted series.
#[derive(Debug, Clone, Serialize)]
pub struct WearPoint {
    pub recording: String,
    pub hours: f64,
    pub leakage_coefficient_m3: f64,
    pub leakage_std_error: f64,
    pub model_m3: f64,
    pub damage: f64,
}

/// Result of the wear fit.
#[derive(Debug, Clone, Serialize)]
pub struct WearFit {
    pub alpha: f64,
    pub alpha_std_error: f64,
    pub alpha_before: f64,
    pub beta: f64,
    pub beta_std_error: f64,
    pub beta_before: f64,
    pub reference_life_h: f64,
    pub reference_life_std_error: f64,
    pub reference_life_before: f64,
    /// `p` of Eq. 18 in h Pa^alpha (rad/s)^beta.
    pub p_constant: f64,
    pub leakage_new_m3: f64,
    pub reference_pressure_pa: f64,
    pub reference_speed_rad_s: f64,
    pub end_of_life_leakage_ratio: f64,
    pub residual_rms_before: f64,
    pub residual_rms_after: f64,
    pub residual_unit: String,
    pub points: Vec<WearPoint>,
    pub method: String,
    pub evaluations: usize,
}

/// Fit the wear constants from per-recording leakage fits `(hours-ordered points, E, se(E))`.
pub fn fit_wear(
    series: &WearSeries,
    leak: &[(f64, f64)],
    reference_pressure_pa: f64,
    reference_speed_rad_s: f64,
    before: (f64, f64, f64),
) -> Result<WearFit, CalibError> {
    const WHAT: &str =
        "pump wear constants (life.pump_alpha, life.pump_beta, life.pump_reference_life_h)";
    let n = series.point.len();
    if n != leak.len() {
        return Err(CalibError::BadInput {
            what: "wear series".into(),
            message: format!("{} points but {} leakage fits", n, leak.len()),
        });
    }
    let blocks: Vec<&LogBlock> = series
        .point
        .iter()
        .flat_map(|p| p.since_previous.iter())
        .filter(|b| b.hours > 0.0)
        .collect();
    let distinct = |f: &dyn Fn(&LogBlock) -> f64| {
        let mut v: Vec<f64> = blocks.iter().map(|b| f(b)).collect();
        v.sort_by(|a, b| a.total_cmp(b));
        v.dedup_by(|a, b| (*a - *b).abs() <= 0.02 * b.abs());
        v.len()
    };
    let fix = "record the leakage (flow-pressure sweeps) at 5 or more accumulated hours, with the pump run at two or more pressures and two or more speeds between them, and list the operating log in the series file";
    if n < 5 {
        return Err(CalibError::MissingData {
            fit: WHAT.into(),
            missing: format!(
                "{n} recordings in the wear series (at least 5 are needed for 4 constants)"
            ),
            fix: fix.into(),
        });
    }
    if distinct(&|b| b.pressure_pa) < 2 || distinct(&|b| b.speed_rad_s.abs()) < 2 {
        return Err(CalibError::MissingData { fit: WHAT.into(), missing: format!("the operating log has {} distinct pressure(s) and {} distinct speed(s): alpha needs two or more pressures and beta two or more speeds", distinct(&|b| b.pressure_pa), distinct(&|b| b.speed_rad_s.abs())), fix: fix.into() });
    }
    let r = series.end_of_life_leakage_ratio;
    let hours: Vec<f64> = series
        .point
        .iter()
        .scan(0.0, |h, p| {
            *h += p.since_previous.iter().map(|b| b.hours).sum::<f64>();
            Some(*h)
        })
        .collect();
    let damage = |th: &[f64]| -> Vec<f64> {
        let (alpha, beta, lref) = (th[1].exp(), th[2].exp(), th[3].exp());
        let mut d = 0.0;
        series
            .point
            .iter()
            .map(|p| {
                for b in &p.since_previous {
                    let life = lref
                        * (b.pressure_pa / reference_pressure_pa).powf(-alpha)
                        * (b.speed_rad_s.abs() / reference_speed_rad_s).powf(-beta);
                    d += b.hours / life;
                }
                d
            })
            .collect()
    };
    let e_first = leak[0].0;
    let sig: Vec<f64> = leak.iter().map(|(e, se)| se.max(0.002 * e)).collect();
    let resid = |th: &[f64]| -> Option<Vec<f64>> {
        let e_new = e_first * th[0].exp();
        let d = damage(th);
        Some(
            leak.iter()
                .zip(&d)
                .zip(&sig)
                .map(|(((e, _), dk), s)| (e - e_new * (1.0 + (r - 1.0) * dk)) / s)
                .collect(),
        )
    };
    let (a0, b0, l0) = before;
    // start: the generated exponents, and L_ref from the total leakage growth
    let th_gen = [0.0, a0.max(0.1).ln(), b0.max(0.1).ln(), l0.ln()];
    let d_gen = damage(&th_gen).last().copied().unwrap_or(0.0);
    let growth = (leak[n - 1].0 / e_first - 1.0) / (r - 1.0);
    let l_start = if d_gen > 0.0 && growth > 0.0 {
        l0 * d_gen / growth
    } else {
        l0
    };
    let start = [0.0, a0.max(0.1).ln(), b0.max(0.1).ln(), l_start.ln()];
    let out = least_squares(
        &resid,
        None,
        &start,
        &LsqOptions {
            fd_step: 1e-6,
            patience: 200,
            ..Default::default()
        },
    )
    .map_err(|reason| CalibError::NotConverged {
        fit: WHAT.into(),
        reason,
        fix: fix.into(),
    })?;
    let th = &out.theta;
    let (alpha, beta, lref) = (th[1].exp(), th[2].exp(), th[3].exp());
    let e_new = e_first * th[0].exp();
    let d = damage(th);
    let before_r = resid(&[0.0, a0.max(1e-9).ln(), b0.max(1e-9).ln(), l0.ln()]).unwrap_or_default();
    Ok(WearFit {
        alpha,
        alpha_std_error: alpha * out.se_theta[1],
        alpha_before: a0,
        beta,
        beta_std_error: beta * out.se_theta[2],
        beta_before: b0,
        reference_life_h: lref,
        reference_life_std_error: lref * out.se_theta[3],
        reference_life_before: l0,
        p_constant: lref * reference_pressure_pa.powf(alpha) * reference_speed_rad_s.powf(beta),
        leakage_new_m3: e_new,
        reference_pressure_pa,
        reference_speed_rad_s,
        end_of_life_leakage_ratio: r,
        residual_rms_before: rms(&before_r),
        residual_rms_after: rms(&out.residuals),
        residual_unit: "leakage coefficient error in standard errors of the per-recording fit (-)".into(),
        points: series
            .point
            .iter()
            .zip(leak)
            .zip(&d)
            .zip(&hours)
            .map(|(((p, (e, se)), dk), h)| WearPoint { recording: p.recording.clone(), hours: *h, leakage_coefficient_m3: *e, leakage_std_error: *se, model_m3: e_new * (1.0 + (r - 1.0) * dk), damage: *dk })
            .collect(),
        method: "Levenberg-Marquardt on (ln E_new, ln alpha, ln beta, ln L_ref): leakage coefficient refitted on each recording vs the Eq. 18 Miner damage of the operating log".into(),
        evaluations: out.evaluations,
    })
}
