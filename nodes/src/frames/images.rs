//! `frames`: two image sequences (one folder per camera, as Photron, Phantom and other
//! high-speed cameras export them) as a `StereoFrames` artifact.
//!
//! The frames are ordered by the number in their file names and paired between the
//! cameras ([`super::sequence`]); the rate comes from `fps` or from the cameras'
//! timestamp files ([`super::timestamps`]). Every file is taken in once, in parallel:
//! - an 8-bit grey PNG (what most high-speed cameras export, and what the simulator
//!   writes) has its structure checked (chunks and CRCs, [`crate::image::check_png`]) and
//!   is kept as it is ([`FrameStorage::Images`]): decoding it costs its readers no more
//!   than unpacking stored samples would (bench/frames measured both), so decoding it
//!   here as well would only add a decode and a pack per frame;
//! - anything else (TIFF, BMP, JPEG, colour or 16-bit PNG: slower to decode, or not yet
//!   the grey samples the measurement reads) is decoded here, once, and stored as raw
//!   grey samples, zstd-packed ([`FrameStorage::Raw`]), so that `track.stereo`,
//!   `match.silhouettes` and every later reader unpack the pixels instead of decoding the
//!   same files again. A recording that mixes both is stored the second way.
//!
//! 16-bit files: cameras with 10-, 12- or 14-bit sensors store their samples in 16
//! bits, and reading a 12-bit sample as a 16-bit one makes the frame 16× too dark (and
//! every grey-level threshold wrong). So the significant bits must be known:
//! `sample_bits`, or, when it is 0, the samples themselves, which must then use more
//! than 14 bits somewhere in the recording. Either way the choice is recorded in
//! `frames.json`.

use rayon::prelude::*;
use serde::Deserialize;
use serde_json::json;

use dragflow_engine::{
    Artifact, KindSpec, NodeContext, NodeError, NodeKind, ParamSpec, ParamType, PortSpec,
};

use super::sequence::{self, Sequence};
use super::timestamps::{self, RATE_RTOL};
use super::{
    FRAMES_FILE, FrameStorage, FramesManifest, FramesOrigin, RawCompression, STEREO_FRAMES,
};
use crate::image::{
    Pixels, Samples, check_png, decode_gray, decode_samples, image_names, is_png, origin,
    png_header, scale_to_8,
};

/// The largest sample value of a 16-bit recording read as 16 bits without being told:
/// anything at or below it could be a 14-bit (or narrower) sensor's sample.
const AUTO_16_BIT_FLOOR: u16 = (1 << 14) - 1;

/// The `frames` kind.
pub struct ImageFrames {
    spec: KindSpec,
}

#[derive(Deserialize)]
struct Params {
    fps: f64,
    exposure_ms: f64,
    right_offset_frames: i64,
    sample_bits: u8,
    store: String,
}

impl ImageFrames {
    /// The kind with its spec.
    pub fn new() -> ImageFrames {
        ImageFrames {
            spec: KindSpec {
                name: "frames".into(),
                version: 2,
                summary: "Two image sequences (left and right camera) as stereo frames".into(),
                doc: "Inputs `left` and `right` each hold one camera's frames (from `files`: PNG, TIFF, BMP, \
                      JPEG or PGM; 8 or 16 bits; colour is reduced to grey). Frames are ordered by the last \
                      number in the file name and paired by it: left frame n with right frame n + \
                      `right_offset_frames` (the |offset| unpaired frames at the ends are left out). Two files \
                      with one number, a gap in the numbers, unequal cameras, or frames of different sizes or \
                      depths are errors naming the camera, the file and the frame. The rate is `fps`, or, when \
                      it is 0, from the timestamp CSVs `timestamps_left`/`timestamps_right` (columns `frame`, \
                      `time_s`, optional `exposure_ms`; uneven intervals are refused). 16-bit samples are read \
                      as `sample_bits`-bit values (0: 16 bits, but only if the samples use more than 14 bits; \
                      a narrower recording must state its depth). 8-bit grey PNG frames are checked (chunks and \
                      CRCs) and kept as they are; every other frame is decoded once here and stored raw: 8-bit \
                      grey (`store = \"8bit\"`), or the 16-bit samples as they are (`\"native\"`), scaled \
                      when read. JPEG is lossy: it warns."
                    .into(),
                inputs: vec![
                    PortSpec::new("left", "FileSet", "the left camera's image files"),
                    PortSpec::new("right", "FileSet", "the right camera's image files"),
                    PortSpec::new("timestamps_left", "FileSet", "the left camera's timestamp CSV").optional(),
                    PortSpec::new("timestamps_right", "FileSet", "the right camera's timestamp CSV").optional(),
                ],
                any_inputs: None,
                outputs: vec![PortSpec::new("frames", STEREO_FRAMES, "frames.json and the decoded frames")],
                params: vec![
                    ParamSpec::optional("fps", ParamType::Float, json!(0.0), "frame rate (0: from the timestamp files)")
                        .unit("1/s")
                        .range(Some(0.0), Some(1e7)),
                    ParamSpec::optional("exposure_ms", ParamType::Float, json!(0.0), "exposure time (0: from the timestamp files, or unknown)")
                        .unit("ms")
                        .range(Some(0.0), Some(1e4)),
                    ParamSpec::optional("right_offset_frames", ParamType::Int, json!(0), "right frame number minus left frame number of one instant")
                        .range(Some(-1e6), Some(1e6)),
                    ParamSpec::optional("sample_bits", ParamType::Int, json!(0), "significant bits of 16-bit samples (0: 16, if the samples show it)")
                        .range(Some(0.0), Some(16.0)),
                    ParamSpec::optional(
                        "store",
                        ParamType::Choice(vec!["8bit".into(), "native".into()]),
                        json!("8bit"),
                        "store the frames as 8-bit grey, or 16-bit files' samples as they are",
                    ),
                ],
            },
        }
    }
}

impl Default for ImageFrames {
    fn default() -> Self {
        ImageFrames::new()
    }
}

/// One decoded frame's description, for the checks across a camera.
struct Decoded {
    width: u32,
    height: u32,
    file_bits: u8,
    /// Largest sample (16-bit files).
    max: u16,
}

/// One camera's input: its name, its artifact, and its frames ordered by number.
struct Camera<'a> {
    name: &'static str,
    artifact: &'a Artifact,
    /// (number, name in the artifact).
    frames: Sequence,
    /// (number, where the file is: its path on disk), for messages.
    shown: Sequence,
}

impl NodeKind for ImageFrames {
    fn spec(&self) -> &KindSpec {
        &self.spec
    }

    fn check(
        &self,
        params: &dragflow_engine::Params,
        _wired: &[String],
    ) -> Vec<dragflow_engine::ParamIssue> {
        crate::params::decode_issues::<Params>(&self.spec, params)
    }

    fn run(&self, ctx: &mut NodeContext<'_>) -> Result<(), NodeError> {
        let ctx: &NodeContext<'_> = ctx;
        let p: Params = ctx.params_as()?;
        if p.sample_bits != 0 && !(8..=16).contains(&p.sample_bits) {
            return Err(NodeError::new(format!(
                "sample_bits is {}: 0 (from the samples) or the sensor's depth, 8 to 16",
                p.sample_bits
            )));
        }
        let (la, ra) = (ctx.input("left")?.clone(), ctx.input("right")?.clone());
        let cameras = [camera("left", &la)?, camera("right", &ra)?];
        let pairing = sequence::pair(&cameras[0].shown, &cameras[1].shown, p.right_offset_frames)
            .map_err(NodeError::new)?;
        let n = pairing.pairs.len();
        // The paired frames of each camera, in order: (number, name).
        let paired: [Sequence; 2] = [0, 1].map(|side| {
            let first = if side == 0 {
                pairing.first_left
            } else {
                pairing
                    .first_left
                    .saturating_add_signed(p.right_offset_frames)
            };
            cameras[side]
                .frames
                .iter()
                .filter(|(num, _)| *num >= first)
                .take(n)
                .cloned()
                .collect()
        });
        let (fps, fps_from, stamped_exposure) = rate(ctx, &p, &paired)?;
        let exposure_ms = if p.exposure_ms > 0.0 {
            Some(p.exposure_ms)
        } else {
            stamped_exposure
        };

        let dir = ctx.out_dir("frames")?;
        for side in ["left", "right"] {
            std::fs::create_dir_all(dir.join(side))
                .map_err(|e| NodeError::new(format!("creating {side}/: {e}")))?;
        }
        // Every frame once, in parallel: an 8-bit grey PNG is checked and kept as it is,
        // anything else is decoded and its samples packed (scaled to 8 bits unless
        // `store = "native"`). The scale of 16-bit samples is known before the largest
        // sample is: the stated depth, or 16 (any other outcome is an error below).
        let native = p.store == "native";
        let scale_bits = if p.sample_bits != 0 {
            p.sample_bits
        } else {
            16
        };
        let total = 2 * n;
        let done = std::sync::atomic::AtomicU64::new(0);
        let jobs: Vec<(usize, usize)> = (0..n).flat_map(|k| [(0, k), (1, k)]).collect();
        let taken: Vec<Result<(Decoded, Stored), NodeError>> = jobs
            .par_iter()
            .map(|&(side, k)| {
                let cam = &cameras[side];
                let (num, name) = &paired[side][k];
                let bytes = ctx.read_file(cam.artifact, name)?;
                let at = || {
                    format!(
                        "{} camera, frame {num} ({})",
                        cam.name,
                        origin(cam.artifact, name)
                    )
                };
                let (d, stored) = take(&bytes, native, scale_bits)
                    .map_err(|e| NodeError::new(format!("{}: {e}", at())))?;
                match &stored {
                    Stored::Kept => write(&dir.join(kept_name(cam.name, k)), &bytes)?,
                    Stored::Packed(samples) => store(&dir.join(raw_name(cam.name, k)), samples)?,
                    Stored::Refused => {}
                }
                let c = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
                if c.is_multiple_of(64) || c as usize == total {
                    ctx.progress(c, total as u64, "frames taken in");
                }
                Ok((d, stored.without_samples()))
            })
            .collect();
        let mut described: [Vec<Decoded>; 2] = [Vec::with_capacity(n), Vec::with_capacity(n)];
        let mut kept = 0usize;
        for (&(side, _), t) in jobs.iter().zip(taken) {
            let (d, stored) = t?;
            kept += usize::from(matches!(stored, Stored::Kept));
            described[side].push(d);
        }
        let (width, height, file_bits) = check_alike(&cameras, &paired, &described)?;
        let sample_bits = sample_bits(&p, file_bits, &cameras, &paired, &described)?;
        let stored_bits = if file_bits == 16 && native { 16 } else { 8 };
        // A recording of 8-bit grey PNGs mixed with other 8-bit files is stored one way:
        // the kept PNGs are decoded and packed too.
        if kept > 0 && kept < total {
            pack_kept(&dir, n)?;
        }
        let storage = if kept == total {
            FrameStorage::Images {
                left: (0..n).map(kept_file).collect(),
                right: (0..n).map(kept_file).collect(),
            }
        } else {
            FrameStorage::Raw {
                compression: RawCompression::Zstd,
                left: (0..n).map(raw_file).collect(),
                right: (0..n).map(raw_file).collect(),
                stored_bits,
                sample_bits: if stored_bits == 16 { sample_bits } else { 8 },
            }
        };
        if file_bits == 8 && p.sample_bits != 0 && p.sample_bits != 8 {
            tracing::warn!(
                "sample_bits = {} applies to 16-bit files; these frames are 8-bit and are read as \
                 they are",
                p.sample_bits
            );
        }
        // Every camera's first JPEG frame is named (not only the first camera's).
        let jpegs: Vec<bool> = cameras
            .iter()
            .zip(&paired)
            .map(|(cam, seq)| {
                let jpeg = seq.iter().find(|(_, name)| is_jpeg(name));
                if let Some((num, name)) = jpeg {
                    tracing::warn!(
                        "{} camera, frame {num} ({}): JPEG is lossy; compression moves the edges \
                         the tracking and the silhouettes measure: record PNG, TIFF or BMP for \
                         measurements",
                        cam.name,
                        origin(cam.artifact, name)
                    );
                }
                jpeg.is_some()
            })
            .collect();
        let lossy = jpegs.contains(&true);
        let manifest = FramesManifest {
            fps,
            exposure_ms,
            width,
            height,
            count: n,
            storage,
            origin: Some(FramesOrigin {
                left_files: paired[0].iter().map(|(_, s)| s.clone()).collect(),
                right_files: paired[1].iter().map(|(_, s)| s.clone()).collect(),
                first_frame: pairing.first_left,
                right_offset_frames: p.right_offset_frames,
                file_bits,
                sample_bits,
                sample_bits_stated: p.sample_bits != 0,
                fps_from: fps_from.into(),
                lossy,
            }),
        };
        let json = serde_json::to_vec_pretty(&manifest)
            .map_err(|e| NodeError::new(format!("{FRAMES_FILE}: {e}")))?;
        std::fs::write(dir.join(FRAMES_FILE), json)
            .map_err(|e| NodeError::new(format!("writing {FRAMES_FILE}: {e}")))
    }
}

/// A camera's image files, ordered by frame number (errors name the camera).
fn camera<'a>(name: &'static str, artifact: &'a Artifact) -> Result<Camera<'a>, NodeError> {
    let names = image_names(artifact);
    if names.is_empty() {
        let held: Vec<String> = artifact
            .tree
            .files
            .keys()
            .take(3)
            .map(|n| origin(artifact, n))
            .collect();
        return Err(NodeError::new(format!(
            "{name} camera: no image files (PNG, TIFF, BMP, JPEG or PGM){}",
            if held.is_empty() {
                String::new()
            } else {
                format!("; it holds {}", held.join(", "))
            }
        )));
    }
    let frames = sequence::order(name, &names, |n| origin(artifact, n)).map_err(NodeError::new)?;
    let shown = frames
        .iter()
        .map(|(num, n)| (*num, origin(artifact, n)))
        .collect();
    Ok(Camera {
        name,
        artifact,
        frames,
        shown,
    })
}

/// The frame rate (and where it came from) and the timestamps' exposure.
fn rate(
    ctx: &NodeContext<'_>,
    p: &Params,
    paired: &[Sequence; 2],
) -> Result<(f64, &'static str, Option<f64>), NodeError> {
    let mut timings = Vec::new();
    for (side, port) in [(0, "timestamps_left"), (1, "timestamps_right")] {
        if ctx.inputs_at(port).is_empty() {
            continue;
        }
        let a = ctx.input(port)?;
        let names: Vec<&String> = a.tree.files.keys().collect();
        let [file] = names.as_slice() else {
            return Err(NodeError::new(format!(
                "`{port}` must hold one CSV file, it holds {}",
                names.len()
            )));
        };
        let shown = origin(a, file);
        let bytes = ctx.read_file(a, file)?;
        let stamps = timestamps::parse(&bytes, &shown).map_err(NodeError::new)?;
        let t = stamps.timing(&paired[side]).map_err(NodeError::new)?;
        timings.push((port, t));
    }
    if let [(_, a), (_, b)] = timings.as_slice()
        && (a.fps - b.fps).abs() > RATE_RTOL * a.fps
    {
        return Err(NodeError::new(format!(
            "the timestamps give the left camera {:.4} frames/s and the right {:.4}: the cameras \
             must record at one rate",
            a.fps, b.fps
        )));
    }
    let stamped = timings.first().map(|(_, t)| *t);
    let exposure = timings.iter().find_map(|(_, t)| t.exposure_ms);
    match (p.fps > 0.0, stamped) {
        (true, Some(t)) if (t.fps - p.fps).abs() > RATE_RTOL * p.fps => {
            Err(NodeError::new(format!(
                "`fps` is {} but the timestamps give {:.4} frames/s",
                p.fps, t.fps
            )))
        }
        (true, _) => Ok((p.fps, "parameter", exposure)),
        (false, Some(t)) => Ok((t.fps, "timestamps", exposure)),
        (false, None) => Err(NodeError::new(
            "no frame rate: set `fps`, or wire the cameras' timestamp files to `timestamps_left` \
             and `timestamps_right`",
        )),
    }
}

/// Size, depth and largest sample of a decoded frame.
fn describe(s: &Samples) -> Decoded {
    let max = match &s.pixels {
        Pixels::Eight(_) => 0,
        Pixels::Sixteen(px) => px.iter().copied().max().unwrap_or(0),
    };
    Decoded {
        width: s.width,
        height: s.height,
        file_bits: s.stored_bits(),
        max,
    }
}

/// Every frame of both cameras has the first left frame's size and depth; the error
/// names the camera, the frame and both files.
fn check_alike(
    cameras: &[Camera<'_>; 2],
    paired: &[Sequence; 2],
    described: &[Vec<Decoded>; 2],
) -> Result<(u32, u32, u8), NodeError> {
    let first = &described[0][0];
    let first_shown = format!(
        "left camera, frame {} ({})",
        paired[0][0].0,
        origin(cameras[0].artifact, &paired[0][0].1)
    );
    for side in 0..2 {
        for (k, d) in described[side].iter().enumerate() {
            let (num, name) = &paired[side][k];
            let this = format!(
                "{} camera, frame {num} ({})",
                cameras[side].name,
                origin(cameras[side].artifact, name)
            );
            if (d.width, d.height) != (first.width, first.height) {
                return Err(NodeError::new(format!(
                    "{this} is {}×{} px, but {first_shown} is {}×{}: every frame of both cameras \
                     must have one size",
                    d.width, d.height, first.width, first.height
                )));
            }
            if d.file_bits != first.file_bits {
                return Err(NodeError::new(format!(
                    "{this} has {}-bit samples, but {first_shown} has {}-bit ones: a recording \
                     must have one bit depth",
                    d.file_bits, first.file_bits
                )));
            }
        }
    }
    Ok((first.width, first.height, first.file_bits))
}

/// The significant bits of the samples: 8 for 8-bit files; for 16-bit files the stated
/// `sample_bits` (no sample may exceed it), or 16 when the samples show it.
fn sample_bits(
    p: &Params,
    file_bits: u8,
    cameras: &[Camera<'_>; 2],
    paired: &[Sequence; 2],
    described: &[Vec<Decoded>; 2],
) -> Result<u8, NodeError> {
    if file_bits == 8 {
        return Ok(8);
    }
    // The largest sample of the recording, and where it is.
    let (side, k) = (0..2)
        .flat_map(|s| (0..described[s].len()).map(move |k| (s, k)))
        .max_by_key(|&(s, k)| (described[s][k].max, std::cmp::Reverse((s, k))))
        .unwrap_or((0, 0));
    let max = described[side].get(k).map_or(0, |d| d.max);
    let (num, name) = &paired[side][k];
    let at = format!(
        "{} camera, frame {num} ({})",
        cameras[side].name,
        origin(cameras[side].artifact, name)
    );
    if p.sample_bits != 0 {
        let limit = (1u32 << p.sample_bits) - 1;
        if u32::from(max) > limit {
            return Err(NodeError::new(format!(
                "sample_bits is {} (largest sample {limit}), but {at} holds a sample of {max}",
                p.sample_bits
            )));
        }
        return Ok(p.sample_bits);
    }
    if max <= AUTO_16_BIT_FLOOR {
        let fits = (10u8..=14)
            .find(|b| u32::from(max) < (1u32 << b))
            .unwrap_or(14);
        return Err(NodeError::new(format!(
            "the 16-bit frames never exceed {max} (largest in {at}): they look like a {fits}-bit \
             camera's samples stored in 16 bits, which read as 16 bits would be {}× too dark. \
             Set `sample_bits` to the camera's bit depth (e.g. {fits}), or to 16 if the recording \
             is a dark 16-bit one",
            1u32 << (16 - fits)
        )));
    }
    Ok(16)
}

/// What became of one frame's file.
enum Stored {
    /// An 8-bit grey PNG whose structure holds: kept as it is.
    Kept,
    /// Decoded; these samples are stored (8 bits, or 16 little endian).
    Packed(Vec<u8>),
    /// Decoded, but a sample exceeds the stated depth: nothing stored (the check of
    /// the depth across the recording names the frame).
    Refused,
}

impl Stored {
    /// The same outcome, its samples dropped (they are on disk).
    fn without_samples(self) -> Stored {
        match self {
            Stored::Packed(_) => Stored::Packed(Vec::new()),
            other => other,
        }
    }
}

/// Takes in one frame file: 8-bit grey PNGs are kept (their readers decode them as fast
/// as they would unpack stored samples, bench/frames), after a check of their structure
/// that costs a hundredth of a decode; everything else is decoded once.
fn take(bytes: &[u8], native: bool, scale_bits: u8) -> Result<(Decoded, Stored), String> {
    if is_png(bytes) {
        let head = png_header(bytes)?;
        if head.is_gray8() {
            check_png(bytes)?;
            let d = Decoded {
                width: head.width,
                height: head.height,
                file_bits: 8,
                max: 0,
            };
            return Ok((d, Stored::Kept));
        }
    }
    let s = decode_samples(bytes)?;
    let d = describe(&s);
    let stored = match s.pixels {
        Pixels::Eight(px) => Stored::Packed(px),
        Pixels::Sixteen(px) if native => {
            let mut le = Vec::with_capacity(2 * px.len());
            for v in px {
                le.extend_from_slice(&v.to_le_bytes());
            }
            Stored::Packed(le)
        }
        Pixels::Sixteen(px) => match scale_to_8(&px, scale_bits) {
            Ok(eight) => Stored::Packed(eight),
            Err(_) => Stored::Refused,
        },
    };
    Ok((d, stored))
}

/// Decodes the kept PNG frames of both cameras and stores them packed instead.
fn pack_kept(dir: &std::path::Path, n: usize) -> Result<(), NodeError> {
    let jobs: Vec<(&str, usize)> = (0..n).flat_map(|k| [("left", k), ("right", k)]).collect();
    jobs.par_iter().try_for_each(|&(side, k)| {
        let path = dir.join(kept_name(side, k));
        if !path.is_file() {
            return Ok(());
        }
        let bytes = std::fs::read(&path)
            .map_err(|e| NodeError::new(format!("reading {}: {e}", path.display())))?;
        // Checked when it was kept.
        let gray =
            decode_gray(&bytes).map_err(|e| NodeError::new(format!("{side} frame {k}: {e}")))?;
        store(&dir.join(raw_name(side, k)), &gray.data)?;
        std::fs::remove_file(&path)
            .map_err(|e| NodeError::new(format!("removing {}: {e}", path.display())))
    })
}

/// zstd level of the stored frames: the fastest, which already packs a dark shaft frame
/// close to its PNG's size.
const ZSTD_LEVEL: i32 = 1;

thread_local! {
    /// One zstd context per worker thread: a new one per frame costs as much again as
    /// packing a dark frame.
    static PACKER: std::cell::RefCell<Option<zstd::bulk::Compressor<'static>>> =
        const { std::cell::RefCell::new(None) };
}

/// Writes one frame's samples, zstd-packed, to `path`.
fn store(path: &std::path::Path, samples: &[u8]) -> Result<(), NodeError> {
    let packed = PACKER
        .with(|cell| {
            let mut cell = cell.borrow_mut();
            if cell.is_none() {
                *cell = Some(zstd::bulk::Compressor::new(ZSTD_LEVEL)?);
            }
            match cell.as_mut() {
                Some(c) => c.compress(samples),
                None => Err(std::io::Error::other("no zstd context")),
            }
        })
        .map_err(|e| NodeError::new(format!("packing {}: {e}", path.display())))?;
    write(path, &packed)
}

/// Writes a file of the artifact.
fn write(path: &std::path::Path, bytes: &[u8]) -> Result<(), NodeError> {
    std::fs::write(path, bytes)
        .map_err(|e| NodeError::new(format!("writing {}: {e}", path.display())))
}

/// The kept file of pair `k`: `000042.png`.
fn kept_file(k: usize) -> String {
    format!("{k:06}.png")
}

/// The kept file of pair `k` of camera `side`, inside the artifact.
fn kept_name(side: &str, k: usize) -> String {
    format!("{side}/{}", kept_file(k))
}

/// The stored file of pair `k`: `000042.zst`.
fn raw_file(k: usize) -> String {
    format!("{k:06}.zst")
}

/// The stored file of pair `k` of camera `side`, inside the artifact.
fn raw_name(side: &str, k: usize) -> String {
    format!("{side}/{}", raw_file(k))
}

fn is_jpeg(name: &str) -> bool {
    let lower = name.to_ascii_lowercase();
    lower.ends_with(".jpg") || lower.ends_with(".jpeg")
}
