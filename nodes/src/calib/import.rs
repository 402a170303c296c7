//! `calibration.import`: a stereo calibration made elsewhere (OpenCV FileStorage YAML,
//! XML or JSON, possibly split over several files such as OpenCV's `intrinsics.yml` and
//! `extrinsics.yml`), or dragflow's own `calibration.json`.
//!
//! K1 D1 K2 D2 R T are required; E and F are computed from them when absent, and the
//! rectification (R1 R2 P1 P2 Q) with `alpha` when any of it is absent. The values are
//! checked: positive focal lengths, R a rotation, the image size known.

use std::collections::BTreeMap;

use opencv::core::{Mat, Size};
use opencv::prelude::*;
use serde::Deserialize;
use serde_json::json;

use dragflow_engine::{KindSpec, NodeContext, NodeError, NodeKind, ParamSpec, ParamType, PortSpec};

use super::model::{Mat3, STEREO_CALIBRATION, StereoCalibration, from_matrix3, to_matrix3};
use super::solve::{distortion, essential_fundamental, mat_array, rectify};
use super::storage::{Document, read_document, stereo_yaml};
use super::{JSON_FILE, write_outputs};
use crate::image::origin;

/// Extensions read as calibration files.
const CALIBRATION_EXTENSIONS: [&str; 4] = ["yml", "yaml", "xml", "json"];
/// Tolerance on RᵀR = I and det R = 1.
const ROTATION_TOLERANCE: f64 = 1e-6;

/// The `calibration.import` kind.
pub struct CalibrationImport {
    spec: KindSpec,
}

#[derive(Deserialize)]
struct Params {
    file: String,
    alpha: f64,
    image_width: u32,
    image_height: u32,
}

impl CalibrationImport {
    /// The kind with its spec.
    pub fn new() -> CalibrationImport {
        CalibrationImport {
            spec: KindSpec {
                name: "calibration.import".into(),
                version: 1,
                summary: "Reads a stereo calibration from OpenCV FileStorage files (YAML, XML, JSON)".into(),
                doc: "Takes K1 (or M1), D1, K2 (or M2), D2, R, T and, where present, E F R1 R2 P1 P2 Q, \
                      image_width/image_height or imageSize, rms_left/rms_right/rms_stereo. Several files are \
                      merged (a name given twice must have equal values). Missing E, F and rectification are \
                      computed."
                    .into(),
                inputs: vec![PortSpec::new("files", "FileSet", "the calibration file(s)")],
                any_inputs: None,
                outputs: vec![PortSpec::new("calibration", STEREO_CALIBRATION, "calibration.json and calibration.yml")],
                params: vec![
                    ParamSpec::optional("file", ParamType::Str, json!(""), "read only this file of the input (default: every .yml/.yaml/.xml/.json)"),
                    ParamSpec::optional("alpha", ParamType::Float, json!(0.0), "rectification scaling, where the file has no rectification")
                        .range(Some(-1.0), Some(1.0)),
                    ParamSpec::optional("image_width", ParamType::Int, json!(0), "image width where the file does not say (0: from the file)")
                        .unit("px")
                        .range(Some(0.0), None),
                    ParamSpec::optional("image_height", ParamType::Int, json!(0), "image height where the file does not say")
                        .unit("px")
                        .range(Some(0.0), None),
                ],
            },
        }
    }
}

impl Default for CalibrationImport {
    fn default() -> Self {
        CalibrationImport::new()
    }
}

/// The merged entries of all files, each remembering the file it came from.
#[derive(Default)]
struct Merged {
    mats: BTreeMap<String, (Mat, String)>,
    numbers: BTreeMap<String, (f64, String)>,
    sequences: BTreeMap<String, (Vec<f64>, String)>,
    /// The files read, for messages about what none of them has.
    files: Vec<String>,
}

/// Values that are not finite (`.nan`, `.inf` in a FileStorage file) are refused: they
/// would pass the range checks below (every comparison with NaN is false).
fn finite<const R: usize, const C: usize>(
    a: [[f64; C]; R],
    what: &str,
) -> Result<[[f64; C]; R], String> {
    match a.iter().flatten().find(|v| !v.is_finite()) {
        Some(v) => Err(format!("{what} holds {v}, not a finite number")),
        None => Ok(a),
    }
}

fn same_mat(a: &Mat, b: &Mat) -> bool {
    let v = |m: &Mat| {
        super::solve::mat_vector(
            &m.reshape(1, 1)
                .ok()
                .and_then(|r| r.try_clone().ok())
                .unwrap_or_default(),
            "",
        )
    };
    matches!((v(a), v(b)), (Ok(x), Ok(y)) if x == y)
}

impl Merged {
    fn add(&mut self, doc: Document, file: &str) -> Result<(), String> {
        self.files.push(file.to_string());
        for (k, m) in doc.mats {
            if let Some((old, from)) = self.mats.get(&k)
                && !same_mat(old, &m)
            {
                return Err(format!(
                    "`{k}` is given in {from} and in {file} with different values"
                ));
            }
            self.mats.insert(k, (m, file.to_string()));
        }
        for (k, v) in doc.numbers {
            if let Some((old, from)) = self.numbers.get(&k)
                && *old != v
            {
                return Err(format!("`{k}` is {old} in {from} but {v} in {file}"));
            }
            self.numbers.insert(k, (v, file.to_string()));
        }
        for (k, v) in doc.sequences {
            self.sequences.insert(k, (v, file.to_string()));
        }
        Ok(())
    }

    fn mat(&self, names: &[&str]) -> Option<(&Mat, &str)> {
        names
            .iter()
            .find_map(|n| self.mats.get(*n).map(|(m, f)| (m, f.as_str())))
    }

    /// "no `T` in the calibration file(s) (read: a.yml, b.yml)".
    fn missing(&self, names: &[&str]) -> String {
        format!(
            "no `{}` in the calibration file(s) (read: {})",
            names.join("` or `"),
            self.files.join(", ")
        )
    }

    fn required<const R: usize, const C: usize>(
        &self,
        names: &[&str],
    ) -> Result<[[f64; C]; R], String> {
        let (m, file) = self.mat(names).ok_or_else(|| self.missing(names))?;
        let what = format!("`{}` in {file}", names[0]);
        finite(mat_array(m, &what)?, &what)
    }

    fn optional<const R: usize, const C: usize>(
        &self,
        name: &str,
    ) -> Result<Option<[[f64; C]; R]>, String> {
        match self.mats.get(name) {
            Some((m, file)) => {
                let what = format!("`{name}` in {file}");
                finite(mat_array(m, &what)?, &what).map(Some)
            }
            None => Ok(None),
        }
    }

    fn dist(&self, name: &str) -> Result<[f64; 5], String> {
        let (m, file) = self.mat(&[name]).ok_or_else(|| self.missing(&[name]))?;
        let what = format!("`{name}` in {file}");
        finite([distortion(m, &what)?], &what).map(|[d]| d)
    }

    fn image_size(&self, p: &Params) -> Result<(u32, u32), String> {
        let w = self.numbers.get("image_width").map(|v| v.0);
        let h = self.numbers.get("image_height").map(|v| v.0);
        let seq = ["imageSize", "image_size"]
            .iter()
            .find_map(|k| self.sequences.get(*k).map(|v| v.0.clone()));
        let (w, h) = match (w, h, seq) {
            (Some(w), Some(h), _) => (w, h),
            (_, _, Some(s)) if s.len() == 2 => (s[0], s[1]),
            _ if p.image_width > 0 && p.image_height > 0 => {
                (f64::from(p.image_width), f64::from(p.image_height))
            }
            _ => {
                return Err(format!(
                    "the calibration file(s) give no image size (image_width/image_height or imageSize); \
                     set `image_width` and `image_height` (read: {})",
                    self.files.join(", ")
                ));
            }
        };
        let from = self
            .numbers
            .get("image_width")
            .or_else(|| self.numbers.get("image_height"))
            .map(|v| format!(" in {}", v.1))
            .unwrap_or_default();
        check_image_size(w, h).map_err(|e| format!("{e}{from}"))
    }
}

/// The largest image side accepted: a real camera has at most tens of thousands of
/// pixels a side, and the size must fit OpenCV's `int`.
const MAX_IMAGE_SIDE: f64 = 100_000.0;

fn check_image_size(w: f64, h: f64) -> Result<(u32, u32), String> {
    if !(w >= 1.0 && h >= 1.0 && w.fract() == 0.0 && h.fract() == 0.0) {
        return Err(format!(
            "image size {w}×{h} is not a positive whole number of pixels"
        ));
    }
    if w > MAX_IMAGE_SIDE || h > MAX_IMAGE_SIDE {
        return Err(format!(
            "image size {w}×{h} is not a camera image (at most {MAX_IMAGE_SIDE} pixels a side)"
        ));
    }
    Ok((w as u32, h as u32))
}

/// The checks `from_entries` makes, for a whole `calibration.json`: its values come from
/// a file too.
fn check_calibration(c: &StereoCalibration) -> Result<(), String> {
    check_image_size(f64::from(c.image_width), f64::from(c.image_height))?;
    for (name, m) in [("K1", &c.k1), ("K2", &c.k2), ("R", &c.r)] {
        finite(*m, &format!("`{name}`"))?;
    }
    finite([c.d1, c.d2], "`D1`/`D2`")?;
    finite([c.t], "`T`")?;
    check_camera(&c.k1, "K1")?;
    check_camera(&c.k2, "K2")?;
    check_rotation(&c.r)
}

fn check_camera(k: &Mat3, name: &str) -> Result<(), String> {
    if !(k[0][0] > 0.0
        && k[1][1] > 0.0
        && k[2][2] == 1.0
        && k[1][0] == 0.0
        && k[2][0] == 0.0
        && k[2][1] == 0.0)
    {
        return Err(format!(
            "`{name}` is not a camera matrix [fx 0 cx; 0 fy cy; 0 0 1] with positive fx, fy: {k:?}"
        ));
    }
    Ok(())
}

fn check_rotation(r: &Mat3) -> Result<(), String> {
    let m = to_matrix3(r);
    let off = (m.transpose() * m - nalgebra::Matrix3::identity())
        .abs()
        .max();
    if off > ROTATION_TOLERANCE || (m.determinant() - 1.0).abs() > ROTATION_TOLERANCE {
        return Err(format!(
            "`R` is not a rotation (|RᵀR − I| = {off:.2e}, det R = {:.6})",
            m.determinant()
        ));
    }
    Ok(())
}

/// A calibration from merged FileStorage entries.
fn from_entries(m: &Merged, p: &Params) -> Result<StereoCalibration, String> {
    const K1: [&str; 3] = ["K1", "M1", "cameraMatrix1"];
    const K2: [&str; 3] = ["K2", "M2", "cameraMatrix2"];
    // The value checks name the file the value came from.
    let within = |names: &[&str]| {
        let file = m.mat(names).map(|(_, f)| f.to_string()).unwrap_or_default();
        move |e: String| format!("{e} (in {file})")
    };
    let k1: Mat3 = m.required(&K1)?;
    let k2: Mat3 = m.required(&K2)?;
    check_camera(&k1, "K1").map_err(within(&K1))?;
    check_camera(&k2, "K2").map_err(within(&K2))?;
    let d1 = m.dist("D1")?;
    let d2 = m.dist("D2")?;
    let r: Mat3 = m.required(&["R"])?;
    check_rotation(&r).map_err(within(&["R"]))?;
    let t: [[f64; 1]; 3] = m.required(&["T"])?;
    let t = [t[0][0], t[1][0], t[2][0]];
    let (width, height) = m.image_size(p)?;
    let (e, f) = match (m.optional::<3, 3>("E")?, m.optional::<3, 3>("F")?) {
        (Some(e), Some(f)) => (e, f),
        _ => essential_fundamental(&k1, &k2, &r, &t)?,
    };
    let size = Size::new(width as i32, height as i32);
    let given = (
        m.optional("R1")?,
        m.optional("R2")?,
        m.optional("P1")?,
        m.optional("P2")?,
        m.optional("Q")?,
    );
    let computed = rectify(&k1, &d1, &k2, &d2, size, &r, &t, p.alpha)?;
    let (r1, r2, p1, p2, q, alpha) = match given {
        (Some(r1), Some(r2), Some(p1), Some(p2), Some(q)) => (
            r1,
            r2,
            p1,
            p2,
            q,
            m.numbers.get("alpha").map(|v| v.0).unwrap_or(p.alpha),
        ),
        _ => (
            computed.r1,
            computed.r2,
            computed.p1,
            computed.p2,
            computed.q,
            p.alpha,
        ),
    };
    let number = |k: &str| m.numbers.get(k).map(|v| v.0);
    Ok(StereoCalibration {
        image_width: width,
        image_height: height,
        k1,
        d1,
        k2,
        d2,
        r: from_matrix3(&to_matrix3(&r)),
        t,
        e,
        f,
        r1,
        r2,
        p1,
        p2,
        q,
        alpha,
        valid_roi: computed.roi,
        rms_left_px: number("rms_left"),
        rms_right_px: number("rms_right"),
        rms_stereo_px: number("rms_stereo"),
        std_intrinsics: [vec![], vec![]],
        board: None,
        views: vec![],
        rejected: vec![],
    })
}

fn is_calibration_file(name: &str) -> bool {
    name.rsplit_once('.')
        .is_some_and(|(_, e)| CALIBRATION_EXTENSIONS.contains(&e.to_ascii_lowercase().as_str()))
}

impl NodeKind for CalibrationImport {
    fn spec(&self) -> &KindSpec {
        &self.spec
    }

    fn check(
        &self,
        params: &dragflow_engine::Params,
        _wired: &[String],
    ) -> Vec<dragflow_engine::ParamIssue> {
        crate::params::decode_issues::<Params>(&self.spec, params)
    }

    fn run(&self, ctx: &mut NodeContext<'_>) -> Result<(), NodeError> {
        let p: Params = ctx.params_as()?;
        let input = ctx.input("files")?;
        let names: Vec<String> = if p.file.is_empty() {
            input
                .tree
                .files
                .keys()
                .filter(|n| is_calibration_file(n))
                .cloned()
                .collect()
        } else if input.tree.files.contains_key(&p.file) {
            vec![p.file.clone()]
        } else {
            return Err(NodeError::new(format!(
                "the input has no file `{}`",
                p.file
            )));
        };
        if names.is_empty() {
            let held: Vec<String> = input.tree.files.keys().map(|n| origin(input, n)).collect();
            return Err(NodeError::new(format!(
                "the input holds no calibration file (.yml, .yaml, .xml, .json); it holds: {}",
                if held.is_empty() {
                    "nothing".to_string()
                } else {
                    held.join(", ")
                }
            )));
        }
        let mut merged = Merged::default();
        for name in &names {
            let path = origin(input, name);
            let bytes = ctx.read_file(input, name)?;
            let text = String::from_utf8(bytes)
                .map_err(|_| NodeError::new(format!("{path}: not a text file")))?;
            if text.trim().is_empty() {
                return Err(NodeError::new(format!("{path}: the file is empty")));
            }
            // dragflow's own calibration.json is taken whole.
            if name.rsplit('/').next() == Some(JSON_FILE)
                && let Ok(cal) = serde_json::from_str::<StereoCalibration>(&text)
            {
                check_calibration(&cal).map_err(|e| NodeError::new(format!("{path}: {e}")))?;
                let yaml = stereo_yaml(&cal);
                return write_outputs(ctx, &cal, yaml);
            }
            let doc = read_document(&text, &path).map_err(NodeError::new)?;
            merged.add(doc, &path).map_err(NodeError::new)?;
        }
        let cal = from_entries(&merged, &p).map_err(NodeError::new)?;
        let yaml = stereo_yaml(&cal);
        write_outputs(ctx, &cal, yaml)
    }
}
