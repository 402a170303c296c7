//! OpenCV's pinhole camera with radial-tangential distortion (k1 k2 p1 p2 k3), the model
//! shared by the simulator (which renders through it) and the measurement (which
//! estimates it).
//!
//! Conventions as in OpenCV: camera frame x right, y down, z along the optical axis;
//! pixel (0, 0) is the centre of the top-left pixel.

use nalgebra::{Matrix3, Vector2, Vector3};
use serde::{Deserialize, Serialize};

/// Newton iterations for undistortion; converges in 3–6 for real lenses.
const UNDISTORT_ITERATIONS: usize = 30;

/// One camera: image size, intrinsics in pixels, distortion.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Camera {
    /// Image width, px.
    pub width: u32,
    /// Image height, px.
    pub height: u32,
    /// Focal length along x, px.
    pub fx: f64,
    /// Focal length along y, px.
    pub fy: f64,
    /// Principal point x, px.
    pub cx: f64,
    /// Principal point y, px.
    pub cy: f64,
    /// Distortion k1 k2 p1 p2 k3 (OpenCV order).
    pub dist: [f64; 5],
}

impl Camera {
    /// A camera from its physical description: focal length in mm, square pixels of
    /// `pixel_pitch_um`, principal point at the image centre.
    pub fn from_sensor(
        width: u32,
        height: u32,
        focal_mm: f64,
        pixel_pitch_um: f64,
        dist: [f64; 5],
    ) -> Camera {
        let f_px = focal_mm * 1000.0 / pixel_pitch_um;
        Camera {
            width,
            height,
            fx: f_px,
            fy: f_px,
            cx: (f64::from(width) - 1.0) / 2.0,
            cy: (f64::from(height) - 1.0) / 2.0,
            dist,
        }
    }

    /// The camera matrix K.
    pub fn k(&self) -> Matrix3<f64> {
        Matrix3::new(self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0)
    }

    /// Applies the distortion to normalised coordinates.
    pub fn distort(&self, x: f64, y: f64) -> (f64, f64) {
        let [k1, k2, p1, p2, k3] = self.dist;
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
        (
            x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
            y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y,
        )
    }

    /// Inverts [`Camera::distort`] by Newton's method. `None` where it does not converge
    /// (far outside the image for strong distortion).
    pub fn undistort(&self, xd: f64, yd: f64) -> Option<(f64, f64)> {
        let [k1, k2, p1, p2, k3] = self.dist;
        let (mut x, mut y) = (xd, yd);
        for _ in 0..UNDISTORT_ITERATIONS {
            let (fx, fy) = self.distort(x, y);
            let (ex, ey) = (fx - xd, fy - yd);
            if ex.abs() < 1e-15 && ey.abs() < 1e-15 {
                return Some((x, y));
            }
            let r2 = x * x + y * y;
            let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
            let dradial = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2); // d radial / d r2
            let j11 = radial + 2.0 * x * x * dradial + 2.0 * p1 * y + 6.0 * p2 * x;
            let j12 = 2.0 * x * y * dradial + 2.0 * p1 * x + 2.0 * p2 * y;
            let j21 = 2.0 * x * y * dradial + 2.0 * p1 * x + 2.0 * p2 * y;
            let j22 = radial + 2.0 * y * y * dradial + 6.0 * p1 * y + 2.0 * p2 * x;
            let det = j11 * j22 - j12 * j21;
            if det.abs() < 1e-12 {
                return None;
            }
            x -= (j22 * ex - j12 * ey) / det;
            y -= (-j21 * ex + j11 * ey) / det;
        }
        let (fx, fy) = self.distort(x, y);
        ((fx - xd).abs() < 1e-9 && (fy - yd).abs() < 1e-9).then_some((x, y))
    }

    /// Projects a point in the camera frame to pixel coordinates (`None` behind the camera).
    pub fn project(&self, p: &Vector3<f64>) -> Option<Vector2<f64>> {
        if p.z <= 0.0 {
            return None;
        }
        let (xd, yd) = self.distort(p.x / p.z, p.y / p.z);
        Some(Vector2::new(self.fx * xd + self.cx, self.fy * yd + self.cy))
    }

    /// The viewing ray through pixel (u, v): undistorted normalised coordinates (x, y, 1).
    pub fn ray(&self, u: f64, v: f64) -> Option<Vector3<f64>> {
        let (x, y) = self.undistort((u - self.cx) / self.fx, (v - self.cy) / self.fy)?;
        Some(Vector3::new(x, y, 1.0))
    }

    /// Whether a pixel position lies inside the image with `margin` pixels to spare.
    pub fn contains(&self, p: &Vector2<f64>, margin: f64) -> bool {
        p.x >= margin
            && p.y >= margin
            && p.x <= f64::from(self.width) - 1.0 - margin
            && p.y <= f64::from(self.height) - 1.0 - margin
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn undistort_inverts_distort_across_the_image() {
        let cam = Camera::from_sensor(1920, 1080, 4.8, 4.5, [-0.18, 0.05, 0.0008, -0.0005, -0.006]);
        for &(u, v) in &[(0.0, 0.0), (959.5, 539.5), (1919.0, 1079.0), (100.0, 900.0)] {
            let r = cam.ray(u, v).unwrap();
            let back = cam.project(&r).unwrap();
            assert!(
                (back.x - u).abs() < 1e-9 && (back.y - v).abs() < 1e-9,
                "{u},{v} -> {back:?}"
            );
        }
    }

    #[test]
    fn focal_length_from_the_sensor() {
        let cam = Camera::from_sensor(1920, 1080, 4.8, 4.5, [0.0; 5]);
        assert!((cam.fx - 1066.6666666666667).abs() < 1e-9);
        assert_eq!((cam.cx, cam.cy), (959.5, 539.5));
        let p = cam.project(&Vector3::new(0.1, -0.05, 2.0)).unwrap();
        assert!((p.x - (959.5 + 1066.6666666666667 * 0.05)).abs() < 1e-9);
        assert!(cam.project(&Vector3::new(0.0, 0.0, -1.0)).is_none());
    }
}
