//! View rendering (paper §2.1): directions on the Fibonacci sphere (`sphere`), packed
//! binary masks (`mask`), the exact contour-edge rasterizer (`raster`), a mesh prepared
//! for silhouettes (`body`), its simplification for large meshes (`simplify`), shape descriptors (`descriptors`), the view bank artifact
//! (`bank`) and the `render.views` kind (`kind`).

pub mod bank;
pub mod body;
pub mod descriptors;
mod kind;
pub mod mask;
pub mod raster;
pub mod simplify;
pub mod sphere;

pub use bank::{BANK_FILE, BankInfo, MASKS_FILE, Projection, VIEW_BANK, VIEWS_FILE, ViewBank};
pub use body::{AreaBuffers, Extent, SilhouetteBody};
pub use kind::RenderViews;
pub use mask::Mask;
