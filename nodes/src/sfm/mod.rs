//! Structure from motion: COLMAP's model formats (`model`, `text`, `binary`, `io`), its
//! dense `fused.ply` (`fused_ply`), errors with file and position (`error`), and the
//! `sfm.colmap` kind that turns a reconstruction into a `PointCloud` and a table of
//! camera poses (`kind`).

pub mod binary;
pub(crate) mod error;
pub mod fused_ply;
pub(crate) mod io;
mod kind;
pub mod model;
pub mod text;

pub use kind::SfmColmap;
