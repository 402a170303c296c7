//! The corpus of bad input files in `tests/bad-inputs/` (docs/reliability.md, "Bad-input
//! corpus"): every case is run with `dragflow run` and must end with its exit code and
//! its message, naming the bad file, without a panic, a signal or a hang.
//!
//! Layout: `tests/bad-inputs/READER/NN-case/` holds `expect.toml` and the case's files;
//! the files of `READER/` itself (`pipeline.toml`, a valid calibration, …) are shared by
//! its cases, and a case overrides one by holding a file of the same name; a reader's
//! `from-pipelines` lists files of `pipelines/` to copy in as well. `expect.toml`:
//!
//! ```toml
//! message = "..."          # must appear in stderr
//! file = "mesh.ply"        # the bad file's name, which must appear in stderr too
//! code = 1                 # exit code (default 1: a node failed; 2: refused at load;
//!                          # 0: a warning only)
//! also = ["line 3"]        # more text that must appear (optional)
//! mkdir = ["in/mesh.ply"]  # directories made before the run (git keeps no empty ones)
//! rename = [["in/a.ply", "in/\\xe9.ply"]]  # renames before the run; `\xNN` is a byte,
//!                          # so names that are not UTF-8 (which git cannot hold) are made here
//! parent = "run-\\xff"     # run the case (and keep its cache) inside a directory of
//!                          # this (byte) name
//! ```
//!
//! `BAD_INPUTS_TABLE=1 cargo test --test integration bad_inputs:: -- --nocapture` prints the docs table.

use std::collections::BTreeMap;
use std::ffi::OsString;
use std::io::Read;
use std::os::unix::ffi::OsStringExt;
use std::os::unix::process::ExitStatusExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use crate::common::bin;

/// The fewest cases the corpus may hold (issue 14, item 4).
const MIN_CASES: usize = 85;
/// Longest a case may run: a reader that loops over a declared count hangs, not fails.
const CASE_TIMEOUT: Duration = Duration::from_secs(120);

struct Case {
    reader: String,
    name: String,
    dir: PathBuf,
    message: String,
    file: String,
    code: i32,
    also: Vec<String>,
    mkdir: Vec<String>,
    rename: Vec<(String, String)>,
    parent: Option<String>,
}

fn corpus_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/bad-inputs")
}

fn sorted_dirs(dir: &Path) -> Vec<PathBuf> {
    let mut dirs: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.is_dir())
        .collect();
    dirs.sort();
    dirs
}

fn strings(t: &toml::Table, key: &str, case: &Path) -> Vec<String> {
    match t.get(key) {
        None => Vec::new(),
        Some(toml::Value::Array(a)) => a
            .iter()
            .map(|v| {
                v.as_str()
                    .unwrap_or_else(|| panic!("{}: `{key}` must list strings", case.display()))
                    .to_string()
            })
            .collect(),
        Some(_) => panic!("{}: `{key}` must be a list", case.display()),
    }
}

fn load_cases() -> Vec<Case> {
    let mut cases = Vec::new();
    for reader_dir in sorted_dirs(&corpus_dir()) {
        let reader = reader_dir
            .file_name()
            .unwrap()
            .to_string_lossy()
            .to_string();
        for dir in sorted_dirs(&reader_dir) {
            let expect = dir.join("expect.toml");
            let text = std::fs::read_to_string(&expect)
                .unwrap_or_else(|e| panic!("{}: {e}", expect.display()));
            let t: toml::Table =
                toml::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", expect.display()));
            let s = |k: &str| {
                t.get(k)
                    .and_then(|v| v.as_str())
                    .unwrap_or_else(|| panic!("{}: no `{k}`", expect.display()))
                    .to_string()
            };
            let rename = match t.get("rename") {
                None => Vec::new(),
                Some(toml::Value::Array(pairs)) => pairs
                    .iter()
                    .map(|p| match p.as_array().map(Vec::as_slice) {
                        Some([toml::Value::String(a), toml::Value::String(b)]) => {
                            (a.clone(), b.clone())
                        }
                        _ => panic!("{}: `rename` lists [from, to] pairs", expect.display()),
                    })
                    .collect(),
                Some(_) => panic!("{}: `rename` must be a list", expect.display()),
            };
            cases.push(Case {
                reader: reader.clone(),
                name: dir.file_name().unwrap().to_string_lossy().to_string(),
                message: s("message"),
                file: s("file"),
                code: t
                    .get("code")
                    .map(|v| v.as_integer().expect("`code` is an integer") as i32)
                    .unwrap_or(1),
                also: strings(&t, "also", &expect),
                mkdir: strings(&t, "mkdir", &expect),
                rename,
                parent: t.get("parent").and_then(|v| v.as_str()).map(str::to_string),
                dir,
            });
        }
    }
    cases
}

/// A name with `\xNN` escapes as the bytes it stands for (not necessarily UTF-8).
fn name_bytes(text: &str) -> OsString {
    let mut out = Vec::new();
    let b = text.as_bytes();
    let mut i = 0;
    while i < b.len() {
        if b[i] == b'\\'
            && b.get(i + 1) == Some(&b'x')
            && let Some(v) = text
                .get(i + 2..i + 4)
                .and_then(|h| u8::from_str_radix(h, 16).ok())
        {
            out.push(v);
            i += 4;
            continue;
        }
        out.push(b[i]);
        i += 1;
    }
    OsString::from_vec(out)
}

fn copy_tree(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for entry in std::fs::read_dir(from).unwrap().flatten() {
        let (src, dst) = (entry.path(), to.join(entry.file_name()));
        if src.is_dir() {
            copy_tree(&src, &dst);
        } else if entry.file_name() != "expect.toml" {
            std::fs::copy(&src, &dst).unwrap();
        }
    }
}

/// The case's files in `root`: the reader's shared files, then the case's own over
/// them, then its directories and renames. Returns the directory to run in.
fn set_up(case: &Case, root: &Path) -> PathBuf {
    let run_dir = root.join(name_bytes(case.parent.as_deref().unwrap_or("case")));
    std::fs::create_dir_all(&run_dir).unwrap();
    let reader_dir = case.dir.parent().unwrap();
    for entry in std::fs::read_dir(reader_dir).unwrap().flatten() {
        if entry.path().is_file() {
            std::fs::copy(entry.path(), run_dir.join(entry.file_name())).unwrap();
        }
    }
    // A reader that tests a shipped pipeline names its files (one per line) in
    // `from-pipelines`: they are copied from pipelines/, so the corpus tests the very
    // files users get.
    if let Ok(list) = std::fs::read_to_string(reader_dir.join("from-pipelines")) {
        let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("pipelines");
        for name in list.lines().map(str::trim).filter(|l| !l.is_empty()) {
            std::fs::copy(shipped.join(name), run_dir.join(name))
                .unwrap_or_else(|e| panic!("{}: pipelines/{name}: {e}", case.reader));
        }
    }
    copy_tree(&case.dir, &run_dir);
    for d in &case.mkdir {
        std::fs::create_dir_all(run_dir.join(name_bytes(d))).unwrap();
    }
    for (from, to) in &case.rename {
        std::fs::rename(run_dir.join(name_bytes(from)), run_dir.join(name_bytes(to)))
            .unwrap_or_else(|e| panic!("{}/{}: renaming {from}: {e}", case.reader, case.name));
    }
    run_dir
}

struct Outcome {
    code: Option<i32>,
    signal: Option<i32>,
    timed_out: bool,
    stderr: String,
    seconds: f64,
}

fn run_case(case: &Case) -> Outcome {
    let root = tempfile::tempdir().unwrap();
    let run_dir = set_up(case, root.path());
    let started = Instant::now();
    // The cache lives beside the case's files (a hidden directory, which no glob of a
    // case matches), so a case run in a directory whose name is not UTF-8 caches there too.
    let mut child = Command::new(bin())
        .args(["run", "pipeline.toml", "--cache"])
        .arg(run_dir.join(".cache"))
        .current_dir(&run_dir)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut pipe = child.stderr.take().unwrap();
    let reader = std::thread::spawn(move || {
        let mut buf = Vec::new();
        let _ = pipe.read_to_end(&mut buf);
        buf
    });
    let mut timed_out = false;
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if started.elapsed() > CASE_TIMEOUT {
            timed_out = true;
            let _ = child.kill();
            break child.wait().unwrap();
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let stderr = String::from_utf8_lossy(&reader.join().unwrap_or_default()).into_owned();
    Outcome {
        code: status.code(),
        signal: status.signal(),
        timed_out,
        stderr,
        seconds: started.elapsed().as_secs_f64(),
    }
}

fn problems(case: &Case, o: &Outcome) -> Vec<String> {
    let mut p = Vec::new();
    if o.timed_out {
        p.push(format!("still running after {} s", CASE_TIMEOUT.as_secs()));
    } else if let Some(sig) = o.signal {
        p.push(format!("killed by signal {sig}"));
    } else if o.code != Some(case.code) {
        p.push(format!("exit code {:?}, expected {}", o.code, case.code));
    }
    for (what, text) in [("message", &case.message), ("file name", &case.file)]
        .into_iter()
        .chain(case.also.iter().map(|a| ("text", a)))
    {
        if !o.stderr.contains(text.as_str()) {
            p.push(format!("{what} `{text}` missing"));
        }
    }
    if o.stderr.contains("panicked") {
        p.push("dragflow panicked".into());
    }
    p
}

/// The header of the case table in docs/reliability.md.
const TABLE_HEADER: &str = "| reader | case | expected message |";

/// A message as a cell of a Markdown table.
fn cell(text: &str) -> String {
    text.replace('|', "\\|").replace('\n', " ")
}

fn docs_rows() -> (String, Vec<(String, String, String)>) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("docs/reliability.md");
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let section = text
        .split("\n## ")
        .find(|s| s.starts_with("Bad-input corpus"))
        .unwrap_or_else(|| panic!("{} has no `## Bad-input corpus`", path.display()))
        .to_string();
    // The case table: the rows after its header, up to the first line that is no row.
    let rows = section
        .lines()
        .skip_while(|l| !l.starts_with(TABLE_HEADER))
        .skip(2)
        .take_while(|l| l.starts_with('|'))
        .map(|l| {
            // | `reader` | `case` | message |
            let inner = l.trim().trim_start_matches('|').trim_end_matches('|');
            let mut cols = Vec::new();
            let mut cur = String::new();
            let mut chars = inner.chars().peekable();
            while let Some(c) = chars.next() {
                if c == '\\' && chars.peek() == Some(&'|') {
                    cur.push('|');
                    chars.next();
                } else if c == '|' {
                    cols.push(cur.trim().to_string());
                    cur.clear();
                } else {
                    cur.push(c);
                }
            }
            cols.push(cur.trim().to_string());
            let bare = |s: &str| s.trim_matches('`').to_string();
            (
                bare(cols.first().map(String::as_str).unwrap_or("")),
                bare(cols.get(1).map(String::as_str).unwrap_or("")),
                cols.get(2).cloned().unwrap_or_default(),
            )
        })
        .collect();
    (section, rows)
}

#[test]
fn every_bad_input_is_refused_with_a_message_naming_the_file() {
    let cases = load_cases();
    if std::env::var_os("BAD_INPUTS_TABLE").is_some() {
        println!("{TABLE_HEADER}\n|---|---|---|");
        for c in &cases {
            println!("| `{}` | `{}` | {} |", c.reader, c.name, cell(&c.message));
        }
    }
    let started = Instant::now();
    let next = Mutex::new(0usize);
    let results: Mutex<BTreeMap<usize, (Vec<String>, Outcome)>> = Mutex::new(BTreeMap::new());
    let threads = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1)
        .clamp(1, 4);
    std::thread::scope(|s| {
        for _ in 0..threads {
            s.spawn(|| {
                loop {
                    let k = {
                        let mut n = next.lock().unwrap();
                        *n += 1;
                        *n - 1
                    };
                    let Some(case) = cases.get(k) else { break };
                    let outcome = run_case(case);
                    let p = problems(case, &outcome);
                    results.lock().unwrap().insert(k, (p, outcome));
                }
            });
        }
    });
    let results = results.into_inner().unwrap();
    let mut failures = Vec::new();
    let mut per_reader: BTreeMap<&str, usize> = BTreeMap::new();
    let mut slowest = (0.0, String::new());
    for (k, (p, o)) in &results {
        let c = &cases[*k];
        *per_reader.entry(c.reader.as_str()).or_default() += 1;
        if o.seconds > slowest.0 {
            slowest = (o.seconds, format!("{}/{}", c.reader, c.name));
        }
        if !p.is_empty() {
            failures.push(format!(
                "{}/{}: {}\n{}",
                c.reader,
                c.name,
                p.join("; "),
                o.stderr.trim_end()
            ));
        }
    }
    println!(
        "bad-input corpus: {} cases in {:.1} s (slowest {} at {:.1} s); per reader: {}",
        cases.len(),
        started.elapsed().as_secs_f64(),
        slowest.1,
        slowest.0,
        per_reader
            .iter()
            .map(|(r, n)| format!("{r} {n}"))
            .collect::<Vec<_>>()
            .join(", ")
    );
    assert!(
        failures.is_empty(),
        "{} of {} bad inputs misreported:\n\n{}",
        failures.len(),
        cases.len(),
        failures.join("\n\n")
    );
    assert!(
        cases.len() >= MIN_CASES,
        "the corpus has only {} cases, fewer than {MIN_CASES}",
        cases.len()
    );
}

#[test]
fn the_docs_list_every_case_with_its_message() {
    let cases = load_cases();
    let (section, rows) = docs_rows();
    let mut problems = Vec::new();
    let want = format!("{} cases", cases.len());
    if !section.contains(&want) {
        problems.push(format!("the section does not say `{want}`"));
    }
    let documented: BTreeMap<(String, String), String> = rows
        .iter()
        .map(|(r, c, m)| ((r.clone(), c.clone()), m.clone()))
        .collect();
    if documented.len() != rows.len() {
        problems.push("a case is listed twice".into());
    }
    for c in &cases {
        match documented.get(&(c.reader.clone(), c.name.clone())) {
            None => problems.push(format!("{}/{} is not in the table", c.reader, c.name)),
            Some(m) if *m != c.message => problems.push(format!(
                "{}/{}: the table says `{m}`, expect.toml `{}`",
                c.reader, c.name, c.message
            )),
            Some(_) => {}
        }
    }
    for (r, c, _) in &rows {
        if !cases.iter().any(|k| &k.reader == r && &k.name == c) {
            problems.push(format!(
                "the table lists {r}/{c}, which is not in the corpus"
            ));
        }
    }
    assert!(
        problems.is_empty() && rows.len() == cases.len(),
        "docs/reliability.md and tests/bad-inputs/ disagree ({} rows, {} cases; regenerate \
         the table with BAD_INPUTS_TABLE=1 cargo test --test integration bad_inputs:: -- --nocapture):\n{}",
        rows.len(),
        cases.len(),
        problems.join("\n")
    );
}
