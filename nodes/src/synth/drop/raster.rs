//! Renders the particle into the part of a camera image it covers: every triangle's
//! corners go through the full (distorted) camera model, triangles facing the camera
//! are filled with a z-buffer on a supersampled grid, shaded by the light from the top
//! of the shaft (Lambert plus the ambient light of the walls), and the samples of one
//! exposure are averaged (motion blur). A triangle spans a pixel or less on fine meshes,
//! so straight edges between distorted corners are exact to far below a pixel.

use nalgebra::{Matrix3, UnitQuaternion, Vector3};

use crate::camera::Camera;
use crate::mesh::TriMesh;
use crate::synth::sensor::RadianceRoi;

/// How the particle looks.
#[derive(Clone, Copy, Debug)]
pub struct Look {
    /// Diffuse reflectance.
    pub albedo: f64,
    /// Share of the light that reaches every surface (walls, scatter), 0..1.
    pub ambient: f64,
    /// Supersampling per axis.
    pub supersample: usize,
    /// Extra pixels around the particle (room for the optics blur).
    pub margin_px: usize,
}

/// A camera placed in the world: X_cam = rotation · X_world + translation.
pub struct PlacedCamera<'a> {
    /// Intrinsics and distortion.
    pub camera: &'a Camera,
    /// World → camera rotation.
    pub rotation: Matrix3<f64>,
    /// World → camera translation.
    pub translation: Vector3<f64>,
}

/// One sample of the exposure: the particle's pose.
#[derive(Clone, Copy, Debug)]
pub struct Pose {
    /// Orientation, body → world.
    pub q: UnitQuaternion<f64>,
    /// Centre of mass, world, m.
    pub p: Vector3<f64>,
}

struct Projected {
    px: Vec<[f64; 2]>,
    cam: Vec<Vector3<f64>>,
}

/// The radiance the particle sends into `cam` over the exposure samples `poses`, as a
/// rectangle of the image, or `None` where it is outside the image or behind the camera.
pub fn render(
    mesh: &TriMesh,
    look: &Look,
    cam: &PlacedCamera<'_>,
    poses: &[Pose],
) -> Option<RadianceRoi> {
    let (w_img, h_img) = (f64::from(cam.camera.width), f64::from(cam.camera.height));
    let mut projected = Vec::with_capacity(poses.len());
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for pose in poses {
        let mut px = Vec::with_capacity(mesh.vertices.len());
        let mut in_cam = Vec::with_capacity(mesh.vertices.len());
        for v in &mesh.vertices {
            let world = pose.q.transform_vector(v) + pose.p;
            let c = cam.rotation * world + cam.translation;
            if c.z < 1e-3 {
                return None;
            }
            let p = cam.camera.project(&c)?;
            lo = [lo[0].min(p.x), lo[1].min(p.y)];
            hi = [hi[0].max(p.x), hi[1].max(p.y)];
            px.push([p.x, p.y]);
            in_cam.push(c);
        }
        projected.push(Projected { px, cam: in_cam });
    }
    let m = look.margin_px as f64;
    let x0 = (lo[0] - m).floor().max(0.0);
    let y0 = (lo[1] - m).floor().max(0.0);
    let x1 = (hi[0] + m).ceil().min(w_img - 1.0);
    let y1 = (hi[1] + m).ceil().min(h_img - 1.0);
    if x1 < x0 || y1 < y0 {
        return None;
    }
    let (x0, y0) = (x0 as usize, y0 as usize);
    let (w, h) = (x1 as usize - x0 + 1, y1 as usize - y0 + 1);
    let s = look.supersample.max(1);
    let (sw, sh) = (w * s, h * s);
    let mut accum = vec![0f32; sw * sh];
    let mut depth = vec![f32::INFINITY; sw * sh];
    let mut colour = vec![0f32; sw * sh];
    let weight = 1.0 / poses.len() as f32;
    for (pose, pr) in poses.iter().zip(&projected) {
        depth.fill(f32::INFINITY);
        colour.fill(0.0);
        for f in &mesh.faces {
            let [a, b, c] = f.map(|i| i as usize);
            let (ca, cb, cc) = (pr.cam[a], pr.cam[b], pr.cam[c]);
            let n_cam = (cb - ca).cross(&(cc - ca));
            if n_cam.dot(&ca) >= 0.0 {
                continue; // faces away from the camera
            }
            let n_world = pose.q.transform_vector(
                &(mesh.vertices[b] - mesh.vertices[a])
                    .cross(&(mesh.vertices[c] - mesh.vertices[a])),
            );
            let lit = (-n_world.y / n_world.norm()).max(0.0);
            let shade = (look.albedo * (look.ambient + (1.0 - look.ambient) * lit)) as f32;
            let to_grid = |p: [f64; 2]| {
                [
                    (p[0] - (x0 as f64 - 0.5)) * s as f64,
                    (p[1] - (y0 as f64 - 0.5)) * s as f64,
                ]
            };
            fill(
                &mut depth,
                &mut colour,
                sw,
                sh,
                [to_grid(pr.px[a]), to_grid(pr.px[b]), to_grid(pr.px[c])],
                [ca.z as f32, cb.z as f32, cc.z as f32],
                shade,
            );
        }
        for (acc, c) in accum.iter_mut().zip(&colour) {
            *acc += c * weight;
        }
    }
    // Box filter the supersamples down to pixels.
    let norm = 1.0 / (s * s) as f32;
    let mut data = vec![0f32; w * h];
    for j in 0..h {
        for i in 0..w {
            let mut sum = 0f32;
            for sj in 0..s {
                let row = &accum[(j * s + sj) * sw + i * s..(j * s + sj) * sw + i * s + s];
                sum += row.iter().sum::<f32>();
            }
            data[j * w + i] = sum * norm;
        }
    }
    Some(RadianceRoi { x0, y0, w, h, data })
}

/// Fills one triangle (grid coordinates, sample centres at i + ½) into the z-buffer.
fn fill(
    depth: &mut [f32],
    colour: &mut [f32],
    w: usize,
    h: usize,
    p: [[f64; 2]; 3],
    z: [f32; 3],
    shade: f32,
) {
    let [a, b, c] = p;
    let area = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]);
    if area.abs() < 1e-12 {
        return;
    }
    let inv = 1.0 / area;
    let xmin = (a[0].min(b[0]).min(c[0]) - 0.5).ceil().max(0.0);
    let xmax = (a[0].max(b[0]).max(c[0]) - 0.5).floor().min(w as f64 - 1.0);
    let ymin = (a[1].min(b[1]).min(c[1]) - 0.5).ceil().max(0.0);
    let ymax = (a[1].max(b[1]).max(c[1]) - 0.5).floor().min(h as f64 - 1.0);
    if xmax < xmin || ymax < ymin {
        return;
    }
    for j in ymin as usize..=ymax as usize {
        let y = j as f64 + 0.5;
        for i in xmin as usize..=xmax as usize {
            let x = i as f64 + 0.5;
            // Barycentric weights, positive inside for either winding.
            let wa = ((b[0] - x) * (c[1] - y) - (b[1] - y) * (c[0] - x)) * inv;
            let wb = ((c[0] - x) * (a[1] - y) - (c[1] - y) * (a[0] - x)) * inv;
            let wc = 1.0 - wa - wb;
            if wa < 0.0 || wb < 0.0 || wc < 0.0 {
                continue;
            }
            let zz = (wa as f32) * z[0] + (wb as f32) * z[1] + (wc as f32) * z[2];
            let k = j * w + i;
            if zz < depth[k] {
                depth[k] = zz;
                colour[k] = shade;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::shapes;

    #[test]
    fn sphere_image_has_the_area_and_centre_of_its_projection() {
        // A 30 mm sphere 1 m in front of an undistorted camera, on the optical axis.
        let cam = Camera::from_sensor(640, 480, 4.8, 4.5, [0.0; 5]);
        let placed = PlacedCamera {
            camera: &cam,
            rotation: Matrix3::identity(),
            translation: Vector3::zeros(),
        };
        let look = Look {
            albedo: 1.0,
            ambient: 1.0,
            supersample: 4,
            margin_px: 3,
        };
        let pose = Pose {
            q: UnitQuaternion::identity(),
            p: Vector3::new(0.01, -0.02, 1.0),
        };
        let roi = render(&shapes::sphere(0.03, 4), &look, &placed, &[pose]).unwrap();
        let total: f64 = roi.data.iter().map(|&v| f64::from(v)).sum();
        let (mut mx, mut my) = (0.0, 0.0);
        for j in 0..roi.h {
            for i in 0..roi.w {
                let v = f64::from(roi.data[j * roi.w + i]);
                mx += v * (roi.x0 + i) as f64;
                my += v * (roi.y0 + j) as f64;
            }
        }
        let (mx, my) = (mx / total, my / total);
        // Apparent radius: f · r / sqrt(d² − r²) (tangent cone); area ≈ π ρ².
        let d = pose.p.norm();
        let rho = cam.fx * 0.015 / (d * d - 0.015 * 0.015).sqrt();
        let area = std::f64::consts::PI * rho * rho;
        assert!((total - area).abs() / area < 0.01, "{total} vs {area}");
        let c = cam.project(&pose.p).unwrap();
        assert!(
            (mx - c.x).abs() < 0.05 && (my - c.y).abs() < 0.05,
            "{mx},{my} vs {c}"
        );
    }
}
