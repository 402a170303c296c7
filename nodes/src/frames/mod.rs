//! Stereo frame sequences: the `StereoFrames` artifact (what a pair of synchronised
//! high-speed cameras writes: two lossless image sequences or two video files, plus
//! `frames.json`), their decoding (images through `crate::image`, videos through an
//! `ffmpeg` child), and the `video` kind.

pub mod ffmpeg;
mod source;
mod video;

pub use source::{DecodedPair, FrameSource, PairSource};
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
}
