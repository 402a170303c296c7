//! `run`, `plan` and `why`.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use dragflow_cache::Store;
use dragflow_engine::record::{self, NodeRecord, RunCommand, RunRecord, Status};
use dragflow_engine::run::{RunOptions, execute};
use serde::Serialize;

use super::lock::{Lockfile, lock_of, lockfile_path, read_lock, write_lock};

use super::args::{PipelineArgs, SweepDims};
use super::observer::CliObserver;
use super::{
    CliError, CmdResult, Ctx, EXIT_FAILED, Loaded, load, open_store, pipeline_hash, select,
};

/// `dragflow run`.
#[derive(clap::Args)]
pub struct RunCmd {
    #[command(flatten)]
    p: PipelineArgs,
    #[command(flatten)]
    args: RunArgs,
}

impl RunCmd {
    /// Runs the command.
    pub fn exec(self, ctx: &Ctx) -> CmdResult {
        run(ctx, &self.p.pipeline, &self.p.set, self.args)
    }
}

/// Options of `run`.
#[derive(clap::Args)]
pub struct RunArgs {
    /// Parallel jobs (default: all cores).
    #[arg(short = 'j', long = "jobs")]
    pub jobs: Option<usize>,
    /// Recompute this node (all its instances) or instance even if cached. Repeatable.
    #[arg(long, value_name = "ID")]
    pub force: Vec<String>,
    /// After a failure, keep running everything that does not depend on it.
    #[arg(long)]
    pub keep_going: bool,
    /// Print one JSON object describing the run on stdout.
    #[arg(long)]
    pub json: bool,
    /// Write a lockfile (`<pipeline>.lock.json`) with every key and output hash.
    #[arg(long)]
    pub lock: bool,
    /// Fail unless every output equals the lockfile's (bit-for-bit reproduction).
    #[arg(long, conflicts_with = "lock")]
    pub locked: bool,
    #[command(flatten)]
    pub executor: super::executor::ExecutorArgs,
}

/// `dragflow plan`.
#[derive(clap::Args)]
pub struct PlanCmd {
    #[command(flatten)]
    p: PipelineArgs,
    /// Print one JSON object on stdout.
    #[arg(long)]
    json: bool,
    /// Plan the sweep (the file's `[sweep]`, or --grid/--zip), point by point.
    #[arg(long)]
    sweep: bool,
    #[command(flatten)]
    dims: SweepDims,
}

impl PlanCmd {
    /// Runs the command: a sweep's plan where one is asked for, else the pipeline's.
    pub fn exec(self, ctx: &Ctx) -> CmdResult {
        if self.sweep || !self.dims.is_empty() {
            let args = super::sweep::SweepArgs {
                dims: self.dims,
                json: self.json,
                plan: true,
                ..Default::default()
            };
            super::sweep::sweep(ctx, &self.p.pipeline, &self.p.set, args)
        } else {
            plan(ctx, &self.p.pipeline, &self.p.set, self.json)
        }
    }
}

/// `dragflow why`.
#[derive(clap::Args)]
pub struct WhyCmd {
    #[command(flatten)]
    p: PipelineArgs,
    /// Node or instance id.
    id: String,
    /// Compare with this run of `dragflow log` (N, latest, or -K for K runs back)
    /// instead of each instance's last successful run.
    #[arg(long, value_name = "N")]
    run: Option<String>,
}

impl WhyCmd {
    /// Runs the command.
    pub fn exec(self, ctx: &Ctx) -> CmdResult {
        why(
            ctx,
            &self.p.pipeline,
            &self.p.set,
            &self.id,
            self.run.as_deref(),
        )
    }
}

/// The `--json` report of `run` and `plan` (field order as documented).
#[derive(Serialize)]
struct JsonReport<'a> {
    pipeline: String,
    nodes: Vec<JsonNode<'a>>,
}

/// One instance in a `--json` report.
#[derive(Serialize)]
pub struct JsonNode<'a> {
    id: &'a str,
    kind: &'a str,
    status: &'static str,
    key: Option<String>,
    seconds: f64,
    reason: &'a str,
}

impl JsonNode<'_> {
    /// The JSON of one record.
    pub fn of(r: &NodeRecord) -> JsonNode<'_> {
        JsonNode {
            id: &r.id,
            kind: &r.kind,
            status: r.status.as_str(),
            key: r.key.map(|k| k.to_hex()),
            seconds: (r.seconds * 1e6).round() / 1e6,
            reason: &r.reason,
        }
    }
}

fn json_report(l: &Loaded, records: &[NodeRecord]) -> String {
    let report = JsonReport {
        pipeline: l.pipeline.path.display().to_string(),
        nodes: records.iter().map(JsonNode::of).collect(),
    };
    serde_json::to_string(&report).unwrap_or_default()
}

/// Seconds since the epoch (run records only; never inside artifacts).
pub fn now_unix() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0)
}

/// Writes the record of a run or sweep (a failure to write it is only a warning: the
/// results are in the cache either way) and prints the errors of storing results.
pub fn record_run(
    store: &Store,
    command: RunCommand,
    l: &Loaded,
    started_unix: u64,
    seconds: f64,
    records: &[NodeRecord],
    commit_errors: &[String],
) {
    let rec = RunRecord {
        command,
        pipeline: l.pipeline.abs_path.clone(),
        pipeline_hash: pipeline_hash(l),
        program_version: env!("CARGO_PKG_VERSION").to_string(),
        started_unix,
        seconds,
        nodes: records.to_vec(),
    };
    if let Err(e) = record::write_record(store, &rec) {
        tracing::warn!("could not write the run record: {e}");
    }
    for e in commit_errors {
        eprintln!("error: {e}");
    }
}

/// `N ran, N cached, N failed, N skipped in S s`.
pub fn summary(records: &[NodeRecord], seconds: f64) -> String {
    let count = |s: Status| records.iter().filter(|r| r.status == s).count();
    format!(
        "{} ran, {} cached, {} failed, {} skipped in {:.2} s",
        count(Status::Ran),
        count(Status::Cached),
        count(Status::Failed),
        count(Status::Skipped),
        seconds
    )
}

fn forced(l: &Loaded, ids: &[String]) -> Result<BTreeSet<usize>, CliError> {
    let mut set = BTreeSet::new();
    for id in ids {
        set.extend(select(l, id)?);
    }
    Ok(set)
}

fn write_lockfile(store: &Store, l: &Loaded, records: &[NodeRecord]) -> Result<PathBuf, CliError> {
    let lock = lock_of(l, store, records)?;
    let path = lockfile_path(&l.pipeline.abs_path);
    write_lock(&lock, &path)?;
    // Registered so that `cache gc` keeps what it references.
    super::lock::register(store, &path);
    Ok(path)
}

/// Differences between a run's outputs and the lockfile's, one line each.
pub fn lock_differences(lock: &Lockfile, records: &[NodeRecord]) -> Vec<String> {
    let mut diffs = Vec::new();
    for r in records {
        match lock.nodes.get(&r.id) {
            None => diffs.push(format!("{}: not in the lockfile", r.id)),
            Some(n) => {
                for (port, h) in &n.outputs {
                    match r.outputs.get(port) {
                        Some(now) if now == h => {}
                        Some(now) => diffs.push(format!(
                            "{}.{port}: {} in the lockfile, {} now",
                            r.id,
                            h.short(),
                            now.short()
                        )),
                        None => diffs.push(format!("{}.{port}: missing now", r.id)),
                    }
                }
            }
        }
    }
    for id in lock.nodes.keys() {
        if !records.iter().any(|r| &r.id == id) {
            diffs.push(format!("{id}: in the lockfile but not in the pipeline"));
        }
    }
    diffs
}

fn check_locked(l: &Loaded, records: &[NodeRecord]) -> Result<Vec<String>, CliError> {
    let path = lockfile_path(&l.pipeline.abs_path);
    let lock = read_lock(&path)
        .map_err(|e| CliError::bad_input(e.message.replacen("error: ", "error: --locked: ", 1)))?;
    Ok(lock_differences(&lock, records))
}

/// `dragflow run`.
pub fn run(ctx: &Ctx, path: &Path, sets: &[String], args: RunArgs) -> CmdResult {
    let l = load(path, sets)?;
    let store = open_store(ctx, Some(path))?;
    let force = forced(&l, &args.force)?;
    let _guard = super::hold_for_run(&store)?;
    let latest = record::read_latest(&store, &l.pipeline.abs_path);
    let quiet = ctx.quiet || args.json;
    let observer = Arc::new(CliObserver::new(l.graph.instances.len(), quiet));
    let jobs = args.jobs.unwrap_or(0);
    let executor =
        super::executor::choose(ctx, &l, &store, jobs, observer.clone(), &args.executor)?;
    let t0 = Instant::now();
    let started_unix = now_unix();
    let outcome = execute(
        &l.graph,
        &l.pipeline.base_dir,
        &latest,
        &RunOptions {
            force,
            keep_going: args.keep_going,
        },
        executor.executor(),
        observer.as_ref(),
    );
    let commit_errors = executor.finish(ctx.quiet);
    observer.finish();
    let seconds = t0.elapsed().as_secs_f64();
    record_run(
        &store,
        RunCommand::Run,
        &l,
        started_unix,
        seconds,
        &outcome.records,
        &commit_errors,
    );
    let any_failed = !outcome.errors.is_empty() || !commit_errors.is_empty();
    if args.json {
        println!("{}", json_report(&l, &outcome.records));
    } else if !ctx.quiet {
        eprintln!("{}", summary(&outcome.records, seconds));
    }
    if any_failed {
        return Ok(EXIT_FAILED);
    }
    if args.lock {
        let p = write_lockfile(&store, &l, &outcome.records)?;
        if !quiet {
            eprintln!("wrote {}", p.display());
        }
    }
    if args.locked {
        let diffs = check_locked(&l, &outcome.records)?;
        if !diffs.is_empty() {
            return Err(CliError::failed(format!(
                "error: the results differ from the lockfile:\n  {}",
                diffs.join("\n  ")
            )));
        }
        if !quiet {
            eprintln!("all outputs equal the lockfile");
        }
    }
    Ok(0)
}

/// Dry run over a loaded pipeline: the store and one record per instance.
pub fn plan_records(
    ctx: &Ctx,
    l: &Loaded,
    path: &Path,
) -> Result<(Store, Vec<NodeRecord>), CliError> {
    let store = open_store(ctx, Some(path))?;
    let latest = record::read_latest(&store, &l.pipeline.abs_path);
    let records = dragflow_engine::run::plan(
        &l.graph,
        &store,
        &l.pipeline.base_dir,
        &latest,
        &BTreeSet::new(),
    );
    Ok((store, records))
}

/// The records of a pipeline that must be computed already (`export`, `baseline`), or
/// exit 1 naming some of what is not, and how to compute it.
pub fn computed(ctx: &Ctx, l: &Loaded, path: &Path) -> Result<(Store, Vec<NodeRecord>), CliError> {
    let (store, records) = plan_records(ctx, l, path)?;
    let missing: Vec<String> = records
        .iter()
        .filter(|r| r.status != Status::Cached)
        .map(|r| format!("{} ({})", r.id, r.reason))
        .collect();
    if !missing.is_empty() {
        return Err(CliError::failed(format!(
            "error: {} instance(s) are not computed for the pipeline as it is now, e.g. {}; run `dragflow run {}` first",
            missing.len(),
            missing
                .iter()
                .take(3)
                .cloned()
                .collect::<Vec<_>>()
                .join(", "),
            path.display()
        )));
    }
    Ok((store, records))
}

/// Whether instance `i` is a source (a kind that scans files instead of computing).
pub fn is_source(l: &Loaded, store: &Store, i: usize) -> bool {
    let inst = &l.graph.instances[i];
    inst.kind
        .scan(&dragflow_engine::ScanContext {
            params: &inst.params,
            base_dir: &l.pipeline.base_dir,
            store,
        })
        .is_some()
}

/// `dragflow plan`.
pub fn plan(ctx: &Ctx, path: &Path, sets: &[String], json: bool) -> CmdResult {
    let l = load(path, sets)?;
    let (_, records) = plan_records(ctx, &l, path)?;
    if json {
        println!("{}", json_report(&l, &records));
        return Ok(0);
    }
    let run: Vec<&NodeRecord> = records
        .iter()
        .filter(|r| r.status != Status::Cached)
        .collect();
    for r in &run {
        println!("{:<10} {:<40} {}", r.status.as_str(), r.id, r.reason);
    }
    println!(
        "{} of {} instances would run, {} cached",
        run.iter().filter(|r| r.status == Status::WouldRun).count(),
        records.len(),
        records.len() - run.len()
    );
    Ok(0)
}

fn show_value(v: &serde_json::Value) -> String {
    match v {
        serde_json::Value::String(s) => format!("{s:?}"),
        other => other.to_string(),
    }
}

/// `dragflow why`: against the last successful run of each instance, or against run
/// `against` of `dragflow log` (`N`, `latest`, `-K`).
pub fn why(ctx: &Ctx, path: &Path, sets: &[String], id: &str, against: Option<&str>) -> CmdResult {
    let l = load(path, sets)?;
    let sel = select(&l, id)?;
    let (store, records) = plan_records(ctx, &l, path)?;
    let latest = match against {
        None => record::read_latest(&store, &l.pipeline.abs_path),
        Some(which) => {
            let runs = super::diff::runs_of(store.root(), &l.pipeline.abs_path);
            let k = super::diff::pick_run(&runs, which, path)?;
            println!(
                "compared with run {} of {} ({})",
                k + 1,
                path.display(),
                super::log::utc(runs[k].1.started_unix)
            );
            runs[k]
                .1
                .nodes
                .iter()
                .map(|n| (n.id.clone(), n.clone()))
                .collect()
        }
    };
    for i in sel {
        let now = &records[i];
        println!("{}  ({})", now.id, now.kind);
        println!("  now:      {} — {}", now.status.as_str(), now.reason);
        let prev = latest.get(&now.id);
        println!(
            "  key now:  {}",
            now.key
                .map(|k| k.to_hex())
                .unwrap_or_else(|| "unknown until upstream runs".into())
        );
        println!(
            "  key last: {}",
            prev.and_then(|p| p.key)
                .map(|k| k.to_hex())
                .unwrap_or_else(|| "never run".into())
        );
        let (Some(nf), Some(of)) = (now.fields.as_ref(), prev.and_then(|p| p.fields.as_ref()))
        else {
            continue;
        };
        let mark = |same: bool| if same { "same   " } else { "CHANGED" };
        println!("  {} kind         {}", mark(nf.kind == of.kind), nf.kind);
        println!(
            "  {} version      {} (last {})",
            mark(nf.version == of.version),
            nf.version,
            of.version
        );
        let names: BTreeSet<&String> = nf.params.keys().chain(of.params.keys()).collect();
        for n in names {
            let (a, b) = (of.params.get(n), nf.params.get(n));
            let text = match (a, b) {
                (Some(a), Some(b)) if a == b => show_value(b),
                (Some(a), Some(b)) => format!("{} → {}", show_value(a), show_value(b)),
                (None, Some(b)) => format!("(new) {}", show_value(b)),
                (Some(a), None) => format!("{} → (removed)", show_value(a)),
                (None, None) => String::new(),
            };
            println!("  {} param {n:<7} {text}", mark(a == b));
        }
        // Environment variables a command inherits (exec): only their hashes are kept.
        let vars: BTreeSet<&String> = nf.env.keys().chain(of.env.keys()).collect();
        for v in vars {
            let (a, b) = (of.env.get(v), nf.env.get(v));
            let short = |h: Option<&String>| {
                h.map(|h| h.chars().take(12).collect::<String>())
                    .unwrap_or_else(|| "(unset)".into())
            };
            let text = if a == b {
                short(b)
            } else {
                format!("{} → {}", short(a), short(b))
            };
            println!("  {} env   {v:<7} {text}", mark(a == b));
        }
        let ports: BTreeSet<&String> = nf.inputs.keys().chain(of.inputs.keys()).collect();
        let inst = &l.graph.instances[i];
        for p in ports {
            let (a, b) = (of.inputs.get(p), nf.inputs.get(p));
            let from: Vec<String> = inst
                .inputs
                .iter()
                .filter(|inp| &inp.port == p)
                .flat_map(|inp| {
                    inp.sources
                        .iter()
                        .map(|s| l.graph.instances[s.instance].id.clone())
                })
                .collect();
            let hashes = |v: Option<&Vec<dragflow_engine::key::InputHash>>| {
                v.map(|v| {
                    v.iter()
                        .map(|h| h.hash.short())
                        .collect::<Vec<_>>()
                        .join(",")
                })
                .unwrap_or_else(|| "-".into())
            };
            let from = if from.is_empty() {
                String::new()
            } else {
                format!("  from {}", from.join(", "))
            };
            if a == b {
                println!("  {} input {p:<7} {}{from}", mark(true), hashes(b));
            } else {
                println!(
                    "  {} input {p:<7} {} → {}{from}",
                    mark(false),
                    hashes(a),
                    hashes(b)
                );
            }
        }
    }
    Ok(0)
}
