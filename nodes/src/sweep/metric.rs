//! One sweep metric: `NODE.COLUMN`, `NODE.TABLE.COLUMN` or either with `:AGGREGATE`
//! (`coeffs.cd:mean`, `track.valid:sum`), and how it is read from a node's tables.
//!
//! A node's outputs may hold several tables (a distributions artifact has rows,
//! particles, fractions and histograms); `NODE.COLUMN` takes the one table that has the
//! column, and where several have it, the one with a row per fraction. A fanned-out
//! node's instances are stacked first. The value per fraction (rows grouped by a
//! `fraction` column where the table has one) is the row's value when there is one row,
//! else the aggregate, by default the mean.

use std::collections::BTreeMap;

use polars::prelude::{DataFrame, DataType};

/// How a metric folds several rows into one value.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Aggregate {
    /// The value of a single row, else the mean.
    Auto,
    /// Mean of the non-null values.
    Mean,
    /// Sum (a boolean column counts its true rows).
    Sum,
    /// Smallest value.
    Min,
    /// Largest value.
    Max,
    /// Number of non-null values.
    Count,
}

impl Aggregate {
    fn parse(s: &str) -> Option<Aggregate> {
        Some(match s {
            "mean" => Aggregate::Mean,
            "sum" => Aggregate::Sum,
            "min" => Aggregate::Min,
            "max" => Aggregate::Max,
            "count" => Aggregate::Count,
            _ => return None,
        })
    }

    fn apply(self, values: &[f64]) -> f64 {
        let present: Vec<f64> = values.iter().copied().filter(|v| !v.is_nan()).collect();
        let n = present.len() as f64;
        match self {
            Aggregate::Auto if values.len() == 1 => values[0],
            Aggregate::Auto | Aggregate::Mean if present.is_empty() => f64::NAN,
            Aggregate::Auto | Aggregate::Mean => present.iter().sum::<f64>() / n,
            Aggregate::Sum => present.iter().sum(),
            Aggregate::Min => present.iter().copied().fold(f64::NAN, f64::min),
            Aggregate::Max => present.iter().copied().fold(f64::NAN, f64::max),
            Aggregate::Count => n,
        }
    }
}

/// A parsed metric name.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Metric {
    /// As written; the name of its column in the sweep table.
    pub name: String,
    /// The node whose outputs hold the table.
    pub node: String,
    /// The table (a Parquet file's stem, or the output port), if named.
    pub table: Option<String>,
    /// The column.
    pub column: String,
    /// How rows are folded.
    pub aggregate: Aggregate,
}

impl Metric {
    /// Parses `NODE.COLUMN`, `NODE.TABLE.COLUMN`, each optionally `:mean|sum|min|max|count`.
    pub fn parse(text: &str) -> Result<Metric, String> {
        let (path, aggregate) = match text.rsplit_once(':') {
            Some((p, a)) => (
                p,
                Aggregate::parse(a).ok_or_else(|| {
                    format!("metric `{text}`: `{a}` is not mean, sum, min, max or count")
                })?,
            ),
            None => (text, Aggregate::Auto),
        };
        let parts: Vec<&str> = path.split('.').collect();
        let ok = |s: &&str| !s.is_empty();
        match parts.as_slice() {
            [node, column] if ok(node) && ok(column) => Ok(Metric {
                name: text.to_string(),
                node: node.to_string(),
                table: None,
                column: column.to_string(),
                aggregate,
            }),
            [node, table, column] if ok(node) && ok(table) && ok(column) => Ok(Metric {
                name: text.to_string(),
                node: node.to_string(),
                table: Some(table.to_string()),
                column: column.to_string(),
                aggregate,
            }),
            _ => Err(format!(
                "metric `{text}` is not NODE.COLUMN or NODE.TABLE.COLUMN (e.g. distributions.fractions.cd_mean)"
            )),
        }
    }
}

/// A table from a node's outputs: its name (file stem) and port, and its content.
#[derive(Clone)]
pub struct NamedTable {
    /// The Parquet file's path in the artifact without `.parquet` (`fractions`, `table`).
    pub name: String,
    /// The output port that holds it.
    pub port: String,
    /// The table.
    pub df: DataFrame,
}

/// A metric's values at one point: by fraction, or under `None` when the table has no
/// `fraction` column (the value then holds for every fraction of the point).
pub type MetricValues = BTreeMap<Option<String>, f64>;

fn has_column(df: &DataFrame, name: &str) -> bool {
    df.get_column_names().iter().any(|c| c.as_str() == name)
}

/// Whether `df` has a text `fraction` column with one row per fraction.
fn one_row_per_fraction(df: &DataFrame) -> bool {
    let Ok(c) = df.column("fraction") else {
        return false;
    };
    let Ok(ca) = c.str() else { return false };
    let mut seen = std::collections::BTreeSet::new();
    (0..ca.len()).all(|i| seen.insert(ca.get(i).map(str::to_string)))
}

fn column_f64(df: &DataFrame, name: &str) -> Result<Vec<f64>, String> {
    let c = df
        .column(name)
        .map_err(|e| e.to_string())?
        .cast(&DataType::Float64)
        .map_err(|e| format!("column `{name}` is not numeric: {e}"))?;
    let ca = c.f64().map_err(|e| e.to_string())?;
    Ok((0..ca.len())
        .map(|i| ca.get(i).unwrap_or(f64::NAN))
        .collect())
}

impl Metric {
    /// The metric's values from a node's tables (all its instances' tables, stacked by
    /// name). Errs naming what is there when the column or table is not found or is
    /// ambiguous.
    pub fn values(&self, tables: &[NamedTable]) -> Result<MetricValues, String> {
        let named = |t: &&NamedTable| {
            self.table
                .as_ref()
                .is_none_or(|n| &t.name == n || &t.port == n)
        };
        let candidates: Vec<&NamedTable> = tables
            .iter()
            .filter(named)
            .filter(|t| has_column(&t.df, &self.column))
            .collect();
        // Stacked instances repeat each table name: keep the first of each.
        let mut seen = std::collections::BTreeSet::new();
        let names: Vec<&str> = candidates
            .iter()
            .map(|t| t.name.as_str())
            .filter(|n| seen.insert(*n))
            .collect();
        let chosen = match names.as_slice() {
            [] => {
                let mut seen = std::collections::BTreeSet::new();
                let all: Vec<String> = tables
                    .iter()
                    .filter(named)
                    .filter(|t| seen.insert(t.name.as_str()))
                    .map(|t| format!("{} [{}]", t.name, column_list(&t.df)))
                    .collect();
                return Err(format!(
                    "metric `{}`: no table of `{}` has a column `{}`; tables: {}",
                    self.name,
                    self.node,
                    self.column,
                    if all.is_empty() {
                        "none".to_string()
                    } else {
                        all.join("; ")
                    }
                ));
            }
            [one] => one.to_string(),
            many => {
                let per_fraction: Vec<&str> = many
                    .iter()
                    .copied()
                    .filter(|n| {
                        candidates
                            .iter()
                            .filter(|t| t.name == *n)
                            .all(|t| one_row_per_fraction(&t.df))
                    })
                    .collect();
                match per_fraction.as_slice() {
                    [one] => one.to_string(),
                    _ => {
                        return Err(format!(
                            "metric `{}`: column `{}` is in several tables of `{}` ({}); name one, e.g. `{}.{}.{}`",
                            self.name,
                            self.column,
                            self.node,
                            many.join(", "),
                            self.node,
                            many[0],
                            self.column
                        ));
                    }
                }
            }
        };
        let mut groups: BTreeMap<Option<String>, Vec<f64>> = BTreeMap::new();
        for t in candidates.iter().filter(|t| t.name == chosen) {
            let values = column_f64(&t.df, &self.column)
                .map_err(|e| format!("metric `{}`: {e}", self.name))?;
            let fractions: Vec<Option<String>> =
                match t.df.column("fraction").ok().and_then(|c| c.str().ok()) {
                    Some(ca) => (0..ca.len())
                        .map(|i| Some(ca.get(i).unwrap_or_default().to_string()))
                        .collect(),
                    None => vec![None; values.len()],
                };
            for (f, v) in fractions.into_iter().zip(values) {
                groups.entry(f).or_default().push(v);
            }
        }
        Ok(groups
            .into_iter()
            .map(|(f, v)| (f, self.aggregate.apply(&v)))
            .collect())
    }
}

fn column_list(df: &DataFrame) -> String {
    df.get_column_names()
        .iter()
        .map(|c| c.to_string())
        .collect::<Vec<_>>()
        .join(", ")
}

#[cfg(test)]
mod tests {
    use super::*;
    use polars::prelude::Column;

    fn table(name: &str, cols: Vec<Column>) -> NamedTable {
        NamedTable {
            name: name.into(),
            port: "out".into(),
            df: DataFrame::new_infer_height(cols).unwrap(),
        }
    }

    #[test]
    fn names_parse_with_table_and_aggregate() {
        let m = Metric::parse("distributions.fractions.cd_mean").unwrap();
        assert_eq!(m.node, "distributions");
        assert_eq!(m.table.as_deref(), Some("fractions"));
        assert_eq!(m.column, "cd_mean");
        assert_eq!(m.aggregate, Aggregate::Auto);
        let m = Metric::parse("track.valid:sum").unwrap();
        assert_eq!((m.table, m.aggregate), (None, Aggregate::Sum));
        assert!(Metric::parse("track").is_err());
        assert!(Metric::parse("a.b.c.d").is_err());
        assert!(Metric::parse("track.valid:median").is_err());
        assert!(Metric::parse("track.").is_err());
    }

    #[test]
    fn rows_group_by_fraction_and_fold() {
        let t = table(
            "table",
            vec![
                Column::new("fraction".into(), ["a", "a", "b", "a"]),
                Column::new("cd".into(), [1.0, 2.0, 5.0, 6.0]),
                Column::new("valid".into(), [true, false, true, true]),
            ],
        );
        let mean = Metric::parse("n.cd")
            .unwrap()
            .values(std::slice::from_ref(&t))
            .unwrap();
        assert_eq!(mean[&Some("a".into())], 3.0);
        assert_eq!(mean[&Some("b".into())], 5.0);
        let valid = Metric::parse("n.valid:sum")
            .unwrap()
            .values(std::slice::from_ref(&t))
            .unwrap();
        assert_eq!(valid[&Some("a".into())], 2.0);
        let max = Metric::parse("n.cd:max")
            .unwrap()
            .values(std::slice::from_ref(&t))
            .unwrap();
        assert_eq!(max[&Some("a".into())], 6.0);
        let count = Metric::parse("n.cd:count").unwrap().values(&[t]).unwrap();
        assert_eq!(count[&Some("a".into())], 3.0);
    }

    #[test]
    fn instances_stack_and_a_table_without_fractions_gives_one_value() {
        let a = table("table", vec![Column::new("v".into(), [1.0, 3.0])]);
        let b = table("table", vec![Column::new("v".into(), [8.0])]);
        let v = Metric::parse("n.v").unwrap().values(&[a, b]).unwrap();
        assert_eq!(v.len(), 1);
        assert_eq!(v[&None], 4.0);
    }

    #[test]
    fn the_per_fraction_table_wins_and_ambiguity_is_explained() {
        let fractions = table(
            "fractions",
            vec![
                Column::new("fraction".into(), ["a", "b"]),
                Column::new("cd_mean".into(), [1.5, 2.5]),
            ],
        );
        let particles = table(
            "particles",
            vec![
                Column::new("fraction".into(), ["a", "a", "b"]),
                Column::new("cd_mean".into(), [1.0, 2.0, 2.5]),
            ],
        );
        // Two instances' tables stacked: the per-fraction table still wins.
        let (f2, p2) = (fractions.clone(), particles.clone());
        let v = Metric::parse("d.cd_mean")
            .unwrap()
            .values(&[fractions, particles, f2, p2])
            .unwrap();
        assert_eq!(v[&Some("a".into())], 1.5);
        let x = table("x", vec![Column::new("c".into(), [1.0])]);
        let y = table("y", vec![Column::new("c".into(), [2.0])]);
        let e = Metric::parse("d.c").unwrap().values(&[x, y]).unwrap_err();
        assert!(e.contains("name one, e.g. `d.x.c`"), "{e}");
        let z = table("z", vec![Column::new("c".into(), [2.0])]);
        let e = Metric::parse("d.missing")
            .unwrap()
            .values(&[z])
            .unwrap_err();
        assert!(
            e.contains("no table of `d` has a column `missing`; tables: z [c]"),
            "{e}"
        );
    }
}
