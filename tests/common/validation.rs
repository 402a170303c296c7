//! The validation pipeline's figures, recomputed from exported tables and checked
//! against the report's keys and the issues' bounds (shared by the tracking tests, which
//! run it on a second rig, and the study test, which runs the shipped one).

use serde_json::Value;

use super::Project;
use super::orientation::{flow_from_tables, orientation_from_tables, rows_of};

/// Runs `text` as `p.toml` and returns the report's validation.json.
pub fn validation(p: &Project, text: &str) -> Value {
    p.write("p.toml", text);
    p.run_ok("p.toml", &["-q"]);
    report(p, "p.toml", "report")
}

/// validation.json of node `node` of `pipeline` (run before).
pub fn report(p: &Project, pipeline: &str, node: &str) -> Value {
    let dir = format!("out/{node}");
    let r = p.dragflow(&["show", pipeline, node, "--out", &dir]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    serde_json::from_str(&p.read(&format!("{dir}/validation.json"))).unwrap()
}

/// The bounds.
pub const POSITION_DEV_PCT: f64 = 0.3;
pub const TERMINAL_DEV_PCT: f64 = 0.5;
pub const FIT_GAIN: f64 = 5.0;

/// Checks the targets and prints the figures for the closing note.
pub fn assert_targets(label: &str, v: &Value, reference_mps: f64) {
    let pos = v["position_mean_dev_pct"].as_f64().unwrap();
    let term = v["terminal_velocity_dev_pct"].as_f64().unwrap();
    let rms = &v["velocity_rms_error_mps"];
    let (ptv, fit) = (rms["ptv"].as_f64().unwrap(), rms["fit"].as_f64().unwrap());
    eprintln!(
        "{label}: position mean deviation {pos:.4} %, terminal velocity {:.4} m/s vs {:.4} m/s ({term:.4} %, truth {:.4}), \
         velocity RMS error ptv {ptv:.4} m/s, fit {fit:.4} m/s ({:.1}×) over {} frames",
        v["terminal_velocity_mps"].as_f64().unwrap(),
        v["terminal_velocity_reference_mps"].as_f64().unwrap(),
        v["terminal_velocity_truth_mps"].as_f64().unwrap(),
        ptv / fit,
        rms["frames"]
    );
    for row in v["position_table"].as_array().unwrap() {
        eprintln!(
            "  {:>6.0} mm  measured {:>9.2} mm  {:.3} %  ({} of {} frames)",
            row["true_depth_mm"].as_f64().unwrap(),
            row["measured_depth_mm"].as_f64().unwrap_or(f64::NAN),
            row["deviation_pct"].as_f64().unwrap_or(f64::NAN),
            row["valid_frames"],
            row["frames"]
        );
        assert_eq!(
            row["valid_frames"], row["frames"],
            "{label}: every static frame is measured"
        );
    }
    let reference = v["terminal_velocity_reference_mps"].as_f64().unwrap();
    assert!(
        (reference - reference_mps).abs() < 0.005,
        "{label}: reference {reference}"
    );
    assert!(
        pos < POSITION_DEV_PCT,
        "{label}: position deviation {pos} %"
    );
    assert!(
        term < TERMINAL_DEV_PCT,
        "{label}: terminal velocity deviation {term} %"
    );
    assert!(ptv / fit >= FIT_GAIN, "{label}: fit {fit} vs ptv {ptv}");
    assert!(
        rms["frames"].as_u64().unwrap() > 50,
        "{label}: a long enough track"
    );
}

/// The falling sphere's c_D (paper §4.1: 0.48 against 0.47) through the reconstructed
/// ball, recomputed from the exported coefficient and truth tables.
pub fn assert_sphere_drag(p: &Project, pipeline: &str, v: &Value) {
    let coeffs = rows_of(p, pipeline, "sphere_coeffs");
    let truth = rows_of(p, pipeline, "falling.truth");
    let truth_cd: std::collections::BTreeMap<String, f64> = truth
        .iter()
        .map(|r| (r["frame"].clone(), r["cd"].parse().unwrap_or(f64::NAN)))
        .collect();
    let (mut m, mut t) = (Vec::new(), Vec::new());
    for r in coeffs.iter().filter(|r| r["valid"] == "true") {
        m.push(r["cd"].parse::<f64>().unwrap());
        t.push(truth_cd[&r["frame"]]);
    }
    let mean = |x: &[f64]| x.iter().sum::<f64>() / x.len() as f64;
    let (cd, cd_true) = (mean(&m), mean(&t));
    let dev = (cd - cd_true).abs() / cd_true * 100.0;
    eprintln!(
        "sphere c_D {cd:.4} against {cd_true:.4} ({dev:.2} %, {} frames)",
        m.len()
    );
    assert!(m.len() > 100, "{}", m.len());
    assert!(dev < 3.0, "sphere c_D {cd} vs {cd_true}");
    let close = |key: &str, want: f64| {
        let got = v[key].as_f64().unwrap_or(f64::NAN);
        assert!(
            (got - want).abs() < 1e-9,
            "{key}: report {got}, tables {want}"
        );
    };
    close("sphere_cd_mean", cd);
    close("sphere_cd_truth", cd_true);
    close("sphere_cd_dev_pct", dev);
    assert_eq!(v["sphere_cd_frames"].as_u64(), Some(m.len() as u64));
}

/// Orientation and flow area of the tumbling cube and cylinder (bounds of the matching
/// issue: median < 5°, < 3 %), also through the reconstructed cube, recomputed from the
/// exported tables and compared with the report's keys.
pub fn assert_orientation(p: &Project, pipeline: &str, v: &Value) {
    let cube_truth = rows_of(p, pipeline, "cube_tumble.truth");
    let cyl_truth = rows_of(p, pipeline, "cylinder_tumble.truth");
    let (cube_err, _) =
        orientation_from_tables(&rows_of(p, pipeline, "cube_orient"), &cube_truth, true);
    let (cyl_err, _) =
        orientation_from_tables(&rows_of(p, pipeline, "cylinder_orient"), &cyl_truth, false);
    let flow = |id: &str, truth| flow_from_tables(&rows_of(p, pipeline, id), truth, "flow_area_m2");
    let (cube_flow, cyl_flow) = (
        flow("cube_flow", &cube_truth),
        flow("cylinder_flow", &cyl_truth),
    );
    let recon = flow("cube_flow_reconstructed", &cube_truth);
    eprintln!(
        "orientation: cube {cube_err:.2}°, cylinder {cyl_err:.2}°; flow area: cube {cube_flow:.2} %, \
         cylinder {cyl_flow:.2} %, cube through the reconstructed mesh {recon:.2} %"
    );
    assert!(cube_err < 5.0 && cyl_err < 5.0);
    assert!(cube_flow < 3.0 && cyl_flow < 3.0 && recon < 3.0);
    let close = |key: &str, want: f64| {
        let got = v[key].as_f64().unwrap_or(f64::NAN);
        assert!(
            (got - want).abs() < 1e-9,
            "{key}: report {got}, tables {want}"
        );
    };
    close("orientation_median_err_deg", cube_err.max(cyl_err));
    close("flow_area_median_err_pct", cube_flow.max(cyl_flow));
    close("flow_area_median_err_pct_reconstructed", recon);
    // The sweep over bank sizes covers both shapes: every size has a figure.
    let sweep = v["orientation_err_vs_views"].as_object().unwrap();
    let sizes: Vec<&str> = sweep.keys().map(String::as_str).collect();
    assert_eq!(sizes, ["100", "10000", "2000", "500"]);
    assert!(
        sweep.values().all(|e| e.as_f64().is_some_and(|e| e < 5.0)),
        "{sweep:?}"
    );
    // The reconstructed mesh was drawn from a simplified copy within the 0.2 % bound.
    let r = p.dragflow(&[
        "show",
        pipeline,
        "cube_views_reconstructed",
        "--out",
        "out/recon_views",
    ]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let bank: Value = serde_json::from_str(&p.read("out/recon_views/bank.json")).unwrap();
    let s = &bank["simplification"];
    assert!(s["max_area_error_pct"].as_f64().unwrap() <= 0.2, "{s}");
    assert!(
        s["faces"].as_u64().unwrap() * 20 < s["faces_full"].as_u64().unwrap(),
        "{s}"
    );
}

/// Table 1 through the photogrammetry chain: the bounds for the cube (area
/// 1 %, inertia 1.5 %, volume 1 %), and the bounds stated for the sphere and the foil.
pub fn assert_geometry(v: &Value) {
    for row in v["geometry_table"].as_array().unwrap() {
        eprintln!(
            "  {:<6} {:<14} model {:>10.3}  actual {:>10.3} {:<11} {:+.3} %",
            row["particle"].as_str().unwrap(),
            row["quantity"].as_str().unwrap(),
            row["model"].as_f64().unwrap(),
            row["actual"].as_f64().unwrap(),
            row["unit"].as_str().unwrap(),
            row["deviation_pct"].as_f64().unwrap()
        );
    }
    let key = |k: &str| {
        v[k].as_f64()
            .unwrap_or_else(|| panic!("validation.json lacks {k}"))
    };
    let bounds = [
        ("cube", 1.0, 1.0, 1.5),
        ("sphere", 0.5, 0.1, 0.1),
        ("foil", 1.5, 1.5, 2.0),
    ];
    for (name, area, volume, inertia) in bounds {
        let (a, vol, i) = (
            key(&format!("{name}_area_dev_pct")),
            key(&format!("{name}_volume_dev_pct")),
            key(&format!("{name}_inertia_dev_pct_max")),
        );
        eprintln!("{name}: area {a:.3} %, volume {vol:.4} %, inertia (worst) {i:.3} %");
        assert!(a < area, "{name} area {a} %");
        assert!(vol < volume, "{name} volume {vol} %");
        assert!(i < inertia, "{name} inertia {i} %");
    }
    // The cube's row of Table 1: 2400 mm², 16.33e-9 kg·m².
    let table = v["geometry_table"].as_array().unwrap();
    let cube_area = table
        .iter()
        .find(|r| r["particle"] == "cube" && r["quantity"] == "surface area")
        .unwrap();
    assert!((cube_area["actual"].as_f64().unwrap() - 2400.0).abs() < 1e-6);
    let ixx = table
        .iter()
        .find(|r| r["particle"] == "cube" && r["quantity"] == "inertia Ixx")
        .unwrap();
    assert!((ixx["actual"].as_f64().unwrap() - 16.333).abs() < 0.001);
}
