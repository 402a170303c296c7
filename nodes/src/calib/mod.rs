//! Camera calibration: `calibrate.stereo`, `calibrate.mono` and `calibration.import`
//! (docs/method.md §2.1, paper §2.3).

mod detect;
mod import;
pub(crate) mod model;
mod solve;
pub mod storage;

use std::sync::atomic::{AtomicU64, Ordering};

use opencv::core::Size;
use opencv::prelude::*;
use rayon::prelude::*;
use serde::Deserialize;
use serde_json::json;

use dragflow_engine::{
    Artifact, KindSpec, NodeContext, NodeError, NodeKind, ParamIssue, ParamSpec, ParamType, Params,
    PortSpec, Tolerance,
};

pub use detect::{Detector, find_corners};
pub use import::CalibrationImport;
pub use model::{
    BoardInfo, CALIBRATION, JSON_FILE, MonoCalibration, RejectedView, STEREO_CALIBRATION,
    StereoCalibration, ViewError, YAML_FILE,
};
pub use solve::SolveFlags;

/// `show`'s summary of a `StereoCalibration` artifact, from its JSON (none where that
/// cannot be read: `show` lists the files instead).
pub(crate) fn stereo_summary(
    store: &dragflow_cache::Store,
    a: &dragflow_engine::Artifact,
) -> Option<String> {
    let json = dragflow_engine::context::read_file(store, a, JSON_FILE).ok()?;
    serde_json::from_slice::<StereoCalibration>(&json)
        .ok()
        .map(|c| c.summary())
}

/// `show`'s summary of a `Calibration` artifact (one camera), from its JSON.
pub(crate) fn mono_summary(
    store: &dragflow_cache::Store,
    a: &dragflow_engine::Artifact,
) -> Option<String> {
    let json = dragflow_engine::context::read_file(store, a, JSON_FILE).ok()?;
    serde_json::from_slice::<MonoCalibration>(&json)
        .ok()
        .map(|c| c.summary())
}

use crate::image::{IMAGE_SET, decode_gray8, image_names, origin};

/// Parameters shared by both calibration kinds.
#[derive(Deserialize)]
struct BoardParams {
    board_cols: u32,
    board_rows: u32,
    square_mm: f64,
    detector: Detector,
    min_views: usize,
    max_view_rms_px: f64,
    #[serde(flatten)]
    flags: SolveFlags,
}

fn board_param_specs() -> Vec<ParamSpec> {
    vec![
        ParamSpec::required("board_cols", ParamType::Int, "inner corners per board row")
            .range(Some(2.0), Some(100.0)),
        ParamSpec::required(
            "board_rows",
            ParamType::Int,
            "inner corners per board column",
        )
        .range(Some(2.0), Some(100.0)),
        ParamSpec::required("square_mm", ParamType::Float, "side of one square")
            .unit("mm")
            .range(Some(0.01), Some(10000.0)),
        ParamSpec::optional(
            "detector",
            ParamType::Choice(vec!["classic".into(), "sb".into()]),
            json!("classic"),
            "findChessboardCorners + cornerSubPix, or findChessboardCornersSB",
        ),
        ParamSpec::optional(
            "min_views",
            ParamType::Int,
            json!(8),
            "fewest usable views (pairs) to accept",
        )
        .range(Some(3.0), None),
        ParamSpec::optional(
            "max_view_rms_px",
            ParamType::Float,
            json!(0.0),
            "drop views whose reprojection RMS (either camera) exceeds this, then calibrate once more; 0 keeps all",
        )
        .unit("px")
        .range(Some(0.0), None),
        ParamSpec::optional("fix_k3", ParamType::Bool, json!(false), "keep k3 = 0"),
        ParamSpec::optional(
            "zero_tangent",
            ParamType::Bool,
            json!(false),
            "keep p1 = p2 = 0",
        ),
        ParamSpec::optional(
            "fix_principal_point",
            ParamType::Bool,
            json!(false),
            "keep the principal point at the image centre",
        ),
        ParamSpec::optional(
            "fix_aspect_ratio",
            ParamType::Bool,
            json!(false),
            "keep fx = fy",
        ),
    ]
}

/// `board_cols == board_rows` makes the corner order ambiguous (a quarter turn maps the
/// board onto itself), so the two cameras could number the corners differently.
fn check_board(params: &Params) -> Vec<ParamIssue> {
    match (params.get("board_cols"), params.get("board_rows")) {
        (Some(c), Some(r)) if c == r => vec![ParamIssue {
            param: "board_rows".into(),
            message: format!("a square board ({c}×{r} inner corners) has no unique corner order"),
            hint: Some("use a board with different counts, e.g. 9×6".into()),
        }],
        _ => vec![],
    }
}

/// "; it holds: a.txt, b.csv" for a message about what an input lacks (empty if nothing).
fn held(a: &Artifact) -> String {
    let names: Vec<String> = a.tree.files.keys().take(5).map(|n| origin(a, n)).collect();
    if names.is_empty() {
        return String::new();
    }
    let more = if a.tree.files.len() > 5 { ", …" } else { "" };
    format!("; it holds: {}{more}", names.join(", "))
}

/// One image after detection: its size and corners, or why it cannot be used.
type Found = Result<(Size, Vec<[f32; 2]>), String>;

/// Reads, decodes and searches every image, in parallel. Reading failures (a file that
/// changed under the run) are node errors; undecodable images and missing boards are
/// reasons for rejection.
fn detect_all(
    ctx: &NodeContext<'_>,
    images: &[(&Artifact, String)],
    p: &BoardParams,
) -> Result<Vec<Found>, NodeError> {
    let done = AtomicU64::new(0);
    let total = images.len() as u64;
    images
        .par_iter()
        .map(|(artifact, name)| {
            let bytes = ctx.read_file(artifact, name)?;
            let found = decode_gray8(&bytes).and_then(|img| {
                let size = img.size().map_err(|e| e.message)?;
                find_corners(&img, p.board_cols, p.board_rows, p.detector).map(|c| (size, c))
            });
            ctx.progress(done.fetch_add(1, Ordering::Relaxed) + 1, total, "images");
            Ok(found)
        })
        .collect()
}

/// Marks images whose size differs from the first usable one; returns that size.
fn common_size(found: &mut [Found]) -> Option<Size> {
    let size = found
        .iter()
        .find_map(|f| f.as_ref().ok().map(|(s, _)| *s))?;
    for f in found.iter_mut() {
        if let Ok((s, _)) = f
            && *s != size
        {
            *f = Err(format!(
                "image is {}×{}, the others {}×{}",
                s.width, s.height, size.width, size.height
            ));
        }
    }
    Some(size)
}

/// Largest rotation between a pair's relative camera pose and the typical pair's, degrees.
const SYNC_MAX_ROTATION_DEG: f64 = 1.0;
/// Largest difference of a pair's camera offset from the typical pair's, in baselines.
const SYNC_MAX_OFFSET: f64 = 0.05;

/// Pairs whose two images do not show the board at the same instant (or where a camera
/// moved): every pair gives a relative pose of the cameras from the two single-camera
/// calibrations, `R_k = R_r,k · R_l,kᵀ`, `T_k = t_r,k − R_k t_l,k`, and a consistent pair
/// agrees with the typical one (the medoid) to a small fraction of a degree and of the
/// baseline. Such pairs ruin the joint calibration for every view (a single swapped pair
/// in twelve spreads 10–40 px errors over all of them), so they are found before it.
/// Returns (position in `left`, rotation difference °, offset difference in baselines).
fn out_of_sync(left: &solve::MonoSolution, right: &solve::MonoSolution) -> Vec<(usize, f64, f64)> {
    use nalgebra::{Rotation3, Vector3};
    let rel: Vec<(Rotation3<f64>, Vector3<f64>)> = left
        .poses
        .iter()
        .zip(&right.poses)
        .map(|((rl, tl), (rr, tr))| {
            let rl = Rotation3::from_scaled_axis(Vector3::from(*rl));
            let rr = Rotation3::from_scaled_axis(Vector3::from(*rr));
            let r = rr * rl.inverse();
            (r, Vector3::from(*tr) - r * Vector3::from(*tl))
        })
        .collect();
    let diff = |a: &(Rotation3<f64>, Vector3<f64>), b: &(Rotation3<f64>, Vector3<f64>)| {
        let angle = (a.0.inverse() * b.0).angle().to_degrees();
        let offset = (a.1 - b.1).norm() / a.1.norm().max(1e-12);
        (angle, offset)
    };
    let score = |i: usize| {
        let mut s: Vec<f64> = rel
            .iter()
            .map(|other| {
                let (a, o) = diff(&rel[i], other);
                a / SYNC_MAX_ROTATION_DEG + o / SYNC_MAX_OFFSET
            })
            .collect();
        s.sort_by(f64::total_cmp);
        s[s.len() / 2]
    };
    let Some(medoid) = (0..rel.len()).min_by(|&a, &b| score(a).total_cmp(&score(b))) else {
        return vec![];
    };
    rel.iter()
        .enumerate()
        .filter_map(|(k, r)| {
            let (angle, offset) = diff(&rel[medoid], r);
            (angle > SYNC_MAX_ROTATION_DEG || offset > SYNC_MAX_OFFSET)
                .then_some((k, angle, offset))
        })
        .collect()
}

/// The node error for too few usable views, listing every rejection.
fn too_few(
    usable: usize,
    total: usize,
    min: usize,
    rejected: &[RejectedView],
    paths: &[Vec<String>],
) -> NodeError {
    let mut details = String::new();
    for r in rejected {
        details.push_str(&format!("  {}: {}\n", paths[r.index].join(" + "), r.reason));
    }
    NodeError::new(format!(
        "only {usable} of {total} views are usable, fewer than min_views = {min}; rejected:\n{}",
        details.trim_end()
    ))
}

fn write_outputs(
    ctx: &NodeContext<'_>,
    json: &impl serde::Serialize,
    yaml: Result<String, String>,
) -> Result<(), NodeError> {
    let dir = ctx.out_dir("calibration")?;
    let json = serde_json::to_vec_pretty(json)
        .map_err(|e| NodeError::new(format!("calibration.json: {e}")))?;
    let write = |name: &str, bytes: &[u8]| {
        std::fs::write(dir.join(name), bytes)
            .map_err(|e| NodeError::new(format!("writing {name}: {e}")))
    };
    write(JSON_FILE, &json)?;
    write(YAML_FILE, yaml.map_err(NodeError::new)?.as_bytes())
}

/// A pair whose board was found in both images.
struct UsedPair {
    index: usize,
    files: Vec<String>,
    left: Vec<[f32; 2]>,
    right: Vec<[f32; 2]>,
}

/// The `calibrate.stereo` kind.
pub struct CalibrateStereo {
    spec: KindSpec,
}

#[derive(Deserialize)]
struct StereoParams {
    #[serde(flatten)]
    board: BoardParams,
    alpha: f64,
    refine_intrinsics: bool,
    same_focal_length: bool,
}

impl CalibrateStereo {
    /// The kind with its spec.
    pub fn new() -> CalibrateStereo {
        let mut params = board_param_specs();
        params.extend([
            ParamSpec::optional("alpha", ParamType::Float, json!(0.0), "rectification scaling: 0 keeps only valid pixels, 1 all source pixels, -1 OpenCV's default")
                .range(Some(-1.0), Some(1.0)),
            ParamSpec::optional("refine_intrinsics", ParamType::Bool, json!(true), "optimise the intrinsics jointly with the extrinsics (else keep the single-camera results)"),
            ParamSpec::optional("same_focal_length", ParamType::Bool, json!(false), "force equal focal lengths in both cameras"),
        ]);
        CalibrateStereo {
            spec: KindSpec {
                name: "calibrate.stereo".into(),
                // 2: images decoded by the png and image crates instead of OpenCV (JPEG pixels may differ)
                version: 2,
                summary: "Stereo calibration and rectification from checkerboard image pairs".into(),
                doc: "Pairs left and right images by sorted order. Corners are detected in parallel, each camera is \
                      calibrated with Zhang's method, pairs whose relative camera pose does not fit the \
                      others (out of sync) are dropped, then both cameras are calibrated jointly (stereoCalibrate) \
                      and rectified (stereoRectify). Views without a board in both images are listed as rejected \
                      with the reason. See docs/calibration.md."
                    .into(),
                inputs: vec![
                    PortSpec::new("left", IMAGE_SET, "checkerboard images of the left camera"),
                    PortSpec::new("right", IMAGE_SET, "checkerboard images of the right camera"),
                ],
                any_inputs: None,
                outputs: vec![PortSpec::new("calibration", STEREO_CALIBRATION, "calibration.json and calibration.yml")],
                params,
            },
        }
    }
}

impl Default for CalibrateStereo {
    fn default() -> Self {
        CalibrateStereo::new()
    }
}

/// How far a calibration may differ between machines: OpenCV's Levenberg–Marquardt
/// steps go through the machine's LAPACK and BLAS, whose kernels (and their order of
/// summation) differ between builds and CPUs. Between OpenCV's reference and ATLAS
/// kernels the results differ by ~1e-11 relative; 1e-6 relative leaves room for other
/// builds and is still far below what a calibration can resolve (its rms is ~0.03 px).
/// `atol` covers the fundamental matrix's ~1e-11 entries.
const SOLVER_TOLERANCE: Tolerance = Tolerance {
    rtol: 1e-6,
    atol: 1e-12,
};

impl NodeKind for CalibrateStereo {
    fn spec(&self) -> &KindSpec {
        &self.spec
    }

    fn tolerance(&self) -> Option<Tolerance> {
        Some(SOLVER_TOLERANCE)
    }

    fn check(&self, params: &Params, _wired: &[String]) -> Vec<ParamIssue> {
        let mut issues = crate::params::decode_issues::<StereoParams>(&self.spec, params);
        issues.extend(check_board(params));
        issues
    }

    fn run(&self, ctx: &mut NodeContext<'_>) -> Result<(), NodeError> {
        let p: StereoParams = ctx.params_as()?;
        let (left, right) = (ctx.input("left")?, ctx.input("right")?);
        let (ln, rn) = paired_names(left, right)?;
        let n = ln.len();
        let images: Vec<(&Artifact, String)> = ln
            .iter()
            .map(|name| (left, name.clone()))
            .chain(rn.iter().map(|name| (right, name.clone())))
            .collect();
        let started = std::time::Instant::now();
        let mut found = detect_all(ctx, &images, &p.board)?;
        let detect_s = started.elapsed().as_secs_f64();
        let size = common_size(&mut found);
        let (lf, rf) = found.split_at(n);
        let paths: Vec<Vec<String>> = (0..n)
            .map(|i| vec![origin(left, &ln[i]), origin(right, &rn[i])])
            .collect();
        let (used, rejected) = pair_views(&ln, &rn, lf, rf);
        for r in &rejected {
            tracing::warn!(
                "{}: view {} rejected: {}",
                ctx.instance,
                paths[r.index].join(" + "),
                r.reason
            );
        }
        let size = match size {
            Some(s) if used.len() >= p.board.min_views => s,
            _ => return Err(too_few(used.len(), n, p.board.min_views, &rejected, &paths)),
        };
        let solved = solve_pairs(&p, size, used, rejected, &paths)?;
        let rect = solve::rectify(
            &solved.st.k1,
            &solved.st.d1,
            &solved.st.k2,
            &solved.st.d2,
            size,
            &solved.st.r,
            &solved.st.t,
            p.alpha,
        )
        .map_err(NodeError::new)?;
        tracing::info!(
            "{}: corner detection {detect_s:.3} s for {} images on {} threads, calibration {:.3} s",
            ctx.instance,
            2 * n,
            rayon::current_num_threads(),
            started.elapsed().as_secs_f64() - detect_s
        );
        let cal = stereo_calibration(&p, size, solved, rect);
        write_outputs(ctx, &cal, storage::stereo_yaml(&cal))
    }
}

/// The image names of the two inputs, paired by sorted name: refused where a side holds
/// none, or the two hold different numbers.
fn paired_names(
    left: &Artifact,
    right: &Artifact,
) -> Result<(Vec<String>, Vec<String>), NodeError> {
    let (ln, rn) = (image_names(left), image_names(right));
    if ln.is_empty() || rn.is_empty() {
        let (side, a) = if ln.is_empty() {
            ("left", left)
        } else {
            ("right", right)
        };
        return Err(NodeError::new(format!(
            "the {side} input holds no images (.png, .jpg, .jpeg, .tif, .tiff, .bmp, .pgm){}",
            held(a)
        )));
    }
    if ln.len() != rn.len() {
        let (more, extra) = if ln.len() > rn.len() {
            ("left", &ln[rn.len()..])
        } else {
            ("right", &rn[ln.len()..])
        };
        let extra_art = if more == "left" { left } else { right };
        let shown: Vec<String> = extra.iter().take(5).map(|n| origin(extra_art, n)).collect();
        return Err(NodeError::new(format!(
            "left has {} images, right has {}: pairs are made by sorted name, so both need the same number \
                 (unpaired {more}: {}{})",
            ln.len(),
            rn.len(),
            shown.join(", "),
            if extra.len() > 5 { ", …" } else { "" }
        )));
    }
    Ok((ln, rn))
}

/// The pairs whose board was found in both images, and the others with the reasons.
fn pair_views(
    ln: &[String],
    rn: &[String],
    lf: &[Found],
    rf: &[Found],
) -> (Vec<UsedPair>, Vec<RejectedView>) {
    let n = ln.len();
    let (mut used, mut rejected) = (vec![], vec![]);
    for i in 0..n {
        let files = vec![ln[i].clone(), rn[i].clone()];
        match (&lf[i], &rf[i]) {
            (Ok((_, a)), Ok((_, b))) => used.push(UsedPair {
                index: i,
                files,
                left: a.clone(),
                right: b.clone(),
            }),
            (l, r) => {
                let mut why = vec![];
                if let Err(e) = l {
                    why.push(format!("left image: {e}"));
                }
                if let Err(e) = r {
                    why.push(format!("right image: {e}"));
                }
                rejected.push(RejectedView {
                    index: i,
                    files,
                    reason: why.join("; "),
                });
            }
        }
    }
    (used, rejected)
}

/// A stereo rig solved from the pairs it kept: both cameras, the stereo solution, and
/// the pairs used and rejected.
struct SolvedPairs {
    ml: solve::MonoSolution,
    mr: solve::MonoSolution,
    st: solve::StereoSolution,
    used: Vec<UsedPair>,
    rejected: Vec<RejectedView>,
}

/// Both cameras and the rig from the `used` pairs, solved again without the pairs out
/// of sync with the others and, with `max_view_rms_px`, without those reprojecting
/// worse; refused where fewer than `min_views` remain.
fn solve_pairs(
    p: &StereoParams,
    size: Size,
    mut used: Vec<UsedPair>,
    mut rejected: Vec<RejectedView>,
    paths: &[Vec<String>],
) -> Result<SolvedPairs, NodeError> {
    let n = paths.len();
    let object = solve::object_points(
        p.board.board_cols,
        p.board.board_rows,
        p.board.square_mm * 1e-3,
    );
    let solve_all = |used: &[UsedPair]| {
        let lc: Vec<Vec<[f32; 2]>> = used.iter().map(|u| u.left.clone()).collect();
        let rc: Vec<Vec<[f32; 2]>> = used.iter().map(|u| u.right.clone()).collect();
        let (ml, mr) = rayon::join(
            || solve::calibrate_mono(&lc, &object, size, p.board.flags),
            || solve::calibrate_mono(&rc, &object, size, p.board.flags),
        );
        let ml = ml.map_err(|e| NodeError::new(format!("left camera: {e}")))?;
        let mr = mr.map_err(|e| NodeError::new(format!("right camera: {e}")))?;
        let st = solve::calibrate_stereo(
            &lc,
            &rc,
            &object,
            size,
            (&ml, &mr),
            p.board.flags,
            p.refine_intrinsics,
            p.same_focal_length,
        )
        .map_err(NodeError::new)?;
        Ok::<_, NodeError>((ml, mr, st))
    };
    let (mut ml, mut mr, mut st) = solve_all(&used)?;
    let unsynced = out_of_sync(&ml, &mr);
    if !unsynced.is_empty() {
        for &(k, angle, offset) in unsynced.iter().rev() {
            let UsedPair { index, files, .. } = used.remove(k);
            rejected.push(RejectedView {
                    index,
                    files,
                    reason: format!(
                        "the pair does not fit the others (relative camera pose off by {angle:.2}° and {:.1} % \
                         of the baseline): images not taken at the same instant, or a camera moved",
                        offset * 100.0
                    ),
                });
        }
        rejected.sort_by_key(|r| r.index);
        if used.len() < p.board.min_views {
            return Err(too_few(used.len(), n, p.board.min_views, &rejected, paths));
        }
        (ml, mr, st) = solve_all(&used)?;
    }
    // One round of outlier removal by reprojection error (a board that moved during
    // the exposure, a bad detection), if asked for.
    let limit = p.board.max_view_rms_px;
    if limit > 0.0 {
        let bad: Vec<usize> = st
            .per_view
            .iter()
            .enumerate()
            .filter(|(_, e)| e[0].max(e[1]) > limit)
            .map(|(k, _)| k)
            .collect();
        if !bad.is_empty() {
            for &k in bad.iter().rev() {
                let UsedPair { index, files, .. } = used.remove(k);
                let e = st.per_view[k];
                rejected.push(RejectedView {
                        index,
                        files,
                        reason: format!(
                            "reprojection RMS {:.3} px (left) / {:.3} px (right) above max_view_rms_px = {limit}",
                            e[0], e[1]
                        ),
                    });
            }
            rejected.sort_by_key(|r| r.index);
            if used.len() < p.board.min_views {
                return Err(too_few(used.len(), n, p.board.min_views, &rejected, paths));
            }
            (ml, mr, st) = solve_all(&used)?;
        }
    }
    Ok(SolvedPairs {
        ml,
        mr,
        st,
        used,
        rejected,
    })
}

/// The calibration the kind writes, from the solved rig and its rectification.
fn stereo_calibration(
    p: &StereoParams,
    size: Size,
    solved: SolvedPairs,
    rect: solve::Rectification,
) -> StereoCalibration {
    let SolvedPairs {
        ml,
        mr,
        st,
        used,
        rejected,
    } = solved;
    StereoCalibration {
        image_width: size.width as u32,
        image_height: size.height as u32,
        k1: st.k1,
        d1: st.d1,
        k2: st.k2,
        d2: st.d2,
        r: st.r,
        t: st.t,
        e: st.e,
        f: st.f,
        r1: rect.r1,
        r2: rect.r2,
        p1: rect.p1,
        p2: rect.p2,
        q: rect.q,
        alpha: p.alpha,
        valid_roi: rect.roi,
        rms_left_px: Some(ml.rms),
        rms_right_px: Some(mr.rms),
        rms_stereo_px: Some(st.rms),
        std_intrinsics: [ml.std, mr.std],
        board: Some(BoardInfo {
            cols: p.board.board_cols,
            rows: p.board.board_rows,
            square_mm: p.board.square_mm,
        }),
        views: used
            .iter()
            .zip(&st.per_view)
            .map(|(u, e)| ViewError {
                index: u.index,
                files: u.files.clone(),
                rms_px: e.to_vec(),
            })
            .collect(),
        rejected,
    }
}

/// The `calibrate.mono` kind.
pub struct CalibrateMono {
    spec: KindSpec,
}

impl CalibrateMono {
    /// The kind with its spec.
    pub fn new() -> CalibrateMono {
        CalibrateMono {
            spec: KindSpec {
                name: "calibrate.mono".into(),
                // 2: images decoded by the png and image crates instead of OpenCV (JPEG pixels may differ)
                version: 2,
                summary: "Single-camera calibration (Zhang) from checkerboard images".into(),
                doc: "Corners are detected in parallel; images without a board are listed as rejected.".into(),
                inputs: vec![PortSpec::new("images", IMAGE_SET, "checkerboard images")],
                any_inputs: None,
                outputs: vec![PortSpec::new("calibration", CALIBRATION, "calibration.json and calibration.yml")],
                params: board_param_specs(),
            },
        }
    }
}

impl Default for CalibrateMono {
    fn default() -> Self {
        CalibrateMono::new()
    }
}

impl NodeKind for CalibrateMono {
    fn spec(&self) -> &KindSpec {
        &self.spec
    }

    fn tolerance(&self) -> Option<Tolerance> {
        Some(SOLVER_TOLERANCE)
    }

    fn check(&self, params: &Params, _wired: &[String]) -> Vec<ParamIssue> {
        let mut issues = crate::params::decode_issues::<BoardParams>(&self.spec, params);
        issues.extend(check_board(params));
        issues
    }

    fn run(&self, ctx: &mut NodeContext<'_>) -> Result<(), NodeError> {
        let p: BoardParams = ctx.params_as()?;
        let input = ctx.input("images")?;
        let names = image_names(input);
        if names.is_empty() {
            return Err(NodeError::new(format!(
                "the input holds no images (.png, .jpg, .jpeg, .tif, .tiff, .bmp, .pgm){}",
                held(input)
            )));
        }
        let images: Vec<(&Artifact, String)> = names.iter().map(|n| (input, n.clone())).collect();
        let mut found = detect_all(ctx, &images, &p)?;
        let size = common_size(&mut found);
        let paths: Vec<Vec<String>> = names.iter().map(|n| vec![origin(input, n)]).collect();
        let (mut used, mut rejected) = (vec![], vec![]);
        for (i, f) in found.into_iter().enumerate() {
            match f {
                Ok((_, c)) => used.push((i, c)),
                Err(reason) => rejected.push(RejectedView {
                    index: i,
                    files: vec![names[i].clone()],
                    reason,
                }),
            }
        }
        for r in &rejected {
            tracing::warn!(
                "{}: {} rejected: {}",
                ctx.instance,
                paths[r.index][0],
                r.reason
            );
        }
        let size = match size {
            Some(s) if used.len() >= p.min_views => s,
            _ => {
                return Err(too_few(
                    used.len(),
                    names.len(),
                    p.min_views,
                    &rejected,
                    &paths,
                ));
            }
        };
        let object = solve::object_points(p.board_cols, p.board_rows, p.square_mm * 1e-3);
        let mut corners: Vec<Vec<[f32; 2]>> = used.iter().map(|u| u.1.clone()).collect();
        let mut m =
            solve::calibrate_mono(&corners, &object, size, p.flags).map_err(NodeError::new)?;
        if p.max_view_rms_px > 0.0 && m.per_view.iter().any(|e| *e > p.max_view_rms_px) {
            for k in (0..used.len()).rev() {
                if m.per_view[k] > p.max_view_rms_px {
                    let (index, _) = used.remove(k);
                    rejected.push(RejectedView {
                        index,
                        files: vec![names[index].clone()],
                        reason: format!(
                            "reprojection RMS {:.3} px above max_view_rms_px = {}",
                            m.per_view[k], p.max_view_rms_px
                        ),
                    });
                }
            }
            rejected.sort_by_key(|r| r.index);
            if used.len() < p.min_views {
                return Err(too_few(
                    used.len(),
                    names.len(),
                    p.min_views,
                    &rejected,
                    &paths,
                ));
            }
            corners = used.iter().map(|u| u.1.clone()).collect();
            m = solve::calibrate_mono(&corners, &object, size, p.flags).map_err(NodeError::new)?;
        }
        let cal = MonoCalibration {
            image_width: size.width as u32,
            image_height: size.height as u32,
            k: m.k,
            d: m.d,
            rms_px: Some(m.rms),
            std_intrinsics: m.std,
            board: Some(BoardInfo {
                cols: p.board_cols,
                rows: p.board_rows,
                square_mm: p.square_mm,
            }),
            views: used
                .iter()
                .zip(&m.per_view)
                .map(|(u, e)| ViewError {
                    index: u.0,
                    files: vec![names[u.0].clone()],
                    rms_px: vec![*e],
                })
                .collect(),
            rejected,
        };
        write_outputs(ctx, &cal, storage::mono_yaml(&cal))
    }
}
