//! The sensitivity summary of a sweep: per metric and fraction, how far the metric moves
//! across the whole sweep, how far each swept parameter alone moves it, and, for a
//! resolution-like parameter, how much it still changes between the two finest values
//! (a convergence check against a relative tolerance).
//!
//! "Alone" means with every other swept parameter held: the points are grouped by their
//! other values, the metric's range is taken within each group, and the largest is
//! reported with the group it occurs in. The range and the changes are also given
//! relative to the metric's value at the reference point; the convergence change is
//! relative to the value at the finest setting, as a convergence study states it.

use polars::prelude::{Column, DataFrame};

use dragflow_engine::Finer;

use super::results::{SweepResults, value_of, value_text};

/// Which figure a row gives.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Measure {
    /// The range across every point.
    Range,
    /// The largest range one parameter causes with the others held.
    Alone,
    /// The change between a resolution-like parameter's two finest values.
    Finest,
}

impl Measure {
    /// Its name in `sensitivity.csv`.
    pub fn as_str(self) -> &'static str {
        match self {
            Measure::Range => "range",
            Measure::Alone => "alone",
            Measure::Finest => "finest",
        }
    }
}

/// One figure of the summary.
#[derive(Clone, Debug, PartialEq)]
pub struct SensitivityRow {
    /// The metric (its column in the sweep table).
    pub metric: String,
    /// The fraction, or `None` for a metric without one.
    pub fraction: Option<String>,
    /// Which figure this is.
    pub measure: Measure,
    /// The swept parameter (`Alone`, `Finest`), `None` for `Range`.
    pub parameter: Option<String>,
    /// The metric at the reference point (NaN where that point has no value).
    pub reference: f64,
    /// `Range`, `Alone`: the smallest value; `Finest`: the value at the second finest
    /// setting.
    pub low: f64,
    /// `Range`, `Alone`: the largest value; `Finest`: the value at the finest setting.
    pub high: f64,
    /// `high − low` (signed for `Finest`: finest minus second finest).
    pub change: f64,
    /// `|change|` in % of `|reference|` (`Range`, `Alone`) or of `|high|` (`Finest`).
    pub change_pct: f64,
    /// Where the figure occurs: the values held (`Alone`), the two settings and the values
    /// held (`Finest`).
    pub at: String,
    /// `Finest`: the relative tolerance it is checked against.
    pub rtol: Option<f64>,
    /// `Finest`: whether `change_pct` is within `rtol`.
    pub converged: Option<bool>,
}

/// `|change|` in % of `|base|`, NaN where `base` is zero or not finite.
fn pct_of(change: f64, base: f64) -> f64 {
    if base.is_finite() && base != 0.0 {
        100.0 * change.abs() / base.abs()
    } else {
        f64::NAN
    }
}

/// Smallest and largest of `values`, if any.
fn extremes(values: &[f64]) -> Option<(f64, f64)> {
    let lo = values.iter().copied().reduce(f64::min)?;
    let hi = values.iter().copied().reduce(f64::max)?;
    Some((lo, hi))
}

/// The summary of every metric and fraction, checked against `converged_rtol` (a
/// fraction: 0.01 is 1 %).
pub fn sensitivity(r: &SweepResults<'_>, converged_rtol: f64) -> Vec<SensitivityRow> {
    // Per dimension, the points grouped by the other dimensions' values: the same for
    // every metric and fraction.
    let groups: Vec<Vec<Vec<usize>>> = (0..r.dims.len()).map(|d| r.groups_varying(d)).collect();
    let mut rows = Vec::new();
    for (m, metric) in r.metrics.iter().enumerate() {
        for fraction in r.fractions(m) {
            let at = |p: usize| value_of(&r.points[p], m, &fraction);
            let reference = at(r.reference).unwrap_or(f64::NAN);
            let row = |measure,
                       parameter: Option<&str>,
                       low: f64,
                       high: f64,
                       change: f64,
                       base: f64,
                       at: String| SensitivityRow {
                metric: metric.name.clone(),
                fraction: fraction.clone(),
                measure,
                parameter: parameter.map(str::to_string),
                reference,
                low,
                high,
                change,
                change_pct: pct_of(change, base),
                at,
                rtol: None,
                converged: None,
            };
            let all: Vec<f64> = (0..r.points.len()).filter_map(at).collect();
            let Some((lo, hi)) = extremes(&all) else {
                continue;
            };
            rows.push(row(
                Measure::Range,
                None,
                lo,
                hi,
                hi - lo,
                reference,
                String::new(),
            ));
            for (d, dim) in r.dims.iter().enumerate() {
                // The group (other values held) in which this parameter moves the metric most.
                let mut worst: Option<(f64, f64, usize)> = None;
                for group in &groups[d] {
                    let values: Vec<f64> = group.iter().filter_map(|&p| at(p)).collect();
                    if values.len() < 2 {
                        continue;
                    }
                    if let Some((lo, hi)) = extremes(&values)
                        && worst.is_none_or(|(l, h, _)| hi - lo > h - l)
                    {
                        worst = Some((lo, hi, group[0]));
                    }
                }
                if let Some((lo, hi, p)) = worst {
                    let held = r.describe(p, |e| e != d);
                    rows.push(row(
                        Measure::Alone,
                        Some(&dim.name),
                        lo,
                        hi,
                        hi - lo,
                        reference,
                        held,
                    ));
                }
                if let Some(finer) = dim.resolution
                    && let Some(c) = finest_change(r, m, &fraction, d, &groups[d], finer)
                {
                    let mut rw = row(
                        Measure::Finest,
                        Some(&dim.name),
                        c.coarse,
                        c.fine,
                        c.fine - c.coarse,
                        c.fine,
                        c.at,
                    );
                    rw.rtol = Some(converged_rtol);
                    rw.converged =
                        Some(rw.change_pct.is_finite() && rw.change_pct <= 100.0 * converged_rtol);
                    rows.push(rw);
                }
            }
        }
    }
    rows
}

/// The change between the two finest settings in the group where it is largest.
struct FinestChange {
    coarse: f64,
    fine: f64,
    at: String,
}

fn finest_change(
    r: &SweepResults<'_>,
    m: usize,
    fraction: &Option<String>,
    d: usize,
    groups: &[Vec<usize>],
    finer: Finer,
) -> Option<FinestChange> {
    // The dimension's numeric values, finest first.
    let mut settings: Vec<(f64, &serde_json::Value)> = r
        .points
        .iter()
        .filter_map(|p| Some((p.values[d].as_f64()?, &p.values[d])))
        .collect();
    settings.sort_by(|a, b| match finer {
        Finer::Larger => b.0.total_cmp(&a.0),
        Finer::Smaller => a.0.total_cmp(&b.0),
    });
    settings.dedup_by(|a, b| a.0 == b.0);
    let (&(fine_at, fine_text), &(coarse_at, coarse_text)) = (settings.first()?, settings.get(1)?);
    let mut best: Option<(f64, FinestChange)> = None;
    for group in groups {
        let find = |s: f64| {
            group
                .iter()
                .find(|&&p| r.points[p].values[d].as_f64() == Some(s))
                .and_then(|&p| value_of(&r.points[p], m, fraction))
        };
        let (Some(fine), Some(coarse)) = (find(fine_at), find(coarse_at)) else {
            continue;
        };
        let rel = pct_of(fine - coarse, fine);
        if best.as_ref().is_none_or(|(b, _)| rel > *b || b.is_nan()) {
            let held = r.describe(group[0], |e| e != d);
            let name = &r.dims[d].name;
            let mut at = format!(
                "{name}={}→{}",
                value_text(coarse_text),
                value_text(fine_text)
            );
            if !held.is_empty() {
                at.push_str(&format!(" at {held}"));
            }
            best = Some((rel, FinestChange { coarse, fine, at }));
        }
    }
    best.map(|(_, c)| c)
}

/// The summary as a table (`sensitivity.csv`).
pub fn sensitivity_table(rows: &[SensitivityRow]) -> Result<DataFrame, String> {
    let text = |f: fn(&SensitivityRow) -> Option<String>| rows.iter().map(f).collect::<Vec<_>>();
    let num = |f: fn(&SensitivityRow) -> f64| {
        rows.iter()
            .map(|r| Some(f(r)).filter(|v| v.is_finite()))
            .collect::<Vec<_>>()
    };
    DataFrame::new_infer_height(vec![
        Column::new("metric".into(), text(|r| Some(r.metric.clone()))),
        Column::new("fraction".into(), text(|r| r.fraction.clone())),
        Column::new(
            "measure".into(),
            text(|r| Some(r.measure.as_str().to_string())),
        ),
        Column::new("parameter".into(), text(|r| r.parameter.clone())),
        Column::new("reference".into(), num(|r| r.reference)),
        Column::new("low".into(), num(|r| r.low)),
        Column::new("high".into(), num(|r| r.high)),
        Column::new("change".into(), num(|r| r.change)),
        Column::new("change_pct".into(), num(|r| r.change_pct)),
        Column::new(
            "at".into(),
            text(|r| Some(r.at.clone()).filter(|s| !s.is_empty())),
        ),
        Column::new(
            "rtol".into(),
            rows.iter().map(|r| r.rtol).collect::<Vec<_>>(),
        ),
        Column::new(
            "converged".into(),
            rows.iter().map(|r| r.converged).collect::<Vec<_>>(),
        ),
    ])
    .map_err(|e| format!("sensitivity table: {e}"))
}

/// A number with four significant digits, NaN as a dash.
pub fn sig4(v: f64) -> String {
    if !v.is_finite() {
        return "–".into();
    }
    if v != 0.0 && (v.abs() >= 1e5 || v.abs() < 1e-3) {
        return format!("{v:.3e}");
    }
    let lead = if v == 0.0 {
        0
    } else {
        v.abs().log10().floor() as i64
    };
    let decimals = (3 - lead).max(0) as usize;
    format!("{v:.decimals$}")
}

/// A percentage with two decimals, NaN as a dash.
pub fn pct2(v: f64) -> String {
    if v.is_finite() {
        format!("{v:.2} %")
    } else {
        "–".into()
    }
}

/// The summary as text: per metric, a line per fraction with the reference value, the
/// range across the sweep and each parameter's figures.
pub fn summary_text(r: &SweepResults<'_>, rows: &[SensitivityRow]) -> String {
    let mut out = format!("sensitivity (reference point {}):\n", r.reference_label());
    for metric in r.metrics {
        let mine: Vec<&SensitivityRow> = rows.iter().filter(|s| s.metric == metric.name).collect();
        if mine.is_empty() {
            continue;
        }
        out.push_str(&format!("  {}\n", metric.name));
        let mut fractions: Vec<&Option<String>> = Vec::new();
        for s in &mine {
            if !fractions.contains(&&s.fraction) {
                fractions.push(&s.fraction);
            }
        }
        for f in fractions {
            let name = f.as_deref().unwrap_or("all");
            let mut parts = Vec::new();
            for s in mine.iter().filter(|s| &s.fraction == f) {
                parts.push(match s.measure {
                    Measure::Range => format!(
                        "at reference {}, across the sweep {} … {} ({})",
                        sig4(s.reference),
                        sig4(s.low),
                        sig4(s.high),
                        pct2(s.change_pct)
                    ),
                    Measure::Alone => format!(
                        "{} alone {} ({})",
                        s.parameter.as_deref().unwrap_or(""),
                        sig4(s.change),
                        pct2(s.change_pct)
                    ),
                    Measure::Finest => format!(
                        "{} {} ({}, {})",
                        s.at.split(" at ").next().unwrap_or(""),
                        sig4(s.change),
                        pct2(s.change_pct),
                        if s.converged == Some(true) {
                            format!("converged within {}", pct2(100.0 * s.rtol.unwrap_or(0.0)))
                        } else {
                            format!(
                                "NOT CONVERGED: over {}",
                                pct2(100.0 * s.rtol.unwrap_or(0.0))
                            )
                        }
                    ),
                });
            }
            out.push_str(&format!("    {name:<12} {}\n", parts.join("; ")));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sweep::metric::Metric;
    use crate::sweep::results::Dimension;
    use crate::sweep::table::PointRow;
    use serde_json::json;

    /// A 3 × 3 grid of threshold × views with a closed-form metric per fraction:
    /// a·(1 + 0.01·(t − 40)) · (1 + 10/views): the threshold moves it by ±10 % of a,
    /// the bank by 10/views.
    fn grid() -> (Vec<Dimension>, Vec<Metric>, Vec<PointRow>) {
        let dims = vec![
            Dimension {
                name: "track.threshold".into(),
                label: "t".into(),
                resolution: None,
            },
            Dimension {
                name: "views.views".into(),
                label: "N".into(),
                resolution: Some(Finer::Larger),
            },
        ];
        let metrics = vec![Metric::parse("d.cd_mean").unwrap()];
        let f = |a: f64, t: f64, n: f64| a * (1.0 + 0.01 * (t - 40.0)) * (1.0 + 10.0 / n);
        let mut points = Vec::new();
        for t in [30.0, 40.0, 50.0] {
            for n in [500.0, 2000.0, 10000.0] {
                points.push(PointRow {
                    values: vec![json!(t as i64), json!(n as i64)],
                    status: "ok".into(),
                    metrics: vec![Some(
                        [
                            (Some("foils".to_string()), f(2.0, t, n)),
                            (Some("model".to_string()), f(1.0, t, n)),
                        ]
                        .into(),
                    )],
                });
            }
        }
        (dims, metrics, points)
    }

    #[test]
    fn ranges_and_single_parameter_changes_follow_the_closed_form() {
        let (dims, metrics, points) = grid();
        let r = SweepResults {
            dims: &dims,
            metrics: &metrics,
            points: &points,
            reference: 4,
        };
        assert_eq!(r.reference_label(), "track.threshold=40, views.views=2000");
        let rows = sensitivity(&r, 0.001);
        // Per fraction: range, threshold alone, views alone, views finest.
        assert_eq!(rows.len(), 2 * 4);
        let get = |f: &str, m: Measure, p: Option<&str>| {
            rows.iter()
                .find(|s| {
                    s.fraction.as_deref() == Some(f)
                        && s.measure == m
                        && s.parameter.as_deref() == p
                })
                .unwrap()
                .clone()
        };
        let a = 2.0;
        let range = get("foils", Measure::Range, None);
        let (lo, hi) = (
            a * 0.9 * (1.0 + 10.0 / 10000.0),
            a * 1.1 * (1.0 + 10.0 / 500.0),
        );
        assert!((range.low - lo).abs() < 1e-12 && (range.high - hi).abs() < 1e-12);
        let reference = a * (1.0 + 10.0 / 2000.0);
        assert!((range.reference - reference).abs() < 1e-12);
        assert!((range.change_pct - 100.0 * (hi - lo) / reference).abs() < 1e-9);
        // The threshold moves it most where the bank is coarsest: 0.2·a·(1 + 10/500).
        let t = get("foils", Measure::Alone, Some("track.threshold"));
        assert!(
            (t.change - 0.2 * a * (1.0 + 10.0 / 500.0)).abs() < 1e-12,
            "{t:?}"
        );
        assert_eq!(t.at, "views.views=500");
        // The bank moves it most at the highest threshold: a·1.1·(10/500 − 10/10000).
        let n = get("foils", Measure::Alone, Some("views.views"));
        assert!((n.change - a * 1.1 * (10.0 / 500.0 - 10.0 / 10000.0)).abs() < 1e-12);
        assert_eq!(n.at, "track.threshold=50");
        // Between N = 2000 and 10000: (10/10000 − 10/2000)/(1 + 10/10000) = −0.3996 %, the
        // same in every group (the factors separate), so over the 0.1 % tolerance.
        let c = get("model", Measure::Finest, Some("views.views"));
        let want = 100.0 * (10.0 / 2000.0 - 10.0 / 10000.0) / (1.0 + 10.0 / 10000.0);
        assert!((c.change_pct - want).abs() < 1e-9, "{c:?}");
        assert!(c.change < 0.0);
        assert_eq!(c.converged, Some(false));
        assert!(c.at.starts_with("views.views=2000→10000"), "{}", c.at);
        let loose = sensitivity(&r, 0.005);
        assert!(
            loose
                .iter()
                .filter(|s| s.measure == Measure::Finest)
                .all(|s| s.converged == Some(true))
        );
        let text = summary_text(&r, &rows);
        assert!(text.contains("NOT CONVERGED"), "{text}");
        assert!(text.contains("track.threshold alone"), "{text}");
        let df = sensitivity_table(&rows).unwrap();
        assert_eq!(df.height(), 8);
    }

    #[test]
    fn smaller_is_finer_and_missing_points_are_skipped() {
        let dims = vec![Dimension {
            name: "mesh.spacing_mm".into(),
            label: "h".into(),
            resolution: Some(Finer::Smaller),
        }];
        let metrics = vec![Metric::parse("d.v").unwrap()];
        let point = |h: f64, v: Option<f64>| PointRow {
            values: vec![json!(h)],
            status: if v.is_some() {
                "ok".into()
            } else {
                "failed: x".into()
            },
            metrics: vec![v.map(|v| [(None, v)].into())],
        };
        let points = vec![
            point(4.0, Some(1.2)),
            point(2.0, Some(1.05)),
            point(1.0, Some(1.0)),
            point(0.5, None),
        ];
        let r = SweepResults {
            dims: &dims,
            metrics: &metrics,
            points: &points,
            reference: 0,
        };
        let rows = sensitivity(&r, 0.1);
        let c = rows.iter().find(|s| s.measure == Measure::Finest);
        // 0.5 has no value: there is no pair at the two finest settings (0.5, 1.0).
        assert!(c.is_none(), "{rows:?}");
        let range = rows.iter().find(|s| s.measure == Measure::Range).unwrap();
        assert_eq!(
            (range.low, range.high, range.fraction.clone()),
            (1.0, 1.2, None)
        );
        let points = &points[..3];
        let r = SweepResults {
            dims: &dims,
            metrics: &metrics,
            points,
            reference: 0,
        };
        let rows = sensitivity(&r, 0.1);
        let c = rows.iter().find(|s| s.measure == Measure::Finest).unwrap();
        assert_eq!((c.low, c.high), (1.05, 1.0));
        assert!((c.change_pct - 5.0).abs() < 1e-9);
        assert_eq!(c.converged, Some(true));
        assert_eq!(c.at, "mesh.spacing_mm=2.0→1.0");
    }
}
