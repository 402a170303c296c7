//! Rectification of single points and small regions. The tracker never remaps whole
//! frames: it finds the particle in the raw image, then resamples only the rectangle
//! around it into rectified coordinates (as `initUndistortRectifyMap` + `remap` would,
//! restricted to that rectangle), and measures the centroid there.

use nalgebra::{Matrix3, Vector3};

use crate::calib::StereoCalibration;
use crate::camera::Camera;

/// One camera's raw model and its rectifying transform.
#[derive(Clone, Debug)]
pub struct Rectifier {
    /// The raw camera (K, distortion).
    pub camera: Camera,
    /// Rotation raw camera frame → rectified frame (R1 or R2).
    pub r: Matrix3<f64>,
    /// Rectified focal lengths and principal point (from P1 or P2).
    pub f: (f64, f64),
    /// Rectified principal point.
    pub c: (f64, f64),
}

/// A pixel rectangle: left, top, width, height.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Rect {
    /// Left column.
    pub x: i32,
    /// Top row.
    pub y: i32,
    /// Width.
    pub w: i32,
    /// Height.
    pub h: i32,
}

impl Rect {
    /// This rectangle grown by `m` px on every side and clipped to a `w` × `h` image.
    pub fn grown(&self, m: i32, w: u32, h: u32) -> Rect {
        let x0 = (self.x - m).max(0);
        let y0 = (self.y - m).max(0);
        let x1 = (self.x + self.w + m).min(w as i32);
        let y1 = (self.y + self.h + m).min(h as i32);
        Rect {
            x: x0,
            y: y0,
            w: (x1 - x0).max(0),
            h: (y1 - y0).max(0),
        }
    }
}

impl Rectifier {
    /// The left (`side` 0) or right (1) rectifier of a calibration.
    pub fn from_calibration(cal: &StereoCalibration, side: usize) -> Rectifier {
        let rig = cal.rig();
        let (camera, r, p) = if side == 0 {
            (rig.left, cal.r1, cal.p1)
        } else {
            (rig.right, cal.r2, cal.p2)
        };
        Rectifier {
            camera,
            r: Matrix3::from_fn(|i, j| r[i][j]),
            f: (p[0][0], p[1][1]),
            c: (p[0][2], p[1][2]),
        }
    }

    /// Raw pixel → rectified pixel.
    pub fn to_rect(&self, u: f64, v: f64) -> Option<(f64, f64)> {
        let ray = self.camera.ray(u, v)?;
        let x = self.r * ray;
        (x.z > 0.0).then(|| {
            (
                self.f.0 * x.x / x.z + self.c.0,
                self.f.1 * x.y / x.z + self.c.1,
            )
        })
    }

    /// Rectified pixel → raw pixel.
    pub fn to_raw(&self, u: f64, v: f64) -> Option<(f64, f64)> {
        let n = Vector3::new((u - self.c.0) / self.f.0, (v - self.c.1) / self.f.1, 1.0);
        let x = self.r.transpose() * n;
        if x.z <= 0.0 {
            return None;
        }
        let (xd, yd) = self.camera.distort(x.x / x.z, x.y / x.z);
        Some((
            self.camera.fx * xd + self.camera.cx,
            self.camera.fy * yd + self.camera.cy,
        ))
    }

    /// The rectified rectangle covering raw rectangle `raw` (its outline mapped).
    pub fn rect_bounds(&self, raw: &Rect) -> Option<Rect> {
        let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        let (x0, y0) = (f64::from(raw.x) - 0.5, f64::from(raw.y) - 0.5);
        let (x1, y1) = (x0 + f64::from(raw.w), y0 + f64::from(raw.h));
        for k in 0..=8 {
            let t = f64::from(k) / 8.0;
            for (u, v) in [
                (x0 + t * (x1 - x0), y0),
                (x0 + t * (x1 - x0), y1),
                (x0, y0 + t * (y1 - y0)),
                (x1, y0 + t * (y1 - y0)),
            ] {
                let (a, b) = self.to_rect(u, v)?;
                lo = [lo[0].min(a), lo[1].min(b)];
                hi = [hi[0].max(a), hi[1].max(b)];
            }
        }
        let x = lo[0].floor() as i32;
        let y = lo[1].floor() as i32;
        Some(Rect {
            x,
            y,
            w: hi[0].ceil() as i32 - x + 1,
            h: hi[1].ceil() as i32 - y + 1,
        })
    }

    /// Resamples rectified rectangle `r` from the raw image (bilinear, 0 outside).
    pub fn remap(&self, raw: &[u8], width: u32, height: u32, r: &Rect) -> Vec<f32> {
        let (w, h) = (width as usize, height as usize);
        let mut out = vec![0f32; (r.w.max(0) * r.h.max(0)) as usize];
        for j in 0..r.h {
            for i in 0..r.w {
                let Some((u, v)) = self.to_raw(f64::from(r.x + i), f64::from(r.y + j)) else {
                    continue;
                };
                if !(u >= 0.0 && v >= 0.0 && u <= (w - 1) as f64 && v <= (h - 1) as f64) {
                    continue;
                }
                let (x0, y0) = (u.floor() as usize, v.floor() as usize);
                let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
                let (fx, fy) = ((u - x0 as f64) as f32, (v - y0 as f64) as f32);
                let p = |x: usize, y: usize| f32::from(raw[y * w + x]);
                let top = p(x0, y0) * (1.0 - fx) + p(x1, y0) * fx;
                let bottom = p(x0, y1) * (1.0 - fx) + p(x1, y1) * fx;
                out[(j * r.w + i) as usize] = top * (1.0 - fy) + bottom * fy;
            }
        }
        out
    }
}
