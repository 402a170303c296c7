//! `synth.photogrammetry`: what COLMAP gives for a particle in the photogrammetry
//! station (paper §2.1, Figs. 1–3): a sparse model (about 180 registered images on an
//! orbit, 3-D points with tracks) in text and binary form and a dense `fused.ply`, in
//! SfM's arbitrary frame (a random similarity transform of the metric scene), with
//! everything real reconstructions carry besides the particle: noise, outliers,
//! near-black background at the rim, the mounting rod with its shadow, and a scale bar
//! whose two coloured targets are a known distance apart.

pub mod orbit;
pub mod scene;

use nalgebra::Vector3;
use rand_core::SeedableRng;
use rand_distr::{Distribution, StandardNormal};
use rand_pcg::Pcg64Mcg;
use serde::{Deserialize, Serialize};
use serde_json::json;

use dragflow_engine::{KindSpec, NodeContext, NodeError, NodeKind, ParamSpec, ParamType, PortSpec};

use crate::mesh::{MESH, load_particle};
use crate::sfm::fused_ply::{DenseCloud, write_ply};
use crate::sfm::io::{to_binary_files, to_text_files};
use crate::synth::random::{stable_seed, uniform};
use orbit::{Similarity, SparseInput, SparseSettings, StationCamera};
use scene::{Label, SceneSettings, TARGET_COLOURS};

/// File in the `truth` output.
pub const SCENE_FILE: &str = "scene.json";

/// The `synth.photogrammetry` kind.
pub struct SynthPhotogrammetry {
    spec: KindSpec,
}

#[derive(Deserialize)]
struct Params {
    images: usize,
    rings: usize,
    distance_mm: f64,
    width: u32,
    height: u32,
    focal_mm: f64,
    pixel_um: f64,
    k: f64,
    pixel_noise: f64,
    dense_points: usize,
    sparse_points: usize,
    track_max: usize,
    noise_mm: f64,
    normal_noise_deg: f64,
    rod_diameter_mm: f64,
    rod_length_mm: f64,
    shadow_mm: f64,
    dark_fraction: f64,
    outlier_fraction: f64,
    reference_mm: f64,
    target_mm: f64,
    model_scale: f64,
    background_grey: Vec<f64>,
    target_a_rgb: Vec<f64>,
    target_b_rgb: Vec<f64>,
    seed: u64,
}

/// What `scene.json` records: the truth behind the reconstruction.
#[derive(Serialize, Deserialize)]
pub struct SceneTruth {
    /// Model units per metre (the similarity's scale).
    pub scale: f64,
    /// The similarity's rotation, row-major.
    pub rotation: [[f64; 3]; 3],
    /// The similarity's translation (model units).
    pub translation: [f64; 3],
    /// Centre distance of the scale bar's targets, m.
    pub reference_length_m: f64,
    /// The targets' colours and centres in the model frame.
    pub targets: Vec<TargetTruth>,
    /// Dense points per label.
    pub dense_counts: std::collections::BTreeMap<String, usize>,
    /// Sparse 3-D points and registered images.
    pub sparse_points: usize,
    /// See `sparse_points`.
    pub images: usize,
}

/// A target of the scale bar.
#[derive(Serialize, Deserialize)]
pub struct TargetTruth {
    /// Its colour.
    pub rgb: [u8; 3],
    /// Its centre, model frame.
    pub centre: [f64; 3],
}

impl SynthPhotogrammetry {
    /// The kind with its spec.
    pub fn new() -> SynthPhotogrammetry {
        let f = |name: &str, default: f64, doc: &str| {
            ParamSpec::optional(name, ParamType::Float, json!(default), doc)
        };
        let i = |name: &str, default: i64, doc: &str| {
            ParamSpec::optional(name, ParamType::Int, json!(default), doc)
        };
        let floats = ParamType::List(Box::new(ParamType::Float));
        SynthPhotogrammetry {
            spec: KindSpec {
                name: "synth.photogrammetry".into(),
                version: 2, // 2: background grey and target colours are settings; the shadow shares the background's range
                summary: "A COLMAP reconstruction of a particle as the photogrammetry station gives it".into(),
                doc: "Output `model`: sparse/{cameras,images,points3D}.bin, the same as text in \
                      sparse_text/, and dense/fused.ply (x y z nx ny nz red green blue), all in SfM's frame: \
                      the metric scene scaled by model_scale (0: random, 10 … 1000 units per metre), rotated \
                      and shifted at random. Scene: the particle (textured grey from its albedo), a rod of \
                      rod_diameter_mm × rod_length_mm from its lowest point downwards whose first shadow_mm \
                      are near-black, a near-black halo at the rim (dark_fraction; both of grey levels background_grey), outliers \
                      (outlier_fraction, half scattered, half near the particle), and a scale bar with two \
                      spherical targets (target_mm; colours target_a_rgb, target_b_rgb, red and blue by default, \
                      shaded to 80 … 100 %) reference_mm apart. Output `truth`: scene.json \
                      with the transform, the targets' centres in the model frame and the counts."
                    .into(),
                inputs: vec![PortSpec::new("mesh", MESH, "the particle (synth.shape or mesh.import)")],
                any_inputs: None,
                outputs: vec![
                    PortSpec::new("model", "FileSet", "sparse/*.bin, sparse_text/*.txt, dense/fused.ply"),
                    PortSpec::new("truth", "FileSet", "scene.json"),
                ],
                params: vec![
                    i("images", 180, "registered images on the orbit").range(Some(2.0), Some(5000.0)),
                    i("rings", 6, "rings of equal elevation (−60° … +75°)").range(Some(1.0), Some(100.0)),
                    f("distance_mm", 0.0, "camera distance (0: the particle fills half the image height)")
                        .unit("mm")
                        .range(Some(0.0), None),
                    i("width", 2448, "image width").unit("px").range(Some(16.0), Some(100_000.0)),
                    i("height", 2048, "image height").unit("px").range(Some(16.0), Some(100_000.0)),
                    f("focal_mm", 35.0, "lens focal length").unit("mm").range(Some(0.1), None),
                    f("pixel_um", 3.45, "pixel pitch").unit("µm").range(Some(0.1), None),
                    f("k", -0.02, "SIMPLE_RADIAL distortion coefficient").range(Some(-1.0), Some(1.0)),
                    f("pixel_noise", 0.3, "keypoint noise").unit("px").range(Some(0.0), Some(100.0)),
                    i("dense_points", 200_000, "dense samples on the particle").range(Some(10.0), Some(100_000_000.0)),
                    i("sparse_points", 5000, "scene points offered to the sparse model").range(Some(0.0), None),
                    i("track_max", 12, "longest track").range(Some(2.0), None),
                    f("noise_mm", 0.02, "position noise per axis").unit("mm").range(Some(0.0), None),
                    f("normal_noise_deg", 8.0, "noise of the dense normals").unit("°").range(Some(0.0), Some(90.0)),
                    f("rod_diameter_mm", 1.5, "mounting rod diameter").unit("mm").range(Some(0.0), None),
                    f("rod_length_mm", 30.0, "mounting rod length (0: no rod)").unit("mm").range(Some(0.0), None),
                    f("shadow_mm", 3.0, "near-black end of the rod at the particle").unit("mm").range(Some(0.0), None),
                    f("dark_fraction", 0.05, "near-black rim points per particle point").range(Some(0.0), Some(10.0)),
                    f("outlier_fraction", 0.02, "outliers per particle point").range(Some(0.0), Some(10.0)),
                    f("reference_mm", 50.0, "centre distance of the scale bar's targets").unit("mm").range(Some(0.0), None),
                    f("target_mm", 6.0, "target diameter").unit("mm").range(Some(0.0), None),
                    f("model_scale", 0.0, "model units per metre (0: random)").range(Some(0.0), None),
                    ParamSpec::optional("background_grey", floats.clone(), json!([0, 28]), "grey levels of the background at the rim and the rod's shadow (lowest, highest)"),
                    ParamSpec::optional("target_a_rgb", floats.clone(), json!(TARGET_COLOURS[0]), "colour of the scale bar's first target"),
                    ParamSpec::optional("target_b_rgb", floats, json!(TARGET_COLOURS[1]), "colour of the scale bar's second target"),
                    i("seed", 1, "seed").range(Some(0.0), None),
                ],
            },
        }
    }
}

impl Default for SynthPhotogrammetry {
    fn default() -> Self {
        SynthPhotogrammetry::new()
    }
}

fn gauss(rng: &mut Pcg64Mcg) -> f64 {
    StandardNormal.sample(rng)
}

/// A colour parameter: three channels 0 … 255.
fn colour(v: &[f64], name: &str) -> Result<[u8; 3], NodeError> {
    match v {
        [r, g, b] if [r, g, b].iter().all(|c| (0.0..=255.0).contains(*c)) => {
            Ok([*r, *g, *b].map(|c| c.round() as u8))
        }
        _ => Err(NodeError::new(format!(
            "{name} needs three channels 0 … 255 (red, green, blue), got {v:?}"
        ))),
    }
}

/// The background's grey range: lowest ≤ highest, both 0 … 255.
fn grey_range(v: &[f64]) -> Result<[f64; 2], NodeError> {
    match v {
        [lo, hi] if 0.0 <= *lo && lo <= hi && *hi <= 255.0 => Ok([*lo, *hi]),
        _ => Err(NodeError::new(format!(
            "background_grey needs two grey levels, lowest and highest, 0 … 255, got {v:?}"
        ))),
    }
}

fn label_name(l: Label) -> &'static str {
    match l {
        Label::Particle => "particle",
        Label::Rod => "rod",
        Label::Dark => "dark",
        Label::Reference => "reference",
        Label::Outlier => "outlier",
    }
}

impl NodeKind for SynthPhotogrammetry {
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
        let (mesh, particle) = load_particle(ctx, ctx.input("mesh")?)?;
        let mut rng =
            Pcg64Mcg::seed_from_u64(stable_seed(&format!("synth.photogrammetry/{}", p.seed)));
        let settings = SceneSettings {
            particle_points: p.dense_points,
            noise_m: p.noise_mm * 1e-3,
            rod_diameter_m: p.rod_diameter_mm * 1e-3,
            rod_length_m: p.rod_length_mm * 1e-3,
            shadow_m: p.shadow_mm * 1e-3,
            dark_fraction: p.dark_fraction,
            outlier_fraction: p.outlier_fraction,
            reference_m: p.reference_mm * 1e-3,
            target_diameter_m: p.target_mm * 1e-3,
            albedo: particle.albedo,
            background_grey: grey_range(&p.background_grey)?,
            target_colours: [
                colour(&p.target_a_rgb, "target_a_rgb")?,
                colour(&p.target_b_rgb, "target_b_rgb")?,
            ],
        };
        let scene = scene::build(&mesh, &settings, &mut rng);
        let sim = Similarity {
            s: if p.model_scale > 0.0 {
                p.model_scale
            } else {
                10f64.powf(uniform(&mut rng, 1.0, 3.0))
            },
            r: scene::random_rotation(&mut rng),
            t: Vector3::new(gauss(&mut rng), gauss(&mut rng), gauss(&mut rng)) * 2.0,
        };
        let cam = StationCamera {
            width: p.width,
            height: p.height,
            f_px: p.focal_mm / (p.pixel_um * 1e-3),
            k: p.k,
        };
        // Everything (particle, rod, scale bar) in view: the particle's radius or the
        // scale bar's reach, whichever is larger, fills half the image height.
        let reach = scene
            .points
            .iter()
            .filter(|s| s.label != Label::Outlier)
            .map(|s| s.p.norm())
            .fold(0.0, f64::max);
        let distance = if p.distance_mm > 0.0 {
            p.distance_mm * 1e-3
        } else {
            reach * cam.f_px / (0.5 * p.height.min(p.width) as f64) + reach
        };
        let poses = orbit::orbit(p.images, p.rings, distance);
        let names: Vec<String> = (0..poses.len())
            .map(|i| format!("img_{:04}.png", i + 1))
            .collect();
        // Sparse points: an even subset of the scene (every label).
        let stride = (scene.points.len() / p.sparse_points.max(1)).max(1);
        let sparse_in: Vec<SparseInput> = scene
            .points
            .iter()
            .step_by(stride)
            .take(p.sparse_points)
            .map(|s| SparseInput {
                p: s.p,
                n: s.n,
                rgb: s.rgb,
            })
            .collect();
        let sparse = SparseSettings {
            track_max: p.track_max,
            pixel_noise: p.pixel_noise,
            unmatched_per_image: 25,
        };
        let rec = orbit::sparse_model(&cam, &poses, &names, &sparse_in, &sim, &sparse, &mut rng);
        // Dense: every scene point, normals with COLMAP-like noise, in the model frame.
        let sigma = p.normal_noise_deg.to_radians();
        let mut dense = DenseCloud {
            positions: Vec::new(),
            normals: Some(Vec::new()),
            colors: Some(Vec::new()),
        };
        let mut counts = std::collections::BTreeMap::new();
        for s in &scene.points {
            let x = sim.apply(&s.p);
            let n = sim.r
                * (s.n + Vector3::new(gauss(&mut rng), gauss(&mut rng), gauss(&mut rng)) * sigma);
            let n = n.try_normalize(1e-12).unwrap_or(sim.r * s.n);
            dense.positions.push([x.x, x.y, x.z]);
            if let Some(v) = &mut dense.normals {
                v.push([n.x, n.y, n.z]);
            }
            if let Some(v) = &mut dense.colors {
                v.push(s.rgb);
            }
            *counts.entry(label_name(s.label).to_string()).or_insert(0) += 1;
        }
        let dir = ctx.out_dir("model")?;
        let write = |rel: &str, bytes: &[u8]| -> Result<(), NodeError> {
            let path = dir.join(rel);
            if let Some(parent) = path.parent() {
                std::fs::create_dir_all(parent)
                    .map_err(|e| NodeError::new(format!("creating {rel}: {e}")))?;
            }
            std::fs::write(&path, bytes).map_err(|e| NodeError::new(format!("writing {rel}: {e}")))
        };
        for (name, bytes) in to_binary_files(&rec) {
            write(&format!("sparse/{name}"), &bytes)?;
        }
        for (name, bytes) in to_text_files(&rec) {
            write(&format!("sparse_text/{name}"), &bytes)?;
        }
        let fused = write_ply(&dense).map_err(|e| NodeError::new(e.to_string()))?;
        write("dense/fused.ply", &fused)?;
        let truth = SceneTruth {
            scale: sim.s,
            rotation: [0, 1, 2].map(|r| [0, 1, 2].map(|c| sim.r[(r, c)])),
            translation: [sim.t.x, sim.t.y, sim.t.z],
            reference_length_m: settings.reference_m,
            targets: scene
                .targets
                .iter()
                .zip(settings.target_colours)
                .map(|(c, rgb)| {
                    let m = sim.apply(c);
                    TargetTruth {
                        rgb,
                        centre: [m.x, m.y, m.z],
                    }
                })
                .collect(),
            dense_counts: counts,
            sparse_points: rec.points.len(),
            images: rec.images.len(),
        };
        let json = serde_json::to_vec_pretty(&truth)
            .map_err(|e| NodeError::new(format!("{SCENE_FILE}: {e}")))?;
        let tdir = ctx.out_dir("truth")?;
        std::fs::write(tdir.join(SCENE_FILE), json)
            .map_err(|e| NodeError::new(format!("writing {SCENE_FILE}: {e}")))
    }
}
