//! Ball-screw S-N line (MODEL.md Eq. 17) from fatigue test results combined with
//! rainflow-counted load spectra of recorded histories.
//!
//! The twin's line is the ISO 3408-5 form: a cycle of equivalent load `F_eq` that rolls the
//! screw `n_rev` revolutions does damage `n_rev (F_eq / F_ref)^k / N_ref` (`F_ref = Ca`,
//! `F_eq = F_amp / (1 - |F_mean| / F_max)` Goodman with `F_max = C0a`). Two kinds of tests:
//!
//! * constant amplitude: amplitude, mean and stroke (nut travel per half cycle) with the cycles
//!   to failure: `log10 N_rev = log10 N_ref - k log10(F_eq / F_ref)`;
//! * block (variable amplitude): a recorded load history (the twin's predicted screw force and
//!   nut position for one of the calibrated recordings, or a CSV file), scaled by a test load
//!   factor and repeated until failure: rainflow (ASTM E1049-85, residue as half cycles) gives
//!   the spectrum `{F_eq,i, n_rev,i}` and Miner's rule
//!   `log10 B = log10 N_ref - log10 sum_i n_rev,i (F_eq,i / F_ref)^k`.
//!
//! `k = e^t1`, `N_ref = e^t2` are fitted by Levenberg-Marquardt on the log10 lives (fatigue
//! scatter is log-normal), standard errors from the Jacobian.

use crate::error::CalibError;
use crate::fit::{least_squares, rms, LsqOptions};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use twin::life::{ball_screw_damage_by_cycle, BallScrewLife, SnLine};
use twin::params::ModelParams;
use twin::rainflow::ResiduePolicy;

/// A constant-amplitude fatigue test.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ConstantAmplitudeTest {
    /// Load amplitude, N.
    pub amplitude_n: f64,
    /// Mean load, N.
    #[serde(default)]
    pub mean_n: f64,
    /// Nut travel between the two load reversals of a cycle (stroke), m.
    pub stroke_m: f64,
    /// Load cycles to failure.
    pub cycles_to_failure: f64,
}

/// A block test: a recorded history repeated until failure.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BlockTest {
    /// Name (file stem) of a calibrated recording whose twin-predicted screw force and nut
    /// position are the block.
    #[serde(default)]
    pub recording: Option<String>,
    /// Or a CSV file with columns `force_n` and `nut_position_m` (relative to the campaign file).
    #[serde(default)]
    pub history: Option<String>,
    /// Test load factor applied to the force history, -.
    #[serde(default = "one")]
    pub force_scale: f64,
    /// Repeats of the block to failure.
    pub repeats_to_failure: f64,
}

fn one() -> f64 {
    1.0
}

/// A fatigue test campaign (TOML).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FatigueCampaign {
    #[serde(default)]
    pub description: String,
    /// Reference load F_ref, N (default: the screw's dynamic rating `screw.ca_n`).
    #[serde(default)]
    pub reference_force_n: Option<f64>,
    /// Goodman limit F_max, N (default: the static rating `screw.c0a_n`).
    #[serde(default)]
    pub goodman_limit_n: Option<f64>,
    #[serde(default)]
    pub constant_amplitude: Vec<ConstantAmplitudeTest>,
    #[serde(default)]
    pub block: Vec<BlockTest>,
}

impl FatigueCampaign {
    /// Parse a campaign file.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, CalibError> {
        let c: FatigueCampaign = toml::from_str(text).map_err(|e| CalibError::BadInput {
            what: origin.to_string(),
            message: e.to_string(),
        })?;
        for (i, t) in c.constant_amplitude.iter().enumerate() {
            for (n, v) in [
                ("amplitude_n", t.amplitude_n),
                ("stroke_m", t.stroke_m),
                ("cycles_to_failure", t.cycles_to_failure),
            ] {
                if !(v.is_finite() && v > 0.0) {
                    return Err(CalibError::BadInput {
                        what: origin.to_string(),
                        message: format!(
                            "[[constant_amplitude]] #{}: {n} = {v}: must be > 0",
                            i + 1
                        ),
                    });
                }
            }
        }
        for (i, b) in c.block.iter().enumerate() {
            if b.recording.is_some() == b.history.is_some() {
                return Err(CalibError::BadInput { what: origin.to_string(), message: format!("[[block]] #{}: give exactly one of `recording` (a calibrated recording's name) or `history` (a CSV file)", i + 1) });
            }
            if !(b.repeats_to_failure.is_finite()
                && b.repeats_to_failure > 0.0
                && b.force_scale.is_finite()
                && b.force_scale > 0.0)
            {
                return Err(CalibError::BadInput {
                    what: origin.to_string(),
                    message: format!(
                        "[[block]] #{}: repeats_to_failure and force_scale must be > 0",
                        i + 1
                    ),
                });
            }
        }
        Ok(c)
    }
}

/// A rainflow spectrum of one block: (F_eq, n_rev) per counted cycle.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Spectrum {
    pub source: String,
    pub cycles: usize,
    pub revolutions: f64,
    #[serde(skip)]
    pub terms: Vec<(f64, f64)>,
}

/// Rainflow spectrum of a force / nut-position history for screw `bs`, forces scaled.
pub fn spectrum(
    source: &str,
    force_n: &[f64],
    nut_position_m: &[f64],
    scale: f64,
    bs: &BallScrewLife,
) -> Result<Spectrum, CalibError> {
    let f: Vec<f64> = force_n.iter().map(|x| x * scale).collect();
    let bad = |e: twin::life::LifeError| CalibError::BadInput {
        what: source.to_string(),
        message: e.to_string(),
    };
    // damage with k = 1 and N_ref = 1 is n_rev F_eq / F_ref: the revolutions of each cycle
    let unit = BallScrewLife {
        sn: SnLine::Iso3408 {
            exponent: 1.0,
            reference_revolutions: 1.0,
        },
        ..*bs
    };
    let cyc = ball_screw_damage_by_cycle(&f, nut_position_m, &unit, ResiduePolicy::HalfCycles)
        .map_err(bad)?;
    let mut terms = Vec::with_capacity(cyc.len());
    for (c, d) in &cyc {
        let feq = bs.equivalent_force_n(c).map_err(bad)?;
        if feq > 0.0 && *d > 0.0 {
            terms.push((feq, d * bs.ca_n / feq));
        }
    }
    Ok(Spectrum {
        source: source.to_string(),
        cycles: cyc.len(),
        revolutions: terms.iter().map(|t| t.1).sum(),
        terms,
    })
}

/// Result of the S-N fit.
#[derive(Debug, Clone, Serialize)]
pub struct SnFit {
    /// Slope (life exponent) k, -.
    pub slope: f64,
    pub slope_std_error: f64,
    pub slope_before: f64,
    /// Intercept: revolutions to failure at F_eq = F_ref.
    pub reference_revolutions: f64,
    pub reference_revolutions_std_error: f64,
    pub reference_revolutions_before: f64,
    /// log10 of the intercept and its standard error.
    pub log10_intercept: f64,
    pub log10_intercept_std_error: f64,
    pub reference_force_n: f64,
    pub goodman_limit_n: f64,
    pub correlation: f64,
    /// RMS of the log10 life residuals with the generated and the fitted line.
    pub residual_rms_before: f64,
    pub residual_rms_after: f64,
    pub residual_unit: String,
    pub constant_amplitude_tests: usize,
    pub block_tests: usize,
    pub spectra: Vec<Spectrum>,
    pub method: String,
    pub evaluations: usize,
}

/// Fit the S-N line. `histories` maps a recording name to its (screw force, nut position)
/// history; `campaign_dir` resolves CSV histories.
pub fn fit_sn(
    c: &FatigueCampaign,
    mp: &ModelParams,
    histories: &BTreeMap<String, (Vec<f64>, Vec<f64>)>,
    campaign_dir: &std::path::Path,
) -> Result<SnFit, CalibError> {
    const WHAT: &str =
        "ball-screw S-N line (life.screw_sn_exponent, life.screw_sn_reference_revolutions)";
    let g = |n: &str| {
        mp.get(n).map_err(|e| CalibError::BadInput {
            what: "parameters".into(),
            message: e.to_string(),
        })
    };
    let f_ref = c.reference_force_n.unwrap_or(g("screw.ca_n")?);
    let f_max = c.goodman_limit_n.unwrap_or(g("screw.c0a_n")?);
    let lead = g("screw.lead_m")?;
    let bs = BallScrewLife {
        ca_n: f_ref,
        c0a_n: f_max,
        lead_m: lead,
        sn: SnLine::default(),
        goodman_limit_n: f_max,
    };
    let n_tests = c.constant_amplitude.len() + c.block.len();
    if n_tests < 3 {
        return Err(CalibError::MissingData { fit: WHAT.into(), missing: format!("{n_tests} fatigue test results (at least 3 are needed, at two or more load levels)"), fix: "give a fatigue campaign (--fatigue FILE.toml) with constant-amplitude and/or block tests to failure".into() });
    }
    // observations: (kind, log10 observed life, data)
    enum Obs {
        Ca { log_feq: f64, log_nrev: f64 },
        Block { spec: usize, log_b: f64 },
    }
    let mut obs = Vec::new();
    let mut spectra = Vec::new();
    for (i, t) in c.constant_amplitude.iter().enumerate() {
        if t.mean_n.abs() >= f_max {
            return Err(CalibError::BadInput {
                what: "fatigue campaign".into(),
                message: format!(
                    "[[constant_amplitude]] #{}: |mean| {} N reaches the Goodman limit {} N",
                    i + 1,
                    t.mean_n,
                    f_max
                ),
            });
        }
        let feq = t.amplitude_n / (1.0 - t.mean_n.abs() / f_max);
        let nrev = t.cycles_to_failure * 2.0 * t.stroke_m / lead;
        obs.push(Obs::Ca {
            log_feq: (feq / f_ref).log10(),
            log_nrev: nrev.log10(),
        });
    }
    for (i, b) in c.block.iter().enumerate() {
        let (name, force, pos) = if let Some(r) = &b.recording {
            let (f, x) = histories.get(r).ok_or_else(|| CalibError::MissingData {
                fit: WHAT.into(),
                missing: format!("[[block]] #{} refers to recording `{r}`, which is not among the inputs (inputs: {})", i + 1, histories.keys().cloned().collect::<Vec<_>>().join(", ")),
                fix: format!("pass {r}.mcap to calibrate, or give the block as a CSV `history`"),
            })?;
            (
                format!("recording {r} (twin screw force)"),
                f.clone(),
                x.clone(),
            )
        } else {
            let file = campaign_dir.join(b.history.as_deref().unwrap_or_default());
            let text = std::fs::read_to_string(&file).map_err(|e| CalibError::BadInput {
                what: file.display().to_string(),
                message: e.to_string(),
            })?;
            let f = twin::rainflow::parse_series(&text, Some("force_n")).map_err(|e| {
                CalibError::BadInput {
                    what: file.display().to_string(),
                    message: e.to_string(),
                }
            })?;
            let x = twin::rainflow::parse_series(&text, Some("nut_position_m")).map_err(|e| {
                CalibError::BadInput {
                    what: file.display().to_string(),
                    message: e.to_string(),
                }
            })?;
            (file.display().to_string(), f, x)
        };
        let s = spectrum(&name, &force, &pos, b.force_scale, &bs)?;
        if s.terms.is_empty() {
            return Err(CalibError::MissingData {
                fit: WHAT.into(),
                missing: format!(
                    "[[block]] #{}: the history {name} has no load cycles with nut travel",
                    i + 1
                ),
                fix: "use a history in which the screw moves under varying load".into(),
            });
        }
        obs.push(Obs::Block {
            spec: spectra.len(),
            log_b: b.repeats_to_failure.log10(),
        });
        spectra.push(s);
    }
    let levels: Vec<f64> = obs
        .iter()
        .filter_map(|o| {
            if let Obs::Ca { log_feq, .. } = o {
                Some(*log_feq)
            } else {
                None
            }
        })
        .collect();
    let spread = levels
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
            (a.min(v), b.max(v))
        });
    if c.block.is_empty() && !(spread.1 - spread.0 > 0.05) {
        return Err(CalibError::MissingData { fit: WHAT.into(), missing: "every constant-amplitude test is at the same equivalent load: the slope is not determined".into(), fix: "test at two or more load levels (a factor of 1.5 or more apart)".into() });
    }
    let ln10 = std::f64::consts::LN_10;
    let predict = |th: &[f64], o: &Obs| -> f64 {
        let (k, log_nref) = (th[0].exp(), th[1] / ln10);
        match o {
            Obs::Ca { log_feq, .. } => log_nref - k * log_feq,
            Obs::Block { spec, .. } => {
                let sum: f64 = spectra[*spec]
                    .terms
                    .iter()
                    .map(|(feq, nrev)| nrev * (feq / f_ref).powf(k))
                    .sum();
                log_nref - sum.log10()
            }
        }
    };
    let observed = |o: &Obs| match o {
        Obs::Ca { log_nrev, .. } => *log_nrev,
        Obs::Block { log_b, .. } => *log_b,
    };
    let resid = |th: &[f64]| -> Option<Vec<f64>> {
        Some(obs.iter().map(|o| observed(o) - predict(th, o)).collect())
    };
    let (k0, n0) = (
        g("life.screw_sn_exponent")?,
        g("life.screw_sn_reference_revolutions")?,
    );
    // start: a log-log line through the constant-amplitude tests where there are two or more
    let start = if levels.len() >= 2 && spread.1 - spread.0 > 0.05 {
        let pts: Vec<(f64, f64)> = obs
            .iter()
            .filter_map(|o| {
                if let Obs::Ca { log_feq, log_nrev } = o {
                    Some((*log_feq, *log_nrev))
                } else {
                    None
                }
            })
            .collect();
        let n = pts.len() as f64;
        let (mx, my) = (
            pts.iter().map(|p| p.0).sum::<f64>() / n,
            pts.iter().map(|p| p.1).sum::<f64>() / n,
        );
        let sxy: f64 = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
        let sxx: f64 = pts.iter().map(|p| (p.0 - mx) * (p.0 - mx)).sum();
        let k = (-sxy / sxx).max(0.5);
        [k.ln(), (my + k * mx) * ln10]
    } else {
        [k0.ln(), n0.ln()]
    };
    let out = least_squares(
        &resid,
        None,
        &start,
        &LsqOptions {
            fd_step: 1e-6,
            ..Default::default()
        },
    )
    .map_err(|reason| CalibError::NotConverged {
        fit: WHAT.into(),
        reason,
        fix: "add tests at more load levels".into(),
    })?;
    let before = resid(&[k0.ln(), n0.ln()]).unwrap_or_default();
    let k = out.theta[0].exp();
    let nref = out.theta[1].exp();
    Ok(SnFit {
        slope: k,
        slope_std_error: k * out.se_theta[0],
        slope_before: k0,
        reference_revolutions: nref,
        reference_revolutions_std_error: nref * out.se_theta[1],
        reference_revolutions_before: n0,
        log10_intercept: nref.log10(),
        log10_intercept_std_error: out.se_theta[1] / ln10,
        reference_force_n: f_ref,
        goodman_limit_n: f_max,
        correlation: out.correlation[1],
        residual_rms_before: rms(&before),
        residual_rms_after: rms(&out.residuals),
        residual_unit: "log10 of the life (revolutions or block repeats)".into(),
        constant_amplitude_tests: c.constant_amplitude.len(),
        block_tests: c.block.len(),
        spectra,
        method: "Levenberg-Marquardt on (ln k, ln N_ref) of the log10 lives: constant-amplitude tests directly, block tests through the Miner sum over their rainflow spectra".into(),
        evaluations: out.evaluations,
    })
}
