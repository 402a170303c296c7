//! The particle's silhouette in one camera image, resampled into the *ray frame*: the
//! plane through the tracked position perpendicular to the ray from the camera, in
//! metres, on a grid `supersample` times finer than the image. Each grid sample maps
//! back through the full (distorted) camera model to the raw image and is bilinearly
//! interpolated there, then thresholded, so the silhouette's outline is sub-pixel and
//! the view is the one a camera on the ray would have (off-axis skew removed).

use nalgebra::{Matrix3, Vector3};

use crate::camera::Camera;
use crate::image::Gray;
use crate::render::Mask;
use crate::render::descriptors::Moments;
use crate::track::{Rect, Threshold, search};

/// A camera placed in the world: X_cam = `rotation` · X_world + `translation`.
#[derive(Clone, Debug)]
pub struct WorldCamera {
    /// Intrinsics and distortion (raw images).
    pub camera: Camera,
    /// World → camera rotation.
    pub rotation: Matrix3<f64>,
    /// World → camera translation, m.
    pub translation: Vector3<f64>,
}

impl WorldCamera {
    /// A world point in this camera's frame.
    pub fn to_camera(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.rotation * p + self.translation
    }
}

/// How the silhouette is cut from the image.
#[derive(Clone, Copy, Debug)]
pub struct ObserveParams {
    /// Grey threshold (fixed or Otsu).
    pub threshold: Threshold,
    /// Grid samples per image pixel and axis.
    pub supersample: usize,
    /// Smallest blob, px.
    pub min_area_px: f64,
    /// Cut the outline at this share of the blob's bright level (its 90th
    /// percentile) instead of at the threshold, when that is higher. The optics blur
    /// spreads an edge about half its level, so a low threshold dilates the
    /// silhouette; but faces in shade are darker than the bright level, and a level
    /// above theirs cuts them out of the silhouette (0: cut at the threshold).
    pub edge_level: f64,
}

/// The observed silhouette of one camera in one frame.
#[derive(Clone, Debug)]
pub struct Observed {
    /// World → ray frame (rows: grid x, grid y, the ray from the camera).
    pub world_to_ray: Matrix3<f64>,
    /// Distance from the camera centre to the tracked position, m.
    pub distance_m: f64,
    /// Grid spacing at that distance, m.
    pub spacing_m: f64,
    /// The silhouette on the grid; the tracked position is at the grid centre.
    pub mask: Mask,
    /// Its moments (grid pixels).
    pub moments: Moments,
    /// The same silhouette one sample per image pixel (for the fast bank search).
    pub coarse: Mask,
    /// Moments of `coarse`.
    pub coarse_moments: Moments,
    /// Spacing of `coarse`, m.
    pub coarse_spacing_m: f64,
    /// The raw-image crop around the blob, thresholded (the paper's matching).
    pub raw: Mask,
    /// The threshold used.
    pub threshold: f64,
}

/// World → ray frame for a ray `r` (unit, camera frame) of a camera with world →
/// camera rotation `rc`: x stays close to the camera's x axis.
fn ray_frame(rc: &Matrix3<f64>, r: &Vector3<f64>) -> Matrix3<f64> {
    let x = Vector3::y().cross(r).normalize();
    let y = r.cross(&x);
    Matrix3::from_rows(&[x.transpose(), y.transpose(), r.transpose()]) * rc
}

fn bilinear(img: &Gray, u: f64, v: f64) -> f64 {
    let (w, h) = (img.width as usize, img.height as usize);
    if !(u >= 0.0 && v >= 0.0 && u <= (w - 1) as f64 && v <= (h - 1) as f64) {
        return 0.0;
    }
    let (x0, y0) = (u.floor() as usize, v.floor() as usize);
    let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
    let (fx, fy) = (u - x0 as f64, v - y0 as f64);
    let p = |x: usize, y: usize| f64::from(img.data[y * w + x]);
    let top = p(x0, y0) * (1.0 - fx) + p(x1, y0) * fx;
    let bottom = p(x0, y1) * (1.0 - fx) + p(x1, y1) * fx;
    top * (1.0 - fy) + bottom * fy
}

/// Cuts the silhouette of the particle at world position `p` out of `img`, or says
/// why there is none.
pub fn observe(
    img: &Gray,
    cam: &WorldCamera,
    p: &Vector3<f64>,
    radius_m: f64,
    params: &ObserveParams,
    name: &str,
) -> Result<Observed, String> {
    let pc = cam.to_camera(p);
    let Some(px) = cam.camera.project(&pc) else {
        return Err(format!("the tracked position is behind the {name} camera"));
    };
    let (w, h) = (img.width, img.height);
    let (d, f) = (pc.norm(), cam.camera.fx.max(cam.camera.fy));
    // Search a square of twice the particle's projected size around its position.
    let half = (2.0 * radius_m * f / pc.z.max(1e-6) + 16.0).min(f64::from(w.max(h)));
    let region = Rect {
        x: (px.x - half).floor() as i32,
        y: (px.y - half).floor() as i32,
        w: (2.0 * half).ceil() as i32,
        h: (2.0 * half).ceil() as i32,
    };
    let region = clip(&region, w, h);
    if region.w <= 0 || region.h <= 0 {
        return Err(format!("the tracked position is outside the {name} image"));
    }
    let found = search(
        &img.data,
        w,
        h,
        &region,
        params.threshold,
        params.min_area_px,
    )?;
    // The blob whose box holds the projected position, else the nearest one.
    let dist = |b: &Rect| {
        let cx = f64::from(b.x) + f64::from(b.w) / 2.0;
        let cy = f64::from(b.y) + f64::from(b.h) / 2.0;
        (cx - px.x).hypot(cy - px.y)
    };
    let Some(blob) = found
        .blobs
        .iter()
        .copied()
        .min_by(|a, b| dist(a).total_cmp(&dist(b)))
    else {
        return Err(format!(
            "no silhouette near the tracked position in the {name} image"
        ));
    };
    if blob.x <= 0 || blob.y <= 0 || blob.x + blob.w >= w as i32 || blob.y + blob.h >= h as i32 {
        return Err(format!(
            "the silhouette touches the border of the {name} image"
        ));
    }
    if dist(&blob) > f64::from(blob.w.max(blob.h)) {
        return Err(format!(
            "the silhouette in the {name} image is {:.0} px from the tracked position",
            dist(&blob)
        ));
    }
    let mut t = found.threshold;
    if params.edge_level > 0.0 {
        let mut vals: Vec<u8> = Vec::new();
        for y in blob.y.max(0)..(blob.y + blob.h).min(h as i32) {
            for x in blob.x.max(0)..(blob.x + blob.w).min(w as i32) {
                let g = img.data[y as usize * w as usize + x as usize];
                if f64::from(g) > t {
                    vals.push(g);
                }
            }
        }
        if !vals.is_empty() {
            vals.sort_unstable();
            let p90 = f64::from(vals[(vals.len() * 9 / 10).min(vals.len() - 1)]);
            t = t.max(params.edge_level * p90);
        }
    }
    let r = pc / d;
    let world_to_ray = ray_frame(&cam.rotation, &r);
    // Half-extent of the grid in metres: the blob's box around the projected position.
    let reach = [
        (f64::from(blob.x) - 2.0 - px.x).abs(),
        (f64::from(blob.x + blob.w) + 2.0 - px.x).abs(),
        (f64::from(blob.y) - 2.0 - px.y).abs(),
        (f64::from(blob.y + blob.h) + 2.0 - px.y).abs(),
    ]
    .into_iter()
    .fold(0.0, f64::max)
        * 1.25
        + 3.0;
    let pixel_m = d / f;
    let sample = |spacing: f64, n: usize| -> Mask {
        let mut m = Mask::new(n, n);
        let ray_to_cam = (world_to_ray * cam.rotation.transpose()).transpose();
        let c = n as f64 / 2.0;
        for j in 0..n {
            for i in 0..n {
                let (a, b) = (
                    (i as f64 + 0.5 - c) * spacing,
                    (j as f64 + 0.5 - c) * spacing,
                );
                let dir = ray_to_cam * Vector3::new(a, b, d);
                if let Some(q) = cam.camera.project(&dir)
                    && bilinear(img, q.x, q.y) > t
                {
                    m.set(i, j);
                }
            }
        }
        m
    };
    let ss = params.supersample.max(1);
    let n_coarse = (2.0 * reach).ceil() as usize;
    let coarse = sample(pixel_m, n_coarse);
    let fine = sample(pixel_m / ss as f64, n_coarse * ss);
    let (moments, coarse_moments) = (Moments::of_mask(&fine), Moments::of_mask(&coarse));
    if moments.m00 < params.min_area_px * (ss * ss) as f64 {
        return Err(format!("the silhouette in the {name} image is too small"));
    }
    let mut raw = Mask::new(blob.w as usize + 4, blob.h as usize + 4);
    for j in 0..raw.height {
        for i in 0..raw.width {
            let (u, v) = (blob.x - 2 + i as i32, blob.y - 2 + j as i32);
            if u >= 0
                && v >= 0
                && (u as u32) < w
                && (v as u32) < h
                && f64::from(img.data[v as usize * w as usize + u as usize]) > t
            {
                raw.set(i, j);
            }
        }
    }
    Ok(Observed {
        world_to_ray,
        distance_m: d,
        spacing_m: pixel_m / ss as f64,
        mask: fine,
        moments,
        coarse,
        coarse_moments,
        coarse_spacing_m: pixel_m,
        raw,
        threshold: t,
    })
}

fn clip(r: &Rect, w: u32, h: u32) -> Rect {
    let x0 = r.x.max(0);
    let y0 = r.y.max(0);
    let x1 = (r.x + r.w).min(w as i32);
    let y1 = (r.y + r.h).min(h as i32);
    Rect {
        x: x0,
        y: y0,
        w: x1 - x0,
        h: y1 - y0,
    }
}
