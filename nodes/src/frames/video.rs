//! `video`: two video files (one per camera, e.g. AVI or MP4 from the cameras' software)
//! as a `StereoFrames` artifact. Both are decoded once (by `ffprobe`, see `ffmpeg`) to
//! count the frames and check that they pair up.

use serde::Deserialize;
use serde_json::json;

use dragflow_engine::{
    Artifact, KindSpec, NodeContext, NodeError, NodeKind, ParamSpec, ParamType, PortSpec,
};

use super::ffmpeg;
use super::{FRAMES_FILE, FrameStorage, FramesManifest, STEREO_FRAMES};

/// The `video` kind.
pub struct Video {
    spec: KindSpec,
}

#[derive(Deserialize)]
struct Params {
    fps: f64,
    exposure_ms: f64,
}

impl Video {
    /// The kind with its spec.
    pub fn new() -> Video {
        Video {
            spec: KindSpec {
                name: "video".into(),
                // 2: decoded by an ffmpeg child process instead of OpenCV's VideoCapture.
                version: 2,
                summary: "Two video files (left and right camera) as stereo frames".into(),
                doc: "Inputs `left` and `right` each hold one video file (from `files`). Both are decoded \
                      by FFmpeg (`ffprobe` and `ffmpeg` on PATH, version 5.1 or later) to count the frames; \
                      differing counts or sizes are an error. \
                      The frame rate comes from `fps`, or from the container when `fps` is 0. Use a lossless \
                      codec (FFV1, HuffYUV, uncompressed) for measurements: lossy compression moves edges."
                    .into(),
                inputs: vec![
                    PortSpec::new("left", "FileSet", "the left camera's video"),
                    PortSpec::new("right", "FileSet", "the right camera's video"),
                ],
                any_inputs: None,
                outputs: vec![PortSpec::new("frames", STEREO_FRAMES, "frames.json and the two videos")],
                params: vec![
                    ParamSpec::optional("fps", ParamType::Float, json!(0.0), "frame rate (0: the container's)")
                        .unit("1/s")
                        .range(Some(0.0), Some(1e7)),
                    ParamSpec::optional("exposure_ms", ParamType::Float, json!(0.0), "exposure time, if known (0: unknown)")
                        .unit("ms")
                        .range(Some(0.0), Some(1e4)),
                ],
            },
        }
    }
}

impl Default for Video {
    fn default() -> Self {
        Video::new()
    }
}

/// The single file of a `files` artifact, copied to `dest`; returns its extension.
fn copy_single(
    ctx: &NodeContext<'_>,
    a: &Artifact,
    port: &str,
    dest_stem: &std::path::Path,
) -> Result<std::path::PathBuf, NodeError> {
    let names: Vec<&String> = a.tree.files.keys().collect();
    let [name] = names.as_slice() else {
        let shown: Vec<String> = names.iter().map(|n| crate::image::origin(a, n)).collect();
        return Err(NodeError::new(format!(
            "`{port}` must hold exactly one video file, it holds {}{}",
            names.len(),
            if shown.is_empty() {
                String::new()
            } else {
                format!(": {}", shown.join(", "))
            }
        )));
    };
    let ext = std::path::Path::new(name.as_str())
        .extension()
        .map(|e| e.to_string_lossy().to_lowercase())
        .unwrap_or_else(|| "video".into());
    let dest = dest_stem.with_extension(ext);
    let bytes = ctx.read_file(a, name)?;
    std::fs::write(&dest, bytes)
        .map_err(|e| NodeError::new(format!("writing {}: {e}", dest.display())))?;
    Ok(dest)
}

/// Frame count, size and container frame rate, by decoding every frame.
fn probe(path: &std::path::Path, shown: &str) -> Result<(usize, u32, u32, f64), NodeError> {
    if std::fs::metadata(path).is_ok_and(|m| m.len() == 0) {
        return Err(NodeError::new(format!("{shown}: the file is empty")));
    }
    let (info, count) =
        ffmpeg::count_frames(path).map_err(|e| NodeError::new(format!("{shown}: {e}")))?;
    Ok((count, info.width, info.height, info.fps))
}

impl NodeKind for Video {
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
        let p: Params = ctx.params_as()?;
        let dir = ctx.out_dir("frames")?;
        let (la, ra) = (ctx.input("left")?.clone(), ctx.input("right")?.clone());
        let shown = |a: &Artifact| {
            a.tree
                .files
                .keys()
                .next()
                .map(|n| crate::image::origin(a, n))
                .unwrap_or_default()
        };
        let left = copy_single(ctx, &la, "left", &dir.join("left"))?;
        let right = copy_single(ctx, &ra, "right", &dir.join("right"))?;
        let (lc, lw, lh, lfps) = probe(&left, &shown(&la))?;
        let (rc, rw, rh, _) = probe(&right, &shown(&ra))?;
        if lc != rc {
            return Err(NodeError::new(format!(
                "{} has {lc} frames, {} has {rc}: the cameras must record the same frames",
                shown(&la),
                shown(&ra)
            )));
        }
        if (lw, lh) != (rw, rh) {
            return Err(NodeError::new(format!(
                "{} is {lw}×{lh}, {} is {rw}×{rh}",
                shown(&la),
                shown(&ra)
            )));
        }
        let fps = if p.fps > 0.0 { p.fps } else { lfps };
        if fps.is_nan() || fps <= 0.0 {
            return Err(NodeError::new(format!(
                "{} does not say its frame rate: set `fps`",
                shown(&la)
            )));
        }
        let name = |p: &std::path::Path| {
            p.file_name()
                .map(|n| n.to_string_lossy().to_string())
                .unwrap_or_default()
        };
        let manifest = FramesManifest {
            fps,
            exposure_ms: (p.exposure_ms > 0.0).then_some(p.exposure_ms),
            width: lw,
            height: lh,
            count: lc,
            storage: FrameStorage::Video {
                left: name(&left),
                right: name(&right),
            },
            origin: None,
        };
        let json = serde_json::to_vec_pretty(&manifest)
            .map_err(|e| NodeError::new(format!("{FRAMES_FILE}: {e}")))?;
        std::fs::write(dir.join(FRAMES_FILE), json)
            .map_err(|e| NodeError::new(format!("writing {FRAMES_FILE}: {e}")))
    }
}
