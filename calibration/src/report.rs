//! `evdp report`: flow and frequency-response validation of the twin against recordings.
//!
//! Inputs: the recordings, the twin's predictions for them with the generated parameters and
//! (optionally) with the refitted ones. Output: [`ReportSummary`] (`summary.json`, the
//! CONTRACT.md `report` keys) and a self-contained `index.html` with inline SVG plots
//! (plotters): flow vs angle at the angle-sweep pressure (seed Fig. 8A), flow vs pressure per
//! angle (Fig. 8B), Bode magnitude and phase with coherence (Fig. 9), each showing the
//! measurement, the generated-parameter twin and the refitted twin; tables of errors; a
//! pass/fail verdict against stated tolerances.

#![allow(clippy::write_with_newline, clippy::type_complexity)]

use crate::calibrate::Calibration;
use crate::data::{Prediction, RigData, Signal};
use crate::error::CalibError;
use crate::frf::{
    bandwidth_hz, detect_dwells, fit_sine, index_at, stepped_sine_frf, unwrap_near, welch,
    welch_frf, Dwell, FrfPoint, SteppedSineOptions,
};
use crate::steady::{detect, SteadyOptions, SteadyPoint};
use serde::Serialize;
use std::fmt::Write as _;
use twin::params::ModelParams;

/// Tolerances of the verdict.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Tolerances {
    /// Largest flow error as a fraction of full flow (D_max S_nom / 2 pi).
    pub flow_fraction_of_full_flow: f64,
    /// Largest FRF gain error in the band, dB.
    pub frf_gain_db: f64,
    /// Largest FRF phase error in the band, deg.
    pub frf_phase_deg: f64,
    /// The band, Hz (the seed's sweep ends at 20.5 Hz).
    pub frf_band_hz: [f64; 2],
    /// Points below this coherence are not judged.
    pub min_coherence: f64,
}

impl Default for Tolerances {
    fn default() -> Self {
        Tolerances {
            flow_fraction_of_full_flow: 0.01,
            frf_gain_db: 1.0,
            frf_phase_deg: 5.0,
            frf_band_hz: [10.0, 20.5],
            min_coherence: 0.8,
        }
    }
}

/// One flow point (CONTRACT.md `flow.points[]`; `predicted_m3_s` is the validated twin: the
/// refitted one where given, else the generated one).
#[derive(Debug, Clone, Serialize)]
pub struct FlowPoint {
    pub recording: String,
    pub angle_rad: f64,
    pub pressure_pa: f64,
    pub measured_m3_s: f64,
    pub measured_se_m3_s: f64,
    pub measured_sd_m3_s: f64,
    pub predicted_m3_s: f64,
    pub predicted_generated_m3_s: f64,
    pub error_m3_s: f64,
    pub error_generated_m3_s: f64,
    pub case_temperature_k: f64,
    pub t_start_s: f64,
    pub t_end_s: f64,
}

/// Flow part of the summary.
#[derive(Debug, Clone, Serialize)]
pub struct FlowSummary {
    pub points: Vec<FlowPoint>,
    pub max_abs_error_m3_s: f64,
    pub max_error_fraction_of_full_flow: f64,
    pub generated_max_abs_error_m3_s: f64,
    pub generated_max_error_fraction_of_full_flow: f64,
    pub full_flow_m3_s: f64,
    pub full_flow_definition: String,
}

/// One FRF point (CONTRACT.md `frf.points[]`).
#[derive(Debug, Clone, Serialize)]
pub struct FrfReportPoint {
    pub freq_hz: f64,
    pub measured_gain_db: f64,
    pub measured_phase_deg: f64,
    pub predicted_gain_db: f64,
    pub predicted_phase_deg: f64,
    pub coherence: f64,
    pub generated_gain_db: f64,
    pub generated_phase_deg: f64,
    pub gain_error_db: f64,
    pub phase_error_deg: f64,
    pub generated_gain_error_db: f64,
    pub generated_phase_error_deg: f64,
    pub settle_periods: usize,
    pub estimate_periods: usize,
}

/// Bandwidths (-3 dB or -90 deg, whichever first).
#[derive(Debug, Clone, Serialize)]
pub struct Bandwidth {
    pub measured: Option<f64>,
    pub predicted: Option<f64>,
    pub generated: Option<f64>,
}

/// FRF part of the summary.
#[derive(Debug, Clone, Serialize)]
pub struct FrfSummary {
    pub recording: String,
    pub method: String,
    pub points: Vec<FrfReportPoint>,
    pub bandwidth_hz: Bandwidth,
    pub worst_gain_error_db_in_band: f64,
    pub worst_phase_error_deg_in_band: f64,
    pub generated_worst_gain_error_db_in_band: f64,
    pub generated_worst_phase_error_deg_in_band: f64,
}

/// Verdict.
#[derive(Debug, Clone, Serialize)]
pub struct Verdict {
    /// "pass", "fail", or "no data".
    pub flow: String,
    pub frf: String,
    pub tolerances: Tolerances,
    /// The same judgement for the generated-parameter twin.
    pub generated_flow: String,
    pub generated_frf: String,
    /// "none", or what was lost: the verdict holds only for the data that survived.
    pub damage: String,
    /// CONTRACT.md section 5: "pass" or "flagged" from the calibration's lack-of-fit blocks
    /// ("no data" without a calibration), with their messages.
    pub model_adequacy: String,
    pub model_adequacy_messages: Vec<String>,
}

/// `summary.json`.
#[derive(Debug, Clone, Serialize)]
pub struct ReportSummary {
    pub flow: Option<FlowSummary>,
    pub frf: Option<FrfSummary>,
    pub verdict: Verdict,
    /// Which twin `predicted` refers to.
    pub predicted_twin: String,
    pub inputs: Vec<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub calibration: Option<serde_json::Value>,
    /// What was damaged or lost in the inputs (empty: nothing).
    pub damage: Vec<recordings::DamageEntry>,
    /// The report's replays as `evdp replay --summary` gives them (filled by the caller).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub replay: Option<serde_json::Value>,
}

/// What the report is built from.
pub struct ReportInput<'a> {
    pub recordings: &'a [RigData],
    pub generated: &'a [Prediction],
    pub refitted: Option<&'a [Prediction]>,
    pub mp: &'a ModelParams,
    pub calibration: Option<&'a Calibration>,
    pub tolerances: Tolerances,
    /// Name of the refitted parameter set (file) for the text.
    pub refitted_label: String,
}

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

// ------------------------------------------------------------------------------ plots

#[derive(Clone, Copy, PartialEq)]
enum Kind {
    Measured,
    Generated,
    Refitted,
}

struct Series {
    label: String,
    kind: Kind,
    color: (u8, u8, u8),
    points: Vec<(f64, f64)>,
}

const MEASURED: (u8, u8, u8) = (20, 20, 20);
const GENERATED: (u8, u8, u8) = (214, 95, 0);
const REFITTED: (u8, u8, u8) = (0, 90, 180);
const PALETTE: [(u8, u8, u8); 4] = [(0, 90, 180), (0, 150, 80), (170, 40, 140), (200, 120, 0)];

type PlotResult = Result<String, Box<dyn std::error::Error>>;

#[derive(Clone, Copy)]
enum Legend {
    UpperLeft,
    UpperMiddle,
    MiddleRight,
    LowerLeft,
}

#[allow(clippy::too_many_arguments)]
fn chart(
    title: &str,
    x_desc: &str,
    y_desc: &str,
    series: &[Series],
    log_x: bool,
    size: (u32, u32),
    y_range: Option<(f64, f64)>,
    legend: Legend,
) -> PlotResult {
    use plotters::prelude::*;
    let all: Vec<(f64, f64)> = series
        .iter()
        .flat_map(|s| s.points.iter().copied())
        .filter(|p| p.0.is_finite() && p.1.is_finite())
        .collect();
    if all.is_empty() {
        return Ok(String::new());
    }
    let (mut x0, mut x1) = all
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| {
            (a.min(p.0), b.max(p.0))
        });
    let (mut y0, mut y1) = y_range.unwrap_or_else(|| {
        all.iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| {
                (a.min(p.1), b.max(p.1))
            })
    });
    if y_range.is_none() {
        let dy = (y1 - y0).max(1e-9 * y1.abs().max(1.0));
        y0 -= 0.08 * dy;
        y1 += 0.08 * dy;
    }
    if log_x {
        x0 /= 1.3;
        x1 *= 1.3;
    } else {
        let dx = (x1 - x0).max(1e-9);
        x0 -= 0.04 * dx;
        x1 += 0.04 * dx;
    }
    let mut s = String::new();
    {
        let root = SVGBackend::with_string(&mut s, size).into_drawing_area();
        root.fill(&WHITE)?;
        let mut b = ChartBuilder::on(&root);
        b.caption(title, ("sans-serif", 16))
            .margin(10)
            .x_label_area_size(40)
            .y_label_area_size(62);
        macro_rules! body {
            ($chart:expr) => {{
                let mut chart = $chart;
                chart
                    .configure_mesh()
                    .x_desc(x_desc)
                    .y_desc(y_desc)
                    .label_style(("sans-serif", 12))
                    .light_line_style(RGBColor(235, 235, 235))
                    .draw()?;
                for se in series {
                    let col = RGBColor(se.color.0, se.color.1, se.color.2);
                    let pts: Vec<(f64, f64)> = se
                        .points
                        .iter()
                        .copied()
                        .filter(|p| p.0.is_finite() && p.1.is_finite())
                        .collect();
                    match se.kind {
                        Kind::Measured => {
                            let a = chart.draw_series(
                                pts.iter().map(|&p| Circle::new(p, 4, col.filled())),
                            )?;
                            if !se.label.is_empty() {
                                a.label(se.label.clone()).legend(move |(x, y)| {
                                    Circle::new((x + 10, y), 4, col.filled())
                                });
                            }
                        }
                        Kind::Generated => {
                            let a = chart.draw_series(DashedLineSeries::new(
                                pts.clone(),
                                6,
                                4,
                                col.stroke_width(2),
                            ))?;
                            if !se.label.is_empty() {
                                a.label(se.label.clone()).legend(move |(x, y)| {
                                    PathElement::new(vec![(x, y), (x + 20, y)], col.stroke_width(2))
                                });
                            }
                            chart.draw_series(
                                pts.iter().map(|&p| Cross::new(p, 4, col.stroke_width(2))),
                            )?;
                        }
                        Kind::Refitted => {
                            let a = chart
                                .draw_series(LineSeries::new(pts.clone(), col.stroke_width(2)))?;
                            if !se.label.is_empty() {
                                a.label(se.label.clone()).legend(move |(x, y)| {
                                    PathElement::new(vec![(x, y), (x + 20, y)], col.stroke_width(3))
                                });
                            }
                            chart.draw_series(
                                pts.iter().map(|&p| TriangleMarker::new(p, 4, col.filled())),
                            )?;
                        }
                    }
                }
                chart
                    .configure_series_labels()
                    .background_style(WHITE.mix(0.85))
                    .border_style(RGBColor(180, 180, 180))
                    .label_font(("sans-serif", 12))
                    .position(match legend {
                        Legend::UpperLeft => SeriesLabelPosition::UpperLeft,
                        Legend::UpperMiddle => SeriesLabelPosition::UpperMiddle,
                        Legend::MiddleRight => SeriesLabelPosition::MiddleRight,
                        Legend::LowerLeft => SeriesLabelPosition::LowerLeft,
                    })
                    .draw()?;
            }};
        }
        if log_x {
            body!(b.build_cartesian_2d((x0..x1).log_scale(), y0..y1)?);
        } else {
            body!(b.build_cartesian_2d(x0..x1, y0..y1)?);
        }
        root.present()?;
    }
    Ok(s)
}

fn lpm(q: f64) -> f64 {
    q * 60_000.0
}

/// Group flow points: (title, x label, [(curve label, points)]) for the angle sweep and the
/// pressure sweeps.
fn flow_groups(f: &FlowSummary) -> (Option<(f64, Vec<&FlowPoint>)>, Vec<(f64, Vec<&FlowPoint>)>) {
    // angle sweep: the recording and pressure level with the most distinct angles
    let mut by_p: Vec<(f64, Vec<&FlowPoint>)> = Vec::new();
    for p in &f.points {
        match by_p
            .iter_mut()
            .find(|g| (g.0 - p.pressure_pa).abs() < 0.3e6 && g.1[0].recording == p.recording)
        {
            Some(g) => g.1.push(p),
            None => by_p.push((p.pressure_pa, vec![p])),
        }
    }
    let angle_sweep = by_p
        .into_iter()
        .filter(|g| g.1.len() >= 3)
        .max_by_key(|g| g.1.len())
        .map(|(_, mut v)| {
            v.sort_by(|a, b| a.angle_rad.total_cmp(&b.angle_rad));
            let pm = v.iter().map(|p| p.pressure_pa).sum::<f64>() / v.len() as f64;
            (pm, v)
        });
    let mut by_a: Vec<(f64, Vec<&FlowPoint>)> = Vec::new();
    for p in &f.points {
        match by_a
            .iter_mut()
            .find(|g| (g.0 - p.angle_rad).abs() < 0.05f64.to_radians())
        {
            Some(g) => g.1.push(p),
            None => by_a.push((p.angle_rad, vec![p])),
        }
    }
    let mut pressure_sweeps: Vec<(f64, Vec<&FlowPoint>)> = by_a
        .into_iter()
        .filter(|g| {
            let (lo, hi) = g.1.iter().fold((f64::INFINITY, 0.0f64), |(a, b), p| {
                (a.min(p.pressure_pa), b.max(p.pressure_pa))
            });
            g.1.len() >= 3 && hi - lo > 2e6
        })
        .map(|(a, mut v)| {
            v.sort_by(|x, y| x.pressure_pa.total_cmp(&y.pressure_pa));
            (a, v)
        })
        .collect();
    pressure_sweeps.sort_by(|a, b| a.0.total_cmp(&b.0));
    (angle_sweep, pressure_sweeps)
}

fn flow_plots(f: &FlowSummary, has_refit: bool) -> Result<Vec<(String, String)>, CalibError> {
    let err = |e: Box<dyn std::error::Error>| CalibError::Io {
        what: "plot".into(),
        message: e.to_string(),
    };
    let mut out = Vec::new();
    let (angle_sweep, pressure_sweeps) = flow_groups(f);
    if let Some((p, pts)) = angle_sweep {
        let mk = |kind, label: &str, color, sel: &dyn Fn(&FlowPoint) -> f64| Series {
            label: label.into(),
            kind,
            color,
            points: pts
                .iter()
                .map(|q| (q.angle_rad.to_degrees(), lpm(sel(q))))
                .collect(),
        };
        let mut s = vec![
            mk(Kind::Measured, "measured", MEASURED, &|q| q.measured_m3_s),
            mk(
                Kind::Generated,
                "twin, generated parameters",
                GENERATED,
                &|q| q.predicted_generated_m3_s,
            ),
        ];
        if has_refit {
            s.push(mk(Kind::Refitted, "twin, refitted", REFITTED, &|q| {
                q.predicted_m3_s
            }));
        }
        let title = format!("Flow vs swash angle at {:.1} MPa (seed Fig. 8A)", p / 1e6);
        out.push((
            title.clone(),
            chart(
                &title,
                "swash angle (deg)",
                "delivered flow (L/min)",
                &s,
                false,
                (760, 420),
                None,
                Legend::UpperMiddle,
            )
            .map_err(err)?,
        ));
        let mut e = vec![mk(
            Kind::Generated,
            "generated - measured",
            GENERATED,
            &|q| q.error_generated_m3_s,
        )];
        if has_refit {
            e.push(mk(Kind::Refitted, "refitted - measured", REFITTED, &|q| {
                q.error_m3_s
            }));
        }
        let t2 = format!("Flow error vs swash angle at {:.1} MPa", p / 1e6);
        out.push((
            t2.clone(),
            chart(
                &t2,
                "swash angle (deg)",
                "flow error (L/min)",
                &e,
                false,
                (760, 300),
                None,
                Legend::UpperLeft,
            )
            .map_err(err)?,
        ));
    }
    if !pressure_sweeps.is_empty() {
        let mut s = Vec::new();
        let mut e = Vec::new();
        for (k, (a, pts)) in pressure_sweeps.iter().enumerate() {
            let col = PALETTE[k % PALETTE.len()];
            let pick = |sel: &dyn Fn(&FlowPoint) -> f64| -> Vec<(f64, f64)> {
                pts.iter()
                    .map(|q| (q.pressure_pa / 1e6, lpm(sel(q))))
                    .collect()
            };
            let ad = a.to_degrees();
            s.push(Series {
                label: format!("{ad:.1} deg"),
                kind: Kind::Measured,
                color: col,
                points: pick(&|q| q.measured_m3_s),
            });
            s.push(Series {
                label: String::new(),
                kind: Kind::Generated,
                color: col,
                points: pick(&|q| q.predicted_generated_m3_s),
            });
            e.push(Series {
                label: format!("{ad:.1} deg"),
                kind: Kind::Generated,
                color: col,
                points: pick(&|q| q.error_generated_m3_s),
            });
            if has_refit {
                s.push(Series {
                    label: String::new(),
                    kind: Kind::Refitted,
                    color: col,
                    points: pick(&|q| q.predicted_m3_s),
                });
                e.push(Series {
                    label: String::new(),
                    kind: Kind::Refitted,
                    color: col,
                    points: pick(&|q| q.error_m3_s),
                });
            }
        }
        let angles: Vec<String> = pressure_sweeps
            .iter()
            .map(|g| format!("{:.1}", g.0.to_degrees()))
            .collect();
        let title = format!("Flow vs pressure at {} deg (seed Fig. 8B; dots measured, dashed generated, solid refitted)", angles.join(" / "));
        out.push((
            title.clone(),
            chart(
                &title,
                "pressure (MPa)",
                "delivered flow (L/min)",
                &s,
                false,
                (760, 520),
                None,
                Legend::MiddleRight,
            )
            .map_err(err)?,
        ));
        let t2 = "Flow error vs pressure (twin - measured; dashed: generated, solid: refitted)"
            .to_string();
        out.push((
            t2.clone(),
            chart(
                &t2,
                "pressure (MPa)",
                "flow error (L/min)",
                &e,
                false,
                (760, 360),
                None,
                Legend::UpperLeft,
            )
            .map_err(err)?,
        ));
    }
    Ok(out)
}

fn frf_plots(f: &FrfSummary, has_refit: bool) -> Result<Vec<(String, String)>, CalibError> {
    let err = |e: Box<dyn std::error::Error>| CalibError::Io {
        what: "plot".into(),
        message: e.to_string(),
    };
    let mk = |kind, label: &str, color, sel: &dyn Fn(&FrfReportPoint) -> f64| Series {
        label: label.into(),
        kind,
        color,
        points: f.points.iter().map(|p| (p.freq_hz, sel(p))).collect(),
    };
    let mut g = vec![
        mk(Kind::Measured, "measured", MEASURED, &|p| {
            p.measured_gain_db
        }),
        mk(
            Kind::Generated,
            "twin, generated parameters",
            GENERATED,
            &|p| p.generated_gain_db,
        ),
    ];
    let mut ph = vec![
        mk(Kind::Measured, "measured", MEASURED, &|p| {
            p.measured_phase_deg
        }),
        mk(
            Kind::Generated,
            "twin, generated parameters",
            GENERATED,
            &|p| p.generated_phase_deg,
        ),
    ];
    if has_refit {
        g.push(mk(Kind::Refitted, "twin, refitted", REFITTED, &|p| {
            p.predicted_gain_db
        }));
        ph.push(mk(Kind::Refitted, "twin, refitted", REFITTED, &|p| {
            p.predicted_phase_deg
        }));
    }
    let c = vec![mk(
        Kind::Measured,
        "coherence of the measured response",
        MEASURED,
        &|p| p.coherence,
    )];
    Ok(vec![
        (
            "Bode magnitude, swash angle / command (seed Fig. 9)".into(),
            chart(
                "Bode magnitude: swash angle / command (seed Fig. 9)",
                "frequency (Hz)",
                "gain (dB)",
                &g,
                true,
                (760, 380),
                None,
                Legend::LowerLeft,
            )
            .map_err(err)?,
        ),
        (
            "Bode phase".into(),
            chart(
                "Bode phase: swash angle / command",
                "frequency (Hz)",
                "phase (deg)",
                &ph,
                true,
                (760, 380),
                None,
                Legend::LowerLeft,
            )
            .map_err(err)?,
        ),
        (
            "Coherence".into(),
            chart(
                "Coherence of the measured response",
                "frequency (Hz)",
                "coherence (-)",
                &c,
                true,
                (760, 240),
                Some((0.0, 1.05)),
                Legend::LowerLeft,
            )
            .map_err(err)?,
        ),
    ])
}

// ------------------------------------------------------------------------------ HTML

fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// A table cell carrying its exact value (tests compare `data-value` with summary.json).
fn cell(key: &str, v: f64, shown: String) -> String {
    format!(
        "<td class=\"num\" data-key=\"{}\" data-value=\"{v:e}\">{}</td>",
        esc(key),
        esc(&shown)
    )
}

/// A value cell followed by a verdict badge.
fn cell_badge(key: &str, v: f64, shown: String, verdict: &str) -> String {
    format!(
        "<td class=\"num\" data-key=\"{}\" data-value=\"{v:e}\">{} {}</td>",
        esc(key),
        esc(&shown),
        badge(verdict)
    )
}

fn badge(v: &str) -> String {
    let cls = match v {
        "pass" => "pass",
        "fail" | "flagged" => "fail",
        _ => "nodata",
    };
    format!(
        "<span class=\"badge {cls}\">{}</span>",
        esc(&v.to_uppercase())
    )
}

/// The self-contained HTML page.
pub fn html(s: &ReportSummary, c: Option<&Calibration>) -> Result<String, CalibError> {
    let has_refit = s.predicted_twin.starts_with("refitted");
    let mut h = String::new();
    let _ = write!(
        h,
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>EVDP twin validation report</title>\n<style>\n\
body{{font-family:sans-serif;margin:24px auto;max-width:1100px;color:#222;line-height:1.4}}\n\
h1{{font-size:26px;margin-bottom:4px}} h2{{font-size:20px;border-bottom:2px solid #ddd;padding-bottom:4px;margin-top:32px}}\n\
table{{border-collapse:collapse;margin:8px 0 16px 0;font-size:13px}} th,td{{border:1px solid #ccc;padding:3px 7px}} th{{background:#f0f0f0}}\n\
td.num{{text-align:right;font-variant-numeric:tabular-nums}} .badge{{display:inline-block;padding:3px 12px;border-radius:4px;color:#fff;font-weight:bold}}\n\
.pass{{background:#1a7f37}} .fail{{background:#c62828}} .nodata{{background:#888}} .verdict td{{font-size:15px}}\n\
.plot{{margin:10px 0}} .note{{color:#555;font-size:13px}} .big{{font-size:18px}}\n\
</style></head><body>\n<h1>EVDP twin validation report</h1>\n<p class=\"note\">Measured rig data against the twin with the generated parameters and the {}. Synthetic inputs say so in their metadata. Units: flows in L/min, pressures in MPa, angles in deg (summary.json: SI).</p>\n",
        esc(&s.predicted_twin)
    );
    if s.verdict.damage != "none" {
        let _ = write!(
            h,
            "<p class=\"note\"><b>Damaged input:</b> {}</p>\n<ul class=\"note\">{}</ul>\n",
            esc(&s.verdict.damage),
            s.damage
                .iter()
                .map(|d| format!("<li>{}</li>", esc(&d.message)))
                .collect::<String>()
        );
    }
    // verdict
    let _ = write!(h, "<h2>Verdict</h2>\n<table class=\"verdict\"><tr><th>check</th><th>tolerance</th><th>generated parameters</th><th>{}</th></tr>\n", if has_refit { "refitted twin" } else { "(no refit given)" });
    let t = s.verdict.tolerances;
    if let Some(f) = &s.flow {
        let _ = write!(
            h,
            "<tr><td>max flow error / full flow ({:.2} L/min)</td><td>&lt; {:.2} %</td>{}{}</tr>\n",
            lpm(f.full_flow_m3_s),
            100.0 * t.flow_fraction_of_full_flow,
            cell_badge(
                "flow.generated_max_error_fraction_of_full_flow",
                f.generated_max_error_fraction_of_full_flow,
                format!(
                    "{:.2} % ({:.3} L/min)",
                    100.0 * f.generated_max_error_fraction_of_full_flow,
                    lpm(f.generated_max_abs_error_m3_s)
                ),
                &s.verdict.generated_flow
            ),
            if has_refit {
                cell_badge(
                    "flow.max_error_fraction_of_full_flow",
                    f.max_error_fraction_of_full_flow,
                    format!(
                        "{:.2} % ({:.3} L/min)",
                        100.0 * f.max_error_fraction_of_full_flow,
                        lpm(f.max_abs_error_m3_s)
                    ),
                    &s.verdict.flow,
                )
            } else {
                "<td></td>".into()
            }
        );
    }
    if let Some(f) = &s.frf {
        let _ = write!(
            h,
            "<tr><td>FRF error {:.0}-{:.1} Hz (gain / phase)</td><td>&lt; {:.1} dB and &lt; {:.0} deg</td>{}{}</tr>\n",
            t.frf_band_hz[0],
            t.frf_band_hz[1],
            t.frf_gain_db,
            t.frf_phase_deg,
            cell_badge("frf.generated_worst_gain_error_db_in_band", f.generated_worst_gain_error_db_in_band, format!("{:.2} dB / {:.1} deg", f.generated_worst_gain_error_db_in_band, f.generated_worst_phase_error_deg_in_band), &s.verdict.generated_frf),
            if has_refit { cell_badge("frf.worst_gain_error_db_in_band", f.worst_gain_error_db_in_band, format!("{:.2} dB / {:.1} deg", f.worst_gain_error_db_in_band, f.worst_phase_error_deg_in_band), &s.verdict.frf) } else { "<td></td>".into() }
        );
        let bw =
            |v: Option<f64>| v.map_or("> highest frequency".to_string(), |x| format!("{x:.2} Hz"));
        let _ = write!(h, "<tr><td>bandwidth (-3 dB or -90 deg)</td><td>measured {}</td><td>{}</td><td>{}</td></tr>\n", bw(f.bandwidth_hz.measured), bw(f.bandwidth_hz.generated), if has_refit { bw(f.bandwidth_hz.predicted) } else { String::new() });
    }
    h.push_str("</table>\n");
    // calibration
    if let Some(c) = c {
        h.push_str("<h2>Refitted coefficients</h2>\n<table><tr><th>parameter</th><th>generated</th><th>refitted</th><th>std error</th><th>change</th><th>residual RMS before</th><th>after</th><th>method</th></tr>\n");
        let mut row = |name: &str,
                       unit: &str,
                       b: f64,
                       a: f64,
                       se: f64,
                       rb: String,
                       ra: String,
                       m: &str| {
            let _ = write!(h, "<tr><td>{} ({})</td><td class=\"num\">{b:.5e}</td>{}<td class=\"num\">{se:.2e} ({:.2} %)</td><td class=\"num\">{:+.2} %</td><td class=\"num\">{}</td><td class=\"num\">{}</td><td class=\"note\">{}</td></tr>\n", esc(name), esc(unit), cell(&format!("calibration.{name}"), a, format!("{a:.5e}")), 100.0 * se / a.abs(), 100.0 * (a / b - 1.0), esc(&rb), esc(&ra), esc(m));
        };
        if let Some(f) = &c.pump.leakage_coefficient_m3 {
            row(
                &f.parameter,
                &f.unit,
                f.before,
                f.value,
                f.std_error,
                format!("{:.3} L/min", lpm(f.residual_rms_before)),
                format!("{:.4} L/min", lpm(f.residual_rms_after)),
                "settled flow points, Eq. 4",
            );
        }
        if let Some(f) = &c.pump.friction_coefficient_m3 {
            row(
                &f.parameter,
                &f.unit,
                f.before,
                f.value,
                f.std_error,
                format!("{:.3} N m", f.residual_rms_before),
                format!("{:.4} N m", f.residual_rms_after),
                "settled shaft torque, Eq. 5",
            );
        }
        if let Some(m) = &c.motor {
            for p in [&m.kt, &m.inertia, &m.damping] {
                row(
                    &p.parameter,
                    &p.unit,
                    p.before,
                    p.value,
                    p.std_error,
                    format!("{:.4}", m.residual_rms_before),
                    format!("{:.4}", m.residual_rms_after),
                    &format!(
                        "sweep dwells {} Hz",
                        m.dwells_used
                            .iter()
                            .map(|f| format!("{f:.2}"))
                            .collect::<Vec<_>>()
                            .join(", ")
                    ),
                );
            }
        }
        if let Some(f) = &c.ball_screw_sn {
            row(
                "life.screw_sn_exponent",
                "-",
                f.slope_before,
                f.slope,
                f.slope_std_error,
                format!("{:.3}", f.residual_rms_before),
                format!("{:.3}", f.residual_rms_after),
                "fatigue tests + rainflow spectra (log10 life)",
            );
            row(
                "life.screw_sn_reference_revolutions",
                "rev",
                f.reference_revolutions_before,
                f.reference_revolutions,
                f.reference_revolutions_std_error,
                String::new(),
                String::new(),
                "intercept at F_eq = Ca",
            );
        }
        if let Some(w) = &c.pump_wear {
            row(
                "life.pump_alpha",
                "-",
                w.alpha_before,
                w.alpha,
                w.alpha_std_error,
                format!("{:.2}", w.residual_rms_before),
                format!("{:.2}", w.residual_rms_after),
                "leakage drift over hours, Eq. 18",
            );
            row(
                "life.pump_beta",
                "-",
                w.beta_before,
                w.beta,
                w.beta_std_error,
                String::new(),
                String::new(),
                "",
            );
            row(
                "life.pump_reference_life_h",
                "h",
                w.reference_life_before,
                w.reference_life_h,
                w.reference_life_std_error,
                String::new(),
                String::new(),
                "",
            );
        }
        h.push_str("</table>\n");
        if !c.not_fitted.is_empty() {
            h.push_str("<p class=\"note\">Not fitted:</p><ul class=\"note\">");
            for n in &c.not_fitted {
                let _ = write!(h, "<li><b>{}</b>: {}</li>", esc(&n.fit), esc(&n.reason));
            }
            h.push_str("</ul>\n");
        }
    }
    if let Some(c) = c {
        h.push_str(&adequacy_section(s, c)?);
    }
    // flow
    if let Some(f) = &s.flow {
        h.push_str("<h2>Steady flow</h2>\n<p class=\"note\">Settled windows detected from the data (angle, high-side pressure and delivered flow flat within their noise over 0.15 s); each point is the mean over its window. Error = twin - measured.</p>\n");
        for (title, svg) in flow_plots(f, has_refit)? {
            let _ = write!(
                h,
                "<div class=\"plot\" title=\"{}\">{svg}</div>\n",
                esc(&title)
            );
        }
        h.push_str("<table><tr><th>recording</th><th>window (s)</th><th>angle (deg)</th><th>pressure (MPa)</th><th>measured (L/min)</th><th>spread (L/min)</th><th>generated (L/min)</th><th>error</th>");
        if has_refit {
            h.push_str("<th>refitted (L/min)</th><th>error</th>");
        }
        h.push_str("</tr>\n");
        for (k, p) in f.points.iter().enumerate() {
            let _ = write!(
                h,
                "<tr><td>{}</td><td class=\"num\">{:.2}-{:.2}</td><td class=\"num\">{:.2}</td><td class=\"num\">{:.2}</td>{}<td class=\"num\">{:.3}</td><td class=\"num\">{:.3}</td>{}",
                esc(&p.recording),
                p.t_start_s,
                p.t_end_s,
                p.angle_rad.to_degrees(),
                p.pressure_pa / 1e6,
                cell(&format!("flow.points[{k}].measured_m3_s"), p.measured_m3_s, format!("{:.3}", lpm(p.measured_m3_s))),
                lpm(p.measured_sd_m3_s),
                lpm(p.predicted_generated_m3_s),
                cell(&format!("flow.points[{k}].error_generated_m3_s"), p.error_generated_m3_s, format!("{:+.3}", lpm(p.error_generated_m3_s)))
            );
            if has_refit {
                let _ = write!(
                    h,
                    "<td class=\"num\">{:.3}</td>{}",
                    lpm(p.predicted_m3_s),
                    cell(
                        &format!("flow.points[{k}].error_m3_s"),
                        p.error_m3_s,
                        format!("{:+.3}", lpm(p.error_m3_s))
                    )
                );
            }
            h.push_str("</tr>\n");
        }
        h.push_str("</table>\n");
    }
    if let Some(f) = &s.frf {
        let _ = write!(h, "<h2>Frequency response</h2>\n<p class=\"note\">Recording {}; {}. Coherence of a stepped-sine dwell = power of the fundamental over the total AC power of the response.</p>\n", esc(&f.recording), esc(&f.method));
        for (title, svg) in frf_plots(f, has_refit)? {
            let _ = write!(
                h,
                "<div class=\"plot\" title=\"{}\">{svg}</div>\n",
                esc(&title)
            );
        }
        h.push_str("<table><tr><th>f (Hz)</th><th>periods (settle + estimate)</th><th>coherence</th><th>measured gain (dB)</th><th>phase (deg)</th><th>generated gain</th><th>phase</th>");
        if has_refit {
            h.push_str("<th>refitted gain</th><th>phase</th><th>gain error (dB)</th><th>phase error (deg)</th>");
        }
        h.push_str("</tr>\n");
        for (k, p) in f.points.iter().enumerate() {
            let _ = write!(
                h,
                "<tr><td class=\"num\">{:.3}</td><td class=\"num\">{} + {}</td><td class=\"num\">{:.3}</td>{}{}<td class=\"num\">{:.2}</td><td class=\"num\">{:.1}</td>",
                p.freq_hz,
                p.settle_periods,
                p.estimate_periods,
                p.coherence,
                cell(&format!("frf.points[{k}].measured_gain_db"), p.measured_gain_db, format!("{:.2}", p.measured_gain_db)),
                cell(&format!("frf.points[{k}].measured_phase_deg"), p.measured_phase_deg, format!("{:.1}", p.measured_phase_deg)),
                p.generated_gain_db,
                p.generated_phase_deg
            );
            if has_refit {
                let _ = write!(
                    h,
                    "{}{}{}{}",
                    cell(
                        &format!("frf.points[{k}].predicted_gain_db"),
                        p.predicted_gain_db,
                        format!("{:.2}", p.predicted_gain_db)
                    ),
                    cell(
                        &format!("frf.points[{k}].predicted_phase_deg"),
                        p.predicted_phase_deg,
                        format!("{:.1}", p.predicted_phase_deg)
                    ),
                    cell(
                        &format!("frf.points[{k}].gain_error_db"),
                        p.gain_error_db,
                        format!("{:+.2}", p.gain_error_db)
                    ),
                    cell(
                        &format!("frf.points[{k}].phase_error_deg"),
                        p.phase_error_deg,
                        format!("{:+.1}", p.phase_error_deg)
                    )
                );
            }
            h.push_str("</tr>\n");
        }
        h.push_str("</table>\n");
    }
    let _ = write!(h, "<h2>Inputs</h2><ul class=\"note\">{}</ul>\n<p class=\"note\">Generated by evdp {} (calibration crate). Replays resample the recorded command to 1 kHz by cubic interpolation before the twin (a held command changes a saturating loop's response).</p>\n</body></html>\n", s.inputs.iter().map(|i| format!("<li>{}</li>", esc(i))).collect::<String>(), env!("CARGO_PKG_VERSION"));
    Ok(h)
}

/// Write `index.html` and `summary.json` into `dir`.
pub fn write(
    dir: &std::path::Path,
    s: &ReportSummary,
    c: Option<&Calibration>,
) -> Result<(), CalibError> {
    let io = |what: String| {
        move |e: std::io::Error| CalibError::Io {
            what: what.clone(),
            message: e.to_string(),
        }
    };
    std::fs::create_dir_all(dir).map_err(io(dir.display().to_string()))?;
    let page = html(s, c)?;
    // each file appears only complete (a temporary file renamed into place)
    let atomic = |what: std::path::PathBuf| {
        move |e: recordings::Error| CalibError::Io {
            what: what.display().to_string(),
            message: match &e {
                recordings::Error::Io { action, source, .. } => format!("{action}: {source}"),
                other => other.to_string(),
            },
        }
    };
    recordings::output::write_atomic(dir.join("index.html"), page)
        .map_err(atomic(dir.join("index.html")))?;
    let json = serde_json::to_string_pretty(s).map_err(|e| CalibError::Io {
        what: "summary.json".into(),
        message: e.to_string(),
    })?;
    recordings::output::write_atomic(dir.join("summary.json"), json + "\n")
        .map_err(atomic(dir.join("summary.json")))?;
    Ok(())
}

/// `verdict.model_adequacy` and its messages from the calibration's lack-of-fit blocks.
fn model_adequacy(c: Option<&Calibration>) -> (String, Vec<String>) {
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

/// Model adequacy: the verdict's messages and a residual plot per variable of each pump fit.
fn adequacy_section(s: &ReportSummary, c: &Calibration) -> Result<String, CalibError> {
    use std::fmt::Write as _;
    let err = |e: Box<dyn std::error::Error>| CalibError::Io {
        what: "plot".into(),
        message: e.to_string(),
    };
    let mut h = String::new();
    let _ = write!(
        h,
        "<h2>Model adequacy: {}</h2>\n<ul class=\"note\">{}</ul>\n",
        badge(&s.verdict.model_adequacy),
        s.verdict
            .model_adequacy_messages
            .iter()
            .map(|m| format!("<li>{}</li>", esc(m)))
            .collect::<String>()
    );
    let fits = [
        (
            "flow",
            c.pump.leakage_coefficient_m3.as_ref(),
            60_000.0,
            "residual (L/min)",
        ),
        (
            "torque",
            c.pump.friction_coefficient_m3.as_ref(),
            1.0,
            "residual (N m)",
        ),
    ];
    for (name, f, scale, unit) in fits {
        let Some(f) = f else { continue };
        if let Some(lf) = c.pump.fits.get(name) {
            let _ = write!(
                h,
                "<p class=\"note\">{name} fit: chosen by {} {}; held: {}.</p>\n",
                esc(&lf.model_selection.criterion),
                esc(&lf.model_selection.chosen.join(", ")),
                esc(&lf
                    .held
                    .iter()
                    .map(|x| format!("{} ({})", x.parameter, x.reason))
                    .collect::<Vec<_>>()
                    .join("; "))
            );
        }
        let vars: [(&str, &str, fn(&crate::pump::PointResidual) -> f64); 3] = [
            ("angle", "swash angle (deg)", |r| {
                r.angle_rad.abs().to_degrees()
            }),
            ("pressure", "high-side pressure (MPa)", |r| {
                r.pressure_pa / 1e6
            }),
            ("temperature", "case temperature (degC)", |r| {
                r.case_temperature_k - 273.15
            }),
        ];
        for (var, xl, sel) in vars {
            let series = vec![
                Series {
                    label: "before the fit".into(),
                    kind: Kind::Generated,
                    color: GENERATED,
                    points: f
                        .residuals
                        .iter()
                        .map(|r| (sel(r), scale * r.before))
                        .collect(),
                },
                Series {
                    label: "after the fit".into(),
                    kind: Kind::Refitted,
                    color: REFITTED,
                    points: f
                        .residuals
                        .iter()
                        .map(|r| (sel(r), scale * r.after))
                        .collect(),
                },
            ];
            let svg = chart(
                &format!("{name} residual (measured - model) against {var}"),
                xl,
                unit,
                &series,
                false,
                (520, 300),
                None,
                Legend::UpperLeft,
            )
            .map_err(err)?;
            let _ = write!(
                h,
                "<div class=\"plot\" title=\"{name} residuals against {var}\">{svg}</div>\n"
            );
        }
    }
    Ok(h)
}
