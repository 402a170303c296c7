//! The validation pipeline's figures, recomputed from exported tables and checked
//! against the report's keys and the issues' bounds (shared by the tracking tests, which
//! run it on a second rig, and the study test, which runs the shipped one).

use serde_json::Value;

use super::Project;
use super::orientation::{flow_from_tables, num, orientation_from_tables, rows_of};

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

/// The tracking issue's bound on the position deviation, for scenes the defaults were not
/// chosen on (tests/tracking.rs's perturbed scenes, whose figures reach 0.25 %).
pub const POSITION_DEV_PCT: f64 = 0.3;

/// Bounds of `assert_targets` for one rig: each at most 1.5 times what the rig achieves
/// (its caller says the figures and their date).
pub struct TrackingBounds {
    /// Mean position deviation over the depths, %.
    pub position_pct: f64,
    /// Terminal velocity against the reference and against the simulated velocity, %.
    pub terminal_pct: f64,
    /// The least ratio of eq. 7's RMS velocity error to the fit's.
    pub fit_gain: f64,
}

/// `report.validation`'s defaults, which both validation pipelines use: the part of
/// the drop used, air density and gravity (the simulator's too).
const MAX_DEPTH_M: f64 = 2.0;
const RHO_AIR: f64 = 1.204;
const G: f64 = 9.81;

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

fn close(v: &Value, key: &str, want: f64) {
    let got = v[key].as_f64().unwrap_or(f64::NAN);
    assert!(
        (got - want).abs() <= 1e-9 * want.abs().max(1.0),
        "{key}: report {got}, tables {want}"
    );
}

/// The static sphere's figures recomputed from the exported track (`track_id`) and
/// truth (`truth_id`) tables: (mean deviation over depths in %, depths, depths without
/// a valid frame).
pub fn position_from_tables(
    p: &Project,
    pipeline: &str,
    track_id: &str,
    truth_id: &str,
) -> (f64, usize, usize) {
    let truth = rows_of(p, pipeline, truth_id);
    let track = rows_of(p, pipeline, track_id);
    let depth_of: std::collections::BTreeMap<&str, f64> = truth
        .iter()
        .map(|r| (r["frame"].as_str(), num(r, "y_m")))
        .collect();
    // depth in µm -> (true depth, valid measurements)
    let mut depths: std::collections::BTreeMap<i64, (f64, Vec<f64>)> = truth
        .iter()
        .map(|r| {
            (
                (num(r, "y_m") * 1e6).round() as i64,
                (num(r, "y_m"), Vec::new()),
            )
        })
        .collect();
    for r in track.iter().filter(|r| r["valid"] == "true") {
        let (Some(&t), y) = (depth_of.get(r["frame"].as_str()), num(r, "y_m")) else {
            continue;
        };
        if y.is_finite() {
            depths
                .get_mut(&((t * 1e6).round() as i64))
                .unwrap()
                .1
                .push(y);
        }
    }
    let devs: Vec<f64> = depths
        .values()
        .filter(|(_, m)| !m.is_empty())
        .map(|(t, m)| (mean(m) - t).abs() / t * 100.0)
        .collect();
    (mean(&devs), depths.len(), depths.len() - devs.len())
}

/// The falling sphere's figures recomputed from the exported `track_falling` and
/// `falling.truth` tables: the truth's frames within 2 m, the mean fitted v_y over those
/// with one, the reference √(2mg/(ρ·A·c_D)) with A·c_D the truth's over the same
/// frames, and the RMS velocity errors.
struct VelocityFigures {
    measured: f64,
    truth: f64,
    reference: f64,
    frames: usize,
    skipped: usize,
    rms_fit: f64,
    rms_ptv: f64,
    rms_frames: usize,
}

fn velocity_from_tables(p: &Project, pipeline: &str, mass_kg: f64) -> VelocityFigures {
    let truth = rows_of(p, pipeline, "falling.truth");
    let track = rows_of(p, pipeline, "track_falling");
    let by_frame: std::collections::BTreeMap<&str, &std::collections::BTreeMap<String, String>> =
        track.iter().map(|r| (r["frame"].as_str(), r)).collect();
    let in_range: Vec<_> = truth
        .iter()
        .filter(|t| num(t, "y_m") <= MAX_DEPTH_M)
        .collect();
    let (mut vy, mut vy_true, mut area_cd) = (Vec::new(), Vec::new(), Vec::new());
    let (mut e_fit, mut e_ptv, mut n) = (0.0, 0.0, 0usize);
    for t in &in_range {
        let Some(r) = by_frame
            .get(t["frame"].as_str())
            .filter(|r| r["valid"] == "true")
        else {
            continue;
        };
        if num(r, "vy_mps").is_finite() {
            vy.push(num(r, "vy_mps"));
            vy_true.push(num(t, "vy_mps"));
            area_cd.push(num(t, "flow_area_m2") * num(t, "cd"));
        }
        let err = |cols: [&str; 3]| {
            (0..3)
                .map(|a| (num(r, cols[a]) - num(t, ["vx_mps", "vy_mps", "vz_mps"][a])).powi(2))
                .sum::<f64>()
        };
        let (ef, ep) = (
            err(["vx_mps", "vy_mps", "vz_mps"]),
            err(["vx_ptv_mps", "vy_ptv_mps", "vz_ptv_mps"]),
        );
        if ef.is_finite() && ep.is_finite() {
            e_fit += ef;
            e_ptv += ep;
            n += 1;
        }
    }
    VelocityFigures {
        measured: mean(&vy),
        truth: mean(&vy_true),
        reference: (2.0 * mass_kg * G / (RHO_AIR * mean(&area_cd))).sqrt(),
        frames: vy.len(),
        skipped: in_range.len() - vy.len(),
        rms_fit: (e_fit / n as f64).sqrt(),
        rms_ptv: (e_ptv / n as f64).sqrt(),
        rms_frames: n,
    }
}

/// Checks the targets on `pipeline` (run before; its report `v`), every figure
/// recomputed from the exported track and truth tables, independently of the report's
/// code, and compared with the report's keys; `mass_kg` is the falling sphere's true
/// mass and `closed_form_mps` √(2mg/(ρ·π r²·c_D)) from its nominal size. Prints the
/// figures and returns them (for common::figures).
pub fn assert_targets(
    label: &str,
    p: &Project,
    pipeline: &str,
    v: &Value,
    mass_kg: f64,
    closed_form_mps: f64,
    bounds: &TrackingBounds,
) -> Value {
    let (pos, depths, missing) =
        position_from_tables(p, pipeline, "track_hanging", "hanging.truth");
    let f = velocity_from_tables(p, pipeline, mass_kg);
    let term = (f.measured - f.reference).abs() / f.reference * 100.0;
    let term_truth = (f.measured - f.truth).abs() / f.truth * 100.0;
    eprintln!(
        "{label}: position mean deviation {pos:.4} % over {depths} depths ({missing} missing), \
         terminal velocity {:.4} m/s vs reference {:.4} m/s ({term:.4} %; closed form {closed_form_mps:.4}) \
         and vs the simulated {:.4} m/s ({term_truth:.4} %), {} frames ({} skipped), velocity RMS error \
         ptv {:.4} m/s, fit {:.4} m/s ({:.1}×) over {} frames",
        f.measured,
        f.reference,
        f.truth,
        f.frames,
        f.skipped,
        f.rms_ptv,
        f.rms_fit,
        f.rms_ptv / f.rms_fit,
        f.rms_frames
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
    }
    // The report says what the tables say.
    close(v, "position_mean_dev_pct", pos);
    assert_eq!(
        v["position_depths_used"].as_u64(),
        Some((depths - missing) as u64)
    );
    assert_eq!(v["position_depths_missing"].as_u64(), Some(missing as u64));
    close(v, "terminal_velocity_mps", f.measured);
    close(v, "terminal_velocity_truth_mps", f.truth);
    close(v, "terminal_velocity_reference_mps", f.reference);
    close(v, "terminal_velocity_dev_pct", term);
    close(v, "terminal_velocity_truth_dev_pct", term_truth);
    assert_eq!(
        v["terminal_velocity_frames"].as_u64(),
        Some(f.frames as u64)
    );
    assert_eq!(
        v["terminal_velocity_frames_skipped"].as_u64(),
        Some(f.skipped as u64)
    );
    let rms = &v["velocity_rms_error_mps"];
    close(rms, "fit", f.rms_fit);
    close(rms, "ptv", f.rms_ptv);
    assert_eq!(rms["frames"].as_u64(), Some(f.rms_frames as u64));
    // The bounds: every depth measured, and the figures within the bounds.
    assert_eq!(
        missing, 0,
        "{label}: a depth without a valid frame fails the check"
    );
    assert!(
        pos < bounds.position_pct,
        "{label}: position deviation {pos} %"
    );
    assert!(
        term < bounds.terminal_pct,
        "{label}: terminal velocity deviation {term} %"
    );
    assert!(
        term_truth < bounds.terminal_pct,
        "{label}: terminal velocity against the simulated {term_truth} %"
    );
    assert!(
        f.rms_ptv / f.rms_fit >= bounds.fit_gain,
        "{label}: fit {} vs ptv {}",
        f.rms_fit,
        f.rms_ptv
    );
    assert!(f.rms_frames > 50, "{label}: a long enough track");
    // The truth's A·c_D is the faceted, rasterised sphere's: within 1 % of the closed form.
    assert!(
        (f.reference / closed_form_mps - 1.0).abs() < 0.01,
        "{label}: reference {} vs closed form {closed_form_mps}",
        f.reference
    );
    serde_json::json!({
        "position_mean_dev_pct": pos,
        "depths": depths,
        "terminal_velocity_mps": f.measured,
        "terminal_velocity_reference_mps": f.reference,
        "terminal_velocity_dev_pct": term,
        "terminal_velocity_truth_dev_pct": term_truth,
        "velocity_rms_error_ptv_mps": f.rms_ptv,
        "velocity_rms_error_fit_mps": f.rms_fit,
    })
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
    // 194 frames and 0.033 % today. The bound is today's figure plus 0.1 point rather
    // than 1.5 times it: the flow area comes from the reconstructed ball, whose area
    // moved by up to 0.1 point between versions of mesh.reconstruct.
    assert!(m.len() > 175, "{}", m.len());
    assert!(dev < 0.13, "sphere c_D {cd} vs {cd_true}");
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
    // 1.5 times today's figures (2026-12-24): cube 1.89°, cylinder 1.10°; flow area cube
    // 0.68 %, cylinder 1.61 %, through the reconstructed cube 0.50 %.
    assert!(cube_err < 2.8 && cyl_err < 1.65, "{cube_err}°, {cyl_err}°");
    assert!(
        cube_flow < 1.0 && cyl_flow < 2.4 && recon < 0.75,
        "{cube_flow} %, {cyl_flow} %, {recon} %"
    );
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
    // The worst bank size today: N = 100, 2.01°.
    assert!(
        sweep.values().all(|e| e.as_f64().is_some_and(|e| e < 3.0)),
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

/// The geometry figures of `name` recomputed from the exported measured geometry
/// (`measured_id`, geometry.json) and the exported true mesh and particle (`truth_id`:
/// mesh.ply, particle.json, through the mass-properties code that its own tests check
/// against closed forms): (area, volume, mass, worst inertia) deviations in %.
fn geometry_from_exports(
    p: &Project,
    pipeline: &str,
    name: &str,
    measured_id: &str,
    truth_id: &str,
) -> [f64; 4] {
    let out = |id: &str| {
        let dir = format!("out/{id}");
        let r = p.dragflow(&["show", pipeline, id, "--out", &dir]);
        assert_eq!(r.code, 0, "{}", r.stderr);
        dir
    };
    let m: Value =
        serde_json::from_str(&p.read(&format!("{}/geometry.json", out(measured_id)))).unwrap();
    let dir = out(truth_id);
    let particle: Value = serde_json::from_str(&p.read(&format!("{dir}/particle.json"))).unwrap();
    let ply = std::fs::read(p.dir.path().join(format!("{dir}/mesh.ply"))).unwrap();
    let mesh = dragflow_nodes::mesh::read_ply(&ply, "mesh.ply").unwrap();
    let mass = particle["mass_kg"].as_f64().unwrap();
    let t = dragflow_nodes::mesh::geometry(&mesh, mass).unwrap();
    let dev = |a: f64, b: f64| (a / b - 1.0).abs() * 100.0;
    let f = |k: &str| m[k].as_f64().unwrap();
    let inertia = if name == "cube" {
        (0..3)
            .map(|k| {
                dev(
                    m["inertia_kg_m2"][k][k].as_f64().unwrap(),
                    t.inertia_kg_m2[k][k],
                )
            })
            .fold(0.0, f64::max)
    } else {
        (0..3)
            .map(|k| {
                dev(
                    m["principal_moments_kg_m2"][k].as_f64().unwrap(),
                    t.principal_moments_kg_m2[k],
                )
            })
            .fold(0.0, f64::max)
    };
    [
        dev(f("area_m2"), t.area_m2),
        dev(f("volume_m3"), t.volume_m3),
        dev(f("mass_kg"), mass),
        inertia,
    ]
}

/// Table 1 through the photogrammetry chain of `pipeline` (validation.toml's ids): the
/// issue's bounds for the cube (area 1 %, inertia 1.5 %, volume 1 %), and the bounds
/// stated for the sphere and the foil; every figure recomputed from the exports.
pub fn assert_geometry(p: &Project, pipeline: &str, v: &Value) {
    for (name, measured, truth) in [
        ("cube", "cube_geometry", "cube"),
        ("sphere", "ball_geometry", "sphere"),
        ("foil", "foil_geometry", "foil"),
    ] {
        let [area, volume, mass, inertia] =
            geometry_from_exports(p, pipeline, name, measured, truth);
        close(v, &format!("{name}_area_dev_pct"), area);
        close(v, &format!("{name}_volume_dev_pct"), volume);
        close(v, &format!("{name}_mass_dev_pct"), mass);
        close(v, &format!("{name}_inertia_dev_pct_max"), inertia);
        // The pipeline weighs each particle at its true mass.
        assert!(mass < 1e-9, "{name}: measured mass {mass} % off the truth");
    }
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
    // At most 1.5 times today's figures (2026-12-24, mesh.reconstruct v5): cube 0.436,
    // 0.0041, 0.023 %; sphere 0.273, 0.0090, 0.0070 %; foil 0.779, 0.767, 1.087 %. Where
    // 1.5 times is within 0.005 points of the figure (the volumes and the sphere's
    // inertia), the figure plus 0.005 points: versions 3 to 5 of mesh.reconstruct moved
    // the volumes by up to 0.003 points.
    let bounds = [
        ("cube", 0.65, 0.0091, 0.035),
        ("sphere", 0.41, 0.014, 0.012),
        ("foil", 1.17, 1.15, 1.63),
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
