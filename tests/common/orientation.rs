//! Orientation and flow-area figures recomputed from exported tables (`show --out`),
//! independently of the report's code.

use std::collections::BTreeMap;

use nalgebra::{Matrix3, Quaternion, UnitQuaternion, Vector3};

use super::Project;

/// Exports `id` of `p.toml` and returns its rows.
pub fn rows(p: &Project, id: &str) -> Vec<BTreeMap<String, String>> {
    rows_of(p, "p.toml", id)
}

/// Exports `id` of `pipeline` and returns its rows.
pub fn rows_of(p: &Project, pipeline: &str, id: &str) -> Vec<BTreeMap<String, String>> {
    let dir = format!("out/{id}");
    let r = p.dragflow(&["show", pipeline, id, "--out", &dir]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    p.csv_rows(&format!("{dir}/table.csv"))
}

pub fn num(r: &BTreeMap<String, String>, k: &str) -> f64 {
    r[k].parse().unwrap_or(f64::NAN)
}

pub fn quat(r: &BTreeMap<String, String>) -> Option<UnitQuaternion<f64>> {
    let q = Quaternion::new(num(r, "qw"), num(r, "qx"), num(r, "qy"), num(r, "qz"));
    q.coords
        .iter()
        .all(|c| c.is_finite())
        .then(|| UnitQuaternion::from_quaternion(q))
}

pub fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    assert!(n > 0);
    if n % 2 == 1 {
        v[n / 2]
    } else {
        (v[n / 2 - 1] + v[n / 2]) / 2.0
    }
}

/// The angle between two orientations modulo the cube's rotations, computed here on
/// its own: the smallest angle of R_true⁻¹ R_meas S over the 24 rotations S that map
/// the axes onto ± axes.
pub fn cube_error_deg(t: &UnitQuaternion<f64>, m: &UnitQuaternion<f64>) -> f64 {
    let rel = (t.inverse() * m).to_rotation_matrix().into_inner();
    let mut best = f64::INFINITY;
    for a in 0..3 {
        for b in 0..3 {
            if a == b {
                continue;
            }
            for sa in [-1.0, 1.0] {
                for sb in [-1.0, 1.0] {
                    let (ea, eb) = (Vector3::ith(a, sa), Vector3::ith(b, sb));
                    let s = Matrix3::from_columns(&[ea, eb, ea.cross(&eb)]);
                    let c = (((rel * s).trace() - 1.0) / 2.0).clamp(-1.0, 1.0);
                    best = best.min(c.acos().to_degrees());
                }
            }
        }
    }
    best
}

/// Median orientation error (cube symmetry or the cylinder's axis) from the exported
/// orientation and truth tables, and the number of matched frames.
pub fn orientation_from_tables(
    orient: &[BTreeMap<String, String>],
    truth: &[BTreeMap<String, String>],
    cube: bool,
) -> (f64, usize) {
    let by_frame: BTreeMap<String, &BTreeMap<String, String>> =
        truth.iter().map(|r| (r["frame"].clone(), r)).collect();
    let errs: Vec<f64> = orient
        .iter()
        .filter(|r| r["valid"] == "true")
        .filter_map(|r| Some((quat(r)?, quat(by_frame.get(&r["frame"])?)?)))
        .map(|(m, t)| {
            if cube {
                cube_error_deg(&t, &m)
            } else {
                (t * Vector3::z())
                    .dot(&(m * Vector3::z()))
                    .abs()
                    .min(1.0)
                    .acos()
                    .to_degrees()
            }
        })
        .collect();
    let n = errs.len();
    (median(errs), n)
}

/// Per matched frame: (frame, |flow area − true| / true in %), from the exported tables.
pub fn flow_errors(
    flow: &[BTreeMap<String, String>],
    truth: &[BTreeMap<String, String>],
    column: &str,
) -> Vec<(String, f64)> {
    let by_frame: BTreeMap<String, f64> = truth
        .iter()
        .map(|r| (r["frame"].clone(), num(r, "flow_area_m2")))
        .collect();
    flow.iter()
        .filter(|r| r["valid"] == "true")
        .map(|r| {
            let t = by_frame[&r["frame"]];
            (r["frame"].clone(), (num(r, column) - t).abs() / t * 100.0)
        })
        .collect()
}

/// Median |flow area − true| / true from the exported tables, %.
pub fn flow_from_tables(
    flow: &[BTreeMap<String, String>],
    truth: &[BTreeMap<String, String>],
    column: &str,
) -> f64 {
    median(
        flow_errors(flow, truth, column)
            .into_iter()
            .map(|(_, e)| e)
            .collect(),
    )
}
