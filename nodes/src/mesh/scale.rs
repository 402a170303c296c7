//! `mesh.scale`: SfM's model units to metres (paper §2.1: the ratio of the reference
//! object's known length to its length in the model), then optionally aligned: centre
//! of volume (or of the points) at the origin, principal axes along x, y, z.
//!
//! The reference is a scale bar with two coloured spherical targets a known distance
//! apart (photogrammetry's usual coded scale bars), found in the raw cloud by
//! [`super::targets`]: by their given colours, or by colour clustering. Alternatively the model length is given directly
//! (measured in MeshLab), or the scale factor itself.

use nalgebra::{Matrix3, Rotation3, SymmetricEigen, Vector3};
use serde::Deserialize;
use serde_json::{Map, json};

use dragflow_engine::{KindSpec, NodeContext, NodeError, NodeKind, ParamSpec, ParamType, PortSpec};

use super::TriMesh;
use super::particle::{MESH, MeshInfo, load_mesh, write_mesh_artifact};
use super::targets::{Target, find_target, find_targets_by_colour};
use crate::pointcloud::{POINT_CLOUD, PointCloud, Units, load_cloud, write_cloud_artifact};

/// The `mesh.scale` kind.
pub struct MeshScale {
    spec: KindSpec,
}

#[derive(Deserialize)]
struct Params {
    reference_mm: f64,
    target_a_rgb: Vec<f64>,
    target_b_rgb: Vec<f64>,
    colour_tolerance: f64,
    model_length: f64,
    m_per_unit: f64,
    align: String,
}

impl MeshScale {
    /// The kind with its spec.
    pub fn new() -> MeshScale {
        let rgb = ParamType::List(Box::new(ParamType::Float));
        MeshScale {
            spec: KindSpec {
                name: "mesh.scale".into(),
                version: 3, // 3: targets found by colour clustering unless their colours are given
                summary: "Scale a mesh or cloud to metres by a reference of known length, and align it".into(),
                doc: "Scale from, in order of precedence: m_per_unit (metres per model unit); model_length (the \
                      reference's length in model units, e.g. measured in MeshLab) with reference_mm; or the \
                      `reference` cloud (sfm.colmap's raw output): the centres of its two spherical targets are \
                      reference_mm apart. The targets are the two sphere-shaped clusters of saturated colour \
                      (grouped by hue) unless their colours are given (target_a_rgb, target_b_rgb, each ± \
                      colour_tolerance per channel); mesh.json reports each target's points, mean colour, \
                      colour spread and sphere fit. \
                      Scales the `mesh` input (a Mesh in model units) or the `cloud` input (a PointCloud; \
                      for ball pivoting of foils, whose thickness is metric) — connect one. align: principal \
                      (centre at the origin, principal axes of inertia — of the points for a cloud — along x, \
                      y, z, smallest moment first), centre, or none."
                    .into(),
                inputs: vec![
                    PortSpec::new("mesh", MESH, "mesh in model units").optional(),
                    PortSpec::new("cloud", POINT_CLOUD, "cloud in model units").optional(),
                    PortSpec::new("reference", POINT_CLOUD, "raw cloud with the scale bar's targets").optional(),
                ],
                any_inputs: None,
                outputs: vec![
                    PortSpec::new("mesh", MESH, "the scaled mesh (when `mesh` is connected)"),
                    PortSpec::new("cloud", POINT_CLOUD, "the scaled cloud (when `cloud` is connected)"),
                ],
                params: vec![
                    ParamSpec::optional("reference_mm", ParamType::Float, json!(50.0), "true reference length")
                        .unit("mm")
                        .range(Some(0.0), None),
                    ParamSpec::optional("target_a_rgb", rgb.clone(), json!([]), "colour of the first target ([]: found by colour clustering)"),
                    ParamSpec::optional("target_b_rgb", rgb, json!([]), "colour of the second target ([]: found by colour clustering)"),
                    ParamSpec::optional("colour_tolerance", ParamType::Float, json!(40.0), "per-channel tolerance of given target colours")
                        .range(Some(0.0), Some(255.0)),
                    ParamSpec::optional("model_length", ParamType::Float, json!(0.0), "reference length in model units (0: find the targets)")
                        .range(Some(0.0), None),
                    ParamSpec::optional("m_per_unit", ParamType::Float, json!(0.0), "scale factor itself (0: from the reference)")
                        .range(Some(0.0), None),
                    ParamSpec::optional(
                        "align",
                        ParamType::Choice(vec!["principal".into(), "centre".into(), "none".into()]),
                        json!("principal"),
                        "alignment after scaling",
                    ),
                ],
            },
        }
    }
}

impl Default for MeshScale {
    fn default() -> Self {
        MeshScale::new()
    }
}

fn rgb3(v: &[f64], name: &str) -> Result<[f64; 3], NodeError> {
    match v {
        [r, g, b] => Ok([*r, *g, *b]),
        _ => Err(NodeError::new(format!(
            "{name} needs three values (red, green, blue), got {}",
            v.len()
        ))),
    }
}

/// The two targets: by the given colours, or by colour clustering when none are given.
fn targets(p: &Params, cloud: &PointCloud) -> Result<[Target; 2], NodeError> {
    match (p.target_a_rgb.is_empty(), p.target_b_rgb.is_empty()) {
        (true, true) => find_targets_by_colour(cloud).map_err(NodeError::new),
        (false, false) => {
            let tol = p.colour_tolerance;
            let a = find_target(cloud, &rgb3(&p.target_a_rgb, "target_a_rgb")?, tol);
            let b = find_target(cloud, &rgb3(&p.target_b_rgb, "target_b_rgb")?, tol);
            Ok([a.map_err(NodeError::new)?, b.map_err(NodeError::new)?])
        }
        _ => Err(NodeError::new(
            "give both target colours (target_a_rgb and target_b_rgb), or neither to find them by colour clustering",
        )),
    }
}

/// Principal axes of a symmetric tensor as the columns of a proper rotation, sorted by
/// ascending eigenvalue; signs fixed so that each axis's largest component is
/// positive (then the third is re-derived to keep the frame right-handed).
fn principal_frame(t: &Matrix3<f64>) -> Rotation3<f64> {
    let eig = SymmetricEigen::new(*t);
    let mut idx = [0usize, 1, 2];
    idx.sort_by(|&a, &b| eig.eigenvalues[a].total_cmp(&eig.eigenvalues[b]));
    let mut cols: Vec<Vector3<f64>> = idx
        .iter()
        .map(|&i| eig.eigenvectors.column(i).into_owned())
        .collect();
    for c in cols.iter_mut().take(2) {
        let big = c.iamax();
        if c[big] < 0.0 {
            *c = -*c;
        }
    }
    cols[2] = cols[0].cross(&cols[1]);
    Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[cols[0], cols[1], cols[2]]))
}

/// Centre and rotation (body → aligned) of a mesh: volume centroid, inertia axes.
fn mesh_alignment(mesh: &TriMesh) -> (Vector3<f64>, Matrix3<f64>) {
    let vi = mesh.volume_integrals();
    (vi.centroid, vi.inertia(1.0))
}

/// Centre and second-moment tensor of points (as a unit-mass inertia tensor).
fn cloud_alignment(points: &[Vector3<f64>]) -> (Vector3<f64>, Matrix3<f64>) {
    let c = points.iter().sum::<Vector3<f64>>() / points.len().max(1) as f64;
    let mut s = Matrix3::zeros();
    for p in points {
        let d = p - c;
        s += d * d.transpose();
    }
    s /= points.len().max(1) as f64;
    (c, Matrix3::identity() * s.trace() - s)
}

impl NodeKind for MeshScale {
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
        let mut detail = Map::new();
        let m_per_unit = if p.m_per_unit > 0.0 {
            p.m_per_unit
        } else if p.model_length > 0.0 {
            p.reference_mm * 1e-3 / p.model_length
        } else {
            let item = ctx.inputs_at("reference").first().ok_or_else(|| {
                NodeError::new("connect `reference` (the raw cloud with the scale bar), or give model_length or m_per_unit")
            })?;
            let (refc, _) = load_cloud(ctx, &item.artifact)?;
            let [a, b] = targets(&p, &refc)?;
            let len = (a.fit.centre - b.fit.centre).norm();
            if len.is_nan() || len <= 0.0 {
                return Err(NodeError::new("the two targets coincide"));
            }
            detail.insert("targets".into(), json!([a.to_json(), b.to_json()]));
            detail.insert("model_length".into(), json!(len));
            p.reference_mm * 1e-3 / len
        };
        if !(m_per_unit.is_finite() && m_per_unit > 0.0) {
            return Err(NodeError::new(format!(
                "the scale {m_per_unit} m per unit is not positive"
            )));
        }
        detail.insert("align".into(), json!(p.align));
        let mesh_in = ctx.inputs_at("mesh").first().map(|i| i.artifact.clone());
        let cloud_in = ctx.inputs_at("cloud").first().map(|i| i.artifact.clone());
        match (mesh_in, cloud_in) {
            (Some(a), None) => {
                let loaded = load_mesh(ctx, &a)?;
                if loaded.info.units == Units::M {
                    return Err(NodeError::new(
                        "the mesh is already in metres (scaled twice?)",
                    ));
                }
                let mut mesh = loaded.mesh;
                mesh.vertices.iter_mut().for_each(|v| *v *= m_per_unit);
                if p.align != "none" {
                    let (c, t) = mesh_alignment(&mesh);
                    let r = if p.align == "principal" {
                        principal_frame(&t).inverse()
                    } else {
                        Rotation3::identity()
                    };
                    mesh.vertices.iter_mut().for_each(|v| *v = r * (*v - c));
                }
                let info = MeshInfo {
                    units: Units::M,
                    source: loaded.info.source,
                    vertices: mesh.vertices.len(),
                    faces: mesh.faces.len(),
                    closed: mesh.topology().is_closed(),
                    scale_m_per_unit: Some(m_per_unit),
                    detail,
                };
                write_mesh_artifact(&ctx.out_dir("mesh")?, &mesh, &info)
            }
            (None, Some(a)) => {
                let (mut cloud, manifest) = load_cloud(ctx, &a)?;
                if manifest.units == Units::M {
                    return Err(NodeError::new(
                        "the cloud is already in metres (scaled twice?)",
                    ));
                }
                cloud.positions.iter_mut().for_each(|v| *v *= m_per_unit);
                if p.align != "none" {
                    let (c, t) = cloud_alignment(&cloud.positions);
                    let r = if p.align == "principal" {
                        principal_frame(&t).inverse()
                    } else {
                        Rotation3::identity()
                    };
                    cloud.positions.iter_mut().for_each(|v| *v = r * (*v - c));
                    if let Some(n) = &mut cloud.normals {
                        n.iter_mut().for_each(|v| *v = r * *v);
                    }
                }
                let mut steps = manifest.steps;
                steps.push(crate::pointcloud::StepRecord {
                    step: "scale".into(),
                    before: cloud.len(),
                    removed: 0,
                    after: cloud.len(),
                    detail: {
                        let mut d = detail;
                        d.insert("m_per_unit".into(), json!(m_per_unit));
                        d
                    },
                });
                write_cloud_artifact(
                    &ctx.out_dir("cloud")?,
                    &cloud,
                    Units::M,
                    &manifest.source,
                    steps,
                )
            }
            (Some(_), Some(_)) => Err(NodeError::new("connect `mesh` or `cloud`, not both")),
            (None, None) => Err(NodeError::new(
                "nothing to scale: connect `mesh` or `cloud`",
            )),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn principal_frame_is_a_rotation_sorted_by_moment() {
        let t = Matrix3::new(5.0, 1.0, 0.0, 1.0, 3.0, 0.5, 0.0, 0.5, 1.0);
        let r = principal_frame(&t);
        let d = r.matrix().transpose() * t * r.matrix();
        assert!((r.matrix().determinant() - 1.0).abs() < 1e-12);
        assert!(d[(0, 0)] <= d[(1, 1)] && d[(1, 1)] <= d[(2, 2)]);
        assert!(d[(0, 1)].abs() < 1e-12 && d[(1, 2)].abs() < 1e-12);
    }
}
