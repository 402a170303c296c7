//! View rendering, shape matching and flow area against the simulator's truth, through
//! the binary: a tumbling cube and cylinder matched with the refined and the paper's
//! method (the issue's targets, with the headline figures recomputed here from the
//! exported tables), what a change of the bank size reruns, the view bank's areas
//! against closed forms, and bad input.

use crate::common;

use std::collections::BTreeMap;

use crate::common::orientation::{
    flow_errors, flow_from_tables, median, num, orientation_from_tables, rows,
};
use crate::common::{CALIBRATION, Project, sorted};
use serde_json::Value;

/// The issue's bounds.
// Bounds at most 1.5 times what the drops below achieve (2026-12-24, match.orientation v5;
// tests/baselines/figures/matching_seeds_41_42.json holds the figures the docs print):
// orientation cube 1.80°, cylinder 1.54°; flow area cube 0.97 %, cylinder 1.63 %; the
// paper's method 38.9° on the cube (21 times the refined error); 11 of 239 frames flagged
// ambiguous.
const CUBE_ORIENTATION_MEDIAN_DEG: f64 = 2.7;
const CYLINDER_ORIENTATION_MEDIAN_DEG: f64 = 2.3;
const CUBE_FLOW_AREA_MEDIAN_PCT: f64 = 1.45;
const CYLINDER_FLOW_AREA_MEDIAN_PCT: f64 = 2.4;

const PIPELINE: &str = r#"

[nodes.cube]
kind = "synth.shape"
shape = "cube"
edge_mm = 20
mass_g = 0.245

[nodes.cylinder]
kind = "synth.shape"
shape = "cylinder"

[nodes.cube_tumble]
kind = "synth.drop"
inputs = { particle = "cube.mesh" }
duration_s = 0.3
spin_rps = 3
seed = 41

[nodes.cylinder_tumble]
kind = "synth.drop"
inputs = { particle = "cylinder.mesh" }
duration_s = 0.3
spin_rps = 3
seed = 42

[nodes.cube_track]
kind = "track.stereo"
inputs = { frames = "cube_tumble.frames", calibration = "calib" }

[nodes.cylinder_track]
kind = "track.stereo"
inputs = { frames = "cylinder_tumble.frames", calibration = "calib" }

[nodes.cube_views]
kind = "render.views"
inputs = { mesh = "cube.mesh" }
views = 2000

[nodes.cylinder_views]
kind = "render.views"
inputs = { mesh = "cylinder.mesh" }
views = 2000

[nodes.cube_orient]
kind = "match.orientation"
inputs = { track = "cube_track", frames = "cube_tumble.frames", calibration = "calib", mesh = "cube.mesh", views = "cube_views" }

[nodes.cube_orient_paper]
kind = "match.orientation"
inputs = { track = "cube_track", frames = "cube_tumble.frames", calibration = "calib", mesh = "cube.mesh", views = "cube_views" }
method = "paper"

[nodes.cylinder_orient]
kind = "match.orientation"
inputs = { track = "cylinder_track", frames = "cylinder_tumble.frames", calibration = "calib", mesh = "cylinder.mesh", views = "cylinder_views" }

# The same orientations from silhouettes cut once by match.silhouettes.
[nodes.cube_silhouettes]
kind = "match.silhouettes"
inputs = { track = "cube_track", frames = "cube_tumble.frames", calibration = "calib", mesh = "cube.mesh" }

[nodes.cube_orient_cut]
kind = "match.orientation"
inputs = { track = "cube_track", silhouettes = "cube_silhouettes", calibration = "calib", mesh = "cube.mesh", views = "cube_views" }

[nodes.cube_orient_paper_cut]
kind = "match.orientation"
inputs = { track = "cube_track", silhouettes = "cube_silhouettes", calibration = "calib", mesh = "cube.mesh", views = "cube_views" }
method = "paper"

[nodes.cube_flow]
kind = "flow.area"
inputs = { track = "cube_track", orientations = "cube_orient", mesh = "cube.mesh", views = "cube_views" }

[nodes.cube_flow_paper]
kind = "flow.area"
inputs = { track = "cube_track", orientations = "cube_orient_paper", mesh = "cube.mesh", views = "cube_views" }

[nodes.cylinder_flow]
kind = "flow.area"
inputs = { track = "cylinder_track", orientations = "cylinder_orient", mesh = "cylinder.mesh", views = "cylinder_views" }

[nodes.report]
kind = "report.validation"
inputs = { cube_tumble_truth = "cube_tumble.truth", cube_orientations = "cube_orient", cube_orientations_paper = "cube_orient_paper", cube_flow = "cube_flow", cube_flow_paper = "cube_flow_paper", cylinder_tumble_truth = "cylinder_tumble.truth", cylinder_orientations = "cylinder_orient", cylinder_flow = "cylinder_flow" }
"#;

#[test]
fn tumbling_cube_and_cylinder_meet_the_orientation_and_flow_area_targets() {
    let p = Project::new();
    p.write("p.toml", &format!("{CALIBRATION}{PIPELINE}"));
    p.run_ok("p.toml", &["-q"]);
    let r = p.dragflow(&["show", "p.toml", "report", "--out", "out/report"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let v: Value = serde_json::from_str(&p.read("out/report/validation.json")).unwrap();
    for row in v["orientation_table"].as_array().unwrap() {
        eprintln!("{row}");
    }
    let (cube_truth, cyl_truth) = (
        rows(&p, "cube_tumble.truth"),
        rows(&p, "cylinder_tumble.truth"),
    );
    let (cube_o, cube_paper, cyl_o) = (
        rows(&p, "cube_orient"),
        rows(&p, "cube_orient_paper"),
        rows(&p, "cylinder_orient"),
    );
    // Recomputed from the tables, independently of the report.
    let (cube_err, cube_n) = orientation_from_tables(&cube_o, &cube_truth, true);
    let (cyl_err, cyl_n) = orientation_from_tables(&cyl_o, &cyl_truth, false);
    let (paper_err, _) = orientation_from_tables(&cube_paper, &cube_truth, true);
    let cube_flow = flow_from_tables(&rows(&p, "cube_flow"), &cube_truth, "flow_area_m2");
    let cyl_flow = flow_from_tables(&rows(&p, "cylinder_flow"), &cyl_truth, "flow_area_m2");
    let paper_flow = flow_from_tables(
        &rows(&p, "cube_flow_paper"),
        &cube_truth,
        "flow_area_paper_m2",
    );
    eprintln!(
        "refined: cube {cube_err:.2}° ({cube_n} frames), cylinder axis {cyl_err:.2}° ({cyl_n} frames); paper (cube) {paper_err:.2}°; \
         flow area cube {cube_flow:.2} %, cylinder {cyl_flow:.2} %, paper (cube, eq. 8) {paper_flow:.2} %"
    );
    assert!(cube_err < CUBE_ORIENTATION_MEDIAN_DEG, "{cube_err}°");
    assert!(cyl_err < CYLINDER_ORIENTATION_MEDIAN_DEG, "{cyl_err}°");
    assert!(cube_flow < CUBE_FLOW_AREA_MEDIAN_PCT, "{cube_flow} %");
    assert!(cyl_flow < CYLINDER_FLOW_AREA_MEDIAN_PCT, "{cyl_flow} %");
    // Silhouettes cut by match.silhouettes give the orientations the matcher's own cut
    // gives, to the bit, for both methods (the paper's reads the left camera's only).
    for (own, shared) in [
        ("cube_orient", "cube_orient_cut"),
        ("cube_orient_paper", "cube_orient_paper_cut"),
    ] {
        rows(&p, shared);
        let bytes =
            |id: &str| std::fs::read(p.path().join(format!("out/{id}/table.parquet"))).unwrap();
        assert!(bytes(own) == bytes(shared), "{own} and {shared} differ");
    }
    // Every valid frame of the tracks is matched (none skipped silently).
    let valid = |id: &str| rows(&p, id).iter().filter(|r| r["valid"] == "true").count();
    assert_eq!(cube_n, valid("cube_track"));
    assert_eq!(cyl_n, valid("cylinder_track"));
    assert!(cube_n > 60 && cyl_n > 60, "{cube_n} {cyl_n}");
    // The ambiguity flag marks few frames, and the frames it marks are the doubtful
    // ones: their flow areas are further off than the others'.
    let (mut flagged, mut clear) = (Vec::new(), Vec::new());
    for (orient, flow, truth) in [
        (&cube_o, "cube_flow", &cube_truth),
        (&cyl_o, "cylinder_flow", &cyl_truth),
    ] {
        let amb: BTreeMap<String, bool> = orient
            .iter()
            .map(|r| (r["frame"].clone(), r["ambiguous"] == "true"))
            .collect();
        for (frame, e) in flow_errors(&rows(&p, flow), truth, "flow_area_m2") {
            if amb[&frame] {
                flagged.push(e)
            } else {
                clear.push(e)
            }
        }
    }
    eprintln!(
        "ambiguous: {} of {} frames, flow-area error median {:.2} % (the others {:.2} %)",
        flagged.len(),
        flagged.len() + clear.len(),
        if flagged.is_empty() {
            f64::NAN
        } else {
            median(flagged.clone())
        },
        median(clear.clone())
    );
    assert!(
        flagged.len() * 100 <= 7 * (flagged.len() + clear.len()),
        "{} of {} frames ambiguous",
        flagged.len(),
        flagged.len() + clear.len()
    );
    common::figures::record(
        "matching_seeds_41_42",
        &serde_json::json!({
            "cube_seed": 41,
            "cylinder_seed": 42,
            "calibration_views": 14,
            "cube_orientation_median_deg": cube_err,
            "cube_frames": cube_n,
            "cylinder_orientation_median_deg": cyl_err,
            "cylinder_frames": cyl_n,
            "cube_orientation_median_deg_paper": paper_err,
            "cube_flow_area_median_pct": cube_flow,
            "cylinder_flow_area_median_pct": cyl_flow,
            "cube_flow_area_eq8_median_pct_paper": paper_flow,
            "ambiguous_frames": flagged.len(),
            "frames": flagged.len() + clear.len(),
        }),
    );
    // The report says the same: worst shape, and the paper's figure beside it.
    let close = |key: &str, want: f64| {
        let got = v[key].as_f64().unwrap_or(f64::NAN);
        assert!(
            (got - want).abs() < 1e-9,
            "{key}: report {got}, tables {want}"
        );
    };
    close("orientation_median_err_deg", cube_err.max(cyl_err));
    close("orientation_median_err_deg_paper", paper_err);
    close("flow_area_median_err_pct", cube_flow.max(cyl_flow));
    close("flow_area_median_err_pct_paper", paper_flow);
    assert_eq!(v["matched_frames"].as_u64(), Some((cube_n + cyl_n) as u64));
    // The refined matcher finds what the paper's does not.
    assert!(
        paper_err > 14.0 * cube_err,
        "paper {paper_err}° vs refined {cube_err}°"
    );
    assert!(
        paper_flow > cube_flow,
        "paper {paper_flow} % vs refined {cube_flow} %"
    );

    // A new bank size reruns the bank and what depends on it, nothing else.
    let r = p.run_ok("p.toml", &["--set", "cube_views.views=500"]);
    assert_eq!(
        sorted(
            &r.with_status("ran")
                .iter()
                .map(String::as_str)
                .collect::<Vec<_>>()
        ),
        sorted(&[
            "cube_views",
            "cube_orient",
            "cube_orient_paper",
            "cube_orient_cut",
            "cube_orient_paper_cut",
            "cube_flow",
            "cube_flow_paper",
            "report"
        ])
    );
    // The silhouettes do not depend on the bank: they are not cut again.
    let cached = r.with_status("cached");
    assert!(cached.contains(&"cylinder_orient".to_string()));
    assert!(cached.contains(&"cube_silhouettes".to_string()));

    // Wiring that cannot give orientations is refused, saying why.
    for (inputs, says) in [
        (
            r#"track = "cube_track", frames = "cube_tumble.frames", silhouettes = "cube_silhouettes", calibration = "calib", mesh = "cube.mesh", views = "cube_views""#,
            "both `frames` and `silhouettes` are connected",
        ),
        (
            r#"track = "cube_track", calibration = "calib", mesh = "cube.mesh", views = "cube_views""#,
            "connect `frames` (the silhouettes are cut here) or `silhouettes`",
        ),
        (
            r#"track = "cylinder_track", silhouettes = "cube_silhouettes", calibration = "calib", mesh = "cube.mesh", views = "cube_views""#,
            "silhouettes.bin: cut along another track",
        ),
        (
            r#"track = "cube_track", silhouettes = "cube_silhouettes", calibration = "calib", mesh = "cylinder.mesh", views = "cylinder_views""#,
            "silhouettes.bin: cut for a particle of radius",
        ),
        // The table closes early to set a cut parameter here; `#` comments out the
        // template's closing brace.
        (
            r#"track = "cube_track", silhouettes = "cube_silhouettes", calibration = "calib", mesh = "cube.mesh", views = "cube_views" }
threshold = 55
#"#,
            "set the cut's parameters on the node that cuts",
        ),
    ] {
        p.write(
            "bad.toml",
            &format!(
                "{CALIBRATION}{PIPELINE}\n[nodes.bad]\nkind = \"match.orientation\"\ninputs = {{ {inputs} }}\n"
            ),
        );
        let r = p.dragflow(&["run", "bad.toml", "-q"]);
        assert_ne!(r.code, 0);
        assert!(
            r.stderr.contains("bad") && r.stderr.contains(says),
            "{}",
            r.stderr
        );
    }
}

#[test]
fn view_bank_areas_masks_and_bad_parameters() {
    let p = Project::new();
    let bank = |views: &str, res: &str| {
        format!(
            "[nodes.cube]\nkind = \"synth.shape\"\nshape = \"cube\"\nedge_mm = 20\n\n\
             [nodes.views]\nkind = \"render.views\"\ninputs = {{ mesh = \"cube.mesh\" }}\nviews = {views}\nresolution_px = {res}\n"
        )
    };
    p.write("p.toml", &bank("200", "128"));
    p.run_ok("p.toml", &["-q"]);
    let r = p.dragflow(&["show", "p.toml", "views", "--out", "out/views"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let views = p.csv_rows("out/views/views.csv");
    assert_eq!(views.len(), 200);
    assert_eq!(
        std::fs::read_dir(p.path().join("out/views/masks"))
            .unwrap()
            .count(),
        200
    );
    // A cube's projected area along d is a²(|dx| + |dy| + |dz|) (Cauchy, convex).
    let a2 = 0.02f64.powi(2);
    let mut worst: f64 = 0.0;
    let mut mean = 0.0;
    for r in &views {
        let exact = a2 * (num(r, "dx").abs() + num(r, "dy").abs() + num(r, "dz").abs());
        let dev = (num(r, "area_m2") / exact - 1.0).abs();
        worst = worst.max(dev);
        mean += dev / views.len() as f64;
        // The direction is the Fibonacci point of its index.
        let i: f64 = num(r, "view");
        assert!((num(r, "dz") - (1.0 - (2.0 * i + 1.0) / 200.0)).abs() < 1e-12);
    }
    eprintln!(
        "bank area vs closed form: mean {:.3} %, worst {:.3} %",
        mean * 100.0,
        worst * 100.0
    );
    assert!(mean < 0.004 && worst < 0.02, "mean {mean} worst {worst}");
    // The masks on disk are the pixel counts of the table.
    let png = std::fs::read(p.path().join("out/views/masks/000007.png")).unwrap();
    let img = image::load_from_memory(&png).unwrap().to_luma8();
    let white = img.pixels().filter(|p| p.0[0] != 0).count();
    assert_eq!(white as f64, num(&views[7], "pixels"));

    // N < 20 and a resolution too small are validation errors naming the parameter.
    for (text, param) in [
        (bank("10", "128"), "views"),
        (bank("200", "16"), "resolution_px"),
    ] {
        p.write("bad.toml", &text);
        let r = p.dragflow(&["run", "bad.toml"]);
        assert_eq!(r.code, 2, "{}", r.stderr);
        assert!(r.stderr.contains(param), "{}", r.stderr);
    }
}

/// A foil and a textile piece, tumbling (seeds not in the study's manifests).
const SHEETS: &str = r#"
[nodes.foil]
kind = "synth.shape"
shape = "foil"
mass_g = 0.38
seed = 311

[nodes.textile]
kind = "synth.shape"
shape = "textile"
mass_g = 0.85
seed = 411

[nodes.foil_drop]
kind = "synth.drop"
inputs = { particle = "foil.mesh" }
duration_s = 0.3
tube_m = 3
spin_rps = 3
seed = 4311

[nodes.textile_drop]
kind = "synth.drop"
inputs = { particle = "textile.mesh" }
duration_s = 0.3
tube_m = 3
spin_rps = 3
seed = 5411

[nodes.foil_track]
kind = "track.stereo"
inputs = { frames = "foil_drop.frames", calibration = "calib" }
max_vertical_disparity_px = 20

[nodes.textile_track]
kind = "track.stereo"
inputs = { frames = "textile_drop.frames", calibration = "calib" }
max_vertical_disparity_px = 15

[nodes.foil_views]
kind = "render.views"
inputs = { mesh = "foil.mesh" }
views = 2000

[nodes.textile_views]
kind = "render.views"
inputs = { mesh = "textile.mesh" }
views = 2000

[nodes.foil_orient]
kind = "match.orientation"
inputs = { track = "foil_track", frames = "foil_drop.frames", calibration = "calib", mesh = "foil.mesh", views = "foil_views" }

[nodes.textile_orient]
kind = "match.orientation"
inputs = { track = "textile_track", frames = "textile_drop.frames", calibration = "calib", mesh = "textile.mesh", views = "textile_views" }

[nodes.foil_centre]
kind = "track.centre"
inputs = { track = "foil_track", orientations = "foil_orient" }

[nodes.textile_centre]
kind = "track.centre"
inputs = { track = "textile_track", orientations = "textile_orient" }
"#;

/// RMS position error (m) and mean speed over mean true speed − 1 of a track's valid
/// frames against the truth, and how many frames.
fn track_errors(
    track: &[BTreeMap<String, String>],
    truth: &[BTreeMap<String, String>],
) -> (f64, f64, usize) {
    let by_frame: BTreeMap<&str, &BTreeMap<String, String>> =
        truth.iter().map(|r| (r["frame"].as_str(), r)).collect();
    let (mut se, mut speed, mut speed_true, mut n) = (0.0, 0.0, 0.0, 0usize);
    for r in track.iter().filter(|r| r["valid"] == "true") {
        let t = by_frame[r["frame"].as_str()];
        let v: Vec<f64> = ["vx_mps", "vy_mps", "vz_mps"]
            .iter()
            .map(|c| num(r, c))
            .collect();
        if !v.iter().all(|x| x.is_finite()) {
            continue;
        }
        se += ["x_m", "y_m", "z_m"]
            .iter()
            .map(|c| (num(r, c) - num(t, c)).powi(2))
            .sum::<f64>();
        speed += v.iter().map(|x| x * x).sum::<f64>().sqrt();
        speed_true += ["vx_mps", "vy_mps", "vz_mps"]
            .iter()
            .map(|c| num(t, c).powi(2))
            .sum::<f64>()
            .sqrt();
        n += 1;
    }
    ((se / n as f64).sqrt(), speed / speed_true - 1.0, n)
}

#[test]
fn a_sheets_centre_track_follows_its_centre_where_the_silhouette_centroids_do_not() {
    let p = Project::new();
    p.write("p.toml", &format!("{CALIBRATION}{SHEETS}"));
    p.run_ok("p.toml", &["-q"]);
    for name in ["foil", "textile"] {
        let truth = rows(&p, &format!("{name}_drop.truth"));
        let (c_rms, c_speed, c_n) = track_errors(&rows(&p, &format!("{name}_track")), &truth);
        let centre = rows(&p, &format!("{name}_centre"));
        let (rms, speed, n) = track_errors(&centre, &truth);
        eprintln!(
            "{name}: centroid track {:.2} mm RMS, speed {:+.2} % ({c_n} frames); centre track {:.2} mm RMS, speed {:+.2} % ({n} frames)",
            c_rms * 1e3,
            c_speed * 100.0,
            rms * 1e3,
            speed * 100.0
        );
        // Most matched frames keep a centre; the centre is within 0.65 mm of the true one
        // (1.5 times the foil's 0.43 mm, 2026-12-24; the textile's 0.11 mm), several times
        // closer than the centroids' triangulation.
        assert!(n * 10 >= c_n * 8, "{name}: {n} of {c_n} frames");
        assert!(rms < 0.65e-3, "{name}: centre RMS {rms}");
        assert!(
            rms * 3.0 < c_rms,
            "{name}: centre {rms} vs centroid {c_rms}"
        );
        // −0.13 % (foil) and +0.04 % (textile) today.
        assert!(speed.abs() < 0.002, "{name}: speed {speed}");
        // The centroids stay in the table; frames without a centre say why.
        for r in &centre {
            assert!(r.contains_key("x_centroid_m"));
            if r["valid"] == "false" {
                assert!(!r["reason"].is_empty(), "{r:?}");
            }
        }
    }
}
