//! The tracking part of `validation.json`: the static sphere's depths (paper Table 2)
//! and the falling sphere's terminal velocity and velocity error (Table 3), against the
//! simulator's truth. Every mean comes with the count of what it used and of what it
//! could not use, so that a frame or a depth the measurement lost never improves a
//! figure unnoticed.

use std::collections::BTreeMap;

use serde_json::{Value, json};

use dragflow_engine::NodeError;

use crate::table::Columns;

/// Track rows joined to truth rows by frame number: (track row, truth row).
fn join(track: &Columns, truth: &Columns) -> Result<Vec<(usize, usize)>, NodeError> {
    let by_frame = truth.row_of_frame()?;
    Ok(track
        .i64("frame")?
        .into_iter()
        .enumerate()
        .filter_map(|(k, f)| by_frame.get(&f).map(|&j| (k, j)))
        .collect())
}

/// A true depth as an exact group key (µm), so that frames at one depth group together.
fn depth_key(y_m: f64) -> i64 {
    (y_m * 1e6).round() as i64
}

/// The mean of every value, NaN included: unlike [`crate::stats::mean`], a frame
/// without a truth value (c_D is NaN where the silhouette area is 0) must make the figure
/// NaN rather than drop out, so that the measured and the true means stay over the same
/// frames.
fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

/// `position_*` keys: per true depth of the static sphere (the truth's depths, whether
/// or not the track has a row for them) the mean measured depth over its valid frames
/// and its deviation; `position_mean_dev_pct` is the mean deviation over the depths
/// that have one, beside `position_depths_used`, `position_depths_missing` (depths
/// without a single valid frame, listed in `position_depths_missing_mm`) and the
/// frame counts. A missing depth is a failed check, not a smaller average.
pub fn position(track: &Columns, truth: &Columns) -> Result<BTreeMap<String, Value>, NodeError> {
    let (valid, y) = (track.valid()?, track.f64("y_m")?);
    let y_true = truth.f64("y_m")?;
    // depth key -> (true depth, measured values, truth frames)
    let mut groups: BTreeMap<i64, (f64, Vec<f64>, usize)> = BTreeMap::new();
    for &t in &y_true {
        if !t.is_finite() || t <= 0.0 {
            return Err(NodeError::new(format!(
                "{}: true depth {t} m is not a positive number",
                truth.origin
            )));
        }
        groups.entry(depth_key(t)).or_insert((t, Vec::new(), 0)).2 += 1;
    }
    let mut frames_valid = 0usize;
    for (k, j) in join(track, truth)? {
        if valid[k] && y[k].is_finite() {
            frames_valid += 1;
            if let Some(g) = groups.get_mut(&depth_key(y_true[j])) {
                g.1.push(y[k]);
            }
        }
    }
    let mut rows = Vec::new();
    let (mut devs, mut missing) = (Vec::new(), Vec::new());
    for (truth_y, measured, frames) in groups.values() {
        if measured.is_empty() {
            missing.push(json!(truth_y * 1e3));
            rows.push(json!({"true_depth_mm": truth_y * 1e3, "measured_depth_mm": null, "deviation_pct": null,
                             "frames": frames, "valid_frames": 0}));
            continue;
        }
        let m = mean(measured);
        let dev = (m - truth_y).abs() / truth_y * 100.0;
        devs.push(dev);
        rows.push(json!({"true_depth_mm": truth_y * 1e3, "measured_depth_mm": m * 1e3, "deviation_pct": dev,
                         "frames": frames, "valid_frames": measured.len()}));
    }
    if devs.is_empty() {
        return Err(NodeError::new(format!(
            "{}: no valid frame at any of the {} depths",
            track.origin,
            groups.len()
        )));
    }
    let mut out = BTreeMap::new();
    out.insert("position_table".into(), Value::Array(rows));
    out.insert("position_mean_dev_pct".into(), json!(mean(&devs)));
    out.insert("position_depths_used".into(), json!(devs.len()));
    out.insert("position_depths_missing".into(), json!(missing.len()));
    out.insert("position_depths_missing_mm".into(), Value::Array(missing));
    out.insert("position_frames".into(), json!(y_true.len()));
    out.insert("position_frames_valid".into(), json!(frames_valid));
    Ok(out)
}

/// What the terminal-velocity reference √(2mg/(ρ·A·c_D)) is computed from.
#[derive(Clone, Debug, PartialEq)]
pub struct ReferenceInputs {
    /// The particle's mass, kg (the simulated particle's truth, or a parameter where
    /// no simulated particle is connected).
    pub mass_kg: f64,
    /// Where `mass_kg` came from, for the report.
    pub mass_source: String,
    /// Air density, kg/m³.
    pub rho_kg_m3: f64,
    /// Gravity, m/s².
    pub g_mps2: f64,
    /// Stated values to check against the truth (0: not stated): diameter in mm and
    /// drag coefficient. A stated value that disagrees with the truth by more than
    /// `STATED_TOLERANCE` is refused rather than used.
    pub stated_diameter_mm: f64,
    /// See `stated_diameter_mm`.
    pub stated_cd: f64,
    /// The particle's largest extent, mm, where its truth is known (the diameter of a
    /// sphere), for the check of `stated_diameter_mm`.
    pub true_diameter_mm: Option<f64>,
}

/// Relative disagreement between a stated reference input and the truth that is
/// refused (the truth's flow area is rasterised and its mesh faceted: 1 %).
pub const STATED_TOLERANCE: f64 = 0.01;

/// `terminal_velocity_*` and `velocity_rms_error_mps` keys of the falling sphere. The
/// frames are those of the truth within `max_depth_m` (the true depth decides, so a
/// frame the tracker lost or misplaced is counted as skipped, never silently left
/// out). The measured terminal velocity is the mean fitted v_y over them; it is
/// compared with the reference √(2mg/(ρ·A·c_D)), A·c_D the truth's mean over the same
/// frames (`terminal_velocity_dev_pct`; the checked c_D is the truth's mean over them
/// too), and with the simulator's mean v_y over the same frames
/// (`terminal_velocity_truth_dev_pct`).
pub fn velocity(
    r: &ReferenceInputs,
    max_depth_m: f64,
    track: &Columns,
    truth: &Columns,
) -> Result<BTreeMap<String, Value>, NodeError> {
    let valid = track.valid()?;
    let cols = |t: &Columns, names: [&str; 3]| -> Result<Vec<Vec<f64>>, NodeError> {
        names.iter().map(|c| t.f64(c)).collect()
    };
    let fit = cols(track, ["vx_mps", "vy_mps", "vz_mps"])?;
    let raw = cols(track, ["vx_ptv_mps", "vy_ptv_mps", "vz_ptv_mps"])?;
    let tru = cols(truth, ["vx_mps", "vy_mps", "vz_mps"])?;
    let (y_true, area, cd) = (
        truth.f64("y_m")?,
        truth.f64("flow_area_m2")?,
        truth.f64("cd")?,
    );
    let in_range: Vec<usize> = (0..y_true.len())
        .filter(|&j| y_true[j] <= max_depth_m)
        .collect();
    if in_range.is_empty() {
        return Err(NodeError::new(format!(
            "{}: no frame of the truth within max_depth_m = {max_depth_m} m",
            truth.origin
        )));
    }
    let track_row: BTreeMap<usize, usize> = join(track, truth)?
        .into_iter()
        .map(|(k, j)| (j, k))
        .collect();
    let (mut vy, mut vy_true, mut area_cd) = (Vec::new(), Vec::new(), Vec::new());
    let mut used_cd = Vec::new();
    let (mut e_fit, mut e_ptv) = (0.0, 0.0);
    let mut n_both = 0usize;
    for &j in &in_range {
        let Some(&k) = track_row.get(&j).filter(|&&k| valid[k]) else {
            continue;
        };
        if fit[1][k].is_finite() {
            vy.push(fit[1][k]);
            vy_true.push(tru[1][j]);
            area_cd.push(area[j] * cd[j]);
            used_cd.push(cd[j]);
        }
        let err = |v: &[Vec<f64>]| (0..3).map(|a| (v[a][k] - tru[a][j]).powi(2)).sum::<f64>();
        let (ef, ep) = (err(&fit), err(&raw));
        if ef.is_finite() && ep.is_finite() {
            e_fit += ef;
            e_ptv += ep;
            n_both += 1;
        }
    }
    if vy.is_empty() || n_both == 0 {
        return Err(NodeError::new(format!(
            "{}: no valid frame with a velocity among the {} frames within max_depth_m = {max_depth_m} m",
            track.origin,
            in_range.len()
        )));
    }
    // Both truth quantities over the frames used, as the measured mean is.
    let (true_cd, true_area_cd) = (mean(&used_cd), mean(&area_cd));
    check_stated("cd", r.stated_cd, true_cd, "the truth's mean c_D")?;
    if let Some(d) = r.true_diameter_mm {
        check_stated(
            "diameter_mm",
            r.stated_diameter_mm,
            d,
            "the simulated particle's diameter (mm)",
        )?;
    }
    let reference = (2.0 * r.mass_kg * r.g_mps2 / (r.rho_kg_m3 * true_area_cd)).sqrt();
    let (measured, truth_v) = (mean(&vy), mean(&vy_true));
    let (rms_fit, rms_ptv) = (
        (e_fit / n_both as f64).sqrt(),
        (e_ptv / n_both as f64).sqrt(),
    );
    let frames = in_range.len();
    let mut out = BTreeMap::new();
    out.insert("terminal_velocity_mps".into(), json!(measured));
    out.insert("terminal_velocity_reference_mps".into(), json!(reference));
    out.insert(
        "terminal_velocity_reference_inputs".into(),
        json!({"mass_g": r.mass_kg * 1e3, "mass_source": r.mass_source, "area_cd_mm2": true_area_cd * 1e6,
               "cd": true_cd, "rho_air_kg_m3": r.rho_kg_m3, "g_mps2": r.g_mps2}),
    );
    out.insert("terminal_velocity_truth_mps".into(), json!(truth_v));
    out.insert(
        "terminal_velocity_dev_pct".into(),
        json!((measured - reference).abs() / reference * 100.0),
    );
    out.insert(
        "terminal_velocity_truth_dev_pct".into(),
        json!((measured - truth_v).abs() / truth_v.abs() * 100.0),
    );
    out.insert("terminal_velocity_frames".into(), json!(vy.len()));
    out.insert(
        "terminal_velocity_frames_skipped".into(),
        json!(frames - vy.len()),
    );
    out.insert(
        "velocity_rms_error_mps".into(),
        json!({"ptv": rms_ptv, "fit": rms_fit, "ptv_over_fit": rms_ptv / rms_fit, "frames": n_both,
               "frames_skipped": frames - n_both}),
    );
    Ok(out)
}

/// Refuses a stated reference input (`name` = `stated`, 0 = not stated) that
/// disagrees with the truth's `truth` by more than `STATED_TOLERANCE`.
pub(super) fn check_stated(
    name: &str,
    stated: f64,
    truth: f64,
    what: &str,
) -> Result<(), NodeError> {
    if stated != 0.0 && ((stated - truth) / truth).abs() > STATED_TOLERANCE {
        return Err(NodeError::new(format!(
            "{name} = {stated} disagrees with {what}, {truth:.6}: the reference is taken from the \
             simulated truth; remove {name} or correct it"
        )));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use polars::prelude::Column;

    fn table(cols: Vec<Column>) -> Columns {
        Columns::from_columns(cols, "test").unwrap()
    }

    fn f(name: &str, v: Vec<f64>) -> Column {
        Column::new(name.into(), v)
    }

    /// Static truth: depths 1 m (frames 0, 1), 2 m (2, 3), 4 m (4, 5).
    fn static_truth() -> Columns {
        table(vec![
            Column::new("frame".into(), vec![0i64, 1, 2, 3, 4, 5]),
            f("y_m", vec![1.0, 1.0, 2.0, 2.0, 4.0, 4.0]),
        ])
    }

    fn num(v: &BTreeMap<String, Value>, k: &str) -> f64 {
        v[k].as_f64()
            .unwrap_or_else(|| panic!("{k}: {:?}", v.get(k)))
    }

    #[test]
    fn position_deviation_is_the_mean_over_depths_of_the_mean_per_depth() {
        // 1 m: 1.01 and 1.03 → 1.02 (2 %); 2 m: 1.99, 1.97 → 1.98 (1 %); 4 m: 4.0 (0 %).
        let track = table(vec![
            Column::new("frame".into(), vec![0i64, 1, 2, 3, 4, 5]),
            Column::new("valid".into(), vec![true; 6]),
            f("y_m", vec![1.01, 1.03, 1.99, 1.97, 4.0, 4.0]),
        ]);
        let v = position(&track, &static_truth()).unwrap();
        assert!((num(&v, "position_mean_dev_pct") - 1.0).abs() < 1e-9);
        assert_eq!(v["position_depths_used"], 3);
        assert_eq!(v["position_depths_missing"], 0);
        let rows = v["position_table"].as_array().unwrap();
        assert!((rows[0]["measured_depth_mm"].as_f64().unwrap() - 1020.0).abs() < 1e-9);
        assert!((rows[1]["deviation_pct"].as_f64().unwrap() - 1.0).abs() < 1e-9);
    }

    #[test]
    fn a_lost_depth_is_counted_not_dropped() {
        // 4 m has no valid frame (one invalid row, one row absent from the track); the
        // 2 m depth keeps only its valid frame.
        let track = table(vec![
            Column::new("frame".into(), vec![0i64, 1, 2, 3, 4]),
            Column::new("valid".into(), vec![true, true, true, false, false]),
            f("y_m", vec![1.02, 1.02, 2.04, 9.0, f64::NAN]),
        ]);
        let v = position(&track, &static_truth()).unwrap();
        assert!((num(&v, "position_mean_dev_pct") - 2.0).abs() < 1e-9);
        assert_eq!(v["position_depths_used"], 2);
        assert_eq!(v["position_depths_missing"], 1);
        assert_eq!(v["position_depths_missing_mm"], json!([4000.0]));
        assert_eq!(v["position_frames"], 6);
        assert_eq!(v["position_frames_valid"], 3);
        assert_eq!(v["position_table"][2]["valid_frames"], 0);
        assert_eq!(v["position_table"][2]["frames"], 2);
    }

    #[test]
    fn no_valid_frame_at_all_is_an_error() {
        let track = table(vec![
            Column::new("frame".into(), vec![0i64]),
            Column::new("valid".into(), vec![false]),
            f("y_m", vec![f64::NAN]),
        ]);
        let e = position(&track, &static_truth()).unwrap_err();
        assert!(
            e.to_string()
                .contains("no valid frame at any of the 3 depths"),
            "{e}"
        );
    }

    #[test]
    fn a_frame_twice_in_the_truth_is_an_error_not_a_silent_choice() {
        let truth = table(vec![
            Column::new("frame".into(), vec![0i64, 1, 1]),
            f("y_m", vec![1.0, 1.0, 2.0]),
        ]);
        let track = table(vec![
            Column::new("frame".into(), vec![0i64, 1]),
            Column::new("valid".into(), vec![true; 2]),
            f("y_m", vec![1.0, 1.0]),
        ]);
        let e = position(&track, &truth).unwrap_err();
        assert!(
            e.to_string()
                .contains("frame 1 appears twice (rows 1 and 2)"),
            "{e}"
        );
    }

    /// A falling truth of 5 frames at 0.5 m steps, v_y = 4 m/s, A·c_D = 2e-4 m².
    fn falling_truth() -> Columns {
        let n = 5;
        table(vec![
            Column::new("frame".into(), (0..n as i64).collect::<Vec<_>>()),
            f("y_m", (0..n).map(|k| 0.5 + 0.5 * k as f64).collect()),
            f("vx_mps", vec![0.0; n]),
            f("vy_mps", vec![4.0; n]),
            f("vz_mps", vec![0.0; n]),
            f("flow_area_m2", vec![5e-4; n]),
            f("cd", vec![0.4; n]),
        ])
    }

    fn falling_track(vy: Vec<f64>, vy_ptv: Vec<f64>, valid: Vec<bool>) -> Columns {
        let n = vy.len();
        table(vec![
            Column::new("frame".into(), (0..n as i64).collect::<Vec<_>>()),
            Column::new("valid".into(), valid),
            f("vx_mps", vec![0.0; n]),
            f("vy_mps", vy),
            f("vz_mps", vec![0.0; n]),
            f("vx_ptv_mps", vec![0.0; n]),
            f("vy_ptv_mps", vy_ptv),
            f("vz_ptv_mps", vec![0.0; n]),
        ])
    }

    fn inputs(mass_kg: f64) -> ReferenceInputs {
        ReferenceInputs {
            mass_kg,
            mass_source: "test".into(),
            rho_kg_m3: 1.25,
            g_mps2: 10.0,
            stated_diameter_mm: 0.0,
            stated_cd: 0.0,
            true_diameter_mm: None,
        }
    }

    #[test]
    fn terminal_velocity_against_the_reference_and_the_truth() {
        // Reference √(2 · 2e-4 kg · 10 / (1.25 · 2e-4)) = 4 m/s exactly.
        // Frames 0..3 within 2 m; measured 4.1, 3.9, 4.2, 4.2 → 4.1 (2.5 %); the
        // frame at 2.5 m is out of range whatever it says.
        let track = falling_track(
            vec![4.1, 3.9, 4.2, 4.2, 99.0],
            vec![4.3, 3.7, 4.4, 4.4, 99.0],
            vec![true; 5],
        );
        let v = velocity(&inputs(2e-4), 2.0, &track, &falling_truth()).unwrap();
        assert!((num(&v, "terminal_velocity_reference_mps") - 4.0).abs() < 1e-12);
        assert!((num(&v, "terminal_velocity_mps") - 4.1).abs() < 1e-12);
        assert!((num(&v, "terminal_velocity_dev_pct") - 2.5).abs() < 1e-9);
        assert!((num(&v, "terminal_velocity_truth_dev_pct") - 2.5).abs() < 1e-9);
        assert_eq!(v["terminal_velocity_frames"], 4);
        assert_eq!(v["terminal_velocity_frames_skipped"], 0);
        // Fit errors 0.1, 0.1, 0.2, 0.2 → RMS √(0.1/4); ptv errors 0.3, 0.3, 0.4, 0.4.
        let rms = &v["velocity_rms_error_mps"];
        assert!((rms["fit"].as_f64().unwrap() - (0.1f64 / 4.0).sqrt()).abs() < 1e-12);
        assert!((rms["ptv"].as_f64().unwrap() - (0.5f64 / 4.0).sqrt()).abs() < 1e-12);
        let inputs = &v["terminal_velocity_reference_inputs"];
        assert!((inputs["area_cd_mm2"].as_f64().unwrap() - 200.0).abs() < 1e-9);
    }

    #[test]
    fn frames_the_tracker_lost_are_skipped_and_counted() {
        // Frame 1 invalid, frame 2 without a fitted velocity, frame 3 absent.
        let track = falling_track(
            vec![4.2, 0.0, f64::NAN],
            vec![4.4, 0.0, 4.0],
            vec![true, false, true],
        );
        let v = velocity(&inputs(2e-4), 2.0, &track, &falling_truth()).unwrap();
        assert!((num(&v, "terminal_velocity_mps") - 4.2).abs() < 1e-12);
        assert_eq!(v["terminal_velocity_frames"], 1);
        assert_eq!(v["terminal_velocity_frames_skipped"], 3);
        assert_eq!(v["velocity_rms_error_mps"]["frames"], 1);
        assert_eq!(v["velocity_rms_error_mps"]["frames_skipped"], 3);
    }

    #[test]
    fn stated_inputs_that_disagree_with_the_truth_are_refused() {
        let track = falling_track(vec![4.0; 4], vec![4.0; 4], vec![true; 4]);
        let mut r = inputs(2e-4);
        r.stated_cd = 0.47;
        let e = velocity(&r, 2.0, &track, &falling_truth()).unwrap_err();
        assert!(e.to_string().contains("cd = 0.47 disagrees"), "{e}");
        r.stated_cd = 0.401;
        assert!(velocity(&r, 2.0, &track, &falling_truth()).is_ok());
        r.true_diameter_mm = Some(25.0);
        r.stated_diameter_mm = 30.0;
        let e = velocity(&r, 2.0, &track, &falling_truth()).unwrap_err();
        assert!(e.to_string().contains("diameter_mm = 30 disagrees"), "{e}");
    }
}
