//! Running a pipeline: "what to run" (the coordinator walking the instance graph, keys,
//! early cutoff, failure handling) kept apart from "where it runs" (an [`Executor`]; the
//! local one uses worker threads, a Slurm one can take the same [`Job`]s).

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::mpsc;
use std::time::Instant;

use dragflow_cache::{ActionEntry, Hash, ObjectStamp, Store, Tree, TreeEntry};

use crate::artifact::{Artifact, InputItem};
use crate::commit::{Committer, PendingCommit};
use crate::context::{NodeContext, Progress, ScanContext};
use crate::graph::Graph;
use crate::key::{InputHash, KeyFields};
use crate::record::{LatestIndex, NodeRecord, Status};
use crate::spec::{NodeError, NodeKind, OUT_DIR, Params, WORK_DIR};

/// Receives events while a pipeline runs (progress bars, logs).
pub trait Observer: Send + Sync {
    /// An instance started computing (not called for cache hits).
    fn started(&self, _id: &str) {}
    /// An instance finished, whatever the outcome.
    fn finished(&self, _record: &NodeRecord, _error: Option<&NodeError>) {}
    /// Progress inside a running instance.
    fn progress(&self, _id: &str, _done: u64, _total: u64, _what: &str) {}
}

/// An observer that ignores everything.
pub struct Silent;
impl Observer for Silent {}

/// A unit of work: one instance with its inputs, independent of where it runs.
pub struct Job {
    /// Index of the instance in the graph.
    pub index: usize,
    /// Instance id.
    pub id: String,
    /// The kind.
    pub kind: Arc<dyn NodeKind>,
    /// Resolved parameters.
    pub params: Params,
    /// Input port -> artifacts.
    pub inputs: BTreeMap<String, Vec<InputItem>>,
    /// Output port -> artifact type.
    pub output_types: BTreeMap<String, String>,
    /// Recompute even if cached.
    pub force: bool,
    /// Directory of the pipeline file.
    pub base_dir: PathBuf,
    /// The instance's last successful record, to explain why it runs.
    pub previous: Option<NodeRecord>,
}

/// The result of a job.
pub struct JobResult {
    /// Index of the instance.
    pub index: usize,
    /// What happened.
    pub record: NodeRecord,
    /// Output artifacts (empty on failure).
    pub outputs: BTreeMap<String, Artifact>,
    /// The failure, if any.
    pub error: Option<NodeError>,
}

/// Where jobs run.
pub trait Executor {
    /// Starts `job`; its result must be sent on `done` exactly once.
    fn submit(&self, job: Job, done: mpsc::Sender<JobResult>);

    /// Called after each wave of submissions, before the coordinator waits for results:
    /// an executor that batches (one Slurm job array per wave) sends the batch now.
    fn flush(&self) {}

    /// Whether `submit` runs the job to its end before it returns: the coordinator then
    /// looks at each result before it submits the next job (so that a failure stops the
    /// run where a worker thread would have).
    fn runs_inline(&self) -> bool {
        false
    }
}

/// A job and where its result goes.
type Queued = (Job, mpsc::Sender<JobResult>);

/// Runs jobs on `jobs` dedicated threads of its own (one job at a time: on the calling
/// thread).
///
/// Not on a rayon pool: the nodes' own parallel work runs on rayon, and a rayon thread
/// that waits inside one node's `join` takes up other queued work meanwhile, which
/// would then be a whole other job. If that job blocks on a key lock the first one holds
/// (keys share lock stripes), neither ever finishes; a job started that way would also
/// hold up the one below it on the stack until it is done.
pub struct LocalExecutor {
    queue: std::sync::Mutex<Option<mpsc::Sender<Queued>>>,
    committer: Arc<Committer>,
    /// With one job at a time, jobs run on the coordinating thread itself: handing each
    /// to a worker thread and its result back costs two thread wake-ups per job (tens
    /// of microseconds each on a virtual machine), a measurable part of a quick step.
    inline: Option<(Store, Arc<dyn Observer>)>,
}

impl LocalExecutor {
    /// `jobs` worker threads (0: one per core; 1: none, jobs run inside `submit`).
    pub fn new(
        jobs: usize,
        store: Store,
        observer: Arc<dyn Observer>,
    ) -> Result<LocalExecutor, String> {
        let jobs = if jobs == 0 {
            std::thread::available_parallelism().map_or(1, |n| n.get())
        } else {
            jobs
        };
        let committer = Arc::new(Committer::start(store.clone()));
        if jobs == 1 {
            return Ok(LocalExecutor {
                queue: std::sync::Mutex::new(None),
                committer,
                inline: Some((store, observer)),
            });
        }
        let (tx, rx) = mpsc::channel::<Queued>();
        let rx = Arc::new(std::sync::Mutex::new(rx));
        for i in 0..jobs {
            let (rx, store, observer, committer) = (
                rx.clone(),
                store.clone(),
                observer.clone(),
                committer.clone(),
            );
            std::thread::Builder::new()
                .name(format!("dragflow-{i}"))
                .spawn(move || worker(&rx, &store, observer.as_ref(), &committer))
                .map_err(|e| format!("starting worker thread {i}: {e}"))?;
        }
        Ok(LocalExecutor {
            queue: std::sync::Mutex::new(Some(tx)),
            committer,
            inline: None,
        })
    }

    /// Waits until every result is durably in the cache; returns what could not be
    /// stored. Call it once, after [`execute`].
    pub fn finish(&self) -> Vec<String> {
        // Workers stop once the queue is closed and empty.
        if let Ok(mut q) = self.queue.lock() {
            q.take();
        }
        self.committer.finish()
    }
}

/// A worker: takes jobs off the queue until it is closed.
fn worker(
    rx: &std::sync::Mutex<mpsc::Receiver<Queued>>,
    store: &Store,
    observer: &dyn Observer,
    committer: &Committer,
) {
    loop {
        let next = match rx.lock() {
            Ok(guard) => guard.recv(),
            Err(_) => return,
        };
        let Ok((job, done)) = next else { return };
        let _ = done.send(run_caught(store, job, observer, committer));
    }
}

/// [`run_job`], with a panicking node reported as its failure: it must not take the run
/// down with it.
fn run_caught(
    store: &Store,
    job: Job,
    observer: &dyn Observer,
    committer: &Committer,
) -> JobResult {
    let index = job.index;
    let id = job.id.clone();
    let kind = job.kind.spec().name.clone();
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        run_job(store, job, observer, committer)
    }))
    .unwrap_or_else(|_| {
        failed(
            index,
            &id,
            &kind,
            None,
            None,
            NodeError::new("the node panicked (a bug in dragflow)"),
        )
    })
}

impl Executor for LocalExecutor {
    fn submit(&self, job: Job, done: mpsc::Sender<JobResult>) {
        if let Some((store, observer)) = &self.inline {
            let _ = done.send(run_caught(store, job, observer.as_ref(), &self.committer));
            return;
        }
        if let Ok(q) = self.queue.lock()
            && let Some(tx) = q.as_ref()
        {
            let _ = tx.send((job, done));
        }
    }

    fn runs_inline(&self) -> bool {
        self.inline.is_some()
    }
}

/// Options of a run.
#[derive(Clone, Debug, Default)]
pub struct RunOptions {
    /// Instances to recompute even if cached.
    pub force: BTreeSet<usize>,
    /// Keep running independent instances after a failure.
    pub keep_going: bool,
}

pub(crate) fn failed(
    index: usize,
    id: &str,
    kind: &str,
    key: Option<Hash>,
    fields: Option<KeyFields>,
    e: NodeError,
) -> JobResult {
    JobResult {
        index,
        record: NodeRecord {
            id: id.to_string(),
            kind: kind.to_string(),
            status: Status::Failed,
            key,
            seconds: 0.0,
            reason: e.message.clone(),
            fields,
            outputs: BTreeMap::new(),
        },
        outputs: BTreeMap::new(),
        error: Some(e),
    }
}

fn reason_for(fields: &KeyFields, previous: Option<&NodeRecord>, force: bool) -> String {
    if force {
        return "forced (--force)".into();
    }
    match previous {
        None => "not cached".into(),
        Some(prev) => match &prev.fields {
            Some(old) if old.key() == fields.key() => {
                "cached result missing (garbage-collected or removed)".into()
            }
            Some(old) => {
                let d = fields.diff(old);
                if d.is_empty() {
                    "not cached".into()
                } else {
                    d.join("; ")
                }
            }
            None => "not cached".into(),
        },
    }
}

/// Looks up a cache hit; a damaged or corrupt hit is removed and reported as `Err`.
fn cache_hit(store: &Store, key: &Hash) -> Result<Option<BTreeMap<String, Artifact>>, String> {
    let entry = match store.get_action(key) {
        Ok(Some(e)) => e,
        Ok(None) => return Ok(None),
        Err(e) => return Err(format!("{e}; recomputing")),
    };
    for (h, stamp) in &entry.objects {
        if let Err(e) = store.check_object(h, stamp) {
            store.remove_action(key);
            return Err(format!("{e}; recomputing"));
        }
    }
    let mut outputs = BTreeMap::new();
    for (port, th) in &entry.outputs {
        match store.read_tree(th) {
            Ok(t) => {
                outputs.insert(port.clone(), Artifact::stored(t));
            }
            Err(e) => {
                store.remove_action(key);
                return Err(format!("{e}; recomputing"));
            }
        }
    }
    Ok(Some(outputs))
}

struct JobProgress<'a> {
    id: &'a str,
    observer: &'a dyn Observer,
}

impl Progress for JobProgress<'_> {
    fn update(&self, done: u64, total: u64, what: &str) {
        self.observer.progress(self.id, done, total, what);
    }
}

/// Runs one job here: key, lock, cache lookup, compute, store, entry.
/// The entry is handed to `committer`, which writes it once the objects are durable.
pub fn run_job(
    store: &Store,
    job: Job,
    observer: &dyn Observer,
    committer: &Committer,
) -> JobResult {
    let t0 = Instant::now();
    let spec = job.kind.spec();
    if let Some(scanned) = job.kind.scan(&ScanContext {
        params: &job.params,
        base_dir: &job.base_dir,
        store,
    }) {
        return finish_source(store, &job, scanned, t0, committer);
    }
    let fields = KeyFields::new(spec, &job.params, &job.inputs)
        .with_environment(job.kind.environment(&job.params));
    let key = fields.key();
    let fail = |e: NodeError, fields: &KeyFields| {
        failed(
            job.index,
            &job.id,
            &spec.name,
            Some(key),
            Some(fields.clone()),
            e,
        )
    };
    let lock = match store.lock_key(&key) {
        Ok(l) => l,
        Err(e) => return fail(e.into(), &fields),
    };
    let mut note = None;
    if !job.force {
        match cache_hit(store, &key) {
            Ok(Some(outputs)) => return cached(&job, key, fields, outputs, t0),
            Ok(None) => {}
            Err(msg) => note = Some(msg),
        }
    }
    observer.started(&job.id);
    // `out/<port>` for every output, `work/`, and what the kind makes there first: made
    // once and reused by later jobs of the same layout (see `Store::scratch_with`).
    let (mut dirs, files) = job
        .kind
        .scratch_layout(&job.params, &job.inputs)
        .into_parts();
    dirs.extend([OUT_DIR, WORK_DIR].map(PathBuf::from));
    dirs.extend(
        job.output_types
            .keys()
            .map(|port| Path::new(OUT_DIR).join(port)),
    );
    let scratch = match store.scratch_with(&job.id, &dirs, &files) {
        Ok(s) => s,
        Err(e) => {
            return fail(
                NodeError::new(format!("creating scratch space: {e}")),
                &fields,
            );
        }
    };
    let out_root = scratch.path().join(OUT_DIR);
    let work = scratch.path().join(WORK_DIR);
    let progress = JobProgress {
        id: &job.id,
        observer,
    };
    let mut ctx = NodeContext {
        params: &job.params,
        inputs: &job.inputs,
        base_dir: &job.base_dir,
        instance: &job.id,
        store,
        scratch: work,
        out_root: out_root.clone(),
        progress: &progress,
    };
    let t_run = Instant::now();
    if let Err(e) = job.kind.run(&mut ctx) {
        return fail(e, &fields);
    }
    let t_ingest = Instant::now();
    let (outputs, objects) = match ingest(store, &out_root, &job.output_types) {
        Ok(x) => x,
        Err(e) => return fail(e, &fields),
    };
    let entry = ActionEntry {
        outputs: outputs.iter().map(|(p, a)| (p.clone(), a.hash)).collect(),
        objects,
        meta: serde_json::json!({ "kind": spec.name, "version": spec.version, "instance": job.id }),
    };
    let entry_outputs = entry.outputs.clone();
    committer.submit(PendingCommit {
        id: job.id.clone(),
        key,
        entry,
        lock: Some(lock),
    });
    tracing::debug!(
        instance = %job.id,
        setup_us = (t_run - t0).as_micros() as u64,
        run_us = (t_ingest - t_run).as_micros() as u64,
        store_us = t_ingest.elapsed().as_micros() as u64,
        "computed"
    );
    let mut reason = reason_for(&fields, job.previous.as_ref(), job.force);
    if let Some(n) = note {
        reason = n;
    }
    JobResult {
        index: job.index,
        record: NodeRecord {
            id: job.id.clone(),
            kind: spec.name.clone(),
            status: Status::Ran,
            key: Some(key),
            seconds: t0.elapsed().as_secs_f64(),
            reason,
            outputs: entry_outputs,
            fields: Some(fields),
        },
        outputs,
        error: None,
    }
}

/// The result of a cache hit.
fn cached(
    job: &Job,
    key: Hash,
    fields: KeyFields,
    outputs: BTreeMap<String, Artifact>,
    t0: Instant,
) -> JobResult {
    JobResult {
        index: job.index,
        record: NodeRecord {
            id: job.id.clone(),
            kind: job.kind.spec().name.clone(),
            status: Status::Cached,
            key: Some(key),
            seconds: t0.elapsed().as_secs_f64(),
            reason: "cached".into(),
            outputs: outputs.iter().map(|(p, a)| (p.clone(), a.hash)).collect(),
            fields: Some(fields),
        },
        outputs,
        error: None,
    }
}

/// Settles a job without computing it, where that is possible: a source is scanned, a
/// cached result is looked up (without taking the key's lock: an entry only appears once
/// its objects are durable). Hands the job back when it must be computed; an executor
/// that runs jobs elsewhere calls this first, so that cached work is never sent out.
pub fn settle(store: &Store, job: Job, committer: &Committer) -> Result<JobResult, Job> {
    let t0 = Instant::now();
    if let Some(scanned) = job.kind.scan(&ScanContext {
        params: &job.params,
        base_dir: &job.base_dir,
        store,
    }) {
        return Ok(finish_source(store, &job, scanned, t0, committer));
    }
    if job.force {
        return Err(job);
    }
    let fields = KeyFields::new(job.kind.spec(), &job.params, &job.inputs)
        .with_environment(job.kind.environment(&job.params));
    let key = fields.key();
    match cache_hit(store, &key) {
        Ok(Some(outputs)) => Ok(cached(&job, key, fields, outputs, t0)),
        _ => Err(job),
    }
}

fn finish_source(
    store: &Store,
    job: &Job,
    scanned: Result<BTreeMap<String, Artifact>, NodeError>,
    t0: Instant,
    committer: &Committer,
) -> JobResult {
    let spec = job.kind.spec();
    let outputs = match scanned {
        Ok(o) => o,
        Err(e) => return failed(job.index, &job.id, &spec.name, None, None, e),
    };
    let fields = source_fields_of(job.kind.as_ref(), &job.params, &outputs);
    let key = fields.key();
    let hit = matches!(store.get_action(&key), Ok(Some(_)));
    if !hit {
        // Store the trees (not the files: those stay where they are) so `show` and
        // `cache gc` see them, then the entry.
        let mut objects = BTreeMap::new();
        for a in outputs.values() {
            match store.stage_tree(&a.tree) {
                Ok((h, stamp)) => {
                    objects.insert(h, stamp);
                }
                Err(e) => {
                    return failed(
                        job.index,
                        &job.id,
                        &spec.name,
                        Some(key),
                        Some(fields),
                        e.into(),
                    );
                }
            }
        }
        let entry = ActionEntry {
            outputs: outputs.iter().map(|(p, a)| (p.clone(), a.hash)).collect(),
            objects,
            meta: serde_json::json!({ "kind": spec.name, "source": true }),
        };
        committer.submit(PendingCommit {
            id: job.id.clone(),
            key,
            entry,
            lock: None,
        });
    }
    JobResult {
        index: job.index,
        record: NodeRecord {
            id: job.id.clone(),
            kind: spec.name.clone(),
            status: if hit { Status::Cached } else { Status::Ran },
            key: Some(key),
            seconds: t0.elapsed().as_secs_f64(),
            reason: if hit {
                "unchanged".into()
            } else {
                reason_for(&fields, job.previous.as_ref(), false)
            },
            outputs: outputs.iter().map(|(p, a)| (p.clone(), a.hash)).collect(),
            fields: Some(fields),
        },
        outputs,
        error: None,
    }
}

/// Output artifacts by port, and every object they need with its stamp.
type Ingested = (BTreeMap<String, Artifact>, BTreeMap<Hash, ObjectStamp>);

/// Moves every file under `out_root/PORT/` into the store and builds the output trees.
fn ingest(
    store: &Store,
    out_root: &Path,
    types: &BTreeMap<String, String>,
) -> Result<Ingested, NodeError> {
    let mut outputs = BTreeMap::new();
    let mut objects = BTreeMap::new();
    for (port, ty) in types {
        let dir = out_root.join(port);
        let mut tree = Tree::new(ty.clone());
        let mut files = Vec::new();
        if dir.is_dir() {
            collect_files(&dir, &dir, &mut files)?;
        }
        files.sort();
        for (rel, path) in files {
            let meta = std::fs::symlink_metadata(&path)
                .map_err(|e| NodeError::new(format!("output {rel}: {e}")))?;
            let path = if meta.file_type().is_symlink() {
                // Store what the link points to; the link itself would dangle.
                let target = std::fs::canonicalize(&path).map_err(|e| {
                    NodeError::new(format!("output {rel} is a broken symlink: {e}"))
                })?;
                let copy = out_root.join(format!(".link-{}", objects.len()));
                std::fs::copy(&target, &copy).map_err(|e| {
                    NodeError::new(format!("output {rel}: copying {}: {e}", target.display()))
                })?;
                copy
            } else {
                path
            };
            let (h, size, stamp) = store.stage_file(&path).map_err(NodeError::from)?;
            objects.insert(h, stamp);
            tree.insert(&rel, TreeEntry { hash: h, size })
                .map_err(|e| NodeError::new(format!("output {rel}: {e}")))?;
        }
        let (th, tstamp) = store.stage_tree(&tree).map_err(NodeError::from)?;
        objects.insert(th, tstamp);
        outputs.insert(port.clone(), Artifact::stored(tree));
    }
    Ok((outputs, objects))
}

fn collect_files(
    root: &Path,
    dir: &Path,
    out: &mut Vec<(String, PathBuf)>,
) -> Result<(), NodeError> {
    let rd = std::fs::read_dir(dir)
        .map_err(|e| NodeError::new(format!("reading {}: {e}", dir.display())))?;
    for entry in rd {
        let entry = entry.map_err(|e| NodeError::new(format!("reading {}: {e}", dir.display())))?;
        let path = entry.path();
        let ft = entry
            .file_type()
            .map_err(|e| NodeError::new(e.to_string()))?;
        if ft.is_dir() {
            collect_files(root, &path, out)?;
        } else {
            let rel = path
                .strip_prefix(root)
                .map_err(|e| NodeError::new(e.to_string()))?
                .to_string_lossy()
                .to_string();
            out.push((rel, path));
        }
    }
    Ok(())
}

/// Outcome of a whole run.
pub struct RunOutcome {
    /// One record per instance, in graph order.
    pub records: Vec<NodeRecord>,
    /// Failures, by instance index.
    pub errors: BTreeMap<usize, NodeError>,
    /// Output artifacts of the instances that finished.
    pub outputs: Vec<Option<BTreeMap<String, Artifact>>>,
}

fn gather_inputs(
    graph: &Graph,
    i: usize,
    outputs: &[Option<BTreeMap<String, Artifact>>],
) -> Option<BTreeMap<String, Vec<InputItem>>> {
    let inst = &graph.instances[i];
    let mut inputs = BTreeMap::new();
    for input in &inst.inputs {
        let mut items = Vec::with_capacity(input.sources.len());
        for s in &input.sources {
            let artifact = outputs[s.instance].as_ref()?.get(&s.port)?.clone();
            let item = if input.gather {
                graph.instances[s.instance]
                    .item
                    .as_ref()
                    .map(|(_, it)| it.key.clone())
            } else {
                None
            };
            items.push(InputItem { item, artifact });
        }
        inputs.insert(input.port.clone(), items);
    }
    Some(inputs)
}

/// Runs the graph on `executor`. Independent instances run in parallel; a failure skips
/// its dependents and, unless `keep_going`, stops new work (running jobs finish and stay
/// cached).
pub fn execute(
    graph: &Graph,
    base_dir: &Path,
    latest: &LatestIndex,
    opts: &RunOptions,
    executor: &dyn Executor,
    observer: &dyn Observer,
) -> RunOutcome {
    let n = graph.instances.len();
    let mut pending: Vec<usize> = graph
        .instances
        .iter()
        .map(|inst| {
            inst.inputs
                .iter()
                .flat_map(|i| i.sources.iter().map(|s| s.instance))
                .collect::<BTreeSet<_>>()
                .len()
        })
        .collect();
    let mut ready: BTreeSet<usize> = (0..n).filter(|&i| pending[i] == 0).collect();
    let mut records: Vec<Option<NodeRecord>> = vec![None; n];
    let mut outputs: Vec<Option<BTreeMap<String, Artifact>>> = vec![None; n];
    let mut errors = BTreeMap::new();
    let (tx, rx) = mpsc::channel();
    let mut running = 0usize;
    let mut stop = false;
    loop {
        while let Some(i) = (!stop).then(|| ready.pop_first()).flatten() {
            let inst = &graph.instances[i];
            let Some(inputs) = gather_inputs(graph, i, &outputs) else {
                continue;
            };
            executor.submit(
                Job {
                    index: i,
                    id: inst.id.clone(),
                    kind: inst.kind.clone(),
                    params: inst.params.clone(),
                    inputs,
                    output_types: inst.output_types.clone(),
                    force: opts.force.contains(&i),
                    base_dir: base_dir.to_path_buf(),
                    previous: latest.get(&inst.id).cloned(),
                },
                tx.clone(),
            );
            running += 1;
            if executor.runs_inline() {
                break;
            }
        }
        executor.flush();
        if running == 0 {
            break;
        }
        let Ok(first) = rx.recv() else { break };
        // Take every result that is already there before submitting again, so that what
        // they make ready goes out as one wave (one Slurm job array, not one per result).
        let mut arrived = vec![first];
        arrived.extend(rx.try_iter());
        for result in arrived {
            running -= 1;
            let i = result.index;
            observer.finished(&result.record, result.error.as_ref());
            if let Some(e) = result.error {
                errors.insert(i, e);
                records[i] = Some(result.record);
                skip_dependents(graph, i, &mut records, observer);
                if !opts.keep_going {
                    stop = true;
                }
                continue;
            }
            records[i] = Some(result.record);
            outputs[i] = Some(result.outputs);
            for &d in &graph.dependents[i] {
                pending[d] -= 1;
                if pending[d] == 0 && records[d].is_none() {
                    ready.insert(d);
                }
            }
        }
    }
    let records = records
        .into_iter()
        .enumerate()
        .map(|(i, r)| {
            r.unwrap_or_else(|| {
                let rec = skipped(
                    graph,
                    i,
                    "not started: the run stopped after a failure (use --keep-going to continue)"
                        .into(),
                );
                observer.finished(&rec, None);
                rec
            })
        })
        .collect();
    RunOutcome {
        records,
        errors,
        outputs,
    }
}

/// The record of an instance that did not run.
fn skipped(graph: &Graph, i: usize, reason: String) -> NodeRecord {
    NodeRecord {
        id: graph.instances[i].id.clone(),
        kind: graph.instances[i].kind.spec().name.clone(),
        status: Status::Skipped,
        key: None,
        seconds: 0.0,
        reason,
        fields: None,
        outputs: BTreeMap::new(),
    }
}

fn skip_dependents(
    graph: &Graph,
    failed_idx: usize,
    records: &mut [Option<NodeRecord>],
    observer: &dyn Observer,
) {
    let mut stack = graph.dependents[failed_idx].clone();
    let culprit = graph.instances[failed_idx].id.clone();
    while let Some(d) = stack.pop() {
        if records[d].is_some() {
            continue;
        }
        let rec = skipped(graph, d, format!("upstream {culprit} failed"));
        observer.finished(&rec, None);
        records[d] = Some(rec);
        stack.extend(graph.dependents[d].iter().copied());
    }
}

/// Dry run: what would run and why, without computing anything. Source nodes are scanned
/// (through the stat cache), so changed input files are noticed.
pub fn plan(
    graph: &Graph,
    store: &Store,
    base_dir: &Path,
    latest: &LatestIndex,
    force: &BTreeSet<usize>,
) -> Vec<NodeRecord> {
    let n = graph.instances.len();
    let mut outputs: Vec<Option<BTreeMap<String, Artifact>>> = vec![None; n];
    let mut records = Vec::with_capacity(n);
    for (i, inst) in graph.instances.iter().enumerate() {
        let spec = inst.kind.spec();
        let mut rec = NodeRecord {
            id: inst.id.clone(),
            kind: spec.name.clone(),
            status: Status::WouldRun,
            key: None,
            seconds: 0.0,
            reason: String::new(),
            fields: None,
            outputs: BTreeMap::new(),
        };
        let previous = latest.get(&inst.id);
        if let Some(scanned) = inst.kind.scan(&ScanContext {
            params: &inst.params,
            base_dir,
            store,
        }) {
            match scanned {
                Ok(outs) => {
                    let job_like = source_fields_of(inst.kind.as_ref(), &inst.params, &outs);
                    let key = job_like.key();
                    let hit = matches!(store.get_action(&key), Ok(Some(_)));
                    rec.status = if hit {
                        Status::Cached
                    } else {
                        Status::WouldRun
                    };
                    rec.reason = if hit {
                        "unchanged".into()
                    } else {
                        reason_for(&job_like, previous, false)
                    };
                    rec.key = Some(key);
                    rec.outputs = outs.iter().map(|(p, a)| (p.clone(), a.hash)).collect();
                    rec.fields = Some(job_like);
                    outputs[i] = Some(outs);
                }
                Err(e) => {
                    rec.status = Status::Failed;
                    rec.reason = e.message;
                }
            }
            records.push(rec);
            continue;
        }
        let Some(inputs) = gather_inputs(graph, i, &outputs) else {
            let upstream = inst
                .inputs
                .iter()
                .flat_map(|inp| inp.sources.iter())
                .find(|s| outputs[s.instance].is_none())
                .map(|s| graph.instances[s.instance].id.clone())
                .unwrap_or_default();
            rec.reason = format!("upstream {upstream} will run");
            records.push(rec);
            continue;
        };
        let fields = KeyFields::new(spec, &inst.params, &inputs)
            .with_environment(inst.kind.environment(&inst.params));
        let key = fields.key();
        rec.key = Some(key);
        if force.contains(&i) {
            rec.reason = "forced (--force)".into();
        } else {
            match cache_hit(store, &key) {
                Ok(Some(outs)) => {
                    rec.status = Status::Cached;
                    rec.reason = "cached".into();
                    rec.outputs = outs.iter().map(|(p, a)| (p.clone(), a.hash)).collect();
                    outputs[i] = Some(outs);
                }
                Ok(None) => rec.reason = reason_for(&fields, previous, false),
                Err(msg) => rec.reason = msg,
            }
        }
        rec.fields = Some(fields);
        records.push(rec);
    }
    records
}

fn source_fields_of(
    kind: &dyn NodeKind,
    params: &Params,
    outs: &BTreeMap<String, Artifact>,
) -> KeyFields {
    let spec = kind.spec();
    KeyFields {
        kind: spec.name.clone(),
        version: spec.version,
        params: params.clone(),
        inputs: outs
            .iter()
            .map(|(p, a)| {
                (
                    p.clone(),
                    vec![InputHash {
                        item: None,
                        hash: a.hash,
                    }],
                )
            })
            .collect(),
        env: BTreeMap::new(),
    }
}
