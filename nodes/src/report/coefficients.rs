//! The coefficient part of `validation.json` (paper §4.1: the sphere's drag coefficient,
//! 0.48 measured against 0.47): the measured c_D of a falling sphere against the
//! simulator's c_D of the same frames.

use std::collections::BTreeMap;

use serde_json::{Value, json};

use dragflow_engine::NodeError;

use crate::table::Columns;

/// `sphere_cd_*` keys from the sphere's coefficients and its drop's truth, joined by
/// frame: mean and median of the measured c_D over the frames that have one, the truth's
/// mean over the same frames, the deviation, and how many frames were used and skipped.
pub fn sphere_drag(
    coeffs: &Columns,
    truth: &Columns,
) -> Result<BTreeMap<String, Value>, NodeError> {
    let (frames, valid, cd) = (coeffs.i64("frame")?, coeffs.valid()?, coeffs.f64("cd")?);
    let truth_cd: BTreeMap<i64, f64> = truth
        .i64("frame")?
        .into_iter()
        .zip(truth.f64("cd")?)
        .collect();
    let (mut measured, mut reference) = (Vec::new(), Vec::new());
    let mut skipped = 0usize;
    for k in 0..frames.len() {
        match (valid[k] && cd[k].is_finite(), truth_cd.get(&frames[k])) {
            (true, Some(&t)) if t.is_finite() => {
                measured.push(cd[k]);
                reference.push(t);
            }
            _ => skipped += 1,
        }
    }
    if measured.is_empty() {
        return Err(NodeError::new(format!(
            "{}: no frame with a drag coefficient and a true one",
            coeffs.origin
        )));
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let (m, t) = (mean(&measured), mean(&reference));
    let mut sorted = measured.clone();
    sorted.sort_by(f64::total_cmp);
    let n = sorted.len();
    let median = if n % 2 == 1 {
        sorted[n / 2]
    } else {
        (sorted[n / 2 - 1] + sorted[n / 2]) / 2.0
    };
    let mut out = BTreeMap::new();
    out.insert("sphere_cd_mean".into(), json!(m));
    out.insert("sphere_cd_median".into(), json!(median));
    out.insert("sphere_cd_truth".into(), json!(t));
    out.insert("sphere_cd_dev_pct".into(), json!((m - t).abs() / t * 100.0));
    out.insert("sphere_cd_frames".into(), json!(n));
    out.insert("sphere_cd_frames_skipped".into(), json!(skipped));
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use polars::prelude::Column;

    fn table(cols: Vec<Column>) -> Columns {
        Columns::from_columns(cols, "test").unwrap()
    }

    #[test]
    fn mean_deviation_and_counts() {
        // Frames 0..5 measured; frame 2 invalid, frame 4 NaN, frame 5 has no truth.
        let coeffs = table(vec![
            Column::new("frame".into(), vec![0i64, 1, 2, 3, 4, 5]),
            Column::new("valid".into(), vec![true, true, false, true, true, true]),
            Column::new("cd".into(), vec![0.50, 0.46, 9.0, 0.48, f64::NAN, 0.40]),
        ]);
        let truth = table(vec![
            Column::new("frame".into(), vec![0i64, 1, 2, 3, 4]),
            Column::new("cd".into(), vec![0.47, 0.47, 0.47, 0.47, 0.47]),
        ]);
        let k = sphere_drag(&coeffs, &truth).unwrap();
        assert!((k["sphere_cd_mean"].as_f64().unwrap() - 0.48).abs() < 1e-12);
        assert!((k["sphere_cd_median"].as_f64().unwrap() - 0.48).abs() < 1e-12);
        assert!((k["sphere_cd_truth"].as_f64().unwrap() - 0.47).abs() < 1e-12);
        let dev = k["sphere_cd_dev_pct"].as_f64().unwrap();
        assert!((dev - 0.01 / 0.47 * 100.0).abs() < 1e-9, "{dev}");
        assert_eq!(k["sphere_cd_frames"], json!(3));
        assert_eq!(k["sphere_cd_frames_skipped"], json!(3));
        // Nothing usable: an error naming the input.
        let none = table(vec![
            Column::new("frame".into(), vec![7i64]),
            Column::new("valid".into(), vec![true]),
            Column::new("cd".into(), vec![0.5]),
        ]);
        assert!(
            sphere_drag(&none, &truth)
                .unwrap_err()
                .to_string()
                .contains("test")
        );
    }
}
