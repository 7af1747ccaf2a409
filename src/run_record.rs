//! Recording metadata and the recorder's life cycle, shared by `simulate --out`, `replay`,
//! `import`, `live` and `rig emulate` (moved out of cli_rig.rs so that no command module
//! imports another for them).

use crate::{bad_input, CliResult, Failure};
use anyhow::Context;
use recordings::writer::{EvdpMetadata, Recorder, RecorderOptions};
use sha2::{Digest, Sha256};
use std::io::{BufWriter, Seek, Write};
use std::path::Path;
use twin::params::{self, Config, ModelParams};

/// Everything a recording needs to describe the model it was made with.
pub struct RunInfo {
    pub params_toml: String,
    pub metadata: EvdpMetadata,
}

/// Hash of a parameter set (SHA-256 of its TOML text, hex).
pub fn params_hash(params_toml: &str) -> String {
    let d = Sha256::digest(params_toml.as_bytes());
    d.iter().map(|b| format!("{b:02x}")).collect()
}

/// Metadata and `params.toml` of a run.
pub fn run_info(
    cfg: &Config,
    mp: &ModelParams,
    synthetic: bool,
    extra: &[(&str, String)],
) -> CliResult<RunInfo> {
    let params_toml = params::config_toml(cfg, mp);
    let metadata = EvdpMetadata {
        program_version: format!("evdp {}", env!("CARGO_PKG_VERSION")),
        parameter_hash: params_hash(&params_toml),
        step_size_s: mp.get("numerics.step_s").map_err(bad_input)?,
        integrator: twin::sim::INTEGRATOR.to_string(),
        synthetic,
        extra: extra
            .iter()
            .map(|(k, v)| (k.to_string(), v.clone()))
            .collect(),
    };
    Ok(RunInfo {
        params_toml,
        metadata,
    })
}

/// Recorder options: deterministic output (no wall-clock chunking) when `deterministic`.
pub fn recorder_options(deterministic: bool) -> RecorderOptions {
    // zstd level 1: about 2x faster than the default level for ~10 % larger files of noisy
    // float data (measured on replay outputs)
    let mut o = RecorderOptions {
        compression_level: 1,
        ..RecorderOptions::default()
    };
    if deterministic {
        o.flush_wall_interval = None;
    }
    o
}

/// Create a recording with `params.toml` attached.
pub fn open_recorder(
    path: &Path,
    info: &RunInfo,
    deterministic: bool,
) -> CliResult<Recorder<BufWriter<std::fs::File>>> {
    let mut rec = Recorder::create(path, &info.metadata, recorder_options(deterministic))
        .map_err(crate::cli_output::io_failure)?;
    rec.attach(
        "params.toml",
        "application/toml",
        info.params_toml.as_bytes(),
    )
    .map_err(|e| Failure::from(anyhow::Error::from(e)))?;
    Ok(rec)
}

/// Finish a recording, reporting its summary on stderr.
/// Stop a [`recordings::ThreadedRecorder`] and finish its file; messages it had to drop (a full
/// queue) are reported on stderr, not fatal (live mode counts them).
pub fn finish_threaded<W: Write + Seek + Send + 'static>(
    rec: recordings::ThreadedRecorder<W>,
    path: &Path,
    quiet: bool,
) -> CliResult<()> {
    let (rec, dropped) = rec
        .finish()
        .with_context(|| format!("recording {}", path.display()))?;
    if dropped > 0 {
        eprintln!(
            "warning: {}: {dropped} messages were dropped because the recorder fell behind (queue full)",
            path.display()
        );
    }
    finish_recorder(rec, path, quiet)
}

pub fn finish_recorder<W: Write + Seek>(
    rec: Recorder<W>,
    path: &Path,
    quiet: bool,
) -> CliResult<()> {
    let file = rec.file().to_string();
    let s = rec.finish().with_context(|| format!("finishing {file}"))?;
    if !quiet {
        eprintln!("wrote {} ({} messages)", path.display(), s.messages);
    }
    Ok(())
}
