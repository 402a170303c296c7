//! `mesh.reconstruct`: a closed surface from a cleaned, oriented point cloud (paper
//! §2.1, Fig. 1d): screened Poisson for volumetric particles, ball pivoting plus a
//! given sheet thickness for flat ones (foils). The result is checked: closed,
//! consistently oriented, outward (positive volume), or the node fails saying why.

use serde::Deserialize;
use serde_json::{Map, Value, json};

use dragflow_engine::{KindSpec, NodeContext, NodeError, NodeKind, ParamSpec, ParamType, PortSpec};

use super::TriMesh;
use super::depth::{choose_resolution, filter_passes, noise_and_spacing};
use super::particle::{MESH, MeshInfo, write_mesh_artifact};
use crate::pointcloud::{POINT_CLOUD, Units, load_cloud};
use dragflow_geometry::cloud::clean::median_spacing;
use dragflow_geometry::cloud::kdtree::KdTree;
use dragflow_geometry::mesh::pivot::ball_pivot;
use dragflow_geometry::mesh::poisson::{
    FILTER_PASSES, MAX_FILTER_PASSES, PoissonSettings, cell_size, reconstruct_with,
};
use dragflow_geometry::mesh::sheet::{repair_sheet, thicken};

/// The default of `depth_factor`: the Poisson cell in units of √(noise × spacing).
/// Chosen on the validation's cube (seed 21) across 0.02 … 0.15 mm of noise, where
/// 2.0 … 3.0 keep the area within 1.2 % and 2.5 within 0.6 % (a fixed depth 8: −0.6 …
/// +6.4 %), and validated on other stations (tests/station.rs).
pub const DEPTH_FACTOR: f64 = 2.5;

/// The coarsest depth the automatic choice goes to.
pub const MIN_AUTO_DEPTH: u32 = 5;

/// The `mesh.reconstruct` kind.
pub struct MeshReconstruct {
    spec: KindSpec,
}

#[derive(Deserialize)]
struct Params {
    method: String,
    depth: i64,
    depth_factor: f64,
    max_depth: i64,
    screening: f64,
    max_iterations: i64,
    filter: String,
    filter_passes: f64,
    radii: Vec<f64>,
    thickness_mm: f64,
    thickness: f64,
    max_hole_edges: i64,
    keep_largest: bool,
}

impl MeshReconstruct {
    /// The kind with its spec.
    pub fn new() -> MeshReconstruct {
        MeshReconstruct {
            spec: KindSpec {
                name: "mesh.reconstruct".into(),
                // 2: depth chosen from the cloud's noise and spacing by default;
                // 3: the filter over the vector field sized by the same rule;
                // 4: sliver edges (under a hundredth of a cell) collapsed.
                version: 5,
                summary: "Surface reconstruction: screened Poisson (solids) or ball pivoting + thickness (foils)".into(),
                doc: "poisson: screened Poisson reconstruction (Kazhdan & Hoppe 2013) on a grid of 2^depth cells \
                      over the cloud's largest extent, needs outward normals (pointcloud.clean makes them); \
                      the largest closed shell is kept (keep_largest). depth = 0 (the default) chooses the \
                      grid cell from the cloud: depth_factor × √(noise × spacing), both estimated from the cloud \
                      (a finer grid resolves the noise and inflates the area), no finer than max_depth allows \
                      and no coarser than depth 5's; mesh.json records the estimates, the cell, the depth and why. \
                      The vector field is filtered (filter = \"auto\", the default) by as many passes as keep the \
                      slope the noise leaves at what one pass leaves at the rule's own cell: fewer on a grid held \
                      coarser (clean or dense clouds), more on a given grid finer than the noise allows; \
                      filter = \"passes\" applies filter_passes. ball_pivoting: the Ball Pivoting \
                      Algorithm (Bernardini et al. 1999) with balls of `radii` median point spacings, holes of \
                      up to max_hole_edges edges filled, then the sheet is given its thickness (thickness_mm \
                      on a metric cloud, i.e. after mesh.scale, or `thickness` in the cloud's units) so that \
                      the result is a closed thin solid. mesh.json reports the checks."
                    .into(),
                inputs: vec![PortSpec::new("cloud", POINT_CLOUD, "cleaned cloud with normals")],
                any_inputs: None,
                outputs: vec![PortSpec::new("mesh", MESH, "closed, outward-oriented mesh (mesh.ply, mesh.json)")],
                params: vec![
                    ParamSpec::optional(
                        "method",
                        ParamType::Choice(vec!["poisson".into(), "ball_pivoting".into()]),
                        json!("poisson"),
                        "reconstruction method",
                    ),
                    ParamSpec::optional("depth", ParamType::Int, json!(0), "Poisson grid: 2^depth cells (0: from the cloud's noise and spacing)")
                        .range(Some(0.0), Some(10.0)),
                    ParamSpec::optional("depth_factor", ParamType::Float, json!(DEPTH_FACTOR), "automatic resolution: the cell in units of √(noise × spacing)")
                        .range(Some(0.0), Some(100.0)),
                    ParamSpec::optional("max_depth", ParamType::Int, json!(8), "automatic resolution: the finest depth allowed (memory)")
                        .range(Some(MIN_AUTO_DEPTH as f64), Some(10.0)),
                    ParamSpec::optional("screening", ParamType::Float, json!(4.0), "Poisson screening weight α (0: plain Poisson)")
                        .range(Some(0.0), Some(1e6)),
                    ParamSpec::optional("max_iterations", ParamType::Int, json!(20), "conjugate-gradient iterations per level")
                        .range(Some(1.0), Some(100_000.0)),
                    ParamSpec::optional(
                        "filter",
                        ParamType::Choice(vec!["auto".into(), "passes".into()]),
                        json!("auto"),
                        "Poisson: filter passes over the vector field from the noise rule (auto) or filter_passes",
                    ),
                    ParamSpec::optional("filter_passes", ParamType::Float, json!(FILTER_PASSES), "Poisson with filter = \"passes\": passes of the [1 2 1] filter (fractions allowed)")
                        .range(Some(0.0), Some(MAX_FILTER_PASSES)),
                    ParamSpec::optional(
                        "radii",
                        ParamType::List(Box::new(ParamType::Float)),
                        json!([1.5, 2.5, 4.0]),
                        "ball radii in median point spacings",
                    ),
                    ParamSpec::optional("thickness_mm", ParamType::Float, json!(0.0), "sheet thickness (metric clouds)")
                        .unit("mm")
                        .range(Some(0.0), None),
                    ParamSpec::optional("thickness", ParamType::Float, json!(0.0), "sheet thickness in the cloud's units")
                        .range(Some(0.0), None),
                    ParamSpec::optional("max_hole_edges", ParamType::Int, json!(200), "largest hole filled in a sheet")
                        .range(Some(0.0), None),
                    ParamSpec::optional("keep_largest", ParamType::Bool, json!(true), "keep only the largest closed shell"),
                ],
            },
        }
    }
}

impl Default for MeshReconstruct {
    fn default() -> Self {
        MeshReconstruct::new()
    }
}

/// The largest edge-connected component (by faces), vertices renumbered in order of use.
pub fn largest_component(mesh: &TriMesh) -> (TriMesh, usize) {
    let n = mesh.vertices.len();
    let mut parent: Vec<u32> = (0..n as u32).collect();
    fn find(p: &mut [u32], mut i: u32) -> u32 {
        while p[i as usize] != i {
            p[i as usize] = p[p[i as usize] as usize];
            i = p[i as usize];
        }
        i
    }
    for f in &mesh.faces {
        for k in 1..3 {
            let (a, b) = (find(&mut parent, f[0]), find(&mut parent, f[k]));
            if a != b {
                parent[a.max(b) as usize] = a.min(b);
            }
        }
    }
    let mut count = vec![0usize; n];
    for f in &mesh.faces {
        count[find(&mut parent, f[0]) as usize] += 1;
    }
    let components = count.iter().filter(|&&c| c > 0).count();
    let best = (0..n)
        .max_by_key(|&r| (count[r], std::cmp::Reverse(r)))
        .unwrap_or(0) as u32;
    let mut map = vec![u32::MAX; n];
    let mut out = TriMesh {
        vertices: Vec::new(),
        faces: Vec::new(),
    };
    for f in &mesh.faces {
        if find(&mut parent, f[0]) != best {
            continue;
        }
        let nf = f.map(|v| {
            if map[v as usize] == u32::MAX {
                map[v as usize] = out.vertices.len() as u32;
                out.vertices.push(mesh.vertices[v as usize]);
            }
            map[v as usize]
        });
        out.faces.push(nf);
    }
    (out, components)
}

/// Fails unless the mesh is closed, consistently oriented and outward.
fn check_solid(mesh: &TriMesh, what: &str) -> Result<(), NodeError> {
    let topo = mesh.topology();
    if !topo.is_closed() {
        return Err(NodeError::new(format!(
            "{what}: the surface is not closed and consistently oriented ({topo:?})"
        )));
    }
    let v = mesh.volume_integrals().volume;
    if v.is_nan() || v <= 0.0 {
        return Err(NodeError::new(format!(
            "{what}: the surface encloses a volume of {v:e}: its normals point inwards (orient the cloud's normals outwards)"
        )));
    }
    Ok(())
}

impl NodeKind for MeshReconstruct {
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
        let (cloud, manifest) = load_cloud(ctx, ctx.input("cloud")?)?;
        let normals = cloud.normals.as_ref().ok_or_else(|| {
            NodeError::new(
                "the cloud has no normals: run pointcloud.clean (normals = \"auto\") first",
            )
        })?;
        let mut detail = Map::new();
        let mesh = if p.method == "ball_pivoting" {
            let thickness = match (p.thickness_mm > 0.0, p.thickness > 0.0) {
                (true, false) if manifest.units == Units::M => p.thickness_mm * 1e-3,
                (true, false) => {
                    return Err(NodeError::new(
                        "thickness_mm needs a metric cloud: scale the cloud first (mesh.scale on the cloud) or give `thickness` in model units",
                    ));
                }
                (false, true) => p.thickness,
                (true, true) => {
                    return Err(NodeError::new("give thickness_mm or thickness, not both"));
                }
                (false, false) => {
                    return Err(NodeError::new(
                        "ball pivoting makes a sheet: give its thickness (thickness_mm or thickness)",
                    ));
                }
            };
            let spacing = median_spacing(&KdTree::new(&cloud.positions));
            if p.radii.is_empty() || p.radii.iter().any(|r| r.is_nan() || *r <= 0.0) {
                return Err(NodeError::new(
                    "radii must be positive multiples of the point spacing",
                ));
            }
            let mut radii: Vec<f64> = p.radii.iter().map(|r| r * spacing).collect();
            radii.sort_by(f64::total_cmp);
            let sheet = ball_pivot(&cloud.positions, normals, &radii).map_err(NodeError::new)?;
            let sheet = repair_sheet(&sheet, p.max_hole_edges.max(0) as usize);
            let topo = sheet.topology();
            detail.insert("radii".into(), json!(radii));
            detail.insert("sheet_area".into(), json!(sheet.area()));
            detail.insert("sheet_boundary_edges".into(), json!(topo.boundary_edges));
            let solid = thicken(&sheet, thickness).map_err(NodeError::new)?;
            detail.insert("thickness".into(), json!(thickness));
            solid
        } else {
            let margin = PoissonSettings::default().margin;
            // The depth and cell, and the noise and spacing where the filter needs them.
            let auto_filter = p.filter == "auto";
            // One k-d tree for the noise estimate and the sample areas.
            let tree = KdTree::new(&cloud.positions);
            let (depth, cell, scales) = match p.depth {
                0 => {
                    let choice = choose_resolution(
                        &tree,
                        margin,
                        p.depth_factor,
                        MIN_AUTO_DEPTH,
                        p.max_depth as u32,
                    )
                    .map_err(NodeError::new)?;
                    tracing::info!("poisson depth {}: {}", choice.depth, choice.reason);
                    detail.extend(choice.to_json());
                    (
                        choice.depth,
                        Some(choice.cell),
                        Some((choice.noise, choice.spacing)),
                    )
                }
                d if d < 3 => {
                    return Err(NodeError::new(format!(
                        "depth {d} is too coarse for a surface: give 3 … 10, or 0 to choose it from the cloud"
                    )));
                }
                d => {
                    detail.insert("depth".into(), json!(d));
                    detail.insert("depth_rule".into(), json!("given"));
                    let scales = if auto_filter {
                        let (noise, spacing) = noise_and_spacing(&tree).map_err(NodeError::new)?;
                        detail.insert("noise_estimate".into(), json!(noise));
                        detail.insert("point_spacing".into(), json!(spacing));
                        Some((noise, spacing))
                    } else {
                        None
                    };
                    (d as u32, None, scales)
                }
            };
            let passes = match scales {
                Some((noise, spacing)) if auto_filter => {
                    let h = match cell {
                        Some(c) => c,
                        None => cell_size(&cloud.positions, depth, margin)
                            .ok_or_else(|| NodeError::new("all points coincide"))?,
                    };
                    filter_passes(h, noise, spacing, p.depth_factor)
                }
                _ => p.filter_passes,
            };
            detail.insert("filter".into(), json!(p.filter));
            let settings = PoissonSettings {
                depth,
                cell,
                margin,
                screening: p.screening,
                max_iterations: p.max_iterations as usize,
                filter_passes: passes,
                ..Default::default()
            };
            let (mesh, report) =
                reconstruct_with(&tree, normals, &settings).map_err(NodeError::new)?;
            detail.insert("grid".into(), json!(report.grid));
            detail.insert("cell".into(), json!(report.cell));
            detail.insert("iterations".into(), json!(report.iterations));
            detail.insert("isovalue".into(), json!(report.isovalue));
            // The adaptive levels: nodes held per level against the whole grid's, and
            // the solver's largest footprint (from its arrays' lengths, so the record
            // stays the same from run to run).
            let levels: Vec<Value> = report
                .levels
                .iter()
                .map(|l| {
                    json!({
                        "depth": l.depth,
                        "nodes": l.nodes,
                        "unknowns": l.unknowns,
                        "grid_nodes": l.grid_nodes,
                    })
                })
                .collect();
            detail.insert(
                "octree".into(),
                json!({
                    "levels": levels,
                    "nodes": report.levels.iter().map(|l| l.nodes).sum::<usize>(),
                    "grid_nodes": report.levels.iter().map(|l| l.grid_nodes).sum::<usize>(),
                    "band_cells": report.band,
                }),
            );
            detail.insert("solver_peak_bytes".into(), json!(report.peak_bytes));
            detail.insert("filter_passes".into(), json!(report.filter_passes));
            detail.insert("collapsed_edges".into(), json!(report.collapsed_edges));
            if p.keep_largest {
                let (largest, shells) = largest_component(&mesh);
                detail.insert("shells".into(), json!(shells));
                largest
            } else {
                mesh
            }
        };
        check_solid(&mesh, &p.method)?;
        let info = MeshInfo {
            units: manifest.units,
            source: format!("mesh.reconstruct {}", p.method),
            vertices: mesh.vertices.len(),
            faces: mesh.faces.len(),
            closed: true,
            scale_m_per_unit: None,
            detail,
        };
        write_mesh_artifact(&ctx.out_dir("mesh")?, &mesh, &info)
    }
}
