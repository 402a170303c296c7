//! A static 3-D k-d tree for the neighbour queries of point-cloud cleanup, normal
//! estimation, ball pivoting and Poisson's sample weights: k nearest neighbours and
//! fixed-radius searches.
//!
//! Built once over a slice of points (median splits on the widest axis, buckets of
//! up to [`LEAF_SIZE`] points), queried from many threads at once. Points are
//! referenced by their index in the slice the tree was built from. Ties in distance
//! are broken by index, so results do not depend on the build order of threads.
//!
//! Two things make the queries fast, and neither changes a result:
//! - the tree keeps its own copy of the points in leaf order, so a leaf is scanned
//!   from one contiguous block of memory instead of through an index table;
//! - a far subtree is pruned by the distance from the query to the subtree's
//!   bounding slab in all three axes at once (kept incrementally, as nanoflann does),
//!   not only by the distance to the last splitting plane.

use nalgebra::Vector3;
use rayon::prelude::*;

/// Largest number of points in a leaf.
pub const LEAF_SIZE: usize = 16;

/// Relative slack on pruning bounds. A bound is a sum of squares computed in another
/// order than a point's own distance, so it can come out an ulp above a point that
/// lies exactly on it; shrinking the bound by this much only visits a few more
/// subtrees, and keeps every result equal to a brute-force scan's.
const BOUND_SLACK: f64 = 1.0 - 1e-9;

/// A node: an inner split or a leaf bucket `[start, end)` of the leaf-ordered points.
#[derive(Clone, Debug)]
enum Node {
    Split {
        axis: usize,
        value: f64,
        left: u32,
        right: u32,
    },
    Leaf {
        start: u32,
        end: u32,
    },
}

/// A k-d tree over points in 3-D.
#[derive(Clone, Debug)]
pub struct KdTree {
    points: Vec<Vector3<f64>>,
    /// Point indices, permuted so that every leaf is a contiguous range.
    order: Vec<u32>,
    /// `points[order[i]]`: the points in leaf order.
    sorted: Vec<Vector3<f64>>,
    nodes: Vec<Node>,
}

impl KdTree {
    /// Builds the tree over `points` (copied).
    pub fn new(points: &[Vector3<f64>]) -> KdTree {
        let mut tree = KdTree {
            points: points.to_vec(),
            order: (0..points.len() as u32).collect(),
            sorted: Vec::new(),
            nodes: Vec::new(),
        };
        if !points.is_empty() {
            let n = points.len();
            tree.build(0, n);
        }
        tree.sorted = tree.order.iter().map(|&i| points[i as usize]).collect();
        tree
    }

    /// Number of points in the tree.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// Whether the tree holds no points.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// The points the tree was built from, by index.
    pub fn points(&self) -> &[Vector3<f64>] {
        &self.points
    }

    /// `f` of every point the tree holds, by index. The points are visited in the
    /// tree's leaf order, in parallel: neighbouring queries then walk the same leaves
    /// while they are in the cache, which makes an all-points neighbour query about
    /// twice as fast as one in the cloud's own order. The results do not depend on it.
    pub fn map_points<T: Send>(&self, f: impl Fn(&Vector3<f64>) -> T + Sync) -> Vec<T> {
        let in_order: Vec<T> = self.sorted.par_iter().map(&f).collect();
        let mut slots: Vec<Option<T>> = (0..self.points.len()).map(|_| None).collect();
        for (&i, t) in self.order.iter().zip(in_order) {
            slots[i as usize] = Some(t);
        }
        // `order` is a permutation: every slot is filled.
        slots.into_iter().flatten().collect()
    }

    fn build(&mut self, start: usize, end: usize) -> u32 {
        let id = self.nodes.len() as u32;
        if end - start <= LEAF_SIZE {
            self.nodes.push(Node::Leaf {
                start: start as u32,
                end: end as u32,
            });
            return id;
        }
        let mut lo = Vector3::repeat(f64::INFINITY);
        let mut hi = Vector3::repeat(f64::NEG_INFINITY);
        for &i in &self.order[start..end] {
            let p = &self.points[i as usize];
            lo = lo.inf(p);
            hi = hi.sup(p);
        }
        let axis = (hi - lo).imax();
        let mid = start + (end - start) / 2;
        let points = &self.points;
        self.order[start..end].select_nth_unstable_by(mid - start, |&a, &b| {
            points[a as usize][axis]
                .total_cmp(&points[b as usize][axis])
                .then(a.cmp(&b))
        });
        let value = self.points[self.order[mid] as usize][axis];
        self.nodes.push(Node::Split {
            axis,
            value,
            left: 0,
            right: 0,
        });
        let left = self.build(start, mid);
        let right = self.build(mid, end);
        self.nodes[id as usize] = Node::Split {
            axis,
            value,
            left,
            right,
        };
        id
    }

    /// The `k` points nearest to `q` as `(index, squared distance)`, nearest first
    /// (fewer when the tree holds fewer points). A point at `q` itself is included.
    pub fn nearest(&self, q: &Vector3<f64>, k: usize) -> Vec<(u32, f64)> {
        let mut search = Nearest {
            k,
            best: Vec::with_capacity(k + 1),
        };
        if k > 0 && !self.nodes.is_empty() {
            self.search(0, q, 0.0, &mut [0.0; 3], &mut search);
        }
        search.best
    }

    /// Indices of all points within distance `r` of `q` (inclusive), sorted by index.
    pub fn within(&self, q: &Vector3<f64>, r: f64) -> Vec<u32> {
        let mut out = self.within_unsorted(q, r);
        out.sort_unstable();
        out
    }

    /// Indices of all points within distance `r` of `q` (inclusive), in the tree's
    /// order: for callers to whom the order does not matter (a union-find, a count).
    pub fn within_unsorted(&self, q: &Vector3<f64>, r: f64) -> Vec<u32> {
        let mut search = Within {
            r2: r * r,
            out: Vec::new(),
        };
        if !self.nodes.is_empty() && r >= 0.0 {
            self.search(0, q, 0.0, &mut [0.0; 3], &mut search);
        }
        search.out
    }

    /// Offers `search` every point of `node` that may lie within its reach. `bound` is
    /// the squared distance from `q` to the node's region, `slab` its per-axis parts.
    fn search(
        &self,
        node: u32,
        q: &Vector3<f64>,
        bound: f64,
        slab: &mut [f64; 3],
        search: &mut impl Search,
    ) {
        match self.nodes[node as usize] {
            Node::Leaf { start, end } => {
                let (start, end) = (start as usize, end as usize);
                for (p, &i) in self.sorted[start..end].iter().zip(&self.order[start..end]) {
                    search.offer(i, (p - q).norm_squared());
                }
            }
            Node::Split {
                axis,
                value,
                left,
                right,
            } => {
                let diff = q[axis] - value;
                let (near, far) = if diff < 0.0 {
                    (left, right)
                } else {
                    (right, left)
                };
                self.search(near, q, bound, slab, search);
                let old = slab[axis];
                let far_bound = bound - old + diff * diff;
                if far_bound * BOUND_SLACK <= search.reach() {
                    slab[axis] = diff * diff;
                    self.search(far, q, far_bound, slab, search);
                    slab[axis] = old;
                }
            }
        }
    }
}

/// What a query does with the points offered to it, and how far it still looks.
trait Search {
    /// The squared distance beyond which no point is wanted any more.
    fn reach(&self) -> f64;
    /// A point and its squared distance from the query.
    fn offer(&mut self, i: u32, d2: f64);
}

/// The `k` nearest, kept sorted.
struct Nearest {
    k: usize,
    best: Vec<(u32, f64)>,
}

impl Search for Nearest {
    fn reach(&self) -> f64 {
        if self.best.len() < self.k {
            f64::INFINITY
        } else {
            self.best[self.k - 1].1
        }
    }

    fn offer(&mut self, i: u32, d2: f64) {
        let k = self.k;
        if self.best.len() == k && !closer((i, d2), self.best[k - 1]) {
            return;
        }
        // Insertion into a short sorted list beats a heap for small k.
        let pos = self.best.partition_point(|&b| closer(b, (i, d2)));
        self.best.insert(pos, (i, d2));
        self.best.truncate(k);
    }
}

/// Every point within a radius.
struct Within {
    r2: f64,
    out: Vec<u32>,
}

impl Search for Within {
    fn reach(&self) -> f64 {
        self.r2
    }

    fn offer(&mut self, i: u32, d2: f64) {
        if d2 <= self.r2 {
            self.out.push(i);
        }
    }
}

/// Whether `a` comes before `b`: smaller distance, then smaller index.
fn closer(a: (u32, f64), b: (u32, f64)) -> bool {
    a.1 < b.1 || (a.1 == b.1 && a.0 < b.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cloud(n: usize) -> Vec<Vector3<f64>> {
        let mut s: u64 = 7;
        let mut r = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (s >> 11) as f64 / (1u64 << 53) as f64
        };
        (0..n)
            .map(|_| Vector3::new(r(), r() * 2.0, r() * 0.5))
            .collect()
    }

    /// Every point as (index, squared distance from `q`), nearest first, ties by index.
    fn brute_force(pts: &[Vector3<f64>], q: &Vector3<f64>) -> Vec<(u32, f64)> {
        let mut all: Vec<(u32, f64)> = pts
            .iter()
            .enumerate()
            .map(|(i, p)| (i as u32, (p - q).norm_squared()))
            .collect();
        all.sort_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)));
        all
    }

    #[test]
    fn nearest_and_within_match_brute_force() {
        let pts = cloud(3000);
        let tree = KdTree::new(&pts);
        for q in cloud(50).iter().map(|p| p * 1.1) {
            let all = brute_force(&pts, &q);
            assert_eq!(tree.nearest(&q, 12), all[..12].to_vec());
            let r = 0.15;
            let mut inside: Vec<u32> = all.iter().filter(|x| x.1 <= r * r).map(|x| x.0).collect();
            inside.sort_unstable();
            assert_eq!(tree.within(&q, r), inside);
        }
    }

    /// Points on an integer lattice, each twice: distances tie everywhere, so the
    /// tie-break by index and the pruning on bounds that equal a distance are tested.
    #[test]
    fn ties_on_a_lattice_match_brute_force() {
        let mut pts = Vec::new();
        for z in 0..6 {
            for y in 0..7 {
                for x in 0..9 {
                    pts.push(Vector3::new(x as f64, y as f64, z as f64) * 0.1);
                }
            }
        }
        pts.extend(pts.clone());
        let tree = KdTree::new(&pts);
        let queries = pts
            .iter()
            .step_by(7)
            .copied()
            .chain([Vector3::new(0.35, 0.25, 0.15), Vector3::new(-0.2, 0.3, 0.9)]);
        for q in queries {
            let all = brute_force(&pts, &q);
            for k in [1, 7, 20, 33] {
                assert_eq!(tree.nearest(&q, k), all[..k].to_vec(), "q {q:?} k {k}");
            }
            for r in [0.1, 0.2, (0.1f64 * 0.1 * 2.0).sqrt()] {
                let mut inside: Vec<u32> =
                    all.iter().filter(|x| x.1 <= r * r).map(|x| x.0).collect();
                inside.sort_unstable();
                assert_eq!(tree.within(&q, r), inside, "q {q:?} r {r}");
                let mut unsorted = tree.within_unsorted(&q, r);
                unsorted.sort_unstable();
                assert_eq!(unsorted, inside);
            }
        }
    }

    #[test]
    fn map_points_answers_by_index() {
        let pts = cloud(2000);
        let tree = KdTree::new(&pts);
        let got = tree.map_points(|p| p.x + 10.0 * p.y);
        let want: Vec<f64> = pts.iter().map(|p| p.x + 10.0 * p.y).collect();
        assert_eq!(got, want);
    }

    #[test]
    fn small_and_empty_trees() {
        assert!(KdTree::new(&[]).nearest(&Vector3::zeros(), 3).is_empty());
        let pts = [Vector3::new(1.0, 0.0, 0.0), Vector3::new(0.0, 0.0, 0.0)];
        let t = KdTree::new(&pts);
        assert_eq!(t.nearest(&Vector3::zeros(), 5), vec![(1, 0.0), (0, 1.0)]);
        assert_eq!(t.within(&Vector3::zeros(), 1.0), vec![0, 1]);
    }
}
