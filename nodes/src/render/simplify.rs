//! Coarser meshes for silhouettes, with their error measured.
//!
//! A mesh from `mesh.reconstruct` has ~800 k faces, most of them far smaller than a
//! pixel of any silhouette rendered from it. The contour rasterizer is exact, but it
//! classifies every face of every view, so a view bank of such a mesh, and above all
//! the matcher (which renders the mesh some hundred times a frame), pay for detail no
//! pixel shows. meshoptimizer's edge-collapse simplification (Garland–Heckbert
//! quadrics, topology preserving, vertices kept where they were) removes faces while
//! the surface moves less than a given distance; here that distance is a fraction of a
//! pixel, and the silhouette areas of the coarse mesh are then compared with the full
//! mesh's on check views at twice the resolution, so that the error the
//! simplification causes is measured, not assumed.

use nalgebra::Vector3;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::bank::view_rotation;
use super::body::SilhouetteBody;
use super::mask::Mask;
use super::raster::Scratch;
use super::sphere::fibonacci;
use crate::mesh::TriMesh;

/// Views on which a simplification is checked.
pub const CHECK_VIEWS: usize = 64;

/// How a body was simplified and what that did to its silhouettes (in `bank.json`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SimplificationInfo {
    /// Faces of the full mesh.
    pub faces_full: usize,
    /// Faces of the mesh the silhouettes were drawn from.
    pub faces: usize,
    /// Largest distance the surface was allowed to move, m (the sum of both passes).
    pub max_deviation_m: f64,
    /// The first pass's deviation (see [`coarse_mesh`]), m.
    pub base_deviation_m: f64,
    /// Whether the coarse mesh is closed (drawn from its contour) or filled face by face.
    pub closed: bool,
    /// Directions on the Fibonacci sphere the areas were compared on.
    pub check_views: usize,
    /// Resolution of the check views, px (pixel edge `check_pixel_m`).
    pub check_resolution_px: usize,
    /// Pixel edge of the check views, m.
    pub check_pixel_m: f64,
    /// Largest |coarse − full| / full silhouette area over the check views, %.
    pub max_area_error_pct: f64,
    /// Mean of the same, %.
    pub mean_area_error_pct: f64,
}

/// The faces of `mesh` after an edge-collapse simplification that moves the surface by
/// at most `max_deviation` (its units), with unused vertices dropped.
pub fn simplify_mesh(mesh: &TriMesh, max_deviation: f64) -> TriMesh {
    let positions: Vec<[f32; 3]> = mesh
        .vertices
        .iter()
        .map(|v| [v.x as f32, v.y as f32, v.z as f32])
        .collect();
    let indices: Vec<u32> = mesh.faces.iter().flatten().copied().collect();
    // meshoptimizer's error is relative to the mesh's extent unless told otherwise.
    let kept = meshopt::simplify_decoder(
        &indices,
        &positions,
        0,
        max_deviation as f32,
        meshopt::SimplifyOptions::ErrorAbsolute,
        None,
    );
    let mut remap = vec![u32::MAX; mesh.vertices.len()];
    let mut vertices = Vec::new();
    let mut faces = Vec::with_capacity(kept.len() / 3);
    for tri in kept.chunks_exact(3) {
        let face = [tri[0], tri[1], tri[2]].map(|i| {
            let slot = &mut remap[i as usize];
            if *slot == u32::MAX {
                *slot = vertices.len() as u32;
                vertices.push(mesh.vertices[i as usize]);
            }
            *slot
        });
        faces.push(face);
    }
    TriMesh { vertices, faces }
}

/// The coarse mesh of a simplification in two passes: `base_deviation` from the full
/// mesh (the one expensive pass), then the rest of `deviation` from that (cheap: the
/// base is small). Checks try several deviations; this way each costs the small pass
/// only, and the matcher rebuilds the bank's mesh from the two numbers.
pub fn coarse_mesh(mesh: &TriMesh, base_deviation: f64, deviation: f64) -> TriMesh {
    let base = simplify_mesh(mesh, base_deviation);
    coarser(&base, base_deviation, deviation)
}

/// The second pass of [`coarse_mesh`] from its `base`.
fn coarser(base: &TriMesh, base_deviation: f64, deviation: f64) -> TriMesh {
    if deviation > base_deviation {
        simplify_mesh(base, deviation - base_deviation)
    } else {
        base.clone()
    }
}

/// Silhouette areas (pixels) of `body` along `dirs`, orthographic, `size`² pixels of
/// edge `pixel` centred on the body's centre.
fn check_areas(body: &SilhouetteBody, dirs: &[Vector3<f64>], size: usize, pixel: f64) -> Vec<u64> {
    dirs.par_iter()
        .map_init(
            || (Vec::new(), Scratch::default(), Mask::new(size, size)),
            |(pts, scratch, mask), d| {
                let c = size as f64 / 2.0;
                body.project_ortho(&view_rotation(d), pixel, [c, c], pts);
                body.draw(pts, mask, scratch);
                mask.count()
            },
        )
        .collect()
}

/// `full` simplified for silhouettes whose pixels are `pixel_m` wide: the surface may
/// move by `deviation_px` pixels; the result is checked on [`CHECK_VIEWS`] views at
/// twice the resolution (pixel `pixel_m` / 2), and the deviation divided by √2 (up
/// to seven times) while the worst area error exceeds `max_area_error_pct`: the
/// coarsest mesh within the bound. `None` when no
/// simplification keeps within it, or none removes enough faces to matter (a quarter).
pub fn simplify_for_silhouettes(
    full: &SilhouetteBody,
    pixel_m: f64,
    deviation_px: f64,
    max_area_error_pct: f64,
) -> Option<(SilhouetteBody, SimplificationInfo)> {
    let check_pixel = pixel_m / 2.0;
    let size = ((2.1 * full.radius / check_pixel).ceil() as usize).clamp(16, 4096);
    let dirs = fibonacci(CHECK_VIEWS);
    let reference = check_areas(full, &dirs, size, check_pixel);
    // Deviations from `deviation_px` pixels down by factors of √2, coarsest first.
    let tries: Vec<f64> = (0..8)
        .map(|k| deviation_px * pixel_m / std::f64::consts::SQRT_2.powi(k))
        .collect();
    let base_deviation = tries[tries.len() - 1];
    let base = simplify_mesh(&full.mesh, base_deviation);
    for &deviation in &tries {
        let coarse_mesh = coarser(&base, base_deviation, deviation);
        if coarse_mesh.faces.len() * 4 > full.mesh.faces.len() * 3 || coarse_mesh.faces.is_empty() {
            return None;
        }
        let coarse = full.with_mesh(coarse_mesh);
        let areas = check_areas(&coarse, &dirs, size, check_pixel);
        let errors: Vec<f64> = areas
            .iter()
            .zip(&reference)
            .map(|(&a, &r)| 100.0 * (a as f64 - r as f64).abs() / (r as f64).max(1.0))
            .collect();
        let max = errors.iter().copied().fold(0.0, f64::max);
        tracing::debug!(
            "simplified to {} faces (deviation {deviation:.3e} m, contour fill {}): worst area error {max:.3} %",
            coarse.mesh.faces.len(),
            coarse.uses_contours()
        );
        if max <= max_area_error_pct {
            let info = SimplificationInfo {
                faces_full: full.mesh.faces.len(),
                faces: coarse.mesh.faces.len(),
                max_deviation_m: deviation,
                base_deviation_m: base_deviation,
                closed: coarse.uses_contours(),
                check_views: dirs.len(),
                check_resolution_px: size,
                check_pixel_m: check_pixel,
                max_area_error_pct: max,
                mean_area_error_pct: errors.iter().sum::<f64>() / errors.len() as f64,
            };
            return Some((coarse, info));
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::shapes;

    #[test]
    fn a_fine_sphere_simplifies_within_the_bound() {
        // 327 680 faces (icosphere level 7) of a 30 mm sphere: far finer than a pixel.
        let full = SilhouetteBody::new(&shapes::sphere(0.03, 7)).unwrap();
        let pixel = 2.08 * full.radius / 256.0;
        let (coarse, info) = simplify_for_silhouettes(&full, pixel, 0.25, 0.2).unwrap();
        assert!(info.faces * 10 < info.faces_full, "{info:?}");
        assert!(info.max_area_error_pct <= 0.2 && info.closed, "{info:?}");
        // The matcher rebuilds the same mesh from bank.json's two numbers.
        let again = coarse_mesh(&full.mesh, info.base_deviation_m, info.max_deviation_m);
        assert_eq!(again.faces, coarse.mesh.faces);
        assert_eq!(again.vertices, coarse.mesh.vertices);
        // The body frame does not move: same centre and radius.
        assert_eq!(coarse.centre, full.centre);
        assert_eq!(coarse.radius, full.radius);
        // Independently of the check: the coarse silhouette's area against πr² on
        // directions the check did not use.
        let circle = std::f64::consts::PI * 0.015f64.powi(2);
        let mut buf = crate::render::AreaBuffers::default();
        for d in [
            Vector3::new(0.31, -0.52, 0.79),
            Vector3::new(-0.9, 0.1, 0.2),
        ] {
            let d = d.normalize();
            let (a, b) = (
                coarse.projected_area(&d, 1024, &mut buf),
                full.projected_area(&d, 1024, &mut buf),
            );
            assert!((a / b - 1.0).abs() < 0.002, "{a} vs {b}");
            assert!((b / circle - 1.0).abs() < 0.002, "{b} vs {circle}");
        }
    }

    #[test]
    fn coarse_meshes_are_refused_when_nothing_is_gained() {
        // A cube has 12 faces: nothing to remove.
        let full = SilhouetteBody::new(&shapes::cuboid(0.02, 0.02, 0.02)).unwrap();
        assert!(simplify_for_silhouettes(&full, 1e-4, 0.25, 0.2).is_none());
    }

    #[test]
    fn deviations_are_bounded() {
        let mesh = shapes::sphere(0.03, 5);
        let coarse = simplify_mesh(&mesh, 1e-4);
        assert!(coarse.faces.len() < mesh.faces.len());
        // Kept vertices are original vertices, unmoved.
        for v in &coarse.vertices {
            assert!(mesh.vertices.contains(v));
        }
        assert!(coarse.topology().is_closed());
    }
}
