//! The stereo rig of the drop shaft: two cameras and the pose of the right one relative
//! to the left one, plus the world frame of docs/method.md §1.
//!
//! World frame: origin in the optical centre of the left camera, y down the shaft (the
//! viewing direction), x along the baseline towards the right camera, z = x × y. The left
//! camera's frame (OpenCV: x right, y down, z forward) is therefore
//! `cam = (x_w, -z_w, y_w)`.

use nalgebra::{Matrix3, Rotation3, Vector2, Vector3};
use serde::{Deserialize, Serialize};

use super::Camera;

/// Two cameras; `X_right = R · X_left + T` (OpenCV's stereo convention), metres.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Rig {
    /// Camera 1.
    pub left: Camera,
    /// Camera 2.
    pub right: Camera,
    /// Rotation from the left camera frame to the right one (row-major in JSON).
    #[serde(with = "row_major")]
    pub r: Matrix3<f64>,
    /// Translation from the left camera frame to the right one, m.
    pub t: Vector3<f64>,
}

/// A 3 × 3 matrix as nested rows in JSON (nalgebra's own encoding is a flat
/// column-major list, easy to misread).
mod row_major {
    use nalgebra::Matrix3;
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    pub fn serialize<S: Serializer>(m: &Matrix3<f64>, s: S) -> Result<S::Ok, S::Error> {
        let rows: [[f64; 3]; 3] = std::array::from_fn(|r| std::array::from_fn(|c| m[(r, c)]));
        rows.serialize(s)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Matrix3<f64>, D::Error> {
        let rows = <[[f64; 3]; 3]>::deserialize(d)?;
        Ok(Matrix3::from_fn(|r, c| rows[r][c]))
    }
}

/// The left camera frame from the world frame.
pub fn world_to_left(p: &Vector3<f64>) -> Vector3<f64> {
    Vector3::new(p.x, -p.z, p.y)
}

/// The world frame from the left camera frame.
pub fn left_to_world(p: &Vector3<f64>) -> Vector3<f64> {
    Vector3::new(p.x, p.z, -p.y)
}

impl Rig {
    /// Two copies of `camera` with parallel optical axes along the shaft, `baseline_m`
    /// apart along x (the drop-shaft default of docs/method.md §5).
    pub fn parallel(camera: Camera, baseline_m: f64) -> Rig {
        Rig {
            left: camera.clone(),
            right: camera,
            r: Matrix3::identity(),
            t: Vector3::new(-baseline_m, 0.0, 0.0),
        }
    }

    /// Baseline length |T|, m.
    pub fn baseline_m(&self) -> f64 {
        self.t.norm()
    }

    /// A point in the left camera frame, seen from the right camera.
    pub fn left_to_right(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.r * p + self.t
    }

    /// Pixel positions of a left-camera-frame point in both cameras.
    pub fn project(&self, p_left: &Vector3<f64>) -> (Option<Vector2<f64>>, Option<Vector2<f64>>) {
        (
            self.left.project(p_left),
            self.right.project(&self.left_to_right(p_left)),
        )
    }

    /// Angle of the rotation between the cameras, degrees.
    pub fn rotation_angle_deg(&self) -> f64 {
        Rotation3::from_matrix_unchecked(self.r)
            .angle()
            .to_degrees()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parallel_rig_sees_depth_as_disparity() {
        let cam = Camera::from_sensor(1920, 1080, 4.8, 4.5, [0.0; 5]);
        let rig = Rig::parallel(cam, 0.3);
        assert!((rig.t - Vector3::new(-0.3, 0.0, 0.0)).norm() < 1e-12);
        // A point 2 m down the shaft, between the cameras: disparity = f b / y.
        let p = world_to_left(&Vector3::new(0.15, 2.0, 0.0));
        let (l, r) = rig.project(&p);
        let d = l.unwrap().x - r.unwrap().x;
        assert!((d - rig.left.fx * 0.3 / 2.0).abs() < 1e-9, "{d}");
        assert!((left_to_world(&p) - Vector3::new(0.15, 2.0, 0.0)).norm() < 1e-12);
    }
}
