//! The bundle's parts on small folders: staging confined to the pipeline's folder, the
//! sorted file list and manifest, an archive that is the same bytes every time and holds
//! what the folder holds, and a README that says what the lockfile says.

use std::io::Read as _;

use super::*;
use crate::lockfile::{InputFile, Program};

fn lock() -> Lockfile {
    let h = |b: &[u8]| dragflow_cache::hash_bytes(b);
    Lockfile {
        format: crate::lockfile::LOCK_FORMAT,
        pipeline: "study".into(),
        file: "p.toml".into(),
        pipeline_hash: Some(h(b"pipeline")),
        overrides: vec!["params.n=3".into()],
        program: Program {
            version: "1.2.3".into(),
            revision: "abc".into(),
            blas: "reference".into(),
        },
        sources: [
            ("p.toml".to_string(), FileHash::of(b"[nodes]\n")),
            ("../outside.csv".to_string(), FileHash::of(b"x")),
        ]
        .into(),
        inputs: [(
            "data".to_string(),
            [
                (
                    "a.txt".to_string(),
                    InputFile {
                        path: "in/a.txt".into(),
                        hash: h(b"alpha"),
                        size: 5,
                    },
                ),
                (
                    "b.txt".to_string(),
                    InputFile {
                        path: "/elsewhere/b.txt".into(),
                        hash: h(b"beta"),
                        size: 4,
                    },
                ),
            ]
            .into(),
        )]
        .into(),
        nodes: BTreeMap::new(),
    }
}

#[test]
fn staging_copies_what_lies_inside_and_lists_the_rest() {
    let d = tempfile::tempdir().unwrap();
    let base = d.path().join("project");
    std::fs::create_dir_all(base.join("in")).unwrap();
    std::fs::write(base.join("p.toml"), "[nodes]\n").unwrap();
    std::fs::write(base.join("in/a.txt"), "alpha").unwrap();
    let pdir = d.path().join("stage/pipeline");
    let not_copied = stage_pipeline(&lock(), &base, &pdir).unwrap();
    assert_eq!(
        not_copied,
        [
            "../outside.csv (outside the pipeline's folder)",
            "/elsewhere/b.txt (outside the pipeline's folder)"
        ]
    );
    assert_eq!(files_under(&pdir).unwrap(), ["in/a.txt", "p.toml"]);
    assert_eq!(
        std::fs::read_to_string(pdir.join("in/a.txt")).unwrap(),
        "alpha"
    );
    assert!(
        !d.path().join("stage/outside.csv").exists(),
        "nothing outside the stage"
    );
    // A listed file that is gone is an error naming it.
    std::fs::remove_file(base.join("in/a.txt")).unwrap();
    let e = stage_pipeline(&lock(), &base, &d.path().join("again")).unwrap_err();
    assert!(e.to_string().contains("in/a.txt"), "{e}");
}

#[test]
fn files_are_listed_sorted_and_hashed() {
    let d = tempfile::tempdir().unwrap();
    for (rel, text) in [("z.txt", "z"), ("a/b/c.txt", "abc"), ("a/a.txt", "aa")] {
        let p = d.path().join(rel);
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        std::fs::write(p, text).unwrap();
    }
    assert_eq!(
        files_under(d.path()).unwrap(),
        ["a/a.txt", "a/b/c.txt", "z.txt"]
    );
    let m = manifest(d.path()).unwrap();
    assert_eq!(m.len(), 3);
    assert_eq!(m["a/b/c.txt"], FileHash::of(b"abc"));
    assert_eq!(m["z.txt"].size, 1);
}

#[test]
fn the_archive_is_deterministic_and_holds_the_folder() {
    let d = tempfile::tempdir().unwrap();
    let dir = d.path().join("b");
    std::fs::create_dir_all(dir.join("results/x")).unwrap();
    std::fs::write(dir.join("README.md"), "# r\n").unwrap();
    std::fs::write(dir.join("results/x/t.csv"), "a,b\n1,2\n").unwrap();
    let first = write_tar_gz(&dir, "bundle", &d.path().join("b.tar.gz"), 0o022).unwrap();
    let bytes = std::fs::read(first.path()).unwrap();
    // Another time, with other file times: the same bytes.
    std::thread::sleep(std::time::Duration::from_millis(20));
    std::fs::write(dir.join("README.md"), "# r\n").unwrap();
    let second = write_tar_gz(&dir, "bundle", &d.path().join("b.tar.gz"), 0o022).unwrap();
    assert_eq!(std::fs::read(second.path()).unwrap(), bytes);
    let mode = std::fs::metadata(first.path())
        .unwrap()
        .permissions()
        .mode()
        & 0o777;
    assert_eq!(mode, 0o644, "the mode a file made under umask 022 has");
    // What it holds, in order, with fixed metadata.
    let mut archive = tar::Archive::new(flate2::read::GzDecoder::new(bytes.as_slice()));
    let mut seen = Vec::new();
    for entry in archive.entries().unwrap() {
        let mut entry = entry.unwrap();
        let h = entry.header();
        assert_eq!(
            (h.mode().unwrap(), h.mtime().unwrap(), h.uid().unwrap()),
            (0o644, 0, 0)
        );
        let name = entry.path().unwrap().to_string_lossy().to_string();
        let mut text = String::new();
        entry.read_to_string(&mut text).unwrap();
        seen.push((name, text));
    }
    assert_eq!(
        seen,
        [
            ("bundle/README.md".to_string(), "# r\n".to_string()),
            (
                "bundle/results/x/t.csv".to_string(),
                "a,b\n1,2\n".to_string()
            )
        ]
    );
    // The gzip header holds no time (bytes 4..8) and no file name (flag bit 3).
    assert_eq!(&bytes[4..8], &[0, 0, 0, 0]);
    assert_eq!(bytes[3] & 0x08, 0);
}

#[test]
fn the_readme_says_what_the_lockfile_says() {
    let lock = lock();
    let info = BundleInfo::of(&lock);
    assert_eq!(info.pipeline, "pipeline/p.toml");
    assert_eq!(info.lockfile, "pipeline/p.toml.lock.json");
    let text = readme(
        &lock,
        &info,
        &["report.out".into(), "plots.out".into()],
        &["big (over --max-artifact-mb)".into()],
    );
    assert!(text.starts_with("# Results of the dragflow pipeline `study`\n"));
    assert!(text.contains("Exported by dragflow 1.2.3 (abc, BLAS reference)"));
    assert!(text.contains(&lock.pipeline_hash.unwrap().to_hex()));
    assert!(text.contains("Run with: `--set params.n=3`\n"));
    assert!(text.contains("`pipeline/p.toml.lock.json`"));
    assert!(text.contains("the final outputs (2 of them;"));
    assert!(text.contains("Not included:\n\n- big (over --max-artifact-mb)\n"));
    assert!(text.contains("dragflow verify ."));
    let plain = readme(
        &Lockfile {
            overrides: vec![],
            ..lock
        },
        &info,
        &[],
        &[],
    );
    assert!(!plain.contains("Run with") && !plain.contains("Not included"));
}

#[test]
fn bundle_json_round_trips_and_names_outputs_by_folder() {
    assert_eq!(instance_dir("a/b[k=1]"), "a_b[k=1]");
    assert_eq!(output_key("a/b", "out"), "a_b/out");
    let mut info = BundleInfo::of(&lock());
    info.outputs
        .insert(output_key("report", "out"), vec!["report.json".into()]);
    let text = serde_json::to_string(&info).unwrap();
    assert_eq!(serde_json::from_str::<BundleInfo>(&text).unwrap(), info);
    // A bundle of an older export, without outputs, still reads.
    let old: BundleInfo = serde_json::from_str(
        r#"{"format": 1, "pipeline": "pipeline/p.toml", "lockfile": "pipeline/p.toml.lock.json"}"#,
    )
    .unwrap();
    assert!(old.outputs.is_empty());
}
