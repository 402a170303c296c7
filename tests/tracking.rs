//! The drop-shaft simulator and stereo tracking against the simulator's truth, through
//! the binary on pipeline files: the validation targets (position, terminal velocity,
//! fitted against raw velocity) on a second rig with a second particle (the shipped
//! validation pipeline includes the study and runs in tests/study.rs), frames from disk
//! and from video, determinism, and bad input.

use crate::common;

use std::path::Path;

use crate::common::Project;
use crate::common::images::{read_gray, write_ffv1, write_gray};
use crate::common::validation::{
    POSITION_DEV_PCT, TrackingBounds, assert_targets, position_from_tables, validation,
};
use opencv::core::{Mat, Point, Scalar};
use opencv::imgproc;
use opencv::prelude::*;

/// The validation pipeline for another rig (`rig` lines go into every simulator node)
/// and another particle; the report takes the reference's mass from the simulated
/// particle and checks the stated mass, diameter and c_D against the truth.
fn second_pipeline(rig: &str) -> String {
    format!(
        "[nodes.boards]\nkind = \"synth.checkerboard\"\nboard_cols = 7\nboard_rows = 5\nsquare_mm = 40\n\
         depth_min_m = 1.0\ndepth_max_m = 2.0\nviews = 20\nseed = 21\n{rig}\n\n\
         [nodes.calib]\nkind = \"calibrate.stereo\"\ninputs = {{ left = \"boards.left\", right = \"boards.right\" }}\n\
         board_cols = 7\nboard_rows = 5\nsquare_mm = 40\n\n\
         [nodes.sphere]\nkind = \"synth.shape\"\nshape = \"sphere\"\ndiameter_mm = 20\nmass_g = 0.15\n\n\
         [nodes.hanging]\nkind = \"synth.drop\"\ninputs = {{ particle = \"sphere.mesh\" }}\nmode = \"static\"\n\
         depths_m = [0.6, 1.0, 1.5, 2.0, 3.0]\nframes_per_depth = 3\nx_offset_m = 0.03\nz_m = -0.05\nseed = 22\n{rig}\n\n\
         [nodes.falling]\nkind = \"synth.drop\"\ninputs = {{ particle = \"sphere.mesh\" }}\nduration_s = 0.8\nfps = 250\n\
         exposure_ms = 0.5\ntube_m = 12\nbuoyancy = false\nstart_depth_m = 0.2\nx_offset_m = -0.02\nz_m = 0.04\nseed = 23\n{rig}\n\n\
         [nodes.track_hanging]\nkind = \"track.stereo\"\ninputs = {{ frames = \"hanging.frames\", calibration = \"calib\" }}\n\
         max_depth_m = 5.0\n\n\
         [nodes.track_falling]\nkind = \"track.stereo\"\ninputs = {{ frames = \"falling.frames\", calibration = \"calib\" }}\n\
         window = 9\n\n\
         [nodes.report]\nkind = \"report.validation\"\ninputs = {{ static_track = \"track_hanging\", static_truth = \"hanging.truth\", \
         drop_track = \"track_falling\", drop_truth = \"falling.truth\", drop_particle = \"sphere.mesh\" }}\n\
         mass_g = 0.15\ndiameter_mm = 20\ncd = 0.47\n"
    )
}

#[test]
fn second_rig_and_particle_meet_the_same_targets() {
    let p = Project::new();
    let rig = "width = 1280\nheight = 1024\nfocal_mm = 8.0\npixel_pitch_um = 5.3\nbaseline_m = 0.35\n\
               principal_offset_px = [6.0, -4.0]\nright_focal_scale = 1.01\n\
               dist = [0.08, -0.02, 0.0, 0.0, 0.0]\nright_rotation_deg = [-0.5, 1.2, 0.4]";
    let v = validation(&p, &second_pipeline(rig));
    // √(2 · 0.15 g · g / (ρ · π (10 mm)² · 0.47)).
    let reference = (2.0 * 0.15e-3 * 9.81 / (1.204 * std::f64::consts::PI * 1e-4 * 0.47)).sqrt();
    let figures = assert_targets(
        "second rig (1280×1024, 8 mm, b 0.35 m, 250 fps), 20 mm 0.15 g sphere",
        &p,
        "p.toml",
        &v,
        0.15e-3,
        reference,
        // 1.5 times today's figures (2026-12-25, threshold_method = "auto"): position
        // 0.064 %, eq. 7's error 11.9 times the fit's. The terminal velocity, 0.0026 %
        // against both today (0.035 % with the paper's fixed threshold), keeps the fixed
        // threshold's bound: on the default rig the same change went the other way (0.013 →
        // 0.065 %), so a figure this small says little about the next change.
        &TrackingBounds {
            position_pct: 0.096,
            terminal_pct: 0.053,
            fit_gain: 7.9,
        },
    );
    common::figures::record("tracking_second_rig", &figures);
}

/// Scenes the tracking defaults were not chosen for: (name, `synth.shape` lines of the
/// sphere, `synth.drop` lines of the scene).
const PERTURBED: [(&str, &str, &str); 5] = [
    ("default scene", "", ""),
    ("dark particle (albedo 0.35)", "albedo = 0.35", ""),
    ("bright background (70 DN)", "", "black_level_dn = 70"),
    (
        "noisy sensor (read 6 DN, gain 0.12)",
        "",
        "read_noise_dn = 6\ngain_dn_per_e = 0.12",
    ),
    (
        "all three",
        "albedo = 0.35",
        "black_level_dn = 70\nread_noise_dn = 6\ngain_dn_per_e = 0.12",
    ),
];

/// The static sphere of Table 2 in each perturbed scene, tracked with the fixed default
/// threshold, Otsu's and `auto`, every figure recomputed from the exported tables.
/// `auto` must hold the position bound with every depth measured in every scene; the
/// others' figures are printed for docs/tracking.md (the fixed threshold cannot hold
/// where the background is brighter than 40 DN, Otsu's splits the noise of a noisy
/// sensor; the run keeps going past their failures).
#[test]
fn perturbed_scenes_hold_the_position_bound_with_the_auto_threshold() {
    let p = Project::new();
    let mut text = String::from(
        "[nodes.boards]\nkind = \"synth.checkerboard\"\nboard_cols = 9\nboard_rows = 6\nsquare_mm = 60\n\
         views = 20\nseed = 11\n\n[nodes.calib]\nkind = \"calibrate.stereo\"\n\
         inputs = { left = \"boards.left\", right = \"boards.right\" }\nboard_cols = 9\nboard_rows = 6\nsquare_mm = 60\n\n",
    );
    for (k, (_, shape, scene)) in PERTURBED.iter().enumerate() {
        text.push_str(&format!(
            "[nodes.sphere{k}]\nkind = \"synth.shape\"\nshape = \"sphere\"\n{shape}\n\n\
             [nodes.hanging{k}]\nkind = \"synth.drop\"\ninputs = {{ particle = \"sphere{k}.mesh\" }}\nmode = \"static\"\n\
             depths_m = [0.6, 1.2, 2.0, 3.0, 4.0]\nframes_per_depth = 3\nseed = {}\n{scene}\n\n",
            40 + k
        ));
        for method in ["fixed", "otsu", "auto"] {
            text.push_str(&format!(
                "[nodes.track{k}_{method}]\nkind = \"track.stereo\"\n\
                 inputs = {{ frames = \"hanging{k}.frames\", calibration = \"calib\" }}\n\
                 max_depth_m = 5.0\nthreshold_method = \"{method}\"\n\n"
            ));
        }
    }
    p.write("p.toml", &text);
    // The fixed threshold may fail outright in a bright scene: keep going past it.
    p.dragflow(&["run", "p.toml", "-q", "--keep-going"]);
    let mut failures = Vec::new();
    let mut figures = Vec::new();
    for (k, (name, _, _)) in PERTURBED.iter().enumerate() {
        for method in ["fixed", "otsu", "auto"] {
            let track = format!("track{k}_{method}");
            let truth = format!("hanging{k}.truth");
            if p.dragflow(&["show", "p.toml", &track, "--out", &format!("out/{track}")])
                .code
                != 0
            {
                eprintln!("perturbed | {name} | {method} | track failed");
                failures.push(format!("{name}, {method}: the track failed"));
                continue;
            }
            let (dev, depths, missing) = position_from_tables(&p, "p.toml", &track, &truth);
            eprintln!(
                "perturbed | {name} | {method} | position mean deviation {dev:.3} % | {} of {depths} depths",
                depths - missing
            );
            figures.push(serde_json::json!({
                "scene": name,
                "method": method,
                "position_mean_dev_pct": if dev.is_finite() { serde_json::json!(dev) } else { serde_json::Value::Null },
                "depths": depths,
                "depths_found": depths - missing,
            }));
            if missing > 0 || dev.is_nan() || dev >= POSITION_DEV_PCT {
                failures.push(format!(
                    "{name}, {method}: {dev:.3} %, {missing} depths missing"
                ));
            }
        }
    }
    common::figures::record(
        "tracking_perturbed",
        &serde_json::Value::Array(figures.clone()),
    );
    let dev_of = |scene: &str, method: &str| -> (f64, u64) {
        let f = figures
            .iter()
            .find(|f| f["scene"] == scene && f["method"] == method)
            .unwrap();
        (
            f["position_mean_dev_pct"].as_f64().unwrap_or(f64::NAN),
            f["depths"].as_u64().unwrap() - f["depths_found"].as_u64().unwrap(),
        )
    };
    // `auto` holds in every scene that changes one thing, within 1.5 times its worst
    // figure there today (0.078 %, 2026-12-24). All three at once (a dark particle on a
    // bright, noisy background) is beyond it at the nearest depth, where the sphere's
    // shaded half is 4σ above the background and its silhouette splits in two: the
    // depth is reported missing, the others must hold (docs/tracking.md).
    for (name, _, _) in &PERTURBED[..PERTURBED.len() - 1] {
        let (dev, missing) = dev_of(name, "auto");
        assert!(
            missing == 0 && dev < 0.117,
            "{name}, auto: {dev} %, {missing} depths missing"
        );
    }
    let k = PERTURBED.len() - 1;
    let (dev, depths, missing) = position_from_tables(
        &p,
        "p.toml",
        &format!("track{k}_auto"),
        &format!("hanging{k}.truth"),
    );
    // 0.172 % with one depth missing today.
    assert!(
        missing <= 1 && depths == 5 && dev < 0.26,
        "{dev} % with {missing} missing"
    );
    // The fixed default and Otsu's hold in the scene the default was chosen for (0.082 %
    // and 0.174 % today).
    let (fixed, missing_fixed) = dev_of("default scene", "fixed");
    let (otsu, missing_otsu) = dev_of("default scene", "otsu");
    assert!(
        missing_fixed == 0 && fixed < 0.123 && missing_otsu == 0 && otsu < 0.26,
        "default scene: fixed {fixed} %, otsu {otsu} %; {failures:?}"
    );
}

/// A short pipeline: calibration, a static sphere, its frames exported to disk.
const BASE: &str = "[nodes.boards]\nkind = \"synth.checkerboard\"\nviews = 12\nseed = 31\n\n\
    [nodes.calib]\nkind = \"calibrate.stereo\"\ninputs = { left = \"boards.left\", right = \"boards.right\" }\n\
    board_cols = 9\nboard_rows = 6\nsquare_mm = 60\nmin_views = 8\n\n\
    [nodes.sphere]\nkind = \"synth.shape\"\nshape = \"sphere\"\n\n\
    [nodes.hanging]\nkind = \"synth.drop\"\ninputs = { particle = \"sphere.mesh\" }\nmode = \"static\"\n\
    depths_m = [0.8, 1.6]\nframes_per_depth = 5\nseed = 32\n\n\
    [nodes.track]\nkind = \"track.stereo\"\ninputs = { frames = \"hanging.frames\", calibration = \"calib\" }\n";

fn export(p: &Project, node: &str, dir: &str) {
    let r = p.dragflow(&["show", "p.toml", node, "--out", dir]);
    assert_eq!(r.code, 0, "{}", r.stderr);
}

/// Runs `p.toml`, expects it to fail, and checks that stderr says each of `needles`.
fn run_fails(p: &Project, needles: &[&str]) {
    let r = p.dragflow(&["run", "p.toml", "-q"]);
    assert_ne!(r.code, 0, "the run should fail");
    for n in needles {
        assert!(r.stderr.contains(n), "stderr lacks `{n}`:\n{}", r.stderr);
    }
}

fn write_png(path: &Path, img: &Mat) {
    write_gray(path, img);
}

#[test]
fn frames_from_disk_with_bad_frames_are_marked_and_the_rest_measured() {
    let p = Project::new();
    p.write("p.toml", BASE);
    p.run_ok("p.toml", &["-q"]);
    export(&p, "hanging.frames", "rec");
    export(&p, "track", "out/reference");
    let dir = p.path().join("rec");
    let read = |rel: &str| read_gray(&dir.join(rel));
    // 0: the particle is missing on the left.
    let black = Mat::zeros(1080, 1920, opencv::core::CV_8U)
        .unwrap()
        .to_mat()
        .unwrap();
    write_png(&dir.join("left/000000.png"), &black);
    // 1: a second object on the right, beside the particle (a fragment; with `roi` the
    // tracker looks only near the particle, so that is where it must notice it).
    let reference = p.csv_rows("out/reference/table.csv");
    let (u, v): (f64, f64) = (
        reference[1]["u_right_px"].parse().unwrap(),
        reference[1]["v_right_px"].parse().unwrap(),
    );
    let mut two = read("right/000001.png");
    imgproc::circle(
        &mut two,
        Point::new(u as i32 + 45, v as i32),
        8,
        Scalar::all(200.0),
        -1,
        imgproc::LINE_8,
        0,
    )
    .unwrap();
    write_png(&dir.join("right/000001.png"), &two);
    // 2: the only object touches the border on the left.
    let mut edge = black.clone();
    imgproc::circle(
        &mut edge,
        Point::new(3, 540),
        15,
        Scalar::all(200.0),
        -1,
        imgproc::LINE_8,
        0,
    )
    .unwrap();
    write_png(&dir.join("left/000002.png"), &edge);
    // 3: a truncated file; 4: an empty one.
    let bytes = std::fs::read(dir.join("right/000003.png")).unwrap();
    std::fs::write(dir.join("right/000003.png"), &bytes[..bytes.len() / 3]).unwrap();
    std::fs::write(dir.join("left/000004.png"), b"").unwrap();

    let disk = format!(
        "{BASE}\n[nodes.track_otsu]\nkind = \"track.stereo\"\ninputs = {{ frames = \"hanging.frames\", calibration = \"calib\" }}\n\
         threshold_method = \"otsu\"\n\n\
         [nodes.track_intensity]\nkind = \"track.stereo\"\ninputs = {{ frames = \"hanging.frames\", calibration = \"calib\" }}\n\
         centroid = \"intensity\"\n\n[nodes.left]\nkind = \"files\"\nglob = [\"rec/left/*.png\"]\n\n[nodes.right]\nkind = \"files\"\nglob = [\"rec/right/*.png\"]\n\n\
         [nodes.track_disk]\nkind = \"track.stereo\"\ninputs = {{ left = \"left\", right = \"right\", calibration = \"calib\" }}\nfps = 500\n\n\
         [nodes.track_full]\nkind = \"track.stereo\"\ninputs = {{ left = \"left\", right = \"right\", calibration = \"calib\" }}\nroi = false\n"
    );
    p.write("p.toml", &disk);
    p.run_ok("p.toml", &["-q"]);
    export(&p, "track_disk", "out/disk");
    export(&p, "track_full", "out/full");
    // Otsu's threshold measures the same depths as the fixed one. Grey-weighted
    // centroids lean towards the lit side of the particle, which the two cameras see
    // from opposite sides: a small depth bias the binary centroid (the default) avoids.
    // Bounds: 1.5 times today's worst depth errors (0.227 % and 0.392 %, 2026-12-24).
    for (node, bound) in [("track_otsu", 0.0034), ("track_intensity", 0.0058)] {
        export(&p, node, &format!("out/{node}"));
        let mut worst = 0.0f64;
        for (k, r) in p
            .csv_rows(&format!("out/{node}/table.csv"))
            .iter()
            .enumerate()
        {
            let truth = if k < 5 { 0.8 } else { 1.6 };
            let y: f64 = r["y_m"].parse().unwrap();
            assert_eq!(r["valid"], "true", "{node} frame {k}: {}", r["reason"]);
            worst = worst.max((y - truth).abs() / truth);
        }
        eprintln!("{node}: worst depth error {:.3} %", worst * 100.0);
        assert!(worst < bound, "{node}: {worst}");
    }
    let rows = p.csv_rows("out/disk/table.csv");
    // Searching every pixel of every frame finds the same.
    assert_eq!(rows, p.csv_rows("out/full/table.csv"));
    assert_eq!(rows.len(), 10);
    let expect = [
        "no particle in the left image",
        "2 contours in the right image",
        "the particle touches the border of the left image",
        "corrupt or truncated",
        "the file is empty",
    ];
    for (k, why) in expect.iter().enumerate() {
        assert_eq!(rows[k]["valid"], "false", "frame {k}");
        assert!(
            rows[k]["reason"].contains(why),
            "frame {k}: {}",
            rows[k]["reason"]
        );
        eprintln!("frame {k}: {}", rows[k]["reason"]);
    }
    assert!(rows[3]["reason"].contains("000003.png") && rows[4]["reason"].contains("000004.png"));
    assert_eq!(rows[1]["contours_right"], "2");
    // The untouched frames give exactly the values of the StereoFrames track.
    for k in 5..10 {
        assert_eq!(rows[k]["valid"], "true", "frame {k}: {}", rows[k]["reason"]);
        for col in ["u_left_px", "v_right_px", "x_m", "y_m", "z_m"] {
            assert_eq!(rows[k][col], reference[k][col], "frame {k} {col}");
        }
        let y: f64 = rows[k]["y_m"].parse().unwrap();
        assert!((y - 1.6).abs() / 1.6 < 0.003, "frame {k}: y {y}");
    }

    // Left and right counts differ: a clear error naming the unpaired file.
    std::fs::remove_file(dir.join("right/000009.png")).unwrap();
    run_fails(&p, &["left has 10 images, right has 9", "000009.png"]);
}

#[test]
fn calibration_for_other_images_is_refused() {
    let p = Project::new();
    // The frames of a 1280×1024 rig tracked with the calibration of a 1920×1080 one.
    let text = BASE.replace(
        "mode = \"static\"\n",
        "mode = \"static\"\nwidth = 1280\nheight = 1024\nfocal_mm = 8.0\npixel_pitch_um = 5.3\nbaseline_m = 0.35\n",
    );
    p.write("p.toml", &text);
    run_fails(
        &p,
        &[
            "the frames are 1280×1024 px but the calibration is for 1920×1080 images",
            "(first frame: left/000000.png)",
        ],
    );
}

#[test]
fn video_frames_track_like_the_png_frames_and_runs_are_byte_identical() {
    let p = Project::new();
    let text = BASE.replace(
        "mode = \"static\"\ndepths_m = [0.8, 1.6]\nframes_per_depth = 5\n",
        "duration_s = 0.12\nstart_depth_m = 0.7\n",
    );
    p.write("p.toml", &text);
    p.run_ok("p.toml", &["-q"]);
    export(&p, "hanging.frames", "rec");
    export(&p, "track", "out/png");
    // The same frames as two lossless FFV1 videos, as camera software writes them.
    let write_video = |name: &str, side: &str, frames: usize| {
        write_ffv1(
            &p.path().join(format!("rec/{side}")),
            frames,
            500.0,
            &p.path().join(name),
        );
    };
    write_video("left.avi", "left", 60);
    write_video("right.avi", "right", 60);
    write_video("short.avi", "right", 59);
    let video = format!(
        "{text}\n[nodes.lv]\nkind = \"files\"\nglob = [\"left.avi\"]\n\n[nodes.rv]\nkind = \"files\"\nglob = [\"right.avi\"]\n\n\
         [nodes.video]\nkind = \"video\"\ninputs = {{ left = \"lv\", right = \"rv\" }}\nexposure_ms = 1.0\n\n\
         [nodes.track_video]\nkind = \"track.stereo\"\ninputs = {{ frames = \"video\", calibration = \"calib\" }}\n"
    );
    p.write("p.toml", &video);
    p.run_ok("p.toml", &["-q"]);
    export(&p, "track_video", "out/video");
    let (a, b) = (
        p.csv_rows("out/png/table.csv"),
        p.csv_rows("out/video/table.csv"),
    );
    assert_eq!(a.len(), 60);
    assert_eq!(a, b, "lossless video gives the same track");
    let valid = a.iter().filter(|r| r["valid"] == "true").count();
    assert!(valid > 20, "{valid} valid frames");
    // Videos that do not pair up are refused, naming both files.
    let short = video.replace("glob = [\"right.avi\"]", "glob = [\"short.avi\"]");
    p.write("p.toml", &short);
    run_fails(&p, &["left.avi has 60 frames", "short.avi has 59"]);
    // A file that is no video: ffmpeg's reason, naming the user's file, not a scratch copy.
    std::fs::write(p.path().join("garbage.avi"), b"not a video at all").unwrap();
    p.write(
        "p.toml",
        &video.replace("glob = [\"right.avi\"]", "glob = [\"garbage.avi\"]"),
    );
    let r = p.dragflow(&["run", "p.toml", "-q"]);
    assert_ne!(r.code, 0);
    let line = r
        .stderr
        .lines()
        .find(|l| l.contains("garbage.avi"))
        .unwrap_or_else(|| panic!("no message names garbage.avi:\n{}", r.stderr));
    assert!(
        line.contains("not a video ffmpeg can open (Invalid data found"),
        "{line}"
    );
    assert!(!line.contains(".dragflow"), "{line}");
    p.write("p.toml", &video);

    // A second project renders the same bytes.
    let q = Project::new();
    q.write("p.toml", &text);
    q.run_ok("p.toml", &["-q"]);
    for node in ["hanging.frames", "hanging.truth", "sphere"] {
        let hash = |pr: &Project| {
            let r = pr.dragflow(&["show", "p.toml", node]);
            r.stdout
                .lines()
                .find(|l| l.contains("hash "))
                .unwrap_or_default()
                .split("hash ")
                .nth(1)
                .unwrap_or_default()
                .to_string()
        };
        assert_eq!(hash(&p), hash(&q), "{node}");
        assert!(!hash(&p).is_empty());
    }
}

/// Reads a CSV with a header into columns of numbers.
fn numeric_columns(p: &Project, csv: &str) -> std::collections::BTreeMap<String, Vec<f64>> {
    let rows = p.csv_rows(csv);
    let mut cols: std::collections::BTreeMap<String, Vec<f64>> = Default::default();
    for r in &rows {
        for (k, v) in r {
            cols.entry(k.clone())
                .or_default()
                .push(v.parse().unwrap_or(f64::NAN));
        }
    }
    cols
}

#[test]
fn tumbling_cube_obeys_its_force_balance_and_is_tracked() {
    let p = Project::new();
    let text = BASE
        .replace("shape = \"sphere\"\n", "shape = \"cube\"\n")
        .replace(
            "mode = \"static\"\ndepths_m = [0.8, 1.6]\nframes_per_depth = 5\n",
            "duration_s = 0.4\nstart_depth_m = 0.4\nbuoyancy = false\nspin_rps = 3.0\n",
        );
    p.write("p.toml", &text);
    p.run_ok("p.toml", &["-q"]);
    export(&p, "hanging.truth", "out/truth");
    export(&p, "track", "out/track");
    let t = numeric_columns(&p, "out/truth/table.csv");
    let (m, rho, g, fps) = (0.245e-3, 1.204, 9.81, 500.0);
    let n = t["frame"].len();
    let (mut drag_err, mut lift_err, mut turned) = (Vec::new(), Vec::new(), 0.0f64);
    for k in 1..n - 1 {
        let v = |i: usize| nalgebra::Vector3::new(t["vx_mps"][i], t["vy_mps"][i], t["vz_mps"][i]);
        let a = (v(k + 1) - v(k - 1)) * (fps / 2.0);
        // Aerodynamic force = m a − m g (no buoyancy here).
        let f = a * m - nalgebra::Vector3::new(0.0, m * g, 0.0);
        let e = v(k).normalize();
        let q = 0.5 * rho * v(k).norm_squared() * t["flow_area_m2"][k];
        let drag = -f.dot(&e);
        let lift = (f + e * drag).norm();
        drag_err.push((drag - q * t["cd"][k]).abs() / (q * t["cd"][k]));
        lift_err.push((lift - q * t["cl"][k]).abs() / (q * t["cd"][k]));
        let cd = t["cd"][k];
        assert!(
            (0.78..=1.07).contains(&cd),
            "cube c_D {cd} outside Hoerner's 0.80–1.05"
        );
        let dot = t["qw"][k] * t["qw"][0]
            + t["qx"][k] * t["qx"][0]
            + t["qy"][k] * t["qy"][0]
            + t["qz"][k] * t["qz"][0];
        turned = turned.max(2.0 * dot.abs().min(1.0).acos().to_degrees());
    }
    drag_err.sort_by(f64::total_cmp);
    lift_err.sort_by(f64::total_cmp);
    let (dm, lm) = (drag_err[drag_err.len() / 2], lift_err[lift_err.len() / 2]);
    eprintln!(
        "cube: force balance median error drag {:.3} %, lift {:.3} % of drag; turned {turned:.0}°",
        dm * 100.0,
        lm * 100.0
    );
    assert!(
        dm < 0.01 && lm < 0.01,
        "the truth's c_D, c_L and area give the simulated force"
    );
    assert!(turned > 90.0, "the cube tumbles ({turned:.0}°)");
    // The tracked centre follows the true one within 0.5 % of the depth.
    let tr = numeric_columns(&p, "out/track/table.csv");
    let rows = p.csv_rows("out/track/table.csv");
    let mut worst = 0.0f64;
    let mut valid = 0;
    for k in 0..n {
        if rows[k]["valid"] != "true" {
            continue;
        }
        valid += 1;
        let d = ((tr["x_m"][k] - t["x_m"][k]).powi(2)
            + (tr["y_m"][k] - t["y_m"][k]).powi(2)
            + (tr["z_m"][k] - t["z_m"][k]).powi(2))
        .sqrt();
        worst = worst.max(d / t["y_m"][k]);
    }
    eprintln!(
        "cube: {valid} valid frames, worst position error {:.3} % of depth",
        worst * 100.0
    );
    // 179 valid frames and 0.292 % today (2026-12-24): the frames within 10 %, the error
    // within 1.5 times.
    assert!(valid >= 161 && worst < 0.0044, "{valid} frames, {worst}");
}

#[test]
fn rdf_fractions_fall_like_the_paper() {
    // Paper Figs. 14–16: vertical velocity plastics ≈ 4, cardboard ≈ 3, foils ≈ 1.5 m/s;
    // the largest c_D for 3D plastics, the smallest for foils; the largest c_L for foils.
    let p = Project::new();
    let shapes = ["plastic", "cardboard", "foil", "textile"];
    let mut text = String::new();
    for s in shapes {
        text.push_str(&format!(
            "[nodes.{s}]\nkind = \"synth.shape\"\nshape = \"{s}\"\nseed = 3\n\n\
             [nodes.drop_{s}]\nkind = \"synth.drop\"\ninputs = {{ particle = \"{s}.mesh\" }}\nduration_s = 1.0\n\
             fps = 50\nmotion_samples = 1\nseed = 4\n\n"
        ));
    }
    p.write("p.toml", &text);
    p.run_ok("p.toml", &["-q"]);
    let mut stats = std::collections::BTreeMap::new();
    for s in shapes {
        let r = p.dragflow(&[
            "show",
            "p.toml",
            &format!("drop_{s}.truth"),
            "--out",
            &format!("out/{s}"),
        ]);
        assert_eq!(r.code, 0, "{}", r.stderr);
        let t = numeric_columns(&p, &format!("out/{s}/table.csv"));
        let mean = |c: &str| t[c].iter().sum::<f64>() / t[c].len() as f64;
        let (vy, cd, cl) = (mean("vy_mps"), mean("cd"), mean("cl"));
        eprintln!("{s}: mean v_y {vy:.2} m/s, c_D {cd:.2}, c_L {cl:.2}");
        stats.insert(s, (vy, cd, cl));
    }
    let (plastic, cardboard, foil) = (stats["plastic"], stats["cardboard"], stats["foil"]);
    assert!((3.3..4.7).contains(&plastic.0), "plastics {plastic:?}");
    assert!((2.3..3.7).contains(&cardboard.0), "cardboard {cardboard:?}");
    assert!((1.1..1.9).contains(&foil.0), "foils {foil:?}");
    assert!(
        stats.values().all(|s| s.1 <= plastic.1 && s.1 >= foil.1),
        "{stats:?}"
    );
    assert!(stats.values().all(|s| s.2 <= foil.2), "{stats:?}");
}

/// The simulated frames of `rec/{side}/NNNNNN.png` (60 of them), written again as a lab's
/// cameras would leave them, `frame` giving the number a file is named by and `write`
/// the format.
fn write_sequence(
    p: &Project,
    side: &str,
    dest: &str,
    frame: impl Fn(usize) -> u64,
    write: impl Fn(&Path, &image::GrayImage),
) {
    let out = p.path().join(dest);
    std::fs::create_dir_all(&out).unwrap();
    for k in 0..60 {
        let img = image::open(p.path().join(format!("rec/{side}/{k:06}.png")))
            .unwrap()
            .to_luma8();
        write(&out.join(format!("shot_{}", frame(k))), &img);
    }
}

/// 8-bit grey as 16-bit samples of `bits` significant bits (v · (2^bits − 1) / 255,
/// rounded; read back as `bits` bits, that is v again).
fn widen(img: &image::GrayImage, bits: u32) -> image::ImageBuffer<image::Luma<u16>, Vec<u16>> {
    let max = f64::from((1u32 << bits) - 1);
    image::ImageBuffer::from_fn(img.width(), img.height(), |x, y| {
        let v = f64::from(img.get_pixel(x, y)[0]);
        image::Luma([(v * max / 255.0).round() as u16])
    })
}

#[test]
fn image_sequences_through_frames_track_like_the_simulated_frames() {
    let p = Project::new();
    let text = BASE.replace(
        "mode = \"static\"\ndepths_m = [0.8, 1.6]\nframes_per_depth = 5\n",
        "duration_s = 0.12\nstart_depth_m = 0.7\n",
    );
    p.write("p.toml", &text);
    p.run_ok("p.toml", &["-q"]);
    export(&p, "hanging.frames", "rec");
    export(&p, "track", "out/simulated");
    let png = |path: &Path, img: &image::GrayImage| img.save(path.with_extension("png")).unwrap();
    // 8-bit PNG, numbered from 95 without zero padding (so that name order is not frame
    // order: shot_100 sorts before shot_95), the right camera triggered 3 frames late,
    // and two left frames before the right camera started (left out as the offset's).
    write_sequence(&p, "left", "lab/png/left", |k| 95 + k as u64, png);
    write_sequence(&p, "right", "lab/png/right", |k| 98 + k as u64, png);
    let first = image::open(p.path().join("rec/left/000000.png"))
        .unwrap()
        .to_luma8();
    for n in [93, 94] {
        png(&p.path().join(format!("lab/png/left/shot_{n}")), &first);
    }
    // 16-bit TIFF of the full 16-bit range, and 12-bit samples in 16-bit PNG.
    let tiff16 = |path: &Path, img: &image::GrayImage| {
        widen(img, 16).save(path.with_extension("tif")).unwrap()
    };
    let png12 = |path: &Path, img: &image::GrayImage| {
        widen(img, 12).save(path.with_extension("png")).unwrap()
    };
    for side in ["left", "right"] {
        write_sequence(&p, side, &format!("lab/tif/{side}"), |k| k as u64, tiff16);
        write_sequence(
            &p,
            side,
            &format!("lab/p12/{side}"),
            |k| 1 + k as u64,
            png12,
        );
    }
    // One camera's PNGs with the other's BMPs (8 bits both): stored one way, packed.
    let bmp = |path: &Path, img: &image::GrayImage| img.save(path.with_extension("bmp")).unwrap();
    write_sequence(&p, "left", "lab/mixed/left", |k| k as u64, png);
    write_sequence(&p, "right", "lab/mixed/right", |k| k as u64, bmp);
    // The left camera's timestamps, on its own clock (starting at 12.5 s).
    let mut stamps = String::from("frame,time_s,exposure_ms\n");
    for k in 0..60u64 {
        stamps.push_str(&format!("{},{:.9},1.0\n", 95 + k, 12.5 + k as f64 / 500.0));
    }
    p.write("lab/png/left.csv", &stamps);

    let node = |name: &str, glob: &str, extra: &str| {
        format!(
            "[nodes.{name}_l]\nkind = \"files\"\nglob = [\"lab/{glob}/left/*\"]\n\n\
             [nodes.{name}_r]\nkind = \"files\"\nglob = [\"lab/{glob}/right/*\"]\n\n\
             [nodes.{name}]\nkind = \"frames\"\ninputs = {{ left = \"{name}_l\", right = \"{name}_r\"{} }}\n{extra}\n\
             [nodes.track_{name}]\nkind = \"track.stereo\"\ninputs = {{ frames = \"{name}\", calibration = \"calib\" }}\n\n",
            if extra.contains("fps = 0") {
                ", timestamps_left = \"stamps\""
            } else {
                ""
            }
        )
    };
    let lab = format!(
        "{text}\n[nodes.stamps]\nkind = \"files\"\npaths = [\"lab/png/left.csv\"]\n\n{}{}{}{}{}{}",
        node(
            "png",
            "png",
            "fps = 500\nexposure_ms = 1\nright_offset_frames = 3\n"
        ),
        node("stamped", "png", "fps = 0\nright_offset_frames = 3\n"),
        node("tif", "tif", "fps = 500\nexposure_ms = 1\n"),
        node(
            "tifnative",
            "tif",
            "fps = 500\nexposure_ms = 1\nstore = \"native\"\n"
        ),
        node(
            "p12",
            "p12",
            "fps = 500\nexposure_ms = 1\nsample_bits = 12\n"
        ),
        node("mixed", "mixed", "fps = 500\nexposure_ms = 1\n"),
    );
    p.write("p.toml", &lab);
    p.run_ok("p.toml", &["-q"]);
    let simulated = p.csv_rows("out/simulated/table.csv");
    assert_eq!(simulated.len(), 60);
    let valid = simulated.iter().filter(|r| r["valid"] == "true").count();
    assert!(valid > 20, "{valid} valid frames");
    // The same pixels, decoded once by `frames`: the same track to the last digit.
    for name in ["png", "tif", "tifnative", "p12", "mixed"] {
        export(&p, &format!("track_{name}"), &format!("out/{name}"));
        assert_eq!(
            p.csv_rows(&format!("out/{name}/table.csv")),
            simulated,
            "{name}: the track differs from the simulated frames'"
        );
    }
    // What frames.json records: the rate, the pairing, the depth and where each came from.
    export(&p, "png", "out/png_frames");
    export(&p, "stamped", "out/stamped_frames");
    export(&p, "p12", "out/p12_frames");
    export(&p, "tifnative", "out/tifnative_frames");
    export(&p, "mixed", "out/mixed_frames");
    let manifest = |dir: &str| -> serde_json::Value {
        serde_json::from_str(&p.read(&format!("out/{dir}/frames.json"))).unwrap()
    };
    let m = manifest("png_frames");
    // 8-bit grey PNGs are kept as they are; the 16-bit files are decoded once and packed.
    assert_eq!(
        (m["count"].as_u64(), m["format"].as_str()),
        (Some(60), Some("images"))
    );
    assert_eq!(
        m["left"][0].as_str().map(|n| n.ends_with(".png")),
        Some(true),
        "{m}"
    );
    assert_eq!(m["origin"]["first_frame"], 95);
    assert!(
        m["origin"]["left_files"][0]
            .as_str()
            .unwrap()
            .ends_with("shot_95.png"),
        "{m}"
    );
    assert!(
        m["origin"]["right_files"][0]
            .as_str()
            .unwrap()
            .ends_with("shot_98.png"),
        "{m}"
    );
    assert!(
        m["origin"]["left_files"][5]
            .as_str()
            .unwrap()
            .ends_with("shot_100.png"),
        "{m}"
    );
    assert_eq!(m["origin"]["fps_from"], "parameter");
    let s = manifest("stamped_frames");
    let fps = s["fps"].as_f64().unwrap();
    assert!((fps - 500.0).abs() < 1e-6, "{fps}");
    assert_eq!(s["exposure_ms"].as_f64(), Some(1.0));
    assert_eq!(s["origin"]["fps_from"], "timestamps");
    let t = manifest("p12_frames");
    assert_eq!(
        (
            t["stored_bits"].as_u64(),
            t["origin"]["file_bits"].as_u64(),
            t["origin"]["sample_bits"].as_u64()
        ),
        (Some(8), Some(16), Some(12))
    );
    assert_eq!(t["origin"]["sample_bits_stated"], true);
    assert_eq!(t["format"], "raw");
    let mixed = manifest("mixed_frames");
    assert_eq!(
        (mixed["format"].as_str(), mixed["stored_bits"].as_u64()),
        (Some("raw"), Some(8))
    );
    let n = manifest("tifnative_frames");
    assert_eq!(
        (n["stored_bits"].as_u64(), n["sample_bits"].as_u64()),
        (Some(16), Some(16))
    );
    assert_eq!(n["origin"]["sample_bits_stated"], false);
    // The rate from timestamps differs from 500 in the last digits only: positions are
    // the same, times and velocities agree to 1e-9.
    export(&p, "track_stamped", "out/stamped");
    let stamped = p.csv_rows("out/stamped/table.csv");
    for (a, b) in stamped.iter().zip(&simulated) {
        for (col, va) in a {
            let vb = &b[col];
            if va == vb {
                continue;
            }
            match (va.parse::<f64>(), vb.parse::<f64>()) {
                (Ok(x), Ok(y)) => assert!(
                    (x - y).abs() <= 1e-9 * y.abs().max(1.0),
                    "{col}: {x} vs {y}"
                ),
                _ => assert_eq!(va, vb, "{col}"),
            }
        }
    }

    // Bad recordings, each refused naming the camera, the frame and the file.
    let fails = |edit: &dyn Fn(&str) -> String, needles: &[&str]| {
        p.write("p.toml", &edit(&lab));
        run_fails(&p, needles);
    };
    // 12-bit samples without the depth stated.
    fails(
        &|t| t.replace("sample_bits = 12\n", ""),
        &[
            "the 16-bit frames never exceed",
            "look like a 12-bit camera's samples",
            "Set `sample_bits`",
        ],
    );
    // The wrong trigger offset: frames without partners.
    fails(
        &|t| t.replacen("right_offset_frames = 3\n", "right_offset_frames = 1\n", 1),
        &[
            "the left camera has 62 frames, the right 60: 4 left frames have no partner (first: frame 93",
            "shot_93.png",
            "with right_offset_frames = 1",
        ],
    );
    // A frame missing inside one camera, a duplicate number, a size that differs.
    std::fs::rename(
        p.path().join("lab/tif/right/shot_17.tif"),
        p.path().join("lab/shot_17.tif"),
    )
    .unwrap();
    fails(
        &|t| t.to_string(),
        &[
            "right camera: 1 frame is missing between 0 and 59",
            "shot_16.tif): 17",
        ],
    );
    std::fs::copy(
        p.path().join("lab/shot_17.tif"),
        p.path().join("lab/tif/right/shot_17.tif"),
    )
    .unwrap();
    std::fs::copy(
        p.path().join("lab/shot_17.tif"),
        p.path().join("lab/tif/right/shot_017.tif"),
    )
    .unwrap();
    fails(
        &|t| t.to_string(),
        &[
            "right camera:",
            "shot_017.tif",
            "shot_17.tif",
            "are both frame 17",
        ],
    );
    std::fs::remove_file(p.path().join("lab/tif/right/shot_017.tif")).unwrap();
    widen(&image::GrayImage::new(64, 48), 16)
        .save(p.path().join("lab/tif/left/shot_30.tif"))
        .unwrap();
    fails(
        &|t| t.to_string(),
        &[
            "left camera, frame 30",
            "shot_30.tif) is 64×48 px, but left camera, frame 0",
            "is 1920×1080",
        ],
    );
    png(&p.path().join("lab/tif/left/shot_30"), &first);
    std::fs::remove_file(p.path().join("lab/tif/left/shot_30.tif")).unwrap();
    fails(
        &|t| t.to_string(),
        &[
            "left camera, frame 30",
            "has 8-bit samples, but left camera, frame 0",
            "16-bit ones",
        ],
    );
    // Uneven timestamps: frame 120's trigger came 1 ms late.
    p.write(
        "lab/png/left.csv",
        &stamps.replace("120,12.550000000", "120,12.551000000"),
    );
    fails(
        &|t| t.to_string(),
        &["left.csv: line 27: frame 120 comes 3.000000 ms after frame 119"],
    );
}

/// A grey, noisy shaft (black level 45 DN, read noise 2.5 DN) and a darker particle
/// (albedo 0.5): the default threshold (`auto`) tracks every frame of the fall, at the
/// position accuracy of the black shaft; the paper's fixed 40 DN, below the background
/// itself, finds no particle in any frame. Counts and errors recomputed from the exported
/// track and truth.
#[test]
fn a_grey_noisy_shaft_is_tracked_by_the_default_threshold_and_not_by_the_fixed_one() {
    let p = Project::new();
    let text = BASE
        .replace("shape = \"sphere\"\n", "shape = \"sphere\"\nalbedo = 0.5\n")
        .replace(
            "mode = \"static\"\ndepths_m = [0.8, 1.6]\nframes_per_depth = 5\n",
            "duration_s = 0.15\nstart_depth_m = 0.7\nblack_level_dn = 45\nread_noise_dn = 2.5\n",
        );
    let text = format!(
        "{text}\n[nodes.track_fixed]\nkind = \"track.stereo\"\n\
         inputs = {{ frames = \"hanging.frames\", calibration = \"calib\" }}\nthreshold_method = \"fixed\"\n"
    );
    p.write("p.toml", &text);
    // The fixed threshold's track may fail outright (no frame): keep going past it.
    p.dragflow(&["run", "p.toml", "-q", "--keep-going"]);
    let truth = common::orientation::rows(&p, "hanging.truth");
    let by_frame: std::collections::BTreeMap<&str, &std::collections::BTreeMap<String, String>> =
        truth.iter().map(|r| (r["frame"].as_str(), r)).collect();
    let track = common::orientation::rows(&p, "track");
    assert_eq!(track.len(), truth.len());
    let valid: Vec<_> = track.iter().filter(|r| r["valid"] == "true").collect();
    assert_eq!(valid.len(), truth.len(), "auto tracks every frame");
    let num = common::orientation::num;
    let errors: Vec<f64> = valid
        .iter()
        .map(|r| {
            let t = by_frame[r["frame"].as_str()];
            let d = ["x_m", "y_m", "z_m"]
                .iter()
                .map(|c| (num(r, c) - num(t, c)).powi(2))
                .sum::<f64>()
                .sqrt();
            d / num(t, "y_m") * 100.0
        })
        .collect();
    let mean_err = errors.iter().sum::<f64>() / errors.len() as f64;
    eprintln!(
        "grey shaft: auto {} of {} frames, mean position error {mean_err:.3} % of the depth",
        valid.len(),
        truth.len()
    );
    // 1.5 times today's figure (0.192 %, 2026-12-25).
    assert!(mean_err < GREY_SHAFT_POSITION_PCT, "{mean_err} %");
    // The fixed 40 DN: no frame with the particle found (or no track at all).
    let r = p.dragflow(&["show", "p.toml", "track_fixed", "--out", "out/track_fixed"]);
    let fixed_valid = if r.code == 0 {
        p.csv_rows("out/track_fixed/table.csv")
            .iter()
            .filter(|r| r["valid"] == "true")
            .count()
    } else {
        0
    };
    assert_eq!(
        fixed_valid, 0,
        "the fixed threshold lies under the background"
    );
}

/// The grey shaft's position bound (see the test above).
const GREY_SHAFT_POSITION_PCT: f64 = 0.29;
