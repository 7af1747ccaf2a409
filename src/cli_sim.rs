//! `evdp simulate`.

use crate::{bad_input, CliResult, ModelSource};
use anyhow::Context;
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use std::io::{BufWriter, Write};
use std::path::PathBuf;
use twin::duty::DutyCycle;
use twin::model::{Evdp, Outputs, FLUID_NODES, SOLID_NODES};
use twin::params::ModelParams;
use twin::sim::{self, RunOptions, Summary};

#[derive(Args, Debug)]
pub struct SimulateArgs {
    #[command(flatten)]
    pub model: ModelSource,
    /// Duty cycle: a built-in name (see `evdp duty`) or a TOML file.
    #[arg(long)]
    pub duty: String,
    /// Write the summary JSON here (default: print it to standard output).
    #[arg(long)]
    pub summary: Option<PathBuf>,
    /// Write an MCAP recording of every state, flow, loss and temperature
    /// (/evdp/twin/prediction, evdp_msgs/msg/TwinPrediction) with params.toml attached.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Interval between MCAP messages, s (rounded to whole steps).
    #[arg(long, default_value_t = 0.01)]
    pub out_interval: f64,
    /// Write a CSV time series (states, flows, losses, efficiency, temperatures; SI units).
    #[arg(long)]
    pub csv: Option<PathBuf>,
    /// Interval between CSV rows, s (rounded to whole steps).
    #[arg(long, default_value_t = 0.01)]
    pub csv_interval: f64,
    /// Stop after this simulated time, s (default: the whole duty).
    #[arg(long, allow_negative_numbers = true)]
    pub duration: Option<f64>,
    /// Print the specification table (seed Table 3) to standard error.
    #[arg(long)]
    pub spec_table: bool,
    /// Do not probe beyond the duty's frequencies for the bandwidth.
    #[arg(long)]
    pub no_bandwidth_probe: bool,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

pub const CSV_HEADER: &str = "t_s,angle_cmd_rad,angle_rad,motor_speed_rad_s,current_a,voltage_v,nut_position_m,screw_force_n,load_moment_nm,displacement_m3_rev,shaft_speed_rad_s,shaft_torque_nm,p_a_pa,p_b_pa,p_drain_pa,p_transmission_pa,p_motor_volume_pa,flow_ideal_m3_s,flow_a_m3_s,flow_b_m3_s,flow_load_m3_s,flow_leak_m3_s,power_shaft_w,power_electric_w,power_hydraulic_w,loss_copper_w,loss_rotor_w,loss_volumetric_w,loss_mechanical_w,loss_gear_w,loss_screw_w,loss_swash_w,loss_compression_w,losses_total_w,efficiency_total";

fn csv_row(o: &Outputs) -> String {
    let pin = o.power_shaft_w + o.power_electric_w;
    let eff = if pin.abs() > 1e-9 {
        o.power_hydraulic_w / pin
    } else {
        f64::NAN
    };
    let v = [
        o.t_s,
        o.angle_cmd_rad,
        o.angle_rad,
        o.motor_speed_rad_s,
        o.current_a,
        o.voltage_v,
        o.nut_position_m,
        o.screw_force_n,
        o.load_moment_nm,
        o.displacement_m3_rev,
        o.shaft_speed_rad_s,
        o.shaft_torque_nm,
        o.p_a_pa,
        o.p_b_pa,
        o.p_drain_pa,
        o.p_transmission_pa,
        o.p_motor_volume_pa,
        o.flow_ideal_m3_s,
        o.flow_a_m3_s,
        o.flow_b_m3_s,
        o.flow_load_m3_s,
        o.flow_leak_m3_s,
        o.power_shaft_w,
        o.power_electric_w,
        o.power_hydraulic_w,
        o.loss_copper_w,
        o.loss_rotor_w,
        o.loss_volumetric_w,
        o.loss_mechanical_w,
        o.loss_gear_w,
        o.loss_screw_w,
        o.loss_swash_w,
        o.loss_compression_w,
        o.losses_total_w(),
        eff,
    ];
    let mut s = String::with_capacity(600);
    for (i, x) in v
        .iter()
        .chain(o.t_fluid_k.iter())
        .chain(o.t_solid_k.iter())
        .enumerate()
    {
        if i > 0 {
            s.push(',');
        }
        s.push_str(&format!("{x:e}"));
    }
    s
}

/// Progress bar on standard error (hidden when it is not a terminal or with `quiet`).
pub fn progress_bar(total_s: f64, quiet: bool, what: &str) -> ProgressBar {
    if quiet {
        return ProgressBar::hidden();
    }
    let pb = ProgressBar::new((total_s * 1000.0).round().max(1.0) as u64);
    pb.set_style(
        ProgressStyle::with_template(
            "{msg} [{bar:40}] {percent:>3}% sim {pos}/{len} ms, eta {eta}",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    pb.set_message(what.to_string());
    pb
}

/// Load the duty and check it against the pump.
pub fn load_duty(name: &str) -> CliResult<DutyCycle> {
    DutyCycle::load(name).map_err(bad_input)
}

/// Run a duty with a progress bar and an optional CSV.
pub fn run_duty(
    mp: &ModelParams,
    duty: &DutyCycle,
    opts: RunOptions,
    csv: Option<&std::path::Path>,
    quiet: bool,
) -> CliResult<Summary> {
    run_duty_recorded(mp, duty, opts, csv, None, quiet)
}

/// Where `simulate --out` writes, and how often.
pub struct McapOut<'a> {
    pub path: &'a std::path::Path,
    pub info: crate::run_record::RunInfo,
    pub every: u64,
}

/// [`run_duty`] with an optional MCAP recording.
pub fn run_duty_recorded(
    mp: &ModelParams,
    duty: &DutyCycle,
    mut opts: RunOptions,
    csv: Option<&std::path::Path>,
    mcap: Option<McapOut<'_>>,
    quiet: bool,
) -> CliResult<Summary> {
    let model = Evdp::new(mp).map_err(bad_input)?;
    duty.validate_against(mp.get("pump.swash_angle_max_rad").map_err(bad_input)?)
        .map_err(bad_input)?;
    let total = opts
        .max_time_s
        .map_or(duty.duration_s(), |m| m.min(duty.duration_s()));
    let pb = progress_bar(total, quiet, &format!("{} / {}", mp.name, duty.name()));
    let mut writer = match csv {
        Some(p) => {
            let f =
                recordings::output::AtomicFile::create(p).map_err(crate::cli_output::io_failure)?;
            let mut w = BufWriter::new(f);
            let mut header = CSV_HEADER.to_string();
            for n in FLUID_NODES.iter().chain(SOLID_NODES.iter()) {
                header.push_str(&format!(",t_{n}_k"));
            }
            writeln!(w, "{header}").context("writing CSV")?;
            Some(w)
        }
        None => None,
    };
    let mut io_err: Option<std::io::Error> = None;
    let csv_every = opts.record_every.max(1);
    let (mut recorder, mcap_every, mcap_path) = match &mcap {
        Some(m) => (
            Some(crate::run_record::open_recorder(m.path, &m.info, true)?),
            m.every.max(1),
            Some(m.path),
        ),
        None => (None, 1, None),
    };
    // one record callback serves both outputs: it runs every `gcd` steps and each output
    // keeps the rows that fall on its own period
    opts.record_every = match (writer.is_some(), recorder.is_some()) {
        (true, true) => gcd(csv_every, mcap_every),
        (true, false) => csv_every,
        (false, true) => mcap_every,
        (false, false) => opts.record_every,
    };
    let rec_every = opts.record_every.max(1);
    let mut mcap_err: Option<recordings::Error> = None;
    let epoch_ns = rig_io::emulator::DEFAULT_EPOCH_NS;
    let mut k_rec: u64 = 0;
    let mut rec = |o: &Outputs| {
        let k = k_rec * rec_every;
        k_rec += 1;
        if let Some(w) = writer.as_mut() {
            if io_err.is_none() && k.is_multiple_of(csv_every) {
                if let Err(e) = writeln!(w, "{}", csv_row(o)) {
                    io_err = Some(e);
                }
            }
        }
        if let Some(r) = recorder.as_mut() {
            if mcap_err.is_none() && k.is_multiple_of(mcap_every) {
                let t_ns = epoch_ns + (o.t_s * 1e9).round() as u64;
                let pred = rig_io::runner::prediction_from(
                    o,
                    recordings::msgs::Header::new(t_ns, rig_io::runner::TWIN_FRAME_ID),
                    o.angle_cmd_rad,
                );
                if let Err(e) =
                    r.write(recordings::msgs::topics::TWIN_PREDICTION, t_ns, t_ns, &pred)
                {
                    mcap_err = Some(e);
                }
            }
        }
    };
    let mut prog = |t: f64, _total: f64| {
        pb.set_position((t * 1000.0) as u64);
        true
    };
    let summary =
        sim::simulate(&model, mp, duty, opts, &mut rec, &mut prog).map_err(|e| match e {
            sim::SimError::Duty(_) | sim::SimError::Param(_) => bad_input(e),
            other => crate::Failure::from(anyhow::Error::from(other)),
        })?;
    pb.finish_and_clear();
    if let Some(e) = io_err {
        return Err(anyhow::Error::from(e).context("writing CSV").into());
    }
    if let Some(e) = mcap_err {
        return Err(anyhow::Error::from(e).into());
    }
    if let (Some(r), Some(p)) = (recorder, mcap_path) {
        crate::run_record::finish_recorder(r, p, quiet)?;
    }
    if let Some(w) = writer {
        let f = w
            .into_inner()
            .map_err(|e| anyhow::Error::from(e.into_error()).context("writing CSV"))?;
        f.commit().map_err(crate::cli_output::io_failure)?;
    }
    Ok(summary)
}

pub fn cmd_simulate(a: &SimulateArgs) -> CliResult<()> {
    {
        let mut inputs = crate::cli_output::model_inputs(&a.model);
        inputs.extend(crate::cli_output::duty_input(&a.duty));
        crate::cli_output::refuse_inputs(
            &[
                ("--out", a.out.as_deref()),
                ("--csv", a.csv.as_deref()),
                ("--summary", a.summary.as_deref()),
            ],
            &inputs,
        )?;
    }
    let (_cfg, mp) = a.model.params()?;
    let duty = load_duty(&a.duty)?;
    if let Some(d) = a.duration {
        if !(d.is_finite() && d > 0.0) {
            return Err(bad_input(anyhow::anyhow!(
                "--duration {d} s: must be > 0 s"
            )));
        }
    }
    if !(a.csv_interval.is_finite() && a.csv_interval > 0.0) {
        return Err(bad_input(anyhow::anyhow!(
            "--csv-interval {} s: must be > 0 s",
            a.csv_interval
        )));
    }
    let dt = mp.get("numerics.step_s").map_err(bad_input)?;
    let opts = RunOptions {
        record_every: if a.csv.is_some() {
            ((a.csv_interval / dt).round() as u64).max(1)
        } else {
            0
        },
        progress_every: 20_000,
        probe_bandwidth: !a.no_bandwidth_probe,
        life: true,
        max_time_s: a.duration,
    };
    if !(a.out_interval.is_finite() && a.out_interval > 0.0) {
        return Err(bad_input(anyhow::anyhow!(
            "--out-interval {} s: must be > 0 s",
            a.out_interval
        )));
    }
    let mcap = match &a.out {
        Some(p) => Some(McapOut {
            path: p,
            info: crate::run_record::run_info(
                &_cfg,
                &mp,
                false,
                &[
                    ("source", "evdp simulate (model output, no rig)".into()),
                    ("duty_cycle", duty.name().to_string()),
                    ("duty_label", duty.label().to_string()),
                ],
            )?,
            every: ((a.out_interval / dt).round() as u64).max(1),
        }),
        None => None,
    };
    let t0 = std::time::Instant::now();
    let summary = run_duty_recorded(&mp, &duty, opts, a.csv.as_deref(), mcap, a.quiet)?;
    let wall = t0.elapsed().as_secs_f64();
    let json = serde_json::to_string_pretty(&summary).context("serialising summary")?;
    match &a.summary {
        Some(p) => {
            crate::cli_output::write_output(p, json + "\n")?;
        }
        None => println!("{json}"),
    }
    if a.spec_table {
        eprint!("{}", spec_table(&summary));
    }
    if !a.quiet {
        eprintln!(
            "simulated {:.1} s in {:.2} s wall ({:.0}x real time, step {} us)",
            summary.duration_s,
            wall,
            summary.duration_s / wall.max(1e-9),
            summary.step_s * 1e6
        );
    }
    Ok(())
}

/// The specification table of seed Table 3 from a summary (engineering units).
pub fn spec_table(s: &Summary) -> String {
    let mut t = String::new();
    let opt = |v: Option<f64>, k: f64, d: usize| {
        v.map_or("n/a".to_string(), |x| format!("{:.*}", d, x * k))
    };
    t.push_str(&format!(
        "Specification table: {} over `{}` ({}), {:.0} s\n",
        s.preset, s.duty, s.duty_label, s.duration_s
    ));
    t.push_str(&format!(
        "  mass                      {:.2} kg\n",
        s.mass_total_kg
    ));
    for (n, v) in &s.temperature_peak_k {
        t.push_str(&format!(
            "  peak temperature {:<13} {:.1} degC\n",
            n,
            v - 273.15
        ));
    }
    t.push_str(&format!(
        "  hottest fluid node        {}\n",
        s.hottest_fluid_node
    ));
    if let Some(th) = &s.thermal {
        t.push_str(&format!(
            "  heat sink                 peak {:.1} degC, final {:.1} degC\n",
            th.heat_sink_peak_k - 273.15,
            th.heat_sink_final_k - 273.15
        ));
        t.push_str(&format!(
            "  drain over inlet          peak {:.1} K at {:.1} s, mean {:.1} K, final {:.1} K\n",
            th.drain_rise_over_inlet_peak_k,
            th.drain_rise_over_inlet_peak_time_s,
            th.drain_rise_over_inlet_mean_k,
            th.drain_rise_over_inlet_final_k
        ));
    }
    t.push_str(&format!(
        "  total efficiency          full load {}  part load {}\n",
        opt(s.efficiency_total.full_load, 100.0, 1) + " %",
        opt(s.efficiency_total.part_load, 100.0, 1) + " %"
    ));
    t.push_str(&format!(
        "  losses                    full load {} kW  part load {} kW\n",
        opt(s.losses_w.full_load, 1e-3, 2),
        opt(s.losses_w.part_load, 1e-3, 2)
    ));
    for (label, p) in [
        ("full load", s.power_levels.full_load),
        ("part load", s.power_levels.part_load),
    ] {
        if let Some(p) = p {
            t.push_str(&format!(
                "  power ({label})          shaft {:.2} kW, servo {:.3} kW, fluid out {:.2} kW\n",
                p.shaft_w * 1e-3,
                p.electric_w * 1e-3,
                p.hydraulic_w * 1e-3
            ));
        }
    }
    if let Some(f) = &s.frf {
        t.push_str(&format!(
            "  swept sine                worst gain {:.2} dB, worst phase {:.1} deg, bandwidth {} Hz\n",
            f.worst_gain_db,
            f.worst_phase_deg,
            opt(f.bandwidth_hz, 1.0, 1)
        ));
    }
    t.push_str(&format!(
        "  accuracy (settled)        max {} deg, rms {} deg\n",
        opt(
            s.tracking.max_abs_error_rad,
            180.0 / std::f64::consts::PI,
            4
        ),
        opt(s.tracking.rms_error_rad, 180.0 / std::f64::consts::PI, 4)
    ));
    if let (Some(l), Some(r)) = (&s.life_h, &s.reliability_at_50000h) {
        t.push_str(&format!(
            "  life                      ball screw {:.3e} h (ISO 3408-5 cubic mean; Eq. 17 cross-check {:.3e} h), pump {:.3e} h, EVDP {:.3e} h\n",
            l.ball_screw, l.ball_screw_eq17, l.pump, l.evdp
        ));
        t.push_str(&format!(
            "  reliability at 50,000 h   ball screw {:.4}, pump {:.4}, EVDP {:.4}\n",
            r.ball_screw, r.pump, r.evdp
        ));
    }
    t
}

fn gcd(a: u64, b: u64) -> u64 {
    if b == 0 {
        a
    } else {
        gcd(b, a % b)
    }
}
