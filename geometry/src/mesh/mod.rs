//! Triangle meshes: the mesh and its integrals ([`trimesh`]), and surface
//! reconstruction from oriented points: screened Poisson ([`poisson`], on a sparse
//! [`lattice`], its level set by [`isosurface`], short edges removed by [`collapse`]),
//! and ball pivoting ([`pivot`]) for open sheets, closed into solids by [`sheet`].

pub mod collapse;
pub mod isosurface;
pub mod lattice;
pub mod pivot;
pub mod poisson;
pub mod sheet;
mod trimesh;

pub use trimesh::{
    Topology, TriMesh, VolumeIntegrals, cauchy_area, fill_triangle, silhouette_area,
};
