//! `render.views`: the view bank of a mesh.

use serde::Deserialize;
use serde_json::json;

use dragflow_engine::{
    Finer, KindSpec, NodeContext, NodeError, NodeKind, ParamSpec, ParamType, PortSpec,
};

use super::bank::{
    BANK_FILE, BankSpec, MASKS_FILE, Projection, VIEW_BANK, VIEWS_FILE, ViewBank, pixel_size,
};
use super::body::SilhouetteBody;
use super::simplify::simplify_for_silhouettes;
use crate::mesh::{MESH, MESH_FILE, load_mesh};
use crate::pointcloud::Units;
use crate::table::write_table;

/// The `render.views` kind.
pub struct RenderViews {
    spec: KindSpec,
}

#[derive(Deserialize)]
struct Params {
    views: usize,
    resolution_px: usize,
    projection: String,
    distance_m: f64,
    simplify_above_faces: usize,
    max_area_error_pct: f64,
}

/// How far (in bank pixels) the first simplification tried may move the surface; it
/// is divided by √2 until the check passes, so the coarsest mesh within the bound is used.
const DEVIATION_PX: f64 = 1.0;

impl RenderViews {
    /// The kind with its spec.
    pub fn new() -> RenderViews {
        RenderViews {
            spec: KindSpec {
                name: "render.views".into(),
                version: 2,
                summary: "Silhouettes of a mesh from the N directions of a Fibonacci sphere (the view bank)".into(),
                doc: "Paper §2.1, Fig. 2 (docs/matching.md). View i of N looks at the mesh's centre of volume \
                      from d_i: z = 1 − (2i+1)/N, r = √(1 − z²), φ = i·π(3 − √5). Each silhouette is a binary \
                      mask of resolution_px², every pixel whose centre lies inside the projected mesh set \
                      (exact: closed meshes are filled from their contour edges, which gives the same mask as \
                      filling all faces; open meshes fill all faces). The pixel size is the same for every view, \
                      so pixels × pixel_area_m2 is the projected area (orthographic). Per view in views.parquet: \
                      direction, pixels, area, Hu moments, the paper's rectangle angle, side and side ratio, \
                      principal axis. `show --out` also writes every mask as masks/NNNNNN.png. Meshes with more \
                      than simplify_above_faces faces (reconstructions: ~800 k) are drawn from a simplified \
                      copy (meshoptimizer edge collapse, surface moved by at most 1, 1/√2, ½ … pixel, the coarsest that passes) when its silhouette \
                      areas on 64 check views at twice the resolution stay within max_area_error_pct of the \
                      full mesh's; the measured error is in bank.json (`simplification`)."
                    .into(),
                inputs: vec![PortSpec::new("mesh", MESH, "the particle mesh in metres (synth.shape, mesh.scale, mesh.import)")],
                any_inputs: None,
                outputs: vec![PortSpec::new("views", VIEW_BANK, "bank.json, masks.bin, views.parquet")],
                params: vec![
                    ParamSpec::optional("views", ParamType::Int, json!(2000), "N, directions on the Fibonacci sphere (spacing ≈ 193°/√N)")
                        .range(Some(20.0), Some(200_000.0))
                        .resolution(Finer::Larger),
                    ParamSpec::optional(
                        "resolution_px",
                        ParamType::Int,
                        json!(256),
                        "width and height of every silhouette (below 32 px Hu moments mean little)",
                    )
                    .unit("px")
                    .range(Some(32.0), Some(4096.0))
                    .resolution(Finer::Larger),
                    ParamSpec::optional(
                        "projection",
                        ParamType::Choice(vec!["orthographic".into(), "perspective".into()]),
                        json!("orthographic"),
                        "parallel rays (exact projected areas) or a pinhole at distance_m",
                    ),
                    ParamSpec::optional("distance_m", ParamType::Float, json!(1.0), "perspective: camera distance from the centre")
                        .unit("m")
                        .range(Some(1e-4), Some(1e4)),
                    ParamSpec::optional(
                        "simplify_above_faces",
                        ParamType::Int,
                        json!(50_000),
                        "meshes with more faces are drawn from a simplified copy, checked against max_area_error_pct",
                    )
                    .range(Some(0.0), None),
                    ParamSpec::optional(
                        "max_area_error_pct",
                        ParamType::Float,
                        json!(0.2),
                        "largest silhouette-area error a simplification may cause on the check views (0: never simplify)",
                    )
                    .unit("%")
                    .range(Some(0.0), Some(5.0)),
                ],
            },
        }
    }
}

impl Default for RenderViews {
    fn default() -> Self {
        RenderViews::new()
    }
}

impl NodeKind for RenderViews {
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
        let loaded = load_mesh(ctx, ctx.input("mesh")?)?;
        if loaded.info.units != Units::M {
            return Err(NodeError::new(format!(
                "{MESH_FILE}: the mesh is in structure-from-motion units, not metres: scale it first \
                 (mesh.scale), or the areas of the views would be wrong"
            )));
        }
        let body = SilhouetteBody::new(&loaded.mesh)
            .map_err(|e| NodeError::new(format!("{MESH_FILE}: {e}")))?;
        if !body.closed {
            tracing::warn!(
                "{MESH_FILE} is not closed: silhouettes fill every face, and the centre is the centre of area"
            );
        }
        let projection = if p.projection == "perspective" {
            Projection::Perspective
        } else {
            Projection::Orthographic
        };
        if projection == Projection::Perspective && p.distance_m <= body.radius * 1.05 {
            return Err(NodeError::new(format!(
                "distance_m = {} m puts the camera inside the mesh's bounding sphere (radius {:.4} m)",
                p.distance_m, body.radius
            )));
        }
        let spec = BankSpec {
            views: p.views,
            resolution: p.resolution_px,
            projection,
            distance_m: p.distance_m,
        };
        let simplified = if p.max_area_error_pct > 0.0
            && body.mesh.faces.len() > p.simplify_above_faces
        {
            let pixel = pixel_size(&body, &spec);
            let found = simplify_for_silhouettes(&body, pixel, DEVIATION_PX, p.max_area_error_pct);
            match &found {
                Some((_, s)) => tracing::info!(
                    "drawing from {} of {} faces: silhouette areas within {:.3} % (mean {:.3} %) on {} check views",
                    s.faces,
                    s.faces_full,
                    s.max_area_error_pct,
                    s.mean_area_error_pct,
                    s.check_views
                ),
                None => tracing::info!(
                    "no simplification of the {} faces keeps the silhouettes within {} %: drawing the full mesh",
                    body.mesh.faces.len(),
                    p.max_area_error_pct
                ),
            }
            found
        } else {
            None
        };
        let total = p.views as u64;
        let ctx_ref: &NodeContext<'_> = ctx;
        let bank = ViewBank::render(
            &body,
            simplified.as_ref().map(|(b, s)| (b, s.clone())),
            &spec,
            &|n| ctx_ref.progress(n, total, "views"),
        );
        let dir = ctx.out_dir("views")?;
        let write = |name: &str, bytes: &[u8]| {
            std::fs::write(dir.join(name), bytes)
                .map_err(|e| NodeError::new(format!("writing {name}: {e}")))
        };
        let info = serde_json::to_vec_pretty(&bank.info)
            .map_err(|e| NodeError::new(format!("{BANK_FILE}: {e}")))?;
        write(BANK_FILE, &info)?;
        write(MASKS_FILE, &bank.mask_bytes())?;
        let mut table = bank.table().map_err(NodeError::new)?;
        write_table(&mut table, &dir.join(VIEWS_FILE))
    }
}
