//! A closed triangle mesh and the quantities the simulator and the geometry stage need
//! from it: volume, surface area, mass properties (exact polyhedral integrals), the
//! projected area along a direction, and a topology check (closed, consistently
//! oriented, outward normals).

use nalgebra::{Matrix3, Vector3};
use rayon::prelude::*;

/// A triangle mesh: vertices in metres, faces as counter-clockwise vertex indices seen
/// from outside (outward normals by the right-hand rule).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TriMesh {
    /// Vertex positions, m.
    pub vertices: Vec<Vector3<f64>>,
    /// Triangles as indices into `vertices`.
    pub faces: Vec<[u32; 3]>,
}

/// Volume integrals of a closed mesh of unit density.
#[derive(Clone, Debug, PartialEq)]
pub struct VolumeIntegrals {
    /// Enclosed volume, m³.
    pub volume: f64,
    /// Centroid of the enclosed volume, m.
    pub centroid: Vector3<f64>,
    /// ∫ (x − c)(x − c)ᵀ dV about the centroid, m⁵.
    pub second_moment: Matrix3<f64>,
}

impl VolumeIntegrals {
    /// The inertia tensor about the centroid for a uniform body of mass `mass` (kg·m²).
    pub fn inertia(&self, mass: f64) -> Matrix3<f64> {
        let c = self.second_moment * (mass / self.volume);
        Matrix3::identity() * c.trace() - c
    }
}

/// What [`TriMesh::topology`] found.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Topology {
    /// Edges used by exactly one triangle (holes).
    pub boundary_edges: usize,
    /// Edges used by more than two triangles.
    pub non_manifold_edges: usize,
    /// Edges whose two triangles traverse them in the same direction (flipped faces).
    pub inconsistent_edges: usize,
    /// Faces with a repeated or out-of-range vertex index.
    pub degenerate_faces: usize,
}

impl Topology {
    /// Whether the mesh is a closed, consistently oriented 2-manifold.
    pub fn is_closed(&self) -> bool {
        self.boundary_edges == 0
            && self.non_manifold_edges == 0
            && self.inconsistent_edges == 0
            && self.degenerate_faces == 0
    }
}

impl TriMesh {
    /// The three corners of face `f`.
    pub fn triangle(&self, f: &[u32; 3]) -> [Vector3<f64>; 3] {
        [
            self.vertices[f[0] as usize],
            self.vertices[f[1] as usize],
            self.vertices[f[2] as usize],
        ]
    }

    /// Area-weighted normals: ½ (b − a) × (c − a) per face.
    pub fn area_vectors(&self) -> Vec<Vector3<f64>> {
        self.faces
            .iter()
            .map(|f| {
                let [a, b, c] = self.triangle(f);
                (b - a).cross(&(c - a)) * 0.5
            })
            .collect()
    }

    /// Total surface area, m².
    pub fn area(&self) -> f64 {
        self.area_vectors().iter().map(|w| w.norm()).sum()
    }

    /// Volume, centroid and second moments by the divergence theorem over signed
    /// tetrahedra (exact for any closed, consistently oriented mesh).
    pub fn volume_integrals(&self) -> VolumeIntegrals {
        // Shift to a point near the mesh to keep the sums well conditioned.
        let o = self
            .vertices
            .first()
            .copied()
            .unwrap_or_else(Vector3::zeros);
        let (mut vol, mut first, mut second) = (0.0, Vector3::zeros(), Matrix3::zeros());
        for f in &self.faces {
            let [a, b, c] = self.triangle(f).map(|p| p - o);
            let v = a.dot(&b.cross(&c)) / 6.0;
            let s = a + b + c;
            vol += v;
            first += s * (v / 4.0);
            second +=
                (a * a.transpose() + b * b.transpose() + c * c.transpose() + s * s.transpose())
                    * (v / 20.0);
        }
        let centroid_rel = if vol != 0.0 {
            first / vol
        } else {
            Vector3::zeros()
        };
        let second_moment = second - centroid_rel * centroid_rel.transpose() * vol;
        VolumeIntegrals {
            volume: vol,
            centroid: centroid_rel + o,
            second_moment,
        }
    }

    /// Edge use of the mesh: holes, non-manifold edges, flipped faces.
    pub fn topology(&self) -> Topology {
        let n = self.vertices.len() as u32;
        // Every directed edge as (lo · 2^32 + hi, whether it runs lo → hi), sorted: the
        // uses of one undirected edge are then adjacent (a sort is several times faster
        // than a hash map at the half million edges of a depth-8 surface).
        let mut degenerate = 0;
        let mut edges: Vec<(u64, bool)> = Vec::with_capacity(3 * self.faces.len());
        for f in &self.faces {
            if f.iter().any(|&i| i >= n) || f[0] == f[1] || f[1] == f[2] || f[0] == f[2] {
                degenerate += 1;
                continue;
            }
            for k in 0..3 {
                let (a, b) = (f[k], f[(k + 1) % 3]);
                edges.push(((u64::from(a.min(b)) << 32) | u64::from(a.max(b)), a < b));
            }
        }
        edges.par_sort_unstable();
        let mut t = Topology {
            boundary_edges: 0,
            non_manifold_edges: 0,
            inconsistent_edges: 0,
            degenerate_faces: degenerate,
        };
        for uses in edges.chunk_by(|a, b| a.0 == b.0) {
            let forward = uses.iter().filter(|e| e.1).count();
            match uses.len() {
                1 => t.boundary_edges += 1,
                2 if forward != 1 => t.inconsistent_edges += 1,
                2 => {}
                _ => t.non_manifold_edges += 1,
            }
        }
        t
    }

    /// Translates every vertex by `d`.
    pub fn translate(&mut self, d: &Vector3<f64>) {
        self.vertices.iter_mut().for_each(|v| *v += d);
    }

    /// Axis-aligned extent (max − min per axis), m.
    pub fn extent(&self) -> Vector3<f64> {
        let mut lo = Vector3::repeat(f64::INFINITY);
        let mut hi = Vector3::repeat(f64::NEG_INFINITY);
        for v in &self.vertices {
            lo = lo.inf(v);
            hi = hi.sup(v);
        }
        if self.vertices.is_empty() {
            Vector3::zeros()
        } else {
            hi - lo
        }
    }

    /// Radius of the smallest origin-centred sphere holding every vertex, m.
    pub fn radius(&self) -> f64 {
        self.vertices.iter().map(|v| v.norm()).fold(0.0, f64::max)
    }
}

/// Projected area along unit direction `d` by Cauchy's formula ½ Σ |wᵢ·d| over the
/// area vectors. Exact for convex bodies; for others it counts overlapping layers, so
/// use [`silhouette_area`] for the true silhouette.
pub fn cauchy_area(area_vectors: &[Vector3<f64>], d: &Vector3<f64>) -> f64 {
    0.5 * area_vectors.iter().map(|w| w.dot(d).abs()).sum::<f64>()
}

/// Area of the silhouette of `mesh` seen along unit direction `d` (orthographic), m²,
/// by rasterising every triangle onto a `grid` × `grid` raster over the projected
/// bounding box and counting covered cell centres (error ≈ perimeter × cell / 4).
pub fn silhouette_area(mesh: &TriMesh, d: &Vector3<f64>, grid: usize) -> f64 {
    let helper = if d.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let e1 = d.cross(&helper).normalize();
    let e2 = d.cross(&e1);
    let pts: Vec<[f64; 2]> = mesh
        .vertices
        .iter()
        .map(|v| [v.dot(&e1), v.dot(&e2)])
        .collect();
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for p in &pts {
        for k in 0..2 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    let span = (hi[0] - lo[0]).max(hi[1] - lo[1]);
    if span.is_nan() || span <= 0.0 || grid == 0 {
        return 0.0;
    }
    let cell = span / grid as f64;
    let mut covered = vec![false; grid * grid];
    for f in &mesh.faces {
        let [a, b, c] = f.map(|i| {
            let p = pts[i as usize];
            [(p[0] - lo[0]) / cell, (p[1] - lo[1]) / cell]
        });
        fill_triangle(&mut covered, grid, grid, a, b, c);
    }
    covered.iter().filter(|&&c| c).count() as f64 * cell * cell
}

/// Marks the cells of a `w` × `h` raster whose centres (i + ½, j + ½) lie inside the
/// triangle (either winding; edges shared by two triangles are covered once or twice,
/// never missed).
pub fn fill_triangle(mask: &mut [bool], w: usize, h: usize, a: [f64; 2], b: [f64; 2], c: [f64; 2]) {
    let area = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]);
    if area == 0.0 {
        return;
    }
    let s = area.signum();
    let x0 = (a[0].min(b[0]).min(c[0]) - 0.5).ceil().max(0.0) as usize;
    let x1 = (a[0].max(b[0]).max(c[0]) - 0.5).floor().min(w as f64 - 1.0);
    let y0 = (a[1].min(b[1]).min(c[1]) - 0.5).ceil().max(0.0) as usize;
    let y1 = (a[1].max(b[1]).max(c[1]) - 0.5).floor().min(h as f64 - 1.0);
    if x1 < 0.0 || y1 < 0.0 {
        return;
    }
    let edge = |p: [f64; 2], q: [f64; 2], x: f64, y: f64| {
        s * ((q[0] - p[0]) * (y - p[1]) - (q[1] - p[1]) * (x - p[0]))
    };
    for j in y0..=(y1 as usize) {
        let y = j as f64 + 0.5;
        for i in x0..=(x1 as usize) {
            let x = i as f64 + 0.5;
            if edge(a, b, x, y) >= 0.0 && edge(b, c, x, y) >= 0.0 && edge(c, a, x, y) >= 0.0 {
                mask[j * w + i] = true;
            }
        }
    }
}
