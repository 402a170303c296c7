//! The calibration artifacts: `StereoCalibration` (two cameras, their extrinsics and the
//! rectification) and `Calibration` (one camera), as the structs the nodes exchange.
//!
//! On disk each artifact holds the struct as JSON (`calibration.json`, every field) and
//! as an OpenCV FileStorage YAML (`calibration.yml`, the matrices under OpenCV's usual
//! names) for Python and C++ users. Matrices are row-major nested arrays.

use std::fmt::Write as _;

use nalgebra::{Matrix3, Rotation3, Vector3};
use serde::{Deserialize, Serialize};

use crate::camera::{Camera, Rig};

/// Artifact type of a stereo calibration.
pub const STEREO_CALIBRATION: &str = "StereoCalibration";
/// Artifact type of a single-camera calibration.
pub const CALIBRATION: &str = "Calibration";
/// The JSON file of both artifact types.
pub const JSON_FILE: &str = "calibration.json";
/// The FileStorage YAML file of both artifact types.
pub const YAML_FILE: &str = "calibration.yml";

/// A 3 × 3 matrix, row-major.
pub type Mat3 = [[f64; 3]; 3];
/// A 3 × 4 matrix, row-major.
pub type Mat34 = [[f64; 4]; 3];
/// A 4 × 4 matrix, row-major.
pub type Mat4 = [[f64; 4]; 4];

/// The checkerboard a calibration was computed from.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BoardInfo {
    /// Inner corners per row.
    pub cols: u32,
    /// Inner corners per column.
    pub rows: u32,
    /// Side of one square, mm.
    pub square_mm: f64,
}

/// One view that entered a calibration, with its reprojection error.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ViewError {
    /// Position in the sorted input.
    pub index: usize,
    /// The image file(s) of this view: one for a single camera, left then right for a pair.
    pub files: Vec<String>,
    /// RMS reprojection error per camera, px.
    pub rms_px: Vec<f64>,
}

/// A view left out, and why.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RejectedView {
    /// Position in the sorted input.
    pub index: usize,
    /// The image file(s).
    pub files: Vec<String>,
    /// Why it was left out ("no 9×6 board found in right image", "corrupt image: …").
    pub reason: String,
}

/// Calibration of one camera.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MonoCalibration {
    /// Image width, px.
    pub image_width: u32,
    /// Image height, px.
    pub image_height: u32,
    /// Camera matrix.
    #[serde(rename = "K")]
    pub k: Mat3,
    /// Distortion k1 k2 p1 p2 k3.
    #[serde(rename = "D")]
    pub d: [f64; 5],
    /// RMS reprojection error over all views, px.
    pub rms_px: Option<f64>,
    /// Standard deviations of fx fy cx cy k1 k2 p1 p2 k3, from the calibration's
    /// covariance (empty for imported calibrations).
    pub std_intrinsics: Vec<f64>,
    /// The board used (absent for imported calibrations).
    pub board: Option<BoardInfo>,
    /// Views used.
    pub views: Vec<ViewError>,
    /// Views rejected.
    pub rejected: Vec<RejectedView>,
}

/// Calibration of a stereo rig, with the rectification.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StereoCalibration {
    /// Image width, px (both cameras).
    pub image_width: u32,
    /// Image height, px.
    pub image_height: u32,
    /// Camera matrix of the left camera.
    #[serde(rename = "K1")]
    pub k1: Mat3,
    /// Distortion of the left camera, k1 k2 p1 p2 k3.
    #[serde(rename = "D1")]
    pub d1: [f64; 5],
    /// Camera matrix of the right camera.
    #[serde(rename = "K2")]
    pub k2: Mat3,
    /// Distortion of the right camera.
    #[serde(rename = "D2")]
    pub d2: [f64; 5],
    /// Rotation from the left camera frame to the right one (X_r = R X_l + T).
    #[serde(rename = "R")]
    pub r: Mat3,
    /// Translation from the left camera frame to the right one, in the board's unit (m).
    #[serde(rename = "T")]
    pub t: [f64; 3],
    /// Essential matrix.
    #[serde(rename = "E")]
    pub e: Mat3,
    /// Fundamental matrix.
    #[serde(rename = "F")]
    pub f: Mat3,
    /// Rectifying rotation of the left camera.
    #[serde(rename = "R1")]
    pub r1: Mat3,
    /// Rectifying rotation of the right camera.
    #[serde(rename = "R2")]
    pub r2: Mat3,
    /// Projection matrix of the rectified left camera.
    #[serde(rename = "P1")]
    pub p1: Mat34,
    /// Projection matrix of the rectified right camera.
    #[serde(rename = "P2")]
    pub p2: Mat34,
    /// Disparity-to-depth matrix.
    #[serde(rename = "Q")]
    pub q: Mat4,
    /// Rectification free scaling (0: only valid pixels, 1: all source pixels).
    pub alpha: f64,
    /// Valid pixel rectangles of the rectified images: x, y, width, height.
    pub valid_roi: [[i32; 4]; 2],
    /// RMS reprojection error of the left camera's own calibration, px.
    pub rms_left_px: Option<f64>,
    /// RMS reprojection error of the right camera's own calibration, px.
    pub rms_right_px: Option<f64>,
    /// RMS reprojection error of the stereo calibration (both cameras), px.
    pub rms_stereo_px: Option<f64>,
    /// Standard deviations of fx fy cx cy k1 k2 p1 p2 k3 per camera (single-camera step).
    pub std_intrinsics: [Vec<f64>; 2],
    /// The board used (absent for imported calibrations).
    pub board: Option<BoardInfo>,
    /// Pairs used.
    pub views: Vec<ViewError>,
    /// Pairs rejected.
    pub rejected: Vec<RejectedView>,
}

/// A nalgebra matrix from a row-major array.
pub fn to_matrix3(m: &Mat3) -> Matrix3<f64> {
    Matrix3::from_fn(|r, c| m[r][c])
}

/// A row-major array from a nalgebra matrix.
pub fn from_matrix3(m: &Matrix3<f64>) -> Mat3 {
    std::array::from_fn(|r| std::array::from_fn(|c| m[(r, c)]))
}

fn camera(k: &Mat3, d: &[f64; 5], width: u32, height: u32) -> Camera {
    Camera {
        width,
        height,
        fx: k[0][0],
        fy: k[1][1],
        cx: k[0][2],
        cy: k[1][2],
        dist: *d,
    }
}

impl MonoCalibration {
    /// The calibrated camera (skew, which OpenCV keeps at zero, is dropped).
    pub fn camera(&self) -> Camera {
        camera(&self.k, &self.d, self.image_width, self.image_height)
    }

    /// A few lines for `show`.
    pub fn summary(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(s, "{}", camera_line("camera", &self.camera()));
        let _ = writeln!(s, "RMS {}", rms(self.rms_px));
        views_lines(&mut s, &self.views, &self.rejected);
        s
    }
}

impl StereoCalibration {
    /// The calibrated rig.
    pub fn rig(&self) -> Rig {
        Rig {
            left: camera(&self.k1, &self.d1, self.image_width, self.image_height),
            right: camera(&self.k2, &self.d2, self.image_width, self.image_height),
            r: to_matrix3(&self.r),
            t: Vector3::from(self.t),
        }
    }

    /// Baseline |T|, m.
    pub fn baseline_m(&self) -> f64 {
        Vector3::from(self.t).norm()
    }

    /// A few lines for `show`.
    pub fn summary(&self) -> String {
        let rig = self.rig();
        let mut s = String::new();
        let _ = writeln!(s, "{} × {} px", self.image_width, self.image_height);
        let _ = writeln!(s, "{}", camera_line("left ", &rig.left));
        let _ = writeln!(s, "{}", camera_line("right", &rig.right));
        let angle = Rotation3::from_matrix_unchecked(rig.r).angle().to_degrees();
        let _ = writeln!(
            s,
            "baseline {:.4} m, T = [{:.4}, {:.4}, {:.4}] m, rotation {:.3}°",
            self.baseline_m(),
            self.t[0],
            self.t[1],
            self.t[2],
            angle
        );
        let _ = writeln!(
            s,
            "RMS left {}, right {}, stereo {}",
            rms(self.rms_left_px),
            rms(self.rms_right_px),
            rms(self.rms_stereo_px)
        );
        let _ = writeln!(
            s,
            "rectified: f = {:.2} px, alpha {}, valid left {:?}, right {:?}",
            self.p1[0][0], self.alpha, self.valid_roi[0], self.valid_roi[1]
        );
        views_lines(&mut s, &self.views, &self.rejected);
        s
    }
}

fn camera_line(label: &str, c: &Camera) -> String {
    format!(
        "{label} fx {:.2} fy {:.2} cx {:.2} cy {:.2} px, k1 {:.5} k2 {:.5} p1 {:.6} p2 {:.6} k3 {:.5}",
        c.fx, c.fy, c.cx, c.cy, c.dist[0], c.dist[1], c.dist[2], c.dist[3], c.dist[4]
    )
}

fn rms(v: Option<f64>) -> String {
    v.map(|v| format!("{v:.4} px"))
        .unwrap_or_else(|| "unknown".into())
}

fn views_lines(s: &mut String, views: &[ViewError], rejected: &[RejectedView]) {
    if views.is_empty() && rejected.is_empty() {
        return;
    }
    let worst = views
        .iter()
        .flat_map(|v| v.rms_px.iter().map(move |e| (e, v)))
        .max_by(|a, b| a.0.total_cmp(b.0));
    let _ = write!(s, "{} views used", views.len());
    if let Some((e, v)) = worst {
        let _ = write!(s, " (worst {:.3} px: {})", e, v.files.join(" + "));
    }
    let _ = writeln!(s, ", {} rejected", rejected.len());
    for r in rejected {
        let _ = writeln!(s, "  rejected {}: {}", r.files.join(" + "), r.reason);
    }
}
