//! `evdp calibrate`: every fit the inputs support, the fitted-parameter overlay, the summary.

use crate::data::{replay_resampled_follow, Prediction, RigData};
use crate::error::CalibError;
use crate::forms::{
    join_lack_of_fit, Correlation, Fitted, Held, LackOfFit, LinearFit, ModelSelection,
};
use crate::frf::detect_dwells;
use crate::motor::{fit_motor, with_servo, MotorFit, MotorFitOptions};
use crate::pump::{fit_flow, fit_leakage, fit_torque, CoefficientFit};
use crate::sn::{fit_sn, FatigueCampaign, SnFit};
use crate::steady::{detect, SteadyOptions, SteadyPoint};
use crate::wear::{fit_wear, WearFit, WearSeries};
use rayon::prelude::*;
use rig_io::follow::FollowOptions;
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;
use twin::params::{config_toml, estimate, Config, ModelParams};

/// The fits `calibrate` knows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum FitKind {
    Leakage,
    Friction,
    Motor,
    Sn,
    Wear,
}

impl FitKind {
    pub const ALL: [FitKind; 5] = [
        FitKind::Leakage,
        FitKind::Friction,
        FitKind::Motor,
        FitKind::Sn,
        FitKind::Wear,
    ];
    pub fn name(self) -> &'static str {
        match self {
            FitKind::Leakage => "leakage",
            FitKind::Friction => "friction",
            FitKind::Motor => "motor",
            FitKind::Sn => "sn",
            FitKind::Wear => "wear",
        }
    }
    /// Parse `auto`, `all` or a comma list of names. `None` = auto.
    pub fn parse_list(s: &str) -> Result<Option<Vec<FitKind>>, CalibError> {
        match s.trim() {
            "auto" => Ok(None),
            "all" => Ok(Some(Self::ALL.to_vec())),
            list => list
                .split(',')
                .map(|x| {
                    let x = x.trim();
                    Self::ALL
                        .iter()
                        .copied()
                        .find(|k| k.name() == x)
                        .ok_or_else(|| CalibError::BadInput {
                            what: "--fit".into(),
                            message: format!(
                                "unknown fit `{x}` (valid: auto, all, or a comma list of {})",
                                Self::ALL
                                    .iter()
                                    .map(|k| k.name())
                                    .collect::<Vec<_>>()
                                    .join(", ")
                            ),
                        })
                })
                .collect::<Result<Vec<_>, _>>()
                .map(Some),
        }
    }
}

/// Options of `calibrate`.
#[derive(Debug, Clone)]
pub struct CalibrateOptions {
    /// Requested fits (`None`: every fit the inputs support; a requested fit that cannot be
    /// done is an error).
    pub fits: Option<Vec<FitKind>>,
    pub steady: SteadyOptions,
    pub motor: MotorFitOptions,
    /// Replays resample the inputs to at least this rate (command by cubic interpolation).
    pub replay_rate_hz: f64,
    pub fatigue: Option<(FatigueCampaign, PathBuf)>,
    pub wear: Option<(WearSeries, PathBuf)>,
    /// Which measured signals the calibration's replays follow (`--follow`, as replay; the
    /// motor fit's segments use this, not `motor.follow`).
    pub follow: FollowOptions,
}

impl Default for CalibrateOptions {
    fn default() -> Self {
        CalibrateOptions {
            fits: None,
            steady: SteadyOptions::default(),
            motor: MotorFitOptions::default(),
            replay_rate_hz: 1000.0,
            fatigue: None,
            wear: None,
            follow: FollowOptions::default(),
        }
    }
}

/// A recording replayed through the twin.
#[derive(Debug, Clone)]
pub struct Replayed {
    pub data: RigData,
    pub pred: Prediction,
}

/// Replay recordings through the twin built from `mp` (in parallel), following what a bench
/// measures (the default follow options, as `evdp replay`).
pub fn replay_all(
    data: Vec<RigData>,
    mp: &ModelParams,
    rate_hz: f64,
) -> Result<Vec<Replayed>, CalibError> {
    replay_all_follow(data, mp, rate_hz, FollowOptions::default())
}

/// [`replay_all`] with the follow options `follow` (`--follow`).
pub fn replay_all_follow(
    data: Vec<RigData>,
    mp: &ModelParams,
    rate_hz: f64,
    follow: FollowOptions,
) -> Result<Vec<Replayed>, CalibError> {
    data.into_par_iter()
        .map(|d| {
            let pred = replay_resampled_follow(mp, &d.samples, rate_hz, &d.name, follow)?;
            Ok(Replayed { data: d, pred })
        })
        .collect()
}

/// A fit that was not done, and why.
#[derive(Debug, Clone, Serialize)]
pub struct NotFitted {
    pub fit: String,
    pub reason: String,
}

/// What each input contributed.
#[derive(Debug, Clone, Serialize)]
pub struct InputInfo {
    pub name: String,
    pub origin: String,
    pub samples: usize,
    pub duration_s: f64,
    pub rate_hz: f64,
    pub steady_points: usize,
    pub sine_dwells: usize,
}

/// The pump coefficients (CONTRACT.md `pump.leakage_coefficient_m3`, `pump.friction_coefficient_m3`).
#[derive(Debug, Clone, Serialize, Default)]
pub struct PumpFits {
    #[serde(skip_serializing_if = "Option::is_none")]
    pub leakage_coefficient_m3: Option<CoefficientFit>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub friction_coefficient_m3: Option<CoefficientFit>,
    /// The other fitted loss-form parameters, by parameter name (CONTRACT.md section 5 keys).
    #[serde(flatten)]
    pub fitted: BTreeMap<String, Fitted>,
    /// Parameters of the forms that the recordings did not identify (held at their value).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub held: Vec<Held>,
    /// The chosen terms of both fits; candidates of both fits (their `parameters` name the fit's
    /// terms), criterion AICc; `flow` and `torque` in `fits` have each fit's own selection.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub model_selection: Option<ModelSelection>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub correlation: Option<Correlation>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub lack_of_fit: Option<LackOfFit>,
    /// The flow and torque fits in full.
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    pub fits: BTreeMap<String, LinearFit>,
}

impl PumpFits {
    /// Fill the block-level keys from the fits in `fits`.
    fn finish(&mut self) {
        let parts: Vec<&LinearFit> = ["flow", "torque"]
            .iter()
            .filter_map(|k| self.fits.get(*k))
            .collect();
        if parts.is_empty() {
            return;
        }
        let mut chosen = Vec::new();
        let mut candidates = Vec::new();
        let mut names = Vec::new();
        let mut blocks = Vec::new();
        for f in &parts {
            chosen.extend(f.model_selection.chosen.iter().cloned());
            candidates.extend(f.model_selection.candidates.iter().cloned());
            names.extend(f.correlation.names.iter().cloned());
            blocks.push(&f.correlation.matrix);
            for x in &f.fitted {
                let short = x.parameter.as_str();
                if short != "pump.leakage_coefficient_m3" && short != "pump.friction_coefficient_m3"
                {
                    self.fitted.insert(x.parameter.clone(), x.clone());
                }
            }
            self.held.extend(f.held.iter().cloned());
        }
        // block-diagonal: the flow and torque fits use disjoint data columns
        let n = names.len();
        let mut matrix = vec![vec![0.0; n]; n];
        let mut o = 0;
        for b in blocks {
            for (i, row) in b.iter().enumerate() {
                for (j, v) in row.iter().enumerate() {
                    matrix[o + i][o + j] = *v;
                }
            }
            o += b.len();
        }
        self.model_selection = Some(ModelSelection {
            chosen,
            candidates,
            criterion: "AICc".into(),
        });
        self.correlation = Some(Correlation { names, matrix });
        let lof: Vec<(&str, &LackOfFit)> = parts
            .iter()
            .map(|f| (f.fit.as_str(), &f.lack_of_fit))
            .collect();
        self.lack_of_fit = Some(join_lack_of_fit(&lof));
    }
}

/// Result of `calibrate` (serialised as its summary JSON).
#[derive(Debug, Clone, Serialize)]
pub struct Calibration {
    pub pump: PumpFits,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub motor: Option<MotorFit>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ball_screw_sn: Option<SnFit>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub pump_wear: Option<WearFit>,
    pub not_fitted: Vec<NotFitted>,
    /// The fitted values as `[overrides]` of the parameter set (SI).
    pub overrides: BTreeMap<String, f64>,
    pub inputs: Vec<InputInfo>,
    pub steady_points: Vec<SteadyPoint>,
    pub timing_s: BTreeMap<String, f64>,
    /// The parameter set the fits started from (name and origin).
    pub base_parameters: String,
}

fn wanted(opts: &CalibrateOptions, k: FitKind) -> bool {
    opts.fits.as_ref().is_none_or(|v| v.contains(&k))
}

fn explicit(opts: &CalibrateOptions, k: FitKind) -> bool {
    opts.fits.as_ref().is_some_and(|v| v.contains(&k))
}

/// Run the calibration on replayed inputs (`mp` = the parameter set the replays used).
pub fn calibrate(
    inputs: &[Replayed],
    mp: &ModelParams,
    opts: &CalibrateOptions,
) -> Result<Calibration, CalibError> {
    let mut timing = BTreeMap::new();
    let mut not_fitted = Vec::new();
    let mut record =
        |kind: FitKind, e: CalibError, opts: &CalibrateOptions| -> Result<(), CalibError> {
            if explicit(opts, kind) {
                return Err(e);
            }
            not_fitted.push(NotFitted {
                fit: kind.name().into(),
                reason: e.to_string(),
            });
            Ok(())
        };
    // steady points from every input
    let t0 = Instant::now();
    let mut steady: Vec<SteadyPoint> = Vec::new();
    let mut infos = Vec::new();
    for r in inputs {
        let pts = detect(&r.data, Some(&r.pred), &opts.steady);
        let dwells = detect_dwells(&r.data.t_s, &r.data.column(crate::data::Signal::AngleCmd));
        infos.push(InputInfo {
            name: r.data.name.clone(),
            origin: r.data.origin.clone(),
            samples: r.data.len(),
            duration_s: r.data.duration_s(),
            rate_hz: 1.0 / r.data.sample_interval_s(),
            steady_points: pts.len(),
            sine_dwells: dwells.len(),
        });
        steady.extend(pts);
    }
    timing.insert("steady_detection".into(), t0.elapsed().as_secs_f64());
    let mut pump = PumpFits::default();
    let mut overrides = BTreeMap::new();
    let t1 = Instant::now();
    let mut flow_fit = None;
    if wanted(opts, FitKind::Leakage) {
        match fit_flow(&steady, mp) {
            Ok((lf, f)) => {
                for x in lf.fitted.iter().filter(|x| x.in_twin) {
                    overrides.insert(x.parameter.clone(), x.value);
                }
                pump.leakage_coefficient_m3 = Some(f);
                pump.fits.insert("flow".into(), lf.clone());
                flow_fit = Some(lf);
            }
            Err(e) => record(FitKind::Leakage, e, opts)?,
        }
    }
    if wanted(opts, FitKind::Friction) {
        match fit_torque(&steady, mp, flow_fit.as_ref()) {
            Ok((lf, f)) => {
                for x in lf.fitted.iter().filter(|x| x.in_twin) {
                    overrides.insert(x.parameter.clone(), x.value);
                }
                pump.friction_coefficient_m3 = Some(f);
                pump.fits.insert("torque".into(), lf);
            }
            Err(e) => record(FitKind::Friction, e, opts)?,
        }
    }
    pump.finish();
    timing.insert("pump_fits".into(), t1.elapsed().as_secs_f64());
    // motor: the input with the most sine dwells
    let mut motor = None;
    if wanted(opts, FitKind::Motor) {
        let t2 = Instant::now();
        let best = infos
            .iter()
            .enumerate()
            .max_by_key(|(_, i)| i.sine_dwells)
            .map(|(k, _)| k);
        let res = match best {
            Some(k) if infos[k].sine_dwells > 0 => fit_motor(
                &inputs[k].data,
                mp,
                &MotorFitOptions {
                    follow: opts.follow,
                    ..opts.motor
                },
            ),
            _ => Err(CalibError::MissingData {
                fit: "motor.kt, motor.inertia_kgm2 and drivetrain damping".into(),
                missing: "no input has a sinusoidal sweep of the swash angle command".into(),
                fix: "add a frequency-sweep recording (seed Step 4.2.5, e.g. `evdp rig emulate --protocol frequency-sweep`)".into(),
            }),
        };
        match res {
            Ok(m) => {
                overrides.insert("motor.kt".into(), m.kt.value);
                overrides.insert("motor.inertia_kgm2".into(), m.inertia.value);
                for n in [
                    "gear.viscous_nms_rad",
                    "screw.viscous_ns_m",
                    "swash.viscous_nms_rad",
                ] {
                    let v = mp.get(n).map_err(|e| CalibError::BadInput {
                        what: "parameters".into(),
                        message: e.to_string(),
                    })?;
                    overrides.insert(n.into(), v * m.damping_factor);
                }
                motor = Some(m);
            }
            Err(e) => record(FitKind::Motor, e, opts)?,
        }
        timing.insert("motor_fit".into(), t2.elapsed().as_secs_f64());
    }
    // S-N: block histories from the twin with everything fitted so far
    let mut sn = None;
    if wanted(opts, FitKind::Sn) {
        let t3 = Instant::now();
        let res = match &opts.fatigue {
            None => Err(CalibError::MissingData { fit: "ball-screw S-N line".into(), missing: "no fatigue test results were given".into(), fix: "give a fatigue campaign with --fatigue FILE.toml (constant-amplitude and block tests to failure)".into() }),
            Some((c, dir)) => {
                let fitted = apply_overrides(mp, &overrides)?;
                let needed: Vec<&str> = c.block.iter().filter_map(|b| b.recording.as_deref()).collect();
                let lever = mp.get("swash.lever_arm_m").map_err(|e| CalibError::BadInput { what: "parameters".into(), message: e.to_string() })?;
                let mut hist = BTreeMap::new();
                for r in inputs.iter().filter(|r| needed.contains(&r.data.name.as_str())) {
                    let pred = if overrides.is_empty() { r.pred.clone() } else { replay_resampled_follow(&fitted, &r.data.samples, opts.replay_rate_hz, &r.data.name, opts.follow)? };
                    let x: Vec<f64> = pred.swash_angle.iter().map(|a| lever * a.tan()).collect();
                    hist.insert(r.data.name.clone(), (pred.screw_force.clone(), x));
                }
                fit_sn(c, mp, &hist, dir)
            }
        };
        match res {
            Ok(f) => {
                overrides.insert("life.screw_sn_exponent".into(), f.slope);
                overrides.insert(
                    "life.screw_sn_reference_revolutions".into(),
                    f.reference_revolutions,
                );
                sn = Some(f);
            }
            Err(e) => record(FitKind::Sn, e, opts)?,
        }
        timing.insert("sn_fit".into(), t3.elapsed().as_secs_f64());
    }
    let mut wear = None;
    if wanted(opts, FitKind::Wear) {
        let t4 = Instant::now();
        let res = match &opts.wear {
            None => Err(CalibError::MissingData { fit: "pump wear constants".into(), missing: "no wear series was given".into(), fix: "give --wear-series FILE.toml: flow-pressure recordings at several accumulated hours and the operating log between them".into() }),
            Some((s, dir)) => wear_fit(s, dir, mp, opts),
        };
        match res {
            Ok(w) => {
                overrides.insert("life.pump_alpha".into(), w.alpha);
                overrides.insert("life.pump_beta".into(), w.beta);
                overrides.insert("life.pump_reference_life_h".into(), w.reference_life_h);
                wear = Some(w);
            }
            Err(e) => record(FitKind::Wear, e, opts)?,
        }
        timing.insert("wear_fit".into(), t4.elapsed().as_secs_f64());
    }
    if overrides.is_empty() {
        let reasons: Vec<String> = not_fitted
            .iter()
            .map(|n| format!("  {}: {}", n.fit, n.reason))
            .collect();
        return Err(CalibError::MissingData {
            fit: "anything".into(),
            missing: format!(
                "the inputs support none of the fits:\n{}",
                reasons.join("\n")
            ),
            fix: "see each fit's message for the data it needs".into(),
        });
    }
    Ok(Calibration {
        pump,
        motor,
        ball_screw_sn: sn,
        pump_wear: wear,
        not_fitted,
        overrides,
        inputs: infos,
        steady_points: steady,
        timing_s: timing,
        base_parameters: mp.name.clone(),
    })
}

fn wear_fit(
    s: &WearSeries,
    dir: &Path,
    mp: &ModelParams,
    opts: &CalibrateOptions,
) -> Result<WearFit, CalibError> {
    let data: Vec<RigData> = s
        .point
        .iter()
        .map(|p| RigData::load(&dir.join(&p.recording), None))
        .collect::<Result<_, _>>()?;
    let replayed = replay_all_follow(data, mp, opts.replay_rate_hz, opts.follow)?;
    let leak: Vec<(f64, f64)> = replayed
        .iter()
        .map(|r| {
            let pts = detect(&r.data, Some(&r.pred), &opts.steady);
            fit_leakage(&pts, mp)
                .map(|f| (f.value, f.std_error))
                .map_err(|e| CalibError::MissingData {
                    fit: format!("pump wear constants ({})", r.data.name),
                    missing: e.to_string(),
                    fix: "each wear-series recording needs a flow-pressure sweep".into(),
                })
        })
        .collect::<Result<_, _>>()?;
    let g = |n: &str| {
        mp.get(n).map_err(|e| CalibError::BadInput {
            what: "parameters".into(),
            message: e.to_string(),
        })
    };
    fit_wear(
        s,
        &leak,
        g("pump.pressure_nominal_pa")?,
        g("pump.speed_nominal_rad_s")?,
        (
            g("life.pump_alpha")?,
            g("life.pump_beta")?,
            g("life.pump_reference_life_h")?,
        ),
    )
}

/// `mp` with `overrides` set (no re-generation).
pub fn apply_overrides(
    mp: &ModelParams,
    overrides: &BTreeMap<String, f64>,
) -> Result<ModelParams, CalibError> {
    let mut p = mp.clone();
    for (k, v) in overrides {
        p.set(k, *v, "calibrate: fitted")
            .map_err(|e| CalibError::BadInput {
                what: "overrides".into(),
                message: e.to_string(),
            })?;
    }
    Ok(p)
}

/// The fitted configuration: the recording's configuration with the fitted values under
/// `[overrides]`, plus every value the generator would re-derive from a fitted one (e.g. the
/// controller gains and winding resistance from Kt) pinned at its recorded value, because the
/// rig's controller and winding did not change when we refitted Kt. Returns the TOML text and
/// the parameter set it generates (checked equal to the target set).
pub fn fitted_config(
    cfg: &Config,
    mp: &ModelParams,
    overrides: &BTreeMap<String, f64>,
    header: &str,
) -> Result<(String, ModelParams), CalibError> {
    let target = apply_overrides(mp, overrides)?;
    let mut ov = overrides.clone();
    let mut cfg2 = cfg.clone();
    for _ in 0..4 {
        cfg2 = cfg.clone().with_overrides(&ov);
        let gen = estimate(&cfg2).map_err(|e| CalibError::BadInput {
            what: "fitted configuration".into(),
            message: e.to_string(),
        })?;
        let mut changed = false;
        for p in &target.params {
            let v = gen.get(&p.name).unwrap_or(f64::NAN);
            if v.to_bits() != p.value.to_bits() && !ov.contains_key(&p.name) {
                ov.insert(p.name.clone(), p.value);
                changed = true;
            }
        }
        if !changed {
            break;
        }
    }
    let gen = estimate(&cfg2).map_err(|e| CalibError::BadInput {
        what: "fitted configuration".into(),
        message: e.to_string(),
    })?;
    let text = format!("{header}{}", config_toml(&cfg2, &gen));
    // the file must reproduce the target set exactly
    let back = Config::from_toml_str(&text, "fitted configuration")
        .and_then(|c| estimate(&c))
        .map_err(|e| CalibError::BadInput {
            what: "fitted configuration".into(),
            message: e.to_string(),
        })?;
    for p in &target.params {
        let v = back.get(&p.name).unwrap_or(f64::NAN);
        let tol = 1e-12 * p.value.abs().max(1e-300);
        if !((v - p.value).abs() <= tol) {
            return Err(CalibError::Io {
                what: "fitted configuration".into(),
                message: format!(
                    "internal: the overlay does not reproduce `{}` ({v} instead of {})",
                    p.name, p.value
                ),
            });
        }
    }
    Ok((text, back))
}

/// Parameter set after the motor fit only (for tests and the report).
pub fn motor_params(mp: &ModelParams, m: &MotorFit) -> Result<ModelParams, CalibError> {
    with_servo(mp, m.kt.value, m.inertia.value, m.damping_factor)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fit_lists_parse() {
        assert_eq!(FitKind::parse_list("auto").expect("auto"), None);
        assert_eq!(
            FitKind::parse_list("all").expect("all").map(|v| v.len()),
            Some(5)
        );
        assert_eq!(
            FitKind::parse_list("leakage, motor").expect("list"),
            Some(vec![FitKind::Leakage, FitKind::Motor])
        );
        let e = FitKind::parse_list("leakage,kt")
            .expect_err("bad")
            .to_string();
        assert!(e.contains("kt") && e.contains("friction"), "{e}");
    }

    #[test]
    fn the_overlay_pins_what_the_generator_would_re_derive() {
        let cfg = Config::preset("prototype").expect("cfg");
        let mp = estimate(&cfg).expect("mp");
        let ov: BTreeMap<String, f64> = [
            ("motor.kt".to_string(), 0.02),
            ("motor.inertia_kgm2".to_string(), 7e-6),
        ]
        .into_iter()
        .collect();
        let (text, back) = fitted_config(&cfg, &mp, &ov, "# h\n").expect("overlay");
        assert!(text.starts_with("# h\n"));
        assert_eq!(back.get("motor.kt").expect("kt"), 0.02);
        // Kt feeds R, L, the controller gains and the back-EMF feed-forward in the generator;
        // all stay at their recorded values
        for n in [
            "motor.resistance_ohm",
            "motor.inertia_kgm2",
            "controller.kp_speed_a_s_rad",
            "controller.backemf_constant_v_s_rad",
            "controller.current_limit_a",
        ] {
            let want = if n == "motor.inertia_kgm2" {
                7e-6
            } else {
                mp.get(n).expect(n)
            };
            assert_eq!(back.get(n).expect(n), want, "{n}");
        }
    }
}
