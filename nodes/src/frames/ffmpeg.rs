//! Video decoding in a child process: `ffprobe` for the stream's size, frame rate and
//! frame count, `ffmpeg` for the frames as raw 8-bit grey on a pipe. Linking OpenCV's
//! videoio instead would load FFmpeg, GStreamer and ~240 shared libraries into every
//! dragflow process, `plan` and `--version` included; a child costs only the kinds that
//! read video. Needs FFmpeg ≥ 5.1 on `PATH` (Debian: `apt-get install ffmpeg`).

use std::io::{ErrorKind, Read};
use std::path::Path;
use std::process::{Child, ChildStdout, Command, Stdio};
use std::thread::JoinHandle;

use serde::Deserialize;

use crate::image::Gray;

/// How much of ffmpeg's stderr a message keeps.
const STDERR_KEEP: usize = 4096;
/// The largest frame accepted, as 8-bit grey (images have the same bound).
const MAX_FRAME_BYTES: u64 = 512 << 20;

/// What `ffprobe` says of a video's first video stream.
#[derive(Clone, Debug, PartialEq)]
pub struct VideoInfo {
    /// Frame width, px.
    pub width: u32,
    /// Frame height, px.
    pub height: u32,
    /// The container's frame rate, 1/s (0 where it says none).
    pub fps: f64,
}

#[derive(Deserialize)]
struct ProbeJson {
    #[serde(default)]
    streams: Vec<StreamJson>,
    #[serde(default)]
    frames: Vec<FrameJson>,
}

#[derive(Deserialize)]
struct StreamJson {
    width: Option<u32>,
    height: Option<u32>,
    r_frame_rate: Option<String>,
    avg_frame_rate: Option<String>,
}

#[derive(Deserialize)]
struct FrameJson {
    width: Option<u32>,
    height: Option<u32>,
}

/// `file:` keeps ffmpeg from reading a colon in a path as a protocol. The argument keeps
/// the path's bytes (a directory whose name is not UTF-8 is still found); the text is
/// how ffmpeg's messages spell it.
fn file_url(path: &Path) -> (std::ffi::OsString, String) {
    let mut arg = std::ffi::OsString::from("file:");
    arg.push(path.as_os_str());
    (arg, format!("file:{}", path.display()))
}

/// A message for a tool that could not be started.
fn spawn_error(tool: &str, e: &std::io::Error) -> String {
    if e.kind() == ErrorKind::NotFound {
        format!(
            "decoding video needs `{tool}` from FFmpeg on PATH (Debian: apt-get install ffmpeg)"
        )
    } else {
        format!("cannot start `{tool}`: {e}")
    }
}

/// The first line of a tool's stderr, trimmed and without the `file:…: ` it starts
/// with (the caller names the file as the user knows it, not its scratch copy).
fn first_line(stderr: &[u8], url: &str) -> String {
    let text = String::from_utf8_lossy(stderr);
    let line = text
        .lines()
        .map(str::trim)
        .find(|l| !l.is_empty())
        .unwrap_or("no message");
    line.strip_prefix(url)
        .and_then(|l| l.strip_prefix(": "))
        .unwrap_or(line)
        .to_string()
}

/// Runs `ffprobe` on the first video stream; `frames` also lists every frame's size
/// (which decodes the whole video).
fn run_probe(path: &Path, frames: bool) -> Result<ProbeJson, String> {
    let entries = if frames {
        "stream=width,height,r_frame_rate,avg_frame_rate:frame=width,height"
    } else {
        "stream=width,height,r_frame_rate,avg_frame_rate"
    };
    let (arg, url) = file_url(path);
    let out = Command::new("ffprobe")
        .args([
            "-v",
            "error",
            "-select_streams",
            "v:0",
            "-show_entries",
            entries,
        ])
        .args(["-of", "json"])
        .arg(&arg)
        .stdin(Stdio::null())
        .output()
        .map_err(|e| spawn_error("ffprobe", &e))?;
    if !out.status.success() {
        return Err(format!(
            "not a video ffmpeg can open ({})",
            first_line(&out.stderr, &url)
        ));
    }
    serde_json::from_slice(&out.stdout).map_err(|e| format!("unreadable ffprobe output: {e}"))
}

/// A rate as ffprobe writes it (`500/1`, `30000/1001`); `None` for `0/0` and the like.
fn parse_rate(rate: Option<&str>) -> Option<f64> {
    let (num, den) = rate?.split_once('/')?;
    let (num, den): (f64, f64) = (num.trim().parse().ok()?, den.trim().parse().ok()?);
    let fps = num / den;
    (fps.is_finite() && fps > 0.0).then_some(fps)
}

fn stream_info(p: &ProbeJson) -> Result<VideoInfo, String> {
    let s = p.streams.first().ok_or("the file holds no video stream")?;
    let (Some(width), Some(height)) = (s.width, s.height) else {
        return Err("the video stream does not say its frame size".into());
    };
    if width == 0 || height == 0 {
        return Err(format!("the video stream's frames are {width}×{height}"));
    }
    // Each frame is read into a buffer of this size: a corrupt or hostile header must be
    // refused, not allocated (the same bound as images).
    if u64::from(width) * u64::from(height) > MAX_FRAME_BYTES {
        return Err(format!(
            "the video stream's frames are {width}×{height}, more than {} MiB each",
            MAX_FRAME_BYTES >> 20
        ));
    }
    // r_frame_rate is the stream's base rate; on a variable-rate file it can be a time
    // base (90000/1) far above the frames' average, which is then the better guess.
    let (r, avg) = (
        parse_rate(s.r_frame_rate.as_deref()),
        parse_rate(s.avg_frame_rate.as_deref()),
    );
    let fps = match (r, avg) {
        (Some(r), Some(a)) if r > 1.5 * a => a,
        (Some(r), _) => r,
        (None, a) => a.unwrap_or(0.0),
    };
    Ok(VideoInfo { width, height, fps })
}

/// The stream's size and frame rate, without decoding.
pub fn stream(path: &Path) -> Result<VideoInfo, String> {
    stream_info(&run_probe(path, false)?)
}

/// The stream's size and frame rate and its number of frames, decoding them all; a
/// frame whose size differs from the first is an error naming it.
pub fn count_frames(path: &Path) -> Result<(VideoInfo, usize), String> {
    let p = run_probe(path, true)?;
    let info = stream_info(&p)?;
    let mut first = None;
    for (k, f) in p.frames.iter().enumerate() {
        let size = (f.width.unwrap_or(0), f.height.unwrap_or(0));
        match first {
            None => first = Some(size),
            Some((w, h)) if (w, h) != size => {
                return Err(format!(
                    "frame {k} is {}×{}, earlier frames {w}×{h}",
                    size.0, size.1
                ));
            }
            Some(_) => {}
        }
    }
    match first {
        None => Err("the video has no readable frame".into()),
        Some(size) if size != (info.width, info.height) => Err(format!(
            "the frames are {}×{} but the stream says {}×{}",
            size.0, size.1, info.width, info.height
        )),
        Some(_) => Ok((info, p.frames.len())),
    }
}

/// Frames of one video, decoded in order by a child `ffmpeg` that writes them as raw
/// 8-bit grey to a pipe. The child is killed when the decoder is dropped.
pub struct VideoDecoder {
    child: Child,
    stdout: ChildStdout,
    stderr: Option<JoinHandle<Vec<u8>>>,
    info: VideoInfo,
    /// The input as ffmpeg was given it, to strip from its messages.
    url: String,
    /// Why reading stopped: every later frame gets the same reason.
    failed: Option<String>,
}

impl VideoDecoder {
    /// Starts decoding `path` from its first frame.
    pub fn open(path: &Path) -> Result<VideoDecoder, String> {
        let info = stream(path)?;
        // `-noautorotate`: the frames as stored, the size ffprobe reported (a rotation
        // tag would otherwise turn them upright, and a 90° turn keeps the byte count, so
        // every frame would be scrambled without an error). `-fps_mode passthrough`:
        // every decoded frame once, none duplicated or dropped to make a constant rate.
        // `-pix_fmt gray`: swscale's conversion to full-range grey (limited-range YUV
        // stretched to 0..255, RGB weighted), as OpenCV's grey decoding gave.
        let (arg, url) = file_url(path);
        let mut child = Command::new("ffmpeg")
            .args(["-nostdin", "-v", "error", "-noautorotate", "-i"])
            .arg(&arg)
            .args(["-map", "0:v:0", "-fps_mode", "passthrough"])
            .args(["-f", "rawvideo", "-pix_fmt", "gray", "pipe:1"])
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(|e| spawn_error("ffmpeg", &e))?;
        let (Some(stdout), Some(mut err)) = (child.stdout.take(), child.stderr.take()) else {
            let _ = child.kill();
            let _ = child.wait();
            return Err("cannot read from `ffmpeg`".into());
        };
        // Drained on a thread so that a chatty ffmpeg never blocks on a full pipe.
        let stderr = std::thread::spawn(move || {
            let mut buf = Vec::new();
            let _ = (&mut err).take(STDERR_KEEP as u64).read_to_end(&mut buf);
            let _ = std::io::copy(&mut err, &mut std::io::sink());
            buf
        });
        Ok(VideoDecoder {
            child,
            stdout,
            stderr: Some(stderr),
            info,
            url,
            failed: None,
        })
    }

    /// The stream's size and frame rate.
    pub fn info(&self) -> &VideoInfo {
        &self.info
    }

    /// The next `n` frames; after the end or an error each further frame says why.
    pub fn read(&mut self, n: usize) -> Vec<Result<Gray, String>> {
        (0..n).map(|_| self.next_frame()).collect()
    }

    fn next_frame(&mut self) -> Result<Gray, String> {
        if let Some(why) = &self.failed {
            return Err(why.clone());
        }
        let len = self.info.width as usize * self.info.height as usize;
        let mut data = vec![0u8; len];
        match self.stdout.read_exact(&mut data) {
            Ok(()) => Ok(Gray {
                width: self.info.width,
                height: self.info.height,
                data,
            }),
            Err(e) => {
                let why = self.stop(e);
                self.failed = Some(why.clone());
                Err(why)
            }
        }
    }

    /// Why reading failed: ffmpeg's own message where it exited with an error, else the
    /// end of the video or the read error. At the end of its output ffmpeg is exiting
    /// (its stderr is drained by the thread), so it is waited for; after any other read
    /// error it may still be blocked writing to the pipe, so it is killed first.
    fn stop(&mut self, e: std::io::Error) -> String {
        if e.kind() != ErrorKind::UnexpectedEof {
            let _ = self.child.kill();
        }
        let status = self.child.wait();
        let stderr = self
            .stderr
            .take()
            .and_then(|h| h.join().ok())
            .unwrap_or_default();
        let ended_normally =
            e.kind() == ErrorKind::UnexpectedEof && status.as_ref().is_ok_and(|s| s.success());
        if !ended_normally && !stderr.iter().all(u8::is_ascii_whitespace) {
            format!("decoding the video: {}", first_line(&stderr, &self.url))
        } else if e.kind() == ErrorKind::UnexpectedEof {
            "the video ends before this frame".into()
        } else {
            format!("reading ffmpeg's output: {e}")
        }
    }
}

impl Drop for VideoDecoder {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
        if let Some(h) = self.stderr.take() {
            let _ = h.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rates_as_ffprobe_writes_them() {
        assert_eq!(parse_rate(Some("500/1")), Some(500.0));
        assert!((parse_rate(Some("30000/1001")).unwrap() - 29.970_029_97).abs() < 1e-6);
        assert_eq!(parse_rate(Some("0/0")), None);
        assert_eq!(parse_rate(Some("25")), None);
        assert_eq!(parse_rate(None), None);
    }

    #[test]
    fn messages_name_no_scratch_path() {
        let url = "file:/scratch/left.avi";
        let err = b"file:/scratch/left.avi: Invalid data found when processing input\n";
        assert_eq!(
            first_line(err, url),
            "Invalid data found when processing input"
        );
        assert_eq!(first_line(b"\n  other trouble \n", url), "other trouble");
        assert_eq!(first_line(b"", url), "no message");
    }

    #[test]
    fn probe_output_is_checked() {
        let p: ProbeJson = serde_json::from_str("{}").unwrap();
        assert_eq!(
            stream_info(&p).unwrap_err(),
            "the file holds no video stream"
        );
        let p: ProbeJson = serde_json::from_str(
            r#"{"streams":[{"width":64,"height":48,"r_frame_rate":"0/0","avg_frame_rate":"250/1"}]}"#,
        )
        .unwrap();
        assert_eq!(
            stream_info(&p).unwrap(),
            VideoInfo {
                width: 64,
                height: 48,
                fps: 250.0
            }
        );
        let p: ProbeJson =
            serde_json::from_str(r#"{"streams":[{"width":0,"height":48}]}"#).unwrap();
        assert!(stream_info(&p).unwrap_err().contains("0×48"));
        let p: ProbeJson =
            serde_json::from_str(r#"{"streams":[{"width":100000,"height":100000}]}"#).unwrap();
        assert!(stream_info(&p).unwrap_err().contains("more than 512 MiB"));
    }
}
