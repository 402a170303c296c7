//! Stereo frame sequences: the `StereoFrames` artifact (what a pair of synchronised
//! high-speed cameras writes: two lossless image sequences or two video files, plus
//! `frames.json`), their decoding (images through `crate::image`, videos through an
//! `ffmpeg` child, frames already decoded by `frames` read as they are), and the kinds
//! that make them from a recording: `frames` (image sequences) and `video`.

pub mod ffmpeg;
mod images;
pub mod sequence;
mod source;
pub mod timestamps;
mod video;

pub use images::ImageFrames;
pub use source::{DecodedPair, PairSource};
pub use video::Video;

use serde::{Deserialize, Serialize};

/// Artifact type of a stereo frame sequence.
pub const STEREO_FRAMES: &str = "StereoFrames";
/// The manifest in a `StereoFrames` artifact.
pub const FRAMES_FILE: &str = "frames.json";

/// How the frames of a `StereoFrames` artifact are stored.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "format", rename_all = "snake_case")]
pub enum FrameStorage {
    /// One image per frame and camera: `left/<name>`, `right/<name>`.
    Images {
        /// Left image names, frame order.
        left: Vec<String>,
        /// Right image names, frame order.
        right: Vec<String>,
    },
    /// One video file per camera.
    Video {
        /// Left video file name in the artifact.
        left: String,
        /// Right video file name.
        right: String,
    },
    /// Frames decoded once (by `frames`) and stored as raw grey samples, one file per
    /// frame and camera: `width × height` samples row by row, 8 bits, or 16 bits little
    /// endian carrying `sample_bits` significant bits, zstd-compressed or not. Readers
    /// unpack them (zstd at level 1 unpacks several times faster than PNG decodes, and
    /// keeps a dark frame near its PNG's size), they do not decode images again.
    Raw {
        /// How each file is packed.
        compression: RawCompression,
        /// Left frame files in the artifact, frame order.
        left: Vec<String>,
        /// Right frame files, frame order.
        right: Vec<String>,
        /// Bits per stored sample: 8 or 16.
        stored_bits: u8,
        /// Significant bits of a 16-bit sample (how it is scaled to 8 bits); 8 for
        /// 8-bit storage.
        sample_bits: u8,
    },
}

/// How the files of [`FrameStorage::Raw`] are packed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RawCompression {
    /// The samples as they are.
    None,
    /// One zstd frame per file.
    Zstd,
}

/// Where a recording's frames came from (written by `frames`): the files as the
/// `files` nodes named them, so that messages and reports can point at them.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FramesOrigin {
    /// The left camera's image files, frame order.
    pub left_files: Vec<String>,
    /// The right camera's image files, frame order.
    pub right_files: Vec<String>,
    /// The frame number (from the left file's name) of the first pair.
    pub first_frame: u64,
    /// The right camera's frame number minus the left's, for every pair.
    pub right_offset_frames: i64,
    /// Bits per sample of the files: 8 or 16.
    pub file_bits: u8,
    /// Significant bits a 16-bit sample was read with (8 for 8-bit files), and whether
    /// the user stated it (`sample_bits`) or it followed from the samples.
    pub sample_bits: u8,
    /// Whether `sample_bits` was stated by the user.
    pub sample_bits_stated: bool,
    /// Where the frame rate came from: `parameter` or `timestamps`.
    pub fps_from: String,
    /// Whether the files were lossy (JPEG).
    pub lossy: bool,
}

/// `frames.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FramesManifest {
    /// Frame rate, 1/s.
    pub fps: f64,
    /// Exposure time, ms, where known.
    pub exposure_ms: Option<f64>,
    /// Image width, px.
    pub width: u32,
    /// Image height, px.
    pub height: u32,
    /// Number of frame pairs.
    pub count: usize,
    /// Where the frames are.
    #[serde(flatten)]
    pub storage: FrameStorage,
    /// Where they came from, for frames made by `frames` from image files (absent
    /// otherwise, so older manifests read and write as they were).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub origin: Option<FramesOrigin>,
}
