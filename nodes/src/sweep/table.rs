//! The sweep's table: one row per point and fraction, the swept values as columns (typed:
//! integers, numbers, booleans or text), the point's status, then one column per metric.

use std::collections::BTreeSet;

use polars::prelude::{Column, DataFrame};
use serde_json::Value;

use super::metric::MetricValues;

/// One point of a sweep, with its metric values.
pub struct PointRow {
    /// Swept values, in dimension order.
    pub values: Vec<Value>,
    /// `ok`, or `failed`/`skipped` with its first failing instance.
    pub status: String,
    /// Per metric (in the order of the table's metric columns): its values, or `None`
    /// where the point did not produce them.
    pub metrics: Vec<Option<MetricValues>>,
}

fn value_column(name: &str, values: Vec<&Value>) -> Column {
    let name = name.into();
    if values.iter().all(|v| v.is_i64()) {
        Column::new(name, values.iter().map(|v| v.as_i64()).collect::<Vec<_>>())
    } else if values.iter().all(|v| v.is_number()) {
        Column::new(name, values.iter().map(|v| v.as_f64()).collect::<Vec<_>>())
    } else if values.iter().all(|v| v.is_boolean()) {
        Column::new(name, values.iter().map(|v| v.as_bool()).collect::<Vec<_>>())
    } else {
        Column::new(
            name,
            values
                .iter()
                .map(|v| super::results::value_text(v))
                .collect::<Vec<_>>(),
        )
    }
}

/// The table across points. `dims` and `metrics` name the columns.
pub fn sweep_table(
    dims: &[String],
    metrics: &[String],
    points: &[PointRow],
) -> Result<DataFrame, String> {
    let mut point_col: Vec<i64> = Vec::new();
    let mut row_point: Vec<usize> = Vec::new();
    let mut fraction: Vec<Option<String>> = Vec::new();
    let mut metric_cols: Vec<Vec<Option<f64>>> = vec![Vec::new(); metrics.len()];
    for (pi, p) in points.iter().enumerate() {
        let fractions: BTreeSet<Option<String>> = p
            .metrics
            .iter()
            .flatten()
            .flat_map(|m| m.keys().filter(|k| k.is_some()).cloned())
            .collect();
        let fractions: Vec<Option<String>> = if fractions.is_empty() {
            vec![None]
        } else {
            fractions.into_iter().collect()
        };
        for f in fractions {
            point_col.push(pi as i64);
            row_point.push(pi);
            for (k, m) in p.metrics.iter().enumerate() {
                // A value without a fraction holds for every fraction of the point.
                let v = m
                    .as_ref()
                    .and_then(|m| m.get(&f).or_else(|| m.get(&None)))
                    .copied();
                metric_cols[k].push(v);
            }
            fraction.push(f);
        }
    }
    let mut cols = vec![Column::new("point".into(), point_col)];
    for (d, name) in dims.iter().enumerate() {
        let values: Vec<&Value> = row_point.iter().map(|&p| &points[p].values[d]).collect();
        cols.push(value_column(name, values));
    }
    cols.push(Column::new("fraction".into(), fraction));
    cols.push(Column::new(
        "status".into(),
        row_point
            .iter()
            .map(|&p| points[p].status.clone())
            .collect::<Vec<_>>(),
    ));
    for (name, values) in metrics.iter().zip(metric_cols) {
        cols.push(Column::new(name.as_str().into(), values));
    }
    DataFrame::new_infer_height(cols).map_err(|e| format!("sweep table: {e}"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn one_row_per_point_and_fraction_with_typed_sweep_columns() {
        let m = |pairs: &[(Option<&str>, f64)]| {
            Some(
                pairs
                    .iter()
                    .map(|(f, v)| (f.map(str::to_string), *v))
                    .collect::<MetricValues>(),
            )
        };
        let points = vec![
            PointRow {
                values: vec![json!(30), json!(0.5)],
                status: "ok".into(),
                metrics: vec![m(&[(Some("a"), 1.0), (Some("b"), 2.0)]), m(&[(None, 7.0)])],
            },
            PointRow {
                values: vec![json!(40), json!(1)],
                status: "failed: track".into(),
                metrics: vec![None, None],
            },
        ];
        let dims = ["track.threshold".to_string(), "x.y".to_string()];
        let metrics = ["d.cd".to_string(), "t.valid:sum".to_string()];
        let df = sweep_table(&dims, &metrics, &points).unwrap();
        assert_eq!(df.height(), 3);
        let th = df.column("track.threshold").unwrap().i64().unwrap();
        assert_eq!(th.get(2), Some(40));
        let y = df.column("x.y").unwrap().f64().unwrap();
        assert_eq!(y.get(2), Some(1.0));
        let cd = df.column("d.cd").unwrap().f64().unwrap();
        assert_eq!(
            (cd.get(0), cd.get(1), cd.get(2)),
            (Some(1.0), Some(2.0), None)
        );
        // The fraction-less metric is broadcast over the point's fractions.
        let v = df.column("t.valid:sum").unwrap().f64().unwrap();
        assert_eq!((v.get(0), v.get(1)), (Some(7.0), Some(7.0)));
        let f = df.column("fraction").unwrap().str().unwrap();
        assert_eq!((f.get(1), f.get(2)), (Some("b"), None));
    }
}
