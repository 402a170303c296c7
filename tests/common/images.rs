//! Grey images on disk for the tests, through the `image` crate: the binary links no
//! OpenCV image codecs, and neither do the tests (they would add the libraries back to
//! the binary they build).

use std::path::Path;

use opencv::core::Mat;
use opencv::prelude::*;

/// Reads an image file as 8-bit grey.
pub fn read_gray(path: &Path) -> Mat {
    let img = image::open(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .to_luma8();
    let (w, h) = img.dimensions();
    Mat::new_rows_cols_with_data(h as i32, w as i32, img.as_raw())
        .unwrap()
        .try_clone()
        .unwrap()
}

/// Writes an 8-bit grey image; the format follows the extension (JPEG at quality 95).
pub fn write_gray(path: &Path, img: &Mat) {
    let (w, h) = (img.cols() as u32, img.rows() as u32);
    let pixels = img.data_bytes().unwrap().to_vec();
    let buf = image::GrayImage::from_raw(w, h, pixels).unwrap();
    let ext = path
        .extension()
        .map(|e| e.to_string_lossy().to_lowercase())
        .unwrap_or_default();
    if ext == "jpg" || ext == "jpeg" {
        let file = std::fs::File::create(path).unwrap();
        image::codecs::jpeg::JpegEncoder::new_with_quality(std::io::BufWriter::new(file), 95)
            .encode_image(&buf)
            .unwrap();
    } else {
        buf.save(path)
            .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    }
}

/// Encodes numbered PNG frames `dir/000000.png …` as a lossless FFV1 video with the
/// `ffmpeg` command line (as camera software would write one).
pub fn write_ffv1(dir: &Path, frames: usize, fps: f64, dest: &Path) {
    let out = std::process::Command::new("ffmpeg")
        .args(["-v", "error", "-y", "-framerate", &fps.to_string(), "-i"])
        .arg(dir.join("%06d.png"))
        .args([
            "-frames:v",
            &frames.to_string(),
            "-c:v",
            "ffv1",
            "-pix_fmt",
            "gray",
        ])
        .arg(dest)
        .output()
        .expect("ffmpeg (scripts/setup.sh installs it)");
    assert!(
        out.status.success(),
        "ffmpeg: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}
