//! Tickets: a [`Job`] written to a file, so that another process (a Slurm job on a
//! compute node) can run it against the same cache, and the outcome it writes back.
//!
//! A ticket carries everything the job needs except the kind's code: the kind's name and
//! version (looked up in the worker's registry, which must agree), the resolved
//! parameters, and each input as its tree (the files are in the shared cache, or outside
//! it at the recorded absolute paths). The worker does not load the pipeline, so sweeps,
//! `verify` and anything else that builds a graph run the same way.
//!
//! Tickets, outcomes and worker errors are sealed (see [`crate::seal`]) under the run's
//! key and written readable by their owner only: a ticket or an outcome that someone
//! without the key wrote or altered is refused, and named.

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
use crate::seal::{Purpose, RunKey, place_of};
use crate::spec::{NodeError, Params, Registry};

/// Format of ticket and outcome files; a worker refuses others.
pub const TICKET_FORMAT: u32 = 2;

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
            key_fields: job.key_fields(),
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

/// The largest ticket or outcome read (a fan-in of many big trees still fits).
const SEALED_LIMIT: u64 = 256 << 20;

/// Reads the sealed JSON file at `path` (see [`crate::seal`]): not through a link, at
/// most [`SEALED_LIMIT`] bytes, its seal checked under `key` for `purpose` at its place
/// in the run. Errors name the file.
pub fn read_sealed<T: serde::de::DeserializeOwned>(
    path: &Path,
    key: &RunKey,
    purpose: Purpose,
) -> Result<T, String> {
    let body = read_sealed_bytes(path, key, purpose)?;
    serde_json::from_slice(&body).map_err(|e| format!("{}: {e}", path.display()))
}

/// The body of the sealed file at `path`: not through a link, at most [`SEALED_LIMIT`]
/// bytes, its seal checked. Errors name the file.
fn read_sealed_bytes(path: &Path, key: &RunKey, purpose: Purpose) -> Result<Vec<u8>, String> {
    let bytes = dragflow_cache::read_no_follow(path, SEALED_LIMIT)
        .map_err(|e| format!("reading {}: {e}", path.display()))?;
    key.open(purpose, &place_of(path), &bytes)
        .map(<[u8]>::to_vec)
        .map_err(|e| format!("{} {e}", path.display()))
}

/// Writes `value` as sealed JSON to `path`, atomically (a temporary file in the same
/// directory, then a rename: a reader never sees half of it) and readable by its owner
/// only.
pub fn write_sealed<T: Serialize>(
    path: &Path,
    key: &RunKey,
    purpose: Purpose,
    value: &T,
) -> Result<(), String> {
    let body = serde_json::to_vec(value).map_err(|e| format!("{}: {e}", path.display()))?;
    write_sealed_bytes(path, key, purpose, &body)
}

/// [`write_sealed`] of bytes already serialised.
pub fn write_sealed_bytes(
    path: &Path,
    key: &RunKey,
    purpose: Purpose,
    body: &[u8],
) -> Result<(), String> {
    let bytes = key.seal(purpose, &place_of(path), body);
    dragflow_cache::write_private(dragflow_cache::folder_of(path), path, &bytes)
        .map_err(|e| e.to_string())
}

/// Creates the sealed file at `path` (it must not exist), readable by its owner only and
/// not synced: a ticket, written once into its wave's new private directory before the
/// job that reads it is submitted.
pub fn create_sealed_bytes(
    path: &Path,
    key: &RunKey,
    purpose: Purpose,
    body: &[u8],
) -> Result<(), String> {
    let bytes = key.seal(purpose, &place_of(path), body);
    dragflow_cache::create_private_file(path, &bytes)
        .map_err(|e| format!("writing {}: {e}", path.display()))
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

/// Leaves `message` beside the ticket at `ticket` for the controller, sealed.
pub fn write_worker_error(ticket: &Path, key: &RunKey, message: &str) -> Result<(), String> {
    write_sealed_bytes(
        &worker_error_path(ticket),
        key,
        Purpose::WorkerError,
        message.as_bytes(),
    )
}

/// The message of the worker's error file beside `ticket`, if its seal holds; otherwise
/// why not.
pub fn read_worker_error(ticket: &Path, key: &RunKey) -> Result<String, String> {
    let body = read_sealed_bytes(&worker_error_path(ticket), key, Purpose::WorkerError)?;
    Ok(String::from_utf8_lossy(&body).trim().to_string())
}

/// Runs the ticket at `path` against `store` and writes its outcome beside it, sealed
/// with `key` (the run's, from the job's environment); a ticket whose seal fails is not
/// run. The
/// result's cache entry is durable before the outcome appears, so a controller that sees
/// the outcome can rely on the cache. Errors here are the worker's own (unreadable
/// ticket, unwritable outcome); a failing node is an outcome like any other.
pub fn work(
    store: &Store,
    registry: &Registry,
    path: &Path,
    key: &RunKey,
) -> Result<Outcome, String> {
    let ticket: Ticket = read_sealed(path, key, Purpose::Ticket)?;
    let expected = ticket.key_fields.clone();
    let job = ticket.into_job(registry)?;
    let (index, id, kind) = (job.index, job.id.clone(), job.kind.spec().name.clone());
    let here = job.key_fields();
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
        write_sealed(&outcome_path(path), key, Purpose::Outcome, &outcome)?;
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
    write_sealed(&outcome_path(path), key, Purpose::Outcome, &outcome)?;
    Ok(outcome)
}
