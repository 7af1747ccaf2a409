//! `evdp seed-table`: the seed's published results (MODEL.md 0.3) next to this twin's.

use crate::cli_sim::run_duty;
use crate::{bad_input, CliResult, Failure};
use anyhow::Context;
use std::f64::consts::PI;
use std::path::Path;
use twin::duty::DutyCycle;
use twin::model::{Evdp, Outputs};
use twin::params::{estimate, Config, ModelParams};
use twin::sim::{self, RunOptions, Summary};

fn params(preset: &str) -> CliResult<ModelParams> {
    estimate(&Config::preset(preset).map_err(bad_input)?).map_err(bad_input)
}

/// Mean delivered flow (m^3/s) over the last 60 % of the dwell at `angle_deg` of `flow-angle`.
fn flow_at(mp: &ModelParams, angle_deg: f64) -> CliResult<f64> {
    let duty = DutyCycle::builtin("flow-angle").map_err(bad_input)?;
    let sp = duty
        .set_points()
        .into_iter()
        .find(|s| (s.angle_cmd_rad.to_degrees() - angle_deg).abs() < 1e-6)
        .ok_or_else(|| {
            Failure::from(anyhow::anyhow!(
                "flow-angle has no {angle_deg} deg set point"
            ))
        })?;
    let t0 = sp.t_start_s + 0.4 * (sp.t_end_s - sp.t_start_s);
    let model = Evdp::new(mp).map_err(bad_input)?;
    let (mut sum, mut n) = (0.0, 0u64);
    let mut rec = |o: &Outputs| {
        if o.t_s > t0 && o.t_s <= sp.t_end_s {
            sum += if angle_deg >= 0.0 {
                o.flow_a_m3_s
            } else {
                o.flow_b_m3_s
            };
            n += 1;
        }
    };
    let opts = RunOptions {
        record_every: 1,
        life: false,
        probe_bandwidth: false,
        max_time_s: Some(sp.t_end_s),
        ..Default::default()
    };
    sim::simulate(&model, mp, &duty, opts, &mut rec, &mut |_, _| true)
        .map_err(|e| Failure::from(anyhow::Error::from(e)))?;
    Ok(sum / n.max(1) as f64)
}

pub fn cmd_seed_table(reference_duration: Option<f64>, json: Option<&Path>) -> CliResult<()> {
    let big = params("evdp37kw")?;
    let proto = params("prototype")?;
    let reference = DutyCycle::builtin("evdp37kw-reference").map_err(bad_input)?;
    let sweep = DutyCycle::builtin("sweep-8-20hz").map_err(bad_input)?;
    let psweep = DutyCycle::builtin("frequency-sweep").map_err(bad_input)?;
    if let Some(d) = reference_duration {
        let max = reference.duration_s();
        if !(d.is_finite() && d > 0.0 && d <= max) {
            return Err(bad_input(anyhow::anyhow!(
                "--reference-duration {d} s: expected > 0 s and at most the reference duty's {max} s"
            )));
        }
    }
    let ref_opts = RunOptions {
        max_time_s: reference_duration,
        ..Default::default()
    };
    eprintln!("running evdp37kw-reference ({} s), sweep-8-20hz, and the prototype flow and sweep tests ...", reference_duration.unwrap_or(reference.duration_s()));
    let (r_ref, (r_sweep, (r_flow, r_psweep))) = rayon::join(
        || run_duty(&big, &reference, ref_opts, None, false),
        || {
            rayon::join(
                || run_duty(&big, &sweep, RunOptions::default(), None, true),
                || {
                    rayon::join(
                        || flow_at(&proto, 18.0),
                        || {
                            run_duty(
                                &proto,
                                &psweep,
                                RunOptions {
                                    life: false,
                                    ..Default::default()
                                },
                                None,
                                true,
                            )
                        },
                    )
                },
            )
        },
    );
    let (s_ref, s_sweep, q18, s_psweep) = (r_ref?, r_sweep?, r_flow?, r_psweep?);
    let table = render(&big, &proto, &s_ref, &s_sweep, q18, &s_psweep);
    println!("{table}");
    if let Some(p) = json {
        let v = serde_json::json!({
            "evdp37kw_reference": s_ref, "evdp37kw_sweep": s_sweep,
            "prototype_flow_18deg_3p5mpa_m3_s": q18, "prototype_frequency_sweep": s_psweep,
            "prototype_mass_kg": proto.mass_total_kg(),
        });
        crate::cli_output::write_output(
            p,
            serde_json::to_string_pretty(&v).context("json")? + "\n",
        )?;
    }
    Ok(())
}

fn render(
    big: &ModelParams,
    proto: &ModelParams,
    r: &Summary,
    s: &Summary,
    q18: f64,
    ps: &Summary,
) -> String {
    let pct = |v: Option<f64>| v.map_or("n/a".into(), |x| format!("{:.1} %", 100.0 * x));
    let kw = |v: Option<f64>| v.map_or("n/a".into(), |x| format!("{:.2} kW", x * 1e-3));
    let (peak_node, peak_k) = r
        .temperature_peak_k
        .iter()
        .filter(|(n, _)| twin::model::FLUID_NODES.contains(&n.as_str()))
        .max_by(|a, b| a.1.total_cmp(b.1))
        .map(|(n, v)| (n.clone(), *v))
        .unwrap_or_default();
    let deg = 180.0 / PI;
    let frf = s.frf.clone().unwrap_or_default();
    let pfrf = ps.frf.clone().unwrap_or_default();
    let pf_10_20 = pfrf
        .points
        .iter()
        .filter(|p| p.in_duty && p.freq_hz >= 10.0);
    let (pg, pp) = pf_10_20.fold((f64::INFINITY, f64::INFINITY), |(g, p), x| {
        (g.min(x.gain_db), p.min(x.phase_deg))
    });
    let full_flow = proto.get("hyd.flow_ideal_max_m3_s").unwrap_or(f64::NAN);
    let mut t = String::new();
    t.push_str(&format!("Seed results (MODEL.md 0.3) next to evdp-twin {} (`evdp seed-table`; reference duty {:.0} s)\n\n", env!("CARGO_PKG_VERSION"), r.duration_s));
    t.push_str("| Result | Seed | evdp-twin | Note |\n|---|---|---|---|\n");
    t.push_str(&format!("| EVDP mass, 37 kW design | 10.82 kg | {:.2} kg ({:+.1} %) | sum of scaled components; prototype {:.2} kg |\n", big.mass_total_kg(), 100.0 * (big.mass_total_kg() / 10.82 - 1.0), proto.mass_total_kg()));
    t.push_str(&format!(
        "| Total efficiency, full load | ~80 % | {} | mean over 0.5-2 s of the last cycle |\n",
        pct(r.efficiency_total.full_load)
    ));
    t.push_str(&format!(
        "| Total efficiency, part load | (falls) | {} | mean over 4-10 s of the last cycle |\n",
        pct(r.efficiency_total.part_load)
    ));
    t.push_str(&format!(
        "| Losses, full load | 8.4 kW | {} | shaft + servo power - fluid power out |\n",
        kw(r.losses_w.full_load)
    ));
    t.push_str(&format!(
        "| Losses, part load | 2.3 kW | {} | |\n",
        kw(r.losses_w.part_load)
    ));
    t.push_str(&format!("| Peak fluid temperature | 175 degC in the drain | {:.1} degC in the {} | over the whole run |\n", peak_k - 273.15, peak_node));
    if let Some(th) = &r.thermal {
        t.push_str(&format!("| Heat sink / drain over inlet | (not in text) | sink peak {:.1} degC; drain {:.1} K over the inlet (peak), {:.1} K (mean) | the sink follows its UA and the duty's heat; the rise is the pump's own |\n", th.heat_sink_peak_k - 273.15, th.drain_rise_over_inlet_peak_k, th.drain_rise_over_inlet_mean_k));
    }
    t.push_str(&format!("| Swept sine 8-20 Hz at 2.5 deg, worst gain | -0.3 dB | {:.2} dB | stepped sine, 10 periods correlated |\n", frf.worst_gain_db));
    t.push_str(&format!(
        "| Swept sine 8-20 Hz, worst phase | -43 deg | {:.1} deg | |\n",
        frf.worst_phase_deg
    ));
    t.push_str(&format!(
        "| Bandwidth | > 20 Hz | {} | first -3 dB or -90 deg ({}) |\n",
        frf.bandwidth_hz
            .map_or("n/a".into(), |b| format!("{b:.1} Hz")),
        frf.bandwidth_criterion.clone().unwrap_or_default()
    ));
    t.push_str(&format!(
        "| Control accuracy | 0.09 deg | {} | max abs error over settled windows |\n",
        r.tracking
            .max_abs_error_rad
            .map_or("n/a".into(), |e| format!("{:.2e} deg", e * deg))
    ));
    t.push_str(&format!("| Prototype flow at 18 deg, 3.5 MPa | ~50.6 L/min (implied full flow) | {:.2} L/min | ideal {:.2} L/min at 40 degC |\n", q18 * 6e4, full_flow * 6e4));
    t.push_str(&format!("| Prototype response 10-20 Hz (generated parameters) | larger error above 10 Hz | worst {:.2} dB / {:.1} deg | seed Fig. 9A; no measured data here |\n", pg, pp));
    if let (Some(l), Some(rel)) = (&r.life_h, &r.reliability_at_50000h) {
        t.push_str(&format!("| Weakest item (life) | pump | {} (ball screw {:.2e} h, pump {:.2e} h) | ball screw ISO 3408-5 cubic mean (Eq. 17 cross-check {:.2e} h), pump Eq. 18; constants are estimates |\n", if l.pump < l.ball_screw { "pump" } else { "ball screw" }, l.ball_screw, l.pump, l.ball_screw_eq17));
        t.push_str(&format!("| Reliability at 50,000 h | (not in text) | ball screw {:.3}, pump {:.3} | Weibull slope 1.5 anchored at L10 |\n", rel.ball_screw, rel.pump));
    }
    t
}
