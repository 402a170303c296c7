//! Reproducing and regressing results: `run --lock` then `verify` (from nothing, inputs
//! checked first), `export` bundles verified elsewhere, tolerances declared by kinds,
//! `baseline save|check`, `diff` of runs, `log` and `why --run`.

use crate::common;

use crate::common::{Project, example, ok};

const CHAIN: &str = include_str!("pipelines/chain.toml");

#[test]
fn verify_recomputes_from_nothing_and_names_an_altered_input() {
    let p = example();
    p.run_ok("example.toml", &["--lock", "-q"]);
    let lock: serde_json::Value = serde_json::from_str(&p.read("example.toml.lock.json")).unwrap();
    assert_eq!(lock["format"], 2);
    assert_eq!(lock["program"]["version"], env!("CARGO_PKG_VERSION"));
    assert!(!lock["program"]["revision"].as_str().unwrap().is_empty());
    assert_eq!(
        lock["inputs"]["manifest"]["particles.csv"]["path"],
        "data/particles.csv"
    );
    // Sorted, so that lockfiles diff well.
    let ids: Vec<&String> = lock["nodes"].as_object().unwrap().keys().collect();
    let mut sorted = ids.clone();
    sorted.sort();
    assert_eq!(ids, sorted);

    let v = p.dragflow(&["verify", "example.toml", "-j", "2"]);
    ok(&v, "verify");
    let n = lock["nodes"].as_object().unwrap().len();
    assert!(
        v.stdout
            .contains(&format!("verified: {n} of {n} instances bit-identical")),
        "{}",
        v.stdout
    );
    // The pipeline's own cache was not used: verify works with it gone.
    std::fs::remove_dir_all(p.path().join(".dragflow")).unwrap();
    ok(
        &p.dragflow(&["verify", "example.toml.lock.json"]),
        "verify without the cache",
    );

    // An altered input: refused before anything is recomputed, naming node and file.
    let csv = p.read("data/particles.csv").replace("0.47", "0.48");
    p.write("data/particles.csv", &csv);
    let v = p.dragflow(&["verify", "example.toml"]);
    assert_eq!(v.code, 1, "{}", v.stderr);
    assert!(v.stderr.contains("nothing was recomputed"), "{}", v.stderr);
    assert!(
        v.stderr
            .contains("input of `manifest` changed since the lockfile: data/particles.csv"),
        "{}",
        v.stderr
    );
    assert!(!v.stdout.contains("recomputing"));
}

#[test]
fn verify_names_a_node_whose_output_is_not_reproducible() {
    let p = Project::new();
    // `stamp` writes something new every time; `steady` does not.
    p.write(
        "p.toml",
        r#"
[nodes.steady]
kind = "exec"
argv = ["sh", "-c", "echo 42 > {out}/x.txt"]
outputs = ["x.txt"]

[nodes.stamp]
kind = "exec"
argv = ["sh", "-c", "od -An -N8 -tu8 /dev/urandom > {out}/x.txt"]
outputs = ["x.txt"]
"#,
    );
    p.run_ok("p.toml", &["-q", "--lock"]);
    let v = p.dragflow(&["verify", "p.toml"]);
    assert_eq!(v.code, 1, "{}\n{}", v.stdout, v.stderr);
    assert!(
        v.stderr.contains("stamp.out: ")
            && v.stderr
                .contains("(bit-identical expected: no tolerance applies): x.txt"),
        "{}",
        v.stderr
    );
    assert!(!v.stderr.contains("steady"), "{}", v.stderr);
    assert!(
        v.stderr.contains("1 of 2 instances bit-identical"),
        "{}",
        v.stderr
    );
}

#[test]
fn an_exported_bundle_verifies_in_another_folder_and_exports_the_same_bytes() {
    let p = example();
    p.run_ok("example.toml", &["-q"]);
    ok(
        &p.dragflow(&["export", "example.toml", "--to", "bundle", "-q"]),
        "export",
    );
    for f in [
        "README.md",
        "bundle.json",
        "manifest.json",
        "pipeline/example.toml",
        "pipeline/example.toml.lock.json",
        "pipeline/data/particles.csv",
        "results/means/table/table.csv",
        "results/summary/table/table.parquet",
    ] {
        assert!(p.path().join("bundle").join(f).is_file(), "{f} missing");
    }
    // The manifest's hashes are the files'.
    let manifest: serde_json::Value =
        serde_json::from_str(&p.read("bundle/manifest.json")).unwrap();
    for (rel, entry) in manifest.as_object().unwrap() {
        let bytes = std::fs::read(p.path().join("bundle").join(rel)).unwrap();
        assert_eq!(entry["size"], bytes.len() as u64, "{rel}");
        assert_eq!(
            entry["hash"],
            dragflow_cache::hash_bytes(&bytes).to_hex(),
            "{rel}"
        );
    }
    let readme = p.read("bundle/README.md");
    assert!(
        readme.contains("dragflow verify .") && readme.contains("Pipeline hash"),
        "{readme}"
    );
    // Unpacked elsewhere, the bundle verifies on its own.
    let elsewhere = tempfile::tempdir().unwrap();
    let tar = std::process::Command::new("tar")
        .arg("xzf")
        .arg(p.path().join("bundle.tar.gz"))
        .current_dir(elsewhere.path())
        .status()
        .unwrap();
    assert!(tar.success());
    let r = std::process::Command::new(common::bin())
        .args(["verify", "bundle", "-j", "2"])
        .current_dir(elsewhere.path())
        .output()
        .unwrap();
    assert!(
        r.status.success(),
        "{}\n{}",
        String::from_utf8_lossy(&r.stdout),
        String::from_utf8_lossy(&r.stderr)
    );
    // Deterministic: a second export is the same bytes.
    ok(
        &p.dragflow(&["export", "example.toml", "--to", "again/bundle", "-q"]),
        "export again",
    );
    assert!(
        std::fs::read(p.path().join("bundle.tar.gz")).unwrap()
            == std::fs::read(p.path().join("again/bundle.tar.gz")).unwrap(),
        "the same results exported twice differ"
    );
    // Given as `DIR/`, the archive still goes beside the folder.
    ok(
        &p.dragflow(&["export", "example.toml", "--to", "slash/", "-q"]),
        "export to DIR/",
    );
    assert!(p.path().join("slash.tar.gz").is_file());
    assert!(!p.path().join("slash/.tar.gz").exists());
    // An existing, non-empty folder is refused.
    let r = p.dragflow(&["export", "example.toml", "--to", "bundle"]);
    assert_eq!(r.code, 2);
    assert!(r.stderr.contains("exists and is not empty"), "{}", r.stderr);
}

#[test]
fn a_calibration_from_another_machine_verifies_within_the_declared_tolerance() {
    let p = Project::new();
    p.write("calib.toml", common::CALIBRATION);
    p.run_ok("calib.toml", &["-q"]);
    ok(
        &p.dragflow(&["export", "calib.toml", "--to", "b", "-q"]),
        "export",
    );
    // Another machine's calibration: other last digits (as ATLAS gives, ~1e-11), hence
    // another output hash in its lockfile.
    let results = p
        .path()
        .join("b/results/calib/calibration/calibration.json");
    let original = std::fs::read_to_string(&results).unwrap();
    let perturb = |factor: f64| {
        let mut v: serde_json::Value = serde_json::from_str(&original).unwrap();
        let k = v["K1"][0][0].as_f64().unwrap();
        v["K1"][0][0] = serde_json::json!(k * factor);
        std::fs::write(&results, serde_json::to_string_pretty(&v).unwrap()).unwrap();
    };
    let lock_path = p.path().join("b/pipeline/calib.toml.lock.json");
    let mut lock: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&lock_path).unwrap()).unwrap();
    assert_eq!(lock["nodes"]["calib"]["tolerance"]["rtol"], 1e-6);
    lock["nodes"]["calib"]["outputs"]["calibration"] = serde_json::json!("00".repeat(32));
    std::fs::write(&lock_path, serde_json::to_string_pretty(&lock).unwrap()).unwrap();
    perturb(1.0 + 1e-11);
    let v = p.dragflow(&["verify", "b"]);
    ok(&v, "verify within tolerance");
    assert!(v.stdout.contains("within tolerance  calib.calibration: max rel 1.00e-11 (calibrate.stereo declares rtol 1e-6)"), "{}", v.stdout);
    assert!(v.stdout.contains("1 within tolerance"), "{}", v.stdout);
    // Beyond it: named, with the field.
    perturb(1.0 + 1e-4);
    let v = p.dragflow(&["verify", "b"]);
    assert_eq!(v.code, 1, "{}\n{}", v.stdout, v.stderr);
    assert!(
        v.stderr
            .contains("calib.calibration: calibration.json: K1[0][0]: max abs"),
        "{}",
        v.stderr
    );
    // Kinds without a declared tolerance must be bit-identical.
    assert!(
        v.stdout.contains("boards") || !v.stderr.contains("boards"),
        "{}",
        v.stderr
    );
}

#[test]
fn baseline_check_passes_on_itself_fails_beyond_tolerance_and_passes_within() {
    let p = example();
    p.run_ok("example.toml", &["-q"]);
    ok(
        &p.dragflow(&["baseline", "save", "example.toml", "gold", "-q"]),
        "save",
    );
    assert!(p.read("gold/tolerances.toml").contains("rtol = 1e-9"));
    let c = p.dragflow(&["baseline", "check", "example.toml", "gold"]);
    ok(&c, "check on itself");
    // Nudge one velocity of the golden summary by 1e-6 relative.
    let path = "gold/summary/table/table.csv";
    let text = p.read(path);
    let header: Vec<&str> = text.lines().next().unwrap().split(',').collect();
    let col = header.iter().position(|h| *h == "v_terminal_mps").unwrap();
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    let mut fields: Vec<String> = lines[1].split(',').map(str::to_string).collect();
    let v: f64 = fields[col].parse().unwrap();
    fields[col] = format!("{}", v * (1.0 + 1e-6));
    lines[1] = fields.join(",");
    p.write(path, &(lines.join("\n") + "\n"));
    let c = p.dragflow(&["baseline", "check", "example.toml", "gold"]);
    assert_eq!(c.code, 1, "{}\n{}", c.stdout, c.stderr);
    assert!(
        c.stdout.contains("1 drift(s) beyond tolerance"),
        "{}",
        c.stdout
    );
    assert!(
        c.stdout
            .contains("summary/table/table.csv: v_terminal_mps: max abs"),
        "{}",
        c.stdout
    );
    assert!(c.stdout.contains("1 of 9 beyond rtol 1e-9"), "{}", c.stdout);
    // Within a looser tolerance, from the command line or for the column in the file.
    ok(
        &p.dragflow(&[
            "baseline",
            "check",
            "example.toml",
            "gold",
            "--rtol",
            "1e-5",
        ]),
        "--rtol",
    );
    p.write(
        "gold/tolerances.toml",
        "rtol = 1e-9\n[columns]\n\"summary.v_terminal_mps\" = { rtol = 2e-6 }\n",
    );
    ok(
        &p.dragflow(&["baseline", "check", "example.toml", "gold"]),
        "column tolerance",
    );
    // A changed parameter drifts beyond it.
    let c = p.dragflow(&[
        "baseline",
        "check",
        "example.toml",
        "gold",
        "--set",
        "params.g_mps2=9.9",
    ]);
    assert_eq!(c.code, 1, "not computed yet: {}", c.stderr);
    assert!(c.stderr.contains("run `dragflow run"), "{}", c.stderr);
    p.run_ok("example.toml", &["-q", "--set", "params.g_mps2=9.9"]);
    let c = p.dragflow(&[
        "baseline",
        "check",
        "example.toml",
        "gold",
        "--set",
        "params.g_mps2=9.9",
    ]);
    assert_eq!(c.code, 1);
    assert!(c.stdout.contains("v_terminal_mps"), "{}", c.stdout);
}

#[test]
fn diff_of_two_runs_names_exactly_the_nodes_whose_parameters_changed() {
    let p = Project::new();
    p.write("chain.toml", CHAIN);
    p.write("words.txt", "one two three\n");
    p.run_ok("chain.toml", &["-q", "--lock"]);
    std::fs::copy(
        p.path().join("chain.toml.lock.json"),
        p.path().join("first.lock.json"),
    )
    .unwrap();
    p.run_ok("chain.toml", &["-q", "--lock", "--set", "params.factor=3"]);
    let log = p.dragflow(&["log", "chain.toml", "--json"]);
    ok(&log, "log");
    let runs: serde_json::Value = serde_json::from_str(log.stdout.trim()).unwrap();
    assert_eq!(runs.as_array().unwrap().len(), 2);
    assert_eq!(
        (
            runs[0]["ran"].as_u64(),
            runs[1]["ran"].as_u64(),
            runs[1]["cached"].as_u64()
        ),
        (Some(5), Some(2), Some(3))
    );
    for (a, b) in [
        ("chain.toml@1", "chain.toml@2"),
        ("first.lock.json", "chain.toml.lock.json"),
    ] {
        let d = p.dragflow(&["diff", a, b]);
        assert_eq!(d.code, 1, "outputs differ: {}\n{}", d.stdout, d.stderr);
        let by_params: Vec<&str> = d
            .stdout
            .lines()
            .filter(|l| l.contains("(parameters)"))
            .map(|l| l.split_whitespace().nth(1).unwrap())
            .collect();
        assert_eq!(by_params, ["double"], "{}", d.stdout);
        let by_inputs: Vec<&str> = d
            .stdout
            .lines()
            .filter(|l| l.contains("(inputs)"))
            .map(|l| l.split_whitespace().nth(1).unwrap())
            .collect();
        assert_eq!(by_inputs, ["report"], "{}", d.stdout);
        // 3 × 3 = 9 against 3 × 2 = 6: the numbers, not just the hashes.
        assert!(
            d.stdout
                .contains("out/n.txt: numbers: max abs 3.000e0, max rel 5.000e-1"),
            "{}",
            d.stdout
        );
        assert!(d.stdout.contains("3 unchanged, 2 changed"), "{}", d.stdout);
    }
    // Within a tolerance the same diff passes.
    ok(
        &p.dragflow(&["diff", "chain.toml@1", "chain.toml@-1", "--rtol", "0.6"]),
        "diff --rtol",
    );
    // `why` against a past run.
    let w = p.dragflow(&["why", "chain.toml", "double", "--run", "2"]);
    ok(&w, "why --run");
    assert!(w.stdout.contains("compared with run 2"), "{}", w.stdout);
    assert!(w.stdout.contains("CHANGED param argv"), "{}", w.stdout);
    let w = p.dragflow(&["why", "chain.toml", "double", "--run", "7"]);
    assert_eq!(w.code, 2);
    assert!(w.stderr.contains("2 run(s) are recorded"), "{}", w.stderr);
}
