//! A COLMAP model as a whole: its three files parsed in one format and checked against
//! each other, and written back as text or binary (which format an artifact holds is
//! the `sfm.colmap` kind's choice, as COLMAP's: binary when all three are present).

use crate::sfm::binary;
use crate::sfm::error::ColmapError;
use crate::sfm::model::Reconstruction;
use crate::sfm::text;

/// The three files of a model as (file name, bytes): cameras, images, points3D.
pub type ModelFiles = [(&'static str, Vec<u8>); 3];

/// Parses a model from the bytes of its three files, each with the name to use in
/// errors, and validates it. `binary` picks the format of all three.
pub fn parse_model(
    cameras: (&[u8], &str),
    images: (&[u8], &str),
    points: (&[u8], &str),
    binary: bool,
) -> Result<Reconstruction, ColmapError> {
    let mut r = if binary {
        Reconstruction {
            cameras: binary::parse_cameras_bin(cameras.0, cameras.1)?,
            images: binary::parse_images_bin(images.0, images.1)?,
            points: binary::parse_points3d_bin(points.0, points.1)?,
        }
    } else {
        Reconstruction {
            cameras: text::parse_cameras_txt(cameras.0, cameras.1)?,
            images: text::parse_images_txt(images.0, images.1)?,
            points: text::parse_points3d_txt(points.0, points.1)?,
        }
    };
    r.sort_by_id();
    if r.cameras.is_empty()
        && let Some(img) = r.images.first()
    {
        return Err(ColmapError::in_file(
            cameras.1,
            format!(
                "holds no cameras, but image {} in {} refers to camera {}",
                img.id, images.1, img.camera_id
            ),
        ));
    }
    r.validate_as([cameras.1, images.1, points.1])?;
    Ok(r)
}

/// The text files of `r`, named as COLMAP names them, byte-identical to what
/// `colmap model_converter --output_type TXT` writes for the same model when `r` is
/// sorted by id. Not validated: see [`Reconstruction::validate`].
pub fn to_text_files(r: &Reconstruction) -> ModelFiles {
    [
        (
            "cameras.txt",
            text::write_cameras_txt(&r.cameras).into_bytes(),
        ),
        ("images.txt", text::write_images_txt(&r.images).into_bytes()),
        (
            "points3D.txt",
            text::write_points3d_txt(&r.points).into_bytes(),
        ),
    ]
}

/// The binary files of `r`, named as COLMAP names them. Not validated: see
/// [`Reconstruction::validate`].
pub fn to_binary_files(r: &Reconstruction) -> ModelFiles {
    [
        ("cameras.bin", binary::write_cameras_bin(&r.cameras)),
        ("images.bin", binary::write_images_bin(&r.images)),
        ("points3D.bin", binary::write_points3d_bin(&r.points)),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sfm::model::sample_reconstruction;

    #[test]
    fn text_to_binary_to_text_bytes_are_unchanged() {
        let r = sample_reconstruction();
        let [c, i, p] = to_text_files(&r);
        assert_eq!(
            [c.0, i.0, p.0],
            ["cameras.txt", "images.txt", "points3D.txt"]
        );
        let from_text = parse_model((&c.1, c.0), (&i.1, i.0), (&p.1, p.0), false).unwrap();
        let [bc, bi, bp] = to_binary_files(&from_text);
        assert_eq!(
            [bc.0, bi.0, bp.0],
            ["cameras.bin", "images.bin", "points3D.bin"]
        );
        let from_bin = parse_model((&bc.1, bc.0), (&bi.1, bi.0), (&bp.1, bp.0), true).unwrap();
        assert_eq!(to_text_files(&from_bin), [c, i, p]);
    }

    #[test]
    fn cross_reference_errors_name_the_file() {
        let mut r = sample_reconstruction();
        r.images[1].camera_id = 3;
        let [c, i, p] = to_binary_files(&r);
        let e = parse_model(
            (&c.1, "m/cameras.bin"),
            (&i.1, "m/images.bin"),
            (&p.1, "m/points3D.bin"),
            true,
        )
        .unwrap_err();
        assert_eq!(
            e.to_string(),
            "m/images.bin: image 2 refers to camera 3, which does not exist"
        );
    }
}
