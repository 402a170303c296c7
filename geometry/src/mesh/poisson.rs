//! Screened Poisson surface reconstruction (Kazhdan & Hoppe 2013) on an adaptive
//! hierarchy of grids refined only near the surface.
//!
//! The oriented points define a vector field V (their inward normals splatted onto the
//! grid and smoothed, one unit of indicator jump per grid cell across the surface); the
//! indicator χ minimises Σ_edges (∇χ − V)² + α Σ_i wᵢ (χ(pᵢ) − ½)² with χ = 0 on the
//! grid boundary, the pᵢ the points of a cell merged into one sample, wᵢ the surface
//! area it stands for (in grid units). The first term is Poisson's equation, the second
//! the screening that pins the surface to the samples and keeps sharp features sharp.
//! The system is symmetric positive definite; it is solved coarse-to-fine (cascadic
//! conjugate gradients with a Jacobi preconditioner, as the original Poisson
//! reconstruction does), each level's solution prolonged as the start of the next.
//!
//! The coarsest level (2^(depth−5) cells) is solved on its whole grid. Each finer level
//! holds only a band of nodes ([`super::lattice`]): those within a few cells of a cell
//! with samples or of a cell that the coarser level's surface crosses (so the surface
//! is refined where it bridges a gap in the samples too), kept inside the cells the
//! coarser level holds. Away from the surface χ is smooth (0 outside, 1 inside), and
//! the coarser solution, prolonged onto the band's outer layer, is its boundary. This
//! is the octree of Kazhdan's method held level by level: nodes, memory and time grow
//! with the surface's area (about 4× per level), not with the bounding box (8× per
//! level), so depth 10 fits on a workstation. The surface is the level set at the
//! area-weighted mean of χ over the samples, extracted by marching cubes over the
//! finest band ([`super::isosurface`]).

use nalgebra::Vector3;
use rayon::prelude::*;

use super::TriMesh;
use super::collapse::collapse_short_edges;
use super::isosurface::{Grid, extract};
use super::lattice::{Lattice, NONE, cube_corners};
use crate::cloud::kdtree::KdTree;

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
    /// Half-width of the band of a fine level, in its cells: nodes within this many
    /// cells of a cell with samples or of one the coarser surface crosses are solved
    /// for. The vector field's support (splat and blur) reaches 3 cells beyond the
    /// samples and its divergence 4, so 5 holds all of it; beyond the band the
    /// coarser solution stands.
    pub band: usize,
    /// Passes of the [1 2 1]/4 filter over the vector field along each axis; a
    /// fraction is one pass of the filter [a, 1 − 2a, a] with a = ¼ × the fraction
    /// (the variance of a pass scales with it). See [`FILTER_PASSES`] and
    /// [`super::depth::filter_passes`]. Where many passes widen the field beyond the
    /// band, the band widens with them.
    pub filter_passes: f64,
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
            band: 5,
            filter_passes: FILTER_PASSES,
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
    /// The levels, coarse to fine: how many nodes each held.
    pub levels: Vec<LevelReport>,
    /// Bytes of the solver's arrays at their largest (one level being solved and the
    /// coarser one it starts from), computed from their lengths: it follows the band,
    /// not the bounding box.
    pub peak_bytes: usize,
    /// The band's half-width used, in cells (the setting, or wider for many filter
    /// passes).
    pub band: usize,
    /// The filter passes applied.
    pub filter_passes: f64,
    /// Edges shorter than [`COLLAPSE_CELLS`] cells collapsed after the extraction.
    pub collapsed_edges: usize,
}

/// Edges of the extracted surface shorter than this many cells are collapsed (where
/// the surface stays a closed manifold): marching cubes' crossings within a hundredth of
/// a cell of one grid node, whose faces have next to no area.
pub const COLLAPSE_CELLS: f64 = 0.01;

/// The size of one level of the cascade.
#[derive(Clone, Debug, PartialEq)]
pub struct LevelReport {
    /// The level: its grid has 2^depth cells along the largest extent.
    pub depth: u32,
    /// Nodes held: the unknowns and the boundary layer around them.
    pub nodes: usize,
    /// Unknowns solved for.
    pub unknowns: usize,
    /// Nodes of the level's whole grid (what a regular grid would hold).
    pub grid_nodes: usize,
}

/// Reconstructs a closed surface from points with outward normals.
pub fn reconstruct(
    points: &[Vector3<f64>],
    normals: &[Vector3<f64>],
    settings: &PoissonSettings,
) -> Result<(TriMesh, PoissonReport), String> {
    reconstruct_with(&KdTree::new(points), normals, settings)
}

/// [`reconstruct`] of the points of `tree` (a caller that has already built it, for
/// the noise estimate, saves building it again for the sample areas).
pub fn reconstruct_with(
    tree: &KdTree,
    normals: &[Vector3<f64>],
    settings: &PoissonSettings,
) -> Result<(TriMesh, PoissonReport), String> {
    let points = tree.points();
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
    let areas = sample_areas(tree, settings.density_neighbours.max(3));
    tracing::info!(
        "poisson: sample areas {:.2} s",
        clock.elapsed().as_secs_f64()
    );
    let levels = Levels::new(points, settings)?;
    let passes = settings.filter_passes.clamp(0.0, MAX_FILTER_PASSES);
    // The field reaches the splat's cell and one more per pass, but all except a
    // binomial tail below 0.3 % lies within three of its standard deviations
    // (√(1/6 + passes/2) cells); with its divergence and a cell to spare, the band
    // holds that (5 cells up to 1⅔ passes, 9 at 8).
    let sigma = (SPLAT_VARIANCE + PASS_VARIANCE * passes).sqrt();
    let band = settings.band.max(2 + (3.0 * sigma).ceil() as usize);
    let mut iterations = Vec::new();
    let mut reports = Vec::new();
    let mut peak_bytes = 0usize;
    let mut level: Option<Level> = None;
    let oriented = Oriented {
        points,
        normals: &normals,
        areas: &areas,
    };
    for depth in levels.depths() {
        let grid = levels.grid(depth);
        let samples = aggregate(&grid, points, &areas);
        let mut fine = Level::layout(grid, level.as_ref(), &samples, band)?;
        let system = System::assemble(&fine, &oriented, &samples, settings.screening, passes);
        // An upper bound of the level's arrays while it is solved (the level's values
        // and the six vectors of the solve, the neighbours, the flags, and the field
        // of the assembly as if it were still held), the stencils (the screening's and a
        // batch of the splat's), and what the coarser level keeps until this one is
        // laid out.
        let held = fine.nodes.len() * (7 * 8 + 24 + 1 + 24)
            + system.stencils.len() * (std::mem::size_of::<Stencil>() + 8)
            + SPLAT_BATCH * std::mem::size_of::<Option<Stencil>>()
            + fine.nodes.bytes()
            + fine.unknowns.bytes()
            + level.as_ref().map_or(0, Level::kept_bytes);
        peak_bytes = peak_bytes.max(held);
        let assembled = clock.elapsed().as_secs_f64();
        let start = fine.x.clone();
        let (sol, it) = system.solve(start, settings.max_iterations, settings.tolerance);
        drop(system);
        fine.x = sol;
        fine.iso = fine.mean_at(&samples);
        tracing::info!(
            "poisson: level {depth} {:?}: {} of {} nodes held, assembled at {assembled:.2} s, {it} iterations, solved at {:.2} s",
            fine.grid.dims,
            fine.nodes.len(),
            fine.grid.len(),
            clock.elapsed().as_secs_f64()
        );
        iterations.push(it);
        reports.push(fine.report(depth));
        level = Some(fine);
    }
    let fine = level.ok_or("no grid level")?;
    let system_weights: f64 = areas.iter().sum();
    let iso = fine.iso;
    let mesh = extract(&fine.grid, &fine.nodes, &fine.neighbours, &fine.x, iso);
    // Crossings close to one grid node make slivers of no area: their edges go.
    let (mesh, collapsed_edges) = collapse_short_edges(&mesh, COLLAPSE_CELLS * fine.grid.h);
    tracing::info!(
        "poisson: extracted {} faces ({collapsed_edges} sliver edges collapsed) at {:.2} s",
        mesh.faces.len(),
        clock.elapsed().as_secs_f64()
    );
    if mesh.faces.is_empty() {
        return Err("the indicator has no level set: are the normals oriented outwards?".into());
    }
    let report = PoissonReport {
        collapsed_edges,
        grid: fine.grid.dims,
        cell: fine.grid.h,
        iterations,
        isovalue: iso,
        sample_area: system_weights,
        levels: reports,
        peak_bytes,
        band,
        filter_passes: passes,
    };
    Ok((mesh, report))
}

/// The area each sample stands for, π r² / k with r the distance to its k-th
/// neighbour: for a locally uniform sampling of density σ, E[π r_k²] = k / σ.
fn sample_areas(tree: &KdTree, k: usize) -> Vec<f64> {
    tree.map_points(|p| {
        let nn = tree.nearest(p, k + 1);
        let r2 = nn.last().map(|x| x.1).unwrap_or(0.0);
        std::f64::consts::PI * r2 / k as f64
    })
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

/// One level of the cascade: the nodes it holds, which of them are unknowns, and its
/// solution. The coarsest level holds every node of its grid (the boundary fixed at 0);
/// finer ones hold a band around the surface: nodes within [`PoissonSettings::band`]
/// cells of a cell with samples or of a cell the coarser level's surface crosses, inside
/// the cells the coarser level holds. The band's outer layer (`active` false) keeps
/// the coarser solution, prolonged: a Dirichlet boundary for the finer solve.
struct Level {
    grid: Grid,
    /// The held nodes: the unknowns and one layer around them.
    nodes: Lattice,
    /// The unknowns.
    unknowns: Lattice,
    active: Vec<bool>,
    neighbours: Vec<[u32; 6]>,
    x: Vec<f64>,
    iso: f64,
}

impl Level {
    /// Chooses the nodes of `grid`'s level from the samples and the coarser level.
    fn layout(
        grid: Grid,
        coarse: Option<&Level>,
        samples: &[Sample],
        band: usize,
    ) -> Result<Level, String> {
        let dims = grid.dims;
        let interior = Lattice::boxed(dims, [1; 3], dims.map(|n| n.saturating_sub(1)))?;
        let (nodes, unknowns) = match coarse {
            None => (Lattice::boxed(dims, [0; 3], dims)?, interior),
            Some(c) => {
                let mut seeds: Vec<[u32; 3]> = samples
                    .iter()
                    .map(|s| grid.coords(s.cell).map(|v| v as u32))
                    .collect();
                for cell in c.crossed_cells() {
                    for d in 0..8u32 {
                        seeds.push([0, 1, 2].map(|k| 2 * cell[k] + ((d >> k) & 1)));
                    }
                }
                let near = Lattice::of_cells(dims, &seeds)?
                    .dilate(band)?
                    .intersect(&interior)?;
                // Inside the cells whose corners the coarser level holds, one node in
                // from their edge: every node the band holds can then be prolonged.
                let solved = c.nodes.cells()?.upsample(dims)?.erode(1)?;
                let unknowns = near.intersect(&solved)?;
                (unknowns.dilate(1)?, unknowns)
            }
        };
        let active = nodes.members(&unknowns);
        let neighbours = nodes.neighbours();
        if let Some(i) = (0..nodes.len()).find(|&i| active[i] && neighbours[i].contains(&NONE)) {
            return Err(format!(
                "internal: unknown {i} of the band lacks a neighbour"
            ));
        }
        // The start (unknowns) and the boundary values (the rest): the coarser solution.
        let x = match coarse {
            None => vec![0.0; nodes.len()],
            Some(c) => nodes.map_rows(|y, z| {
                nodes
                    .row(y, z)
                    .map(|(_, x)| c.prolonged([x as usize, y, z]))
                    .collect()
            }),
        };
        Ok(Level {
            grid,
            nodes,
            unknowns,
            active,
            neighbours,
            x,
            iso: 0.0,
        })
    }

    /// The value at node `n` of the next finer grid: the mean of the one, two, four or
    /// eight nodes of this level that it lies between (trilinear at midpoints).
    fn prolonged(&self, n: [usize; 3]) -> f64 {
        let (mut sum, mut count) = (0.0, 0u32);
        for d in 0..8usize {
            if (0..3).any(|k| (d >> k) & 1 == 1 && n[k].is_multiple_of(2)) {
                continue;
            }
            let c = [0, 1, 2].map(|k| n[k] / 2 + ((d >> k) & 1));
            if let Some(p) = self.nodes.find(c[0], c[1], c[2]) {
                sum += self.x[p as usize];
                count += 1;
            }
        }
        if count == 0 {
            0.0
        } else {
            sum / f64::from(count)
        }
    }

    /// The cells (lowest corners) whose eight corners are held and straddle the level.
    fn crossed_cells(&self) -> Vec<[u32; 3]> {
        let above = |p: u32| self.x[p as usize] > self.iso;
        self.nodes.map_rows(|y, z| {
            self.nodes
                .row(y, z)
                .filter_map(|(pos, x)| {
                    let c = cube_corners(&self.neighbours, pos)?;
                    let up = c.iter().filter(|&&q| above(q)).count();
                    (up != 0 && up != 8).then_some([x, y as u32, z as u32])
                })
                .collect()
        })
    }

    /// Bytes of the tables kept after the level is solved.
    fn kept_bytes(&self) -> usize {
        self.nodes.bytes() + self.unknowns.bytes() + self.nodes.len() * (1 + 24 + 8)
    }

    /// What the report says of the level.
    fn report(&self, depth: u32) -> LevelReport {
        LevelReport {
            depth,
            nodes: self.nodes.len(),
            unknowns: self.unknowns.len(),
            grid_nodes: self.grid.len(),
        }
    }
}

/// Trilinear weights of a point: the held positions of its cell's corners and the
/// eight weights.
#[derive(Clone, Copy)]
struct Stencil {
    corners: [u32; 8],
    w: [f64; 8],
}

/// The linear system (G + α S) χ = b of one level: on the unknowns the 7-point
/// Laplacian and the screening, on the boundary layer the identity (its right-hand
/// side the boundary value, so the conjugate gradients never change it).
struct System<'l> {
    level: &'l Level,
    rhs: Vec<f64>,
    stencils: Vec<Stencil>,
    /// α · wᵢ of every sample.
    screen: Vec<f64>,
    diag: Vec<f64>,
}

impl<'l> System<'l> {
    fn assemble(
        level: &'l Level,
        oriented: &Oriented,
        samples: &[Sample],
        alpha: f64,
        filter_passes: f64,
    ) -> System<'l> {
        let n = level.nodes.len();
        let grid = &level.grid;
        let h2 = grid.h * grid.h;
        let nb = &level.neighbours;
        // Vector field at the nodes: V = −Σ nᵢ (aᵢ/h²) φ(pᵢ) in grid units, so that χ
        // drops by one across the surface (inside 1, outside 0). Splatted from every
        // point, not from the merged samples of a cell: where the normals turn inside
        // a cell (edges, corners), one splat at the merged position loses how they are
        // spread, and the edges come out rounder (the benchmark cube's area −0.49 %
        // that way, −0.44 % this way; docs/geometry.md).
        let mut field = vec![Vector3::zeros(); n];
        // The stencils of a batch in parallel, added in the points' order (the sums do
        // not depend on the threads).
        let count = oriented.points.len();
        for start in (0..count).step_by(SPLAT_BATCH) {
            let end = (start + SPLAT_BATCH).min(count);
            let stencils: Vec<Option<Stencil>> = oriented.points[start..end]
                .par_iter()
                .map(|p| level.stencil(p))
                .collect();
            for (i, st) in (start..end).zip(stencils) {
                let Some(st) = st else { continue };
                let v = oriented.normals[i] * (-oriented.areas[i] / h2);
                for c in 0..8 {
                    field[st.corners[c] as usize] += v * st.w[c];
                }
            }
        }
        field = filter(nb, field, filter_passes);
        // b_a = Σ_k (V_edge(a−e_k, a) − V_edge(a, a+e_k)), edge values the mean of the
        // two nodes' components: the adjoint of the forward-difference gradient.
        let mut rhs: Vec<f64> = (0..n)
            .into_par_iter()
            .map(|c| {
                if !level.active[c] {
                    return level.x[c];
                }
                let mut acc = 0.0;
                for k in 0..3 {
                    let (lo, hi) = (nb[c][2 * k] as usize, nb[c][2 * k + 1] as usize);
                    acc += 0.5 * (field[lo][k] + field[c][k]);
                    acc -= 0.5 * (field[c][k] + field[hi][k]);
                }
                acc
            })
            .collect();
        drop(field);
        let (stencils, kept): (Vec<Stencil>, Vec<&Sample>) = samples
            .iter()
            .filter_map(|s| level.stencil(&s.p).map(|st| (st, s)))
            .unzip();
        let screen: Vec<f64> = kept.iter().map(|s| alpha * s.area / h2).collect();
        let mut diag: Vec<f64> = level
            .active
            .iter()
            .map(|&a| if a { 6.0 } else { 1.0 })
            .collect();
        for (st, w) in stencils.iter().zip(&screen) {
            for c in 0..8 {
                let p = st.corners[c] as usize;
                if level.active[p] {
                    rhs[p] += w * 0.5 * st.w[c];
                    diag[p] += w * st.w[c] * st.w[c];
                }
            }
        }
        System {
            level,
            rhs,
            stencils,
            screen,
            diag,
        }
    }

    /// y = (G + α S) x on the unknowns; the identity on the boundary layer.
    fn apply(&self, x: &[f64], y: &mut [f64]) {
        let (active, nb) = (&self.level.active, &self.level.neighbours);
        y.par_chunks_mut(CHUNK)
            .enumerate()
            .for_each(|(chunk, out)| {
                for (k, o) in out.iter_mut().enumerate() {
                    let c = chunk * CHUNK + k;
                    *o = if active[c] {
                        let n = &nb[c];
                        6.0 * x[c]
                            - x[n[0] as usize]
                            - x[n[1] as usize]
                            - x[n[2] as usize]
                            - x[n[3] as usize]
                            - x[n[4] as usize]
                            - x[n[5] as usize]
                    } else {
                        x[c]
                    };
                }
            });
        for (s, w) in self.stencils.iter().zip(&self.screen) {
            let mut v = 0.0;
            for c in 0..8 {
                v += s.w[c] * x[s.corners[c] as usize];
            }
            let v = v * w;
            for c in 0..8 {
                let p = s.corners[c] as usize;
                if active[p] {
                    y[p] += v * s.w[c];
                }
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
        // The unknowns' part of b: the boundary rows hold values, not sources.
        let b_active: Vec<f64> = self
            .rhs
            .par_iter()
            .zip(&self.level.active)
            .map(|(b, &a)| if a { *b } else { 0.0 })
            .collect();
        let b_norm = dot(&b_active, &b_active).sqrt().max(1e-300);
        drop(b_active);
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

/// The oriented points of a reconstruction: positions, unit outward normals, and the
/// area each stands for.
struct Oriented<'a> {
    points: &'a [Vector3<f64>],
    normals: &'a [Vector3<f64>],
    areas: &'a [f64],
}

/// One sample of a level: the points of a grid cell merged (the cell's area and the
/// area-weighted mean position), for the screening, the band's seeds and the level
/// of χ. Their screening then costs as much as the level's cells with points, not as
/// much as the cloud.
struct Sample {
    /// The cell's index in the level's grid.
    cell: usize,
    p: Vector3<f64>,
    area: f64,
}

/// Merges the points of every cell of `grid` (cells in index order: deterministic).
fn aggregate(grid: &Grid, points: &[Vector3<f64>], areas: &[f64]) -> Vec<Sample> {
    let mut keyed: Vec<(usize, u32)> = points
        .par_iter()
        .enumerate()
        .map(|(i, p)| (grid.index(grid.locate(p).0), i as u32))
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
            cell: keyed[start].0,
            p: Vector3::zeros(),
            area: 0.0,
        };
        for &(_, i) in &keyed[start..end] {
            let (i, a) = (i as usize, areas[i as usize]);
            s.p += points[i] * a;
            s.area += a;
        }
        if s.area > 0.0 {
            s.p /= s.area;
            out.push(s);
        }
        start = end;
    }
    out
}

/// Points whose splat stencils are found at once (7 MB of stencils).
const SPLAT_BATCH: usize = 1 << 16;

/// Chunk of the deterministic reductions.
const CHUNK: usize = 1 << 14;

/// Passes of the [1 2 1]/4 filter over the vector field along each axis where nothing
/// else decides (a given `filter_passes`, or the noise rule at the resolution it asks
/// for, [`super::depth::filter_passes`]). The splat alone makes the indicator jump
/// within two cells; the filter widens the transition, as the quadratic B-splines of
/// Kazhdan's octree do, which smooths noise but rounds edges. Chosen on the perturbed
/// stations (tests/station.rs) at the resolution the noise rule asks for: their worst
/// area error was 0.73 % with one pass, 0.84 % with two and 1.27 % with none (the
/// noisy sphere).
pub const FILTER_PASSES: f64 = 1.0;

/// Variance of the trilinear splat (a hat function, per axis), in cells².
pub const SPLAT_VARIANCE: f64 = 1.0 / 6.0;

/// Variance of one [1 2 1]/4 pass of the filter, in cells².
pub const PASS_VARIANCE: f64 = 0.5;

/// Most passes a reconstruction applies (the band, and so the memory, grows by a cell
/// per pass).
pub const MAX_FILTER_PASSES: f64 = 8.0;

/// `passes` passes of the filter over the held nodes: whole [1 2 1]/4 passes, then
/// the fraction left as one pass of [a, 1 − 2a, a], a = ¼ × the fraction.
fn filter(nb: &[[u32; 6]], mut field: Vec<Vector3<f64>>, passes: f64) -> Vec<Vector3<f64>> {
    let whole = passes.floor();
    for _ in 0..whole as usize {
        field = blur(nb, &field, 0.25);
    }
    let rest = passes - whole;
    if rest > 1e-9 {
        field = blur(nb, &field, 0.25 * rest);
    }
    field
}

/// One pass of the separable filter [a, 1 − 2a, a] over the held nodes (zero beyond
/// them: the band holds the whole support of the field, see [`PoissonSettings::band`]).
fn blur(nb: &[[u32; 6]], f: &[Vector3<f64>], a: f64) -> Vec<Vector3<f64>> {
    let mut cur = f.to_vec();
    let mut next = vec![Vector3::zeros(); f.len()];
    for axis in 0..3 {
        let src = &cur;
        next.par_chunks_mut(CHUNK)
            .enumerate()
            .for_each(|(chunk, out)| {
                for (k, o) in out.iter_mut().enumerate() {
                    let c = chunk * CHUNK + k;
                    let mut v = src[c] * (1.0 - 2.0 * a);
                    for d in [2 * axis, 2 * axis + 1] {
                        let q = nb[c][d];
                        if q != NONE {
                            v += src[q as usize] * a;
                        }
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

impl Grid {
    /// The lowest corner of the cell holding `p` (clamped to the grid) and the
    /// position of `p` in it, per axis in [0, 1].
    fn locate(&self, p: &Vector3<f64>) -> ([usize; 3], [f64; 3]) {
        let mut base = [0usize; 3];
        let mut t = [0.0; 3];
        for k in 0..3 {
            let u = ((p[k] - self.origin[k]) / self.h).clamp(0.0, (self.dims[k] - 1) as f64);
            let b = (u.floor() as usize).min(self.dims[k] - 2);
            base[k] = b;
            t[k] = u - b as f64;
        }
        (base, t)
    }
}

impl Level {
    /// The trilinear stencil of `p`, if its cell's corners are all held.
    fn stencil(&self, p: &Vector3<f64>) -> Option<Stencil> {
        let (base, t) = self.grid.locate(p);
        let pos = self.nodes.find(base[0], base[1], base[2])?;
        let corners = cube_corners(&self.neighbours, pos)?;
        let mut w = [0.0; 8];
        for (c, wc) in w.iter_mut().enumerate() {
            let fx = if c & 1 == 1 { t[0] } else { 1.0 - t[0] };
            let fy = if c & 2 == 2 { t[1] } else { 1.0 - t[1] };
            let fz = if c & 4 == 4 { t[2] } else { 1.0 - t[2] };
            *wc = fx * fy * fz;
        }
        Some(Stencil { corners, w })
    }

    /// The area-weighted mean of the solution at the samples.
    fn mean_at(&self, samples: &[Sample]) -> f64 {
        let (mut sum, mut weight) = (0.0, 0.0);
        for s in samples {
            if let Some(st) = self.stencil(&s.p) {
                let v: f64 = (0..8)
                    .map(|c| st.w[c] * self.x[st.corners[c] as usize])
                    .sum();
                sum += s.area * v;
                weight += s.area;
            }
        }
        if weight > 0.0 { sum / weight } else { 0.0 }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A pass of the filter has variance ½ cell² along each axis, and a fraction of a
    /// pass that fraction of it; the field's sum is kept (the support stays inside).
    #[test]
    fn filter_variance_is_half_a_cell_squared_per_pass() {
        let dims = [21, 21, 21];
        let lat = Lattice::boxed(dims, [0; 3], dims).unwrap();
        let nb = lat.neighbours();
        let centre = lat.find(10, 10, 10).unwrap() as usize;
        for passes in [0.0, 0.3, 1.0, 2.6, 5.0] {
            let mut f = vec![Vector3::zeros(); lat.len()];
            f[centre] = Vector3::new(1.0, 2.0, -1.0);
            let g = filter(&nb, f, passes);
            let (mut sum, mut var) = (Vector3::zeros(), [0.0; 3]);
            for z in 0..21 {
                for y in 0..21 {
                    for x in 0..21 {
                        let v = g[lat.find(x, y, z).unwrap() as usize];
                        sum += v;
                        for (k, c) in [x, y, z].into_iter().enumerate() {
                            var[k] += v.x * (c as f64 - 10.0).powi(2);
                        }
                    }
                }
            }
            assert!(
                (sum - Vector3::new(1.0, 2.0, -1.0)).norm() < 1e-12,
                "{passes}: {sum:?}"
            );
            for v in var {
                assert!(
                    (v - 0.5 * passes).abs() < 1e-12,
                    "{passes} passes: variance {v}"
                );
            }
        }
    }

    /// Many filter passes widen the band with the field: three standard deviations of
    /// the splat and the passes, plus two cells.
    #[test]
    fn the_band_widens_with_many_filter_passes() {
        let (p, n) = sphere(4000, 1.0);
        for (passes, band) in [(0.0, 5), (1.0, 5), (4.0, 7), (8.0, 9)] {
            let s = PoissonSettings {
                depth: 5,
                filter_passes: passes,
                ..Default::default()
            };
            let (_, rep) = reconstruct(&p, &n, &s).unwrap();
            assert_eq!((rep.band, rep.filter_passes), (band, passes));
        }
    }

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

    /// Points on the surface of an axis-aligned cube of side 2a, on a regular lattice
    /// of `m` × `m` per face, with outward normals.
    fn cube(m: usize, a: f64) -> (Vec<Vector3<f64>>, Vec<Vector3<f64>>) {
        let (mut p, mut nn) = (Vec::new(), Vec::new());
        for axis in 0..3 {
            for sign in [-1.0, 1.0] {
                for i in 0..m {
                    for j in 0..m {
                        let u = -a + 2.0 * a * (i as f64 + 0.5) / m as f64;
                        let v = -a + 2.0 * a * (j as f64 + 0.5) / m as f64;
                        let mut q = Vector3::zeros();
                        q[axis] = sign * a;
                        q[(axis + 1) % 3] = u;
                        q[(axis + 2) % 3] = v;
                        p.push(q);
                        nn.push(Vector3::ith(axis, sign));
                    }
                }
            }
        }
        (p, nn)
    }

    #[test]
    fn the_band_gives_the_whole_grid_solution_with_a_fraction_of_its_nodes() {
        let (p, n) = sphere(40_000, 15.0);
        let run = |band: usize| {
            let s = PoissonSettings {
                depth: 7,
                band,
                ..Default::default()
            };
            reconstruct(&p, &n, &s).unwrap()
        };
        let (banded, rb) = run(5);
        // A band wider than the grid holds every node: the regular-grid solver.
        let (whole, rw) = run(1000);
        let finest = |r: &PoissonReport| r.levels.last().unwrap().clone();
        assert_eq!(finest(&rw).nodes, finest(&rw).grid_nodes);
        let share = finest(&rb).nodes as f64 / finest(&rb).grid_nodes as f64;
        assert!(share < 0.5, "the band holds {share} of the finest grid");
        assert!(
            rb.peak_bytes < rw.peak_bytes / 2,
            "{} {}",
            rb.peak_bytes,
            rw.peak_bytes
        );
        assert!(banded.topology().is_closed(), "{:?}", banded.topology());
        // Measured: area and volume agree to 1e-6.
        let rel = |a: f64, b: f64| (a / b - 1.0).abs();
        assert!(rel(banded.area(), whole.area()) < 1e-4);
        let vol = |m: &TriMesh| m.volume_integrals().volume;
        assert!(rel(vol(&banded), vol(&whole)) < 1e-4);
    }

    #[test]
    fn held_nodes_grow_with_the_area_not_the_volume() {
        let (p, n) = sphere(60_000, 15.0);
        let finest = |depth: u32| {
            let s = PoissonSettings {
                depth,
                ..Default::default()
            };
            let (mesh, rep) = reconstruct(&p, &n, &s).unwrap();
            let a0 = 4.0 * std::f64::consts::PI * 225.0;
            assert!((mesh.area() / a0 - 1.0).abs() < 0.005, "depth {depth}");
            rep.levels.last().unwrap().clone()
        };
        let (d7, d8) = (finest(7), finest(8));
        let grid_ratio = d8.grid_nodes as f64 / d7.grid_nodes as f64;
        let held_ratio = d8.nodes as f64 / d7.nodes as f64;
        assert!(grid_ratio > 7.5, "{grid_ratio}");
        // A band of fixed width in cells around a surface: 4× per level, less the
        // band's own thickness relative to the radius.
        assert!((3.0..5.0).contains(&held_ratio), "{held_ratio}");
    }

    #[test]
    fn a_gap_in_the_samples_is_refined_and_closed() {
        // No samples on the cap z > 0.8 r: the surface there comes from the coarse
        // levels alone and must still be refined, closed and near the sphere.
        let r = 15.0;
        let (p, n) = sphere(40_000, r);
        let (p, n): (Vec<_>, Vec<_>) = p.into_iter().zip(n).filter(|(q, _)| q.z < 0.8 * r).unzip();
        let s = PoissonSettings {
            depth: 7,
            ..Default::default()
        };
        let (mesh, _) = reconstruct(&p, &n, &s).unwrap();
        assert!(mesh.topology().is_closed(), "{:?}", mesh.topology());
        let top = mesh.vertices.iter().map(|v| v.z).fold(f64::MIN, f64::max);
        // The cap of height 0.2 r closes smoothly: its top is within it.
        assert!(top > 0.8 * r && top < 1.05 * r, "top {top}");
        let v0 = 4.0 / 3.0 * std::f64::consts::PI * r.powi(3);
        let v = mesh.volume_integrals().volume;
        assert!((v / v0 - 1.0).abs() < 0.05, "{v} vs {v0}");
    }

    #[test]
    fn cube_faces_sit_where_the_samples_are() {
        let a = 10.0;
        let (p, n) = cube(120, a);
        let s = PoissonSettings {
            depth: 7,
            ..Default::default()
        };
        let (mesh, _) = reconstruct(&p, &n, &s).unwrap();
        assert!(mesh.topology().is_closed(), "{:?}", mesh.topology());
        let area = mesh.area();
        let vol = mesh.volume_integrals().volume;
        let (a0, v0) = (24.0 * a * a, 8.0 * a * a * a);
        // The edges and corners round off over a cell or two: a little area and
        // volume are lost, nothing is gained.
        assert!((area / a0 - 1.0).abs() < 0.01, "area {area} vs {a0}");
        assert!((vol / v0 - 1.0).abs() < 0.005, "volume {vol} vs {v0}");
    }

    #[test]
    fn denser_points_do_not_round_the_edges_more() {
        // Each point is splatted on its own, so the two faces' normals stay apart in the
        // cells along an edge however many points share a cell. (Splatted at their
        // merged position, both normals sat inside the solid, and the edges rounded
        // more as the points got denser: 0.964, 0.953, 0.980 cells below.) A cube rounded
        // with radius r loses the area (2 − π/2) r · 24 a of its 12 edges of length 2a.
        let a = 10.0;
        let s = PoissonSettings {
            depth: 6,
            filter_passes: 0.0,
            ..Default::default()
        };
        let mut last = f64::INFINITY;
        // 1.8, 3.6 and 5.4 points per cell along each axis.
        for m in [96, 192, 288] {
            let (p, n) = cube(m, a);
            let (mesh, rep) = reconstruct(&p, &n, &s).unwrap();
            let lost = 24.0 * a * a - mesh.area();
            let radius = lost / ((2.0 - std::f64::consts::FRAC_PI_2) * 24.0 * a) / rep.cell;
            assert!(
                radius > 0.0 && radius < 1.0 && radius <= last + 0.002,
                "{m} points along an edge: radius {radius} cells after {last}"
            );
            last = radius;
        }
    }
}
