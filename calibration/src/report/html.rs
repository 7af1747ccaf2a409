//! The self-contained HTML page of the report.

use super::plots::{chart, flow_plots, frf_plots, lpm, Kind, Legend, Series, GENERATED, REFITTED};
use super::ReportSummary;
use crate::calibrate::Calibration;
use crate::error::CalibError;
use std::fmt::Write as _;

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
