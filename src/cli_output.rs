//! Output files of every command (issue 19, item 1): checked against the inputs before any
//! work starts, and written whole or not at all.
//!
//! - [`refuse_inputs`]: an output that is the same file as an input (same device and inode:
//!   also through a hard link or a symlink) or as another output is bad usage (exit 2), and
//!   the message names both paths;
//! - [`write_output`]: a temporary file in the destination's directory, renamed into place
//!   when complete; a file that cannot be written is a runtime failure (exit 1), for every
//!   option of every command.

use crate::{bad_input, CliResult, Failure, ModelSource};
use anyhow::anyhow;
use std::path::{Path, PathBuf};

/// Refuses any of `outputs` that is one of `inputs` or another output (exit 2).
pub fn refuse_inputs(outputs: &[(&str, Option<&Path>)], inputs: &[&Path]) -> CliResult<()> {
    let given: Vec<(&str, &Path)> = outputs
        .iter()
        .filter_map(|(opt, p)| p.map(|p| (*opt, p)))
        .collect();
    for (i, (opt, out)) in given.iter().enumerate() {
        recordings::output::refuse_input(out, inputs)
            .map_err(|e| bad_input(anyhow!("{opt}: {e}")))?;
        for (opt2, other) in &given[i + 1..] {
            if out == other
                || recordings::output::refuse_input(out, &[other]).is_err()
                || (absolute(out) == absolute(other))
            {
                return Err(bad_input(anyhow!(
                    "{opt} {} and {opt2} {} are the same file: give each output its own path",
                    out.display(),
                    other.display()
                )));
            }
        }
    }
    Ok(())
}

fn absolute(p: &Path) -> Option<PathBuf> {
    std::path::absolute(p).ok()
}

/// The files a model source reads (the `--config` file).
pub fn model_inputs(model: &ModelSource) -> Vec<&Path> {
    model.config.as_deref().into_iter().collect()
}

/// The file behind a duty argument when it is one (not a built-in name).
pub fn duty_input(duty: &str) -> Option<&Path> {
    let p = Path::new(duty);
    p.is_file().then_some(p)
}

/// Writes `bytes` to `path` atomically; failure to write is a runtime failure (exit 1).
pub fn write_output(path: &Path, bytes: impl AsRef<[u8]>) -> CliResult<()> {
    recordings::output::write_atomic(path, bytes).map_err(io_failure)
}

/// An I/O error of an output: exit 1.
pub fn io_failure(e: recordings::Error) -> Failure {
    Failure {
        code: 1,
        err: anyhow::Error::from(e),
    }
}
