//! The report's SVG charts (plotters): flow against angle and pressure, Bode plots.

use super::{FlowPoint, FlowSummary, FrfReportPoint, FrfSummary};
use crate::error::CalibError;

#[derive(Clone, Copy, PartialEq)]
pub(super) enum Kind {
    Measured,
    Generated,
    Refitted,
}

pub(super) struct Series {
    pub(super) label: String,
    pub(super) kind: Kind,
    pub(super) color: (u8, u8, u8),
    pub(super) points: Vec<(f64, f64)>,
}

pub(super) const MEASURED: (u8, u8, u8) = (20, 20, 20);
pub(super) const GENERATED: (u8, u8, u8) = (214, 95, 0);
pub(super) const REFITTED: (u8, u8, u8) = (0, 90, 180);
const PALETTE: [(u8, u8, u8); 4] = [(0, 90, 180), (0, 150, 80), (170, 40, 140), (200, 120, 0)];

type PlotResult = Result<String, Box<dyn std::error::Error>>;

#[derive(Clone, Copy)]
pub(super) enum Legend {
    UpperLeft,
    UpperMiddle,
    MiddleRight,
    LowerLeft,
}

#[allow(clippy::too_many_arguments)]
pub(super) fn chart(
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

pub(super) fn lpm(q: f64) -> f64 {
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

pub(super) fn flow_plots(
    f: &FlowSummary,
    has_refit: bool,
) -> Result<Vec<(String, String)>, CalibError> {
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

pub(super) fn frf_plots(
    f: &FrfSummary,
    has_refit: bool,
) -> Result<Vec<(String, String)>, CalibError> {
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
