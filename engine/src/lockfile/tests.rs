//! The lockfile of a small pipeline: its sources and inputs hashed as the files are, its
//! nodes as the run recorded them, its text sorted and stable, and an old or foreign file
//! read (or refused) as the format says.

use std::path::Path;

use super::*;
use crate::graph::build;
use crate::pipeline::{load, parse_override};
use crate::record::Status;
use crate::test_kinds::registry;

const PIPELINE: &str = r#"
[items.k]
csv = "k.csv"

[nodes.emit]
kind = "emit"
foreach = "k"
value = "${k.value}"

[nodes.data]
kind = "listed"
paths = ["in/a.txt", "in/b.txt"]
"#;

/// A folder with the pipeline, its manifest and the source's two files.
fn project() -> tempfile::TempDir {
    let d = tempfile::tempdir().unwrap();
    std::fs::write(d.path().join("p.toml"), PIPELINE).unwrap();
    std::fs::write(d.path().join("k.csv"), "id,value\nk1,1\nk2,2\n").unwrap();
    std::fs::create_dir(d.path().join("in")).unwrap();
    std::fs::write(d.path().join("in/a.txt"), "alpha").unwrap();
    std::fs::write(d.path().join("in/b.txt"), "beta!").unwrap();
    d
}

fn record(id: &str, kind: &str, key: &[u8], out: &[u8]) -> NodeRecord {
    NodeRecord {
        id: id.into(),
        kind: kind.into(),
        status: Status::Ran,
        key: Some(dragflow_cache::hash_bytes(key)),
        seconds: 0.5,
        reason: String::new(),
        fields: None,
        outputs: [("value".to_string(), dragflow_cache::hash_bytes(out))].into(),
    }
}

fn lock_of(dir: &Path, sets: &[&str]) -> Lockfile {
    let reg = registry();
    let overrides: Vec<_> = sets.iter().map(|s| parse_override(s).unwrap()).collect();
    let p = load(&dir.join("p.toml"), &overrides, &reg).unwrap();
    let g = build(&p, &reg).unwrap();
    let store = Store::open(dir.join("cache")).unwrap();
    let records = [
        record("emit[k=k2]", "emit", b"key 2", b"two"),
        record("emit[k=k1]", "emit", b"key 1", b"one"),
    ];
    let program = Program {
        version: "9.9.9".into(),
        revision: "abc".into(),
        blas: "reference".into(),
    };
    Lockfile::of(&p, &g, &reg, &store, &records, program).unwrap()
}

#[test]
fn sources_inputs_and_nodes_are_hashed_as_the_files_are() {
    let d = project();
    let lock = lock_of(d.path(), &["emit.value=5"]);
    assert_eq!(lock.format, LOCK_FORMAT);
    assert_eq!(lock.file, "p.toml");
    assert_eq!(lock.overrides, ["emit.value=5"]);
    assert_eq!(
        lock.program.describe(),
        "dragflow 9.9.9 (abc, BLAS reference)"
    );
    // The pipeline's file and its manifest, by content.
    assert_eq!(lock.sources.keys().collect::<Vec<_>>(), ["k.csv", "p.toml"]);
    assert_eq!(lock.sources["p.toml"], FileHash::of(PIPELINE.as_bytes()));
    assert_eq!(
        lock.sources["k.csv"].hash,
        dragflow_cache::hash_bytes(b"id,value\nk1,1\nk2,2\n")
    );
    assert_eq!(lock.sources["k.csv"].size, 19);
    // The source's files, where they are (one output: no port prefix).
    let data = &lock.inputs["data"];
    assert_eq!(data.keys().collect::<Vec<_>>(), ["in/a.txt", "in/b.txt"]);
    assert_eq!(data["in/a.txt"].path, "in/a.txt");
    assert_eq!(data["in/b.txt"].hash, dragflow_cache::hash_bytes(b"beta!"));
    assert_eq!(data["in/b.txt"].size, 5);
    assert!(!lock.inputs.contains_key("emit[k=k1]"), "not a source");
    // Nodes by id (sorted, whatever the records' order), with what they computed.
    assert_eq!(
        lock.nodes.keys().collect::<Vec<_>>(),
        ["emit[k=k1]", "emit[k=k2]"]
    );
    let n = &lock.nodes["emit[k=k1]"];
    assert_eq!(n.kind, "emit");
    assert_eq!(n.key, Some(dragflow_cache::hash_bytes(b"key 1")));
    assert_eq!(n.outputs["value"], dragflow_cache::hash_bytes(b"one"));
    assert_eq!(n.tolerance, None, "the test kinds are bit-stable");
    // The pipeline hash covers the overrides.
    let plain = lock_of(d.path(), &[]);
    assert_ne!(plain.pipeline_hash, lock.pipeline_hash);
    assert_eq!(plain.sources, lock.sources);
}

#[test]
fn a_changed_input_file_changes_its_hash_and_nothing_else() {
    let d = project();
    let before = lock_of(d.path(), &[]);
    std::fs::write(d.path().join("in/a.txt"), "ALPHA").unwrap();
    let after = lock_of(d.path(), &[]);
    assert_ne!(
        before.inputs["data"]["in/a.txt"].hash,
        after.inputs["data"]["in/a.txt"].hash
    );
    assert_eq!(
        before.inputs["data"]["in/b.txt"],
        after.inputs["data"]["in/b.txt"]
    );
    assert_eq!(before.sources, after.sources);
}

#[test]
fn a_missing_input_or_manifest_is_an_error_naming_it() {
    let d = project();
    std::fs::remove_file(d.path().join("in/b.txt")).unwrap();
    let reg = registry();
    let p = load(&d.path().join("p.toml"), &[], &reg).unwrap();
    let g = build(&p, &reg).unwrap();
    let store = Store::open(d.path().join("cache")).unwrap();
    let e = Lockfile::of(&p, &g, &reg, &store, &[], Program::default()).unwrap_err();
    assert!(
        matches!(&e, LockError::Scan { instance, .. } if instance == "data"),
        "{e}"
    );
    assert!(e.to_string().starts_with("data: in/b.txt: "), "{e}");
    assert!(!e.is_bad_input());

    std::fs::remove_file(d.path().join("k.csv")).unwrap();
    let e = pipeline_sources(&p).unwrap_err();
    assert!(
        e.to_string().contains("reading manifest") && e.to_string().contains("k.csv"),
        "{e}"
    );
}

#[test]
fn written_text_is_sorted_stable_and_reads_back_equal() {
    let d = project();
    let lock = lock_of(d.path(), &[]);
    let path = d.path().join("p.toml.lock.json");
    lock.write(&path).unwrap();
    let text = std::fs::read_to_string(&path).unwrap();
    assert_eq!(text, lock.to_text());
    assert!(text.ends_with("}\n"));
    // Every map's keys in order: `emit[k=k1]` before `emit[k=k2]`, `k.csv` before
    // `p.toml`.
    let at = |s: &str| text.find(s).unwrap();
    assert!(at("\"emit[k=k1]\"") < at("\"emit[k=k2]\""));
    assert!(at("\"k.csv\": {") < at("\"p.toml\": {"));
    let back = Lockfile::read(&path).unwrap();
    assert_eq!(
        back.to_text(),
        text,
        "read and written again: the same bytes"
    );
    assert_eq!(back.nodes, lock.nodes);
    assert_eq!(back.inputs, lock.inputs);
    // No time, host or absolute path of this machine in it.
    assert!(!text.contains(&d.path().to_string_lossy().to_string()));
}

#[test]
fn a_format_1_lockfile_reads_with_defaults() {
    let h = dragflow_cache::hash_bytes(b"x").to_hex();
    let text = format!(
        r#"{{"pipeline": "old", "nodes": {{"a": {{"kind": "emit", "key": "{h}", "outputs": {{"value": "{h}"}}}}}}}}"#
    );
    let lock = Lockfile::parse(&text, Path::new("old.lock.json")).unwrap();
    assert_eq!(lock.format, 0);
    assert_eq!(lock.program, Program::default());
    assert!(lock.sources.is_empty() && lock.inputs.is_empty() && lock.overrides.is_empty());
    assert_eq!(lock.nodes["a"].outputs["value"].to_hex(), h);
    assert_eq!(lock.nodes["a"].fields, None);
}

#[test]
fn a_file_that_is_not_a_lockfile_is_refused_by_name() {
    let d = tempfile::tempdir().unwrap();
    let path = d.path().join("x.lock.json");
    std::fs::write(&path, "{\"nodes\": 3}").unwrap();
    let e = Lockfile::read(&path).unwrap_err();
    assert!(e.is_bad_input());
    assert!(
        e.to_string()
            .starts_with(&format!("{} is not a dragflow lockfile: ", path.display())),
        "{e}"
    );
    let e = Lockfile::read(&d.path().join("absent.json")).unwrap_err();
    assert!(
        e.is_bad_input() && e.to_string().starts_with("cannot read "),
        "{e}"
    );
}

#[test]
fn paths_beside_and_relative() {
    assert_eq!(
        lockfile_path(Path::new("/a/b/p.toml")),
        Path::new("/a/b/p.toml.lock.json")
    );
    assert_eq!(
        lockfile_path(Path::new("p.toml")),
        Path::new("p.toml.lock.json")
    );
    assert_eq!(
        relative_to(Path::new("/a/b/c.txt"), Path::new("/a")),
        "b/c.txt"
    );
    assert_eq!(
        relative_to(Path::new("/x/c.txt"), Path::new("/a")),
        "/x/c.txt"
    );
}

#[test]
fn several_outputs_name_their_files_by_port() {
    let entry = |b: &[u8]| dragflow_cache::TreeEntry {
        hash: dragflow_cache::hash_bytes(b),
        size: b.len() as u64,
    };
    let artifact = |name: &str, abs: &str, b: &[u8]| {
        let mut t = dragflow_cache::Tree::new("FileSet");
        t.insert(name, entry(b)).unwrap();
        let mut a = Artifact::stored(t);
        a.externals.insert(name.into(), abs.into());
        a
    };
    let outs: BTreeMap<String, Artifact> = [
        ("left".to_string(), artifact("0.png", "/data/l/0.png", b"l")),
        ("right".to_string(), artifact("0.png", "/p/r/0.png", b"r")),
    ]
    .into();
    let files = external_files(&outs, Path::new("/p"));
    assert_eq!(
        files.keys().collect::<Vec<_>>(),
        ["left/0.png", "right/0.png"]
    );
    assert_eq!(
        files["left/0.png"].path, "/data/l/0.png",
        "outside: absolute"
    );
    assert_eq!(files["right/0.png"].path, "r/0.png", "inside: relative");
    assert_eq!(files["right/0.png"].hash, dragflow_cache::hash_bytes(b"r"));
}

#[test]
fn the_blas_is_named_from_the_mapped_library() {
    let maps = |lib: &str| format!("7f00-7f01 r-xp 00000000 08:01 123 {lib}\n");
    assert_eq!(
        blas_of_maps(&maps("/usr/lib/x86_64-linux-gnu/blas/libblas.so.3.11.0")),
        "reference"
    );
    assert_eq!(
        blas_of_maps(&maps(
            "/usr/lib/x86_64-linux-gnu/openblas-pthread/libblas.so.3"
        )),
        "openblas"
    );
    assert_eq!(
        blas_of_maps(&maps("/usr/lib/x86_64-linux-gnu/atlas/libblas.so.3")),
        "atlas"
    );
    assert_eq!(
        blas_of_maps(&maps("/opt/libblas_custom.so")),
        "libblas_custom.so"
    );
    assert_eq!(blas_of_maps(&maps("/usr/lib/libc.so.6")), "unknown");
}

#[test]
fn input_problems_name_each_changed_missing_or_escaping_file() {
    let d = project();
    let lock = lock_of(d.path(), &[]);
    assert!(lock.input_problems(d.path(), true).is_empty());
    std::fs::write(d.path().join("in/a.txt"), "ALPHA").unwrap();
    std::fs::remove_file(d.path().join("in/b.txt")).unwrap();
    std::fs::write(d.path().join("p.toml"), format!("{PIPELINE}\n# edited\n")).unwrap();
    let problems = lock.input_problems(d.path(), false);
    assert_eq!(problems.len(), 3, "{problems:#?}");
    assert!(problems[0].starts_with("pipeline file p.toml changed since the lockfile ("));
    assert!(
        problems[1].starts_with("input of `data` changed since the lockfile: in/a.txt (in/a.txt: "),
        "{}",
        problems[1]
    );
    assert!(
        problems[2].starts_with("input of `data`: in/b.txt: "),
        "{}",
        problems[2]
    );
    // Someone else's lockfile (a bundle's) may not point outside its folder.
    std::fs::write(d.path().join("p.toml"), PIPELINE).unwrap();
    std::fs::write(d.path().join("in/a.txt"), "alpha").unwrap();
    std::fs::write(d.path().join("in/b.txt"), "beta!").unwrap();
    let mut foreign = lock.clone();
    foreign
        .inputs
        .get_mut("data")
        .unwrap()
        .get_mut("in/a.txt")
        .unwrap()
        .path = "../../etc/passwd".into();
    foreign
        .sources
        .insert("/etc/hostname".into(), FileHash::of(b""));
    let refused = foreign.input_problems(d.path(), true);
    assert!(
        refused
            .iter()
            .any(|p| p.starts_with("pipeline file ") && p.contains("/etc/hostname")),
        "{refused:#?}"
    );
    assert!(
        refused
            .iter()
            .any(|p| p.starts_with("input of `data`: ") && p.contains("../../etc/passwd")),
        "{refused:#?}"
    );
    assert_eq!(refused.len(), 2, "only the two refusals: {refused:#?}");
}
