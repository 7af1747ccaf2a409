//! `evdp study --shard I/N` and `evdp study merge` (issue 18): the shard manifest, the case
//! files of one shard, and the merge that rebuilds the study and reports it as the unsharded
//! run does (a child module of `cli_study`, so it uses the same set-up and report code).

use super::*;

/// Where the model came from, as the shard manifest records it, and the configuration.
pub(super) fn model_record(m: &ModelSource) -> CliResult<(Config, Value)> {
    let record = match (&m.preset, &m.config) {
        (Some(p), _) => json!({ "preset": p }),
        (None, Some(path)) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("cannot read configuration file {}", path.display()))
                .map_err(bad_input)?;
            json!({ "config_origin": path.display().to_string(), "config_toml": text })
        }
        (None, None) => json!({ "preset": Value::Null }),
    };
    Ok((config_of_record(&record)?, record))
}

/// The configuration of a [`model_record`] (as `ModelSource::config` loads it).
fn config_of_record(r: &Value) -> CliResult<Config> {
    match (r["preset"].as_str(), r["config_toml"].as_str()) {
        (Some(p), _) => Config::preset(p).map_err(bad_input),
        (None, Some(text)) => {
            Config::from_toml_str(text, r["config_origin"].as_str().unwrap_or(""))
                .map_err(bad_input)
        }
        (None, None) => Config::preset("evdp37kw").map_err(bad_input),
    }
}

/// The study's options as the shard manifest records them (what `merge` rebuilds it from).
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq)]
#[serde(tag = "study", rename_all = "snake_case")]
pub(super) enum Spec {
    Sensitivity {
        param: String,
        values: String,
        sizing: Option<SizingArg>,
    },
    Uncertainty {
        param: String,
        spread: f64,
        samples: Option<u64>,
        seed: u64,
    },
}

const MANIFEST: &str = "study.json";

fn manifest(p: &Prepared, spec: &Spec, record: Value) -> CliResult<Value> {
    let toml = twin::params::config_toml(&p.cfg, &p.mp0);
    Ok(json!({
        "format": "evdp-study-shards/1",
        "program": format!("evdp {}", env!("CARGO_PKG_VERSION")),
        "spec": serde_json::to_value(spec).context("study options")?,
        "no_bandwidth_probe": !p.probe,
        "model": record,
        "parameter_set": p.mp0.name,
        "parameter_set_sha256": crate::shard::sha256_hex(toml.as_bytes()),
        "cases": p.cases.len(),
    }))
}

fn case_result_json(r: &CaseResult) -> Value {
    match r {
        Ok(m) => json!({ "metrics": m }),
        Err(e) => json!({ "error": e }),
    }
}

fn case_result_of_json(v: &Value, i: usize) -> CliResult<CaseResult> {
    if let Some(e) = v.get("error").and_then(Value::as_str) {
        return Ok(Err(e.to_string()));
    }
    serde_json::from_value::<CaseMetrics>(v["metrics"].clone())
        .map(Ok)
        .map_err(|e| input_err(format!("case {i}: damaged metrics in its case file ({e})")))
}

pub(super) fn parse_shard_arg(c: &CommonArgs) -> CliResult<Option<crate::shard::Shard>> {
    c.shard
        .as_deref()
        .map(|t| crate::shard::parse_shard(t, |n| std::env::var(n).ok()))
        .transpose()
}

/// Run a prepared study: all of it (and report), or one shard (case files only).
pub(super) fn execute(
    common: &CommonArgs,
    shard: Option<crate::shard::Shard>,
    p: Prepared,
    spec: &Spec,
    record: Value,
) -> CliResult<()> {
    use crate::shard::{read_case, write_case, write_manifest, CaseState, ShardTally};
    let Some(shard) = shard else {
        let t0 = std::time::Instant::now();
        let all: Vec<usize> = (0..p.cases.len()).collect();
        let results = compute_cases(&p, &all, common.jobs, common.quiet, &|_, _| Ok(()))?;
        let wall = t0.elapsed().as_secs_f64();
        let threads = common.jobs.unwrap_or_else(rayon::current_num_threads);
        return report(
            &p,
            results,
            common.json.as_deref(),
            common.out.as_deref(),
            common.quiet,
            &format!(
                "{} cases in {wall:.2} s wall on {threads} threads",
                p.cases.len()
            ),
        );
    };
    let dir = common
        .out
        .as_deref()
        .ok_or_else(|| input_err("--shard needs --out DIR (where the case files go)".into()))?;
    let id = write_manifest(dir, MANIFEST, &manifest(&p, spec, record)?)?;
    let mut tally = ShardTally::default();
    let mut todo = Vec::new();
    for i in (0..p.cases.len()).filter(|&i| shard.owns(i)) {
        tally.owned += 1;
        match read_case(dir, &id, i) {
            CaseState::Done(_) => tally.already_done += 1,
            CaseState::Missing => todo.push(i),
            CaseState::Damaged(why) => {
                eprintln!(
                    "{}: damaged ({why}): computing case {i} again",
                    crate::shard::case_path(dir, i).display()
                );
                tally.damaged_redone += 1;
                todo.push(i);
            }
        }
    }
    let t0 = std::time::Instant::now();
    let results = compute_cases(&p, &todo, common.jobs, common.quiet, &|i, r| {
        write_case(dir, &id, i, &case_result_json(r))
    })?;
    tally.computed = results.len();
    tally.failed = results.iter().filter(|r| r.is_err()).count();
    if !common.quiet {
        eprintln!(
            "{} in {:.2} s wall",
            tally.line(&shard, dir),
            t0.elapsed().as_secs_f64()
        );
    }
    if tally.failed > 0 {
        return Err(Failure::from(anyhow::anyhow!(
            "{} of {} cases of shard {}/{} failed (their errors are in the case files and the merged summary)",
            tally.failed,
            results.len(),
            shard.index,
            shard.count
        )));
    }
    Ok(())
}

/// `evdp study merge`: rebuild the study from the manifest, take the results from the case files.
pub(super) fn cmd_merge(m: &MergeArgs) -> CliResult<()> {
    let (man, id) = crate::shard::read_manifests(&m.dirs, MANIFEST)?;
    if man["format"] != "evdp-study-shards/1" {
        return Err(input_err(format!(
            "{}: not a study shard manifest (format {})",
            m.dirs[0].join(MANIFEST).display(),
            man["format"]
        )));
    }
    let spec: Spec = serde_json::from_value(man["spec"].clone()).map_err(|e| {
        input_err(format!(
            "{}: damaged study options ({e})",
            m.dirs[0].join(MANIFEST).display()
        ))
    })?;
    let cfg = config_of_record(&man["model"])?;
    let common = CommonArgs {
        model: ModelSource {
            preset: None,
            config: None,
        },
        out: None,
        json: None,
        quiet: true,
        jobs: None,
        no_bandwidth_probe: man["no_bandwidth_probe"].as_bool().unwrap_or(false),
        shard: None,
    };
    let p = match spec.clone() {
        Spec::Sensitivity {
            param,
            values,
            sizing,
        } => prepare_sensitivity(
            &SensitivityArgs {
                common,
                param,
                values,
                sizing,
            },
            cfg,
        )?,
        Spec::Uncertainty {
            param,
            spread,
            samples,
            seed,
        } => prepare_uncertainty(
            &UncertaintyArgs {
                common,
                param,
                spread,
                samples,
                seed,
            },
            cfg,
        )?,
    };
    let rebuilt = manifest(&p, &spec, man["model"].clone())?;
    if crate::shard::study_id(&rebuilt) != id {
        return Err(input_err(format!(
            "{}: the study rebuilt from this manifest differs from the one the shards ran (another program version or parameter generation: parameter_set_sha256 {} vs {}); rerun the shards with this program",
            m.dirs[0].join(MANIFEST).display(),
            man["parameter_set_sha256"],
            rebuilt["parameter_set_sha256"]
        )));
    }
    let values = crate::shard::collect_cases(&m.dirs, &id, p.cases.len())?;
    let results = values
        .iter()
        .enumerate()
        .map(|(i, v)| case_result_of_json(v, i))
        .collect::<CliResult<Vec<_>>>()?;
    report(
        &p,
        results,
        m.json.as_deref(),
        m.out.as_deref(),
        m.quiet,
        &format!(
            "merged {} cases from {} director{}",
            p.cases.len(),
            m.dirs.len(),
            if m.dirs.len() == 1 { "y" } else { "ies" }
        ),
    )
}
