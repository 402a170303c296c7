//! `dragflow sweep`: shared upstream work runs once, the table across points agrees with
//! closed forms and with plain runs of the same points, zip/grid from the command line,
//! failures stay within their point, and `plan --sweep` says what would run.

use crate::common;

use std::collections::BTreeMap;

use crate::common::Project;

const SWEEP: &str = include_str!("pipelines/sweep.toml");
const CHAIN: &str = include_str!("pipelines/chain.toml");

fn f(row: &BTreeMap<String, String>, col: &str) -> f64 {
    row[col]
        .parse()
        .unwrap_or_else(|e| panic!("{col} = {:?}: {e}", row[col]))
}

#[test]
fn a_three_by_three_sweep_shares_calibration_and_tracking_and_matches_plain_runs() {
    let p = Project::new();
    p.write("sweep.toml", SWEEP);
    let r = p.dragflow(&["sweep", "sweep.toml", "--json", "-j", "2"]);
    assert_eq!(r.code, 0, "{}\n{}", r.stdout, r.stderr);
    let statuses = r.statuses();
    // Upstream of both dimensions: one instance each, run once for the nine points.
    for id in [
        "boards",
        "calib",
        "sphere",
        "geometry",
        "fall",
        "track",
        "silhouettes",
    ] {
        assert_eq!(
            statuses.get(id).map(String::as_str),
            Some("ran"),
            "{id}: {statuses:?}"
        );
    }
    let count = |node: &str| {
        statuses
            .keys()
            .filter(|k| k.split('@').next() == Some(node))
            .count()
    };
    // Downstream of the views only: three variants; of both: nine.
    assert_eq!((count("views"), count("orient"), count("flow")), (3, 3, 3));
    assert_eq!((count("coeffs"), count("distributions")), (9, 9));
    assert_eq!(statuses.len(), 7 + 3 * 3 + 2 * 9);
    let v: serde_json::Value = serde_json::from_str(r.stdout.trim()).unwrap();
    let points = v["points"].as_array().unwrap();
    assert_eq!(points.len(), 9);
    assert_eq!(
        points[0]["label"],
        "views.views=50,coeffs.air_density_kg_m3=1.0"
    );
    // Each point has 12 instances; 7 are shared by all, views/orient/flow by three.
    assert!(
        points
            .iter()
            .all(|pt| pt["instances"] == 12 && pt["shared"] == 10)
    );

    let rows = p.csv_rows("sweep.toml.sweep/sweep.csv");
    assert_eq!(rows.len(), 9, "one fraction, nine points");
    assert!(
        rows.iter()
            .all(|r| r["status"] == "ok" && r["fraction"] == "reference")
    );
    // The paper's model: F_D = m·g·sin α does not depend on ρ, so c_D·ρ is the same at
    // every density of one bank size.
    for views in ["50", "100", "200"] {
        let at: Vec<&BTreeMap<String, String>> =
            rows.iter().filter(|r| r["views.views"] == views).collect();
        assert_eq!(at.len(), 3);
        let k0 = f(at[0], "distributions.fractions.cd_mean") * f(at[0], "coeffs.air_density_kg_m3");
        for r in &at {
            let k = f(r, "distributions.fractions.cd_mean") * f(r, "coeffs.air_density_kg_m3");
            assert!((k / k0 - 1.0).abs() < 1e-12, "{views}: {k} vs {k0}");
            // The track is shared: the same valid frames everywhere.
            assert_eq!(r["track.valid:sum"], rows[0]["track.valid:sum"]);
        }
        // Flow area does not depend on ρ.
        assert!(
            at.iter()
                .all(|r| r["flow.flow_area_m2:mean"] == at[0]["flow.flow_area_m2:mean"])
        );
    }
    // A sphere of 30 mm: flow area π d²/4 within 1 % at every bank size.
    let area = std::f64::consts::PI * 0.03f64.powi(2) / 4.0;
    for r in &rows {
        let a = f(r, "flow.flow_area_m2:mean");
        assert!((a / area - 1.0).abs() < 0.01, "{a} vs {area}");
    }

    // A point run on its own gives the same numbers, bit for bit.
    let run = p.run_ok(
        "sweep.toml",
        &[
            "--set",
            "views.views=100",
            "--set",
            "coeffs.air_density_kg_m3=1.4",
        ],
    );
    assert!(
        run.with_status("ran").is_empty(),
        "every instance is already in the cache: {:?}",
        run.with_status("ran")
    );
    let out = p.dragflow(&[
        "show",
        "sweep.toml",
        "distributions",
        "--out",
        "alone",
        "--set",
        "views.views=100",
        "--set",
        "coeffs.air_density_kg_m3=1.4",
    ]);
    assert_eq!(out.code, 0, "{}", out.stderr);
    let alone = p.csv_rows("alone/fractions.csv");
    let swept = rows
        .iter()
        .find(|r| r["views.views"] == "100" && r["coeffs.air_density_kg_m3"] == "1.4")
        .unwrap();
    assert_eq!(
        alone[0]["cd_mean"].parse::<f64>().unwrap(),
        f(swept, "distributions.fractions.cd_mean")
    );

    // Again: nothing runs, and the plan says so per point.
    let again = p.dragflow(&["sweep", "sweep.toml", "--json"]);
    assert_eq!(again.code, 0, "{}", again.stderr);
    assert!(again.with_status("ran").is_empty());
    let plan = p.dragflow(&["plan", "sweep.toml", "--sweep"]);
    assert_eq!(plan.code, 0, "{}", plan.stderr);
    assert!(plan.stdout.contains("point 8  views.views=200,coeffs.air_density_kg_m3=1.4: 0 of 12 instances would run, 12 cached"), "{}", plan.stdout);
    // A new value: only what depends on it would run; shared work is marked.
    let plan = p.dragflow(&[
        "plan",
        "sweep.toml",
        "--grid",
        "views.views=100,400",
        "--grid",
        "coeffs.air_density_kg_m3=1.0,1.2",
    ]);
    assert_eq!(plan.code, 0, "{}", plan.stderr);
    assert!(
        plan.stdout
            .contains("point 0  views.views=100,coeffs.air_density_kg_m3=1.0: 0 of 12"),
        "{}",
        plan.stdout
    );
    assert!(
        plan.stdout
            .contains("point 2  views.views=400,coeffs.air_density_kg_m3=1.0: 5 of 12"),
        "{}",
        plan.stdout
    );
    assert!(
        plan.stdout.contains("(shared by 2 points, runs once)"),
        "{}",
        plan.stdout
    );
    // The plot of each metric against the bank size.
    let svg = p.read("sweep.toml.sweep/distributions_fractions_cd_mean.svg");
    assert!(
        svg.starts_with("<svg") && svg.matches("<polyline").count() >= 3,
        "{svg}"
    );
}

#[test]
fn zipped_dimensions_from_the_command_line_follow_the_closed_form() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("pipelines");
    let p = Project::new();
    std::fs::copy(dir.join("example.toml"), p.path().join("example.toml")).unwrap();
    std::fs::create_dir_all(p.path().join("data")).unwrap();
    let manifest = std::fs::read_to_string(dir.join("data/particles.csv")).unwrap();
    p.write("data/particles.csv", &manifest);
    let r = p.dragflow(&[
        "sweep",
        "example.toml",
        "-q",
        "--out",
        "out",
        "--zip",
        "params.rho_air_kgpm3=1.0,1.2,1.4",
        "--zip",
        "params.g_mps2=9.0,9.81,10.0",
        "--metric",
        "summary.v_terminal_mps",
        "--metric",
        "summary.v_terminal_mps:count",
    ]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let rows = p.csv_rows("out/sweep.csv");
    // v_t = sqrt(2 m g / (ρ A c_D)) per particle; the metric is the fraction's mean.
    let mut particles: BTreeMap<String, Vec<(f64, f64, f64)>> = BTreeMap::new();
    for line in manifest.lines().skip(1) {
        let c: Vec<&str> = line.split(',').collect();
        particles.entry(c[1].to_string()).or_default().push((
            c[3].parse().unwrap(),
            c[4].parse().unwrap(),
            c[5].parse().unwrap(),
        ));
    }
    assert_eq!(rows.len(), 3 * particles.len());
    for row in &rows {
        let (rho, g) = (f(row, "params.rho_air_kgpm3"), f(row, "params.g_mps2"));
        let list = &particles[&row["fraction"]];
        let mean = list
            .iter()
            .map(|(m_g, d_mm, cd)| {
                let a = std::f64::consts::PI * (d_mm / 1000.0).powi(2) / 4.0;
                (2.0 * m_g / 1000.0 * g / (rho * a * cd)).sqrt()
            })
            .sum::<f64>()
            / list.len() as f64;
        // awk prints 4 decimals.
        assert!(
            (f(row, "summary.v_terminal_mps") - mean).abs() < 1e-4,
            "{row:?}: {mean}"
        );
        assert_eq!(f(row, "summary.v_terminal_mps:count"), list.len() as f64);
    }
    // Zipped, not crossed: ρ and g go together.
    let pairs: std::collections::BTreeSet<(String, String)> = rows
        .iter()
        .map(|r| {
            (
                r["params.rho_air_kgpm3"].clone(),
                r["params.g_mps2"].clone(),
            )
        })
        .collect();
    assert_eq!(pairs.len(), 3);
    assert!(pairs.contains(&("1.2".to_string(), "9.81".to_string())));
}

#[test]
fn bad_dimensions_and_metrics_are_refused_before_anything_runs() {
    let p = Project::new();
    p.write("chain.toml", CHAIN);
    p.write("words.txt", "one two three\n");
    let cases: [(&[&str], &str); 9] = [
        (&["--grid", "dubble.x=1,2"], "sweep: no node `dubble`"),
        (
            &["--grid", "params.factr=1,2"],
            "unknown pipeline parameter `factr`",
        ),
        (
            &["--zip", "params.factor=1,2", "--zip", "params.factor=1,2,3"],
            "zipped sweep lists differ in length",
        ),
        (
            &["--grid", "params.factor=1,2", "--metric", "nope.x"],
            "metric `nope.x`: no node `nope`",
        ),
        (&[], "has no [sweep] table and no --grid or --zip"),
        (
            &["--grid", "params.factor=1,2", "--resolution", "params.nope"],
            "--resolution params.nope: `params.nope` is not swept",
        ),
        (
            &[
                "--grid",
                "params.factor=1,2",
                "--resolution",
                "params.factor:finer",
            ],
            "`finer` is not `larger` or `smaller`",
        ),
        (
            &[
                "--grid",
                "params.factor=1,2",
                "--reference",
                "params.factor=9",
            ],
            "`9` is not one of the swept values of `params.factor`",
        ),
        (
            &["--grid", "params.factor=1,2", "--converged-rtol=-1"],
            "not a relative tolerance",
        ),
    ];
    for (extra, expected) in cases {
        let mut args = vec!["sweep", "chain.toml"];
        args.extend_from_slice(extra);
        let r = p.dragflow(&args);
        assert_eq!(r.code, 2, "{extra:?}: {}", r.stderr);
        assert!(r.stderr.contains(expected), "{extra:?}: {}", r.stderr);
    }
    assert!(
        !p.path().join(".dragflow").join("runs").exists()
            || std::fs::read_dir(p.path().join(".dragflow/runs"))
                .unwrap()
                .count()
                == 0
    );
}

#[test]
fn a_failing_point_does_not_stop_the_others() {
    let p = Project::new();
    p.write("chain.toml", CHAIN);
    p.write("words.txt", "one two three\n");
    // `double` fails when the factor is 3; the other points finish.
    let failing = CHAIN.replace(
        "argv = [\"sh\", \"-c\", \"echo $(( $(cat {in.c}/count.txt) * ${params.factor} )) > {out}/n.txt\"]",
        "argv = [\"sh\", \"-c\", \"test ${params.factor} -ne 3 && echo $(( $(cat {in.c}/count.txt) * ${params.factor} )) > {out}/n.txt\"]",
    );
    assert_ne!(failing, CHAIN);
    p.write("chain.toml", &failing);
    let r = p.dragflow(&[
        "sweep",
        "chain.toml",
        "-q",
        "--grid",
        "params.factor=2,3,4",
        "--json",
    ]);
    assert_eq!(r.code, 1, "{}", r.stderr);
    let status = r.point_statuses();
    assert_eq!(status, ["ok", "failed: double@params.factor=3", "ok"]);
    let st = r.statuses();
    assert_eq!(st["report@params.factor=3"], "skipped");
    assert_eq!(st["report@params.factor=4"], "ran");
    // `count` and `label` do not depend on the factor: one each.
    assert_eq!(st["count"], "ran");
    assert_eq!(st["label"], "ran");
}

/// The (colour, marker) of each series in each panel of a sweep's SVG, read from what is
/// drawn: every marker inside a series' group must have the group's colour and shape.
fn panel_styles(svg: &str) -> BTreeMap<String, Vec<(String, String)>> {
    let attr = |s: &str, name: &str| -> String {
        let key = format!("{name}=\"");
        let start = s.find(&key).map(|i| i + key.len()).unwrap_or(0);
        s[start..].split('"').next().unwrap_or("").to_string()
    };
    let mut out = BTreeMap::new();
    for chunk in svg.split("<g data-panel=\"").skip(1) {
        let name = chunk.split('"').next().unwrap().to_string();
        let mut styles = Vec::new();
        for series in chunk.split("<g data-series=").skip(1) {
            let body = series.split("</g>").next().unwrap();
            let (colour, marker) = (attr(body, "data-colour"), attr(body, "data-marker"));
            let drawn: Vec<&str> = body.split("data-marker=\"").skip(2).collect();
            assert!(!drawn.is_empty(), "a series without markers in {name}");
            for d in drawn {
                assert_eq!(d.split('"').next(), Some(marker.as_str()), "{name}: {body}");
                assert_eq!(attr(d, "fill"), colour, "{name}: {body}");
            }
            assert!(
                body.contains("<polyline points=")
                    && attr(body.split("<polyline").nth(1).unwrap(), "stroke") == colour
            );
            styles.push((colour, marker));
        }
        out.insert(name, styles);
    }
    out
}

/// The largest x coordinate of the paths and lines of the legend's entries.
fn legend_right_edge(svg: &str) -> f64 {
    let mut right = f64::NEG_INFINITY;
    for entry in svg.split("<g data-legend=").skip(1) {
        let body = entry.split("</g>").next().unwrap();
        for d in body.split(" d=\"").skip(1) {
            let d = d.split('"').next().unwrap();
            let numbers: Vec<f64> = d
                .split(|c: char| c.is_ascii_alphabetic() || c == ' ')
                .filter(|t| !t.is_empty())
                .map(|t| t.parse().unwrap())
                .collect();
            for x in numbers.iter().step_by(2) {
                right = right.max(*x);
            }
        }
    }
    right
}

#[test]
fn the_studys_sweep_reads_as_a_panel_per_fraction_with_a_sensitivity_summary() {
    // The README's sweep (the study, threshold × bank size) on one particle per fraction
    // and smaller banks, so that it runs in the test's time.
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("pipelines");
    let p = Project::new();
    common::copy_dir(&root.join("study"), &p.path().join("study"));
    for f in ["study.toml", "measure.toml"] {
        std::fs::copy(root.join(f), p.path().join(f)).unwrap();
    }
    let keep = ["sphere", "p01", "c01", "f01", "t01"];
    let filter = |file: &str, col: usize| {
        let text = std::fs::read_to_string(root.join("study").join(file)).unwrap();
        let mut lines = text.lines();
        let mut out = format!("{}\n", lines.next().unwrap());
        for l in lines.filter(|l| keep.contains(&l.split(',').nth(col).unwrap())) {
            out.push_str(l);
            out.push('\n');
        }
        p.write(&format!("study/{file}"), &out);
    };
    filter("particles.csv", 0);
    filter("drops.csv", 1);
    let metrics = [
        "distributions.fractions.cd_mean",
        "distributions.fractions.cl_mean",
        "distributions.fractions.n",
    ];
    let mut args = vec![
        "sweep",
        "study.toml",
        "--out",
        "out",
        "--set",
        "track.threshold_method=fixed",
        "--grid",
        "track.threshold=30,40,50",
        "--grid",
        "views.views=250,500,1000",
        "--reference",
        "views.views=1000",
        "--converged-rtol",
        "0.02",
        "--relative",
    ];
    for m in metrics {
        args.extend(["--metric", m]);
    }
    let r = p.dragflow(&args);
    assert_eq!(r.code, 0, "{}\n{}", r.stdout, r.stderr);
    let rows = p.csv_rows("out/sweep.csv");
    let fractions: std::collections::BTreeSet<&str> =
        rows.iter().map(|r| r["fraction"].as_str()).collect();
    assert_eq!(
        fractions.iter().copied().collect::<Vec<_>>(),
        ["cardboard", "foils", "model", "plastics", "textiles"]
    );
    assert_eq!(rows.len(), 9 * 5);

    // Plots: a panel per fraction, three series (the bank sizes) per panel, no two alike
    // in colour or marker, and the legend inside the picture.
    for m in metrics {
        for suffix in ["", "_relative"] {
            let file = format!("out/{}{suffix}.svg", m.replace('.', "_"));
            let svg = p.read(&file);
            let panels = panel_styles(&svg);
            assert_eq!(panels.len(), 5, "{file}");
            for (name, styles) in &panels {
                assert_eq!(styles.len(), 3, "{file}: {name}");
                for (k, s) in styles.iter().enumerate() {
                    assert!(
                        styles[..k].iter().all(|t| t.0 != s.0 && t.1 != s.1),
                        "{file}: {name}: {styles:?}"
                    );
                }
            }
            let width: f64 = svg
                .split("width=\"")
                .nth(1)
                .and_then(|w| w.split('"').next())
                .and_then(|w| w.parse().ok())
                .unwrap();
            let right = legend_right_edge(&svg);
            assert!(
                right.is_finite() && right < width,
                "{file}: legend to {right} of {width}"
            );
            assert_eq!(svg.matches("data-legend=").count(), 3, "{file}");
        }
    }

    // The summary, recomputed from the table: per metric and fraction, the range, each
    // parameter's largest change with the other held, the bank's last step.
    let summary = p.csv_rows("out/sensitivity.csv");
    let get = |m: &str, f: &str, measure: &str, param: &str| {
        summary
            .iter()
            .find(|s| {
                s["metric"] == m
                    && s["fraction"] == f
                    && s["measure"] == measure
                    && s["parameter"] == param
            })
            .unwrap_or_else(|| panic!("{m} {f} {measure} {param}: {summary:?}"))
    };
    let close = |a: f64, b: f64, what: &str| {
        assert!(
            (a - b).abs() <= 1e-9 * b.abs().max(1e-12),
            "{what}: {a} vs {b}"
        )
    };
    for m in &metrics[..2] {
        for fr in &fractions {
            let mine: Vec<&BTreeMap<String, String>> =
                rows.iter().filter(|r| r["fraction"] == *fr).collect();
            let v = |t: &str, n: &str| {
                let row = mine
                    .iter()
                    .find(|r| r["track.threshold"] == t && r["views.views"] == n)
                    .unwrap();
                f(row, m)
            };
            let all: Vec<f64> = mine.iter().map(|r| f(r, m)).collect();
            let (lo, hi) = all
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| {
                    (a.min(*x), b.max(*x))
                });
            // The reference point: the pipeline's threshold (40) and --reference's bank.
            let reference = v("40", "1000");
            let range = get(m, fr, "range", "");
            close(f(range, "low"), lo, "low");
            close(f(range, "high"), hi, "high");
            close(f(range, "reference"), reference, "reference");
            close(
                f(range, "change_pct"),
                100.0 * (hi - lo) / reference.abs(),
                "range %",
            );
            let (ts, ns) = (["30", "40", "50"], ["250", "500", "1000"]);
            let span = |vals: Vec<f64>| {
                vals.iter().cloned().fold(f64::NEG_INFINITY, f64::max)
                    - vals.iter().cloned().fold(f64::INFINITY, f64::min)
            };
            let t_alone = ns
                .iter()
                .map(|n| span(ts.iter().map(|t| v(t, n)).collect()))
                .fold(0.0, f64::max);
            close(
                f(get(m, fr, "alone", "track.threshold"), "change"),
                t_alone,
                "threshold alone",
            );
            let n_alone = ts
                .iter()
                .map(|t| span(ns.iter().map(|n| v(t, n)).collect()))
                .fold(0.0, f64::max);
            close(
                f(get(m, fr, "alone", "views.views"), "change"),
                n_alone,
                "views alone",
            );
            let step = ts
                .iter()
                .map(|t| 100.0 * (v(t, "1000") - v(t, "500")).abs() / v(t, "1000").abs())
                .fold(0.0, f64::max);
            let finest = get(m, fr, "finest", "views.views");
            close(f(finest, "change_pct"), step, "finest %");
            assert_eq!(
                finest["converged"],
                if step <= 2.0 { "true" } else { "false" }
            );
            assert!(
                finest["at"].starts_with("views.views=500→1000 at track.threshold="),
                "{finest:?}"
            );
            assert!(
                r.stdout.contains(&format!("    {fr:<12} at reference")),
                "{}",
                r.stdout
            );
        }
    }
    assert!(
        r.stdout
            .contains("sensitivity (reference point track.threshold=40, views.views=1000):"),
        "{}",
        r.stdout
    );

    // The page: summary tables (one per metric), the table of points, every plot shown.
    let page = p.read("out/report.html");
    assert!(page.contains("track.threshold</code>: grey value above which a pixel is particle (DN); values 30, 40, 50"), "{page}");
    common::browser::check_in_chromium(
        &p.path().join("out/report.html"),
        2 * metrics.len(),
        metrics.len() + 1,
    );
}

/// The README's sweep and the script that measures it (bench/sweep/readme.sh, whose
/// results make the README's sensitivity table) run the same command.
#[test]
fn the_readme_prints_the_sweep_that_its_figures_come_from() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let joined = |text: &str, start: &str| -> Vec<String> {
        let at = text
            .find(start)
            .unwrap_or_else(|| panic!("`{start}` not found"));
        let mut cmd = String::new();
        for line in text[at + start.len()..].lines() {
            let line = line.trim_end();
            cmd.push(' ');
            cmd.push_str(line.trim_end_matches('\\'));
            if !line.ends_with('\\') {
                break;
            }
        }
        cmd.split_whitespace()
            .take_while(|t| !t.starts_with('>'))
            .map(str::to_string)
            .collect()
    };
    let readme = std::fs::read_to_string(root.join("README.md")).unwrap();
    let script = std::fs::read_to_string(root.join("bench/sweep/readme.sh")).unwrap();
    let printed = joined(&readme, "dragflow sweep pipelines/study.toml --set");
    let measured = joined(&script, "\"$DRAGFLOW\" sweep study.toml --set");
    assert_eq!(printed, measured);
    assert!(
        printed.contains(&"views.views=500,2000,10000".to_string()),
        "{printed:?}"
    );
}
