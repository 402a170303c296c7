//! Four processes run four overlapping pipelines on one cache at the same time, and a
//! `cache gc` is started while they run. Every command appends what it computes to a side
//! log (outside the cache), so an instance computed twice would show there.

use std::collections::BTreeMap;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Duration;

use crate::common::{Project, Run, bin};

/// The part every pipeline shares: 8 parts fanned out, and their gathering.
const SHARED: &str = r#"
[items.part]
csv = "parts.csv"

[nodes.gen]
kind = "exec"
foreach = "part"
inherit_env = ["PATH", "SIDE_LOG"]
argv = ["sh", "-c", "echo gen ${part.key} >> \"$SIDE_LOG\"; sleep 0.05; seq 1 ${part.n} > {out}/x.txt"]
outputs = ["x.txt"]

[nodes.sum]
kind = "exec"
inputs = { xs = "gen" }
inherit_env = ["PATH", "SIDE_LOG"]
argv = ["sh", "-c", "echo sum >> \"$SIDE_LOG\"; sleep 0.05; cat {in.xs}/*/x.txt | awk '{s += $1} END {print s}' > {out}/sum.txt"]
outputs = ["sum.txt"]
"#;

/// What pipeline `i` adds: a node of its pair (pipelines 0 and 1 share one, 2 and 3
/// another) and one of its own.
fn pipeline(i: usize) -> String {
    let pair = i / 2;
    format!(
        r#"{SHARED}
[nodes.pair]
kind = "exec"
foreach = "part"
inputs = {{ x = "gen" }}
inherit_env = ["PATH", "SIDE_LOG"]
argv = ["sh", "-c", "echo pair{pair} ${{part.key}} >> \"$SIDE_LOG\"; sleep 0.05; tail -n {pair} {{in.x}}/x.txt > {{out}}/t.txt"]
outputs = ["t.txt"]

[nodes.own]
kind = "exec"
inputs = {{ s = "sum", t = "pair" }}
inherit_env = ["PATH", "SIDE_LOG"]
argv = ["sh", "-c", "echo own{i} >> \"$SIDE_LOG\"; cat {{in.s}}/sum.txt {{in.t}}/*/t.txt | awk '{{s += $1}} END {{print s * {i}}}' > {{out}}/own.txt"]
outputs = ["own.txt"]
"#
    )
}

const PARTS: [(&str, u64); 8] = [
    ("a", 100),
    ("b", 200),
    ("c", 300),
    ("d", 400),
    ("e", 500),
    ("f", 600),
    ("g", 700),
    ("h", 800),
];

fn project() -> Project {
    let p = Project::new();
    let mut csv = String::from("id,n\n");
    for (k, n) in PARTS {
        csv.push_str(&format!("{k},{n}\n"));
    }
    p.write("parts.csv", &csv);
    for i in 0..4 {
        p.write(&format!("p{i}.toml"), &pipeline(i));
    }
    p
}

fn dragflow(p: &Project, cache: &Path, log: &Path, args: &[&str]) -> Command {
    let mut c = Command::new(bin());
    c.arg("--cache")
        .arg(cache)
        .args(args)
        .current_dir(p.path())
        .env_remove("DRAGFLOW_CACHE")
        .env("SIDE_LOG", log)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    c
}

/// What pipeline `i` must compute, from the closed forms: sum of 1..n over the parts, and
/// the last `pair` numbers of each part.
fn expected_own(i: usize) -> u64 {
    let sum: u64 = PARTS.iter().map(|(_, n)| n * (n + 1) / 2).sum();
    let pair = (i / 2) as u64;
    let tails: u64 = PARTS
        .iter()
        .map(|(_, n)| (0..pair).map(|k| n - k).sum::<u64>())
        .sum();
    (sum + tails) * i as u64
}

#[test]
fn four_overlapping_runs_and_a_collection_share_one_cache() {
    let p = project();
    let cache = p.path().join("cache");
    let log = p.path().join("side.log");
    let runs: Vec<_> = (0..4)
        .map(|i| {
            dragflow(
                &p,
                &cache,
                &log,
                &["run", &format!("p{i}.toml"), "--json", "-j", "2"],
            )
            .spawn()
            .unwrap()
        })
        .collect();
    // A collection while they run: it must wait for them, say so, and then keep what
    // they computed (they are the last four runs).
    std::thread::sleep(Duration::from_millis(300));
    let gc = dragflow(&p, &cache, &log, &["cache", "gc", "--keep-runs", "4"])
        .spawn()
        .unwrap();
    let outs: Vec<Run> = runs
        .into_iter()
        .map(|c| Run::from(c.wait_with_output().unwrap()))
        .collect();
    let gc = Run::from(gc.wait_with_output().unwrap());
    for (i, r) in outs.iter().enumerate() {
        assert_eq!(r.code, 0, "run {i}: {}", r.stderr);
        assert!(!r.stderr.contains("panicked"), "{}", r.stderr);
    }
    assert_eq!(gc.code, 0, "{}", gc.stderr);
    assert!(
        gc.stderr.contains("waiting: runs are using"),
        "the collection says it waits: {}",
        gc.stderr
    );
    assert!(
        gc.stdout.contains("removed 0 action entries"),
        "{}",
        gc.stdout
    );

    // Every instance of the union was computed exactly once, by one of the four.
    let mut computed: BTreeMap<String, usize> = BTreeMap::new();
    for line in std::fs::read_to_string(&log).unwrap().lines() {
        *computed.entry(line.to_string()).or_default() += 1;
    }
    let twice: Vec<_> = computed.iter().filter(|(_, n)| **n > 1).collect();
    assert!(twice.is_empty(), "computed more than once: {twice:?}");
    let mut expected: Vec<String> = vec!["sum".into()];
    for (k, _) in PARTS {
        expected.push(format!("gen {k}"));
        expected.push(format!("pair0 {k}"));
        expected.push(format!("pair1 {k}"));
    }
    expected.extend((0..4).map(|i| format!("own{i}")));
    expected.sort();
    assert_eq!(computed.keys().cloned().collect::<Vec<_>>(), expected);
    let ran: usize = outs.iter().map(|r| r.with_status("ran").len()).sum();
    assert_eq!(ran, expected.len(), "the reports agree with the side log");

    // Nothing is corrupt, nothing was lost to the collection, and the numbers are right.
    let v = dragflow(&p, &cache, &log, &["cache", "verify"])
        .output()
        .unwrap();
    assert!(v.status.success(), "{}", String::from_utf8_lossy(&v.stdout));
    for i in 0..4 {
        let r = Run::from(
            dragflow(&p, &cache, &log, &["run", &format!("p{i}.toml"), "--json"])
                .output()
                .unwrap(),
        );
        assert_eq!(r.code, 0, "{}", r.stderr);
        assert!(
            r.with_status("ran").is_empty(),
            "p{i} after gc: {}",
            r.stdout
        );
        let out = p.path().join(format!("out{i}"));
        let s = dragflow(
            &p,
            &cache,
            &log,
            &[
                "show",
                &format!("p{i}.toml"),
                "own.out",
                "--out",
                &out.to_string_lossy(),
            ],
        )
        .output()
        .unwrap();
        assert!(s.status.success(), "{}", String::from_utf8_lossy(&s.stderr));
        let got = std::fs::read_to_string(out.join("own.txt")).unwrap();
        assert_eq!(got.trim(), expected_own(i).to_string(), "p{i}");
    }
    assert_eq!(
        std::fs::read_to_string(&log).unwrap().lines().count(),
        expected.len(),
        "the reruns computed nothing"
    );
}
