//! Screened Poisson surface reconstruction (Kazhdan & Hoppe 2013) on a regular grid.
//!
//! The oriented samples define a vector field V (the smoothed inward normals, one unit
//! of indicator jump per grid cell across the surface); the indicator χ minimises
//! Σ_edges (∇χ − V)² + α Σ_i wᵢ (χ(pᵢ) − ½)² with χ = 0 on the grid boundary, wᵢ the
//! surface area a sample stands for (in grid units). The first term is Poisson's
//! equation, the second the screening that pins the surface to the samples and keeps
//! sharp features sharp. The system is symmetric positive definite; it is solved
//! coarse-to-fine (cascadic conjugate gradients with a Jacobi preconditioner, as the
//! original Poisson reconstruction does), each level's solution prolonged as the start
//! of the next. The surface is the level set at the area-weighted mean of χ over the
//! samples, extracted by [`super::isosurface`]. A regular grid of 2^depth cells over the
//! largest extent has the finest resolution of an octree of that depth: memory grows
//! with the grid, which is fine for single particles (depth 8: 257³ nodes).

use nalgebra::Vector3;
use rayon::prelude::*;

use super::TriMesh;
use super::isosurface::{Grid, extract};
use crate::pointcloud::kdtree::KdTree;

/// Settings of a reconstruction.
#[derive(Clone, Debug, PartialEq)]
pub struct PoissonSettings {
    /// Grid cells along the largest extent: 2^depth (at most, with `cell`).
    pub depth: u32,
    /// The finest cell, input units, when it is to be coarser than the depth's own
    /// (a resolution that follows the cloud's noise rather than powers of two); the
    /// depth still sets the number of levels and bounds the memory.
    pub cell: Option<f64>,
    /// Screening weight α (0 = plain Poisson).
    pub screening: f64,
    /// Empty border around the samples, as a fraction of the largest extent per side.
    pub margin: f64,
    /// Neighbours used to estimate the area each sample stands for.
    pub density_neighbours: usize,
    /// Conjugate-gradient iterations per level, at most.
    pub max_iterations: usize,
    /// Relative residual at which a level counts as solved.
    pub tolerance: f64,
}

impl Default for PoissonSettings {
    fn default() -> Self {
        PoissonSettings {
            depth: 8,
            cell: None,
            screening: 4.0,
            margin: 0.1,
            density_neighbours: 10,
            max_iterations: 20,
            tolerance: 1e-6,
        }
    }
}

/// What a reconstruction reports besides the mesh.
#[derive(Clone, Debug, PartialEq)]
pub struct PoissonReport {
    /// Grid nodes per axis at the finest level.
    pub grid: [usize; 3],
    /// Cell size at the finest level (input units).
    pub cell: f64,
    /// Conjugate-gradient iterations per level, coarse to fine.
    pub iterations: Vec<usize>,
    /// The level of χ the surface was extracted at.
    pub isovalue: f64,
    /// Sum of the sample areas: a rough estimate of the surface area from the samples
    /// alone (unbiased for random sampling, ~10 % high for regular lattices).
    pub sample_area: f64,
}

/// Reconstructs a closed surface from points with outward normals.
pub fn reconstruct(
    points: &[Vector3<f64>],
    normals: &[Vector3<f64>],
    settings: &PoissonSettings,
) -> Result<(TriMesh, PoissonReport), String> {
    if points.len() != normals.len() {
        return Err(format!(
            "{} points but {} normals",
            points.len(),
            normals.len()
        ));
    }
    if points.len() < 10 {
        return Err(format!("{} points are too few for a surface", points.len()));
    }
    if !(2..=10).contains(&settings.depth) {
        return Err(format!("depth must be 2 … 10, got {}", settings.depth));
    }
    if points
        .iter()
        .chain(normals)
        .any(|p| !p.iter().all(|c| c.is_finite()))
    {
        return Err("a point or normal is not finite".into());
    }
    let clock = std::time::Instant::now();
    let normals: Vec<Vector3<f64>> = normals
        .iter()
        .map(|n| n.try_normalize(1e-300).unwrap_or_else(Vector3::zeros))
        .collect();
    let areas = sample_areas(points, settings.density_neighbours.max(3));
    tracing::info!(
        "poisson: sample areas {:.2} s",
        clock.elapsed().as_secs_f64()
    );
    let levels = Levels::new(points, settings)?;
    let mut iterations = Vec::new();
    let mut x: Vec<f64> = Vec::new();
    let mut prev: Option<Grid> = None;
    for level in levels.depths() {
        let grid = levels.grid(level);
        let system = System::assemble(&grid, points, &normals, &areas, settings.screening);
        let start = match &prev {
            Some(coarse) => prolong(coarse, &x, &grid),
            None => vec![0.0; grid.len()],
        };
        let assembled = clock.elapsed().as_secs_f64();
        let (sol, it) = system.solve(start, settings.max_iterations, settings.tolerance);
        tracing::info!(
            "poisson: level {level} {:?}: assembled at {assembled:.2} s, {it} iterations, solved at {:.2} s",
            grid.dims,
            clock.elapsed().as_secs_f64()
        );
        iterations.push(it);
        x = sol;
        prev = Some(grid);
    }
    let grid = prev.ok_or("no grid level")?;
    let system_weights: f64 = areas.iter().sum();
    let mut iso = 0.0;
    for (p, a) in points.iter().zip(&areas) {
        iso += a * grid.interpolate(&x, p);
    }
    iso /= system_weights;
    let mesh = extract(&grid, &x, iso);
    tracing::info!(
        "poisson: extracted {} faces at {:.2} s",
        mesh.faces.len(),
        clock.elapsed().as_secs_f64()
    );
    if mesh.faces.is_empty() {
        return Err("the indicator has no level set: are the normals oriented outwards?".into());
    }
    let report = PoissonReport {
        grid: grid.dims,
        cell: grid.h,
        iterations,
        isovalue: iso,
        sample_area: system_weights,
    };
    Ok((mesh, report))
}

/// The area each sample stands for, π r² / k with r the distance to its k-th
/// neighbour: for a locally uniform sampling of density σ, E[π r_k²] = k / σ.
fn sample_areas(points: &[Vector3<f64>], k: usize) -> Vec<f64> {
    let tree = KdTree::new(points);
    points
        .par_iter()
        .map(|p| {
            let nn = tree.nearest(p, k + 1);
            let r2 = nn.last().map(|x| x.1).unwrap_or(0.0);
            std::f64::consts::PI * r2 / k as f64
        })
        .collect()
}

/// The finest cell of a reconstruction at `depth` with border `margin` (a fraction of
/// the largest extent per side): the largest extent of the points, widened by the
/// margins, over 2^depth. None for an empty or degenerate cloud.
pub fn cell_size(points: &[Vector3<f64>], depth: u32, margin: f64) -> Option<f64> {
    largest_extent(points).map(|largest| cell_of(largest, depth, margin))
}

/// The largest side of the points' bounding box; None for an empty or degenerate cloud.
pub fn largest_extent(points: &[Vector3<f64>]) -> Option<f64> {
    let (lo, hi) = bounds(points);
    let largest = (hi - lo).max();
    (largest.is_finite() && largest > 0.0).then_some(largest)
}

/// The finest cell at `depth` for a cloud whose largest extent is `largest`.
pub fn cell_of(largest: f64, depth: u32, margin: f64) -> f64 {
    largest * (1.0 + 2.0 * margin) / (1u64 << depth.min(60)) as f64
}

/// The corners of the points' bounding box.
fn bounds(points: &[Vector3<f64>]) -> (Vector3<f64>, Vector3<f64>) {
    points.iter().fold(
        (
            Vector3::repeat(f64::INFINITY),
            Vector3::repeat(f64::NEG_INFINITY),
        ),
        |(lo, hi), p| (lo.inf(p), hi.sup(p)),
    )
}

/// The nested grids of the cascade, sharing one origin.
struct Levels {
    origin: Vector3<f64>,
    /// Cells per axis at the finest level (multiples of 2^(levels−1)).
    cells: [usize; 3],
    finest_h: f64,
    depth: u32,
    coarsest: u32,
}

impl Levels {
    fn new(points: &[Vector3<f64>], s: &PoissonSettings) -> Result<Levels, String> {
        let (lo, hi) = bounds(points);
        let ext = hi - lo;
        let largest = ext.max();
        if largest <= 0.0 {
            return Err("all points coincide".into());
        }
        let coarsest = s.depth.saturating_sub(5).max(2).min(s.depth);
        let h = cell_of(largest, s.depth, s.margin);
        let h = match s.cell {
            Some(c) if c.is_finite() && c > h => c,
            _ => h,
        };
        let step = 1usize << (s.depth - coarsest);
        let mut cells = [0usize; 3];
        for k in 0..3 {
            // Every axis gets the margin of the largest one, so flat particles keep
            // empty space on both faces.
            let need = (ext[k] + 2.0 * s.margin * largest) / h;
            cells[k] = (need / step as f64).ceil().max(1.0) as usize * step;
        }
        let centre = (lo + hi) / 2.0;
        let half = Vector3::new(cells[0] as f64, cells[1] as f64, cells[2] as f64) * (h / 2.0);
        Ok(Levels {
            origin: centre - half,
            cells,
            finest_h: h,
            depth: s.depth,
            coarsest,
        })
    }

    fn depths(&self) -> std::ops::RangeInclusive<u32> {
        self.coarsest..=self.depth
    }

    fn grid(&self, level: u32) -> Grid {
        let f = 1usize << (self.depth - level);
        Grid {
            origin: self.origin,
            h: self.finest_h * f as f64,
            dims: [
                self.cells[0] / f + 1,
                self.cells[1] / f + 1,
                self.cells[2] / f + 1,
            ],
        }
    }
}

/// Trilinear weights of a point: the lowest corner node and the eight weights.
#[derive(Clone, Copy)]
struct Stencil {
    base: usize,
    w: [f64; 8],
}

/// The linear system (G + α S) χ = b of one level.
struct System<'g> {
    grid: &'g Grid,
    rhs: Vec<f64>,
    stencils: Vec<Stencil>,
    /// α · wᵢ of every sample.
    screen: Vec<f64>,
    diag: Vec<f64>,
}

impl<'g> System<'g> {
    fn assemble(
        grid: &'g Grid,
        points: &[Vector3<f64>],
        normals: &[Vector3<f64>],
        areas: &[f64],
        alpha: f64,
    ) -> System<'g> {
        let n = grid.len();
        let h2 = grid.h * grid.h;
        let samples = aggregate(grid, points, normals, areas);
        let stencils: Vec<Stencil> = samples.par_iter().map(|s| grid.stencil(&s.p)).collect();
        // Vector field at the nodes: V = −Σ nᵢ (aᵢ/h²) φ(pᵢ) in grid units, so that χ
        // drops by one across the surface (inside 1, outside 0).
        let mut field = vec![Vector3::zeros(); n];
        let offs = grid.corner_offsets();
        for (st, s) in stencils.iter().zip(&samples) {
            let v = s.normal_area * (-1.0 / h2);
            for (c, off) in offs.iter().enumerate() {
                field[st.base + off] += v * st.w[c];
            }
        }
        for _ in 0..BLUR_PASSES {
            field = blur(grid, &field);
        }
        let strides = grid.strides();
        let mut rhs = vec![0.0; n];
        // b_a = Σ_k (V_edge(a−e_k, a) − V_edge(a, a+e_k)), edge values the mean of the
        // two nodes' components: the adjoint of the forward-difference gradient.
        for_interior_rows(grid, &mut rhs, |base, out| {
            for (i, b) in out.iter_mut().enumerate() {
                let c = base + i;
                let mut acc = 0.0;
                for k in 0..3 {
                    let s = strides[k];
                    acc += 0.5 * (field[c - s][k] + field[c][k]);
                    acc -= 0.5 * (field[c][k] + field[c + s][k]);
                }
                *b = acc;
            }
        });
        let screen: Vec<f64> = samples.iter().map(|s| alpha * s.area / h2).collect();
        let mut diag = vec![6.0; n];
        for (st, w) in stencils.iter().zip(&screen) {
            for (c, off) in offs.iter().enumerate() {
                rhs[st.base + off] += w * 0.5 * st.w[c];
                diag[st.base + off] += w * st.w[c] * st.w[c];
            }
        }
        // Boundary rows are the identity with a zero right-hand side.
        for_boundary(grid, &mut diag, 1.0);
        for_boundary(grid, &mut rhs, 0.0);
        System {
            grid,
            rhs,
            stencils,
            screen,
            diag,
        }
    }

    /// y = (G + α S) x on the interior; boundary rows are the identity on zeros.
    fn apply(&self, x: &[f64], y: &mut [f64]) {
        let g = self.grid;
        let [nx, ny, nz] = g.dims;
        let [_, sy, sz] = g.strides();
        // Row by row (x fastest): no index arithmetic per node in the hot loop.
        y.par_chunks_mut(nx).enumerate().for_each(|(row, out)| {
            let (j, k) = (row % ny, row / ny);
            let base = row * nx;
            if j == 0 || k == 0 || j == ny - 1 || k == nz - 1 {
                out.copy_from_slice(&x[base..base + nx]);
                return;
            }
            out[0] = x[base];
            out[nx - 1] = x[base + nx - 1];
            for (i, o) in out.iter_mut().enumerate().take(nx - 1).skip(1) {
                let c = base + i;
                *o = 6.0 * x[c]
                    - x[c - 1]
                    - x[c + 1]
                    - x[c - sy]
                    - x[c + sy]
                    - x[c - sz]
                    - x[c + sz];
            }
        });
        let offs = g.corner_offsets();
        for (s, w) in self.stencils.iter().zip(&self.screen) {
            let mut v = 0.0;
            for c in 0..8 {
                v += s.w[c] * x[s.base + offs[c]];
            }
            let v = v * w;
            for c in 0..8 {
                y[s.base + offs[c]] += v * s.w[c];
            }
        }
    }

    /// Preconditioned conjugate gradients from `x`; returns the solution and the
    /// iterations used. The vector updates are fused into two passes per iteration
    /// (the solver is memory-bound), every reduction in fixed chunks (deterministic).
    fn solve(&self, mut x: Vec<f64>, max_it: usize, tol: f64) -> (Vec<f64>, usize) {
        let n = x.len();
        let mut q = vec![0.0; n];
        self.apply(&x, &mut q);
        let mut r: Vec<f64> = self.rhs.par_iter().zip(&q).map(|(b, a)| b - a).collect();
        let b_norm = dot(&self.rhs, &self.rhs).sqrt().max(1e-300);
        let mut p: Vec<f64> = r.par_iter().zip(&self.diag).map(|(r, d)| r / d).collect();
        let mut rz = dot(&r, &p);
        let mut rr = dot(&r, &r);
        let mut it = 0;
        while it < max_it && rr.sqrt() > tol * b_norm {
            self.apply(&p, &mut q);
            let pq = dot(&p, &q);
            if pq <= 0.0 {
                break;
            }
            let a = rz / pq;
            // x += a p; r −= a q; and the sums r·D⁻¹r, r·r, in one pass.
            let partial: Vec<(f64, f64)> = x
                .par_chunks_mut(CHUNK)
                .zip(r.par_chunks_mut(CHUNK))
                .zip(
                    p.par_chunks(CHUNK)
                        .zip(q.par_chunks(CHUNK))
                        .zip(self.diag.par_chunks(CHUNK)),
                )
                .map(|((xc, rc), ((pc, qc), dc))| {
                    let (mut rz, mut rr) = (0.0, 0.0);
                    for (((x, r), (p, q)), d) in xc
                        .iter_mut()
                        .zip(rc.iter_mut())
                        .zip(pc.iter().zip(qc))
                        .zip(dc)
                    {
                        *x += a * p;
                        *r -= a * q;
                        rz += *r * *r / d;
                        rr += *r * *r;
                    }
                    (rz, rr)
                })
                .collect();
            let rz_new: f64 = partial.iter().map(|x| x.0).sum();
            rr = partial.iter().map(|x| x.1).sum();
            let beta = rz_new / rz;
            rz = rz_new;
            // p = D⁻¹ r + β p.
            p.par_iter_mut()
                .zip(r.par_iter().zip(&self.diag))
                .for_each(|(p, (r, d))| *p = r / d + beta * *p);
            it += 1;
        }
        (x, it)
    }
}

/// One sample of a level: the samples of a grid cell merged (the cell's area, the
/// area-weighted mean position, the area-weighted normal sum). Coarse levels then
/// cost as much as their grid, not as much as the cloud.
struct Sample {
    p: Vector3<f64>,
    area: f64,
    normal_area: Vector3<f64>,
}

/// Merges the points of every cell of `grid` (cells in index order: deterministic).
fn aggregate(
    grid: &Grid,
    points: &[Vector3<f64>],
    normals: &[Vector3<f64>],
    areas: &[f64],
) -> Vec<Sample> {
    let mut keyed: Vec<(usize, u32)> = points
        .par_iter()
        .enumerate()
        .map(|(i, p)| (grid.stencil(p).base, i as u32))
        .collect();
    keyed.par_sort_unstable();
    let mut out = Vec::new();
    let mut start = 0;
    while start < keyed.len() {
        let mut end = start + 1;
        while end < keyed.len() && keyed[end].0 == keyed[start].0 {
            end += 1;
        }
        let mut s = Sample {
            p: Vector3::zeros(),
            area: 0.0,
            normal_area: Vector3::zeros(),
        };
        for &(_, i) in &keyed[start..end] {
            let (i, a) = (i as usize, areas[i as usize]);
            s.p += points[i] * a;
            s.area += a;
            s.normal_area += normals[i] * a;
        }
        if s.area > 0.0 {
            s.p /= s.area;
            out.push(s);
        }
        start = end;
    }
    out
}

/// Chunk of the deterministic reductions.
const CHUNK: usize = 1 << 14;

/// Calls `f(first index, row)` for every row of nodes (x fastest) whose y and z are
/// interior, with the row's interior part only.
fn for_interior_rows(grid: &Grid, v: &mut [f64], f: impl Fn(usize, &mut [f64]) + Sync) {
    let [nx, ny, nz] = grid.dims;
    v.par_chunks_mut(nx).enumerate().for_each(|(row, out)| {
        let (j, k) = (row % ny, row / ny);
        if j == 0 || k == 0 || j == ny - 1 || k == nz - 1 || nx < 3 {
            return;
        }
        f(row * nx + 1, &mut out[1..nx - 1]);
    });
}

/// Sets every boundary node of `v` to `value`.
fn for_boundary(grid: &Grid, v: &mut [f64], value: f64) {
    let [nx, ny, nz] = grid.dims;
    v.par_chunks_mut(nx).enumerate().for_each(|(row, out)| {
        let (j, k) = (row % ny, row / ny);
        if j == 0 || k == 0 || j == ny - 1 || k == nz - 1 {
            out.iter_mut().for_each(|x| *x = value);
        } else {
            out[0] = value;
            out[nx - 1] = value;
        }
    });
}

/// Passes of the [1 2 1]/4 filter over the vector field along each axis: the splat
/// alone makes the indicator jump within two cells, too steep for the piecewise-linear
/// level set (its facets then zigzag and overstate the area by about 1.5 % at any
/// depth); two passes widen the transition to a few cells, as the quadratic B-splines
/// of Kazhdan's octree do.
const BLUR_PASSES: usize = 2;

/// One pass of the separable [1 2 1]/4 filter (zero outside the grid), row by row.
fn blur(grid: &Grid, f: &[Vector3<f64>]) -> Vec<Vector3<f64>> {
    let [nx, ny, nz] = grid.dims;
    let mut cur = f.to_vec();
    let mut next = vec![Vector3::zeros(); f.len()];
    for (axis, s) in grid.strides().into_iter().enumerate() {
        let src = &cur;
        next.par_chunks_mut(nx).enumerate().for_each(|(row, out)| {
            let (j, k) = (row % ny, row / ny);
            let base = row * nx;
            for (i, o) in out.iter_mut().enumerate() {
                let c = base + i;
                let (pos, len) = match axis {
                    0 => (i, nx),
                    1 => (j, ny),
                    _ => (k, nz),
                };
                let mut v = src[c] * 0.5;
                if pos > 0 {
                    v += src[c - s] * 0.25;
                }
                if pos + 1 < len {
                    v += src[c + s] * 0.25;
                }
                *o = v;
            }
        });
        std::mem::swap(&mut cur, &mut next);
    }
    cur
}

/// A dot product whose rounding does not depend on the threads: fixed chunks summed
/// in parallel, the partial sums added in order (rayon's own `sum` splits work
/// adaptively, which changes the last bits and so the mesh between runs).
fn dot(a: &[f64], b: &[f64]) -> f64 {
    let partial: Vec<f64> = a
        .par_chunks(CHUNK)
        .zip(b.par_chunks(CHUNK))
        .map(|(x, y)| x.iter().zip(y).map(|(x, y)| x * y).sum::<f64>())
        .collect();
    partial.iter().sum()
}

/// Trilinear prolongation of a coarse solution onto the next finer grid (boundary
/// nodes zero).
fn prolong(coarse: &Grid, x: &[f64], fine: &Grid) -> Vec<f64> {
    let [nx, ny, _] = fine.dims;
    let mut out = vec![0.0; fine.len()];
    for_interior_rows(fine, &mut out, |base, row| {
        let (j, k) = ((base / nx) % ny, base / (nx * ny));
        for (i, v) in row.iter_mut().enumerate() {
            *v = coarse.interpolate(x, &fine.position(&[i + 1, j, k]));
        }
    });
    out
}

impl Grid {
    fn stencil(&self, p: &Vector3<f64>) -> Stencil {
        let mut base = [0usize; 3];
        let mut t = [0.0; 3];
        for k in 0..3 {
            let u = ((p[k] - self.origin[k]) / self.h).clamp(0.0, (self.dims[k] - 1) as f64);
            let b = (u.floor() as usize).min(self.dims[k] - 2);
            base[k] = b;
            t[k] = u - b as f64;
        }
        let mut w = [0.0; 8];
        for (c, wc) in w.iter_mut().enumerate() {
            let fx = if c & 1 == 1 { t[0] } else { 1.0 - t[0] };
            let fy = if c & 2 == 2 { t[1] } else { 1.0 - t[1] };
            let fz = if c & 4 == 4 { t[2] } else { 1.0 - t[2] };
            *wc = fx * fy * fz;
        }
        Stencil {
            base: self.index(base),
            w,
        }
    }

    /// Trilinear interpolation of node values at `p` (clamped to the grid).
    pub fn interpolate(&self, x: &[f64], p: &Vector3<f64>) -> f64 {
        let s = self.stencil(p);
        self.corner_offsets()
            .iter()
            .zip(&s.w)
            .map(|(o, w)| w * x[s.base + o])
            .sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Points on a sphere of radius r (Fibonacci spiral) with outward normals.
    fn sphere(n: usize, r: f64) -> (Vec<Vector3<f64>>, Vec<Vector3<f64>>) {
        let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
        let mut p = Vec::new();
        let mut nn = Vec::new();
        for i in 0..n {
            let z = 1.0 - (2 * i + 1) as f64 / n as f64;
            let rr = (1.0 - z * z).sqrt();
            let phi = i as f64 * golden;
            let d = Vector3::new(rr * phi.cos(), rr * phi.sin(), z);
            p.push(d * r);
            nn.push(d);
        }
        (p, nn)
    }

    #[test]
    fn sphere_area_and_volume() {
        let r = 15.0;
        let (p, n) = sphere(40_000, r);
        let s = PoissonSettings {
            depth: 6,
            ..Default::default()
        };
        let (mesh, rep) = reconstruct(&p, &n, &s).unwrap();
        assert!(mesh.topology().is_closed(), "{:?}", mesh.topology());
        let area = mesh.area();
        let vol = mesh.volume_integrals().volume;
        let a0 = 4.0 * std::f64::consts::PI * r * r;
        let v0 = a0 * r / 3.0;
        // Measured: +0.12 % area, +6e-6 volume at depth 6.
        assert!((area / a0 - 1.0).abs() < 0.005, "area {area} vs {a0}");
        assert!((vol / v0 - 1.0).abs() < 0.001, "volume {vol} vs {v0}");
        // π r_k²/k is unbiased for random sampling; this regular spiral reads ~11 % high.
        assert!(
            (rep.sample_area / a0 - 1.0).abs() < 0.15,
            "{}",
            rep.sample_area
        );
    }

    #[test]
    fn a_given_cell_coarser_than_the_depth_sets_the_grid() {
        let r = 15.0;
        let (p, n) = sphere(40_000, r);
        let depth6 = cell_size(&p, 6, 0.1).unwrap();
        let s = PoissonSettings {
            depth: 7,
            cell: Some(1.25 * depth6),
            ..Default::default()
        };
        let (mesh, rep) = reconstruct(&p, &n, &s).unwrap();
        // The finest cell is the given one (1.25 × depth 6's), not depth 7's.
        assert!(
            (rep.cell / (1.25 * depth6) - 1.0).abs() < 1e-12,
            "{}",
            rep.cell
        );
        let a0 = 4.0 * std::f64::consts::PI * r * r;
        let area = mesh.area();
        assert!((area / a0 - 1.0).abs() < 0.01, "area {area} vs {a0}");
        // A cell finer than the depth allows is not taken: the depth bounds the memory.
        let s = PoissonSettings {
            depth: 5,
            cell: Some(depth6 / 2.0),
            ..Default::default()
        };
        let (_, rep) = reconstruct(&p, &n, &s).unwrap();
        assert!((rep.cell / cell_size(&p, 5, 0.1).unwrap() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn inward_normals_are_refused_or_inverted() {
        let (p, n) = sphere(5000, 1.0);
        let n: Vec<_> = n.iter().map(|v| -v).collect();
        let s = PoissonSettings {
            depth: 5,
            ..Default::default()
        };
        // Inverted normals make the outside the "inside": the level set is then the
        // grid box or nothing, never the sphere.
        if let Ok((mesh, _)) = reconstruct(&p, &n, &s) {
            let v = mesh.volume_integrals().volume;
            assert!(
                (v / (4.0 / 3.0 * std::f64::consts::PI) - 1.0).abs() > 0.2,
                "{v}"
            );
        }
    }

    #[test]
    fn bad_input_is_an_error() {
        let (p, n) = sphere(100, 1.0);
        let s = PoissonSettings::default();
        assert!(
            reconstruct(&p[..5], &n[..5], &s)
                .unwrap_err()
                .contains("too few")
        );
        assert!(
            reconstruct(&p, &n[..50], &s)
                .unwrap_err()
                .contains("normals")
        );
        let mut q = p.clone();
        q[3].x = f64::NAN;
        assert!(reconstruct(&q, &n, &s).unwrap_err().contains("finite"));
    }
}
