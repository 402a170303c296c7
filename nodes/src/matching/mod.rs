//! Shape matching (paper §3): the particle's silhouettes in the camera images
//! (`observe`), kept along a track (`silhouettes`, the `match.silhouettes` kind in
//! `silhouettes_kind`), how well a rotation explains them (`render_eval`), bank
//! candidates and their refinement (`search`), the paper's Hu-moment matching
//! (`paper`), and the `match.orientation` kind (`kind`).

mod kind;
pub mod observe;
pub(crate) mod paper;
pub(crate) mod render_eval;
pub(crate) mod search;
pub mod silhouettes;
mod silhouettes_kind;

pub use kind::{MatchOrientation, world_cameras};
pub use silhouettes::SILHOUETTES;
pub use silhouettes_kind::{CutParams, MatchSilhouettes};

use dragflow_engine::{Artifact, NodeContext, NodeError};

use crate::mesh::{MESH_FILE, load_mesh};
use crate::pointcloud::Units;
use crate::render::simplify::coarse_mesh;
use crate::render::{BANK_FILE, Extent, MASKS_FILE, SilhouetteBody, ViewBank};

/// Artifact type of per-frame orientations (a table).
pub const ORIENTATIONS: &str = "Orientations";

/// The mesh of a `Mesh` input, refused unless it is in metres.
fn load_metric_mesh(
    ctx: &NodeContext<'_>,
    a: &Artifact,
) -> Result<crate::mesh::LoadedMesh, NodeError> {
    let loaded = load_mesh(ctx, a)?;
    if loaded.info.units != Units::M {
        return Err(NodeError::new(format!(
            "{MESH_FILE}: the mesh is in structure-from-motion units, not metres: scale it first (mesh.scale)"
        )));
    }
    Ok(loaded)
}

/// The mesh of a `Mesh` input, in metres, ready for silhouettes, and where it came
/// from (`mesh.json`'s source).
pub fn load_body(
    ctx: &NodeContext<'_>,
    a: &Artifact,
) -> Result<(SilhouetteBody, String), NodeError> {
    let loaded = load_metric_mesh(ctx, a)?;
    let body = SilhouetteBody::new(&loaded.mesh)
        .map_err(|e| NodeError::new(format!("{MESH_FILE}: {e}")))?;
    Ok((body, loaded.info.source))
}

/// The centre and reach of the mesh of a `Mesh` input, in metres, as
/// [`load_body`] would give them (without preparing its silhouettes).
pub fn load_extent(ctx: &NodeContext<'_>, a: &Artifact) -> Result<Extent, NodeError> {
    let loaded = load_metric_mesh(ctx, a)?;
    Extent::of(&loaded.mesh).map_err(|e| NodeError::new(format!("{MESH_FILE}: {e}")))
}

/// The view bank of a `ViewBank` input, checked to be a bank of `body`.
pub fn load_bank(
    ctx: &NodeContext<'_>,
    a: &Artifact,
    body: &SilhouetteBody,
) -> Result<ViewBank, NodeError> {
    let bank = ViewBank::decode(
        &ctx.read_file(a, BANK_FILE)?,
        &ctx.read_file(a, MASKS_FILE)?,
    )
    .map_err(NodeError::new)?;
    let c = body.centre;
    let same = bank.info.mesh_faces == body.mesh.faces.len()
        && bank.info.mesh_vertices == body.mesh.vertices.len()
        && (nalgebra::Vector3::from(bank.info.centre_m) - c).norm() <= 1e-9 * (1.0 + c.norm());
    if !same {
        return Err(NodeError::new(format!(
            "`views` were rendered from another mesh ({} faces, centre {:?}) than `mesh` ({} faces, centre [{:.6}, {:.6}, {:.6}]): \
             connect the bank of this mesh",
            bank.info.mesh_faces,
            bank.info.centre_m,
            body.mesh.faces.len(),
            c.x,
            c.y,
            c.z
        )));
    }
    Ok(bank)
}

/// The simplified copy of `body` its bank was drawn from (the same deterministic
/// simplification, so the same faces), or `None` when the bank drew the mesh itself.
pub fn simplified_like_bank(body: &SilhouetteBody, bank: &ViewBank) -> Option<SilhouetteBody> {
    let s = bank.info.simplification.as_ref()?;
    let coarse = body.with_mesh(coarse_mesh(
        &body.mesh,
        s.base_deviation_m,
        s.max_deviation_m,
    ));
    if coarse.mesh.faces.len() != s.faces {
        tracing::warn!(
            "the simplified mesh has {} faces where the bank's had {}: another meshoptimizer build?",
            coarse.mesh.faces.len(),
            s.faces
        );
    }
    tracing::info!(
        "matching against {} of the mesh's {} faces (the bank's simplification, silhouette areas within {:.3} %)",
        coarse.mesh.faces.len(),
        s.faces_full,
        s.max_area_error_pct
    );
    Some(coarse)
}
