//! `evdp study`: design studies of seed Step 5.1.4.
//!
//! * `evdp study sensitivity --param gear_ratio --values 1,2,3` (seed Table 4): one case per
//!   gear ratio with the servo motor re-sized by a stated criterion (default: equal peak actuator
//!   moment at the swashplate; see `twin::study`), solved numerically with the scaling laws, the
//!   catalogue and a re-derived controller. Any other `[active]` key is a plain sweep.
//! * `evdp study uncertainty --param motor.kt,motor.inertia --spread 0.2` (seed Table 5): the
//!   plant is perturbed after generation (controller tuned to the nominal); corners, or a seeded
//!   Monte Carlo with `--samples N`.
//!
//! Every case runs the `sweep-8-20hz` stepped sine (7.4 s, plus a bandwidth probe beyond 20 Hz)
//! and one 10 s cycle of `evdp37kw-reference`. Cases run in parallel (rayon) behind one progress
//! bar; results are in case order whatever the scheduling. Output: a table on standard output
//! (engineering units), JSON (`--json FILE` and/or `--out DIR/summary.json`, SI units) and, with
//! `--out DIR`, `DIR/index.html` with SVG plots.
//!
//! `--shard I/N --out DIR` runs one shard of the cases and writes one case file each (see
//! `crate::shard`); `evdp study merge DIR...` rebuilds the study from the manifest
//! `DIR/study.json` (options, model, parameter-set hash), takes the results from the case
//! files and writes the same JSON, table and page as the unsharded run.

use crate::{bad_input, CliResult, Failure, ModelSource};
use anyhow::Context;
use clap::{Args, Subcommand, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};
use rand::{Rng, SeedableRng};
use rayon::prelude::*;
use recordings::output::write_atomic;
use serde::{Deserialize, Serialize};
use serde_json::{json, Value};
use std::path::{Path, PathBuf};
use twin::duty::DutyCycle;
use twin::params::{estimate, Config, ModelParams};
use twin::study::{self, CaseMetrics, CaseRuns, Perturbation, Sizing, SizingCriterion, METRICS};

#[path = "cli_study_page.rs"]
mod page;
use page::{case_table, fmt_plain, html_page, stats_table};
#[path = "cli_study_shard.rs"]
mod shard_run;
use shard_run::{cmd_merge, execute, model_record, parse_shard_arg, Spec};

/// Default Monte Carlo seed (the seed article's number, JoVE e63593).
pub const DEFAULT_SEED: u64 = 63593;
/// Simulated time of the reference duty per case, s.
const REFERENCE_TIME_S: f64 = 10.0;
const SWEEP_DUTY: &str = "sweep-8-20hz";
const REFERENCE_DUTY: &str = "evdp37kw-reference";

#[derive(Args, Debug)]
pub struct StudyArgs {
    #[command(subcommand)]
    pub kind: StudyKind,
}

#[derive(Subcommand, Debug)]
pub enum StudyKind {
    /// Sweep one active parameter (seed Table 4). `--param gear_ratio` re-sizes the servo motor
    /// for each ratio (see --sizing); any other `[active]` key is a plain sweep.
    Sensitivity(SensitivityArgs),
    /// Perturb generated plant parameters around the nominal with the controller kept (seed
    /// Table 5): corners, or a Monte Carlo with --samples.
    Uncertainty(UncertaintyArgs),
    /// Combine the case files of a sharded study (`--shard I/N --out DIR`) into the same
    /// summary, byte for byte, as the unsharded run's `--json` (and the same page with --out).
    Merge(MergeArgs),
}

#[derive(Args, Debug)]
pub struct MergeArgs {
    /// The --out directories of the shards (one, or several when shards wrote apart).
    #[arg(required = true, value_name = "DIR")]
    pub dirs: Vec<PathBuf>,
    /// Write the JSON summary (SI units) to this file.
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
    /// Write DIR2/index.html (table and SVG plots) and DIR2/summary.json.
    #[arg(long, value_name = "DIR2")]
    pub out: Option<PathBuf>,
    /// No timing line.
    #[arg(long)]
    pub quiet: bool,
}

/// Options shared by both studies.
#[derive(Args, Debug)]
pub struct CommonArgs {
    #[command(flatten)]
    pub model: ModelSource,
    /// Write DIR/index.html (table and SVG plots) and DIR/summary.json; with --shard, the
    /// directory of the case files (DIR/case-NNNNNN.json and the manifest DIR/study.json).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Write the JSON summary (SI units) to this file.
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
    /// No progress bar and no timing line.
    #[arg(long)]
    pub quiet: bool,
    /// Worker threads (default: one per core).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Do not probe beyond 20 Hz for the bandwidth (faster; bandwidth then n/a).
    #[arg(long)]
    pub no_bandwidth_probe: bool,
    #[arg(long, value_name = "I/N", long_help = crate::shard::SHARD_HELP, requires = "out", conflicts_with = "json")]
    pub shard: Option<String>,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SizingArg {
    /// Equal peak actuator moment at the swashplate (default for gear_ratio).
    Moment,
    /// Equal peak swash acceleration at the nominal load (best achievable when unreachable).
    Acceleration,
    /// Keep the motor (plain sweep).
    None,
}

#[derive(Args, Debug)]
pub struct SensitivityArgs {
    #[command(flatten)]
    pub common: CommonArgs,
    /// `gear_ratio` (with motor re-sizing) or any `[active]` key (plain sweep), e.g.
    /// `motor_torque_nominal_nm`, `ballscrew_lead_m`, `displacement_max_m3_per_rev`.
    #[arg(long)]
    pub param: String,
    /// Comma-separated values in the key's unit (e.g. `1,2,3`).
    #[arg(long, allow_hyphen_values = true)]
    pub values: String,
    /// Motor re-sizing criterion for `--param gear_ratio` (default: moment).
    #[arg(long, value_enum)]
    pub sizing: Option<SizingArg>,
}

#[derive(Args, Debug)]
pub struct UncertaintyArgs {
    #[command(flatten)]
    pub common: CommonArgs,
    /// Comma-separated generated-parameter names (see `evdp params`); aliases: `motor.inertia`
    /// = `motor.inertia_kgm2`.
    #[arg(long)]
    pub param: String,
    /// Relative spread s, 0 < s < 1: factors 1 - s and 1 + s (corners) or uniform in [1 - s, 1 + s].
    #[arg(long, default_value_t = 0.2, allow_hyphen_values = true)]
    pub spread: f64,
    /// Monte Carlo with this many samples (default: corners).
    #[arg(long)]
    pub samples: Option<u64>,
    /// Monte Carlo seed (rand StdRng::seed_from_u64).
    #[arg(long, default_value_t = DEFAULT_SEED)]
    pub seed: u64,
}

/// One case to run.
struct Case {
    header: String,
    label: String,
    kind: String,
    value: Option<f64>,
    factors: Option<Vec<f64>>,
    sizing: Option<Sizing>,
    mp: ModelParams,
}

fn input_err(msg: String) -> Failure {
    bad_input(anyhow::anyhow!(msg))
}

fn study_err(e: study::StudyError) -> Failure {
    match e {
        study::StudyError::Sim(twin::sim::SimError::Model(_)) => {
            Failure::from(anyhow::Error::from(e))
        }
        other => bad_input(other),
    }
}

pub fn cmd_study(a: &StudyArgs) -> CliResult<()> {
    match &a.kind {
        StudyKind::Sensitivity(s) => {
            let shard = parse_shard_arg(&s.common)?;
            let (cfg, record) = model_record(&s.common.model)?;
            let p = prepare_sensitivity(s, cfg)?;
            let spec = Spec::Sensitivity {
                param: s.param.clone(),
                values: s.values.clone(),
                sizing: s.sizing,
            };
            execute(&s.common, shard, p, &spec, record)
        }
        StudyKind::Uncertainty(u) => {
            let shard = parse_shard_arg(&u.common)?;
            let (cfg, record) = model_record(&u.common.model)?;
            let p = prepare_uncertainty(u, cfg)?;
            let spec = Spec::Uncertainty {
                param: u.param.clone(),
                spread: u.spread,
                samples: u.samples,
                seed: u.seed,
            };
            execute(&u.common, shard, p, &spec, record)
        }
        StudyKind::Merge(m) => cmd_merge(m),
    }
}

/// Parse `1,2,3`; the error names the offending item.
pub fn parse_values(text: &str) -> CliResult<Vec<f64>> {
    if text.trim().is_empty() {
        return Err(input_err(
            "--values is empty: give a comma-separated list of numbers, e.g. 1,2,3".into(),
        ));
    }
    text.split(',')
        .map(|t| {
            let t = t.trim();
            if t.is_empty() {
                return Err(input_err(format!("--values `{text}`: empty item (give a comma-separated list of numbers, e.g. 1,2,3)")));
            }
            match t.parse::<f64>() {
                Ok(v) if v.is_finite() => Ok(v),
                _ => Err(input_err(format!("--values: `{t}` is not a finite number (give a comma-separated list, e.g. 1,2,3)"))),
            }
        })
        .collect()
}

struct Duties {
    sweep: DutyCycle,
    reference: DutyCycle,
}

fn duties() -> CliResult<Duties> {
    let load = |n: &str| DutyCycle::builtin(n).map_err(|e| Failure::from(anyhow::Error::from(e)));
    Ok(Duties {
        sweep: load(SWEEP_DUTY)?,
        reference: load(REFERENCE_DUTY)?,
    })
}

fn case_runs_text(probe: bool) -> String {
    format!(
        "each case runs `{SWEEP_DUTY}` (7.4 s stepped sine 8-20 Hz, 2.5 deg around 9 deg, 28 MPa, temperatures held{}) and one {REFERENCE_TIME_S:.0} s cycle of `{REFERENCE_DUTY}` (efficiency/losses over 0.5-2 s full load and 4-10 s part load, accuracy over the settled windows); no life evaluation",
        if probe { "; bandwidth probed beyond 20 Hz" } else { "; no bandwidth probe" }
    )
}

fn prepare_sensitivity(a: &SensitivityArgs, cfg: Config) -> CliResult<Prepared> {
    let key = a.param.trim();
    if !study::ACTIVE_KEYS.contains(&key) {
        return Err(input_err(format!(
            "unknown --param `{key}` for a sensitivity study (valid: gear_ratio, re-sizing the servo motor; or any other [active] key as a plain sweep: {}). Generated parameters such as motor.kt are perturbed with `evdp study uncertainty`.",
            study::ACTIVE_KEYS.join(", ")
        )));
    }
    let values = parse_values(&a.values)?;
    let criterion = match (key, a.sizing) {
        ("gear_ratio", None) | (_, Some(SizingArg::Moment)) => SizingCriterion::Moment,
        (_, Some(SizingArg::Acceleration)) => SizingCriterion::Acceleration,
        (_, Some(SizingArg::None)) => SizingCriterion::None,
        (_, None) => SizingCriterion::None,
    };
    if key != "gear_ratio" && criterion != SizingCriterion::None {
        return Err(input_err(format!(
            "--sizing applies to --param gear_ratio only (got --param {key})"
        )));
    }
    let mp0 = estimate(&cfg).map_err(bad_input)?;
    let load_moment = study::nominal_load_moment_nm(&mp0).map_err(study_err)?;
    let d = duties()?;
    let runs = CaseRuns {
        sweep: &d.sweep,
        reference: &d.reference,
        reference_time_s: REFERENCE_TIME_S,
        probe_bandwidth: !a.common.no_bandwidth_probe,
    };
    let base_value = study::active_get(&cfg.active, key);

    let mut cases = Vec::new();
    for &v in &values {
        let mut c = cfg.clone();
        study::active_set(&mut c.active, key, v)
            .map_err(|e| input_err(format!("--values {v}: {e}")))?;
        study::validate_config(&c, &mp0, &format!("--param {key} --values {v}"))
            .map_err(bad_input)?;
        let (sizing, c) = if key == "gear_ratio" {
            let (s, c) = study::size_motor(&cfg, v, criterion, load_moment).map_err(study_err)?;
            (Some(s), c)
        } else {
            (None, c)
        };
        let mp = estimate(&c).map_err(|e| input_err(format!("--param {key} --values {v}: {e}")))?;
        study::check_case(&mp, &runs)
            .map_err(|e| input_err(format!("--param {key} --values {v}: {e}")))?;
        let is_base = base_value.is_some_and(|b| b == v);
        cases.push(Case {
            header: fmt_plain(v),
            label: format!(
                "{key} = {}{}{}",
                fmt_plain(v),
                if is_base { " (baseline)" } else { "" },
                sizing.as_ref().map_or(String::new(), |s| format!(
                    ": T_mn = {:.4} N m ({}{})",
                    s.motor_torque_nominal_nm,
                    match s.criterion {
                        SizingCriterion::Moment => "moment criterion",
                        SizingCriterion::Acceleration => "acceleration criterion",
                        SizingCriterion::None => "motor kept",
                    },
                    if s.criterion == SizingCriterion::None {
                        String::new()
                    } else if s.met {
                        format!(", met, rel. error {:.1e}", s.rel_error.abs())
                    } else {
                        format!(", NOT met: {}", s.note)
                    }
                ))
            ),
            kind: if is_base {
                "baseline".into()
            } else {
                "case".into()
            },
            value: Some(v),
            factors: None,
            sizing,
            mp,
        });
    }
    let baseline = cases.iter().position(|c| c.kind == "baseline");
    let mut notes = vec![case_runs_text(runs.probe_bandwidth), accuracy_note()];
    if key == "gear_ratio" {
        notes.push(format!("motor re-sizing: {}; T_mn solved numerically (log-grid scan then bisection, each evaluation a full parameter generation with the MODEL.md 2.1.1 scaling laws, catalogue gearhead and ball screw, and a re-derived controller)", criterion.statement()));
    } else {
        notes.push(format!("plain sweep of [active].{key}: everything downstream re-generated (controller re-derived), no motor re-sizing"));
    }
    if baseline.is_none() {
        notes.push(format!(
            "the baseline value {key} = {} is not among --values: no deviations reported",
            base_value.map_or("n/a".into(), fmt_plain)
        ));
    }
    let meta = json!({
        "study": "sensitivity",
        "param": key,
        "values": values,
        "baseline_value": base_value,
        "sizing_criterion": if key == "gear_ratio" { json!({"name": criterion, "statement": criterion.statement()}) } else { Value::Null },
    });
    let probe = runs.probe_bandwidth;
    Ok(Prepared {
        cfg,
        mp0,
        load_moment,
        duties: d,
        probe,
        cases,
        reference: baseline,
        meta,
        notes,
        uncertainty: None,
    })
}

fn prepare_uncertainty(a: &UncertaintyArgs, cfg: Config) -> CliResult<Prepared> {
    if !(a.spread.is_finite() && a.spread > 0.0 && a.spread < 1.0) {
        return Err(input_err(format!(
            "--spread {}: must be a fraction with 0 < spread < 1 (0.2 = +-20 %)",
            a.spread
        )));
    }
    if a.samples == Some(0) {
        return Err(input_err(
            "--samples 0: give at least 1 sample (or omit --samples for the corners)".into(),
        ));
    }
    let mp0 = estimate(&cfg).map_err(bad_input)?;
    let mut names: Vec<String> = Vec::new();
    for raw in a.param.split(',') {
        let raw = raw.trim();
        if raw.is_empty() {
            return Err(input_err(format!("--param `{}`: empty name (give comma-separated parameter names, e.g. motor.kt,motor.inertia)", a.param)));
        }
        let n = study::resolve_param_name(&mp0, raw).map_err(|e| {
            input_err(format!(
                "--param: {e}\nvalid names ({} in all, by component):\n{}",
                mp0.params.len(),
                study::names_compact(&mp0)
            ))
        })?;
        if names.contains(&n) {
            return Err(input_err(format!("--param names `{n}` twice")));
        }
        names.push(n);
    }
    if names.len() > 12 {
        return Err(input_err(format!(
            "--param: {} names give 2^{} corner combinations; use at most 12 (or --samples)",
            names.len(),
            names.len()
        )));
    }
    let load_moment = study::nominal_load_moment_nm(&mp0).map_err(study_err)?;
    let d = duties()?;
    let runs = CaseRuns {
        sweep: &d.sweep,
        reference: &d.reference,
        reference_time_s: REFERENCE_TIME_S,
        probe_bandwidth: !a.common.no_bandwidth_probe,
    };
    let mut notes = vec![case_runs_text(runs.probe_bandwidth), accuracy_note()];
    notes.push("plant perturbed with ModelParams::set after generation: controller gains, limits and the mass budget stay at the nominal design (the model's back-EMF feed-forward term uses the plant Kt)".into());
    for n in &names {
        let v = mp0.get(n).map_err(bad_input)?;
        let p =
            study::perturb(&mp0, std::slice::from_ref(n), &[1.0 + a.spread]).map_err(bad_input)?;
        let reaches = study::perturbation_reaches_model(&mp0, &p)
            .map_err(|e| input_err(format!("--param {n}: {e}")))?;
        if v == 0.0 || !reaches {
            let w = if v == 0.0 {
                format!(
                    "warning: {n} is 0 in the nominal set: a relative perturbation leaves it at 0"
                )
            } else {
                format!("warning: {n} is not read by the model directly (it only feeds parameter generation): perturbing it after generation changes nothing; sweep the active parameter with `evdp study sensitivity` or pin a value through [overrides] instead")
            };
            eprintln!("{w}");
            notes.push(w);
        }
    }
    let (perts, mode) = match a.samples {
        None => (study::corner_cases(names.len(), a.spread), "corners"),
        Some(n) => {
            let mut rng = rand::rngs::StdRng::seed_from_u64(a.seed);
            (
                study::monte_carlo_cases(names.len(), a.spread, n as usize, &mut || {
                    rng.gen::<f64>()
                }),
                "monte_carlo",
            )
        }
    };
    let mut cases = Vec::with_capacity(perts.len());
    for (i, p) in perts.iter().enumerate() {
        let mp = study::perturb(&mp0, &names, &p.factors).map_err(bad_input)?;
        study::check_case(&mp, &runs).map_err(|e| {
            input_err(format!(
                "case {i} ({}): {e}",
                study::perturbation_label(p, &names)
            ))
        })?;
        cases.push(Case {
            header: study::perturbation_header(p, i),
            label: study::perturbation_label(p, &names),
            kind: p.kind.clone(),
            value: None,
            factors: Some(p.factors.clone()),
            sizing: None,
            mp,
        });
    }
    let legend: Vec<String> = names
        .iter()
        .enumerate()
        .map(|(j, n)| format!("P{} = {n}", j + 1))
        .collect();
    notes.push(match mode {
        "corners" => format!("corners: nominal; each parameter at x{:.3} and x{:.3} alone{}", 1.0 - a.spread, 1.0 + a.spread, if names.len() >= 2 { format!("; all {} combinations", 1usize << names.len()) } else { String::new() }),
        _ => format!("Monte Carlo: {} samples, factors independent and uniform in [{:.3}, {:.3}], rand StdRng::seed_from_u64({}); statistics over the samples (the nominal row is the reference)", a.samples.unwrap_or(0), 1.0 - a.spread, 1.0 + a.spread, a.seed),
    });
    let meta = json!({
        "study": "uncertainty",
        "mode": mode,
        "params": names,
        "legend": legend,
        "spread": a.spread,
        "samples": a.samples,
        "seed": if mode == "monte_carlo" { json!(a.seed) } else { Value::Null },
        "distribution": if mode == "monte_carlo" { json!("uniform in [1 - spread, 1 + spread], independent per parameter") } else { Value::Null },
    });
    let probe = runs.probe_bandwidth;
    Ok(Prepared {
        cfg,
        mp0,
        load_moment,
        duties: d,
        probe,
        cases,
        reference: Some(0),
        meta,
        notes,
        uncertainty: Some((names, perts)),
    })
}

fn accuracy_note() -> String {
    "accuracy: the settled-window error has no sensor noise or quantisation to limit it and is numerically ~0 with the integrating position loop; the whole-cycle rms (dominated by the 5 Hz square-wave steps at 2-3 s), the sweep gain/phase and the time at the current limit carry the dynamic differences".into()
}

/// A study set up and ready to run: its cases and everything its report needs.
struct Prepared {
    cfg: Config,
    mp0: ModelParams,
    load_moment: f64,
    duties: Duties,
    probe: bool,
    cases: Vec<Case>,
    reference: Option<usize>,
    meta: Value,
    notes: Vec<String>,
    uncertainty: Option<(Vec<String>, Vec<Perturbation>)>,
}

impl Prepared {
    fn runs(&self) -> CaseRuns<'_> {
        CaseRuns {
            sweep: &self.duties.sweep,
            reference: &self.duties.reference,
            reference_time_s: REFERENCE_TIME_S,
            probe_bandwidth: self.probe,
        }
    }
}

type CaseResult = Result<CaseMetrics, String>;

/// Run the cases `which` of `p` in parallel behind one progress bar; `done` is called for
/// each result as it is ready (the sharded run writes its case file there).
fn compute_cases(
    p: &Prepared,
    which: &[usize],
    jobs: Option<usize>,
    quiet: bool,
    done: &(dyn Fn(usize, &CaseResult) -> CliResult<()> + Sync),
) -> CliResult<Vec<CaseResult>> {
    let pb = if quiet {
        ProgressBar::hidden()
    } else {
        let pb = ProgressBar::new(which.len() as u64);
        pb.set_style(
            ProgressStyle::with_template(
                "{msg} [{bar:40}] {pos}/{len} cases, {elapsed} elapsed, eta {eta}",
            )
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
        );
        pb.set_message(format!("study {}", p.meta["study"].as_str().unwrap_or("")));
        pb
    };
    let runs = p.runs();
    let work = || -> CliResult<Vec<CaseResult>> {
        which
            .par_iter()
            .map(|&i| {
                let r = study::run_case(&p.cases[i].mp, &runs, p.load_moment)
                    .map_err(|e| format!("{e}"));
                done(i, &r)?;
                pb.inc(1);
                Ok(r)
            })
            .collect()
    };
    let results = match jobs {
        Some(0) => return Err(input_err("--jobs 0: give at least 1 worker thread".into())),
        Some(n) => rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build()
            .context("building the thread pool")?
            .install(work),
        None => work(),
    };
    pb.finish_and_clear();
    results
}

/// The study's summary: JSON, the table on standard output, and the page.
fn report(
    p: &Prepared,
    results: Vec<CaseResult>,
    json_path: Option<&Path>,
    out_dir: Option<&Path>,
    quiet: bool,
    timing: &str,
) -> CliResult<()> {
    let Prepared {
        cfg,
        mp0,
        load_moment,
        cases,
        reference,
        meta,
        uncertainty,
        ..
    } = p;
    let (load_moment, reference) = (*load_moment, *reference);
    let mut notes = p.notes.clone();
    let runs = p.runs();
    if let Some(demand) = study::sweep_accel_demand_rad_s2(runs.sweep) {
        notes.push(format!(
            "the sweep's peak angular acceleration demand is {demand:.0} rad/s^2 (2.5 deg at 20 Hz); compare with each case's peak swash acceleration capability against the nominal load moment of {load_moment:.2} N m"
        ));
    }
    let failed: Vec<(usize, &String)> = results
        .iter()
        .enumerate()
        .filter_map(|(i, r)| r.as_ref().err().map(|e| (i, e)))
        .collect();
    let metrics: Vec<Option<&CaseMetrics>> = results.iter().map(|r| r.as_ref().ok()).collect();
    let is_mc = meta["mode"] == "monte_carlo";
    let reference_m = reference.and_then(|i| metrics[i]);
    let pool: Vec<&CaseMetrics> = metrics
        .iter()
        .enumerate()
        .filter(|(i, _)| !is_mc || *i != 0)
        .filter_map(|(_, m)| *m)
        .collect();
    let agg = study::aggregate(reference_m, &pool);

    // ------------------------------------------------------------------ JSON
    let case_json: Vec<Value> = cases
        .iter()
        .zip(&results)
        .enumerate()
        .map(|(i, (c, r))| {
            let mut o = json!({
                "index": i,
                "header": c.header,
                "label": c.label,
                "kind": c.kind,
            });
            if let Some(v) = c.value {
                o["value"] = json!(v);
            }
            if let Some(f) = &c.factors {
                o["factors"] = json!(f);
            }
            if let Some(s) = &c.sizing {
                o["sizing"] = json!(s);
            }
            match r {
                Ok(m) => o["metrics"] = json!(m),
                Err(e) => o["error"] = json!(e),
            }
            o
        })
        .collect();
    let agg_json: serde_json::Map<String, Value> = METRICS
        .iter()
        .map(|d| {
            let (st, dev) = &agg[d.key];
            (
                d.key.to_string(),
                json!({"unit": d.unit_si, "stats": st, "deviation_from_reference": dev}),
            )
        })
        .collect();
    let mut doc = json!({
        "tool": "evdp study",
        "config_origin": cfg.origin,
        "parameter_set": mp0.name,
        "units": "SI: rad, rad/s^2, N m, N m/A, kg m^2, kg, W, Hz; gain in dB and phase in deg; efficiencies and fractions as ratios",
        "case_runs": case_runs_text(runs.probe_bandwidth),
        "load_moment_nominal_nm": load_moment,
        "sweep_accel_demand_rad_s2": study::sweep_accel_demand_rad_s2(runs.sweep),
        "reference_case": reference,
        "failed_cases": failed.len(),
        "cases": case_json,
        "aggregates": agg_json,
        "notes": notes,
    });
    if let (Value::Object(d), Value::Object(m)) = (&mut doc, meta.clone()) {
        for (k, v) in m {
            d.insert(k, v);
        }
    }
    let json_text = serde_json::to_string_pretty(&doc).context("serialising the study")? + "\n";
    if let Some(p) = json_path {
        write_atomic(p, &json_text)
            .with_context(|| format!("cannot write {}", p.display()))
            .map_err(bad_input)?;
    }

    // ------------------------------------------------------------------ table
    let headers: Vec<String> = cases.iter().map(|c| c.header.clone()).collect();
    let table = if is_mc {
        stats_table(meta, cases, &metrics, &agg)
    } else {
        case_table(meta, cases, &headers, &metrics, &failed)
    };
    {
        use std::io::Write;
        let mut out = std::io::stdout().lock();
        out.write_all(table.as_bytes())
            .and_then(|_| out.flush())
            .context("writing to standard output")?;
    }

    // ------------------------------------------------------------------ HTML
    if let Some(dir) = out_dir {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("cannot create directory {}", dir.display()))
            .map_err(bad_input)?;
        write_atomic(dir.join("summary.json"), &json_text)
            .with_context(|| format!("cannot write {}", dir.join("summary.json").display()))?;
        let html = html_page(
            meta,
            cfg,
            cases,
            &headers,
            &metrics,
            &agg,
            &notes,
            &table,
            is_mc,
            uncertainty.as_ref(),
        )?;
        write_atomic(dir.join("index.html"), html)
            .with_context(|| format!("cannot write {}", dir.join("index.html").display()))?;
    }
    if !quiet {
        eprintln!(
            "{timing}{}",
            out_dir.map_or(String::new(), |d| format!(
                "; wrote {}",
                Path::new(d).join("index.html").display()
            ))
        );
    }
    if let Some((i, e)) = failed.first() {
        return Err(Failure::from(anyhow::anyhow!(
            "{} of {} cases failed; first: case {i} ({}): {e}",
            failed.len(),
            cases.len(),
            cases[*i].label
        )));
    }
    Ok(())
}
