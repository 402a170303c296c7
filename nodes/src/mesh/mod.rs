//! Particle meshes: the triangle mesh and its integrals (`trimesh`), mesh files (`ply`,
//! `formats`), the simulator's shapes (`shapes`), the `Mesh` artifact (`particle`),
//! surface reconstruction (`poisson` with `isosurface`, `pivot` with `sheet`), and the
//! kinds `synth.shape` (`kind`), `mesh.reconstruct`, `mesh.scale`, `mesh.import` and
//! `mesh.properties`.

pub mod collapse;
mod depth;
pub mod formats;
mod import;
pub mod isosurface;
mod kind;
mod lattice;
mod particle;
pub mod pivot;
mod ply;
pub mod poisson;
mod properties;
mod reconstruct;
mod scale;
pub mod shapes;
pub mod sheet;
pub mod targets;
mod trimesh;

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
pub use trimesh::{
    Topology, TriMesh, VolumeIntegrals, cauchy_area, fill_triangle, silhouette_area,
};
