//! Collapsing the needlessly short edges of a closed surface. Marching cubes puts a
//! vertex on every crossed grid edge; where the level set passes near a grid node, the
//! crossings of the edges around that node lie close together and make slivers, faces of
//! almost no area. Collapsing such an edge into its midpoint removes its two faces and
//! moves the surface by at most half the edge.
//!
//! A collapse is made only where it keeps the surface a closed, consistently oriented
//! 2-manifold: the edge's two end vertices must share exactly the two vertices opposite
//! it (the link condition of Dey, Edelsbrunner, Guha and Nekhayev, which keeps a
//! 2-manifold a 2-manifold), and no face around it may turn over or vanish. Edges are
//! taken shortest first (ties by vertex index), one after the other, so the result does
//! not depend on threads.

use nalgebra::Vector3;

use super::TriMesh;

/// The mesh with its edges shorter than `min_length` collapsed where a collapse keeps
/// it closed and edge-manifold without turning a face over, and how many were. The mesh
/// must be closed and consistently oriented (marching cubes' output is); faces of other
/// meshes are left as they are around edges that are not shared by exactly two faces.
pub fn collapse_short_edges(mesh: &TriMesh, min_length: f64) -> (TriMesh, usize) {
    let n = mesh.vertices.len();
    if mesh.faces.iter().flatten().any(|&i| i as usize >= n)
        || min_length.is_nan()
        || min_length <= 0.0
    {
        return (mesh.clone(), 0);
    }
    let mut candidates: Vec<(f64, u32, u32)> = Vec::new();
    for f in &mesh.faces {
        for k in 0..3 {
            // Each edge of a consistently oriented surface runs a → b with a < b in
            // exactly one of its faces.
            let (a, b) = (f[k], f[(k + 1) % 3]);
            if a < b {
                let len = (mesh.vertices[a as usize] - mesh.vertices[b as usize]).norm();
                if len < min_length {
                    candidates.push((len, a, b));
                }
            }
        }
    }
    if candidates.is_empty() {
        return (mesh.clone(), 0);
    }
    candidates.sort_by(|x, y| x.0.total_cmp(&y.0).then((x.1, x.2).cmp(&(y.1, y.2))));
    let mut faces = mesh.faces.clone();
    let mut alive = vec![true; faces.len()];
    let mut pos = mesh.vertices.clone();
    let mut gone = vec![false; n];
    let mut around: Vec<Vec<u32>> = vec![Vec::new(); n];
    for (f, face) in faces.iter().enumerate() {
        for &v in face {
            around[v as usize].push(f as u32);
        }
    }
    let mut collapsed = 0;
    for (_, a, b) in candidates {
        let (a, b) = (a as usize, b as usize);
        if gone[a] || gone[b] || (pos[a] - pos[b]).norm() >= min_length {
            continue;
        }
        let live = |v: usize| -> Vec<u32> {
            around[v]
                .iter()
                .copied()
                .filter(|&f| alive[f as usize])
                .collect()
        };
        let (fa, fb) = (live(a), live(b));
        let shared: Vec<u32> = fa.iter().copied().filter(|f| fb.contains(f)).collect();
        if shared.len() != 2 {
            continue;
        }
        let opposite = |f: u32| {
            faces[f as usize]
                .iter()
                .map(|&v| v as usize)
                .find(|&v| v != a && v != b)
        };
        let (Some(c), Some(d)) = (opposite(shared[0]), opposite(shared[1])) else {
            continue;
        };
        if c == d || !link_condition(&faces, &fa, &fb, a, b, c, d) {
            continue;
        }
        let mid = (pos[a] + pos[b]) / 2.0;
        let moved = |f: u32| -> [Vector3<f64>; 3] {
            faces[f as usize].map(|v| {
                let v = v as usize;
                if v == a || v == b { mid } else { pos[v] }
            })
        };
        let keeps_facing = fa
            .iter()
            .chain(&fb)
            .filter(|f| !shared.contains(f))
            .all(|&f| {
                let before = normal(faces[f as usize].map(|v| pos[v as usize]));
                let after = normal(moved(f));
                // Turned over, or squeezed to nothing, relative to its own size.
                after.dot(&before) > 0.0 && after.norm() > 1e-12 * before.norm()
            });
        if !keeps_facing {
            continue;
        }
        for &f in &shared {
            alive[f as usize] = false;
        }
        for &f in &fb {
            if alive[f as usize] {
                for v in faces[f as usize].iter_mut() {
                    if *v as usize == b {
                        *v = a as u32;
                    }
                }
                around[a].push(f);
            }
        }
        around[b].clear();
        around[a].retain(|&f| alive[f as usize]);
        pos[a] = mid;
        gone[b] = true;
        collapsed += 1;
    }
    // Renumber the vertices that are left, in their old order.
    let mut index = vec![u32::MAX; n];
    let mut vertices = Vec::with_capacity(n - collapsed);
    for (v, p) in pos.iter().enumerate() {
        if !gone[v] {
            index[v] = vertices.len() as u32;
            vertices.push(*p);
        }
    }
    let faces = faces
        .iter()
        .zip(&alive)
        .filter(|(_, a)| **a)
        .map(|(f, _)| f.map(|v| index[v as usize]))
        .collect();
    (TriMesh { vertices, faces }, collapsed)
}

/// Twice the area vector of a triangle.
fn normal([p, q, r]: [Vector3<f64>; 3]) -> Vector3<f64> {
    (q - p).cross(&(r - p))
}

/// Whether the vertices next to both `a` and `b` (over their faces `fa`, `fb`) are
/// exactly the two opposite the edge, `c` and `d`, and the two ends do not both have
/// only three neighbours (a collapse would leave two faces back to back).
fn link_condition(
    faces: &[[u32; 3]],
    fa: &[u32],
    fb: &[u32],
    a: usize,
    b: usize,
    c: usize,
    d: usize,
) -> bool {
    let ring = |fs: &[u32], centre: usize| -> Vec<usize> {
        let mut r: Vec<usize> = fs
            .iter()
            .flat_map(|&f| faces[f as usize])
            .map(|v| v as usize)
            .filter(|&v| v != centre)
            .collect();
        r.sort_unstable();
        r.dedup();
        r
    };
    let (ra, rb) = (ring(fa, a), ring(fb, b));
    if ra.len() <= 3 || rb.len() <= 3 {
        return false;
    }
    let mut common: Vec<usize> = ra.into_iter().filter(|v| rb.contains(v)).collect();
    common.retain(|&v| v != a && v != b);
    let mut want = vec![c, d];
    want.sort_unstable();
    common == want
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::isosurface::{Grid, extract_all, noise_fields};

    fn euler(m: &TriMesh) -> i64 {
        // A closed surface has 3F/2 edges.
        m.vertices.len() as i64 - (3 * m.faces.len() / 2) as i64 + m.faces.len() as i64
    }

    #[test]
    fn a_sphere_loses_its_slivers_and_keeps_its_shape() {
        let grid = Grid {
            origin: Vector3::repeat(-1.2),
            h: 2.4 / 48.0,
            dims: [49, 49, 49],
        };
        let values: Vec<f64> = (0..grid.len())
            .map(|i| 1.0 - grid.position(&grid.coords(i)).norm())
            .collect();
        let mesh = extract_all(&grid, &values, 0.0);
        let (out, collapsed) = collapse_short_edges(&mesh, 0.05 * grid.h);
        assert!(collapsed > 20, "{collapsed} edges collapsed");
        assert_eq!(out.faces.len(), mesh.faces.len() - 2 * collapsed);
        assert_eq!(out.vertices.len(), mesh.vertices.len() - collapsed);
        let topo = out.topology();
        assert!(topo.is_closed(), "{topo:?}");
        assert_eq!(euler(&out), 2);
        let (a0, a1) = (mesh.area(), out.area());
        let (v0, v1) = (
            mesh.volume_integrals().volume,
            out.volume_integrals().volume,
        );
        assert!((a1 / a0 - 1.0).abs() < 1e-4, "area {a0} → {a1}");
        assert!((v1 / v0 - 1.0).abs() < 1e-4, "volume {v0} → {v1}");
        // Most edges under the length are gone (some are kept where a collapse would
        // turn a face over or pinch the surface).
        let short = |m: &TriMesh| {
            m.faces
                .iter()
                .flat_map(|f| (0..3).map(move |k| (f[k], f[(k + 1) % 3])))
                .filter(|(p, q)| {
                    (m.vertices[*p as usize] - m.vertices[*q as usize]).norm() < 0.05 * grid.h
                })
                .count()
                / 2
        };
        let (before, after) = (short(&mesh), short(&out));
        eprintln!("{before} edges under 0.05 h, {after} left, {collapsed} collapsed");
        assert!(after * 4 < before, "{before} → {after}");
        // The same result again (no dependence on anything but the mesh).
        let (again, n) = collapse_short_edges(&mesh, 0.05 * grid.h);
        assert_eq!((again.faces, n), (out.faces.clone(), collapsed));
    }

    #[test]
    fn noise_level_sets_stay_closed_manifolds_under_heavy_collapse() {
        // A length of half a cell tries a collapse at most edges.
        let (grid, fields) = noise_fields(11);
        for (round, values) in fields.iter().enumerate() {
            let mesh = extract_all(&grid, values, 0.0);
            let chi = euler(&mesh);
            let (out, collapsed) = collapse_short_edges(&mesh, 0.5);
            let topo = out.topology();
            assert!(topo.is_closed(), "round {round}: {topo:?}");
            assert!(collapsed > 0, "round {round}");
            // The link condition keeps the topology: the same Euler characteristic.
            assert_eq!(euler(&out), chi, "round {round}");
        }
    }

    #[test]
    fn a_tetrahedron_is_left_alone() {
        let mesh = TriMesh {
            vertices: vec![
                Vector3::new(0.0, 0.0, 0.0),
                Vector3::new(1e-3, 0.0, 0.0),
                Vector3::new(0.0, 1.0, 0.0),
                Vector3::new(0.0, 0.0, 1.0),
            ],
            faces: vec![[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]],
        };
        let (out, collapsed) = collapse_short_edges(&mesh, 0.01);
        assert_eq!(collapsed, 0);
        assert_eq!(out.faces, mesh.faces);
        // Bad indices and a length of zero change nothing either.
        let bad = TriMesh {
            vertices: mesh.vertices.clone(),
            faces: vec![[0, 1, 9]],
        };
        assert_eq!(collapse_short_edges(&bad, 0.01).1, 0);
        assert_eq!(collapse_short_edges(&mesh, 0.0).1, 0);
    }
}
