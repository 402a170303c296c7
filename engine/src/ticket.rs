//! Tickets: a [`Job`] written to a file, so that another process (a Slurm job on a
//! compute node) can run it against the same cache, and the outcome it writes back.
//!
//! A ticket carries everything the job needs except the kind's code: the kind's name and
//! version (looked up in the worker's registry, which must agree), the resolved
//! parameters, and each input as its tree (the files are in the shared cache, or outside
//! it at the recorded absolute paths). The worker does not load the pipeline, so sweeps,
//! `verify` and anything else that builds a graph run the same way.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use dragflow_cache::{Store, Tree};
use serde::{Deserialize, Serialize};

use crate::artifact::{Artifact, InputItem};
use crate::commit::Committer;
use crate::key::KeyFields;
use crate::record::{NodeRecord, Status};
use crate::run::{Job, JobResult, Silent, run_job};
use crate::spec::{NodeError, Params, Registry};

/// Format of ticket and outcome files; a worker refuses others.
pub const TICKET_FORMAT: u32 = 1;

/// One input artifact of a ticket.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TicketInput {
    /// Item key of the producing instance, for gathered ports.
    pub item: Option<String>,
    /// The artifact's files.
    pub tree: Tree,
    /// Files outside the cache: relative path -> absolute path.
    #[serde(default)]
    pub externals: BTreeMap<String, PathBuf>,
}

/// A job as a file.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Ticket {
    /// [`TICKET_FORMAT`].
    pub format: u32,
    /// Instance index in the controller's graph.
    pub index: usize,
    /// Instance id.
    pub id: String,
    /// Kind name.
    pub kind: String,
    /// Kind version the controller keyed it with.
    pub version: u32,
    /// Resolved parameters.
    pub params: Params,
    /// Input port -> artifacts.
    pub inputs: BTreeMap<String, Vec<TicketInput>>,
    /// Output port -> artifact type.
    pub output_types: BTreeMap<String, String>,
    /// Recompute even if cached.
    pub force: bool,
    /// Directory of the pipeline file.
    pub base_dir: PathBuf,
    /// The instance's last successful record (explains why it runs).
    pub previous: Option<NodeRecord>,
    /// What the controller keyed the instance with. The worker keys it again and refuses
    /// when it comes to another key (another environment on the compute node, another
    /// build of a kind), since the result would be stored where the controller never
    /// looks.
    pub key_fields: KeyFields,
}

impl Ticket {
    /// The ticket of `job`.
    pub fn of(job: &Job) -> Ticket {
        let spec = job.kind.spec();
        Ticket {
            format: TICKET_FORMAT,
            index: job.index,
            id: job.id.clone(),
            kind: spec.name.clone(),
            version: spec.version,
            params: job.params.clone(),
            inputs: job
                .inputs
                .iter()
                .map(|(port, items)| {
                    let items = items
                        .iter()
                        .map(|it| TicketInput {
                            item: it.item.clone(),
                            tree: it.artifact.tree.clone(),
                            externals: it.artifact.externals.clone(),
                        })
                        .collect();
                    (port.clone(), items)
                })
                .collect(),
            output_types: job.output_types.clone(),
            force: job.force,
            base_dir: job.base_dir.clone(),
            previous: job.previous.clone(),
            key_fields: key_fields(job),
        }
    }

    /// The job again, with the kind from `registry`. Refuses a kind this program does
    /// not have, or has at another version (its results would be keyed differently).
    pub fn into_job(self, registry: &Registry) -> Result<Job, String> {
        if self.format != TICKET_FORMAT {
            return Err(format!(
                "ticket format {} (this dragflow reads format {TICKET_FORMAT})",
                self.format
            ));
        }
        let kind = registry
            .get(&self.kind)
            .ok_or_else(|| format!("this dragflow has no node kind `{}`", self.kind))?;
        if kind.spec().version != self.version {
            return Err(format!(
                "node kind `{}` is version {} here but version {} in the controller; run the same dragflow on both",
                self.kind,
                kind.spec().version,
                self.version
            ));
        }
        let inputs = self
            .inputs
            .into_iter()
            .map(|(port, items)| {
                let items = items
                    .into_iter()
                    .map(|it| {
                        let mut artifact = Artifact::stored(it.tree);
                        artifact.externals = it.externals;
                        InputItem {
                            item: it.item,
                            artifact,
                        }
                    })
                    .collect();
                (port, items)
            })
            .collect();
        Ok(Job {
            index: self.index,
            id: self.id,
            kind: Arc::clone(kind),
            params: self.params,
            inputs,
            output_types: self.output_types,
            force: self.force,
            base_dir: self.base_dir,
            previous: self.previous,
        })
    }
}

/// The key fields of a job, as `run_job` computes them.
fn key_fields(job: &Job) -> KeyFields {
    KeyFields::new(job.kind.spec(), &job.params, &job.inputs)
        .with_environment(job.kind.environment(&job.params))
}

/// What a worker writes back: the record, the output trees, the failure.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Outcome {
    /// [`TICKET_FORMAT`].
    pub format: u32,
    /// Instance index.
    pub index: usize,
    /// The record.
    pub record: NodeRecord,
    /// Output port -> tree (empty on failure).
    pub outputs: BTreeMap<String, Tree>,
    /// The failure's message and details.
    pub error: Option<(String, Option<String>)>,
}

impl Outcome {
    /// The outcome of a finished job.
    pub fn of(result: &JobResult) -> Outcome {
        Outcome {
            format: TICKET_FORMAT,
            index: result.index,
            record: result.record.clone(),
            outputs: result
                .outputs
                .iter()
                .map(|(p, a)| (p.clone(), a.tree.clone()))
                .collect(),
            error: result
                .error
                .as_ref()
                .map(|e| (e.message.clone(), e.details.clone())),
        }
    }

    /// Back to a job result. Output trees are checked against the record's hashes.
    pub fn into_result(self) -> Result<JobResult, String> {
        if self.format != TICKET_FORMAT {
            return Err(format!("outcome format {}", self.format));
        }
        let mut outputs = BTreeMap::new();
        for (port, tree) in self.outputs {
            let artifact = Artifact::stored(tree);
            if self.record.outputs.get(&port) != Some(&artifact.hash) {
                return Err(format!("output `{port}` does not match its recorded hash"));
            }
            outputs.insert(port, artifact);
        }
        Ok(JobResult {
            index: self.index,
            record: self.record,
            outputs,
            error: self
                .error
                .map(|(message, details)| NodeError { message, details }),
        })
    }
}

/// Reads a JSON file of type `T`, naming the file in errors.
pub fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T, String> {
    let bytes = std::fs::read(path).map_err(|e| format!("reading {}: {e}", path.display()))?;
    serde_json::from_slice(&bytes).map_err(|e| format!("{}: {e}", path.display()))
}

/// Writes `value` as JSON to `path` atomically (a temporary file in the same directory,
/// then a rename), so a reader never sees half of it.
pub fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<(), String> {
    let bytes = serde_json::to_vec(value).map_err(|e| format!("{}: {e}", path.display()))?;
    let dir = path.parent().unwrap_or(Path::new("."));
    dragflow_cache::write_atomic(dir, path, &bytes).map_err(|e| e.to_string())
}

/// Where the outcome of the ticket at `ticket` goes.
pub fn outcome_path(ticket: &Path) -> PathBuf {
    ticket.with_extension("outcome.json")
}

/// Where a worker that could not run the ticket at all (unreadable, another version of
/// a kind) says why, so that the controller fails the instance instead of retrying it.
pub fn worker_error_path(ticket: &Path) -> PathBuf {
    ticket.with_extension("error")
}

/// Runs the ticket at `path` against `store` and writes its outcome beside it. The
/// result's cache entry is durable before the outcome appears, so a controller that sees
/// the outcome can rely on the cache. Errors here are the worker's own (unreadable
/// ticket, unwritable outcome); a failing node is an outcome like any other.
pub fn work(store: &Store, registry: &Registry, path: &Path) -> Result<Outcome, String> {
    let ticket: Ticket = read_json(path)?;
    let expected = ticket.key_fields.clone();
    let job = ticket.into_job(registry)?;
    let (index, id, kind) = (job.index, job.id.clone(), job.kind.spec().name.clone());
    let here = key_fields(&job);
    if here.key() != expected.key() {
        let mut why = here.diff(&expected);
        if why.is_empty() {
            why.push("the encoding of a parameter".into());
        }
        let e = NodeError::new(format!(
            "the compute node keys this instance differently from the controller ({}); run it where both see the same",
            why.join("; ")
        ));
        let outcome = Outcome::of(&crate::run::failed(
            index,
            &id,
            &kind,
            None,
            Some(expected),
            e,
        ));
        write_json(&outcome_path(path), &outcome)?;
        return Ok(outcome);
    }
    let committer = Committer::start(store.clone());
    let mut result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        run_job(store, job, &Silent, &committer)
    }))
    .unwrap_or_else(|_| JobResult {
        index,
        record: NodeRecord {
            id: id.clone(),
            kind: kind.clone(),
            status: Status::Failed,
            key: None,
            seconds: 0.0,
            reason: "the node panicked (a bug in dragflow)".into(),
            fields: None,
            outputs: BTreeMap::new(),
        },
        outputs: BTreeMap::new(),
        error: Some(NodeError::new("the node panicked (a bug in dragflow)")),
    });
    let errors = committer.finish();
    if !errors.is_empty() && result.error.is_none() {
        // The outputs exist but the entry is not durable: report it, the controller must
        // not build on a result a crash could lose.
        let e = NodeError::new(errors.join("; "));
        result.record.status = Status::Failed;
        result.record.reason = e.message.clone();
        result.outputs.clear();
        result.error = Some(e);
    }
    let outcome = Outcome::of(&result);
    write_json(&outcome_path(path), &outcome)?;
    Ok(outcome)
}
