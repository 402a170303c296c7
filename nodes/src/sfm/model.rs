//! The in-memory form of a COLMAP sparse reconstruction (COLMAP 3.8): cameras, images
//! with their 2D keypoints, and 3D points with their tracks.
//!
//! The types mirror COLMAP's files field for field, so that reading and writing are
//! lossless; the cross references between the three files are only checked by
//! [`Reconstruction::validate`], because each file is parsed on its own.

use std::collections::{HashMap, HashSet};

use crate::sfm::error::ColmapError;

/// A COLMAP camera model, with COLMAP's numeric id and parameter count.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum CameraModel {
    /// `f, cx, cy`.
    SimplePinhole = 0,
    /// `fx, fy, cx, cy`.
    Pinhole = 1,
    /// `f, cx, cy, k`.
    SimpleRadial = 2,
    /// `f, cx, cy, k1, k2`.
    Radial = 3,
    /// `fx, fy, cx, cy, k1, k2, p1, p2`.
    OpenCv = 4,
    /// `fx, fy, cx, cy, k1, k2, k3, k4`.
    OpenCvFisheye = 5,
    /// `fx, fy, cx, cy, k1, k2, p1, p2, k3, k4, k5, k6`.
    FullOpenCv = 6,
    /// `fx, fy, cx, cy, omega`.
    Fov = 7,
    /// `f, cx, cy, k`.
    SimpleRadialFisheye = 8,
    /// `f, cx, cy, k1, k2`.
    RadialFisheye = 9,
    /// `fx, fy, cx, cy, k1, k2, p1, p2, k3, k4, sx1, sy1`.
    ThinPrismFisheye = 10,
}

impl CameraModel {
    /// Every model COLMAP 3.8 knows, in id order.
    pub const ALL: [CameraModel; 11] = [
        CameraModel::SimplePinhole,
        CameraModel::Pinhole,
        CameraModel::SimpleRadial,
        CameraModel::Radial,
        CameraModel::OpenCv,
        CameraModel::OpenCvFisheye,
        CameraModel::FullOpenCv,
        CameraModel::Fov,
        CameraModel::SimpleRadialFisheye,
        CameraModel::RadialFisheye,
        CameraModel::ThinPrismFisheye,
    ];

    /// COLMAP's numeric model id, as stored in `cameras.bin`.
    pub fn id(self) -> i32 {
        self as i32
    }

    /// COLMAP's model name, as written in `cameras.txt` (e.g. `SIMPLE_RADIAL`).
    pub fn name(self) -> &'static str {
        match self {
            CameraModel::SimplePinhole => "SIMPLE_PINHOLE",
            CameraModel::Pinhole => "PINHOLE",
            CameraModel::SimpleRadial => "SIMPLE_RADIAL",
            CameraModel::Radial => "RADIAL",
            CameraModel::OpenCv => "OPENCV",
            CameraModel::OpenCvFisheye => "OPENCV_FISHEYE",
            CameraModel::FullOpenCv => "FULL_OPENCV",
            CameraModel::Fov => "FOV",
            CameraModel::SimpleRadialFisheye => "SIMPLE_RADIAL_FISHEYE",
            CameraModel::RadialFisheye => "RADIAL_FISHEYE",
            CameraModel::ThinPrismFisheye => "THIN_PRISM_FISHEYE",
        }
    }

    /// How many parameters the model takes.
    pub fn num_params(self) -> usize {
        match self {
            CameraModel::SimplePinhole => 3,
            CameraModel::Pinhole | CameraModel::SimpleRadial | CameraModel::SimpleRadialFisheye => {
                4
            }
            CameraModel::Radial | CameraModel::Fov | CameraModel::RadialFisheye => 5,
            CameraModel::OpenCv | CameraModel::OpenCvFisheye => 8,
            CameraModel::FullOpenCv | CameraModel::ThinPrismFisheye => 12,
        }
    }

    /// The model with COLMAP's numeric id `id`, if there is one.
    pub fn from_id(id: i32) -> Option<Self> {
        Self::ALL.into_iter().find(|m| m.id() == id)
    }

    /// The model named `name` exactly as COLMAP spells it (case matters, as in COLMAP).
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|m| m.name() == name)
    }
}

/// One camera (intrinsics), shared by any number of images.
#[derive(Clone, Debug, PartialEq)]
pub struct Camera {
    /// COLMAP's camera id.
    pub id: u32,
    /// The projection model, which fixes how many `params` there are.
    pub model: CameraModel,
    /// Image width in pixels.
    pub width: u64,
    /// Image height in pixels.
    pub height: u64,
    /// The model's parameters in COLMAP's order (see [`CameraModel`]).
    pub params: Vec<f64>,
}

/// A 2D keypoint of an image, possibly the observation of a 3D point.
#[derive(Clone, Debug, PartialEq)]
pub struct Point2D {
    /// Pixel position (COLMAP's convention: the centre of the top-left pixel is 0.5, 0.5).
    pub xy: [f64; 2],
    /// The 3D point this keypoint observes, if it was triangulated (COLMAP writes −1 for none).
    pub point3d_id: Option<u64>,
}

/// A registered image: its pose, its camera and its keypoints.
#[derive(Clone, Debug, PartialEq)]
pub struct Image {
    /// COLMAP's image id.
    pub id: u32,
    /// Rotation world-to-camera as a quaternion `w, x, y, z`.
    pub qvec: [f64; 4],
    /// Translation world-to-camera: `x_cam = R * x_world + t`.
    pub tvec: [f64; 3],
    /// The camera (intrinsics) this image was taken with.
    pub camera_id: u32,
    /// The image file's name, relative to COLMAP's image folder.
    pub name: String,
    /// The keypoints; a track element's `point2d_idx` indexes this list.
    pub points2d: Vec<Point2D>,
}

impl Image {
    /// The rotation matrix world-to-camera of `qvec`, normalised first as COLMAP does.
    pub fn rotation_matrix(&self) -> [[f64; 3]; 3] {
        let [w, x, y, z] = self.qvec;
        let n = (w * w + x * x + y * y + z * z).sqrt();
        let (w, x, y, z) = (w / n, x / n, y / n, z / n);
        [
            [
                1.0 - 2.0 * (y * y + z * z),
                2.0 * (x * y - w * z),
                2.0 * (x * z + w * y),
            ],
            [
                2.0 * (x * y + w * z),
                1.0 - 2.0 * (x * x + z * z),
                2.0 * (y * z - w * x),
            ],
            [
                2.0 * (x * z - w * y),
                2.0 * (y * z + w * x),
                1.0 - 2.0 * (x * x + y * y),
            ],
        ]
    }

    /// The camera centre in world coordinates, `−Rᵀ t`.
    pub fn center(&self) -> [f64; 3] {
        let r = self.rotation_matrix();
        let t = self.tvec;
        let mut c = [0.0; 3];
        for (j, cj) in c.iter_mut().enumerate() {
            *cj = -(r[0][j] * t[0] + r[1][j] * t[1] + r[2][j] * t[2]);
        }
        c
    }

    /// How many of the keypoints observe a 3D point.
    pub fn num_observations(&self) -> usize {
        self.points2d
            .iter()
            .filter(|p| p.point3d_id.is_some())
            .count()
    }
}

/// One observation of a 3D point: keypoint `point2d_idx` of image `image_id`.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub struct TrackElement {
    /// The observing image.
    pub image_id: u32,
    /// Index into that image's `points2d`.
    pub point2d_idx: u32,
}

/// A triangulated 3D point with its colour, reprojection error and track.
#[derive(Clone, Debug, PartialEq)]
pub struct Point3D {
    /// COLMAP's 3D point id (`u64::MAX` is reserved: it means "none" in `images.bin`).
    pub id: u64,
    /// Position in world coordinates.
    pub xyz: [f64; 3],
    /// Colour.
    pub rgb: [u8; 3],
    /// Mean reprojection error in pixels.
    pub error: f64,
    /// The images and keypoints that observe the point.
    pub track: Vec<TrackElement>,
}

/// A sparse reconstruction: the contents of `cameras`, `images` and `points3D`.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct Reconstruction {
    /// The cameras, sorted by id after reading.
    pub cameras: Vec<Camera>,
    /// The registered images, sorted by id after reading.
    pub images: Vec<Image>,
    /// The 3D points, sorted by id after reading.
    pub points: Vec<Point3D>,
}

/// The names [`Reconstruction::validate`] uses for the three files in its errors.
const DEFAULT_ORIGINS: [&str; 3] = ["cameras", "images", "points3D"];

impl Reconstruction {
    /// Sorts cameras, images and points by id, the order the readers return.
    pub fn sort_by_id(&mut self) {
        self.cameras.sort_by_key(|c| c.id);
        self.images.sort_by_key(|i| i.id);
        self.points.sort_by_key(|p| p.id);
    }

    /// Total keypoints that observe a 3D point, over all images (COLMAP's "observations").
    pub fn num_observations(&self) -> usize {
        self.images.iter().map(Image::num_observations).sum()
    }

    /// Observations per image, as `colmap model_analyzer` computes it (0 without images).
    pub fn mean_observations_per_image(&self) -> f64 {
        mean(self.num_observations(), self.images.len())
    }

    /// Observations per 3D point, as `colmap model_analyzer` computes it (0 without points).
    pub fn mean_track_length(&self) -> f64 {
        mean(self.num_observations(), self.points.len())
    }

    /// Mean of the points' reprojection errors, as `colmap model_analyzer` computes it:
    /// points whose error is −1 (COLMAP's "not computed") are left out, and it is 0
    /// when none is left.
    pub fn mean_reprojection_error(&self) -> f64 {
        let errors = self.points.iter().map(|p| p.error).filter(|&e| e != -1.0);
        let (sum, n) = errors.fold((0.0, 0usize), |(s, n), e| (s + e, n + 1));
        if n == 0 { 0.0 } else { sum / n as f64 }
    }

    /// Checks every cross reference, naming the files `cameras`, `images` and `points3D`.
    ///
    /// See [`Reconstruction::validate_as`] for what is checked.
    pub fn validate(&self) -> Result<(), ColmapError> {
        self.validate_as(DEFAULT_ORIGINS)
    }

    /// Checks every cross reference and names the offending id, using `origins`
    /// (cameras, images, points) as the file names in the error.
    ///
    /// Checked: ids are unique; each camera has as many params as its model takes;
    /// each image names an existing camera and has a name that COLMAP's files can
    /// hold; each point2D's 3D point exists and lists that point2D in its track; each
    /// track element names an existing image and point2D index, and that point2D
    /// refers back to the point. The readers check nothing across files, since each
    /// file can be read alone; [`crate::sfm::io::parse_model`] calls this.
    pub fn validate_as(&self, origins: [&str; 3]) -> Result<(), ColmapError> {
        let [cams, imgs, pts] = origins;
        let cameras = self.check_cameras(cams)?;
        let points = self.check_point_ids(pts)?;
        let images = self.check_images(imgs, &cameras, &points)?;
        let observed = self.check_tracks(pts, &images)?;
        self.check_observations_tracked(imgs, &observed)
    }

    fn check_cameras(&self, origin: &str) -> Result<HashSet<u32>, ColmapError> {
        let mut ids = HashSet::with_capacity(self.cameras.len());
        for c in &self.cameras {
            if !ids.insert(c.id) {
                return Err(ColmapError::in_file(
                    origin,
                    format!("duplicate camera id {}", c.id),
                ));
            }
            if c.params.len() != c.model.num_params() {
                return Err(ColmapError::in_file(
                    origin,
                    format!(
                        "camera {}: model {} takes {} parameters, has {}",
                        c.id,
                        c.model.name(),
                        c.model.num_params(),
                        c.params.len()
                    ),
                ));
            }
        }
        Ok(ids)
    }

    fn check_point_ids(&self, origin: &str) -> Result<HashSet<u64>, ColmapError> {
        let mut ids = HashSet::with_capacity(self.points.len());
        for p in &self.points {
            if p.id == u64::MAX {
                return Err(ColmapError::in_file(
                    origin,
                    format!("3D point id {} is reserved for 'no point'", p.id),
                ));
            }
            if !ids.insert(p.id) {
                return Err(ColmapError::in_file(
                    origin,
                    format!("duplicate 3D point id {}", p.id),
                ));
            }
        }
        Ok(ids)
    }

    /// Checks the images and returns them by id.
    fn check_images<'a>(
        &'a self,
        origin: &str,
        cameras: &HashSet<u32>,
        points: &HashSet<u64>,
    ) -> Result<HashMap<u32, &'a Image>, ColmapError> {
        let mut by_id = HashMap::with_capacity(self.images.len());
        for img in &self.images {
            if by_id.insert(img.id, img).is_some() {
                return Err(ColmapError::in_file(
                    origin,
                    format!("duplicate image id {}", img.id),
                ));
            }
            if !cameras.contains(&img.camera_id) {
                return Err(ColmapError::in_file(
                    origin,
                    format!(
                        "image {} refers to camera {}, which does not exist",
                        img.id, img.camera_id
                    ),
                ));
            }
            check_image_name(origin, img)?;
            for (idx, p) in img.points2d.iter().enumerate() {
                match p.point3d_id {
                    Some(pid) if !points.contains(&pid) => {
                        return Err(ColmapError::in_file(
                            origin,
                            format!(
                                "image {}, point2D {idx} refers to 3D point {pid}, which does not exist",
                                img.id
                            ),
                        ));
                    }
                    _ => {}
                }
            }
        }
        Ok(by_id)
    }

    /// Checks every track element and returns the set of all of them.
    fn check_tracks(
        &self,
        origin: &str,
        images: &HashMap<u32, &Image>,
    ) -> Result<HashSet<(u32, u32)>, ColmapError> {
        let mut seen = HashSet::new();
        for p in &self.points {
            for (k, el) in p.track.iter().enumerate() {
                let fail = |what: String| {
                    Err(ColmapError::in_file(
                        origin,
                        format!("3D point {}: track element {k} {what}", p.id),
                    ))
                };
                let Some(img) = images.get(&el.image_id) else {
                    return fail(format!("names image {}, which does not exist", el.image_id));
                };
                let Some(p2) = img.points2d.get(el.point2d_idx as usize) else {
                    return fail(format!(
                        "names point2D {} of image {}, which has only {} points2D",
                        el.point2d_idx,
                        el.image_id,
                        img.points2d.len()
                    ));
                };
                if p2.point3d_id != Some(p.id) {
                    let refers = match p2.point3d_id {
                        Some(other) => format!("3D point {other}"),
                        None => "no 3D point".to_string(),
                    };
                    return fail(format!(
                        "names point2D {} of image {}, which refers to {refers}",
                        el.point2d_idx, el.image_id
                    ));
                }
                if !seen.insert((el.image_id, el.point2d_idx)) {
                    return fail(format!(
                        "names point2D {} of image {} a second time",
                        el.point2d_idx, el.image_id
                    ));
                }
            }
        }
        Ok(seen)
    }

    /// Checks that every observation is in its point's track (the reverse direction).
    fn check_observations_tracked(
        &self,
        origin: &str,
        observed: &HashSet<(u32, u32)>,
    ) -> Result<(), ColmapError> {
        for img in &self.images {
            for (idx, p) in img.points2d.iter().enumerate() {
                let Some(pid) = p.point3d_id else { continue };
                let tracked = u32::try_from(idx).is_ok_and(|i| observed.contains(&(img.id, i)));
                if !tracked {
                    return Err(ColmapError::in_file(
                        origin,
                        format!(
                            "image {}, point2D {idx} refers to 3D point {pid}, whose track does not list it",
                            img.id
                        ),
                    ));
                }
            }
        }
        Ok(())
    }
}

/// A name with NUL ends early in `images.bin`, one with a line break splits `images.txt`.
fn check_image_name(origin: &str, img: &Image) -> Result<(), ColmapError> {
    if img.name.contains(['\0', '\n', '\r']) {
        return Err(ColmapError::in_file(
            origin,
            format!(
                "image {}: name {:?} holds a NUL or line break, which COLMAP's files cannot store",
                img.id, img.name
            ),
        ));
    }
    Ok(())
}

fn mean(total: usize, count: usize) -> f64 {
    if count == 0 {
        0.0
    } else {
        total as f64 / count as f64
    }
}

/// A small reconstruction that exercises every part of the formats, for the tests of
/// all the files in `sfm`.
#[cfg(test)]
pub(crate) fn sample_reconstruction() -> Reconstruction {
    let p2 = |x: f64, y: f64, id: Option<u64>| Point2D {
        xy: [x, y],
        point3d_id: id,
    };
    let el = |image_id: u32, point2d_idx: u32| TrackElement {
        image_id,
        point2d_idx,
    };
    Reconstruction {
        cameras: vec![
            Camera {
                id: 1,
                model: CameraModel::SimpleRadial,
                width: 640,
                height: 480,
                params: vec![500.123_456_789_012_3, 320.5, 240.25, -0.0123],
            },
            Camera {
                id: 7,
                model: CameraModel::OpenCv,
                width: 1920,
                height: 1080,
                params: vec![1000.1, 1001.2, 960.3, 540.4, 0.1, -0.2, 1e-7, -3.5e-12],
            },
        ],
        images: vec![
            Image {
                id: 1,
                qvec: [1.0, 0.0, 0.0, 0.0],
                tvec: [0.1, 0.2, 0.3],
                camera_id: 1,
                name: "a.png".to_string(),
                points2d: vec![
                    p2(10.5, 20.25, Some(3)),
                    p2(30.0, 40.0, None),
                    p2(1.0 / 3.0, 2.0 / 3.0, Some(5)),
                ],
            },
            Image {
                id: 2,
                qvec: [
                    std::f64::consts::FRAC_1_SQRT_2,
                    0.0,
                    std::f64::consts::FRAC_1_SQRT_2,
                    0.0,
                ],
                tvec: [1.0, -2.0, 3e20],
                camera_id: 7,
                name: "left cam/img 002.png".to_string(),
                points2d: vec![p2(11.0, 21.0, Some(5)), p2(-0.5, 1e-300, Some(3))],
            },
            Image {
                id: 4,
                qvec: [0.5, 0.5, -0.5, 0.5],
                tvec: [0.0, 0.0, 0.0],
                camera_id: 1,
                name: "empty.png".to_string(),
                points2d: vec![],
            },
        ],
        points: vec![
            Point3D {
                id: 3,
                xyz: [1.5, -2.5, 3.25],
                rgb: [255, 0, 10],
                error: 0.25,
                track: vec![el(1, 0), el(2, 1)],
            },
            Point3D {
                id: 5,
                xyz: [0.1, 0.2, 0.3],
                rgb: [1, 2, 3],
                error: 1.0 / 7.0,
                track: vec![el(2, 0), el(1, 2)],
            },
        ],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn camera_models_match_colmap_ids_names_and_counts() {
        let expected = [
            ("SIMPLE_PINHOLE", 3),
            ("PINHOLE", 4),
            ("SIMPLE_RADIAL", 4),
            ("RADIAL", 5),
            ("OPENCV", 8),
            ("OPENCV_FISHEYE", 8),
            ("FULL_OPENCV", 12),
            ("FOV", 5),
            ("SIMPLE_RADIAL_FISHEYE", 4),
            ("RADIAL_FISHEYE", 5),
            ("THIN_PRISM_FISHEYE", 12),
        ];
        for (id, (name, n)) in expected.into_iter().enumerate() {
            let m = CameraModel::from_id(id as i32).unwrap();
            assert_eq!(m.id(), id as i32);
            assert_eq!(m.name(), name);
            assert_eq!(m.num_params(), n);
            assert_eq!(CameraModel::from_name(name), Some(m));
        }
        assert_eq!(CameraModel::from_id(11), None);
        assert_eq!(CameraModel::from_id(-1), None);
        assert_eq!(CameraModel::from_name("opencv"), None);
    }

    #[test]
    fn center_is_minus_r_transpose_t() {
        // 90° about z: R maps world x to camera y.
        let h = std::f64::consts::FRAC_1_SQRT_2;
        let img = Image {
            id: 1,
            qvec: [h, 0.0, 0.0, h],
            tvec: [1.0, 2.0, 3.0],
            camera_id: 1,
            name: "x".into(),
            points2d: vec![],
        };
        let r = img.rotation_matrix();
        assert!((r[1][0] - 1.0).abs() < 1e-12 && (r[0][1] + 1.0).abs() < 1e-12);
        let c = img.center();
        // −Rᵀt with Rᵀ = [[0,1,0],[-1,0,0],[0,0,1]]: −(2, −1, 3).
        let want = [-2.0, 1.0, -3.0];
        for k in 0..3 {
            assert!((c[k] - want[k]).abs() < 1e-12, "{c:?}");
        }
        // Unnormalised quaternions give the same centre.
        let scaled = Image {
            qvec: [2.0 * h, 0.0, 0.0, 2.0 * h],
            ..img.clone()
        };
        let c2 = scaled.center();
        for k in 0..3 {
            assert!((c2[k] - want[k]).abs() < 1e-12);
        }
    }

    #[test]
    fn sample_is_valid_and_statistics_match_colmap_definitions() {
        let r = sample_reconstruction();
        assert_eq!(r.validate(), Ok(()));
        assert_eq!(r.num_observations(), 4);
        assert_eq!(r.mean_observations_per_image(), 4.0 / 3.0);
        assert_eq!(r.mean_track_length(), 2.0);
        assert_eq!(r.mean_reprojection_error(), (0.25 + 1.0 / 7.0) / 2.0);
        assert_eq!(Reconstruction::default().mean_track_length(), 0.0);
        let mut r = r;
        r.points[0].error = -1.0;
        assert_eq!(r.mean_reprojection_error(), 1.0 / 7.0);
    }

    fn validate_message(r: &Reconstruction) -> String {
        r.validate().unwrap_err().to_string()
    }

    #[test]
    fn missing_camera_is_named() {
        let mut r = sample_reconstruction();
        r.images[2].camera_id = 9;
        assert_eq!(
            validate_message(&r),
            "images: image 4 refers to camera 9, which does not exist"
        );
    }

    #[test]
    fn wrong_param_count_is_named() {
        let mut r = sample_reconstruction();
        r.cameras[1].params.pop();
        assert_eq!(
            validate_message(&r),
            "cameras: camera 7: model OPENCV takes 8 parameters, has 7"
        );
    }

    #[test]
    fn missing_point_is_named() {
        let mut r = sample_reconstruction();
        r.images[0].points2d[1].point3d_id = Some(99);
        assert_eq!(
            validate_message(&r),
            "images: image 1, point2D 1 refers to 3D point 99, which does not exist"
        );
    }

    #[test]
    fn bad_track_elements_are_named() {
        let mut r = sample_reconstruction();
        r.points[0].track[1].image_id = 8;
        assert_eq!(
            validate_message(&r),
            "points3D: 3D point 3: track element 1 names image 8, which does not exist"
        );
        let mut r = sample_reconstruction();
        r.points[1].track[0].point2d_idx = 2;
        assert_eq!(
            validate_message(&r),
            "points3D: 3D point 5: track element 0 names point2D 2 of image 2, which has only 2 points2D"
        );
        let mut r = sample_reconstruction();
        r.points[1].track[1].point2d_idx = 1;
        assert_eq!(
            validate_message(&r),
            "points3D: 3D point 5: track element 1 names point2D 1 of image 1, which refers to no 3D point"
        );
        let mut r = sample_reconstruction();
        r.points[1].track[1].point2d_idx = 0;
        assert_eq!(
            validate_message(&r),
            "points3D: 3D point 5: track element 1 names point2D 0 of image 1, which refers to 3D point 3"
        );
        let mut r = sample_reconstruction();
        let dup = r.points[0].track[0].clone();
        r.points[0].track.push(dup);
        assert!(
            validate_message(&r)
                .contains("track element 2 names point2D 0 of image 1 a second time")
        );
    }

    #[test]
    fn untracked_observation_is_named() {
        let mut r = sample_reconstruction();
        r.points[0].track.pop();
        assert_eq!(
            validate_message(&r),
            "images: image 2, point2D 1 refers to 3D point 3, whose track does not list it"
        );
    }

    #[test]
    fn duplicates_and_reserved_ids_are_named() {
        let mut r = sample_reconstruction();
        r.cameras[1].id = 1;
        assert_eq!(validate_message(&r), "cameras: duplicate camera id 1");
        let mut r = sample_reconstruction();
        r.images[1].id = 1;
        assert_eq!(validate_message(&r), "images: duplicate image id 1");
        let mut r = sample_reconstruction();
        r.points[1].id = 3;
        assert_eq!(validate_message(&r), "points3D: duplicate 3D point id 3");
        let mut r = sample_reconstruction();
        r.points[1].id = u64::MAX;
        assert!(validate_message(&r).contains("is reserved"));
    }

    #[test]
    fn unstorable_names_are_rejected_with_custom_origins() {
        let mut r = sample_reconstruction();
        r.images[0].name = "a\nb".into();
        let e = r
            .validate_as(["cameras.bin", "images.bin", "points3D.bin"])
            .unwrap_err();
        assert_eq!(e.file, "images.bin");
        assert!(e.message.starts_with("image 1: name"), "{e}");
    }
}
