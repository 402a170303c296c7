//! Candidate orientations from the view bank, and their refinement against the
//! silhouettes of both cameras.
//!
//! Coarse: every bank view, its mirror image (the antipodal view) and both senses of
//! its principal axis is laid onto one camera's silhouette (centroids on each other,
//! principal axes aligned, metric scale) and scored by IoU; views whose area differs
//! from the observed one by more than the tolerance are skipped. Each of the best
//! poses of one camera is a full rotation, so it predicts the other camera's view
//! (the nearest bank view along that camera's ray, turned in-plane as the rotation
//! says) and is scored there too. Fine: a pattern search over small rotations
//! maximises the sum of both cameras' IoU with the mesh rendered through each camera.

use std::f64::consts::PI;

use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};

use super::observe::Observed;
use super::render_eval::{EvalScratch, iou};
use crate::render::bank::view_rotation;
use crate::render::sphere::nearest;
use crate::render::{SilhouetteBody, ViewBank};

/// A candidate orientation with its score.
#[derive(Clone, Copy, Debug)]
pub struct Candidate {
    /// Body → world.
    pub q: UnitQuaternion<f64>,
    /// Sum of the cameras' IoU (bank estimate or rendered).
    pub score: f64,
    /// The bank view it came from.
    pub view: usize,
}

/// Observed points: all set pixels, and those on even rows and columns.
type PointSets = (Vec<[f64; 2]>, Vec<[f64; 2]>);

/// Observed set pixels relative to the centroid, in metres: all of them, and those on
/// even rows and columns (a quarter, for a first estimate of every candidate).
fn centred_points(obs: &Observed) -> PointSets {
    let (m, s) = (&obs.coarse_moments, obs.coarse_spacing_m);
    let mut pts = Vec::with_capacity(obs.coarse.count() as usize);
    let mut sparse = Vec::with_capacity(pts.capacity() / 4 + 1);
    obs.coarse.for_each_set(|i, j| {
        let p = [(i as f64 - m.cx) * s, (j as f64 - m.cy) * s];
        pts.push(p);
        if i % 2 == 0 && j % 2 == 0 {
            sparse.push(p);
        }
    });
    (pts, sparse)
}

/// IoU of bank view `v` (mirrored or not) turned by `psi` against the centred points
/// `pts`, `all` of them or a sample of them (the hits are scaled up to `all`).
fn bank_iou(
    bank: &ViewBank,
    v: usize,
    mirror: bool,
    psi: f64,
    pts: &[[f64; 2]],
    all: usize,
    scale: f64,
) -> f64 {
    let (m, d) = (&bank.masks[v], &bank.views[v]);
    let (s, c) = (-psi).sin_cos();
    let k = 1.0 / bank.info.pixel_size_m;
    // Bank pixel coordinates + ½ as one affine map of the point (mirror folded in).
    let sx = if mirror { -k } else { k };
    let (a, b, e, f) = (sx * c, -sx * s, k * s, k * c);
    let (ou, ow) = (d.moments.cx + 0.5, d.moments.cy + 0.5);
    let mut hits = 0u64;
    for o in pts {
        let u = a * o[0] + b * o[1] + ou;
        let w = e * o[0] + f * o[1] + ow;
        // Truncation is the floor for the non-negative values that can hit.
        if u >= 0.0 && w >= 0.0 && m.get(u as usize, w as usize) {
            hits += 1;
        }
    }
    let hits = hits as f64 * all as f64 / pts.len().max(1) as f64;
    let bank_px = d.pixels as f64 * scale;
    let union = all as f64 + bank_px - hits;
    if union > 0.0 { hits / union } else { 0.0 }
}

/// World rotation of bank view `v` (mirrored or not) turned by `psi` in `obs`'s ray frame.
fn pose(bank: &ViewBank, v: usize, mirror: bool, psi: f64, obs: &Observed) -> UnitQuaternion<f64> {
    let mut view = view_rotation(&bank.views[v].direction);
    if mirror {
        // The antipodal camera: image x reversed, looking the other way.
        for k in 0..3 {
            view[(0, k)] = -view[(0, k)];
            view[(2, k)] = -view[(2, k)];
        }
    }
    let rz = Rotation3::from_axis_angle(&Vector3::z_axis(), psi).into_inner();
    let m = obs.world_to_ray.transpose() * rz * view;
    UnitQuaternion::from_matrix(&m)
}

/// The bank's estimate of how well rotation `q` explains `obs`.
fn predicted_iou(
    bank: &ViewBank,
    q: &UnitQuaternion<f64>,
    obs: &Observed,
    pts: &[[f64; 2]],
    dirs: &[Vector3<f64>],
) -> (f64, usize) {
    let m: Matrix3<f64> = obs.world_to_ray * q.to_rotation_matrix().into_inner();
    let look = m.row(2).transpose();
    let Some(v) = nearest(dirs, &-look) else {
        return (0.0, 0);
    };
    let a = m * view_rotation(&dirs[v]).transpose();
    let psi = a[(1, 0)].atan2(a[(0, 0)]);
    let scale = (bank.info.pixel_size_m / obs.coarse_spacing_m).powi(2);
    (bank_iou(bank, v, false, psi, pts, pts.len(), scale), v)
}

/// The best bank poses for one camera's silhouette: every pose scored on a quarter
/// of the points, the best 4 × `keep` of them again on all.
fn one_camera(
    bank: &ViewBank,
    obs: &Observed,
    (pts, sparse): (&[[f64; 2]], &[[f64; 2]]),
    tolerance: f64,
    keep: usize,
) -> Vec<(f64, usize, bool, f64)> {
    let obs_area = pts.len() as f64 * obs.coarse_spacing_m.powi(2);
    let scale = (bank.info.pixel_size_m / obs.coarse_spacing_m).powi(2);
    let theta_o = obs.coarse_moments.principal_angle();
    let mut best: Vec<(f64, usize, bool, f64)> = Vec::new();
    for (v, d) in bank.views.iter().enumerate() {
        let area = d.pixels as f64 * bank.info.pixel_area_m2;
        if area <= 0.0 || (area / obs_area - 1.0).abs() > tolerance {
            continue;
        }
        let theta_b = d.moments.principal_angle();
        for mirror in [false, true] {
            let base = if mirror {
                theta_o + theta_b
            } else {
                theta_o - theta_b
            };
            for flip in [0.0, PI] {
                let psi = base + flip;
                let s = bank_iou(bank, v, mirror, psi, sparse, pts.len(), scale);
                best.push((s, v, mirror, psi));
            }
        }
    }
    let order = |a: &(f64, usize, bool, f64), b: &(f64, usize, bool, f64)| {
        b.0.total_cmp(&a.0)
            .then(a.1.cmp(&b.1))
            .then(a.2.cmp(&b.2))
            .then(a.3.total_cmp(&b.3))
    };
    best.sort_by(order);
    best.truncate(4 * keep);
    for c in best.iter_mut() {
        c.0 = bank_iou(bank, c.1, c.2, c.3, pts, pts.len(), scale);
    }
    best.sort_by(order);
    best.truncate(keep);
    best
}

/// Candidate orientations from the bank, best first.
pub fn bank_candidates(
    bank: &ViewBank,
    obs: &[&Observed],
    tolerance: f64,
    keep: usize,
) -> Vec<Candidate> {
    let dirs: Vec<Vector3<f64>> = bank.views.iter().map(|d| d.direction).collect();
    let pts: Vec<PointSets> = obs.iter().map(|o| centred_points(o)).collect();
    let mut out = Vec::new();
    for (c, o) in obs.iter().enumerate() {
        let (all, sparse) = &pts[c];
        for (s, v, mirror, psi) in one_camera(bank, o, (all, sparse), tolerance, keep) {
            let q = pose(bank, v, mirror, psi, o);
            let mut score = s;
            for (k, other) in obs.iter().enumerate() {
                if k != c {
                    score += predicted_iou(bank, &q, other, &pts[k].0, &dirs).0;
                }
            }
            out.push(Candidate { q, score, view: v });
        }
    }
    out.sort_by(|a, b| b.score.total_cmp(&a.score).then(a.view.cmp(&b.view)));
    out
}

/// Sum of the rendered IoU over the cameras.
pub fn rendered_score(
    body: &SilhouetteBody,
    obs: &[&Observed],
    q: &UnitQuaternion<f64>,
    s: &mut EvalScratch,
) -> f64 {
    obs.iter().map(|o| iou(body, o, q, s)).sum()
}

/// Pattern search over rotations about the world axes from `start`: steps of
/// `step_deg` halved down to `min_step_deg`.
pub fn refine(
    body: &SilhouetteBody,
    obs: &[&Observed],
    start: UnitQuaternion<f64>,
    step_deg: f64,
    min_step_deg: f64,
    s: &mut EvalScratch,
) -> Candidate {
    let mut q = start;
    let mut best = rendered_score(body, obs, &q, s);
    let mut step = step_deg.to_radians();
    let axes = [Vector3::x_axis(), Vector3::y_axis(), Vector3::z_axis()];
    let mut evals = 0;
    while step >= min_step_deg.to_radians() && evals < 400 {
        let mut improved = false;
        for axis in &axes {
            let mut moved = false;
            for sign in [1.0, -1.0] {
                evals += 1;
                if moved {
                    // Back along the axis just moved on: the rotation it came from,
                    // which scored lower. Counted all the same, so that the budget
                    // runs out where it did when this was rendered.
                    continue;
                }
                let trial = UnitQuaternion::from_axis_angle(axis, sign * step) * q;
                let sc = rendered_score(body, obs, &trial, s);
                if sc > best + 1e-12 {
                    best = sc;
                    q = trial;
                    improved = true;
                    moved = true;
                }
            }
        }
        if !improved {
            step /= 2.0;
        }
    }
    Candidate {
        q,
        score: best,
        view: usize::MAX,
    }
}
