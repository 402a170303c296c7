//! dragflow's geometry, with no engine, OpenCV or Polars dependency, so that it builds
//! and tests in seconds and beside the heavy crates: triangle meshes and their
//! integrals and surface reconstruction ([`mesh`]), point clouds, their cleanup steps and
//! the neighbour index ([`cloud`]), and the one PLY parser of the project ([`ply`]).
//!
//! The node kinds that use them (`pointcloud.clean`, `mesh.reconstruct`, ...) live in
//! `dragflow-nodes`, which decodes artifacts into these types, calls the algorithms and
//! encodes the results.

pub mod cloud;
pub mod mesh;
pub mod ply;
#[cfg(any(test, feature = "test-util"))]
pub mod test_random;
