//! The study's output page: plain-text tables, and the self-contained HTML page with its SVG
//! bar charts and histograms (`evdp study ... --out DIR`).

use super::Case;
use crate::{CliResult, Failure};
use serde_json::Value;
use std::fmt::Write as _;
use twin::params::Config;
use twin::study::{self, CaseMetrics, Perturbation, METRICS};

// ---------------------------------------------------------------------- formatting

pub(super) fn fmt_plain(v: f64) -> String {
    let s = format!("{v}");
    if s.len() > 10 {
        format!("{v:.4e}")
    } else {
        s
    }
}

/// Engineering-unit value: fixed decimals, or 3 significant digits in e-notation when tiny/huge.
fn fmt_eng(v: Option<f64>, d: &study::MetricDef) -> String {
    match v {
        None => "n/a".into(),
        Some(x) if !x.is_finite() => "n/a".into(),
        Some(x) => {
            let y = x * d.scale;
            if y != 0.0 && (y.abs() < 0.5 * 10f64.powi(-(d.decimals as i32)) || y.abs() >= 1e7) {
                format!("{y:.3e}")
            } else {
                format!("{:.*}", d.decimals, y)
            }
        }
    }
}

fn row_label(d: &study::MetricDef) -> String {
    format!("{} [{}]", d.label, d.unit)
}

pub(super) fn case_table(
    meta: &Value,
    cases: &[Case],
    headers: &[String],
    metrics: &[Option<&CaseMetrics>],
    failed: &[(usize, &String)],
) -> String {
    let mut t = String::new();
    let _ = writeln!(t, "{}", title(meta));
    for (i, c) in cases.iter().enumerate() {
        let _ = writeln!(t, "  [{}] {}", headers[i], c.label);
    }
    if let Some(l) = meta["legend"].as_array() {
        let _ = writeln!(
            t,
            "  {}",
            l.iter()
                .filter_map(|v| v.as_str())
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    for (i, e) in failed {
        let _ = writeln!(t, "  case [{}] FAILED: {e}", headers[*i]);
    }
    let lw = METRICS
        .iter()
        .map(|d| row_label(d).len())
        .max()
        .unwrap_or(20);
    let cw = headers.iter().map(|h| h.len()).max().unwrap_or(4).max(10);
    let _ = write!(t, "{:<lw$}", "metric [unit]");
    for h in headers {
        let _ = write!(t, "  {h:>cw$}");
    }
    let _ = writeln!(t);
    for d in METRICS.iter() {
        let _ = write!(t, "{:<lw$}", row_label(d));
        for m in metrics {
            let _ = write!(t, "  {:>cw$}", fmt_eng(m.and_then(|m| m.get(d.key)), d));
        }
        let _ = writeln!(t);
    }
    t
}

pub(super) fn stats_table(
    meta: &Value,
    cases: &[Case],
    metrics: &[Option<&CaseMetrics>],
    agg: &std::collections::BTreeMap<String, (Option<study::Stats>, Option<study::Deviation>)>,
) -> String {
    let mut t = String::new();
    let _ = writeln!(t, "{}", title(meta));
    if let Some(l) = meta["legend"].as_array() {
        let _ = writeln!(
            t,
            "  {}",
            l.iter()
                .filter_map(|v| v.as_str())
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    let n_ok = metrics.iter().skip(1).filter(|m| m.is_some()).count();
    let _ = writeln!(
        t,
        "  {} samples ({} ran), statistics over the samples; `nominal` = unperturbed plant",
        cases.len() - 1,
        n_ok
    );
    let lw = METRICS
        .iter()
        .map(|d| row_label(d).len())
        .max()
        .unwrap_or(20);
    let cols = [
        "nominal", "min", "p5", "p50", "p95", "max", "mean", "std", "max|dev|",
    ];
    let _ = write!(t, "{:<lw$}", "metric [unit]");
    for c in cols {
        let _ = write!(t, "  {c:>10}");
    }
    let _ = writeln!(t);
    for d in METRICS.iter() {
        let _ = write!(t, "{:<lw$}", row_label(d));
        let nominal = metrics
            .first()
            .copied()
            .flatten()
            .and_then(|m| m.get(d.key));
        let _ = write!(t, "  {:>10}", fmt_eng(nominal, d));
        let (st, dev) = &agg[d.key];
        match st {
            Some(s) => {
                for v in [s.min, s.p5, s.p50, s.p95, s.max, s.mean, s.std] {
                    let _ = write!(t, "  {:>10}", fmt_eng(Some(v), d));
                }
            }
            None => {
                for _ in 0..7 {
                    let _ = write!(t, "  {:>10}", "n/a");
                }
            }
        }
        let rel = dev.map(|d| d.max_abs_rel).filter(|x| x.is_finite());
        let _ = write!(
            t,
            "  {:>10}",
            rel.map_or("n/a".into(), |r| format!("{:.2} %", 100.0 * r))
        );
        let _ = writeln!(t);
    }
    t
}

fn title(meta: &Value) -> String {
    match meta["study"].as_str() {
        Some("sensitivity") => format!(
            "Sensitivity study (seed Table 4): --param {} (engineering units in brackets)",
            meta["param"].as_str().unwrap_or("")
        ),
        _ => format!(
            "Uncertainty study (seed Table 5): {} of {} at spread {} (controller tuned to the nominal; engineering units in brackets)",
            if meta["mode"] == "monte_carlo" { "Monte Carlo" } else { "corners" },
            meta["params"].as_array().map(|a| a.iter().filter_map(|v| v.as_str()).collect::<Vec<_>>().join(", ")).unwrap_or_default(),
            meta["spread"]
        ),
    }
}

// ---------------------------------------------------------------------- HTML and SVG

fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

type PlotResult = Result<String, Box<dyn std::error::Error>>;

/// Bar chart of one metric per case (engineering units). The axis is zoomed (bars start at
/// the axis floor) when every value has the same sign and they differ by less than 20 %.
fn bar_svg(title: &str, unit: &str, headers: &[String], values: &[Option<f64>]) -> PlotResult {
    use plotters::prelude::*;
    use plotters::style::text_anchor::{HPos, Pos, VPos};
    let fin: Vec<f64> = values
        .iter()
        .flatten()
        .copied()
        .filter(|v| v.is_finite())
        .collect();
    let (vmin, vmax) = fin
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
            (a.min(v), b.max(v))
        });
    let same_sign = vmin > 0.0 || vmax < 0.0;
    let rel = (vmax - vmin) / vmax.abs().max(vmin.abs()).max(1e-300);
    let zoom = same_sign && rel > 1e-4 && rel < 0.2;
    let equal = fin.len() > 1 && rel <= 1e-4;
    let (mut lo, mut hi) = if zoom {
        (vmin, vmax)
    } else {
        (vmin.min(0.0), vmax.max(0.0))
    };
    let span = if hi > lo {
        hi - lo
    } else {
        lo.abs().max(1e-12) * 0.05
    };
    if zoom || lo < 0.0 {
        lo -= 0.15 * span;
    }
    hi += 0.15 * span;
    if zoom && vmin > 0.0 && lo < 0.0 {
        lo = 0.0;
    }
    let floor = if zoom { lo } else { 0.0 };
    let n = headers.len().max(1);
    let mut s = String::new();
    {
        let w = (120 + 60 * n as u32).clamp(380, 900);
        let root = SVGBackend::with_string(&mut s, (w, 300)).into_drawing_area();
        root.fill(&WHITE)?;
        let cap = if zoom {
            format!("{title} (axis zoomed)")
        } else if equal {
            format!("{title} (equal within 0.01 %)")
        } else {
            title.to_string()
        };
        let mut chart = ChartBuilder::on(&root)
            .caption(cap, ("sans-serif", 15))
            .margin(8)
            .x_label_area_size(34)
            .y_label_area_size(70)
            .build_cartesian_2d((0usize..n - 1).into_segmented(), lo..hi)?;
        chart
            .configure_mesh()
            .disable_x_mesh()
            .y_desc(unit)
            .x_desc("case")
            .x_labels(n + 1)
            .x_label_formatter(&|x| match x {
                SegmentValue::CenterOf(i) => headers.get(*i).cloned().unwrap_or_default(),
                _ => String::new(),
            })
            .y_label_formatter(&|y| short_num(*y))
            .draw()?;
        chart.draw_series(values.iter().enumerate().filter_map(|(i, v)| {
            v.filter(|v| v.is_finite()).map(|v| {
                let mut r = Rectangle::new(
                    [
                        (SegmentValue::Exact(i), floor),
                        (SegmentValue::Exact(i + 1), v),
                    ],
                    RGBColor(52, 101, 164).mix(0.75).filled(),
                );
                r.set_margin(0, 0, 6, 6);
                r
            })
        }))?;
        chart.draw_series(values.iter().enumerate().filter_map(|(i, v)| {
            v.filter(|v| v.is_finite()).map(|v| {
                let style = TextStyle::from(("sans-serif", 11).into_font())
                    .color(&BLACK)
                    .pos(Pos::new(
                        HPos::Center,
                        if v >= floor { VPos::Bottom } else { VPos::Top },
                    ));
                Text::new(short_num(v), (SegmentValue::CenterOf(i), v), style)
            })
        }))?;
        root.present()?;
    }
    Ok(s)
}

/// Histogram of Monte Carlo values with the nominal (red) and p5/p95 (grey) marked.
fn hist_svg(
    title: &str,
    unit: &str,
    values: &[f64],
    nominal: Option<f64>,
    p5: f64,
    p95: f64,
) -> PlotResult {
    use plotters::prelude::*;
    let (vmin, vmax) = values
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
            (a.min(v), b.max(v))
        });
    let nb = ((values.len() as f64).sqrt().round() as usize).clamp(5, 20);
    let span = if vmax > vmin {
        vmax - vmin
    } else {
        vmin.abs().max(1e-12) * 0.01
    };
    let (b0, bw) = (vmin - 0.02 * span, 1.04 * span / nb as f64);
    let mut counts = vec![0u32; nb];
    for &v in values {
        let k = (((v - b0) / bw).floor() as isize).clamp(0, nb as isize - 1) as usize;
        counts[k] += 1;
    }
    let cmax = counts.iter().copied().max().unwrap_or(1).max(1) as f64;
    let mut xlo = b0;
    let mut xhi = b0 + bw * nb as f64;
    if let Some(n) = nominal.filter(|n| n.is_finite()) {
        xlo = xlo.min(n - 0.02 * span);
        xhi = xhi.max(n + 0.02 * span);
    }
    let mut s = String::new();
    {
        let root = SVGBackend::with_string(&mut s, (420, 280)).into_drawing_area();
        root.fill(&WHITE)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 15))
            .margin(8)
            .x_label_area_size(36)
            .y_label_area_size(44)
            .build_cartesian_2d(xlo..xhi, 0.0..cmax * 1.15)?;
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_desc(unit)
            .y_desc("samples")
            .x_labels(5)
            .x_label_formatter(&|x| short_num(*x))
            .y_label_formatter(&|y| format!("{y:.0}"))
            .draw()?;
        chart.draw_series(counts.iter().enumerate().map(|(k, &c)| {
            let x0 = b0 + bw * k as f64;
            Rectangle::new(
                [(x0, 0.0), (x0 + bw, c as f64)],
                RGBColor(52, 101, 164).mix(0.7).filled(),
            )
        }))?;
        for (x, col) in [
            (p5, RGBColor(120, 120, 120)),
            (p95, RGBColor(120, 120, 120)),
        ] {
            chart.draw_series(LineSeries::new(
                vec![(x, 0.0), (x, cmax * 1.1)],
                col.stroke_width(1),
            ))?;
        }
        if let Some(n) = nominal.filter(|n| n.is_finite()) {
            chart.draw_series(LineSeries::new(
                vec![(n, 0.0), (n, cmax * 1.1)],
                RED.stroke_width(2),
            ))?;
        }
        root.present()?;
    }
    Ok(s)
}

fn short_num(v: f64) -> String {
    let a = v.abs();
    if v == 0.0 {
        "0".into()
    } else if !(1e-3..1e5).contains(&a) {
        format!("{v:.2e}")
    } else if a >= 100.0 {
        format!("{v:.0}")
    } else if a >= 10.0 {
        format!("{v:.1}")
    } else if a >= 1.0 {
        format!("{v:.2}")
    } else {
        format!("{v:.4}")
    }
}

#[allow(clippy::too_many_arguments)]
pub(super) fn html_page(
    meta: &Value,
    cfg: &Config,
    cases: &[Case],
    headers: &[String],
    metrics: &[Option<&CaseMetrics>],
    agg: &std::collections::BTreeMap<String, (Option<study::Stats>, Option<study::Deviation>)>,
    notes: &[String],
    table: &str,
    is_mc: bool,
    unc: Option<&(Vec<String>, Vec<Perturbation>)>,
) -> CliResult<String> {
    let plot_err =
        |e: Box<dyn std::error::Error>| Failure::from(anyhow::anyhow!("drawing a plot: {e}"));
    let mut h = String::new();
    let t = title(meta);
    let _ = write!(
        h,
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>{}</title>\n<style>body{{font-family:sans-serif;margin:1.5em;max-width:1400px}} .grid{{display:flex;flex-wrap:wrap;gap:10px}} .grid>div{{border:1px solid #ddd}} pre{{background:#f6f6f6;padding:8px;overflow-x:auto;font-size:12px}} li{{margin:3px 0}}</style></head><body>\n",
        esc(&t)
    );
    let _ = writeln!(h, "<h1>{}</h1>", esc(&t));
    let _ = writeln!(h, "<p>evdp-twin, parameter set <b>{}</b> ({}). Generated by <code>evdp study</code>; SI values in <code>summary.json</code>.</p>", esc(&cfg.name), esc(&cfg.origin));
    let _ = writeln!(h, "<h2>Method</h2><ul>");
    for n in notes {
        let _ = writeln!(h, "<li>{}</li>", esc(n));
    }
    let _ = writeln!(h, "</ul>");
    let _ = writeln!(h, "<h2>Results</h2><pre>{}</pre>", esc(table));
    let _ = writeln!(h, "<h2>Plots</h2><div class=\"grid\">");
    if is_mc {
        if let Some((names, perts)) = unc {
            for (j, n) in names.iter().enumerate() {
                let f: Vec<f64> = perts.iter().skip(1).map(|p| p.factors[j]).collect();
                let st = study::stats(&f);
                if let Some(st) = st {
                    let svg = hist_svg(
                        &format!("sampled factor P{} = {n}", j + 1),
                        "factor [-]",
                        &f,
                        Some(1.0),
                        st.p5,
                        st.p95,
                    )
                    .map_err(plot_err)?;
                    let _ = writeln!(h, "<div>{svg}</div>");
                }
            }
        }
        for d in METRICS.iter() {
            let vals: Vec<f64> = metrics
                .iter()
                .skip(1)
                .filter_map(|m| m.and_then(|m| m.get(d.key)))
                .filter(|v| v.is_finite())
                .map(|v| v * d.scale)
                .collect();
            let Some((Some(st), _)) = agg.get(d.key) else {
                continue;
            };
            if vals.is_empty() || st.max == st.min {
                continue;
            }
            let nominal = metrics
                .first()
                .copied()
                .flatten()
                .and_then(|m| m.get(d.key))
                .map(|v| v * d.scale);
            let svg = hist_svg(
                &format!("{} ({} samples)", d.label, vals.len()),
                &format!("{} [{}]", d.label, d.unit),
                &vals,
                nominal,
                st.p5 * d.scale,
                st.p95 * d.scale,
            )
            .map_err(plot_err)?;
            let _ = writeln!(h, "<div>{svg}</div>");
        }
        let _ = writeln!(h, "</div><p>Red line: nominal plant; grey lines: p5 and p95. Metrics that do not vary across samples are not plotted.</p>");
    } else {
        for d in METRICS.iter() {
            let vals: Vec<Option<f64>> = metrics
                .iter()
                .map(|m| m.and_then(|m| m.get(d.key)).map(|v| v * d.scale))
                .collect();
            if !vals.iter().any(|v| v.is_some_and(|x| x.is_finite())) {
                continue;
            }
            let svg = bar_svg(
                d.label,
                &format!("{} [{}]", d.label, d.unit),
                headers,
                &vals,
            )
            .map_err(plot_err)?;
            let _ = writeln!(h, "<div>{svg}</div>");
        }
        let _ = writeln!(h, "</div>");
    }
    let _ = writeln!(h, "<h2>Cases</h2><ol start=\"0\">");
    for (c, hd) in cases.iter().zip(headers) {
        let _ = writeln!(h, "<li><b>[{}]</b> {}</li>", esc(hd), esc(&c.label));
    }
    let _ = writeln!(h, "</ol></body></html>");
    Ok(h)
}
