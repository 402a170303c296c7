//! Orientation and flow-area figures against the simulator's truth (matching issue):
//! per shape, method and bank size, the median angle between the matched and the true
//! rotation modulo the shape's symmetry, and the median flow-area error.

use std::collections::BTreeMap;

use nalgebra::{Matrix3, Quaternion, UnitQuaternion, Vector3};
use serde_json::{Value, json};

use dragflow_engine::NodeError;

use crate::stats::median;
use crate::table::Columns;

/// Rotational symmetry of a validation shape.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Symmetry {
    /// The cube's 24 proper rotations.
    Cube,
    /// A cylinder along body z: only the axis counts, either way round.
    Axis,
}

/// The 24 rotations that map a cube onto itself (signed permutation matrices, det +1).
pub fn cube_group() -> Vec<Matrix3<f64>> {
    let perms = [
        [0, 1, 2],
        [0, 2, 1],
        [1, 0, 2],
        [1, 2, 0],
        [2, 0, 1],
        [2, 1, 0],
    ];
    let mut out = Vec::new();
    for p in perms {
        for signs in 0..8 {
            let mut m = Matrix3::zeros();
            for (r, &c) in p.iter().enumerate() {
                m[(r, c)] = if signs >> r & 1 == 1 { -1.0 } else { 1.0 };
            }
            if m.determinant() > 0.0 {
                out.push(m);
            }
        }
    }
    out
}

/// Angle between two orientations (body → world) modulo `sym`, degrees.
pub fn error_deg(
    sym: Symmetry,
    truth: &UnitQuaternion<f64>,
    measured: &UnitQuaternion<f64>,
) -> f64 {
    match sym {
        Symmetry::Axis => {
            let (a, b) = (truth * Vector3::z(), measured * Vector3::z());
            a.dot(&b).abs().clamp(0.0, 1.0).acos().to_degrees()
        }
        Symmetry::Cube => {
            let rel = (truth.inverse() * measured)
                .to_rotation_matrix()
                .into_inner();
            cube_group()
                .iter()
                // The angle from the trace, clamped: rounding can push it past ±1.
                .map(|s| {
                    (((rel * s).trace() - 1.0) / 2.0)
                        .clamp(-1.0, 1.0)
                        .acos()
                        .to_degrees()
                })
                .fold(f64::INFINITY, f64::min)
        }
    }
}

fn quats(c: &Columns) -> Result<Vec<Option<UnitQuaternion<f64>>>, NodeError> {
    let q: Vec<Vec<f64>> = ["qw", "qx", "qy", "qz"]
        .iter()
        .map(|n| c.f64(n))
        .collect::<Result<_, _>>()?;
    Ok((0..c.len())
        .map(|k| {
            let v = Quaternion::new(q[0][k], q[1][k], q[2][k], q[3][k]);
            (v.coords.iter().all(|x| x.is_finite()) && v.norm() > 1e-6)
                .then(|| UnitQuaternion::from_quaternion(v))
        })
        .collect())
}

fn first_string(c: &Columns, name: &str) -> String {
    c.df.column(name)
        .ok()
        .and_then(|s| s.str().ok().and_then(|s| s.get(0).map(str::to_string)))
        .unwrap_or_default()
}

fn first_i64(c: &Columns, name: &str) -> i64 {
    c.f64(name)
        .ok()
        .and_then(|v| v.first().copied())
        .filter(|v| v.is_finite())
        .map_or(0, |v| v as i64)
}

/// One orientation table compared with the truth.
#[derive(Clone, Debug)]
pub struct OrientationFigures {
    /// `refined` or `paper`.
    pub method: String,
    /// Views of the bank.
    pub views: i64,
    /// Median error, degrees.
    pub median_deg: Option<f64>,
    /// Frames with an orientation.
    pub matched: usize,
    /// Frames of the table that have a truth row.
    pub frames: usize,
    /// Frames flagged ambiguous.
    pub ambiguous: usize,
}

/// Orientation errors of one table against the truth.
pub fn orientation_figures(
    sym: Symmetry,
    truth: &Columns,
    o: &Columns,
) -> Result<OrientationFigures, NodeError> {
    let truth_q = quats(truth)?;
    let by_frame = truth.row_of_frame()?;
    let (frames, valid, q) = (o.i64("frame")?, o.valid()?, quats(o)?);
    let ambiguous = o.bool("ambiguous").unwrap_or_default();
    let mut errs = Vec::new();
    let mut total = 0;
    let mut amb = 0;
    for k in 0..o.len() {
        let Some(&j) = by_frame.get(&frames[k]) else {
            continue;
        };
        total += 1;
        if let (true, Some(m), Some(t)) = (valid[k], q[k], truth_q[j]) {
            errs.push(error_deg(sym, &t, &m));
            amb += usize::from(ambiguous.get(k).copied().unwrap_or(false));
        }
    }
    Ok(OrientationFigures {
        method: first_string(o, "method"),
        views: first_i64(o, "bank_views"),
        median_deg: median(errs.iter().copied()),
        matched: errs.len(),
        frames: total,
        ambiguous: amb,
    })
}

/// One flow-area table compared with the truth.
#[derive(Clone, Debug)]
pub struct FlowFigures {
    /// Method of the orientations behind it.
    pub method: String,
    /// Views of the bank.
    pub views: i64,
    /// Where the mesh came from (`synth.shape cube`, `mesh.scale …`).
    pub mesh: String,
    /// Median |A − A_true| / A_true of `flow_area_m2`, %.
    pub median_pct: Option<f64>,
    /// The same for eq. 8 (`flow_area_paper_m2`).
    pub median_pct_eq8: Option<f64>,
    /// Frames with a flow area.
    pub frames: usize,
}

/// Flow-area errors of one table against the truth.
pub fn flow_figures(truth: &Columns, f: &Columns) -> Result<FlowFigures, NodeError> {
    let t_area = truth.f64("flow_area_m2")?;
    let by_frame: BTreeMap<i64, usize> = truth
        .i64("frame")?
        .into_iter()
        .enumerate()
        .map(|(k, fr)| (fr, k))
        .collect();
    let (frames, valid) = (f.i64("frame")?, f.valid()?);
    let (a, a8) = (f.f64("flow_area_m2")?, f.f64("flow_area_paper_m2")?);
    let (mut e, mut e8) = (Vec::new(), Vec::new());
    for k in 0..f.len() {
        let Some(&j) = by_frame.get(&frames[k]) else {
            continue;
        };
        if valid[k] && t_area[j] > 0.0 {
            e.push((a[k] - t_area[j]).abs() / t_area[j] * 100.0);
            e8.push((a8[k] - t_area[j]).abs() / t_area[j] * 100.0);
        }
    }
    Ok(FlowFigures {
        method: first_string(f, "method"),
        views: first_i64(f, "bank_views"),
        mesh: first_string(f, "mesh"),
        median_pct: median(e.iter().copied()),
        median_pct_eq8: median(e8.iter().copied()),
        frames: e.len(),
    })
}

/// What one shape's matching produced, port by port.
#[derive(Clone, Debug, Default)]
pub struct ShapeFigures {
    /// The shape (`cube`, `cylinder`).
    pub shape: String,
    /// Refined method, the headline bank.
    pub refined: Option<OrientationFigures>,
    /// The paper's method.
    pub paper: Option<OrientationFigures>,
    /// Refined method on other bank sizes.
    pub sweep: Vec<OrientationFigures>,
    /// Flow areas from `refined`.
    pub flow: Option<FlowFigures>,
    /// Flow areas from `paper`.
    pub flow_paper: Option<FlowFigures>,
    /// Flow areas through the reconstructed mesh.
    pub flow_reconstructed: Option<FlowFigures>,
}

/// The report's keys: headline values are the worst shape's (a shape that lacks a
/// figure makes it null), the sweep over bank sizes, and a table with every row.
pub fn keys(shapes: &[ShapeFigures]) -> BTreeMap<String, Value> {
    let worst = |v: Vec<Option<f64>>| -> Value {
        if v.is_empty() || v.iter().any(Option::is_none) {
            Value::Null
        } else {
            json!(v.into_iter().flatten().fold(f64::NEG_INFINITY, f64::max))
        }
    };
    let mut out = BTreeMap::new();
    let mut table = Vec::new();
    let (mut ref_err, mut pap_err, mut fl, mut fl8, mut flp, mut flr) =
        (vec![], vec![], vec![], vec![], vec![], vec![]);
    let (mut matched, mut frames) = (0usize, 0usize);
    let mut sweep: BTreeMap<i64, Vec<Option<f64>>> = BTreeMap::new();
    for s in shapes {
        if let Some(r) = &s.refined {
            ref_err.push(r.median_deg);
            matched += r.matched;
            frames += r.frames;
        }
        if let Some(p) = &s.paper {
            pap_err.push(p.median_deg);
        }
        for x in s.refined.iter().chain(&s.sweep) {
            sweep.entry(x.views).or_default().push(x.median_deg);
        }
        for x in s.refined.iter().chain(&s.paper).chain(&s.sweep) {
            table.push(json!({"shape": s.shape, "method": x.method, "views": x.views, "orientation_median_err_deg": x.median_deg,
                              "matched_frames": x.matched, "frames": x.frames, "ambiguous_frames": x.ambiguous}));
        }
        if let Some(f) = &s.flow {
            fl.push(f.median_pct);
            fl8.push(f.median_pct_eq8);
        }
        if let Some(f) = &s.flow_paper {
            flp.push(f.median_pct_eq8);
        }
        if let Some(f) = &s.flow_reconstructed {
            flr.push(f.median_pct);
        }
        for x in s
            .flow
            .iter()
            .chain(&s.flow_paper)
            .chain(&s.flow_reconstructed)
        {
            table.push(json!({"shape": s.shape, "method": x.method, "views": x.views, "mesh": x.mesh,
                              "flow_area_median_err_pct": x.median_pct, "flow_area_eq8_median_err_pct": x.median_pct_eq8,
                              "flow_frames": x.frames}));
        }
    }
    out.insert("orientation_median_err_deg".into(), worst(ref_err));
    out.insert("orientation_median_err_deg_paper".into(), worst(pap_err));
    out.insert("flow_area_median_err_pct".into(), worst(fl));
    out.insert("flow_area_median_err_pct_eq8".into(), worst(fl8));
    out.insert("flow_area_median_err_pct_paper".into(), worst(flp));
    if !flr.is_empty() {
        out.insert("flow_area_median_err_pct_reconstructed".into(), worst(flr));
    }
    out.insert("matched_frames".into(), json!(matched));
    out.insert("orientation_frames".into(), json!(frames));
    out.insert(
        "orientation_err_vs_views".into(),
        Value::Object(
            sweep
                .into_iter()
                .map(|(n, v)| (n.to_string(), worst(v)))
                .collect(),
        ),
    );
    out.insert("orientation_table".into(), Value::Array(table));
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn symmetric_errors() {
        assert_eq!(cube_group().len(), 24);
        let t = UnitQuaternion::from_euler_angles(0.3, -0.2, 1.1);
        // A quarter turn about a face normal is no error for a cube; 10° more is 10°.
        let quarter =
            UnitQuaternion::from_axis_angle(&Vector3::y_axis(), std::f64::consts::FRAC_PI_2);
        let ten = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 10f64.to_radians());
        assert!(error_deg(Symmetry::Cube, &t, &(t * quarter)) < 1e-4);
        assert!((error_deg(Symmetry::Cube, &t, &(t * quarter * ten)) - 10.0).abs() < 1e-6);
        assert!(
            (t.angle_to(&(t * quarter)).to_degrees() - 90.0).abs() < 1e-6,
            "without the group"
        );
        // A cylinder: spin about its axis and a half turn across it are no error.
        let spin = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 1.0);
        let flip = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
        assert!(error_deg(Symmetry::Axis, &t, &(t * spin * flip)) < 1e-4);
        assert!((error_deg(Symmetry::Axis, &t, &(t * ten)) - 10.0).abs() < 1e-6);
    }

    #[test]
    fn headline_is_the_worst_shape_and_a_missing_figure_is_null() {
        let o = |method: &str, views: i64, med: Option<f64>| OrientationFigures {
            method: method.into(),
            views,
            median_deg: med,
            matched: 10,
            frames: 12,
            ambiguous: 1,
        };
        let f = |mesh: &str, med: f64| FlowFigures {
            method: "refined".into(),
            views: 2000,
            mesh: mesh.into(),
            median_pct: Some(med),
            median_pct_eq8: Some(med * 2.0),
            frames: 9,
        };
        let shapes = vec![
            ShapeFigures {
                shape: "cube".into(),
                refined: Some(o("refined", 2000, Some(2.0))),
                paper: Some(o("paper", 2000, Some(40.0))),
                sweep: vec![o("refined", 100, Some(9.0))],
                flow: Some(f("synth.shape cube", 1.0)),
                flow_paper: Some(f("synth.shape cube", 7.0)),
                flow_reconstructed: Some(f("mesh.scale", 1.5)),
            },
            ShapeFigures {
                shape: "cylinder".into(),
                refined: Some(o("refined", 2000, Some(3.0))),
                paper: None,
                sweep: vec![o("refined", 100, None)],
                flow: Some(f("synth.shape cylinder", 0.5)),
                ..Default::default()
            },
        ];
        let k = keys(&shapes);
        assert_eq!(k["orientation_median_err_deg"], json!(3.0));
        assert_eq!(k["orientation_median_err_deg_paper"], json!(40.0));
        assert_eq!(k["flow_area_median_err_pct"], json!(1.0));
        assert_eq!(k["flow_area_median_err_pct_eq8"], json!(2.0));
        assert_eq!(k["flow_area_median_err_pct_paper"], json!(14.0));
        assert_eq!(k["flow_area_median_err_pct_reconstructed"], json!(1.5));
        assert_eq!(k["matched_frames"], json!(20));
        assert_eq!(k["orientation_frames"], json!(24));
        assert_eq!(k["orientation_err_vs_views"]["2000"], json!(3.0));
        assert_eq!(k["orientation_err_vs_views"]["100"], Value::Null);
        assert_eq!(k["orientation_table"].as_array().unwrap().len(), 9);
    }
}
