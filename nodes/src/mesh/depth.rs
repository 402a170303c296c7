//! The Poisson resolution chosen from the cloud itself: its noise and point spacing.
//!
//! A grid finer than the noise resolves the noise: the extracted surface is rough and
//! its area grows (a station with 0.1 mm of noise gave +2.3 % on a cube at depth 8).
//! A grid much coarser than needed rounds edges and loses area (−1.1 % at depth 7).
//! The residual roughness after Poisson's smoothing over one cell of size h is the
//! noise σ averaged over the (h/s)² samples in it (s the point spacing), σ·s/h, and
//! its slope over a cell is σ·s/h²; the area it adds grows with the square of that
//! slope. Holding the slope below a fixed bound asks for h ≥ κ·√(σ·s): the geometric
//! mean of noise and spacing, times a factor. The cell is that bound, but no finer
//! than `max_depth` allows (the regular grid's memory grows eightfold per level) and
//! no coarser than `min_depth`'s; the depth (levels of the cascade) is the smallest
//! whose 2^depth cells span the cloud.

use nalgebra::Vector3;
use serde_json::{Map, Value, json};

use super::poisson::{cell_of, largest_extent};
use crate::pointcloud::clean::{estimate_noise, median_spacing};
use crate::pointcloud::kdtree::KdTree;

/// Neighbours of the noise estimate (enough to span a noisy layer as thick as the
/// spacing; see [`estimate_noise`]).
pub const NOISE_NEIGHBOURS: usize = 50;

/// How the resolution was chosen, for `mesh.json`.
#[derive(Clone, Debug, PartialEq)]
pub struct Resolution {
    /// Levels: the grid has at most 2^depth cells along the largest extent.
    pub depth: u32,
    /// The finest cell, cloud units.
    pub cell: f64,
    /// Estimated noise along the normal, cloud units.
    pub noise: f64,
    /// Median nearest-neighbour spacing, cloud units.
    pub spacing: f64,
    /// The cell the rule asks for: factor · √(noise · spacing).
    pub wanted_cell: f64,
    /// Why this cell, in words.
    pub reason: String,
}

impl Resolution {
    /// The record for `mesh.json`.
    pub fn to_json(&self) -> Map<String, Value> {
        let mut m = Map::new();
        m.insert("depth".into(), json!(self.depth));
        m.insert("depth_rule".into(), json!("auto"));
        m.insert("noise_estimate".into(), json!(self.noise));
        m.insert("point_spacing".into(), json!(self.spacing));
        m.insert("wanted_cell".into(), json!(self.wanted_cell));
        m.insert("depth_reason".into(), json!(self.reason));
        m
    }
}

/// Chooses the resolution for `points` (border `margin`): the cell
/// `factor · √(σ · s)` within the cells of `max_depth` and `min_depth`.
pub fn choose_resolution(
    points: &[Vector3<f64>],
    margin: f64,
    factor: f64,
    min_depth: u32,
    max_depth: u32,
) -> Result<Resolution, String> {
    let tree = KdTree::new(points);
    let noise = estimate_noise(&tree, NOISE_NEIGHBOURS);
    let spacing = median_spacing(&tree);
    if !(noise.is_finite() && spacing.is_finite() && spacing > 0.0) {
        return Err(format!(
            "cannot choose a resolution: the cloud's spacing ({spacing:e}) or noise ({noise:e}) is not usable; give depth"
        ));
    }
    let wanted = factor * (noise * spacing).sqrt();
    let largest = largest_extent(points).ok_or("all points coincide")?;
    let cell_at = |d: u32| cell_of(largest, d, margin);
    let (finest, coarsest) = (cell_at(max_depth), cell_at(min_depth.min(max_depth)));
    let (cell, why) = if wanted <= finest {
        (
            finest,
            format!("the finest cell of depth {max_depth}, as {wanted:.4e} asked for is finer"),
        )
    } else if wanted >= coarsest {
        (
            coarsest,
            format!(
                "the coarsest allowed cell (depth {min_depth}); {wanted:.4e} asked for is coarser: a very noisy cloud"
            ),
        )
    } else {
        (wanted, "as asked for".to_string())
    };
    // The fewest levels whose 2^depth cells of this size span the cloud.
    let depth = (min_depth.min(max_depth)..=max_depth)
        .find(|&d| cell_at(d) <= cell * (1.0 + 1e-12))
        .unwrap_or(max_depth);
    let reason = format!(
        "cell {cell:.4e} = {why}; {factor} × √(noise {noise:.3e} × spacing {spacing:.3e}) = {wanted:.4e}"
    );
    Ok(Resolution {
        depth,
        cell,
        noise,
        spacing,
        wanted_cell: wanted,
        reason,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::poisson::cell_size;

    /// A unit-sphere cloud with normal noise `sigma`.
    fn sphere(n: usize, sigma: f64) -> Vec<Vector3<f64>> {
        let mut rng = crate::test_random::Lcg(17);
        (0..n)
            .map(|_| {
                let d = loop {
                    let v = Vector3::new(rng.gauss(), rng.gauss(), rng.gauss());
                    if let Some(d) = v.try_normalize(1e-9) {
                        break d;
                    }
                };
                d * (1.0 + sigma * rng.gauss())
            })
            .collect()
    }

    #[test]
    fn the_cell_follows_the_rule_and_coarsens_with_noise() {
        let mut last = 0.0;
        for sigma in [0.0005, 0.004, 0.016] {
            let pts = sphere(40_000, sigma);
            let r = choose_resolution(&pts, 0.1, 1.5, 4, 9).unwrap();
            // The rule, recomputed from the reported estimates.
            let wanted = 1.5 * (r.noise * r.spacing).sqrt();
            assert!((r.wanted_cell - wanted).abs() < 1e-12);
            let cell = |d| cell_size(&pts, d, 0.1).unwrap();
            let expect = wanted.clamp(cell(9), cell(4));
            assert!((r.cell - expect).abs() < 1e-12, "{r:?}");
            // The depth spans the cloud with that cell, one fewer would not.
            assert!(cell(r.depth) <= r.cell * (1.0 + 1e-12));
            assert!(r.depth == 4 || cell(r.depth - 1) > r.cell, "{r:?}");
            assert!(r.cell > last, "the cell grows with the noise: {r:?}");
            last = r.cell;
        }
        let r = choose_resolution(&sphere(40_000, 0.0005), 0.1, 1.5, 4, 9).unwrap();
        assert_eq!(r.depth, 9, "a clean sphere gets the finest cell: {r:?}");
    }
}
