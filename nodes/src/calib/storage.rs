//! OpenCV FileStorage (YAML/XML/JSON) for calibrations, written and read by OpenCV
//! itself so that `cv2.FileStorage` and `cv::FileStorage` read exactly what we write.
//!
//! Stereo names as OpenCV's samples and most tools use them: `K1 D1 K2 D2 R T E F R1 R2
//! P1 P2 Q`, plus `image_width`, `image_height` and the RMS errors. Reading also accepts
//! `M1`/`M2` for the camera matrices (OpenCV's `stereo_calib.cpp` writes those, split
//! over `intrinsics.yml` and `extrinsics.yml`) and `imageSize` / `image_size`.

use std::collections::BTreeMap;

use opencv::core::{self, FileStorage, Mat};
use opencv::prelude::*;

use super::model::{MonoCalibration, StereoCalibration};
use super::solve::{array_mat, column_mat, vector_mat};

use crate::image::cv_msg as cv;

/// A FileStorage writer into memory; `finish` returns the text.
struct Writer {
    fs: FileStorage,
}

impl Writer {
    fn new() -> Result<Writer, String> {
        let flags =
            core::FileStorage_WRITE | core::FileStorage_MEMORY | core::FileStorage_FORMAT_YAML;
        let fs = FileStorage::new(".yml", flags, "").map_err(cv("opening FileStorage"))?;
        Ok(Writer { fs })
    }

    fn mat(&mut self, name: &str, m: Result<Mat, String>) -> Result<(), String> {
        core::write_mat(&mut self.fs, name, &m?).map_err(cv(format!("writing {name}")))
    }

    fn int(&mut self, name: &str, v: i32) -> Result<(), String> {
        core::write_i32(&mut self.fs, name, v).map_err(cv(format!("writing {name}")))
    }

    fn real(&mut self, name: &str, v: Option<f64>) -> Result<(), String> {
        match v {
            Some(v) => {
                core::write_f64(&mut self.fs, name, v).map_err(cv(format!("writing {name}")))
            }
            None => Ok(()),
        }
    }

    fn finish(mut self) -> Result<String, String> {
        self.fs
            .release_and_get_string()
            .map_err(cv("closing FileStorage"))
    }
}

/// The FileStorage YAML of a stereo calibration.
pub fn stereo_yaml(c: &StereoCalibration) -> Result<String, String> {
    let mut w = Writer::new()?;
    w.int("image_width", c.image_width as i32)?;
    w.int("image_height", c.image_height as i32)?;
    w.mat("K1", array_mat(&c.k1))?;
    w.mat("D1", vector_mat(&c.d1))?;
    w.mat("K2", array_mat(&c.k2))?;
    w.mat("D2", vector_mat(&c.d2))?;
    w.mat("R", array_mat(&c.r))?;
    w.mat("T", column_mat(&c.t))?;
    w.mat("E", array_mat(&c.e))?;
    w.mat("F", array_mat(&c.f))?;
    w.mat("R1", array_mat(&c.r1))?;
    w.mat("R2", array_mat(&c.r2))?;
    w.mat("P1", array_mat(&c.p1))?;
    w.mat("P2", array_mat(&c.p2))?;
    w.mat("Q", array_mat(&c.q))?;
    w.real("rms_left", c.rms_left_px)?;
    w.real("rms_right", c.rms_right_px)?;
    w.real("rms_stereo", c.rms_stereo_px)?;
    w.real("alpha", Some(c.alpha))?;
    w.finish()
}

/// The FileStorage YAML of a single-camera calibration, with the names of OpenCV's
/// calibration sample (`camera_matrix`, `distortion_coefficients`).
pub fn mono_yaml(c: &MonoCalibration) -> Result<String, String> {
    let mut w = Writer::new()?;
    w.int("image_width", c.image_width as i32)?;
    w.int("image_height", c.image_height as i32)?;
    w.mat("camera_matrix", array_mat(&c.k))?;
    w.mat("distortion_coefficients", vector_mat(&c.d))?;
    w.real("avg_reprojection_error", c.rms_px)?;
    w.finish()
}

/// What a FileStorage document holds: matrices and numbers by name.
#[derive(Default)]
pub struct Document {
    /// Matrices (anything FileStorage reads as `!!opencv-matrix`).
    pub mats: BTreeMap<String, Mat>,
    /// Plain numbers.
    pub numbers: BTreeMap<String, f64>,
    /// Sequences of numbers (`imageSize: [1920, 1080]`).
    pub sequences: BTreeMap<String, Vec<f64>>,
}

/// Reads every top-level entry of a FileStorage text (YAML, XML or JSON). `origin`
/// names the file in errors.
pub fn read_document(text: &str, origin: &str) -> Result<Document, String> {
    let flags = core::FileStorage_READ | core::FileStorage_MEMORY;
    let fs = FileStorage::new(text, flags, "")
        .map_err(|e| format!("{origin}: not an OpenCV FileStorage file: {}", e.message))?;
    if !fs.is_opened().unwrap_or(false) {
        return Err(format!("{origin}: not an OpenCV FileStorage file"));
    }
    let root = fs.root(0).map_err(cv(origin.to_string()))?;
    let mut doc = Document::default();
    for key in root.keys().map_err(cv(origin.to_string()))? {
        let node = root.get(&key).map_err(cv(format!("{origin}: {key}")))?;
        if node.is_int().unwrap_or(false) || node.is_real().unwrap_or(false) {
            let v = node.real().map_err(cv(format!("{origin}: {key}")))?;
            doc.numbers.insert(key, v);
        } else if node.is_seq().unwrap_or(false) {
            let mut v = Vec::new();
            for i in 0..node.size().unwrap_or(0) as i32 {
                let item = node.at(i).map_err(cv(format!("{origin}: {key}[{i}]")))?;
                if !(item.is_int().unwrap_or(false) || item.is_real().unwrap_or(false)) {
                    v.clear();
                    break;
                }
                v.push(item.real().map_err(cv(format!("{origin}: {key}[{i}]")))?);
            }
            doc.sequences.insert(key, v);
        } else if node.is_map().unwrap_or(false) {
            check_matrix_size(&node).map_err(|e| format!("{origin}: `{key}` {e}"))?;
            let m = node
                .mat()
                .map_err(|e| format!("{origin}: `{key}` is not a matrix: {}", e.message))?;
            if !m.empty() {
                doc.mats.insert(key, m);
            }
        }
    }
    Ok(doc)
}

/// Values per element of a FileStorage `dt` (`d` 1, `3d` 3, `2f` 2, …); `None` when it
/// is not a plain format string.
fn channels(dt: &str) -> Option<u64> {
    let mut total = 0u64;
    let mut count = String::new();
    for c in dt.chars() {
        if c.is_ascii_digit() {
            count.push(c);
        } else if "ucwsifdhr".contains(c) {
            total += if count.is_empty() {
                1
            } else {
                count.parse::<u64>().ok()?
            };
            count.clear();
        } else {
            return None;
        }
    }
    (count.is_empty() && total > 0).then_some(total)
}

/// A matrix node's declared size against the values its `data` holds, before OpenCV
/// allocates the matrix from the header (a corrupt `rows: 100000` would reserve
/// gigabytes, then fail). Nodes that are no plain matrix are left to OpenCV.
fn check_matrix_size(node: &core::FileNode) -> Result<(), String> {
    let int = |name: &str| -> Option<f64> {
        let n = node.get(name).ok()?;
        n.is_int().unwrap_or(false).then(|| n.real().ok()).flatten()
    };
    let (Some(rows), Some(cols)) = (int("rows"), int("cols")) else {
        return Ok(());
    };
    let Some(data) = node
        .get("data")
        .ok()
        .filter(|d| d.is_seq().unwrap_or(false))
    else {
        return Ok(());
    };
    let held = data.size().unwrap_or(0) as u64;
    let cn = node
        .get("dt")
        .ok()
        .and_then(|d| d.string().ok())
        .and_then(|d| channels(&d))
        .unwrap_or(1);
    if rows < 0.0 || cols < 0.0 {
        return Err(format!("declares {rows}×{cols} values, a negative size"));
    }
    let declared = (rows as u64)
        .checked_mul(cols as u64)
        .and_then(|n| n.checked_mul(cn));
    if declared != Some(held) {
        let per = if cn > 1 {
            format!(" of {cn} channels")
        } else {
            String::new()
        };
        return Err(format!(
            "declares {rows}×{cols} values{per}, but its data holds {held}"
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_declared_matrix_size_is_checked_against_its_data() {
        assert_eq!(channels("d"), Some(1));
        assert_eq!(channels("3f"), Some(3));
        assert_eq!(channels("2d"), Some(2));
        assert_eq!(channels("x"), None);
        let yaml = "%YAML:1.0\n---\nK1: !!opencv-matrix\n   rows: 100000\n   cols: 100000\n   \
                    dt: d\n   data: [ 1., 2., 3. ]\n";
        let e = read_document(yaml, "k.yml").err().unwrap_or_default();
        assert!(
            e.contains("k.yml: `K1` declares 100000×100000 values, but its data holds 3"),
            "{e}"
        );
        let ok = "%YAML:1.0\n---\nT: !!opencv-matrix\n   rows: 3\n   cols: 1\n   dt: d\n   \
                  data: [ 1., 2., 3. ]\n";
        assert!(read_document(ok, "t.yml").is_ok());
    }
}
