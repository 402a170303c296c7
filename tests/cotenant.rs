//! The hostile co-tenant: two real Unix users of one research group (dfalice and dfbob,
//! group dfshare, added by `scripts/cotenant-users.sh`) share a group cache and group
//! folders with umask 002, as the README's "Sharing a cache" describes. Bob plants links
//! and FIFOs, edits objects, entries, bundles and baselines, swaps `tmp/` for a link;
//! root plays a co-tenant on a file system that does not honour modes, forging a Slurm
//! outcome and altering a ticket. Each test then checks that Alice's runs, `gc`,
//! `verify`, `export`, `baseline save`, sweep and Slurm run touch nothing of hers outside
//! the cache and their outputs, refuse the forgeries by name, and compute the right
//! results.
//!
//! Needs root (to add the users and switch to them). Elsewhere the tests say they skip,
//! unless `DRAGFLOW_REQUIRE_COTENANT=1` (CI), where a skip is a failure.

use crate::common;

use std::collections::BTreeMap;
use std::os::unix::fs::{MetadataExt, PermissionsExt};
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use crate::common::slurm::slurm_turn;
use crate::common::{Run, bin};

/// A user of the group.
struct User {
    name: &'static str,
    uid: u32,
    gid: u32,
}

/// A machine with the two users, a folder for the test (`base`, 0755) holding the
/// dragflow binary where both can run it, and a group folder (`group`, root:dfshare,
/// 2775) as a cluster's project space would be.
struct Site {
    base: tempfile::TempDir,
    bin: PathBuf,
    alice: User,
    bob: User,
}

fn id_of(args: &[&str]) -> Option<u32> {
    let o = Command::new("id").args(args).output().ok()?;
    String::from_utf8_lossy(&o.stdout).trim().parse().ok()
}

fn user(name: &'static str) -> Option<User> {
    Some(User {
        name,
        uid: id_of(&["-u", name])?,
        gid: id_of(&["-g", name])?,
    })
}

/// The site, or `None` (the test skips) where this is not root or the users are absent.
fn site() -> Option<Site> {
    let root = id_of(&["-u"]) == Some(0);
    let users = user("dfalice").zip(user("dfbob"));
    let Some((alice, bob)) = users.filter(|_| root) else {
        assert!(
            std::env::var_os("DRAGFLOW_REQUIRE_COTENANT").is_none(),
            "DRAGFLOW_REQUIRE_COTENANT is set, but this is not root or the users dfalice and \
             dfbob are missing (scripts/cotenant-users.sh adds them)"
        );
        eprintln!(
            "skipping: needs root and the users of scripts/cotenant-users.sh (run it as root)"
        );
        return None;
    };
    assert_eq!(alice.gid, bob.gid, "both in the group dfshare");
    let base = tempfile::Builder::new()
        .prefix("dragflow-cotenant-")
        .tempdir_in("/tmp")
        .unwrap();
    chmod(base.path(), 0o755);
    // The test binary's folder is under root's home (0700): a link (or a copy) where
    // both users can run it.
    let dir = base.path().join("bin");
    std::fs::create_dir(&dir).unwrap();
    chmod(&dir, 0o755);
    let exe = dir.join("dragflow");
    if std::fs::hard_link(bin(), &exe).is_err() {
        std::fs::copy(bin(), &exe).unwrap();
    }
    chmod(&exe, 0o755);
    let site = Site {
        base,
        bin: exe,
        alice,
        bob,
    };
    let group = site.path("group");
    std::fs::create_dir(&group).unwrap();
    std::os::unix::fs::chown(&group, Some(0), Some(site.alice.gid)).unwrap();
    chmod(&group, 0o2775);
    for u in [&site.alice, &site.bob] {
        let home = site.path(u.name);
        std::fs::create_dir(&home).unwrap();
        std::os::unix::fs::chown(&home, Some(u.uid), Some(u.gid)).unwrap();
        chmod(&home, 0o755);
    }
    Some(site)
}

fn chmod(p: &Path, mode: u32) {
    std::fs::set_permissions(p, std::fs::Permissions::from_mode(mode)).unwrap();
}

fn mode(p: &Path) -> u32 {
    std::fs::symlink_metadata(p).unwrap().mode() & 0o7777
}

/// Every regular file below `dir`, sorted.
fn files(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        let Ok(rd) = std::fs::read_dir(&d) else {
            continue;
        };
        for e in rd.flatten() {
            let t = e.file_type().unwrap();
            if t.is_dir() {
                stack.push(e.path());
            } else if t.is_file() {
                out.push(e.path());
            }
        }
    }
    out.sort();
    out
}

/// Path -> content of every file below `dir` (what must not change).
fn snapshot(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    files(dir)
        .into_iter()
        .map(|p| {
            let b = std::fs::read(&p).unwrap();
            (p, b)
        })
        .collect()
}

/// Node id -> output hashes, from a lockfile.
fn outputs(lock: &Path) -> BTreeMap<String, serde_json::Value> {
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(lock).unwrap()).unwrap();
    v["nodes"]
        .as_object()
        .unwrap()
        .iter()
        .map(|(id, n)| (id.clone(), n["outputs"].clone()))
        .collect()
}

fn ok(r: &Run, what: &str) {
    assert_eq!(r.code, 0, "{what}:\n{}\n{}", r.stdout, r.stderr);
}

fn succeeded(o: &Output, what: &str) {
    assert!(
        o.status.success(),
        "{what}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
}

impl Site {
    fn path(&self, rel: &str) -> PathBuf {
        self.base.path().join(rel)
    }

    /// `argv` as `u`, with umask 002 and a clean environment, stopped after 5 minutes
    /// (an endless read would otherwise hang the test).
    fn command(&self, u: &User, cwd: &Path, argv: &[&str]) -> Command {
        let mut c = Command::new("timeout");
        c.args(["300", "setpriv"])
            .arg(format!("--reuid={}", u.uid))
            .arg(format!("--regid={}", u.gid))
            .arg("--clear-groups")
            .args(["sh", "-c", "umask 002; exec \"$@\"", "sh"])
            .args(argv)
            .current_dir(cwd)
            .env_clear()
            .env("PATH", "/usr/local/bin:/usr/bin:/bin")
            .env("HOME", self.path(u.name))
            .env("USER", u.name)
            .env("LANG", "C.UTF-8")
            // As on a cluster's network file system.
            .env("DRAGFLOW_LOCKS", "lease");
        if let Some(conf) = std::env::var_os("SLURM_CONF") {
            c.env("SLURM_CONF", conf);
        }
        c
    }

    /// `dragflow ARGS` as `u` in `cwd`.
    fn dragflow(&self, u: &User, cwd: &Path, args: &[&str]) -> Run {
        let mut argv = vec![self.bin.to_str().unwrap()];
        argv.extend_from_slice(args);
        Run::from(self.command(u, cwd, &argv).output().unwrap())
    }

    /// A shell command as `u` (Bob's moves).
    fn sh(&self, u: &User, script: &str) -> Output {
        self.command(u, self.base.path(), &["sh", "-c", script])
            .output()
            .unwrap()
    }

    /// `bytes` written to `path` by `u` (who must be allowed to).
    fn write_as(&self, u: &User, path: &Path, bytes: &[u8]) {
        use std::io::Write;
        let script = format!("cat > '{}'", path.display());
        let mut child = self
            .command(u, self.base.path(), &["sh", "-c", &script])
            .stdin(Stdio::piped())
            .spawn()
            .unwrap();
        child.stdin.take().unwrap().write_all(bytes).unwrap();
        assert!(
            child.wait().unwrap().success(),
            "{} writes {script}",
            u.name
        );
    }

    /// The README's example pipeline in a folder of `u`'s.
    fn example(&self, u: &User, rel: &str) -> PathBuf {
        let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("pipelines");
        let dir = self.path(rel);
        std::fs::create_dir_all(dir.join("data")).unwrap();
        std::fs::copy(src.join("example.toml"), dir.join("example.toml")).unwrap();
        std::fs::copy(
            src.join("data/particles.csv"),
            dir.join("data/particles.csv"),
        )
        .unwrap();
        self.give(&dir, u);
        dir
    }

    /// A file of `u`'s with `text` (a victim: it must never change).
    fn file(&self, u: &User, rel: &str, text: &str) -> PathBuf {
        let p = self.path(rel);
        std::fs::write(&p, text).unwrap();
        self.give(&p, u);
        p
    }

    /// Makes `u` the owner of everything at and below `p`.
    fn give(&self, p: &Path, u: &User) {
        let o = Command::new("chown")
            .args(["-R", &format!("{}:{}", u.uid, u.gid)])
            .arg(p)
            .output()
            .unwrap();
        succeeded(&o, "chown");
    }
}

#[test]
fn a_colleagues_links_fifos_and_edits_in_a_group_cache_change_nothing_and_results_stay_right() {
    let Some(s) = site() else {
        return;
    };
    let (alice, bob) = (&s.alice, &s.bob);
    let cache = s.path("group/cache");
    let c = cache.to_str().unwrap();
    let proj = s.example(alice, "dfalice/proj");
    let thesis = s.file(alice, "dfalice/thesis.tex", "six years");
    let t = thesis.to_str().unwrap();
    let home = s.path("dfalice");
    let untouched = |what: &str| {
        assert_eq!(
            std::fs::read_to_string(&thesis).unwrap(),
            "six years",
            "{what}"
        );
        let names: Vec<_> = std::fs::read_dir(&home)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        let mut names = names;
        names.sort();
        assert_eq!(names, ["proj", "thesis.tex"], "{what}");
    };

    // Alice's first run, in the group cache.
    let run = ["run", "example.toml", "--cache", c, "--lock", "--json"];
    let first = s.dragflow(alice, &proj, &run);
    ok(&first, "first run");
    let want = outputs(&proj.join("example.toml.lock.json"));
    assert!(want.len() > 10, "{want:?}");
    let mine = cache.join(format!("tmp/u{}", alice.uid));
    // (The set-group-id bit of the group's folders is inherited; it opens nothing.)
    assert_eq!(mode(&mine) & 0o777, 0o700);
    assert_eq!(std::fs::metadata(&mine).unwrap().uid(), alice.uid);
    // The group can write the cache (that is what sharing it means)…
    assert_eq!(
        std::fs::metadata(&cache).unwrap().gid(),
        alice.gid,
        "the group's"
    );
    // …but Bob can neither enter Alice's temporary space nor move or remove it.
    let m = mine.display();
    for script in [
        format!("ls {m}"),
        format!("touch {m}/planted"),
        format!("mv {m} {c}/tmp/stolen"),
        format!("rm -rf {m}"),
    ] {
        assert!(!s.sh(bob, &script).status.success(), "bob could: {script}");
    }

    // Bob's moves: a forged object (same name, other bytes), objects that are links to
    // Alice's thesis and to an endless device, entries that are a link and a FIFO,
    // links and a FIFO among the leases, and links in tmp/.
    let objects = files(&cache.join("objects"));
    let entries = files(&cache.join("actions"));
    assert!(objects.len() >= 3 && entries.len() >= 2, "{objects:?}");
    let (o0, o1, o2) = (
        objects[0].display(),
        objects[1].display(),
        objects[2].display(),
    );
    let (e0, e1) = (entries[0].display(), entries[1].display());
    let plants = [
        format!("rm -f {o0} && printf forged > {o0}"),
        format!("rm -f {o1} && ln -s {t} {o1}"),
        format!("rm -f {o2} && ln -s /dev/zero {o2}"),
        format!("rm -f {e0} && ln -s /dev/zero {e0}"),
        format!("rm -f {e1} && mkfifo {e1}"),
        format!("mkdir -p {c}/locks && ln -s /dev/zero {c}/locks/run-planted"),
        format!("mkfifo {c}/locks/run-fifo"),
        format!("ln -s {t} {c}/locks/gc-planted"),
        format!("ln -s {t} {c}/tmp/w-1-2-3"),
    ];
    for p in &plants {
        succeeded(&s.sh(bob, p), p);
    }

    // Alice runs again: it ends, recomputes what Bob broke, and gives the same results.
    let again = s.dragflow(alice, &proj, &run);
    ok(&again, "run after the plants");
    assert_eq!(outputs(&proj.join("example.toml.lock.json")), want);
    assert!(
        !again.with_status("ran").is_empty(),
        "what Bob broke is recomputed: {:?}",
        again.statuses()
    );
    untouched("after the run");
    for args in [
        &["cache", "verify", "example.toml", "--cache", c][..],
        &["cache", "gc", "example.toml", "--cache", c][..],
    ] {
        ok(&s.dragflow(alice, &proj, args), &format!("{args:?}"));
        untouched(&format!("{args:?}"));
    }
    // A sweep in the same cache: the default point is the run's, all cached.
    let sweep = s.dragflow(
        alice,
        &proj,
        &[
            "sweep",
            "example.toml",
            "--grid",
            "params.rho_air_kgpm3=1.1,1.204",
            "--cache",
            c,
            "--json",
        ],
    );
    ok(&sweep, "sweep");
    let status = sweep.point_statuses();
    assert_eq!(status, ["ok", "ok"]);
    let computed = s.dragflow(alice, &proj, &run);
    ok(&computed, "run after the sweep");
    assert_eq!(computed.with_status("ran"), Vec::<String>::new());
    assert_eq!(outputs(&proj.join("example.toml.lock.json")), want);
    untouched("after the sweep");

    // `show --out` into a group folder where Bob planted links at the names it writes.
    let shown = s.path("group/shown");
    succeeded(
        &s.sh(
            bob,
            &format!(
                "mkdir {d} && ln -s {t} {d}/table.csv && ln -s {t} {d}/table.parquet",
                d = shown.display()
            ),
        ),
        "bob prepares group/shown",
    );
    let show = s.dragflow(
        alice,
        &proj,
        &[
            "show",
            "example.toml",
            "means",
            "--out",
            shown.to_str().unwrap(),
            "--cache",
            c,
        ],
    );
    ok(&show, "show --out");
    for f in ["table.csv", "table.parquet"] {
        assert!(
            std::fs::symlink_metadata(shown.join(f)).unwrap().is_file(),
            "{f}"
        );
    }
    assert!(
        std::fs::read_to_string(shown.join("table.csv"))
            .unwrap()
            .starts_with("fraction,")
    );
    untouched("after show --out");

    // Bob swaps tmp/ for a link to Alice's folder: runs and gc refuse it by name.
    succeeded(
        &s.sh(
            bob,
            &format!("mv {c}/tmp {c}/tmp-old && ln -s {} {c}/tmp", home.display()),
        ),
        "bob swaps tmp/",
    );
    for args in [&run[..], &["cache", "gc", "example.toml", "--cache", c][..]] {
        let r = s.dragflow(alice, &proj, args);
        assert_ne!(r.code, 0, "{args:?} went ahead");
        assert!(
            r.stderr.contains("/cache/tmp is a symbolic link (to ") && r.stderr.contains("dfalice"),
            "{args:?}: {}",
            r.stderr
        );
        untouched(&format!("{args:?} with tmp/ a link"));
    }
    // Alice puts it back (the cache is hers): everything is still cached and right.
    succeeded(
        &s.sh(alice, &format!("rm {c}/tmp && mv {c}/tmp-old {c}/tmp")),
        "alice restores tmp/",
    );
    let last = s.dragflow(alice, &proj, &run);
    ok(&last, "run after the restore");
    assert_eq!(last.with_status("ran"), Vec::<String>::new());
    assert_eq!(outputs(&proj.join("example.toml.lock.json")), want);
    untouched("at the end");
}

#[test]
fn bundles_and_baselines_a_colleague_edits_in_a_group_folder_are_refused_or_left_alone() {
    let Some(s) = site() else {
        return;
    };
    let (alice, bob) = (&s.alice, &s.bob);
    let proj = s.example(alice, "dfalice/proj");
    let thesis = s.file(alice, "dfalice/thesis.tex", "six years");
    let t = thesis.to_str().unwrap();
    let before = snapshot(&s.path("dfalice"));
    let untouched = |what: &str| {
        let mut now = snapshot(&s.path("dfalice"));
        // The project's own outputs (its cache, lockfile and run records) may change.
        now.retain(|p, _| !p.starts_with(&proj) || before.contains_key(p));
        let mut then = before.clone();
        then.retain(|p, _| now.contains_key(p) || !p.starts_with(&proj));
        assert_eq!(
            now.keys().collect::<Vec<_>>(),
            then.keys().collect::<Vec<_>>(),
            "{what}"
        );
        assert_eq!(
            std::fs::read_to_string(&thesis).unwrap(),
            "six years",
            "{what}"
        );
    };
    ok(
        &s.dragflow(alice, &proj, &["run", "example.toml", "-q"]),
        "run",
    );

    // A baseline in the group folder, edited by Bob to name Alice's thesis.
    let gold = s.path("group/gold");
    ok(
        &s.dragflow(
            alice,
            &proj,
            &["baseline", "save", "example.toml", gold.to_str().unwrap()],
        ),
        "baseline save",
    );
    let bjson = gold.join("baseline.json");
    let edited = common::baseline_naming(
        &std::fs::read_to_string(&bjson).unwrap(),
        &["../../dfalice/thesis.tex", t],
    );
    s.write_as(bob, &bjson, edited.as_bytes());
    // And replaces the tolerances file by a link to a file that does not exist yet.
    let planted_target = s.path("dfalice/created-by-dragflow.txt");
    succeeded(
        &s.sh(
            bob,
            &format!(
                "rm {g}/tolerances.toml && ln -s {} {g}/tolerances.toml",
                planted_target.display(),
                g = gold.display()
            ),
        ),
        "bob plants tolerances.toml",
    );
    let save = s.dragflow(
        alice,
        &proj,
        &["baseline", "save", "example.toml", gold.to_str().unwrap()],
    );
    ok(&save, "baseline save over Bob's edit");
    assert!(
        save.stderr.contains("`../../dfalice/thesis.tex` leaves")
            && save.stderr.contains(&format!("`{t}` is absolute"))
            && save.stderr.contains("left alone"),
        "{}",
        save.stderr
    );
    assert!(
        !planted_target.exists(),
        "nothing made through the planted link"
    );
    untouched("after baseline save");
    // `check` does not read the tolerances through Bob's link.
    let check = s.dragflow(
        alice,
        &proj,
        &["baseline", "check", "example.toml", gold.to_str().unwrap()],
    );
    assert_eq!(check.code, 2, "{}\n{}", check.stdout, check.stderr);
    assert!(
        check
            .stderr
            .contains("tolerances.toml: is a symbolic link: refused"),
        "{}",
        check.stderr
    );
    succeeded(
        &s.sh(bob, &format!("rm {}/tolerances.toml", gold.display())),
        "bob removes his link",
    );
    s.write_as(bob, &bjson, edited.as_bytes());
    let check = s.dragflow(
        alice,
        &proj,
        &["baseline", "check", "example.toml", gold.to_str().unwrap()],
    );
    assert_eq!(check.code, 2, "{}\n{}", check.stdout, check.stderr);
    assert!(
        check.stderr.contains("`../../dfalice/thesis.tex` leaves"),
        "{}",
        check.stderr
    );

    // An export into the group folder, where Bob made the folder and planted the
    // archive's name as a link to the thesis.
    let bundles = s.path("group/bundles");
    succeeded(
        &s.sh(
            bob,
            &format!(
                "mkdir -p {d}/b && ln -s {t} {d}/b.tar.gz",
                d = bundles.display()
            ),
        ),
        "bob prepares group/bundles",
    );
    let b_dir = bundles.join("b");
    ok(
        &s.dragflow(
            alice,
            &proj,
            &[
                "export",
                "example.toml",
                "--to",
                b_dir.to_str().unwrap(),
                "-q",
            ],
        ),
        "export",
    );
    assert!(
        std::fs::symlink_metadata(bundles.join("b.tar.gz"))
            .unwrap()
            .is_file()
    );
    assert_eq!(
        std::fs::metadata(&b_dir).unwrap().uid(),
        alice.uid,
        "the bundle is Alice's"
    );
    untouched("after export");
    // It verifies as exported…
    let v = s.dragflow(alice, &proj, &["verify", b_dir.to_str().unwrap()]);
    ok(&v, "verify");
    // …and Bob's edits of it are refused by name.
    let info = b_dir.join("bundle.json");
    let original = std::fs::read_to_string(&info).unwrap();
    let mut edited: serde_json::Value = serde_json::from_str(&original).unwrap();
    edited["pipeline"] = "../../../dfalice/evil.toml".into();
    s.write_as(
        bob,
        &info,
        serde_json::to_string(&edited).unwrap().as_bytes(),
    );
    let v = s.dragflow(alice, &proj, &["verify", b_dir.to_str().unwrap()]);
    assert_eq!(v.code, 2, "{}\n{}", v.stdout, v.stderr);
    assert!(
        v.stderr.contains("`../../../dfalice/evil.toml` leaves"),
        "{}",
        v.stderr
    );
    s.write_as(bob, &info, original.as_bytes());
    let lock_path = b_dir.join("pipeline/example.toml.lock.json");
    let mut lock: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&lock_path).unwrap()).unwrap();
    lock["inputs"]["manifest"]["particles.csv"]["path"] = "../../../dfalice/thesis.tex".into();
    s.write_as(
        bob,
        &lock_path,
        serde_json::to_string(&lock).unwrap().as_bytes(),
    );
    let v = s.dragflow(alice, &proj, &["verify", b_dir.to_str().unwrap()]);
    assert_ne!(v.code, 0, "{}\n{}", v.stdout, v.stderr);
    assert!(
        v.stderr.contains("`../../../dfalice/thesis.tex` leaves"),
        "{}",
        v.stderr
    );
    untouched("after verify");
}

/// Waits up to a minute for the first ticket of a run to appear (one not in `seen`);
/// its path.
fn first_ticket(private: &Path, seen: &[PathBuf]) -> PathBuf {
    let start = Instant::now();
    loop {
        if let Some(t) = files(private).into_iter().find(|p| {
            p.file_name().is_some_and(|n| n == "0.json")
                && p.parent().is_some_and(|w| w.ends_with("w00000"))
                && !seen.contains(p)
        }) {
            return t;
        }
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "no ticket appeared"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

#[test]
fn slurm_waves_in_a_group_cache_are_private_and_a_forged_outcome_or_altered_ticket_is_refused() {
    let Some(s) = site() else {
        return;
    };
    let Some(_turn) = slurm_turn() else {
        return;
    };
    let (alice, bob) = (&s.alice, &s.bob);
    let cache = s.path("group/cache");
    let c = cache.to_str().unwrap();
    let proj = s.path("dfalice/proj");
    std::fs::create_dir(&proj).unwrap();
    let pipeline = |sleep: &str, begin: &str| {
        format!(
            "[nodes.slow]\nkind = \"exec\"\nargv = [\"sh\", \"-c\", \"sleep {sleep}; echo ok > {{out}}/ok.txt\"]\noutputs = [\"ok.txt\"]\n\n[executor]\npoll_seconds = 0.2\nsbatch_args = [{begin}]\n"
        )
    };
    std::fs::write(proj.join("forged.toml"), pipeline("4", "")).unwrap();
    std::fs::write(
        proj.join("altered.toml"),
        pipeline("1", "\"--begin=now+4\""),
    )
    .unwrap();
    // The clean run's command also looks for the key in its worker's environment, where
    // /proc shows it to every process of the user.
    std::fs::write(
        proj.join("clean.toml"),
        "[nodes.slow]\nkind = \"exec\"\nargv = [\"sh\", \"-c\", \"echo ok > {out}/ok.txt; tr '\\\\0' '\\\\n' < /proc/$PPID/environ | grep DRAGFLOW_RUN_KEY > {out}/key.txt; true\"]\noutputs = [\"ok.txt\", \"key.txt\"]\n\n[executor]\npoll_seconds = 0.2\n",
    )
    .unwrap();
    s.give(&proj, alice);
    let private = cache.join(format!("tmp/u{}", alice.uid));
    let bin = s.bin.to_str().unwrap().to_string();
    let start = |file: &str| {
        s.command(
            alice,
            &proj,
            &[&bin, "run", file, "--executor", "slurm", "--cache", c],
        )
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
    };

    // A forged outcome, written while the task runs.
    let child = start("forged.toml");
    let ticket = first_ticket(&private, &[]);
    let wave = ticket.parent().unwrap();
    assert_eq!((mode(wave), mode(&ticket)), (0o700, 0o600));
    assert_eq!(std::fs::metadata(&ticket).unwrap().uid(), alice.uid);
    for script in [
        format!("cat {}", ticket.display()),
        format!("ls {}", wave.display()),
        format!("touch {}/0.outcome.json", wave.display()),
    ] {
        assert!(!s.sh(bob, &script).status.success(), "bob could: {script}");
    }
    // Root, as a co-tenant where modes are not honoured: a seal line without the key.
    let forged = wave.join("0.outcome.json");
    std::fs::write(
        &forged,
        format!("dragflow-sealed outcome {}\n{{}}", "0".repeat(64)),
    )
    .unwrap();
    let r = Run::from(child.wait_with_output().unwrap());
    assert_eq!(r.code, 1, "{}\n{}", r.stdout, r.stderr);
    assert!(
        r.stderr.contains("0.outcome.json fails its seal") && r.stderr.contains("refused"),
        "{}",
        r.stderr
    );

    // A ticket altered before its job starts (it starts 4 s after submission).
    let first = ticket.clone();
    let child = start("altered.toml");
    let ticket = first_ticket(&private, &[first]);
    let text = std::fs::read_to_string(&ticket).unwrap();
    assert!(text.starts_with("dragflow-sealed ticket "), "{text}");
    assert!(text.contains("sleep 1; echo ok"), "{text}");
    std::fs::write(&ticket, text.replace("echo ok", "echo forged")).unwrap();
    let r = Run::from(child.wait_with_output().unwrap());
    assert_eq!(r.code, 1, "{}\n{}", r.stdout, r.stderr);
    assert!(
        r.stderr.contains("0.json fails its seal") && !r.stderr.contains("outcome.json"),
        "{}",
        r.stderr
    );

    // Untouched, a Slurm run in the group cache works.
    let r = s.dragflow(
        alice,
        &proj,
        &["run", "clean.toml", "--executor", "slurm", "--cache", c],
    );
    ok(&r, "clean Slurm run");
    let out = proj.join("o");
    let show = s.dragflow(
        alice,
        &proj,
        &[
            "show",
            "clean.toml",
            "slow.out",
            "--out",
            out.to_str().unwrap(),
            "--cache",
            c,
        ],
    );
    ok(&show, "show");
    assert_eq!(std::fs::read_to_string(out.join("ok.txt")).unwrap(), "ok\n");
    // What a program a node starts can read of the key: zeros at most.
    let seen = std::fs::read_to_string(out.join("key.txt")).unwrap();
    let value = seen.trim().trim_start_matches("DRAGFLOW_RUN_KEY=");
    assert!(
        value.bytes().all(|b| b == b'0'),
        "the key is readable: {seen:?}"
    );
}
