//! The OpenCV solvers: Zhang's calibration per camera (`calibrateCamera`), the joint
//! stereo calibration (`stereoCalibrate`) and the rectification (`stereoRectify`), with
//! conversions between OpenCV matrices and the artifact's row-major arrays.

use opencv::calib3d;
use opencv::core::{self, Mat, Point2f, Point3f, Rect, Size, TermCriteria, Vector};
use opencv::prelude::*;

use super::model::{Mat3, Mat4, Mat34};

/// Calibration options (the kinds' flag parameters).
#[derive(Clone, Copy, Debug, Default, serde::Deserialize)]
pub struct SolveFlags {
    /// Keep k3 at zero (fewer parameters for mild lenses and few views).
    pub fix_k3: bool,
    /// Keep p1 = p2 = 0.
    pub zero_tangent: bool,
    /// Keep the principal point at the image centre.
    pub fix_principal_point: bool,
    /// Keep fx / fy as in the initial guess (1).
    pub fix_aspect_ratio: bool,
}

impl SolveFlags {
    fn bits(&self) -> i32 {
        let mut f = 0;
        if self.fix_k3 {
            f |= calib3d::CALIB_FIX_K3;
        }
        if self.zero_tangent {
            f |= calib3d::CALIB_ZERO_TANGENT_DIST;
        }
        if self.fix_principal_point {
            f |= calib3d::CALIB_FIX_PRINCIPAL_POINT;
        }
        if self.fix_aspect_ratio {
            f |= calib3d::CALIB_FIX_ASPECT_RATIO;
        }
        f
    }
}

use crate::image::cv_msg as cv;

fn criteria() -> Result<TermCriteria, String> {
    TermCriteria::new(
        core::TermCriteria_COUNT + core::TermCriteria_EPS,
        200,
        1e-12,
    )
    .map_err(cv("criteria"))
}

/// The board's object points (z = 0), row by row, in metres.
pub fn object_points(cols: u32, rows: u32, square_m: f64) -> Vector<Point3f> {
    (0..rows)
        .flat_map(|j| {
            (0..cols).map(move |i| {
                Point3f::new(
                    (i as f64 * square_m) as f32,
                    (j as f64 * square_m) as f32,
                    0.0,
                )
            })
        })
        .collect()
}

fn points2(v: &[[f32; 2]]) -> Vector<Point2f> {
    v.iter().map(|p| Point2f::new(p[0], p[1])).collect()
}

/// A Mat's values as f64, row-major.
fn values(m: &Mat, what: &str) -> Result<Vec<f64>, String> {
    let mut d = Mat::default();
    m.convert_to(&mut d, core::CV_64F, 1.0, 0.0)
        .map_err(|e| format!("{what}: {}", e.message))?;
    let d = if d.is_continuous() {
        d
    } else {
        d.try_clone().map_err(|e| e.message)?
    };
    Ok(d.data_typed::<f64>()
        .map_err(|e| format!("{what}: {}", e.message))?
        .to_vec())
}

/// A Mat as a fixed-size row-major array, checking its shape.
pub fn mat_array<const R: usize, const C: usize>(
    m: &Mat,
    what: &str,
) -> Result<[[f64; C]; R], String> {
    let (rows, cols) = (m.rows() as usize, m.cols() as usize);
    if rows * cols != R * C || (rows != R && !(R == 1 || C == 1)) {
        return Err(format!("{what} is {rows}×{cols}, expected {R}×{C}"));
    }
    let v = values(m, what)?;
    Ok(std::array::from_fn(|r| {
        std::array::from_fn(|c| v[r * C + c])
    }))
}

/// A vector Mat (n × 1 or 1 × n) as values.
pub fn mat_vector(m: &Mat, what: &str) -> Result<Vec<f64>, String> {
    if m.rows() != 1 && m.cols() != 1 {
        return Err(format!(
            "{what} is {}×{}, expected a vector",
            m.rows(),
            m.cols()
        ));
    }
    values(m, what)
}

/// A Mat from a row-major array.
pub fn array_mat<const R: usize, const C: usize>(a: &[[f64; C]; R]) -> Result<Mat, String> {
    Mat::from_slice_2d(&a[..]).map_err(cv("matrix"))
}

/// A 1 × n Mat from values.
pub fn vector_mat(v: &[f64]) -> Result<Mat, String> {
    Mat::from_slice(v)
        .and_then(|m| m.try_clone())
        .map_err(cv("vector"))
}

/// A 3 × 1 Mat (OpenCV's shape for T).
pub fn column_mat(v: &[f64; 3]) -> Result<Mat, String> {
    array_mat(&[[v[0]], [v[1]], [v[2]]])
}

/// Result of calibrating one camera.
pub struct MonoSolution {
    /// Camera matrix.
    pub k: Mat3,
    /// Distortion k1 k2 p1 p2 k3.
    pub d: [f64; 5],
    /// RMS reprojection error, px.
    pub rms: f64,
    /// Per-view RMS error, px.
    pub per_view: Vec<f64>,
    /// Standard deviations of fx fy cx cy k1 k2 p1 p2 k3.
    pub std: Vec<f64>,
    /// The board's pose in the camera per view: rotation vector, translation (m).
    pub poses: Vec<([f64; 3], [f64; 3])>,
}

fn five(v: Vec<f64>, what: &str) -> Result<[f64; 5], String> {
    let n = v.len();
    let mut d = [0.0; 5];
    if n < 4 {
        return Err(format!("{what} has {n} coefficients"));
    }
    if v[5.min(n)..].iter().any(|x| *x != 0.0) {
        return Err(format!(
            "{what} has {n} non-zero coefficients; only k1 k2 p1 p2 k3 (OpenCV's 5-coefficient model) are supported"
        ));
    }
    d[..n.min(5)].copy_from_slice(&v[..n.min(5)]);
    Ok(d)
}

/// Distortion coefficients from a Mat of 4, 5 or more (zero beyond the fifth) values.
pub fn distortion(m: &Mat, what: &str) -> Result<[f64; 5], String> {
    five(mat_vector(m, what)?, what)
}

/// Zhang's method for one camera from the corners of `views` (each `cols × rows`).
pub fn calibrate_mono(
    views: &[Vec<[f32; 2]>],
    object: &Vector<Point3f>,
    size: Size,
    flags: SolveFlags,
) -> Result<MonoSolution, String> {
    let obj: Vector<Vector<Point3f>> = views.iter().map(|_| object.clone()).collect();
    let img: Vector<Vector<Point2f>> = views.iter().map(|v| points2(v)).collect();
    let mut k = Mat::default();
    let mut d = Mat::default();
    let (mut rvecs, mut tvecs) = (Vector::<Mat>::new(), Vector::<Mat>::new());
    let (mut std_int, mut std_ext, mut per_view) = (Mat::default(), Mat::default(), Mat::default());
    let rms = calib3d::calibrate_camera_extended(
        &obj,
        &img,
        size,
        &mut k,
        &mut d,
        &mut rvecs,
        &mut tvecs,
        &mut std_int,
        &mut std_ext,
        &mut per_view,
        flags.bits(),
        criteria()?,
    )
    .map_err(cv("calibrateCamera"))?;
    let std = mat_vector(&std_int, "intrinsic standard deviations")?;
    let vec3 = |m: &Mat, what: &str| -> Result<[f64; 3], String> {
        let v = mat_vector(m, what)?;
        <[f64; 3]>::try_from(v.as_slice()).map_err(|_| format!("{what} has {} values", v.len()))
    };
    let poses = rvecs
        .iter()
        .zip(tvecs.iter())
        .map(|(r, t)| Ok((vec3(&r, "rotation vector")?, vec3(&t, "translation")?)))
        .collect::<Result<Vec<_>, String>>()?;
    Ok(MonoSolution {
        k: mat_array(&k, "camera matrix")?,
        d: distortion(&d, "distortion")?,
        rms,
        per_view: mat_vector(&per_view, "per-view errors")?,
        // fx fy cx cy k1 k2 p1 p2 k3 come first; the rest belong to other models.
        std: std.into_iter().take(9).collect(),
        poses,
    })
}

/// Result of the stereo calibration and rectification.
pub struct StereoSolution {
    /// Refined left camera matrix and distortion.
    pub k1: Mat3,
    /// Left distortion.
    pub d1: [f64; 5],
    /// Refined right camera matrix.
    pub k2: Mat3,
    /// Right distortion.
    pub d2: [f64; 5],
    /// Rotation left → right.
    pub r: Mat3,
    /// Translation left → right, m.
    pub t: [f64; 3],
    /// Essential matrix.
    pub e: Mat3,
    /// Fundamental matrix.
    pub f: Mat3,
    /// RMS over both cameras, px.
    pub rms: f64,
    /// Per-view RMS per camera, px.
    pub per_view: Vec<[f64; 2]>,
}

/// `stereoCalibrate`, starting from the single-camera solutions; `refine_intrinsics`
/// optimises everything jointly, otherwise the intrinsics stay fixed.
#[allow(clippy::too_many_arguments)]
pub fn calibrate_stereo(
    left: &[Vec<[f32; 2]>],
    right: &[Vec<[f32; 2]>],
    object: &Vector<Point3f>,
    size: Size,
    init: (&MonoSolution, &MonoSolution),
    flags: SolveFlags,
    refine_intrinsics: bool,
    same_focal_length: bool,
) -> Result<StereoSolution, String> {
    let obj: Vector<Vector<Point3f>> = left.iter().map(|_| object.clone()).collect();
    let img1: Vector<Vector<Point2f>> = left.iter().map(|v| points2(v)).collect();
    let img2: Vector<Vector<Point2f>> = right.iter().map(|v| points2(v)).collect();
    let mut k1 = array_mat(&init.0.k)?;
    let mut d1 = vector_mat(&init.0.d)?;
    let mut k2 = array_mat(&init.1.k)?;
    let mut d2 = vector_mat(&init.1.d)?;
    let (mut r, mut t, mut e, mut f, mut per_view) = (
        Mat::default(),
        Mat::default(),
        Mat::default(),
        Mat::default(),
        Mat::default(),
    );
    let mut bits = flags.bits();
    bits |= if refine_intrinsics {
        calib3d::CALIB_USE_INTRINSIC_GUESS
    } else {
        calib3d::CALIB_FIX_INTRINSIC
    };
    if same_focal_length {
        bits |= calib3d::CALIB_SAME_FOCAL_LENGTH;
    }
    let rms = calib3d::stereo_calibrate_extended(
        &obj,
        &img1,
        &img2,
        &mut k1,
        &mut d1,
        &mut k2,
        &mut d2,
        size,
        &mut r,
        &mut t,
        &mut e,
        &mut f,
        &mut per_view,
        bits,
        criteria()?,
    )
    .map_err(cv("stereoCalibrate"))?;
    let pv = values(&per_view, "per-view errors")?;
    let t: [[f64; 1]; 3] = mat_array(&t, "T")?;
    Ok(StereoSolution {
        k1: mat_array(&k1, "K1")?,
        d1: distortion(&d1, "D1")?,
        k2: mat_array(&k2, "K2")?,
        d2: distortion(&d2, "D2")?,
        r: mat_array(&r, "R")?,
        t: [t[0][0], t[1][0], t[2][0]],
        e: mat_array(&e, "E")?,
        f: mat_array(&f, "F")?,
        rms,
        per_view: pv
            .chunks(2)
            .map(|c| [c[0], c.get(1).copied().unwrap_or(c[0])])
            .collect(),
    })
}

/// Result of `stereoRectify`.
pub struct Rectification {
    /// Rectifying rotations.
    pub r1: Mat3,
    /// Right rectifying rotation.
    pub r2: Mat3,
    /// Rectified projection matrices.
    pub p1: Mat34,
    /// Right projection matrix.
    pub p2: Mat34,
    /// Disparity-to-depth matrix.
    pub q: Mat4,
    /// Valid pixel rectangles (x, y, w, h).
    pub roi: [[i32; 4]; 2],
}

/// `stereoRectify` with principal points aligned (zero disparity at infinity).
#[allow(clippy::too_many_arguments)]
pub fn rectify(
    k1: &Mat3,
    d1: &[f64; 5],
    k2: &Mat3,
    d2: &[f64; 5],
    size: Size,
    r: &Mat3,
    t: &[f64; 3],
    alpha: f64,
) -> Result<Rectification, String> {
    let (mut r1, mut r2, mut p1, mut p2, mut q) = (
        Mat::default(),
        Mat::default(),
        Mat::default(),
        Mat::default(),
        Mat::default(),
    );
    let (mut roi1, mut roi2) = (Rect::default(), Rect::default());
    calib3d::stereo_rectify(
        &array_mat(k1)?,
        &vector_mat(d1)?,
        &array_mat(k2)?,
        &vector_mat(d2)?,
        size,
        &array_mat(r)?,
        &column_mat(t)?,
        &mut r1,
        &mut r2,
        &mut p1,
        &mut p2,
        &mut q,
        calib3d::CALIB_ZERO_DISPARITY,
        alpha,
        size,
        Some(&mut roi1),
        Some(&mut roi2),
    )
    .map_err(cv("stereoRectify"))?;
    let rect = |r: Rect| [r.x, r.y, r.width, r.height];
    Ok(Rectification {
        r1: mat_array(&r1, "R1")?,
        r2: mat_array(&r2, "R2")?,
        p1: mat_array(&p1, "P1")?,
        p2: mat_array(&p2, "P2")?,
        q: mat_array(&q, "Q")?,
        roi: [rect(roi1), rect(roi2)],
    })
}

/// E = [T]× R and F = K2⁻ᵀ E K1⁻¹ (scaled so that F₃₃ = 1 where possible, as OpenCV
/// does), for calibrations imported without them.
pub fn essential_fundamental(
    k1: &Mat3,
    k2: &Mat3,
    r: &Mat3,
    t: &[f64; 3],
) -> Result<(Mat3, Mat3), String> {
    use super::model::{from_matrix3, to_matrix3};
    let tx = nalgebra::Matrix3::new(0.0, -t[2], t[1], t[2], 0.0, -t[0], -t[1], t[0], 0.0);
    let e = tx * to_matrix3(r);
    let k1i = to_matrix3(k1).try_inverse().ok_or("K1 is singular")?;
    let k2i = to_matrix3(k2).try_inverse().ok_or("K2 is singular")?;
    let mut f = k2i.transpose() * e * k1i;
    if f[(2, 2)].abs() > 1e-12 {
        f /= f[(2, 2)];
    }
    Ok((from_matrix3(&e), from_matrix3(&f)))
}
