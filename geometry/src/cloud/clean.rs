//! The cleanup steps of a photogrammetric point cloud (paper §2.1, Fig. 1c), each a
//! function from a cloud to a cloud that says how many points it removed.
//!
//! Sizes are in the cloud's own units: before scaling, SfM's arbitrary ones, so every
//! size has a scale-free automatic default (a multiple of the median spacing between
//! neighbouring points, or a fraction of the cloud's extent).

use std::cmp::Reverse;
use std::collections::BinaryHeap;

use nalgebra::{Matrix3, SymmetricEigen, Vector3};
use rayon::prelude::*;

use super::PointCloud;
use super::kdtree::KdTree;

/// Rec. 601 luma of a colour, 0 … 255.
pub fn luma(c: &[u8; 3]) -> f64 {
    0.299 * c[0] as f64 + 0.587 * c[1] as f64 + 0.114 * c[2] as f64
}

/// Keeps the points whose luma is at least `threshold` (near-black points are the
/// black background and the shadows around the mounting). Clouds without colours are
/// returned unchanged.
pub fn remove_dark(cloud: &PointCloud, threshold: f64) -> PointCloud {
    match &cloud.colors {
        Some(colors) => {
            let keep: Vec<bool> = colors.iter().map(|c| luma(c) >= threshold).collect();
            cloud.select(&keep)
        }
        None => cloud.clone(),
    }
}

/// The dark threshold a cloud's own colours call for, and what it rests on.
#[derive(Clone, Debug, PartialEq)]
pub struct DarkEstimate {
    /// The luma below which points are background; None when the histogram shows no
    /// dark population apart from the rest.
    pub threshold: Option<f64>,
    /// Median luma of all points (the particle's, as long as it has most points).
    pub median: f64,
    /// Luma of the dark population's peak, when there is one.
    pub dark_peak: Option<f64>,
    /// How many times fewer points lie at the valley than at the lower of the two
    /// peaks beside it (1 = no valley).
    pub contrast: f64,
    /// What was found, in words.
    pub reason: String,
}

/// Estimates the dark threshold from the luma histogram: the background and the
/// rod's shadow are a population darker than the rest, separated from it by a valley.
/// On the logarithm of the histogram (smoothed over 5 levels), so that a population
/// of a few hundred points among a million counts, the deepest valley below both the
/// median luma and mid-grey (128) is searched: its depth is the lower of the highest
/// points left and right of it minus the valley's own height (a darker tone of the
/// particle's own texture above mid-grey is never taken for background; one below it
/// would be, so give a fixed threshold for such particles), and where the valley is
/// a floor (an empty gap, or one with a thin scatter of outliers: the levels within a
/// factor 2 of the deepest, cut at that bound) its middle is taken. A valley counts when
/// the lower of its two peaks stands 4 times above it (in 1 + points a level) and the
/// dark peak holds at least 5 points a level; otherwise there is no dark population and
/// nothing is removed.
pub fn estimate_dark_threshold(colors: &[[u8; 3]]) -> DarkEstimate {
    let mut hist = [0f64; 256];
    for c in colors {
        hist[luma(c).round().clamp(0.0, 255.0) as usize] += 1.0;
    }
    let n: f64 = hist.iter().sum();
    let median = {
        let mut acc = 0.0;
        hist.iter()
            .position(|&h| {
                acc += h;
                acc >= n / 2.0
            })
            .unwrap_or(0) as f64
    };
    // A mean over the levels that exist, so that black (luma 0) is not undercounted.
    let smooth: Vec<f64> = (0..256)
        .map(|i: usize| {
            let (lo, hi) = (i.saturating_sub(2), (i + 2).min(255));
            hist[lo..=hi].iter().sum::<f64>() / (hi - lo + 1) as f64
        })
        .collect();
    let v: Vec<f64> = smooth.iter().map(|h| (1.0 + h).ln()).collect();
    let end = (median as usize).min(128);
    let none = |reason: String, contrast: f64| DarkEstimate {
        threshold: None,
        median,
        dark_peak: None,
        contrast,
        reason,
    };
    if end < 2 {
        return none(
            format!("the median luma is {median}: the cloud is dark throughout"),
            1.0,
        );
    }
    // Depth of the valley at every level t in 1 .. end.
    let mut left_max = vec![0f64; end + 1];
    for t in 1..=end {
        left_max[t] = left_max[t - 1].max(v[t - 1]);
    }
    // The highest level above t, anywhere up to white.
    let mut right_max = vec![0f64; 257];
    for t in (0..256).rev() {
        right_max[t] = right_max[t + 1].max(v[t]);
    }
    let depth_at = |t: usize| left_max[t].min(right_max[t + 1]) - v[t];
    let Some(deepest) =
        (1..end).max_by(|&a, &b| depth_at(a).total_cmp(&depth_at(b)).then(b.cmp(&a)))
    else {
        return none("no valley below the median luma".into(), 1.0);
    };
    let best = depth_at(deepest);
    // The valley floor: the levels around the deepest within a factor 2 of it (an
    // empty gap, or one with a thin scatter of outliers); its middle is the threshold.
    let floor = |t: usize| depth_at(t) >= best - std::f64::consts::LN_2;
    let first = (1..=deepest)
        .rev()
        .take_while(|&t| floor(t))
        .last()
        .unwrap_or(deepest);
    let last = (deepest..end)
        .take_while(|&t| floor(t))
        .last()
        .unwrap_or(deepest);
    let t = (first + last) as f64 / 2.0;
    let contrast = best.exp();
    let peak_points = left_max[first].exp() - 1.0;
    if contrast < 4.0 || peak_points < 5.0 {
        return none(
            format!(
                "no dark population: the deepest valley below luma {end} has a contrast of {contrast:.2} \
                 (4 needed) beside {peak_points:.0} points a level (5 needed)"
            ),
            contrast,
        );
    }
    let dark_peak = (0..first)
        .max_by(|&a, &b| v[a].total_cmp(&v[b]).then(b.cmp(&a)))
        .map(|i| i as f64);
    DarkEstimate {
        threshold: Some(t.ceil()),
        median,
        dark_peak,
        contrast,
        reason: format!(
            "a dark population peaking at luma {} apart from the rest (median {median}) by a valley over {first} … {last} \
             with {contrast:.1}× fewer points; threshold at its middle",
            dark_peak.unwrap_or(0.0)
        ),
    }
}

/// Keeps the points inside the axis-aligned box `[lo, hi]`.
pub fn crop(cloud: &PointCloud, lo: &Vector3<f64>, hi: &Vector3<f64>) -> PointCloud {
    let keep: Vec<bool> = cloud
        .positions
        .iter()
        .map(|p| (0..3).all(|k| p[k] >= lo[k] && p[k] <= hi[k]))
        .collect();
    cloud.select(&keep)
}

/// Median distance from a point to its nearest neighbour (over about 20 000 evenly
/// spread points): the sampling scale that the automatic sizes are multiples of.
pub fn median_spacing(tree: &KdTree) -> f64 {
    let n = tree.len();
    if n < 2 {
        return 0.0;
    }
    let step = (n / 20_000).max(1);
    let mut d: Vec<f64> = (0..n)
        .step_by(step)
        .collect::<Vec<_>>()
        .par_iter()
        .map(|&i| {
            let nn = tree.nearest(&tree.points()[i], 2);
            nn.get(1).map(|x| x.1.sqrt()).unwrap_or(0.0)
        })
        .collect();
    d.sort_by(f64::total_cmp);
    d[d.len() / 2]
}

/// The noise of a sampled surface along its normal: the median, over at most 20 000
/// evenly spread points (every ⌈n / 20 000⌉-th), of the RMS distance of each point's `k` nearest neighbours
/// from their least-squares plane, scaled by √(k / (k − 3)) for the three degrees of
/// freedom the plane takes up. On a flat patch with normal noise of standard deviation
/// σ this is σ; curvature and edges raise a minority of neighbourhoods, which the
/// median ignores. It holds while σ is below about the point spacing (the k nearest
/// neighbours must span the noisy layer's thickness: k ≈ 50 does). Zero for fewer
/// than `k` points.
pub fn estimate_noise(tree: &KdTree, k: usize) -> f64 {
    let n = tree.len();
    let k = k.max(6);
    if n < k {
        return 0.0;
    }
    let pts = tree.points();
    let step = n.div_ceil(20_000).max(1);
    let mut rms: Vec<f64> = (0..n)
        .step_by(step)
        .collect::<Vec<_>>()
        .par_iter()
        .map(|&i| {
            let nb = tree.nearest(&pts[i], k);
            let (c, nrm) = local_plane(pts, &nb);
            let ss: f64 = nb
                .iter()
                .map(|&(j, _)| nrm.dot(&(pts[j as usize] - c)).powi(2))
                .sum();
            (ss / (nb.len() as f64 - 3.0).max(1.0)).sqrt()
        })
        .collect();
    rms.sort_by(f64::total_cmp);
    rms[rms.len() / 2]
}

/// The cluster of every point (the smallest point index in it) when points closer
/// than `radius` are linked: union-find over the neighbour lists, the smaller root
/// winning, so the labelling does not depend on the order of the work. Points are
/// the tree's, by index.
pub fn cluster_roots(tree: &KdTree, radius: f64) -> Vec<u32> {
    let n = tree.len();
    let neighbours: Vec<Vec<u32>> = tree.map_points(|p| tree.within_unsorted(p, radius));
    let mut parent: Vec<u32> = (0..n as u32).collect();
    fn find(parent: &mut [u32], mut i: u32) -> u32 {
        while parent[i as usize] != i {
            parent[i as usize] = parent[parent[i as usize] as usize];
            i = parent[i as usize];
        }
        i
    }
    for (i, nb) in neighbours.iter().enumerate() {
        for &j in nb {
            let (a, b) = (find(&mut parent, i as u32), find(&mut parent, j));
            if a != b {
                let (lo, hi) = (a.min(b), a.max(b));
                parent[hi as usize] = lo;
            }
        }
    }
    (0..n as u32).map(|i| find(&mut parent, i)).collect()
}

/// Keeps the largest cluster of points connected by steps of at most `radius` (the
/// particle; the mounting, the reference object and stray blobs are smaller or apart).
/// Returns the cloud and the number of clusters found.
pub fn largest_cluster(cloud: &PointCloud, tree: &KdTree, radius: f64) -> (PointCloud, usize) {
    let n = cloud.len();
    let roots = cluster_roots(tree, radius);
    let mut size = vec![0usize; n];
    for &r in &roots {
        size[r as usize] += 1;
    }
    let clusters = size.iter().filter(|&&s| s > 0).count();
    // Largest; ties to the smallest root index.
    let best = (0..n).max_by_key(|&r| (size[r], Reverse(r))).unwrap_or(0) as u32;
    let keep: Vec<bool> = roots.iter().map(|&r| r == best).collect();
    (cloud.select(&keep), clusters)
}

/// Statistical outlier removal (as Open3D's `remove_statistical_outlier`): the mean
/// distance of every point to its `k` nearest neighbours; points whose mean exceeds
/// the mean of all plus `n_sigma` standard deviations go. `tree` holds the cloud's
/// positions (as in every function here that takes both).
pub fn remove_statistical_outliers(
    cloud: &PointCloud,
    tree: &KdTree,
    k: usize,
    n_sigma: f64,
) -> (PointCloud, f64) {
    let mean_d: Vec<f64> = tree.map_points(|p| {
        let nn = tree.nearest(p, k + 1);
        let others = &nn[1.min(nn.len())..];
        if others.is_empty() {
            return f64::INFINITY;
        }
        others.iter().map(|x| x.1.sqrt()).sum::<f64>() / others.len() as f64
    });
    let finite: Vec<f64> = mean_d.iter().copied().filter(|d| d.is_finite()).collect();
    let m = finite.iter().sum::<f64>() / finite.len().max(1) as f64;
    let var =
        finite.iter().map(|d| (d - m).powi(2)).sum::<f64>() / (finite.len().max(2) - 1) as f64;
    let limit = m + n_sigma * var.sqrt();
    let keep: Vec<bool> = mean_d.iter().map(|&d| d <= limit).collect();
    (cloud.select(&keep), limit)
}

/// Voxel down-sampling (as Open3D's `voxel_down_sample`): one point per occupied voxel
/// of edge `size`, at the mean of its points, with their mean colour and normalised
/// mean normal. Voxels come out in the order of their grid coordinates.
pub fn voxel_downsample(cloud: &PointCloud, size: f64) -> PointCloud {
    if cloud.is_empty() || size.is_nan() || size <= 0.0 {
        return cloud.clone();
    }
    let lo = cloud
        .positions
        .iter()
        .fold(Vector3::repeat(f64::INFINITY), |a, p| a.inf(p));
    let mut keyed: Vec<([i64; 3], u32)> = cloud
        .positions
        .par_iter()
        .enumerate()
        .map(|(i, p)| {
            let q = (p - lo) / size;
            (
                [q.z.floor() as i64, q.y.floor() as i64, q.x.floor() as i64],
                i as u32,
            )
        })
        .collect();
    keyed.par_sort_unstable();
    let mut out = PointCloud {
        positions: Vec::new(),
        normals: cloud.normals.as_ref().map(|_| Vec::new()),
        colors: cloud.colors.as_ref().map(|_| Vec::new()),
        errors: cloud.errors.as_ref().map(|_| Vec::new()),
    };
    let mut start = 0;
    while start < keyed.len() {
        let mut end = start + 1;
        while end < keyed.len() && keyed[end].0 == keyed[start].0 {
            end += 1;
        }
        let idx: Vec<usize> = keyed[start..end].iter().map(|x| x.1 as usize).collect();
        let w = 1.0 / idx.len() as f64;
        out.positions.push(
            idx.iter()
                .map(|&i| cloud.positions[i])
                .sum::<Vector3<f64>>()
                * w,
        );
        if let (Some(src), Some(dst)) = (&cloud.normals, &mut out.normals) {
            let s: Vector3<f64> = idx.iter().map(|&i| src[i]).sum();
            dst.push(s.try_normalize(1e-12).unwrap_or(src[idx[0]]));
        }
        if let (Some(src), Some(dst)) = (&cloud.colors, &mut out.colors) {
            let mut acc = [0.0f64; 3];
            for &i in &idx {
                for k in 0..3 {
                    acc[k] += src[i][k] as f64;
                }
            }
            dst.push(acc.map(|a| (a * w).round().clamp(0.0, 255.0) as u8));
        }
        if let (Some(src), Some(dst)) = (&cloud.errors, &mut out.errors) {
            dst.push(idx.iter().map(|&i| src[i]).sum::<f64>() * w);
        }
        start = end;
    }
    out
}

/// The least-squares plane of a neighbourhood: its centroid and unit normal (the
/// eigenvector of the smallest eigenvalue of the covariance), sign arbitrary.
fn local_plane(pts: &[Vector3<f64>], nb: &[(u32, f64)]) -> (Vector3<f64>, Vector3<f64>) {
    let c: Vector3<f64> = nb
        .iter()
        .map(|&(j, _)| pts[j as usize])
        .sum::<Vector3<f64>>()
        / nb.len().max(1) as f64;
    let mut cov = Matrix3::zeros();
    for &(j, _) in nb {
        let d = pts[j as usize] - c;
        cov += d * d.transpose();
    }
    let eig = SymmetricEigen::new(cov);
    (
        c,
        eig.eigenvectors.column(eig.eigenvalues.imin()).into_owned(),
    )
}

/// Moves every point onto the least-squares plane of its `k` nearest neighbours (one
/// step of a plane-fit moving least squares). For sheets seen from both sides (foils)
/// this collapses the two noisy layers onto the mid-surface, so that ball pivoting
/// triangulates one smooth sheet instead of a rough, doubled one; it also removes the
/// roughness that inflates the area of any noisy surface. Edges of solids round off
/// over about k points, so it is meant for flat particles.
pub fn project_to_planes(cloud: &PointCloud, tree: &KdTree, k: usize) -> PointCloud {
    let pts = &cloud.positions;
    let moved: Vec<Vector3<f64>> = tree.map_points(|p| {
        let nb = tree.nearest(p, k.max(3));
        let (c, n) = local_plane(pts, &nb);
        p - n * n.dot(&(p - c))
    });
    PointCloud {
        positions: moved,
        ..cloud.clone()
    }
}

/// How estimated normals are given a consistent sign.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Orientation {
    /// Agree with the normals the cloud already carries (COLMAP's dense normals point
    /// towards the cameras that saw the point, i.e. outwards).
    Input,
    /// Propagate along a minimum spanning tree of the neighbour graph (Hoppe et al.
    /// 1992), then flip the whole cloud to point away from its centroid on average:
    /// consistent on any connected surface, outward on closed ones.
    Tree,
    /// Away from the centroid, point by point (star-shaped particles only).
    Radial,
}

/// Estimates unit normals from the `k` nearest neighbours (the eigenvector of the
/// smallest eigenvalue of their covariance) and orients them.
pub fn estimate_normals(
    cloud: &PointCloud,
    tree: &KdTree,
    k: usize,
    orientation: Orientation,
) -> Result<Vec<Vector3<f64>>, String> {
    let pts = &cloud.positions;
    let knn: Vec<Vec<(u32, f64)>> = tree.map_points(|p| tree.nearest(p, k.max(3)));
    let mut normals: Vec<Vector3<f64>> = knn.par_iter().map(|nb| local_plane(pts, nb).1).collect();
    let centroid = pts.iter().sum::<Vector3<f64>>() / pts.len().max(1) as f64;
    match orientation {
        Orientation::Input => {
            let given = cloud.normals.as_ref().ok_or(
                "orientation = \"input\" needs a cloud with normals (a COLMAP fused.ply has them)",
            )?;
            for (n, g) in normals.iter_mut().zip(given) {
                if n.dot(g) < 0.0 {
                    *n = -*n;
                }
            }
        }
        Orientation::Radial => {
            for (n, p) in normals.iter_mut().zip(pts) {
                if n.dot(&(p - centroid)) < 0.0 {
                    *n = -*n;
                }
            }
        }
        Orientation::Tree => {
            propagate(&mut normals, &knn, pts);
            let outward: f64 = normals
                .iter()
                .zip(pts)
                .map(|(n, p)| n.dot(&(p - centroid)))
                .sum();
            if outward < 0.0 {
                normals.iter_mut().for_each(|n| *n = -*n);
            }
        }
    }
    Ok(normals)
}

/// Hoppe's propagation: a minimum spanning tree of the k-NN graph with edge cost
/// 1 − |nᵢ·nⱼ| (Prim's algorithm), each normal flipped to agree with its parent's.
/// Every connected piece starts at its highest point, normal pointing up.
fn propagate(normals: &mut [Vector3<f64>], knn: &[Vec<(u32, f64)>], pts: &[Vector3<f64>]) {
    let n = normals.len();
    let mut done = vec![false; n];
    // Seeds in order of height, so every component starts at its top.
    let mut seeds: Vec<usize> = (0..n).collect();
    seeds.sort_by(|&a, &b| pts[b].z.total_cmp(&pts[a].z).then(a.cmp(&b)));
    let mut heap: BinaryHeap<Reverse<(u64, u32, u32)>> = BinaryHeap::new();
    for &seed in &seeds {
        if done[seed] {
            continue;
        }
        if normals[seed].z < 0.0 {
            normals[seed] = -normals[seed];
        }
        done[seed] = true;
        push_edges(seed, normals, knn, &done, &mut heap);
        while let Some(Reverse((_, from, to))) = heap.pop() {
            let to = to as usize;
            if done[to] {
                continue;
            }
            if normals[to].dot(&normals[from as usize]) < 0.0 {
                normals[to] = -normals[to];
            }
            done[to] = true;
            push_edges(to, normals, knn, &done, &mut heap);
        }
    }
}

fn push_edges(
    i: usize,
    normals: &[Vector3<f64>],
    knn: &[Vec<(u32, f64)>],
    done: &[bool],
    heap: &mut BinaryHeap<Reverse<(u64, u32, u32)>>,
) {
    for &(j, _) in &knn[i] {
        if !done[j as usize] {
            let cost = 1.0 - normals[i].dot(&normals[j as usize]).abs();
            // Costs are in [0, 1]: their bit patterns order like the values.
            heap.push(Reverse((cost.max(0.0).to_bits(), i as u32, j)));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Uniform draws in (0, 1) from the shared test generator.
    fn lcg(seed: u64) -> impl FnMut() -> f64 {
        let mut g = crate::test_random::Lcg(seed);
        move || g.uniform()
    }

    /// Points on a unit sphere, grey, plus `extra` far outliers.
    fn sphere(n: usize, extra: usize) -> PointCloud {
        let mut r = lcg(3);
        let mut c = PointCloud::default();
        for _ in 0..n {
            let v = loop {
                let v = Vector3::new(r() * 2.0 - 1.0, r() * 2.0 - 1.0, r() * 2.0 - 1.0);
                if v.norm() > 0.1 && v.norm() <= 1.0 {
                    break v.normalize();
                }
            };
            c.positions.push(v);
        }
        for _ in 0..extra {
            c.positions
                .push(Vector3::new(r() * 8.0 - 4.0, r() * 8.0 - 4.0, 2.0 + r()));
        }
        c.colors = Some(vec![[128, 128, 128]; c.positions.len()]);
        c
    }

    #[test]
    fn outliers_clusters_and_dark_points_go() {
        let mut c = sphere(20_000, 200);
        // A dark patch.
        if let Some(col) = &mut c.colors {
            for x in col.iter_mut().take(500) {
                *x = [10, 12, 8];
            }
        }
        let d = remove_dark(&c, 40.0);
        assert_eq!(d.len(), c.len() - 500);
        let tree = KdTree::new(&d.positions);
        let (s, limit) = remove_statistical_outliers(&d, &tree, 20, 2.0);
        assert!(limit > 0.0);
        let far = s
            .positions
            .iter()
            .filter(|p| (p.norm() - 1.0).abs() > 0.1)
            .count();
        assert_eq!(far, 0, "every far outlier removed");
        assert!(
            s.len() >= d.len() - 200 - 400,
            "few surface points lost: {}",
            d.len() - s.len()
        );
        // A separate blob is not the largest cluster.
        let mut two = s.clone();
        for k in 0..300 {
            two.positions
                .push(Vector3::new(5.0 + (k as f64) * 1e-3, 0.0, 0.0));
        }
        two.colors = None;
        let tree = KdTree::new(&two.positions);
        let (one, clusters) = largest_cluster(&two, &tree, 0.1);
        assert_eq!(one.len(), s.len());
        assert!(clusters >= 2);
    }

    #[test]
    fn noise_estimate_recovers_the_normal_noise_of_a_plane_and_a_sphere() {
        // Gaussian normal noise from the sum of 12 uniforms (σ = 1 × scale).
        let mut r = lcg(9);
        let mut g = move || (0..12).map(|_| r()).sum::<f64>() - 6.0;
        // Valid up to noise of about the point spacing (0.01 here); beyond it the k
        // nearest neighbours no longer span the noisy layer's thickness.
        for sigma in [0.002, 0.005, 0.01] {
            let mut plane = Vec::new();
            let mut sphere = Vec::new();
            for i in 0..40_000 {
                let (u, v) = ((i % 200) as f64 * 0.01, (i / 200) as f64 * 0.01);
                plane.push(Vector3::new(u + 0.003 * g(), v + 0.003 * g(), sigma * g()));
                let d = loop {
                    let d = Vector3::new(g(), g(), g());
                    if let Some(d) = d.try_normalize(1e-9) {
                        break d;
                    }
                };
                sphere.push(d * (1.0 + sigma * g()));
            }
            for (name, pts) in [("plane", plane), ("sphere", sphere)] {
                let est = estimate_noise(&KdTree::new(&pts), 50);
                assert!(
                    (est / sigma - 1.0).abs() < 0.12,
                    "{name}: σ {sigma} estimated {est}"
                );
            }
        }
    }

    /// Grey colours drawn uniformly from `lo ..= hi`, `n` of them.
    fn greys(r: &mut impl FnMut() -> f64, n: usize, lo: f64, hi: f64) -> Vec<[u8; 3]> {
        (0..n)
            .map(|_| {
                let g = (lo + r() * (hi - lo)).round() as u8;
                [g, g, g]
            })
            .collect()
    }

    #[test]
    fn the_dark_threshold_sits_in_the_gap_between_background_and_particle() {
        let mut r = lcg(13);
        // (background range, its share of the particle's points, particle range)
        for (bg, share, part) in [
            ((0.0, 28.0), 0.05, (140.0, 217.0)),
            ((0.0, 28.0), 0.005, (140.0, 217.0)),
            ((10.0, 45.0), 0.2, (60.0, 90.0)),
            ((0.0, 60.0), 0.1, (100.0, 200.0)),
        ] {
            let n = 100_000;
            let mut c = greys(&mut r, n, part.0, part.1);
            c.extend(greys(&mut r, (n as f64 * share) as usize, bg.0, bg.1));
            // Scattered outliers over the bright range.
            c.extend(greys(&mut r, n / 50, 60.0, 230.0));
            let e = estimate_dark_threshold(&c);
            let t = e
                .threshold
                .unwrap_or_else(|| panic!("{bg:?} {share}: {e:?}"));
            // Every background point goes, no particle point does.
            assert!(t > bg.1 + 0.5 && t <= part.0, "{bg:?} {share}: {e:?}");
        }
        // No background at all: nothing is removed, the particle's texture is not split.
        let mut c = greys(&mut r, 100_000, 140.0, 217.0);
        c.extend(greys(&mut r, 2000, 60.0, 230.0));
        let e = estimate_dark_threshold(&c);
        assert_eq!(e.threshold, None, "{e:?}");
        // A two-tone particle whose darker tone is above mid-grey is not cut either.
        let mut c = greys(&mut r, 50_000, 130.0, 150.0);
        c.extend(greys(&mut r, 50_000, 200.0, 230.0));
        assert_eq!(estimate_dark_threshold(&c).threshold, None);
    }

    #[test]
    fn voxel_grid_averages() {
        let c = PointCloud {
            positions: vec![
                Vector3::new(0.1, 0.1, 0.1),
                Vector3::new(0.3, 0.3, 0.3),
                Vector3::new(1.5, 0.2, 0.2),
            ],
            normals: Some(vec![Vector3::x(), Vector3::y(), Vector3::z()]),
            colors: Some(vec![[0, 0, 0], [100, 50, 2], [7, 7, 7]]),
            errors: None,
        };
        let v = voxel_downsample(&c, 1.0);
        assert_eq!(v.len(), 2);
        assert!((v.positions[0] - Vector3::repeat(0.2)).norm() < 1e-12);
        assert_eq!(v.colors.as_ref().unwrap()[0], [50, 25, 1]);
        let n0 = v.normals.as_ref().unwrap()[0];
        assert!((n0 - Vector3::new(1.0, 1.0, 0.0).normalize()).norm() < 1e-12);
    }

    #[test]
    fn plane_projection_flattens_a_doubled_noisy_sheet() {
        let mut r = lcg(5);
        let mut c = PointCloud::default();
        for _ in 0..20_000 {
            let side = if r() < 0.5 { -0.05 } else { 0.05 };
            c.positions.push(Vector3::new(
                r() * 80.0,
                r() * 50.0,
                side + (r() - 0.5) * 0.04,
            ));
        }
        let tree = KdTree::new(&c.positions);
        let flat = project_to_planes(&c, &tree, 30);
        let rms =
            (flat.positions.iter().map(|p| p.z * p.z).sum::<f64>() / flat.len() as f64).sqrt();
        // The layers sit ±0.05 off the mid-plane (RMS 0.052 with the noise); a plane
        // through 30 neighbours leaves the scatter of their mean, 0.05/√30 ≈ 0.009.
        assert!(rms < 0.015, "rms off the mid-plane {rms}");
    }

    #[test]
    fn normals_of_a_sphere_point_outwards() {
        let c = sphere(5000, 0);
        let tree = KdTree::new(&c.positions);
        for o in [Orientation::Tree, Orientation::Radial] {
            let n = estimate_normals(&c, &tree, 15, o).unwrap();
            let worst = n
                .iter()
                .zip(&c.positions)
                .map(|(n, p)| n.dot(p))
                .fold(1.0, f64::min);
            assert!(worst > 0.95, "{o:?}: worst n·p = {worst}");
        }
        assert!(estimate_normals(&c, &tree, 15, Orientation::Input).is_err());
    }
}
