//! The paper's shape matching (§3, Fig. 7), from the left camera: every bank view is
//! cropped to the particle-to-frame ratio of the camera's crop, resampled to its size
//! and blurred; its Hu moments are compared with the camera silhouette's
//! (`matchShapes` I1 distance); the minimum-area rectangle's angle and side (short or
//! long) must agree, and the view that minimises Hu distance × angle difference wins.
//! The in-plane rotation is the difference of the rectangle angles.

use nalgebra::{Rotation3, UnitQuaternion, Vector3};

use super::observe::Observed;
use crate::render::ViewBank;
use crate::render::bank::view_rotation;
use crate::render::descriptors::{Moments, hu_distance, min_area_rect};

/// The paper's match of one frame.
#[derive(Clone, Copy, Debug)]
pub struct PaperMatch {
    /// Body → world.
    pub q: UnitQuaternion<f64>,
    /// The matched view.
    pub view: usize,
    /// Hu distance × angle difference (degrees), the paper's criterion.
    pub score: f64,
    /// The Hu distance alone.
    pub hu_distance: f64,
}

/// Separable Gaussian blur of a `w` × `h` grey image.
fn blur(img: &[f64], w: usize, h: usize, sigma: f64) -> Vec<f64> {
    if sigma <= 0.0 {
        return img.to_vec();
    }
    let r = (3.0 * sigma).ceil() as isize;
    let k: Vec<f64> = (-r..=r)
        .map(|x| (-(x * x) as f64 / (2.0 * sigma * sigma)).exp())
        .collect();
    let norm: f64 = k.iter().sum();
    let pass = |src: &[f64], horizontal: bool| -> Vec<f64> {
        let mut out = vec![0.0; w * h];
        for j in 0..h as isize {
            for i in 0..w as isize {
                let mut acc = 0.0;
                for (t, kv) in k.iter().enumerate() {
                    let d = t as isize - r;
                    let (x, y) = if horizontal { (i + d, j) } else { (i, j + d) };
                    if x >= 0 && y >= 0 && x < w as isize && y < h as isize {
                        acc += kv * src[y as usize * w + x as usize];
                    }
                }
                out[j as usize * w + i as usize] = acc / norm;
            }
        }
        out
    };
    pass(&pass(img, true), false)
}

/// The paper's match of the left camera's silhouette, or `None` when no view has the
/// same rectangle side.
pub fn paper_match(bank: &ViewBank, left: &Observed, blur_px: f64) -> Option<PaperMatch> {
    let obs = &left.raw;
    let (ox0, oy0, ox1, oy1) = obs.bbox()?;
    let (ow, oh) = (ox1 - ox0, oy1 - oy0);
    let obs_hu = Moments::of_mask(obs).hu();
    let obs_rect = min_area_rect(obs)?;
    let (cw, ch) = (obs.width, obs.height);
    // Crop centre and the blob's size: the bank crop keeps the same ratio.
    let (ocx, ocy) = ((ox0 + ox1) as f64 / 2.0, (oy0 + oy1) as f64 / 2.0);
    let osize = ow.max(oh) as f64;
    const SUB: usize = 4;
    let mut best: Option<PaperMatch> = None;
    let mut grey = vec![0.0; cw * ch];
    for (v, d) in bank.views.iter().enumerate() {
        let Some(rect) = d.rect else { continue };
        if rect.paper_side_is_long() != obs_rect.paper_side_is_long() {
            continue;
        }
        let m = &bank.masks[v];
        let Some((bx0, by0, bx1, by1)) = d.bbox else {
            continue;
        };
        let (bcx, bcy) = ((bx0 + bx1) as f64 / 2.0, (by0 + by1) as f64 / 2.0);
        let scale = (bx1 - bx0).max(by1 - by0) as f64 / osize; // bank px per crop px
        for j in 0..ch {
            for i in 0..cw {
                let mut hit = 0;
                for sj in 0..SUB {
                    for si in 0..SUB {
                        let x = i as f64 + (si as f64 + 0.5) / SUB as f64 - ocx;
                        let y = j as f64 + (sj as f64 + 0.5) / SUB as f64 - ocy;
                        let (bx, by) = (bcx + x * scale, bcy + y * scale);
                        if bx >= 0.0 && by >= 0.0 && m.get(bx as usize, by as usize) {
                            hit += 1;
                        }
                    }
                }
                grey[j * cw + i] = f64::from(hit) / (SUB * SUB) as f64;
            }
        }
        let blurred = blur(&grey, cw, ch, blur_px);
        let hu = Moments::of_points(
            blurred
                .iter()
                .enumerate()
                .filter(|(_, g)| **g > 0.0)
                .map(|(k, g)| ((k % cw) as f64, (k / cw) as f64, *g)),
        )
        .hu();
        let dist = hu_distance(&obs_hu, &hu);
        let dangle = (obs_rect.paper_angle_deg() - rect.paper_angle_deg()).abs();
        let score = dist * dangle;
        if best.is_none_or(|b| score < b.score || (score == b.score && dist < b.hu_distance)) {
            // In-plane turn: rectangle angles count counter-clockwise on screen, the ray
            // frame's turn ψ runs from x towards y (down), so ψ = −Δ.
            let psi = -(obs_rect.long_side_deg - rect.long_side_deg).to_radians();
            let rz = Rotation3::from_axis_angle(&Vector3::z_axis(), psi).into_inner();
            let m = left.world_to_ray.transpose() * rz * view_rotation(&d.direction);
            best = Some(PaperMatch {
                q: UnitQuaternion::from_matrix(&m),
                view: v,
                score,
                hu_distance: dist,
            });
        }
    }
    best
}
