//! Run records: what each run did, node by node. They explain reruns (`plan`, `why`),
//! keep cache entries alive for `cache gc`, and back lockfiles.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use dragflow_cache::{Hash, Store, hash_bytes, write_atomic};
use serde::{Deserialize, Serialize};

use crate::key::KeyFields;

/// What happened to one instance.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Status {
    /// Computed in this run.
    Ran,
    /// Taken from the cache.
    Cached,
    /// Failed.
    Failed,
    /// Not run because an input failed (or the run stopped).
    Skipped,
    /// Dry run: would be computed.
    WouldRun,
}

impl Status {
    /// The word used in output.
    pub fn as_str(&self) -> &'static str {
        match self {
            Status::Ran => "ran",
            Status::Cached => "cached",
            Status::Failed => "failed",
            Status::Skipped => "skipped",
            Status::WouldRun => "would-run",
        }
    }
}

/// One instance in a run record.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct NodeRecord {
    /// Instance id.
    pub id: String,
    /// Kind.
    pub kind: String,
    /// Outcome.
    pub status: Status,
    /// Key, if it could be computed.
    pub key: Option<Hash>,
    /// Wall time in seconds.
    pub seconds: f64,
    /// Why it ran, was skipped or failed.
    pub reason: String,
    /// Key fields.
    pub fields: Option<KeyFields>,
    /// Output port -> tree hash.
    pub outputs: BTreeMap<String, Hash>,
}

/// Which command made a run record.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RunCommand {
    /// `dragflow run`.
    #[default]
    Run,
    /// `dragflow sweep`: the merged graph of all points.
    Sweep,
}

impl RunCommand {
    /// The word used in output.
    pub fn as_str(&self) -> &'static str {
        match self {
            RunCommand::Run => "run",
            RunCommand::Sweep => "sweep",
        }
    }
}

/// One run.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct RunRecord {
    /// The command (records written before sweeps existed are runs).
    #[serde(default)]
    pub command: RunCommand,
    /// Pipeline file (absolute).
    pub pipeline: PathBuf,
    /// blake3 of the pipeline file and the overrides.
    pub pipeline_hash: Hash,
    /// dragflow version.
    pub program_version: String,
    /// Start, seconds since the epoch (records are not artifacts; times are fine here).
    pub started_unix: u64,
    /// Total wall time.
    pub seconds: f64,
    /// Instances in execution order.
    pub nodes: Vec<NodeRecord>,
}

/// The last successful record of each instance of one pipeline.
pub type LatestIndex = BTreeMap<String, NodeRecord>;

fn latest_path(store: &Store, pipeline: &Path) -> PathBuf {
    let h = hash_bytes(pipeline.to_string_lossy().as_bytes());
    store
        .runs_dir()
        .join("latest")
        .join(format!("{}.json", h.short()))
}

/// What the latest index of a command's runs of `pipeline` is filed under: the path, and
/// for sweeps the path with `#sweep` (a sweep's instance ids name its points, so its
/// index is kept apart from the runs').
pub fn latest_key(pipeline: &Path, command: RunCommand) -> PathBuf {
    match command {
        RunCommand::Run => pipeline.to_path_buf(),
        RunCommand::Sweep => PathBuf::from(format!("{}#sweep", pipeline.display())),
    }
}

/// Reads the latest-per-instance index filed under `pipeline` (see [`latest_key`];
/// empty if none).
pub fn read_latest(store: &Store, pipeline: &Path) -> LatestIndex {
    std::fs::read(latest_path(store, pipeline))
        .ok()
        .and_then(|b| serde_json::from_slice(&b).ok())
        .unwrap_or_default()
}

/// Writes a run record and folds it into the latest index.
pub fn write_record(store: &Store, record: &RunRecord) -> dragflow_cache::Result<PathBuf> {
    let ns = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos())
        .unwrap_or(0);
    let path = store
        .runs_dir()
        .join(format!("{ns:024}-{}.json", std::process::id()));
    let bytes = serde_json::to_vec_pretty(record).unwrap_or_default();
    write_atomic(&store.tmp_root(), &path, &bytes)?;
    let key = latest_key(&record.pipeline, record.command);
    let mut latest = read_latest(store, &key);
    for n in &record.nodes {
        if matches!(n.status, Status::Ran | Status::Cached) {
            latest.insert(n.id.clone(), n.clone());
        }
    }
    let lp = latest_path(store, &key);
    write_atomic(
        &store.tmp_root(),
        &lp,
        &serde_json::to_vec(&latest).unwrap_or_default(),
    )?;
    Ok(path)
}

/// Run record files, oldest first.
pub fn list_records(store: &Store) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(store.runs_dir())
        .map(|rd| {
            rd.flatten()
                .map(|e| e.path())
                .filter(|p| p.extension().is_some_and(|e| e == "json"))
                .collect()
        })
        .unwrap_or_default();
    v.sort();
    v
}

/// Reads a run record.
pub fn read_record(path: &Path) -> Option<RunRecord> {
    std::fs::read(path)
        .ok()
        .and_then(|b| serde_json::from_slice(&b).ok())
}
