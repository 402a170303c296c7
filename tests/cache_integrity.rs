//! The cache under abuse: corrupted objects, concurrent runs, `kill -9` mid-run.

use std::collections::BTreeMap;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Duration;

use crate::common::{Project, bin, sorted};

const CHAIN: &str = include_str!("pipelines/chain.toml");

fn objects(cache: &Path) -> Vec<std::path::PathBuf> {
    let mut v = Vec::new();
    for shard in std::fs::read_dir(cache.join("objects")).unwrap().flatten() {
        for f in std::fs::read_dir(shard.path()).unwrap().flatten() {
            v.push(f.path());
        }
    }
    v.sort();
    v
}

#[test]
fn a_corrupted_object_is_detected_discarded_and_recomputed() {
    let p = Project::new();
    p.write("chain.toml", CHAIN);
    p.write("words.txt", "one two three\n");
    p.run_ok("chain.toml", &[]);
    // Find the object holding report.txt ("words=6\n") and damage it by hand.
    let cache = p.path().join(".dragflow");
    let victim = objects(&cache)
        .into_iter()
        .find(|o| std::fs::read(o).unwrap() == b"words=6\n")
        .expect("object of report.txt");
    std::fs::write(&victim, b"words=7\n").unwrap();
    let r = p.run_ok("chain.toml", &[]);
    assert_eq!(r.with_status("ran"), sorted(&["report"]));
    let reason = r.node("report")["reason"].as_str().unwrap().to_string();
    assert!(
        reason.contains("is corrupt") && reason.contains("recomputing"),
        "{reason}"
    );
    let out = p.dragflow(&["show", "chain.toml", "report.out", "--out", "o"]);
    assert_eq!(out.code, 0, "{}", out.stderr);
    assert_eq!(
        p.read("o/report.txt"),
        "words=6\n",
        "the corrupt bytes were never served"
    );
    // `cache verify` finds nothing wrong now, and finds a fresh corruption.
    let v = p.dragflow(&["cache", "verify", "chain.toml"]);
    assert_eq!(v.code, 0, "{}", v.stdout);
    let victim = objects(&cache)
        .into_iter()
        .find(|o| std::fs::read(o).unwrap() == b"6\n")
        .expect("object of n.txt");
    std::fs::write(&victim, b"7\n").unwrap();
    let v = p.dragflow(&["cache", "verify", "chain.toml"]);
    assert_eq!(v.code, 1);
    assert!(
        v.stdout.contains("corrupt object") && v.stdout.contains("will be recomputed"),
        "{}",
        v.stdout
    );
    let r = p.run_ok("chain.toml", &[]);
    assert_eq!(
        r.with_status("ran"),
        sorted(&["double"]),
        "report is cut off: same bytes"
    );
}

#[test]
fn a_damaged_action_entry_is_treated_as_absent() {
    let p = Project::new();
    p.write("chain.toml", CHAIN);
    p.write("words.txt", "a b\n");
    let first = p.run_ok("chain.toml", &[]);
    let key = first.node("label")["key"].as_str().unwrap().to_string();
    let entry = p
        .path()
        .join(".dragflow/actions")
        .join(&key[..2])
        .join(&key[2..]);
    let bytes = std::fs::read(&entry).unwrap();
    std::fs::write(&entry, &bytes[..bytes.len() / 2]).unwrap();
    let r = p.run_ok("chain.toml", &[]);
    assert_eq!(r.with_status("ran"), sorted(&["label"]));
    assert!(
        r.node("label")["reason"]
            .as_str()
            .unwrap()
            .contains("damaged")
    );
}

const SLOW: &str = r#"
[params]
log = "LOG"

[nodes.a]
kind = "exec"
argv = ["sh", "-c", "echo a >> ${params.log}; sleep 0.3; echo a > {out}/x"]
outputs = ["x"]

[nodes.b]
kind = "exec"
argv = ["sh", "-c", "echo b >> ${params.log}; sleep 0.3; echo b > {out}/x"]
outputs = ["x"]

[nodes.c]
kind = "exec"
inputs = { a = "a", b = "b" }
argv = ["sh", "-c", "echo c >> ${params.log}; sleep 0.2; cat {in.a}/x {in.b}/x > {out}/x"]
outputs = ["x"]

[nodes.d]
kind = "exec"
inputs = { c = "c" }
argv = ["sh", "-c", "echo d >> ${params.log}; sleep 0.2; cat {in.c}/x {in.c}/x > {out}/x"]
outputs = ["x"]
"#;

#[test]
fn two_concurrent_runs_share_the_cache_and_compute_each_node_once() {
    let p = Project::new();
    let log = p.path().join("compute.log");
    p.write("slow.toml", &SLOW.replace("LOG", &log.to_string_lossy()));
    let spawn = || {
        Command::new(bin())
            .args(["run", "slow.toml", "--json", "-j", "2"])
            .current_dir(p.path())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap()
    };
    let one = spawn();
    let two = spawn();
    let outs = [
        one.wait_with_output().unwrap(),
        two.wait_with_output().unwrap(),
    ];
    let mut ran: BTreeMap<String, usize> = BTreeMap::new();
    for o in &outs {
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        for n in v["nodes"].as_array().unwrap() {
            let status = n["status"].as_str().unwrap();
            assert!(status == "ran" || status == "cached", "{n}");
            if status == "ran" {
                *ran.entry(n["id"].as_str().unwrap().to_string())
                    .or_default() += 1;
            }
        }
    }
    let mut lines: Vec<String> = std::fs::read_to_string(&log)
        .unwrap()
        .lines()
        .map(str::to_string)
        .collect();
    lines.sort();
    assert_eq!(
        lines,
        ["a", "b", "c", "d"],
        "every node computed exactly once"
    );
    assert!(ran.values().all(|&n| n == 1), "{ran:?}");
    assert_eq!(ran.len(), 4);
    let v = p.dragflow(&["cache", "verify", "slow.toml"]);
    assert_eq!(v.code, 0, "{}", v.stdout);
}

fn final_output(p: &Project, dir: &str) -> String {
    let r = p.dragflow(&["show", "kill.toml", "last.out", "--out", dir]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    p.read(&format!("{dir}/x.txt"))
}

#[test]
fn a_run_killed_at_any_moment_leaves_a_cache_the_next_run_completes_correctly() {
    // A chain whose nodes write a few hundred kilobytes each, so a kill often lands
    // in the middle of storing an object or an entry.
    let mut toml = String::from(
        "[nodes.n0]\nkind = \"exec\"\nargv = [\"sh\", \"-c\", \"seq 1 40000 > {out}/x.txt\"]\noutputs = [\"x.txt\"]\n",
    );
    for i in 1..12 {
        toml.push_str(&format!(
            "\n[nodes.n{i}]\nkind = \"exec\"\ninputs = {{ prev = \"n{}\" }}\nargv = [\"sh\", \"-c\", \"sed 's/$/.{i}/' {{in.prev}}/x.txt > {{out}}/x.txt; sleep 0.05\"]\noutputs = [\"x.txt\"]\n",
            i - 1
        ));
    }
    toml.push_str("\n[nodes.last]\nkind = \"exec\"\ninputs = { prev = \"n11\" }\nargv = [\"sh\", \"-c\", \"tail -n 3 {in.prev}/x.txt > {out}/x.txt\"]\noutputs = [\"x.txt\"]\n");
    let clean = Project::new();
    clean.write("kill.toml", &toml);
    clean.run_ok("kill.toml", &[]);
    let expected = final_output(&clean, "o");
    assert!(expected.starts_with("39998.1.2.3"), "{expected}");

    let p = Project::new();
    p.write("kill.toml", &toml);
    for delay_ms in [15u64, 60, 110, 170, 260, 380] {
        let mut child = Command::new(bin())
            .args(["run", "kill.toml", "-q", "-j", "2"])
            .current_dir(p.path())
            .spawn()
            .unwrap();
        std::thread::sleep(Duration::from_millis(delay_ms));
        child.kill().unwrap(); // SIGKILL
        child.wait().unwrap();
    }
    p.run_ok("kill.toml", &[]);
    assert_eq!(final_output(&p, "o"), expected);
    // Every key and output equals the clean run's.
    let a = clean.run_ok("kill.toml", &[]);
    let b = p.run_ok("kill.toml", &[]);
    assert!(b.with_status("ran").is_empty());
    for (id, _) in a.statuses() {
        assert_eq!(a.node(&id)["key"], b.node(&id)["key"], "{id}");
    }
    let v = p.dragflow(&["cache", "verify", "kill.toml"]);
    assert_eq!(v.code, 0, "{}", v.stdout);
}
