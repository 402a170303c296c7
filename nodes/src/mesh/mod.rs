//! Particle meshes: mesh files (`ply`, `formats`), the simulator's shapes (`shapes`),
//! the `Mesh` artifact (`particle`), the choice of reconstruction depth (`depth`), and
//! the kinds `synth.shape` (`kind`), `mesh.reconstruct`, `mesh.scale`, `mesh.import` and
//! `mesh.properties`. The triangle mesh and the reconstruction algorithms are
//! `dragflow_geometry::mesh`; the mesh type is re-exported here, where the artifacts
//! that hold it are.

mod depth;
pub mod formats;
mod import;
mod kind;
mod particle;
mod ply;
mod properties;
mod reconstruct;
mod scale;
pub(crate) mod shapes;
pub(crate) mod targets;

pub use dragflow_geometry::mesh::{
    Topology, TriMesh, VolumeIntegrals, cauchy_area, fill_triangle, silhouette_area,
};
pub use import::MeshImport;
pub use kind::SynthShape;
pub use particle::{
    AeroModel, LoadedMesh, MESH, MESH_FILE, MESH_INFO_FILE, MeshInfo, PARTICLE_FILE, Particle,
    load_mesh, load_particle, write_mesh_artifact,
};
pub use ply::{read_ply, write_ply};
pub use properties::{GEOMETRY, GEOMETRY_FILE, Geometry, MeshProperties, geometry, load_geometry};
pub use reconstruct::{MeshReconstruct, largest_component};
pub use scale::MeshScale;
pub use targets::{SphereFit, Target, find_target, find_targets_by_colour, fit_sphere};
