//! `--follow SIGNAL=MODE` and `--follow-config FILE` (a `[follow]` table) for `replay`,
//! `live`, `calibrate` and `report`: which measured signals the twin follows
//! ([`rig_io::follow`]). The same options give the same replays everywhere, so calibrate,
//! replay and report agree (`demo` and `batch` use the defaults).

use crate::{bad_input, CliResult};
use anyhow::{anyhow, Context};
use clap::Args;
use rig_io::follow::FollowOptions;
use std::path::PathBuf;

#[derive(Args, Debug, Clone, Default)]
pub struct FollowArgs {
    /// Follow or predict a measured signal: `SIGNAL=follow|predict` (repeatable; signals
    /// case_temperature, shaft_speed, boost_pressure, load_pressure). Default: all followed (a
    /// test bench holds and measures them); the case temperature through a Kalman correction
    /// of the twin's thermal network, whose innovation is then the residual.
    #[arg(long = "follow", value_name = "SIGNAL=MODE")]
    pub follow: Vec<String>,
    /// A TOML file with a `[follow]` table (the same signals as keys, and the observer's
    /// `case_temperature_sd_k` (K) and `process_k2_per_s` (K^2/s)); `--follow` overrides it.
    #[arg(long, value_name = "FILE")]
    pub follow_config: Option<PathBuf>,
}

impl FollowArgs {
    /// The follow options these arguments give.
    pub fn options(&self) -> CliResult<FollowOptions> {
        let mut f = match &self.follow_config {
            None => FollowOptions::default(),
            Some(p) => {
                let text = std::fs::read_to_string(p)
                    .with_context(|| format!("cannot read follow configuration {}", p.display()))
                    .map_err(bad_input)?;
                let mut table: toml::Table = toml::from_str(&text)
                    .map_err(|e| bad_input(anyhow!("{}: {e}", p.display())))?;
                match table.remove("follow") {
                    None => FollowOptions::default(),
                    Some(v) => v
                        .try_into()
                        .map_err(|e| bad_input(anyhow!("{}: [follow]: {e}", p.display())))?,
                }
            }
        };
        for s in &self.follow {
            f.apply_spec(s).map_err(|e| bad_input(anyhow!("--{e}")))?;
        }
        f.validate().map_err(|e| bad_input(anyhow!(e)))?;
        Ok(f)
    }
}
