//! `synth.checkerboard`: stereo pairs of a checkerboard in seeded poses inside the shared
//! field of view, rendered through the true (distorted) camera models, with optics blur
//! and sensor noise; plus the truth behind them (the rig and every inner corner's true
//! image position).

use nalgebra::{Rotation3, Vector2, Vector3};
use polars::prelude::{Column, DataFrame};
use rand_core::SeedableRng;
use rand_pcg::Pcg64Mcg;
use serde::Deserialize;
use serde_json::json;

use dragflow_engine::{KindSpec, NodeContext, NodeError, NodeKind, ParamSpec, ParamType, PortSpec};

use super::board::Board;
use super::random::{stable_seed, uniform};
use super::render::{PlanePose, RayGrid, render_board};
use super::sensor::{SensorParams, sensor_param_specs};
use crate::camera::{Camera, Rig, RigParams, rig_param_specs};
use crate::image::{IMAGE_SET, encode_gray_png};
use crate::table::{TABLE_FILE, write_table};

/// Artifact type of a true rig (`rig.json`).
pub const RIG: &str = "Rig";
/// File name of the rig in a `Rig` artifact.
pub const RIG_FILE: &str = "rig.json";
/// Attempts to place one board before giving up.
const POSE_ATTEMPTS: usize = 20_000;
/// Pixels the board keeps from the image border.
const BORDER_PX: f64 = 8.0;
/// Steepest allowed angle between the board normal and the line of sight, degrees.
const MAX_OBLIQUITY_DEG: f64 = 65.0;

/// The `synth.checkerboard` kind.
pub struct SynthCheckerboard {
    spec: KindSpec,
}

#[derive(Deserialize)]
struct Params {
    board_cols: u32,
    board_rows: u32,
    square_mm: f64,
    margin_mm: f64,
    views: u32,
    depth_min_m: f64,
    depth_max_m: f64,
    max_tilt_deg: f64,
    max_roll_deg: f64,
    seed: u64,
    #[serde(flatten)]
    sensor: SensorParams,
    #[serde(flatten)]
    rig: RigParams,
}

impl SynthCheckerboard {
    /// The kind with its spec.
    pub fn new() -> SynthCheckerboard {
        let mut params = vec![
            ParamSpec::optional(
                "board_cols",
                ParamType::Int,
                json!(9),
                "inner corners per board row",
            )
            .range(Some(2.0), Some(100.0)),
            ParamSpec::optional(
                "board_rows",
                ParamType::Int,
                json!(6),
                "inner corners per board column",
            )
            .range(Some(2.0), Some(100.0)),
            ParamSpec::optional(
                "square_mm",
                ParamType::Float,
                json!(60.0),
                "side of one square",
            )
            .unit("mm")
            .range(Some(0.1), Some(1000.0)),
            ParamSpec::optional(
                "margin_mm",
                ParamType::Float,
                json!(60.0),
                "white quiet zone around the squares",
            )
            .unit("mm")
            .range(Some(0.0), Some(1000.0)),
            ParamSpec::optional("views", ParamType::Int, json!(20), "stereo pairs to render")
                .range(Some(1.0), Some(10000.0)),
            ParamSpec::optional(
                "depth_min_m",
                ParamType::Float,
                json!(1.2),
                "nearest board centre along the shaft",
            )
            .unit("m")
            .range(Some(0.01), Some(100.0)),
            ParamSpec::optional(
                "depth_max_m",
                ParamType::Float,
                json!(2.4),
                "farthest board centre",
            )
            .unit("m")
            .range(Some(0.01), Some(100.0)),
            ParamSpec::optional(
                "max_tilt_deg",
                ParamType::Float,
                json!(40.0),
                "largest tilt of the board about its x and y axes",
            )
            .unit("°")
            .range(Some(0.0), Some(70.0)),
            ParamSpec::optional(
                "max_roll_deg",
                ParamType::Float,
                json!(15.0),
                "largest rotation of the board in its plane",
            )
            .unit("°")
            .range(Some(0.0), Some(45.0)),
            ParamSpec::optional("seed", ParamType::Int, json!(1), "seed of poses and noise")
                .range(Some(0.0), None),
        ];
        params.extend(sensor_param_specs());
        params.extend(rig_param_specs());
        SynthCheckerboard {
            spec: KindSpec {
                name: "synth.checkerboard".into(),
                // 2: PNGs written by the `png` crate instead of OpenCV (same pixels, other bytes).
                version: 2,
                summary: "Renders stereo pairs of a checkerboard through a simulated rig, with the truth".into(),
                doc: "Boards in seeded random poses, fully visible in both cameras, rendered anti-aliased \
                      through the distorted camera models, then blurred, with shot and read noise, 8-bit PNG. \
                      `corners` holds the true image position of every inner corner (row by row, as \
                      calibrate.stereo orders them), `rig` the true cameras and extrinsics."
                    .into(),
                inputs: vec![],
                any_inputs: None,
                outputs: vec![
                    PortSpec::new("left", IMAGE_SET, "images of the left camera, 0000.png, 0001.png, …"),
                    PortSpec::new("right", IMAGE_SET, "images of the right camera, same names"),
                    PortSpec::new("rig", RIG, "the true rig (rig.json)"),
                    PortSpec::new("corners", "Table", "true corner positions: view, camera, corner, u_px, v_px"),
                ],
                params,
            },
        }
    }
}

impl Default for SynthCheckerboard {
    fn default() -> Self {
        SynthCheckerboard::new()
    }
}

/// The board's pose in the left camera frame and in the right one.
struct ViewPose {
    left: PlanePose,
    right: PlanePose,
}

/// Whether the whole board is visible, not too oblique, in one camera.
fn visible(cam: &Camera, board: &Board, pose: &PlanePose) -> bool {
    let [x0, y0, x1, y1] = board.outline();
    // Corners and edge midpoints of the outline (distortion bends the edges).
    let mut ok = true;
    for (fx, fy) in [
        (0.0, 0.0),
        (0.5, 0.0),
        (1.0, 0.0),
        (1.0, 0.5),
        (1.0, 1.0),
        (0.5, 1.0),
        (0.0, 1.0),
        (0.0, 0.5),
    ] {
        let p = pose.rotation * Vector3::new(x0 + (x1 - x0) * fx, y0 + (y1 - y0) * fy, 0.0)
            + pose.origin;
        ok &= cam
            .project(&p)
            .is_some_and(|px| cam.contains(&px, BORDER_PX));
    }
    let [cx, cy] = board.centre();
    let centre = pose.rotation * Vector3::new(cx, cy, 0.0) + pose.origin;
    let normal = pose.rotation.column(2).into_owned();
    let cos = (normal.dot(&centre) / centre.norm()).abs();
    ok && cos >= MAX_OBLIQUITY_DEG.to_radians().cos()
}

/// Draws `views` board poses visible in both cameras.
fn sample_poses(p: &Params, rig: &Rig, board: &Board) -> Result<Vec<ViewPose>, NodeError> {
    let mut rng = Pcg64Mcg::seed_from_u64(p.seed);
    let tx = f64::from(rig.left.width) / 2.0 / rig.left.fx;
    let ty = f64::from(rig.left.height) / 2.0 / rig.left.fy;
    let right_centre = -(rig.r.transpose() * rig.t);
    let (tilt, roll) = (p.max_tilt_deg.to_radians(), p.max_roll_deg.to_radians());
    let [bcx, bcy] = board.centre();
    let mut poses = Vec::new();
    for view in 0..p.views {
        let mut placed = None;
        for _ in 0..POSE_ATTEMPTS {
            let z = uniform(&mut rng, p.depth_min_m, p.depth_max_m);
            // Between the two cameras' fields of view at this depth.
            let (lo, hi) = (right_centre.x - z * tx, z * tx);
            let (lo, hi) = if lo < hi { (lo, hi) } else { (hi, lo) };
            let centre = Vector3::new(
                uniform(&mut rng, lo, hi),
                uniform(&mut rng, -z * ty, z * ty),
                z,
            );
            let rotation =
                *(Rotation3::from_axis_angle(&Vector3::z_axis(), uniform(&mut rng, -roll, roll))
                    * Rotation3::from_axis_angle(
                        &Vector3::y_axis(),
                        uniform(&mut rng, -tilt, tilt),
                    )
                    * Rotation3::from_axis_angle(
                        &Vector3::x_axis(),
                        uniform(&mut rng, -tilt, tilt),
                    ))
                .matrix();
            let origin = centre - rotation * Vector3::new(bcx, bcy, 0.0);
            let left = PlanePose { rotation, origin };
            let right = PlanePose {
                rotation: rig.r * rotation,
                origin: rig.r * origin + rig.t,
            };
            if visible(&rig.left, board, &left) && visible(&rig.right, board, &right) {
                placed = Some(ViewPose { left, right });
                break;
            }
        }
        let Some(pose) = placed else {
            let [x0, y0, x1, y1] = board.outline();
            return Err(NodeError::new(format!(
                "cannot place view {view}: a {:.0}×{:.0} mm board between {} and {} m is never fully inside both \
                 images; use a smaller board, a larger depth range, or less tilt",
                (x1 - x0) * 1e3,
                (y1 - y0) * 1e3,
                p.depth_min_m,
                p.depth_max_m
            )));
        };
        poses.push(pose);
    }
    Ok(poses)
}

/// The true image positions of the inner corners.
fn project_corners(cam: &Camera, board: &Board, pose: &PlanePose) -> Vec<Vector2<f64>> {
    board
        .inner_corners()
        .iter()
        .filter_map(|[x, y]| {
            cam.project(&(pose.rotation * Vector3::new(*x, *y, 0.0) + pose.origin))
        })
        .collect()
}

/// A stable seed for the noise of one image.
fn image_seed(seed: u64, view: u32, camera: u32) -> u64 {
    stable_seed(&format!("synth.checkerboard/{seed}/{view}/{camera}"))
}

fn write(path: &std::path::Path, bytes: &[u8]) -> Result<(), NodeError> {
    std::fs::write(path, bytes)
        .map_err(|e| NodeError::new(format!("writing {}: {e}", path.display())))
}

impl NodeKind for SynthCheckerboard {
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
        let rig = p.rig.rig().map_err(NodeError::new)?;
        if p.depth_min_m > p.depth_max_m {
            return Err(NodeError::new(format!(
                "depth_min_m = {} is beyond depth_max_m = {}",
                p.depth_min_m, p.depth_max_m
            )));
        }
        let board = Board {
            cols: p.board_cols,
            rows: p.board_rows,
            square_m: p.square_mm * 1e-3,
            margin_m: p.margin_mm * 1e-3,
        };
        let poses = sample_poses(&p, &rig, &board)?;
        let grids = [RayGrid::new(&rig.left), RayGrid::new(&rig.right)];
        let cams = [&rig.left, &rig.right];
        let dirs = [ctx.out_dir("left")?, ctx.out_dir("right")?];
        let (mut views, mut cameras, mut corner_ids, mut us, mut vs) =
            (vec![], vec![], vec![], vec![], vec![]);
        for (view, pose) in poses.iter().enumerate() {
            let view = view as u32;
            for (c, plane) in [&pose.left, &pose.right].into_iter().enumerate() {
                let cam = cams[c];
                let (w, h) = (cam.width as usize, cam.height as usize);
                let radiance = render_board(&grids[c], &board, plane);
                let pixels = p
                    .sensor
                    .expose(radiance, w, h, image_seed(p.seed, view, c as u32));
                let png =
                    encode_gray_png(&pixels, cam.width, cam.height).map_err(NodeError::new)?;
                write(&dirs[c].join(format!("{view:04}.png")), &png)?;
                for (k, px) in project_corners(cam, &board, plane).iter().enumerate() {
                    views.push(i64::from(view));
                    cameras.push(if c == 0 { "left" } else { "right" });
                    corner_ids.push(k as i64);
                    us.push(px.x);
                    vs.push(px.y);
                }
            }
            ctx.progress(u64::from(view) + 1, poses.len() as u64, "views");
        }
        let mut table = DataFrame::new_infer_height(vec![
            Column::new("view".into(), views),
            Column::new("camera".into(), cameras),
            Column::new("corner".into(), corner_ids),
            Column::new("u_px".into(), us),
            Column::new("v_px".into(), vs),
        ])
        .map_err(|e| NodeError::new(format!("corner table: {e}")))?;
        write_table(&mut table, &ctx.out_dir("corners")?.join(TABLE_FILE))?;
        let rig_json =
            serde_json::to_vec_pretty(&rig).map_err(|e| NodeError::new(format!("rig: {e}")))?;
        write(&ctx.out_dir("rig")?.join(RIG_FILE), &rig_json)
    }
}
