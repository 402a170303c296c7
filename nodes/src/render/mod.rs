//! View rendering (paper §2.1): directions on the Fibonacci sphere (`sphere`), packed
//! binary masks (`mask`), the exact contour-edge rasterizer (`raster`), a mesh prepared
//! for silhouettes (`body`), its simplification for large meshes (`simplify`), shape descriptors (`descriptors`), the view bank artifact
//! (`bank`) and the `render.views` kind (`kind`).

pub(crate) mod bank;
pub(crate) mod body;
pub(crate) mod descriptors;
mod kind;
pub(crate) mod mask;
pub(crate) mod raster;
pub(crate) mod simplify;
pub(crate) mod sphere;

pub use bank::{BANK_FILE, BankInfo, MASKS_FILE, Projection, VIEW_BANK, VIEWS_FILE, ViewBank};
pub use body::{AreaBuffers, Extent, SilhouetteBody};
pub use kind::RenderViews;
pub use mask::Mask;

/// `export`'s addition for a view bank: its masks as `masks/NNNNNN.png` and its table
/// as `views.csv`, for people and scripts that do not read the bit-packed masks.
pub(crate) fn export_masks(
    store: &dragflow_cache::Store,
    a: &dragflow_engine::Artifact,
    dir: &std::path::Path,
) -> Result<Vec<String>, dragflow_engine::NodeError> {
    use crate::table::{read_table, write_csv};
    use dragflow_engine::{NodeError, context};
    let info = context::read_file(store, a, BANK_FILE)?;
    let masks = context::read_file(store, a, MASKS_FILE)?;
    let (_, masks) = ViewBank::decode_masks(&info, &masks).map_err(NodeError::new)?;
    let mut written = Vec::new();
    for (k, m) in masks.iter().enumerate() {
        let name = format!("masks/{k:06}.png");
        let png = crate::image::encode_gray_png(&m.to_gray(), m.width as u32, m.height as u32)
            .map_err(NodeError::new)?;
        let path = crate::artifacts::out_path(dir, &name)?;
        dragflow_cache::write_new(&path, &png).map_err(|e| NodeError::new(e.to_string()))?;
        written.push(name);
    }
    let mut t = read_table(context::read_file(store, a, VIEWS_FILE)?, VIEWS_FILE)?;
    write_csv(&mut t, &dir.join("views.csv"))?;
    written.push("views.csv".into());
    Ok(written)
}
