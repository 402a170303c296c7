//! Finding the particle: threshold (fixed, Otsu's, or from the region's background and
//! particle levels) and outer contours in a region of the raw image (OpenCV), and the
//! centroid from image moments of the rectified blob.

use opencv::core::{self, Mat, Point, Scalar, Vector};
use opencv::imgproc;
use opencv::prelude::*;

use super::rectify::{Rect, Rectifier};

/// How the threshold is chosen.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Threshold {
    /// A fixed grey value: pixels above it are the particle.
    Fixed(f64),
    /// Otsu's threshold of the searched region.
    Otsu,
    /// From the searched region itself: its background level b (median) and noise σ
    /// (1.4826 · median absolute deviation), and the particle's level p (the brightest
    /// 3 × 3 mean): T = b + max(5σ, `MIN_CONTRAST_DN`, (p − b)/4). The cut sits just
    /// above the background and its noise, so the blob is the whole silhouette whatever
    /// the background, the particle's brightness or the gain (a higher cut keeps only
    /// the lit side, which the two cameras see from opposite sides, and biases the
    /// depth); 5σ keeps noise out (Otsu's split lands inside the noise when the particle
    /// is a few pixels of a large dark region). The region must be mostly background.
    Auto,
}

/// The smallest contrast over the background that `Threshold::Auto` calls a particle
/// (8-bit quantisation and compression noise stay below it).
pub const MIN_CONTRAST_DN: f64 = 10.0;

impl Threshold {
    /// The threshold a `threshold_method` parameter (`fixed`, `otsu` or `auto`) and a
    /// `threshold` value name.
    pub fn from_params(method: &str, value: f64) -> Threshold {
        match method {
            "otsu" => Threshold::Otsu,
            "auto" => Threshold::Auto,
            _ => Threshold::Fixed(value),
        }
    }
}

/// The `threshold` and `threshold_method` parameters of every kind that finds the
/// particle in camera images (`track.stereo`, `match.orientation`), so they cut it the
/// same way.
pub fn threshold_param_specs() -> Vec<dragflow_engine::ParamSpec> {
    use dragflow_engine::{ParamSpec, ParamType};
    use serde_json::json;
    vec![
        ParamSpec::optional(
            "threshold",
            ParamType::Float,
            json!(40.0),
            "grey value above which a pixel is particle (with threshold_method fixed)",
        )
        .unit("DN")
        .range(Some(0.0), Some(65535.0)),
        ParamSpec::optional(
            "threshold_method",
            ParamType::Choice(vec!["fixed".into(), "otsu".into(), "auto".into()]),
            json!("auto"),
            "auto: from each searched region's background, noise and particle levels, whatever the \
             shaft's grey level, the particle's brightness or the sensor's noise; fixed: `threshold` \
             (the paper's 40 DN, for a black background); otsu: Otsu's threshold of each searched region",
        ),
    ]
}

/// The outer contours found in a region.
#[derive(Clone, Debug)]
pub struct Search {
    /// Bounding boxes (image coordinates) of the contours of at least the minimum area.
    pub blobs: Vec<Rect>,
    /// The threshold used.
    pub threshold: f64,
}

/// OpenCV's errors while detecting, as messages.
fn cv(e: opencv::Error) -> String {
    crate::image::cv_msg("OpenCV")(e)
}

/// Thresholds `region` of a `width` × `height` grey image and returns its outer
/// contours of area ≥ `min_area` px.
pub fn search(
    gray: &[u8],
    width: u32,
    height: u32,
    region: &Rect,
    threshold: Threshold,
    min_area: f64,
) -> Result<Search, String> {
    let full = Mat::new_rows_cols_with_data(height as i32, width as i32, gray).map_err(cv)?;
    let roi = Mat::roi(
        &full,
        core::Rect::new(region.x, region.y, region.w, region.h),
    )
    .map_err(cv)?;
    let mut binary = Mat::default();
    let t = match threshold {
        Threshold::Fixed(t) => {
            imgproc::threshold(&roi, &mut binary, t, 255.0, imgproc::THRESH_BINARY).map_err(cv)?;
            t
        }
        Threshold::Otsu => imgproc::threshold(
            &roi,
            &mut binary,
            0.0,
            255.0,
            imgproc::THRESH_BINARY | imgproc::THRESH_OTSU,
        )
        .map_err(cv)?,
        Threshold::Auto => {
            let t = auto_threshold(gray, width, region, &roi)?;
            imgproc::threshold(&roi, &mut binary, t, 255.0, imgproc::THRESH_BINARY).map_err(cv)?;
            t
        }
    };
    let mut contours: Vector<Vector<Point>> = Vector::new();
    imgproc::find_contours(
        &binary,
        &mut contours,
        imgproc::RETR_EXTERNAL,
        imgproc::CHAIN_APPROX_SIMPLE,
        Point::new(region.x, region.y),
    )
    .map_err(cv)?;
    let mut blobs = Vec::new();
    for c in contours.iter() {
        // Area of the pixels, not of the polygon through their centres (a lone pixel
        // has polygon area 0): polygon area + half the perimeter + 1.
        let area = imgproc::contour_area(&c, false).map_err(cv)?
            + imgproc::arc_length(&c, true).map_err(cv)? / 2.0
            + 1.0;
        if area >= min_area {
            let b = imgproc::bounding_rect(&c).map_err(cv)?;
            blobs.push(Rect {
                x: b.x,
                y: b.y,
                w: b.width,
                h: b.height,
            });
        }
    }
    blobs.sort_by_key(|b| (b.y, b.x));
    Ok(Search {
        blobs,
        threshold: t,
    })
}

/// The median of a 256-bin histogram of `n` values.
fn histogram_median(hist: &[usize; 256], n: usize) -> f64 {
    let mut seen = 0;
    for (v, &c) in hist.iter().enumerate() {
        seen += c;
        if 2 * seen >= n {
            return v as f64;
        }
    }
    255.0
}

/// `Threshold::Auto`'s threshold of `region` (also `roi`, the same pixels as a Mat).
fn auto_threshold(
    gray: &[u8],
    width: u32,
    region: &Rect,
    roi: &impl core::ToInputArray,
) -> Result<f64, String> {
    let (x0, w) = (region.x as usize, region.w as usize);
    let (y0, h) = (region.y as usize, region.h as usize);
    if region.x < 0
        || region.y < 0
        || x0 + w > width as usize
        || (y0 + h) * width as usize > gray.len()
    {
        return Err(format!(
            "search region {}×{} at ({}, {}) outside the {width}-pixel-wide image",
            region.w, region.h, region.x, region.y
        ));
    }
    let mut hist = [0usize; 256];
    for y in y0..y0 + h {
        let row = y * width as usize + x0;
        for &v in &gray[row..row + w] {
            hist[v as usize] += 1;
        }
    }
    let n = w * h;
    if n == 0 {
        return Ok(255.0);
    }
    let background = histogram_median(&hist, n);
    let mut deviations = [0usize; 256];
    for (v, &c) in hist.iter().enumerate() {
        deviations[(v as f64 - background).abs() as usize] += c;
    }
    let sigma = 1.4826 * histogram_median(&deviations, n);
    // The particle's level from 3 × 3 means, so that one noisy pixel does not set it.
    let mut smooth = Mat::default();
    imgproc::blur(
        roi,
        &mut smooth,
        core::Size::new(3, 3),
        Point::new(-1, -1),
        core::BORDER_REPLICATE,
    )
    .map_err(cv)?;
    let mut peak = 0.0;
    core::min_max_loc(
        &smooth,
        None,
        Some(&mut peak),
        None,
        None,
        &core::no_array(),
    )
    .map_err(cv)?;
    let contrast = (5.0 * sigma)
        .max(MIN_CONTRAST_DN)
        .max((peak - background) / 4.0);
    Ok((background + contrast).min(254.0))
}

/// The particle's centroid in rectified coordinates.
#[derive(Clone, Copy, Debug)]
pub struct Centroid {
    /// Rectified column.
    pub u: f64,
    /// Rectified row.
    pub v: f64,
    /// Pixels of the blob.
    pub area: f64,
}

/// Resamples the rectified rectangle around raw blob `blob`, thresholds it, keeps the
/// largest outer contour (filled) and returns its centroid from image moments: binary
/// (every pixel weighs 1, as in the paper) or weighted by grey value.
pub fn centroid(
    rect: &Rectifier,
    gray: &[u8],
    width: u32,
    height: u32,
    blob: &Rect,
    threshold: f64,
    intensity: bool,
) -> Result<Option<Centroid>, String> {
    let Some(r) = rect.rect_bounds(blob) else {
        return Ok(None);
    };
    let r = Rect {
        x: r.x - 2,
        y: r.y - 2,
        w: r.w + 4,
        h: r.h + 4,
    };
    if r.w <= 0 || r.h <= 0 || r.w > 8192 || r.h > 8192 {
        return Ok(None);
    }
    let values = rect.remap(gray, width, height, &r);
    let binary: Vec<u8> = values
        .iter()
        .map(|&v| if f64::from(v) > threshold { 255 } else { 0 })
        .collect();
    let bin = Mat::new_rows_cols_with_data(r.h, r.w, &binary).map_err(cv)?;
    let mut contours: Vector<Vector<Point>> = Vector::new();
    imgproc::find_contours(
        &bin,
        &mut contours,
        imgproc::RETR_EXTERNAL,
        imgproc::CHAIN_APPROX_NONE,
        Point::new(0, 0),
    )
    .map_err(cv)?;
    let mut best = None;
    let mut best_area = -1.0;
    for (k, c) in contours.iter().enumerate() {
        let a = imgproc::contour_area(&c, false).map_err(cv)? + c.len() as f64;
        if a > best_area {
            best_area = a;
            best = Some(k);
        }
    }
    let Some(k) = best else {
        return Ok(None);
    };
    let mut mask = Mat::zeros(r.h, r.w, core::CV_8U)
        .map_err(cv)?
        .to_mat()
        .map_err(cv)?;
    imgproc::draw_contours(
        &mut mask,
        &contours,
        k as i32,
        Scalar::all(255.0),
        imgproc::FILLED,
        imgproc::LINE_8,
        &core::no_array(),
        i32::MAX,
        Point::new(0, 0),
    )
    .map_err(cv)?;
    let m = mask.data_bytes().map_err(cv)?;
    let (mut m00, mut m10, mut m01, mut count) = (0.0, 0.0, 0.0, 0.0);
    for j in 0..r.h as usize {
        for i in 0..r.w as usize {
            let k = j * r.w as usize + i;
            if m[k] == 0 || binary[k] == 0 {
                continue;
            }
            let w = if intensity { f64::from(values[k]) } else { 1.0 };
            m00 += w;
            m10 += w * i as f64;
            m01 += w * j as f64;
            count += 1.0;
        }
    }
    if m00 <= 0.0 {
        return Ok(None);
    }
    Ok(Some(Centroid {
        u: f64::from(r.x) + m10 / m00,
        v: f64::from(r.y) + m01 / m00,
        area: count,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A `w` × `h` image: background `b` plus a fixed pattern of ±`n` DN, and a disc of
    /// radius `r` px at level `p` in the middle.
    fn scene(w: usize, h: usize, b: f64, n: f64, r: f64, p: f64) -> Vec<u8> {
        let mut img = Vec::with_capacity(w * h);
        for y in 0..h {
            for x in 0..w {
                let noise = [-1.0, 0.0, 1.0, 0.0, -1.0, 1.0][(x * 7 + y * 3) % 6] * n;
                let (dx, dy) = (x as f64 - w as f64 / 2.0, y as f64 - h as f64 / 2.0);
                let v = if dx * dx + dy * dy <= r * r {
                    p
                } else {
                    b + noise
                };
                img.push(v.round().clamp(0.0, 255.0) as u8);
            }
        }
        img
    }

    fn auto(img: &[u8], w: usize, h: usize) -> f64 {
        let region = Rect {
            x: 0,
            y: 0,
            w: w as i32,
            h: h as i32,
        };
        let s = search(img, w as u32, h as u32, &region, Threshold::Auto, 3.0).unwrap();
        assert_eq!(s.blobs.len(), 1, "one particle");
        s.threshold
    }

    #[test]
    fn auto_threshold_follows_the_background_noise_and_contrast() {
        // Clean black background, bright particle: a quarter of the contrast.
        let t = auto(&scene(120, 80, 0.0, 0.0, 10.0, 200.0), 120, 80);
        assert_eq!(t, 50.0);
        // Bright background 70 DN: the same contrast over it.
        let t = auto(&scene(120, 80, 70.0, 0.0, 10.0, 250.0), 120, 80);
        assert_eq!(t, 70.0 + 45.0);
        // Noise: the pattern's median absolute deviation is 1 · n, so 5 · 1.4826 · n over
        // the background when that exceeds a quarter of the contrast.
        let t = auto(&scene(120, 80, 70.0, 8.0, 10.0, 130.0), 120, 80);
        assert!((t - (70.0 + 5.0 * 1.4826 * 8.0)).abs() < 1e-9, "{t}");
        // Low contrast on a clean background: never below MIN_CONTRAST_DN.
        let t = auto(&scene(120, 80, 20.0, 0.0, 10.0, 45.0), 120, 80);
        assert_eq!(t, 20.0 + MIN_CONTRAST_DN);
    }
}
