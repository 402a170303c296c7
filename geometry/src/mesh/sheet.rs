//! Open sheets (a flat particle such as a plastic foil, reconstructed by
//! [`ball_pivot`](super::pivot::ball_pivot)) and their conversion to closed solids:
//! [`repair_sheet`] makes a reconstruction a single clean manifold sheet, [`thicken`]
//! turns the sheet into a closed solid of a given thickness, whose volume and mass
//! properties [`TriMesh::volume_integrals`] then gives.

use std::collections::{HashMap, HashSet};

use nalgebra::Vector3;

use crate::mesh::TriMesh;

/// Cleans a reconstructed sheet: drops faces with invalid or repeated indices, drops
/// faces that would make an edge non-manifold or inconsistently oriented (first come,
/// first kept), splits pinched vertices into one vertex per fan, keeps the largest
/// edge-connected component (by face count), fills every hole (a boundary loop other
/// than the longest one, the outer rim) of at most `max_hole_edges` edges by ear
/// clipping in the surrounding orientation, and drops unreferenced vertices.
///
/// The result is a consistently oriented manifold (possibly empty); holes that ear
/// clipping cannot fill without making a non-manifold edge are left open.
pub fn repair_sheet(mesh: &TriMesh, max_hole_edges: usize) -> TriMesh {
    let faces = valid_faces(mesh);
    let faces = manifold_faces(&faces);
    let mut vertices = mesh.vertices.clone();
    let faces = split_pinched_vertices(&mut vertices, &faces);
    let faces = largest_component(&faces);
    let faces = fill_holes(&vertices, faces, max_hole_edges);
    compact(&vertices, &faces)
}

/// Turns an open, manifold, consistently oriented sheet into a closed solid of
/// thickness `thickness`: a front copy offset by +thickness/2 and a reversed back copy
/// offset by −thickness/2 along the area-weighted vertex normals, joined along every
/// boundary loop by a strip of quads (two triangles each). The faces of the solid point
/// outward, so its volume is positive and ≈ area × thickness for offsets small against
/// the curvature radii.
///
/// Errors if the thickness is not positive and finite, a face has an invalid or
/// repeated index, an edge is used twice in the same direction (non-manifold or
/// inconsistently oriented), a boundary vertex is pinched, a vertex normal vanishes,
/// the sheet has no boundary (already closed, or empty) or more than `u32::MAX / 2`
/// vertices.
pub fn thicken(sheet: &TriMesh, thickness: f64) -> Result<TriMesh, String> {
    if !(thickness.is_finite() && thickness > 0.0) {
        return Err(format!(
            "thicken: thickness must be positive, got {thickness}"
        ));
    }
    if valid_faces(sheet).len() != sheet.faces.len() {
        return Err("thicken: a face has an invalid or repeated vertex index".into());
    }
    let sheet = compact(&sheet.vertices, &sheet.faces);
    let rim = open_rim(&sheet.faces)?;
    let normals = vertex_normals(&sheet)?;
    // The solid has two vertices per sheet vertex, indexed by u32.
    let n = u32::try_from(sheet.vertices.len())
        .ok()
        .filter(|&n| n <= u32::MAX / 2)
        .ok_or("thicken: too many vertices")?;
    let half = 0.5 * thickness;
    let front = sheet
        .vertices
        .iter()
        .zip(&normals)
        .map(|(v, m)| v + m * half);
    let back = sheet
        .vertices
        .iter()
        .zip(&normals)
        .map(|(v, m)| v - m * half);
    let mut faces = sheet.faces.clone();
    // The back copy is reversed so that its normals point away from the front copy.
    faces.extend(sheet.faces.iter().map(|f| [f[0] + n, f[2] + n, f[1] + n]));
    // Boundary half-edge a → b runs a → b on the front and b' → a' on the back; the
    // quad a, b, b', a' runs b → a and a' → b', gluing both.
    for &(a, b) in &rim {
        faces.push([b, a, a + n]);
        faces.push([b, a + n, b + n]);
    }
    Ok(TriMesh {
        vertices: front.chain(back).collect(),
        faces,
    })
}

/// The boundary loops of `mesh`: chains of edges used by exactly one face, each given
/// as its vertices in the direction the edges run in their faces (for a consistently
/// oriented sheet: the sheet on the left, seen from the side its normals point to).
/// Loops come in the order of their first edge in `mesh.faces`.
pub fn boundary_loops(mesh: &TriMesh) -> Vec<Vec<u32>> {
    loops_of(&valid_faces(mesh))
}

// ---- repair steps ----

/// The faces whose indices are in range and pairwise distinct.
fn valid_faces(mesh: &TriMesh) -> Vec<[u32; 3]> {
    let n = mesh.vertices.len();
    mesh.faces
        .iter()
        .filter(|f| {
            f.iter().all(|&i| (i as usize) < n) && f[0] != f[1] && f[1] != f[2] && f[0] != f[2]
        })
        .copied()
        .collect()
}

/// The three half-edges of a face.
fn half_edges(f: &[u32; 3]) -> [(u32, u32); 3] {
    [(f[0], f[1]), (f[1], f[2]), (f[2], f[0])]
}

/// Keeps faces, first come first kept, as long as every half-edge is used once: then
/// no edge has more than two faces, and two faces on one edge run it oppositely.
fn manifold_faces(faces: &[[u32; 3]]) -> Vec<[u32; 3]> {
    let mut used = HashSet::new();
    let mut kept = Vec::with_capacity(faces.len());
    for f in faces {
        let hs = half_edges(f);
        if hs.iter().all(|h| !used.contains(h)) {
            used.extend(hs);
            kept.push(*f);
        }
    }
    kept
}

/// Face index of every half-edge (each used once, see [`manifold_faces`]).
fn half_edge_faces(faces: &[[u32; 3]]) -> HashMap<(u32, u32), usize> {
    let mut map = HashMap::with_capacity(3 * faces.len());
    for (f, face) in faces.iter().enumerate() {
        for h in half_edges(face) {
            map.insert(h, f);
        }
    }
    map
}

/// Gives every fan of faces around a vertex its own vertex (copied position), so that
/// two sheets touching in one point become separate; the first fan keeps the index.
fn split_pinched_vertices(vertices: &mut Vec<Vector3<f64>>, faces: &[[u32; 3]]) -> Vec<[u32; 3]> {
    let twin = half_edge_faces(faces);
    // Corner 3f + k is vertex faces[f][k]; corners of one fan are joined across edges.
    let mut fans = UnionFind::new(3 * faces.len());
    for (f, face) in faces.iter().enumerate() {
        for k in 0..3 {
            let (a, b) = (face[k], face[(k + 1) % 3]);
            if let Some(&g) = twin.get(&(b, a)) {
                for v in [a, b] {
                    if let (Some(x), Some(y)) = (corner(faces, f, v), corner(faces, g, v)) {
                        fans.union(x, y);
                    }
                }
            }
        }
    }
    let mut fan_vertex: Vec<Option<u32>> = vec![None; 3 * faces.len()];
    let mut claimed = vec![false; vertices.len()];
    let mut out = faces.to_vec();
    for (c, slot) in out.iter_mut().flatten().enumerate() {
        let root = fans.find(c);
        let v = *slot as usize;
        *slot = match fan_vertex[root] {
            Some(id) => id,
            None => {
                let id = if claimed[v] {
                    vertices.push(vertices[v]);
                    vertices.len() as u32 - 1
                } else {
                    claimed[v] = true;
                    v as u32
                };
                fan_vertex[root] = Some(id);
                id
            }
        };
    }
    out
}

/// Corner id (3f + k) of vertex `v` in face `f`.
fn corner(faces: &[[u32; 3]], f: usize, v: u32) -> Option<usize> {
    faces[f].iter().position(|&x| x == v).map(|k| 3 * f + k)
}

/// The faces of the largest edge-connected component (most faces; on a tie the one
/// that comes first).
fn largest_component(faces: &[[u32; 3]]) -> Vec<[u32; 3]> {
    let twin = half_edge_faces(faces);
    let mut parts = UnionFind::new(faces.len());
    for (f, face) in faces.iter().enumerate() {
        for (a, b) in half_edges(face) {
            if let Some(&g) = twin.get(&(b, a)) {
                parts.union(f, g);
            }
        }
    }
    let roots: Vec<usize> = (0..faces.len()).map(|f| parts.find(f)).collect();
    let mut size = vec![0usize; faces.len()];
    roots.iter().for_each(|&r| size[r] += 1);
    let Some(&best) = roots
        .iter()
        .max_by(|&&a, &&b| size[a].cmp(&size[b]).then(b.cmp(&a)))
    else {
        return Vec::new();
    };
    faces
        .iter()
        .zip(&roots)
        .filter(|(_, r)| **r == best)
        .map(|(f, _)| *f)
        .collect()
}

/// Fills the boundary loops other than the longest (by length) with at most
/// `max_edges` edges.
fn fill_holes(
    vertices: &[Vector3<f64>],
    mut faces: Vec<[u32; 3]>,
    max_edges: usize,
) -> Vec<[u32; 3]> {
    let loops = loops_of(&faces);
    let length = |lp: &[u32]| -> f64 {
        (0..lp.len())
            .map(|k| (vertices[lp[k] as usize] - vertices[lp[(k + 1) % lp.len()] as usize]).norm())
            .sum()
    };
    let lengths: Vec<f64> = loops.iter().map(|lp| length(lp)).collect();
    let rim = (0..loops.len()).max_by(|&a, &b| lengths[a].total_cmp(&lengths[b]).then(b.cmp(&a)));
    let mut edges: HashSet<(u32, u32)> = faces
        .iter()
        .flat_map(|f| half_edges(f).map(|(a, b)| undirected(a, b)))
        .collect();
    for (k, lp) in loops.iter().enumerate() {
        if Some(k) == rim || lp.len() < 3 || lp.len() > max_edges {
            continue;
        }
        if let Some(tris) = ear_clip(vertices, lp, &edges) {
            for t in tris {
                edges.extend(half_edges(&t).map(|(a, b)| undirected(a, b)));
                faces.push(t);
            }
        }
    }
    faces
}

fn undirected(a: u32, b: u32) -> (u32, u32) {
    (a.min(b), a.max(b))
}

/// Boundary half-edges (edges used by exactly one face, as they run in it), in face
/// order.
fn boundary_half_edges(faces: &[[u32; 3]]) -> Vec<(u32, u32)> {
    let mut uses: HashMap<(u32, u32), u32> = HashMap::new();
    for f in faces {
        for (a, b) in half_edges(f) {
            *uses.entry(undirected(a, b)).or_insert(0) += 1;
        }
    }
    faces
        .iter()
        .flat_map(half_edges)
        .filter(|&(a, b)| uses.get(&undirected(a, b)) == Some(&1))
        .collect()
}

/// Chains boundary half-edges into loops (see [`boundary_loops`]). At a pinched vertex
/// a loop closes as soon as it returns to its first vertex.
fn loops_of(faces: &[[u32; 3]]) -> Vec<Vec<u32>> {
    let bnd = boundary_half_edges(faces);
    let mut leaving: HashMap<u32, Vec<usize>> = HashMap::new();
    for (k, &(a, _)) in bnd.iter().enumerate() {
        leaving.entry(a).or_default().push(k);
    }
    let mut used = vec![false; bnd.len()];
    let mut loops = Vec::new();
    for start in 0..bnd.len() {
        if used[start] {
            continue;
        }
        let mut lp = Vec::new();
        let mut cur = start;
        loop {
            used[cur] = true;
            lp.push(bnd[cur].0);
            let next = bnd[cur].1;
            if next == bnd[start].0 {
                break;
            }
            match leaving
                .get(&next)
                .and_then(|ks| ks.iter().copied().find(|&k| !used[k]))
            {
                Some(k) => cur = k,
                None => break, // an open chain (inconsistent orientation)
            }
        }
        loops.push(lp);
    }
    loops
}

/// Triangles closing hole `lp` (vertices in boundary order) by ear clipping, oriented
/// like the surrounding faces. Each step clips the sharpest good ear (convex seen
/// along the fill normal, no other loop vertex inside); where none is left (a folded
/// loop) the sharpest ear at all. None if every ear would add an edge the mesh has.
fn ear_clip(
    vertices: &[Vector3<f64>],
    lp: &[u32],
    edges: &HashSet<(u32, u32)>,
) -> Option<Vec<[u32; 3]>> {
    let hole = Hole::new(vertices, lp);
    let mut poly = lp.to_vec();
    let mut tris = Vec::with_capacity(lp.len().saturating_sub(2));
    let mut diagonals: HashSet<(u32, u32)> = HashSet::new();
    while poly.len() > 3 {
        let k = (0..poly.len())
            .filter(|&k| {
                let (prev, _, next) = corners(&poly, k);
                let d = undirected(prev, next);
                !edges.contains(&d) && !diagonals.contains(&d)
            })
            .map(|k| (hole.ear_rank(&poly, k), k))
            .min_by(|a, b| {
                a.0.0
                    .cmp(&b.0.0)
                    .then(a.0.1.total_cmp(&b.0.1))
                    .then(a.1.cmp(&b.1))
            })?
            .1;
        let (prev, cur, next) = corners(&poly, k);
        // The loop runs clockwise seen from the sheet normal; the ear is reversed.
        tris.push([next, cur, prev]);
        diagonals.insert(undirected(prev, next));
        poly.remove(k);
    }
    if let [a, b, c] = poly[..] {
        tris.push([c, b, a]);
    }
    Some(tris)
}

/// The corners before, at and after position `k` of a closed polygon.
fn corners(poly: &[u32], k: usize) -> (u32, u32, u32) {
    let n = poly.len();
    (poly[(k + n - 1) % n], poly[k], poly[(k + 1) % n])
}

/// A hole projected onto the plane perpendicular to its fill normal.
struct Hole<'a> {
    vertices: &'a [Vector3<f64>],
    normal: Vector3<f64>,
    e1: Vector3<f64>,
    e2: Vector3<f64>,
}

impl<'a> Hole<'a> {
    /// The fill normal is minus the loop's Newell area vector, since the boundary
    /// runs clockwise around the hole seen from the sheet's normal side (any axis if
    /// the loop encloses no area; the ears are then ranked by angle only).
    fn new(vertices: &'a [Vector3<f64>], lp: &[u32]) -> Hole<'a> {
        let newell: Vector3<f64> = (0..lp.len())
            .map(|k| vertices[lp[k] as usize].cross(&vertices[lp[(k + 1) % lp.len()] as usize]))
            .sum();
        let normal = (-newell).try_normalize(0.0).unwrap_or_else(Vector3::z);
        let helper = if normal.x.abs() < 0.9 {
            Vector3::x()
        } else {
            Vector3::y()
        };
        let e1 = normal.cross(&helper).normalize();
        let e2 = normal.cross(&e1);
        Hole {
            vertices,
            normal,
            e1,
            e2,
        }
    }

    fn flat(&self, v: u32) -> [f64; 2] {
        let p = self.vertices[v as usize];
        [p.dot(&self.e1), p.dot(&self.e2)]
    }

    /// Rank of the ear at corner `k` of `poly`, smaller first: whether it is bad
    /// (reflex seen along the fill normal, or holding another corner), then its
    /// angle at the corner.
    fn ear_rank(&self, poly: &[u32], k: usize) -> (bool, f64) {
        let (prev, cur, next) = corners(poly, k);
        let [a, b, c] = [next, cur, prev].map(|v| self.vertices[v as usize]);
        let angle = (c - b).angle(&(a - b));
        let reflex = (b - a).cross(&(c - a)).dot(&self.normal) <= 0.0;
        let tri = [next, cur, prev].map(|v| self.flat(v));
        let blocked = || {
            poly.iter()
                .filter(|&&v| v != prev && v != cur && v != next)
                .any(|&v| strictly_inside(&tri, self.flat(v)))
        };
        (reflex || blocked(), angle)
    }
}

/// Whether `q` lies strictly inside the counter-clockwise 2-D triangle `t`.
fn strictly_inside(t: &[[f64; 2]; 3], q: [f64; 2]) -> bool {
    (0..3).all(|k| {
        let (p, r) = (t[k], t[(k + 1) % 3]);
        (r[0] - p[0]) * (q[1] - p[1]) - (r[1] - p[1]) * (q[0] - p[0]) > 0.0
    })
}

/// The mesh on the referenced vertices only, renumbered in index order.
fn compact(vertices: &[Vector3<f64>], faces: &[[u32; 3]]) -> TriMesh {
    let mut used = vec![false; vertices.len()];
    faces
        .iter()
        .flatten()
        .for_each(|&v| used[v as usize] = true);
    let mut map = vec![u32::MAX; vertices.len()];
    let mut kept = Vec::new();
    for (v, _) in used.iter().enumerate().filter(|(_, u)| **u) {
        map[v] = kept.len() as u32;
        kept.push(vertices[v]);
    }
    TriMesh {
        vertices: kept,
        faces: faces.iter().map(|f| f.map(|v| map[v as usize])).collect(),
    }
}

// ---- thickening steps ----

/// The boundary half-edges of a sheet that [`thicken`] can close: every half-edge used
/// once, at least one boundary edge, no boundary vertex with two boundary fans.
fn open_rim(faces: &[[u32; 3]]) -> Result<Vec<(u32, u32)>, String> {
    let mut used = HashSet::with_capacity(3 * faces.len());
    for (a, b) in faces.iter().flat_map(half_edges) {
        if !used.insert((a, b)) {
            return Err(format!(
                "thicken: edge {a}–{b} runs twice in one direction (non-manifold or flipped face)"
            ));
        }
    }
    let rim: Vec<(u32, u32)> = faces
        .iter()
        .flat_map(half_edges)
        .filter(|&(a, b)| !used.contains(&(b, a)))
        .collect();
    if rim.is_empty() {
        return Err("thicken: the sheet has no boundary (closed or empty)".into());
    }
    let mut leaving = HashSet::with_capacity(rim.len());
    if let Some(&(a, _)) = rim.iter().find(|&&(a, _)| !leaving.insert(a)) {
        return Err(format!(
            "thicken: boundary vertex {a} is pinched (non-manifold)"
        ));
    }
    Ok(rim)
}

/// Unit area-weighted vertex normals (sum of the faces' (b − a) × (c − a)).
fn vertex_normals(mesh: &TriMesh) -> Result<Vec<Vector3<f64>>, String> {
    let mut sums = vec![Vector3::zeros(); mesh.vertices.len()];
    for (f, w) in mesh.faces.iter().zip(mesh.area_vectors()) {
        f.iter().for_each(|&v| sums[v as usize] += w);
    }
    sums.iter()
        .enumerate()
        .map(|(v, s)| {
            s.try_normalize(0.0)
                .filter(|n| n.iter().all(|c| c.is_finite()))
                .ok_or_else(|| format!("thicken: vertex {v} has no normal (degenerate faces)"))
        })
        .collect()
}

/// Disjoint sets with path halving and union by index (deterministic roots).
struct UnionFind(Vec<usize>);

impl UnionFind {
    fn new(n: usize) -> UnionFind {
        UnionFind((0..n).collect())
    }

    fn find(&mut self, mut x: usize) -> usize {
        while self.0[x] != x {
            self.0[x] = self.0[self.0[x]];
            x = self.0[x];
        }
        x
    }

    /// Joins the sets of `a` and `b`; the smaller root index stays the root.
    fn union(&mut self, a: usize, b: usize) {
        let (ra, rb) = (self.find(a), self.find(b));
        if ra != rb {
            self.0[ra.max(rb)] = ra.min(rb);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::pivot::ball_pivot;
    use std::f64::consts::FRAC_PI_2;

    use crate::test_random::Lcg;

    /// Points of an `nx` × `ny` grid of spacing `s` (z = `sigma`·noise) with normals +z.
    fn grid_points(
        nx: usize,
        ny: usize,
        s: f64,
        sigma: f64,
    ) -> (Vec<Vector3<f64>>, Vec<Vector3<f64>>) {
        let mut rng = Lcg(9);
        let pts: Vec<Vector3<f64>> = (0..=ny)
            .flat_map(|iy| (0..=nx).map(move |ix| (ix, iy)))
            .map(|(ix, iy)| Vector3::new(ix as f64 * s, iy as f64 * s, 0.0))
            .map(|p| p + Vector3::z() * (sigma * rng.gauss()))
            .collect();
        let normals = vec![Vector3::z(); pts.len()];
        (pts, normals)
    }

    /// The grid triangulated directly, two counter-clockwise triangles per cell.
    fn grid_mesh(nx: usize, ny: usize, s: f64) -> TriMesh {
        let (vertices, _) = grid_points(nx, ny, s, 0.0);
        let id = |ix: usize, iy: usize| (iy * (nx + 1) + ix) as u32;
        let faces = (0..ny)
            .flat_map(|iy| (0..nx).map(move |ix| (ix, iy)))
            .flat_map(|(ix, iy)| {
                let (a, b, c, d) = (
                    id(ix, iy),
                    id(ix + 1, iy),
                    id(ix + 1, iy + 1),
                    id(ix, iy + 1),
                );
                [[a, b, c], [a, c, d]]
            })
            .collect();
        TriMesh { vertices, faces }
    }

    fn tetrahedron() -> TriMesh {
        TriMesh {
            vertices: vec![Vector3::zeros(), Vector3::x(), Vector3::y(), Vector3::z()],
            faces: vec![[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]],
        }
    }

    /// Reconstruct, repair, thicken by 0.1 mm; check against `area` (mm²).
    fn pipeline(pts: &[Vector3<f64>], normals: &[Vector3<f64>], area: f64, label: &str) {
        let raw = ball_pivot(pts, normals, &[0.5, 0.75, 1.0]).unwrap();
        let sheet = repair_sheet(&raw, 30);
        let (a, loops, t) = (sheet.area(), boundary_loops(&sheet), sheet.topology());
        eprintln!(
            "{label}: raw {} faces {} loops, repaired {} faces, {} loops, area {a:.3} ({:+.4} %), {t:?}",
            raw.faces.len(),
            boundary_loops(&raw).len(),
            sheet.faces.len(),
            loops.len(),
            100.0 * (a / area - 1.0)
        );
        assert!((a / area - 1.0).abs() < 0.01, "{label}: area {a}");
        assert_eq!(loops.len(), 1, "{label}");
        assert_eq!(
            (t.non_manifold_edges, t.inconsistent_edges),
            (0, 0),
            "{label}"
        );
        let solid = thicken(&sheet, 0.1).unwrap();
        let vol = solid.volume_integrals().volume;
        eprintln!(
            "{label}: solid {} faces, volume {vol:.4} mm³ vs area × 0.1 = {:.4} ({:+.4} %), {:?}",
            solid.faces.len(),
            a * 0.1,
            100.0 * (vol / (a * 0.1) - 1.0),
            solid.topology()
        );
        assert!(solid.topology().is_closed(), "{label}");
        assert!(
            vol > 0.0 && (vol / (a * 0.1) - 1.0).abs() < 0.01,
            "{label}: volume {vol}"
        );
    }

    #[test]
    fn flat_rectangle_to_solid() {
        for sigma in [0.0, 0.02] {
            let (pts, normals) = grid_points(160, 100, 0.5, sigma);
            pipeline(&pts, &normals, 4000.0, &format!("rectangle σ = {sigma}"));
        }
    }

    #[test]
    fn dropout_holes_are_filled() {
        // 2 % of the points missing: the 0.5 mm ball falls through the gaps, the
        // reconstruction has many small holes, repair leaves only the rim.
        let (pts, normals) = grid_points(160, 100, 0.5, 0.02);
        let mut rng = Lcg(77);
        let keep: Vec<bool> = pts.iter().map(|_| rng.uniform() > 0.02).collect();
        let pick = |v: &[Vector3<f64>]| -> Vec<Vector3<f64>> {
            v.iter()
                .zip(&keep)
                .filter(|(_, k)| **k)
                .map(|(p, _)| *p)
                .collect()
        };
        let (pts, normals) = (pick(&pts), pick(&normals));
        let raw = ball_pivot(&pts, &normals, &[0.5]).unwrap();
        let sheet = repair_sheet(&raw, 30);
        let (a, t) = (sheet.area(), sheet.topology());
        eprintln!(
            "dropout: {} points, raw {} loops, area {:.2}; repaired {} loops, area {a:.2} ({:+.3} %)",
            pts.len(),
            boundary_loops(&raw).len(),
            raw.area(),
            boundary_loops(&sheet).len(),
            100.0 * (a / 4000.0 - 1.0)
        );
        assert!(boundary_loops(&raw).len() > 10);
        assert_eq!(boundary_loops(&sheet).len(), 1);
        assert!((a / 4000.0 - 1.0).abs() < 0.01, "{a}");
        assert_eq!((t.non_manifold_edges, t.inconsistent_edges), (0, 0));
        let solid = thicken(&sheet, 0.1).unwrap();
        assert!(solid.topology().is_closed());
        assert!((solid.volume_integrals().volume / (a * 0.1) - 1.0).abs() < 0.01);
    }

    #[test]
    fn arc_to_solid() {
        let (radius, width, na, nw) = (40.0, 50.0, 126, 100);
        let mut rng = Lcg(3);
        let (mut pts, mut normals) = (Vec::new(), Vec::new());
        for iw in 0..=nw {
            for ia in 0..=na {
                let phi = FRAC_PI_2 * ia as f64 / na as f64;
                let n = Vector3::new(phi.cos(), phi.sin(), 0.0);
                pts.push(
                    n * (radius + 0.02 * rng.gauss())
                        + Vector3::z() * (width * iw as f64 / nw as f64),
                );
                normals.push(n);
            }
        }
        pipeline(&pts, &normals, radius * FRAC_PI_2 * width, "arc σ = 0.02");
    }

    #[test]
    fn thicken_flat_grid_exactly() {
        let sheet = grid_mesh(8, 5, 1.0);
        let solid = thicken(&sheet, 0.1).unwrap();
        assert!(solid.topology().is_closed());
        let v = solid.volume_integrals();
        assert!((v.volume - 40.0 * 0.1).abs() < 1e-9, "{}", v.volume);
        assert!((v.centroid - Vector3::new(4.0, 2.5, 0.0)).norm() < 1e-9);
        // A sheet oriented the other way gives the same positive volume.
        let mut flipped = sheet.clone();
        flipped.faces.iter_mut().for_each(|f| f.swap(1, 2));
        assert!((thicken(&flipped, 0.1).unwrap().volume_integrals().volume - 4.0).abs() < 1e-9);
    }

    #[test]
    fn thicken_refuses_bad_sheets() {
        assert!(
            thicken(&tetrahedron(), 0.1)
                .unwrap_err()
                .contains("no boundary")
        );
        assert!(thicken(&TriMesh::default(), 0.1).is_err());
        let sheet = grid_mesh(3, 3, 1.0);
        assert!(thicken(&sheet, 0.0).is_err());
        assert!(thicken(&sheet, f64::NAN).is_err());
        // A fin on an inner edge: three faces on one edge.
        let mut fin = sheet.clone();
        fin.vertices.push(Vector3::new(1.0, 1.0, 1.0));
        fin.faces.push([5, 0, 16]);
        assert!(thicken(&fin, 0.1).is_err());
        // One face flipped.
        let mut flipped = sheet.clone();
        flipped.faces[4].swap(0, 1);
        assert!(thicken(&flipped, 0.1).is_err());
        // Out-of-range index.
        let mut bad = sheet;
        bad.faces.push([0, 1, 99]);
        assert!(thicken(&bad, 0.1).is_err());
    }

    #[test]
    fn repair_fills_a_punched_hole() {
        let grid = grid_mesh(20, 20, 1.0);
        let centre = Vector3::new(10.2, 9.9, 0.0);
        let mut punched = grid.clone();
        punched.faces.retain(|f| {
            let [a, b, c] = grid.triangle(f);
            ((a + b + c) / 3.0 - centre).norm() > 1.2
        });
        let removed = grid.faces.len() - punched.faces.len();
        assert!((4..=12).contains(&removed), "{removed}");
        assert_eq!(boundary_loops(&punched).len(), 2);
        let repaired = repair_sheet(&punched, 16);
        eprintln!(
            "punched {removed} faces: {} → {} faces, area {}",
            punched.faces.len(),
            repaired.faces.len(),
            repaired.area()
        );
        assert_eq!(boundary_loops(&repaired).len(), 1);
        assert!((repaired.area() - 400.0).abs() < 1e-9);
        let t = repaired.topology();
        assert_eq!(
            (t.non_manifold_edges, t.inconsistent_edges, t.boundary_edges),
            (0, 0, 80)
        );
        // Too small a limit leaves the hole open.
        assert_eq!(boundary_loops(&repair_sheet(&punched, 3)).len(), 2);
    }

    #[test]
    fn repair_fills_a_concave_hole_without_folds() {
        // An L-shaped hole of three cells: a reflex corner and collinear boundary
        // points, so a plain fan would fold or make zero-area triangles.
        let grid = grid_mesh(10, 10, 1.0);
        let mut punched = grid.clone();
        let cell = |f: &[u32; 3]| {
            let [a, b, c] = grid.triangle(f);
            let m = (a + b + c) / 3.0;
            (m.x.floor() as i32, m.y.floor() as i32)
        };
        punched
            .faces
            .retain(|f| ![(4, 4), (5, 4), (4, 5)].contains(&cell(f)));
        assert_eq!(grid.faces.len() - punched.faces.len(), 6);
        let repaired = repair_sheet(&punched, 8);
        assert_eq!(boundary_loops(&repaired).len(), 1);
        assert_eq!(repaired.faces.len(), grid.faces.len());
        assert!((repaired.area() - 100.0).abs() < 1e-9);
        assert!(repaired.area_vectors().iter().all(|w| w.z > 1e-6));
        let t = repaired.topology();
        assert_eq!((t.non_manifold_edges, t.inconsistent_edges), (0, 0));
    }

    #[test]
    fn repair_keeps_the_largest_manifold_component() {
        let mut mesh = grid_mesh(4, 4, 1.0);
        let n = mesh.vertices.len() as u32;
        // A stray triangle far away, a fin on an inner edge, a flipped duplicate, a
        // degenerate face and an unreferenced vertex.
        mesh.vertices.extend([
            Vector3::new(50.0, 0.0, 0.0),
            Vector3::new(51.0, 0.0, 0.0),
            Vector3::new(50.0, 1.0, 0.0),
            Vector3::new(1.0, 1.0, 1.0),
            Vector3::new(-9.0, -9.0, -9.0),
        ]);
        mesh.faces
            .extend([[n, n + 1, n + 2], [6, 0, n + 3], [0, 6, 1], [1, 1, 2]]);
        let repaired = repair_sheet(&mesh, 10);
        assert_eq!(repaired, grid_mesh(4, 4, 1.0));
    }

    #[test]
    fn repair_splits_pinched_vertices() {
        // Two unit squares touching in one corner (vertex 3).
        let mut mesh = grid_mesh(1, 1, 1.0);
        mesh.vertices.extend([
            Vector3::new(2.0, 1.0, 0.0),
            Vector3::new(2.0, 2.0, 0.0),
            Vector3::new(1.0, 2.0, 0.0),
        ]);
        mesh.faces.extend([[3, 4, 5], [3, 5, 6]]);
        assert!(thicken(&mesh, 0.1).is_err());
        // Split, the squares are two components of two faces; the first one is kept.
        let repaired = repair_sheet(&mesh, 10);
        assert_eq!(repaired, grid_mesh(1, 1, 1.0));
        assert!(thicken(&repaired, 0.1).is_ok());
    }

    #[test]
    fn boundary_loop_of_a_grid() {
        let loops = boundary_loops(&grid_mesh(5, 3, 1.0));
        assert_eq!(loops.len(), 1);
        assert_eq!(loops[0].len(), 16);
        assert!(boundary_loops(&tetrahedron()).is_empty());
    }
}
