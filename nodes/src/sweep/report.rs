//! The page of a sweep (`report.html` in the sweep's results folder): what was swept and
//! the reference point, the sensitivity summary, the plots (inside the page, so that it
//! can be sent as one file) and the whole table. The same style as the study's report.

use std::fmt::Write;

use super::results::{SweepResults, value_of, value_text};
use super::sensitivity::{Measure, SensitivityRow, pct2, sig4};
use crate::report::html::{STYLE, base64, esc, table};

/// A plot for the page: its caption and SVG.
pub struct PagePlot {
    /// What it shows.
    pub caption: String,
    /// The SVG document.
    pub svg: String,
}

/// The summary of one metric as a table: a row per fraction, a column per figure.
fn summary_table(metric: &str, rows: &[SensitivityRow]) -> String {
    let mine: Vec<&SensitivityRow> = rows.iter().filter(|s| s.metric == metric).collect();
    // Columns in the order the rows give them (range, then per parameter alone and finest).
    let mut columns: Vec<(Measure, Option<String>)> = Vec::new();
    for s in &mine {
        let c = (s.measure, s.parameter.clone());
        if !columns.contains(&c) {
            columns.push(c);
        }
    }
    let mut head: Vec<String> = vec!["fraction".into(), "at the reference point".into()];
    for (m, p) in &columns {
        let p = p.as_deref().unwrap_or("");
        head.push(match m {
            Measure::Range => "range across the sweep".into(),
            Measure::Alone => format!("{p} alone: largest change"),
            Measure::Finest => format!("{p}: change between its two finest values"),
        });
    }
    let mut fractions: Vec<&Option<String>> = Vec::new();
    for s in &mine {
        if !fractions.contains(&&s.fraction) {
            fractions.push(&s.fraction);
        }
    }
    let body: Vec<Vec<String>> = fractions
        .iter()
        .map(|f| {
            let of = |c: &(Measure, Option<String>)| {
                mine.iter()
                    .find(|s| &s.fraction == *f && s.measure == c.0 && s.parameter == c.1)
            };
            let reference = mine
                .iter()
                .find(|s| &s.fraction == *f)
                .map_or(f64::NAN, |s| s.reference);
            let mut cells = vec![
                (*f).clone().unwrap_or_else(|| "all".into()),
                sig4(reference),
            ];
            for c in &columns {
                cells.push(match of(c) {
                    None => "–".into(),
                    Some(s) => match s.measure {
                        Measure::Range => format!(
                            "{} … {} ({})",
                            sig4(s.low),
                            sig4(s.high),
                            pct2(s.change_pct)
                        ),
                        Measure::Alone => {
                            format!("{} ({}) at {}", sig4(s.change), pct2(s.change_pct), s.at)
                        }
                        Measure::Finest => format!(
                            "{} ({}), {}",
                            sig4(s.change),
                            pct2(s.change_pct),
                            if s.converged == Some(true) {
                                "converged"
                            } else {
                                "NOT converged"
                            }
                        ),
                    },
                });
            }
            cells
        })
        .collect();
    let head: Vec<&str> = head.iter().map(String::as_str).collect();
    table(&head, &body)
}

/// The whole table, one row per point and fraction, as the sweep's CSV has it.
fn points_table(r: &SweepResults<'_>) -> String {
    let mut head: Vec<String> = vec!["point".into()];
    head.extend(r.dims.iter().map(|d| d.name.clone()));
    head.push("fraction".into());
    head.push("status".into());
    head.extend(r.metrics.iter().map(|m| m.name.clone()));
    let mut fractions: Vec<Option<String>> = Vec::new();
    for m in 0..r.metrics.len() {
        for f in r.fractions(m) {
            if !fractions.contains(&f) {
                fractions.push(f);
            }
        }
    }
    fractions.sort();
    let mut body = Vec::new();
    for (p, point) in r.points.iter().enumerate() {
        for f in &fractions {
            let mut cells = vec![p.to_string()];
            cells.extend(point.values.iter().map(value_text));
            cells.push(f.clone().unwrap_or_default());
            cells.push(point.status.clone());
            for m in 0..r.metrics.len() {
                cells.push(value_of(point, m, f).map_or("–".into(), sig4));
            }
            body.push(cells);
        }
    }
    let head: Vec<&str> = head.iter().map(String::as_str).collect();
    table(&head, &body)
}

/// The page. `title` names the pipeline; `rtol` is the convergence tolerance used.
pub fn sweep_page(
    title: &str,
    r: &SweepResults<'_>,
    rows: &[SensitivityRow],
    rtol: f64,
    plots: &[PagePlot],
) -> String {
    let t = esc(title);
    let mut s = format!(
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n<title>{t}</title>\n<style>{STYLE}</style>\n</head>\n<body>\n<h1>{t}</h1>\n"
    );
    s.push_str("<h2>What was swept</h2>\n<ul>\n");
    for (d, dim) in r.dims.iter().enumerate() {
        let mut values: Vec<String> = Vec::new();
        for p in r.points {
            let v = value_text(&p.values[d]);
            if !values.contains(&v) {
                values.push(v);
            }
        }
        let resolution = match dim.resolution {
            Some(dragflow_engine::Finer::Larger) => " (resolution-like: larger is finer)",
            Some(dragflow_engine::Finer::Smaller) => " (resolution-like: smaller is finer)",
            None => "",
        };
        // The axis title starts with the name where it has words after it.
        let prefix = format!("{}: ", dim.name);
        let words = dim.label.strip_prefix(&prefix).unwrap_or(&dim.label);
        let _ = writeln!(
            s,
            "<li><code>{}</code>: {}{resolution}; values {}</li>",
            esc(&dim.name),
            esc(words),
            esc(&values.join(", "))
        );
    }
    let failed = r.points.iter().filter(|p| p.status != "ok").count();
    let _ = writeln!(
        s,
        "</ul>\n<p>{} points ({failed} failed). Relative figures refer to the reference point <code>{}</code>; convergence is checked against {}.</p>",
        r.points.len(),
        esc(&r.reference_label()),
        esc(&pct2(100.0 * rtol))
    );
    s.push_str("<h2>Sensitivity</h2>\n<p class=\"note\">Per fraction: the metric at the reference point; its range across the sweep (in % of the reference value); per swept parameter, the largest change it causes with the others held (where); for a resolution-like parameter, the change between its two finest values (in % of the finest).</p>\n");
    for m in r.metrics {
        let _ = writeln!(s, "<h3><code>{}</code></h3>", esc(&m.name));
        s.push_str(&summary_table(&m.name, rows));
    }
    s.push_str("<h2>Plots</h2>\n");
    for p in plots {
        let _ = writeln!(
            s,
            "<figure><img alt=\"{c}\" src=\"data:image/svg+xml;base64,{}\"><figcaption>{c}</figcaption></figure>",
            base64(p.svg.as_bytes()),
            c = esc(&p.caption)
        );
    }
    s.push_str("<h2>Every point</h2>\n");
    s.push_str(&points_table(r));
    s.push_str("</body>\n</html>\n");
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sweep::metric::Metric;
    use crate::sweep::results::Dimension;
    use crate::sweep::sensitivity::sensitivity;
    use crate::sweep::table::PointRow;
    use serde_json::json;

    #[test]
    fn the_page_holds_the_summary_the_plots_and_every_row() {
        let dims = vec![Dimension {
            name: "views.views".into(),
            label: "N".into(),
            resolution: Some(dragflow_engine::Finer::Larger),
        }];
        let metrics = vec![Metric::parse("d.cd_mean").unwrap()];
        let points: Vec<PointRow> = [(500, 1.02), (2000, 1.005), (10000, 1.0)]
            .iter()
            .map(|&(n, v)| PointRow {
                values: vec![json!(n)],
                status: "ok".into(),
                metrics: vec![Some(
                    [
                        (Some("foils".to_string()), v),
                        (Some("model <&>".to_string()), v / 2.0),
                    ]
                    .into(),
                )],
            })
            .collect();
        let r = SweepResults {
            dims: &dims,
            metrics: &metrics,
            points: &points,
            reference: 1,
        };
        let rows = sensitivity(&r, 0.01);
        let page = sweep_page(
            "sweep of s.toml",
            &r,
            &rows,
            0.01,
            &[PagePlot {
                caption: "d.cd_mean".into(),
                svg: "<svg/>".into(),
            }],
        );
        // The summary table and the table of points.
        assert_eq!(page.matches("<table>").count(), 2);
        // Six rows of points (three points, two fractions), two of the summary.
        assert_eq!(page.matches("<tr>").count(), 2 + 2 + 6);
        assert!(page.contains("model &lt;&amp;&gt;"));
        // 1.0 vs 1.005: 0.5 %, within 1 %.
        assert!(page.contains("(0.50 %), converged"), "{page}");
        assert!(page.contains("data:image/svg+xml;base64,PHN2Zy8+"));
        assert!(page.contains("reference point <code>views.views=2000</code>"));
    }
}
