//! Image sets: the `ImageSet` artifact (one image file per frame or view, paired with
//! other sets by sorted name) and decoding of PNG, JPEG, TIFF, BMP and PNM files from
//! bytes (`codec`).
//!
//! Images from disk arrive as `FileSet`s through `files`; kinds taking an `ImageSet`
//! accept those too and decode them here, so a real recording and a synthetic one take
//! the same path.

mod codec;
mod png_check;

pub use codec::{Gray, Pixels, Samples, decode_gray, decode_samples, encode_gray_png, scale_to_8};
pub use png_check::{PngHeader, check_png, is_png, png_header};

use dragflow_engine::{Artifact, NodeError};
use opencv::core::Mat;
use opencv::prelude::*;

/// Artifact type of a set of images.
pub const IMAGE_SET: &str = "ImageSet";

/// File extensions (lower case) read as images.
pub const IMAGE_EXTENSIONS: [&str; 7] = ["png", "jpg", "jpeg", "tif", "tiff", "bmp", "pgm"];

/// Turns an OpenCV error into a node error that says what was being done.
pub fn cv_err(what: impl std::fmt::Display) -> impl FnOnce(opencv::Error) -> NodeError {
    let msg = cv_msg(what);
    move |e| NodeError::new(msg(e))
}

/// Turns an OpenCV error into a message that says what was being done ("WHAT: OpenCV's
/// message"): the one mapping of OpenCV's errors in the crate.
pub fn cv_msg(what: impl std::fmt::Display) -> impl Fn(opencv::Error) -> String {
    move |e| format!("{what}: {}", e.message)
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

/// Decodes image bytes to an 8-bit single-channel OpenCV image (for the corner
/// detectors); see [`decode_gray`] for the formats and conversions.
pub fn decode_gray8(bytes: &[u8]) -> Result<Mat, String> {
    let g = decode_gray(bytes)?;
    let (rows, cols) = (
        i32::try_from(g.height).map_err(|_| "the image is too tall")?,
        i32::try_from(g.width).map_err(|_| "the image is too wide")?,
    );
    let view = Mat::new_rows_cols_with_data(rows, cols, &g.data)
        .map_err(|e| format!("wrapping the decoded pixels: {}", e.message))?;
    view.try_clone()
        .map_err(|e| format!("copying the decoded pixels: {}", e.message))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn png_round_trip_and_corrupt_bytes() {
        let mut px = vec![0u8; 4 * 6];
        px[6 + 2] = 200;
        let png = encode_gray_png(&px, 6, 4).unwrap();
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
