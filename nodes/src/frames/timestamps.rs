//! Per-camera timestamp files: the CSV that high-speed camera software writes beside an
//! image sequence (one row per frame: its number, its time, optionally its exposure).
//! The frame rate of the measurement is taken from them, and a recording whose frames
//! were not evenly spaced (a dropped or a doubled trigger) is refused, naming the line.
//!
//! Columns (header row required, any order, other columns ignored): `frame`, the number
//! in the image's file name; `time_s`, seconds on the camera's clock; `exposure_ms`,
//! optional. The two cameras' clocks need not share a zero, so only their rates are
//! compared, not their times.

use std::collections::BTreeMap;

/// Largest accepted deviation of one frame interval from the median interval.
pub const INTERVAL_RTOL: f64 = 0.01;
/// Largest accepted difference between the two cameras' rates.
pub const RATE_RTOL: f64 = 1e-3;

/// One row.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Stamp {
    /// Time on the camera's clock, s.
    pub time_s: f64,
    /// Exposure time, ms, where the file says it.
    pub exposure_ms: Option<f64>,
    /// Line in the file (1: the header).
    pub line: u64,
}

/// A camera's timestamp file: frame number → row.
#[derive(Clone, Debug, PartialEq)]
pub struct Timestamps {
    /// What to call the file in messages.
    pub origin: String,
    /// The rows by frame number.
    pub rows: BTreeMap<u64, Stamp>,
}

/// What the timestamps say of a camera's recording.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Timing {
    /// Frames per second, from the first and last frame's times.
    pub fps: f64,
    /// Exposure time, ms (the median of the rows'), where the file has the column.
    pub exposure_ms: Option<f64>,
}

/// Parses a timestamp CSV; errors name the file, the line and the column.
pub fn parse(bytes: &[u8], origin: &str) -> Result<Timestamps, String> {
    let mut reader = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .from_reader(bytes);
    let header = reader
        .headers()
        .map_err(|e| format!("{origin}: line 1: {e}"))?
        .clone();
    let column = |name: &str| header.iter().position(|h| h == name);
    let (Some(frame_col), Some(time_col)) = (column("frame"), column("time_s")) else {
        return Err(format!(
            "{origin}: line 1: the header must name the columns `frame` and `time_s` (it has: {})",
            header.iter().collect::<Vec<_>>().join(", ")
        ));
    };
    let exposure_col = column("exposure_ms");
    let mut rows = BTreeMap::new();
    for record in reader.records() {
        let record = record.map_err(|e| {
            let line = e.position().map_or(0, |p| p.line());
            format!("{origin}: line {line}: {e}")
        })?;
        let line = record.position().map_or(0, |p| p.line());
        let cell = |col: usize, name: &str| -> Result<&str, String> {
            record
                .get(col)
                .ok_or_else(|| format!("{origin}: line {line}: no `{name}` value"))
        };
        let number = |col: usize, name: &str| -> Result<f64, String> {
            let text = cell(col, name)?;
            text.parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| {
                    format!("{origin}: line {line}, column `{name}`: `{text}` is not a number")
                })
        };
        let frame_text = cell(frame_col, "frame")?;
        let frame: u64 = frame_text.parse().map_err(|_| {
            format!("{origin}: line {line}, column `frame`: `{frame_text}` is not a frame number")
        })?;
        let time_s = number(time_col, "time_s")?;
        let exposure_ms = match exposure_col {
            Some(col) => {
                let e = number(col, "exposure_ms")?;
                if e < 0.0 {
                    return Err(format!(
                        "{origin}: line {line}, column `exposure_ms`: {e} is negative"
                    ));
                }
                Some(e)
            }
            None => None,
        };
        if let Some(first) = rows.insert(
            frame,
            Stamp {
                time_s,
                exposure_ms,
                line,
            },
        ) {
            return Err(format!(
                "{origin}: line {line}: frame {frame} is listed twice (first on line {})",
                first.line
            ));
        }
    }
    Ok(Timestamps {
        origin: origin.to_string(),
        rows,
    })
}

impl Timestamps {
    /// The rate and exposure of `frames` (frame numbers in order, as the images have
    /// them). Errors: a frame without a row (naming `file_of` it), times that do not
    /// increase, or an interval more than [`INTERVAL_RTOL`] off the median (a dropped
    /// or extra trigger), each naming the line.
    pub fn timing(&self, frames: &[(u64, String)]) -> Result<Timing, String> {
        let origin = &self.origin;
        let mut stamps = Vec::with_capacity(frames.len());
        for (n, file) in frames {
            let s = self
                .rows
                .get(n)
                .ok_or_else(|| format!("{origin}: no row for frame {n} ({file})"))?;
            stamps.push(*s);
        }
        if stamps.len() < 2 {
            return Err(format!(
                "{origin}: a frame rate needs the times of two frames or more, the recording has {}",
                stamps.len()
            ));
        }
        let dts: Vec<f64> = stamps
            .windows(2)
            .map(|w| w[1].time_s - w[0].time_s)
            .collect();
        if let Some(k) = dts.iter().position(|&dt| dt <= 0.0) {
            return Err(format!(
                "{origin}: line {}: frame {} is at {} s, not after frame {} at {} s",
                stamps[k + 1].line,
                frames[k + 1].0,
                stamps[k + 1].time_s,
                frames[k].0,
                stamps[k].time_s
            ));
        }
        // At least one interval (two stamps or more), every one finite.
        let typical = crate::stats::median(dts.iter().copied()).unwrap_or(f64::NAN);
        if let Some(k) = dts
            .iter()
            .position(|&dt| (dt - typical).abs() > INTERVAL_RTOL * typical)
        {
            return Err(format!(
                "{origin}: line {}: frame {} comes {:.6} ms after frame {}, but the frames are \
                 {:.6} ms apart (median): the measurement needs evenly spaced frames (a dropped \
                 or extra trigger?)",
                stamps[k + 1].line,
                frames[k + 1].0,
                dts[k] * 1e3,
                frames[k].0,
                typical * 1e3
            ));
        }
        let span = stamps[stamps.len() - 1].time_s - stamps[0].time_s;
        let fps = (stamps.len() - 1) as f64 / span;
        let exposures: Vec<f64> = stamps.iter().filter_map(|s| s.exposure_ms).collect();
        Ok(Timing {
            fps,
            exposure_ms: crate::stats::median(exposures),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frames(range: std::ops::Range<u64>) -> Vec<(u64, String)> {
        range.map(|n| (n, format!("f{n}.png"))).collect()
    }

    fn csv_for(range: std::ops::Range<u64>, fps: f64, t0: f64) -> String {
        let mut s = String::from("frame,time_s,exposure_ms\n");
        for n in range {
            s.push_str(&format!("{n},{},0.05\n", t0 + (n as f64) / fps));
        }
        s
    }

    #[test]
    fn the_rate_and_exposure_come_from_the_times() {
        let t = parse(csv_for(10..510, 500.0, 3.25).as_bytes(), "left.csv").unwrap();
        let timing = t.timing(&frames(10..510)).unwrap();
        assert!((timing.fps - 500.0).abs() < 1e-9, "{}", timing.fps);
        assert_eq!(timing.exposure_ms, Some(0.05));
        // Columns in another order, extra columns, no exposure.
        let t = parse(
            b"time_s, note ,frame\n0.0,a,1\n0.002,b,2\n0.004,c,3\n",
            "r.csv",
        )
        .unwrap();
        let timing = t.timing(&frames(1..4)).unwrap();
        assert!((timing.fps - 500.0).abs() < 1e-9);
        assert_eq!(timing.exposure_ms, None);
    }

    #[test]
    fn bad_files_name_the_line_and_column() {
        let e = parse(b"frame,t\n1,0\n", "left.csv").unwrap_err();
        assert_eq!(
            e,
            "left.csv: line 1: the header must name the columns `frame` and `time_s` (it has: frame, t)"
        );
        let e = parse(b"frame,time_s\n1,0\n2,zero\n", "left.csv").unwrap_err();
        assert_eq!(
            e,
            "left.csv: line 3, column `time_s`: `zero` is not a number"
        );
        let e = parse(b"frame,time_s\n1.5,0\n", "left.csv").unwrap_err();
        assert_eq!(
            e,
            "left.csv: line 2, column `frame`: `1.5` is not a frame number"
        );
        let e = parse(b"frame,time_s\n1,0\n1,0.1\n", "left.csv").unwrap_err();
        assert_eq!(
            e,
            "left.csv: line 3: frame 1 is listed twice (first on line 2)"
        );
        let e = parse(b"frame,time_s,exposure_ms\n1,0,-2\n", "l.csv").unwrap_err();
        assert_eq!(e, "l.csv: line 2, column `exposure_ms`: -2 is negative");
        let e = parse(b"frame,time_s\n1,0,9\n", "l.csv").unwrap_err();
        assert!(e.starts_with("l.csv: line 2: "), "{e}");
    }

    #[test]
    fn uneven_or_missing_frames_are_refused() {
        // Frame 5's trigger came late: 1.5 intervals after frame 4.
        let mut s = String::from("frame,time_s\n");
        for n in 0..10u64 {
            let late = if n >= 5 { 0.001 } else { 0.0 };
            s.push_str(&format!("{n},{}\n", n as f64 * 0.002 + late));
        }
        let t = parse(s.as_bytes(), "left.csv").unwrap();
        let e = t.timing(&frames(0..10)).unwrap_err();
        assert!(
            e.starts_with("left.csv: line 7: frame 5 comes 3.000000 ms after frame 4, but the frames are 2.000000 ms apart"),
            "{e}"
        );
        let t = parse(csv_for(0..5, 100.0, 0.0).as_bytes(), "left.csv").unwrap();
        let e = t.timing(&frames(0..6)).unwrap_err();
        assert_eq!(e, "left.csv: no row for frame 5 (f5.png)");
        let t = parse(b"frame,time_s\n0,1\n1,1\n", "left.csv").unwrap();
        let e = t.timing(&frames(0..2)).unwrap_err();
        assert_eq!(
            e,
            "left.csv: line 3: frame 1 is at 1 s, not after frame 0 at 1 s"
        );
        let e = t.timing(&frames(0..1)).unwrap_err();
        assert!(e.contains("needs the times of two frames or more"), "{e}");
    }
}
