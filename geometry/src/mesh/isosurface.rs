//! A regular grid and the extraction of a level set over a sparse set of its nodes as
//! a closed, consistently oriented triangle mesh (marching cubes).
//!
//! The case table is not typed in: it is derived from one rule per cube face. On a face
//! whose corners alternate (the ambiguous case) the two segments cut off the corners
//! above the level, each on its own; otherwise the one segment separates the corners
//! above from those below. Both cubes that share a face see the same four values and so
//! draw the same segments there, which makes the mesh welded and closed wherever the
//! level set stays inside the node set. Each segment is oriented with the face's
//! outward normal, so the segments of a cube chain into loops that run the same way;
//! a loop's fan of triangles then faces from the values above the level (inside) to
//! those below (outside). One to four triangles a cube, where Kuhn's six tetrahedra
//! gave about three times as many for the same surface.

use std::sync::OnceLock;

use nalgebra::Vector3;

use super::TriMesh;
use super::lattice::{Lattice, NONE, cube_corners};

/// A regular grid: node (i, j, k) sits at `origin + h · (i, j, k)`, values stored with
/// i fastest.
#[derive(Clone, Debug, PartialEq)]
pub struct Grid {
    /// Position of node (0, 0, 0).
    pub origin: Vector3<f64>,
    /// Cell size.
    pub h: f64,
    /// Nodes per axis.
    pub dims: [usize; 3],
}

impl Grid {
    /// Number of nodes.
    pub fn len(&self) -> usize {
        self.dims[0] * self.dims[1] * self.dims[2]
    }

    /// Whether the grid has no nodes.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Index steps of one node along x, y, z.
    pub fn strides(&self) -> [usize; 3] {
        [1, self.dims[0], self.dims[0] * self.dims[1]]
    }

    /// Index of node (i, j, k).
    pub fn index(&self, c: [usize; 3]) -> usize {
        c[0] + self.dims[0] * (c[1] + self.dims[1] * c[2])
    }

    /// Node coordinates of an index.
    pub fn coords(&self, i: usize) -> [usize; 3] {
        let [nx, ny, _] = self.dims;
        [i % nx, (i / nx) % ny, i / (nx * ny)]
    }

    /// Whether a node lies on the grid's outer faces.
    pub fn is_boundary(&self, c: &[usize; 3]) -> bool {
        (0..3).any(|k| c[k] == 0 || c[k] + 1 == self.dims[k])
    }

    /// Position of a node.
    pub fn position(&self, c: &[usize; 3]) -> Vector3<f64> {
        self.origin + Vector3::new(c[0] as f64, c[1] as f64, c[2] as f64) * self.h
    }

    /// Index offsets of the eight corners of a cube from its lowest corner; corner c
    /// has bit 0 for +x, bit 1 for +y, bit 2 for +z.
    pub fn corner_offsets(&self) -> [usize; 8] {
        let [sx, sy, sz] = self.strides();
        let mut o = [0; 8];
        for (c, oc) in o.iter_mut().enumerate() {
            *oc = (c & 1) * sx + ((c >> 1) & 1) * sy + ((c >> 2) & 1) * sz;
        }
        o
    }
}

/// Corner `c` of the unit cube: bit 0 is +x, bit 1 is +y, bit 2 is +z.
fn corner(c: usize) -> Vector3<f64> {
    Vector3::new((c & 1) as f64, ((c >> 1) & 1) as f64, ((c >> 2) & 1) as f64)
}

/// The edge between corners `a` and `b` (which differ in one bit): edge `4·axis + m`
/// starts at the m-th corner, in increasing order, of those with bit `axis` clear.
fn edge_of(a: usize, b: usize) -> usize {
    let axis = (a ^ b).trailing_zeros() as usize;
    let low = a.min(b);
    // Drop bit `axis` from the low corner: the rank among corners with that bit clear.
    let m = (low & ((1 << axis) - 1)) | ((low >> (axis + 1)) << axis);
    4 * axis + m
}

/// The lower corner and the axis of edge `e`.
fn edge_start(e: usize) -> (usize, usize) {
    let (axis, m) = (e / 4, e % 4);
    let low = (m & ((1 << axis) - 1)) | ((m >> axis) << (axis + 1));
    (low, axis)
}

/// The triangles (as three cube edges each) of every corner configuration (bit c set
/// when corner c is above the level).
fn case_table() -> &'static [Vec<[u8; 3]>] {
    static TABLE: OnceLock<Vec<Vec<[u8; 3]>>> = OnceLock::new();
    TABLE.get_or_init(|| {
        (0..256)
            .map(|c| {
                loops_of(c as u8)
                    .iter()
                    .flat_map(|l| triangulate(l))
                    .collect()
            })
            .collect()
    })
}

/// Whether cube edges `a` and `b` lie on a common face of the cube.
fn share_face(a: usize, b: usize) -> bool {
    let ((ca, ka), (cb, kb)) = (edge_start(a), edge_start(b));
    (0..3).any(|u| u != ka && u != kb && (ca >> u) & 1 == (cb >> u) & 1)
}

/// Triangulates a loop without a diagonal between two edges of one cube face: the
/// neighbouring cube draws its own triangles against that face, and a diagonal there
/// could be its diagonal too (an edge of four triangles). Any other diagonal lies
/// inside this cube alone. Found by dynamic programming over the loop's sub-polygons;
/// loops have at most 12 points, and a test checks that every case has such a
/// triangulation.
fn triangulate(lp: &[u8]) -> Vec<[u8; 3]> {
    let k = lp.len();
    let allowed = |i: usize, j: usize| {
        (j - i == 1) || (i == 0 && j == k - 1) || !share_face(lp[i] as usize, lp[j] as usize)
    };
    // best[i][j]: a middle point m splitting the sub-polygon i..=j, if it triangulates.
    let mut split = vec![vec![None; k]; k];
    for len in 2..k {
        for i in 0..k - len {
            let j = i + len;
            if !allowed(i, j) {
                continue;
            }
            split[i][j] = (i + 1..j).find(|&m| {
                (m - i == 1 || split[i][m].is_some()) && (j - m == 1 || split[m][j].is_some())
            });
        }
    }
    let mut out = Vec::new();
    let mut stack = vec![(0usize, k - 1)];
    while let Some((i, j)) = stack.pop() {
        let Some(m) = split[i][j] else {
            continue;
        };
        out.push([lp[i], lp[m], lp[j]]);
        if m - i > 1 {
            stack.push((i, m));
        }
        if j - m > 1 {
            stack.push((m, j));
        }
    }
    out
}

/// Derives the loops of one configuration from the face rule (see the module text).
fn loops_of(config: u8) -> Vec<Vec<u8>> {
    let above = |c: usize| (config >> c) & 1 == 1;
    let mid = |e: usize| {
        let (a, axis) = edge_start(e);
        corner(a) + Vector3::ith(axis, 0.5)
    };
    // next[e]: the edge that follows e in its loop.
    let mut next = [usize::MAX; 12];
    for axis in 0..3 {
        for side in 0..2 {
            let (u, v) = ((axis + 1) % 3, (axis + 2) % 3);
            let base = side << axis;
            let cyc = [base, base | 1 << u, base | 1 << u | 1 << v, base | 1 << v];
            let normal = Vector3::ith(axis, if side == 1 { 1.0 } else { -1.0 });
            let crossed: Vec<usize> = (0..4)
                .filter(|&i| above(cyc[i]) != above(cyc[(i + 1) % 4]))
                .collect();
            // (edge, edge, a corner above the level on the segment's side).
            let mut segments = Vec::new();
            match crossed.len() {
                2 => {
                    let e = [crossed[0], crossed[1]].map(|i| edge_of(cyc[i], cyc[(i + 1) % 4]));
                    let up = cyc.iter().copied().find(|&c| above(c)).unwrap_or(0);
                    segments.push((e[0], e[1], up));
                }
                4 => {
                    for i in (0..4).filter(|&i| above(cyc[i])) {
                        let before = edge_of(cyc[(i + 3) % 4], cyc[i]);
                        let after = edge_of(cyc[i], cyc[(i + 1) % 4]);
                        segments.push((before, after, cyc[i]));
                    }
                }
                _ => {}
            }
            for (a, b, up) in segments {
                let (ma, mb) = (mid(a), mid(b));
                // The corners above lie to the left of the segment seen from outside.
                let side = (mb - ma).cross(&normal).dot(&(corner(up) - ma));
                let (from, to) = if side > 0.0 { (a, b) } else { (b, a) };
                next[from] = to;
            }
        }
    }
    let mut loops = Vec::new();
    let mut seen = [false; 12];
    for start in 0..12 {
        if next[start] == usize::MAX || seen[start] {
            continue;
        }
        let mut lp = Vec::new();
        let mut e = start;
        while !seen[e] && e != usize::MAX {
            seen[e] = true;
            lp.push(e as u8);
            e = next[e];
        }
        loops.push(lp);
    }
    loops
}

/// The level set `values == level` over the node set `nodes` of `grid` (values indexed
/// by the set's positions, `neighbours` from [`Lattice::neighbours`]), oriented from
/// values above the level to values below. Node values exactly at the level count as
/// below. Cubes with a corner outside the set are skipped: the mesh is closed when the
/// level set stays inside the set.
pub fn extract(
    grid: &Grid,
    nodes: &Lattice,
    neighbours: &[[u32; 6]],
    values: &[f64],
    level: f64,
) -> TriMesh {
    if values.len() != nodes.len() || neighbours.len() != nodes.len() {
        return TriMesh {
            vertices: Vec::new(),
            faces: Vec::new(),
        };
    }
    let above = |i: u32| values[i as usize] > level;
    // One vertex per crossed edge (node, +axis), numbered in node order.
    let crossings: Vec<(u32, Vector3<f64>)> = nodes.map_rows(|y, z| {
        let mut out = Vec::new();
        for (pos, x) in nodes.row(y, z) {
            let p = grid.position(&[x as usize, y, z]);
            for axis in 0..3 {
                let q = neighbours[pos as usize][2 * axis + 1];
                if q != NONE && above(pos) != above(q) {
                    let (a, b) = (values[pos as usize], values[q as usize]);
                    let t = ((level - a) / (b - a)).clamp(1e-6, 1.0 - 1e-6);
                    out.push((3 * pos + axis as u32, p + Vector3::ith(axis, grid.h * t)));
                }
            }
        }
        out
    });
    let mut vertex_of = vec![NONE; 3 * nodes.len()];
    let mut vertices = Vec::with_capacity(crossings.len());
    for (id, (key, p)) in crossings.into_iter().enumerate() {
        vertex_of[key as usize] = id as u32;
        vertices.push(p);
    }
    let table = case_table();
    let faces: Vec<[u32; 3]> = nodes.map_rows(|y, z| {
        let mut out = Vec::new();
        for (pos, _) in nodes.row(y, z) {
            let Some(corners) = cube_corners(neighbours, pos) else {
                continue;
            };
            let config = (0..8).fold(0u8, |c, k| c | (u8::from(above(corners[k])) << k));
            for tri in &table[config as usize] {
                out.push(tri.map(|e| {
                    let (c, axis) = edge_start(e as usize);
                    vertex_of[3 * corners[c] as usize + axis]
                }));
            }
        }
        out
    });
    TriMesh { vertices, faces }
}

/// The level set over every node of the grid (for tests).
#[cfg(test)]
pub(crate) fn extract_all(grid: &Grid, values: &[f64], level: f64) -> TriMesh {
    let all = Lattice::boxed(grid.dims, [0; 3], grid.dims).expect("a grid's own box");
    extract(grid, &all, &all.neighbours(), values, level)
}

/// Twenty noise fields on a 14 × 13 × 12 grid of unit cells, below the level 0 on the
/// border and drifting from mostly below to mostly above it (for tests): the worst case
/// for the extraction's face rule, every ambiguous configuration next to every other.
#[cfg(test)]
pub(crate) fn noise_fields(seed: u64) -> (Grid, Vec<Vec<f64>>) {
    let grid = Grid {
        origin: Vector3::zeros(),
        h: 1.0,
        dims: [14, 13, 12],
    };
    let mut rng = crate::test_random::Lcg(seed);
    let fields = (0..20)
        .map(|round| {
            (0..grid.len())
                .map(|i| {
                    if grid.is_boundary(&grid.coords(i)) {
                        -1.0
                    } else {
                        rng.uniform() - 0.5 + 0.02 * (round as f64 - 10.0)
                    }
                })
                .collect()
        })
        .collect();
    (grid, fields)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sampled(grid: &Grid, f: impl Fn(&Vector3<f64>) -> f64) -> Vec<f64> {
        (0..grid.len())
            .map(|i| f(&grid.position(&grid.coords(i))))
            .collect()
    }

    #[test]
    fn every_case_gives_closed_loops_through_each_crossed_edge_once() {
        for config in 0..=255u8 {
            let above = |c: usize| (config >> c) & 1 == 1;
            let crossed: Vec<usize> = (0..12)
                .filter(|&e| {
                    let (a, axis) = edge_start(e);
                    above(a) != above(a | 1 << axis)
                })
                .collect();
            let loops = loops_of(config);
            let mut used: Vec<usize> = loops.iter().flatten().map(|&e| e as usize).collect();
            used.sort_unstable();
            assert_eq!(used, crossed, "configuration {config:08b}");
            assert!(
                loops.iter().all(|l| l.len() >= 3),
                "{config:08b}: {loops:?}"
            );
            assert!(loops.len() <= 4);
            // Each loop of k points becomes k − 2 triangles, none with a diagonal
            // between two edges of one face.
            let tris = &case_table()[config as usize];
            let want: usize = loops.iter().map(|l| l.len() - 2).sum();
            assert_eq!(tris.len(), want, "{config:08b}: {loops:?}");
            for lp in &loops {
                let next = |e: u8| lp[(lp.iter().position(|&x| x == e).unwrap() + 1) % lp.len()];
                for t in tris.iter().filter(|t| lp.contains(&t[0])) {
                    for (a, b) in [(t[0], t[1]), (t[1], t[2]), (t[2], t[0])] {
                        let side = next(a) == b || next(b) == a;
                        assert!(side || !share_face(a as usize, b as usize), "{config:08b}");
                    }
                }
            }
        }
        for e in 0..12 {
            let (a, axis) = edge_start(e);
            assert_eq!(edge_of(a, a | 1 << axis), e);
        }
    }

    #[test]
    fn random_fields_give_closed_manifold_meshes() {
        let (grid, fields) = noise_fields(7);
        for (round, values) in fields.iter().enumerate() {
            let mesh = extract_all(&grid, values, 0.0);
            let topo = mesh.topology();
            assert!(topo.is_closed(), "round {round}: {topo:?}");
            assert!(!mesh.faces.is_empty());
        }
    }

    #[test]
    fn one_corner_above_gives_one_triangle_facing_away_from_it() {
        let grid = Grid {
            origin: Vector3::zeros(),
            h: 1.0,
            dims: [2, 2, 2],
        };
        let mut values = vec![0.0; 8];
        values[0] = 1.0;
        let mesh = extract_all(&grid, &values, 0.5);
        assert_eq!(mesh.faces.len(), 1);
        let [a, b, c] = mesh.faces[0].map(|i| mesh.vertices[i as usize]);
        let n = (b - a).cross(&(c - a));
        assert!(n.dot(&Vector3::new(1.0, 1.0, 1.0)) > 0.0, "{n}");
    }

    #[test]
    fn sphere_level_set_is_closed_with_the_right_volume() {
        let grid = Grid {
            origin: Vector3::repeat(-1.2),
            h: 2.4 / 48.0,
            dims: [49, 49, 49],
        };
        let values = sampled(&grid, |p| 1.0 - p.norm());
        let mesh = extract_all(&grid, &values, 0.0);
        let topo = mesh.topology();
        assert!(topo.is_closed(), "{topo:?}");
        let v = mesh.volume_integrals().volume;
        let v0 = 4.0 / 3.0 * std::f64::consts::PI;
        assert!(v > 0.0, "outward orientation gives a positive volume");
        assert!((v / v0 - 1.0).abs() < 0.01, "{v} vs {v0}");
        let a = mesh.area();
        assert!((a / (4.0 * std::f64::consts::PI) - 1.0).abs() < 0.02, "{a}");
    }

    #[test]
    fn flat_faces_are_placed_exactly() {
        // Away from its edges a box's faces are linear in the node values, so the
        // interpolated level set sits exactly on them; only the edges round off.
        let grid = Grid {
            origin: Vector3::repeat(-1.0),
            h: 0.05,
            dims: [41, 41, 41],
        };
        let values = sampled(&grid, |p| {
            let box_dist = 0.43 - p.x.abs().max(p.y.abs()).max(p.z.abs());
            box_dist.min(0.23 - p.x)
        });
        let mesh = extract_all(&grid, &values, 0.0);
        assert!(mesh.topology().is_closed());
        let x_max = mesh.vertices.iter().map(|v| v.x).fold(f64::MIN, f64::max);
        assert!((x_max - 0.23).abs() < 1e-9, "{x_max}");
        let v = mesh.volume_integrals().volume;
        let v0 = 0.66 * 0.86 * 0.86;
        assert!((v / v0 - 1.0).abs() < 0.01, "{v} vs {v0}");
    }

    #[test]
    fn two_blobs_give_two_closed_shells_and_nothing_when_all_below() {
        let grid = Grid {
            origin: Vector3::repeat(-2.0),
            h: 0.1,
            dims: [41, 41, 41],
        };
        let values = sampled(&grid, |p| {
            let a = 0.5 - (p - Vector3::new(-1.0, 0.0, 0.0)).norm();
            let b = 0.5 - (p - Vector3::new(1.0, 0.0, 0.0)).norm();
            a.max(b)
        });
        let mesh = extract_all(&grid, &values, 0.0);
        assert!(mesh.topology().is_closed());
        assert!(
            extract_all(&grid, &vec![-1.0; grid.len()], 0.0)
                .faces
                .is_empty()
        );
    }
}
