//! The study as users run it: `pipelines/study.toml` with its shipped manifests, from
//! simulated recordings to the report. Its figures are recomputed here from the exported
//! tables and compared with the simulator's truth (which the study never reads); the
//! report page is opened in headless Chromium; `pipelines/validation.toml`, which
//! includes the study, reuses every study instance and its figures (the paper's
//! accuracy checks and the fraction table) are checked against the same recomputation;
//! and the reruns after a parameter or a manifest change are checked to touch only what
//! depends on the change.

use crate::common;

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use crate::common::validation::{
    TrackingBounds, assert_geometry, assert_orientation, assert_sphere_drag, assert_targets, report,
};
use crate::common::{Project, copy_dir};

type Row = BTreeMap<String, String>;

fn num(r: &Row, c: &str) -> f64 {
    r.get(c)
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("column {c} in {r:?}"))
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

/// The study's pipeline and manifests in a fresh project directory.
fn study_project() -> Project {
    let p = Project::new();
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("pipelines");
    for f in ["study.toml", "measure.toml"] {
        p.write(f, &std::fs::read_to_string(root.join(f)).unwrap());
    }
    for f in ["particles.csv", "drops.csv"] {
        p.write(
            &format!("study/{f}"),
            &std::fs::read_to_string(root.join("study").join(f)).unwrap(),
        );
    }
    p
}

/// Ids of the instances a `run --json` reported with `status`.
fn ran(r: &common::Run) -> BTreeSet<String> {
    r.with_status("ran").into_iter().collect()
}

#[test]
fn the_study_measures_every_fraction_and_reruns_only_what_changed() {
    let p = study_project();
    let first = p.run_ok("study.toml", &["-q"]);
    assert!(first.with_status("failed").is_empty());
    let particles = p.csv_rows("study/particles.csv");
    let drops = p.csv_rows("study/drops.csv");

    // ---- the figures, recomputed from the exported tables -----------------------------
    let r = p.dragflow(&["show", "study.toml", "distributions", "--out", "out/dist"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let rows = p.csv_rows("out/dist/rows.csv");
    let fractions = p.csv_rows("out/dist/fractions.csv");
    let fraction_of: BTreeMap<String, String> = particles
        .iter()
        .map(|r| (r["particle"].clone(), r["fraction"].clone()))
        .collect();
    // The truth of each drop, by frame.
    let mut truth: BTreeMap<(String, String), Row> = BTreeMap::new();
    for d in &drops {
        let id = format!("fall[drop={}]", d["drop"]);
        let dir = format!("out/truth/{}", d["drop"]);
        let r = p.dragflow(&["show", "study.toml", &format!("{id}.truth"), "--out", &dir]);
        assert_eq!(r.code, 0, "{}", r.stderr);
        for t in p.csv_rows(&format!("{dir}/table.csv")) {
            truth.insert((d["particle"].clone(), t["frame"].clone()), t);
        }
    }
    // Bounds per fraction on |mean − true mean| (%), c_D and c_L, and the least kept
    // frames. Measured on 2026-12-25 (threshold_method = "auto", the default since then;
    // mesh.reconstruct v5, match.orientation v5; the golden outputs in tests/baselines/study
    // hold the figures to the bit):
    //   c_D: plastics 2.74, cardboard 1.26, foils 1.08, textiles 0.21 %;
    //   c_L: plastics 1.78, cardboard 2.97, foils 0.53, textiles 2.98 %;
    //   kept frames: model 287, plastics 214, cardboard 170, foils 95, textiles 169.
    // (With the paper's fixed 40 DN, the validation's `_fixed` twins: c_D 2.77, 1.28, 1.12,
    // 0.16 %, c_L 1.76, 3.01, 0.81, 4.83 %, foils 99 frames.)
    // A bound is 1.5 times its figure, or the figure plus half a point where that is
    // more: these means move by about half a point whenever the meshes change
    // (mesh.reconstruct v3, v4, v5 gave textiles' c_L 4.72, 4.32, 4.83 %), so a tighter
    // bound would fail on a change that is no regression of the method. The frames are
    // today's less 10 %. The model fraction's c_L is left out: the sphere's and the
    // cube's true lift is ~0.
    let bounds: BTreeMap<&str, (f64, Option<f64>, usize)> = [
        ("model", (0.5, None, 258)),
        ("plastics", (4.1, Some(2.7), 193)),
        ("cardboard", (1.9, Some(4.5), 153)),
        ("foils", (1.6, Some(1.1), 85)),
        ("textiles", (0.71, Some(4.5), 152)),
    ]
    .into();
    // Kept frames per particle, today's less 10 % (one kept frame would do otherwise):
    // c01 76, c02 94, f01 34, f02 61, cube 95, cylinder 87, sphere 105, p01 106, p02 108,
    // t01 80, t02 89.
    let min_frames: BTreeMap<&str, usize> = [
        ("c01", 68),
        ("c02", 85),
        ("f01", 31),
        ("f02", 55),
        ("cube", 86),
        ("cylinder", 78),
        ("sphere", 95),
        ("p01", 95),
        ("p02", 97),
        ("t01", 72),
        ("t02", 80),
    ]
    .into();
    let mut worst_cd: f64 = 0.0;
    let mut worst_cl: f64 = 0.0;
    // fraction -> (frames, c_D, true c_D, c_L, true c_L, v_y), for the validation below.
    let mut recomputed: BTreeMap<String, [f64; 6]> = BTreeMap::new();
    for f in &fractions {
        let name = &f["fraction"];
        let kept: Vec<&Row> = rows
            .iter()
            .filter(|r| &r["fraction"] == name && r["outlier"] == "false")
            .collect();
        assert!(!kept.is_empty(), "{name}");
        // Every particle of the fraction contributes, with about today's frames.
        for (pa, fr) in &fraction_of {
            if fr == name {
                let n = kept.iter().filter(|r| &r["particle"] == pa).count();
                let least = min_frames[pa.as_str()];
                assert!(
                    n >= least,
                    "{pa}: {n} kept frames, today's less 10 % is {least}"
                );
            }
        }
        let cd: Vec<f64> = kept.iter().map(|r| num(r, "cd")).collect();
        let cl: Vec<f64> = kept.iter().map(|r| num(r, "cl")).collect();
        assert!((mean(&cd) - num(f, "cd_mean")).abs() < 1e-9 * mean(&cd));
        assert!((mean(&cl) - num(f, "cl_mean")).abs() < 1e-9 * mean(&cl).max(1e-3));
        assert_eq!(kept.len() as f64, num(f, "n"));
        let true_of = |c: &str| -> Vec<f64> {
            kept.iter()
                .map(|r| num(&truth[&(r["particle"].clone(), r["frame"].clone())], c))
                .collect()
        };
        let (tcd, tcl) = (mean(&true_of("cd")), mean(&true_of("cl")));
        let dcd = 100.0 * (mean(&cd) - tcd).abs() / tcd;
        let dcl = 100.0 * (mean(&cl) - tcl).abs() / tcl;
        let vy = mean(&kept.iter().map(|r| num(r, "vy_mps")).collect::<Vec<_>>());
        eprintln!(
            "{name}: {} frames, c_D {:.3} (true {tcd:.3}, {dcd:.1} %), c_L {:.3} (true {tcl:.3}, {dcl:.1} %), v_y {vy:.2} m/s",
            kept.len(),
            mean(&cd),
            mean(&cl)
        );
        recomputed.insert(
            name.clone(),
            [kept.len() as f64, mean(&cd), tcd, mean(&cl), tcl, vy],
        );
        let (bcd, bcl, least) = bounds[name.as_str()];
        assert!(
            kept.len() >= least,
            "{name}: {} kept frames, today's less 10 % is {least}",
            kept.len()
        );
        assert!(dcd < bcd, "{name}: c_D mean off by {dcd:.2} %");
        if let Some(b) = bcl {
            assert!(dcl < b, "{name}: c_L mean off by {dcl:.2} %");
        }
        if name != "model" {
            worst_cd = worst_cd.max(dcd);
            worst_cl = worst_cl.max(dcl);
        }
    }
    eprintln!("fractions: worst c_D mean deviation {worst_cd:.2} %, c_L {worst_cl:.2} %");

    // ---- correlations beside the measurement -------------------------------------------
    let r = p.dragflow(&[
        "show",
        "study.toml",
        "correlations[particle=sphere]",
        "--out",
        "out/corr",
    ]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let sphere = &p.csv_rows("out/corr/summary.csv")[0];
    // A reconstructed ball: every sphericity near 1, so the three correlations give a
    // sphere's drag at its Re (within the correlations' own scatter of the sphere curve;
    // Hölzer–Sommerfeld's Newton term (−log ψ)^0.2 makes it sensitive to ψ just below 1).
    assert!((num(sphere, "sphericity") - 1.0).abs() < 0.03, "{sphere:?}");
    assert!(
        (num(sphere, "phi_perp_median") - 1.0).abs() < 0.03,
        "{sphere:?}"
    );
    for c in ["haider_levenspiel", "ganser", "holzer_sommerfeld"] {
        let v = num(sphere, &format!("cd_{c}_median"));
        assert!((0.35..0.65).contains(&v), "{c}: {v}");
    }

    // ---- the report page in headless Chromium ------------------------------------------
    for node in ["plots", "report"] {
        let r = p.dragflow(&["show", "study.toml", node, "--out", &format!("out/{node}")]);
        assert_eq!(r.code, 0, "{}", r.stderr);
    }
    let index: serde_json::Value = serde_json::from_str(&p.read("out/plots/plots.json")).unwrap();
    let names: Vec<&str> = index
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e["name"].as_str().unwrap())
        .collect();
    for n in [
        "cd_histograms",
        "cl_histograms",
        "model_cd_boxes",
        "vy_fractions",
        "track_cd",
    ] {
        assert!(names.contains(&n), "{n} missing from {names:?}");
        let svg = p.read(&format!("out/plots/{n}.svg"));
        assert!(!svg.contains("<text"), "text is drawn as outlines");
    }
    let html = p.read("out/report/report.html");
    assert_eq!(html.matches("<img ").count(), names.len());
    assert!(!html.contains("src=\"http") && !html.contains("href=\"http"));
    // The provenance names the pipeline as run: its name and the hash of its files (the
    // study's, then the measurement it includes, separated by a zero byte).
    let files = format!("{}\0{}", p.read("study.toml"), p.read("measure.toml"));
    let hash = dragflow_cache::hash_bytes(files.as_bytes()).to_hex();
    assert!(
        html.contains(&format!("study {hash}")),
        "the provenance lacks the pipeline's hash"
    );
    common::browser::check_in_chromium(&p.path().join("out/report/report.html"), names.len(), 3);

    // ---- the validation: the study included and compared with its truth -----------------
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("pipelines");
    p.write(
        "validation.toml",
        &std::fs::read_to_string(root.join("validation.toml")).unwrap(),
    );
    let r = p.run_ok("validation.toml", &["-q"]);
    // The study's instances are the same instances with the same keys: none reruns but
    // its report page, whose provenance names the pipeline as run (now validation.toml).
    let study_ids: BTreeSet<String> = first.statuses().keys().cloned().collect();
    for id in ran(&r) {
        assert!(
            !study_ids.contains(&id) || id == "report",
            "{id} of the study reran under validation.toml"
        );
    }
    let v = report(&p, "validation.toml", "validation");
    // √(2 · 0.3 g · g / (ρ · π (15 mm)² · 0.47)) = 3.836 m/s (Table 3: 3.84).
    let closed_form =
        (2.0 * 0.3e-3 * 9.81 / (1.204 * std::f64::consts::PI * 0.015f64.powi(2) * 0.47)).sqrt();
    assert_targets(
        "default rig, 30 mm 0.3 g sphere",
        &p,
        "validation.toml",
        &v,
        0.3e-3,
        closed_form,
        // 1.5 times today's figures (2026-12-25, threshold_method = "auto"): position
        // 0.081 %, terminal velocity 0.065 % against both, eq. 7's error 9.8 times the
        // fit's (the gain: today's over 1.5). With the paper's fixed 40 DN they were
        // 0.086 %, 0.013 % and 11.8: the threshold that follows each region's levels
        // moves a little from frame to frame, which the velocity sees.
        &TrackingBounds {
            position_pct: 0.122,
            terminal_pct: 0.097,
            fit_gain: 6.5,
        },
    );
    // Eight depths as in Table 2.
    assert_eq!(v["position_table"].as_array().unwrap().len(), 8);
    assert_geometry(&p, "validation.toml", &v);
    assert_orientation(&p, "validation.toml", &v);
    assert_sphere_drag(&p, "validation.toml", &v);
    assert_eq!(v["sphere_cd"], v["sphere_cd_mean"]);
    // 0.033 % today (assert_sphere_drag says why the bound is 0.13 %).
    assert!(
        v["sphere_cd_dev_pct"].as_f64().unwrap() < 0.13,
        "{}",
        v["sphere_cd_dev_pct"]
    );
    // The fraction table is the one recomputed above from the exported rows and truth.
    let table = v["fraction_table"].as_array().unwrap();
    let expected: Vec<&String> = recomputed.keys().filter(|f| *f != "model").collect();
    let got: Vec<&str> = table
        .iter()
        .map(|r| r["fraction"].as_str().unwrap())
        .collect();
    assert_eq!(got, expected);
    let (mut worst_cd, mut worst_cl) = (0.0f64, 0.0f64);
    for row in table {
        let want = recomputed[row["fraction"].as_str().unwrap()];
        assert_eq!(row["frames"].as_f64(), Some(want[0]), "{row}");
        for (k, x) in [
            "cd_mean",
            "cd_true_mean",
            "cl_mean",
            "cl_true_mean",
            "vy_mean",
        ]
        .iter()
        .zip([want[1], want[2], want[3], want[4], want[5]])
        {
            let y = row[*k].as_f64().unwrap();
            assert!(
                (y - x).abs() < 1e-9 * x.abs().max(1e-3),
                "{k}: report {y}, tables {x}"
            );
        }
        worst_cd = worst_cd.max(100.0 * (want[1] - want[2]).abs() / want[2]);
        worst_cl = worst_cl.max(100.0 * (want[3] - want[4]).abs() / want[4]);
        // The paper's balance and the paper's fixed threshold beside the defaults.
        for k in ["cd_mean_paper", "cd_mean_fixed", "cl_mean_fixed"] {
            assert!(row[k].as_f64().is_some_and(f64::is_finite), "{k}: {row}");
        }
        assert!(row["frames_fixed"].as_i64().is_some_and(|n| n > 0), "{row}");
    }
    let close = |k: &str, x: f64| {
        let y = v[k].as_f64().unwrap();
        assert!((y - x).abs() < 1e-6, "{k}: report {y}, tables {x}");
    };
    close("fraction_cd_mean_dev_pct_max", worst_cd);
    close("fraction_cl_mean_dev_pct_max", worst_cl);
    eprintln!(
        "validation: fractions worst c_D {worst_cd:.2} %, c_L {worst_cl:.2} % (paper's balance {:.2} %, {:.2} %)",
        v["fraction_cd_mean_dev_pct_max_paper"].as_f64().unwrap(),
        v["fraction_cl_mean_dev_pct_max_paper"].as_f64().unwrap()
    );
    // The worst fractions' bounds above (plastics' c_D, textiles' c_L), from the report.
    assert!(
        worst_cd < 4.1 && worst_cl < 4.5,
        "{worst_cd} %, {worst_cl} %"
    );
    // The cube and the cylinder of the study inside their literature ranges, the sphere
    // near its 0.47.
    for m in v["model_table"].as_array().unwrap() {
        eprintln!(
            "model {}: c_D {} (literature {}..{})",
            m["particle"], m["cd_mean"], m["literature_lo"], m["literature_hi"]
        );
        match m["particle"].as_str().unwrap() {
            // 0.11 % from 0.47 today; the fraction means' half-point rule.
            "sphere" => assert!(m["literature_dev_pct"].as_f64().unwrap() < 0.6, "{m}"),
            _ => assert_eq!(m["within_literature"], serde_json::json!(true), "{m}"),
        }
    }
    assert_eq!(v["model_cd_within_literature"], serde_json::json!(true));
    // Paper vs dragflow: every figure a row, each marked as simulated.
    let md = p.read("out/validation/validation.md");
    assert_eq!(v["paper_vs_dragflow"].as_str(), Some(md.as_str()));
    let figures: Vec<&str> = md.lines().skip(2).collect();
    assert!(figures.len() >= 18, "{md}");
    assert!(figures.iter().all(|l| l.ends_with("(simulated) |")), "{md}");
    eprintln!("{md}");

    // ---- the golden outputs that CI checks (scripts/regression.sh) -----------------------
    check_golden_outputs(&p);

    // ---- reruns ---------------------------------------------------------------------------
    // A matching parameter: matching and what follows rerun, nothing before it.
    let r = p.run_ok("study.toml", &["-q", "--set", "orient.candidates=10"]);
    let again = ran(&r);
    // Every drop's matching reruns; what follows reruns where the orientations changed
    // (identical ones are cut off early: their consumers' inputs did not change).
    let per_drop = ["orient", "centre", "flow", "coeffs"];
    for d in &drops {
        let id = format!("orient[drop={}]", d["drop"]);
        assert!(again.contains(&id), "{id} did not rerun");
    }
    assert!(
        again.iter().any(|id| id.starts_with("coeffs[")),
        "{again:?}"
    );
    for id in &again {
        let node = id.split('[').next().unwrap();
        assert!(
            per_drop.contains(&node)
                || ["correlations", "distributions", "plots", "report"].contains(&node),
            "{id} reran after a matching parameter changed"
        );
    }
    // A manifest row: that particle's chain, its drops and the aggregation.
    let changed = "c02";
    let text = p.read("study/particles.csv");
    let edited: String = text
        .lines()
        .map(|l| {
            if l.starts_with(&format!("{changed},")) {
                let mut cells: Vec<String> = l.split(',').map(str::to_string).collect();
                cells[3] = format!("{:.3}", cells[3].parse::<f64>().unwrap() * 1.1);
                cells.join(",")
            } else {
                l.to_string()
            }
        })
        .collect::<Vec<_>>()
        .join("\n");
    p.write("study/particles.csv", &(edited + "\n"));
    let r = p.run_ok("study.toml", &["-q", "--set", "orient.candidates=10"]);
    let again = ran(&r);
    let of_changed: BTreeSet<String> = drops
        .iter()
        .filter(|d| d["particle"] == changed)
        .map(|d| d["drop"].clone())
        .collect();
    for id in &again {
        let item = id.split_once('[').map(|(_, i)| i.trim_end_matches(']'));
        match item {
            Some(i) => {
                let key = i.split_once('=').map(|(_, k)| k).unwrap_or(i);
                assert!(
                    key == changed || of_changed.contains(key),
                    "{id} reran after only {changed}'s row changed"
                );
            }
            None => assert!(
                ["distributions", "plots", "report"].contains(&id.as_str()),
                "{id} reran after only {changed}'s row changed"
            ),
        }
    }
    assert!(again.contains(&format!("geometry[particle={changed}]")));
    assert!(again.contains("distributions"));
}

/// The study's golden outputs (tests/baselines/study), which `scripts/regression.sh`
/// checks in CI against a run from nothing.
fn golden_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/baselines/study")
}

/// The per-fraction table in the golden outputs.
const GOLDEN_FRACTIONS: &str = "distributions/distributions/fractions.csv";

/// This run's outputs agree with the committed golden files; the check fails, naming the
/// file and column, when any fraction's mean c_D or c_L is 10 % off in them, and when the
/// force balance's acceleration window is changed (a plausible regression: every
/// coefficient moves a little).
fn check_golden_outputs(p: &Project) {
    let golden = golden_dir();
    let golden_arg = golden.to_str().unwrap();
    let r = p.dragflow(&["baseline", "check", "validation.toml", golden_arg]);
    assert_eq!(
        r.code, 0,
        "the study's outputs differ from tests/baselines/study; after a change that is meant \
         to move them, run `bash scripts/regression.sh --save` and `python3 scripts/figures.py`:\n{}{}",
        r.stdout, r.stderr
    );
    assert!(r.stdout.contains("within tolerance"), "{}", r.stdout);

    // Every fraction's mean c_D and c_L, 10 % off in a copy of the golden files.
    let text = std::fs::read_to_string(golden.join(GOLDEN_FRACTIONS)).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    let header: Vec<&str> = lines[0].split(',').collect();
    let fraction = header.iter().position(|h| *h == "fraction").unwrap();
    let edited = p.path().join("golden-edited");
    let mut failed = 0;
    for column in ["cd_mean", "cl_mean"] {
        let c = header.iter().position(|h| *h == column).unwrap();
        for row in 1..lines.len() {
            let _ = std::fs::remove_dir_all(&edited);
            copy_dir(&golden, &edited);
            let mut cells: Vec<String> = lines[row].split(',').map(str::to_string).collect();
            let x: f64 = cells[c].parse().unwrap();
            cells[c] = format!("{:?}", x * 1.1);
            let mut out: Vec<String> = lines.iter().map(|l| l.to_string()).collect();
            out[row] = cells.join(",");
            std::fs::write(edited.join(GOLDEN_FRACTIONS), out.join("\n") + "\n").unwrap();
            let r = p.dragflow(&[
                "baseline",
                "check",
                "validation.toml",
                edited.to_str().unwrap(),
            ]);
            let name = lines[row].split(',').nth(fraction).unwrap();
            assert_eq!(r.code, 1, "{name} {column} 10 % off passed: {}", r.stdout);
            let line = format!("{GOLDEN_FRACTIONS}: {column}: ");
            assert!(
                r.stdout.contains(&line) && r.stdout.contains("1 of 5 beyond"),
                "{name} {column}: {}",
                r.stdout
            );
            failed += 1;
        }
    }
    assert_eq!(failed, 10, "five fractions, two columns");

    // A changed acceleration window (0.02 s -> 0.03 s): the coefficients and everything
    // computed from them drift, and the check says which columns.
    let window = ["--set", "coeffs.accel_half_window_s=0.03"];
    p.run_ok("validation.toml", &["-q", window[0], window[1]]);
    let r = p.dragflow(&[
        "baseline",
        "check",
        "validation.toml",
        golden_arg,
        window[0],
        window[1],
    ]);
    assert_eq!(r.code, 1, "{}", r.stdout);
    for drift in [
        format!("{GOLDEN_FRACTIONS}: cd_mean: "),
        format!("{GOLDEN_FRACTIONS}: cl_mean: "),
        // A wider window leaves the frames at the ends of each track without a fitted
        // acceleration: fewer rows.
        "distributions/distributions/rows.csv: ".to_string(),
        "validation/report/validation.json: fraction_cd_mean_dev_pct_max: ".to_string(),
    ] {
        assert!(
            r.stdout.contains(&drift),
            "no drift `{drift}` in {}",
            r.stdout
        );
    }
    // The paper's balance does not use the window: its columns hold.
    assert!(
        !r.stdout.contains("fraction_cd_mean_dev_pct_max_paper:"),
        "{}",
        r.stdout
    );
    eprintln!(
        "golden outputs: the acceleration window 0.03 s: {} drifting columns",
        r.stdout.lines().filter(|l| l.starts_with("  ")).count()
    );
}
