//! `mesh.import`: a mesh made elsewhere (MeshLab, CAD, a scanner) from a PLY, OBJ or
//! STL file, in the units it was saved in.

use serde::Deserialize;
use serde_json::{Map, json};

use dragflow_engine::{KindSpec, NodeContext, NodeError, NodeKind, ParamSpec, ParamType, PortSpec};

use super::formats::{read_obj, read_stl};
use super::particle::{MESH, MeshInfo, write_mesh_artifact};
use super::read_ply;
use crate::pointcloud::Units;

/// The `mesh.import` kind.
pub struct MeshImport {
    spec: KindSpec,
}

#[derive(Deserialize)]
struct Params {
    units: String,
    require_closed: bool,
}

impl MeshImport {
    /// The kind with its spec.
    pub fn new() -> MeshImport {
        MeshImport {
            spec: KindSpec {
                name: "mesh.import".into(),
                version: 1,
                summary: "Import a mesh from a PLY, OBJ or STL file".into(),
                doc: "The input file set holds one .ply, .obj or .stl file (ASCII or binary; STL corners are \
                      welded). units: m, mm, cm (converted to metres) or model (SfM units, to be scaled by \
                      mesh.scale). require_closed refuses meshes with holes or flipped faces, which have no \
                      volume or inertia."
                    .into(),
                inputs: vec![PortSpec::new("file", "FileSet", "the mesh file")],
                any_inputs: None,
                outputs: vec![PortSpec::new("mesh", MESH, "the mesh (mesh.ply, mesh.json)")],
                params: vec![
                    ParamSpec::optional(
                        "units",
                        ParamType::Choice(["m", "mm", "cm", "model"].iter().map(|s| s.to_string()).collect()),
                        json!("mm"),
                        "units of the file's coordinates",
                    ),
                    ParamSpec::optional("require_closed", ParamType::Bool, json!(true), "refuse open or inconsistent meshes"),
                ],
            },
        }
    }
}

impl Default for MeshImport {
    fn default() -> Self {
        MeshImport::new()
    }
}

impl NodeKind for MeshImport {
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
        let a = ctx.input("file")?.clone();
        let files: Vec<&String> = a.tree.files.keys().collect();
        let [name] = files.as_slice() else {
            return Err(NodeError::new(format!(
                "mesh.import takes one file, the set holds {}: {}",
                files.len(),
                files
                    .iter()
                    .map(|s| s.as_str())
                    .collect::<Vec<_>>()
                    .join(", ")
            )));
        };
        let name = name.to_string();
        let origin = a
            .externals
            .get(&name)
            .map_or(name.clone(), |p| p.display().to_string());
        let bytes = ctx.read_file(&a, &name)?;
        let lower = name.to_lowercase();
        let mut mesh = if lower.ends_with(".ply") {
            read_ply(&bytes, &origin)
        } else if lower.ends_with(".obj") {
            read_obj(&bytes, &origin)
        } else if lower.ends_with(".stl") {
            read_stl(&bytes, &origin)
        } else {
            Err(format!(
                "{origin}: unknown mesh format (.ply, .obj or .stl)"
            ))
        }
        .map_err(NodeError::new)?;
        if mesh.faces.is_empty() {
            return Err(NodeError::new(format!("{origin}: no faces")));
        }
        let (factor, units) = match p.units.as_str() {
            "m" => (1.0, Units::M),
            "cm" => (1e-2, Units::M),
            "model" => (1.0, Units::Model),
            _ => (1e-3, Units::M),
        };
        mesh.vertices.iter_mut().for_each(|v| *v *= factor);
        let topo = mesh.topology();
        if p.require_closed && !topo.is_closed() {
            return Err(NodeError::new(format!(
                "{origin}: the mesh is not closed and consistently oriented ({topo:?}); repair it or set require_closed = false"
            )));
        }
        let mut detail = Map::new();
        detail.insert("file".into(), json!(name));
        let info = MeshInfo {
            units,
            source: format!("mesh.import {name}"),
            vertices: mesh.vertices.len(),
            faces: mesh.faces.len(),
            closed: topo.is_closed(),
            scale_m_per_unit: None,
            detail,
        };
        write_mesh_artifact(&ctx.out_dir("mesh")?, &mesh, &info)
    }
}
