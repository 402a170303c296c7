//! A COLMAP model folder as a whole: find its three files, read them in the format
//! present, check them against each other, and write them back as text or binary.

use std::path::{Path, PathBuf};

use crate::sfm::binary;
use crate::sfm::error::ColmapError;
use crate::sfm::model::Reconstruction;
use crate::sfm::text;

/// The three files of a model as (file name, bytes): cameras, images, points3D.
pub type ModelFiles = [(&'static str, Vec<u8>); 3];

/// The three files of a model, without extension, in the order of every API here.
const STEMS: [&str; 3] = ["cameras", "images", "points3D"];

/// Reads the model in `dir` and validates it.
///
/// Like COLMAP, it reads `cameras.bin`, `images.bin` and `points3D.bin` when all
/// three exist, else the three `.txt` files; errors name the file by its full path.
pub fn read_model(dir: &Path) -> Result<Reconstruction, ColmapError> {
    let binary = find_format(dir)?;
    let ext = if binary { "bin" } else { "txt" };
    let paths = STEMS.map(|stem| dir.join(format!("{stem}.{ext}")));
    let origins = paths.clone().map(|p| p.display().to_string());
    let [c, i, p] = [0, 1, 2].map(|k| read_file(&paths[k], &origins[k]));
    let (c, i, p) = (c?, i?, p?);
    parse_model(
        (&c, &origins[0]),
        (&i, &origins[1]),
        (&p, &origins[2]),
        binary,
    )
}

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

/// Validates `r` and writes its three text files into `dir`, creating `dir` if needed.
/// A model that fails validation is refused with `InvalidData`, because COLMAP
/// would misread it.
pub fn write_model_text(dir: &Path, r: &Reconstruction) -> std::io::Result<()> {
    write_files(dir, r, to_text_files)
}

/// Validates `r` and writes its three binary files into `dir`, creating `dir` if needed.
/// A model that fails validation is refused with `InvalidData`.
pub fn write_model_binary(dir: &Path, r: &Reconstruction) -> std::io::Result<()> {
    write_files(dir, r, to_binary_files)
}

fn write_files(
    dir: &Path,
    r: &Reconstruction,
    files: fn(&Reconstruction) -> ModelFiles,
) -> std::io::Result<()> {
    r.validate()
        .map_err(|e| std::io::Error::new(std::io::ErrorKind::InvalidData, e))?;
    std::fs::create_dir_all(dir)?;
    for (name, bytes) in files(r) {
        std::fs::write(dir.join(name), bytes)?;
    }
    Ok(())
}

/// `true` for binary, `false` for text, as COLMAP's `Reconstruction::Read` decides.
fn find_format(dir: &Path) -> Result<bool, ColmapError> {
    let all = |ext: &str| -> Vec<PathBuf> {
        STEMS
            .iter()
            .map(|stem| dir.join(format!("{stem}.{ext}")))
            .filter(|p| !p.is_file())
            .collect()
    };
    let missing_bin = all("bin");
    if missing_bin.is_empty() {
        return Ok(true);
    }
    let missing_txt = all("txt");
    if missing_txt.is_empty() {
        return Ok(false);
    }
    let names = |missing: &[PathBuf]| {
        missing
            .iter()
            .filter_map(|p| p.file_name())
            .map(|n| n.to_string_lossy().into_owned())
            .collect::<Vec<_>>()
            .join(", ")
    };
    Err(ColmapError::in_file(
        &dir.display().to_string(),
        format!(
            "no COLMAP model here: the binary model lacks {} and the text model lacks {}",
            names(&missing_bin),
            names(&missing_txt)
        ),
    ))
}

fn read_file(path: &Path, origin: &str) -> Result<Vec<u8>, ColmapError> {
    std::fs::read(path).map_err(|e| ColmapError::in_file(origin, format!("cannot read: {e}")))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sfm::error::Location;
    use crate::sfm::model::sample_reconstruction;

    /// A fresh folder under the system temp dir, removed when dropped.
    struct TempDir(PathBuf);

    impl TempDir {
        fn new(name: &str) -> Self {
            let dir =
                std::env::temp_dir().join(format!("dragflow-sfm-io-{}-{name}", std::process::id()));
            let _ = std::fs::remove_dir_all(&dir);
            std::fs::create_dir_all(&dir).unwrap();
            TempDir(dir)
        }
    }

    impl Drop for TempDir {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }

    #[test]
    fn text_and_binary_folders_read_back_identical() {
        let r = sample_reconstruction();
        let tmp = TempDir::new("both");
        let txt = tmp.0.join("txt");
        let bin = tmp.0.join("nested/bin");
        write_model_text(&txt, &r).unwrap();
        write_model_binary(&bin, &r).unwrap();
        assert_eq!(read_model(&txt).unwrap(), r);
        assert_eq!(read_model(&bin).unwrap(), r);
    }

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
    fn binary_is_preferred_when_both_exist() {
        let r = sample_reconstruction();
        let tmp = TempDir::new("prefer");
        write_model_binary(&tmp.0, &r).unwrap();
        // A broken text model beside it is not even read...
        for name in ["cameras.txt", "images.txt", "points3D.txt"] {
            std::fs::write(tmp.0.join(name), "garbage\n").unwrap();
        }
        assert_eq!(read_model(&tmp.0).unwrap(), r);
        // ...until one binary file is missing: then the text model is read.
        std::fs::remove_file(tmp.0.join("images.bin")).unwrap();
        let e = read_model(&tmp.0).unwrap_err();
        assert_eq!(e.file, tmp.0.join("cameras.txt").display().to_string());
        assert_eq!(e.at, Location::Line(1));
    }

    #[test]
    fn missing_model_names_the_missing_files() {
        let tmp = TempDir::new("missing");
        std::fs::write(tmp.0.join("cameras.bin"), [0u8; 8]).unwrap();
        let e = read_model(&tmp.0).unwrap_err();
        assert_eq!(e.file, tmp.0.display().to_string());
        assert_eq!(
            e.message,
            "no COLMAP model here: the binary model lacks images.bin, points3D.bin and the text model lacks cameras.txt, images.txt, points3D.txt"
        );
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
        let tmp = TempDir::new("invalid");
        let e = write_model_text(&tmp.0, &r).unwrap_err();
        assert_eq!(e.kind(), std::io::ErrorKind::InvalidData);
        assert!(!tmp.0.join("images.txt").exists());
    }
}
