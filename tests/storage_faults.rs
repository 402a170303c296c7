//! Storage faults: a read-only cache, a full disk at every point of a run, objects deleted
//! and entries truncated behind the cache's back, outputs edited by the user. Each must
//! give a clear message, recompute where it can, never panic, never serve a wrong result
//! and never leave a half-written artifact where a run would find it.
//!
//! The read-only and full-disk cases mount a small tmpfs and need root; elsewhere they
//! say they skip, and with `DRAGFLOW_REQUIRE_MOUNTS=1` (CI) they fail instead.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::process::Command;

use crate::common::{Project, Run, bin};

/// A chain of six steps, each writing about 150 kB, and a small final step.
fn chain() -> String {
    let mut toml = String::from(
        "[nodes.s0]\nkind = \"exec\"\nargv = [\"sh\", \"-c\", \"seq 1 25000 > {out}/x.txt\"]\noutputs = [\"x.txt\"]\n",
    );
    for i in 1..6 {
        toml.push_str(&format!(
            "\n[nodes.s{i}]\nkind = \"exec\"\ninputs = {{ prev = \"s{}\" }}\nargv = [\"sh\", \"-c\", \"sed 's/$/.{i}/' {{in.prev}}/x.txt > {{out}}/x.txt\"]\noutputs = [\"x.txt\"]\n",
            i - 1
        ));
    }
    toml.push_str("\n[nodes.last]\nkind = \"exec\"\ninputs = { prev = \"s5\" }\nargv = [\"sh\", \"-c\", \"tail -n 2 {in.prev}/x.txt > {out}/x.txt\"]\noutputs = [\"x.txt\"]\n");
    toml
}

/// The final output of a clean run, from the closed form.
const LAST: &str = "24999.1.2.3.4.5\n25000.1.2.3.4.5\n";

fn dragflow(p: &Project, cache: &Path, args: &[&str]) -> Run {
    Run::from(
        Command::new(bin())
            .arg("--cache")
            .arg(cache)
            .args(args)
            .current_dir(p.path())
            .env_remove("DRAGFLOW_CACHE")
            .output()
            .expect("run dragflow"),
    )
}

fn no_panic(r: &Run, what: &str) {
    assert!(
        !r.stderr.contains("panicked") && !r.stderr.contains("RUST_BACKTRACE"),
        "{what}: dragflow panicked:\n{}",
        r.stderr
    );
    assert!(r.code >= 0, "{what}: killed by a signal:\n{}", r.stderr);
}

fn last_output(p: &Project, cache: &Path, dir: &str) -> String {
    let r = dragflow(p, cache, &["show", "chain.toml", "last.out", "--out", dir]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    p.read(&format!("{dir}/x.txt"))
}

fn verify_clean(p: &Project, cache: &Path, what: &str) {
    let v = dragflow(p, cache, &["cache", "verify"]);
    no_panic(&v, what);
    assert_eq!(
        v.code, 0,
        "cache verify after {what}:\n{}{}",
        v.stdout, v.stderr
    );
}

fn files_under(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).into_iter().flatten().flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.push(p);
            }
        }
    }
    out.sort();
    out
}

/// A tmpfs mounted for one test, unmounted when dropped.
struct Tmpfs {
    dir: tempfile::TempDir,
}

impl Tmpfs {
    /// `None` (after saying so) where the test cannot mount one.
    fn mount(size_kb: u64) -> Option<Tmpfs> {
        let dir = tempfile::tempdir().unwrap();
        // SAFETY: geteuid has no preconditions.
        let root = unsafe { libc::geteuid() } == 0;
        let ok = root
            && Command::new("mount")
                .args(["-t", "tmpfs", "-o", &format!("size={size_kb}k"), "tmpfs"])
                .arg(dir.path())
                .status()
                .is_ok_and(|s| s.success());
        if !ok {
            assert!(
                std::env::var("DRAGFLOW_REQUIRE_MOUNTS").is_err(),
                "DRAGFLOW_REQUIRE_MOUNTS is set but a tmpfs could not be mounted (root: {root})"
            );
            eprintln!("skipping: mounting a tmpfs needs root (root: {root})");
            return None;
        }
        Some(Tmpfs { dir })
    }

    fn path(&self) -> &Path {
        self.dir.path()
    }

    fn remount(&self, opts: &str) {
        let s = Command::new("mount")
            .args(["-o", &format!("remount,{opts}")])
            .arg(self.path())
            .status()
            .unwrap();
        assert!(s.success(), "remount {opts}");
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg(self.dir.path()).status();
    }
}

#[test]
fn a_read_only_cache_is_refused_with_a_clear_message_and_keeps_its_results() {
    let Some(fs) = Tmpfs::mount(8192) else { return };
    let p = Project::new();
    p.write("chain.toml", &chain());
    let cache = fs.path().join("cache");
    let first = dragflow(&p, &cache, &["run", "chain.toml", "-q"]);
    assert_eq!(first.code, 0, "{}", first.stderr);
    fs.remount("ro");
    // A changed step cannot be stored: a clear error, exit 1, nothing half-done.
    let changed = dragflow(
        &p,
        &cache,
        &[
            "run",
            "chain.toml",
            "--set",
            "last.argv=[\"sh\", \"-c\", \"tail -n 1 {in.prev}/x.txt > {out}/x.txt\"]",
        ],
    );
    no_panic(&changed, "read-only run");
    assert_eq!(changed.code, 1, "{}", changed.stderr);
    assert!(
        changed.stderr.contains("read-only") || changed.stderr.contains("Read-only"),
        "{}",
        changed.stderr
    );
    assert!(
        changed.stderr.contains(&cache.display().to_string()),
        "the message names the cache: {}",
        changed.stderr
    );
    // What is there can still be read.
    assert_eq!(last_output(&p, &cache, "o1"), LAST);
    let v = dragflow(&p, &cache, &["cache", "verify"]);
    no_panic(&v, "verify of a read-only cache");
    assert_eq!(v.code, 0, "{}{}", v.stdout, v.stderr);
    // Writable again: everything is still cached and the change runs.
    fs.remount("rw");
    let again = dragflow(&p, &cache, &["run", "chain.toml", "--json"]);
    assert_eq!(again.code, 0, "{}", again.stderr);
    assert!(again.with_status("ran").is_empty(), "{}", again.stdout);
    verify_clean(&p, &cache, "the read-only episode");
}

#[test]
fn a_full_disk_fails_cleanly_at_every_point_and_nothing_computed_is_lost() {
    // The chain needs about 1.3 MB at its peak; ballast leaves less and less room, so the
    // disk fills up inside a command, while storing objects, entries or the run record.
    let Some(fs) = Tmpfs::mount(4096) else { return };
    let p = Project::new();
    p.write("chain.toml", &chain());
    let cache = fs.path().join("cache");
    let ballast = fs.path().join("ballast");
    let (mut failed, mut points, mut unstored) = (0, BTreeSet::new(), 0);
    for step in 0..24u64 {
        let _ = std::fs::remove_dir_all(&cache);
        let size = step * 4_000_000 / 24;
        std::fs::write(&ballast, vec![0u8; size as usize])
            .unwrap_or_else(|e| panic!("ballast {size}: {e}"));
        let r = dragflow(&p, &cache, &["run", "chain.toml", "--json"]);
        no_panic(&r, &format!("ballast {size}"));
        let what = format!("ballast {size} B");
        let ran: BTreeSet<String> = if r.stdout.trim().is_empty() {
            BTreeSet::new()
        } else {
            r.with_status("ran").into_iter().collect()
        };
        if r.code != 0 {
            failed += 1;
            assert_eq!(r.code, 1, "{what}: {}", r.stderr);
            let all = format!("{}{}", r.stdout, r.stderr);
            assert!(
                all.contains("No space left on device"),
                "{what}: not a clear message:\n{all}"
            );
            points.insert(ran.len());
        }
        // Nothing half-written is visible: the cache verifies (or, with no room even
        // to open it, there is nothing in it a run could take).
        verify_clean(&p, &cache, &what);
        std::fs::remove_file(&ballast).unwrap();
        let rerun = dragflow(&p, &cache, &["run", "chain.toml", "--json"]);
        assert_eq!(rerun.code, 0, "{what}, with room again: {}", rerun.stderr);
        let again: BTreeSet<String> = rerun.with_status("ran").into_iter().collect();
        // What finished is kept, unless the run said it could not store it (the disk
        // filled up while its result was being stored).
        let lost: Vec<&String> = ran
            .intersection(&again)
            .filter(|id| !r.stderr.contains(&format!("{id}: result not cached")))
            .collect();
        assert!(
            lost.is_empty(),
            "{what}: finished work was lost silently: {lost:?}\n{}",
            r.stderr
        );
        unstored += ran.intersection(&again).count();
        assert_eq!(last_output(&p, &cache, &format!("o{step}")), LAST, "{what}");
        verify_clean(&p, &cache, &format!("{what}, the rerun"));
    }
    eprintln!(
        "24 fill levels: {failed} runs hit a full disk, after {points:?} finished instances; {unstored} results reported as not stored"
    );
    assert!(failed >= 8, "only {failed} runs hit the full disk");
    assert!(
        points.len() >= 3,
        "the disk filled at too few points: {points:?}"
    );
}

/// The object file holding `content`.
fn object_with(cache: &Path, content: &[u8]) -> PathBuf {
    files_under(&cache.join("objects"))
        .into_iter()
        .find(|o| std::fs::read(o).is_ok_and(|b| b == content))
        .expect("object")
}

#[test]
fn an_object_deleted_behind_the_caches_back_is_noticed_and_recomputed() {
    let p = Project::new();
    p.write("chain.toml", &chain());
    let cache = p.path().join("cache");
    assert_eq!(dragflow(&p, &cache, &["run", "chain.toml", "-q"]).code, 0);
    // The output of s3 (read by s4) and the final output.
    let s3: Vec<u8> = {
        let dir = p.path().join("s3");
        assert_eq!(
            dragflow(
                &p,
                &cache,
                &[
                    "show",
                    "chain.toml",
                    "s3.out",
                    "--out",
                    &dir.to_string_lossy()
                ]
            )
            .code,
            0
        );
        std::fs::read(dir.join("x.txt")).unwrap()
    };
    std::fs::remove_file(object_with(&cache, &s3)).unwrap();
    std::fs::remove_file(object_with(&cache, LAST.as_bytes())).unwrap();
    let r = dragflow(&p, &cache, &["run", "chain.toml", "--json"]);
    no_panic(&r, "deleted objects");
    assert_eq!(r.code, 0, "{}", r.stderr);
    let ran: BTreeSet<String> = r.with_status("ran").into_iter().collect();
    assert_eq!(ran, ["last", "s3"].map(String::from).into(), "{}", r.stdout);
    for id in ["last", "s3"] {
        let reason = r.node(id)["reason"]
            .as_str()
            .unwrap_or_default()
            .to_string();
        assert!(reason.contains("missing"), "{id}: {reason}");
    }
    assert_eq!(last_output(&p, &cache, "o"), LAST);
    verify_clean(&p, &cache, "deleted objects");
    // `cache verify` finds a deletion too, and drops the entry that needed it.
    std::fs::remove_file(object_with(&cache, LAST.as_bytes())).unwrap();
    let v = dragflow(&p, &cache, &["cache", "verify"]);
    no_panic(&v, "verify");
    assert_eq!(v.code, 1, "{}", v.stdout);
    let r = dragflow(&p, &cache, &["run", "chain.toml", "--json"]);
    assert_eq!(r.with_status("ran"), ["last"]);
}

#[test]
fn truncated_action_entries_are_recomputed_at_every_length() {
    let p = Project::new();
    p.write("chain.toml", &chain());
    let cache = p.path().join("cache");
    assert_eq!(dragflow(&p, &cache, &["run", "chain.toml", "-q"]).code, 0);
    let entries = files_under(&cache.join("actions"));
    assert_eq!(entries.len(), 7);
    let original: Vec<Vec<u8>> = entries.iter().map(|e| std::fs::read(e).unwrap()).collect();
    let len = original.iter().map(Vec::len).min().unwrap();
    let mut cuts = 0;
    for cut in (0..len).step_by((len / 12).max(1)) {
        // Truncate every entry at `cut` bytes: each run must recompute all seven.
        for e in &entries {
            let f = std::fs::OpenOptions::new().write(true).open(e).unwrap();
            f.set_len(cut as u64).unwrap();
        }
        let r = dragflow(&p, &cache, &["run", "chain.toml", "--json"]);
        no_panic(&r, &format!("entries cut at {cut}"));
        assert_eq!(r.code, 0, "cut at {cut}: {}", r.stderr);
        // Early cutoff may stop the ripple, but every damaged entry whose instance was
        // asked for is recomputed rather than trusted.
        assert!(
            r.with_status("cached").is_empty(),
            "cut at {cut}: {}",
            r.stdout
        );
        assert_eq!(last_output(&p, &cache, &format!("o{cut}")), LAST);
        cuts += 1;
    }
    // The recomputed entries name the same outputs (their object stamps differ: new files).
    let outputs = |bytes: &[u8]| -> serde_json::Value {
        let text = String::from_utf8_lossy(bytes);
        let body = text.split_once('\n').map_or("", |(_, b)| b);
        serde_json::from_str::<serde_json::Value>(body).expect("entry JSON")["outputs"].clone()
    };
    for (e, bytes) in entries.iter().zip(&original) {
        assert_eq!(
            outputs(&std::fs::read(e).unwrap()),
            outputs(bytes),
            "{}",
            e.display()
        );
    }
    eprintln!("{cuts} truncation lengths");
    verify_clean(&p, &cache, "truncated entries");
}

#[test]
fn outputs_edited_by_the_user_never_change_what_the_cache_serves() {
    let p = Project::new();
    p.write("chain.toml", &chain());
    let cache = p.path().join("cache");
    assert_eq!(dragflow(&p, &cache, &["run", "chain.toml", "-q"]).code, 0);
    // An exported copy edited: the cache is not affected.
    assert_eq!(last_output(&p, &cache, "mine"), LAST);
    std::fs::write(p.path().join("mine/x.txt"), "edited\n").unwrap();
    let r = dragflow(&p, &cache, &["run", "chain.toml", "--json"]);
    assert!(r.with_status("ran").is_empty(), "{}", r.stdout);
    assert_eq!(last_output(&p, &cache, "again"), LAST);
    // The file inside the cache edited in place, even with its size and times put back:
    // `verify` finds it, and a run never serves it.
    let forged = LAST.replace("24999", "24998");
    let forge = |cache: &Path| {
        let victim = object_with(cache, LAST.as_bytes());
        let meta = std::fs::metadata(&victim).unwrap();
        assert_eq!(forged.len(), LAST.len());
        std::fs::write(&victim, &forged).unwrap();
        let f = std::fs::File::options().write(true).open(&victim).unwrap();
        f.set_times(
            std::fs::FileTimes::new()
                .set_modified(meta.modified().unwrap())
                .set_accessed(meta.accessed().unwrap()),
        )
        .unwrap();
    };
    forge(&cache);
    let v = dragflow(&p, &cache, &["cache", "verify"]);
    assert_eq!(v.code, 1, "{}", v.stdout);
    assert!(v.stdout.contains("corrupt object"), "{}", v.stdout);
    let r = dragflow(&p, &cache, &["run", "chain.toml", "--json"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    assert_eq!(r.with_status("ran"), ["last"]);
    // Forged again, and read by `show` before anything else looks: refused, not served.
    forge(&cache);
    let shown = dragflow(
        &p,
        &cache,
        &["show", "chain.toml", "last.out", "--out", "forged"],
    );
    no_panic(&shown, "show of an edited object");
    assert_ne!(shown.code, 0, "{}", shown.stderr);
    assert!(shown.stderr.contains("corrupt"), "{}", shown.stderr);
    assert_ne!(
        p.read("forged/x.txt"),
        forged,
        "an edited object was served"
    );
    let r = dragflow(&p, &cache, &["run", "chain.toml", "--json"]);
    assert_eq!(r.with_status("ran"), ["last"]);
    assert_eq!(last_output(&p, &cache, "fixed"), LAST);
}
