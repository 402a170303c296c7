//! `coeffs.distributions`: the per-particle and per-fraction statistics of c_D, c_L, v_y
//! and Re (paper §3, §4.2–4.3, Figs. 12, 14–17), with the quartile outlier rule, written
//! as Polars group-by and aggregation expressions; bootstrap intervals of the means.

use polars::prelude::*;
use rand_core::{Rng, SeedableRng};
use rand_pcg::Pcg64Mcg;
use serde::Deserialize;
use serde_json::json;

use dragflow_engine::{KindSpec, NodeContext, NodeError, NodeKind, ParamSpec, ParamType, PortSpec};

use super::COEFFICIENTS;
use crate::table::{Columns, write_csv, write_table};

/// Artifact type of the distributions (rows, particles, fractions, histograms).
pub const DISTRIBUTIONS: &str = "Distributions";

/// The statistics' metrics: column names in the coefficient tables.
pub const METRICS: [&str; 4] = ["cd", "cl", "vy_mps", "re"];

/// The `coeffs.distributions` kind.
pub struct Distributions {
    spec: KindSpec,
}

#[derive(Deserialize)]
struct Params {
    outliers: String,
    iqr_factor: f64,
    outlier_scope: String,
    cd_bins: Vec<f64>,
    cl_bins: Vec<f64>,
    bootstrap: usize,
    confidence: f64,
    seed: u64,
}

impl Distributions {
    /// The kind with its spec.
    pub fn new() -> Distributions {
        let edges = |lo: f64, hi: f64, n: usize| -> serde_json::Value {
            json!(
                (0..=n)
                    .map(|k| lo + (hi - lo) * k as f64 / n as f64)
                    .collect::<Vec<f64>>()
            )
        };
        Distributions {
            spec: KindSpec {
                name: "coeffs.distributions".into(),
                version: 1,
                summary: "Per-particle and per-fraction distributions of c_D, c_L, v_y and Re".into(),
                doc: "Paper §3 and Figs. 12, 14–17 (docs/coefficients.md). The valid rows of every connected \
                      coefficient table, labelled by its `particle` and `fraction` columns (else the fan-out \
                      item, else `input N`; fraction `all`). Outliers by the quartile rule (outliers = \"iqr\"): \
                      a row is an outlier when c_D or c_L lies outside [Q1 − k·IQR, Q3 + k·IQR] of its \
                      outlier_scope (fraction or particle), k = iqr_factor; the rows stay in rows.parquet with \
                      `outlier` set. Per particle (particles.parquet) and per fraction (fractions.parquet), over \
                      the rows kept: n, n_outliers, and for cd, cl, vy_mps, re: mean, std, min, q1, median, q3, \
                      max, and the mean's bootstrap interval (`bootstrap` resamples, seeded, at `confidence`). \
                      histograms.parquet: counts and densities of c_D and c_L per fraction on cd_bins and \
                      cl_bins (Fig. 17). Every table also as CSV."
                    .into(),
                inputs: vec![PortSpec::new("coefficients", COEFFICIENTS, "coeffs.force_balance of every particle").many()],
                any_inputs: None,
                outputs: vec![PortSpec::new("distributions", DISTRIBUTIONS, "rows, particles, fractions, histograms (Parquet and CSV)")],
                params: vec![
                    ParamSpec::optional("outliers", ParamType::Choice(vec!["iqr".into(), "none".into()]), json!("iqr"), "the paper's quartile rule, or keep every row"),
                    ParamSpec::optional("iqr_factor", ParamType::Float, json!(1.5), "k of [Q1 − k·IQR, Q3 + k·IQR]").range(Some(0.0), Some(100.0)),
                    ParamSpec::optional(
                        "outlier_scope",
                        ParamType::Choice(vec!["fraction".into(), "particle".into()]),
                        json!("fraction"),
                        "the rows whose quartiles define an outlier",
                    ),
                    ParamSpec::optional("cd_bins", ParamType::List(Box::new(ParamType::Float)), edges(0.0, 4.0, 20), "histogram bin edges of c_D (increasing)"),
                    ParamSpec::optional("cl_bins", ParamType::List(Box::new(ParamType::Float)), edges(0.0, 2.0, 20), "histogram bin edges of c_L (increasing)"),
                    ParamSpec::optional("bootstrap", ParamType::Int, json!(1000), "resamples for the intervals of the means (0: none)").range(Some(0.0), Some(1e6)),
                    ParamSpec::optional("confidence", ParamType::Float, json!(0.95), "level of the bootstrap intervals").range(Some(0.5), Some(0.999)),
                    ParamSpec::optional("seed", ParamType::Int, json!(1), "seed of the bootstrap").range(Some(0.0), None),
                ],
            },
        }
    }
}

impl Default for Distributions {
    fn default() -> Self {
        Distributions::new()
    }
}

fn perr(what: &'static str) -> impl Fn(PolarsError) -> NodeError {
    move |e| NodeError::new(format!("{what}: {e}"))
}

/// The valid rows of one coefficient table with its labels (`particle` and `fraction`
/// columns where they are set, else the fallbacks).
pub fn labelled(table: &Columns, particle: &str, fraction: &str) -> Result<DataFrame, NodeError> {
    let valid = table.valid()?;
    let text = |name: &str, fallback: &str| -> Vec<String> {
        let col = table
            .df
            .column(name)
            .ok()
            .and_then(|c| c.str().ok().cloned());
        (0..table.len())
            .map(|k| {
                col.as_ref()
                    .and_then(|c| c.get(k))
                    .filter(|s| !s.is_empty())
                    .unwrap_or(fallback)
                    .to_string()
            })
            .collect()
    };
    let keep: Vec<usize> = (0..table.len()).filter(|&k| valid[k]).collect();
    let pick = |v: Vec<f64>| keep.iter().map(|&k| v[k]).collect::<Vec<f64>>();
    let (p, f) = (text("particle", particle), text("fraction", fraction));
    let mut cols = vec![
        Column::new(
            "fraction".into(),
            keep.iter().map(|&k| f[k].clone()).collect::<Vec<String>>(),
        ),
        Column::new(
            "particle".into(),
            keep.iter().map(|&k| p[k].clone()).collect::<Vec<String>>(),
        ),
        Column::new("frame".into(), {
            let fr = table.i64("frame")?;
            keep.iter().map(|&k| fr[k]).collect::<Vec<i64>>()
        }),
    ];
    for m in METRICS {
        cols.push(Column::new(m.into(), pick(table.f64(m)?)));
    }
    DataFrame::new_infer_height(cols).map_err(perr("coefficient rows"))
}

/// The rows with the `outlier` flag of the quartile rule over `scope`.
pub fn flag_outliers(
    rows: DataFrame,
    k: f64,
    scope: &str,
    enabled: bool,
) -> Result<DataFrame, NodeError> {
    if !enabled {
        return rows
            .lazy()
            .with_column(lit(false).alias("outlier"))
            .collect()
            .map_err(perr("outliers"));
    }
    let outside = |c: &str| -> PolarsResult<Expr> {
        let q1 = col(c)
            .quantile(lit(0.25), QuantileMethod::Linear)
            .over([col(scope)])?;
        let q3 = col(c)
            .quantile(lit(0.75), QuantileMethod::Linear)
            .over([col(scope)])?;
        let iqr = q3.clone() - q1.clone();
        Ok(col(c)
            .lt(q1 - lit(k) * iqr.clone())
            .or(col(c).gt(q3 + lit(k) * iqr)))
    };
    let flag = outside("cd")
        .and_then(|a| Ok(a.or(outside("cl")?)))
        .map_err(perr("outliers"))?;
    rows.lazy()
        .with_column(flag.alias("outlier"))
        .collect()
        .map_err(perr("outliers"))
}

/// Count, outliers and the seven statistics of every metric per group of `keys`, over
/// the rows that are not outliers; sorted by the keys.
pub fn statistics(rows: &DataFrame, keys: &[&str]) -> Result<DataFrame, NodeError> {
    let mut aggs = vec![
        len().alias("n_rows"),
        col("outlier")
            .cast(DataType::UInt32)
            .sum()
            .alias("n_outliers"),
    ];
    if keys.len() == 1 {
        aggs.push(
            col("particle")
                .filter(col("outlier").not())
                .n_unique()
                .alias("n_particles"),
        );
    }
    for m in METRICS {
        let kept = || col(m).filter(col("outlier").not());
        aggs.extend([
            kept().mean().alias(format!("{m}_mean")),
            kept().std(1).alias(format!("{m}_std")),
            kept().min().alias(format!("{m}_min")),
            kept()
                .quantile(lit(0.25), QuantileMethod::Linear)
                .alias(format!("{m}_q1")),
            kept().median().alias(format!("{m}_median")),
            kept()
                .quantile(lit(0.75), QuantileMethod::Linear)
                .alias(format!("{m}_q3")),
            kept().max().alias(format!("{m}_max")),
        ]);
    }
    let by: Vec<Expr> = keys.iter().map(|k| col(*k)).collect();
    rows.clone()
        .lazy()
        .group_by(by)
        .agg(aggs)
        .with_column((col("n_rows") - col("n_outliers")).alias("n"))
        .sort(
            keys.iter().map(|k| k.to_string()).collect::<Vec<String>>(),
            SortMultipleOptions::default(),
        )
        .collect()
        .map_err(perr("statistics"))
}

/// Histogram of `metric` per fraction on `edges` (bins [e_i, e_{i+1}), the last closed),
/// over the rows kept; every bin listed, empty ones with count 0.
pub fn histogram(rows: &DataFrame, metric: &str, edges: &[f64]) -> Result<DataFrame, NodeError> {
    let n_bins = edges.len() - 1;
    // Bin index = number of inner edges at or below the value; outside the range: none.
    let mut bin = lit(0i64);
    for e in &edges[1..n_bins] {
        bin = bin + col(metric).gt_eq(lit(*e)).cast(DataType::Int64);
    }
    let inside = col(metric)
        .gt_eq(lit(edges[0]))
        .and(col(metric).lt_eq(lit(edges[n_bins])));
    let counted = rows
        .clone()
        .lazy()
        .filter(col("outlier").not().and(inside))
        .with_column(bin.alias("bin"))
        .group_by([col("fraction"), col("bin")])
        .agg([len().cast(DataType::Int64).alias("count")])
        .collect()
        .map_err(perr("histogram"))?;
    // Every (fraction, bin), zeros included, in order.
    let fractions = rows
        .column("fraction")
        .and_then(|c| c.unique_stable())
        .map_err(perr("histogram"))?;
    let names_ca = fractions.str().map_err(perr("histogram"))?;
    let mut names: Vec<String> = (0..names_ca.len())
        .filter_map(|k| names_ca.get(k).map(str::to_string))
        .collect();
    names.sort();
    let (cf, cb, cc) = (
        counted
            .column("fraction")
            .and_then(|c| c.str().cloned())
            .map_err(perr("histogram"))?,
        counted
            .column("bin")
            .and_then(|c| c.i64().cloned())
            .map_err(perr("histogram"))?,
        counted
            .column("count")
            .and_then(|c| c.i64().cloned())
            .map_err(perr("histogram"))?,
    );
    let mut counts = std::collections::BTreeMap::new();
    for k in 0..counted.height() {
        if let (Some(f), Some(b), Some(c)) = (cf.get(k), cb.get(k), cc.get(k)) {
            counts.insert((f.to_string(), b), c);
        }
    }
    let (mut fr, mut lo, mut hi, mut n, mut density) = (vec![], vec![], vec![], vec![], vec![]);
    for f in &names {
        let total: i64 = (0..n_bins as i64)
            .map(|b| counts.get(&(f.clone(), b)).copied().unwrap_or(0))
            .sum();
        for b in 0..n_bins {
            let c = counts.get(&(f.clone(), b as i64)).copied().unwrap_or(0);
            fr.push(f.clone());
            lo.push(edges[b]);
            hi.push(edges[b + 1]);
            n.push(c);
            density.push(if total > 0 {
                c as f64 / total as f64 / (edges[b + 1] - edges[b])
            } else {
                0.0
            });
        }
    }
    DataFrame::new_infer_height(vec![
        Column::new("fraction".into(), fr),
        Column::new("metric".into(), vec![metric.to_string(); lo.len()]),
        Column::new("bin_lo".into(), lo),
        Column::new("bin_hi".into(), hi),
        Column::new("count".into(), n),
        Column::new("density".into(), density),
    ])
    .map_err(perr("histogram"))
}

/// Percentile bootstrap interval of the mean of `values`: `resamples` seeded resamples
/// with replacement, the (1 ± confidence)/2 quantiles of their means.
pub fn bootstrap_mean(
    values: &[f64],
    resamples: usize,
    confidence: f64,
    rng: &mut Pcg64Mcg,
) -> (f64, f64) {
    if values.is_empty() || resamples == 0 {
        return (f64::NAN, f64::NAN);
    }
    let n = values.len();
    let mut means: Vec<f64> = (0..resamples)
        .map(|_| {
            (0..n)
                .map(|_| values[(rng.next_u64() % n as u64) as usize])
                .sum::<f64>()
                / n as f64
        })
        .collect();
    means.sort_by(f64::total_cmp);
    let at = |q: f64| means[((q * (resamples - 1) as f64).round() as usize).min(resamples - 1)];
    (at((1.0 - confidence) / 2.0), at((1.0 + confidence) / 2.0))
}

/// Adds `{m}_mean_lo` and `{m}_mean_hi` of c_D and c_L to `stats` (groups by `keys`),
/// resampling the kept rows of each group; the seed is mixed with the group's position,
/// so every group's interval is reproducible on its own.
fn add_intervals(
    stats: &mut DataFrame,
    rows: &DataFrame,
    keys: &[&str],
    p: &Params,
) -> Result<(), NodeError> {
    let key_of = |df: &DataFrame, k: usize| -> String {
        keys.iter()
            .map(|c| {
                df.column(c)
                    .ok()
                    .and_then(|s| s.str().ok().and_then(|s| s.get(k).map(str::to_string)))
                    .unwrap_or_default()
            })
            .collect::<Vec<_>>()
            .join("\u{1f}")
    };
    let outlier = rows
        .column("outlier")
        .and_then(|c| c.bool().cloned())
        .map_err(perr("intervals"))?;
    for m in ["cd", "cl"] {
        let values = rows
            .column(m)
            .and_then(|c| c.f64().cloned())
            .map_err(perr("intervals"))?;
        let mut groups: std::collections::BTreeMap<String, Vec<f64>> =
            std::collections::BTreeMap::new();
        for k in 0..rows.height() {
            if outlier.get(k) == Some(false)
                && let Some(v) = values.get(k).filter(|v| v.is_finite())
            {
                groups.entry(key_of(rows, k)).or_default().push(v);
            }
        }
        let (mut lo, mut hi) = (Vec::new(), Vec::new());
        for g in 0..stats.height() {
            let mut rng = Pcg64Mcg::seed_from_u64(
                p.seed ^ (g as u64 + 1).wrapping_mul(0x9E37_79B9_7F4A_7C15),
            );
            let v = groups
                .get(&key_of(stats, g))
                .map(Vec::as_slice)
                .unwrap_or(&[]);
            let (a, b) = bootstrap_mean(v, p.bootstrap, p.confidence, &mut rng);
            lo.push(a);
            hi.push(b);
        }
        stats
            .with_column(Column::new(format!("{m}_mean_lo").into(), lo))
            .and_then(|s| s.with_column(Column::new(format!("{m}_mean_hi").into(), hi)))
            .map_err(perr("intervals"))?;
    }
    Ok(())
}

impl NodeKind for Distributions {
    fn spec(&self) -> &KindSpec {
        &self.spec
    }

    fn check(
        &self,
        params: &dragflow_engine::Params,
        _wired: &[String],
    ) -> Vec<dragflow_engine::ParamIssue> {
        crate::params::decode_issues::<Params>(&self.spec, params)
    }

    fn run(&self, ctx: &mut NodeContext<'_>) -> Result<(), NodeError> {
        let p: Params = ctx.params_as()?;
        for (name, edges) in [("cd_bins", &p.cd_bins), ("cl_bins", &p.cl_bins)] {
            if edges.len() < 2
                || edges.windows(2).any(|w| w[1] <= w[0])
                || edges.iter().any(|e| !e.is_finite())
            {
                return Err(NodeError::new(format!(
                    "{name}: needs at least two finite, increasing edges, got {edges:?}"
                )));
            }
        }
        let inputs = ctx.inputs_at("coefficients").to_vec();
        if inputs.is_empty() {
            return Err(NodeError::new(
                "connect at least one coefficient table to `coefficients`",
            ));
        }
        let mut frames = Vec::new();
        for (k, input) in inputs.iter().enumerate() {
            let table = Columns::load(ctx, &input.artifact, "coefficients")?;
            let particle = input.item.clone().unwrap_or_else(|| format!("input {k}"));
            frames.push(labelled(&table, &particle, "all")?.lazy());
        }
        let rows = concat(frames, UnionArgs::default())
            .and_then(|lf| {
                lf.sort(
                    ["fraction", "particle", "frame"],
                    SortMultipleOptions::default(),
                )
                .collect()
            })
            .map_err(perr("coefficient rows"))?;
        let mut rows = flag_outliers(rows, p.iqr_factor, &p.outlier_scope, p.outliers == "iqr")?;
        let mut particles = statistics(&rows, &["fraction", "particle"])?;
        let mut fractions = statistics(&rows, &["fraction"])?;
        add_intervals(&mut particles, &rows, &["fraction", "particle"], &p)?;
        add_intervals(&mut fractions, &rows, &["fraction"], &p)?;
        let mut histograms = histogram(&rows, "cd", &p.cd_bins)?
            .vstack(&histogram(&rows, "cl", &p.cl_bins)?)
            .map_err(perr("histograms"))?;
        let dir = ctx.out_dir("distributions")?;
        for (name, df) in [
            ("rows", &mut rows),
            ("particles", &mut particles),
            ("fractions", &mut fractions),
            ("histograms", &mut histograms),
        ] {
            write_table(df, &dir.join(format!("{name}.parquet")))?;
            write_csv(df, &dir.join(format!("{name}.csv")))?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rows() -> DataFrame {
        // Fraction A: one particle, c_D 1, 2, 3, 4 and an outlier 100 (Q1 2, Q3 4, IQR 2:
        // the fence is 7); fraction B: two particles of two rows each, no outlier.
        let f = |s: &str, n: usize| vec![s.to_string(); n];
        let fraction = [f("A", 5), f("B", 4)].concat();
        let particle = [f("a1", 5), f("b1", 2), f("b2", 2)].concat();
        DataFrame::new_infer_height(vec![
            Column::new("fraction".into(), fraction),
            Column::new("particle".into(), particle),
            Column::new("frame".into(), (0..9i64).collect::<Vec<_>>()),
            Column::new(
                "cd".into(),
                vec![1.0, 2.0, 3.0, 4.0, 100.0, 0.5, 0.7, 0.9, 1.1],
            ),
            Column::new(
                "cl".into(),
                vec![0.1, 0.2, 0.3, 0.2, 0.1, 0.0, 0.1, 0.2, 0.3],
            ),
            Column::new("vy_mps".into(), vec![4.0; 9]),
            Column::new("re".into(), vec![8000.0; 9]),
        ])
        .unwrap()
    }

    fn get(df: &DataFrame, c: &str, k: usize) -> f64 {
        df.column(c)
            .unwrap()
            .cast(&DataType::Float64)
            .unwrap()
            .f64()
            .unwrap()
            .get(k)
            .unwrap()
    }

    #[test]
    fn quartile_rule_and_statistics() {
        let flagged = flag_outliers(rows(), 1.5, "fraction", true).unwrap();
        let ca = flagged.column("outlier").unwrap().bool().unwrap().clone();
        let out: Vec<bool> = (0..ca.len()).map(|k| ca.get(k).unwrap()).collect();
        assert_eq!(
            out,
            [false, false, false, false, true, false, false, false, false]
        );
        let fr = statistics(&flagged, &["fraction"]).unwrap();
        // A: 1, 2, 3, 4 kept.
        assert_eq!(get(&fr, "n", 0), 4.0);
        assert_eq!(get(&fr, "n_outliers", 0), 1.0);
        assert!((get(&fr, "cd_mean", 0) - 2.5).abs() < 1e-12);
        assert!((get(&fr, "cd_std", 0) - (5.0f64 / 3.0).sqrt()).abs() < 1e-12);
        assert!((get(&fr, "cd_q1", 0) - 1.75).abs() < 1e-12);
        assert!((get(&fr, "cd_median", 0) - 2.5).abs() < 1e-12);
        assert!((get(&fr, "cd_q3", 0) - 3.25).abs() < 1e-12);
        assert_eq!((get(&fr, "cd_min", 0), get(&fr, "cd_max", 0)), (1.0, 4.0));
        // B: two particles, mean 0.8.
        assert_eq!(get(&fr, "n_particles", 1), 2.0);
        assert!((get(&fr, "cd_mean", 1) - 0.8).abs() < 1e-12);
        let per = statistics(&flagged, &["fraction", "particle"]).unwrap();
        assert_eq!(per.height(), 3);
        assert!((get(&per, "cd_mean", 2) - 1.0).abs() < 1e-12); // b2: 0.9, 1.1
        // Per-particle scope: a1 alone has the same quartiles, so the same outlier.
        let by_particle = flag_outliers(rows(), 1.5, "particle", true).unwrap();
        assert_eq!(
            by_particle.column("outlier").unwrap().bool().unwrap().sum(),
            Some(1)
        );
        let none = flag_outliers(rows(), 1.5, "fraction", false).unwrap();
        assert_eq!(
            none.column("outlier").unwrap().bool().unwrap().sum(),
            Some(0)
        );
    }

    #[test]
    fn histograms_list_every_bin() {
        let flagged = flag_outliers(rows(), 1.5, "fraction", true).unwrap();
        let h = histogram(&flagged, "cd", &[0.0, 1.0, 2.0, 4.0]).unwrap();
        assert_eq!(h.height(), 6);
        let counts: Vec<i64> = (0..h.height())
            .map(|k| get(&h, "count", k) as i64)
            .collect();
        // A: [0,1) none, [1,2) 1, [2,4] 3 (4 in the closed last bin; 100 is an outlier).
        // B: [0,1) 0.5 0.7 0.9, [1,2) 1.1, none above.
        assert_eq!(counts, [0, 1, 3, 3, 1, 0]);
        // Densities integrate to 1 per fraction.
        let total: f64 = (0..3)
            .map(|k| get(&h, "density", k) * (get(&h, "bin_hi", k) - get(&h, "bin_lo", k)))
            .sum();
        assert!((total - 1.0).abs() < 1e-12);
    }

    #[test]
    fn bootstrap_intervals_are_seeded_and_cover_the_mean() {
        let mut rng = Pcg64Mcg::seed_from_u64(3);
        assert_eq!(bootstrap_mean(&[2.0; 10], 200, 0.95, &mut rng), (2.0, 2.0));
        let values: Vec<f64> = (0..50).map(|k| (k as f64 * 0.37).sin()).collect();
        let mean = values.iter().sum::<f64>() / 50.0;
        let a = bootstrap_mean(&values, 2000, 0.95, &mut Pcg64Mcg::seed_from_u64(5));
        let b = bootstrap_mean(&values, 2000, 0.95, &mut Pcg64Mcg::seed_from_u64(5));
        assert_eq!(a, b);
        assert!(a.0 < mean && mean < a.1, "{a:?} {mean}");
        // Width ≈ 2 · 1.96 · s/√n.
        let s = (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / 49.0).sqrt();
        let width = a.1 - a.0;
        assert!(
            (width / (2.0 * 1.96 * s / 50f64.sqrt()) - 1.0).abs() < 0.15,
            "{width}"
        );
        assert!(bootstrap_mean(&[], 100, 0.95, &mut rng).0.is_nan());
    }
}
