//! `evdp fmu export`: the twin as a co-simulation FMU (FMI 2.0, Linux x86-64).

use crate::{bad_input, CliResult, ModelSource};
use anyhow::Context;
use clap::{Args, Subcommand};
use std::path::{Path, PathBuf};

#[derive(Subcommand, Debug)]
pub enum FmuCmd {
    /// Write a co-simulation FMU of the twin: inputs angle command, shaft speed, load and
    /// boost pressure, ambient temperature; outputs the TwinPrediction fields; the active
    /// parameters (SI) and the initial temperature as parameters applied at initialisation;
    /// fixed step = the twin's step (doStep takes any whole multiple); FMU state
    /// get/set/serialise.
    Export(ExportArgs),
}

#[derive(Args, Debug)]
pub struct ExportArgs {
    #[command(flatten)]
    pub model: ModelSource,
    /// The FMU file to write (conventionally NAME.fmu).
    #[arg(long)]
    pub out: PathBuf,
    /// FMI version: 2 (FMI 3.0 is not provided yet).
    #[arg(long, default_value_t = 2, value_parser = clap::value_parser!(u32).range(2..=3))]
    pub fmi: u32,
    /// The FMU's shared library (default: libevdp_fmu.so beside this program, as
    /// `cargo build --release` leaves it; or the EVDP_FMU_LIBRARY environment variable).
    #[arg(long)]
    pub library: Option<PathBuf>,
}

pub fn cmd_fmu(cmd: &FmuCmd) -> CliResult<()> {
    match cmd {
        FmuCmd::Export(a) => cmd_export(a),
    }
}

const LIB_NAME: &str = "libevdp_fmu.so";

/// Where the shared library is looked for, in order.
fn library_candidates(explicit: Option<&Path>) -> Vec<PathBuf> {
    if let Some(p) = explicit {
        return vec![p.to_path_buf()];
    }
    let mut v = Vec::new();
    if let Some(p) = std::env::var_os("EVDP_FMU_LIBRARY") {
        v.push(PathBuf::from(p));
    }
    if let Ok(exe) = std::env::current_exe() {
        if let Some(dir) = exe.parent() {
            v.push(dir.join(LIB_NAME));
            // a test or bench binary under target/<profile>/deps
            v.push(dir.join("deps").join(LIB_NAME));
            if let Some(up) = dir.parent() {
                v.push(up.join(LIB_NAME));
            }
        }
    }
    v
}

fn read_library(explicit: Option<&Path>) -> CliResult<(PathBuf, Vec<u8>)> {
    let cands = library_candidates(explicit);
    for p in &cands {
        match std::fs::read(p) {
            Ok(b) => {
                // an ELF shared object that exports the FMI 2.0 entry points
                let is_elf = b.starts_with(b"\x7fELF");
                let has_api = b.windows(10).any(|w| w == b"fmi2DoStep");
                if !(is_elf && has_api) {
                    return Err(bad_input(anyhow::anyhow!(
                        "{}: not the FMU library (expected an ELF shared object exporting fmi2DoStep)",
                        p.display()
                    )));
                }
                return Ok((p.clone(), b));
            }
            Err(e) if e.kind() == std::io::ErrorKind::NotFound && explicit.is_none() => continue,
            Err(e) => {
                return Err(bad_input(
                    anyhow::Error::from(e).context(format!("cannot read {}", p.display())),
                ))
            }
        }
    }
    Err(anyhow::anyhow!(
        "the FMU's shared library {LIB_NAME} was not found (looked at: {}); build it with \
         `cargo build --release` (or `cargo build --release -p evdp_fmu`) and run this program \
         from the same target directory, or pass --library PATH",
        cands
            .iter()
            .map(|p| p.display().to_string())
            .collect::<Vec<_>>()
            .join(", ")
    )
    .into())
}

fn cmd_export(a: &ExportArgs) -> CliResult<()> {
    if a.fmi != 2 {
        return Err(bad_input(anyhow::anyhow!(
            "--fmi {}: only FMI 2.0 co-simulation is exported for now (--fmi 2); FMI 3.0 is not implemented",
            a.fmi
        )));
    }
    // the FMU carries the configuration text itself, so its instances build the same
    // parameter set as `evdp simulate` with the same --preset/--config
    let (text, origin) = match (&a.model.preset, &a.model.config) {
        (Some(p), _) => (format!("preset = {p:?}\n"), format!("preset {p}")),
        (None, Some(path)) => (
            std::fs::read_to_string(path)
                .with_context(|| format!("cannot read configuration file {}", path.display()))
                .map_err(bad_input)?,
            path.display().to_string(),
        ),
        (None, None) => ("preset = \"evdp37kw\"\n".into(), "preset evdp37kw".into()),
    };
    // the same checks and messages as `evdp params`
    a.model.params()?;
    let (lib_path, lib) = read_library(a.library.as_deref())?;
    let mut inputs = vec![lib_path];
    if let Some(c) = &a.model.config {
        inputs.push(c.clone());
    }
    recordings::output::refuse_input(&a.out, &inputs).map_err(bad_input)?;
    let f = recordings::output::AtomicFile::create(&a.out).map_err(anyhow::Error::from)?;
    let f = evdp_fmu::package::write_fmu(f, &text, &origin, &lib, a.fmi).map_err(|e| match e {
        evdp_fmu::package::PackageError::Fmu(_) | evdp_fmu::package::PackageError::Version(_) => {
            bad_input(e)
        }
        other => anyhow::Error::from(other)
            .context(format!("writing {}", a.out.display()))
            .into(),
    })?;
    f.commit().map_err(anyhow::Error::from)?;
    eprintln!(
        "wrote {} (FMI 2.0 co-simulation, {origin}, GUID {})",
        a.out.display(),
        evdp_fmu::guid_of(&text)
    );
    Ok(())
}
