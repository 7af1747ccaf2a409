//! `evdp calibrate`, `evdp report` and `evdp demo` (issue 5): refits from recorded sweeps,
//! the validation report, and the one-command demonstration on the bundled samples.

use crate::cli_rig::{
    finish_recorder, model_of_params_toml, model_of_recording, open_recorder, run_info,
};
use crate::{bad_input, CliResult, Failure, ModelSource};
use anyhow::{anyhow, Context};
use calibration::calibrate::{
    calibrate, fitted_config, replay_all_follow, CalibrateOptions, Calibration, FitKind, Replayed,
};
use calibration::data::{replay_resampled_with, Prediction, RigData};
use calibration::report::{self, ReportInput, Tolerances};
use calibration::sn::FatigueCampaign;
use calibration::wear::WearSeries;
use calibration::CalibError;
use clap::Args;
use recordings::msgs::topics;
use std::path::{Path, PathBuf};
use std::time::Instant;
use twin::params::{estimate, Config, ModelParams};

pub(crate) fn fail(e: CalibError) -> Failure {
    Failure {
        code: e.exit_code(),
        err: anyhow::Error::from(e),
    }
}

/// Resampling rate of every replay here, Hz (the command is interpolated, see
/// `rig_io::runner::Resampler`).
pub(crate) const REPLAY_RATE_HZ: f64 = 1000.0;

// ------------------------------------------------------------------------------ calibrate

#[derive(Args, Debug)]
pub struct CalibrateArgs {
    /// Rig recordings (MCAP with RigSample messages): flow sweeps, frequency sweeps, or both.
    #[arg(required = true)]
    pub inputs: Vec<PathBuf>,
    /// Model: default from the first recording's `params.toml` attachment; these override it.
    #[command(flatten)]
    pub model: ModelSource,
    /// Write the fitted configuration here (an overlay `--config` accepts); default: stdout.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Write the fit summary (values, standard errors, before/after residuals) as JSON.
    #[arg(long)]
    pub summary: Option<PathBuf>,
    /// Fits: `auto` (every fit the inputs support), `all`, or a comma list of leakage,
    /// friction, motor, sn, wear (a listed fit that the data cannot support is an error).
    #[arg(long, default_value = "auto")]
    pub fit: String,
    /// Ball-screw fatigue test campaign (TOML) for the S-N fit.
    #[arg(long)]
    pub fatigue: Option<PathBuf>,
    /// Pump wear series (TOML: recordings at accumulated hours and the operating log).
    #[arg(long)]
    pub wear_series: Option<PathBuf>,
    /// Topic of the rig samples.
    #[arg(long, default_value = topics::RIG_SAMPLE)]
    pub topic: String,
    /// Which measured signals the calibration's replays follow (as `replay --follow`).
    #[command(flatten)]
    pub follow: crate::cli_follow::FollowArgs,
    #[arg(long)]
    pub quiet: bool,
}

/// Load the recordings and the model they were made with.
pub(crate) fn load_inputs(
    inputs: &[PathBuf],
    model: &ModelSource,
    topic: &str,
) -> CliResult<(Vec<RigData>, Config, ModelParams)> {
    let first = inputs
        .first()
        .ok_or_else(|| bad_input(anyhow!("no input recordings")))?;
    // each recording is read once; the model comes from the first one's params.toml
    // attachment (as `model_of_recording` does) unless --preset/--config is given. On the
    // error paths `model_of_recording` is asked for its diagnosis, so errors (and which one
    // is reported first) stay those of looking up the model before loading.
    let mut data = Vec::with_capacity(inputs.len());
    match RigData::load(first, Some(topic)) {
        Ok(d) => data.push(d),
        Err(e) => {
            model_of_recording(first, model)?;
            return Err(fail(e));
        }
    }
    let (cfg, mp) = if model.preset.is_some() || model.config.is_some() {
        model.params()?
    } else {
        let Some(text) = data[0].params_toml.as_deref() else {
            // missing or not UTF-8
            model_of_recording(first, model)?;
            return Err(bad_input(anyhow!(
                "{}: no params.toml attachment (a recording made by another tool): give --preset or --config",
                first.display()
            )));
        };
        model_of_params_toml(text, first)?
    };
    for p in &inputs[1..] {
        let d = RigData::load(p, Some(topic)).map_err(fail)?;
        data.push(d);
    }
    if model.preset.is_none() && model.config.is_none() {
        let base = data[0].params_toml.clone();
        for d in &data[1..] {
            match (&d.params_toml, &base) {
                (Some(a), Some(b)) if a != b => {
                    let other = Config::from_toml_str(a, &d.origin)
                        .and_then(|c| estimate(&c))
                        .map_err(bad_input)?;
                    let differs: Vec<&str> = mp
                        .params
                        .iter()
                        .filter(|p| other.get(&p.name).map_or(true, |v| v != p.value))
                        .map(|p| p.name.as_str())
                        .take(5)
                        .collect();
                    if !differs.is_empty() {
                        return Err(bad_input(anyhow!(
                            "{} was recorded with other parameters than {} (e.g. {}): calibrate them separately, or give --preset/--config to use one model for all",
                            d.origin,
                            data[0].origin,
                            differs.join(", ")
                        )));
                    }
                }
                _ => {}
            }
        }
    }
    Ok((data, cfg, mp))
}

pub(crate) fn load_options(
    fit: &str,
    fatigue: Option<&Path>,
    wear: Option<&Path>,
) -> CliResult<CalibrateOptions> {
    let mut o = CalibrateOptions {
        fits: FitKind::parse_list(fit).map_err(fail)?,
        replay_rate_hz: REPLAY_RATE_HZ,
        ..Default::default()
    };
    let dir_of = |p: &Path| {
        p.parent()
            .map(Path::to_path_buf)
            .unwrap_or_else(|| PathBuf::from("."))
    };
    if let Some(p) = fatigue {
        let text = std::fs::read_to_string(p)
            .with_context(|| format!("cannot read fatigue campaign {}", p.display()))
            .map_err(bad_input)?;
        o.fatigue = Some((
            FatigueCampaign::from_toml_str(&text, &p.display().to_string()).map_err(fail)?,
            dir_of(p),
        ));
    }
    if let Some(p) = wear {
        let text = std::fs::read_to_string(p)
            .with_context(|| format!("cannot read wear series {}", p.display()))
            .map_err(bad_input)?;
        o.wear = Some((
            WearSeries::from_toml_str(&text, &p.display().to_string()).map_err(fail)?,
            dir_of(p),
        ));
    }
    Ok(o)
}

pub(crate) fn header<'a>(origins: impl Iterator<Item = &'a str>, c: &Calibration) -> String {
    let mut h = String::from("# evdp calibrate: fitted configuration (an overlay for --config; the recording's configuration\n# with the fitted values under [overrides], and every value the generator would re-derive from a\n# fitted one pinned at its recorded value).\n");
    h.push_str(&format!(
        "# inputs: {}\n",
        origins.collect::<Vec<_>>().join(", ")
    ));
    for (k, v) in &c.overrides {
        h.push_str(&format!("# fitted: {k} = {v:e}\n"));
    }
    for n in &c.not_fitted {
        h.push_str(&format!(
            "# not fitted: {}: {}\n",
            n.fit,
            n.reason.replace('\n', " ")
        ));
    }
    h.push('\n');
    h
}

fn print_calibration(c: &Calibration) {
    eprintln!(
        "{:<44} {:>13} {:>13} {:>10} {:>9}",
        "coefficient", "generated", "fitted", "std err", "change"
    );
    let row = |n: &str, b: f64, a: f64, se: f64| {
        eprintln!(
            "{n:<44} {b:>13.5e} {a:>13.5e} {:>9.2}% {:>+8.2}%",
            100.0 * se / a.abs(),
            100.0 * (a / b - 1.0)
        )
    };
    if let Some(f) = &c.pump.leakage_coefficient_m3 {
        row(&f.parameter, f.before, f.value, f.std_error);
        eprintln!(
            "    flow residual RMS {:.4} -> {:.4} L/min over {} settled points",
            f.residual_rms_before * 6e4,
            f.residual_rms_after * 6e4,
            f.points
        );
    }
    if let Some(f) = &c.pump.friction_coefficient_m3 {
        row(&f.parameter, f.before, f.value, f.std_error);
        eprintln!(
            "    torque residual RMS {:.4} -> {:.4} N m",
            f.residual_rms_before, f.residual_rms_after
        );
    }
    crate::cli_fitform::print_pump_forms(c);
    if let Some(m) = &c.motor {
        for p in [&m.kt, &m.inertia, &m.damping] {
            row(&p.parameter, p.before, p.value, p.std_error);
        }
        eprintln!(
            "    response residual RMS {:.4} -> {:.4} (relative), dwells {:?} Hz, {:.1} s",
            m.residual_rms_before,
            m.residual_rms_after,
            m.dwells_used
                .iter()
                .map(|f| (f * 100.0).round() / 100.0)
                .collect::<Vec<_>>(),
            m.wall_time_s
        );
        crate::cli_fitform::print_motor_forms(m);
    }
    if let Some(s) = &c.ball_screw_sn {
        row(
            "life.screw_sn_exponent",
            s.slope_before,
            s.slope,
            s.slope_std_error,
        );
        row(
            "life.screw_sn_reference_revolutions",
            s.reference_revolutions_before,
            s.reference_revolutions,
            s.reference_revolutions_std_error,
        );
    }
    if let Some(w) = &c.pump_wear {
        row(
            "life.pump_alpha",
            w.alpha_before,
            w.alpha,
            w.alpha_std_error,
        );
        row("life.pump_beta", w.beta_before, w.beta, w.beta_std_error);
        row(
            "life.pump_reference_life_h",
            w.reference_life_before,
            w.reference_life_h,
            w.reference_life_std_error,
        );
    }
    for n in &c.not_fitted {
        eprintln!("not fitted: {}: {}", n.fit, n.reason);
    }
}

/// The calibration JSON (CONTRACT.md `calibrate` keys first).
fn calibration_json(
    c: &Calibration,
    fitted_path: Option<&Path>,
    damage: &[recordings::DamageEntry],
) -> CliResult<String> {
    let mut v = serde_json::to_value(c).context("summary")?;
    if let Some(p) = fitted_path {
        v["fitted_config"] = serde_json::Value::String(p.display().to_string());
    }
    v["damage"] = serde_json::to_value(damage).context("summary")?;
    Ok(serde_json::to_string_pretty(&v).context("summary")? + "\n")
}

/// Every damage of the inputs (empty: nothing lost).
fn inputs_damage(replayed: &[Replayed]) -> Vec<recordings::DamageEntry> {
    replayed
        .iter()
        .flat_map(|r| r.data.damage.iter().cloned())
        .collect()
}

/// Calibrate already-replayed inputs and write the overlay and summary.
fn run_calibration(
    replayed: &[Replayed],
    cfg: &Config,
    mp: &ModelParams,
    opts: &CalibrateOptions,
    out: Option<&Path>,
    summary: Option<&Path>,
    quiet: bool,
) -> CliResult<(Calibration, ModelParams, String)> {
    let c = calibrate(replayed, mp, opts).map_err(fail)?;
    let origins = replayed.iter().map(|r| r.data.origin.as_str());
    let (text, fitted) =
        fitted_config(cfg, mp, &c.overrides, &header(origins, &c)).map_err(fail)?;
    if let Some(p) = out {
        crate::cli_output::write_output(p, &text)?;
    }
    if let Some(p) = summary {
        crate::cli_output::write_output(p, calibration_json(&c, out, &inputs_damage(replayed))?)?;
    }
    if !quiet {
        print_calibration(&c);
    }
    Ok((c, fitted, text))
}

pub fn cmd_calibrate(a: &CalibrateArgs) -> CliResult<()> {
    let t0 = Instant::now();
    {
        let mut inputs = crate::cli_output::model_inputs(&a.model);
        inputs.extend(a.inputs.iter().map(PathBuf::as_path));
        inputs.extend(a.fatigue.as_deref());
        inputs.extend(a.wear_series.as_deref());
        crate::cli_output::refuse_inputs(
            &[
                ("--out", a.out.as_deref()),
                ("--summary", a.summary.as_deref()),
            ],
            &inputs,
        )?;
    }
    let (data, cfg, mp) = load_inputs(&a.inputs, &a.model, &a.topic)?;
    let follow = a.follow.options()?;
    let opts = CalibrateOptions {
        follow,
        ..load_options(&a.fit, a.fatigue.as_deref(), a.wear_series.as_deref())?
    };
    let replayed = replay_all_follow(data, &mp, REPLAY_RATE_HZ, follow).map_err(fail)?;
    let (_, _, text) = run_calibration(
        &replayed,
        &cfg,
        &mp,
        &opts,
        a.out.as_deref(),
        a.summary.as_deref(),
        a.quiet,
    )?;
    if a.out.is_none() {
        print!("{text}");
    }
    if !a.quiet {
        eprintln!(
            "calibrated {} recording(s) in {:.2} s{}",
            replayed.len(),
            t0.elapsed().as_secs_f64(),
            a.out.as_ref().map_or(String::new(), |p| format!(
                "; fitted configuration: {}",
                p.display()
            ))
        );
    }
    let damage = inputs_damage(&replayed);
    if !damage.is_empty() {
        return Err(crate::data_lost(&damage));
    }
    Ok(())
}

// ------------------------------------------------------------------------------ report

#[derive(Args, Debug)]
pub struct ReportArgs {
    /// Rig recordings (MCAP with RigSample messages).
    #[arg(required = true)]
    pub inputs: Vec<PathBuf>,
    /// Output folder: index.html and summary.json.
    #[arg(long)]
    pub out: PathBuf,
    /// Model the recordings were made with: default from the first recording's `params.toml`.
    #[command(flatten)]
    pub model: ModelSource,
    /// Refitted configuration to validate (from `evdp calibrate --out`); default: calibrate the
    /// inputs first (every fit they support) and validate the result.
    #[arg(long)]
    pub fitted: Option<PathBuf>,
    /// Do not refit: validate only the generated parameters.
    #[arg(long, conflicts_with = "fitted")]
    pub no_refit: bool,
    /// Flow tolerance: largest flow error as a fraction of full flow.
    #[arg(long, default_value_t = 0.01)]
    pub flow_tolerance: f64,
    /// FRF tolerances in the 10-20.5 Hz band: gain (dB) and phase (deg).
    #[arg(long, default_value_t = 1.0)]
    pub gain_tolerance_db: f64,
    #[arg(long, default_value_t = 5.0)]
    pub phase_tolerance_deg: f64,
    /// Topic of the rig samples.
    #[arg(long, default_value = topics::RIG_SAMPLE)]
    pub topic: String,
    /// Which measured signals the report's replays (and its calibration's) follow, as
    /// `replay --follow`: the report's residuals are then the replay's.
    #[command(flatten)]
    pub follow: crate::cli_follow::FollowArgs,
    #[arg(long)]
    pub quiet: bool,
}

fn tolerances(flow: f64, gain: f64, phase: f64) -> CliResult<Tolerances> {
    for (n, v) in [
        ("--flow-tolerance", flow),
        ("--gain-tolerance-db", gain),
        ("--phase-tolerance-deg", phase),
    ] {
        if !(v.is_finite() && v > 0.0) {
            return Err(bad_input(anyhow!("{n} {v}: must be > 0")));
        }
    }
    Ok(Tolerances {
        flow_fraction_of_full_flow: flow,
        frf_gain_db: gain,
        frf_phase_deg: phase,
        ..Default::default()
    })
}

#[allow(clippy::too_many_arguments)]
fn write_report(
    dir: &Path,
    data: &[RigData],
    gen: &[Prediction],
    refit: Option<&[Prediction]>,
    mp: &ModelParams,
    cal: Option<&Calibration>,
    tol: Tolerances,
    label: &str,
    follow: rig_io::follow::FollowOptions,
) -> CliResult<report::ReportSummary> {
    let input = ReportInput {
        recordings: data,
        generated: gen,
        refitted: refit,
        mp,
        calibration: cal,
        tolerances: tol,
        refitted_label: label.to_string(),
    };
    let mut s = report::build(&input).map_err(fail)?;
    s.replay = Some(replay_residuals(data, gen, refit, follow));
    report::write(dir, &s, cal).map_err(fail)?;
    Ok(s)
}

/// The report's replays as `evdp replay --summary` gives them: per recording, the RMS and
/// largest absolute residual (measured - predicted, over the samples where both are finite) of
/// the flows, and the follow options the replays used.
fn replay_residuals(
    data: &[RigData],
    gen: &[Prediction],
    refit: Option<&[Prediction]>,
    follow: rig_io::follow::FollowOptions,
) -> serde_json::Value {
    let stats = |d: &RigData, p: &Prediction| {
        let mut out = serde_json::Map::new();
        for (name, meas, pred) in [
            (
                "flow_a_m3_s",
                d.samples.iter().map(|s| s.flow_a).collect::<Vec<_>>(),
                &p.flow_a,
            ),
            (
                "flow_b_m3_s",
                d.samples.iter().map(|s| s.flow_b).collect::<Vec<_>>(),
                &p.flow_b,
            ),
        ] {
            let r: Vec<f64> = meas
                .iter()
                .zip(pred.iter())
                .map(|(m, p)| m - p)
                .filter(|v| v.is_finite())
                .collect();
            if r.is_empty() {
                continue;
            }
            let rms = (r.iter().map(|v| v * v).sum::<f64>() / r.len() as f64).sqrt();
            let max = r.iter().fold(0.0f64, |a, v| a.max(v.abs()));
            out.insert(name.into(), serde_json::json!({"rms": rms, "max_abs": max}));
        }
        serde_json::Value::Object(out)
    };
    let per = |preds: &[Prediction]| -> serde_json::Value {
        data.iter()
            .zip(preds)
            .map(|(d, p)| (d.name.clone(), stats(d, p)))
            .collect::<serde_json::Map<_, _>>()
            .into()
    };
    let mut v = serde_json::json!({"follow": follow, "generated": per(gen)});
    if let Some(r) = refit {
        v["refitted"] = per(r);
    }
    v
}

fn print_verdict(s: &report::ReportSummary) {
    if s.verdict.damage != "none" {
        eprintln!("damage: {}", s.verdict.damage);
    }
    if let Some(f) = &s.flow {
        eprintln!(
            "flow: max error {:.3} % of full flow ({:.3} L/min; generated parameters {:.3} %): {}",
            100.0 * f.max_error_fraction_of_full_flow,
            f.max_abs_error_m3_s * 6e4,
            100.0 * f.generated_max_error_fraction_of_full_flow,
            s.verdict.flow
        );
    }
    if let Some(f) = &s.frf {
        eprintln!(
            "frf {:.0}-{:.1} Hz: worst {:.2} dB / {:.1} deg (generated parameters {:.2} dB / {:.1} deg): {}",
            s.verdict.tolerances.frf_band_hz[0],
            s.verdict.tolerances.frf_band_hz[1],
            f.worst_gain_error_db_in_band,
            f.worst_phase_error_deg_in_band,
            f.generated_worst_gain_error_db_in_band,
            f.generated_worst_phase_error_deg_in_band,
            s.verdict.frf
        );
    }
}

pub fn cmd_report(a: &ReportArgs) -> CliResult<()> {
    let tol = tolerances(a.flow_tolerance, a.gain_tolerance_db, a.phase_tolerance_deg)?;
    {
        let mut inputs = crate::cli_output::model_inputs(&a.model);
        inputs.extend(a.inputs.iter().map(PathBuf::as_path));
        inputs.extend(a.fitted.as_deref());
        let (html, json) = (a.out.join("index.html"), a.out.join("summary.json"));
        crate::cli_output::refuse_inputs(
            &[
                ("--out (index.html)", Some(html.as_path())),
                ("--out (summary.json)", Some(json.as_path())),
            ],
            &inputs,
        )?;
    }
    let (data, cfg, mp) = load_inputs(&a.inputs, &a.model, &a.topic)?;
    let follow = a.follow.options()?;
    let replayed = replay_all_follow(data, &mp, REPLAY_RATE_HZ, follow).map_err(fail)?;
    let (refit_mp, cal, label) = if a.no_refit {
        (None, None, String::new())
    } else if let Some(p) = &a.fitted {
        let text = std::fs::read_to_string(p)
            .with_context(|| format!("cannot read fitted configuration {}", p.display()))
            .map_err(bad_input)?;
        let c = Config::from_toml_str(&text, &p.display().to_string()).map_err(bad_input)?;
        (
            Some(estimate(&c).map_err(bad_input)?),
            None,
            p.display().to_string(),
        )
    } else {
        let opts = CalibrateOptions {
            replay_rate_hz: REPLAY_RATE_HZ,
            follow,
            ..Default::default()
        };
        match calibrate(&replayed, &mp, &opts) {
            Ok(c) => {
                let (_, fitted) = fitted_config(&cfg, &mp, &c.overrides, "").map_err(fail)?;
                (
                    Some(fitted),
                    Some(c),
                    "calibrated from these inputs".to_string(),
                )
            }
            Err(e) => {
                if !a.quiet {
                    eprintln!(
                        "note: no refit ({e}); the report validates the generated parameters only"
                    );
                }
                (None, None, String::new())
            }
        }
    };
    let (mut data, gen): (Vec<RigData>, Vec<Prediction>) =
        replayed.into_iter().map(|r| (r.data, r.pred)).unzip();
    // the refit replay takes the recordings and hands them back (in order) with its predictions
    let refit: Option<Vec<Prediction>> = match &refit_mp {
        Some(p) => {
            let (back, pred): (Vec<RigData>, Vec<Prediction>) =
                replay_all_follow(data, p, REPLAY_RATE_HZ, follow)
                    .map_err(fail)?
                    .into_iter()
                    .map(|r| (r.data, r.pred))
                    .unzip();
            data = back;
            Some(pred)
        }
        None => None,
    };
    let s = write_report(
        &a.out,
        &data,
        &gen,
        refit.as_deref(),
        &mp,
        cal.as_ref(),
        tol,
        &label,
        follow,
    )?;
    if !a.quiet {
        print_verdict(&s);
        eprintln!("report: {}", a.out.join("index.html").display());
    }
    if !s.damage.is_empty() {
        return Err(crate::data_lost(&s.damage));
    }
    Ok(())
}

// ------------------------------------------------------------------------------ demo

#[derive(Args, Debug)]
pub struct DemoArgs {
    /// Output folder (replays, fitted configuration, calibration summary, report).
    #[arg(long, default_value = "evdp-demo")]
    pub out: PathBuf,
    /// Folder with the sample recordings flow-angle.mcap, flow-pressure.mcap and
    /// frequency-sweep.mcap (default: the repository's recordings/samples).
    #[arg(long)]
    pub samples: Option<PathBuf>,
    #[arg(long)]
    pub quiet: bool,
}

const SAMPLES: [&str; 3] = ["flow-angle", "flow-pressure", "frequency-sweep"];

fn samples_dir(arg: Option<&Path>) -> CliResult<PathBuf> {
    let candidates: Vec<PathBuf> = match arg {
        Some(p) => vec![p.to_path_buf()],
        None => vec![
            PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("recordings/samples"),
            PathBuf::from("recordings/samples"),
        ],
    };
    for c in &candidates {
        if SAMPLES
            .iter()
            .all(|n| c.join(format!("{n}.mcap")).is_file())
        {
            return Ok(c.clone());
        }
    }
    Err(bad_input(anyhow!(
        "the sample recordings {} were not found in {}; make them with `evdp rig emulate --preset prototype --bus none --protocol NAME --record recordings/samples/NAME.mcap` (NAME = each of them), or give --samples DIR",
        SAMPLES.iter().map(|n| format!("{n}.mcap")).collect::<Vec<_>>().join(", "),
        candidates.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(" or ")
    )))
}

/// [`replay_to_file`] of every recording into `dir/NAME.mcap`, one thread each.
fn replay_each_to(
    data: &[RigData],
    cfg: &Config,
    mp: &ModelParams,
    dir: &Path,
    label: &str,
) -> CliResult<Vec<Prediction>> {
    std::thread::scope(|s| {
        let hs: Vec<_> = data
            .iter()
            .map(|d| {
                s.spawn(|| replay_to_file(d, cfg, mp, &dir.join(format!("{}.mcap", d.name)), label))
            })
            .collect();
        hs.into_iter()
            .map(|h| {
                h.join()
                    .unwrap_or_else(|_| Err(Failure::from(anyhow!("replay thread panicked"))))
            })
            .collect()
    })
}

/// Replay with `mp` and write the replay recording (rig samples, predictions, residuals), as
/// `evdp replay --record` does, but with the command resampled to 1 kHz.
fn replay_to_file(
    d: &RigData,
    cfg: &Config,
    mp: &ModelParams,
    path: &Path,
    label: &str,
) -> CliResult<Prediction> {
    let info = run_info(
        cfg,
        mp,
        true,
        &[
            (
                "source",
                format!("evdp demo: replay of {} with the {label}", d.origin),
            ),
            ("replay_input", d.origin.clone()),
        ],
    )?;
    let mut rec = open_recorder(path, &info, true)?;
    let mut pred = Prediction::default();
    let w = |e: recordings::Error| Failure::from(anyhow::Error::from(e));
    let mut err: Option<Failure> = None;
    replay_resampled_with(mp, &d.samples, REPLAY_RATE_HZ, &d.name, &mut |k, p, r| {
        pred.push(p);
        let s = &d.samples[k];
        let stamp = s.header.stamp.to_nanos();
        let res = (|| -> Result<(), recordings::Error> {
            rec.write(topics::RIG_SAMPLE, stamp, stamp, s)?;
            rec.write(topics::TWIN_PREDICTION, stamp, stamp, p)?;
            rec.write(topics::TWIN_RESIDUAL, stamp, stamp, r)?;
            Ok(())
        })();
        if let Err(e) = res {
            err = Some(w(e));
            return Err(CalibError::Io {
                what: path.display().to_string(),
                message: "write failed".into(),
            });
        }
        Ok(())
    })
    .map_err(|e| err.take().unwrap_or_else(|| fail(e)))?;
    finish_recorder(rec, path, true)?;
    Ok(pred)
}

pub fn cmd_demo(a: &DemoArgs) -> CliResult<()> {
    let t0 = Instant::now();
    let dir = samples_dir(a.samples.as_deref())?;
    let inputs: Vec<PathBuf> = SAMPLES
        .iter()
        .map(|n| dir.join(format!("{n}.mcap")))
        .collect();
    {
        let o = &a.out;
        let mut outs: Vec<PathBuf> = ["fitted.toml", "calibration.json"]
            .iter()
            .chain(&["report/index.html", "report/summary.json"])
            .map(|f| o.join(f))
            .collect();
        for sub in ["replay-generated", "replay-refitted"] {
            outs.extend(
                SAMPLES
                    .iter()
                    .map(|n| o.join(sub).join(format!("{n}.mcap"))),
            );
        }
        let named: Vec<(&str, Option<&Path>)> =
            outs.iter().map(|p| ("--out", Some(p.as_path()))).collect();
        let ins: Vec<&Path> = inputs.iter().map(PathBuf::as_path).collect();
        crate::cli_output::refuse_inputs(&named, &ins)?;
    }
    let (data, cfg, mp) = load_inputs(
        &inputs,
        &ModelSource {
            preset: None,
            config: None,
        },
        topics::RIG_SAMPLE,
    )?;
    let out = &a.out;
    for sub in ["replay-generated", "replay-refitted", "report"] {
        std::fs::create_dir_all(out.join(sub))
            .with_context(|| format!("cannot create {}", out.join(sub).display()))?;
    }
    let say = |s: String| {
        if !a.quiet {
            eprintln!("{s}");
        }
    };
    say(format!(
        "evdp demo: {} sample recordings from {} (synthetic: the rig emulator with known truth)",
        data.len(),
        dir.display()
    ));
    // 1. replay with the generated parameters
    let t = Instant::now();
    let gen = replay_each_to(
        &data,
        &cfg,
        &mp,
        &out.join("replay-generated"),
        "generated parameters",
    )?;
    say(format!(
        "1. replay, generated parameters: {} ({:.1} s)",
        out.join("replay-generated").display(),
        t.elapsed().as_secs_f64()
    ));
    // 2. calibrate (S-N from the bundled fatigue campaign)
    let t = Instant::now();
    // moved in and out again below, not cloned (the recordings and predictions are MBs)
    let replayed: Vec<Replayed> = data
        .into_iter()
        .zip(gen)
        .map(|(data, pred)| Replayed { data, pred })
        .collect();
    let campaign = FatigueCampaign::from_toml_str(
        calibration::DEMO_FATIGUE_TOML,
        "bundled fatigue campaign (calibration/fixtures/ballscrew-fatigue.toml)",
    )
    .map_err(fail)?;
    let opts = CalibrateOptions {
        replay_rate_hz: REPLAY_RATE_HZ,
        fatigue: Some((campaign, PathBuf::from("."))),
        ..Default::default()
    };
    let fitted_path = out.join("fitted.toml");
    let (cal, fitted, fitted_text) = run_calibration(
        &replayed,
        &cfg,
        &mp,
        &opts,
        Some(&fitted_path),
        Some(&out.join("calibration.json")),
        a.quiet,
    )?;
    let (data, gen): (Vec<RigData>, Vec<Prediction>) =
        replayed.into_iter().map(|r| (r.data, r.pred)).unzip();
    say(format!(
        "2. calibrate: {} and {} ({:.1} s)",
        fitted_path.display(),
        out.join("calibration.json").display(),
        t.elapsed().as_secs_f64()
    ));
    // 3. replay with the refitted parameters
    let t = Instant::now();
    let fitted_cfg = Config::from_toml_str(&fitted_text, &fitted_path.display().to_string())
        .map_err(bad_input)?;
    let refit = replay_each_to(
        &data,
        &fitted_cfg,
        &fitted,
        &out.join("replay-refitted"),
        "refitted parameters",
    )?;
    say(format!(
        "3. replay, refitted parameters: {} ({:.1} s)",
        out.join("replay-refitted").display(),
        t.elapsed().as_secs_f64()
    ));
    // 4. report
    let s = write_report(
        &out.join("report"),
        &data,
        &gen,
        Some(&refit),
        &mp,
        Some(&cal),
        Tolerances::default(),
        &fitted_path.display().to_string(),
        rig_io::follow::FollowOptions::default(),
    )?;
    if !a.quiet {
        print_verdict(&s);
    }
    say(format!("done in {:.1} s", t0.elapsed().as_secs_f64()));
    println!(
        "report: {}",
        out.join("report").join("index.html").display()
    );
    Ok(())
}
