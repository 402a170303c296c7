//! `show`, `dag`, `nodes`, `cache gc|du`, lockfiles, and the example pipeline.

use crate::common;

use crate::common::{Project, sorted};

const CHAIN: &str = include_str!("pipelines/chain.toml");

fn project() -> Project {
    let p = Project::new();
    p.write("chain.toml", CHAIN);
    p.write("words.txt", "one two three\n");
    p
}

#[test]
fn dag_prints_every_node_and_edge_in_dot_and_mermaid() {
    let p = project();
    let dot = p.dragflow(&["dag", "chain.toml"]);
    assert_eq!(dot.code, 0);
    for edge in [
        r#""words" -> "count" [label="text"]"#,
        r#""count" -> "double" [label="c"]"#,
        r#""count" -> "label" [label="c"]"#,
        r#""double" -> "report" [label="n"]"#,
        r#""label" -> "report" [label="l"]"#,
    ] {
        assert!(dot.stdout.contains(edge), "{edge} missing:\n{}", dot.stdout);
    }
    assert_eq!(dot.stdout.matches(" -> ").count(), 5);
    let mm = p.dragflow(&["dag", "chain.toml", "--format", "mermaid"]);
    assert!(mm.stdout.starts_with("flowchart LR\n"));
    assert!(mm.stdout.contains("words -->|text| count"), "{}", mm.stdout);
    assert_eq!(mm.stdout.matches("-->").count(), 5);
}

#[test]
fn nodes_lists_kinds_and_describes_one() {
    let p = project();
    let all = p.dragflow(&["nodes"]);
    for k in ["exec", "files", "table.csv", "table.concat"] {
        assert!(
            all.stdout.lines().any(|l| l.starts_with(k)),
            "{k}: {}",
            all.stdout
        );
    }
    let one = p.dragflow(&["nodes", "exec"]);
    assert!(
        one.stdout.contains("timeout_s")
            && one.stdout.contains("[s]")
            && one.stdout.contains("required")
    );
    let json = p.dragflow(&["nodes", "files", "--json"]);
    let v: serde_json::Value = serde_json::from_str(&json.stdout).unwrap();
    assert_eq!(v["name"], "files");
    assert_eq!(v["outputs"][0]["type"], "FileSet");
    let bad = p.dragflow(&["nodes", "exce"]);
    assert_eq!(bad.code, 2);
    assert!(bad.stderr.contains("did you mean `exec`?"));
}

#[test]
fn show_refuses_what_is_not_computed_and_exports_tables() {
    let p = project();
    let r = p.dragflow(&["show", "chain.toml", "report"]);
    assert_eq!(r.code, 1);
    assert!(r.stderr.contains("has not been computed"), "{}", r.stderr);
    p.write("t.csv", "a,b\r\n1,\"x, y\"\r\n");
    p.write(
        "tab.toml",
        r#"
[nodes.src]
kind = "files"
paths = ["t.csv"]

[nodes.t]
kind = "table.csv"
inputs = { files = "src" }
"#,
    );
    p.run_ok("tab.toml", &[]);
    let s = p.dragflow(&["show", "tab.toml", "t"]);
    assert!(s.stdout.contains("1 rows × 2 columns"), "{}", s.stdout);
    let e = p.dragflow(&["show", "tab.toml", "t.table", "--out", "exp"]);
    assert_eq!(e.code, 0, "{}", e.stderr);
    assert_eq!(
        p.read("exp/table.csv"),
        "a,b\n1,\"x, y\"\n",
        "canonical CSV"
    );
    let e = p.dragflow(&["show", "tab.toml", "src", "--out", "src-out"]);
    assert_eq!(e.code, 0, "{}", e.stderr);
    assert_eq!(
        p.read("src-out/t.csv"),
        "a,b\r\n1,\"x, y\"\r\n",
        "input files are exported as they are"
    );
    let bad = p.dragflow(&["show", "tab.toml", "t.nope"]);
    assert_eq!(bad.code, 2);
}

#[test]
fn gc_keeps_the_last_runs_and_lockfiles_and_dry_run_deletes_nothing() {
    let p = project();
    p.run_ok("chain.toml", &["--set", "params.factor=3", "--lock"]);
    assert!(p.path().join("chain.toml.lock.json").exists());
    p.run_ok("chain.toml", &["--set", "params.factor=4"]);
    p.run_ok("chain.toml", &[]);
    let du_before = p.dragflow(&["cache", "du", "chain.toml"]);
    assert!(du_before.stdout.contains("objects"));
    let dry = p.dragflow(&["cache", "gc", "chain.toml", "--keep-runs", "1", "--dry-run"]);
    assert_eq!(dry.code, 0);
    assert!(
        dry.stdout.starts_with("would remove 2 action entries"),
        "{}",
        dry.stdout
    );
    let dry2 = p.dragflow(&["cache", "gc", "chain.toml", "--keep-runs", "1", "--dry-run"]);
    assert_eq!(dry.stdout, dry2.stdout, "a dry run removes nothing");
    // factor=4's double and report go; factor=3 is held by the lockfile.
    let gc = p.dragflow(&["cache", "gc", "chain.toml", "--keep-runs", "1"]);
    assert!(
        gc.stdout.starts_with("removed 2 action entries"),
        "{}",
        gc.stdout
    );
    let r = p.run_ok("chain.toml", &[]);
    assert!(r.with_status("ran").is_empty());
    let r = p.run_ok("chain.toml", &["--set", "params.factor=3", "--locked"]);
    assert!(
        r.with_status("ran").is_empty(),
        "kept alive by the lockfile"
    );
    let r = p.run_ok("chain.toml", &["--set", "params.factor=4"]);
    assert_eq!(r.with_status("ran"), sorted(&["double", "report"]));
    assert!(
        r.node("double")["reason"]
            .as_str()
            .unwrap()
            .contains("parameter argv changed")
    );
    // --locked fails when a result differs from the lockfile.
    let bad = p.dragflow(&["run", "chain.toml", "--locked"]);
    assert_eq!(bad.code, 1);
    assert!(
        bad.stderr.contains("differ from the lockfile") && bad.stderr.contains("double.out"),
        "{}",
        bad.stderr
    );
}

#[test]
fn the_example_pipeline_computes_terminal_velocities() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("pipelines");
    let cache = tempfile::tempdir().unwrap();
    let out = tempfile::tempdir().unwrap();
    let run = |args: &[&str]| {
        std::process::Command::new(common::bin())
            .args(args)
            .arg("--cache")
            .arg(cache.path())
            .current_dir(&dir)
            .output()
            .unwrap()
    };
    let r = run(&["run", "example.toml", "-q"]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let r = run(&[
        "show",
        "example.toml",
        "summary",
        "--out",
        out.path().to_str().unwrap(),
    ]);
    assert!(r.status.success());
    let table = std::fs::read_to_string(out.path().join("table.csv")).unwrap();
    let rows: Vec<&str> = table.lines().collect();
    assert_eq!(rows.len(), 10);
    // The paper's reference sphere: 0.3 g, 30 mm, c_D 0.47 -> sqrt(2mg/(rho A c_D)) = 3.84 m/s.
    let sphere: Vec<&str> = rows
        .iter()
        .find(|l| l.starts_with("sphere30,"))
        .unwrap()
        .split(',')
        .collect();
    let v: f64 = sphere[7].parse().unwrap();
    let area = std::f64::consts::PI * 0.03f64.powi(2) / 4.0;
    let expected = (2.0 * 0.3e-3 * 9.81 / (1.204 * area * 0.47)).sqrt();
    assert!((v - expected).abs() < 1e-4, "{v} vs {expected}");
    assert!((v - 3.84).abs() < 0.01);
    // Per-fraction means gathered from the per-particle results.
    let r = run(&[
        "show",
        "example.toml",
        "means",
        "--out",
        out.path().join("m").to_str().unwrap(),
    ]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let means = std::fs::read_to_string(out.path().join("m/table.csv")).unwrap();
    let foils: Vec<f64> = rows
        .iter()
        .filter(|l| l.contains(",foils,"))
        .map(|l| l.split(',').nth(7).unwrap().parse().unwrap())
        .collect();
    let mean = foils.iter().sum::<f64>() / foils.len() as f64;
    let line = means
        .lines()
        .find(|l| l.starts_with("foils,"))
        .unwrap_or_else(|| panic!("{means}"));
    let cols: Vec<&str> = line.split(',').collect();
    assert_eq!(cols[1], "2");
    assert!(
        (cols[2].parse::<f64>().unwrap() - mean).abs() < 1e-4,
        "{line} vs {mean}"
    );
    assert_eq!(
        means.lines().count(),
        5,
        "header and four fractions:\n{means}"
    );
}
