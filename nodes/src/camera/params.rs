//! The simulated rig as node parameters, shared by every kind that renders through it
//! (`synth.checkerboard` now, the drop-shaft simulator later), so that all of them
//! describe the same rig with the same names and defaults.
//!
//! Defaults are the drop shaft of docs/method.md §5 and the paper §2.3: 1920×1080 px,
//! f = 4.8 mm, 4.5 µm pixels (the Baumer VLXT-28's sensor), both cameras looking down
//! the shaft. The baseline follows from "overlap of the fields of view from about
//! 0.5 m": with a half field of view of atan(960 · 4.5 µm / 4.8 mm) = 42°, two parallel
//! cameras overlap completely from b / (2 · 0.9) on, so b = 0.9 m overlaps from 0.5 m.

use nalgebra::{Rotation3, Vector3};
use serde::Deserialize;
use serde_json::json;

use dragflow_engine::{ParamSpec, ParamType};

use super::{Camera, Rig};

/// Rig parameters as they appear in a pipeline file.
#[derive(Clone, Debug, Deserialize)]
pub struct RigParams {
    /// Image width, px.
    pub width: u32,
    /// Image height, px.
    pub height: u32,
    /// Focal length, mm.
    pub focal_mm: f64,
    /// Pixel pitch, µm.
    pub pixel_pitch_um: f64,
    /// Principal point offset from the image centre, px.
    pub principal_offset_px: Vec<f64>,
    /// Distortion k1 k2 p1 p2 k3 of the left camera.
    pub dist: Vec<f64>,
    /// Distortion of the right camera; empty = same as the left one.
    pub right_dist: Vec<f64>,
    /// Focal length of the right camera relative to the left one (real lenses differ).
    pub right_focal_scale: f64,
    /// Distance between the optical centres, m.
    pub baseline_m: f64,
    /// Rotation of the right camera relative to the left one, about its x, y, z axes, °.
    pub right_rotation_deg: Vec<f64>,
}

/// The parameter specs for [`RigParams`], to append to a kind's own parameters.
pub fn rig_param_specs() -> Vec<ParamSpec> {
    let floats = || ParamType::List(Box::new(ParamType::Float));
    vec![
        ParamSpec::optional("width", ParamType::Int, json!(1920), "image width")
            .unit("px")
            .range(Some(64.0), Some(16384.0)),
        ParamSpec::optional("height", ParamType::Int, json!(1080), "image height")
            .unit("px")
            .range(Some(64.0), Some(16384.0)),
        ParamSpec::optional(
            "focal_mm",
            ParamType::Float,
            json!(4.8),
            "focal length of the lenses",
        )
        .unit("mm")
        .range(Some(0.5), Some(500.0)),
        ParamSpec::optional(
            "pixel_pitch_um",
            ParamType::Float,
            json!(4.5),
            "pixel pitch of the sensors",
        )
        .unit("µm")
        .range(Some(0.5), Some(50.0)),
        ParamSpec::optional(
            "principal_offset_px",
            floats(),
            json!([0.0, 0.0]),
            "principal point offset from the image centre (x, y)",
        )
        .unit("px")
        .range(Some(2.0), Some(2.0)),
        ParamSpec::optional(
            "dist",
            floats(),
            json!([-0.05, 0.012, 0.0002, -0.0001, 0.0]),
            "lens distortion k1 k2 p1 p2 k3 (OpenCV model)",
        )
        .range(Some(5.0), Some(5.0)),
        ParamSpec::optional(
            "right_dist",
            floats(),
            json!([]),
            "distortion of the right lens; empty: same as `dist`",
        )
        .range(Some(0.0), Some(5.0)),
        ParamSpec::optional(
            "right_focal_scale",
            ParamType::Float,
            json!(1.0),
            "focal length of the right camera relative to the left one",
        )
        .range(Some(0.5), Some(2.0)),
        ParamSpec::optional(
            "baseline_m",
            ParamType::Float,
            json!(0.9),
            "distance between the optical centres",
        )
        .unit("m")
        .range(Some(0.001), Some(100.0)),
        ParamSpec::optional(
            "right_rotation_deg",
            floats(),
            json!([0.3, -0.4, 0.2]),
            "rotation of the right camera relative to the left one, about its x, y, z axes",
        )
        .unit("°")
        .range(Some(3.0), Some(3.0)),
    ]
}

impl RigParams {
    /// The rig these parameters describe, or a message saying which value is wrong.
    pub fn rig(&self) -> Result<Rig, String> {
        let dist = coefficients(&self.dist, "dist")?;
        let right_dist = if self.right_dist.is_empty() {
            dist
        } else {
            coefficients(&self.right_dist, "right_dist")?
        };
        let [dx, dy] = match self.principal_offset_px.as_slice() {
            [x, y] => [*x, *y],
            _ => return Err("`principal_offset_px` needs two values (x, y)".into()),
        };
        let [rx, ry, rz] = match self.right_rotation_deg.as_slice() {
            [x, y, z] => [x.to_radians(), y.to_radians(), z.to_radians()],
            _ => return Err("`right_rotation_deg` needs three values (x, y, z)".into()),
        };
        let mut left = Camera::from_sensor(
            self.width,
            self.height,
            self.focal_mm,
            self.pixel_pitch_um,
            dist,
        );
        left.cx += dx;
        left.cy += dy;
        let mut right = left.clone();
        right.fx *= self.right_focal_scale;
        right.fy *= self.right_focal_scale;
        right.dist = right_dist;
        // The right camera sits `baseline_m` along the left camera's x axis (world x);
        // X_right = R (X_left - C) = R X_left + T with T = -R C.
        let r = *(Rotation3::from_axis_angle(&Vector3::z_axis(), rz)
            * Rotation3::from_axis_angle(&Vector3::y_axis(), ry)
            * Rotation3::from_axis_angle(&Vector3::x_axis(), rx))
        .matrix();
        let centre = Vector3::new(self.baseline_m, 0.0, 0.0);
        Ok(Rig {
            left,
            right,
            r,
            t: -(r * centre),
        })
    }
}

fn coefficients(v: &[f64], name: &str) -> Result<[f64; 5], String> {
    <[f64; 5]>::try_from(v).map_err(|_| {
        format!(
            "`{name}` needs five coefficients k1 k2 p1 p2 k3, got {}",
            v.len()
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn defaults() -> RigParams {
        let obj: serde_json::Map<String, serde_json::Value> = rig_param_specs()
            .into_iter()
            .map(|p| (p.name, p.default.unwrap_or_default()))
            .collect();
        serde_json::from_value(serde_json::Value::Object(obj)).unwrap()
    }

    #[test]
    fn default_rig_is_the_drop_shaft() {
        let rig = defaults().rig().unwrap();
        assert_eq!((rig.left.width, rig.left.height), (1920, 1080));
        assert!((rig.left.fx - 4.8e3 / 4.5).abs() < 1e-9);
        assert!((rig.baseline_m() - 0.9).abs() < 1e-12);
        // The right camera's centre is 0.9 m along the left camera's x axis.
        let centre = -(rig.r.transpose() * rig.t);
        assert!((centre - Vector3::new(0.9, 0.0, 0.0)).norm() < 1e-12);
        let angle = (0.3f64.powi(2) + 0.4f64.powi(2) + 0.2f64.powi(2)).sqrt();
        assert!((rig.rotation_angle_deg() - angle).abs() < 0.01);
    }

    #[test]
    fn wrong_lengths_are_named() {
        let mut p = defaults();
        p.right_dist = vec![0.1];
        assert!(p.rig().unwrap_err().contains("right_dist"));
    }
}
