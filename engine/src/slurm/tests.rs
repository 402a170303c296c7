//! The executor's bookkeeping against a stand-in Slurm that runs each task's ticket in a
//! thread (the real Slurm is exercised by the integration test `tests/slurm.rs`), on the
//! engine's test kinds (`test_kinds`).

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::atomic::AtomicBool;
use std::sync::{Arc, Mutex};

use dragflow_cache::Store;
use serde_json::json;

use super::*;
use crate::executor_config::ExecutorKind;
use crate::graph::build;
use crate::pipeline::load;
use crate::record::{LatestIndex, Status};
use crate::run::{RunOptions, Silent, execute};
use crate::spec::Registry;
use crate::test_kinds::registry;

/// How the stand-in treats a task on its first try.
#[derive(Clone, Copy, PartialEq)]
enum Fate {
    Works,
    /// Ends TIMEOUT without running, on every try.
    AlwaysTimesOut,
    /// Ends NODE_FAIL without running on the first try, works on the second.
    NodeFailsOnce,
    /// Runs on a "compute node" whose environment differs from the controller's (the
    /// ticket's key fields name a variable the worker does not see).
    OtherEnvironment,
    /// Its ticket is edited by someone without the run's key before the worker reads it.
    AlteredTicket,
    /// Someone without the run's key writes its outcome.
    ForgedOutcome,
}

/// What the stand-in saw: task states, the arguments of each `sbatch`, the last job id.
type FakeLog = (BTreeMap<TaskId, TaskState>, Vec<Vec<String>>, u64);

/// A stand-in Slurm: `sbatch` runs every task's ticket at once in this process.
struct FakeSlurm {
    store: Store,
    registry: Registry,
    fate: BTreeMap<u64, Fate>,
    /// (job id, task) -> state; and the `sbatch` arguments seen.
    log: Arc<Mutex<FakeLog>>,
    /// Instance ids whose tickets were sent, in order.
    sent: Arc<Mutex<Vec<String>>>,
    /// `squeue` fails every time, and no task leaves an outcome (Slurm unreachable).
    unreachable: bool,
}

impl Scheduler for FakeSlurm {
    fn sbatch(
        &self,
        script: &Path,
        args: &[String],
        env: &[(String, String)],
    ) -> Result<u64, String> {
        // The compute node's worker gets the key from the job's environment.
        let key = env
            .iter()
            .find(|(k, _)| k == crate::seal::KEY_ENV)
            .map(|(_, v)| crate::seal::RunKey::from_hex(v).unwrap())
            .expect("sbatch is given the run's key");
        let mut log = self.log.lock().unwrap();
        log.2 += 1;
        let job = log.2 + 100;
        log.1.push(args.to_vec());
        let n: u32 = args
            .iter()
            .find_map(|a| a.strip_prefix("--array=0-"))
            .and_then(|n| n.parse().ok())
            .unwrap();
        let wave = script.parent().unwrap();
        // What a co-tenant of a group cache would find: nothing it may enter or read.
        use std::os::unix::fs::PermissionsExt;
        let mode = |p: &Path| std::fs::metadata(p).unwrap().permissions().mode() & 0o777;
        if mode(wave) != 0o700 || mode(script) != 0o600 || mode(&wave.join("0.json")) != 0o600 {
            return Err(format!(
                "wave {:o}, script {:o}, ticket {:o}: not private",
                mode(wave),
                mode(script),
                mode(&wave.join("0.json"))
            ));
        }
        for t in 0..=n {
            let ticket = wave.join(format!("{t}.json"));
            let id: String = crate::ticket::read_sealed::<crate::ticket::Ticket>(
                &ticket,
                &key,
                crate::seal::Purpose::Ticket,
            )
            .unwrap()
            .id;
            let value = id.trim_start_matches("emit[k=k").trim_end_matches(']');
            let fate = value
                .parse::<u64>()
                .ok()
                .and_then(|v| self.fate.get(&v).copied())
                .unwrap_or(Fate::Works);
            let tried = self
                .sent
                .lock()
                .unwrap()
                .iter()
                .filter(|s| **s == id)
                .count();
            self.sent.lock().unwrap().push(id);
            if fate == Fate::OtherEnvironment {
                // Sealed again with the key: what a compute node with another environment
                // would see, not a forgery.
                let mut t: serde_json::Value =
                    crate::ticket::read_sealed(&ticket, &key, crate::seal::Purpose::Ticket)
                        .unwrap();
                t["key_fields"]["env"] = json!({ "SCRATCH": "0123" });
                std::fs::remove_file(&ticket).unwrap();
                crate::ticket::write_sealed(&ticket, &key, crate::seal::Purpose::Ticket, &t)
                    .unwrap();
            }
            if fate == Fate::AlteredTicket {
                // A co-tenant edits the ticket's parameters (without the key).
                let text = String::from_utf8(std::fs::read(&ticket).unwrap()).unwrap();
                std::fs::remove_file(&ticket).unwrap();
                std::fs::write(&ticket, text.replace("\"value\":3", "\"value\":30")).unwrap();
            }
            let state = match (fate, tried) {
                _ if self.unreachable => ("PENDING", "None"),
                (Fate::AlwaysTimesOut, _) => ("TIMEOUT", "TimeLimit"),
                (Fate::NodeFailsOnce, 0) => ("NODE_FAIL", "NodeDown"),
                (Fate::ForgedOutcome, _) => {
                    // Someone without the key writes the outcome first: a copy of a real
                    // outcome's body claiming success, with a seal made up.
                    let forged = format!("dragflow-sealed outcome {}\n{{}}", "0".repeat(64));
                    std::fs::write(crate::ticket::outcome_path(&ticket), forged).unwrap();
                    ("COMPLETED", "None")
                }
                _ => {
                    match crate::ticket::work(&self.store, &self.registry, &ticket, &key) {
                        Ok(_) => {}
                        // What exec-node does when it cannot run a ticket.
                        Err(e) => crate::ticket::write_worker_error(&ticket, &key, &e).unwrap(),
                    }
                    ("COMPLETED", "None")
                }
            };
            log.0.insert(
                (job, t),
                TaskState {
                    state: state.0.into(),
                    reason: state.1.into(),
                },
            );
        }
        Ok(job)
    }
    fn states(&self, jobs: &[u64]) -> Result<BTreeMap<TaskId, TaskState>, String> {
        if self.unreachable {
            return Err("squeue: error: Unable to contact slurm controller".into());
        }
        let log = self.log.lock().unwrap();
        Ok(log
            .0
            .iter()
            .filter(|((j, _), _)| jobs.contains(j))
            .map(|(k, v)| (*k, v.clone()))
            .collect())
    }
    fn accounting(&self, _jobs: &[u64]) -> BTreeMap<TaskId, TaskState> {
        BTreeMap::new()
    }
    fn cancel(&self, _jobs: &[u64]) {}
}

const PIPELINE: &str = r#"
[items.k]
csv = "k.csv"

[nodes.emit]
kind = "emit"
foreach = "k"
value = "${k.value}"

[nodes.total]
kind = "total"
inputs = { values = "emit" }

[nodes.cheap]
kind = "emit"
value = 99
"#;

struct Run {
    records: Vec<crate::record::NodeRecord>,
    errors: BTreeMap<usize, NodeError>,
    stats: SlurmStats,
    sbatch_args: Vec<Vec<String>>,
}

fn run(dir: &Path, fate: BTreeMap<u64, Fate>, retries: u32) -> Run {
    run_with(dir, fate, retries, false, false)
}

fn run_with(
    dir: &Path,
    fate: BTreeMap<u64, Fate>,
    retries: u32,
    interrupted: bool,
    unreachable: bool,
) -> Run {
    let reg = registry();
    let p = load(&dir.join("p.toml"), &[], &reg).unwrap();
    let g = build(&p, &reg).unwrap();
    let store = Store::open(dir.join("cache")).unwrap();
    let log = Arc::new(Mutex::new((BTreeMap::new(), Vec::new(), 0)));
    let fake = FakeSlurm {
        store: store.clone(),
        registry: reg,
        fate,
        log: log.clone(),
        sent: Arc::new(Mutex::new(Vec::new())),
        unreachable,
    };
    let mut config = ExecutorConfig {
        kind: ExecutorKind::Slurm,
        poll_seconds: 0.01,
        give_up_seconds: 0.3,
        retries,
        ..ExecutorConfig::default()
    };
    config.resources.default.mem = Some("1G".into());
    config.resources.per_kind.insert(
        "total".into(),
        Resources {
            cpus: Some(2),
            ..Resources::default()
        },
    );
    let ex = SlurmExecutor::new(
        store,
        config,
        vec!["dragflow".into(), "exec-node".into()],
        Box::new(fake),
        Arc::new(AtomicBool::new(interrupted)),
        Arc::new(Silent),
    )
    .unwrap();
    let out = execute(
        &g,
        &p.base_dir,
        &LatestIndex::new(),
        &RunOptions {
            keep_going: true,
            ..RunOptions::default()
        },
        &ex,
        &Silent,
    );
    assert!(ex.finish().is_empty());
    let stats = ex.stats();
    let sbatch_args = log.lock().unwrap().1.clone();
    Run {
        records: out.records,
        errors: out.errors,
        stats,
        sbatch_args,
    }
}

fn setup() -> tempfile::TempDir {
    let d = tempfile::tempdir().unwrap();
    let csv: String = std::iter::once("id,value\n".to_string())
        .chain((1..=5).map(|v| format!("k{v},{v}\n")))
        .collect();
    std::fs::write(d.path().join("k.csv"), csv).unwrap();
    std::fs::write(d.path().join("p.toml"), PIPELINE).unwrap();
    d
}

fn total(dir: &Path, records: &[crate::record::NodeRecord]) -> i64 {
    let store = Store::open(dir.join("cache")).unwrap();
    let r = records.iter().find(|r| r.id == "total").unwrap();
    let tree = store.read_tree(&r.outputs["total"]).unwrap();
    let h = tree.files["v.txt"].hash;
    String::from_utf8(store.read_object(&h).unwrap())
        .unwrap()
        .parse()
        .unwrap()
}

#[test]
fn one_array_per_wave_and_resources_then_nothing_submitted_when_cached() {
    let d = setup();
    let r = run(d.path(), BTreeMap::new(), 1);
    assert!(r.errors.is_empty(), "{:?}", r.errors);
    assert_eq!(total(d.path(), &r.records), 15, "1 + 2 + 3 + 4 + 5");
    // Wave 1: five emits and `cheap` (same resources): one array of six. Wave 2: total,
    // with its own resources.
    assert_eq!(r.stats.sbatch_calls, 2, "{:?}", r.sbatch_args);
    assert_eq!(r.stats.tasks, 7);
    assert!(r.sbatch_args[0].contains(&"--array=0-5".to_string()));
    assert!(r.sbatch_args[0].contains(&"--mem=1G".to_string()));
    assert!(r.sbatch_args[1].contains(&"--array=0-0".to_string()));
    assert!(r.sbatch_args[1].contains(&"--cpus-per-task=2".to_string()));
    assert!(r.records.iter().all(|r| r.status == Status::Ran));
    assert_eq!(r.stats.settled_here, 0);

    let again = run(d.path(), BTreeMap::new(), 1);
    assert_eq!(again.stats.sbatch_calls, 0, "a cached run submits nothing");
    assert_eq!(
        again.stats.settled_here, 7,
        "every hit is settled by the controller"
    );
    assert!(again.records.iter().all(|r| r.status == Status::Cached));
    assert_eq!(total(d.path(), &again.records), 15);
}

#[test]
fn abnormal_ends_are_retried_and_then_reported_with_slurms_reason() {
    let d = setup();
    let fate = BTreeMap::from([(2, Fate::NodeFailsOnce), (4, Fate::AlwaysTimesOut)]);
    let r = run(d.path(), fate, 2);
    // k2 failed once and then worked; k4 timed out three times (1 + 2 retries).
    assert_eq!(r.stats.retried, 3, "{:?}", r.sbatch_args);
    assert_eq!(r.errors.len(), 1);
    let e = r.errors.values().next().unwrap();
    assert!(
        e.message.contains("ended TIMEOUT (TimeLimit)") && e.message.contains("after 3 tries"),
        "{}",
        e.message
    );
    let rec = |id: &str| r.records.iter().find(|r| r.id == id).unwrap().status;
    assert_eq!(rec("emit[k=k2]"), Status::Ran);
    assert_eq!(rec("emit[k=k4]"), Status::Failed);
    assert_eq!(rec("total"), Status::Skipped);
    assert_eq!(rec("cheap"), Status::Ran);
}

#[test]
fn a_worker_that_keys_an_instance_differently_refuses_it_with_the_difference() {
    let d = setup();
    let r = run(d.path(), BTreeMap::from([(3, Fate::OtherEnvironment)]), 1);
    let rec = r.records.iter().find(|r| r.id == "emit[k=k3]").unwrap();
    assert_eq!(rec.status, Status::Failed);
    assert!(
        rec.reason.contains("keys this instance differently")
            && rec.reason.contains("environment variable SCRATCH"),
        "{}",
        rec.reason
    );
    assert_eq!(r.stats.retried, 0, "a refusal is not retried");
    // Nothing was stored under the worker's key: a plain run computes it.
    let again = run(d.path(), BTreeMap::new(), 1);
    let rec = again.records.iter().find(|r| r.id == "emit[k=k3]").unwrap();
    assert_eq!(rec.status, Status::Ran);
    assert_eq!(total(d.path(), &again.records), 15);
}

#[test]
fn a_forged_outcome_and_an_altered_ticket_are_refused_by_name() {
    let d = setup();
    let fate = BTreeMap::from([(2, Fate::ForgedOutcome), (3, Fate::AlteredTicket)]);
    let r = run(d.path(), fate, 2);
    let rec = |id: &str| r.records.iter().find(|r| r.id == id).unwrap();
    let forged = rec("emit[k=k2]");
    assert_eq!(forged.status, Status::Failed);
    assert!(
        forged.reason.contains(".outcome.json fails its seal") && forged.reason.contains("refused"),
        "{}",
        forged.reason
    );
    let altered = rec("emit[k=k3]");
    assert_eq!(altered.status, Status::Failed);
    assert!(
        altered.reason.contains(".json fails its seal") && !altered.reason.contains("outcome"),
        "{}",
        altered.reason
    );
    assert_eq!(r.stats.retried, 0, "a forgery is not retried");
    assert_eq!(rec("total").status, Status::Skipped);
    for ok in ["emit[k=k1]", "emit[k=k4]", "emit[k=k5]", "cheap"] {
        assert_eq!(rec(ok).status, Status::Ran, "{ok}");
    }
    // Neither forgery reached the cache: a plain run computes both, and the total is
    // that of the real values.
    let again = run(d.path(), BTreeMap::new(), 1);
    assert_eq!(total(d.path(), &again.records), 15);
    let ran: Vec<&str> = again
        .records
        .iter()
        .filter(|r| r.status == Status::Ran)
        .map(|r| r.id.as_str())
        .collect();
    assert_eq!(ran, ["emit[k=k2]", "emit[k=k3]", "total"]);
}

#[test]
fn the_key_is_exported_to_the_job_whatever_sbatch_args_say() {
    let args = |a: &[&str]| a.iter().map(|s| s.to_string()).collect::<Vec<_>>();
    let k = KEY_ENV;
    assert_eq!(exporting_key(&args(&["--qos=x"]), None), args(&["--qos=x"]));
    assert_eq!(
        exporting_key(&args(&["--export=ALL"]), None),
        args(&["--export=ALL"])
    );
    assert_eq!(
        exporting_key(&args(&["--export=ALL,A=1"]), None),
        args(&["--export=ALL,A=1"])
    );
    assert_eq!(
        exporting_key(&args(&["--export=NONE"]), None),
        args(&[&format!("--export={k}")])
    );
    assert_eq!(
        exporting_key(&args(&["--export=PATH,HOME"]), None),
        args(&[&format!("--export=PATH,HOME,{k}")])
    );
    assert_eq!(
        exporting_key(&args(&["--export", "NONE", "--qos=x"]), None),
        args(&["--export", k, "--qos=x"])
    );
    // A site's SBATCH_EXPORT: overridden with the key added, unless the arguments
    // say --export themselves.
    assert_eq!(
        exporting_key(&args(&["--qos=x"]), Some("NONE")),
        args(&[&format!("--export={k}"), "--qos=x"])
    );
    assert_eq!(
        exporting_key(&args(&["--qos=x"]), Some("ALL")),
        args(&["--export=ALL", "--qos=x"])
    );
    assert_eq!(
        exporting_key(&args(&["--export=ALL"]), Some("NONE")),
        args(&["--export=ALL"])
    );
}

#[test]
fn after_an_interrupt_nothing_is_submitted() {
    let d = setup();
    let r = run_with(d.path(), BTreeMap::new(), 1, true, false);
    assert_eq!(r.stats.sbatch_calls, 0);
    assert!(r.records.iter().all(|r| r.status != Status::Ran));
    let e = r.errors.values().next().unwrap();
    assert!(e.message.contains("interrupted"), "{}", e.message);
}

#[test]
fn when_slurm_stops_answering_the_outstanding_instances_fail_after_the_give_up_time() {
    let d = setup();
    let t0 = std::time::Instant::now();
    let r = run_with(d.path(), BTreeMap::new(), 1, false, true);
    assert!(t0.elapsed() >= std::time::Duration::from_millis(300));
    assert_eq!(
        r.errors.len(),
        6,
        "five emits and `cheap`; `total` is skipped"
    );
    let e = r.errors.values().next().unwrap();
    assert!(
        e.message.contains("Slurm has not answered") && e.message.contains("Unable to contact"),
        "{}",
        e.message
    );
}
