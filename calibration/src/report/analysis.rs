//! Building the report summary: steady flow points, frequency responses, the verdict.

use super::{
    Bandwidth, FlowPoint, FlowSummary, FrfReportPoint, FrfSummary, ReportInput, ReportSummary,
    Tolerances, Verdict,
};
use crate::calibrate::Calibration;
use crate::data::{Prediction, RigData, Signal};
use crate::error::CalibError;
use crate::frf::{
    bandwidth_hz, detect_dwells, fit_sine, index_at, stepped_sine_frf, unwrap_near, welch,
    welch_frf, Dwell, FrfPoint, SteppedSineOptions,
};
use crate::steady::{detect, SteadyOptions, SteadyPoint};

fn frf_with(
    t: &[f64],
    x: &[f64],
    y: &[f64],
    dwells: &[Dwell],
    settle: &[usize],
) -> Vec<Option<(f64, f64)>> {
    dwells
        .iter()
        .zip(settle)
        .map(|(d, &ns)| {
            let (i0, i1) = (
                index_at(t, d.crossings_s[ns.min(d.periods())]),
                index_at(t, d.t_end_s()),
            );
            let fx = fit_sine(&t[i0..i1], &x[i0..i1], d.freq_hz, 1)?;
            let fy = fit_sine(&t[i0..i1], &y[i0..i1], d.freq_hz, 1)?;
            let h = fy.c / fx.c;
            Some((20.0 * h.norm().log10(), h.arg().to_degrees()))
        })
        .collect()
}

/// Build the summary.
pub fn build(inp: &ReportInput) -> Result<ReportSummary, CalibError> {
    let tol = inp.tolerances;
    let full_flow = inp
        .mp
        .get("hyd.flow_ideal_max_m3_s")
        .map_err(|e| CalibError::BadInput {
            what: "parameters".into(),
            message: e.to_string(),
        })?;
    let validated = |k: usize| -> &Prediction { inp.refitted.map_or(&inp.generated[k], |r| &r[k]) };
    // ---- flow
    let mut points = Vec::new();
    for (k, d) in inp.recordings.iter().enumerate() {
        let gen_pts = detect(d, Some(&inp.generated[k]), &SteadyOptions::default());
        let val_pts = detect(d, Some(validated(k)), &SteadyOptions::default());
        for (g, v) in gen_pts.iter().zip(&val_pts) {
            if !crate::pump::usable(std::slice::from_ref(g)).is_empty() {
                points.push(flow_point(g, v));
            }
        }
    }
    let flow = if points.is_empty() {
        None
    } else {
        let m = |f: &dyn Fn(&FlowPoint) -> f64| {
            points.iter().map(f).fold(0.0f64, |a, b| a.max(b.abs()))
        };
        let (e, eg) = (m(&|p| p.error_m3_s), m(&|p| p.error_generated_m3_s));
        Some(FlowSummary {
            max_abs_error_m3_s: e,
            max_error_fraction_of_full_flow: e / full_flow,
            generated_max_abs_error_m3_s: eg,
            generated_max_error_fraction_of_full_flow: eg / full_flow,
            full_flow_m3_s: full_flow,
            full_flow_definition: "ideal flow at full displacement and nominal speed, D_max S_nom / 2 pi (hyd.flow_ideal_max_m3_s)".into(),
            points,
        })
    };
    // ---- frf: the recording with the most sine dwells, else a continuous sweep (Welch)
    let mut frf = None;
    let best = inp
        .recordings
        .iter()
        .enumerate()
        .map(|(k, d)| (k, detect_dwells(&d.t_s, &d.column(Signal::AngleCmd))))
        .max_by_key(|(_, w)| w.len());
    if let Some((k, dwells)) = best {
        let d = &inp.recordings[k];
        let (t, cmd, ang) = (&d.t_s, d.column(Signal::AngleCmd), d.column(Signal::Angle));
        if dwells.len() >= 3 {
            let meas = stepped_sine_frf(t, &cmd, &ang, &dwells, &SteppedSineOptions::default());
            let settle: Vec<usize> = meas.iter().map(|p| p.settle_periods).collect();
            let used: Vec<Dwell> = dwells
                .iter()
                .filter(|w| meas.iter().any(|p| p.freq_hz == w.freq_hz))
                .cloned()
                .collect();
            let gen = frf_with(t, &cmd, &inp.generated[k].swash_angle, &used, &settle);
            let val = frf_with(t, &cmd, &validated(k).swash_angle, &used, &settle);
            frf = Some(frf_summary(&d.name, "stepped sine: least-squares correlation over the settled whole periods of each dwell", &meas, &gen, &val, tol));
        } else if let Some((meas, gen, val)) = continuous_sweep(d, &inp.generated[k], validated(k))
        {
            frf = Some(frf_summary(&d.name, "Welch H1 (Hann, 50 % overlap, constant detrend) with coherence, bins with coherence >= 0.8", &meas, &gen, &val, tol));
        }
    }
    let judge_flow = |f: Option<&FlowSummary>, gen: bool| match f {
        None => "no data".to_string(),
        Some(f) => {
            let e = if gen {
                f.generated_max_error_fraction_of_full_flow
            } else {
                f.max_error_fraction_of_full_flow
            };
            if e < tol.flow_fraction_of_full_flow {
                "pass"
            } else {
                "fail"
            }
            .to_string()
        }
    };
    let judge_frf = |f: Option<&FrfSummary>, gen: bool| match f {
        None => "no data".to_string(),
        Some(f) => {
            let (g, p) = if gen {
                (
                    f.generated_worst_gain_error_db_in_band,
                    f.generated_worst_phase_error_deg_in_band,
                )
            } else {
                (
                    f.worst_gain_error_db_in_band,
                    f.worst_phase_error_deg_in_band,
                )
            };
            if !g.is_finite() {
                "no data".to_string()
            } else if g < tol.frf_gain_db && p < tol.frf_phase_deg {
                "pass".to_string()
            } else {
                "fail".to_string()
            }
        }
    };
    let (model_adequacy, model_adequacy_messages) = model_adequacy(inp.calibration);
    let verdict = Verdict {
        flow: judge_flow(flow.as_ref(), false),
        frf: judge_frf(frf.as_ref(), false),
        tolerances: tol,
        generated_flow: judge_flow(flow.as_ref(), true),
        generated_frf: judge_frf(frf.as_ref(), true),
        damage: damage_verdict(inp.recordings),
        model_adequacy,
        model_adequacy_messages,
    };
    Ok(ReportSummary {
        flow,
        frf,
        verdict,
        predicted_twin: if inp.refitted.is_some() {
            format!("refitted ({})", inp.refitted_label)
        } else {
            "generated parameters".into()
        },
        inputs: inp.recordings.iter().map(|d| d.origin.clone()).collect(),
        calibration: inp.calibration.map(calibration_brief),
        damage: inp
            .recordings
            .iter()
            .flat_map(|d| d.damage.iter().cloned())
            .collect(),
        replay: None,
    })
}

/// The verdict's damage line: "none", or how many inputs lost data and the first damage.
fn damage_verdict(recordings: &[RigData]) -> String {
    let damaged: Vec<&RigData> = recordings.iter().filter(|d| !d.damage.is_empty()).collect();
    match damaged.first() {
        None => "none".into(),
        Some(d) => format!(
            "data lost in {} of {} inputs; the verdict holds only for the data that survived (first: {})",
            damaged.len(),
            recordings.len(),
            d.damage[0].message
        ),
    }
}

fn calibration_brief(c: &Calibration) -> serde_json::Value {
    let mut v = serde_json::json!({ "overrides": c.overrides, "not_fitted": c.not_fitted });
    if let Some(f) = &c.pump.leakage_coefficient_m3 {
        v["pump.leakage_coefficient_m3"] = serde_json::json!({"value": f.value, "std_error": f.std_error, "before": f.before, "after": f.after, "residual_rms_before": f.residual_rms_before, "residual_rms_after": f.residual_rms_after});
    }
    if let Some(f) = &c.pump.friction_coefficient_m3 {
        v["pump.friction_coefficient_m3"] = serde_json::json!({"value": f.value, "std_error": f.std_error, "before": f.before, "after": f.after, "residual_rms_before": f.residual_rms_before, "residual_rms_after": f.residual_rms_after});
    }
    for (k, f) in [
        (
            "pump.leakage_coefficient_m3",
            &c.pump.leakage_coefficient_m3,
        ),
        (
            "pump.friction_coefficient_m3",
            &c.pump.friction_coefficient_m3,
        ),
    ] {
        if let Some(f) = f {
            v[k]["ci95"] = serde_json::json!(f.ci95);
            v[k]["ci_method"] = serde_json::json!(f.ci_method);
        }
    }
    for (k, f) in &c.pump.fitted {
        v[k.as_str()] = serde_json::json!({"value": f.value, "std_error": f.std_error, "ci95": f.ci95, "ci_method": f.ci_method, "before": f.before, "after": f.after});
    }
    if let Some(l) = &c.pump.lack_of_fit {
        v["pump.lack_of_fit"] = serde_json::json!(l);
    }
    if let Some(m) = &c.motor {
        for p in [&m.kt, &m.inertia, &m.damping] {
            v[p.parameter.as_str()] = serde_json::json!({"value": p.value, "std_error": p.std_error, "ci95": p.ci95, "ci_method": p.ci_method, "before": p.before, "after": p.after});
        }
        v["motor.lack_of_fit"] = serde_json::json!(m.lack_of_fit);
    }
    v
}

fn flow_point(g: &SteadyPoint, v: &SteadyPoint) -> FlowPoint {
    let pg = g.predicted.map_or(f64::NAN, |p| p.flow_m3_s);
    let pv = v.predicted.map_or(f64::NAN, |p| p.flow_m3_s);
    FlowPoint {
        recording: g.recording.clone(),
        angle_rad: g.angle_rad.mean,
        pressure_pa: g.p_high_pa(),
        measured_m3_s: g.flow_m3_s.mean,
        measured_se_m3_s: g.flow_m3_s.se,
        measured_sd_m3_s: g.flow_m3_s.sd,
        predicted_m3_s: pv,
        predicted_generated_m3_s: pg,
        error_m3_s: pv - g.flow_m3_s.mean,
        error_generated_m3_s: pg - g.flow_m3_s.mean,
        case_temperature_k: g.case_temperature_k.mean,
        t_start_s: g.t_start_s,
        t_end_s: g.t_end_s,
    }
}

fn frf_summary(
    name: &str,
    method: &str,
    meas: &[FrfPoint],
    gen: &[Option<(f64, f64)>],
    val: &[Option<(f64, f64)>],
    tol: Tolerances,
) -> FrfSummary {
    let mut pts = Vec::new();
    for (k, m) in meas.iter().enumerate() {
        let (Some(Some(g)), Some(Some(v))) = (gen.get(k), val.get(k)) else {
            continue;
        };
        let (gp, vp) = (unwrap_near(g.1, m.phase_deg), unwrap_near(v.1, m.phase_deg));
        pts.push(FrfReportPoint {
            freq_hz: m.freq_hz,
            measured_gain_db: m.gain_db,
            measured_phase_deg: m.phase_deg,
            predicted_gain_db: v.0,
            predicted_phase_deg: vp,
            coherence: m.coherence,
            generated_gain_db: g.0,
            generated_phase_deg: gp,
            gain_error_db: v.0 - m.gain_db,
            phase_error_deg: vp - m.phase_deg,
            generated_gain_error_db: g.0 - m.gain_db,
            generated_phase_error_deg: gp - m.phase_deg,
            settle_periods: m.settle_periods,
            estimate_periods: m.estimate_periods,
        });
    }
    let band = |p: &&FrfReportPoint| {
        p.freq_hz >= tol.frf_band_hz[0]
            && p.freq_hz <= tol.frf_band_hz[1]
            && p.coherence >= tol.min_coherence
    };
    let worst = |f: &dyn Fn(&FrfReportPoint) -> f64| -> f64 {
        let v: Vec<f64> = pts.iter().filter(band).map(|p| f(p).abs()).collect();
        if v.is_empty() {
            f64::NAN
        } else {
            v.into_iter().fold(0.0, f64::max)
        }
    };
    let as_frf = |g: &dyn Fn(&FrfReportPoint) -> (f64, f64)| -> Vec<FrfPoint> {
        pts.iter()
            .map(|p| {
                let (gain_db, phase_deg) = g(p);
                FrfPoint {
                    freq_hz: p.freq_hz,
                    gain_db,
                    phase_deg,
                    coherence: p.coherence,
                    settle_periods: 0,
                    estimate_periods: 0,
                    gain_se_db: f64::NAN,
                    phase_se_deg: f64::NAN,
                }
            })
            .collect()
    };
    FrfSummary {
        recording: name.to_string(),
        method: method.to_string(),
        bandwidth_hz: Bandwidth {
            measured: bandwidth_hz(&as_frf(&|p| (p.measured_gain_db, p.measured_phase_deg))),
            predicted: bandwidth_hz(&as_frf(&|p| (p.predicted_gain_db, p.predicted_phase_deg))),
            generated: bandwidth_hz(&as_frf(&|p| (p.generated_gain_db, p.generated_phase_deg))),
        },
        worst_gain_error_db_in_band: worst(&|p| p.gain_error_db),
        worst_phase_error_deg_in_band: worst(&|p| p.phase_error_deg),
        generated_worst_gain_error_db_in_band: worst(&|p| p.generated_gain_error_db),
        generated_worst_phase_error_deg_in_band: worst(&|p| p.generated_phase_error_deg),
        points: pts,
    }
}

/// FRF of a continuous sweep by Welch H1: segment length from the slowest oscillation of the
/// command (4 periods, power of two), 50 % overlap.
/// (measured points, generated-twin and refitted-twin (gain dB, phase deg) at those points)
type SweepFrf = (
    Vec<FrfPoint>,
    Vec<Option<(f64, f64)>>,
    Vec<Option<(f64, f64)>>,
);

fn continuous_sweep(d: &RigData, gen: &Prediction, val: &Prediction) -> Option<SweepFrf> {
    let cmd = d.column(Signal::AngleCmd);
    let ang = d.column(Signal::Angle);
    let fs = 1.0 / d.sample_interval_s();
    // oscillating part: from the first to the last turning point of the command
    let (mn, mx) = cmd
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
            (a.min(v), b.max(v))
        });
    if !(mx - mn > 0.0) {
        return None;
    }
    let mid = 0.5 * (mn + mx);
    let crossings: Vec<usize> = (1..cmd.len())
        .filter(|&i| (cmd[i - 1] - mid) * (cmd[i] - mid) < 0.0)
        .collect();
    if crossings.len() < 20 {
        return None;
    }
    let (i0, i1) = (crossings[0], crossings[crossings.len() - 1]);
    let longest = crossings.windows(2).map(|w| w[1] - w[0]).max()? as f64 * 2.0;
    let mut nper = 16usize;
    while (nper as f64) < 4.0 * longest && nper * 2 <= (i1 - i0) / 2 {
        nper *= 2;
    }
    let s = welch(&cmd[i0..i1], &ang[i0..i1], fs, nper, nper / 2)?;
    let fmax = fs / 2.0;
    let meas = welch_frf(&s, fs / nper as f64, fmax, 0.8);
    let on = |p: &Prediction| -> Vec<Option<(f64, f64)>> {
        let sp = welch(&cmd[i0..i1], &p.swash_angle[i0..i1], fs, nper, nper / 2);
        meas.iter()
            .map(|m| {
                let sp = sp.as_ref()?;
                let k = sp
                    .freq_hz
                    .iter()
                    .position(|f| (f - m.freq_hz).abs() < 1e-9)?;
                let h = crate::frf::h1(sp)[k].0;
                Some((20.0 * h.norm().log10(), h.arg().to_degrees()))
            })
            .collect()
    };
    Some((meas.clone(), on(gen), on(val)))
}

/// `verdict.model_adequacy` and its messages from the calibration's lack-of-fit blocks.
pub(super) fn model_adequacy(c: Option<&Calibration>) -> (String, Vec<String>) {
    let Some(c) = c else {
        return ("no data".into(), vec![]);
    };
    let mut msgs = Vec::new();
    let mut flagged = false;
    for (name, lf) in c.pump.fits.iter() {
        flagged |= lf.lack_of_fit.flagged;
        msgs.push(format!("pump {name} fit: {}", lf.lack_of_fit.message));
    }
    if let Some(m) = &c.motor {
        flagged |= m.lack_of_fit.flagged;
        msgs.push(format!("motor fit: {}", m.lack_of_fit.message));
    }
    if msgs.is_empty() {
        return (
            "no data".into(),
            vec!["no fit with a lack-of-fit test was done".into()],
        );
    }
    (if flagged { "flagged" } else { "pass" }.into(), msgs)
}
