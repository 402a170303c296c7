//! How well a rotation explains the observed silhouettes: the mesh rendered through a
//! pinhole on the camera's ray at the tracked distance, on the observed grid, its
//! centroid moved onto the observed one (the tracked position is the centroid of the
//! image blobs, not the centre of mass), then intersection over union.

use nalgebra::{Matrix3, UnitQuaternion};

use super::observe::Observed;
use crate::render::raster::Scratch;
use crate::render::{Mask, SilhouetteBody};

/// Reusable buffers for [`iou`].
#[derive(Default)]
pub struct EvalScratch {
    pts: Vec<[f64; 2]>,
    raster: Scratch,
    mask: Option<Mask>,
}

/// Body → ray-frame rotation of orientation `q` (body → world) seen in `obs`.
pub fn body_to_ray(obs: &Observed, q: &UnitQuaternion<f64>) -> Matrix3<f64> {
    obs.world_to_ray * q.to_rotation_matrix().into_inner()
}

/// The rendered silhouette of `body` with body → ray rotation `m`, centroid on the
/// observed one, in `s.mask`; returns its pixel count.
pub fn render(body: &SilhouetteBody, obs: &Observed, m: &Matrix3<f64>, s: &mut EvalScratch) -> u64 {
    let n = obs.mask.width;
    let mut mask = s
        .mask
        .take()
        .unwrap_or_else(|| Mask::new(n, obs.mask.height));
    if mask.width != n || mask.height != obs.mask.height {
        mask = Mask::new(n, obs.mask.height);
    }
    let c = n as f64 / 2.0;
    if body
        .project_pinhole(m, obs.distance_m, obs.spacing_m, [c, c], &mut s.pts)
        .is_none()
    {
        mask.clear();
    } else {
        body.draw(&s.pts, &mut mask, &mut s.raster);
        if let Some((cx, cy)) = mask.centroid() {
            let shift = [obs.moments.cx - cx, obs.moments.cy - cy];
            body.redraw_shifted(&mut s.pts, shift, &mut mask, &mut s.raster);
        }
    }
    let count = mask.count();
    s.mask = Some(mask);
    count
}

/// Intersection over union of the rendered and the observed silhouette.
pub fn iou(
    body: &SilhouetteBody,
    obs: &Observed,
    q: &UnitQuaternion<f64>,
    s: &mut EvalScratch,
) -> f64 {
    let m = body_to_ray(obs, q);
    render(body, obs, &m, s);
    s.mask.as_ref().map_or(0.0, |r| r.iou(&obs.mask))
}
