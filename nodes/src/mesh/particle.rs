//! A particle as the simulator and the geometry stage exchange it: the `Mesh` artifact
//! (`mesh.ply` in metres plus `particle.json` with mass, fraction and the default
//! aerodynamic model of its shape).

use serde::{Deserialize, Serialize};

use dragflow_engine::{Artifact, NodeContext, NodeError};

use super::{TriMesh, read_ply};

/// Artifact type of a particle mesh.
pub const MESH: &str = "Mesh";
/// The mesh file in a `Mesh` artifact.
pub const MESH_FILE: &str = "mesh.ply";
/// The particle description in a `Mesh` artifact.
pub const PARTICLE_FILE: &str = "particle.json";

/// Quasi-steady aerodynamics of a rigid particle, in its body frame (the mesh's axes).
///
/// With the flow direction e (unit velocity in the body frame) and the reference area
/// A(e) (Cauchy's projected area of the mesh along e), the aerodynamic force is
/// F = −½ ρ |v|² A(e) · (C e + c₄ · 1.5 (1 − Σ eₖ⁴) e), C = diag(`cd_body`): along −e it
/// is drag with c_D = eᵀCe + c₄ · 1.5 (1 − Σ eₖ⁴), across e it is lift with
/// c_L = |Ce − (eᵀCe) e| (a flat plate's (c_n − c_t)/2 · sin 2θ). The force acts at the
/// centre of pressure r = L · (`cp_body` ∘ e) from the centre of mass (L: largest
/// extent), which turns plates and cylinders broadside; rotation is damped by
/// −`rot_damping` · ½ ρ L⁵ |ω| ω.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AeroModel {
    /// Drag coefficients along the body axes x, y, z.
    pub cd_body: [f64; 3],
    /// Corner term c₄: added to c_D in full for flow along a body diagonal (cube: −0.25
    /// makes 1.05 face-on and 0.80 diagonal, Hoerner).
    pub cd_corner: f64,
    /// Centre-of-pressure offsets per body axis, fractions of the largest extent.
    pub cp_body: [f64; 3],
    /// Rotational damping coefficient.
    pub rot_damping: f64,
}

/// What `particle.json` says about a particle.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Particle {
    /// Generator (`sphere`, `cube`, …, `plastic`) or `import`.
    pub shape: String,
    /// RDF fraction (`plastics`, `cardboard`, `foils`, `textiles`) or `model`.
    pub fraction: String,
    /// Mass, kg.
    pub mass_kg: f64,
    /// Enclosed volume of the mesh, m³.
    pub volume_m3: f64,
    /// mass / volume, kg/m³.
    pub density_kg_m3: f64,
    /// Extent of the mesh along its x, y, z axes, mm.
    pub extent_mm: [f64; 3],
    /// Diffuse reflectance of the surface (0..1).
    pub albedo: f64,
    /// The shape's default aerodynamic model (the simulator may override it).
    pub aero: AeroModel,
    /// Seed of random shapes (0 for the deterministic ones).
    pub seed: u64,
}

/// Reads the mesh and the particle description (`particle.json`: the simulator's
/// truth) of a simulated particle's `Mesh` artifact. Only the simulator and the reports
/// that compare with the truth call this; a measurement reads `load_mesh`
/// (tests/truth_boundary.rs checks that).
pub fn load_particle(
    ctx: &NodeContext<'_>,
    a: &Artifact,
) -> Result<(TriMesh, Particle), NodeError> {
    let ply = ctx.read_file(a, MESH_FILE)?;
    let mesh = read_ply(&ply, MESH_FILE).map_err(NodeError::new)?;
    let json = ctx.read_file(a, PARTICLE_FILE)?;
    let particle: Particle = serde_json::from_slice(&json)
        .map_err(|e| NodeError::new(format!("{PARTICLE_FILE}: {e}")))?;
    if particle.mass_kg.is_nan() || particle.mass_kg <= 0.0 {
        return Err(NodeError::new(format!(
            "{PARTICLE_FILE}: mass_kg must be positive, got {}",
            particle.mass_kg
        )));
    }
    let topo = mesh.topology();
    if !topo.is_closed() {
        return Err(NodeError::new(format!(
            "{MESH_FILE}: the mesh is not a closed, consistently oriented surface ({topo:?}); \
             mass properties and silhouettes need a closed solid"
        )));
    }
    Ok((mesh, particle))
}

/// How a mesh was made and in which units, as `mesh.json` records it. Meshes without
/// `mesh.json` (from `synth.shape`) are in metres.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MeshInfo {
    /// Coordinate units.
    pub units: crate::pointcloud::Units,
    /// The kind that made it and how (`mesh.reconstruct poisson`, `mesh.import a.stl`).
    pub source: String,
    /// Vertices and faces.
    pub vertices: usize,
    /// See `vertices`.
    pub faces: usize,
    /// Whether it is closed and consistently oriented (`Topology::is_closed`).
    pub closed: bool,
    /// Metres per model unit applied by `mesh.scale`, if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scale_m_per_unit: Option<f64>,
    /// Details of the producing step (solver iterations, targets found, …).
    #[serde(default, skip_serializing_if = "serde_json::Map::is_empty")]
    pub detail: serde_json::Map<String, serde_json::Value>,
}

/// The mesh information file of a `Mesh` artifact (optional).
pub const MESH_INFO_FILE: &str = "mesh.json";

/// A mesh as a measurement sees it: the surface and how it was made, never what a
/// simulator knows about the particle (`particle.json` is truth; only `load_particle`
/// reads it, for the simulator and the reports that compare with it).
pub struct LoadedMesh {
    /// The mesh.
    pub mesh: TriMesh,
    /// `mesh.json`, or metres from a generator when absent.
    pub info: MeshInfo,
}

/// Reads any `Mesh` artifact (closed or not) for a measurement: the mesh and
/// `mesh.json`, not `particle.json`.
pub fn load_mesh(ctx: &NodeContext<'_>, a: &Artifact) -> Result<LoadedMesh, NodeError> {
    let ply = ctx.read_file(a, MESH_FILE)?;
    let mesh = read_ply(&ply, MESH_FILE).map_err(NodeError::new)?;
    let info = if a.tree.files.contains_key(MESH_INFO_FILE) {
        let json = ctx.read_file(a, MESH_INFO_FILE)?;
        serde_json::from_slice::<MeshInfo>(&json)
            .map_err(|e| NodeError::new(format!("{MESH_INFO_FILE}: {e}")))?
    } else {
        MeshInfo {
            units: crate::pointcloud::Units::M,
            // Only synth.shape writes a mesh without mesh.json.
            source: "synth.shape".into(),
            vertices: mesh.vertices.len(),
            faces: mesh.faces.len(),
            closed: mesh.topology().is_closed(),
            scale_m_per_unit: None,
            detail: serde_json::Map::new(),
        }
    };
    Ok(LoadedMesh { mesh, info })
}

/// Writes a measured `Mesh` artifact: `mesh.ply` and `mesh.json` (a measured mesh
/// carries no `particle.json`: that is the simulator's truth).
pub fn write_mesh_artifact(
    dir: &std::path::Path,
    mesh: &TriMesh,
    info: &MeshInfo,
) -> Result<(), NodeError> {
    let write = |name: &str, bytes: &[u8]| {
        std::fs::write(dir.join(name), bytes)
            .map_err(|e| NodeError::new(format!("writing {name}: {e}")))
    };
    write(MESH_FILE, &super::write_ply(mesh))?;
    let json = serde_json::to_vec_pretty(info)
        .map_err(|e| NodeError::new(format!("{MESH_INFO_FILE}: {e}")))?;
    write(MESH_INFO_FILE, &json)
}
