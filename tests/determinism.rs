//! Results do not depend on the number of threads: the study (every kind it uses, on a
//! compact particle and a foil) computed with one job and one rayon thread, and with two
//! jobs on the default pool, in separate caches, gives the same key and the same bytes
//! for every artifact.

use crate::common;

use std::path::Path;
use std::process::Command;

fn run(dir: &Path, cache: &str, jobs: &str, rayon: Option<&str>) -> serde_json::Value {
    let mut c = Command::new(common::bin());
    c.args([
        "--cache",
        cache,
        "run",
        "study.toml",
        "-q",
        "--lock",
        "-j",
        jobs,
    ])
    .args(["--set", "params.particles=study/two-particles.csv"])
    .args(["--set", "params.drops=study/two-drops.csv"])
    .current_dir(dir)
    .env_remove("DRAGFLOW_CACHE");
    match rayon {
        Some(n) => c.env("RAYON_NUM_THREADS", n),
        None => c.env_remove("RAYON_NUM_THREADS"),
    };
    let out = c.output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = std::fs::read_to_string(dir.join("study.toml.lock.json")).unwrap();
    serde_json::from_str(&text).unwrap()
}

#[test]
fn every_artifact_is_the_same_with_one_thread_and_with_two() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("pipelines");
    let p = common::Project::new();
    for f in ["study.toml", "measure.toml"] {
        p.write(f, &std::fs::read_to_string(root.join(f)).unwrap());
    }
    let keep = |file: &str, prefixes: &[&str]| {
        let text = std::fs::read_to_string(root.join("study").join(file)).unwrap();
        let mut lines = text.lines();
        let mut out = format!("{}\n", lines.next().unwrap());
        for l in lines.filter(|l| prefixes.iter().any(|p| l.starts_with(p))) {
            out.push_str(l);
            out.push('\n');
        }
        out
    };
    p.write(
        "study/two-particles.csv",
        &keep("particles.csv", &["sphere,", "f01,"]),
    );
    p.write(
        "study/two-drops.csv",
        &keep("drops.csv", &["sphere-1,", "f01-1,"]),
    );
    let one = run(p.path(), "one", "1", Some("1"));
    let two = run(p.path(), "two", "2", None);
    let (a, b) = (
        one["nodes"].as_object().unwrap(),
        two["nodes"].as_object().unwrap(),
    );
    assert_eq!(a.len(), b.len());
    assert!(a.len() >= 30, "{} instances", a.len());
    let kinds: std::collections::BTreeSet<&str> =
        a.values().map(|n| n["kind"].as_str().unwrap()).collect();
    for k in [
        "calibrate.stereo",
        "sfm.colmap",
        "pointcloud.clean",
        "mesh.reconstruct",
        "render.views",
        "track.stereo",
        "match.silhouettes",
        "match.orientation",
        "flow.area",
        "coeffs.force_balance",
        "coeffs.distributions",
        "report.html",
    ] {
        assert!(kinds.contains(k), "{k} not covered: {kinds:?}");
    }
    let differ: Vec<&String> = a
        .keys()
        .filter(|id| a[*id]["outputs"] != b[*id]["outputs"] || a[*id]["key"] != b[*id]["key"])
        .collect();
    assert!(
        differ.is_empty(),
        "differ between thread counts: {differ:?}"
    );
}
