//! The study part of `validation.json`: per fraction the measured mean c_D, c_L and v_y
//! against the simulator's truth over the same frames, with the full and the paper's
//! balance side by side, and the model particles' c_D against their literature ranges.
//!
//! The rows are those `coeffs.distributions` keeps: the valid rows of every drop, less
//! the outliers of the same quartile rule (the same function, the same parameters), so
//! a fraction's measured mean here is the `cd_mean` of its `fractions.parquet` row.

use std::collections::BTreeMap;

use polars::prelude::*;
use serde_json::{Value, json};

use dragflow_engine::NodeError;

use crate::coeffs::distributions::{flag_outliers, labelled};
use crate::table::Columns;

/// The quartile rule of `coeffs.distributions`.
pub struct OutlierRule {
    /// k of [Q1 − k·IQR, Q3 + k·IQR].
    pub k: f64,
    /// `fraction` or `particle`.
    pub scope: String,
    /// false: keep every row.
    pub enabled: bool,
}

/// One drop: its coefficient table and the simulator's truth of its frames.
pub struct Drop {
    /// `coeffs.force_balance` output.
    pub coefficients: Columns,
    /// `synth.drop`'s truth table.
    pub truth: Columns,
}

pub use super::plots::Literature;

fn perr(what: &'static str) -> impl Fn(PolarsError) -> NodeError {
    move |e| NodeError::new(format!("{what}: {e}"))
}

/// The kept rows of every drop with `cd_true`, `cl_true` and `vy_true` beside the
/// measured `cd`, `cl` and `vy_mps` (NaN where the truth has no such frame).
pub fn rows(drops: &[Drop], rule: &OutlierRule) -> Result<DataFrame, NodeError> {
    let mut all: Option<DataFrame> = None;
    for (i, d) in drops.iter().enumerate() {
        let mut df = labelled(&d.coefficients, &format!("input {i}"), "all")?;
        let truth: BTreeMap<i64, (f64, f64, f64)> = d
            .truth
            .i64("frame")?
            .into_iter()
            .zip(d.truth.f64("cd")?)
            .zip(d.truth.f64("cl")?.into_iter().zip(d.truth.f64("vy_mps")?))
            .map(|((f, cd), (cl, vy))| (f, (cd, cl, vy)))
            .collect();
        let frames = Columns {
            df: df.clone(),
            origin: d.coefficients.origin.clone(),
        }
        .i64("frame")?;
        let pick = |g: &dyn Fn(&(f64, f64, f64)) -> f64| -> Vec<f64> {
            frames
                .iter()
                .map(|f| truth.get(f).map_or(f64::NAN, g))
                .collect()
        };
        for (name, values) in [
            ("cd_true", pick(&|t| t.0)),
            ("cl_true", pick(&|t| t.1)),
            ("vy_true", pick(&|t| t.2)),
        ] {
            df.with_column(Column::new(name.into(), values))
                .map_err(perr("truth columns"))?;
        }
        all = Some(match all {
            None => df,
            Some(a) => a.vstack(&df).map_err(perr("coefficient rows"))?,
        });
    }
    let all = all.ok_or_else(|| NodeError::new("no drop connected"))?;
    flag_outliers(all, rule.k, &rule.scope, rule.enabled)
}

/// Means of the kept rows per group of `key`: n, n_particles, and measured and true
/// means of c_D, c_L, v_y; sorted by the key.
pub fn means(rows: &DataFrame, key: &str) -> Result<DataFrame, NodeError> {
    let kept = |c: &str| col(c).filter(col("outlier").not());
    let mut aggs = vec![
        col("outlier").not().cast(DataType::UInt32).sum().alias("n"),
        col("particle")
            .filter(col("outlier").not())
            .n_unique()
            .alias("n_particles"),
    ];
    for (m, t, name) in [
        ("cd", "cd_true", "cd"),
        ("cl", "cl_true", "cl"),
        ("vy_mps", "vy_true", "vy"),
    ] {
        aggs.push(kept(m).mean().alias(format!("{name}_mean")));
        aggs.push(kept(t).mean().alias(format!("{name}_true_mean")));
    }
    rows.clone()
        .lazy()
        .group_by([col(key)])
        .agg(aggs)
        .sort([key], SortMultipleOptions::default())
        .collect()
        .map_err(perr("means"))
}

/// |measured − true| / |true| in per cent.
pub fn dev_pct(measured: f64, truth: f64) -> f64 {
    (measured - truth).abs() / truth.abs() * 100.0
}

/// The rows of a `means` table as JSON objects, by group name.
fn mean_rows(
    df: &DataFrame,
    key: &str,
) -> Result<BTreeMap<String, BTreeMap<String, f64>>, NodeError> {
    let t = Columns {
        df: df.clone(),
        origin: "means".into(),
    };
    let names = t.strs(key)?;
    let mut out: BTreeMap<String, BTreeMap<String, f64>> = BTreeMap::new();
    for c in df.get_column_names() {
        if c.as_str() == key {
            continue;
        }
        for (k, v) in t.f64(c.as_str())?.into_iter().enumerate() {
            out.entry(names[k].clone())
                .or_default()
                .insert(c.to_string(), v);
        }
    }
    Ok(out)
}

fn finite_or_null(x: f64) -> Value {
    if x.is_finite() { json!(x) } else { Value::Null }
}

/// `fraction_table`, `fraction_cd_mean_dev_pct_max`, `fraction_cl_mean_dev_pct_max`
/// (and `_SUFFIX` twins of the table's deviations and of both maxima for every variant
/// given: the same drops measured another way, e.g. `paper` for the paper's balance,
/// `fixed` for the paper's fixed threshold), `model_table` and
/// `model_cd_within_literature` (every literature range holds its particle's mean; a
/// single literature value gets `literature_dev_pct` instead) from the drops of the full
/// balance (`full`). The fraction `model_fraction` is left out of the fraction figures
/// and compared per particle with `literature` instead.
pub fn keys(
    full: &[Drop],
    variants: &[(&str, &[Drop])],
    rule: &OutlierRule,
    model_fraction: &str,
    literature: &Literature,
) -> Result<BTreeMap<String, Value>, NodeError> {
    let full_rows = rows(full, rule)?;
    let by_fraction = mean_rows(&means(&full_rows, "fraction")?, "fraction")?;
    let mut variant_means = Vec::new();
    for (suffix, drops) in variants {
        let m = mean_rows(&means(&rows(drops, rule)?, "fraction")?, "fraction")?;
        variant_means.push((*suffix, m, 0.0f64, 0.0f64));
    }
    let mut table = Vec::new();
    let (mut worst_cd, mut worst_cl) = (0.0f64, 0.0f64);
    for (fraction, m) in &by_fraction {
        if fraction == model_fraction {
            continue;
        }
        let (dcd, dcl) = (
            dev_pct(m["cd_mean"], m["cd_true_mean"]),
            dev_pct(m["cl_mean"], m["cl_true_mean"]),
        );
        worst_cd = worst_cd.max(dcd);
        worst_cl = worst_cl.max(dcl);
        let mut row = json!({
            "fraction": fraction,
            "frames": m["n"] as i64,
            "particles": m["n_particles"] as i64,
            "cd_mean": finite_or_null(m["cd_mean"]),
            "cd_true_mean": finite_or_null(m["cd_true_mean"]),
            "cd_dev_pct": finite_or_null(dcd),
            "cl_mean": finite_or_null(m["cl_mean"]),
            "cl_true_mean": finite_or_null(m["cl_true_mean"]),
            "cl_dev_pct": finite_or_null(dcl),
            "vy_mean": finite_or_null(m["vy_mean"]),
            "vy_true_mean": finite_or_null(m["vy_true_mean"]),
        });
        for (suffix, means, worst_vcd, worst_vcl) in &mut variant_means {
            let Some(pm) = means.get(fraction) else {
                continue;
            };
            let (pcd, pcl) = (
                dev_pct(pm["cd_mean"], pm["cd_true_mean"]),
                dev_pct(pm["cl_mean"], pm["cl_true_mean"]),
            );
            *worst_vcd = worst_vcd.max(pcd);
            *worst_vcl = worst_vcl.max(pcl);
            for (k, v) in [
                ("cd_mean", pm["cd_mean"]),
                ("cd_dev_pct", pcd),
                ("cl_mean", pm["cl_mean"]),
                ("cl_dev_pct", pcl),
            ] {
                row[format!("{k}_{suffix}")] = finite_or_null(v);
            }
            row[format!("frames_{suffix}")] = json!(pm["n"] as i64);
        }
        table.push(row);
    }
    let mut out = BTreeMap::new();
    if !table.is_empty() {
        out.insert(
            "fraction_cd_mean_dev_pct_max".into(),
            finite_or_null(worst_cd),
        );
        out.insert(
            "fraction_cl_mean_dev_pct_max".into(),
            finite_or_null(worst_cl),
        );
        for (suffix, _, worst_vcd, worst_vcl) in &variant_means {
            out.insert(
                format!("fraction_cd_mean_dev_pct_max_{suffix}"),
                finite_or_null(*worst_vcd),
            );
            out.insert(
                format!("fraction_cl_mean_dev_pct_max_{suffix}"),
                finite_or_null(*worst_vcl),
            );
        }
        out.insert("fraction_table".into(), Value::Array(table));
    }
    // The model particles, one by one, against the literature.
    let model_rows = full_rows
        .lazy()
        .filter(col("fraction").eq(lit(model_fraction)))
        .collect()
        .map_err(perr("model particles"))?;
    if model_rows.height() > 0 {
        let per_particle = mean_rows(&means(&model_rows, "particle")?, "particle")?;
        let mut rows = Vec::new();
        let mut within_all = true;
        for (particle, m) in &per_particle {
            let mut row = json!({
                "particle": particle,
                "frames": m["n"] as i64,
                "cd_mean": finite_or_null(m["cd_mean"]),
                "cd_true_mean": finite_or_null(m["cd_true_mean"]),
                "cd_dev_pct": finite_or_null(dev_pct(m["cd_mean"], m["cd_true_mean"])),
            });
            if let Some((_, (lo, hi))) = literature.iter().find(|(n, _)| n == particle) {
                row["literature_lo"] = json!(lo);
                row["literature_hi"] = json!(hi);
                if hi > lo {
                    // A range (the cube edge-on to face-on): inside or not.
                    let within = m["cd_mean"] >= *lo && m["cd_mean"] <= *hi;
                    within_all &= within;
                    row["within_literature"] = json!(within);
                } else {
                    // One value (the sphere's 0.47): how far from it.
                    row["literature_dev_pct"] = finite_or_null(dev_pct(m["cd_mean"], *lo));
                }
            }
            rows.push(row);
        }
        out.insert("model_cd_within_literature".into(), json!(within_all));
        out.insert("model_table".into(), Value::Array(rows));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn table(cols: Vec<Column>) -> Columns {
        Columns::from_columns(cols, "test").unwrap()
    }

    /// A drop of `n` frames: measured c_D = true c_D · (1 + bias), c_L alike.
    fn drop(
        particle: &str,
        fraction: &str,
        cd: &[f64],
        cd_true: &[f64],
        cl: &[f64],
        cl_true: &[f64],
    ) -> Drop {
        let n = cd.len();
        let frames: Vec<i64> = (0..n as i64).collect();
        Drop {
            coefficients: table(vec![
                Column::new("frame".into(), frames.clone()),
                Column::new("valid".into(), vec![true; n]),
                Column::new("cd".into(), cd.to_vec()),
                Column::new("cl".into(), cl.to_vec()),
                Column::new("vy_mps".into(), vec![2.0; n]),
                Column::new("re".into(), vec![5000.0; n]),
                Column::new("particle".into(), vec![particle.to_string(); n]),
                Column::new("fraction".into(), vec![fraction.to_string(); n]),
            ]),
            truth: table(vec![
                Column::new("frame".into(), frames),
                Column::new("cd".into(), cd_true.to_vec()),
                Column::new("cl".into(), cl_true.to_vec()),
                Column::new("vy_mps".into(), vec![2.5; n]),
            ]),
        }
    }

    fn rule() -> OutlierRule {
        OutlierRule {
            k: 1.5,
            scope: "fraction".into(),
            enabled: true,
        }
    }

    #[test]
    fn fraction_means_deviations_and_the_worst_fraction() {
        // foils: two particles; one frame of f2 is a c_D outlier (9.0) and is left out
        // of both the measured and the true mean.
        let f1 = drop(
            "f1",
            "foils",
            &[1.0, 1.1, 1.2, 1.0],
            &[1.0, 1.0, 1.0, 1.0],
            &[0.5; 4],
            &[0.4; 4],
        );
        let f2 = drop(
            "f2",
            "foils",
            &[1.1, 9.0, 1.0, 1.1],
            &[1.2, 1.2, 1.0, 1.0],
            &[0.5; 4],
            &[0.5; 4],
        );
        let p1 = drop(
            "p1",
            "plastics",
            &[1.5; 3],
            &[1.5; 3],
            &[0.2, 0.3, 0.25],
            &[0.25; 3],
        );
        let s = drop(
            "sphere", "model", &[0.48; 3], &[0.47; 3], &[0.0; 3], &[0.0; 3],
        );
        let c = drop("cube", "model", &[1.2; 3], &[1.1; 3], &[0.0; 3], &[0.0; 3]);
        let lit: Literature = vec![
            ("sphere".into(), (0.47, 0.47)),
            ("cube".into(), (0.8, 1.05)),
        ];
        let k = keys(&[f1, f2, s, p1, c], &[], &rule(), "model", &lit).unwrap();
        let t = k["fraction_table"].as_array().unwrap();
        assert_eq!(t.len(), 2);
        let foils = &t[0];
        assert_eq!(foils["fraction"], "foils");
        assert_eq!(foils["frames"], json!(7));
        assert_eq!(foils["particles"], json!(2));
        let cd = (1.0 + 1.1 + 1.2 + 1.0 + 1.1 + 1.0 + 1.1) / 7.0;
        let cd_true = (4.0 + 1.2 + 1.0 + 1.0) / 7.0;
        assert!((foils["cd_mean"].as_f64().unwrap() - cd).abs() < 1e-12);
        assert!((foils["cd_true_mean"].as_f64().unwrap() - cd_true).abs() < 1e-12);
        let dcd = (cd - cd_true).abs() / cd_true * 100.0;
        assert!((foils["cd_dev_pct"].as_f64().unwrap() - dcd).abs() < 1e-9);
        let cl_true = (4.0 * 0.4 + 3.0 * 0.5) / 7.0;
        let dcl = (0.5 - cl_true) / cl_true * 100.0;
        assert!((foils["cl_dev_pct"].as_f64().unwrap() - dcl).abs() < 1e-9);
        assert!((foils["vy_true_mean"].as_f64().unwrap() - 2.5).abs() < 1e-12);
        let plastics = &t[1];
        assert!(plastics["cd_dev_pct"].as_f64().unwrap().abs() < 1e-12);
        // The worst fraction: foils' c_D, and the larger of the two c_L deviations.
        assert!((k["fraction_cd_mean_dev_pct_max"].as_f64().unwrap() - dcd).abs() < 1e-9);
        let worst_cl = dcl.max(0.0);
        assert!((k["fraction_cl_mean_dev_pct_max"].as_f64().unwrap() - worst_cl).abs() < 1e-9);
        // The model particles are not a fraction: per particle against the literature.
        let m = k["model_table"].as_array().unwrap();
        assert_eq!(m[0]["particle"], "cube");
        assert_eq!(m[0]["within_literature"], json!(false));
        assert_eq!(m[1]["particle"], "sphere");
        assert!(m[1].get("within_literature").is_none());
        let dev = (0.48 - 0.47) / 0.47 * 100.0;
        assert!((m[1]["literature_dev_pct"].as_f64().unwrap() - dev).abs() < 1e-9);
        assert_eq!(k["model_cd_within_literature"], json!(false));
        // With the cube inside its range, every range holds.
        let c = drop("cube", "model", &[0.9; 3], &[0.9; 3], &[0.0; 3], &[0.0; 3]);
        let k = keys(&[c], &[], &rule(), "model", &lit).unwrap();
        assert_eq!(k["model_cd_within_literature"], json!(true));
        assert!(!k.contains_key("fraction_cd_mean_dev_pct_max_paper"));
    }

    #[test]
    fn the_paper_balance_goes_beside_the_full_one() {
        let full = [drop(
            "p1", "plastics", &[1.5; 3], &[1.5; 3], &[0.2; 3], &[0.2; 3],
        )];
        let paper = [drop(
            "p1", "plastics", &[1.65; 3], &[1.5; 3], &[0.3; 3], &[0.2; 3],
        )];
        // And a second variant (another threshold, say) beside both.
        let fixed = [drop(
            "p1", "plastics", &[1.2; 3], &[1.5; 3], &[0.25; 3], &[0.2; 3],
        )];
        let variants: [(&str, &[Drop]); 2] = [("paper", &paper), ("fixed", &fixed)];
        let k = keys(&full, &variants, &rule(), "model", &Vec::new()).unwrap();
        let row = &k["fraction_table"][0];
        assert!((row["cd_dev_pct_paper"].as_f64().unwrap() - 10.0).abs() < 1e-9);
        assert!((row["cl_dev_pct_paper"].as_f64().unwrap() - 50.0).abs() < 1e-9);
        assert!((k["fraction_cd_mean_dev_pct_max_paper"].as_f64().unwrap() - 10.0).abs() < 1e-9);
        assert!((row["cd_dev_pct_fixed"].as_f64().unwrap() - 20.0).abs() < 1e-9);
        assert!((row["cl_dev_pct_fixed"].as_f64().unwrap() - 25.0).abs() < 1e-9);
        assert_eq!(row["frames_fixed"], json!(3));
        assert!((k["fraction_cl_mean_dev_pct_max_fixed"].as_f64().unwrap() - 25.0).abs() < 1e-9);
        assert!(k["fraction_cd_mean_dev_pct_max"].as_f64().unwrap() < 1e-9);
        assert!(!k.contains_key("model_table"));
    }
}
