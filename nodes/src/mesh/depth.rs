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
//!
//! The same argument sizes the filter over Poisson's vector field
//! ([`filter_passes`]): the filter widens the footprint the noise is averaged over, and
//! the slope left after it falls with the footprint's variance. The filter the
//! defaults use at the rule's own cell (one pass) is scaled so that the slope stays
//! the same at any other cell: a grid held coarser than the rule asks for (a clean or
//! dense cloud at the finest depth allowed) needs less of it and keeps edges sharper,
//! a given grid finer than the noise allows gets more.

use serde_json::{Map, Value, json};

use dragflow_geometry::cloud::clean::{estimate_noise, median_spacing};
use dragflow_geometry::cloud::kdtree::KdTree;
use dragflow_geometry::mesh::poisson::{
    FILTER_PASSES, MAX_FILTER_PASSES, PASS_VARIANCE, SPLAT_VARIANCE, cell_of, largest_extent,
};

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

/// Chooses the resolution for the points of `tree` (border `margin`): the cell
/// `factor · √(σ · s)` within the cells of `max_depth` and `min_depth`.
pub fn choose_resolution(
    tree: &KdTree,
    margin: f64,
    factor: f64,
    min_depth: u32,
    max_depth: u32,
) -> Result<Resolution, String> {
    let (noise, spacing) = noise_and_spacing(tree)?;
    let points = tree.points();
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

/// The noise along the normal and the median spacing of the tree's points, or why
/// they are not usable.
pub fn noise_and_spacing(tree: &KdTree) -> Result<(f64, f64), String> {
    let noise = estimate_noise(tree, NOISE_NEIGHBOURS);
    let spacing = median_spacing(tree);
    if !(noise.is_finite() && noise >= 0.0 && spacing.is_finite() && spacing > 0.0) {
        return Err(format!(
            "cannot choose a resolution: the cloud's spacing ({spacing:e}) or noise ({noise:e}) is not usable; give depth and filter = \"passes\""
        ));
    }
    Ok((noise, spacing))
}

/// The filter passes for a grid of cell `cell` on a cloud with `noise` and
/// `spacing`: the variance the defaults have at the rule's own cell (the splat and
/// [`FILTER_PASSES`] passes) scaled by (rule's cell / cell)², so that the slope the
/// noise leaves, σ·s / (variance · h²), is the same at any cell; less the splat's own
/// variance; none for a noiseless cloud; at most [`MAX_FILTER_PASSES`].
pub fn filter_passes(cell: f64, noise: f64, spacing: f64, factor: f64) -> f64 {
    let rule_cell = factor * (noise * spacing).sqrt();
    if !(cell > 0.0 && rule_cell.is_finite()) {
        return FILTER_PASSES;
    }
    let at_rule = SPLAT_VARIANCE + PASS_VARIANCE * FILTER_PASSES;
    let wanted = at_rule * (rule_cell / cell).powi(2) - SPLAT_VARIANCE;
    (wanted.max(0.0) / PASS_VARIANCE).min(MAX_FILTER_PASSES)
}

#[cfg(test)]
mod tests {
    use super::*;
    use dragflow_geometry::mesh::poisson::cell_size;
    use nalgebra::Vector3;

    /// A unit-sphere cloud with normal noise `sigma`.
    fn sphere(n: usize, sigma: f64) -> Vec<Vector3<f64>> {
        let mut rng = dragflow_geometry::test_random::Lcg(17);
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
            let r = choose_resolution(&KdTree::new(&pts), 0.1, 1.5, 4, 9).unwrap();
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
        let r = choose_resolution(&KdTree::new(&sphere(40_000, 0.0005)), 0.1, 1.5, 4, 9).unwrap();
        assert_eq!(r.depth, 9, "a clean sphere gets the finest cell: {r:?}");
    }

    #[test]
    fn the_filter_keeps_the_noise_slope_of_the_rules_cell() {
        let (noise, spacing, factor): (f64, f64, f64) = (2e-4, 1e-3, 2.5);
        let rule = factor * (noise * spacing).sqrt();
        // At the rule's own cell: the default passes.
        assert!((filter_passes(rule, noise, spacing, factor) - FILTER_PASSES).abs() < 1e-12);
        // Slope ∝ σs / (variance · h²): the total variance times h² is the rule's.
        let total =
            |h: f64| SPLAT_VARIANCE + PASS_VARIANCE * filter_passes(h, noise, spacing, factor);
        let at_rule = total(rule) * rule * rule;
        for f in [0.6, 0.8, 1.1] {
            let h = rule * f;
            assert!(
                (total(h) * h * h / at_rule - 1.0).abs() < 1e-12,
                "cell {f} × the rule's"
            );
        }
        // Much coarser: no filter; much finer: the cap; no noise: none.
        assert_eq!(filter_passes(rule * 3.0, noise, spacing, factor), 0.0);
        assert_eq!(
            filter_passes(rule * 0.1, noise, spacing, factor),
            MAX_FILTER_PASSES
        );
        assert_eq!(filter_passes(rule, 0.0, spacing, factor), 0.0);
    }
}
