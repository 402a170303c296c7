//! `match.orientation`: the particle's orientation in every valid frame of a track.

use nalgebra::{Matrix3, UnitQuaternion, Vector3};
use polars::prelude::{Column, DataFrame};
use rayon::prelude::*;
use serde::Deserialize;
use serde_json::json;

use dragflow_engine::{KindSpec, NodeContext, NodeError, NodeKind, ParamSpec, ParamType, PortSpec};

use super::observe::{Observed, WorldCamera};
use super::paper::paper_match;
use super::render_eval::EvalScratch;
use super::search::{Candidate, CoarseMasks, bank_candidates, refine};
use super::silhouettes::{self, Expected, SILHOUETTES, cut, track_frames};
use super::silhouettes_kind::{CutParams, cut_param_specs, frame_source, read_calibration};
use super::{ORIENTATIONS, load_bank, load_body};
use crate::calib::{STEREO_CALIBRATION, StereoCalibration};
use crate::camera::world_to_left;
use crate::frames::STEREO_FRAMES;
use crate::mesh::MESH;
use crate::render::{AreaBuffers, SilhouetteBody, VIEW_BANK, ViewBank};
use crate::table::{Columns, TABLE_FILE, frame_status_columns};
use crate::track::{TRACK, threshold_param_specs};

/// The `match.orientation` kind.
pub struct MatchOrientation {
    spec: KindSpec,
}

#[derive(Deserialize)]
struct Params {
    method: String,
    #[serde(flatten)]
    cut: CutParams,
    area_tolerance: f64,
    candidates: usize,
    starts: usize,
    min_step_deg: f64,
    prior: bool,
    ambiguity_margin: f64,
    blur_px: f64,
}

impl MatchOrientation {
    /// The kind with its spec.
    pub fn new() -> MatchOrientation {
        MatchOrientation {
            spec: KindSpec {
                name: "match.orientation".into(),
                // 4: colour and 16-bit frames reduced to grey like OpenCV did, videos through ffmpeg
                // 5: bank poses first ranked on a sixteenth of the silhouette, in coarse masks
                version: 5,
                summary: "The particle's orientation per frame, from its silhouettes against the mesh".into(),
                doc: "For every valid frame of `track`: the silhouette in each camera image near the tracked \
                      position (threshold as track.stereo), resampled onto the plane across the camera's ray \
                      (`supersample` samples per pixel, sub-pixel outline); or, connected to `silhouettes` instead of \
                      `frames`, the silhouettes match.silhouettes cut along the same track with the same mesh and \
                      calibration (its cut parameters then apply; set here, they must be the same), which \
                      orientations of one track share. method = refined (default): \
                      candidates from the view bank in both cameras (principal axes aligned, mirror images \
                      included, area within area_tolerance), then the rotation that maximises the sum of both \
                      cameras' IoU with the mesh rendered through a pinhole at the tracked position (pattern \
                      search down to min_step_deg); with `prior`, the neighbouring frames' rotations are \
                      refined too and the better kept. method = paper: §3 of the paper from the left camera \
                      (blurred crops of the bank views at the same particle-to-frame ratio, Hu distance × \
                      rectangle angle difference, same rectangle side). Output: frame, valid, reason, \
                      qw qx qy qz (body → world, the body frame being the mesh's about its centre of \
                      volume, as the simulator's truth), view, iou_left, iou_right, score, ambiguous, and \
                      centre_x/y/z_m: the centre of volume in that pose (both cameras' silhouettes rendered \
                      in the pose and moved onto the observed ones give a ray through the centre each; their \
                      closest point; centre_gap_m: the rays' distance there), which track.centre puts into \
                      the track."
                    .into(),
                inputs: vec![
                    PortSpec::new("track", TRACK, "the particle's track (track.stereo)").needs_columns(&[
                        "frame", "valid", "x_m", "y_m", "z_m", "vx_mps", "vy_mps", "vz_mps",
                    ]),
                    PortSpec::new("frames", STEREO_FRAMES, "the frames it was tracked in (or `silhouettes`)").optional(),
                    PortSpec::new(
                        "silhouettes",
                        SILHOUETTES,
                        "the silhouettes match.silhouettes cut along `track` (or `frames`)",
                    )
                    .optional(),
                    PortSpec::new("calibration", STEREO_CALIBRATION, "the stereo calibration"),
                    PortSpec::new("mesh", MESH, "the particle's mesh (metres)"),
                    PortSpec::new("views", VIEW_BANK, "its view bank (render.views)"),
                ],
                any_inputs: None,
                outputs: vec![PortSpec::new("orientations", ORIENTATIONS, "one row per frame")],
                params: [vec![
                    ParamSpec::optional(
                        "method",
                        ParamType::Choice(vec!["refined".into(), "paper".into()]),
                        json!("refined"),
                        "refined: bank candidates + IoU over both cameras; paper: Hu moments and rectangle check (left camera)",
                    ),
                ], threshold_param_specs(), cut_param_specs(), vec![
                    ParamSpec::optional(
                        "area_tolerance",
                        ParamType::Float,
                        json!(0.3),
                        "bank views whose area differs from the observed by more than this share are not candidates",
                    )
                    .range(Some(0.0), Some(10.0)),
                    ParamSpec::optional("candidates", ParamType::Int, json!(12), "bank poses kept per camera")
                        .range(Some(1.0), Some(1000.0)),
                    ParamSpec::optional("starts", ParamType::Int, json!(3), "best candidates refined per frame")
                        .range(Some(1.0), Some(100.0)),
                    ParamSpec::optional("min_step_deg", ParamType::Float, json!(0.25), "finest step of the refinement")
                        .unit("deg")
                        .range(Some(0.01), Some(10.0)),
                    ParamSpec::optional("prior", ParamType::Bool, json!(true), "also refine from the neighbouring frames' rotations"),
                    ParamSpec::optional(
                        "ambiguity_margin",
                        ParamType::Float,
                        json!(0.02),
                        "a frame is ambiguous when another rotation scores within this of the best but gives a flow area more than 3 % different",
                    )
                    .range(Some(0.0), Some(2.0)),
                    ParamSpec::optional("blur_px", ParamType::Float, json!(1.0), "paper: Gaussian σ of the blurred bank crops")
                        .unit("px")
                        .range(Some(0.0), Some(20.0)),
                ]].concat(),
            },
        }
    }
}

impl Default for MatchOrientation {
    fn default() -> Self {
        MatchOrientation::new()
    }
}

/// The two cameras placed in the world frame of the track.
pub fn world_cameras(cal: &StereoCalibration) -> [WorldCamera; 2] {
    let rig = cal.rig();
    let to_left = Matrix3::from_columns(&[
        world_to_left(&Vector3::x()),
        world_to_left(&Vector3::y()),
        world_to_left(&Vector3::z()),
    ]);
    [
        WorldCamera {
            camera: rig.left.clone(),
            rotation: to_left,
            translation: Vector3::zeros(),
        },
        WorldCamera {
            camera: rig.right.clone(),
            rotation: rig.r * to_left,
            translation: rig.t,
        },
    ]
}

/// One frame's result.
#[derive(Clone, Debug, Default)]
struct FrameResult {
    frame: i64,
    q: Option<UnitQuaternion<f64>>,
    view: i64,
    iou: [f64; 2],
    score: f64,
    ambiguous: bool,
    reason: String,
    /// The body's centre of volume found from the pose, and how far apart the two
    /// cameras' rays through it pass, m.
    centre: Option<(Vector3<f64>, f64)>,
}

/// What was seen in one frame.
struct Seen {
    frame: i64,
    row: usize,
    obs: Result<Vec<Observed>, String>,
}

/// A refinement from a neighbour's rotation: where it started and what it found.
#[derive(Clone, Copy)]
struct Refined {
    start: UnitQuaternion<f64>,
    result: Candidate,
}

/// Whether two rotations are the same to the bit (the same start of a refinement).
fn same_rotation(a: &UnitQuaternion<f64>, b: &UnitQuaternion<f64>) -> bool {
    a.coords
        .iter()
        .zip(b.coords.iter())
        .all(|(x, y)| x.to_bits() == y.to_bits())
}

fn angle_deg(a: &UnitQuaternion<f64>, b: &UnitQuaternion<f64>) -> f64 {
    a.angle_to(b).to_degrees()
}

/// The refined match of one frame from its own bank candidates and `extra` starts.
#[allow(clippy::too_many_arguments)] // one frame's whole context; a struct would only rename it
fn refined(
    body: &SilhouetteBody,
    bank: &ViewBank,
    coarse: Option<&CoarseMasks>,
    obs: &[&Observed],
    p: &Params,
    extra: &[UnitQuaternion<f64>],
    step0: f64,
    velocity: &Vector3<f64>,
    s: &mut EvalScratch,
) -> (Candidate, bool) {
    let mut starts: Vec<(UnitQuaternion<f64>, f64)> = Vec::new();
    for c in bank_candidates(bank, coarse, obs, p.area_tolerance, p.candidates) {
        // Skip starts within a step of one already taken.
        if starts.iter().all(|(q, _)| angle_deg(q, &c.q) > step0) {
            starts.push((c.q, step0));
        }
        if starts.len() >= p.starts {
            break;
        }
    }
    starts.extend(extra.iter().map(|q| (*q, 2.0)));
    let mut results: Vec<Candidate> = starts
        .iter()
        .map(|(q, step)| refine(body, obs, *q, *step, p.min_step_deg, s))
        .collect();
    results.sort_by(|a, b| b.score.total_cmp(&a.score));
    let best = results.first().copied().unwrap_or(Candidate {
        q: UnitQuaternion::identity(),
        score: 0.0,
        view: usize::MAX,
    });
    (
        best,
        ambiguous(
            body,
            &best,
            &results[1.min(results.len())..],
            p.ambiguity_margin,
            velocity,
        ),
    )
}

/// Whether another solution explains the silhouettes about as well (score within
/// `margin`) but gives a flow area along `velocity` that differs by more than 3 %:
/// symmetric equivalents of the best rotation (a cube's 24) give the same area and
/// are no ambiguity.
fn ambiguous(
    body: &SilhouetteBody,
    best: &Candidate,
    others: &[Candidate],
    margin: f64,
    velocity: &Vector3<f64>,
) -> bool {
    others
        .iter()
        .filter(|c| best.score - c.score <= margin)
        .any(|c| areas_differ(body, &best.q, &c.q, velocity))
}

/// Whether two orientations give flow areas along `velocity` more than 3 % apart.
fn areas_differ(
    body: &SilhouetteBody,
    a: &UnitQuaternion<f64>,
    b: &UnitQuaternion<f64>,
    velocity: &Vector3<f64>,
) -> bool {
    if !velocity.iter().all(|c| c.is_finite()) || velocity.norm() <= 0.0 {
        return false;
    }
    let v = velocity.normalize();
    let mut buf = AreaBuffers::default();
    let mut area = |q: &UnitQuaternion<f64>| {
        body.projected_area(&q.inverse_transform_vector(&v), 256, &mut buf)
    };
    let (x, y) = (area(a), area(b));
    (y / x - 1.0).abs() > 0.03
}

impl NodeKind for MatchOrientation {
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
        let paper = p.method == "paper";
        // The paper matches in the left camera only.
        let cameras = if paper { 1 } else { 2 };
        let (full, _) = load_body(ctx, ctx.input("mesh")?)?;
        // The search around the tracked position is sized by the particle (the
        // simplified copy keeps the full mesh's radius).
        let radius = full.radius;
        let bank = load_bank(ctx, ctx.input("views")?, &full)?;
        // The refinement renders the mesh a few hundred times a frame: draw it from the
        // bank's simplified copy, whose silhouette error render.views measured.
        let body = super::simplified_like_bank(&full, &bank).unwrap_or(full);
        let track = Columns::load(ctx, ctx.input("track")?, "track")?;
        let frames = track.i64("frame")?;
        let pos = track.vec3(["x_m", "y_m", "z_m"])?;
        let vel = track.vec3(["vx_mps", "vy_mps", "vz_mps"])?;
        let rows = track_frames(&frames, &track.valid()?, &pos);
        let (cal, calibration) = read_calibration(ctx)?;
        let cams = world_cameras(&cal);
        let observing = Observing {
            p: &p,
            cameras,
            cams: &cams,
            rows: &rows,
            radius,
            cal: &cal,
            calibration,
        };
        let seen = observing.observe(ctx)?;
        let matcher = Matcher::new(&body, &bank, &p, &vel, &seen);
        let results = matcher.each_frame(&seen);
        let mut results = matcher.refine_from_neighbours(&seen, results);
        matcher.finish(&seen, &mut results, &cams, &pos);
        write_orientations(ctx, &frames, &results, paper, bank.info.views)
    }
}

/// Where the silhouettes of a track's valid frames come from, and how they are cut.
struct Observing<'a> {
    p: &'a Params,
    /// Cameras matched: 1 (the paper's, left only) or 2.
    cameras: usize,
    cams: &'a [WorldCamera; 2],
    rows: &'a [super::silhouettes::Wanted],
    radius: f64,
    cal: &'a StereoCalibration,
    /// The calibration's hash, which match.silhouettes' cut must have used.
    calibration: [u8; 32],
}

impl Observing<'_> {
    /// The silhouettes of every valid frame: cut here from `frames`, or read from
    /// match.silhouettes' `silhouettes` (exactly one of them connected).
    fn observe(&self, ctx: &mut NodeContext<'_>) -> Result<Vec<Seen>, NodeError> {
        let Observing {
            p,
            cameras,
            cams,
            rows,
            radius,
            cal,
            calibration,
        } = *self;
        // Observe: the silhouettes of the valid frames, cut here or by match.silhouettes.
        let clock = std::time::Instant::now();
        let cut_frames = match (
            ctx.inputs_at("frames").is_empty(),
            ctx.inputs_at("silhouettes").is_empty(),
        ) {
            (false, true) => {
                let mut source = frame_source(ctx, cal)?;
                let total = source.count as u64 * 2;
                cut(
                    ctx,
                    &mut source,
                    cams,
                    rows,
                    radius,
                    &p.cut.observe_params(),
                    cameras,
                    total,
                )
            }
            (true, false) => {
                let expected = Expected {
                    wanted: rows,
                    cameras,
                    radius_m: radius,
                    calibration,
                    cut: &p.cut,
                    defaults: &CutParams::defaults()?,
                };
                silhouettes::load(ctx, ctx.input("silhouettes")?, &expected)?
            }
            (false, false) => {
                return Err(NodeError::new(
                    "both `frames` and `silhouettes` are connected: connect one (`silhouettes` were cut from frames already)",
                ));
            }
            (true, true) => {
                return Err(NodeError::new(
                    "connect `frames` (the silhouettes are cut here) or `silhouettes` (cut by match.silhouettes)",
                ));
            }
        };
        // Both give one entry per track frame, in the same order.
        let seen: Vec<Seen> = cut_frames
            .into_iter()
            .zip(rows)
            .filter(|(f, w)| f.frame == w.frame)
            .map(|(f, w)| Seen {
                frame: f.frame,
                row: w.row,
                obs: f.into_first(cameras),
            })
            .collect();
        tracing::debug!(
            "{} frames observed in {:.2} s",
            seen.len(),
            clock.elapsed().as_secs_f64()
        );
        Ok(seen)
    }
}

/// The matching of a track's observed frames against the mesh and its bank: pure, given
/// what `run` decoded.
struct Matcher<'a> {
    body: &'a SilhouetteBody,
    bank: &'a ViewBank,
    p: &'a Params,
    paper: bool,
    /// The track's velocities, by row.
    vel: &'a [Vector3<f64>],
    /// The first step of the refinement, degrees (half the bank's view spacing).
    step0: f64,
    /// The bank's masks at the coarseness of the observed samples (the refined method).
    coarse: Option<CoarseMasks>,
}

impl<'a> Matcher<'a> {
    fn new(
        body: &'a SilhouetteBody,
        bank: &'a ViewBank,
        p: &'a Params,
        vel: &'a [Vector3<f64>],
        seen: &[Seen],
    ) -> Matcher<'a> {
        let paper = p.method == "paper";
        let spacing = 193.0 / (bank.info.views as f64).sqrt();
        let step0 = (spacing / 2.0).max(1.0);
        // The first ranking of the bank's poses looks up points a sample apart: in
        // masks no finer than the finest observed sample (the nearest frame's).
        let finest = seen
            .iter()
            .filter_map(|f| f.obs.as_ref().ok())
            .flatten()
            .map(|o| o.coarse_spacing_m)
            .fold(f64::INFINITY, f64::min);
        let coarse = if paper {
            None
        } else {
            CoarseMasks::new(bank, finest)
        };
        if let Some(c) = &coarse {
            tracing::debug!(
                "bank poses first ranked in masks of {0} × {0} bank pixels",
                c.factor()
            );
        }
        Matcher {
            body,
            bank,
            p,
            paper,
            vel,
            step0,
            coarse,
        }
    }

    /// Pass 1: every frame on its own.
    fn each_frame(&self, seen: &[Seen]) -> Vec<FrameResult> {
        let Matcher {
            body,
            bank,
            p,
            paper,
            vel,
            step0,
            ..
        } = *self;
        let coarse = &self.coarse;
        let clock = std::time::Instant::now();
        // Pass 1: every frame on its own.
        let results: Vec<FrameResult> = seen
            .par_iter()
            .map_init(EvalScratch::default, |s, f| {
                let mut r = FrameResult {
                    frame: f.frame,
                    view: -1,
                    iou: [f64::NAN; 2],
                    score: f64::NAN,
                    ..Default::default()
                };
                let obs = match &f.obs {
                    Ok(o) => o,
                    Err(e) => {
                        r.reason = e.clone();
                        return r;
                    }
                };
                let refs: Vec<&Observed> = obs.iter().collect();
                if paper {
                    match paper_match(bank, &obs[0], p.blur_px) {
                        Some(m) => {
                            r.q = Some(m.q);
                            r.view = m.view as i64;
                            r.score = m.score;
                            r.iou[0] = super::render_eval::iou(body, &obs[0], &m.q, s);
                        }
                        None => r.reason = "no view with the same rectangle side".into(),
                    }
                    return r;
                }
                let (best, ambiguous) = refined(
                    body,
                    bank,
                    coarse.as_ref(),
                    &refs,
                    p,
                    &[],
                    step0,
                    &vel[f.row],
                    s,
                );
                r.q = Some(best.q);
                r.score = best.score;
                r.ambiguous = ambiguous;
                r
            })
            .collect();
        tracing::debug!(
            "pass 1 (bank candidates, refined) in {:.2} s",
            clock.elapsed().as_secs_f64()
        );
        results
    }

    /// Pass 2 (the refined method, with `prior`): each frame refined from its
    /// neighbours' rotations, twice, keeping what scores better.
    fn refine_from_neighbours(
        &self,
        seen: &[Seen],
        mut results: Vec<FrameResult>,
    ) -> Vec<FrameResult> {
        let Matcher {
            body,
            p,
            paper,
            vel,
            ..
        } = *self;
        let clock = std::time::Instant::now();
        // Pass 2: refine from the neighbours' rotations, keep what scores better.
        if !paper && p.prior {
            // The refinements made so far, per frame: (start, result). A neighbour the
            // first round left alone offers the second round the same start, and a
            // refinement depends on nothing else, so it is looked up, not redone.
            let mut made: Vec<Vec<Refined>> = vec![Vec::new(); results.len()];
            for _ in 0..2 {
                let prev = results.clone();
                let round: Vec<(FrameResult, Vec<Refined>)> = (0..prev.len())
                    .into_par_iter()
                    .map_init(EvalScratch::default, |s, k| {
                        let mut r = prev[k].clone();
                        let mut fresh = Vec::new();
                        let Some(q) = r.q else { return (r, fresh) };
                        let Ok(obs) = &seen[k].obs else {
                            return (r, fresh);
                        };
                        let refs: Vec<&Observed> = obs.iter().collect();
                        let near: Vec<UnitQuaternion<f64>> = [k.wrapping_sub(1), k + 1]
                            .into_iter()
                            .filter_map(|j| prev.get(j))
                            .filter(|n| (n.frame - r.frame).abs() == 1)
                            .filter_map(|n| n.q)
                            .filter(|nq| angle_deg(nq, &q) > 1.0)
                            .collect();
                        for nq in near {
                            let known = made[k].iter().find(|m| same_rotation(&m.start, &nq));
                            let c = match known {
                                Some(m) => m.result,
                                None => {
                                    let c = refine(body, &refs, nq, 2.0, p.min_step_deg, s);
                                    fresh.push(Refined {
                                        start: nq,
                                        result: c,
                                    });
                                    c
                                }
                            };
                            // A neighbour's pose that explains this frame nearly as
                            // well (better or worse) with another flow area makes it
                            // ambiguous; the same pose refined a little further does not.
                            let current = r.q.unwrap_or(q);
                            if (c.score - r.score).abs() <= p.ambiguity_margin
                                && areas_differ(body, &current, &c.q, &vel[seen[k].row])
                            {
                                r.ambiguous = true;
                            }
                            if c.score > r.score + 1e-9 {
                                r.q = Some(c.q);
                                r.score = c.score;
                            }
                        }
                        (r, fresh)
                    })
                    .collect();
                results = Vec::with_capacity(round.len());
                for ((r, fresh), m) in round.into_iter().zip(made.iter_mut()) {
                    results.push(r);
                    m.extend(fresh);
                }
            }
            tracing::debug!(
                "pass 2 ({} refinements from neighbours) in {:.2} s",
                made.iter().map(Vec::len).sum::<usize>(),
                clock.elapsed().as_secs_f64()
            );
        }
        results
    }

    /// Per-camera IoU, the centre of volume and the nearest view of each matched frame.
    fn finish(
        &self,
        seen: &[Seen],
        results: &mut [FrameResult],
        cams: &[WorldCamera; 2],
        pos: &[Vector3<f64>],
    ) {
        let Matcher {
            body, bank, paper, ..
        } = *self;
        // Per-camera IoU and the nearest view of the left camera's direction.
        let dirs: Vec<Vector3<f64>> = bank.views.iter().map(|d| d.direction).collect();
        results.par_iter_mut().zip(seen.par_iter()).for_each_init(
            EvalScratch::default,
            |s, (r, f)| {
                let (Some(q), Ok(obs)) = (r.q, &f.obs) else {
                    return;
                };
                for (c, o) in obs.iter().enumerate() {
                    r.iou[c] = super::render_eval::iou(body, o, &q, s);
                }
                if obs.len() == 2 {
                    r.centre = centre(body, obs, cams, &pos[f.row], &q, s);
                }
                if !paper {
                    let m = obs[0].world_to_ray * q.to_rotation_matrix().into_inner();
                    let look = m.row(2).transpose();
                    r.view = crate::render::sphere::nearest(&dirs, &-look).map_or(-1, |v| v as i64);
                }
            },
        );
    }
}

/// The body's centre of volume in pose `q`: per camera, the ray through the tracked
/// position `p` moved across the ray by the offset that puts the rendered silhouette
/// onto the observed one; the closest point of the two rays, and their distance there.
fn centre(
    body: &SilhouetteBody,
    obs: &[Observed],
    cams: &[WorldCamera; 2],
    p: &Vector3<f64>,
    q: &UnitQuaternion<f64>,
    s: &mut EvalScratch,
) -> Option<(Vector3<f64>, f64)> {
    let mut origins = [Vector3::zeros(); 2];
    let mut dirs = [Vector3::zeros(); 2];
    for c in 0..2 {
        let [dx, dy] = super::render_eval::centre_offset(body, &obs[c], q, s)?;
        let through = p + obs[c].world_to_ray.transpose() * Vector3::new(dx, dy, 0.0);
        origins[c] = -cams[c].rotation.transpose() * cams[c].translation;
        dirs[c] = (through - origins[c]).try_normalize(1e-12)?;
    }
    let x = super::render_eval::closest_point(origins, dirs)?;
    let gap = (0..2)
        .map(|c| (x - origins[c]).cross(&dirs[c]).norm())
        .sum::<f64>();
    Some((x, gap))
}

fn write_orientations(
    ctx: &NodeContext<'_>,
    frames: &[i64],
    results: &[FrameResult],
    paper: bool,
    views: usize,
) -> Result<(), NodeError> {
    let by_frame: std::collections::BTreeMap<i64, &FrameResult> =
        results.iter().map(|r| (r.frame, r)).collect();
    let rows: Vec<FrameResult> = frames
        .iter()
        .map(|f| {
            by_frame
                .get(f)
                .map(|r| (*r).clone())
                .unwrap_or(FrameResult {
                    frame: *f,
                    view: -1,
                    iou: [f64::NAN; 2],
                    score: f64::NAN,
                    reason: "not a valid frame of the track".into(),
                    ..Default::default()
                })
        })
        .collect();
    let q = |r: &FrameResult, k: usize| {
        r.q.map_or(f64::NAN, |q| {
            // One hemisphere: qw ≥ 0 (q and −q are the same rotation).
            let c = q.into_inner().coords;
            let s = if c[3] < 0.0 { -1.0 } else { 1.0 };
            s * [c[3], c[0], c[1], c[2]][k]
        })
    };
    let f = |name: &str, g: &dyn Fn(&FrameResult) -> f64| {
        Column::new(name.into(), rows.iter().map(g).collect::<Vec<f64>>())
    };
    let mut columns = Vec::from(frame_status_columns(
        rows.iter()
            .map(|r| (r.frame, r.q.is_some(), r.reason.clone())),
    ));
    columns.extend([
        f("qw", &|r| q(r, 0)),
        f("qx", &|r| q(r, 1)),
        f("qy", &|r| q(r, 2)),
        f("qz", &|r| q(r, 3)),
        Column::new(
            "view".into(),
            rows.iter().map(|r| r.view).collect::<Vec<i64>>(),
        ),
        f("iou_left", &|r| r.iou[0]),
        f("iou_right", &|r| r.iou[1]),
        f("score", &|r| r.score),
        Column::new(
            "ambiguous".into(),
            rows.iter().map(|r| r.ambiguous).collect::<Vec<bool>>(),
        ),
        Column::new(
            "method".into(),
            rows.iter()
                .map(|_| if paper { "paper" } else { "refined" }.to_string())
                .collect::<Vec<String>>(),
        ),
        Column::new(
            "bank_views".into(),
            rows.iter().map(|_| views as i64).collect::<Vec<i64>>(),
        ),
        f("centre_x_m", &|r| r.centre.map_or(f64::NAN, |c| c.0.x)),
        f("centre_y_m", &|r| r.centre.map_or(f64::NAN, |c| c.0.y)),
        f("centre_z_m", &|r| r.centre.map_or(f64::NAN, |c| c.0.z)),
        f("centre_gap_m", &|r| r.centre.map_or(f64::NAN, |c| c.1)),
    ]);
    let mut table = DataFrame::new_infer_height(columns)
        .map_err(|e| NodeError::new(format!("orientations table: {e}")))?;
    crate::types::write_typed_table(
        ORIENTATIONS,
        &mut table,
        &ctx.out_dir("orientations")?.join(TABLE_FILE),
    )
}
