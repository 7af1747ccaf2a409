//! `evdp batch replay|calibrate|merge` (issue 18): replay or calibrate many recordings, one
//! case per recording (replay) or per line of a list (calibrate: the recordings on one line are
//! calibrated together), all at once or as shards of a batch scheduler (`--shard I/N --out
//! DIR`, see `crate::shard`), and merge the shards into the same summary, byte for byte.
//!
//! A case's result is what `evdp replay --summary` (the residual statistics) or `evdp
//! calibrate --summary` (the fit summary plus the fitted
//! configuration as TOML text) would write for it, without the wall-clock figures `timing_s` and
//! `wall_time_s`; a case that fails carries its error instead.

use crate::cli_calib::{fail, header, load_inputs, load_options, REPLAY_RATE_HZ};
use crate::cli_rig::{model_of_recording, replay_through};
use crate::shard::{
    case_path, collect_cases, parse_shard, read_case, read_manifests, sha256_hex, write_case,
    write_manifest, CaseState, ShardTally, SHARD_HELP,
};
use crate::{bad_input, CliResult, Failure, ModelSource};
use anyhow::{anyhow, Context};
use calibration::calibrate::{calibrate, fitted_config, replay_all};
use clap::{Args, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;
use recordings::msgs::topics;
use recordings::output::{refuse_input, write_atomic};
use rig_io::runner::RunnerOptions;
use serde_json::{json, Value};
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(Args, Debug)]
pub struct BatchArgs {
    #[command(subcommand)]
    pub kind: BatchKind,
}

#[derive(Subcommand, Debug)]
pub enum BatchKind {
    /// Replay each recording through the twin (as `evdp replay`); one case per recording.
    Replay(BatchCommon),
    /// Calibrate each case (as `evdp calibrate`): one case per recording given on the command
    /// line, or per line of --list (the recordings on one line are calibrated together).
    Calibrate(BatchCalibrateArgs),
    /// Combine the case files of a sharded batch into the same summary, byte for byte, as the
    /// unsharded run's --json.
    Merge(BatchMergeArgs),
}

#[derive(Args, Debug)]
pub struct BatchCommon {
    /// Recordings (MCAP with RigSample messages), one case each.
    #[arg(value_name = "RECORDING")]
    pub inputs: Vec<PathBuf>,
    /// A list of cases, one per line (after those on the command line): recordings separated
    /// by whitespace (several only for calibrate), relative to the working directory; blank
    /// lines and lines starting with # are skipped.
    #[arg(long, value_name = "FILE")]
    pub list: Option<PathBuf>,
    /// Model for every case: default from each case's (first) recording's params.toml.
    #[command(flatten)]
    pub model: ModelSource,
    /// Topic of the rig samples.
    #[arg(long, default_value = topics::RIG_SAMPLE)]
    pub topic: String,
    #[arg(long, value_name = "I/N", long_help = SHARD_HELP, requires = "out", conflicts_with = "json")]
    pub shard: Option<String>,
    /// Case directory of a sharded run (`--shard`); without --shard: write DIR/summary.json.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Write the summary (every case's result, SI units) as JSON.
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
    /// Cases run at the same time (default: one per core).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// No progress bar and no timing line.
    #[arg(long)]
    pub quiet: bool,
}

#[derive(Args, Debug)]
pub struct BatchCalibrateArgs {
    #[command(flatten)]
    pub common: BatchCommon,
    /// Fits: `auto`, `all`, or a comma list of leakage, friction, motor (as `evdp calibrate`).
    #[arg(long, default_value = "auto")]
    pub fit: String,
}

#[derive(Args, Debug)]
pub struct BatchMergeArgs {
    /// The --out directories of the shards.
    #[arg(required = true, value_name = "DIR")]
    pub dirs: Vec<PathBuf>,
    /// Write the summary JSON here.
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
    /// Write DIR2/summary.json.
    #[arg(long, value_name = "DIR2")]
    pub out: Option<PathBuf>,
    #[arg(long)]
    pub quiet: bool,
}

const MANIFEST: &str = "batch.json";
const FORMAT: &str = "evdp-batch-shards/1";

fn bad(msg: String) -> Failure {
    bad_input(anyhow!(msg))
}

pub fn cmd_batch(a: &BatchArgs) -> CliResult<()> {
    match &a.kind {
        BatchKind::Replay(c) => run(c, None),
        BatchKind::Calibrate(c) => run(&c.common, Some(&c.fit)),
        BatchKind::Merge(m) => cmd_merge(m),
    }
}

/// The cases: one per positional recording, then one per line of --list.
fn cases(c: &BatchCommon, calibrate: bool) -> CliResult<Vec<Vec<PathBuf>>> {
    let mut out: Vec<Vec<PathBuf>> = c.inputs.iter().map(|p| vec![p.clone()]).collect();
    if let Some(list) = &c.list {
        let text = std::fs::read_to_string(list)
            .map_err(|e| bad(format!("--list {}: cannot read it ({e})", list.display())))?;
        for (n, line) in text.lines().enumerate() {
            let line = line.trim();
            if line.is_empty() || line.starts_with('#') {
                continue;
            }
            let paths: Vec<PathBuf> = line.split_whitespace().map(PathBuf::from).collect();
            if !calibrate && paths.len() > 1 {
                return Err(bad(format!(
                    "--list {} line {}: {} recordings on one line; batch replay takes one per line",
                    list.display(),
                    n + 1,
                    paths.len()
                )));
            }
            out.push(paths);
        }
    }
    if out.is_empty() {
        return Err(bad(
            "no cases: give recordings on the command line or --list FILE".into(),
        ));
    }
    Ok(out)
}

/// The manifest: what identifies the batch (kind, cases, options, model).
fn manifest(c: &BatchCommon, fit: Option<&str>, cases: &[Vec<PathBuf>]) -> CliResult<Value> {
    let model = match (&c.model.preset, &c.model.config) {
        (Some(p), _) => json!({ "preset": p }),
        (None, Some(path)) => {
            let bytes = std::fs::read(path).map_err(|e| {
                bad(format!(
                    "cannot read configuration file {} ({e})",
                    path.display()
                ))
            })?;
            json!({ "config": path.display().to_string(), "config_sha256": sha256_hex(&bytes) })
        }
        (None, None) => json!({ "from": "each case's params.toml attachment" }),
    };
    Ok(json!({
        "format": FORMAT,
        "program": format!("evdp {}", env!("CARGO_PKG_VERSION")),
        "kind": if fit.is_some() { "calibrate" } else { "replay" },
        "model": model,
        "topic": c.topic,
        "fit": fit,
        "cases": cases
            .iter()
            .map(|c| c.iter().map(|p| p.display().to_string()).collect::<Vec<_>>())
            .collect::<Vec<_>>(),
    }))
}

/// Run one case; its error becomes its result.
fn run_case(c: &BatchCommon, fit: Option<&str>, inputs: &[PathBuf]) -> Value {
    let r = match fit {
        None => replay_case(c, &inputs[0]),
        Some(f) => calibrate_case(c, f, inputs),
    };
    match r {
        Ok(v) => v,
        Err(e) => json!({ "error": format!("{:#}", e.err) }),
    }
}

fn replay_case(c: &BatchCommon, input: &Path) -> CliResult<Value> {
    let (_, mp, _) = model_of_recording(input, &c.model)?;
    let stats = replay_through(
        input,
        &c.topic,
        &mp,
        RunnerOptions::default(),
        None,
        // a case is atomic (its file appears only when complete): a signal ends the process
        &rig_io::signals::StopSignal::new(),
        true,
        false,
        None,
        // the detector with `replay`'s defaults, so a case is what `replay --summary` writes
        Some(rig_io::faults::DetectorConfig::default()),
        &mut |_, _, _, _, _| Ok(()),
    )?;
    Ok(json!({ "replay": serde_json::to_value(&stats).context("replay summary")? }))
}

fn calibrate_case(c: &BatchCommon, fit: &str, inputs: &[PathBuf]) -> CliResult<Value> {
    let (data, cfg, mp) = load_inputs(inputs, &c.model, &c.topic)?;
    let opts = load_options(fit, None, None)?;
    let replayed = replay_all(data, &mp, REPLAY_RATE_HZ).map_err(fail)?;
    let cal = calibrate(&replayed, &mp, &opts).map_err(fail)?;
    let origins = replayed.iter().map(|r| r.data.origin.as_str());
    let (text, _) =
        fitted_config(&cfg, &mp, &cal.overrides, &header(origins, &cal)).map_err(fail)?;
    let mut v = serde_json::to_value(&cal).context("calibration summary")?;
    strip_wall_clock(&mut v);
    Ok(json!({ "calibration": v, "fitted_config_toml": text }))
}

/// Remove the wall-clock figures (`timing_s`, `wall_time_s`) at any depth: they differ run to
/// run, and the merged summary must equal the unsharded one byte for byte.
fn strip_wall_clock(v: &mut Value) {
    match v {
        Value::Object(m) => {
            m.remove("timing_s");
            m.remove("wall_time_s");
            m.values_mut().for_each(strip_wall_clock);
        }
        Value::Array(a) => a.iter_mut().for_each(strip_wall_clock),
        _ => {}
    }
}

/// Values as they come back from a case file (the unsharded run passes its results through
/// the same text form, so both summaries are built from identical values).
fn through_text(v: &Value) -> CliResult<Value> {
    serde_json::from_str(&v.to_string()).map_err(|e| Failure::from(anyhow!("case result: {e}")))
}

fn progress(n: usize, quiet: bool, what: &str) -> ProgressBar {
    if quiet {
        return ProgressBar::hidden();
    }
    let pb = ProgressBar::new(n as u64);
    pb.set_style(
        ProgressStyle::with_template(
            "{msg} [{bar:40}] {pos}/{len} cases, {elapsed} elapsed, eta {eta}",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    pb.set_message(format!("batch {what}"));
    pb
}

fn run(c: &BatchCommon, fit: Option<&String>) -> CliResult<()> {
    let fit = fit.map(String::as_str);
    let shard = c
        .shard
        .as_deref()
        .map(|t| parse_shard(t, |n| std::env::var(n).ok()))
        .transpose()?;
    if fit.is_some() {
        load_options(fit.unwrap_or("auto"), None, None)?; // a bad --fit fails before any work
    }
    let cases = cases(c, fit.is_some())?;
    let inputs: Vec<&PathBuf> = cases.iter().flatten().collect();
    for o in [
        c.json.as_ref(),
        c.out.as_ref().map(|d| d.join("summary.json")).as_ref(),
    ]
    .into_iter()
    .flatten()
    {
        refuse_input(o, &inputs).map_err(bad_input)?;
    }
    let man = manifest(c, fit, &cases)?;
    let what = if fit.is_some() { "calibrate" } else { "replay" };
    let pool = match c.jobs {
        Some(0) => return Err(bad("--jobs 0: give at least 1".into())),
        Some(n) => Some(
            rayon::ThreadPoolBuilder::new()
                .num_threads(n)
                .build()
                .context("building the thread pool")?,
        ),
        None => None,
    };
    let t0 = Instant::now();
    let Some(shard) = shard else {
        let pb = progress(cases.len(), c.quiet, what);
        let work = || -> Vec<Value> {
            cases
                .par_iter()
                .map(|inp| {
                    let v = run_case(c, fit, inp);
                    pb.inc(1);
                    v
                })
                .collect()
        };
        let results = match &pool {
            Some(p) => p.install(work),
            None => work(),
        };
        pb.finish_and_clear();
        let results = results
            .iter()
            .map(through_text)
            .collect::<CliResult<Vec<_>>>()?;
        let timing = format!(
            "{} cases in {:.2} s wall",
            cases.len(),
            t0.elapsed().as_secs_f64()
        );
        return report(
            &man,
            &results,
            c.json.as_deref(),
            c.out.as_deref(),
            c.quiet,
            &timing,
        );
    };
    let dir = c
        .out
        .as_deref()
        .ok_or_else(|| bad("--shard needs --out DIR (where the case files go)".into()))?;
    let id = write_manifest(dir, MANIFEST, &man)?;
    let mut tally = ShardTally::default();
    let mut todo = Vec::new();
    for i in (0..cases.len()).filter(|&i| shard.owns(i)) {
        tally.owned += 1;
        match read_case(dir, &id, i) {
            CaseState::Done(_) => tally.already_done += 1,
            CaseState::Missing => todo.push(i),
            CaseState::Damaged(why) => {
                eprintln!(
                    "{}: damaged ({why}): computing case {i} again",
                    case_path(dir, i).display()
                );
                tally.damaged_redone += 1;
                todo.push(i);
            }
        }
    }
    let pb = progress(todo.len(), c.quiet, what);
    let work = || -> CliResult<Vec<bool>> {
        todo.par_iter()
            .map(|&i| {
                let v = run_case(c, fit, &cases[i]);
                write_case(dir, &id, i, &v)?;
                pb.inc(1);
                Ok(v.get("error").is_some())
            })
            .collect()
    };
    let failed = match &pool {
        Some(p) => p.install(work),
        None => work(),
    }?;
    pb.finish_and_clear();
    tally.computed = failed.len();
    tally.failed = failed.iter().filter(|f| **f).count();
    if !c.quiet {
        eprintln!(
            "{} in {:.2} s wall",
            tally.line(&shard, dir),
            t0.elapsed().as_secs_f64()
        );
    }
    if tally.failed > 0 {
        return Err(Failure::from(anyhow!(
            "{} of {} cases of shard {}/{} failed (their errors are in the case files and the merged summary)",
            tally.failed,
            failed.len(),
            shard.index,
            shard.count
        )));
    }
    Ok(())
}

/// The summary document, its file(s), and one line per case on standard output.
fn report(
    man: &Value,
    results: &[Value],
    json_path: Option<&Path>,
    out_dir: Option<&Path>,
    quiet: bool,
    timing: &str,
) -> CliResult<()> {
    let names = man["cases"].as_array().cloned().unwrap_or_default();
    let mut failed = Vec::new();
    let mut lines = String::new();
    let case_docs: Vec<Value> = results
        .iter()
        .enumerate()
        .map(|(i, r)| {
            let inputs = names.get(i).cloned().unwrap_or(Value::Null);
            let shown = inputs
                .as_array()
                .map(|a| {
                    a.iter()
                        .filter_map(Value::as_str)
                        .collect::<Vec<_>>()
                        .join(" ")
                })
                .unwrap_or_default();
            let mut o = json!({ "index": i, "inputs": inputs });
            if let (Value::Object(d), Value::Object(m)) = (&mut o, r) {
                for (k, v) in m {
                    d.insert(k.clone(), v.clone());
                }
            }
            match r.get("error").and_then(Value::as_str) {
                Some(e) => {
                    failed.push((i, e.to_string()));
                    lines.push_str(&format!("[{i}] {shown}: FAILED: {e}\n"));
                }
                None => lines.push_str(&format!("[{i}] {shown}: ok\n")),
            }
            o
        })
        .collect();
    let doc = json!({
        "tool": format!("evdp batch {}", man["kind"].as_str().unwrap_or("")),
        "program": man["program"],
        "model": man["model"],
        "topic": man["topic"],
        "fit": man["fit"],
        "units": "SI",
        "case_count": results.len(),
        "failed_cases": failed.len(),
        "cases": case_docs,
    });
    let text = serde_json::to_string_pretty(&doc).context("serialising the summary")? + "\n";
    if let Some(p) = json_path {
        write_atomic(p, &text).with_context(|| format!("cannot write {}", p.display()))?;
    }
    if let Some(d) = out_dir {
        std::fs::create_dir_all(d)
            .map_err(|e| bad(format!("cannot create directory {}: {e}", d.display())))?;
        let p = d.join("summary.json");
        write_atomic(&p, &text).with_context(|| format!("cannot write {}", p.display()))?;
    }
    print!("{lines}");
    if !quiet {
        eprintln!("{timing}");
    }
    if let Some((i, e)) = failed.first() {
        return Err(Failure::from(anyhow!(
            "{} of {} cases failed; first: case {i}: {e}",
            failed.len(),
            results.len()
        )));
    }
    Ok(())
}

fn cmd_merge(m: &BatchMergeArgs) -> CliResult<()> {
    let (man, id) = read_manifests(&m.dirs, MANIFEST)?;
    if man["format"] != FORMAT {
        return Err(bad(format!(
            "{}: not a batch shard manifest (format {})",
            m.dirs[0].join(MANIFEST).display(),
            man["format"]
        )));
    }
    let n = man["cases"].as_array().map_or(0, Vec::len);
    let results = collect_cases(&m.dirs, &id, n)?;
    report(
        &man,
        &results,
        m.json.as_deref(),
        m.out.as_deref(),
        m.quiet,
        &format!(
            "merged {n} cases from {} director{}",
            m.dirs.len(),
            if m.dirs.len() == 1 { "y" } else { "ies" }
        ),
    )
}
