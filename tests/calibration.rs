//! Stereo calibration against the simulator's truth, through the binary on pipeline
//! files: accuracy (default rig under 0.2 px-equivalent noise, a strongly distorted lens,
//! a second rig), the FileStorage YAML round trip (and `cv2` reading it), images from
//! disk in several formats, and bad input.

use crate::common;

use std::path::Path;
use std::process::Command;

use crate::common::Project;
use crate::common::images::{read_gray, write_gray};
use dragflow_nodes::calib::{RejectedView, StereoCalibration};
use dragflow_nodes::camera::Rig;
use nalgebra::{Matrix3, Rotation3};
use opencv::prelude::*;

/// Bounds of one case against the simulator's rig: at most 1.5 times what the case
/// achieves (2026-12-24; tests/baselines/figures/calibration_*.json holds the figures the
/// docs print), but no relative bound under 1e-5, ten times the 1e-6 by which the
/// calibration may differ between machines (the kinds declare it).
struct Bounds {
    /// Relative error of fx, fy, cx, cy, the worst of both cameras.
    intrinsics: f64,
    /// Relative error of |T|.
    baseline: f64,
    /// The rotation between the cameras, degrees.
    rotation_deg: f64,
    /// The stereo RMS reprojection error, px (with noise, the noise's level).
    rms_px: f64,
}

/// 0.2 px-equivalent noise: cy right 0.123 %, |T| 0.0015 %, 0.0226°, RMS 0.199 px.
const NOISY: Bounds = Bounds {
    intrinsics: 0.00184,
    baseline: 2.2e-5,
    rotation_deg: 0.034,
    rms_px: 0.298,
};
/// Strongly distorted lenses: 0.018 %, |T| 0.0001 % (floor), 0.0015°, RMS 0.034 px.
const DISTORTED: Bounds = Bounds {
    intrinsics: 0.00027,
    baseline: 1e-5,
    rotation_deg: 0.0022,
    rms_px: 0.05,
};
/// The second rig: 0.0315 %, |T| 0.0046 %, 0.0060°, RMS 0.029 px.
const SECOND_RIG: Bounds = Bounds {
    intrinsics: 0.00047,
    baseline: 6.9e-5,
    rotation_deg: 0.009,
    rms_px: 0.0435,
};
/// Pairs out of sync, dropped: 0.0287 %, |T| 0.0018 %, 0.0105°, RMS 0.036 px.
const OUT_OF_SYNC: Bounds = Bounds {
    intrinsics: 0.00043,
    baseline: 2.7e-5,
    rotation_deg: 0.0157,
    rms_px: 0.053,
};
/// `calibrate.mono`, 10 views: cx 0.0887 %.
const MONO_REL: f64 = 0.00133;

fn pipeline(synth: &str, board: &str, calib: &str) -> String {
    format!(
        "[nodes.boards]\nkind = \"synth.checkerboard\"\n{board}\n{synth}\n\n\
         [nodes.calib]\nkind = \"calibrate.stereo\"\ninputs = {{ left = \"boards.left\", right = \"boards.right\" }}\n\
         {board}\n{calib}\n"
    )
}

const BOARD_9X6: &str = "board_cols = 9\nboard_rows = 6\nsquare_mm = 60";

/// A pipeline calibrating images from disk: two `files` globs and `calibrate.stereo`.
fn disk_pipeline(left_glob: &str, right_glob: &str, extra: &str) -> String {
    format!(
        "[nodes.left]\nkind = \"files\"\nglob = [\"{left_glob}\"]\n\n[nodes.right]\nkind = \"files\"\nglob = [\"{right_glob}\"]\n\n\
         [nodes.calib]\nkind = \"calibrate.stereo\"\ninputs = {{ left = \"left\", right = \"right\" }}\n{BOARD_9X6}\n{extra}\n"
    )
}

/// Exports `node` of `pipeline` into `dir` with `show --out` and parses its
/// `calibration.json`.
fn exported<T: serde::de::DeserializeOwned>(
    p: &Project,
    pipeline: &str,
    node: &str,
    dir: &str,
) -> T {
    let r = p.dragflow(&["show", pipeline, node, "--out", dir]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    serde_json::from_str(&p.read(&format!("{dir}/calibration.json"))).unwrap()
}

/// Runs the pipeline and returns the estimated calibration and the true rig.
fn calibrate(p: &Project, text: &str) -> (StereoCalibration, Rig) {
    p.write("p.toml", text);
    p.run_ok("p.toml", &["-q"]);
    let cal: StereoCalibration = exported(p, "p.toml", "calib", "out/calib");
    let rig = p.dragflow(&["show", "p.toml", "boards.rig", "--out", "out/rig"]);
    assert_eq!(rig.code, 0, "{}", rig.stderr);
    let rig: Rig = serde_json::from_str(&p.read("out/rig/rig.json")).unwrap();
    (cal, rig)
}

fn rel(est: f64, truth: f64) -> f64 {
    (est - truth).abs() / truth.abs()
}

/// Angle of the rotation between two rotation matrices, degrees.
fn angle_between(a: &Matrix3<f64>, b: &Matrix3<f64>) -> f64 {
    Rotation3::from_matrix_unchecked(a.transpose() * b)
        .angle()
        .to_degrees()
}

/// Checks a case's bounds, prints its errors and records them as figures `name`
/// (common::figures; docs/calibration.md prints them).
fn assert_recovers(label: &str, name: &str, cal: &StereoCalibration, truth: &Rig, bounds: &Bounds) {
    let est = cal.rig();
    let cams = [
        ("left", &est.left, &truth.left),
        ("right", &est.right, &truth.right),
    ];
    let mut figures = serde_json::Map::new();
    for (side, e, t) in cams {
        let errs = [
            ("fx", rel(e.fx, t.fx)),
            ("fy", rel(e.fy, t.fy)),
            ("cx", rel(e.cx, t.cx)),
            ("cy", rel(e.cy, t.cy)),
        ];
        eprintln!(
            "{label} {side}: {}; k1 {:.5} (true {:.5})",
            errs.iter()
                .map(|(n, v)| format!("{n} {:.4} %", v * 100.0))
                .collect::<Vec<_>>()
                .join(", "),
            e.dist[0],
            t.dist[0]
        );
        for (param, v) in errs {
            assert!(
                v < bounds.intrinsics,
                "{label}: {side} {param} off by {:.4} %",
                v * 100.0
            );
            figures.insert(format!("{side}_{param}_rel"), serde_json::json!(v));
        }
    }
    let t_err = rel(cal.baseline_m(), truth.baseline_m());
    let r_err = angle_between(&est.r, &truth.r);
    let rms = cal.rms_stereo_px.unwrap();
    eprintln!(
        "{label}: |T| {:.5} m vs {:.5} m ({:.4} %), rotation error {:.4}°, RMS stereo {:.4} px, {} views, {} rejected",
        cal.baseline_m(),
        truth.baseline_m(),
        t_err * 100.0,
        r_err,
        rms,
        cal.views.len(),
        cal.rejected.len()
    );
    assert!(
        t_err < bounds.baseline,
        "{label}: baseline off by {:.4} %",
        t_err * 100.0
    );
    assert!(
        r_err < bounds.rotation_deg,
        "{label}: rotation off by {r_err}°"
    );
    assert!(rms < bounds.rms_px, "{label}: stereo RMS {rms} px");
    for (k, v) in [
        ("baseline_rel", serde_json::json!(t_err)),
        ("rotation_deg", serde_json::json!(r_err)),
        ("rms_stereo_px", serde_json::json!(rms)),
        ("views", serde_json::json!(cal.views.len())),
        ("rejected", serde_json::json!(cal.rejected.len())),
    ] {
        figures.insert(k.to_string(), v);
    }
    common::figures::record(name, &serde_json::Value::Object(figures));
}

#[test]
fn default_rig_is_recovered_under_0_2_px_equivalent_noise() {
    let p = Project::new();
    // Defocus and a noisy sensor: the detected corners scatter by about 0.2 px (the
    // stereo RMS below says so), far more than a good real setup.
    let synth = "blur_px = 1.5\nread_noise_dn = 10.0\ngain_dn_per_e = 0.5";
    let (cal, truth) = calibrate(&p, &pipeline(synth, BOARD_9X6, ""));
    assert_recovers(
        "default rig, 0.2 px noise",
        "calibration_noisy",
        &cal,
        &truth,
        &NOISY,
    );
    let rms = cal.rms_stereo_px.unwrap();
    assert!(
        rms > 0.15,
        "the noise should be about 0.2 px-equivalent, RMS is {rms}"
    );
    // Every view is accounted for, rejected ones with their reason.
    assert_eq!(cal.views.len() + cal.rejected.len(), 20);
    assert!(cal.views.len() >= 15);
    for r in &cal.rejected {
        assert!(
            r.reason.contains("no board of 9×6 inner corners found")
                || r.reason.contains("not a grid"),
            "{}",
            r.reason
        );
    }
    // Rectification: both rectified cameras share f and the principal point, the
    // baseline is along x, and Q turns disparity into the same depth.
    let f = cal.p1[0][0];
    assert_eq!(cal.p1[0][0], cal.p2[0][0]);
    assert_eq!(cal.p1[1][2], cal.p2[1][2]);
    let tx = cal.p2[0][3] / f;
    assert!(rel(tx.abs(), cal.baseline_m()) < 1e-9);
    assert!(rel(1.0 / cal.q[3][2], tx.abs()) < 1e-9, "Q[3][2] = -1/Tx");
}

#[test]
fn strongly_distorted_lens_is_recovered() {
    let p = Project::new();
    let synth = "dist = [-0.22, 0.06, 0.0004, -0.0003, 0.0]\nright_dist = [-0.20, 0.05, -0.0002, 0.0003, 0.0]";
    let (cal, truth) = calibrate(&p, &pipeline(synth, BOARD_9X6, ""));
    assert_recovers(
        "distorted lens",
        "calibration_distorted",
        &cal,
        &truth,
        &DISTORTED,
    );
    // The distortion itself: the estimated and the true model must map the same rays to
    // the same pixels wherever the boards were seen (the coefficients trade off against
    // each other; the positions do not).
    assert_eq!(
        p.dragflow(&["show", "p.toml", "boards.corners", "--out", "out/corners"])
            .code,
        0
    );
    let est = cal.rig();
    let csv = p.read("out/corners/table.csv");
    let mut worst = [0f64; 2];
    for line in csv.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let side = usize::from(f[1] == "right");
        let (e, t) = if side == 0 {
            (&est.left, &truth.left)
        } else {
            (&est.right, &truth.right)
        };
        let (u, v): (f64, f64) = (f[3].parse().unwrap(), f[4].parse().unwrap());
        let back = e.project(&t.ray(u, v).unwrap()).unwrap();
        worst[side] = worst[side].max(((back.x - u).powi(2) + (back.y - v).powi(2)).sqrt());
    }
    eprintln!(
        "distorted lens: worst model difference where boards were seen: left {:.3} px, right {:.3} px",
        worst[0], worst[1]
    );
    // 1.5 times today's 0.128 px (left) and 0.102 px (right); k1 within 0.082 % and
    // 0.050 % of the truth.
    assert!(worst[0] < 0.19 && worst[1] < 0.15, "{worst:?}");
    for (e, t) in [(&est.left, &truth.left), (&est.right, &truth.right)] {
        assert!(
            rel(e.dist[0], t.dist[0]) < 0.0012,
            "k1 {} vs {}",
            e.dist[0],
            t.dist[0]
        );
    }
}

#[test]
fn second_rig_with_other_focal_length_resolution_and_baseline() {
    let p = Project::new();
    let synth = "width = 1280\nheight = 1024\nfocal_mm = 8.0\npixel_pitch_um = 5.3\nbaseline_m = 0.35\n\
                 principal_offset_px = [6.0, -4.0]\nright_focal_scale = 1.01\n\
                 dist = [0.08, -0.02, 0.0, 0.0, 0.0]\nright_rotation_deg = [-0.5, 1.2, 0.4]\n\
                 depth_min_m = 1.0\ndepth_max_m = 2.0\nviews = 20\nseed = 7";
    let board = "board_cols = 7\nboard_rows = 5\nsquare_mm = 40";
    let (cal, truth) = calibrate(&p, &pipeline(synth, board, ""));
    assert_eq!((cal.image_width, cal.image_height), (1280, 1024));
    assert_recovers(
        "second rig",
        "calibration_second_rig",
        &cal,
        &truth,
        &SECOND_RIG,
    );
}

/// Runs `code` with a Python that has cv2, if there is one.
fn python_with_cv2() -> Option<&'static str> {
    ["python3", "/usr/bin/python3"].into_iter().find(|py| {
        Command::new(py)
            .args(["-c", "import cv2"])
            .output()
            .is_ok_and(|o| o.status.success())
    })
}

#[test]
fn filestorage_yaml_round_trips_and_cv2_reads_it() {
    let p = Project::new();
    let text = pipeline("views = 10", BOARD_9X6, "min_views = 8")
        + "\n[nodes.yaml]\nkind = \"files\"\npaths = [\"out/calib/calibration.yml\"]\n\n\
           [nodes.imported]\nkind = \"calibration.import\"\ninputs = { files = \"yaml\" }\n";
    // First compute and export the calibration, then import what was exported.
    p.write(
        "p.toml",
        &pipeline("views = 10", BOARD_9X6, "min_views = 8"),
    );
    p.run_ok("p.toml", &["-q"]);
    assert_eq!(
        p.dragflow(&["show", "p.toml", "calib", "--out", "out/calib"])
            .code,
        0
    );
    p.write("p.toml", &text);
    p.run_ok("p.toml", &["-q"]);
    let b: StereoCalibration = exported(&p, "p.toml", "imported", "out/imported");
    let a: StereoCalibration = serde_json::from_str(&p.read("out/calib/calibration.json")).unwrap();
    // FileStorage writes 17 significant digits: every value comes back exactly.
    assert_eq!((a.k1, a.d1, a.k2, a.d2), (b.k1, b.d1, b.k2, b.d2));
    assert_eq!((a.r, a.t, a.e, a.f), (b.r, b.t, b.e, b.f));
    assert_eq!((a.r1, a.r2, a.p1, a.p2, a.q), (b.r1, b.r2, b.p1, b.p2, b.q));
    assert_eq!(
        (a.image_width, a.image_height),
        (b.image_width, b.image_height)
    );
    assert_eq!(
        (a.rms_left_px, a.rms_right_px, a.rms_stereo_px),
        (b.rms_left_px, b.rms_right_px, b.rms_stereo_px)
    );
    assert_eq!(
        p.read("out/calib/calibration.yml"),
        p.read("out/imported/calibration.yml")
    );

    let Some(py) = python_with_cv2() else {
        eprintln!("SKIPPED: no Python with cv2 (install python3-opencv) to read calibration.yml");
        return;
    };
    let script = "import cv2, json, sys\n\
        fs = cv2.FileStorage(sys.argv[1], cv2.FILE_STORAGE_READ)\n\
        out = {k: fs.getNode(k).mat().tolist() for k in ['K1','D1','K2','D2','R','T','E','F','R1','R2','P1','P2','Q']}\n\
        out['image_width'] = int(fs.getNode('image_width').real())\n\
        print(json.dumps(out))\n";
    let o = Command::new(py)
        .args([
            "-c",
            script,
            &p.path().join("out/calib/calibration.yml").to_string_lossy(),
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let m = |k: &str| -> Vec<Vec<f64>> { serde_json::from_value(v[k].clone()).unwrap() };
    assert_eq!(m("K1"), a.k1.iter().map(|r| r.to_vec()).collect::<Vec<_>>());
    assert_eq!(m("D2"), vec![a.d2.to_vec()]);
    assert_eq!(m("T"), a.t.iter().map(|x| vec![*x]).collect::<Vec<_>>());
    assert_eq!(m("Q"), a.q.iter().map(|r| r.to_vec()).collect::<Vec<_>>());
    assert_eq!(m("P2"), a.p2.iter().map(|r| r.to_vec()).collect::<Vec<_>>());
    assert_eq!(v["image_width"], 1920);
}

/// Re-encodes a PNG in another format (JPEG at quality 95).
fn convert(src: &Path, dest: &Path) {
    let img = read_gray(src);
    assert!(!img.empty());
    write_gray(dest, &img);
}

#[test]
fn images_from_disk_in_several_formats_and_bad_input() {
    let p = Project::new();
    p.write(
        "p.toml",
        &pipeline("views = 12\nseed = 3", BOARD_9X6, "min_views = 8"),
    );
    p.run_ok("p.toml", &["-q"]);
    let synthetic: StereoCalibration = exported(&p, "p.toml", "calib", "out/calib");
    for side in ["left", "right"] {
        assert_eq!(
            p.dragflow(&["show", "p.toml", &format!("boards.{side}"), "--out", side])
                .code,
            0
        );
    }
    // A recording as it might come from a camera's software: mixed formats.
    std::fs::create_dir_all(p.path().join("rec/cam1")).unwrap();
    std::fs::create_dir_all(p.path().join("rec/cam2")).unwrap();
    let exts = ["png", "tif", "bmp", "jpg"];
    for i in 0..12 {
        let ext = exts[i % exts.len()];
        for (side, cam) in [("left", "cam1"), ("right", "cam2")] {
            let src = p.path().join(format!("{side}/{i:04}.png"));
            convert(
                &src,
                &p.path().join(format!("rec/{cam}/frame_{i:04}.{ext}")),
            );
        }
    }
    let disk = |extra: &str| disk_pipeline("rec/cam1/*", "rec/cam2/*", extra);
    p.write("disk.toml", &disk("min_views = 8"));
    p.run_ok("disk.toml", &["-q"]);
    let from_disk: StereoCalibration = exported(&p, "disk.toml", "calib", "out/disk");
    assert_eq!(from_disk.views.len(), 12);
    // Same images (JPEG at quality 95 for a quarter of them): nearly the same result.
    assert!(rel(from_disk.k1[0][0], synthetic.k1[0][0]) < 5e-4);
    assert!(rel(from_disk.baseline_m(), synthetic.baseline_m()) < 5e-4);
    assert_eq!(
        from_disk.views[1].files,
        vec!["frame_0001.tif", "frame_0001.tif"]
    );

    // An image without a board and a corrupt file: both rejected with the reason, the
    // calibration goes on with the rest.
    let black = Mat::zeros(1080, 1920, opencv::core::CV_8UC1)
        .unwrap()
        .to_mat()
        .unwrap();
    let blank = p.path().join("rec/cam1/frame_0002.bmp");
    write_gray(&blank, &black);
    std::fs::write(
        p.path().join("rec/cam2/frame_0005.tif"),
        b"II*\0 this is not really a TIFF",
    )
    .unwrap();
    p.run_ok("disk.toml", &["-q"]);
    let bad: StereoCalibration = exported(&p, "disk.toml", "calib", "out/bad");
    assert_eq!(bad.views.len(), 10);
    let reasons: Vec<(usize, &str)> = bad
        .rejected
        .iter()
        .map(|r| (r.index, r.reason.as_str()))
        .collect();
    assert_eq!(reasons.len(), 2, "{reasons:?}");
    assert_eq!(reasons[0].0, 2);
    assert!(
        reasons[0]
            .1
            .contains("left image: no board of 9×6 inner corners found"),
        "{}",
        reasons[0].1
    );
    assert_eq!(reasons[1].0, 5);
    assert!(
        reasons[1].1.starts_with("right image: "),
        "{}",
        reasons[1].1
    );
    assert!(
        reasons[1].1.contains("not a readable image"),
        "{}",
        reasons[1].1
    );
    let shown = p.dragflow(&["show", "disk.toml", "calib"]);
    assert!(shown.stdout.contains("10 views used"), "{}", shown.stdout);
    assert!(
        shown
            .stdout
            .contains("rejected frame_0005.tif + frame_0005.tif: right image:"),
        "{}",
        shown.stdout
    );

    // Too few usable views: a node error naming every rejected file.
    p.write("disk.toml", &disk("min_views = 11"));
    let r = p.dragflow(&["run", "disk.toml", "-q"]);
    assert_eq!(r.code, 1, "{}", r.stderr);
    assert!(
        r.stderr
            .contains("only 10 of 12 views are usable, fewer than min_views = 11"),
        "{}",
        r.stderr
    );
    assert!(r.stderr.contains("rec/cam1/frame_0002.bmp"), "{}", r.stderr);
    assert!(r.stderr.contains("rec/cam2/frame_0005.tif"), "{}", r.stderr);

    // Left and right counts that differ.
    std::fs::remove_file(p.path().join("rec/cam2/frame_0011.jpg")).unwrap();
    p.write("disk.toml", &disk("min_views = 8"));
    let r = p.dragflow(&["run", "disk.toml", "-q"]);
    assert_eq!(r.code, 1, "{}", r.stderr);
    assert!(
        r.stderr
            .contains("left has 12 images, right has 11: pairs are made by sorted name"),
        "{}",
        r.stderr
    );
    assert!(
        r.stderr.contains("unpaired left:") && r.stderr.contains("rec/cam1/frame_0011.jpg"),
        "{}",
        r.stderr
    );
    assert!(!r.stderr.contains("panicked"));
}

#[test]
fn square_boards_are_refused_before_running() {
    let p = Project::new();
    p.write(
        "p.toml",
        &pipeline("", "board_cols = 7\nboard_rows = 7\nsquare_mm = 60", ""),
    );
    let r = p.dragflow(&["run", "p.toml"]);
    assert_eq!(r.code, 2, "{}", r.stderr);
    assert!(
        r.stderr
            .contains("a square board (7×7 inner corners) has no unique corner order"),
        "{}",
        r.stderr
    );
}

#[test]
fn mono_calibration_and_byte_identical_renders() {
    let a = Project::new();
    let text = "[nodes.boards]\nkind = \"synth.checkerboard\"\nviews = 10\nseed = 5\n\n\
                [nodes.mono]\nkind = \"calibrate.mono\"\ninputs = { images = \"boards.left\" }\n\
                board_cols = 9\nboard_rows = 6\nsquare_mm = 60\n";
    a.write("p.toml", text);
    a.run_ok("p.toml", &["-q"]);
    let cal: dragflow_nodes::calib::MonoCalibration = exported(&a, "p.toml", "mono", "out/mono");
    assert_eq!(
        a.dragflow(&["show", "p.toml", "boards.rig", "--out", "out/rig"])
            .code,
        0
    );

    let rig: Rig = serde_json::from_str(&a.read("out/rig/rig.json")).unwrap();
    let cam = cal.camera();
    for (name, e, t) in [
        ("fx", cam.fx, rig.left.fx),
        ("fy", cam.fy, rig.left.fy),
        ("cx", cam.cx, rig.left.cx),
        ("cy", cam.cy, rig.left.cy),
    ] {
        eprintln!("mono: {name} {e:.3} vs {t:.3} ({:.4} %)", rel(e, t) * 100.0);
        assert!(rel(e, t) < MONO_REL, "{name}");
    }
    common::figures::record(
        "calibration_mono",
        &serde_json::json!({
            "fx_rel": rel(cam.fx, rig.left.fx),
            "fy_rel": rel(cam.fy, rig.left.fy),
            "cx_rel": rel(cam.cx, rig.left.cx),
            "cy_rel": rel(cam.cy, rig.left.cy),
        }),
    );
    assert!(cal.rms_px.unwrap() < 0.1);
    assert_eq!(cal.std_intrinsics.len(), 9);
    // OpenCV's sample names, for tools that read them.
    let yaml = a.read("out/mono/calibration.yml");
    assert!(
        yaml.contains("camera_matrix: !!opencv-matrix")
            && yaml.contains("distortion_coefficients:")
    );

    // Another project, same parameters: the same bytes.
    let b = Project::new();
    b.write("p.toml", text);
    b.run_ok("p.toml", &["-q"]);
    for side in ["left", "right"] {
        for p in [&a, &b] {
            assert_eq!(
                p.dragflow(&["show", "p.toml", &format!("boards.{side}"), "--out", side])
                    .code,
                0
            );
        }
        for i in 0..10 {
            let name = format!("{side}/{i:04}.png");
            let (x, y) = (
                std::fs::read(a.path().join(&name)).unwrap(),
                std::fs::read(b.path().join(&name)).unwrap(),
            );
            assert!(x == y, "{name} differs between two runs");
        }
    }
    assert_eq!(a.read("out/mono/calibration.json"), {
        assert_eq!(
            b.dragflow(&["show", "p.toml", "mono", "--out", "out/mono"])
                .code,
            0
        );
        b.read("out/mono/calibration.json")
    });
}

/// A matrix in FileStorage YAML, as OpenCV writes it.
fn yaml_matrix(name: &str, rows: usize, cols: usize, data: &[f64]) -> String {
    let values: Vec<String> = data.iter().map(|v| format!("{v:e}")).collect();
    format!(
        "{name}: !!opencv-matrix\n   rows: {rows}\n   cols: {cols}\n   dt: d\n   data: [ {} ]\n",
        values.join(", ")
    )
}

#[test]
fn import_of_opencv_sample_files_computes_what_is_missing() {
    let p = Project::new();
    p.write(
        "p.toml",
        &pipeline("views = 10", BOARD_9X6, "min_views = 8"),
    );
    p.run_ok("p.toml", &["-q"]);
    let c: StereoCalibration = exported(&p, "p.toml", "calib", "out/calib");
    let flat3 = |m: &[[f64; 3]; 3]| m.iter().flatten().copied().collect::<Vec<f64>>();
    // OpenCV's stereo_calib.cpp layout: intrinsics.yml (M1 D1 M2 D2), extrinsics.yml
    // (R T), no E, F or rectification, image size as imageSize.
    let intrinsics = format!(
        "%YAML:1.0\n---\nimageSize: [ 1920, 1080 ]\n{}{}{}{}",
        yaml_matrix("M1", 3, 3, &flat3(&c.k1)),
        yaml_matrix("D1", 1, 5, &c.d1),
        yaml_matrix("M2", 3, 3, &flat3(&c.k2)),
        yaml_matrix("D2", 1, 5, &c.d2)
    );
    let extrinsics = format!(
        "%YAML:1.0\n---\n{}{}",
        yaml_matrix("R", 3, 3, &flat3(&c.r)),
        yaml_matrix("T", 3, 1, &c.t)
    );
    p.write("elsewhere/intrinsics.yml", &intrinsics);
    p.write("elsewhere/extrinsics.yml", &extrinsics);
    let import = "[nodes.files]\nkind = \"files\"\nglob = [\"elsewhere/*.yml\"]\n\n\
                  [nodes.imported]\nkind = \"calibration.import\"\ninputs = { files = \"files\" }\n";
    p.write("import.toml", import);
    p.run_ok("import.toml", &["-q"]);
    let i: StereoCalibration = exported(&p, "import.toml", "imported", "out/imported");
    assert_eq!((i.k1, i.d2, i.r, i.t), (c.k1, c.d2, c.r, c.t));
    assert_eq!((i.image_width, i.image_height), (1920, 1080));
    let close = |a: &[f64], b: &[f64], tol: f64| {
        let scale = b.iter().fold(0f64, |m, v| m.max(v.abs()));
        a.iter().zip(b).all(|(x, y)| (x - y).abs() <= tol * scale)
    };
    // E from [T]x R equals stereoCalibrate's; F and the rectification likewise.
    assert!(
        close(&flat3(&i.e), &flat3(&c.e), 1e-9),
        "{:?} vs {:?}",
        i.e,
        c.e
    );
    assert!(
        close(&flat3(&i.f), &flat3(&c.f), 1e-6),
        "{:?} vs {:?}",
        i.f,
        c.f
    );
    assert!(close(&flat3(&i.r1), &flat3(&c.r1), 1e-12));
    let p2 = |m: &[[f64; 4]; 3]| m.iter().flatten().copied().collect::<Vec<f64>>();
    assert!(close(&p2(&i.p2), &p2(&c.p2), 1e-12));
    assert_eq!(i.rms_stereo_px, None);

    // Broken files: each names what is wrong.
    let cases = [
        (
            extrinsics.replace("T: !!opencv-matrix", "X: !!opencv-matrix"),
            "no `T` in the calibration file(s)",
        ),
        (
            format!(
                "%YAML:1.0\n---\n{}{}",
                yaml_matrix("R", 3, 3, &[1.0, 0.1, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]),
                yaml_matrix("T", 3, 1, &c.t)
            ),
            "`R` is not a rotation",
        ),
        (
            "this: is: not: FileStorage\n  [[[".to_string(),
            "extrinsics.yml: not an OpenCV FileStorage file",
        ),
    ];
    for (text, expected) in cases {
        p.write("elsewhere/extrinsics.yml", &text);
        let r = p.dragflow(&["run", "import.toml", "-q"]);
        assert_eq!(r.code, 1, "{}", r.stderr);
        assert!(
            r.stderr.contains(expected),
            "expected `{expected}` in:\n{}",
            r.stderr
        );
        assert!(!r.stderr.contains("panicked"));
    }
    p.write("elsewhere/extrinsics.yml", &extrinsics);
    p.write(
        "elsewhere/intrinsics.yml",
        &intrinsics.replace("imageSize: [ 1920, 1080 ]\n", ""),
    );
    let r = p.dragflow(&["run", "import.toml", "-q"]);
    assert!(
        r.stderr.contains("give no image size")
            && r.stderr.contains("set `image_width` and `image_height`"),
        "{}",
        r.stderr
    );
}

#[test]
fn the_shipped_calibration_pipeline_is_valid() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("pipelines");
    let cache = tempfile::tempdir().unwrap();
    let o = Command::new(common::bin())
        .args(["plan", "calibration.toml", "--json", "--cache"])
        .arg(cache.path())
        .current_dir(&dir)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let ids: Vec<&str> = v["nodes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|n| n["id"].as_str().unwrap())
        .collect();
    assert_eq!(ids, ["boards", "calib"]);
}

#[test]
fn pairs_out_of_sync_are_found_and_dropped_and_a_reprojection_limit_works() {
    let p = Project::new();
    p.write(
        "p.toml",
        &pipeline("views = 12\nseed = 9", BOARD_9X6, "min_views = 8"),
    );
    p.run_ok("p.toml", &["-q"]);
    for side in ["left", "right", "rig"] {
        assert_eq!(
            p.dragflow(&["show", "p.toml", &format!("boards.{side}"), "--out", side])
                .code,
            0
        );
    }
    let truth: Rig = serde_json::from_str(&p.read("rig/rig.json")).unwrap();
    // Views 3 and 7 of the left camera swapped: each image still shows a board, but the
    // pairs no longer show the same instant.
    let l = p.path().join("left");
    std::fs::rename(l.join("0003.png"), l.join("tmp.png")).unwrap();
    std::fs::rename(l.join("0007.png"), l.join("0003.png")).unwrap();
    std::fs::rename(l.join("tmp.png"), l.join("0007.png")).unwrap();
    let disk = |extra: &str| disk_pipeline("left/*.png", "right/*.png", extra);
    p.write("disk.toml", &disk(""));
    p.run_ok("disk.toml", &["-q"]);
    let clean: StereoCalibration = exported(&p, "disk.toml", "calib", "out/clean");
    let dropped: Vec<usize> = clean.rejected.iter().map(|r| r.index).collect();
    assert_eq!(dropped, vec![3, 7]);
    for r in &clean.rejected {
        assert!(
            r.reason.contains("the pair does not fit the others"),
            "{}",
            r.reason
        );
        assert!(
            r.reason.contains("not taken at the same instant"),
            "{}",
            r.reason
        );
    }
    assert_eq!(clean.views.len(), 10);
    assert!(clean.rms_stereo_px.unwrap() < 0.1);
    assert_recovers(
        "out of sync, cleaned",
        "calibration_out_of_sync",
        &clean,
        &truth,
        &OUT_OF_SYNC,
    );

    // A reprojection limit drops the views above it and calibrates again: a limit
    // between the third and fourth largest per-view errors drops three views.
    let mut errors: Vec<f64> = clean
        .views
        .iter()
        .map(|v| v.rms_px[0].max(v.rms_px[1]))
        .collect();
    errors.sort_by(|a, b| b.total_cmp(a));
    let limit = (errors[2] + errors[3]) / 2.0;
    p.write(
        "disk.toml",
        &disk(&format!("max_view_rms_px = {limit}\nmin_views = 6")),
    );
    p.run_ok("disk.toml", &["-q"]);
    let strict: StereoCalibration = exported(&p, "disk.toml", "calib", "out/strict");
    let above: Vec<&RejectedView> = strict
        .rejected
        .iter()
        .filter(|r| r.reason.contains("above max_view_rms_px"))
        .collect();
    let expected: Vec<usize> = clean
        .views
        .iter()
        .filter(|v| v.rms_px[0].max(v.rms_px[1]) > limit)
        .map(|v| v.index)
        .collect();
    assert_eq!(expected.len(), 3);
    assert_eq!(above.iter().map(|r| r.index).collect::<Vec<_>>(), expected);
    assert_eq!(strict.views.len() + strict.rejected.len(), 12);
}
