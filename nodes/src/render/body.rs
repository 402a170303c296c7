//! A mesh prepared for silhouettes: centred on its centre of volume (the body frame
//! of the simulator's truth and of the orientations), with its edge table, and the
//! projections every renderer here uses (orthographic along a view, and through a
//! pinhole).

use nalgebra::{Matrix3, Vector3};

use super::mask::Mask;
use super::raster::{
    EdgeTable, Scratch, for_each_span, rasterize, rasterize_faces, refill_shifted, trace_contour,
};
use crate::mesh::TriMesh;

/// A mesh ready to be rendered as silhouettes.
pub struct SilhouetteBody {
    /// The mesh, translated so that `centre` is the origin.
    pub mesh: TriMesh,
    /// Contour edges for closed meshes; `None` fills every face (open meshes).
    table: Option<EdgeTable>,
    /// The centre in the mesh file's coordinates: centre of volume of a closed mesh,
    /// area-weighted centre of the faces otherwise.
    pub centre: Vector3<f64>,
    /// Largest distance of a vertex from the centre.
    pub radius: f64,
    /// Whether the mesh is closed and consistently oriented.
    pub closed: bool,
}

/// Where a mesh's body frame lies and how far it reaches: what a [`SilhouetteBody`]
/// is centred and sized by, without its edge table.
#[derive(Clone, Copy, Debug)]
pub struct Extent {
    /// The centre in the mesh file's coordinates: centre of volume of a closed mesh,
    /// area-weighted centre of the faces otherwise.
    pub centre: Vector3<f64>,
    /// Largest distance of a vertex from the centre.
    pub radius: f64,
    /// Whether the mesh is closed and consistently oriented.
    pub closed: bool,
    /// Whether silhouettes come from the contour edges (closed, positive volume).
    contours: bool,
}

impl Extent {
    /// The extent of `mesh`; refuses meshes with no faces, bad indices or non-finite
    /// vertices.
    pub fn of(mesh: &TriMesh) -> Result<Extent, String> {
        Extent::with_centred(mesh).map(|(e, _)| e)
    }

    /// The extent and the mesh moved so that its centre is the origin.
    fn with_centred(mesh: &TriMesh) -> Result<(Extent, TriMesh), String> {
        if mesh.faces.is_empty() {
            return Err("the mesh has no faces".into());
        }
        let n = mesh.vertices.len();
        if let Some(f) = mesh
            .faces
            .iter()
            .position(|f| f.iter().any(|&i| i as usize >= n))
        {
            return Err(format!(
                "face {f} refers to a vertex beyond the {n} vertices"
            ));
        }
        if let Some(v) = mesh
            .vertices
            .iter()
            .position(|v| !v.iter().all(|c| c.is_finite()))
        {
            return Err(format!("vertex {v} is not finite"));
        }
        let closed = mesh.topology().is_closed();
        let integrals = mesh.volume_integrals();
        let centre = if closed && integrals.volume > 0.0 {
            integrals.centroid
        } else {
            let (mut sum, mut total) = (Vector3::zeros(), 0.0);
            for f in &mesh.faces {
                let [a, b, c] = mesh.triangle(f);
                let w = (b - a).cross(&(c - a)).norm();
                sum += (a + b + c) * (w / 3.0);
                total += w;
            }
            if total > 0.0 {
                sum / total
            } else {
                Vector3::zeros()
            }
        };
        let mut centred = mesh.clone();
        centred.translate(&-centre);
        let radius = centred.radius();
        if radius.is_nan() || radius <= 0.0 {
            return Err("the mesh has no extent".into());
        }
        let extent = Extent {
            centre,
            radius,
            closed,
            contours: closed && integrals.volume > 0.0,
        };
        Ok((extent, centred))
    }
}

impl SilhouetteBody {
    /// Prepares `mesh`; refuses meshes with no faces, bad indices or non-finite vertices.
    pub fn new(mesh: &TriMesh) -> Result<SilhouetteBody, String> {
        let (extent, centred) = Extent::with_centred(mesh)?;
        let table = extent.contours.then(|| EdgeTable::new(&centred));
        Ok(SilhouetteBody {
            mesh: centred,
            table,
            centre: extent.centre,
            radius: extent.radius,
            closed: extent.closed,
        })
    }

    /// The same body (centre, radius: the body frame and the bank's pixel size) drawn
    /// from `mesh`, given in the body frame: a simplified copy of this body's mesh.
    pub fn with_mesh(&self, mesh: TriMesh) -> SilhouetteBody {
        let table = EdgeTable::new(&mesh);
        let closed = table.is_cycle() && mesh.volume_integrals().volume > 0.0;
        SilhouetteBody {
            table: closed.then_some(table),
            mesh,
            centre: self.centre,
            radius: self.radius,
            closed,
        }
    }

    /// Whether silhouettes come from the contour edges (closed meshes) rather than
    /// from filling every face.
    pub fn uses_contours(&self) -> bool {
        self.table.is_some()
    }

    /// The silhouette of the mesh whose vertices project to `pts` (pixel coordinates).
    pub fn draw(&self, pts: &[[f64; 2]], mask: &mut Mask, scratch: &mut Scratch) {
        match &self.table {
            Some(t) => rasterize(t, &self.mesh.faces, pts, mask, scratch),
            None => rasterize_faces(&self.mesh.faces, pts, mask),
        }
    }

    /// For a closed mesh, traces the contour of the mesh whose vertices project to
    /// `pts` into `scratch`, for [`raster::for_each_span`](super::raster::for_each_span),
    /// and returns true. An open mesh has no contour to trace: false, and it must be
    /// drawn with [`draw`](Self::draw).
    pub fn trace(&self, pts: &[[f64; 2]], scratch: &mut Scratch) -> bool {
        match &self.table {
            Some(t) => {
                trace_contour(t, &self.mesh.faces, pts, scratch);
                true
            }
            None => false,
        }
    }

    /// The silhouette of the last [`draw`](Self::draw) (with the same `pts` and
    /// `scratch`) moved by `shift` pixels; `pts` are moved too. For closed meshes only
    /// the contour is scanned again.
    pub fn redraw_shifted(
        &self,
        pts: &mut [[f64; 2]],
        shift: [f64; 2],
        mask: &mut Mask,
        scratch: &mut Scratch,
    ) {
        for p in pts.iter_mut() {
            p[0] += shift[0];
            p[1] += shift[1];
        }
        match &self.table {
            Some(_) => refill_shifted(scratch, shift, mask),
            None => rasterize_faces(&self.mesh.faces, pts, mask),
        }
    }

    /// Pixel positions of the vertices seen orthographically: body-frame vertex X goes
    /// to ((R X)·x̂, (R X)·ŷ) / `pixel_m` + `offset`, where R turns the body into the
    /// camera frame (rows: image x, image y, viewing direction).
    pub fn project_ortho(
        &self,
        rot: &Matrix3<f64>,
        pixel_m: f64,
        offset: [f64; 2],
        out: &mut Vec<[f64; 2]>,
    ) {
        out.clear();
        let (rx, ry) = (rot.row(0).transpose(), rot.row(1).transpose());
        out.extend(self.mesh.vertices.iter().map(|v| {
            [
                v.dot(&rx) / pixel_m + offset[0],
                v.dot(&ry) / pixel_m + offset[1],
            ]
        }));
    }

    /// Pixel positions through a pinhole at distance `distance_m` from the centre on
    /// the viewing axis (rows of `rot` as in [`project_ortho`](Self::project_ortho)),
    /// scaled so that `pixel_m` is the size of a pixel at the centre's distance.
    /// `None` when a vertex is at or behind the pinhole.
    pub fn project_pinhole(
        &self,
        rot: &Matrix3<f64>,
        distance_m: f64,
        pixel_m: f64,
        offset: [f64; 2],
        out: &mut Vec<[f64; 2]>,
    ) -> Option<()> {
        out.clear();
        for v in &self.mesh.vertices {
            let c = rot * v;
            let z = c.z + distance_m;
            if z <= distance_m * 1e-3 {
                return None;
            }
            let k = distance_m / z / pixel_m;
            out.push([c.x * k + offset[0], c.y * k + offset[1]]);
        }
        Some(())
    }

    /// The silhouette area along unit direction `e` on a `grid`² raster over the
    /// bounding sphere, m² (orthographic; error ≈ perimeter × sample / 4 at most).
    ///
    /// A closed mesh's pixels are counted over the runs of its contour fill, with no
    /// mask drawn: the same count, as the runs are disjoint.
    pub fn projected_area(&self, e: &Vector3<f64>, grid: usize, buf: &mut AreaBuffers) -> f64 {
        let pixel = 2.04 * self.radius / grid as f64;
        let c = grid as f64 / 2.0;
        self.project_ortho(&super::bank::view_rotation(e), pixel, [c, c], &mut buf.pts);
        let count = if self.trace(&buf.pts, &mut buf.scratch) {
            let mut n = 0u64;
            for_each_span(&mut buf.scratch, [0.0, 0.0], grid, grid, |_, i0, i1| {
                n += (i1 - i0) as u64
            });
            n
        } else {
            if buf.mask.width != grid || buf.mask.height != grid {
                buf.mask = Mask::new(grid, grid);
            }
            self.draw(&buf.pts, &mut buf.mask, &mut buf.scratch);
            buf.mask.count()
        };
        count as f64 * pixel * pixel
    }
}

/// Reusable buffers of [`SilhouetteBody::projected_area`].
pub struct AreaBuffers {
    mask: Mask,
    pts: Vec<[f64; 2]>,
    scratch: Scratch,
}

impl Default for AreaBuffers {
    fn default() -> Self {
        AreaBuffers {
            mask: Mask::new(0, 0),
            pts: Vec::new(),
            scratch: Scratch::default(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::shapes;
    use crate::render::sphere::fibonacci;
    use rand_core::SeedableRng;

    #[test]
    fn projected_areas_counted_over_runs_equal_the_drawn_masks() {
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(21);
        let body = SilhouetteBody::new(&shapes::plastic(0.05, &mut rng)).unwrap();
        assert!(body.uses_contours());
        let mut buf = AreaBuffers::default();
        for (k, e) in fibonacci(50).iter().enumerate() {
            let grid = 96 + k;
            let area = body.projected_area(e, grid, &mut buf);
            // The same raster, drawn.
            let pixel = 2.04 * body.radius / grid as f64;
            let c = grid as f64 / 2.0;
            let mut pts = Vec::new();
            body.project_ortho(
                &super::super::bank::view_rotation(e),
                pixel,
                [c, c],
                &mut pts,
            );
            let mut mask = Mask::new(grid, grid);
            body.draw(&pts, &mut mask, &mut Scratch::default());
            let drawn = mask.count() as f64 * pixel * pixel;
            assert_eq!(area.to_bits(), drawn.to_bits(), "view {k}");
            assert!(mask.count() > 1000);
        }
    }
}
