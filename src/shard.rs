//! Sharding of independent cases over the tasks of a batch scheduler (issue 18, CONTRACT.md
//! section 5 "Beyond one machine"), shared by `evdp study` and `evdp batch`.
//!
//! * `--shard I/N`: the I-th of N shards, **0-based** (I = 0 .. N-1), so a Slurm array is
//!   `--array=0-(N-1)` and a Kubernetes Indexed Job's `JOB_COMPLETION_INDEX` (0-based) fits
//!   as is. `--shard N` alone takes I from `SLURM_ARRAY_TASK_ID`, else from
//!   `JOB_COMPLETION_INDEX`. Shard I owns the cases whose index i has i mod N = I (round robin,
//!   so cases of different cost spread evenly).
//! * One result file per case, `DIR/case-NNNNNN.json`, written atomically
//!   ([`recordings::output::write_atomic`]): it names its study (`study_id`, the SHA-256 of the
//!   study's manifest `DIR/<kind>.json`: options, model, parameter-set hash, case count), its
//!   index, the result, and the SHA-256 of the result's JSON text. A case file that exists and
//!   checks is not computed again; a missing one is computed; a damaged one (unparsable, another
//!   study, another index, checksum mismatch) is reported and computed again.

use crate::{bad_input, CliResult, Failure};
use anyhow::anyhow;
use serde_json::{json, Value};
use sha2::{Digest, Sha256};
use std::path::{Path, PathBuf};

/// Environment variables the shard index is taken from, in this order.
pub const INDEX_ENV: [&str; 2] = ["SLURM_ARRAY_TASK_ID", "JOB_COMPLETION_INDEX"];

/// Case-file format tag.
const CASE_FORMAT: &str = "evdp-case/1";

/// The `--shard` help text (same for every command that takes it).
pub const SHARD_HELP: &str = "Run only shard I of N (0-based: I = 0..N-1; case i belongs to shard i mod N) and write one result file per case under --out DIR; cases already there are not computed again. `--shard N` alone takes I from SLURM_ARRAY_TASK_ID, else JOB_COMPLETION_INDEX (a Slurm array is then --array=0-(N-1)). Combine the shards with `merge`.";

/// One shard of a sharded run.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Shard {
    pub index: usize,
    pub count: usize,
    /// Where the index came from (`--shard` or an environment variable).
    pub source: String,
}

impl Shard {
    /// Does this shard own case `i`?
    pub fn owns(&self, i: usize) -> bool {
        i % self.count == self.index
    }
}

fn bad(msg: String) -> Failure {
    bad_input(anyhow!(msg))
}

/// Parse `--shard I/N` or `--shard N` (index from the environment through `env`).
pub fn parse_shard(text: &str, env: impl Fn(&str) -> Option<String>) -> CliResult<Shard> {
    let t = text.trim();
    let syntax = || {
        bad(format!(
            "--shard `{text}`: expected I/N (0-based shard index I and shard count N, e.g. 0/4) or N alone (I from {} or {})",
            INDEX_ENV[0], INDEX_ENV[1]
        ))
    };
    let (i_text, n_text) = match t.split_once('/') {
        Some((i, n)) => (Some(i.trim()), n.trim()),
        None => (None, t),
    };
    let count: usize = n_text.parse().map_err(|_| syntax())?;
    if count == 0 {
        return Err(bad(format!(
            "--shard `{text}`: the shard count N is 0; give N >= 1"
        )));
    }
    let (index, source) = match i_text {
        Some(i) => (
            i.parse::<usize>().map_err(|_| syntax())?,
            "--shard".to_string(),
        ),
        None => {
            let Some((name, value)) = INDEX_ENV.iter().find_map(|n| env(n).map(|v| (*n, v))) else {
                return Err(bad(format!(
                    "--shard {count}: no shard index: give --shard I/{count}, or run as a Slurm array task ({}) or a Kubernetes Indexed Job pod ({})",
                    INDEX_ENV[0], INDEX_ENV[1]
                )));
            };
            let i = value.trim().parse::<usize>().map_err(|_| {
                bad(format!(
                    "{name}=`{value}` is not a non-negative integer (the 0-based shard index for --shard {count})"
                ))
            })?;
            (i, name.to_string())
        }
    };
    if index >= count {
        return Err(bad(format!(
            "shard index {index} (from {source}) is not below the shard count {count}: shards are 0-based, I = 0..{} (a Slurm array for {count} shards is --array=0-{})",
            count - 1,
            count - 1
        )));
    }
    Ok(Shard {
        index,
        count,
        source,
    })
}

/// Lower-case hex SHA-256 of `bytes`.
pub fn sha256_hex(bytes: &[u8]) -> String {
    Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// The identity of a manifest: SHA-256 of its compact JSON.
pub fn study_id(manifest: &Value) -> String {
    sha256_hex(manifest.to_string().as_bytes())
}

/// Path of case `i` in `dir`.
pub fn case_path(dir: &Path, i: usize) -> PathBuf {
    dir.join(format!("case-{i:06}.json"))
}

/// What a case file holds.
#[derive(Debug)]
pub enum CaseState {
    Missing,
    /// The checked result.
    Done(Value),
    /// Why the file is not usable.
    Damaged(String),
}

/// Read and check case `i` of study `id` in `dir`.
pub fn read_case(dir: &Path, id: &str, i: usize) -> CaseState {
    let p = case_path(dir, i);
    let bytes = match std::fs::read(&p) {
        Ok(b) => b,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return CaseState::Missing,
        Err(e) => return CaseState::Damaged(format!("cannot read it: {e}")),
    };
    let v: Value = match serde_json::from_slice(&bytes) {
        Ok(v) => v,
        Err(e) => return CaseState::Damaged(format!("not valid JSON ({e})")),
    };
    if v["format"] != CASE_FORMAT {
        return CaseState::Damaged(format!(
            "format {} (expected \"{CASE_FORMAT}\")",
            v["format"]
        ));
    }
    if v["study_id"] != id {
        return CaseState::Damaged(format!(
            "belongs to another study (study_id {}, this study {id})",
            v["study_id"]
        ));
    }
    if v["index"].as_u64() != Some(i as u64) {
        return CaseState::Damaged(format!("holds case index {} (expected {i})", v["index"]));
    }
    let result = v["result"].clone();
    if !result.is_object() {
        return CaseState::Damaged("no result".into());
    }
    let sum = sha256_hex(result.to_string().as_bytes());
    if v["result_sha256"] != sum.as_str() {
        return CaseState::Damaged(format!(
            "checksum mismatch (result_sha256 {}, content {sum})",
            v["result_sha256"]
        ));
    }
    CaseState::Done(result)
}

/// Write case `i` of study `id` into `dir`, atomically.
pub fn write_case(dir: &Path, id: &str, i: usize, result: &Value) -> CliResult<()> {
    let doc = json!({
        "format": CASE_FORMAT,
        "study_id": id,
        "index": i,
        "result": result,
        "result_sha256": sha256_hex(result.to_string().as_bytes()),
    });
    let text = serde_json::to_string_pretty(&doc).map_err(anyhow::Error::from)? + "\n";
    let p = case_path(dir, i);
    recordings::output::write_atomic(&p, text)
        .map_err(|e| Failure::from(anyhow!("cannot write case file {}: {e}", p.display())))
}

/// Write `dir/name` (the manifest, with its `study_id`), or check that the one there is the
/// same study.
pub fn write_manifest(dir: &Path, name: &str, manifest: &Value) -> CliResult<String> {
    std::fs::create_dir_all(dir)
        .map_err(|e| bad(format!("cannot create directory {}: {e}", dir.display())))?;
    let id = study_id(manifest);
    let p = dir.join(name);
    let mut doc = manifest.clone();
    doc["study_id"] = json!(id);
    if let Ok(text) = std::fs::read_to_string(&p) {
        let old: Option<Value> = serde_json::from_str(&text).ok();
        match old {
            Some(o) if o == doc => return Ok(id),
            Some(o) => {
                return Err(bad(format!(
                    "{} belongs to another study (study_id {}, this run {id}): give another --out directory, or remove it",
                    p.display(),
                    o["study_id"]
                )))
            }
            None => {} // damaged manifest: rewritten below
        }
    }
    let text = serde_json::to_string_pretty(&doc).map_err(anyhow::Error::from)? + "\n";
    recordings::output::write_atomic(&p, text)
        .map_err(|e| Failure::from(anyhow!("cannot write {}: {e}", p.display())))?;
    Ok(id)
}

/// Read the manifests `dir/name` of every directory; they must be one study. Returns the
/// manifest (without `study_id`) and the id.
pub fn read_manifests(dirs: &[PathBuf], name: &str) -> CliResult<(Value, String)> {
    let mut first: Option<(Value, String, PathBuf)> = None;
    for d in dirs {
        let p = d.join(name);
        let text = std::fs::read_to_string(&p).map_err(|e| {
            bad(format!(
                "{}: cannot read the manifest ({e}); is {} the --out directory of a sharded run?",
                p.display(),
                d.display()
            ))
        })?;
        let mut v: Value = serde_json::from_str(&text).map_err(|e| {
            bad(format!(
                "{}: damaged manifest, not valid JSON ({e})",
                p.display()
            ))
        })?;
        let stated = v["study_id"].as_str().unwrap_or("").to_string();
        if let Value::Object(m) = &mut v {
            m.remove("study_id");
        }
        let id = study_id(&v);
        if stated != id {
            return Err(bad(format!(
                "{}: damaged manifest (study_id {stated:?} does not match its content, {id})",
                p.display()
            )));
        }
        match &first {
            None => first = Some((v, id, p)),
            Some((_, id0, p0)) if *id0 != id => {
                return Err(bad(format!(
                    "{} and {} are different studies (study_id {id0} vs {id}: other options, model or parameter set); merge the shards of one study",
                    p0.display(),
                    p.display()
                )))
            }
            Some(_) => {}
        }
    }
    first
        .map(|(v, id, _)| (v, id))
        .ok_or_else(|| bad("no directories to merge".into()))
}

/// Collect the results of all `n` cases of study `id` from `dirs`; the error names every
/// missing or damaged case.
pub fn collect_cases(dirs: &[PathBuf], id: &str, n: usize) -> CliResult<Vec<Value>> {
    let mut out = Vec::with_capacity(n);
    let mut problems = Vec::new();
    for i in 0..n {
        let mut found = None;
        let mut why = Vec::new();
        for d in dirs {
            match read_case(d, id, i) {
                CaseState::Done(v) => {
                    found = Some(v);
                    break;
                }
                CaseState::Missing => {}
                CaseState::Damaged(r) => {
                    why.push(format!("{}: damaged: {r}", case_path(d, i).display()))
                }
            }
        }
        match found {
            Some(v) => out.push(v),
            None => {
                if why.is_empty() {
                    why.push(format!(
                        "missing ({} not found)",
                        dirs.iter()
                            .map(|d| case_path(d, i).display().to_string())
                            .collect::<Vec<_>>()
                            .join(", ")
                    ));
                }
                problems.push(format!("case {i}: {}", why.join("; ")));
            }
        }
    }
    if !problems.is_empty() {
        return Err(bad(format!(
            "{} of {n} cases are missing or damaged (rerun the shards that own them; a rerun computes only those):\n  {}",
            problems.len(),
            problems.join("\n  ")
        )));
    }
    Ok(out)
}

/// Outcome of one shard task, for its report line.
#[derive(Debug, Default)]
pub struct ShardTally {
    pub owned: usize,
    pub computed: usize,
    pub already_done: usize,
    pub damaged_redone: usize,
    pub failed: usize,
}

impl ShardTally {
    pub fn line(&self, shard: &Shard, dir: &Path) -> String {
        format!(
            "shard {}/{} (index from {}): {} case{}, {} computed, {} already done{}{}; case files in {}",
            shard.index,
            shard.count,
            shard.source,
            self.owned,
            if self.owned == 1 { "" } else { "s" },
            self.computed,
            self.already_done,
            if self.damaged_redone > 0 {
                format!(", {} damaged ones redone", self.damaged_redone)
            } else {
                String::new()
            },
            if self.failed > 0 {
                format!(", {} failed", self.failed)
            } else {
                String::new()
            },
            dir.display()
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn none(_: &str) -> Option<String> {
        None
    }

    #[test]
    fn shard_syntax_and_errors() {
        let s = parse_shard("1/4", none).ok().expect("1/4");
        assert_eq!((s.index, s.count), (1, 4));
        assert!(s.owns(5) && !s.owns(4));
        for bad_text in ["4/4", "0/0", "x/3", "1/", "/3", "-1/3", "1/2/3", "", "3"] {
            assert!(parse_shard(bad_text, none).is_err(), "{bad_text} accepted");
        }
        let Err(e) = parse_shard("4/4", none) else {
            panic!("4/4 accepted")
        };
        assert!(e.err.to_string().contains("0-based"), "{}", e.err);
        let slurm = |n: &str| (n == "SLURM_ARRAY_TASK_ID").then(|| "2".to_string());
        let s = parse_shard("3", slurm).ok().expect("env");
        assert_eq!(
            (s.index, s.count, s.source.as_str()),
            (2, 3, "SLURM_ARRAY_TASK_ID")
        );
        let k8s = |n: &str| (n == "JOB_COMPLETION_INDEX").then(|| "0".to_string());
        assert_eq!(parse_shard("2", k8s).ok().expect("k8s").index, 0);
        let junk = |n: &str| (n == "SLURM_ARRAY_TASK_ID").then(|| "1-3".to_string());
        let Err(e) = parse_shard("3", junk) else {
            panic!("junk accepted")
        };
        assert!(
            e.err.to_string().contains("SLURM_ARRAY_TASK_ID=`1-3`"),
            "{}",
            e.err
        );
        let high = |n: &str| (n == "SLURM_ARRAY_TASK_ID").then(|| "3".to_string());
        assert!(parse_shard("3", high).is_err());
    }

    #[test]
    fn case_files_check() {
        let dir = std::env::temp_dir().join(format!("evdp-shard-unit-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        let r = json!({"metrics": {"x": 0.1f64 + 0.2f64}});
        write_case(&dir, "abc", 3, &r).ok().expect("write");
        assert!(matches!(read_case(&dir, "abc", 3), CaseState::Done(v) if v == r));
        assert!(matches!(read_case(&dir, "abd", 3), CaseState::Damaged(_)));
        assert!(matches!(read_case(&dir, "abc", 4), CaseState::Missing));
        let p = case_path(&dir, 3);
        let t = std::fs::read_to_string(&p).expect("read");
        std::fs::write(&p, t.replace("0.30000000000000004", "0.3")).expect("write");
        assert!(
            matches!(read_case(&dir, "abc", 3), CaseState::Damaged(ref w) if w.contains("checksum"))
        );
        std::fs::write(&p, "{").expect("write");
        assert!(matches!(read_case(&dir, "abc", 3), CaseState::Damaged(_)));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
