//! What others hand a user (a shared cache, a baseline edited in a pull request, a
//! bundle, a pipeline with its manifests) cannot be turned against the user's files:
//! each test plays the colleague who plants a link or edits a path, then checks that the
//! victim's files are untouched and the refusal names what was wrong.
//!
//! One user plays both parts here; the permissions that keep a second user out of
//! another's temporary space (mode 0700) are asserted, not exercised across users.

use std::os::unix::fs::{PermissionsExt, symlink};
use std::path::Path;

use crate::common::{Project, baseline_naming, example, ok};

#[test]
fn a_cache_whose_tmp_is_swapped_for_a_link_is_refused_and_nothing_is_deleted_through_it() {
    let p = example();
    p.run_ok("example.toml", &["-q"]);
    let tmp = p.path().join(".dragflow/tmp");
    // This user's space is private.
    let mine = std::fs::read_dir(&tmp)
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|d| d.file_name().unwrap().to_string_lossy().starts_with('u'))
        .expect("a private temporary directory");
    let mode = std::fs::metadata(&mine).unwrap().permissions().mode() & 0o777;
    assert_eq!(mode, 0o700);
    // The colleague's move: tmp/ becomes a link to the victim's folder.
    p.write("victim/thesis.tex", "six years");
    std::fs::rename(&tmp, p.path().join("old-tmp")).unwrap();
    symlink(p.path().join("victim"), &tmp).unwrap();
    for args in [
        &["run", "example.toml", "-q"][..],
        &["cache", "gc", "example.toml"][..],
    ] {
        let r = p.dragflow(args);
        assert_ne!(r.code, 0, "{args:?} went ahead");
        assert!(
            r.stderr.contains(".dragflow/tmp is a symbolic link (to ")
                && r.stderr.contains("victim"),
            "{args:?}: {}",
            r.stderr
        );
        assert_eq!(p.read("victim/thesis.tex"), "six years");
        assert_eq!(
            std::fs::read_dir(p.path().join("victim")).unwrap().count(),
            1
        );
    }
    // Put back, the cache works and its results are still there.
    std::fs::remove_file(&tmp).unwrap();
    std::fs::rename(p.path().join("old-tmp"), &tmp).unwrap();
    let r = p.run_ok("example.toml", &["-q"]);
    let st = r.statuses();
    let computed: Vec<_> = st
        .iter()
        .filter(|(id, _)| id.starts_with("terminal_velocity"))
        .collect();
    assert!(!computed.is_empty(), "{st:?}");
    assert!(computed.iter().all(|(_, s)| *s == "cached"), "{st:?}");
}

#[test]
fn baseline_save_leaves_alone_what_an_edited_baseline_names_outside_its_folder() {
    let p = example();
    p.run_ok("example.toml", &["-q"]);
    ok(
        &p.dragflow(&["baseline", "save", "example.toml", "ci/gold", "-q"]),
        "save",
    );
    // An edited baseline.json names a file beside the folder and one by absolute path.
    p.write("ci/keep.txt", "keep me");
    let abs = p.write("elsewhere/abs.txt", "keep me too");
    let edited = baseline_naming(
        &p.read("ci/gold/baseline.json"),
        &["../keep.txt", abs.to_str().unwrap()],
    );
    p.write("ci/gold/baseline.json", &edited);
    let r = p.dragflow(&["baseline", "save", "example.toml", "ci/gold"]);
    ok(&r, "save over the edited baseline");
    assert_eq!(p.read("ci/keep.txt"), "keep me");
    assert_eq!(p.read("elsewhere/abs.txt"), "keep me too");
    assert!(
        r.stderr.contains("`../keep.txt` leaves") && r.stderr.contains("left alone"),
        "{}",
        r.stderr
    );
    assert!(
        r.stderr
            .contains(&format!("`{}` is absolute", abs.display())),
        "{}",
        r.stderr
    );
    // `check` refuses to read such a path.
    let edited = baseline_naming(&p.read("ci/gold/baseline.json"), &["../keep.txt"]);
    p.write("ci/gold/baseline.json", &edited);
    let r = p.dragflow(&["baseline", "check", "example.toml", "ci/gold"]);
    assert_eq!(r.code, 2, "{}\n{}", r.stdout, r.stderr);
    assert!(
        r.stderr.contains("baseline.json: `../keep.txt` leaves"),
        "{}",
        r.stderr
    );
    // A link planted in the baseline's folder, where an instance's files go: refused,
    // and the file behind it is not replaced.
    std::fs::remove_dir_all(p.path().join("ci/gold/means")).unwrap();
    p.write("victim/table/table.csv", "precious");
    symlink(p.path().join("victim"), p.path().join("ci/gold/means")).unwrap();
    let r = p.dragflow(&["baseline", "save", "example.toml", "ci/gold"]);
    assert_ne!(r.code, 0, "{}", r.stderr);
    assert!(r.stderr.contains("symbolic link"), "{}", r.stderr);
    assert_eq!(p.read("victim/table/table.csv"), "precious");
}

#[test]
fn export_writes_nothing_outside_its_folder_for_a_manifest_above_the_pipeline() {
    let p = Project::new();
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("pipelines");
    let text = std::fs::read_to_string(dir.join("example.toml"))
        .unwrap()
        .replace("data/particles.csv", "../../rows.csv");
    p.write("a/b/example.toml", &text);
    p.write(
        "rows.csv",
        &std::fs::read_to_string(dir.join("data/particles.csv")).unwrap(),
    );
    p.run_ok("a/b/example.toml", &["-q"]);
    let before = p.read("rows.csv");
    ok(
        &p.dragflow(&["export", "a/b/example.toml", "--to", "out/bundle", "-q"]),
        "export",
    );
    // `out/bundle/pipeline/../../rows.csv` would be `out/rows.csv`.
    assert!(!p.path().join("out/rows.csv").exists());
    assert_eq!(p.read("rows.csv"), before);
    let readme = p.read("out/bundle/README.md");
    assert!(
        readme.contains("../../rows.csv (outside the pipeline's folder)"),
        "{readme}"
    );
    // Every file the export wrote is inside the bundle (or the archive beside it).
    let mut outside = Vec::new();
    for e in std::fs::read_dir(p.path().join("out")).unwrap() {
        let name = e.unwrap().file_name().to_string_lossy().to_string();
        if name != "bundle" && name != "bundle.tar.gz" {
            outside.push(name);
        }
    }
    assert!(outside.is_empty(), "{outside:?}");
}

#[test]
fn a_bundle_naming_paths_outside_itself_is_refused_by_verify() {
    let p = example();
    p.run_ok("example.toml", &["-q"]);
    ok(
        &p.dragflow(&["export", "example.toml", "--to", "bundle", "-q"]),
        "export",
    );
    let original = p.read("bundle/bundle.json");
    let mut b: serde_json::Value = serde_json::from_str(&original).unwrap();
    b["pipeline"] = "../evil.toml".into();
    p.write("bundle/bundle.json", &serde_json::to_string(&b).unwrap());
    p.write("evil.toml", "[pipeline]\nname = \"evil\"\n");
    let r = p.dragflow(&["verify", "bundle"]);
    assert_eq!(r.code, 2, "{}\n{}", r.stdout, r.stderr);
    assert!(
        r.stderr.contains("bundle.json: `../evil.toml` leaves"),
        "{}",
        r.stderr
    );
    // The lockfile inside names an input outside the bundle: refused, not read.
    p.write("bundle/bundle.json", &original);
    let lock_path = "bundle/pipeline/example.toml.lock.json";
    let mut lock: serde_json::Value = serde_json::from_str(&p.read(lock_path)).unwrap();
    lock["inputs"]["manifest"]["particles.csv"]["path"] = "../../secret.csv".into();
    p.write(lock_path, &serde_json::to_string(&lock).unwrap());
    let r = p.dragflow(&["verify", "bundle"]);
    assert_ne!(r.code, 0, "{}\n{}", r.stdout, r.stderr);
    assert!(
        r.stderr.contains("`../../secret.csv` leaves"),
        "{}",
        r.stderr
    );
    // Untouched, it verifies, in a private directory it names.
    std::fs::remove_dir_all(p.path().join("bundle")).unwrap();
    std::fs::remove_file(p.path().join("bundle.tar.gz")).unwrap();
    ok(
        &p.dragflow(&["export", "example.toml", "--to", "bundle", "-q"]),
        "export again",
    );
    let r = p.dragflow(&["verify", "bundle"]);
    ok(&r, "verify");
    let line = r
        .stdout
        .lines()
        .find(|l| l.contains("from nothing in "))
        .unwrap_or_default()
        .to_string();
    let dir = line.rsplit("from nothing in ").next().unwrap_or_default();
    assert!(dir.contains("dragflow-verify-"), "{line}");
    assert!(!Path::new(dir).exists(), "{dir} was left behind");
}

#[test]
fn an_endless_include_and_a_glob_through_a_link_cycle_are_errors_not_hangs() {
    let p = Project::new();
    p.write(
        "p.toml",
        "[pipeline]\nname = \"p\"\ninclude = [\"/dev/zero\"]\n\n[nodes.a]\nkind = \"files\"\npaths = [\"p.toml\"]\n",
    );
    let r = p.dragflow(&["run", "p.toml"]);
    assert_eq!(r.code, 2, "{}", r.stderr);
    assert!(
        r.stderr.contains("/dev/zero") && r.stderr.contains("more than 16 MiB"),
        "{}",
        r.stderr
    );
    p.write("rec/left/0001.png", "");
    symlink("..", p.path().join("rec/left/up")).unwrap();
    symlink("../..", p.path().join("rec/left/upup")).unwrap();
    p.write(
        "g.toml",
        "[nodes.frames]\nkind = \"files\"\nglob = [\"rec/**/*.png\"]\n",
    );
    let r = p.dragflow(&["run", "g.toml"]);
    assert_ne!(r.code, 0, "{}", r.stderr);
    assert!(
        r.stderr.contains("rec/left/up") && r.stderr.contains("cycle of symbolic links"),
        "{}",
        r.stderr
    );
}
