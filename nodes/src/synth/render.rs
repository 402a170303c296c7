//! Anti-aliased rendering of a plane (the checkerboard) through a distorted camera.
//!
//! Each pixel's value is the exact fraction of its area covered by each reflectance, up
//! to the supersampling resolution: the board coordinates of every pixel *corner* come
//! from the camera's inverse model (undistortion, then the ray–plane intersection), so
//! the image is consistent with the camera model at every pixel, distortion included.
//! Pixels whose footprint no edge crosses take one value; only pixels on an edge are
//! supersampled (`SUPERSAMPLE`² samples, bilinear in the corners' board coordinates,
//! which is exact to second order across one pixel).

use nalgebra::{Matrix3, Vector3};
use rayon::prelude::*;

use super::board::{BACKGROUND, Board};
use crate::camera::Camera;

/// Samples per pixel side on edges: 16 gives coverage in steps of 1/256, so an edge's
/// position in one pixel is off by at most 1/32 px and on average far less.
pub const SUPERSAMPLE: usize = 16;

/// The undistorted viewing rays (normalised x, y) through the corners of every pixel:
/// (width + 1) × (height + 1) points, pixel corner (i, j) at pixel position
/// (i − 0.5, j − 0.5). Depends on the camera only, so one grid serves every view.
pub struct RayGrid {
    width: usize,
    height: usize,
    rays: Vec<[f64; 2]>,
}

impl RayGrid {
    /// Computes the grid for `cam` (NaN where the inverse model does not converge).
    pub fn new(cam: &Camera) -> RayGrid {
        let (width, height) = (cam.width as usize, cam.height as usize);
        let mut rays = vec![[f64::NAN; 2]; (width + 1) * (height + 1)];
        rays.par_chunks_mut(width + 1)
            .enumerate()
            .for_each(|(j, row)| {
                for (i, r) in row.iter_mut().enumerate() {
                    if let Some(ray) = cam.ray(i as f64 - 0.5, j as f64 - 0.5) {
                        *r = [ray.x, ray.y];
                    }
                }
            });
        RayGrid {
            width,
            height,
            rays,
        }
    }
}

/// Where a plane lies in a camera's frame: `p_cam = rotation · (x, y, 0) + origin` for a
/// point (x, y) of the plane.
#[derive(Clone, Copy, Debug)]
pub struct PlanePose {
    /// Rotation from plane to camera coordinates.
    pub rotation: Matrix3<f64>,
    /// The plane's origin in the camera frame, m.
    pub origin: Vector3<f64>,
}

impl PlanePose {
    /// Board coordinates where the ray (x, y, 1) meets the plane (NaN if it does not,
    /// or only behind the camera).
    fn intersect(&self, x: f64, y: f64) -> [f64; 2] {
        let n = self.rotation.column(2);
        let d = Vector3::new(x, y, 1.0);
        let denom = n.dot(&d);
        let lambda = n.dot(&self.origin) / denom;
        if !(lambda > 0.0 && lambda.is_finite()) {
            return [f64::NAN; 2];
        }
        let local = self.rotation.transpose() * (d * lambda - self.origin);
        [local.x, local.y]
    }
}

/// Renders the board's reflectance as the camera sees it: `width × height` values in
/// [0, 1], row-major.
pub fn render_board(grid: &RayGrid, board: &Board, pose: &PlanePose) -> Vec<f32> {
    let (w, h) = (grid.width, grid.height);
    // Board coordinates of every pixel corner.
    let mut corners = vec![[f64::NAN; 2]; (w + 1) * (h + 1)];
    corners
        .par_chunks_mut(w + 1)
        .zip(grid.rays.par_chunks(w + 1))
        .for_each(|(out, rays)| {
            for (o, r) in out.iter_mut().zip(rays) {
                if r[0].is_finite() {
                    *o = pose.intersect(r[0], r[1]);
                }
            }
        });
    let mut image = vec![0f32; w * h];
    image.par_chunks_mut(w).enumerate().for_each(|(j, row)| {
        let top = &corners[j * (w + 1)..(j + 1) * (w + 1)];
        let bottom = &corners[(j + 1) * (w + 1)..(j + 2) * (w + 1)];
        for (i, px) in row.iter_mut().enumerate() {
            *px = shade_pixel(board, top[i], top[i + 1], bottom[i], bottom[i + 1]);
        }
    });
    image
}

/// The mean reflectance over one pixel with board-coordinate corners p00 (top left),
/// p10 (top right), p01 (bottom left), p11 (bottom right).
fn shade_pixel(board: &Board, p00: [f64; 2], p10: [f64; 2], p01: [f64; 2], p11: [f64; 2]) -> f32 {
    let all = [p00, p10, p01, p11];
    if all.iter().any(|p| !p[0].is_finite() || !p[1].is_finite()) {
        return BACKGROUND;
    }
    let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
    for p in &all {
        x0 = x0.min(p[0]);
        x1 = x1.max(p[0]);
        y0 = y0.min(p[1]);
        y1 = y1.max(p[1]);
    }
    if board.is_uniform(x0, y0, x1, y1) {
        return board.reflectance((x0 + x1) / 2.0, (y0 + y1) / 2.0);
    }
    let n = SUPERSAMPLE;
    let mut sum = 0f32;
    for b in 0..n {
        let v = (b as f64 + 0.5) / n as f64;
        // Left and right edges of this sample row.
        let l = [
            p00[0] + (p01[0] - p00[0]) * v,
            p00[1] + (p01[1] - p00[1]) * v,
        ];
        let r = [
            p10[0] + (p11[0] - p10[0]) * v,
            p10[1] + (p11[1] - p10[1]) * v,
        ];
        for a in 0..n {
            let u = (a as f64 + 0.5) / n as f64;
            sum += board.reflectance(l[0] + (r[0] - l[0]) * u, l[1] + (r[1] - l[1]) * u);
        }
    }
    sum / (n * n) as f32
}

#[cfg(test)]
mod tests {
    use nalgebra::Rotation3;

    use super::*;
    use crate::synth::board::{BLACK, WHITE};

    /// Edge positions measured from the rendered coverage agree with the camera's
    /// *forward* model (the renderer uses the inverse one) to a few thousandths of a
    /// pixel, with strong distortion and a tilted board.
    #[test]
    fn rendered_edges_lie_where_the_forward_model_puts_them() {
        let cam = Camera::from_sensor(1920, 1080, 4.8, 4.5, [-0.22, 0.06, 0.0005, -0.0003, 0.0]);
        let board = Board {
            cols: 9,
            rows: 6,
            square_m: 0.06,
            margin_m: 0.06,
        };
        let rotation = *(Rotation3::from_axis_angle(&Vector3::y_axis(), 0.35)
            * Rotation3::from_axis_angle(&Vector3::x_axis(), -0.25))
        .matrix();
        let pose = PlanePose {
            rotation,
            origin: Vector3::new(-0.45, -0.25, 1.3),
        };
        let grid = RayGrid::new(&cam);
        let img = render_board(&grid, &board, &pose);
        let w = cam.width as usize;
        let s = board.square_m;
        let mut worst = 0f64;
        let mut checked = 0;
        for k in 0..board.cols {
            for row in 0..board.rows - 1 {
                let x = f64::from(k) * s;
                let yc = (f64::from(row) + 0.5) * s;
                let project = |y: f64| {
                    cam.project(&(rotation * Vector3::new(x, y, 0.0) + pose.origin))
                        .unwrap()
                };
                let v = project(yc).y.round();
                // Where the edge's image crosses pixel row v (forward model, bisection).
                let (mut lo, mut hi) = (yc - 0.4 * s, yc + 0.4 * s);
                for _ in 0..60 {
                    let mid = (lo + hi) / 2.0;
                    if project(mid).y < v {
                        lo = mid
                    } else {
                        hi = mid
                    }
                }
                let u_true = project((lo + hi) / 2.0).x;
                let left = board.reflectance(x - 1e-6, yc);
                let right = board.reflectance(x + 1e-6, yc);
                assert!((left == BLACK && right == WHITE) || (left == WHITE && right == BLACK));
                // Sum the fraction of `left` colour over a span of pixels around the edge.
                let a = u_true.round() as usize - 8;
                let mut left_len = 0.0;
                for i in a..=a + 16 {
                    let value = img[v as usize * w + i];
                    left_len += f64::from((value - right) / (left - right));
                }
                let u_measured = a as f64 - 0.5 + left_len;
                worst = worst.max((u_measured - u_true).abs());
                checked += 1;
            }
        }
        assert_eq!(checked, 45);
        assert!(worst < 0.01, "worst edge offset {worst} px");
    }
}
