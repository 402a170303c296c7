//! `track.stereo`: the particle's 3D track from stereo frames (docs/method.md §2.5, paper
//! §2.3). Per frame and camera: threshold, keep frames whose image holds exactly one
//! outer contour in both cameras, centroid from image moments in rectified
//! coordinates, triangulation (eqs. 4–6), the depth limit, then velocities by PTV
//! (eq. 7) and by local polynomial fits with σ per point.
//!
//! Once the particle is found, only a region around its predicted position is
//! thresholded; the whole frame is searched again when the particle is lost or leaves
//! that region. The rectified image is resampled only around the blob.

mod centre;
mod detect;
mod rectify;
mod velocity;

pub use centre::TrackCentre;
pub use detect::{Centroid, Threshold, centroid, search, threshold_param_specs};
pub use rectify::{Rect, Rectifier};
pub use velocity::row_velocities;

use nalgebra::{Matrix3, Vector3};
use polars::prelude::{Column, DataFrame};
use serde::Deserialize;
use serde_json::json;

use dragflow_engine::{
    KindSpec, NodeContext, NodeError, NodeKind, ParamIssue, ParamSpec, ParamType,
    Params as RawParams, PortSpec,
};

use crate::calib::{JSON_FILE, STEREO_CALIBRATION, StereoCalibration};
use crate::camera::left_to_world;
use crate::frames::{PairSource, STEREO_FRAMES};
use crate::image::Gray;
use crate::image::IMAGE_SET;
use crate::table::TABLE_FILE;

/// Artifact type of a particle track (a table in `table.parquet`).
pub const TRACK: &str = "Track";
/// Frame pairs decoded together (in parallel) before they are tracked in order.
const CHUNK: usize = 16;

/// The `track.stereo` kind.
pub struct TrackStereo {
    spec: KindSpec,
}

#[derive(Deserialize)]
struct Params {
    threshold: f64,
    threshold_method: String,
    centroid: String,
    min_area_px: f64,
    max_depth_m: f64,
    max_vertical_disparity_px: f64,
    velocity: String,
    window: usize,
    fit_order: usize,
    roi: bool,
    roi_margin_px: i32,
    fps: f64,
}

impl TrackStereo {
    /// The kind with its spec.
    pub fn new() -> TrackStereo {
        TrackStereo {
            spec: KindSpec {
                name: "track.stereo".into(),
                // 2: colour and 16-bit frames reduced to grey like OpenCV did, videos through ffmpeg
                version: 2,
                summary: "3D track and velocity of the particle from stereo frames".into(),
                doc: "Frames from `frames` (StereoFrames: synth.drop, video) or from `left` + `right` image \
                      sets paired by sorted name (files), with `calibration`. A frame is valid when both \
                      images hold exactly one outer contour of at least min_area_px that does not touch the \
                      border, the rectified rows agree within max_vertical_disparity_px, and the depth is \
                      within max_depth_m; otherwise `reason` says why. Positions in the world frame of \
                      docs/method.md §1 (left camera centre, y down the shaft). Velocities: `fit` (default, local \
                      polynomial over `window` frames) or `ptv` (eq. 7) in vx/vy/vz_mps; the PTV values are \
                      always in v*_ptv_mps. u/v_*_px are rectified centroids. t_s is the middle of the \
                      exposure when the frames record it (frame / fps otherwise)."
                    .into(),
                inputs: vec![
                    PortSpec::new("frames", STEREO_FRAMES, "stereo frames").optional(),
                    PortSpec::new("left", IMAGE_SET, "left images (instead of `frames`)").optional(),
                    PortSpec::new("right", IMAGE_SET, "right images (instead of `frames`)").optional(),
                    PortSpec::new("calibration", STEREO_CALIBRATION, "the stereo calibration"),
                ],
                any_inputs: None,
                outputs: vec![PortSpec::new("track", TRACK, "one row per frame")],
                params: [threshold_param_specs(), vec![
                    ParamSpec::optional(
                        "centroid",
                        ParamType::Choice(vec!["binary".into(), "intensity".into()]),
                        json!("binary"),
                        "image moments of the binary blob (the paper) or weighted by grey value",
                    ),
                    ParamSpec::optional("min_area_px", ParamType::Float, json!(3.0), "contours smaller than this are noise, not particles")
                        .unit("px")
                        .range(Some(0.0), None),
                    ParamSpec::optional("max_depth_m", ParamType::Float, json!(2.0), "use the track only this far from the cameras (the paper: 2 m)")
                        .unit("m")
                        .range(Some(0.0), None),
                    ParamSpec::optional(
                        "max_vertical_disparity_px",
                        ParamType::Float,
                        json!(3.0),
                        "largest row difference of the two rectified centroids (else not the same object)",
                    )
                    .unit("px")
                    .range(Some(0.0), None),
                    ParamSpec::optional(
                        "velocity",
                        ParamType::Choice(vec!["fit".into(), "ptv".into()]),
                        json!("fit"),
                        "what vx/vy/vz_mps hold: local polynomial fit, or eq. 7",
                    ),
                    ParamSpec::optional("window", ParamType::Int, json!(11), "frames per local fit").range(Some(3.0), Some(1001.0)),
                    ParamSpec::optional("fit_order", ParamType::Int, json!(2), "degree of the local polynomial").range(Some(1.0), Some(5.0)),
                    ParamSpec::optional("roi", ParamType::Bool, json!(true), "search only around the predicted position once found"),
                    ParamSpec::optional("roi_margin_px", ParamType::Int, json!(16), "margin of the search region around the prediction")
                        .unit("px")
                        .range(Some(1.0), Some(10_000.0)),
                    ParamSpec::optional("fps", ParamType::Float, json!(500.0), "frame rate of `left`/`right` image sets (StereoFrames carry their own)")
                        .unit("1/s")
                        .range(Some(0.001), None),
                ]].concat(),
            },
        }
    }
}

impl Default for TrackStereo {
    fn default() -> Self {
        TrackStereo::new()
    }
}

/// One frame's measurement.
#[derive(Clone, Debug, Default)]
struct Row {
    frame: i64,
    c: [Option<Centroid>; 2],
    contours: [i64; 2],
    valid: bool,
    reason: String,
    pos: Option<Vector3<f64>>,
    sigma_y: f64,
}

/// The search state of one camera.
#[derive(Clone, Copy, Default)]
struct Lock {
    last: Option<Rect>,
    before: Option<Rect>,
}

impl Lock {
    fn predicted(&self, margin: i32, w: u32, h: u32) -> Option<Rect> {
        let last = self.last?;
        let (dx, dy) = self.before.map_or((0, 0), |b| (last.x - b.x, last.y - b.y));
        let m = margin + last.w.max(last.h) / 2 + dx.abs().max(dy.abs());
        Some(
            Rect {
                x: last.x + dx,
                y: last.y + dy,
                ..last
            }
            .grown(m, w, h),
        )
    }
}

const SIDES: [&str; 2] = ["left", "right"];

/// Per-camera measurement of one frame: the centroid, or why there is none.
fn measure_side(
    p: &Params,
    rect: &Rectifier,
    img: &Gray,
    lock: &mut Lock,
    side: usize,
) -> Result<(Option<Centroid>, i64, Option<String>), String> {
    let (w, h) = (img.width, img.height);
    let method = Threshold::from_params(&p.threshold_method, p.threshold);
    let full = Rect {
        x: 0,
        y: 0,
        w: w as i32,
        h: h as i32,
    };
    let touches = |b: &Rect, r: &Rect| {
        b.x <= r.x || b.y <= r.y || b.x + b.w >= r.x + r.w || b.y + b.h >= r.y + r.h
    };
    let mut found = None;
    if p.roi
        && let Some(region) = lock.predicted(p.roi_margin_px, w, h)
    {
        let s = search(&img.data, w, h, &region, method, p.min_area_px)?;
        // Trust the region only when it holds one blob well inside it.
        if let [b] = s.blobs.as_slice()
            && !(touches(b, &region) && region != full)
        {
            found = Some(s);
        }
    }
    let s = match found {
        Some(s) => s,
        None => search(&img.data, w, h, &full, method, p.min_area_px)?,
    };
    let count = s.blobs.len() as i64;
    let name = SIDES[side];
    let blob = match s.blobs.as_slice() {
        [] => {
            *lock = Lock::default();
            return Ok((None, 0, Some(format!("no particle in the {name} image"))));
        }
        [b] => *b,
        _ => {
            *lock = Lock::default();
            return Ok((
                None,
                count,
                Some(format!("{count} contours in the {name} image")),
            ));
        }
    };
    *lock = Lock {
        last: Some(blob),
        before: lock.last,
    };
    if touches(&blob, &full) {
        return Ok((
            None,
            count,
            Some(format!(
                "the particle touches the border of the {name} image"
            )),
        ));
    }
    let c = centroid(
        rect,
        &img.data,
        w,
        h,
        &blob,
        s.threshold,
        p.centroid == "intensity",
    )?;
    Ok(match c {
        Some(c) => (Some(c), count, None),
        None => (
            None,
            count,
            Some(format!("no rectified blob in the {name} image")),
        ),
    })
}

/// Triangulation in the rectified frame (eqs. 4–6), returned in the world frame.
struct Triangulator {
    f: f64,
    fy: f64,
    c1: (f64, f64),
    cx2: f64,
    baseline: f64,
    r1t: Matrix3<f64>,
}

impl Triangulator {
    fn new(cal: &StereoCalibration) -> Result<Triangulator, NodeError> {
        let f = cal.p1[0][0];
        let baseline = -cal.p2[0][3] / cal.p2[0][0];
        if f.is_nan() || f <= 0.0 || baseline.is_nan() || baseline == 0.0 {
            return Err(NodeError::new(format!(
                "the calibration's P1/P2 give no usable focal length ({f}) or baseline ({baseline})"
            )));
        }
        Ok(Triangulator {
            f,
            fy: cal.p1[1][1],
            c1: (cal.p1[0][2], cal.p1[1][2]),
            cx2: cal.p2[0][2],
            baseline,
            r1t: Matrix3::from_fn(|i, j| cal.r1[j][i]),
        })
    }

    /// World position from rectified centroids, or `None` for non-positive disparity.
    fn point(&self, l: &Centroid, r: &Centroid) -> Option<(Vector3<f64>, f64)> {
        let d = (l.u - self.c1.0) - (r.u - self.cx2);
        let depth = self.baseline * self.f / d;
        if !depth.is_finite() || depth <= 0.0 {
            return None;
        }
        let rect = Vector3::new(
            (l.u - self.c1.0) * depth / self.f,
            (l.v - self.c1.1) * depth / self.fy,
            depth,
        );
        Some((left_to_world(&(self.r1t * rect)), d))
    }
}

/// The per-frame measurement with its search state.
struct Tracker<'a> {
    p: &'a Params,
    rects: [Rectifier; 2],
    tri: &'a Triangulator,
    cal_size: (u32, u32),
    locks: [Lock; 2],
    /// Unreadable frames reported on stderr so far (the first few are).
    warned: usize,
}

/// How many unreadable frames a track reports on stderr; all are in its `reason` column.
const WARN_UNREADABLE: usize = 5;

impl Tracker<'_> {
    /// Measures frame `n` from its decoded pair; `names` are the two images' origins.
    fn frame(
        &mut self,
        n: usize,
        pair: crate::frames::DecodedPair,
        names: &[String; 2],
    ) -> Result<Row, NodeError> {
        let (p, cal_size) = (self.p, self.cal_size);
        let mut row = Row {
            frame: n as i64,
            sigma_y: f64::NAN,
            ..Row::default()
        };
        let mut reasons = Vec::new();
        for (side, img) in [pair.0, pair.1].into_iter().enumerate() {
            let img = match img {
                Ok(img) if (img.width, img.height) == cal_size => img,
                Ok(img) => {
                    if n == 0 {
                        return Err(NodeError::new(format!(
                            "{} is {}×{} px but the calibration is for {}×{} images",
                            names[side], img.width, img.height, cal_size.0, cal_size.1
                        )));
                    }
                    reasons.push(format!(
                        "{} is {}×{} px, not {}×{}",
                        names[side], img.width, img.height, cal_size.0, cal_size.1
                    ));
                    self.locks[side] = Lock::default();
                    continue;
                }
                Err(e) => {
                    self.warned += 1;
                    if self.warned <= WARN_UNREADABLE {
                        tracing::warn!("{}: {e}; frame {n} is invalid", names[side]);
                    }
                    if self.warned == WARN_UNREADABLE {
                        tracing::warn!(
                            "further unreadable frames are not reported here; the track's `reason` column names them"
                        );
                    }
                    reasons.push(format!("{}: {e}", names[side]));
                    self.locks[side] = Lock::default();
                    continue;
                }
            };
            let (c, count, why) =
                measure_side(p, &self.rects[side], &img, &mut self.locks[side], side)
                    .map_err(|e| NodeError::new(format!("{}: {e}", names[side])))?;
            row.c[side] = c;
            row.contours[side] = count;
            reasons.extend(why);
        }
        if reasons.is_empty()
            && let [Some(l), Some(r)] = row.c
        {
            if (l.v - r.v).abs() > p.max_vertical_disparity_px {
                reasons.push(format!(
                    "rectified rows differ by {:.2} px: the two blobs are not the same object",
                    l.v - r.v
                ));
            } else if let Some((pos, _)) = self.tri.point(&l, &r) {
                row.pos = Some(pos);
                if pos.y > p.max_depth_m {
                    reasons.push(format!("depth {:.3} m is beyond max_depth_m", pos.y));
                }
            } else {
                reasons.push("non-positive disparity".into());
            }
        }
        row.valid = reasons.is_empty();
        row.reason = reasons.join("; ");
        Ok(row)
    }
}

impl NodeKind for TrackStereo {
    fn spec(&self) -> &KindSpec {
        &self.spec
    }

    fn check(&self, params: &RawParams, wired: &[String]) -> Vec<ParamIssue> {
        let mut issues = crate::params::decode_issues::<Params>(&self.spec, params);
        let has = |n: &str| wired.iter().any(|w| w == n);
        let ok = has("frames") != (has("left") || has("right")) && has("left") == has("right");
        if !ok {
            issues.push(ParamIssue {
                param: "inputs".into(),
                message: "connect either `frames`, or both `left` and `right`".into(),
                hint: Some("inputs = { frames = \"drop.frames\", calibration = \"calib\" }".into()),
            });
        }
        issues
    }

    fn run(&self, ctx: &mut NodeContext<'_>) -> Result<(), NodeError> {
        let p: Params = ctx.params_as()?;
        if p.window < p.fit_order + 2 {
            return Err(NodeError::new(format!(
                "window = {} is too short for a degree-{} fit (at least {})",
                p.window,
                p.fit_order,
                p.fit_order + 2
            )));
        }
        let cal_bytes = ctx.read_file(ctx.input("calibration")?, JSON_FILE)?;
        let cal: StereoCalibration = serde_json::from_slice(&cal_bytes)
            .map_err(|e| NodeError::new(format!("{JSON_FILE}: {e}")))?;
        let scratch = ctx.scratch().join("frames");
        let inputs = ctx.inputs;
        let frames_in = inputs
            .get("frames")
            .and_then(|v| v.first())
            .map(|i| &i.artifact);
        let mut source = match frames_in {
            Some(a) => PairSource::from_frames(ctx, a, &scratch)?,
            None => PairSource::from_image_sets(ctx.input("left")?, ctx.input("right")?, p.fps)?,
        };
        let cal_size = (cal.image_width, cal.image_height);
        if let Some(size) = source.size
            && size != cal_size
        {
            return Err(NodeError::new(format!(
                "the frames are {}×{} px but the calibration is for {}×{} images (first frame: {}): use the \
                 calibration of this camera setup",
                size.0,
                size.1,
                cal_size.0,
                cal_size.1,
                source.origin(0, 0)
            )));
        }
        let rects = [
            Rectifier::from_calibration(&cal, 0),
            Rectifier::from_calibration(&cal, 1),
        ];
        let tri = Triangulator::new(&cal)?;
        let mut tracker = Tracker {
            p: &p,
            rects,
            tri: &tri,
            cal_size,
            locks: [Lock::default(); 2],
            warned: 0,
        };
        let count = source.count;
        // Not reserved from the count alone: it comes from frames.json.
        let mut rows = Vec::with_capacity(count.min(1 << 16));
        // Decode the next chunk while the current one is tracked (tracking is sequential:
        // each frame's search region comes from the one before).
        let mut current = source.read(ctx, 0, CHUNK);
        let mut start = 0;
        while start < count {
            let next = start + CHUNK;
            let names: Vec<[String; 2]> = (start..next.min(count))
                .map(|n| [source.origin(n, 0), source.origin(n, 1)])
                .collect();
            let pairs = std::mem::take(&mut current);
            let (following, done) = rayon::join(
                || {
                    if next < count {
                        source.read(ctx, next, CHUNK)
                    } else {
                        Vec::new()
                    }
                },
                || -> Result<Vec<Row>, NodeError> {
                    pairs
                        .into_iter()
                        .zip(names)
                        .enumerate()
                        .map(|(k, (pair, names))| tracker.frame(start + k, pair, &names))
                        .collect()
                },
            );
            rows.extend(done?);
            current = following;
            start = next;
            ctx.progress(start.min(count) as u64, count as u64, "frame pairs");
        }
        let table = build_table(
            &p,
            &tri,
            source.fps,
            source.exposure_s.unwrap_or(0.0),
            &mut rows,
        );
        let mut table = table?;
        crate::types::write_typed_table(TRACK, &mut table, &ctx.out_dir("track")?.join(TABLE_FILE))
    }
}

/// σ of the disparity from the scatter of the rectified row difference (zero for a
/// perfect calibration, so its spread is the centroid noise of the two cameras).
fn disparity_sigma(rows: &[Row]) -> f64 {
    let mut dv: Vec<f64> = rows
        .iter()
        .filter(|r| r.valid)
        .filter_map(|r| match r.c {
            [Some(l), Some(rr)] => Some(l.v - rr.v),
            _ => None,
        })
        .collect();
    if dv.len() < 3 {
        return 0.05;
    }
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let m = median(&mut dv);
    let mut dev: Vec<f64> = dv.iter().map(|x| (x - m).abs()).collect();
    (1.4826 * median(&mut dev)).max(0.01)
}

/// The track table; `t_s` is the middle of each frame's exposure where the recording
/// gives the exposure (frame / fps otherwise), the time the simulator's truth uses.
fn build_table(
    p: &Params,
    tri: &Triangulator,
    fps: f64,
    exposure: f64,
    rows: &mut [Row],
) -> Result<DataFrame, NodeError> {
    let sigma_d = disparity_sigma(rows);
    for r in rows.iter_mut() {
        if let Some(pos) = r.pos {
            r.sigma_y = pos.y * pos.y / (tri.baseline.abs() * tri.f) * sigma_d;
        }
    }
    let valid: Vec<usize> = (0..rows.len()).filter(|&k| rows[k].valid).collect();
    let n = rows.len();
    let frames: Vec<i64> = rows.iter().map(|r| r.frame).collect();
    let pos: Vec<Vector3<f64>> = rows.iter().map(|r| r.pos.unwrap_or_default()).collect();
    let sigma_y: Vec<f64> = rows.iter().map(|r| r.sigma_y).collect();
    let vel_rows = row_velocities(
        n,
        &valid,
        &frames,
        &pos,
        &sigma_y,
        fps,
        p.window,
        p.fit_order,
        p.velocity == "ptv",
    );
    let (chosen, v_ptv) = (&vel_rows.chosen, &vel_rows.ptv);
    let f64s = |f: &dyn Fn(usize) -> f64| (0..n).map(f).collect::<Vec<f64>>();
    let cent = |side: usize, u: bool| {
        f64s(&|k| rows[k].c[side].map_or(f64::NAN, |c| if u { c.u } else { c.v }))
    };
    let pos_col = |axis: usize| f64s(&|k| rows[k].pos.map_or(f64::NAN, |p| p[axis]));
    let vel =
        |v: &[Option<Vector3<f64>>], axis: usize| f64s(&|k| v[k].map_or(f64::NAN, |v| v[axis]));
    DataFrame::new_infer_height(vec![
        Column::new(
            "frame".into(),
            rows.iter().map(|r| r.frame).collect::<Vec<i64>>(),
        ),
        Column::new(
            "t_s".into(),
            f64s(&|k| rows[k].frame as f64 / fps + exposure / 2.0),
        ),
        Column::new("u_left_px".into(), cent(0, true)),
        Column::new("v_left_px".into(), cent(0, false)),
        Column::new("u_right_px".into(), cent(1, true)),
        Column::new("v_right_px".into(), cent(1, false)),
        Column::new(
            "contours_left".into(),
            rows.iter().map(|r| r.contours[0]).collect::<Vec<i64>>(),
        ),
        Column::new(
            "contours_right".into(),
            rows.iter().map(|r| r.contours[1]).collect::<Vec<i64>>(),
        ),
        Column::new(
            "area_left_px".into(),
            f64s(&|k| rows[k].c[0].map_or(f64::NAN, |c| c.area)),
        ),
        Column::new(
            "area_right_px".into(),
            f64s(&|k| rows[k].c[1].map_or(f64::NAN, |c| c.area)),
        ),
        Column::new(
            "valid".into(),
            rows.iter().map(|r| r.valid).collect::<Vec<bool>>(),
        ),
        Column::new(
            "reason".into(),
            rows.iter()
                .map(|r| r.reason.clone())
                .collect::<Vec<String>>(),
        ),
        Column::new("x_m".into(), pos_col(0)),
        Column::new("y_m".into(), pos_col(1)),
        Column::new("z_m".into(), pos_col(2)),
        Column::new("vx_mps".into(), vel(chosen, 0)),
        Column::new("vy_mps".into(), vel(chosen, 1)),
        Column::new("vz_mps".into(), vel(chosen, 2)),
        Column::new("vx_ptv_mps".into(), vel(v_ptv, 0)),
        Column::new("vy_ptv_mps".into(), vel(v_ptv, 1)),
        Column::new("vz_ptv_mps".into(), vel(v_ptv, 2)),
        Column::new("sigma_y_m".into(), f64s(&|k| rows[k].sigma_y)),
        Column::new("sigma_vy_mps".into(), vel_rows.sigma_vy.clone()),
    ])
    .map_err(|e| NodeError::new(format!("track table: {e}")))
}
