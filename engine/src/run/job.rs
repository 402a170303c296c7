//! One job: an instance with its inputs, its key fields, and running or settling it.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use dragflow_cache::{ActionEntry, Hash, Store};

use super::executor::Observer;
use super::ingest::{Ingested, ingest};
use crate::artifact::{Artifact, InputItem};
use crate::commit::{Committer, PendingCommit};
use crate::context::{NodeContext, Progress, ScanContext};
use crate::key::{InputHash, KeyFields};
use crate::record::{NodeRecord, Status};
use crate::spec::{NodeError, NodeKind, OUT_DIR, Params, WORK_DIR};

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

impl Job {
    /// What goes into this job's key: the kind, its version, the parameters, the
    /// inputs' hashes and the environment its program sees. The one place they are
    /// computed: running here, settling, planning and a Slurm ticket's worker all call it,
    /// so they cannot key an instance differently.
    pub fn key_fields(&self) -> KeyFields {
        KeyFields::new(self.kind.spec(), &self.params, &self.inputs)
            .with_environment(self.kind.environment(&self.params))
    }

    /// What goes into a source's key: its scanned outputs take the place of inputs.
    pub fn source_fields(&self, scanned: &BTreeMap<String, Artifact>) -> KeyFields {
        let spec = self.kind.spec();
        KeyFields {
            kind: spec.name.clone(),
            version: spec.version,
            params: self.params.clone(),
            inputs: scanned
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

    /// Whether the key of a source with these scanned outputs has a cache entry; its
    /// fields and key either way.
    pub(super) fn source_hit(
        &self,
        store: &Store,
        scanned: &BTreeMap<String, Artifact>,
    ) -> (KeyFields, Hash, bool) {
        let fields = self.source_fields(scanned);
        let key = fields.key();
        let hit = matches!(store.get_action(&key), Ok(Some(_)));
        (fields, key, hit)
    }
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

pub(super) fn reason_for(fields: &KeyFields, previous: Option<&NodeRecord>, force: bool) -> String {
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
pub(super) fn cache_hit(
    store: &Store,
    key: &Hash,
) -> Result<Option<BTreeMap<String, Artifact>>, String> {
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
    let fields = job.key_fields();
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
    let (outputs, objects) = match compute(store, &job, observer) {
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

/// Computes a job in a fresh scratch space and stores its outputs: the output trees and
/// every object they need (not yet committed: the caller hands the entry on).
fn compute(store: &Store, job: &Job, observer: &dyn Observer) -> Result<Ingested, NodeError> {
    let t0 = Instant::now();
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
    let scratch = store
        .scratch_with(&job.id, &dirs, &files)
        .map_err(|e| NodeError::new(format!("creating scratch space: {e}")))?;
    let out_root = scratch.path().join(OUT_DIR);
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
        scratch: scratch.path().join(WORK_DIR),
        out_root: out_root.clone(),
        progress: &progress,
    };
    let t_run = Instant::now();
    job.kind.run(&mut ctx)?;
    let t_ingest = Instant::now();
    let ingested = ingest(store, &out_root, &job.output_types)?;
    tracing::debug!(
        instance = %job.id,
        setup_us = (t_run - t0).as_micros() as u64,
        run_us = (t_ingest - t_run).as_micros() as u64,
        store_us = t_ingest.elapsed().as_micros() as u64,
        "computed"
    );
    Ok(ingested)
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
    let fields = job.key_fields();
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
    let (fields, key, hit) = job.source_hit(store, &outputs);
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
