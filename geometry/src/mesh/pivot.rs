//! Surface reconstruction by ball pivoting (Bernardini, Mittleman, Rushmeier, Silva and
//! Taubin, "The Ball-Pivoting Algorithm for Surface Reconstruction", IEEE TVCG 5(4),
//! 1999), in the form Open3D's `create_from_point_cloud_ball_pivoting` and MeshLab use.
//!
//! A ball of radius r rests on three points (a seed triangle) and rolls ("pivots")
//! around each edge of the growing mesh until it touches another point, which makes
//! the next triangle. The set of edges still to pivot around is the *front*: *active*
//! edges wait to be pivoted, *boundary* edges found no point (or only an unusable one).
//! With several radii each later pass re-activates the boundary edges on which the
//! larger ball fits, pivots again and then looks for new seeds.
//!
//! Triangles are only made when every edge they share with the mesh is a front edge
//! run the other way (the paper's "glue"), so no edge ever gets a third triangle or an
//! inconsistent orientation, and all three vertex normals must agree with the triangle
//! normal, so face normals follow the point normals. As in the paper, joining a vertex
//! already on the front may pinch it (two fans meeting in one vertex) while two fronts
//! zip up; pinches still left after the last pass are removed by dropping the smaller
//! fans, so the output is an oriented 2-manifold with boundary. Exact duplicate
//! points are ignored. The work is sequential and deterministic: the front is a FIFO
//! queue, ties are broken by point index, nothing depends on hash-map order.

use std::collections::VecDeque;
use std::f64::consts::TAU;

use nalgebra::Vector3;

use crate::cloud::kdtree::KdTree;
use crate::mesh::TriMesh;

/// Relative tolerance of the empty-ball test: a point is inside a ball of radius r only
/// when it is closer than r·√(1 − EMPTY_TOL) to the centre, so that co-circular points
/// (regular grids) that merely touch the ball do not block it.
const EMPTY_TOL: f64 = 1e-9;

/// Pivot angles this little below zero count as zero: the ball already touches such a
/// point (co-circular points) and rounding put it a hair behind the start position.
const ANGLE_TOL: f64 = 1e-9;

/// How many of the nearest orphan neighbours a seed search pairs up. The paper tries
/// all pairs in the 2r-neighbourhood, nearest first, and stops at the first valid
/// seed; valid seeds come from the nearest few, and the cap keeps points that have no
/// seed (isolated, or a ball far larger than the spacing) from costing O(k³).
const SEED_NEIGHBOURS: usize = 32;

/// Reconstructs a triangle mesh from `points` with consistently oriented `normals` by
/// ball pivoting with the balls `radii` (ascending; one pass per radius).
///
/// The mesh keeps the input points as its vertices (unused ones stay unreferenced) and
/// its faces are counter-clockwise seen from the side the normals point to. Errors on
/// mismatched lengths, non-finite coordinates, zero normals, more than `u32::MAX / 4`
/// points, and radii that are empty, non-positive, non-finite or not ascending.
pub fn ball_pivot(
    points: &[Vector3<f64>],
    normals: &[Vector3<f64>],
    radii: &[f64],
) -> Result<TriMesh, String> {
    let unit_normals = validate(points, normals, radii)?;
    let mut bpa = Pivoter::new(points, unit_normals);
    for (pass, &r) in radii.iter().enumerate() {
        // The paper's multiple passes: boundary edges of the previous pass get a
        // second chance with the larger ball before new seeds are searched.
        if pass > 0 {
            bpa.reactivate(r);
        }
        bpa.expand(r);
        bpa.seed_all(r);
    }
    Ok(TriMesh {
        vertices: points.to_vec(),
        faces: unpinch(&bpa.faces, points.len()),
    })
}

/// Checks the input of [`ball_pivot`] and returns the unit normals.
fn validate(
    points: &[Vector3<f64>],
    normals: &[Vector3<f64>],
    radii: &[f64],
) -> Result<Vec<Vector3<f64>>, String> {
    if points.len() != normals.len() {
        return Err(format!(
            "ball pivoting: {} points but {} normals",
            points.len(),
            normals.len()
        ));
    }
    // Edge and face ids (about 3 and 2 per point) are u32.
    if points.len() > (u32::MAX / 4) as usize {
        return Err("ball pivoting: more than u32::MAX / 4 points".into());
    }
    if radii.is_empty() {
        return Err("ball pivoting: no radius given".into());
    }
    if radii.iter().any(|r| !r.is_finite() || *r <= 0.0) {
        return Err(format!(
            "ball pivoting: radii must be positive, got {radii:?}"
        ));
    }
    if radii.windows(2).any(|w| w[1] < w[0]) {
        return Err(format!("ball pivoting: radii must ascend, got {radii:?}"));
    }
    if let Some(i) = points.iter().position(|p| !p.iter().all(|c| c.is_finite())) {
        return Err(format!("ball pivoting: point {i} is not finite"));
    }
    normals
        .iter()
        .enumerate()
        .map(|(i, n)| {
            n.try_normalize(0.0)
                .filter(|u| u.iter().all(|c| c.is_finite()))
                .ok_or_else(|| format!("ball pivoting: normal {i} is zero or not finite"))
        })
        .collect()
}

/// Where an edge stands in the front.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum EdgeState {
    /// On the front, still to be pivoted around.
    Active,
    /// On the front, pivoting found nothing usable (for the current radius).
    Boundary,
    /// Shared by two triangles; never touched again.
    Inner,
}

/// An edge of the mesh, directed as it runs in its first triangle (`from` → `to`).
#[derive(Clone, Copy, Debug)]
struct Edge {
    from: u32,
    to: u32,
    /// The first triangle, the one the ball rests on when pivoting around the edge.
    face: u32,
    state: EdgeState,
}

/// The state of a reconstruction: cloud, kd-tree, mesh so far and its front.
struct Pivoter {
    /// Points, shifted to their centroid to keep the geometry well conditioned.
    points: Vec<Vector3<f64>>,
    normals: Vec<Vector3<f64>>,
    tree: KdTree,
    /// Points at the very position of a point with a lower index: never used, since a
    /// seed of such copies would lay a second layer over the first.
    duplicate: Vec<bool>,
    edges: Vec<Edge>,
    /// Edge ids incident to each point.
    incident: Vec<Vec<u32>>,
    faces: Vec<[u32; 3]>,
    /// Active edges in the order they were made (lazy: state is re-checked on pop).
    queue: VecDeque<u32>,
}

impl Pivoter {
    fn new(points: &[Vector3<f64>], normals: Vec<Vector3<f64>>) -> Pivoter {
        let n = points.len().max(1) as f64;
        let centroid = points.iter().sum::<Vector3<f64>>() / n;
        let points: Vec<Vector3<f64>> = points.iter().map(|p| p - centroid).collect();
        let tree = KdTree::new(&points);
        let duplicate = (0..points.len())
            .map(|i| {
                tree.within(&points[i], 0.0)
                    .first()
                    .is_some_and(|&k| (k as usize) < i)
            })
            .collect();
        Pivoter {
            tree,
            duplicate,
            incident: vec![Vec::new(); points.len()],
            points,
            normals,
            edges: Vec::new(),
            faces: Vec::new(),
            queue: VecDeque::new(),
        }
    }

    fn point(&self, i: u32) -> Vector3<f64> {
        self.points[i as usize]
    }

    /// Whether the triangle normal `n` agrees with the normals of all three corners
    /// (the paper's test that a triangle normal is consistent with the vertex normals).
    fn agrees(&self, n: &Vector3<f64>, tri: [u32; 3]) -> bool {
        tri.iter().all(|&k| n.dot(&self.normals[k as usize]) > 0.0)
    }

    /// Whether no point of `near` other than `skip` lies inside the r-ball at `c`.
    fn ball_empty(&self, c: &Vector3<f64>, r: f64, near: &[u32], skip: [u32; 3]) -> bool {
        let limit = r * r * (1.0 - EMPTY_TOL);
        near.iter()
            .all(|&k| skip.contains(&k) || (self.point(k) - c).norm_squared() >= limit)
    }

    /// The edge between `u` and `v` in either direction.
    fn find_edge(&self, u: u32, v: u32) -> Option<u32> {
        self.incident[u as usize].iter().copied().find(|&id| {
            let e = &self.edges[id as usize];
            (e.from == u && e.to == v) || (e.from == v && e.to == u)
        })
    }

    /// Whether `v` may still become a corner: not a duplicate, and not an inner
    /// vertex (used, with all its edges inner: the paper's "internal" points).
    fn usable(&self, v: u32) -> bool {
        let ids = &self.incident[v as usize];
        !self.duplicate[v as usize]
            && (ids.is_empty()
                || ids
                    .iter()
                    .any(|&id| self.edges[id as usize].state != EdgeState::Inner))
    }

    // ---- front expansion (the paper's main loop) ----

    /// Pivots around active edges until none is left.
    fn expand(&mut self, r: f64) {
        while let Some(id) = self.queue.pop_front() {
            let e = self.edges[id as usize];
            if e.state != EdgeState::Active {
                continue;
            }
            match self.pivot(id, r) {
                Some(x) if self.can_join(e.from, e.to, x) => self.join(id, x),
                // "mark_as_boundary": nothing hit, or the hit would break the manifold.
                _ => self.edges[id as usize].state = EdgeState::Boundary,
            }
        }
    }

    /// The point the r-ball hits first when rolling over edge `id` away from its
    /// triangle (the paper's `ball_pivot(e)`), or none.
    ///
    /// The ball centre moves on the circle around the edge midpoint m, perpendicular
    /// to the edge, of radius √(r² − |e|²/4). For every point x within 2r of m the
    /// centre of the r-ball through the edge and x (on the side of the new triangle's
    /// normal) lies on that circle; the first hit is the one with the smallest
    /// rotation angle from the start centre. Candidates whose triangle normal
    /// disagrees with the vertex normals are skipped (they would fold the surface
    /// back onto itself, e.g. the fourth corner of a grid square on the old side).
    fn pivot(&self, id: u32, r: f64) -> Option<u32> {
        let e = self.edges[id as usize];
        let (i, j) = (e.from, e.to);
        let o = third_vertex(self.faces.get(e.face as usize)?, i, j)?;
        let (pi, pj) = (self.point(i), self.point(j));
        let start = ball_centre(&pi, &pj, &self.point(o), r)?;
        let mid = (pi + pj) * 0.5;
        let axis = (pj - pi).try_normalize(0.0)?;
        let from = start - mid;
        if from.norm_squared() <= f64::EPSILON * r * r {
            return None; // the edge is a diameter: the ball cannot roll
        }
        let near = self.tree.within(&mid, 2.0 * r);
        let mut hits: Vec<(f64, u32, Vector3<f64>)> = near
            .iter()
            .filter(|&&x| x != i && x != j && x != o && !self.duplicate[x as usize])
            .filter_map(|&x| {
                let px = self.point(x);
                // The new triangle is (j, i, x): it runs along the edge backwards.
                if !self.agrees(&(pi - pj).cross(&(px - pj)), [j, i, x]) {
                    return None;
                }
                let c = ball_centre(&pj, &pi, &px, r)?;
                Some((rotation(&axis, &from, &(c - mid)), x, c))
            })
            .collect();
        hits.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        hits.iter()
            .find(|(_, x, c)| self.ball_empty(c, r, &near, [i, j, *x]))
            .map(|h| h.1)
    }

    /// Whether triangle (j, i, x), pivoted from edge i → j, may be added: the paper's
    /// condition "not_used(x) or on_front(x)", and every edge it shares with the mesh
    /// must be a front edge run the other way (the paper's "glue"), which leaves
    /// exactly two consistently oriented triangles on it.
    ///
    /// Joining a front vertex without sharing one of its front edges pinches it (two
    /// fans meet in one vertex). As in the paper this is allowed, because two fronts
    /// growing towards each other can only zip up that way; the pinch usually closes
    /// as the gap between the fans fills, and [`unpinch`] removes the rest.
    fn can_join(&self, i: u32, j: u32, x: u32) -> bool {
        let gluable = |from: u32, to: u32| {
            self.find_edge(from, to).is_none_or(|id| {
                let e = &self.edges[id as usize];
                e.state != EdgeState::Inner && e.from == from && e.to == to
            })
        };
        self.usable(x) && gluable(x, i) && gluable(j, x)
    }

    /// Adds triangle (j, i, x) on front edge `id` = i → j ("join" and "glue").
    fn join(&mut self, id: u32, x: u32) {
        let Edge { from: i, to: j, .. } = self.edges[id as usize];
        let face = self.faces.len() as u32;
        self.faces.push([j, i, x]);
        self.edges[id as usize].state = EdgeState::Inner;
        self.attach(i, x, face);
        self.attach(x, j, face);
    }

    /// Records half-edge a → b of triangle `face`: glues it to the front edge b → a
    /// if there is one, else adds it to the front as a new active edge.
    fn attach(&mut self, a: u32, b: u32, face: u32) {
        if let Some(id) = self.find_edge(a, b) {
            self.edges[id as usize].state = EdgeState::Inner;
            return;
        }
        let id = self.edges.len() as u32;
        self.edges.push(Edge {
            from: a,
            to: b,
            face,
            state: EdgeState::Active,
        });
        self.incident[a as usize].push(id);
        self.incident[b as usize].push(id);
        self.queue.push_back(id);
    }

    // ---- seeds (the paper's `find_seed_triangle`) ----

    /// Tries every orphan point, in index order, as the corner of a seed triangle and
    /// grows the mesh from each seed found.
    fn seed_all(&mut self, r: f64) {
        for v in 0..self.points.len() as u32 {
            if !self.orphan(v) {
                continue;
            }
            if let Some(tri) = self.find_seed(v, r) {
                self.faces.push(tri);
                let face = self.faces.len() as u32 - 1;
                for k in 0..3 {
                    self.attach(tri[k], tri[(k + 1) % 3], face);
                }
                self.expand(r);
            }
        }
    }

    /// Whether `v` is unused and may seed.
    fn orphan(&self, v: u32) -> bool {
        !self.duplicate[v as usize] && self.incident[v as usize].is_empty()
    }

    /// A seed triangle at orphan `v`: pairs of orphan neighbours within 2r, nearest
    /// first, whose triangle agrees with the normals and carries an empty r-ball.
    fn find_seed(&self, v: u32, r: f64) -> Option<[u32; 3]> {
        let pv = self.point(v);
        // Every point inside an r-ball touching v lies within 2r of v.
        let near = self.tree.within(&pv, 2.0 * r);
        let mut free: Vec<(f64, u32)> = near
            .iter()
            .filter(|&&k| k != v && self.orphan(k))
            .map(|&k| ((self.point(k) - pv).norm_squared(), k))
            .collect();
        free.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        free.truncate(SEED_NEIGHBOURS);
        free.iter().enumerate().find_map(|(n, &(_, a))| {
            free[n + 1..]
                .iter()
                .find_map(|&(_, b)| self.seed_triangle([v, a, b], r, &near))
        })
    }

    /// `tri`, ordered so that its normal agrees with the vertex normals, if an empty
    /// r-ball rests on it from that side.
    fn seed_triangle(&self, tri: [u32; 3], r: f64, near: &[u32]) -> Option<[u32; 3]> {
        let [a, b, c] = tri.map(|k| self.point(k));
        let n = (b - a).cross(&(c - a));
        let tri = if self.agrees(&n, tri) {
            tri
        } else if self.agrees(&-n, tri) {
            [tri[0], tri[2], tri[1]]
        } else {
            return None;
        };
        let [a, b, c] = tri.map(|k| self.point(k));
        let centre = ball_centre(&a, &b, &c, r)?;
        self.ball_empty(&centre, r, near, tri).then_some(tri)
    }

    // ---- later passes ----

    /// Makes boundary edges active again where the r-ball on their triangle is empty
    /// (the larger ball of a later pass may pivot on where the smaller one fell
    /// through a gap).
    fn reactivate(&mut self, r: f64) {
        for id in 0..self.edges.len() {
            let e = self.edges[id];
            if e.state != EdgeState::Boundary {
                continue;
            }
            let Some(&tri) = self.faces.get(e.face as usize) else {
                continue;
            };
            let [a, b, c] = tri.map(|k| self.point(k));
            let Some(centre) = ball_centre(&a, &b, &c, r) else {
                continue;
            };
            let near = self.tree.within(&centre, r);
            if self.ball_empty(&centre, r, &near, tri) {
                self.edges[id].state = EdgeState::Active;
                self.queue.push_back(id as u32);
            }
        }
    }
}

/// `faces` without pinched vertices: wherever several fans of faces meet in one
/// vertex, only the largest fan (most faces, then the first) keeps its faces. Removing
/// faces can split the fan of a neighbouring vertex, so those are checked again.
fn unpinch(faces: &[[u32; 3]], n_points: usize) -> Vec<[u32; 3]> {
    let mut around: Vec<Vec<usize>> = vec![Vec::new(); n_points];
    for (f, face) in faces.iter().enumerate() {
        face.iter().for_each(|&v| around[v as usize].push(f));
    }
    let mut alive = vec![true; faces.len()];
    let mut work: Vec<u32> = (0..n_points as u32).rev().collect();
    while let Some(v) = work.pop() {
        let live: Vec<usize> = around[v as usize]
            .iter()
            .copied()
            .filter(|&f| alive[f])
            .collect();
        let fans = fans_around(faces, v, &live);
        let Some(keep) =
            (0..fans.len()).max_by(|&a, &b| fans[a].len().cmp(&fans[b].len()).then(b.cmp(&a)))
        else {
            continue;
        };
        for (_, fan) in fans.iter().enumerate().filter(|(k, _)| *k != keep) {
            for &f in fan {
                alive[f] = false;
                work.extend(faces[f].iter().copied().filter(|&u| u != v));
            }
        }
    }
    faces
        .iter()
        .zip(&alive)
        .filter(|(_, a)| **a)
        .map(|(f, _)| *f)
        .collect()
}

/// The faces `live` around vertex `v` grouped into fans (faces joined across edges
/// at `v`), in order of their first face.
fn fans_around(faces: &[[u32; 3]], v: u32, live: &[usize]) -> Vec<Vec<usize>> {
    let shares_edge =
        |f: usize, g: usize| faces[f].iter().any(|&a| a != v && faces[g].contains(&a));
    let mut assigned = vec![false; live.len()];
    let mut fans = Vec::new();
    for start in 0..live.len() {
        if assigned[start] {
            continue;
        }
        assigned[start] = true;
        let mut fan = vec![live[start]];
        let mut k = 0;
        while let Some(&f) = fan.get(k) {
            k += 1;
            for (m, &g) in live.iter().enumerate() {
                if !assigned[m] && shares_edge(f, g) {
                    assigned[m] = true;
                    fan.push(g);
                }
            }
        }
        fans.push(fan);
    }
    fans
}

/// The corner of `face` other than `i` and `j`, if `face` holds both.
fn third_vertex(face: &[u32; 3], i: u32, j: u32) -> Option<u32> {
    let mut rest = face.iter().copied().filter(|&k| k != i && k != j);
    let o = rest.next()?;
    (rest.next().is_none() && face.contains(&i) && face.contains(&j)).then_some(o)
}

/// Centre of the r-ball through `a`, `b`, `c` on the side of the right-hand normal of
/// (a, b, c): the circumcentre lifted by √(r² − R²) along the unit normal. None for
/// collinear points or a circumradius R above r.
fn ball_centre(
    a: &Vector3<f64>,
    b: &Vector3<f64>,
    c: &Vector3<f64>,
    r: f64,
) -> Option<Vector3<f64>> {
    let (ab, ac) = (b - a, c - a);
    let n = ab.cross(&ac);
    let n2 = n.norm_squared();
    if n2 <= f64::MIN_POSITIVE {
        return None;
    }
    let to_cc = (n.cross(&ab) * ac.norm_squared() + ac.cross(&n) * ab.norm_squared()) / (2.0 * n2);
    let h2 = r * r - to_cc.norm_squared();
    if !h2.is_finite() || h2 < 0.0 {
        return None;
    }
    Some(a + to_cc + n * (h2 / n2).sqrt())
}

/// Angle in [0, 2π) by which `from` turns into `to` about `axis` (right hand), both
/// perpendicular to the axis; a hair below zero counts as zero (see [`ANGLE_TOL`]).
fn rotation(axis: &Vector3<f64>, from: &Vector3<f64>, to: &Vector3<f64>) -> f64 {
    let theta = axis.dot(&from.cross(to)).atan2(from.dot(to));
    if theta < -ANGLE_TOL {
        theta + TAU
    } else {
        theta.max(0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_random::Lcg;
    use std::f64::consts::FRAC_PI_2;

    type Cloud = (Vec<Vector3<f64>>, Vec<Vector3<f64>>);

    /// A `w` × `h` mm rectangle in z = 0 sampled every `s` mm, with Gaussian noise of
    /// standard deviation `sigma` along the normal +z.
    fn rectangle(w: f64, h: f64, s: f64, sigma: f64, seed: u64) -> Cloud {
        let mut rng = Lcg(seed);
        let (nx, ny) = ((w / s).round() as usize, (h / s).round() as usize);
        let mut pts = Vec::new();
        for iy in 0..=ny {
            for ix in 0..=nx {
                let z = sigma * rng.gauss();
                pts.push(Vector3::new(
                    ix as f64 * w / nx as f64,
                    iy as f64 * h / ny as f64,
                    z,
                ));
            }
        }
        let normals = vec![Vector3::z(); pts.len()];
        (pts, normals)
    }

    /// A 90° arc of a cylinder of radius 40 mm, 50 mm wide, sampled every ~0.5 mm,
    /// normals outward, with radial noise `sigma`.
    fn arc(sigma: f64) -> Cloud {
        let (radius, width, s) = (40.0, 50.0, 0.5);
        let na = (radius * FRAC_PI_2 / s).round() as usize;
        let nw = (width / s).round() as usize;
        let mut rng = Lcg(11);
        let (mut pts, mut normals) = (Vec::new(), Vec::new());
        for iw in 0..=nw {
            for ia in 0..=na {
                let phi = FRAC_PI_2 * ia as f64 / na as f64;
                let n = Vector3::new(phi.cos(), phi.sin(), 0.0);
                let rr = radius + sigma * rng.gauss();
                pts.push(n * rr + Vector3::z() * (width * iw as f64 / nw as f64));
                normals.push(n);
            }
        }
        (pts, normals)
    }

    /// The largest number of separate fans around one vertex (1 for a manifold).
    fn max_fans(mesh: &TriMesh) -> usize {
        let mut around: Vec<Vec<usize>> = vec![Vec::new(); mesh.vertices.len()];
        for (f, face) in mesh.faces.iter().enumerate() {
            face.iter().for_each(|&v| around[v as usize].push(f));
        }
        let shares_edge = |f: usize, g: usize, v: u32| {
            mesh.faces[f]
                .iter()
                .any(|&a| a != v && mesh.faces[g].contains(&a))
        };
        let mut worst = 0;
        for (v, fs) in around.iter().enumerate() {
            let mut fan = vec![usize::MAX; fs.len()];
            let mut count = 0;
            for start in 0..fs.len() {
                if fan[start] != usize::MAX {
                    continue;
                }
                count += 1;
                let mut stack = vec![start];
                fan[start] = count;
                while let Some(k) = stack.pop() {
                    for m in 0..fs.len() {
                        if fan[m] == usize::MAX && shares_edge(fs[k], fs[m], v as u32) {
                            fan[m] = count;
                            stack.push(m);
                        }
                    }
                }
            }
            worst = worst.max(count);
        }
        worst
    }

    /// Fraction of faces whose normal agrees with all three point normals.
    fn agreeing_fraction(mesh: &TriMesh, normals: &[Vector3<f64>]) -> f64 {
        let good = mesh
            .faces
            .iter()
            .filter(|f| {
                let [a, b, c] = mesh.triangle(f);
                let n = (b - a).cross(&(c - a));
                f.iter().all(|&k| n.dot(&normals[k as usize]) > 0.0)
            })
            .count();
        good as f64 / mesh.faces.len().max(1) as f64
    }

    /// Asserts an oriented manifold whose faces follow the normals and whose area is
    /// within 1 % of `area`.
    fn check_sheet(mesh: &TriMesh, normals: &[Vector3<f64>], area: f64, label: &str) {
        check_mesh(mesh, normals, area, 0.01, label);
    }

    fn check_mesh(mesh: &TriMesh, normals: &[Vector3<f64>], area: f64, tol: f64, label: &str) {
        let t = mesh.topology();
        let a = mesh.area();
        eprintln!(
            "{label}: {} faces, area {a:.3} (expected {area:.3}, {:+.4} %), {t:?}",
            mesh.faces.len(),
            100.0 * (a / area - 1.0)
        );
        assert!((a / area - 1.0).abs() < tol, "{label}: area {a}");
        assert_eq!(t.non_manifold_edges, 0, "{label}");
        assert_eq!(t.inconsistent_edges, 0, "{label}");
        assert_eq!(t.degenerate_faces, 0, "{label}");
        assert_eq!(max_fans(mesh), 1, "{label}: pinched vertex");
        assert_eq!(agreeing_fraction(mesh, normals), 1.0, "{label}");
    }

    #[test]
    fn exact_rectangle_is_fully_triangulated() {
        let (pts, normals) = rectangle(80.0, 50.0, 0.5, 0.0, 1);
        let mesh = ball_pivot(&pts, &normals, &[0.5, 0.75, 1.0]).unwrap();
        check_sheet(&mesh, &normals, 4000.0, "exact rectangle");
        // A complete triangulation of the 160 × 100 grid squares, two triangles each.
        assert_eq!(mesh.faces.len(), 2 * 160 * 100);
        assert_eq!(mesh.topology().boundary_edges, 2 * (160 + 100));
    }

    #[test]
    fn noisy_rectangle_area_and_orientation() {
        let (pts, normals) = rectangle(80.0, 50.0, 0.5, 0.02, 2);
        let mesh = ball_pivot(&pts, &normals, &[0.5, 0.75, 1.0]).unwrap();
        check_sheet(&mesh, &normals, 4000.0, "noisy rectangle");
    }

    #[test]
    fn cylindrical_arc_area() {
        let area = 40.0 * FRAC_PI_2 * 50.0;
        for sigma in [0.0, 0.02] {
            let (pts, normals) = arc(sigma);
            let mesh = ball_pivot(&pts, &normals, &[0.5, 0.75, 1.0]).unwrap();
            check_sheet(&mesh, &normals, area, &format!("arc σ = {sigma}"));
        }
    }

    #[test]
    fn random_sampling_zips_up_and_stays_manifold() {
        // Uniform random points leave gaps; fronts meet along cracks that only the
        // paper's join at front vertices closes (the rim stays ragged: −1 % area).
        let mut rng = Lcg(42);
        let pts: Vec<Vector3<f64>> = (0..16_000)
            .map(|_| {
                Vector3::new(
                    80.0 * rng.uniform(),
                    50.0 * rng.uniform(),
                    0.02 * rng.gauss(),
                )
            })
            .collect();
        let normals = vec![Vector3::z(); pts.len()];
        let mesh = ball_pivot(&pts, &normals, &[0.75, 1.0, 1.5]).unwrap();
        check_mesh(&mesh, &normals, 4000.0, 0.02, "uniform random");
    }

    #[test]
    fn sphere_closes() {
        let mut rng = Lcg(6);
        let pts: Vec<Vector3<f64>> = (0..20_000)
            .map(|_| Vector3::new(rng.gauss(), rng.gauss(), rng.gauss()).normalize() * 10.0)
            .collect();
        let normals: Vec<Vector3<f64>> = pts.iter().map(|p| p / 10.0).collect();
        let mesh = ball_pivot(&pts, &normals, &[0.3, 0.5, 0.8]).unwrap();
        let polyhedron = 400.0 * std::f64::consts::PI;
        check_mesh(&mesh, &normals, polyhedron, 0.005, "sphere");
        let v = mesh.volume_integrals().volume;
        eprintln!(
            "sphere: volume {v:.2} (ball {:.2})",
            4000.0 / 3.0 * std::f64::consts::PI
        );
        // This seeded cloud closes completely; the inscribed polyhedron is a bit
        // smaller than the ball.
        assert!(mesh.topology().is_closed());
        assert!(v > 0.0 && (v / (4000.0 / 3.0 * std::f64::consts::PI) - 1.0).abs() < 0.005);
    }

    #[test]
    fn duplicates_are_ignored() {
        let (pts, normals) = rectangle(20.0, 10.0, 0.5, 0.02, 7);
        let single = ball_pivot(&pts, &normals, &[0.5, 1.0]).unwrap();
        let mut doubled = pts.clone();
        doubled.extend_from_slice(&pts[..300]);
        let n2 = vec![Vector3::z(); doubled.len()];
        assert_eq!(
            ball_pivot(&doubled, &n2, &[0.5, 1.0]).unwrap().faces,
            single.faces
        );
    }

    #[test]
    fn inward_normals_flip_the_faces() {
        let (pts, normals) = rectangle(5.0, 4.0, 0.5, 0.0, 3);
        let down: Vec<Vector3<f64>> = normals.iter().map(|n| -n).collect();
        let mesh = ball_pivot(&pts, &down, &[0.5]).unwrap();
        check_sheet(&mesh, &down, 20.0, "downward normals");
    }

    #[test]
    fn deterministic() {
        let (pts, normals) = rectangle(20.0, 10.0, 0.5, 0.02, 4);
        let a = ball_pivot(&pts, &normals, &[0.5, 1.0]).unwrap();
        let b = ball_pivot(&pts, &normals, &[0.5, 1.0]).unwrap();
        assert_eq!(a, b);
    }

    #[test]
    fn single_triangle_follows_the_normals() {
        let pts = [Vector3::zeros(), Vector3::x(), Vector3::y()];
        let up = ball_pivot(&pts, &[Vector3::z(); 3], &[1.0]).unwrap();
        assert_eq!(up.faces, vec![[0, 1, 2]]);
        let down = ball_pivot(&pts, &[-Vector3::z(); 3], &[1.0]).unwrap();
        assert_eq!(down.faces, vec![[0, 2, 1]]);
        // Too small a ball (circumradius √2/2) makes nothing.
        assert!(
            ball_pivot(&pts, &[Vector3::z(); 3], &[0.5])
                .unwrap()
                .faces
                .is_empty()
        );
    }

    #[test]
    fn degenerate_input() {
        let z = Vector3::z();
        assert!(ball_pivot(&[], &[], &[1.0]).unwrap().faces.is_empty());
        let pts = [Vector3::zeros(), Vector3::x(), Vector3::y()];
        assert!(ball_pivot(&pts, &[z; 2], &[1.0]).is_err());
        assert!(ball_pivot(&pts, &[z; 3], &[]).is_err());
        assert!(ball_pivot(&pts, &[z; 3], &[1.0, 0.5]).is_err());
        assert!(ball_pivot(&pts, &[z; 3], &[0.0]).is_err());
        assert!(ball_pivot(&pts, &[z, z, Vector3::zeros()], &[1.0]).is_err());
        let nan = [
            Vector3::zeros(),
            Vector3::x(),
            Vector3::new(f64::NAN, 0.0, 0.0),
        ];
        assert!(ball_pivot(&nan, &[z; 3], &[1.0]).is_err());
        // Coincident and collinear points make no triangle and no panic.
        let line = [
            Vector3::zeros(),
            Vector3::zeros(),
            Vector3::x(),
            Vector3::x() * 2.0,
        ];
        assert!(ball_pivot(&line, &[z; 4], &[1.0]).unwrap().faces.is_empty());
    }

    /// 100 k points; run with `cargo test --release -- --ignored --nocapture`.
    #[test]
    #[ignore]
    fn hundred_thousand_points() {
        let (pts, normals) = rectangle(200.0, 124.5, 0.5, 0.02, 5);
        assert_eq!(pts.len(), 401 * 250);
        let t0 = std::time::Instant::now();
        let mesh = ball_pivot(&pts, &normals, &[0.5, 0.75, 1.0]).unwrap();
        eprintln!("{} points: {:.2} s", pts.len(), t0.elapsed().as_secs_f64());
        check_sheet(&mesh, &normals, 200.0 * 124.5, "100 k rectangle");
    }
}
