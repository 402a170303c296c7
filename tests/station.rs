//! The perturbed-station validation: the photogrammetry chain with its defaults
//! (synth.photogrammetry → sfm.colmap → pointcloud.clean → mesh.reconstruct → mesh.scale
//! → mesh.properties) across station settings the defaults were not chosen on: noisier
//! positions, more outliers and rim points, sparser and denser clouds, other background
//! greys, target colours, particle albedo, rod lengths. Every figure is recomputed here
//! from the exported tables against closed forms and the simulator's scene.json; the
//! measurement sees none of them. The Poisson factor 2.5 was chosen on the `defaults`
//! station's cube (seed 21) at 0.02–0.15 mm of noise; every other station has its own
//! seed. Where the rule asks for a cell finer than depth 8's (clean, dense clouds) the
//! resolution is depth 8, as before; the noisy stations are where the rule acts. Bounds: area 2 %, volume 1 % (issue of the honest
//! validation; the paper's own cube is 4.58 % off in area).

use crate::common;

use crate::common::Project;
use serde_json::Value;

/// One station: what differs from the defaults.
struct Station {
    name: &'static str,
    /// The particle node (`cube`, `grey_cube` with albedo 0.6, `ball`).
    shape: &'static str,
    /// Lines for synth.photogrammetry.
    photos: &'static str,
    /// Lines for mesh.reconstruct (empty: its defaults).
    recon: &'static str,
    /// Highest grey of the background and the rod's shadow.
    background_max: f64,
    seed: u64,
}

const STATIONS: &[Station] = &[
    Station {
        name: "defaults",
        shape: "cube",
        photos: "",
        recon: "",
        background_max: 28.0,
        seed: 21,
    },
    Station {
        name: "noise_015",
        shape: "cube",
        photos: "noise_mm = 0.15",
        recon: "",
        background_max: 28.0,
        seed: 31,
    },
    Station {
        name: "noise_010_outliers_10",
        shape: "cube",
        photos: "noise_mm = 0.10\noutlier_fraction = 0.1",
        recon: "",
        background_max: 28.0,
        seed: 32,
    },
    Station {
        name: "rim_20_grey_10_45",
        shape: "cube",
        photos: "dark_fraction = 0.2\nbackground_grey = [10, 45]",
        recon: "",
        background_max: 45.0,
        seed: 33,
    },
    Station {
        name: "bright_background",
        shape: "grey_cube",
        photos: "dark_fraction = 0.2\nbackground_grey = [20, 70]",
        recon: "",
        background_max: 70.0,
        seed: 34,
    },
    Station {
        name: "points_60k",
        shape: "cube",
        photos: "dense_points = 60000",
        recon: "",
        background_max: 28.0,
        seed: 35,
    },
    Station {
        name: "points_400k",
        shape: "cube",
        photos: "dense_points = 400000",
        recon: "",
        background_max: 28.0,
        seed: 36,
    },
    Station {
        name: "green_yellow_rod_60",
        shape: "cube",
        photos: "target_a_rgb = [40, 180, 60]\ntarget_b_rgb = [230, 200, 30]\nrod_length_mm = 60",
        recon: "",
        background_max: 28.0,
        seed: 37,
    },
    Station {
        name: "rod_10_noise_005",
        shape: "cube",
        photos: "rod_length_mm = 10\nshadow_mm = 5\nnoise_mm = 0.05",
        recon: "",
        background_max: 28.0,
        seed: 38,
    },
    Station {
        name: "sphere_noise_010",
        shape: "ball",
        photos: "noise_mm = 0.10",
        recon: "",
        background_max: 28.0,
        seed: 39,
    },
    Station {
        name: "all_at_once",
        shape: "cube",
        photos: "noise_mm = 0.15\noutlier_fraction = 0.1\ndark_fraction = 0.2\nbackground_grey = [10, 45]\n\
                 target_a_rgb = [200, 60, 200]\ntarget_b_rgb = [40, 200, 210]\ndense_points = 150000\nrod_length_mm = 45",
        recon: "",
        background_max: 45.0,
        seed: 40,
    },
    // The fixed depth the defaults used to have, on the noisiest station: the
    // counter-example that shows what the automatic resolution is for.
    Station {
        name: "noise_015_fixed_depth_8",
        shape: "cube",
        photos: "noise_mm = 0.15",
        recon: "depth = 8",
        background_max: 28.0,
        seed: 31,
    },
];

const SHAPES: &str = "[nodes.cube]\nkind = \"synth.shape\"\nshape = \"cube\"\nedge_mm = 20\nmass_g = 0.245\n\n\
[nodes.grey_cube]\nkind = \"synth.shape\"\nshape = \"cube\"\nedge_mm = 20\nmass_g = 0.245\nalbedo = 0.6\n\n\
[nodes.ball]\nkind = \"synth.shape\"\nshape = \"sphere\"\ndiameter_mm = 30\nmass_g = 0.3\n\n";

fn pipeline() -> String {
    let mut t = SHAPES.to_string();
    for s in STATIONS {
        let n = s.name;
        t += &format!(
            "[nodes.{n}_photos]\nkind = \"synth.photogrammetry\"\ninputs = {{ mesh = \"{}.mesh\" }}\nseed = {}\n{}\n\n\
             [nodes.{n}_sfm]\nkind = \"sfm.colmap\"\ninputs = {{ model = \"{n}_photos.model\" }}\n\n\
             [nodes.{n}_clean]\nkind = \"pointcloud.clean\"\ninputs = {{ cloud = \"{n}_sfm.cloud\" }}\n\n\
             [nodes.{n}_surface]\nkind = \"mesh.reconstruct\"\ninputs = {{ cloud = \"{n}_clean.cloud\" }}\n{}\n\n\
             [nodes.{n}_metric]\nkind = \"mesh.scale\"\ninputs = {{ mesh = \"{n}_surface.mesh\", reference = \"{n}_sfm.cloud\" }}\n\n\
             [nodes.{n}_geometry]\nkind = \"mesh.properties\"\ninputs = {{ mesh = \"{n}_metric.mesh\" }}\nmass_g = 1\n\n",
            s.shape, s.seed, s.photos, s.recon
        );
    }
    t
}

/// The Poisson cell at `depth` for the cleaned cloud of station `n`, recomputed from
/// its exported points (largest extent × 1.2 / 2^depth, the reconstruction's margin).
fn cell_of_depth(p: &Project, n: &str, depth: u32) -> f64 {
    let bytes =
        std::fs::read(p.path().join(format!("out/{n}/clean/points.ply"))).expect("points.ply");
    let header_end = bytes
        .windows(11)
        .position(|w| w == b"end_header\n")
        .expect("PLY header")
        + 11;
    let header = String::from_utf8_lossy(&bytes[..header_end]);
    let count: usize = header
        .lines()
        .find_map(|l| l.strip_prefix("element vertex "))
        .and_then(|c| c.trim().parse().ok())
        .expect("vertex count");
    // Every vertex starts with x, y, z as doubles; the stride from the properties.
    let stride: usize = header
        .lines()
        .filter_map(|l| l.strip_prefix("property "))
        .map(|l| match l.split_whitespace().next() {
            Some("double") => 8,
            Some("float") => 4,
            Some("uchar") => 1,
            other => panic!("unexpected PLY property type {other:?}"),
        })
        .sum();
    let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
    for v in 0..count {
        for k in 0..3 {
            let at = header_end + v * stride + 8 * k;
            let x = f64::from_le_bytes(bytes[at..at + 8].try_into().expect("8 bytes"));
            lo[k] = lo[k].min(x);
            hi[k] = hi[k].max(x);
        }
    }
    let largest = (0..3).map(|k| hi[k] - lo[k]).fold(0.0, f64::max);
    largest * 1.2 / (1u64 << depth) as f64
}

fn json_file(p: &Project, rel: &str) -> Value {
    serde_json::from_str(&p.read(rel)).unwrap_or_else(|e| panic!("{rel}: {e}"))
}

fn export(p: &Project, node: &str, dir: &str) -> String {
    let r = p.dragflow(&["show", "p.toml", node, "--out", dir]);
    assert_eq!(r.code, 0, "{node}: {}", r.stderr);
    dir.to_string()
}

fn num(v: &Value, what: &str) -> f64 {
    v.as_f64()
        .unwrap_or_else(|| panic!("{what} is not a number: {v}"))
}

/// Rec. 601 luma, as the cleanup computes it.
fn luma(rgb: [f64; 3]) -> f64 {
    0.299 * rgb[0] + 0.587 * rgb[1] + 0.114 * rgb[2]
}

#[test]
fn the_photogrammetry_defaults_hold_on_stations_they_were_not_chosen_for() {
    let p = Project::new();
    p.write("p.toml", &pipeline());
    p.run_ok("p.toml", &["-q"]);
    let mut failures = Vec::new();
    let mut figures = Vec::new();
    eprintln!(
        "station | area dev | volume dev | scale dev | dark threshold | depth, cell/√(σs), filter passes"
    );
    for s in STATIONS {
        let n = s.name;
        let geo = json_file(
            &p,
            &format!(
                "{}/geometry.json",
                export(&p, &format!("{n}_geometry"), &format!("out/{n}/geo"))
            ),
        );
        let mesh = json_file(
            &p,
            &format!(
                "{}/mesh.json",
                export(&p, &format!("{n}_surface"), &format!("out/{n}/surface"))
            ),
        );
        let metric = json_file(
            &p,
            &format!(
                "{}/mesh.json",
                export(&p, &format!("{n}_metric.mesh"), &format!("out/{n}/metric"))
            ),
        );
        let clean = json_file(
            &p,
            &format!(
                "{}/cloud.json",
                export(&p, &format!("{n}_clean"), &format!("out/{n}/clean"))
            ),
        );
        let truth = json_file(
            &p,
            &format!(
                "{}/scene.json",
                export(&p, &format!("{n}_photos.truth"), &format!("out/{n}/truth"))
            ),
        );

        // Area and volume against the closed forms.
        let (area, volume) = match s.shape {
            "ball" => (
                std::f64::consts::PI * 0.03f64.powi(2),
                std::f64::consts::PI / 6.0 * 0.03f64.powi(3),
            ),
            _ => (6.0 * 0.02f64.powi(2), 0.02f64.powi(3)),
        };
        let da = (num(&geo["area_m2"], "area") / area - 1.0) * 100.0;
        let dv = (num(&geo["volume_m3"], "volume") / volume - 1.0) * 100.0;

        // The scale against the simulator's similarity: metres per unit × units per metre = 1.
        let ds = (num(&metric["scale_m_per_unit"], "scale") * num(&truth["scale"], "truth scale")
            - 1.0)
            * 100.0;
        // The two found targets are the two true ones, each within 30 µm.
        let found = metric["detail"]["targets"]
            .as_array()
            .expect("targets recorded");
        let true_targets = truth["targets"].as_array().expect("true targets");
        assert_eq!(found.len(), 2, "{n}: {found:?}");
        let mut matched = Vec::new();
        for t in found {
            let dist = |u: &Value| {
                (0..3)
                    .map(|k| {
                        (num(&t["centre"][k], "centre") - num(&u["centre"][k], "true centre"))
                            .powi(2)
                    })
                    .sum::<f64>()
                    .sqrt()
            };
            let (best, off) = true_targets
                .iter()
                .enumerate()
                .map(|(k, u)| (k, dist(u)))
                .min_by(|a, b| a.1.total_cmp(&b.1))
                .expect("two true targets");
            assert!(
                off / num(&truth["scale"], "scale") < 30e-6,
                "{n}: a target {off} units from the truth's"
            );
            matched.push(best);
        }
        matched.sort();
        assert_eq!(
            matched,
            vec![0, 1],
            "{n}: both found targets are one true one"
        );
        assert!(
            found.iter().all(|t| t["picked_by"]
                .as_str()
                .is_some_and(|s| s.contains("colour clustering"))),
            "{n}: targets not found by clustering: {found:?}"
        );

        // The dark threshold from the histogram lies between the background's highest grey
        // and the particle's darkest luma (its albedo × 0.65 × 255).
        let dark = clean["steps"]
            .as_array()
            .expect("steps")
            .iter()
            .find(|st| st["step"] == "dark")
            .unwrap_or_else(|| panic!("{n}: no dark step"));
        assert_eq!(dark["detail"]["method"], "auto", "{n}: {dark}");
        let threshold = num(&dark["detail"]["threshold"], "dark threshold");
        let albedo = if s.shape == "grey_cube" { 0.6 } else { 0.85 };
        let particle_min = luma([255.0 * albedo * 0.65; 3]);
        assert!(
            threshold > s.background_max && threshold <= particle_min.floor(),
            "{n}: dark threshold {threshold} not between {} and {particle_min}",
            s.background_max
        );

        // The resolution follows the rule, recomputed from what mesh.json recorded.
        let d = &mesh["detail"];
        let cell = num(&d["cell"], "cell");
        let rule = if d["depth_rule"] == "auto" {
            let wanted = 2.5
                * (num(&d["noise_estimate"], "noise") * num(&d["point_spacing"], "spacing")).sqrt();
            assert!(
                (num(&d["wanted_cell"], "wanted") / wanted - 1.0).abs() < 1e-9,
                "{n}: {d}"
            );
            // The cell is the wanted one, or the finest that max_depth 8 allows when the
            // rule asks for finer (it never needed depth 5's coarsest here).
            let cell8 = cell_of_depth(&p, n, 8);
            if wanted >= cell8 {
                assert!(
                    (cell / wanted - 1.0).abs() < 1e-9,
                    "{n}: cell {cell}, the rule's {wanted}: {d}"
                );
            } else {
                assert!(
                    (cell / cell8 - 1.0).abs() < 1e-9,
                    "{n}: cell {cell}, depth 8's {cell8}: {d}"
                );
            }
            format!("depth {} (auto), {:.2}", d["depth"], cell / (wanted / 2.5))
        } else {
            format!("depth {} (given)", d["depth"])
        };
        // The filter passes follow the same rule: the variance of the splat (1/6 cell²)
        // and the passes (½ cell² each) times h² is what one pass gives at the rule's
        // cell, none below zero, at most 8; recomputed from the recorded estimates.
        assert_eq!(d["filter"], "auto", "{n}: {d}");
        let rule_cell =
            2.5 * (num(&d["noise_estimate"], "noise") * num(&d["point_spacing"], "spacing")).sqrt();
        let variance = (1.0 / 6.0 + 0.5) * (rule_cell / cell).powi(2) - 1.0 / 6.0;
        let passes_wanted = (variance.max(0.0) / 0.5).min(8.0);
        let passes = num(&d["filter_passes"], "filter passes");
        assert!(
            (passes - passes_wanted).abs() < 1e-9,
            "{n}: {passes} filter passes, the rule's {passes_wanted}"
        );
        eprintln!(
            "{n} | {da:+.2} % | {dv:+.3} % | {ds:+.4} % | {threshold} | {rule}, {passes:.2} passes"
        );
        figures.push(serde_json::json!({
            "station": n,
            "area_dev_pct": da,
            "volume_dev_pct": dv,
            "scale_dev_pct": ds,
            "dark_threshold": threshold,
            "depth": d["depth"],
            "depth_rule": d["depth_rule"],
            "cell_over_rule": if d["depth_rule"] == "auto" {
                serde_json::json!(cell / (rule_cell / 2.5))
            } else {
                Value::Null
            },
            "filter_passes": passes,
        }));

        // Bounds at most 1.5 times the worst station's figure (2026-12-24, mesh.reconstruct
        // v5): area 0.76 % (the noisy sphere), volume 0.040 %, scale 0.0097 %.
        assert!(ds.abs() < 0.0145, "{n}: scale {ds} % off");
        let within = da.abs() < 1.14 && dv.abs() < 0.06;
        if s.recon.is_empty() && !within {
            failures.push(format!("{n}: area {da:+.2} %, volume {dv:+.3} %"));
        }
        if !s.recon.is_empty() {
            // The counter-example: a fixed fine grid resolves the noise.
            assert!(
                da > 2.0,
                "{n}: the fixed depth was expected to inflate the area, got {da:+.2} %"
            );
        }
    }
    assert!(
        failures.is_empty(),
        "beyond area 1.14 % / volume 0.06 %: {failures:#?}"
    );
    common::figures::record("stations", &Value::Array(figures));
}
