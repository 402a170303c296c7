//! Drag and lift coefficients against the simulator's truth, through the binary: a
//! tumbling cube (seed 41) tracked, matched and balanced with the paper's and the full
//! model; the arithmetic recomputed here from the exported tables, the figures against
//! the truth's c_D and c_L, and bad input.

use crate::common;

use std::collections::BTreeMap;

use crate::common::orientation::{median, num, rows};
use crate::common::{CALIBRATION, Project};

const PIPELINE: &str = r#"

[nodes.cube]
kind = "synth.shape"
SHAPE

[nodes.drop]
kind = "synth.drop"
inputs = { particle = "cube.mesh" }
duration_s = 0.3
spin_rps = 3
SEED

[nodes.track]
kind = "track.stereo"
inputs = { frames = "drop.frames", calibration = "calib" }

[nodes.views]
kind = "render.views"
inputs = { mesh = "cube.mesh" }

[nodes.orient]
kind = "match.orientation"
inputs = { track = "track", frames = "drop.frames", calibration = "calib", mesh = "cube.mesh", views = "views" }

[nodes.flow]
kind = "flow.area"
inputs = { track = "track", orientations = "orient", mesh = "cube.mesh", views = "views" }

[nodes.geometry]
kind = "mesh.properties"
inputs = { mesh = "cube.mesh" }
# The weighed mass (the shape's, as the particle manifest would give it).
MASS

[nodes.paper]
kind = "coeffs.force_balance"
inputs = { track = "track", flow = "flow", geometry = "geometry" }

[nodes.full]
kind = "coeffs.force_balance"
inputs = { track = "track", flow = "flow", geometry = "geometry" }
model = "full"
"#;

type Row = BTreeMap<String, String>;

fn by_frame(rows: &[Row]) -> BTreeMap<String, &Row> {
    rows.iter().map(|r| (r["frame"].clone(), r)).collect()
}

/// The pipeline for a shape (`synth.shape` lines), its mass and a drop seed.
fn pipeline(shape: &str, mass_kg: f64, seed: u64) -> String {
    format!("{CALIBRATION}{PIPELINE}")
        .replace("SHAPE", shape)
        .replace("MASS", &format!("mass_g = {}", mass_kg * 1e3))
        .replace("SEED", &format!("seed = {seed}"))
}

// The bounds below are at most 1.5 times what each drop achieves (measured 2026-12-25
// with threshold_method = "auto", the default; tests/baselines/figures/coefficients_*.json
// holds the figures, which the docs print): cube: full c_D 0.0447 of 0.903 (4.95 %), paper
// 0.0437 (4.8 %), full c_L 0.0212; cylinder: full c_D 0.0399 of 0.962 (4.2 %), paper 0.334
// (8.4 times the full balance's), full c_L 0.0454 (paper 0.115); the σ covers 56 % and
// 86 % of the frames at 2σ. (With the paper's fixed 40 DN, 2026-12-24: cube 4.6 %, 4.7 %,
// 0.0196, 62 %; cylinder 3.7 %, 0.0432, 84 %: the cut that follows each region's levels
// moves a little from frame to frame, which the per-frame acceleration sees.)

#[test]
fn coefficients_of_a_tumbling_cube_against_the_truth() {
    // d_v of a 20 mm cube: (6/π)^(1/3) · 20 mm.
    let d_v = (6.0f64 / std::f64::consts::PI).cbrt() * 0.02;
    let f = check(
        "coefficients_cube",
        "shape = \"cube\"\nedge_mm = 20\nmass_g = 0.245",
        41,
        0.245e-3,
        Some(d_v),
    );
    // Near its terminal velocity the cube's balance is almost the paper's.
    assert!(
        f.full_cd < 0.074 * f.truth_cd && f.paper_cd < 0.073 * f.truth_cd,
        "{f:?}"
    );
    assert!(f.full_cl < 0.032, "{f:?}");
    assert!(f.covered > 0.5, "{f:?}");
}

#[test]
fn coefficients_of_a_tumbling_cylinder_against_the_truth() {
    // The default cylinder (a polygon prism: d_v from its geometry).
    let f = check(
        "coefficients_cylinder",
        "shape = \"cylinder\"\nmass_g = 0.3",
        42,
        0.3e-3,
        None,
    );
    // Its drag and lift swing with its orientation (±4 m/s²): the paper's constant-
    // velocity balance is far off, the full balance follows.
    assert!(f.full_cd < 0.063 * f.truth_cd, "{f:?}");
    assert!(f.paper_cd > 5.6 * f.full_cd, "{f:?}");
    assert!(f.full_cl < 0.068 && f.full_cl < f.paper_cl, "{f:?}");
    assert!(f.covered > 0.75, "{f:?}");
}

/// Median errors of one drop.
#[derive(Debug)]
struct Figures {
    truth_cd: f64,
    full_cd: f64,
    full_cl: f64,
    paper_cd: f64,
    paper_cl: f64,
    /// Share of the frames whose |Δc_D| is under 2σ (the node's σ).
    covered: f64,
}

/// Runs the pipeline for a shape, checks the arithmetic and the σ, records the figures
/// under `name` (common::figures) and returns them. `d_v`: the closed form where there is
/// one, else the geometry's.
fn check(name: &str, shape: &str, seed: u64, mass: f64, d_v: Option<f64>) -> Figures {
    let p = Project::new();
    p.write("p.toml", &pipeline(shape, mass, seed));
    p.run_ok("p.toml", &["-q"]);
    let r = p.dragflow(&["show", "p.toml", "geometry", "--out", "out/geometry"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let geometry: serde_json::Value =
        serde_json::from_str(&p.read("out/geometry/geometry.json")).unwrap();
    assert!((geometry["mass_kg"].as_f64().unwrap() - mass).abs() < 1e-12);
    let geometry_d_v = geometry["d_v_m"].as_f64().unwrap();
    if let Some(d) = d_v {
        assert!(
            (geometry_d_v / d - 1.0).abs() < 1e-9,
            "{geometry_d_v} vs {d}"
        );
    }
    let d_v = geometry_d_v;
    let (track, flow, truth) = (rows(&p, "track"), rows(&p, "flow"), rows(&p, "drop.truth"));
    let (paper, full) = (rows(&p, "paper"), rows(&p, "full"));
    let (track_f, flow_f, truth_f) = (by_frame(&track), by_frame(&flow), by_frame(&truth));
    let (rho, g) = (1.204, 9.81);

    // The paper's arithmetic (eqs. 9–13), recomputed here from the track and flow tables.
    let mut checked = 0;
    for r in paper.iter().filter(|r| r["valid"] == "true") {
        let (t, f) = (track_f[&r["frame"]], flow_f[&r["frame"]]);
        let v = [num(t, "vx_mps"), num(t, "vy_mps"), num(t, "vz_mps")];
        let speed = v.iter().map(|c| c * c).sum::<f64>().sqrt();
        let alpha = (v[1].abs() / speed).asin();
        let q = 0.5 * rho * speed * speed * num(f, "flow_area_m2");
        let (cd, cl) = (mass * g * alpha.sin() / q, mass * g * alpha.cos() / q);
        assert!(
            (num(r, "cd") - cd).abs() < 1e-9 * cd,
            "frame {}",
            r["frame"]
        );
        assert!(
            (num(r, "cl") - cl).abs() < 1e-9 * cd.max(cl),
            "frame {}",
            r["frame"]
        );
        assert!((num(r, "alpha_deg") - alpha.to_degrees()).abs() < 1e-9);
        let re = rho * speed * d_v / 1.813e-5;
        assert!(
            (num(r, "re") / re - 1.0).abs() < 1e-6,
            "{} vs {re}",
            num(r, "re")
        );
        checked += 1;
    }
    // Every frame with a flow area has coefficients, and no other.
    let with_flow = flow.iter().filter(|r| r["valid"] == "true").count();
    assert_eq!(checked, with_flow);
    assert!(checked > 60, "{checked}");

    // Against the truth's c_D and c_L (on the true flow area).
    let errors = |table: &[Row], col: &str| -> Vec<f64> {
        table
            .iter()
            .filter(|r| r["valid"] == "true")
            .map(|r| {
                let t = truth_f[&r["frame"]];
                (num(r, col) - num(t, col)).abs()
            })
            .collect()
    };
    let truth_cd = median(truth.iter().map(|r| num(r, "cd")).collect());
    let (full_cd, full_cl) = (median(errors(&full, "cd")), median(errors(&full, "cl")));
    let (paper_cd, paper_cl) = (median(errors(&paper, "cd")), median(errors(&paper, "cl")));
    // The σ the node gives covers the errors: the share of |error| < 2σ.
    let covered = full
        .iter()
        .filter(|r| r["valid"] == "true")
        .filter(|r| {
            (num(r, "cd") - num(truth_f[&r["frame"]], "cd")).abs() < 2.0 * num(r, "sigma_cd")
        })
        .count() as f64
        / full.iter().filter(|r| r["valid"] == "true").count() as f64;
    eprintln!(
        "{shape:?} seed {seed}: median |c_D − truth| (truth median {truth_cd:.3}): full {full_cd:.4}, paper {paper_cd:.4}; \
         |c_L − truth|: full {full_cl:.4}, paper {paper_cl:.4}; |Δc_D| < 2σ on {:.0} % of frames",
        covered * 100.0
    );
    common::figures::record(
        name,
        &serde_json::json!({
            "seed": seed,
            "frames": checked,
            "truth_cd_median": truth_cd,
            "full_cd_median_abs_err": full_cd,
            "full_cl_median_abs_err": full_cl,
            "paper_cd_median_abs_err": paper_cd,
            "paper_cl_median_abs_err": paper_cl,
            "full_cd_within_2sigma": covered,
        }),
    );
    Figures {
        truth_cd,
        full_cd,
        full_cl,
        paper_cd,
        paper_cl,
        covered,
    }
}

#[test]
fn bad_coefficient_parameters_are_refused() {
    let p = Project::new();
    for (param, value) in [
        ("model", "\"newton\""),
        ("air_density_kg_m3", "-1.0"),
        ("accel_half_window_s", "0.0"),
    ] {
        let base = pipeline("shape = \"cube\"", 0.245e-3, 1);
        let text = format!(
            "{base}\n[nodes.bad]\nkind = \"coeffs.force_balance\"\ninputs = {{ track = \"track\", flow = \"flow\", geometry = \"geometry\" }}\n{param} = {value}\n"
        );
        p.write("bad.toml", &text);
        let r = p.dragflow(&["plan", "bad.toml"]);
        assert_eq!(r.code, 2, "{param}: {}", r.stderr);
        assert!(r.stderr.contains(param), "{}", r.stderr);
    }
}

/// Two drops of the cube, fanned out, gathered by `coeffs.distributions`.
const TWO_DROPS: &str = r#"
[items.drop]
values = ["41", "43"]

[nodes.cube]
kind = "synth.shape"
shape = "cube"
edge_mm = 20
mass_g = 0.245

[nodes.drop]
kind = "synth.drop"
foreach = "drop"
inputs = { particle = "cube.mesh" }
duration_s = 0.2
spin_rps = 3
seed = "${drop.key}"

[nodes.track]
kind = "track.stereo"
foreach = "drop"
inputs = { frames = "drop.frames", calibration = "calib" }

[nodes.views]
kind = "render.views"
inputs = { mesh = "cube.mesh" }

[nodes.orient]
kind = "match.orientation"
foreach = "drop"
inputs = { track = "track", frames = "drop.frames", calibration = "calib", mesh = "cube.mesh", views = "views" }

[nodes.flow]
kind = "flow.area"
foreach = "drop"
inputs = { track = "track", orientations = "orient", mesh = "cube.mesh", views = "views" }

[nodes.geometry]
kind = "mesh.properties"
inputs = { mesh = "cube.mesh" }
# The cube's weighed mass (synth.shape's 20 mm cube).
mass_g = 0.245

[nodes.coeffs]
kind = "coeffs.force_balance"
foreach = "drop"
inputs = { track = "track", flow = "flow", geometry = "geometry" }
fraction = "cubes"

[nodes.dist]
kind = "coeffs.distributions"
inputs = { coefficients = "coeffs" }
cd_bins = [0.0, 0.5, 0.8, 0.9, 1.0, 1.2, 2.0]
"#;

/// Linear-interpolation quantile of sorted values (numpy's default, Polars' `linear`).
fn quantile(sorted: &[f64], q: f64) -> f64 {
    let h = q * (sorted.len() - 1) as f64;
    let (lo, hi) = (h.floor() as usize, h.ceil() as usize);
    sorted[lo] + (h - lo as f64) * (sorted[hi] - sorted[lo])
}

#[test]
fn distributions_of_two_drops_recomputed_from_the_coefficients() {
    let p = Project::new();
    p.write("p.toml", &format!("{TWO_DROPS}{CALIBRATION}"));
    p.run_ok("p.toml", &["-q"]);
    let r = p.dragflow(&["show", "p.toml", "dist", "--out", "out/dist"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    // The coefficient tables of both drops, read back independently.
    let mut all: Vec<(String, f64, f64)> = Vec::new(); // particle, cd, cl
    for key in ["41", "43"] {
        let id = format!("coeffs[drop={key}]");
        for row in rows(&p, &id).iter().filter(|r| r["valid"] == "true") {
            assert_eq!(row["fraction"], "cubes");
            all.push((key.to_string(), num(row, "cd"), num(row, "cl")));
        }
    }
    assert!(all.len() > 80, "{}", all.len());
    // The quartile rule over the fraction, on c_D and on c_L.
    let fence = |i: usize| {
        let mut v: Vec<f64> = all.iter().map(|r| if i == 0 { r.1 } else { r.2 }).collect();
        v.sort_by(f64::total_cmp);
        let (q1, q3) = (quantile(&v, 0.25), quantile(&v, 0.75));
        (q1 - 1.5 * (q3 - q1), q3 + 1.5 * (q3 - q1))
    };
    let (fd, fl) = (fence(0), fence(1));
    let kept = |r: &(String, f64, f64)| r.1 >= fd.0 && r.1 <= fd.1 && r.2 >= fl.0 && r.2 <= fl.1;
    let out_rows = p.csv_rows("out/dist/rows.csv");
    assert_eq!(out_rows.len(), all.len());
    let flagged = out_rows.iter().filter(|r| r["outlier"] == "true").count();
    assert_eq!(flagged, all.iter().filter(|r| !kept(r)).count());
    // Per particle: n, mean and median of c_D over the kept rows.
    let particles = p.csv_rows("out/dist/particles.csv");
    assert_eq!(particles.len(), 2);
    for row in &particles {
        let mut v: Vec<f64> = all
            .iter()
            .filter(|r| r.0 == row["particle"] && kept(r))
            .map(|r| r.1)
            .collect();
        v.sort_by(f64::total_cmp);
        let mean = v.iter().sum::<f64>() / v.len() as f64;
        assert_eq!(num(row, "n") as usize, v.len());
        assert!((num(row, "cd_mean") - mean).abs() < 1e-9, "{row:?}");
        assert!((num(row, "cd_median") - quantile(&v, 0.5)).abs() < 1e-9);
        assert!((num(row, "cd_q1") - quantile(&v, 0.25)).abs() < 1e-9);
        assert!(
            num(row, "cd_mean_lo") < mean && mean < num(row, "cd_mean_hi"),
            "{row:?}"
        );
    }
    // Per fraction, and the histogram counts every kept row once.
    let fractions = p.csv_rows("out/dist/fractions.csv");
    assert_eq!(fractions.len(), 1);
    let n_kept = all.iter().filter(|r| kept(r)).count();
    assert_eq!(num(&fractions[0], "n") as usize, n_kept);
    assert_eq!(num(&fractions[0], "n_particles"), 2.0);
    let hist = p.csv_rows("out/dist/histograms.csv");
    let cd_bins: Vec<_> = hist.iter().filter(|r| r["metric"] == "cd").collect();
    assert_eq!(cd_bins.len(), 6);
    let inside = all
        .iter()
        .filter(|r| kept(r) && r.1 >= 0.0 && r.1 <= 2.0)
        .count();
    assert_eq!(
        cd_bins
            .iter()
            .map(|r| num(r, "count") as usize)
            .sum::<usize>(),
        inside
    );
    eprintln!(
        "two drops: {} rows, {flagged} outliers; c_D per particle {} / {}, fraction {} [{}, {}]",
        all.len(),
        particles[0]["cd_mean"],
        particles[1]["cd_mean"],
        fractions[0]["cd_mean"],
        fractions[0]["cd_mean_lo"],
        fractions[0]["cd_mean_hi"]
    );
    // Byte-identical when run again from scratch (seeded bootstrap, sorted rows).
    let again = Project::new();
    again.write("p.toml", &format!("{TWO_DROPS}{CALIBRATION}"));
    again.run_ok("p.toml", &["-q"]);
    let r = again.dragflow(&["show", "p.toml", "dist", "--out", "out/dist"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    for f in [
        "rows.csv",
        "particles.csv",
        "fractions.csv",
        "histograms.csv",
    ] {
        assert_eq!(
            p.read(&format!("out/dist/{f}")),
            again.read(&format!("out/dist/{f}")),
            "{f}"
        );
    }
}
