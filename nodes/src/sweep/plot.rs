//! A metric against a swept parameter, as small multiples: x is the first dimension
//! whose values are all numbers, one panel per fraction (each with its own y range, since
//! a fraction's metric moves by per cent while fractions lie far apart), one series per
//! combination of the other dimensions' values with its own colour and marker, the same
//! in every panel. The relative view draws each value as its change, in %, from the
//! value at the reference point of the same fraction.

use super::labels::metric_label;
use super::results::{SweepResults, value_of, value_text};
use dragflow_plot::multiples::{Multiples, Panel, small_multiples, wants_log_x};

/// The x dimension (the first numeric one) of a sweep, if any.
pub fn x_dimension(r: &SweepResults<'_>) -> Option<usize> {
    (0..r.dims.len()).find(|&d| r.points.iter().all(|p| p.values[d].is_number()))
}

/// The series (combinations of the other dimensions' values, in the order points first
/// show them), each with the points that belong to it.
fn series(r: &SweepResults<'_>, x: usize) -> Vec<(String, Vec<usize>)> {
    let mut out: Vec<(String, Vec<usize>)> = Vec::new();
    for p in 0..r.points.len() {
        let name = r
            .dims
            .iter()
            .zip(&r.points[p].values)
            .enumerate()
            .filter(|(d, _)| *d != x)
            .map(|(_, (dim, v))| format!("{} = {}", dim.name, value_text(v)))
            .collect::<Vec<_>>()
            .join(", ");
        match out.iter_mut().find(|(n, _)| *n == name) {
            Some((_, members)) => members.push(p),
            None => out.push((name, vec![p])),
        }
    }
    out
}

/// The panels of metric `m`: per fraction, per series, (x, y) in x order; `relative`
/// gives y as the change in % from the reference point's value.
fn panels_of(
    r: &SweepResults<'_>,
    m: usize,
    x: usize,
    relative: bool,
) -> (Vec<String>, Vec<Panel>) {
    let series = series(r, x);
    let names = series.iter().map(|(n, _)| n.clone()).collect();
    let mut out = Vec::new();
    for fraction in r.fractions(m) {
        let base = value_of(&r.points[r.reference], m, &fraction);
        let lines = series
            .iter()
            .map(|(_, members)| {
                let mut pts: Vec<(f64, f64)> = members
                    .iter()
                    .filter_map(|&p| {
                        let xv = r.points[p].values[x].as_f64()?;
                        let v = value_of(&r.points[p], m, &fraction)?;
                        let y = if relative {
                            let b = base.filter(|b| *b != 0.0)?;
                            100.0 * (v / b - 1.0)
                        } else {
                            v
                        };
                        Some((xv, y))
                    })
                    .collect();
                pts.sort_by(|a, b| a.0.total_cmp(&b.0));
                pts
            })
            .collect();
        out.push(Panel {
            name: fraction.unwrap_or_else(|| "all".into()),
            lines,
        });
    }
    (names, out)
}

/// The SVG of metric `m` against the first numeric dimension (`relative`: its change from
/// the reference point), or `None` when no swept dimension is numeric.
pub fn metric_plot(r: &SweepResults<'_>, m: usize, relative: bool) -> Option<String> {
    let x = x_dimension(r)?;
    let (names, panels) = panels_of(r, m, x, relative);
    let label = metric_label(&r.metrics[m]);
    let (title, ylabel) = if relative {
        (
            format!(
                "{} against {}: change from {}",
                r.metrics[m].name,
                r.dims[x].name,
                r.reference_label()
            ),
            format!("change of the {label} (%)"),
        )
    } else {
        (
            format!("{} against {}", r.metrics[m].name, r.dims[x].name),
            label,
        )
    };
    let xs: Vec<f64> = r
        .points
        .iter()
        .filter_map(|p| p.values[x].as_f64())
        .collect();
    let log_x = wants_log_x(&xs);
    let xlabel = if log_x {
        format!("{} (log scale)", r.dims[x].label)
    } else {
        r.dims[x].label.clone()
    };
    Some(small_multiples(&Multiples {
        title: &title,
        xlabel: &xlabel,
        ylabel: &ylabel,
        series: &names,
        panels: &panels,
        zero_line: relative,
        log_x,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sweep::metric::Metric;
    use crate::sweep::results::Dimension;
    use crate::sweep::table::PointRow;
    use serde_json::json;

    #[test]
    fn a_panel_per_fraction_and_a_series_per_value_of_the_other_dimension() {
        let dims = vec![
            Dimension {
                name: "v.mode".into(),
                label: "mode".into(),
                resolution: None,
            },
            Dimension {
                name: "track.threshold".into(),
                label: "threshold (DN)".into(),
                resolution: None,
            },
        ];
        let metrics = vec![Metric::parse("d.cd_mean").unwrap()];
        let point = |views: &str, t: i64, a: f64, b: f64| PointRow {
            values: vec![json!(views), json!(t)],
            status: "ok".into(),
            metrics: vec![Some(
                [(Some("a".to_string()), a), (Some("b".to_string()), b)].into(),
            )],
        };
        let points = vec![
            point("low", 50, 1.0, 2.0),
            point("low", 30, 3.0, 4.0),
            point("high", 30, 5.0, 6.0),
        ];
        let r = SweepResults {
            dims: &dims,
            metrics: &metrics,
            points: &points,
            reference: 1,
        };
        assert_eq!(x_dimension(&r), Some(1));
        let (names, panels) = panels_of(&r, 0, 1, false);
        assert_eq!(names, ["v.mode = low", "v.mode = high"]);
        assert_eq!(
            panels.iter().map(|p| p.name.as_str()).collect::<Vec<_>>(),
            ["a", "b"]
        );
        assert_eq!(panels[0].lines[0], vec![(30.0, 3.0), (50.0, 1.0)]);
        assert_eq!(panels[1].lines[1], vec![(30.0, 6.0)]);
        // Relative to the reference point (low, 30): fraction a 3.0, b 4.0.
        let (_, rel) = panels_of(&r, 0, 1, true);
        assert_eq!(
            rel[0].lines[0],
            vec![(30.0, 0.0), (50.0, 100.0 * (1.0 / 3.0 - 1.0))]
        );
        assert_eq!(rel[1].lines[1], vec![(30.0, 50.0)]);
        let svg = metric_plot(&r, 0, false).unwrap();
        assert!(svg.starts_with("<svg"));
        // Lines where a series has two points, a marker for every point.
        assert_eq!(svg.matches("<polyline").count(), 2);
        assert_eq!(svg.matches(r#"data-panel=""#).count(), 2);
    }
}
