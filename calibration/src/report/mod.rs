//! `evdp report`: flow and frequency-response validation of the twin against recordings.
//!
//! Inputs: the recordings, the twin's predictions for them with the generated parameters and
//! (optionally) with the refitted ones. Output: [`ReportSummary`] (`summary.json`, the
//! CONTRACT.md `report` keys) and a self-contained `index.html` with inline SVG plots
//! (plotters): flow vs angle at the angle-sweep pressure (seed Fig. 8A), flow vs pressure per
//! angle (Fig. 8B), Bode magnitude and phase with coherence (Fig. 9), each showing the
//! measurement, the generated-parameter twin and the refitted twin; tables of errors; a
//! pass/fail verdict against stated tolerances.
//!
//! Layout: this file holds the summary types (the CONTRACT.md `report` keys) and [`write`];
//! `analysis` builds the summary from the recordings and predictions, `plots` draws the SVG
//! charts, `html` renders the page.

#![allow(clippy::write_with_newline, clippy::type_complexity)]

mod analysis;
mod html;
mod plots;

pub use analysis::build;
pub use html::html;

use crate::calibrate::Calibration;
use crate::data::{Prediction, RigData};
use crate::error::CalibError;
use serde::Serialize;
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
