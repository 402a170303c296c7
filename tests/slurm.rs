//! `--executor slurm` against a real Slurm (CI starts one on localhost with
//! `scripts/slurm-local.sh`): a fan-out runs as job arrays, one per wave, its outputs
//! equal a local run's, a second run submits nothing; a task whose worker dies is retried,
//! one that keeps dying fails with Slurm's state and its log, Ctrl-C cancels the jobs, a
//! restarted controller submits only what is missing, a sweep goes through Slurm too. With
//! lease locks (`DRAGFLOW_LOCKS=lease`, as on a network file system), and once on a FUSE
//! mount where the file system type picks them.
//!
//! Without Slurm the tests say so and pass, unless `DRAGFLOW_REQUIRE_SLURM=1` (CI).

use std::collections::{BTreeMap, BTreeSet};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use crate::common::slurm::slurm_turn;
use crate::common::{Project, Run, bin};

/// Array job id -> number of its tasks, for every job Slurm knows of (all states).
fn slurm_arrays() -> BTreeMap<String, usize> {
    let o = Command::new("squeue")
        .args(["-h", "-r", "--states=all", "-o", "%F"])
        .output()
        .expect("squeue");
    let mut arrays = BTreeMap::new();
    for l in String::from_utf8_lossy(&o.stdout).lines() {
        if !l.trim().is_empty() {
            *arrays.entry(l.trim().to_string()).or_default() += 1;
        }
    }
    arrays
}

/// The executor's `slurm: …` summary line of a run ("" if there is none).
fn slurm_line(r: &Run) -> &str {
    r.stderr
        .lines()
        .find(|l| l.starts_with("slurm: "))
        .unwrap_or("")
}

/// Distinct array job ids Slurm knows of (all states).
fn slurm_jobs() -> BTreeSet<String> {
    slurm_arrays().into_keys().collect()
}

const FAN: &str = r#"
[items.particle]
csv = "particles.csv"

[items.fraction]
from = "particle"
field = "fraction"

[nodes.per]
kind = "exec"
foreach = "particle"
argv = ["sh", "-c", "echo ${particle.key},$(( ${particle.mass_g} * 3 )) > {out}/row.csv"]
outputs = ["row.csv"]

[nodes.group]
kind = "exec"
foreach = "fraction"
inputs = { rows = "per" }
argv = ["sh", "-c", "cat {in.rows}/*/row.csv | sort > {out}/rows.csv"]
outputs = ["rows.csv"]

[nodes.all]
kind = "exec"
inputs = { rows = "per" }
argv = ["sh", "-c", "cat {in.rows}/*/row.csv | awk -F, '{ s += $2 } END { print s }' > {out}/sum.txt"]
outputs = ["sum.txt"]

[executor]
poll_seconds = 0.2
# A list without ALL: the run's key must still reach the jobs (the executor adds it).
sbatch_args = ["--export=PATH,HOME,DRAGFLOW_LOCKS"]

[executor.resources]
cpus = 1
mem = "100M"
"#;

fn project() -> Project {
    let p = Project::new();
    let mut csv = String::from("key,fraction,mass_g\n");
    for i in 0..8 {
        csv.push_str(&format!("p{i},{},{}\n", ["a", "b"][i % 2], i + 1));
    }
    p.write("particles.csv", &csv);
    p.write("fan.toml", FAN);
    p
}

/// The command `dragflow ARGS` in the project, with lease locks as on a network file
/// system.
fn command(p: &Project, args: &[&str]) -> Command {
    let mut c = Command::new(bin());
    c.args(args)
        .current_dir(p.path())
        .env_remove("DRAGFLOW_CACHE")
        .env("DRAGFLOW_LOCKS", "lease");
    c
}

/// Runs `dragflow ARGS` (see [`command`]).
fn dragflow(p: &Project, args: &[&str]) -> Run {
    Run::from(command(p, args).output().expect("run dragflow"))
}

/// Node id -> output hashes, from a lockfile.
fn outputs(p: &Project, lock: &str) -> BTreeMap<String, serde_json::Value> {
    let v: serde_json::Value = serde_json::from_str(&p.read(lock)).expect("lockfile");
    v["nodes"]
        .as_object()
        .expect("nodes")
        .iter()
        .map(|(id, n)| (id.clone(), n["outputs"].clone()))
        .collect()
}

#[test]
fn a_fan_out_runs_as_one_job_array_per_wave_equals_a_local_run_and_reruns_submit_nothing() {
    let Some(_turn) = slurm_turn() else {
        return;
    };
    let p = project();
    let local = p.dragflow(&["run", "fan.toml", "--cache", "local", "--lock", "-q"]);
    assert_eq!(local.code, 0, "{}", local.stderr);
    std::fs::rename(
        p.path().join("fan.toml.lock.json"),
        p.path().join("local.lock.json"),
    )
    .unwrap();

    let before = slurm_jobs();
    let r = dragflow(
        &p,
        &[
            "run",
            "fan.toml",
            "--cache",
            "shared",
            "--executor",
            "slurm",
            "--lock",
            "--json",
        ],
    );
    assert_eq!(r.code, 0, "{}\n{}", r.stdout, r.stderr);
    let ran = r.with_status("ran");
    assert_eq!(ran.len(), 8 + 2 + 1, "{:?}", r.statuses());
    // Wave 1 is the eight `per` tasks, one array. The groups and `all` become ready as
    // the `per` results come in: one array for all three when those arrive in one poll,
    // else one per poll that made some ready.
    let line = slurm_line(&r);
    let arrays: BTreeMap<String, usize> = slurm_arrays()
        .into_iter()
        .filter(|(j, _)| !before.contains(j))
        .collect();
    let mut sizes: Vec<usize> = arrays.values().copied().collect();
    sizes.sort();
    assert_eq!(
        sizes.last(),
        Some(&8),
        "one array holds every `per`: {arrays:?}"
    );
    assert_eq!(sizes.iter().sum::<usize>(), 11, "{arrays:?}");
    assert!((2..=4).contains(&sizes.len()), "{arrays:?}");
    assert!(
        line.starts_with(&format!(
            "slurm: 11 task(s) in {} job array(s) (sbatch calls), 0 retried",
            sizes.len()
        )),
        "the executor's count agrees with Slurm's ({arrays:?}): {line}"
    );
    assert_eq!(
        outputs(&p, "fan.toml.lock.json"),
        outputs(&p, "local.lock.json"),
        "every output equals the local run's"
    );
    assert_eq!(
        p.read("fan.toml.lock.json").len(),
        p.read("local.lock.json").len()
    );
    // 3 × (1 + … + 8) = 108, read back from the cache.
    let show = p.dragflow(&[
        "show", "fan.toml", "all.out", "--cache", "shared", "--out", "o",
    ]);
    assert_eq!(show.code, 0, "{}", show.stderr);
    assert_eq!(p.read("o/sum.txt").trim(), "108");

    let again = dragflow(
        &p,
        &[
            "run",
            "fan.toml",
            "--cache",
            "shared",
            "--executor",
            "slurm",
            "--json",
        ],
    );
    assert_eq!(again.code, 0, "{}", again.stderr);
    assert_eq!(
        again.with_status("cached").len(),
        11,
        "{:?}",
        again.statuses()
    );
    assert!(
        slurm_line(&again).starts_with("slurm: 0 task(s) in 0 job array(s)"),
        "{}",
        again.stderr
    );
    assert_eq!(
        slurm_jobs().difference(&before).count(),
        sizes.len(),
        "the second run submitted no job"
    );
}

/// A node whose worker dies (SIGKILL from inside) on its first `dies` tries.
fn dying(p: &Project, dies: u32) -> String {
    let marker = p.path().join("tries");
    format!(
        r#"
[nodes.flaky]
kind = "exec"
argv = ["sh", "-c", "echo x >> {marker}; if [ $(wc -l < {marker}) -le {dies} ]; then kill -9 $PPID; sleep 5; fi; echo survived > {{out}}/ok.txt"]
outputs = ["ok.txt"]

[nodes.after]
kind = "exec"
inputs = {{ x = "flaky" }}
argv = ["sh", "-c", "cat {{in.x}}/ok.txt > {{out}}/ok.txt"]
outputs = ["ok.txt"]

[executor]
poll_seconds = 0.2
"#,
        marker = marker.display()
    )
}

#[test]
fn a_task_whose_worker_dies_is_retried_and_one_that_keeps_dying_fails_with_slurms_reason() {
    let Some(_turn) = slurm_turn() else {
        return;
    };
    let p = project();
    p.write("once.toml", &dying(&p, 1));
    let r = dragflow(
        &p,
        &[
            "run",
            "once.toml",
            "--executor",
            "slurm",
            "--retries",
            "1",
            "--json",
        ],
    );
    assert_eq!(r.code, 0, "{}\n{}", r.stdout, r.stderr);
    assert!(r.stderr.contains("ended FAILED"), "{}", r.stderr);
    assert!(
        r.stderr.contains("submitting it again (try 2 of 2)"),
        "{}",
        r.stderr
    );
    assert!(r.stderr.contains("1 retried"), "{}", r.stderr);
    assert_eq!(r.with_status("ran").len(), 2);
    assert_eq!(p.read("tries").lines().count(), 2);

    std::fs::remove_file(p.path().join("tries")).unwrap();
    p.write("always.toml", &dying(&p, 100));
    let r = dragflow(
        &p,
        &[
            "run",
            "always.toml",
            "--executor",
            "slurm",
            "--retries",
            "0",
            "--json",
        ],
    );
    assert_eq!(r.code, 1, "{}\n{}", r.stdout, r.stderr);
    let st = r.statuses();
    assert_eq!(st["flaky"], "failed");
    assert_eq!(st["after"], "skipped");
    let flaky = r.node("flaky");
    let reason = flaky["reason"].as_str().unwrap_or("");
    assert!(
        reason.contains("Slurm job") && reason.contains("ended FAILED"),
        "{reason}"
    );
    // The worker was killed: nothing of it is in the cache, and a local run computes it.
    std::fs::remove_file(p.path().join("tries")).unwrap();
    p.write("always.toml", &dying(&p, 0));
    let r = dragflow(&p, &["run", "always.toml", "--json"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
}

#[test]
fn ctrl_c_cancels_the_slurm_jobs_of_the_run() {
    let Some(_turn) = slurm_turn() else {
        return;
    };
    let p = project();
    p.write(
        "slow.toml",
        "[nodes.slow]\nkind = \"exec\"\nargv = [\"sleep\", \"120\"]\n\n[executor]\npoll_seconds = 0.2\n",
    );
    let before = slurm_jobs();
    let child = command(&p, &["run", "slow.toml", "--executor", "slurm", "--json"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Wait until the task runs.
    let t0 = Instant::now();
    let job = loop {
        let new: Vec<String> = slurm_jobs().difference(&before).cloned().collect();
        if let Some(j) = new.first() {
            let o = Command::new("squeue")
                .args(["-h", "-r", "-j", j, "-o", "%T"])
                .output()
                .unwrap();
            if String::from_utf8_lossy(&o.stdout).contains("RUNNING") {
                break j.clone();
            }
        }
        assert!(t0.elapsed() < Duration::from_secs(60), "the job never ran");
        std::thread::sleep(Duration::from_millis(200));
    };
    // SAFETY: signalling our own child.
    unsafe { libc::kill(child.id() as i32, libc::SIGINT) };
    let t1 = Instant::now();
    let out = child.wait_with_output().unwrap();
    assert!(
        t1.elapsed() < Duration::from_secs(20),
        "the controller took {:?} to stop",
        t1.elapsed()
    );
    assert_eq!(out.status.code(), Some(1));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("interrupted"), "{stdout}");
    // Slurm takes a moment (KillWait) from COMPLETING to CANCELLED.
    let t2 = Instant::now();
    let state = loop {
        let o = Command::new("squeue")
            .args(["-h", "-r", "--states=all", "-j", &job, "-o", "%T"])
            .output()
            .unwrap();
        let state = String::from_utf8_lossy(&o.stdout).trim().to_string();
        if state != "COMPLETING" && state != "RUNNING" || t2.elapsed() > Duration::from_secs(30) {
            break state;
        }
        std::thread::sleep(Duration::from_millis(200));
    };
    assert_eq!(state, "CANCELLED", "job {job}");
}

#[test]
fn a_restarted_controller_submits_only_what_is_not_finished() {
    let Some(_turn) = slurm_turn() else {
        return;
    };
    let p = project();
    // `all` is slow: the controller is killed while it runs, after every `per` finished.
    p.write(
        "restart.toml",
        &FAN.replace(
            "cat {in.rows}/*/row.csv | awk",
            "sleep 4; cat {in.rows}/*/row.csv | awk",
        ),
    );
    let before = slurm_jobs();
    let mut child = command(
        &p,
        &["run", "restart.toml", "--executor", "slurm", "--json"],
    )
    .stdout(Stdio::null())
    .stderr(Stdio::null())
    .spawn()
    .unwrap();
    // Wait for the array that holds `all` (the one after the eight `per`) to run.
    let t0 = Instant::now();
    loop {
        let o = Command::new("squeue")
            .args(["-h", "-r", "-n", "dragflow-exec", "-o", "%F|%T"])
            .output()
            .unwrap();
        let text = String::from_utf8_lossy(&o.stdout).to_string();
        let arrays = slurm_arrays();
        let later_running = text.lines().any(|l| {
            let (job, state) = l.split_once('|').unwrap_or(("", ""));
            state == "RUNNING" && !before.contains(job) && arrays.get(job).is_some_and(|n| *n < 8)
        });
        // Every `per` finished: the array of eight has no task pending or running (a
        // group becomes ready when its own fraction's `per` are done, which may be
        // before the other fraction's).
        let per_active = text.lines().any(|l| {
            let job = l.split_once('|').map_or("", |(j, _)| j);
            !before.contains(job) && arrays.get(job) == Some(&8)
        });
        if later_running && !per_active && slurm_jobs().difference(&before).count() >= 2 {
            break;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "never got to `all`: {text}"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    child.kill().unwrap(); // SIGKILL: no cancelling, no cleanup
    child.wait().unwrap();

    let r = dragflow(
        &p,
        &["run", "restart.toml", "--executor", "slurm", "--json"],
    );
    assert_eq!(r.code, 0, "{}\n{}", r.stdout, r.stderr);
    let st = r.statuses();
    let per_cached = st
        .iter()
        .filter(|(id, s)| id.starts_with("per[") && *s == "cached")
        .count();
    assert_eq!(per_cached, 8, "finished work is not redone: {st:?}");
    // At most the instances that were still out are submitted again; the orphaned task
    // of `all` keeps its key's lease, and the new one finds its result when it ends.
    let line = slurm_line(&r);
    let tasks: usize = line
        .trim_start_matches("slurm: ")
        .split(' ')
        .next()
        .and_then(|n| n.parse().ok())
        .unwrap_or(usize::MAX);
    assert!(tasks <= 3, "{line}");
    let show = p.dragflow(&["show", "restart.toml", "all.out", "--out", "o"]);
    assert_eq!(show.code, 0, "{}", show.stderr);
    assert_eq!(p.read("o/sum.txt").trim(), "108");
}

/// A FUSE mount of a fresh directory (bindfs), unmounted on drop.
struct FuseMount {
    dir: std::path::PathBuf,
    _src: tempfile::TempDir,
    _mnt: tempfile::TempDir,
}

impl FuseMount {
    fn new() -> Option<FuseMount> {
        let src = tempfile::tempdir().ok()?;
        let mnt = tempfile::tempdir().ok()?;
        let ok = Command::new("bindfs")
            .arg(src.path())
            .arg(mnt.path())
            .status()
            .is_ok_and(|s| s.success());
        ok.then(|| FuseMount {
            dir: mnt.path().to_path_buf(),
            _src: src,
            _mnt: mnt,
        })
    }
}

impl Drop for FuseMount {
    fn drop(&mut self) {
        let _ = Command::new("fusermount").arg("-u").arg(&self.dir).status();
    }
}

#[test]
fn a_cache_on_a_fuse_mount_locks_with_leases_and_serves_the_cluster() {
    let Some(_turn) = slurm_turn() else {
        return;
    };
    let Some(mount) = FuseMount::new() else {
        assert!(
            std::env::var_os("DRAGFLOW_REQUIRE_SLURM").is_none(),
            "DRAGFLOW_REQUIRE_SLURM is set but bindfs could not mount (FUSE)"
        );
        eprintln!("skipping: no FUSE mount here (bindfs, /dev/fuse)");
        return;
    };
    let p = project();
    let cache = mount.dir.join("cache");
    let cache = cache.to_str().unwrap();
    // No DRAGFLOW_LOCKS: the file system type decides.
    let r = p.dragflow(&[
        "run",
        "fan.toml",
        "--cache",
        cache,
        "--executor",
        "slurm",
        "--json",
    ]);
    assert_eq!(r.code, 0, "{}\n{}", r.stdout, r.stderr);
    assert!(r.stderr.contains("cache locks: leases"), "{}", r.stderr);
    assert_eq!(r.with_status("ran").len(), 11);
    // flock leaves its stripe files behind; every lease was removed by its holder.
    let left: Vec<_> = std::fs::read_dir(mount.dir.join("cache/locks"))
        .map(|rd| rd.flatten().map(|e| e.file_name()).collect())
        .unwrap_or_default();
    assert!(left.is_empty(), "{left:?}");
    let leases: Vec<_> = std::fs::read_dir(mount.dir.join("cache/leases"))
        .map(|rd| rd.flatten().map(|e| e.file_name()).collect())
        .unwrap_or_default();
    assert!(leases.is_empty(), "{leases:?}");
    let verify = p.dragflow(&["cache", "verify", "--cache", cache]);
    assert_eq!(verify.code, 0, "{}\n{}", verify.stdout, verify.stderr);
    let show = p.dragflow(&[
        "show", "fan.toml", "all.out", "--cache", cache, "--out", "o",
    ]);
    assert_eq!(show.code, 0, "{}", show.stderr);
    assert_eq!(p.read("o/sum.txt").trim(), "108");
    // A local run on the same cache finds everything.
    let again = p.dragflow(&["run", "fan.toml", "--cache", cache, "--json"]);
    assert_eq!(again.with_status("cached").len(), 11, "{}", again.stderr);
}

#[test]
fn a_sweep_runs_its_merged_graph_through_slurm_and_plain_runs_find_its_results() {
    let Some(_turn) = slurm_turn() else {
        return;
    };
    let p = Project::new();
    p.write("chain.toml", include_str!("pipelines/chain.toml"));
    p.write("words.txt", "one two three\n");
    let r = dragflow(
        &p,
        &[
            "sweep",
            "chain.toml",
            "--grid",
            "params.factor=2,3,4",
            "--executor",
            "slurm",
            "--json",
        ],
    );
    assert_eq!(r.code, 0, "{}\n{}", r.stdout, r.stderr);
    let status = r.point_statuses();
    assert_eq!(status, ["ok", "ok", "ok"]);
    // `count` and `label` once, `double` and `report` per factor; `words` (a source) is
    // scanned by the controller.
    let line = slurm_line(&r);
    assert!(line.starts_with("slurm: 8 task(s) in "), "{line}");
    assert!(line.contains("1 settled here"), "{line}");
    for factor in [2, 3, 4] {
        let set = format!("params.factor={factor}");
        let run = p.dragflow(&["run", "chain.toml", "--set", &set, "--json"]);
        assert_eq!(run.with_status("cached").len(), 5, "{}", run.stderr);
        let out = format!("o{factor}");
        let show = p.dragflow(&[
            "show",
            "chain.toml",
            "--set",
            &set,
            "report.out",
            "--out",
            &out,
        ]);
        assert_eq!(show.code, 0, "{}", show.stderr);
        assert_eq!(
            p.read(&format!("{out}/report.txt")).trim(),
            format!("words={}", 3 * factor)
        );
    }
}
