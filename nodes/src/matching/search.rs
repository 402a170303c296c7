//! Candidate orientations from the view bank, and their refinement against the
//! silhouettes of both cameras.
//!
//! Coarse: every bank view, its mirror image (the antipodal view) and both senses of
//! its principal axis is laid onto one camera's silhouette (centroids on each other,
//! principal axes aligned, metric scale) and scored by IoU; views whose area differs
//! from the observed one by more than the tolerance are skipped. Each of the best
//! poses of one camera is a full rotation, so it predicts the other camera's view
//! (the nearest bank view along that camera's ray, turned in-plane as the rotation
//! says) and is scored there too. The IoUs are ranked in stages: every pose in
//! coarser copies of the bank's masks and on a sample of the observed points, the best
//! of them on more points in the full masks, the best of those on every point. Fine: a
//! pattern search over small rotations maximises the sum of both cameras' IoU with the
//! mesh rendered through each camera.

use std::f64::consts::PI;

use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};

use super::observe::Observed;
use super::render_eval::{EvalScratch, iou};
use crate::render::bank::view_rotation;
use crate::render::sphere::nearest;
use crate::render::{Mask, SilhouetteBody, ViewBank};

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

/// Observed set pixels relative to the centroid, in metres.
struct PointSets {
    /// All of them.
    all: Vec<[f64; 2]>,
    /// Those on even rows and columns.
    quarter: Vec<[f64; 2]>,
    /// Those on rows and columns divisible by four.
    sixteenth: Vec<[f64; 2]>,
}

/// A sample needs this many points to rank every pose; a smaller one is skipped.
const MIN_SAMPLE: usize = 48;

/// The observed points of `obs`'s coarse silhouette, and the samples of them that rank
/// the candidates before all points score the best.
fn centred_points(obs: &Observed) -> PointSets {
    let (m, s) = (&obs.coarse_moments, obs.coarse_spacing_m);
    let mut all = Vec::with_capacity(obs.coarse.count() as usize);
    let mut quarter = Vec::with_capacity(all.capacity() / 4 + 1);
    let mut sixteenth = Vec::with_capacity(all.capacity() / 16 + 1);
    obs.coarse.for_each_set(|i, j| {
        let p = [(i as f64 - m.cx) * s, (j as f64 - m.cy) * s];
        all.push(p);
        if i % 2 == 0 && j % 2 == 0 {
            quarter.push(p);
        }
        if i % 4 == 0 && j % 4 == 0 {
            sixteenth.push(p);
        }
    });
    PointSets {
        all,
        quarter,
        sixteenth,
    }
}

/// The bank's masks with coarser pixels, `factor` bank pixels a side, each set where
/// at least half of its bank pixels are: the first ranking of every pose looks up a
/// sample of the observed points a few bank pixels apart, and the full masks of a
/// large bank do not stay in the processor's caches, so each lookup would wait on
/// memory.
pub struct CoarseMasks {
    factor: usize,
    masks: Vec<Mask>,
}

impl CoarseMasks {
    /// Coarse masks whose pixel is at most `spacing_m` (the observed silhouettes'
    /// sample spacing, m), the factor a power of two; `None` when the bank's pixel is
    /// not even half of it.
    pub fn new(bank: &ViewBank, spacing_m: f64) -> Option<CoarseMasks> {
        let factor = coarse_factor(bank.info.pixel_size_m, spacing_m);
        (factor > 1).then(|| CoarseMasks {
            factor,
            masks: bank.masks.iter().map(|m| majority(m, factor)).collect(),
        })
    }

    /// Bank pixels per coarse pixel, along each axis.
    pub fn factor(&self) -> usize {
        self.factor
    }
}

/// The largest power of two (at most 64) of bank pixels `pixel_m` that is no larger
/// than `spacing_m`; 1 when there is none, or no spacing (no silhouette was seen).
fn coarse_factor(pixel_m: f64, spacing_m: f64) -> usize {
    let mut factor = 1;
    while factor < 64 && spacing_m.is_finite() && (2 * factor) as f64 * pixel_m <= spacing_m {
        factor *= 2;
    }
    factor
}

/// `m` with `f` × `f` pixels merged, set where at least half of them are.
fn majority(m: &Mask, f: usize) -> Mask {
    let (w, h) = (m.width.div_ceil(f), m.height.div_ceil(f));
    let mut counts = vec![0usize; w * h];
    m.for_each_run(|j, i0, i1| {
        let row = (j / f) * w;
        let mut i = i0;
        while i < i1 {
            let end = ((i / f + 1) * f).min(i1);
            counts[row + i / f] += end - i;
            i = end;
        }
    });
    let mut out = Mask::new(w, h);
    for (k, &c) in counts.iter().enumerate() {
        if 2 * c >= f * f {
            out.set(k % w, k / w);
        }
    }
    out
}

/// IoU of bank view `v` (mirrored or not) turned by `psi` against the centred points
/// `pts`, `all` of them or a sample of them (the hits are scaled up to `all`), looked
/// up in the bank's masks or in their `coarse` copies.
#[allow(clippy::too_many_arguments)] // one pose and where to look it up
fn bank_iou(
    bank: &ViewBank,
    coarse: Option<&CoarseMasks>,
    v: usize,
    mirror: bool,
    psi: f64,
    pts: &[[f64; 2]],
    all: usize,
    scale: f64,
) -> f64 {
    let d = &bank.views[v];
    let (m, factor) = match coarse {
        Some(c) => (&c.masks[v], c.factor as f64),
        None => (&bank.masks[v], 1.0),
    };
    let (s, c) = (-psi).sin_cos();
    let k = 1.0 / (bank.info.pixel_size_m * factor);
    // Bank pixel coordinates + ½ as one affine map of the point (mirror folded in).
    let sx = if mirror { -k } else { k };
    let (a, b, e, f) = (sx * c, -sx * s, k * s, k * c);
    let (ou, ow) = ((d.moments.cx + 0.5) / factor, (d.moments.cy + 0.5) / factor);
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
    (
        bank_iou(bank, None, v, false, psi, pts, pts.len(), scale),
        v,
    )
}

/// The best bank poses for one camera's silhouette: every pose scored on a sixteenth
/// of the points, the best 16 × `keep` again on a quarter, the best 4 × `keep` of
/// those on all (a silhouette too small for a sixteenth starts on the quarter). An
/// estimate from a sample only has to keep the right pose among the best, and the
/// first stage is where every view of the bank is looked at.
fn one_camera(
    bank: &ViewBank,
    coarse: Option<&CoarseMasks>,
    obs: &Observed,
    sets: &PointSets,
    tolerance: f64,
    keep: usize,
) -> Vec<(f64, usize, bool, f64)> {
    let pts = &sets.all;
    let mut stages: Vec<(&[[f64; 2]], usize)> = Vec::new();
    if sets.sixteenth.len() >= MIN_SAMPLE {
        stages.push((&sets.sixteenth, 16 * keep));
    }
    stages.push((&sets.quarter, 4 * keep));
    stages.push((pts, keep));
    let first = stages[0].0;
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
                let s = bank_iou(bank, coarse, v, mirror, psi, first, pts.len(), scale);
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
    for (k, &(sample, survivors)) in stages.iter().enumerate() {
        if k > 0 {
            for c in best.iter_mut() {
                c.0 = bank_iou(bank, None, c.1, c.2, c.3, sample, pts.len(), scale);
            }
        }
        // The order is total (ties broken by view, mirror, angle): selecting the best
        // and sorting only them ranks them as sorting everything would.
        if best.len() > survivors {
            best.select_nth_unstable_by(survivors, order);
            best.truncate(survivors);
        }
        best.sort_by(order);
    }
    best
}

/// Candidate orientations from the bank, best first; every pose is first ranked in
/// the `coarse` masks where given.
pub fn bank_candidates(
    bank: &ViewBank,
    coarse: Option<&CoarseMasks>,
    obs: &[&Observed],
    tolerance: f64,
    keep: usize,
) -> Vec<Candidate> {
    let dirs: Vec<Vector3<f64>> = bank.views.iter().map(|d| d.direction).collect();
    let pts: Vec<PointSets> = obs.iter().map(|o| centred_points(o)).collect();
    let mut out = Vec::new();
    for (c, o) in obs.iter().enumerate() {
        for (s, v, mirror, psi) in one_camera(bank, coarse, o, &pts[c], tolerance, keep) {
            let q = pose(bank, v, mirror, psi, o);
            let mut score = s;
            for (k, other) in obs.iter().enumerate() {
                if k != c {
                    score += predicted_iou(bank, &q, other, &pts[k].all, &dirs).0;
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

#[cfg(test)]
mod tests {
    use super::*;
    use dragflow_geometry::test_random::Lcg;

    #[test]
    fn coarse_pixels_are_the_largest_power_of_two_within_the_spacing() {
        assert_eq!(coarse_factor(1e-4, 4.5e-4), 4);
        assert_eq!(coarse_factor(1e-4, 4e-4), 4);
        assert_eq!(coarse_factor(1e-4, 3.99e-4), 2);
        assert_eq!(coarse_factor(1e-4, 1.9e-4), 1);
        assert_eq!(coarse_factor(1e-4, 1.0), 64);
        assert_eq!(coarse_factor(1e-4, f64::INFINITY), 1);
    }

    #[test]
    fn a_coarse_pixel_is_set_where_at_least_half_of_its_pixels_are() {
        let mut rng = Lcg(5);
        for (w, h, f) in [(37, 29, 2), (64, 64, 4), (50, 23, 8), (40, 33, 16)] {
            let mut m = Mask::new(w, h);
            let (cx, cy, r) = (w as f64 * 0.4, h as f64 * 0.6, w.min(h) as f64 * 0.45);
            for j in 0..h {
                for i in 0..w {
                    let inside = (i as f64 - cx).hypot(j as f64 - cy) < r;
                    if inside != (rng.uniform() < 0.1) {
                        m.set(i, j);
                    }
                }
            }
            let c = majority(&m, f);
            assert_eq!((c.width, c.height), (w.div_ceil(f), h.div_ceil(f)));
            let mut set = 0;
            for jb in 0..c.height {
                for ib in 0..c.width {
                    let n = (jb * f..((jb + 1) * f).min(h))
                        .flat_map(|j| (ib * f..((ib + 1) * f).min(w)).map(move |i| (i, j)))
                        .filter(|&(i, j)| m.get(i, j))
                        .count();
                    assert_eq!(
                        c.get(ib, jb),
                        2 * n >= f * f,
                        "{w}x{h}/{f} at {ib},{jb}: {n}"
                    );
                    set += usize::from(c.get(ib, jb));
                }
            }
            assert!(set > 0 && set < c.width * c.height);
        }
    }
}
