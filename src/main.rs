//! `evdp`: the evdp-twin command-line program.
//!
//! Exit codes: 0 success (also a run stopped by SIGINT/SIGTERM), 2 bad usage or bad input (the
//! message names the input, the value and the expected unit or range; also an output that is an
//! input), 1 runtime failure (also an output that cannot be written), 3 finished but input data
//! were damaged or lost (README "Exit codes, outputs and signals").

mod bus_arg;
mod cli_batch;
mod cli_calib;
mod cli_fitform;
mod cli_fmu;
mod cli_follow;
mod cli_foxglove;
mod cli_import;
mod cli_live;
mod cli_output;
mod cli_recording;
mod cli_rig;
mod cli_sim;
mod cli_study;
mod emulate_bus;
mod rt;
mod run_record;
mod seed_table;
mod shard;

use anyhow::Context;
use clap::{Args, Parser, Subcommand, ValueEnum};
use std::io::{Read, Write};
use std::path::PathBuf;
use std::process::ExitCode;
use twin::params::{self, Config, ModelParams};

/// Failure carrying its exit code.
pub struct Failure {
    pub code: u8,
    pub err: anyhow::Error,
}

/// Bad input (exit 2).
pub fn bad_input<E: Into<anyhow::Error>>(e: E) -> Failure {
    Failure {
        code: 2,
        err: e.into(),
    }
}

impl From<anyhow::Error> for Failure {
    fn from(err: anyhow::Error) -> Self {
        Failure { code: 1, err }
    }
}

/// Finished, but input data were damaged or lost (exit 3); the message lists the damage.
pub fn data_lost(damage: &[recordings::DamageEntry]) -> Failure {
    let lines: Vec<&str> = damage.iter().map(|d| d.message.as_str()).collect();
    Failure {
        code: 3,
        err: anyhow::anyhow!(
            "finished, but input data were damaged or lost (exit 3):\n  {}",
            lines.join("\n  ")
        ),
    }
}

pub type CliResult<T> = std::result::Result<T, Failure>;

#[derive(Parser)]
#[command(
    name = "evdp",
    version,
    about = "evdp-twin: digital twin of an electro-variable displacement pump (EVDP)",
    long_about = "evdp-twin: generates every simulation parameter of an EVDP from a handful of active \
design parameters (seed: Han et al., J. Vis. Exp. 184, e63593, 2022), steps the coupled \
electric/mechanical/hydraulic/thermal model at a fixed real-time step, and evaluates \
efficiency, temperatures, bandwidth, accuracy, life and reliability over duty cycles.\n\n\
Units: SI in every machine-readable output (JSON, CSV, TOML); human tables say their units.\n\
Exit codes: 0 ok (also a run stopped by SIGINT/SIGTERM, its files finished); 1 runtime failure \
(including an output that cannot be written); 2 bad usage or bad input (also an output that is an \
input); 3 finished, but input data were damaged or lost (see the summary's damage block).\n\n\
Outputs are written to a temporary file beside the destination and renamed when complete \
(recordings: OUT.mcap.partial, which after a crash holds every flushed chunk)."
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

/// Where the model comes from.
#[derive(Args, Clone, Debug)]
pub struct ModelSource {
    /// Built-in parameter set: `prototype` (seed Step 4) or `evdp37kw` (seed Step 5.1.1).
    #[arg(long, conflicts_with = "config")]
    pub preset: Option<String>,
    /// Configuration TOML: `[active]` parameters (or `preset = NAME`), `[options]`, `[overrides]`.
    #[arg(long)]
    pub config: Option<PathBuf>,
}

impl ModelSource {
    /// Load the configuration (default preset: evdp37kw).
    pub fn config(&self) -> CliResult<Config> {
        match (&self.preset, &self.config) {
            (Some(p), _) => Config::preset(p).map_err(bad_input),
            (None, Some(path)) => {
                let text = std::fs::read_to_string(path)
                    .with_context(|| format!("cannot read configuration file {}", path.display()))
                    .map_err(bad_input)?;
                Config::from_toml_str(&text, &path.display().to_string()).map_err(bad_input)
            }
            (None, None) => Config::preset("evdp37kw").map_err(bad_input),
        }
    }
    /// Configuration and generated parameters.
    pub fn params(&self) -> CliResult<(Config, ModelParams)> {
        let cfg = self.config()?;
        let mp = params::estimate(&cfg).map_err(bad_input)?;
        Ok((cfg, mp))
    }
}

#[derive(Clone, Copy, Debug, ValueEnum)]
enum Format {
    Table,
    Json,
    Toml,
}

#[derive(Subcommand)]
enum Cmd {
    /// Generate every parameter from the active ones (seed Step 2) and print them with unit,
    /// class (active/driven/empirical) and source.
    Params {
        #[command(flatten)]
        model: ModelSource,
        /// Output format. `toml` is a configuration that `--config` accepts and that reproduces
        /// the set exactly.
        #[arg(long, value_enum, default_value = "table")]
        format: Format,
    },
    /// Run the coupled dynamic and thermal model over a duty cycle (seed Step 5).
    Simulate(cli_sim::SimulateArgs),
    /// Design studies: gear-ratio sensitivity with motor re-sizing (seed Table 4) and Kt/J
    /// uncertainty corners or Monte Carlo (seed Table 5).
    Study(cli_study::StudyArgs),
    /// Replay or calibrate many recordings, all at once or as shards of a Slurm array or a
    /// Kubernetes Indexed Job (--shard I/N), and merge the shards.
    Batch(cli_batch::BatchArgs),
    /// The virtual prototype rig (emulator).
    Rig {
        #[command(subcommand)]
        cmd: RigCmd,
    },
    /// Recorded rig data (MCAP) through the same twin code path as `live`: predictions,
    /// residuals and diagnostics. A damaged recording is replayed as far as it survives
    /// (damaged chunks skipped, implausible samples dropped), the summary's `damage` block
    /// lists what was lost, and the exit code is 3.
    Replay(cli_rig::ReplayArgs),
    // about and long help (formats, times, exit codes): on `cli_import::ImportArgs`
    Import(cli_import::ImportArgs),
    /// Recording tools: `info` (what a file holds, damage included), `recover` (salvage a
    /// damaged file), `filter` (time range and topics).
    Recording {
        #[command(subcommand)]
        cmd: cli_recording::RecordingCmd,
    },
    /// The twin beside a running rig in real time (SocketCAN or ROS 2).
    Live(cli_live::LiveArgs),
    /// Refit leakage, friction, motor Kt/inertia/damping, S-N and wear constants from recorded
    /// sweeps; writes a fitted configuration overlay for --config and a JSON summary.
    Calibrate(cli_calib::CalibrateArgs),
    /// Flow and frequency-response validation report (index.html with SVG plots, summary.json)
    /// of the generated and the refitted twin against recordings.
    Report(cli_calib::ReportArgs),
    /// Demonstration on the bundled sample recordings: replay with the generated parameters,
    /// calibrate, replay with the refitted parameters, report (no rig, bus or network).
    Demo(cli_calib::DemoArgs),
    /// List the built-in duty cycles, or print one as TOML (a template for your own).
    Duty {
        /// Name of a built-in duty to print as TOML.
        name: Option<String>,
    },
    /// ASTM E1049-85 rainflow count of a series: one number a line, or CSV with --column.
    Rainflow {
        /// Input file, or `-` for standard input.
        #[arg(default_value = "-")]
        input: String,
        /// CSV column to count (the file then has a header row).
        #[arg(long)]
        column: Option<String>,
        /// What to do with the residue (unclosed half cycles).
        #[arg(long, value_enum, default_value = "half-cycles")]
        residue: Residue,
    },
    /// The twin as an FMU (co-simulation, FMI 2.0) for HIL and simulation tools.
    Fmu {
        #[command(subcommand)]
        cmd: cli_fmu::FmuCmd,
    },
    /// Print the seed's published results next to this twin's (README table): runs the
    /// reference duty, the 8-20 Hz sweep and the prototype flow test.
    SeedTable {
        /// Shorten the 1800 s reference duty to this many seconds (figures then differ).
        #[arg(long)]
        reference_duration: Option<f64>,
        /// Also write the figures as JSON.
        #[arg(long)]
        json: Option<PathBuf>,
    },
}

#[derive(Subcommand)]
enum RigCmd {
    /// Run a test protocol on a virtual rig whose "true" plant differs from the generated
    /// parameters, with sensor noise, quantisation, latency and dropouts (synthetic data).
    Emulate(cli_rig::EmulateArgs),
}

#[derive(Clone, Copy, Debug, ValueEnum)]
enum Residue {
    HalfCycles,
    FullCycles,
    Discard,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(f) => {
            let _ = writeln!(std::io::stderr(), "error: {}", error_text(&f.err));
            ExitCode::from(f.code)
        }
    }
}

/// The error and its causes on one line, `: `-separated; a cause whose text the message
/// already contains (an error type that prints its source and also returns it from
/// `source()`) is not repeated.
fn error_text(e: &anyhow::Error) -> String {
    let mut out = String::new();
    for cause in e.chain() {
        let text = cause.to_string();
        if text.is_empty() || out.contains(&text) {
            continue;
        }
        if !out.is_empty() {
            out.push_str(": ");
        }
        out.push_str(&text);
    }
    out
}

fn run(cli: Cli) -> CliResult<()> {
    match cli.cmd {
        Cmd::Params { model, format } => cmd_params(&model, format),
        Cmd::Simulate(a) => cli_sim::cmd_simulate(&a),
        Cmd::Study(a) => cli_study::cmd_study(&a),
        Cmd::Batch(a) => cli_batch::cmd_batch(&a),
        Cmd::Rig {
            cmd: RigCmd::Emulate(a),
        } => emulate_bus::cmd_emulate(&a),
        Cmd::Replay(a) => cli_rig::cmd_replay(&a),
        Cmd::Import(a) => cli_import::cmd_import(&a),
        Cmd::Recording { cmd } => cli_recording::cmd_recording(&cmd),
        Cmd::Live(a) => cli_live::cmd_live(&a),
        Cmd::Calibrate(a) => cli_calib::cmd_calibrate(&a),
        Cmd::Report(a) => cli_calib::cmd_report(&a),
        Cmd::Demo(a) => cli_calib::cmd_demo(&a),
        Cmd::Duty { name } => cmd_duty(name.as_deref()),
        Cmd::Rainflow {
            input,
            column,
            residue,
        } => cmd_rainflow(&input, column.as_deref(), residue),
        Cmd::SeedTable {
            reference_duration,
            json,
        } => seed_table::cmd_seed_table(reference_duration, json.as_deref()),
        Cmd::Fmu { cmd } => cli_fmu::cmd_fmu(&cmd),
    }
}

fn cmd_params(model: &ModelSource, format: Format) -> CliResult<()> {
    let (cfg, mp) = model.params()?;
    // the same checks as `simulate` (a set the model cannot run is refused here too)
    twin::model::Evdp::new(&mp).map_err(bad_input)?;
    let mut out = std::io::stdout().lock();
    match format {
        Format::Json => {
            let mass = |n: &str| mp.get(n).unwrap_or(f64::NAN);
            let v = serde_json::json!({
                "name": mp.name,
                "origin": cfg.origin,
                "options": mp.options,
                "params": mp.params,
                "mass": {
                    "pump_kg": mass("mass.pump_kg"),
                    "motor_kg": mass("mass.motor_kg"),
                    "gear_kg": mass("mass.gear_kg"),
                    "screw_kg": mass("mass.screw_kg"),
                    "misc_kg": mass("mass.misc_kg"),
                },
                "mass_total_kg": mp.mass_total_kg(),
                "fluid": mp.fluid,
            });
            serde_json::to_writer_pretty(&mut out, &v).context("writing JSON")?;
            writeln!(out).context("stdout")?;
        }
        Format::Toml => {
            write!(out, "{}", params::config_toml(&cfg, &mp)).context("stdout")?;
        }
        Format::Table => {
            writeln!(
                out,
                "Parameter set `{}` ({}); SI units; {} values",
                mp.name,
                cfg.origin,
                mp.params.len()
            )
            .context("stdout")?;
            let w = mp.params.iter().map(|p| p.name.len()).max().unwrap_or(10);
            writeln!(
                out,
                "{:<w$}  {:>13}  {:<11}  {:<9}  source",
                "name", "value", "unit", "class"
            )
            .context("stdout")?;
            for p in &mp.params {
                writeln!(
                    out,
                    "{:<w$}  {:>13.6e}  {:<11}  {:<9}  {}",
                    p.name,
                    p.value,
                    p.unit,
                    format!("{:?}", p.class).to_lowercase(),
                    p.source
                )
                .context("stdout")?;
            }
            writeln!(out, "\nmass_total_kg = {:.3}", mp.mass_total_kg()).context("stdout")?;
        }
    }
    Ok(())
}

fn cmd_duty(name: Option<&str>) -> CliResult<()> {
    use twin::duty::DutyCycle;
    let mut out = std::io::stdout().lock();
    match name {
        None => {
            for n in DutyCycle::builtin_names() {
                let d = DutyCycle::builtin(n).map_err(|e| Failure::from(anyhow::Error::from(e)))?;
                writeln!(
                    out,
                    "{:<20} {:>8.1} s  {}  [{}]",
                    n,
                    d.duration_s(),
                    d.description(),
                    d.label()
                )
                .context("stdout")?;
            }
        }
        Some(n) => {
            let text = DutyCycle::builtin_toml(n).ok_or_else(|| {
                bad_input(anyhow::anyhow!(
                    "unknown built-in duty `{n}` (valid: {})",
                    DutyCycle::builtin_names().join(", ")
                ))
            })?;
            write!(out, "{text}").context("stdout")?;
        }
    }
    Ok(())
}

fn cmd_rainflow(input: &str, column: Option<&str>, residue: Residue) -> CliResult<()> {
    use twin::rainflow::{count_cycles, parse_series, ResiduePolicy};
    let text = if input == "-" {
        let mut s = String::new();
        std::io::stdin()
            .read_to_string(&mut s)
            .context("reading standard input")
            .map_err(bad_input)?;
        s
    } else {
        std::fs::read_to_string(input)
            .with_context(|| format!("cannot read {input}"))
            .map_err(bad_input)?
    };
    let series = parse_series(&text, column)
        .with_context(|| format!("in {input}"))
        .map_err(bad_input)?;
    let policy = match residue {
        Residue::HalfCycles => ResiduePolicy::HalfCycles,
        Residue::FullCycles => ResiduePolicy::FullCycles,
        Residue::Discard => ResiduePolicy::Discard,
    };
    let cycles = count_cycles(&series, policy)
        .with_context(|| format!("in {input}"))
        .map_err(bad_input)?;
    let v: Vec<serde_json::Value> = cycles
        .iter()
        .map(|c| serde_json::json!({"range": c.range, "mean": c.mean, "count": c.count, "i_start": c.i_start, "i_end": c.i_end}))
        .collect();
    let mut out = std::io::stdout().lock();
    serde_json::to_writer_pretty(&mut out, &v).context("writing JSON")?;
    writeln!(out).context("stdout")?;
    Ok(())
}
