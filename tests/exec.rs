//! The `exec` kind: literal argv, scratch directories, declared outputs, logs.

mod common;

use common::Project;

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
    let tmp: Vec<_> = std::fs::read_dir(p.path().join(".dragflow/tmp"))
        .unwrap()
        .collect();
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
