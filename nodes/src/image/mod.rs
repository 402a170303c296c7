//! Image sets: the `ImageSet` artifact (one image file per frame or view, paired with
//! other sets by sorted name) and decoding of PNG, JPEG, TIFF and BMP files from bytes.
//!
//! Images from disk arrive as `FileSet`s through `files`; kinds taking an `ImageSet`
//! accept those too and decode them here, so a real recording and a synthetic one take
//! the same path.

use dragflow_engine::{Artifact, NodeError};
use opencv::core::{self, Mat, Vector};
use opencv::prelude::*;
use opencv::{imgcodecs, imgproc};

/// Artifact type of a set of images.
pub const IMAGE_SET: &str = "ImageSet";

/// File extensions (lower case) read as images.
pub const IMAGE_EXTENSIONS: [&str; 7] = ["png", "jpg", "jpeg", "tif", "tiff", "bmp", "pgm"];

/// Turns an OpenCV error into a node error that says what was being done.
pub fn cv_err(what: impl std::fmt::Display) -> impl FnOnce(opencv::Error) -> NodeError {
    move |e| NodeError::new(format!("{what}: {}", e.message))
}

/// Whether a file name has an image extension.
pub fn is_image_name(name: &str) -> bool {
    name.rsplit_once('.')
        .map(|(_, ext)| IMAGE_EXTENSIONS.contains(&ext.to_ascii_lowercase().as_str()))
        .unwrap_or(false)
}

/// The image files of an artifact in sorted order (the order that pairs sets).
pub fn image_names(a: &Artifact) -> Vec<String> {
    a.tree
        .files
        .keys()
        .filter(|n| is_image_name(n))
        .cloned()
        .collect()
}

/// Where a file of an artifact is, for messages: its path on disk for files from disk,
/// otherwise its name inside the artifact.
pub fn origin(a: &Artifact, name: &str) -> String {
    a.externals
        .get(name)
        .map(|p| p.display().to_string())
        .unwrap_or_else(|| name.to_string())
}

/// Decodes image bytes to an 8-bit single-channel image. Colour images are converted
/// to grey, 16-bit ones scaled to 8 bit. Errors say why (empty, corrupt, unsupported).
pub fn decode_gray8(bytes: &[u8]) -> Result<Mat, String> {
    if bytes.is_empty() {
        return Err("the file is empty".into());
    }
    let buf = Vector::<u8>::from_slice(bytes);
    let img = imgcodecs::imdecode(&buf, imgcodecs::IMREAD_UNCHANGED)
        .map_err(|e| format!("cannot decode: {}", e.message))?;
    if img.empty() {
        return Err("not a readable image (corrupt, truncated or unsupported format)".into());
    }
    let gray = match img.channels() {
        1 => img,
        3 => convert(&img, imgproc::COLOR_BGR2GRAY)?,
        4 => convert(&img, imgproc::COLOR_BGRA2GRAY)?,
        n => return Err(format!("unsupported image with {n} channels")),
    };
    match gray.depth() {
        core::CV_8U => Ok(gray),
        core::CV_16U => {
            let mut out = Mat::default();
            gray.convert_to(&mut out, core::CV_8U, 1.0 / 257.0, 0.0)
                .map_err(|e| e.message)?;
            Ok(out)
        }
        d => Err(format!("unsupported pixel depth (OpenCV depth {d})")),
    }
}

fn convert(img: &Mat, code: i32) -> Result<Mat, String> {
    let mut out = Mat::default();
    imgproc::cvt_color_def(img, &mut out, code).map_err(|e| e.message)?;
    Ok(out)
}

/// Encodes an 8-bit image as PNG (lossless, as a camera's recording software writes
/// it). The bytes depend only on the pixels, so equal images give equal files.
pub fn encode_png(img: &impl core::ToInputArray, compression: i32) -> Result<Vec<u8>, NodeError> {
    let mut buf = Vector::<u8>::new();
    let params = Vector::<i32>::from_slice(&[imgcodecs::IMWRITE_PNG_COMPRESSION, compression]);
    imgcodecs::imencode(".png", img, &mut buf, &params).map_err(cv_err("encoding PNG"))?;
    Ok(buf.to_vec())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn png_round_trip_and_corrupt_bytes() {
        let mut img =
            Mat::new_rows_cols_with_default(4, 6, core::CV_8UC1, core::Scalar::all(0.0)).unwrap();
        *img.at_2d_mut::<u8>(1, 2).unwrap() = 200;
        let png = encode_png(&img, 3).unwrap();
        let back = decode_gray8(&png).unwrap();
        assert_eq!((back.rows(), back.cols()), (4, 6));
        assert_eq!(*back.at_2d::<u8>(1, 2).unwrap(), 200);
        assert!(decode_gray8(&png[..png.len() / 2]).is_err());
        assert!(
            decode_gray8(b"not an image")
                .unwrap_err()
                .contains("not a readable image")
        );
        assert_eq!(decode_gray8(&[]).unwrap_err(), "the file is empty");
    }

    #[test]
    fn image_names_by_extension() {
        assert!(is_image_name("a/0001.PNG"));
        assert!(is_image_name("x.tiff"));
        assert!(!is_image_name("notes.txt"));
        assert!(!is_image_name("png"));
    }
}
