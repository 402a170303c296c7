//! Crash torture: runs of a fan-out/gather pipeline, `cache gc` and `run --lock` are
//! SIGKILLed at random moments; after every kill `cache verify` must find the cache clean,
//! and at the end every key and every output must equal a clean run's in a fresh cache.
//!
//! The short form runs in CI (20 kills of runs, 10 of gc, 10 of lock). The long form:
//! `DRAGFLOW_TORTURE_KILLS=100 cargo test --test integration torture:: -- --nocapture` (the kills of gc
//! and lock scale with it); `DRAGFLOW_TORTURE_SEED` picks other moments.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use crate::common::{Project, Run, bin};

/// 12 parts, each written by `gen`, transformed by `proc`, and gathered by `gather`
/// and `final`. `salt` makes a new epoch of work.
const PIPELINE: &str = r#"
[params]
salt = "0"

[items.part]
csv = "parts.csv"
key = "id"

[nodes.seed]
kind = "exec"
argv = ["sh", "-c", "echo salt-${params.salt} > {out}/salt.txt"]
outputs = ["salt.txt"]

[nodes.gen]
kind = "exec"
foreach = "part"
inputs = { salt = "seed" }
argv = ["sh", "-c", "s=$(cat {in.salt}/salt.txt); seq 1 ${part.n} | sed \"s/$/ $s ${part.key}/\" > {out}/x.txt"]
outputs = ["x.txt"]

[nodes.proc]
kind = "exec"
foreach = "part"
inputs = { x = "gen" }
argv = ["sh", "-c", "sort -r {in.x}/x.txt > {out}/y.txt; tail -n 5 {in.x}/x.txt > {out}/tail.txt; sleep 0.01"]
outputs = ["y.txt", "tail.txt"]

[nodes.gather]
kind = "exec"
inputs = { ys = "proc" }
argv = ["sh", "-c", "cat {in.ys}/*/tail.txt > {out}/tails.txt; cat {in.ys}/*/y.txt | wc -l > {out}/lines.txt"]
outputs = ["tails.txt", "lines.txt"]

[nodes.final]
kind = "exec"
inputs = { g = "gather" }
argv = ["sh", "-c", "sort {in.g}/tails.txt | head -n 3 > {out}/first.txt"]
outputs = ["first.txt"]
"#;

fn parts_csv() -> String {
    let mut csv = String::from("id,n\n");
    for i in 0..12 {
        csv.push_str(&format!("p{i:02},{}\n", 15000 + 1000 * i));
    }
    csv
}

fn knob(name: &str, default: u64) -> u64 {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

/// splitmix64: the kill moments, reproducible from the seed the test prints.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    fn below(&mut self, n: u64) -> u64 {
        self.next() % n.max(1)
    }
}

struct Torture {
    project: Project,
    cache: PathBuf,
}

impl Torture {
    fn new() -> Torture {
        let project = Project::new();
        project.write("torture.toml", PIPELINE);
        project.write("parts.csv", &parts_csv());
        let cache = project.path().join("cache");
        Torture { project, cache }
    }

    fn command(&self, args: &[&str]) -> Command {
        let mut c = Command::new(bin());
        c.arg("--cache")
            .arg(&self.cache)
            .args(args)
            .current_dir(self.project.path())
            .env_remove("DRAGFLOW_CACHE")
            .stdout(Stdio::null())
            .stderr(Stdio::piped());
        c
    }

    fn run(&self, args: &[&str]) -> Run {
        Run::from(
            self.command(args)
                .stdout(Stdio::piped())
                .output()
                .expect("run dragflow"),
        )
    }

    fn spawn_run(&self, salt: u64, extra: &[&str]) -> Child {
        let set = format!("params.salt={salt}");
        let mut args = vec!["run", "torture.toml", "-q", "-j", "2", "--set", &set];
        args.extend_from_slice(extra);
        self.command(&args).spawn().expect("spawn dragflow")
    }

    /// Action entries in the cache: finished instances.
    fn entries(&self) -> usize {
        let Ok(shards) = std::fs::read_dir(self.cache.join("actions")) else {
            return 0;
        };
        shards
            .flatten()
            .map(|s| std::fs::read_dir(s.path()).map(|d| d.count()).unwrap_or(0))
            .sum()
    }

    /// `cache verify` must find nothing to repair.
    fn assert_clean(&self, after: &str) {
        let v = self.run(&["cache", "verify"]);
        assert_eq!(
            v.code, 0,
            "cache verify after {after}:\n{}\n{}",
            v.stdout, v.stderr
        );
        assert!(!v.stderr.contains("panicked"), "{}", v.stderr);
    }

    /// Runs epoch `salt` to the end with `--lock`; returns its lockfile's nodes.
    fn finish(&self, salt: u64) -> serde_json::Value {
        let set = format!("params.salt={salt}");
        let r = self.run(&["run", "torture.toml", "--lock", "--set", &set]);
        assert_eq!(r.code, 0, "epoch {salt}: {}", r.stderr);
        lock_nodes(self.project.path())
    }
}

fn lock_nodes(dir: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(dir.join("torture.toml.lock.json")).expect("lockfile");
    let v: serde_json::Value = serde_json::from_str(&text).expect("lockfile is JSON");
    v["nodes"].clone()
}

/// Kills `child` with SIGKILL; whether it was still running then.
fn kill(child: &mut Child) -> bool {
    let running = child.try_wait().ok().flatten().is_none();
    let _ = child.kill();
    let status = child.wait().expect("wait");
    if !running {
        let mut err = String::new();
        if let Some(mut e) = child.stderr.take() {
            use std::io::Read;
            let _ = e.read_to_string(&mut err);
        }
        assert!(status.success(), "a run that was not killed failed: {err}");
    }
    running
}

fn seed() -> u64 {
    let s = knob("DRAGFLOW_TORTURE_SEED", 20261221);
    eprintln!("torture seed {s} (DRAGFLOW_TORTURE_SEED)");
    s
}

#[test]
fn runs_killed_at_random_moments_lose_nothing_and_end_as_a_clean_run() {
    let target = knob("DRAGFLOW_TORTURE_KILLS", 20);
    let mut rng = Rng(seed());
    let t = Torture::new();
    let (mut kills, mut epoch, mut completed) = (0u64, 0u64, 0u64);
    let started = Instant::now();
    while kills < target {
        let before = t.entries();
        let mut child = t.spawn_run(epoch, &[]);
        // New work first: wait until this run has finished at least one instance of its
        // own (or ended), then let it go on for a random while before the kill.
        let deadline = Instant::now() + Duration::from_secs(60);
        while t.entries() == before && child.try_wait().ok().flatten().is_none() {
            assert!(Instant::now() < deadline, "no progress in 60 s");
            std::thread::sleep(Duration::from_millis(1));
        }
        std::thread::sleep(Duration::from_micros(rng.below(250_000)));
        if kill(&mut child) {
            kills += 1;
            assert!(
                t.entries() > before,
                "kill {kills}: the restart did no new work"
            );
            t.assert_clean(&format!("kill {kills} (epoch {epoch})"));
        } else {
            // The epoch finished before the kill: the next restarts get new work.
            completed += 1;
            epoch += 1;
        }
    }
    eprintln!(
        "{kills} kills survived over {} epochs ({completed} runs ended on their own) in {:.1} s",
        epoch + 1,
        started.elapsed().as_secs_f64()
    );
    let mut tortured = BTreeMap::new();
    for salt in 0..=epoch {
        tortured.insert(salt, t.finish(salt));
    }
    t.assert_clean("the final runs");
    // A second pass computes nothing: every instance is cached and intact.
    let again = t.run(&[
        "run",
        "torture.toml",
        "--json",
        "--set",
        &format!("params.salt={epoch}"),
    ]);
    assert!(
        again.stdout.contains("\"status\":\"cached\""),
        "{}",
        again.stdout
    );
    assert!(
        !again.stdout.contains("\"status\":\"ran\""),
        "{}",
        again.stdout
    );
    // Each epoch in a fresh cache, uninterrupted: the same keys and the same outputs.
    for (salt, nodes) in &tortured {
        let clean = Torture::new();
        let reference = clean.finish(*salt);
        assert_eq!(nodes.as_object().map(|m| m.len()), Some(27));
        assert_eq!(&reference, nodes, "epoch {salt} differs from a clean run");
    }
}

#[test]
fn a_collection_killed_at_random_moments_keeps_what_it_must_and_finishes_later() {
    let target = (knob("DRAGFLOW_TORTURE_KILLS", 20) / 2).max(5);
    let mut rng = Rng(seed() ^ 0x6763);
    let t = Torture::new();
    let mut mid_way = 0;
    for round in 0..target {
        // Fresh garbage each round: two old epochs, then the one to keep.
        let kept = 1000 + round;
        for salt in [2000 + 2 * round, 2001 + 2 * round, kept] {
            let r = t.run(&[
                "run",
                "torture.toml",
                "-q",
                "--set",
                &format!("params.salt={salt}"),
            ]);
            assert_eq!(r.code, 0, "{}", r.stderr);
        }
        let reference = t.finish(kept);
        let mut gc = t
            .command(&["cache", "gc", "--keep-runs", "1"])
            .spawn()
            .unwrap();
        std::thread::sleep(Duration::from_micros(rng.below(40_000)));
        if kill(&mut gc) {
            mid_way += 1;
        }
        t.assert_clean(&format!("gc kill {round}"));
        // The kept run is whole: nothing of it reruns and its outputs are unchanged.
        let set = format!("params.salt={kept}");
        let r = t.run(&["run", "torture.toml", "--json", "--lock", "--set", &set]);
        assert_eq!(r.code, 0, "{}", r.stderr);
        assert!(
            !r.stdout.contains("\"status\":\"ran\""),
            "gc kill {round} lost kept work: {}",
            r.stdout
        );
        assert_eq!(lock_nodes(t.project.path()), reference);
    }
    // A collection that is let finish removes the garbage the killed ones left.
    let gc = t.run(&["cache", "gc", "--keep-runs", "1"]);
    assert_eq!(gc.code, 0, "{}", gc.stderr);
    t.assert_clean("the last gc");
    eprintln!("{target} gc kills, {mid_way} of them before it had ended");
    assert!(mid_way > 0, "no kill landed before a collection ended");
}

#[test]
fn a_run_killed_while_writing_its_lockfile_leaves_the_old_one_or_the_new_one() {
    let target = (knob("DRAGFLOW_TORTURE_KILLS", 20) / 2).max(5);
    let mut rng = Rng(seed() ^ 0x6c6f);
    let t = Torture::new();
    let lockfile = t.project.path().join("torture.toml.lock.json");
    let mut mid_way = 0;
    for round in 0..target {
        // Most of the run is cached, so a kill lands near the lockfile's writing.
        let salt = round % 3;
        let mut child = t.spawn_run(salt, &["--lock"]);
        std::thread::sleep(Duration::from_micros(rng.below(if round < 3 {
            2_000_000
        } else {
            60_000
        })));
        if kill(&mut child) {
            mid_way += 1;
        }
        if lockfile.exists() {
            let text = std::fs::read_to_string(&lockfile).unwrap();
            let v: Result<serde_json::Value, _> = serde_json::from_str(&text);
            assert!(v.is_ok(), "round {round}: a torn lockfile:\n{text}");
        }
        t.assert_clean(&format!("lock kill {round}"));
    }
    let leftovers: Vec<_> = std::fs::read_dir(t.project.path())
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".tmp"))
        .collect();
    eprintln!("{target} lock kills, {mid_way} while running; leftover temporaries {leftovers:?}");
    let nodes = t.finish(7);
    let r = t.run(&["run", "torture.toml", "--locked", "--set", "params.salt=7"]);
    assert_eq!(r.code, 0, "--locked after the kills: {}", r.stderr);
    assert_eq!(nodes.as_object().map(|m| m.len()), Some(27));
}
