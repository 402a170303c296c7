//! Exact silhouettes of a closed mesh without touching every triangle's pixels.
//!
//! Project every vertex to the image and call a face *positive* when its projected
//! corners run counter-clockwise (signed area > 0). Each positive triangle has winding
//! number 1 inside and 0 outside, so the winding number of the sum of their boundaries
//! counts how many positive triangles cover a point. Edges shared by two positive
//! faces cancel in that sum (a consistently oriented mesh traverses them both ways),
//! so only the *contour edges* (positive on one side, not on the other) remain. For a
//! closed mesh (any 2-cycle: the signed coverage of its faces sums to zero everywhere)
//! every covered point is covered by a positive face, so the silhouette is exactly
//! where that winding number is non-zero. A scanline fill of the contour edges (the
//! non-zero rule, pixel centres at i + ½) therefore gives the same mask as filling all
//! faces, at the cost of the contour, not of the area: no simplification, no error.

use super::mask::Mask;
use crate::mesh::TriMesh;

/// The undirected edges of a mesh with the faces that use them.
#[derive(Clone, Debug)]
pub struct EdgeTable {
    /// Edges as (lower, higher) vertex index.
    edges: Vec<[u32; 2]>,
    /// `incidence[offsets[e] .. offsets[e + 1]]` are the faces of edge `e`.
    offsets: Vec<u32>,
    /// (face, +1 when the face runs lower → higher, −1 otherwise).
    incidence: Vec<(u32, i8)>,
    /// Per edge: the face running it lower → higher and the face running it back, for
    /// the common edge of exactly those two faces; [`GENERAL`] twice for any other,
    /// whose faces `incidence` lists. Saves the indirection on the hot path.
    pairs: Vec<[u32; 2]>,
}

/// Marks an edge of [`EdgeTable::pairs`] that is not a plain pair of faces.
const GENERAL: u32 = u32::MAX;

impl EdgeTable {
    /// The edge table of `mesh` (sorted, so deterministic).
    pub fn new(mesh: &TriMesh) -> EdgeTable {
        let mut uses: Vec<(u32, u32, u32, i8)> = Vec::with_capacity(mesh.faces.len() * 3);
        for (f, face) in mesh.faces.iter().enumerate() {
            for k in 0..3 {
                let (a, b) = (face[k], face[(k + 1) % 3]);
                if a == b {
                    continue;
                }
                let sign = if a < b { 1 } else { -1 };
                uses.push((a.min(b), a.max(b), f as u32, sign));
            }
        }
        uses.sort_unstable();
        let (mut edges, mut offsets, mut incidence) = (Vec::new(), vec![0u32], Vec::new());
        for (k, u) in uses.iter().enumerate() {
            if k > 0 && (uses[k - 1].0, uses[k - 1].1) != (u.0, u.1) {
                offsets.push(incidence.len() as u32);
            }
            if k == 0 || (uses[k - 1].0, uses[k - 1].1) != (u.0, u.1) {
                edges.push([u.0, u.1]);
            }
            incidence.push((u.2, u.3));
        }
        offsets.push(incidence.len() as u32);
        if edges.is_empty() {
            offsets = vec![0];
        }
        let pairs = (0..edges.len())
            .map(
                |e| match &incidence[offsets[e] as usize..offsets[e + 1] as usize] {
                    [(f, 1), (g, -1)] | [(g, -1), (f, 1)] => [*f, *g],
                    _ => [GENERAL, GENERAL],
                },
            )
            .collect();
        EdgeTable {
            edges,
            offsets,
            incidence,
            pairs,
        }
    }

    /// Whether the faces form a 2-cycle: every edge is run as often forwards as
    /// backwards (closed and consistently oriented, though perhaps not manifold: an
    /// edge of four faces, two each way, is fine). That, not manifoldness, is what
    /// makes the contour fill exact.
    pub fn is_cycle(&self) -> bool {
        !self.edges.is_empty()
            && (0..self.edges.len()).all(|e| {
                let (s, t) = (self.offsets[e] as usize, self.offsets[e + 1] as usize);
                self.incidence[s..t]
                    .iter()
                    .map(|(_, sign)| i32::from(*sign))
                    .sum::<i32>()
                    == 0
            })
    }
}

/// Reusable buffers of [`rasterize`].
#[derive(Default)]
pub struct Scratch {
    positive: Vec<bool>,
    /// The contour of the last [`rasterize`]: (from, to, multiplicity) in pixels.
    contour: Vec<([f64; 2], [f64; 2], i32)>,
    crossings: Vec<(u32, f32, i32)>,
    /// Start of each row's crossings in `by_row` (a counting sort by row).
    row_start: Vec<u32>,
    by_row: Vec<(f32, i32)>,
}

/// Fills `mask` with the silhouette of the mesh whose vertices project to `pts`
/// (pixel coordinates, pixel (i, j) has its centre at (i + ½, j + ½)). `mask` is
/// cleared first. Exact for closed meshes (see the module doc). The contour stays in
/// `scratch` for [`refill_shifted`].
pub fn rasterize(
    table: &EdgeTable,
    faces: &[[u32; 3]],
    pts: &[[f64; 2]],
    mask: &mut Mask,
    scratch: &mut Scratch,
) {
    trace_contour(table, faces, pts, scratch);
    refill_shifted(scratch, [0.0, 0.0], mask);
}

/// Finds the contour of the mesh whose vertices project to `pts` and keeps it in
/// `scratch`, for [`refill_shifted`] and [`for_each_span`], without filling anything.
pub fn trace_contour(
    table: &EdgeTable,
    faces: &[[u32; 3]],
    pts: &[[f64; 2]],
    scratch: &mut Scratch,
) {
    let positive = &mut scratch.positive;
    positive.clear();
    positive.extend(faces.iter().map(|f| {
        let [a, b, c] = f.map(|i| pts[i as usize]);
        (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]) > 0.0
    }));
    let contour = &mut scratch.contour;
    contour.clear();
    for (e, (&[lo, hi], &[f, g])) in table.edges.iter().zip(&table.pairs).enumerate() {
        let w: i32 = if f != GENERAL {
            i32::from(positive[f as usize]) - i32::from(positive[g as usize])
        } else {
            let (s, t) = (table.offsets[e] as usize, table.offsets[e + 1] as usize);
            table.incidence[s..t]
                .iter()
                .filter(|(f, _)| positive[*f as usize])
                .map(|(_, sign)| i32::from(*sign))
                .sum()
        };
        if w != 0 {
            // The contour runs lo → hi with multiplicity w.
            contour.push((pts[lo as usize], pts[hi as usize], w));
        }
    }
}

/// Fills `mask` (cleared first) with the silhouette of the last [`rasterize`] or
/// [`trace_contour`] with `scratch`, moved by `shift` pixels: which faces face the
/// camera does not change with a shift, so only the contour is scanned again.
pub fn refill_shifted(scratch: &mut Scratch, shift: [f64; 2], mask: &mut Mask) {
    mask.clear();
    let (width, height) = (mask.width, mask.height);
    for_each_span(scratch, shift, width, height, |row, i0, i1| {
        mask.set_span(row, i0, i1)
    });
}

/// Calls `f(row, i0, i1)` for the pixels `i0 .. i1` of each run of the silhouette of
/// the last [`trace_contour`] with `scratch`, moved by `shift` pixels, on a
/// `width` × `height` grid: the runs of one row are disjoint and in order, and none
/// is empty or outside the grid. What [`refill_shifted`] sets, without a mask.
pub fn for_each_span(
    scratch: &mut Scratch,
    shift: [f64; 2],
    width: usize,
    height: usize,
    mut f: impl FnMut(usize, usize, usize),
) {
    let crossings = &mut scratch.crossings;
    crossings.clear();
    let h = height as f64;
    for &(a, b, w) in &scratch.contour {
        let (a, b) = (
            [a[0] + shift[0], a[1] + shift[1]],
            [b[0] + shift[0], b[1] + shift[1]],
        );
        let (dw, top, bottom) = if b[1] > a[1] { (w, a, b) } else { (-w, b, a) };
        // Rows whose centre y = j + ½ lies in [top.y, bottom.y).
        let j0 = ceil(top[1] - 0.5).max(0.0);
        let j1 = (ceil(bottom[1] - 0.5) - 1.0).min(h - 1.0);
        if j1 < j0 {
            continue;
        }
        let slope = (bottom[0] - top[0]) / (bottom[1] - top[1]);
        for j in j0 as u32..=j1 as u32 {
            let y = f64::from(j) + 0.5;
            let x = top[0] + (y - top[1]) * slope;
            crossings.push((j, x as f32, dw));
        }
    }
    // Counting sort by row (linear), then each row's few crossings by x.
    let rows = height;
    let starts = &mut scratch.row_start;
    starts.clear();
    starts.resize(rows + 1, 0);
    for c in crossings.iter() {
        starts[c.0 as usize + 1] += 1;
    }
    for j in 0..rows {
        starts[j + 1] += starts[j];
    }
    let by_row = &mut scratch.by_row;
    by_row.clear();
    by_row.resize(crossings.len(), (0.0, 0));
    for c in crossings.iter() {
        let slot = &mut starts[c.0 as usize];
        by_row[*slot as usize] = (c.1, c.2);
        *slot += 1;
    }
    // `starts[j]` is now the end of row j (the start of row j + 1).
    let w = width as f64;
    let mut begin = 0usize;
    for (row, &end) in starts.iter().take(rows).enumerate() {
        let line = &mut by_row[begin..end as usize];
        begin = end as usize;
        if line.len() < 2 {
            continue;
        }
        line.sort_unstable_by(|p, q| p.0.total_cmp(&q.0));
        let mut winding = 0;
        for k in 0..line.len() - 1 {
            winding += line[k].1;
            if winding != 0 {
                // Pixels with centre in [x0, x1).
                let (x0, x1) = (line[k].0, line[k + 1].0);
                let i0 = ceil(f64::from(x0 - 0.5)).clamp(0.0, w) as usize;
                let i1 = ceil(f64::from(x1 - 0.5)).clamp(0.0, w) as usize;
                if i0 < i1 {
                    f(row, i0, i1);
                }
            }
        }
    }
}

/// `v.ceil()` without a call into libm (the x86-64 baseline has no rounding
/// instruction). The same value below 2⁵³ in magnitude, where the truncation is exact,
/// and up to 2⁶³, where `v` is an integer already; past that the cast saturates, at
/// values no grid reaches (callers clamp them to the grid).
#[inline]
fn ceil(v: f64) -> f64 {
    let t = v as i64 as f64;
    if t < v { t + 1.0 } else { t }
}

/// The silhouette by filling every face (the reference for tests and the fallback
/// for meshes that are not closed).
pub fn rasterize_faces(faces: &[[u32; 3]], pts: &[[f64; 2]], mask: &mut Mask) {
    let (w, h) = (mask.width, mask.height);
    let mut cover = vec![false; w * h];
    for f in faces {
        let [a, b, c] = f.map(|i| pts[i as usize]);
        crate::mesh::fill_triangle(&mut cover, w, h, a, b, c);
    }
    mask.clear();
    for (k, &c) in cover.iter().enumerate() {
        if c {
            mask.set(k % w, k / w);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::shapes;
    use crate::render::sphere::{fibonacci, image_axes};
    use nalgebra::Vector3;
    use rand_core::SeedableRng;
    use rand_pcg::Pcg64Mcg;

    fn project(mesh: &TriMesh, d: &Vector3<f64>, size: usize, scale: f64) -> Vec<[f64; 2]> {
        let (x, y) = image_axes(&-d);
        let c = size as f64 / 2.0;
        mesh.vertices
            .iter()
            .map(|v| [v.dot(&x) / scale + c, v.dot(&y) / scale + c])
            .collect()
    }

    fn both(mesh: &TriMesh, d: &Vector3<f64>, size: usize, scale: f64) -> (Mask, Mask) {
        let table = EdgeTable::new(mesh);
        let pts = project(mesh, d, size, scale);
        let (mut a, mut b) = (Mask::new(size, size), Mask::new(size, size));
        rasterize(&table, &mesh.faces, &pts, &mut a, &mut Scratch::default());
        rasterize_faces(&mesh.faces, &pts, &mut b);
        (a, b)
    }

    #[test]
    fn contour_fill_equals_filling_every_face() {
        let mut rng = Pcg64Mcg::seed_from_u64(5);
        let meshes = [
            shapes::cuboid(0.02, 0.012, 0.005),
            shapes::sphere(0.03, 3),
            shapes::cylinder(0.01, 0.03, 48),
            shapes::plastic(0.04, &mut rng),
            shapes::cardboard(0.06, 0.04, 0.003, &mut rng),
        ];
        for (m, mesh) in meshes.iter().enumerate() {
            let r = mesh.radius();
            for (k, d) in fibonacci(40).iter().enumerate() {
                let (a, b) = both(mesh, d, 97, 2.2 * r / 97.0);
                let diff = a
                    .bits
                    .iter()
                    .zip(&b.bits)
                    .map(|(x, y)| (x ^ y).count_ones())
                    .sum::<u32>();
                assert_eq!(
                    diff,
                    0,
                    "mesh {m} view {k}: {} vs {} px",
                    a.count(),
                    b.count()
                );
                assert!(a.count() > 100);
            }
        }
    }

    #[test]
    fn silhouette_area_matches_closed_forms() {
        // A cube face-on: a² exactly on a pixel grid aligned with it; a sphere: πr².
        let cube = shapes::cuboid(0.02, 0.02, 0.02);
        let (m, _) = both(&cube, &Vector3::z(), 200, 0.0001);
        assert_eq!(m.count(), 200 * 200);
        let sphere = shapes::sphere(0.03, 5);
        let scale = 0.04 / 512.0;
        let (m, _) = both(
            &sphere,
            &Vector3::new(0.3, -0.5, 0.8).normalize(),
            512,
            scale,
        );
        let area = m.count() as f64 * scale * scale;
        // The icosphere's polygon silhouette is slightly smaller than the circle.
        let circle = std::f64::consts::PI * 0.015f64.powi(2);
        assert!((area / circle - 1.0).abs() < 0.004, "{}", area / circle);
    }

    #[test]
    fn a_shifted_refill_equals_drawing_the_shifted_mesh() {
        let mut rng = Pcg64Mcg::seed_from_u64(8);
        let mesh = shapes::plastic(0.04, &mut rng);
        let table = EdgeTable::new(&mesh);
        let d = Vector3::new(0.2, 0.7, -0.4).normalize();
        let pts = project(&mesh, &d, 90, 2.2 * mesh.radius() / 90.0);
        let mut scratch = Scratch::default();
        let (mut a, mut b) = (Mask::new(90, 90), Mask::new(90, 90));
        rasterize(&table, &mesh.faces, &pts, &mut a, &mut scratch);
        let shift = [3.37, -5.81];
        refill_shifted(&mut scratch, shift, &mut a);
        let moved: Vec<[f64; 2]> = pts
            .iter()
            .map(|p| [p[0] + shift[0], p[1] + shift[1]])
            .collect();
        rasterize_faces(&mesh.faces, &moved, &mut b);
        assert_eq!(a, b);
        assert!(a.count() > 500);
    }

    #[test]
    fn shapes_outside_the_image_are_clipped() {
        let cube = shapes::cuboid(0.02, 0.02, 0.02);
        let table = EdgeTable::new(&cube);
        let pts: Vec<[f64; 2]> = cube
            .vertices
            .iter()
            .map(|v| [v.x / 0.0001 - 50.0, v.y / 0.0001 + 30.0])
            .collect();
        let mut m = Mask::new(64, 64);
        rasterize(&table, &cube.faces, &pts, &mut m, &mut Scratch::default());
        let mut r = Mask::new(64, 64);
        rasterize_faces(&cube.faces, &pts, &mut r);
        assert_eq!(m, r);
        assert_eq!(m.count(), 50 * 64);
    }

    /// Two tetrahedra sharing an edge (vertices 0 and 1): four faces use that edge.
    fn tetrahedra_on_one_edge() -> TriMesh {
        let vertices = vec![
            Vector3::new(0.0, 0.0, -0.01),
            Vector3::new(0.0, 0.0, 0.01),
            Vector3::new(0.012, 0.003, 0.0),
            Vector3::new(0.006, 0.011, 0.001),
            Vector3::new(-0.011, -0.002, 0.002),
            Vector3::new(-0.004, -0.012, -0.001),
        ];
        let mut faces = Vec::new();
        for tet in [[0u32, 1, 2, 3], [0, 1, 4, 5]] {
            let centre: Vector3<f64> = tet
                .iter()
                .map(|&i| vertices[i as usize])
                .sum::<Vector3<f64>>()
                / 4.0;
            for skip in 0..4 {
                let mut f: Vec<u32> = tet.iter().copied().filter(|&i| i != tet[skip]).collect();
                let [a, b, c] = [0, 1, 2].map(|k| vertices[f[k] as usize]);
                // Outward: the normal points away from the tetrahedron's centre.
                if (b - a).cross(&(c - a)).dot(&(a - centre)) < 0.0 {
                    f.swap(1, 2);
                }
                faces.push([f[0], f[1], f[2]]);
            }
        }
        TriMesh { vertices, faces }
    }

    #[test]
    fn an_edge_of_four_faces_takes_the_general_path_and_fills_the_same() {
        let mesh = tetrahedra_on_one_edge();
        let table = EdgeTable::new(&mesh);
        assert!(table.is_cycle());
        let general = table.pairs.iter().filter(|p| p[0] == GENERAL).count();
        assert_eq!(general, 1, "the shared edge only");
        assert_eq!(table.edges.len(), 11);
        for (k, d) in fibonacci(60).iter().enumerate() {
            let (a, b) = both(&mesh, d, 64, 2.2 * mesh.radius() / 64.0);
            assert_eq!(a, b, "view {k}");
        }
    }

    #[test]
    fn spans_are_disjoint_ordered_runs_of_exactly_the_filled_pixels() {
        let mut rng = Pcg64Mcg::seed_from_u64(13);
        let meshes = [shapes::plastic(0.04, &mut rng), tetrahedra_on_one_edge()];
        for mesh in &meshes {
            let table = EdgeTable::new(mesh);
            for (k, d) in fibonacci(30).iter().enumerate() {
                // Partly off the grid on some views.
                let mut pts = project(mesh, d, 70, 2.0 * mesh.radius() / 70.0);
                pts.iter_mut()
                    .for_each(|p| p[0] += (k % 3) as f64 * 20.0 - 20.0);
                let mut scratch = Scratch::default();
                let mut filled = Mask::new(70, 60);
                rasterize(&table, &mesh.faces, &pts, &mut filled, &mut scratch);
                let mut from_spans = Mask::new(70, 60);
                let mut last: Option<(usize, usize)> = None;
                for_each_span(&mut scratch, [0.0, 0.0], 70, 60, |j, i0, i1| {
                    assert!(i0 < i1 && i1 <= 70 && j < 60, "{j} {i0}..{i1}");
                    if let Some((lj, li1)) = last {
                        assert!(j > lj || (j == lj && i0 >= li1), "runs out of order");
                    }
                    last = Some((j, i1));
                    from_spans.set_span(j, i0, i1);
                });
                assert_eq!(from_spans, filled, "view {k}");
            }
        }
    }

    #[test]
    fn the_quick_ceiling_is_the_ceiling() {
        let mut rng = dragflow_geometry::test_random::Lcg(2);
        let mut values = vec![
            0.0,
            -0.0,
            0.5,
            -0.5,
            1.0,
            -1.0,
            2.5,
            -2.5,
            1e15 + 0.5,
            -1e15 - 0.5,
            9.0e15,
            2f64.powi(60),
        ];
        values.extend((0..2000).map(|_| (rng.uniform() - 0.5) * 4000.0));
        for v in values {
            assert_eq!(ceil(v), v.ceil(), "{v}");
        }
    }
}
