//! Checkerboard corner detection with sub-pixel refinement.
//!
//! The classic detector (`findChessboardCorners`) searches a smoothed half-size copy of
//! large images first, which is several times faster, and the smoothed full image where
//! that finds nothing (distant boards whose squares become too small at half size);
//! `cornerSubPix` then refines every corner on the full image, with a window sized to
//! the corner spacing so that it never reaches a neighbouring corner. `findChessboard-
//! CornersSB` (OpenCV's sector-based detector, sub-pixel by itself) is the alternative.
//!
//! Corner order: OpenCV returns the corners row by row but may start at either end of
//! the board. For boards with `cols != rows` the only ambiguity is a half turn, so the
//! order is made canonical: the first row runs left to right in the image. Both cameras
//! of a rig then number the same physical corners the same way.

use opencv::core::{self, Mat, Point2f, Size, TermCriteria, Vector};
use opencv::prelude::*;
use opencv::{calib3d, imgproc};

/// Which detector to use.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Detector {
    /// `findChessboardCorners` + `cornerSubPix`.
    Classic,
    /// `findChessboardCornersSB` (with `CALIB_CB_ACCURACY`).
    Sb,
}

/// Images wider than this are searched at half size (then refined at full size).
const DETECT_MAX_WIDTH: i32 = 1280;
/// Largest offset of a corner from the midpoint of its neighbours, in spacings.
const GRID_TOLERANCE: f32 = 0.25;
/// σ of the smoothing before the board search at full size, px.
const SEARCH_BLUR_PX: f64 = 1.5;
/// The refinement window's half-size as a fraction of the smallest corner spacing.
const WINDOW_FRACTION: f32 = 0.3;
/// Bounds of the refinement window's half-size, px.
const WINDOW_MIN: i32 = 2;
const WINDOW_MAX: i32 = 15;

/// Finds the `cols × rows` inner corners of a board in an 8-bit grey image, in
/// canonical order. `Err` says why not (for the list of rejected views).
pub fn find_corners(
    img: &Mat,
    cols: u32,
    rows: u32,
    detector: Detector,
) -> Result<Vec<[f32; 2]>, String> {
    let pattern = Size::new(cols as i32, rows as i32);
    match detector {
        Detector::Classic => classic(img, pattern, cols, rows),
        Detector::Sb => {
            let mut corners = Vector::<Point2f>::new();
            let flags = calib3d::CALIB_CB_EXHAUSTIVE
                | calib3d::CALIB_CB_ACCURACY
                | calib3d::CALIB_CB_NORMALIZE_IMAGE;
            let found = calib3d::find_chessboard_corners_sb(img, pattern, &mut corners, flags)
                .map_err(cv)?;
            if !found || corners.len() != (cols * rows) as usize {
                return Err(not_found(cols, rows));
            }
            let out = canonical(&corners, cols);
            grid_consistency(&out, cols as usize, rows as usize)?;
            Ok(out)
        }
    }
}

/// OpenCV's errors while finding corners, as messages.
fn cv(e: opencv::Error) -> String {
    crate::image::cv_msg("OpenCV")(e)
}

fn not_found(cols: u32, rows: u32) -> String {
    format!("no board of {cols}×{rows} inner corners found")
}

/// Corners row by row with the first row running left to right.
fn canonical(corners: &Vector<Point2f>, cols: u32) -> Vec<[f32; 2]> {
    let mut out: Vec<[f32; 2]> = corners.iter().map(|p| [p.x, p.y]).collect();
    if out[cols as usize - 1][0] < out[0][0] {
        out.reverse();
    }
    out
}

/// `findChessboardCorners` on the smoothed half-size image, then on the smoothed full
/// image; each hit is refined with `cornerSubPix` and must pass the grid check.
fn classic(img: &Mat, pattern: Size, cols: u32, rows: u32) -> Result<Vec<[f32; 2]>, String> {
    let flags = calib3d::CALIB_CB_ADAPTIVE_THRESH
        | calib3d::CALIB_CB_NORMALIZE_IMAGE
        | calib3d::CALIB_CB_FAST_CHECK;
    let mut problem = None;
    let half = img.cols() > DETECT_MAX_WIDTH;
    for at_half in [true, false] {
        if at_half && !half {
            continue;
        }
        let mut corners = Vector::<Point2f>::new();
        let found = if at_half {
            let mut small = Mat::default();
            imgproc::resize(
                img,
                &mut small,
                Size::new(0, 0),
                0.5,
                0.5,
                imgproc::INTER_AREA,
            )
            .map_err(cv)?;
            let found = calib3d::find_chessboard_corners(
                &smoothed(&small, 1.0)?,
                pattern,
                &mut corners,
                flags,
            )
            .map_err(cv)?;
            // Pixel k of the half-size image averages full-size pixels 2k and 2k+1.
            corners = corners
                .iter()
                .map(|p| Point2f::new(2.0 * p.x + 0.5, 2.0 * p.y + 0.5))
                .collect();
            found
        } else {
            calib3d::find_chessboard_corners(
                &smoothed(img, SEARCH_BLUR_PX)?,
                pattern,
                &mut corners,
                flags,
            )
            .map_err(cv)?
        };
        if !found || corners.len() != (cols * rows) as usize {
            continue;
        }
        let half_window = window_half_size(&corners, cols as usize);
        let criteria =
            TermCriteria::new(core::TermCriteria_COUNT + core::TermCriteria_EPS, 100, 1e-4)
                .map_err(cv)?;
        imgproc::corner_sub_pix(
            img,
            &mut corners,
            Size::new(half_window, half_window),
            Size::new(-1, -1),
            criteria,
        )
        .map_err(cv)?;
        let out = canonical(&corners, cols);
        match grid_consistency(&out, cols as usize, rows as usize) {
            Ok(()) => return Ok(out),
            Err(e) => problem = Some(e),
        }
    }
    Err(problem.unwrap_or_else(|| not_found(cols, rows)))
}

/// Rejects detections with a corner off the grid: along every row and column a corner
/// lies near the midpoint of its two neighbours (perspective and lens distortion move it
/// by a few per cent of the spacing; a misplaced corner by most of a square).
fn grid_consistency(c: &[[f32; 2]], cols: usize, rows: usize) -> Result<(), String> {
    let at = |i: usize, j: usize| c[j * cols + i];
    let mut worst = (0f32, 0usize);
    let mut check = |a: [f32; 2], m: [f32; 2], b: [f32; 2], k: usize| {
        let spacing = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt() / 2.0;
        let off =
            ((m[0] - (a[0] + b[0]) / 2.0).powi(2) + (m[1] - (a[1] + b[1]) / 2.0).powi(2)).sqrt();
        let ratio = if spacing > 0.0 {
            off / spacing
        } else {
            f32::INFINITY
        };
        if ratio > worst.0 {
            worst = (ratio, k);
        }
    };
    for j in 0..rows {
        for i in 1..cols - 1 {
            check(at(i - 1, j), at(i, j), at(i + 1, j), j * cols + i);
        }
    }
    for j in 1..rows - 1 {
        for i in 0..cols {
            check(at(i, j - 1), at(i, j), at(i, j + 1), j * cols + i);
        }
    }
    if worst.0 > GRID_TOLERANCE {
        return Err(format!(
            "board found but its corners are not a grid (corner {} is {:.0} % of a square off its neighbours' line)",
            worst.1,
            worst.0 * 100.0
        ));
    }
    Ok(())
}

/// A Gaussian-smoothed copy for the board search. Sensor noise makes
/// `findChessboardCorners` find thousands of spurious quads, and its quad linking then
/// takes tens of seconds per image (measured: 27 s on a 1920×1080 frame with 10 DN
/// read noise, 4 ms once smoothed); the refinement still runs on the original image.
fn smoothed(img: &Mat, sigma: f64) -> Result<Mat, String> {
    let mut out = Mat::default();
    imgproc::gaussian_blur_def(img, &mut out, Size::new(0, 0), sigma).map_err(|e| e.message)?;
    Ok(out)
}

/// Half-size of the `cornerSubPix` window: a fraction of the smallest distance between
/// neighbouring corners.
fn window_half_size(corners: &Vector<Point2f>, cols: usize) -> i32 {
    let pts: Vec<Point2f> = corners.to_vec();
    let mut min = f32::MAX;
    for (k, p) in pts.iter().enumerate() {
        let mut neighbours = vec![];
        if (k + 1) % cols != 0 && k + 1 < pts.len() {
            neighbours.push(pts[k + 1]);
        }
        if k + cols < pts.len() {
            neighbours.push(pts[k + cols]);
        }
        for q in neighbours {
            min = min.min(((p.x - q.x).powi(2) + (p.y - q.y).powi(2)).sqrt());
        }
    }
    ((min * WINDOW_FRACTION).round() as i32).clamp(WINDOW_MIN, WINDOW_MAX)
}
