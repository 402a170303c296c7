//! The corpus of broken pipelines in `tests/broken/`: each must be refused before anything
//! runs, with exit code 2, the expected message, the expected hint, and the position of
//! the line marked `# <- error` (files without a marker expect a file-level error).
//!
//! Header lines of each file: `# expect: MESSAGE` and optionally `# expect-hint: HINT`.

use std::path::Path;

use crate::common::bin;

#[test]
fn every_broken_pipeline_is_refused_with_its_message_and_line() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/broken");
    let mut files: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    files.sort();
    assert!(
        files.len() >= 20,
        "the corpus has only {} files",
        files.len()
    );
    let mut failures = Vec::new();
    for f in &files {
        let text = std::fs::read_to_string(f).unwrap();
        let header = |tag: &str| {
            text.lines()
                .find_map(|l| l.strip_prefix(tag))
                .map(str::trim)
        };
        let expect = header("# expect:")
            .unwrap_or_else(|| panic!("{} has no `# expect:` line", f.display()));
        let hint = header("# expect-hint:");
        let line = text
            .lines()
            .position(|l| l.ends_with("# <- error"))
            .map(|i| i + 1);
        let name = f.file_name().unwrap().to_string_lossy().to_string();
        let cache = tempfile::tempdir().unwrap();
        let out = std::process::Command::new(bin())
            .args(["plan", &name, "--cache"])
            .arg(cache.path())
            .current_dir(&dir)
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        let mut problems = Vec::new();
        if out.status.code() != Some(2) {
            problems.push(format!("exit code {:?}, expected 2", out.status.code()));
        }
        if !stderr.contains(expect) {
            problems.push(format!("message `{expect}` missing"));
        }
        if let Some(h) = hint
            && !stderr.contains(&format!("hint: {h}"))
        {
            problems.push(format!("hint `{h}` missing"));
        }
        match line {
            Some(l) if !stderr.contains(&format!("--> {name}:{l}:")) => {
                problems.push(format!("position {name}:{l} missing"))
            }
            None if !stderr.contains(&format!("--> {name}")) => {
                problems.push("file name missing".into())
            }
            _ => {}
        }
        if stderr.contains("panicked") {
            problems.push("dragflow panicked".into());
        }
        if !problems.is_empty() {
            failures.push(format!("{name}: {}\n{stderr}", problems.join("; ")));
        }
    }
    assert!(
        failures.is_empty(),
        "{} of {} broken pipelines misreported:\n\n{}",
        failures.len(),
        files.len(),
        failures.join("\n")
    );
}

#[test]
fn bad_set_arguments_point_at_the_command_line() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/pipelines");
    let cache = tempfile::tempdir().unwrap();
    for (arg, expect) in [
        ("nonsense", "is not ID.PARAM=VALUE"),
        ("dubble.argv=[]", "--set: no node `dubble`"),
        (
            "double.argvv=[]",
            "--set: kind `exec` has no parameter `argvv`",
        ),
        (
            "params.factr=3",
            "--set: unknown pipeline parameter `factr`",
        ),
        ("double.timeout_s=\"x\"", "expected number, found string"),
    ] {
        let out = std::process::Command::new(bin())
            .args(["plan", "chain.toml", "--cache"])
            .arg(cache.path())
            .args(["--set", arg])
            .current_dir(&dir)
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{arg}: {stderr}");
        assert!(
            stderr.contains(expect),
            "{arg}: expected `{expect}` in\n{stderr}"
        );
        assert!(stderr.contains("<command line>"), "{arg}: {stderr}");
    }
}
