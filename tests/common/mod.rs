//! Helpers for the integration tests: run the real `dragflow` binary on pipeline files in
//! a temporary directory and read its `--json` reports.

pub mod browser;
pub mod figures;
pub mod images;
pub mod orientation;
pub mod slurm;
pub mod validation;

/// The calibration the matching and coefficient tests share: 14 simulated checkerboard
/// pairs (9 × 6, 60 mm) and `calibrate.stereo` on them (nodes `boards`, `calib`).
pub const CALIBRATION: &str = r#"
[nodes.boards]
kind = "synth.checkerboard"
board_cols = 9
board_rows = 6
square_mm = 60
views = 14
seed = 11

[nodes.calib]
kind = "calibrate.stereo"
inputs = { left = "boards.left", right = "boards.right" }
board_cols = 9
board_rows = 6
square_mm = 60
"#;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// A temporary project directory with pipeline files in it.
pub struct Project {
    pub dir: tempfile::TempDir,
}

/// What one invocation printed.
pub struct Run {
    pub code: i32,
    pub stdout: String,
    pub stderr: String,
}

impl Run {
    pub fn from(o: Output) -> Run {
        Run {
            code: o.status.code().unwrap_or(-1),
            stdout: String::from_utf8_lossy(&o.stdout).into_owned(),
            stderr: String::from_utf8_lossy(&o.stderr).into_owned(),
        }
    }

    /// The `--json` report: instance id -> status.
    pub fn statuses(&self) -> BTreeMap<String, String> {
        let v: serde_json::Value = serde_json::from_str(self.stdout.trim()).unwrap_or_else(|e| {
            panic!("not JSON ({e}):\n{}\nstderr:\n{}", self.stdout, self.stderr)
        });
        v["nodes"]
            .as_array()
            .expect("nodes array")
            .iter()
            .map(|n| {
                (
                    n["id"].as_str().unwrap().to_string(),
                    n["status"].as_str().unwrap().to_string(),
                )
            })
            .collect()
    }

    /// Ids with the given status.
    pub fn with_status(&self, status: &str) -> Vec<String> {
        self.statuses()
            .into_iter()
            .filter(|(_, s)| s == status)
            .map(|(id, _)| id)
            .collect()
    }

    /// The status of each point of a `sweep --json`, in order.
    pub fn point_statuses(&self) -> Vec<String> {
        let v: serde_json::Value = serde_json::from_str(self.stdout.trim()).unwrap();
        v["points"]
            .as_array()
            .unwrap()
            .iter()
            .map(|p| p["status"].as_str().unwrap().to_string())
            .collect()
    }

    /// The JSON report of one instance.
    pub fn node(&self, id: &str) -> serde_json::Value {
        let v: serde_json::Value = serde_json::from_str(self.stdout.trim()).unwrap();
        v["nodes"]
            .as_array()
            .unwrap()
            .iter()
            .find(|n| n["id"] == id)
            .cloned()
            .unwrap_or_default()
    }
}

/// A project holding `pipelines/example.toml` and its manifest (`data/particles.csv`).
pub fn example() -> Project {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("pipelines");
    let p = Project::new();
    p.write(
        "example.toml",
        &std::fs::read_to_string(dir.join("example.toml")).unwrap(),
    );
    p.write(
        "data/particles.csv",
        &std::fs::read_to_string(dir.join("data/particles.csv")).unwrap(),
    );
    p
}

/// The text of a `baseline.json` with `extra` paths added to its files, each a copy of
/// its first file's record: what a colleague's edit in a pull request could add.
pub fn baseline_naming(text: &str, extra: &[&str]) -> String {
    let mut b: serde_json::Value = serde_json::from_str(text).unwrap();
    let files = b["files"].as_object_mut().unwrap();
    let one = files.values().next().unwrap().clone();
    for path in extra {
        files.insert(path.to_string(), one.clone());
    }
    serde_json::to_string(&b).unwrap()
}

/// Asserts that a command exited 0, showing its output otherwise.
pub fn ok(r: &Run, what: &str) {
    assert_eq!(r.code, 0, "{what}:\n{}\n{}", r.stdout, r.stderr);
}

pub fn bin() -> PathBuf {
    PathBuf::from(env!("CARGO_BIN_EXE_dragflow"))
}

impl Project {
    pub fn new() -> Project {
        Project {
            dir: tempfile::tempdir().expect("tempdir"),
        }
    }

    pub fn path(&self) -> &Path {
        self.dir.path()
    }

    pub fn write(&self, rel: &str, content: &str) -> PathBuf {
        let p = self.dir.path().join(rel);
        if let Some(parent) = p.parent() {
            std::fs::create_dir_all(parent).unwrap();
        }
        std::fs::write(&p, content).unwrap();
        p
    }

    pub fn read(&self, rel: &str) -> String {
        std::fs::read_to_string(self.dir.path().join(rel)).unwrap_or_default()
    }

    /// Reads an exported CSV table (`show --out`): header → column values per row.
    pub fn csv_rows(&self, csv: &str) -> Vec<BTreeMap<String, String>> {
        let text = self.read(csv);
        let mut lines = text.lines();
        let header: Vec<String> = lines
            .next()
            .unwrap()
            .split(',')
            .map(str::to_string)
            .collect();
        lines
            .map(|l| {
                // Reasons may contain commas inside quotes: split on the unquoted ones.
                let mut fields = Vec::new();
                let (mut cur, mut quoted) = (String::new(), false);
                for ch in l.chars() {
                    match ch {
                        '"' => quoted = !quoted,
                        ',' if !quoted => fields.push(std::mem::take(&mut cur)),
                        c => cur.push(c),
                    }
                }
                fields.push(cur);
                header.iter().cloned().zip(fields).collect()
            })
            .collect()
    }

    /// Runs `dragflow ARGS` in the project directory.
    pub fn dragflow(&self, args: &[&str]) -> Run {
        Run::from(
            Command::new(bin())
                .args(args)
                .current_dir(self.dir.path())
                .env_remove("DRAGFLOW_CACHE")
                .output()
                .expect("run dragflow"),
        )
    }

    /// `dragflow run PIPELINE --json EXTRA...`, asserting success.
    pub fn run_ok(&self, pipeline: &str, extra: &[&str]) -> Run {
        let mut args = vec!["run", pipeline, "--json"];
        args.extend_from_slice(extra);
        let r = self.dragflow(&args);
        assert_eq!(
            r.code, 0,
            "dragflow {args:?} failed:\n{}\n{}",
            r.stdout, r.stderr
        );
        r
    }
}

/// Sorted list of strings, for comparing id sets.
pub fn sorted(v: &[&str]) -> Vec<String> {
    let mut v: Vec<String> = v.iter().map(|s| s.to_string()).collect();
    v.sort();
    v
}

/// Copies the folder `from` to `to`, recursively (the test's own copies of committed
/// folders, e.g. golden outputs to edit).
pub fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        let (src, dst) = (e.path(), to.join(e.file_name()));
        if e.file_type().unwrap().is_dir() {
            copy_dir(&src, &dst);
        } else {
            std::fs::copy(&src, &dst).unwrap();
        }
    }
}
