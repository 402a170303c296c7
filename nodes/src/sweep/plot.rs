//! A metric against a swept parameter: x is the first dimension whose values are all
//! numbers, one line per fraction and combination of the other dimensions' values.

use std::collections::BTreeMap;

use serde_json::Value;

use super::table::PointRow;
use crate::plot::charts;

pub use dragflow_engine::sweep::value_text;

/// The line groups of metric `m` (its index in each point's metrics) against dimension
/// `x`: group name -> (x, value) in x order.
pub fn metric_lines(
    dims: &[String],
    x: usize,
    m: usize,
    points: &[PointRow],
) -> Vec<(String, Vec<(f64, f64)>)> {
    let mut groups: BTreeMap<String, Vec<(f64, f64)>> = BTreeMap::new();
    for p in points {
        let Some(Some(values)) = p.metrics.get(m) else {
            continue;
        };
        let Some(xv) = p.values.get(x).and_then(Value::as_f64) else {
            continue;
        };
        let others: Vec<String> = dims
            .iter()
            .zip(&p.values)
            .enumerate()
            .filter(|(d, _)| *d != x)
            .map(|(_, (name, v))| format!("{name}={}", value_text(v)))
            .collect();
        for (fraction, y) in values {
            let mut name: Vec<String> = fraction.iter().cloned().collect();
            name.extend(others.iter().cloned());
            let name = if name.is_empty() {
                "all".to_string()
            } else {
                name.join(", ")
            };
            groups.entry(name).or_default().push((xv, *y));
        }
    }
    let mut out: Vec<(String, Vec<(f64, f64)>)> = groups.into_iter().collect();
    for (_, pts) in &mut out {
        pts.sort_by(|a, b| a.0.total_cmp(&b.0));
    }
    out
}

/// The SVG of metric `m` against the first numeric dimension, or `None` when no swept
/// dimension is numeric.
pub fn metric_plot(dims: &[String], metric: &str, m: usize, points: &[PointRow]) -> Option<String> {
    let x = (0..dims.len()).find(|&d| points.iter().all(|p| p.values[d].is_number()))?;
    let groups = metric_lines(dims, x, m, points);
    Some(charts::lines(
        &format!("{metric} against {}", dims[x]),
        &dims[x],
        metric,
        &groups,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn lines_follow_the_first_numeric_dimension_per_fraction_and_other_values() {
        let point = |t: i64, views: &str, a: f64, b: f64| PointRow {
            values: vec![json!(views), json!(t)],
            status: "ok".into(),
            metrics: vec![Some(
                [(Some("a".to_string()), a), (Some("b".to_string()), b)].into(),
            )],
        };
        let points = vec![
            point(50, "low", 1.0, 2.0),
            point(30, "low", 3.0, 4.0),
            point(30, "high", 5.0, 6.0),
        ];
        let dims = ["v.mode".to_string(), "track.threshold".to_string()];
        let lines = metric_lines(&dims, 1, 0, &points);
        let names: Vec<&str> = lines.iter().map(|(n, _)| n.as_str()).collect();
        assert_eq!(
            names,
            [
                "a, v.mode=high",
                "a, v.mode=low",
                "b, v.mode=high",
                "b, v.mode=low"
            ]
        );
        assert_eq!(lines[1].1, vec![(30.0, 3.0), (50.0, 1.0)]);
        let svg = metric_plot(&dims, "d.cd", 0, &points).unwrap();
        assert!(svg.starts_with("<svg"));
        // Lines where a group has two points (the `low` ones), a dot for every point.
        assert_eq!(svg.matches("<polyline").count(), 2);
        assert_eq!(svg.matches("<circle").count(), 6);
    }
}
