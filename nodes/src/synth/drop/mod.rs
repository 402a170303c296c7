//! `synth.drop`: the drop-shaft simulator of docs/method.md §5. A particle mesh falls (or,
//! in the static mode, hangs at given depths like the paper's thread experiment, Table
//! 2) in front of the stereo rig; both cameras record it through their distorted
//! models with motion blur over the exposure, the lighting from the top of the shaft,
//! and the sensor model, as 8-bit PNG sequences. The truth table holds the state at
//! the middle of every exposure.

mod dynamics;
mod raster;

pub use dynamics::{Air, Body, State, Trajectory, fall};
pub use raster::{Look, PlacedCamera, Pose, render};

use std::f64::consts::PI;
use std::sync::atomic::{AtomicU64, Ordering};

use nalgebra::{Matrix3, Quaternion, UnitQuaternion, Vector3};
use polars::prelude::{Column, DataFrame};
use rand_core::SeedableRng;
use rand_pcg::Pcg64Mcg;
use rayon::prelude::*;
use serde::Deserialize;
use serde_json::json;

use dragflow_engine::{KindSpec, NodeContext, NodeError, NodeKind, ParamSpec, ParamType, PortSpec};

use super::random::{stable_seed, uniform};
use super::sensor::{SensorParams, sensor_param_specs};
use super::{RIG, RIG_FILE};
use crate::camera::{RigParams, rig_param_specs};
use crate::frames::{FRAMES_FILE, FrameStorage, FramesManifest, STEREO_FRAMES};
use crate::image::encode_gray_png;
use crate::mesh::{AeroModel, MESH, load_particle, silhouette_area};
use crate::table::{TABLE_FILE, write_table};

/// Cells per side of the raster that measures the true flow area.
const FLOW_AREA_GRID: usize = 400;

/// Default read noise of the drop-shaft cameras, DN.
const DROP_READ_NOISE_DN: f64 = 0.3;

/// The `synth.drop` kind.
pub struct SynthDrop {
    spec: KindSpec,
}

#[derive(Deserialize)]
struct Params {
    mode: String,
    duration_s: f64,
    fps: f64,
    exposure_ms: f64,
    motion_samples: usize,
    supersample: usize,
    steps_per_frame: usize,
    x_offset_m: f64,
    z_m: f64,
    start_depth_m: f64,
    tube_m: f64,
    depths_m: Vec<f64>,
    frames_per_depth: usize,
    spin_rps: f64,
    cd_body: Vec<f64>,
    cd_corner: Vec<f64>,
    cp_body: Vec<f64>,
    rot_damping: Vec<f64>,
    rho_air_kg_m3: f64,
    g_mps2: f64,
    buoyancy: bool,
    ambient: f64,
    seed: u64,
    #[serde(flatten)]
    sensor: SensorParams,
    #[serde(flatten)]
    rig: RigParams,
}

impl SynthDrop {
    /// The kind with its spec.
    pub fn new() -> SynthDrop {
        let floats = || ParamType::List(Box::new(ParamType::Float));
        let mut params = vec![
            ParamSpec::optional(
                "mode",
                ParamType::Choice(vec!["drop".into(), "static".into()]),
                json!("drop"),
                "drop: a falling particle; static: held at `depths_m` (the paper's thread experiment)",
            ),
            ParamSpec::optional("duration_s", ParamType::Float, json!(1.0), "drop: recorded time")
                .unit("s")
                .range(Some(0.0), Some(60.0)),
            ParamSpec::optional("fps", ParamType::Float, json!(500.0), "frame rate")
                .unit("1/s")
                .range(Some(1.0), Some(1e6)),
            ParamSpec::optional("exposure_ms", ParamType::Float, json!(1.0), "exposure time (motion blur)")
                .unit("ms")
                .range(Some(0.0), Some(1000.0)),
            ParamSpec::optional("motion_samples", ParamType::Int, json!(8), "poses averaged over one exposure")
                .range(Some(1.0), Some(256.0)),
            ParamSpec::optional("supersample", ParamType::Int, json!(4), "samples per pixel and axis")
                .range(Some(1.0), Some(16.0)),
            ParamSpec::optional("steps_per_frame", ParamType::Int, json!(20), "integration steps per frame")
                .range(Some(1.0), Some(10_000.0)),
            ParamSpec::optional(
                "x_offset_m",
                ParamType::Float,
                json!(0.0),
                "release point across the baseline, from the midpoint between the cameras",
            )
            .unit("m"),
            ParamSpec::optional("z_m", ParamType::Float, json!(0.0), "release point along z").unit("m"),
            ParamSpec::optional(
                "start_depth_m",
                ParamType::Float,
                json!(0.3),
                "drop: depth of the particle at the first frame (the tube's outlet)",
            )
            .unit("m")
            .range(Some(0.0), Some(100.0)),
            ParamSpec::optional(
                "tube_m",
                ParamType::Float,
                json!(3.0),
                "drop: length of the drop tube fallen from rest before the first frame (the tube guides \
                 the particle, so it leaves vertically)",
            )
            .unit("m")
            .range(Some(0.0), Some(1000.0)),
            ParamSpec::optional(
                "depths_m",
                floats(),
                json!([0.6, 0.9, 1.2, 1.5, 1.8, 2.1, 3.0, 4.0]),
                "static: the depths of the particle (paper Table 2)",
            )
            .unit("m"),
            ParamSpec::optional("frames_per_depth", ParamType::Int, json!(3), "static: frames recorded per depth")
                .range(Some(1.0), Some(10_000.0)),
            ParamSpec::optional("spin_rps", ParamType::Float, json!(2.0), "initial rotation about a random axis")
                .unit("1/s")
                .range(Some(0.0), Some(1000.0)),
            ParamSpec::optional("cd_body", floats(), json!([]), "aerodynamics: drag coefficients along the body axes (empty: the particle's)")
                .range(Some(0.0), Some(3.0)),
            ParamSpec::optional("cd_corner", floats(), json!([]), "aerodynamics: corner term (empty: the particle's)")
                .range(Some(0.0), Some(1.0)),
            ParamSpec::optional("cp_body", floats(), json!([]), "aerodynamics: centre-of-pressure offsets (empty: the particle's)")
                .range(Some(0.0), Some(3.0)),
            ParamSpec::optional("rot_damping", floats(), json!([]), "aerodynamics: rotational damping (empty: the particle's)")
                .range(Some(0.0), Some(1.0)),
            ParamSpec::optional("rho_air_kg_m3", ParamType::Float, json!(1.204), "air density (20 °C, 101.3 kPa)")
                .unit("kg/m³")
                .range(Some(0.0), Some(100.0)),
            ParamSpec::optional("g_mps2", ParamType::Float, json!(9.81), "gravity").unit("m/s²"),
            ParamSpec::optional(
                "buoyancy",
                ParamType::Bool,
                json!(true),
                "reduce the weight by the displaced air (the paper's balance neglects it)",
            ),
            ParamSpec::optional("ambient", ParamType::Float, json!(0.35), "share of light reaching every surface")
                .range(Some(0.0), Some(1.0)),
            ParamSpec::optional("seed", ParamType::Int, json!(1), "seed of orientation, spin and noise")
                .range(Some(0.0), None),
        ];
        // A high-speed CMOS reads out with ~10 e⁻ of noise, 0.3 DN at the default gain: the
        // black shaft then stays at 0 in 95 % of the pixels, and a frame is ~0.15 MB of PNG
        // rather than the ~0.6 MB of the checkerboard sensor's 1 DN (docs/method.md §5, storage).
        params.extend(sensor_param_specs().into_iter().map(|mut s| {
            if s.name == "read_noise_dn" {
                s.default = Some(json!(DROP_READ_NOISE_DN));
            }
            s
        }));
        params.extend(rig_param_specs());
        SynthDrop {
            spec: KindSpec {
                name: "synth.drop".into(),
                version: 1,
                summary: "Simulates a particle falling through the drop shaft, recorded by the stereo rig".into(),
                doc: "Rigid-body fall with quasi-steady drag and lift (the particle's aerodynamic model, \
                      overridable), tumbling, release near terminal velocity after `tube_m` of fall. Renders \
                      both cameras with distortion, motion blur, top lighting and sensor noise; writes PNG \
                      sequences (StereoFrames) and the truth per frame: frame, t_s (middle of the exposure), \
                      position, velocity, orientation (body → world quaternion), flow_area_m2 (silhouette \
                      along the velocity), cd, cl (on that area). `static` holds the particle at `depths_m`."
                    .into(),
                inputs: vec![PortSpec::new("particle", MESH, "the particle (synth.shape, mesh.import)")],
                any_inputs: None,
                outputs: vec![
                    PortSpec::new("frames", STEREO_FRAMES, "left/ and right/ PNG sequences, frames.json"),
                    PortSpec::new("truth", "Table", "the state at every frame"),
                    PortSpec::new("rig", RIG, "the true rig"),
                ],
                params,
            },
        }
    }
}

impl Default for SynthDrop {
    fn default() -> Self {
        SynthDrop::new()
    }
}

/// The aerodynamic model: the particle's, with the node's overrides.
fn aero_model(p: &Params, base: &AeroModel) -> Result<AeroModel, NodeError> {
    let three = |v: &[f64], name: &str, default: [f64; 3]| -> Result<[f64; 3], NodeError> {
        match v {
            [] => Ok(default),
            [a, b, c] => Ok([*a, *b, *c]),
            _ => Err(NodeError::new(format!(
                "`{name}` needs three values (or none), got {}",
                v.len()
            ))),
        }
    };
    let one = |v: &[f64], name: &str, default: f64| -> Result<f64, NodeError> {
        match v {
            [] => Ok(default),
            [a] => Ok(*a),
            _ => Err(NodeError::new(format!(
                "`{name}` takes one value (or none), got {}",
                v.len()
            ))),
        }
    };
    Ok(AeroModel {
        cd_body: three(&p.cd_body, "cd_body", base.cd_body)?,
        cd_corner: one(&p.cd_corner, "cd_corner", base.cd_corner)?,
        cp_body: three(&p.cp_body, "cp_body", base.cp_body)?,
        rot_damping: one(&p.rot_damping, "rot_damping", base.rot_damping)?,
    })
}

/// A uniformly random orientation (Shoemake).
fn random_rotation(rng: &mut Pcg64Mcg) -> UnitQuaternion<f64> {
    let (u1, u2, u3) = (
        uniform(rng, 0.0, 1.0),
        uniform(rng, 0.0, 2.0 * PI),
        uniform(rng, 0.0, 2.0 * PI),
    );
    let (a, b) = ((1.0 - u1).sqrt(), u1.sqrt());
    UnitQuaternion::from_quaternion(Quaternion::new(
        a * u2.sin(),
        a * u2.cos(),
        b * u3.sin(),
        b * u3.cos(),
    ))
}

/// A uniformly random unit vector.
fn random_axis(rng: &mut Pcg64Mcg) -> Vector3<f64> {
    let z = uniform(rng, -1.0, 1.0);
    let phi = uniform(rng, 0.0, 2.0 * PI);
    let r = (1.0 - z * z).sqrt();
    Vector3::new(r * phi.cos(), r * phi.sin(), z)
}

/// Where the particle is during frame `n` at time `t`.
trait Motion: Sync {
    fn state(&self, n: usize, t: f64) -> State;
}

impl Motion for Trajectory {
    fn state(&self, _n: usize, t: f64) -> State {
        self.at(t)
    }
}

/// The static mode: one fixed state per frame, whatever the exposure.
struct Hanging {
    states: Vec<State>,
}

impl Motion for Hanging {
    fn state(&self, n: usize, _t: f64) -> State {
        self.states[n.min(self.states.len().saturating_sub(1))]
    }
}

/// One row of the truth table.
struct TruthRow {
    t: f64,
    s: State,
    area: f64,
    cd: f64,
    cl: f64,
}

/// A stable seed for the noise of one image.
fn image_seed(seed: u64, frame: usize, camera: usize) -> u64 {
    stable_seed(&format!("synth.drop/{seed}/{frame}/{camera}"))
}

impl NodeKind for SynthDrop {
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
        let (mut mesh, particle) = load_particle(ctx, ctx.input("particle")?)?;
        let centroid = mesh.volume_integrals().centroid;
        mesh.translate(&-centroid);
        let aero = aero_model(&p, &particle.aero)?;
        let body = Body::new(&mesh, particle.mass_kg, aero).map_err(NodeError::new)?;
        let air = Air {
            rho: p.rho_air_kg_m3,
            g: p.g_mps2,
            buoyancy: p.buoyancy,
        };
        let mut rng = Pcg64Mcg::seed_from_u64(p.seed);
        let q0 = random_rotation(&mut rng);
        let w0 = random_axis(&mut rng) * (p.spin_rps * 2.0 * PI);
        let x = rig.baseline_m() / 2.0 + p.x_offset_m;
        let exposure = p.exposure_ms * 1e-3;
        let h = 1.0 / (p.fps * p.steps_per_frame as f64);
        let (motion, times): (Box<dyn Motion>, Vec<f64>) = if p.mode == "static" {
            if p.depths_m.is_empty() {
                return Err(NodeError::new(
                    "static mode needs at least one depth in `depths_m`",
                ));
            }
            let states: Vec<State> = p
                .depths_m
                .iter()
                .flat_map(|&d| {
                    std::iter::repeat_n(
                        State {
                            p: Vector3::new(x, d, p.z_m),
                            v: Vector3::zeros(),
                            q: q0,
                            w: Vector3::zeros(),
                        },
                        p.frames_per_depth,
                    )
                })
                .collect();
            let times = (0..states.len()).map(|n| n as f64 / p.fps).collect();
            (Box::new(Hanging { states }), times)
        } else {
            let top = State {
                p: Vector3::new(x, p.start_depth_m - p.tube_m, p.z_m),
                v: Vector3::zeros(),
                q: q0,
                w: w0,
            };
            let mut release = fall(&body, &air, top, p.tube_m, h);
            release.p = Vector3::new(x, p.start_depth_m, p.z_m);
            release.v = Vector3::new(0.0, release.v.y, 0.0);
            let n = (p.duration_s * p.fps).round() as usize;
            let times: Vec<f64> = (0..n).map(|k| exposure / 2.0 + k as f64 / p.fps).collect();
            let span = times.last().copied().unwrap_or(0.0) + exposure;
            (
                Box::new(Trajectory::integrate(&body, &air, release, span, h)),
                times,
            )
        };

        let look = Look {
            albedo: particle.albedo,
            ambient: p.ambient,
            supersample: p.supersample,
            margin_px: (3.5 * p.sensor.blur_px).ceil() as usize + 2,
        };
        let to_left: Matrix3<f64> = Matrix3::new(1.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 1.0, 0.0);
        let cams = [
            PlacedCamera {
                camera: &rig.left,
                rotation: to_left,
                translation: Vector3::zeros(),
            },
            PlacedCamera {
                camera: &rig.right,
                rotation: rig.r * to_left,
                translation: rig.t,
            },
        ];
        let dirs = [
            ctx.out_dir("frames")?.join("left"),
            ctx.out_dir("frames")?.join("right"),
        ];
        for d in &dirs {
            std::fs::create_dir_all(d)
                .map_err(|e| NodeError::new(format!("creating {}: {e}", d.display())))?;
        }
        let names: Vec<String> = (0..times.len()).map(|n| format!("{n:06}.png")).collect();
        let done = AtomicU64::new(0);
        let total = times.len() as u64;
        let ctx_ref: &NodeContext<'_> = ctx;
        let samples = p.motion_samples.max(1);
        let rows: Vec<TruthRow> = times
            .par_iter()
            .enumerate()
            .map(|(n, &t)| -> Result<TruthRow, NodeError> {
                let poses: Vec<Pose> = (0..samples)
                    .map(|k| {
                        let tk = t - exposure / 2.0 + (k as f64 + 0.5) * exposure / samples as f64;
                        let s = motion.state(n, tk);
                        Pose { q: s.q, p: s.p }
                    })
                    .collect();
                for (c, cam) in cams.iter().enumerate() {
                    let roi = render(&mesh, &look, cam, &poses);
                    let (w, hgt) = (cam.camera.width, cam.camera.height);
                    let pixels = p.sensor.expose_sparse(
                        roi.as_ref(),
                        w as usize,
                        hgt as usize,
                        image_seed(p.seed, n, c),
                    );
                    let png = encode_gray_png(&pixels, w, hgt).map_err(NodeError::new)?;
                    let path = dirs[c].join(&names[n]);
                    std::fs::write(&path, png)
                        .map_err(|e| NodeError::new(format!("writing {}: {e}", path.display())))?;
                }
                let s = motion.state(n, t);
                let flow = if s.v.norm() > 1e-12 {
                    s.v.normalize()
                } else {
                    Vector3::y()
                };
                let e = s.q.inverse_transform_vector(&flow);
                let (cd, cl, model_area, _) = body.coefficients(&e);
                let area = silhouette_area(&mesh, &e, FLOW_AREA_GRID);
                // The coefficients on the true silhouette give the model's force.
                let scale = if area > 0.0 {
                    model_area / area
                } else {
                    f64::NAN
                };
                let d = done.fetch_add(1, Ordering::Relaxed) + 1;
                ctx_ref.progress(d, total, "frame pairs");
                Ok(TruthRow {
                    t,
                    s,
                    area,
                    cd: cd * scale,
                    cl: cl * scale,
                })
            })
            .collect::<Result<_, _>>()?;
        write_truth(ctx, &rows)?;
        let manifest = FramesManifest {
            fps: p.fps,
            exposure_ms: Some(p.exposure_ms),
            width: rig.left.width,
            height: rig.left.height,
            count: names.len(),
            storage: FrameStorage::Images {
                left: names.clone(),
                right: names,
            },
            origin: None,
        };
        let json = serde_json::to_vec_pretty(&manifest)
            .map_err(|e| NodeError::new(format!("{FRAMES_FILE}: {e}")))?;
        let frames_dir = ctx.out_dir("frames")?;
        std::fs::write(frames_dir.join(FRAMES_FILE), json)
            .map_err(|e| NodeError::new(format!("writing {FRAMES_FILE}: {e}")))?;
        let rig_json =
            serde_json::to_vec_pretty(&rig).map_err(|e| NodeError::new(format!("rig: {e}")))?;
        std::fs::write(ctx.out_dir("rig")?.join(RIG_FILE), rig_json)
            .map_err(|e| NodeError::new(format!("writing {RIG_FILE}: {e}")))
    }
}

fn write_truth(ctx: &NodeContext<'_>, rows: &[TruthRow]) -> Result<(), NodeError> {
    let col = |name: &str, f: &dyn Fn(&TruthRow) -> f64| {
        Column::new(name.into(), rows.iter().map(f).collect::<Vec<f64>>())
    };
    let mut table = DataFrame::new_infer_height(vec![
        Column::new("frame".into(), (0..rows.len() as i64).collect::<Vec<i64>>()),
        col("t_s", &|r| r.t),
        col("x_m", &|r| r.s.p.x),
        col("y_m", &|r| r.s.p.y),
        col("z_m", &|r| r.s.p.z),
        col("vx_mps", &|r| r.s.v.x),
        col("vy_mps", &|r| r.s.v.y),
        col("vz_mps", &|r| r.s.v.z),
        col("qw", &|r| r.s.q.w),
        col("qx", &|r| r.s.q.i),
        col("qy", &|r| r.s.q.j),
        col("qz", &|r| r.s.q.k),
        col("flow_area_m2", &|r| r.area),
        col("cd", &|r| r.cd),
        col("cl", &|r| r.cl),
    ])
    .map_err(|e| NodeError::new(format!("truth table: {e}")))?;
    write_table(&mut table, &ctx.out_dir("truth")?.join(TABLE_FILE))
}
