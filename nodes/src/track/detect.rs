//! Finding the particle: threshold (fixed or Otsu) and outer contours in a region of
//! the raw image (OpenCV), and the centroid from image moments of the rectified blob.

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
}

impl Threshold {
    /// The threshold a `threshold_method` parameter (`fixed` or `otsu`) and a
    /// `threshold` value name.
    pub fn from_params(method: &str, value: f64) -> Threshold {
        if method == "otsu" {
            Threshold::Otsu
        } else {
            Threshold::Fixed(value)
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
            "grey value above which a pixel is particle",
        )
        .unit("DN")
        .range(Some(0.0), Some(65535.0)),
        ParamSpec::optional(
            "threshold_method",
            ParamType::Choice(vec!["fixed".into(), "otsu".into()]),
            json!("fixed"),
            "fixed: `threshold`; otsu: Otsu's threshold of each searched region",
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

fn cv(e: opencv::Error) -> String {
    format!("OpenCV: {e}")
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
