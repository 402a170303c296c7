//! `flow.area`: the flow area of every matched frame (paper eq. 8 and the exact
//! projected area of the mesh along the velocity in the particle frame).

use nalgebra::{UnitQuaternion, Vector3};
use polars::prelude::{Column, DataFrame};
use rayon::prelude::*;
use serde::Deserialize;
use serde_json::json;

use dragflow_engine::{
    Finer, KindSpec, NodeContext, NodeError, NodeKind, ParamSpec, ParamType, PortSpec,
};

use crate::matching::{ORIENTATIONS, load_bank, load_body};
use crate::mesh::MESH;
use crate::render::{AreaBuffers, VIEW_BANK};
use crate::table::{Columns, TABLE_FILE, frame_status_columns};
use crate::track::TRACK;

/// Artifact type of per-frame flow areas (a table).
pub const FLOW_AREAS: &str = "FlowAreas";

/// The `flow.area` kind.
pub struct FlowArea {
    spec: KindSpec,
}

#[derive(Deserialize)]
struct Params {
    area_grid: usize,
}

impl FlowArea {
    /// The kind with its spec.
    pub fn new() -> FlowArea {
        FlowArea {
            spec: KindSpec {
                name: "flow.area".into(),
                version: 1,
                summary: "The flow area per frame: the particle's projected area along its velocity".into(),
                doc: "Per frame with a velocity (track) and an orientation (match.orientation): the flow \
                      direction in the particle frame e = q⁻¹ v/|v| (ex, ey, ez); flow_area_m2, the exact \
                      silhouette area of the mesh along e (area_grid² samples over its bounding sphere, the \
                      area the coefficients use); flow_area_paper_m2, eq. 8: A_ref/n_white,ref · n_white of \
                      the nearest bank view (its pixels × the bank's pixel area), with that view \
                      (flow_view) and its angle from e (flow_view_angle_deg)."
                    .into(),
                inputs: vec![
                    PortSpec::new("track", TRACK, "velocities (track.stereo)")
                        .needs_columns(&["frame", "valid", "vx_mps", "vy_mps", "vz_mps"]),
                    PortSpec::new("orientations", ORIENTATIONS, "orientations (match.orientation)")
                        .needs_columns(&["frame", "valid", "reason", "qw", "qx", "qy", "qz"]),
                    PortSpec::new("mesh", MESH, "the mesh the orientations refer to"),
                    PortSpec::new("views", VIEW_BANK, "its view bank"),
                ],
                any_inputs: None,
                outputs: vec![PortSpec::new("flow", FLOW_AREAS, "one row per frame")],
                params: vec![
                    ParamSpec::optional("area_grid", ParamType::Int, json!(1024), "samples per side of the exact projected area")
                        .range(Some(64.0), Some(8192.0))
                        .resolution(Finer::Larger),
                ],
            },
        }
    }
}

impl Default for FlowArea {
    fn default() -> Self {
        FlowArea::new()
    }
}

struct Row {
    frame: i64,
    e: Option<Vector3<f64>>,
    speed: f64,
    area: f64,
    paper: f64,
    view: i64,
    angle: f64,
    reason: String,
}

impl NodeKind for FlowArea {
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
        let track = Columns::load(ctx, ctx.input("track")?, "track")?;
        let orient = Columns::load(ctx, ctx.input("orientations")?, "orientations")?;
        let (body, source) = load_body(ctx, ctx.input("mesh")?)?;
        let method = orient
            .df
            .column("method")
            .ok()
            .and_then(|c| c.str().ok().and_then(|c| c.get(0).map(str::to_string)))
            .unwrap_or_default();

        let bank = load_bank(ctx, ctx.input("views")?, &body)?;
        let views = bank.info.views as i64;
        let (tf, tv) = (track.i64("frame")?, track.valid()?);
        let v: Vec<Vec<f64>> = ["vx_mps", "vy_mps", "vz_mps"]
            .iter()
            .map(|c| track.f64(c))
            .collect::<Result<_, _>>()?;
        let (of, ov) = (orient.i64("frame")?, orient.valid()?);
        let q: Vec<Vec<f64>> = ["qw", "qx", "qy", "qz"]
            .iter()
            .map(|c| orient.f64(c))
            .collect::<Result<_, _>>()?;
        let reasons = orient
            .df
            .column("reason")
            .ok()
            .and_then(|c| c.str().ok().cloned());
        let by_frame: std::collections::BTreeMap<i64, usize> =
            of.iter().enumerate().map(|(k, f)| (*f, k)).collect();
        let dirs: Vec<Vector3<f64>> = bank.views.iter().map(|d| d.direction).collect();
        let grid = p.area_grid;
        let rows: Vec<Row> = (0..tf.len())
            .into_par_iter()
            .map_init(AreaBuffers::default, |buf, k| {
                let mut r = Row {
                    frame: tf[k],
                    e: None,
                    speed: f64::NAN,
                    area: f64::NAN,
                    paper: f64::NAN,
                    view: -1,
                    angle: f64::NAN,
                    reason: String::new(),
                };
                let vel = Vector3::new(v[0][k], v[1][k], v[2][k]);
                let Some(&j) = by_frame.get(&tf[k]) else {
                    r.reason = "no orientation for this frame".into();
                    return r;
                };
                if !ov[j] {
                    r.reason = format!(
                        "no orientation: {}",
                        reasons
                            .as_ref()
                            .and_then(|c| c.get(j))
                            .unwrap_or("not matched")
                    );
                    return r;
                }
                if !tv[k] || !vel.iter().all(|c| c.is_finite()) || vel.norm() <= 0.0 {
                    r.reason = "no velocity in the track".into();
                    return r;
                }
                let quat = nalgebra::Quaternion::new(q[0][j], q[1][j], q[2][j], q[3][j]);
                if !quat.coords.iter().all(|c| c.is_finite()) || quat.norm() < 1e-6 {
                    r.reason = "the orientation is not a rotation".into();
                    return r;
                }
                let rot = UnitQuaternion::from_quaternion(quat);
                let e = rot.inverse_transform_vector(&vel.normalize());
                r.e = Some(e);
                r.speed = vel.norm();
                r.area = body.projected_area(&e, grid, buf);
                // The silhouette along e and along −e is the same (mirrored): the
                // view nearest to either.
                let pick = dirs
                    .iter()
                    .enumerate()
                    .max_by(|a, b| {
                        a.1.dot(&e)
                            .abs()
                            .total_cmp(&b.1.dot(&e).abs())
                            .then(b.0.cmp(&a.0))
                    })
                    .map(|(v, d)| (v, if d.dot(&e) >= 0.0 { e } else { -e }));
                if let Some((view, dir)) = pick {
                    r.view = view as i64;
                    r.angle = dirs[view].dot(&dir).clamp(-1.0, 1.0).acos().to_degrees();
                    r.paper = bank.views[view].pixels as f64 * bank.info.pixel_area_m2;
                }
                r
            })
            .collect();
        let f = |name: &str, g: &dyn Fn(&Row) -> f64| {
            Column::new(name.into(), rows.iter().map(g).collect::<Vec<f64>>())
        };
        let mut columns = Vec::from(frame_status_columns(
            rows.iter()
                .map(|r| (r.frame, r.e.is_some(), r.reason.clone())),
        ));
        columns.extend([
            f("ex", &|r| r.e.map_or(f64::NAN, |e| e.x)),
            f("ey", &|r| r.e.map_or(f64::NAN, |e| e.y)),
            f("ez", &|r| r.e.map_or(f64::NAN, |e| e.z)),
            f("speed_mps", &|r| r.speed),
            f("flow_area_m2", &|r| r.area),
            f("flow_area_paper_m2", &|r| r.paper),
            Column::new(
                "flow_view".into(),
                rows.iter().map(|r| r.view).collect::<Vec<i64>>(),
            ),
            f("flow_view_angle_deg", &|r| r.angle),
            Column::new(
                "method".into(),
                rows.iter().map(|_| method.clone()).collect::<Vec<String>>(),
            ),
            Column::new(
                "bank_views".into(),
                rows.iter().map(|_| views).collect::<Vec<i64>>(),
            ),
            Column::new(
                "mesh".into(),
                rows.iter().map(|_| source.clone()).collect::<Vec<String>>(),
            ),
        ]);
        let mut table = DataFrame::new_infer_height(columns)
            .map_err(|e| NodeError::new(format!("flow table: {e}")))?;
        crate::types::write_typed_table(
            FLOW_AREAS,
            &mut table,
            &ctx.out_dir("flow")?.join(TABLE_FILE),
        )
    }
}
