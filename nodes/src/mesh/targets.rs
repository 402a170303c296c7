//! The scale bar's two coloured spherical targets in a raw cloud: picked by a given
//! colour within a tolerance, or found without being told their colours, as the two
//! compact, sphere-shaped clusters of saturated colour (photogrammetry scale bars carry
//! coloured or coded targets; the particle, the mounting and the background of a drop
//! shaft station are grey or dark). Each target's centre comes from an algebraic
//! least-squares sphere fit, unbiased by noise and content with part of the sphere.

use nalgebra::{DMatrix, DVector, Vector3};
use serde_json::{Value, json};

use crate::pointcloud::PointCloud;
use dragflow_geometry::cloud::clean::{cluster_roots, largest_cluster, median_spacing};
use dragflow_geometry::cloud::kdtree::KdTree;

/// Fewest points a target may have.
pub const MIN_TARGET_POINTS: usize = 20;

/// Saturation (max − min channel) from which a colour counts as a target's colour
/// when the colours are not given.
pub const MIN_CHROMA: u8 = 50;

/// Largest RMS residual of a sphere fit, relative to its radius, for a cluster to be
/// taken for a spherical target.
pub const MAX_RELATIVE_RMS: f64 = 0.2;

/// Largest fitted radius relative to the cluster's own reach (the farthest point from
/// its centroid): about 1 for a whole sphere, 0.9 for a half, 1.2 for a 60° cap; a flat
/// patch fits a sphere of almost any radius with a small residual and is refused here.
pub const MAX_RADIUS_PER_REACH: f64 = 2.0;

/// Largest ratio of the two targets' radii: a scale bar's two spheres are alike.
pub const MAX_RADIUS_RATIO: f64 = 1.5;

/// A sphere fitted to points: centre, radius, RMS radial residual.
#[derive(Clone, Debug, PartialEq)]
pub struct SphereFit {
    /// Centre.
    pub centre: Vector3<f64>,
    /// Radius.
    pub radius: f64,
    /// RMS of |p − c| − r.
    pub rms: f64,
}

/// Algebraic least-squares sphere: |p|² = 2 c·p + (r² − |c|²) is linear in c and d.
pub fn fit_sphere(points: &[Vector3<f64>]) -> Option<SphereFit> {
    if points.len() < 4 {
        return None;
    }
    // Centred for conditioning.
    let mean = points.iter().sum::<Vector3<f64>>() / points.len() as f64;
    let mut a = DMatrix::zeros(points.len(), 4);
    let mut b = DVector::zeros(points.len());
    for (i, p) in points.iter().enumerate() {
        let q = p - mean;
        a[(i, 0)] = 2.0 * q.x;
        a[(i, 1)] = 2.0 * q.y;
        a[(i, 2)] = 2.0 * q.z;
        a[(i, 3)] = 1.0;
        b[i] = q.norm_squared();
    }
    let x = a.svd(true, true).solve(&b, 1e-12).ok()?;
    let c = Vector3::new(x[0], x[1], x[2]);
    let r2 = x[3] + c.norm_squared();
    if r2.is_nan() || r2 <= 0.0 {
        return None;
    }
    let r = r2.sqrt();
    let centre = c + mean;
    let rms = (points
        .iter()
        .map(|p| ((p - centre).norm() - r).powi(2))
        .sum::<f64>()
        / points.len() as f64)
        .sqrt();
    Some(SphereFit {
        centre,
        radius: r,
        rms,
    })
}

/// A target found in the cloud, with what its colours were.
#[derive(Clone, Debug, PartialEq)]
pub struct Target {
    /// The sphere fitted to its points.
    pub fit: SphereFit,
    /// Points it was fitted to.
    pub points: usize,
    /// Mean colour of those points.
    pub mean_rgb: [f64; 3],
    /// Largest deviation of any of its points from their mean colour, per channel: how
    /// much the target's colour varies in the cloud (with given colours, compare it to
    /// the tolerance: points beyond the tolerance were not picked).
    pub spread: f64,
    /// How it was picked, in words.
    pub picked_by: String,
}

impl Target {
    /// The record for `mesh.json`.
    pub fn to_json(&self) -> Value {
        let c = self.fit.centre;
        json!({
            "centre": [c.x, c.y, c.z],
            "radius": self.fit.radius,
            "rms": self.fit.rms,
            "points": self.points,
            "mean_rgb": self.mean_rgb,
            "colour_spread": self.spread,
            "picked_by": self.picked_by,
        })
    }
}

fn colour_stats(colors: &[[u8; 3]]) -> ([f64; 3], f64) {
    let n = colors.len().max(1) as f64;
    let mut mean = [0.0; 3];
    for c in colors {
        for k in 0..3 {
            mean[k] += c[k] as f64 / n;
        }
    }
    let spread = colors
        .iter()
        .flat_map(|c| (0..3).map(move |k| (c[k] as f64 - mean[k]).abs()))
        .fold(0.0, f64::max);
    (mean, spread)
}

fn target_of(cloud: &PointCloud, picked_by: String) -> Result<Target, String> {
    let fit = fit_sphere(&cloud.positions)
        .ok_or_else(|| format!("the points {picked_by} do not fit a sphere"))?;
    let (mean_rgb, spread) = colour_stats(cloud.colors.as_deref().unwrap_or(&[]));
    Ok(Target {
        fit,
        points: cloud.len(),
        mean_rgb,
        spread,
        picked_by,
    })
}

/// The target of colour `rgb` (± `tol` per channel): the largest cluster of the
/// points of that colour.
pub fn find_target(cloud: &PointCloud, rgb: &[f64; 3], tol: f64) -> Result<Target, String> {
    let colors = cloud
        .colors
        .as_ref()
        .ok_or("the reference cloud has no colours")?;
    let keep: Vec<bool> = colors
        .iter()
        .map(|c| (0..3).all(|k| (c[k] as f64 - rgb[k]).abs() <= tol))
        .collect();
    let picked = cloud.select(&keep);
    if picked.len() < MIN_TARGET_POINTS {
        return Err(format!(
            "found {} points of colour {rgb:?} ± {tol} in the reference cloud (need {MIN_TARGET_POINTS} for a target)",
            picked.len()
        ));
    }
    let tree = KdTree::new(&picked.positions);
    let radius = 4.0 * median_spacing(&tree);
    let (target, _) = largest_cluster(&picked, &tree, radius);
    target_of(&target, format!("of colour {rgb:?} ± {tol}"))
}

/// HSV hue of a colour, degrees 0 … 360.
pub fn hue(c: &[u8; 3]) -> f64 {
    let [r, g, b] = c.map(|v| v as f64);
    let (max, min) = (r.max(g).max(b), r.min(g).min(b));
    let d = max - min;
    if d <= 0.0 {
        return 0.0;
    }
    let h = if max == r {
        ((g - b) / d).rem_euclid(6.0)
    } else if max == g {
        (b - r) / d + 2.0
    } else {
        (r - g) / d + 4.0
    };
    h * 60.0
}

fn chroma(c: &[u8; 3]) -> u8 {
    c.iter().max().unwrap_or(&0) - c.iter().min().unwrap_or(&0)
}

/// Finds the two targets without their colours: the saturated points (chroma ≥
/// [`MIN_CHROMA`]) grouped by hue (runs of occupied 10° bins on the hue circle), each
/// group split into spatial clusters (links of 4 median spacings), each cluster of at
/// least [`MIN_TARGET_POINTS`] fitted with a sphere and kept when the fit's RMS is
/// within [`MAX_RELATIVE_RMS`] of its radius and the radius within
/// [`MAX_RADIUS_PER_REACH`] of the cluster's reach (no flat patches). The two largest
/// such clusters are the targets, and must be alike in radius ([`MAX_RADIUS_RATIO`]); a
/// third nearly as large (over half the second's points) makes the choice ambiguous,
/// and the colours must then be given.
pub fn find_targets_by_colour(cloud: &PointCloud) -> Result<[Target; 2], String> {
    let colors = cloud.colors.as_ref().ok_or(
        "the reference cloud has no colours: give the scale with model_length or m_per_unit",
    )?;
    let saturated: Vec<usize> = (0..cloud.len())
        .filter(|&i| chroma(&colors[i]) >= MIN_CHROMA)
        .collect();
    // Hue bins, then runs of occupied bins around the circle.
    const BINS: usize = 36;
    let bin_of = |i: usize| ((hue(&colors[i]) / 10.0) as usize).min(BINS - 1);
    let mut counts = [0usize; BINS];
    for &i in &saturated {
        counts[bin_of(i)] += 1;
    }
    let occupied = |b: usize| counts[b % BINS] > 0;
    let mut group_of_bin = [usize::MAX; BINS];
    let mut groups = 0;
    // Start after an empty bin so a run across 0° is one group.
    let start = (0..BINS).find(|&b| !occupied(b)).unwrap_or(0);
    for k in 1..=BINS {
        let b = (start + k) % BINS;
        if occupied(b) {
            if !occupied((b + BINS - 1) % BINS) || groups == 0 {
                groups += 1;
            }
            group_of_bin[b] = groups - 1;
        }
    }
    let mut candidates: Vec<(Target, Vec<usize>)> = Vec::new();
    for g in 0..groups {
        let members: Vec<usize> = saturated
            .iter()
            .copied()
            .filter(|&i| group_of_bin[bin_of(i)] == g)
            .collect();
        if members.len() < MIN_TARGET_POINTS {
            continue;
        }
        let mask = {
            let mut m = vec![false; cloud.len()];
            members.iter().for_each(|&i| m[i] = true);
            m
        };
        let picked = cloud.select(&mask);
        let tree = KdTree::new(&picked.positions);
        let roots = cluster_roots(&tree, 4.0 * median_spacing(&tree));
        let mut by_root: std::collections::BTreeMap<u32, Vec<usize>> = Default::default();
        for (k, r) in roots.iter().enumerate() {
            by_root.entry(*r).or_default().push(k);
        }
        for (_, idx) in by_root {
            if idx.len() < MIN_TARGET_POINTS {
                continue;
            }
            let mut keep = vec![false; picked.len()];
            idx.iter().for_each(|&k| keep[k] = true);
            let cluster = picked.select(&keep);
            let Ok(t) = target_of(&cluster, String::new()) else {
                continue;
            };
            let centroid = cluster.positions.iter().sum::<Vector3<f64>>() / cluster.len() as f64;
            let reach = cluster
                .positions
                .iter()
                .map(|p| (p - centroid).norm())
                .fold(0.0, f64::max);
            if t.fit.rms <= MAX_RELATIVE_RMS * t.fit.radius
                && t.fit.radius <= MAX_RADIUS_PER_REACH * reach
            {
                let original: Vec<usize> = idx.iter().map(|&k| members[k]).collect();
                candidates.push((t, original));
            }
        }
    }
    candidates.sort_by(|a, b| b.0.points.cmp(&a.0.points).then(a.1[0].cmp(&b.1[0])));
    if candidates.len() < 2 {
        return Err(format!(
            "found {} sphere-shaped cluster(s) of saturated colour in the reference cloud, need the scale bar's two targets: \
             give their colours (target_a_rgb, target_b_rgb), or the scale with model_length or m_per_unit",
            candidates.len()
        ));
    }
    if candidates.len() > 2 && 2 * candidates[2].0.points > candidates[1].0.points {
        return Err(format!(
            "{} sphere-shaped clusters of saturated colour could be the scale bar's targets ({} points of mean colour {:?} \
             against {} of {:?}): give their colours (target_a_rgb, target_b_rgb)",
            candidates.len(),
            candidates[2].0.points,
            candidates[2].0.mean_rgb.map(f64::round),
            candidates[1].0.points,
            candidates[1].0.mean_rgb.map(f64::round),
        ));
    }
    let (r0, r1) = (candidates[0].0.fit.radius, candidates[1].0.fit.radius);
    if r0.max(r1) > MAX_RADIUS_RATIO * r0.min(r1) {
        return Err(format!(
            "the two largest sphere-shaped clusters of saturated colour have radii {r0:.4} and {r1:.4} (model units), \
             unlike a scale bar's two targets: give their colours (target_a_rgb, target_b_rgb)"
        ));
    }
    let others = candidates.len() - 2;
    let mut two: Vec<(f64, Target)> = candidates
        .into_iter()
        .take(2)
        .map(|(mut t, _)| {
            let h = hue(&t.mean_rgb.map(|c| c.round().clamp(0.0, 255.0) as u8));
            t.picked_by = format!(
                "by colour clustering: hue {h:.0}°, {others} other sphere-shaped cluster(s) of saturated colour"
            );
            (h, t)
        })
        .collect();
    // Reported in order of hue, so that the record does not depend on sizes.
    two.sort_by(|a, b| a.0.total_cmp(&b.0));
    let (_, b) = two.pop().ok_or("no second target")?;
    let (_, a) = two.pop().ok_or("no first target")?;
    Ok([a, b])
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Uniform draws in (−0.5, 0.5) from the shared test generator.
    fn lcg(seed: u64) -> impl FnMut() -> f64 {
        let mut g = dragflow_geometry::test_random::Lcg(seed);
        move || g.uniform() - 0.5
    }

    #[test]
    fn sphere_fit_recovers_a_partial_noisy_sphere() {
        let c = Vector3::new(3.0, -1.0, 2.0);
        let mut r = lcg(11);
        let mut pts = Vec::new();
        while pts.len() < 2000 {
            let d = Vector3::new(r(), r(), r());
            if d.norm() < 0.05 || d.z < 0.0 {
                continue; // the upper half only
            }
            pts.push(c + d.normalize() * 0.7 + Vector3::new(r(), r(), r()) * 0.004);
        }
        let fit = fit_sphere(&pts).unwrap();
        assert!((fit.centre - c).norm() < 1e-3, "{:?}", fit.centre);
        assert!((fit.radius - 0.7).abs() < 1e-3);
    }

    /// A scene: a grey plate (the particle), a grey rod, and two shaded spheres of
    /// the given colours at known centres.
    fn scene(colours: [[u8; 3]; 2], centres: [Vector3<f64>; 2]) -> PointCloud {
        let mut r = lcg(5);
        let mut c = PointCloud::default();
        let mut colors = Vec::new();
        for _ in 0..20_000 {
            c.positions
                .push(Vector3::new(r() * 4.0, r() * 4.0, r() * 0.01));
            let g = (150.0 + 100.0 * r()) as u8;
            colors.push([g, g, g]);
        }
        for (centre, rgb) in centres.iter().zip(colours) {
            for _ in 0..1500 {
                let d = Vector3::new(r(), r(), r());
                let Some(d) = d.try_normalize(1e-6) else {
                    continue;
                };
                c.positions.push(centre + d * 0.15);
                // Shading of the sphere's side: 80 … 100 % of the colour.
                let f = 0.9 + 0.2 * r();
                colors.push(rgb.map(|v| (v as f64 * f).round().min(255.0) as u8));
            }
        }
        c.colors = Some(colors);
        c
    }

    #[test]
    fn targets_are_found_without_their_colours_and_with_them() {
        let centres = [Vector3::new(5.0, 0.0, 0.0), Vector3::new(8.0, 1.0, 0.5)];
        for colours in [
            [[220, 40, 40], [40, 70, 220]],
            [[40, 180, 60], [230, 200, 30]],
            [[200, 60, 200], [40, 200, 210]],
        ] {
            let cloud = scene(colours, centres);
            let found = find_targets_by_colour(&cloud).unwrap();
            let mut got: Vec<Vector3<f64>> = found.iter().map(|t| t.fit.centre).collect();
            got.sort_by(|a, b| a.x.total_cmp(&b.x));
            for (g, c) in got.iter().zip(&centres) {
                assert!((g - c).norm() < 1e-3, "{colours:?}: {g:?} vs {c:?}");
            }
            // The spread reported covers the shading (±10 % of the brightest channel).
            for t in &found {
                assert!(t.spread > 5.0 && t.spread < 30.0, "{t:?}");
            }
            let given = colours[0].map(|v| v as f64);
            let t = find_target(&cloud, &given, 40.0).unwrap();
            assert!((t.fit.centre - centres[0]).norm() < 1e-3);
            // A tolerance below the shading loses points but reports it.
            let narrow = find_target(&cloud, &given, 5.0).unwrap();
            assert!(narrow.points < t.points && narrow.spread <= 10.0);
        }
    }

    #[test]
    fn flat_coloured_patches_and_unequal_spheres_are_not_targets() {
        let centres = [Vector3::new(5.0, 0.0, 0.0), Vector3::new(8.0, 1.0, 0.5)];
        let mut cloud = scene([[220, 40, 40], [40, 70, 220]], centres);
        // A large green label on the plate: flat, saturated, more points than a target.
        let mut r = lcg(8);
        for _ in 0..4000 {
            cloud
                .positions
                .push(Vector3::new(r() * 1.5, r() * 1.5, 0.2 + r() * 0.002));
            if let Some(c) = &mut cloud.colors {
                c.push([40, 200, 60]);
            }
        }
        let found = find_targets_by_colour(&cloud).unwrap();
        for t in &found {
            assert!(
                centres.iter().any(|c| (t.fit.centre - c).norm() < 1e-3),
                "the label was taken for a target: {t:?}"
            );
        }
        // Spheres of radius 0.15 and 0.4 are not a scale bar's pair.
        let mut big = scene([[220, 40, 40], [40, 70, 220]], centres);
        let first_of_second = 20_000 + 1500;
        for p in big.positions[first_of_second..].iter_mut() {
            *p = centres[1] + (*p - centres[1]) * (0.4 / 0.15);
        }
        let e = find_targets_by_colour(&big).unwrap_err();
        assert!(e.contains("unlike a scale bar"), "{e}");
    }

    #[test]
    fn grey_clouds_and_three_equal_targets_are_refused() {
        let mut cloud = scene(
            [[128, 128, 128], [130, 130, 130]],
            [Vector3::x() * 5.0, Vector3::y() * 5.0],
        );
        let e = find_targets_by_colour(&cloud).unwrap_err();
        assert!(e.contains("found 0 sphere-shaped"), "{e}");
        let three = scene(
            [[220, 40, 40], [40, 70, 220]],
            [Vector3::x() * 5.0, Vector3::y() * 5.0],
        );
        let extra = scene(
            [[40, 200, 40], [40, 200, 40]],
            [Vector3::z() * 5.0, Vector3::z() * 9.0],
        );
        cloud = three;
        let n = cloud.len();
        cloud.positions.extend(&extra.positions[20_000..]);
        if let (Some(c), Some(e)) = (&mut cloud.colors, &extra.colors) {
            c.extend(&e[20_000..]);
        }
        assert!(cloud.len() > n);
        let e = find_targets_by_colour(&cloud).unwrap_err();
        assert!(e.contains("give their colours"), "{e}");
    }
}
