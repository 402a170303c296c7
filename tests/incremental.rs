//! Incremental runs: exactly the affected nodes rerun, identical reruns do nothing,
//! early cutoff stops ripples, changed input files are noticed.

use crate::common::{Project, sorted};

const CHAIN: &str = include_str!("pipelines/chain.toml");

fn project() -> Project {
    let p = Project::new();
    p.write("chain.toml", CHAIN);
    p.write("words.txt", "one two three\n");
    p
}

fn report(p: &Project) -> String {
    let r = p.dragflow(&["show", "chain.toml", "report.out", "--out", "exported"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    p.read("exported/report.txt")
}

#[test]
fn first_run_computes_everything_and_second_run_nothing() {
    let p = project();
    let first = p.run_ok("chain.toml", &[]);
    assert_eq!(
        first.with_status("ran"),
        sorted(&["count", "double", "label", "report", "words"])
    );
    assert_eq!(report(&p), "words=6\n");
    let second = p.run_ok("chain.toml", &[]);
    assert!(
        second.with_status("ran").is_empty(),
        "{:?}",
        second.statuses()
    );
    assert_eq!(second.with_status("cached").len(), 5);
}

#[test]
fn changing_one_parameter_reruns_exactly_the_affected_nodes() {
    let p = project();
    p.run_ok("chain.toml", &[]);
    let r = p.run_ok("chain.toml", &["--set", "params.factor=3"]);
    assert_eq!(r.with_status("ran"), sorted(&["double", "report"]));
    assert!(
        r.node("double")["reason"]
            .as_str()
            .unwrap()
            .contains("parameter argv changed")
    );
    assert_eq!(
        report(&p),
        "words=6\n",
        "show uses the pipeline as written, factor 2"
    );
    // The plan explains the change, field by field.
    let plan = p.dragflow(&["plan", "chain.toml", "--json", "--set", "params.factor=4"]);
    assert_eq!(plan.code, 0);
    assert_eq!(plan.with_status("would-run"), sorted(&["double", "report"]));
    assert_eq!(plan.node("report")["reason"], "upstream double will run");
    // Going back to a value computed before is a cache hit.
    let back = p.run_ok("chain.toml", &[]);
    assert!(back.with_status("ran").is_empty(), "{:?}", back.statuses());
}

#[test]
fn early_cutoff_identical_output_stops_the_ripple() {
    let p = project();
    p.run_ok("chain.toml", &[]);
    // `label` gets a different command with the same output: it reruns, `report` does not.
    let r = p.run_ok(
        "chain.toml",
        &[
            "--set",
            r#"label.argv=["sh", "-c", "printf 'words\n' > {out}/label.txt"]"#,
        ],
    );
    assert_eq!(r.with_status("ran"), sorted(&["label"]));
    assert_eq!(r.node("report")["status"], "cached");
}

#[test]
fn changed_input_file_is_noticed_and_explained() {
    let p = project();
    p.run_ok("chain.toml", &[]);
    // Same size, different content: the stat cache must still notice (mtime/ctime).
    p.write("words.txt", "uno dos tres\n");
    let plan = p.dragflow(&["plan", "chain.toml", "--json"]);
    assert_eq!(plan.node("words")["status"], "would-run");
    assert_eq!(plan.node("words")["reason"], "input files changed");
    assert_eq!(plan.node("count")["reason"], "input text changed");
    let r = p.run_ok("chain.toml", &[]);
    // The word count is unchanged (3 words), so early cutoff stops after `count`.
    assert_eq!(r.with_status("ran"), sorted(&["count", "words"]));
    p.write("words.txt", "one two three four\n");
    let r = p.run_ok("chain.toml", &[]);
    assert_eq!(
        r.with_status("ran"),
        sorted(&["count", "double", "label", "report", "words"])
    );
    assert_eq!(report(&p), "words=8\n");
}

#[test]
fn force_reruns_only_the_named_node() {
    let p = project();
    p.run_ok("chain.toml", &[]);
    let r = p.run_ok("chain.toml", &["--force", "double"]);
    assert_eq!(r.with_status("ran"), sorted(&["double"]));
    assert_eq!(r.node("double")["reason"], "forced (--force)");
    let bad = p.dragflow(&["run", "chain.toml", "--force", "dobule"]);
    assert_eq!(bad.code, 2);
    assert!(
        bad.stderr.contains("did you mean `double`?"),
        "{}",
        bad.stderr
    );
}

#[test]
fn why_compares_the_key_field_by_field() {
    let p = project();
    p.run_ok("chain.toml", &["--set", "params.factor=5"]);
    let r = p.dragflow(&["why", "chain.toml", "double"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let changed: Vec<&str> = r.stdout.lines().filter(|l| l.contains("CHANGED")).collect();
    assert_eq!(changed.len(), 1, "{}", r.stdout);
    assert!(
        changed[0].contains("param argv")
            && changed[0].contains("* 5")
            && changed[0].contains("* 2"),
        "{}",
        r.stdout
    );
    assert!(r.stdout.contains("same    input c"), "{}", r.stdout);
    assert!(r.stdout.contains("from count"), "{}", r.stdout);
}

#[test]
fn failed_node_stops_dependents_and_keep_going_finishes_the_rest() {
    let p = project();
    p.write(
        "fail.toml",
        r#"
[nodes.bad]
kind = "exec"
argv = ["sh", "-c", "echo first line >&2; echo the reason it broke >&2; exit 3"]

[nodes.after_bad]
kind = "exec"
inputs = { x = "bad" }
argv = ["true"]

[nodes.good]
kind = "exec"
argv = ["sh", "-c", "sleep 0.2; echo ok > {out}/ok.txt"]
outputs = ["ok.txt"]
"#,
    );
    let r = p.dragflow(&["run", "fail.toml", "--json", "-j", "1", "--keep-going"]);
    assert_eq!(r.code, 1);
    let st = r.statuses();
    assert_eq!(st["bad"], "failed");
    assert_eq!(st["after_bad"], "skipped");
    assert_eq!(st["good"], "ran");
    assert_eq!(r.node("after_bad")["reason"], "upstream bad failed");
    assert!(
        r.node("bad")["reason"]
            .as_str()
            .unwrap()
            .contains("exit status 3")
    );
    // The stderr tail is shown.
    let r = p.dragflow(&["run", "fail.toml"]);
    assert_eq!(r.code, 1);
    assert!(r.stderr.contains("the reason it broke"), "{}", r.stderr);
    // What finished stays cached.
    let again = p.dragflow(&["run", "fail.toml", "--json", "--keep-going"]);
    assert_eq!(again.statuses()["good"], "cached");
}

#[test]
fn fan_out_instances_are_cached_one_by_one() {
    let p = Project::new();
    p.write("m.csv", "id,fraction,mass_g\na1,x,1.5\na2,x,2.5\nb1,y,4\n");
    p.write(
        "fan.toml",
        r#"
[items.particle]
csv = "m.csv"

[items.fraction]
from = "particle"
field = "fraction"

[nodes.per]
kind = "exec"
foreach = "particle"
argv = ["sh", "-c", "echo ${particle.key},${particle.mass_g} > {out}/row.csv"]
outputs = ["row.csv"]

[nodes.group]
kind = "exec"
foreach = "fraction"
inputs = { rows = "per" }
argv = ["sh", "-c", "cd {in.rows} && cat */row.csv > {out}/all.csv && ls > {out}/items.txt"]
outputs = ["all.csv", "items.txt"]

[nodes.all]
kind = "exec"
inputs = { rows = "per" }
argv = ["sh", "-c", "ls {in.rows} | tr '\n' ' ' > {out}/items.txt"]
outputs = ["items.txt"]
"#,
    );
    let r = p.run_ok("fan.toml", &[]);
    assert_eq!(r.with_status("ran").len(), 3 + 2 + 1, "{:?}", r.statuses());
    assert!(r.statuses().contains_key("per[particle=a2]"));
    let show = p.dragflow(&["show", "fan.toml", "group[fraction=x].out", "--out", "gx"]);
    assert_eq!(show.code, 0, "{}", show.stderr);
    assert_eq!(p.read("gx/all.csv"), "a1,1.5\na2,2.5\n");
    assert_eq!(p.read("gx/items.txt"), "a1\na2\n");
    let show = p.dragflow(&["show", "fan.toml", "all.out", "--out", "all"]);
    assert_eq!(show.code, 0);
    assert_eq!(p.read("all/items.txt"), "a1 a2 b1 ");
    // Changing one row of the manifest reruns that particle, its fraction and the fan-in.
    p.write(
        "m.csv",
        "id,fraction,mass_g\na1,x,1.5\na2,x,2.5\nb1,y,4.5\n",
    );
    let r = p.run_ok("fan.toml", &[]);
    // (`all` gathers every row, so it reruns too; the other fraction does not.)
    assert_eq!(
        r.with_status("ran"),
        sorted(&["all", "group[fraction=y]", "per[particle=b1]"])
    );
    assert_eq!(r.node("group[fraction=x]")["status"], "cached");
}
