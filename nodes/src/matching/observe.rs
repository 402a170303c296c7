//! The particle's silhouette in one camera image, resampled into the *ray frame*: the
//! plane through the tracked position perpendicular to the ray from the camera, in
//! metres, on a grid `supersample` times finer than the image. Each grid sample maps
//! back through the full (distorted) camera model to the raw image and is bilinearly
//! interpolated there, then thresholded, so the silhouette's outline is sub-pixel and
//! the view is the one a camera on the ray would have (off-axis skew removed).

use nalgebra::{Matrix3, Vector2, Vector3};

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

impl Observed {
    /// A silhouette from its grids: `[fine, coarse, raw]`, the fine grid `supersample`
    /// times finer than the coarse one of spacing `coarse_spacing_m`; the fine spacing and
    /// both grids' moments follow from them.
    pub fn new(
        world_to_ray: Matrix3<f64>,
        distance_m: f64,
        coarse_spacing_m: f64,
        supersample: usize,
        [mask, coarse, raw]: [Mask; 3],
        threshold: f64,
    ) -> Observed {
        Observed {
            world_to_ray,
            distance_m,
            spacing_m: coarse_spacing_m / supersample as f64,
            moments: Moments::of_mask(&mask),
            mask,
            coarse_moments: Moments::of_mask(&coarse),
            coarse,
            coarse_spacing_m,
            raw,
            threshold,
        }
    }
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
    // Truncation is the floor of these non-negative values (and no libm call).
    let (x0, y0) = (u as usize, v as usize);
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
    let sampler = GridSampler {
        img,
        camera: &cam.camera,
        ray_to_cam: (world_to_ray * cam.rotation.transpose()).transpose(),
        distance_m: d,
        threshold: t,
    };
    let ss = params.supersample.max(1);
    let n_coarse = (2.0 * reach).ceil() as usize;
    let coarse = sampler.every_sample(pixel_m, n_coarse);
    let fine = sampler.by_blocks(pixel_m / ss as f64, n_coarse, ss);
    // The area of a binary mask is its count (its moment m00).
    if (fine.count() as f64) < params.min_area_px * (ss * ss) as f64 {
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
    Ok(Observed::new(
        world_to_ray,
        d,
        pixel_m,
        ss,
        [fine, coarse, raw],
        t,
    ))
}

/// The thresholded image resampled on a square grid across the ray, centred on it:
/// sample (i, j) of an `n` × `n` grid of spacing `s` lies at ((i + ½ − n/2) s,
/// (j + ½ − n/2) s) in the ray frame, at the tracked distance, and is set when the
/// bilinear interpolation of the image where it projects is above the threshold.
struct GridSampler<'a> {
    img: &'a Gray,
    camera: &'a Camera,
    /// Ray frame → camera frame.
    ray_to_cam: Matrix3<f64>,
    distance_m: f64,
    threshold: f64,
}

/// How far (px) the image of a block of samples may bulge out of the box of its
/// corners' images: the camera model bends a pixel-sized square by far less.
const BLOCK_MARGIN_PX: f64 = 0.25;

impl GridSampler<'_> {
    /// Where the ray-frame point (a, b) projects in the image.
    fn image_point(&self, a: f64, b: f64) -> Option<Vector2<f64>> {
        self.camera
            .project(&(self.ray_to_cam * Vector3::new(a, b, self.distance_m)))
    }

    fn is_set(&self, a: f64, b: f64) -> bool {
        self.image_point(a, b)
            .is_some_and(|q| bilinear(self.img, q.x, q.y) > self.threshold)
    }

    /// The grid of `n` × `n` samples of spacing `spacing`, every sample evaluated.
    fn every_sample(&self, spacing: f64, n: usize) -> Mask {
        let mut m = Mask::new(n, n);
        let c = n as f64 / 2.0;
        for j in 0..n {
            for i in 0..n {
                if self.is_set(
                    (i as f64 + 0.5 - c) * spacing,
                    (j as f64 + 0.5 - c) * spacing,
                ) {
                    m.set(i, j);
                }
            }
        }
        m
    }

    /// The same grid as [`every_sample`](Self::every_sample) with `n` = `blocks` ·
    /// `block`, without evaluating the blocks of `block` × `block` samples that cannot
    /// be set. A bilinear interpolation lies between its four pixels, so a sample can
    /// only be set when one of the pixels around where it projects is above the
    /// threshold; the samples of a block project inside the box of the images of the
    /// block's corners (widened by [`BLOCK_MARGIN_PX`]), and a block whose box holds no
    /// such pixel is left clear. Most of the grid is background, so most blocks cost
    /// one corner's projection instead of `block`² samples.
    fn by_blocks(&self, spacing: f64, blocks: usize, block: usize) -> Mask {
        let n = blocks * block;
        // A negative threshold sets the samples outside the image too.
        if block <= 1 || self.threshold < 0.0 {
            return self.every_sample(spacing, n);
        }
        let c = n as f64 / 2.0;
        // Block corners: half a sample outside the block's outer samples.
        let edge = |k: usize| ((k * block) as f64 - c) * spacing;
        let corners: Vec<Option<Vector2<f64>>> = (0..=blocks)
            .flat_map(|jb| (0..=blocks).map(move |ib| (ib, jb)))
            .map(|(ib, jb)| self.image_point(edge(ib), edge(jb)))
            .collect();
        let hot = HotPixels::new(self.img, self.threshold, corners.iter().flatten());
        let mut m = Mask::new(n, n);
        for jb in 0..blocks {
            for ib in 0..blocks {
                let at = |di: usize, dj: usize| corners[(jb + dj) * (blocks + 1) + ib + di];
                let quad = [at(0, 0), at(1, 0), at(0, 1), at(1, 1)];
                if let [Some(a), Some(b), Some(e), Some(g)] = quad {
                    let (u0, u1) = (
                        a.x.min(b.x).min(e.x).min(g.x),
                        a.x.max(b.x).max(e.x).max(g.x),
                    );
                    let (v0, v1) = (
                        a.y.min(b.y).min(e.y).min(g.y),
                        a.y.max(b.y).max(e.y).max(g.y),
                    );
                    if !hot.any_around(
                        [u0 - BLOCK_MARGIN_PX, u1 + BLOCK_MARGIN_PX],
                        [v0 - BLOCK_MARGIN_PX, v1 + BLOCK_MARGIN_PX],
                    ) {
                        continue;
                    }
                }
                for j in jb * block..(jb + 1) * block {
                    for i in ib * block..(ib + 1) * block {
                        if self.is_set(
                            (i as f64 + 0.5 - c) * spacing,
                            (j as f64 + 0.5 - c) * spacing,
                        ) {
                            m.set(i, j);
                        }
                    }
                }
            }
        }
        m
    }
}

/// Counts of the pixels above a threshold over a window of an image (a summed-area
/// table), to ask whether a box of image positions can interpolate above it.
struct HotPixels {
    /// The window: pixels x0 .. x0 + w, y0 .. y0 + h.
    x0: i64,
    y0: i64,
    w: i64,
    h: i64,
    /// (w + 1) × (h + 1) prefix sums.
    sums: Vec<u32>,
}

impl HotPixels {
    /// The window over the pixels around `points` (clipped to the image).
    fn new<'p>(
        img: &Gray,
        threshold: f64,
        points: impl Iterator<Item = &'p Vector2<f64>>,
    ) -> HotPixels {
        let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        for p in points {
            lo = [lo[0].min(p.x), lo[1].min(p.y)];
            hi = [hi[0].max(p.x), hi[1].max(p.y)];
        }
        let (iw, ih) = (i64::from(img.width), i64::from(img.height));
        // Finite (it came from the points) or an empty window.
        let clip = |v: f64, n: i64| (v.floor() as i64).clamp(0, n);
        let (x0, y0) = (clip(lo[0] - 2.0, iw), clip(lo[1] - 2.0, ih));
        let (x1, y1) = (clip(hi[0] + 3.0, iw), clip(hi[1] + 3.0, ih));
        let (w, h) = ((x1 - x0).max(0), (y1 - y0).max(0));
        let stride = (w + 1) as usize;
        let mut sums = vec![0u32; stride * (h + 1) as usize];
        for y in 0..h {
            let row = &img.data[((y0 + y) * iw + x0) as usize..][..w as usize];
            let mut run = 0u32;
            for (x, &g) in row.iter().enumerate() {
                // A hair below the threshold: an interpolation of pixels at the
                // threshold can round above it.
                run += u32::from(f64::from(g) > threshold - 1e-9);
                let k = (y as usize + 1) * stride + x + 1;
                sums[k] = sums[k - stride] + run;
            }
        }
        HotPixels { x0, y0, w, h, sums }
    }

    /// Whether an image position in the box `u` × `v` can interpolate above the
    /// threshold: whether a pixel of the cells the box touches is above it. Positions
    /// outside the image interpolate to nothing. The box lies within a pixel of the
    /// points the window was made for (each block's box does); the window holds two
    /// pixels more on each side.
    fn any_around(&self, u: [f64; 2], v: [f64; 2]) -> bool {
        if !(u[0].is_finite() && u[1].is_finite() && v[0].is_finite() && v[1].is_finite()) {
            return true;
        }
        // The cells' pixels: floor(u0) .. floor(u1) + 1, inclusive.
        let (a, b) = (
            u[0].floor() as i64 - self.x0,
            u[1].floor() as i64 + 1 - self.x0,
        );
        let (e, g) = (
            v[0].floor() as i64 - self.y0,
            v[1].floor() as i64 + 1 - self.y0,
        );
        let (a, b) = (a.max(0), b.min(self.w - 1));
        let (e, g) = (e.max(0), g.min(self.h - 1));
        if a > b || e > g {
            return false;
        }
        let stride = (self.w + 1) as usize;
        let at = |x: i64, y: i64| self.sums[y as usize * stride + x as usize];
        let (b, g) = (b + 1, g + 1);
        at(b, g) + at(a, e) - at(a, g) - at(b, e) > 0
    }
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

#[cfg(test)]
mod tests {
    use super::*;
    use dragflow_geometry::test_random::Lcg;

    /// A noisy dark image with bright discs of several grey levels, a lone bright
    /// pixel and a one-pixel line: outlines at every sub-pixel offset.
    fn scene(rng: &mut Lcg) -> Gray {
        let (w, h) = (160u32, 120u32);
        let mut data: Vec<u8> = (0..w * h).map(|_| (rng.uniform() * 12.0) as u8).collect();
        for _ in 0..6 {
            let (cx, cy) = (rng.uniform() * 160.0, rng.uniform() * 120.0);
            let (r, level) = (2.0 + rng.uniform() * 14.0, 30.0 + rng.uniform() * 200.0);
            for y in 0..h {
                for x in 0..w {
                    let d = (f64::from(x) - cx).hypot(f64::from(y) - cy);
                    if d < r {
                        data[(y * w + x) as usize] = (level * (1.0 - 0.3 * d / r)) as u8;
                    }
                }
            }
        }
        data[(60 * w + 30) as usize] = 250;
        for x in 100..130 {
            data[(20 * w + x) as usize] = 90;
        }
        Gray {
            width: w,
            height: h,
            data,
        }
    }

    #[test]
    fn sampling_by_blocks_sets_exactly_the_samples_every_sample_sets() {
        let mut rng = Lcg(17);
        let camera = Camera::from_sensor(160, 120, 6.0, 20.0, [-0.2, 0.06, 0.001, -0.0008, -0.01]);
        let f = camera.fx;
        let mut checked = 0;
        for _ in 0..4 {
            let img = scene(&mut rng);
            for _ in 0..6 {
                // A ray somewhere in the image (the grid may hang over its border).
                let r = camera
                    .ray(rng.uniform() * 160.0, rng.uniform() * 120.0)
                    .unwrap()
                    .normalize();
                let d = 0.5 + rng.uniform();
                let world_to_ray = ray_frame(&Matrix3::identity(), &r);
                for threshold in [-1.0, 0.0, 11.0, 40.0, 40.5, 89.999, 90.0, 180.3, 255.0] {
                    let sampler = GridSampler {
                        img: &img,
                        camera: &camera,
                        ray_to_cam: world_to_ray.transpose(),
                        distance_m: d,
                        threshold,
                    };
                    let pixel_m = d / f;
                    for (blocks, block) in [(40, 4), (33, 3), (25, 1)] {
                        let spacing = pixel_m / block as f64;
                        let every = sampler.every_sample(spacing, blocks * block);
                        let quick = sampler.by_blocks(spacing, blocks, block);
                        assert_eq!(every, quick, "threshold {threshold}, block {block}");
                        checked += every.count();
                    }
                }
            }
        }
        assert!(checked > 100_000, "{checked} set samples compared");
    }

    #[test]
    fn the_hot_pixel_window_answers_as_a_scan_of_the_image_does() {
        let mut rng = Lcg(3);
        let img = scene(&mut rng);
        let pts = [Vector2::new(20.3, 10.7), Vector2::new(150.2, 117.9)];
        let hot = HotPixels::new(&img, 60.5, pts.iter());
        for _ in 0..3000 {
            // Boxes inside the window, as every block's box is.
            let (u, v) = (rng.uniform() * 125.0 + 20.0, rng.uniform() * 103.0 + 11.0);
            let (du, dv) = (rng.uniform() * 3.0, rng.uniform() * 3.0);
            let mut any = false;
            for y in (v.floor() as i64)..=((v + dv).floor() as i64 + 1) {
                for x in (u.floor() as i64)..=((u + du).floor() as i64 + 1) {
                    if (0..160).contains(&x) && (0..120).contains(&y) {
                        any |= f64::from(img.data[(y * 160 + x) as usize]) > 60.5;
                    }
                }
            }
            assert_eq!(hot.any_around([u, u + du], [v, v + dv]), any, "{u} {v}");
        }
        // Wholly outside the image: nothing to interpolate.
        assert!(!hot.any_around([170.0, 171.0], [10.0, 11.0]));
    }
}
