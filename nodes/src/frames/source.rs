//! Reading frame pairs for the measurement, wherever they are: a `StereoFrames`
//! artifact (images or videos), or two image sets paired by sorted name (recordings
//! from disk through `files`). Images of a chunk are decoded in parallel.

use std::path::Path;

use rayon::prelude::*;

use dragflow_engine::{Artifact, NodeContext, NodeError};

use super::ffmpeg::VideoDecoder;
use super::{FRAMES_FILE, FrameStorage, FramesManifest, RawCompression};
use crate::image::{Gray, decode_gray, image_names, origin, scale_to_8};

/// One decoded pair; each side is the image or why it could not be read.
pub type DecodedPair = (Result<Gray, String>, Result<Gray, String>);

/// Where the frames come from.
pub enum FrameSource<'a> {
    /// Images in artifacts: (artifact, path inside it, what to call it in messages).
    Images {
        /// Left images in frame order.
        left: Vec<(&'a Artifact, String, String)>,
        /// Right images in frame order.
        right: Vec<(&'a Artifact, String, String)>,
        /// How the files hold their pixels: `None` for image files (decoded), the
        /// format of raw frames (copied) otherwise.
        raw: Option<RawFormat>,
    },
    /// Two video files, decoded in order.
    Video {
        /// Running decoders, left and right.
        decoders: Box<[VideoDecoder; 2]>,
        /// What to call them in messages: the video as the artifact holds it
        /// (`left.avi`), not the scratch copy it is decoded from.
        names: [String; 2],
        /// Frames read so far.
        next: usize,
    },
}

/// How raw frames (`FrameStorage::Raw`) hold their samples.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RawFormat {
    /// Width, px.
    pub width: u32,
    /// Height, px.
    pub height: u32,
    /// Bits per stored sample: 8 or 16 (little endian).
    pub stored_bits: u8,
    /// Significant bits of a 16-bit sample.
    pub sample_bits: u8,
    /// How each file is packed.
    pub compression: RawCompression,
}

impl RawFormat {
    /// Bytes of one frame.
    pub fn frame_bytes(&self) -> u64 {
        u64::from(self.width) * u64::from(self.height) * u64::from(self.stored_bits / 8)
    }

    /// One frame's bytes as 8-bit grey.
    pub fn unpack(&self, bytes: Vec<u8>) -> Result<Gray, String> {
        let bytes = match self.compression {
            RawCompression::None => bytes,
            // The capacity bounds what a corrupt or hostile file can make us allocate.
            RawCompression::Zstd => zstd::bulk::decompress(&bytes, self.frame_bytes() as usize)
                .map_err(|e| format!("the raw frame does not unpack (zstd: {e})"))?,
        };
        if bytes.len() as u64 != self.frame_bytes() {
            return Err(format!(
                "the raw frame has {} bytes, {}×{} {}-bit samples take {}",
                bytes.len(),
                self.width,
                self.height,
                self.stored_bits,
                self.frame_bytes()
            ));
        }
        let data = if self.stored_bits == 8 {
            bytes
        } else {
            let samples: Vec<u16> = bytes
                .chunks_exact(2)
                .map(|b| u16::from_le_bytes([b[0], b[1]]))
                .collect();
            scale_to_8(&samples, self.sample_bits).map_err(|(k, v)| {
                format!(
                    "sample {k} of the raw frame is {v}, more than {} bits hold",
                    self.sample_bits
                )
            })?
        };
        Ok(Gray {
            width: self.width,
            height: self.height,
            data,
        })
    }
}

/// What to call frame `k` of camera `side` in messages: the file the recording came
/// from, as `frames` recorded it (`None` when the manifest has no origin, or one that
/// does not list every frame).
fn shown_as(m: &FramesManifest, side: &str, k: usize) -> Option<String> {
    let o = m
        .origin
        .as_ref()
        .filter(|o| o.left_files.len() == m.count && o.right_files.len() == m.count)?;
    let files = if side == "left" {
        &o.left_files
    } else {
        &o.right_files
    };
    files.get(k).map(|f| format!("the {side} camera's {f}"))
}

/// A frame-pair source with its frame rate and image size.
pub struct PairSource<'a> {
    /// The frames.
    pub source: FrameSource<'a>,
    /// Number of pairs.
    pub count: usize,
    /// Frame rate, 1/s.
    pub fps: f64,
    /// Expected image size from the manifest (`None` for image sets from disk).
    pub size: Option<(u32, u32)>,
    /// Exposure time, s, where the recording says it.
    pub exposure_s: Option<f64>,
}

impl<'a> PairSource<'a> {
    /// The frames of a `StereoFrames` artifact; videos are materialised under `scratch`.
    pub fn from_frames(
        ctx: &NodeContext<'_>,
        frames: &'a Artifact,
        scratch: &Path,
    ) -> Result<PairSource<'a>, NodeError> {
        if !frames.tree.files.contains_key(FRAMES_FILE) {
            return Err(NodeError::new(format!(
                "the stereo frames have no {FRAMES_FILE} (it says how many frames there are, their size and rate)"
            )));
        }
        let json = ctx.read_file(frames, FRAMES_FILE)?;
        let m: FramesManifest = serde_json::from_slice(&json)
            .map_err(|e| NodeError::new(format!("{FRAMES_FILE}: {e}")))?;
        check_manifest(&m).map_err(|e| NodeError::new(format!("{FRAMES_FILE}: {e}")))?;
        let source = match &m.storage {
            FrameStorage::Images { left, right } => {
                if left.len() != m.count || right.len() != m.count {
                    return Err(NodeError::new(format!(
                        "{FRAMES_FILE}: count is {} but it lists {} left and {} right images",
                        m.count,
                        left.len(),
                        right.len()
                    )));
                }
                for (side, names) in [("left", left), ("right", right)] {
                    if let Some((k, n)) = names
                        .iter()
                        .enumerate()
                        .find(|(_, n)| !frames.tree.files.contains_key(&format!("{side}/{n}")))
                    {
                        return Err(NodeError::new(format!(
                            "{FRAMES_FILE}: frame {k} is {side}/{n}, which the frame set does not hold"
                        )));
                    }
                }
                let list = |side: &str, names: &[String]| {
                    names
                        .iter()
                        .enumerate()
                        .map(|(k, n)| {
                            let path = format!("{side}/{n}");
                            let shown = shown_as(&m, side, k).unwrap_or_else(|| path.clone());
                            (frames, path, shown)
                        })
                        .collect()
                };
                FrameSource::Images {
                    left: list("left", left),
                    right: list("right", right),
                    raw: None,
                }
            }
            FrameStorage::Raw {
                compression,
                left,
                right,
                stored_bits,
                sample_bits,
            } => {
                if !matches!(stored_bits, 8 | 16) || !(8..=16).contains(sample_bits) {
                    return Err(NodeError::new(format!(
                        "{FRAMES_FILE}: {stored_bits}-bit storage of {sample_bits}-bit samples: \
                         8 or 16 bits are stored, carrying 8 to 16"
                    )));
                }
                let format = RawFormat {
                    width: m.width,
                    height: m.height,
                    stored_bits: *stored_bits,
                    sample_bits: *sample_bits,
                    compression: *compression,
                };
                if left.len() != m.count || right.len() != m.count {
                    return Err(NodeError::new(format!(
                        "{FRAMES_FILE}: count is {} but it lists {} left and {} right frames",
                        m.count,
                        left.len(),
                        right.len()
                    )));
                }
                let mut sides = Vec::with_capacity(2);
                for (side, names) in [("left", left), ("right", right)] {
                    let mut list = Vec::with_capacity(names.len());
                    for (k, n) in names.iter().enumerate() {
                        let path = format!("{side}/{n}");
                        let Some(entry) = frames.tree.files.get(&path) else {
                            return Err(NodeError::new(format!(
                                "{FRAMES_FILE}: frame {k} is {path}, which the frame set does not hold"
                            )));
                        };
                        if *compression == RawCompression::None
                            && entry.size != format.frame_bytes()
                        {
                            return Err(NodeError::new(format!(
                                "{FRAMES_FILE}: {path} has {} bytes, but {}×{} {}-bit frames take {}",
                                entry.size,
                                m.width,
                                m.height,
                                stored_bits,
                                format.frame_bytes()
                            )));
                        }
                        let shown = shown_as(&m, side, k).unwrap_or_else(|| path.clone());
                        list.push((frames, path, shown));
                    }
                    sides.push(list);
                }
                let right = sides.pop().unwrap_or_default();
                let left = sides.pop().unwrap_or_default();
                FrameSource::Images {
                    left,
                    right,
                    raw: Some(format),
                }
            }
            FrameStorage::Video { left, right } => {
                for name in [left, right] {
                    let Some(entry) = frames.tree.files.get(name) else {
                        return Err(NodeError::new(format!(
                            "{FRAMES_FILE}: the video {name} is not in the frame set"
                        )));
                    };
                    // Every frame takes at least a byte of its file: a count beyond the
                    // file's size is corrupt (and would be looped over frame by frame).
                    if m.count as u64 > entry.size {
                        return Err(NodeError::new(format!(
                            "{FRAMES_FILE}: count is {} but the video {name} has only {} bytes",
                            m.count, entry.size
                        )));
                    }
                }
                ctx.materialize(frames, scratch)?;
                let names = [format!("left video {left}"), format!("right video {right}")];
                let decoders = Box::new([
                    open_video(&scratch.join(left), &names[0])?,
                    open_video(&scratch.join(right), &names[1])?,
                ]);
                for (d, name) in decoders.iter().zip(&names) {
                    let i = d.info();
                    if (i.width, i.height) != (m.width, m.height) {
                        return Err(NodeError::new(format!(
                            "{name}: the frames are {}×{} but {FRAMES_FILE} says {}×{}",
                            i.width, i.height, m.width, m.height
                        )));
                    }
                }
                FrameSource::Video {
                    decoders,
                    names,
                    next: 0,
                }
            }
        };
        Ok(PairSource {
            source,
            count: m.count,
            fps: m.fps,
            size: Some((m.width, m.height)),
            exposure_s: m.exposure_ms.map(|e| e * 1e-3),
        })
    }

    /// Two image sets paired by sorted name; differing counts are an error naming the
    /// first unpaired file.
    pub fn from_image_sets(
        left: &'a Artifact,
        right: &'a Artifact,
        fps: f64,
    ) -> Result<PairSource<'a>, NodeError> {
        let (ln, rn) = (image_names(left), image_names(right));
        if ln.len() != rn.len() {
            let (longer, side, a) = if ln.len() > rn.len() {
                (&ln, "left", left)
            } else {
                (&rn, "right", right)
            };
            let extra = &longer[ln.len().min(rn.len())];
            return Err(NodeError::new(format!(
                "left has {} images, right has {}: frames are paired by sorted name, so every frame needs \
                 one image per camera (unpaired {side}: {})",
                ln.len(),
                rn.len(),
                origin(a, extra)
            )));
        }
        if ln.is_empty() {
            return Err(NodeError::new(
                "no images: `left` and `right` hold no image files",
            ));
        }
        let list = |a: &'a Artifact, names: &[String]| {
            names.iter().map(|n| (a, n.clone(), origin(a, n))).collect()
        };
        Ok(PairSource {
            count: ln.len(),
            source: FrameSource::Images {
                left: list(left, &ln),
                right: list(right, &rn),
                raw: None,
            },
            fps,
            size: None,
            exposure_s: None,
        })
    }

    /// What to call frame `n` of camera `side` (0 left, 1 right) in messages.
    pub fn origin(&self, n: usize, side: usize) -> String {
        match &self.source {
            FrameSource::Images { left, right, .. } => [left, right][side]
                .get(n)
                .map(|e| e.2.clone())
                .unwrap_or_default(),
            FrameSource::Video { names, .. } => format!("{} frame {n}", names[side]),
        }
    }

    /// Decodes pairs `start .. start + n` (videos: must be asked in order).
    pub fn read(&mut self, ctx: &NodeContext<'_>, start: usize, n: usize) -> Vec<DecodedPair> {
        let end = (start + n).min(self.count);
        match &mut self.source {
            FrameSource::Images { left, right, raw } => {
                let raw = *raw;
                (start..end)
                    .into_par_iter()
                    .map(|k| {
                        let load = |e: &(&Artifact, String, String)| {
                            ctx.read_file(e.0, &e.1)
                                .map_err(|err| err.to_string())
                                .and_then(|bytes| match &raw {
                                    Some(f) => f.unpack(bytes),
                                    None => decode_gray(&bytes),
                                })
                        };
                        let (l, r) = rayon::join(|| load(&left[k]), || load(&right[k]));
                        (l, r)
                    })
                    .collect()
            }
            FrameSource::Video { decoders, next, .. } => {
                let [ld, rd] = &mut **decoders;
                let count = end.saturating_sub(start);
                *next = end;
                let (l, r) = rayon::join(|| ld.read(count), || rd.read(count));
                l.into_iter().zip(r).collect()
            }
        }
    }
}

/// The largest frame accepted, decoded (as for images: a corrupt or hostile size must
/// get an error, not an allocation per frame).
const MAX_FRAME_BYTES: u64 = 512 << 20;

/// What `frames.json` says, checked before anything is read or allocated from it.
fn check_manifest(m: &FramesManifest) -> Result<(), String> {
    if !(m.fps.is_finite() && m.fps > 0.0) {
        return Err(format!(
            "fps is {}; it must be a positive frame rate",
            m.fps
        ));
    }
    if let Some(e) = m.exposure_ms
        && !(e.is_finite() && e >= 0.0)
    {
        return Err(format!("exposure_ms is {e}; it must be zero or more"));
    }
    if m.width == 0 || m.height == 0 {
        return Err(format!("the frames are {}×{} px", m.width, m.height));
    }
    if u64::from(m.width) * u64::from(m.height) > MAX_FRAME_BYTES {
        return Err(format!(
            "the frames are {}×{} px, more than {} MiB each",
            m.width,
            m.height,
            MAX_FRAME_BYTES >> 20
        ));
    }
    if m.count == 0 {
        return Err("count is 0: the recording has no frames".into());
    }
    Ok(())
}

/// Starts decoding the video file at `path` (an `ffmpeg` child); errors name it as
/// `shown`.
pub fn open_video(path: &Path, shown: &str) -> Result<VideoDecoder, NodeError> {
    VideoDecoder::open(path).map_err(|e| NodeError::new(format!("{shown}: {e}")))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn format(stored_bits: u8, sample_bits: u8, compression: RawCompression) -> RawFormat {
        RawFormat {
            width: 4,
            height: 2,
            stored_bits,
            sample_bits,
            compression,
        }
    }

    #[test]
    fn raw_frames_unpack_to_their_pixels() {
        let eight: Vec<u8> = (0..8).map(|k| k * 30).collect();
        let f = format(8, 8, RawCompression::Zstd);
        let packed = zstd::bulk::compress(&eight, 1).unwrap();
        assert_eq!(f.unpack(packed).unwrap().data, eight);
        let plain = format(8, 8, RawCompression::None);
        assert_eq!(plain.unpack(eight.clone()).unwrap().data, eight);
        // 16-bit samples of 12 significant bits, little endian: 4095 → 255.
        let samples: [u16; 8] = [0, 1, 8, 16, 2048, 4000, 4094, 4095];
        let bytes: Vec<u8> = samples.iter().flat_map(|v| v.to_le_bytes()).collect();
        let g = format(16, 12, RawCompression::None)
            .unpack(bytes.clone())
            .unwrap();
        let want: Vec<u8> = samples
            .iter()
            .map(|&v| (f64::from(v) * 255.0 / 4095.0).round() as u8)
            .collect();
        assert_eq!(g.data, want);
        let e = format(16, 10, RawCompression::None)
            .unpack(bytes)
            .unwrap_err();
        assert_eq!(
            e,
            "sample 4 of the raw frame is 2048, more than 10 bits hold"
        );
    }

    #[test]
    fn bad_raw_frames_are_refused_without_large_allocations() {
        let f = format(8, 8, RawCompression::Zstd);
        // More samples than the frame has: zstd stops at the frame's size.
        let big = zstd::bulk::compress(&vec![7u8; 1 << 20], 1).unwrap();
        let e = f.unpack(big).unwrap_err();
        assert!(
            e.starts_with("the raw frame does not unpack (zstd: "),
            "{e}"
        );
        let e = f.unpack(b"not zstd".to_vec()).unwrap_err();
        assert!(e.starts_with("the raw frame does not unpack"), "{e}");
        let short = zstd::bulk::compress(&[1u8; 5], 1).unwrap();
        assert_eq!(
            f.unpack(short).unwrap_err(),
            "the raw frame has 5 bytes, 4×2 8-bit samples take 8"
        );
    }
}
