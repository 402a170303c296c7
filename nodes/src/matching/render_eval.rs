//! How well a rotation explains the observed silhouettes: the mesh rendered through a
//! pinhole on the camera's ray at the tracked distance, on the observed grid, its
//! centroid moved onto the observed one (the tracked position is the centroid of the
//! image blobs, not the centre of mass), then intersection over union.

use nalgebra::{Matrix3, UnitQuaternion, Vector3};

use super::observe::Observed;
use crate::render::mask::RunSums;
use crate::render::raster::{Scratch, for_each_span};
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
///
/// For a closed mesh the rendered silhouette is never drawn: its centroid and its
/// overlap with the observed mask are summed over the runs of its contour fill, the
/// same runs [`render`] would set, so the figure is the same to the last bit.
pub fn iou(
    body: &SilhouetteBody,
    obs: &Observed,
    q: &UnitQuaternion<f64>,
    s: &mut EvalScratch,
) -> f64 {
    let m = body_to_ray(obs, q);
    if !body.uses_contours() {
        render(body, obs, &m, s);
        return s.mask.as_ref().map_or(0.0, |r| r.iou(&obs.mask));
    }
    let (w, h) = (obs.mask.width, obs.mask.height);
    let c = w as f64 / 2.0;
    if body
        .project_pinhole(&m, obs.distance_m, obs.spacing_m, [c, c], &mut s.pts)
        .is_none()
    {
        return 0.0;
    }
    body.trace(&s.pts, &mut s.raster);
    let mut drawn = RunSums::default();
    for_each_span(&mut s.raster, [0.0, 0.0], w, h, |j, i0, i1| {
        drawn.add(j, i0, i1)
    });
    let Some((cx, cy)) = drawn.centroid() else {
        return 0.0;
    };
    let shift = [obs.moments.cx - cx, obs.moments.cy - cy];
    let (mut inter, mut rendered) = (0u64, 0u64);
    for_each_span(&mut s.raster, shift, w, h, |j, i0, i1| {
        inter += obs.mask.count_span(j, i0, i1);
        rendered += (i1 - i0) as u64;
    });
    let union = obs.mask.count() + rendered - inter;
    if union == 0 {
        0.0
    } else {
        inter as f64 / union as f64
    }
}

/// Where the body's centre (of volume) lies relative to the tracked position, across
/// the camera's ray, for orientation `q`: the observed silhouette's centroid minus the
/// centroid of the silhouette the body would cast with its centre on the ray, in
/// metres along the ray frame's x and y. The tracked position is the blobs' centroid,
/// which for a sheet or a crumpled piece is not the image of one body point; this is
/// the displacement that makes the rendered silhouette sit where the observed one is.
pub fn centre_offset(
    body: &SilhouetteBody,
    obs: &Observed,
    q: &UnitQuaternion<f64>,
    s: &mut EvalScratch,
) -> Option<[f64; 2]> {
    let n = obs.mask.width;
    let mut mask = s
        .mask
        .take()
        .filter(|m| m.width == n && m.height == obs.mask.height)
        .unwrap_or_else(|| Mask::new(n, obs.mask.height));
    let c = n as f64 / 2.0;
    let m = body_to_ray(obs, q);
    let drawn = body
        .project_pinhole(&m, obs.distance_m, obs.spacing_m, [c, c], &mut s.pts)
        .map(|_| body.draw(&s.pts, &mut mask, &mut s.raster));
    let out = drawn.and_then(|_| mask.centroid()).map(|(cx, cy)| {
        [
            (obs.moments.cx - cx) * obs.spacing_m,
            (obs.moments.cy - cy) * obs.spacing_m,
        ]
    });
    s.mask = Some(mask);
    out
}

/// The point where the rays of two cameras (centres `c`, unit directions `u`) come
/// closest: the midpoint of their common perpendicular; `None` for parallel rays.
pub fn closest_point(c: [Vector3<f64>; 2], u: [Vector3<f64>; 2]) -> Option<Vector3<f64>> {
    let w = c[0] - c[1];
    let (a, b, e) = (u[0].dot(&u[0]), u[0].dot(&u[1]), u[1].dot(&u[1]));
    let (d, f) = (u[0].dot(&w), u[1].dot(&w));
    let den = a * e - b * b;
    if den.abs() <= 1e-12 * a * e {
        return None;
    }
    let s = (b * f - e * d) / den;
    let t = (a * f - b * d) / den;
    Some((c[0] + u[0] * s + c[1] + u[1] * t) / 2.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::shapes;
    use crate::render::descriptors::Moments;
    use dragflow_geometry::test_random::Lcg;
    use rand_core::SeedableRng;

    #[test]
    fn the_iou_summed_over_runs_is_the_iou_of_the_drawn_masks() {
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(4);
        let body = SilhouetteBody::new(&shapes::plastic(0.04, &mut rng)).unwrap();
        assert!(body.uses_contours());
        let n = 120;
        let spacing = 2.0 * body.radius / (0.6 * n as f64);
        let mut obs = Observed {
            world_to_ray: Matrix3::identity(),
            distance_m: 0.8,
            spacing_m: spacing,
            mask: Mask::new(n, n),
            moments: Moments::of_mask(&Mask::new(n, n)),
            coarse: Mask::new(1, 1),
            coarse_moments: Moments::of_mask(&Mask::new(1, 1)),
            coarse_spacing_m: spacing,
            raw: Mask::new(1, 1),
            threshold: 0.0,
        };
        // The observed silhouette: the body drawn in one pose, off the grid's centre.
        let q0 = UnitQuaternion::from_euler_angles(0.3, -0.7, 1.1);
        let mut s = EvalScratch::default();
        body.project_pinhole(
            &body_to_ray(&obs, &q0),
            0.8,
            spacing,
            [47.3, 71.9],
            &mut s.pts,
        )
        .unwrap();
        body.draw(&s.pts, &mut obs.mask, &mut s.raster);
        obs.moments = Moments::of_mask(&obs.mask);
        // The same pose: the same outline but for where the centroids put it.
        assert!(iou(&body, &obs, &q0, &mut s) > 0.99);
        let mut lcg = Lcg(9);
        let mut seen = Vec::new();
        for _ in 0..300 {
            let a = [lcg.uniform(), lcg.uniform(), lcg.uniform()].map(|u| (u - 0.5) * 7.0);
            let q = UnitQuaternion::from_euler_angles(a[0], a[1], a[2]);
            let mut reference = EvalScratch::default();
            render(&body, &obs, &body_to_ray(&obs, &q), &mut reference);
            let drawn = reference.mask.as_ref().unwrap().iou(&obs.mask);
            let quick = iou(&body, &obs, &q, &mut s);
            assert_eq!(quick.to_bits(), drawn.to_bits(), "{q:?}");
            seen.push(quick);
        }
        seen.sort_by(f64::total_cmp);
        assert!(
            seen[0] < 0.7 && seen[299] > 0.9,
            "{} .. {}",
            seen[0],
            seen[299]
        );
    }

    #[test]
    fn the_closest_point_of_two_rays_is_the_midpoint_of_their_common_perpendicular() {
        // Skew rays: along x through the origin, along z through (2, 1, 0).
        let c = [Vector3::zeros(), Vector3::new(2.0, 1.0, -5.0)];
        let u = [Vector3::x(), Vector3::z()];
        let p = closest_point(c, u).unwrap();
        assert!((p - Vector3::new(2.0, 0.5, 0.0)).norm() < 1e-12, "{p}");
        // Rays that meet: their meeting point, whatever the directions' lengths.
        let c = [Vector3::new(-0.15, 0.0, 0.0), Vector3::new(0.15, 0.0, 0.0)];
        let x = Vector3::new(0.02, 1.7, -0.03);
        let u = [(x - c[0]) * 3.0, (x - c[1]) * 0.5];
        assert!((closest_point(c, u).unwrap() - x).norm() < 1e-12);
        // Parallel rays meet nowhere.
        assert!(closest_point(c, [Vector3::y(), Vector3::y() * 2.0]).is_none());
    }
}
