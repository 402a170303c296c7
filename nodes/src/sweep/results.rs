//! A finished sweep as its readers see it (the plots, the sensitivity summary, the page):
//! the swept parameters with their words and units, the metrics, each point's values,
//! and the reference point that relative figures refer to.

use std::collections::BTreeSet;

use dragflow_engine::Finer;
use serde_json::Value;

use super::metric::Metric;
use super::table::PointRow;

pub use dragflow_engine::sweep::value_text;

/// A swept parameter as the plots and the summary describe it.
#[derive(Clone, Debug)]
pub struct Dimension {
    /// `NODE.PARAM`: its column in the table.
    pub name: String,
    /// Axis title: in words, with its unit.
    pub label: String,
    /// For a resolution-like parameter, which of its values are finer.
    pub resolution: Option<Finer>,
}

/// A sweep's outcome.
pub struct SweepResults<'a> {
    /// Swept parameters, in the table's order.
    pub dims: &'a [Dimension],
    /// Metrics, in the table's order.
    pub metrics: &'a [Metric],
    /// Every point with its values.
    pub points: &'a [PointRow],
    /// The point that relative changes refer to.
    pub reference: usize,
}

/// Whether two swept values are the same (numbers compare as numbers: `40` is `40.0`).
pub fn same_value(a: &Value, b: &Value) -> bool {
    match (a.as_f64(), b.as_f64()) {
        (Some(x), Some(y)) => x == y,
        _ => a == b,
    }
}

/// The first point (given by its swept values) whose value of each dimension equals
/// `wanted`'s where that is given, or `None` when no point does.
pub fn find_point(points: &[Vec<Value>], wanted: &[Option<Value>]) -> Option<usize> {
    points.iter().position(|values| {
        values
            .iter()
            .zip(wanted)
            .all(|(v, w)| w.as_ref().is_none_or(|w| same_value(v, w)))
    })
}

/// Metric `m`'s value at `point` for `fraction`, if finite. A value without a fraction
/// holds for every fraction of the point (a track's valid frames, say).
pub fn value_of(point: &PointRow, m: usize, fraction: &Option<String>) -> Option<f64> {
    let values = point.metrics.get(m)?.as_ref()?;
    values
        .get(fraction)
        .or_else(|| values.get(&None))
        .copied()
        .filter(|v| v.is_finite())
}

impl SweepResults<'_> {
    /// The fractions metric `m` has values for, sorted; `[None]` where it has none.
    pub fn fractions(&self, m: usize) -> Vec<Option<String>> {
        let set: BTreeSet<Option<String>> = self
            .points
            .iter()
            .filter_map(|p| p.metrics.get(m)?.as_ref())
            .flat_map(|v| v.keys().filter(|k| k.is_some()).cloned())
            .collect();
        if set.is_empty() {
            vec![None]
        } else {
            set.into_iter().collect()
        }
    }

    /// `NAME=VALUE, …` of point `p`'s values of the dimensions for which `keep` holds.
    pub fn describe(&self, p: usize, keep: impl Fn(usize) -> bool) -> String {
        self.dims
            .iter()
            .zip(&self.points[p].values)
            .enumerate()
            .filter(|(d, _)| keep(*d))
            .map(|(_, (dim, v))| format!("{}={}", dim.name, value_text(v)))
            .collect::<Vec<_>>()
            .join(", ")
    }

    /// The reference point's `NAME=VALUE, …`.
    pub fn reference_label(&self) -> String {
        self.describe(self.reference, |_| true)
    }

    /// The points in groups that agree on every dimension but `d`, each group in sweep
    /// order; groups in the order of their first point.
    pub fn groups_varying(&self, d: usize) -> Vec<Vec<usize>> {
        let mut keys: Vec<String> = Vec::new();
        let mut groups: Vec<Vec<usize>> = Vec::new();
        for p in 0..self.points.len() {
            let key = self.describe(p, |e| e != d);
            match keys.iter().position(|k| *k == key) {
                Some(g) => groups[g].push(p),
                None => {
                    keys.push(key);
                    groups.push(vec![p]);
                }
            }
        }
        groups
    }
}
