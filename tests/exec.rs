//! The `exec` kind: literal argv, scratch directories, declared outputs, logs.

use crate::common;

use crate::common::Project;

#[test]
fn argv_with_spaces_and_shell_metacharacters_is_passed_literally() {
    let p = Project::new();
    let tricky = r#"a b; echo pwned > /tmp/dragflow-pwned $(id) `id` | > * && "q" 'q' \n {x}"#;
    p.write(
        "lit.toml",
        &format!(
            r#"
[nodes.lit]
kind = "exec"
argv = ["sh", "-c", 'for a in "$@"; do printf "[%s]\n" "$a"; done > {{out}}/args.txt', "sh", {tricky:?}, "two  spaces", "*"]
outputs = ["args.txt"]
"#
        ),
    );
    p.run_ok("lit.toml", &[]);
    let r = p.dragflow(&["show", "lit.toml", "lit.out", "--out", "o"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    assert_eq!(
        p.read("o/args.txt"),
        format!("[{tricky}]\n[two  spaces]\n[*]\n")
    );
    assert!(!std::path::Path::new("/tmp/dragflow-pwned").exists());
}

#[test]
fn the_command_runs_in_a_scratch_directory_and_only_declared_outputs_are_kept() {
    let p = Project::new();
    p.write(
        "s.toml",
        r#"
[nodes.s]
kind = "exec"
argv = ["sh", "-c", "pwd > {out}/pwd.txt; touch left-in-cwd; echo extra > {out}/undeclared.txt; mkdir {out}/d; echo 1 > {out}/d/one.txt"]
outputs = ["pwd.txt", "d/"]
"#,
    );
    p.run_ok("s.toml", &[]);
    let r = p.dragflow(&["show", "s.toml", "s.out", "--out", "o"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let pwd = p.read("o/pwd.txt");
    assert!(pwd.contains("/.dragflow/tmp/"), "ran in {pwd}");
    assert!(!p.path().join("left-in-cwd").exists());
    assert!(!p.path().join("o/undeclared.txt").exists());
    assert_eq!(p.read("o/d/one.txt"), "1\n");
    // Scratch space is removed afterwards.
    let tmp = scratch_left(&p);
    assert!(tmp.is_empty(), "{tmp:?}");
}

#[test]
fn outputs_that_escape_the_output_directory_are_refused() {
    let p = Project::new();
    let outside = p.path().join("outside.txt");
    std::fs::write(&outside, "secret\n").unwrap();
    p.write(
        "esc.toml",
        &format!(
            r#"
[nodes.link]
kind = "exec"
argv = ["ln", "-s", "{}", "{{out}}/x.txt"]
outputs = ["x.txt"]

[nodes.dirlink]
kind = "exec"
argv = ["sh", "-c", "mkdir {{out}}/d && ln -s {} {{out}}/d/y.txt"]
outputs = ["d/"]
"#,
            outside.display(),
            outside.display()
        ),
    );
    let r = p.dragflow(&["run", "esc.toml", "--json", "--keep-going"]);
    assert_eq!(r.code, 1);
    for id in ["link", "dirlink"] {
        let n = r.node(id);
        assert_eq!(n["status"], "failed", "{id}");
        assert!(
            n["reason"]
                .as_str()
                .unwrap()
                .contains("outside {out}; refused"),
            "{n}"
        );
    }
}

#[test]
fn missing_outputs_and_failures_are_reported_with_stderr() {
    let p = Project::new();
    p.write(
        "m.toml",
        r#"
[nodes.missing]
kind = "exec"
argv = ["true"]
outputs = ["never.txt"]

[nodes.nostart]
kind = "exec"
argv = ["/nonexistent/program", "x"]

[nodes.slow]
kind = "exec"
argv = ["sleep", "5"]
timeout_s = 0.2
"#,
    );
    let r = p.dragflow(&["run", "m.toml", "--json", "--keep-going"]);
    assert_eq!(r.code, 1);
    assert!(
        r.node("missing")["reason"]
            .as_str()
            .unwrap()
            .contains("declared output `never.txt` was not created")
    );
    assert!(
        r.node("nostart")["reason"]
            .as_str()
            .unwrap()
            .contains("cannot start `/nonexistent/program`")
    );
    assert!(
        r.node("slow")["reason"]
            .as_str()
            .unwrap()
            .contains("timed out after 0.2 s")
    );
}

#[test]
fn stdout_and_stderr_are_kept_and_chained_nodes_see_declared_files() {
    let p = Project::new();
    p.write(
        "log.toml",
        r#"
[nodes.a]
kind = "exec"
argv = ["sh", "-c", "echo to-stdout; echo to-stderr >&2; echo 21 > {out}/n.txt"]
outputs = ["n.txt"]

[nodes.b]
kind = "exec"
inputs = { n = "a", logs = "a.log" }
argv = ["sh", "-c", "echo $(( $(cat {in.n}/n.txt) * 2 )) > {out}/n.txt; cat {in.logs}/stdout.txt >> {out}/n.txt"]
outputs = ["n.txt"]
env = { UNUSED = "x" }
"#,
    );
    p.run_ok("log.toml", &[]);
    let r = p.dragflow(&["show", "log.toml", "a.log"]);
    assert!(
        r.stdout.contains("to-stdout") && r.stdout.contains("to-stderr"),
        "{}",
        r.stdout
    );
    let r = p.dragflow(&["show", "log.toml", "b.out", "--out", "o"]);
    assert_eq!(r.code, 0);
    assert_eq!(p.read("o/n.txt"), "42\nto-stdout\n");
}

#[test]
fn each_command_starts_from_a_clean_scratch_though_scratch_space_is_reused() {
    // Four steps of one shape, one after another (-j 1), so that each reuses the scratch
    // the one before it left: every step records what it finds, then litters its working
    // directory, HOME and inputs. Outputs shrink from step to step, so a reused input
    // copy that kept a longer file's tail would show.
    let p = Project::new();
    let look = "find . | LC_ALL=C sort > {out}/listing.txt; cat {in.prev}/x.txt > {out}/seen.txt; ls -A $HOME > {out}/home.txt; pwd > {out}/pwd.txt";
    let litter = "echo junk > left.txt; mkdir -p $HOME/.cache/deep; echo j > $HOME/.cache/deep/f; echo extra > {in.prev}/extra.txt; mkdir {in.prev}/sub; ln -s / in/link; chmod 500 $HOME";
    let mut toml = String::from(
        "[nodes.s0]\nkind = \"exec\"\nargv = [\"sh\", \"-c\", \"printf 'aaaaaaaaaaaaaaaa\\\\n' > {out}/x.txt\"]\noutputs = [\"x.txt\"]\n",
    );
    for (i, word) in ["bbbbbbbb", "cccc", "dd"].iter().enumerate() {
        toml += &format!(
            "\n[nodes.s{n}]\nkind = \"exec\"\ninputs = {{ prev = \"s{i}\" }}\nargv = [\"sh\", \"-c\", {cmd:?}]\noutputs = [\"x.txt\", \"seen.txt\", \"listing.txt\", \"home.txt\", \"pwd.txt\"]\n",
            n = i + 1,
            cmd = format!("{look}; {litter}; echo {word} > {{out}}/x.txt"),
        );
    }
    p.write("clean.toml", &toml);
    p.run_ok("clean.toml", &["-j", "1"]);
    let mut pwds = Vec::new();
    for (n, seen) in [(1, "aaaaaaaaaaaaaaaa\n"), (2, "bbbbbbbb\n"), (3, "cccc\n")] {
        let r = p.dragflow(&[
            "show",
            "clean.toml",
            &format!("s{n}.out"),
            "--out",
            &format!("o{n}"),
        ]);
        assert_eq!(r.code, 0, "{}", r.stderr);
        assert_eq!(p.read(&format!("o{n}/seen.txt")), seen, "step {n}");
        let inputs = if n == 1 {
            "x.txt\n"
        } else {
            "home.txt\n./in/prev/listing.txt\n./in/prev/pwd.txt\n./in/prev/seen.txt\n./in/prev/x.txt\n"
        };
        assert_eq!(
            p.read(&format!("o{n}/listing.txt")),
            format!(".\n./home\n./in\n./in/prev\n./in/prev/{inputs}"),
            "step {n} found what an earlier step left"
        );
        assert_eq!(p.read(&format!("o{n}/home.txt")), "", "step {n}");
        pwds.push(p.read(&format!("o{n}/pwd.txt")));
    }
    // The scratch was reused (that is what makes quick steps cheap), and it is gone
    // after the run.
    assert_eq!(pwds[1], pwds[2]);
    let tmp = scratch_left(&p);
    assert!(tmp.is_empty(), "{tmp:?}");
}

#[test]
fn inputs_are_copies_and_a_file_changed_after_the_scan_is_named() {
    // The command writes into its input, a copy that is its own: the user's file and
    // the cached object stay as they were.
    let p = Project::new();
    p.write("data.txt", "original\n");
    let data = p.path().join("data.txt");
    p.write(
        "w.toml",
        &format!(
            r#"
[nodes.src]
kind = "files"
paths = ["data.txt"]

[nodes.scribble]
kind = "exec"
inputs = {{ d = "src" }}
argv = ["sh", "-c", "test -L {{in.d}}/data.txt && echo link > {{out}}/kind.txt || echo file > {{out}}/kind.txt; echo scribbled >> {{in.d}}/data.txt; cat {{in.d}}/data.txt > {{out}}/seen.txt"]
outputs = ["kind.txt", "seen.txt"]

[nodes.again]
kind = "exec"
inputs = {{ d = "src", after = "scribble" }}
argv = ["sh", "-c", "cat {{in.d}}/data.txt > {{out}}/seen.txt"]
outputs = ["seen.txt"]

# Changes the user's file while the run goes on: after the scan, before `late` starts.
[nodes.meddle]
kind = "exec"
inputs = {{ after = "again" }}
argv = ["sh", "-c", "echo changed > {path}; echo done > {{out}}/done.txt"]
outputs = ["done.txt"]

[nodes.late]
kind = "exec"
inputs = {{ d = "src", after = "meddle" }}
argv = ["sh", "-c", "cat {{in.d}}/data.txt > {{out}}/seen.txt"]
outputs = ["seen.txt"]
"#,
            path = data.display()
        ),
    );
    let r = p.dragflow(&["run", "w.toml", "-j", "1", "--keep-going", "--json"]);
    assert_eq!(r.code, 1, "{}\n{}", r.stdout, r.stderr);
    let show = |node: &str, file: &str| {
        let dir = format!("o-{node}");
        let s = p.dragflow(&["show", "w.toml", &format!("{node}.out"), "--out", &dir]);
        assert_eq!(s.code, 0, "{}", s.stderr);
        p.read(&format!("{dir}/{file}"))
    };
    // The user's file was changed by `meddle` alone, not by the scribbling.
    assert_eq!(p.read("data.txt"), "changed\n");
    assert!(
        r.stderr.contains(&format!(
            "{} changed since the pipeline scanned it",
            data.display()
        )),
        "{}",
        r.stderr
    );
    assert_eq!(r.with_status("failed"), ["late"], "{:?}", r.statuses());
    // Put back as it was scanned: the results of the run are current again.
    p.write("data.txt", "original\n");
    assert_eq!(show("scribble", "kind.txt"), "file\n", "a copy, not a link");
    assert_eq!(
        show("scribble", "seen.txt"),
        "original\nscribbled\n",
        "its own copy"
    );
    // `again` ran after the scribbling and saw the file as it was scanned.
    assert_eq!(show("again", "seen.txt"), "original\n");
    // The next run computes only what failed (`meddle` is cached and leaves the file).
    let again = p.dragflow(&["run", "w.toml", "-j", "1", "--json"]);
    assert_eq!(again.code, 0, "{}", again.stderr);
    assert_eq!(again.with_status("ran"), ["late"], "{:?}", again.statuses());
    assert_eq!(show("late", "seen.txt"), "original\n");
}

/// What is left in the cache's temporary space: in `tmp/` beside the users' private
/// directories (`u<uid>`, mode 0700), and in those.
fn scratch_left(p: &Project) -> Vec<std::path::PathBuf> {
    use std::os::unix::fs::PermissionsExt;
    let mut left = Vec::new();
    for e in std::fs::read_dir(p.path().join(".dragflow/tmp")).unwrap() {
        let path = e.unwrap().path();
        let name = path.file_name().unwrap().to_string_lossy().to_string();
        if name.starts_with('u') && path.is_dir() {
            let mode = std::fs::metadata(&path).unwrap().permissions().mode() & 0o777;
            assert_eq!(mode, 0o700, "{name} is not private");
            left.extend(std::fs::read_dir(&path).unwrap().map(|e| e.unwrap().path()));
        } else {
            left.push(path);
        }
    }
    left
}

/// Runs `dragflow ARGS` in the project with extra environment variables.
fn dragflow_with_env(p: &Project, args: &[&str], env: &[(&str, &str)]) -> common::Run {
    let out = std::process::Command::new(common::bin())
        .args(args)
        .current_dir(p.path())
        .env_remove("DRAGFLOW_CACHE")
        .envs(env.iter().copied())
        .output()
        .expect("run dragflow");
    common::Run {
        code: out.status.code().unwrap_or(-1),
        stdout: String::from_utf8_lossy(&out.stdout).into_owned(),
        stderr: String::from_utf8_lossy(&out.stderr).into_owned(),
    }
}

/// Whether process `pid` is gone (no entry, or a zombie waiting for its reaper) within
/// 3 s (SIGKILL is delivered asynchronously).
fn process_gone(pid: &str) -> bool {
    let dead = || match std::fs::read_to_string(format!("/proc/{}/stat", pid.trim())) {
        Err(_) => true,
        Ok(stat) => stat
            .rsplit_once(')')
            .is_some_and(|(_, rest)| rest.trim_start().starts_with('Z')),
    };
    let until = std::time::Instant::now() + std::time::Duration::from_secs(3);
    while !dead() {
        if std::time::Instant::now() > until {
            return false;
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    true
}

#[test]
fn the_command_sees_only_the_environment_it_is_given_and_inherited_values_enter_the_key() {
    let p = Project::new();
    p.write(
        "e.toml",
        r#"
[nodes.e]
kind = "exec"
argv = ["sh", "-c", "env | cut -d= -f1 | sort > {out}/names.txt; echo \"$DRAGFLOW_TEST_VAR|$GIVEN|$HOME\" > {out}/values.txt"]
outputs = ["names.txt", "values.txt"]
inherit_env = ["PATH", "DRAGFLOW_TEST_VAR"]
env = { GIVEN = "1" }
"#,
    );
    let env = [
        ("DRAGFLOW_TEST_VAR", "a"),
        ("DRAGFLOW_SECRET_TEST", "hidden"),
    ];
    let r = dragflow_with_env(&p, &["run", "e.toml", "--json"], &env);
    assert_eq!(r.code, 0, "{}", r.stderr);
    assert_eq!(r.node("e")["status"], "ran");
    // `show` finds the instance by its key, which holds the inherited values.
    let shown = dragflow_with_env(&p, &["show", "e.toml", "e.out", "--out", "o"], &env);
    assert_eq!(shown.code, 0, "{}", shown.stderr);
    let names: Vec<String> = p.read("o/names.txt").lines().map(str::to_string).collect();
    // What the shell adds itself (PWD, SHLVL, _, OLDPWD) aside, exactly what was given.
    let given: Vec<&str> = names
        .iter()
        .map(String::as_str)
        .filter(|n| !["PWD", "SHLVL", "_", "OLDPWD"].contains(n))
        .collect();
    assert_eq!(
        given,
        vec!["DRAGFLOW_TEST_VAR", "GIVEN", "HOME", "PATH", "TMPDIR"]
    );
    let values = p.read("o/values.txt");
    assert!(
        values.starts_with("a|1|") && values.contains("/.dragflow/tmp/"),
        "{values}"
    );
    // The same value: cached; another value of an inherited variable: rerun, and why.
    let r = dragflow_with_env(&p, &["run", "e.toml", "--json"], &env);
    assert_eq!(r.node("e")["status"], "cached", "{}", r.stdout);
    let secret_changed = [
        ("DRAGFLOW_TEST_VAR", "a"),
        ("DRAGFLOW_SECRET_TEST", "other"),
    ];
    let r = dragflow_with_env(&p, &["run", "e.toml", "--json"], &secret_changed);
    assert_eq!(
        r.node("e")["status"],
        "cached",
        "a variable it cannot see does not matter"
    );
    let r = dragflow_with_env(
        &p,
        &["run", "e.toml", "--json"],
        &[("DRAGFLOW_TEST_VAR", "b")],
    );
    assert_eq!(r.node("e")["status"], "ran", "{}", r.stdout);
    let reason = r.node("e")["reason"]
        .as_str()
        .unwrap_or_default()
        .to_string();
    assert!(
        reason.contains("environment variable DRAGFLOW_TEST_VAR changed"),
        "{reason}"
    );
    // `why`, back in the first environment, names the variable (by hash, not value).
    let why = dragflow_with_env(&p, &["why", "e.toml", "e"], &env);
    assert!(
        why.stdout.contains("CHANGED env   DRAGFLOW_TEST_VAR"),
        "{}{}",
        why.stdout,
        why.stderr
    );
    assert!(!why.stdout.contains("hidden") && !why.stdout.contains("|a|"));
}

#[test]
fn a_command_that_ignores_sigterm_is_killed_with_its_group_and_leftovers_are_killed() {
    let p = Project::new();
    let pid = p.path().join("pid");
    let bg = p.path().join("bg");
    p.write(
        "k.toml",
        &format!(
            r#"
[nodes.stubborn]
kind = "exec"
argv = ["sh", "-c", "trap '' TERM; echo $$ > {pid}; sleep 30 & echo $! >> {pid}; wait"]
timeout_s = 1.5
kill_grace_s = 0.5

[nodes.leaves]
kind = "exec"
argv = ["sh", "-c", "sleep 30 & echo $! > {bg}"]
"#,
            pid = pid.display(),
            bg = bg.display()
        ),
    );
    let t0 = std::time::Instant::now();
    let r = p.dragflow(&["run", "k.toml", "--json", "--keep-going"]);
    assert_eq!(r.code, 1, "{}", r.stderr);
    assert!(t0.elapsed().as_secs_f64() < 10.0, "took {:?}", t0.elapsed());
    let reason = r.node("stubborn")["reason"]
        .as_str()
        .unwrap_or_default()
        .to_string();
    assert!(reason.contains("timed out after 1.5 s"), "{reason}");
    // The shell ignored SIGTERM, and its sleep with it: both are gone after SIGKILL.
    let pids = p.read("pid");
    assert_eq!(pids.lines().count(), 2, "{pids}");
    for id in pids.lines() {
        assert!(process_gone(id), "process {id} still runs");
    }
    // A command that exits leaving a background process behind: it does not outlive it.
    assert_eq!(r.node("leaves")["status"], "ran");
    let left = p.read("bg");
    assert!(!left.trim().is_empty());
    assert!(
        process_gone(&left),
        "the background process {left} outlived its node"
    );
}

#[test]
fn output_beyond_max_output_mb_is_refused() {
    let p = Project::new();
    p.write(
        "o.toml",
        r#"
[nodes.burst]
kind = "exec"
argv = ["sh", "-c", "head -c 3000000 /dev/zero > {out}/big.bin"]
outputs = ["big.bin"]
max_output_mb = 1

[nodes.endless]
kind = "exec"
argv = ["sh", "-c", "while :; do head -c 1000000 /dev/zero; sleep 0.02; done > {out}/big.bin"]
outputs = ["big.bin"]
max_output_mb = 5

[nodes.small]
kind = "exec"
argv = ["sh", "-c", "head -c 500000 /dev/zero > {out}/ok.bin"]
outputs = ["ok.bin"]
max_output_mb = 1
"#,
    );
    let t0 = std::time::Instant::now();
    let r = p.dragflow(&["run", "o.toml", "--json", "--keep-going"]);
    assert_eq!(r.code, 1, "{}", r.stderr);
    assert!(t0.elapsed().as_secs_f64() < 20.0, "took {:?}", t0.elapsed());
    let burst = r.node("burst")["reason"]
        .as_str()
        .unwrap_or_default()
        .to_string();
    assert!(
        burst.contains("wrote 3.0 MB, more than max_output_mb = 1"),
        "{burst}"
    );
    let endless = r.node("endless")["reason"]
        .as_str()
        .unwrap_or_default()
        .to_string();
    assert!(
        endless.contains("more than max_output_mb = 5; stopped"),
        "{endless}"
    );
    assert_eq!(r.node("small")["status"], "ran");
    // Nothing of the refused ones was kept.
    let r = p.dragflow(&["run", "o.toml", "--json", "--keep-going"]);
    assert_eq!(r.node("burst")["status"], "failed", "{}", r.stdout);
    assert_eq!(r.node("small")["status"], "cached");
}

#[test]
fn ctrl_c_to_dragflow_reaches_the_running_command() {
    // The command runs in a process group of its own, so the terminal's SIGINT would
    // not reach it: dragflow passes it on before it dies of it.
    let p = Project::new();
    let pid = p.path().join("pid");
    p.write(
        "c.toml",
        &format!(
            "[nodes.long]\nkind = \"exec\"\nargv = [\"sh\", \"-c\", \"echo $$ > {}; sleep 30\"]\n",
            pid.display()
        ),
    );
    let mut cmd = std::process::Command::new(common::bin());
    cmd.args(["run", "c.toml", "-q"])
        .current_dir(p.path())
        .env_remove("DRAGFLOW_CACHE");
    // As from an interactive shell: a test runner started in the background (CI) has
    // SIGINT ignored, which dragflow, like any program, then keeps ignoring.
    // SAFETY: only signal(2), async-signal-safe, between fork and exec.
    unsafe {
        use std::os::unix::process::CommandExt;
        cmd.pre_exec(|| {
            libc::signal(libc::SIGINT, libc::SIG_DFL);
            Ok(())
        });
    }
    let mut run = cmd.spawn().expect("start dragflow");
    let until = std::time::Instant::now() + std::time::Duration::from_secs(20);
    while p.read("pid").trim().is_empty() {
        assert!(
            std::time::Instant::now() < until,
            "the command never started"
        );
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    let child = p.read("pid");
    let dragflow_pid = i32::try_from(run.id()).expect("pid");
    // SAFETY: signalling the dragflow process this test started.
    unsafe {
        libc::kill(dragflow_pid, libc::SIGINT);
    }
    let status = run.wait().expect("dragflow exits");
    assert!(!status.success(), "dragflow was interrupted: {status:?}");
    assert!(
        process_gone(&child),
        "the command {child} outlived dragflow's Ctrl-C"
    );
}
