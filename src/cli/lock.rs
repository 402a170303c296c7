//! Lockfiles: what a pipeline computed, written by `run --lock` and `export`, checked by
//! `run --locked` and `verify`, compared by `diff`. Sorted JSON (every map is a
//! `BTreeMap`), one field per line, so that two lockfiles diff well in review.
//!
//! Besides every instance's key and output hashes it records what is needed to redo the
//! computation elsewhere: the program (version, source revision, the BLAS in use), the
//! `--set` overrides, the pipeline's own files and manifests, and every external input
//! file with its hash, so `verify` can check the inputs before recomputing anything.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use dragflow_cache::{Hash, Store};
use dragflow_engine::key::KeyFields;
use dragflow_engine::record::NodeRecord;
use dragflow_engine::{Artifact, ScanContext, Tolerance};
use serde::{Deserialize, Serialize};

use super::{CliError, Loaded};

/// The lockfile format written now (1: keys and outputs only).
pub const LOCK_FORMAT: u32 = 2;

/// The program that wrote a lockfile or run record.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Program {
    /// dragflow's version.
    pub version: String,
    /// Source revision at build time (`git` commit, `+dirty` for uncommitted changes).
    pub revision: String,
    /// Which BLAS/LAPACK the process loaded (`reference`, `atlas`, `openblas`, ...):
    /// OpenCV's solvers use it, and its kernels decide their last digits.
    pub blas: String,
}

impl Program {
    /// This process.
    pub fn current() -> Program {
        Program {
            version: env!("CARGO_PKG_VERSION").to_string(),
            revision: env!("DRAGFLOW_REVISION").to_string(),
            blas: blas_in_use(),
        }
    }

    /// `dragflow 0.1.0 (abc123, BLAS reference)`.
    pub fn describe(&self) -> String {
        format!(
            "dragflow {} ({}, BLAS {})",
            self.version, self.revision, self.blas
        )
    }
}

/// The BLAS this process has loaded, from `/proc/self/maps` (Linux; `unknown` elsewhere).
fn blas_in_use() -> String {
    let maps = std::fs::read_to_string("/proc/self/maps").unwrap_or_default();
    let Some(path) = maps
        .lines()
        .filter_map(|l| l.split_whitespace().nth(5))
        .find(|p| p.contains("libblas") || p.contains("libopenblas") || p.contains("libmkl"))
    else {
        return "unknown".into();
    };
    for (needle, name) in [
        ("atlas", "atlas"),
        ("openblas", "openblas"),
        ("mkl", "mkl"),
        ("blis", "blis"),
        ("/blas/", "reference"),
    ] {
        if path.contains(needle) {
            return name.into();
        }
    }
    path.rsplit('/').next().unwrap_or(path).to_string()
}

/// A file and its content hash.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct FileHash {
    /// blake3 of the content.
    pub hash: Hash,
    /// Bytes.
    pub size: u64,
}

/// An external input file of a source instance.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct InputFile {
    /// Relative to the pipeline's directory when inside it, else absolute.
    pub path: String,
    /// blake3 of the content.
    pub hash: Hash,
    /// Bytes.
    pub size: u64,
}

/// One instance in a lockfile.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LockedNode {
    /// Kind.
    pub kind: String,
    /// Key.
    pub key: Option<Hash>,
    /// Output port -> tree hash.
    pub outputs: BTreeMap<String, Hash>,
    /// What went into the key (kind version, parameters, input hashes), for `diff`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fields: Option<KeyFields>,
    /// The kind's declared tolerance between machines, if it is not bit-stable there.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tolerance: Option<Tolerance>,
}

/// A lockfile.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Lockfile {
    /// Format version (absent in format 1).
    #[serde(default)]
    pub format: u32,
    /// Pipeline name.
    pub pipeline: String,
    /// The pipeline file's name, beside the lockfile.
    #[serde(default)]
    pub file: String,
    /// The pipeline hash (its files and the overrides).
    #[serde(default)]
    pub pipeline_hash: Option<Hash>,
    /// `--set` arguments it was run with.
    #[serde(default)]
    pub overrides: Vec<String>,
    /// The program that wrote it.
    #[serde(default)]
    pub program: Program,
    /// The pipeline's files and item manifests (paths relative to its directory).
    #[serde(default)]
    pub sources: BTreeMap<String, FileHash>,
    /// Source instance -> file in its artifact -> the input file on disk.
    #[serde(default)]
    pub inputs: BTreeMap<String, BTreeMap<String, InputFile>>,
    /// Instance id -> what it computed.
    pub nodes: BTreeMap<String, LockedNode>,
}

/// The lockfile of a pipeline: `<file>.lock.json` beside it.
pub fn lockfile_path(pipeline: &Path) -> PathBuf {
    let name = pipeline
        .file_name()
        .map(|n| n.to_string_lossy().to_string())
        .unwrap_or_default();
    pipeline.with_file_name(format!("{name}.lock.json"))
}

/// `path` relative to `base` when inside it, else `path` as it is.
pub fn relative_to(path: &Path, base: &Path) -> String {
    path.strip_prefix(base)
        .map(|p| p.to_string_lossy().to_string())
        .unwrap_or_else(|_| path.to_string_lossy().to_string())
}

/// The pipeline's own files (the file, what it includes, its item manifests) with
/// their hashes, keyed relative to its directory.
pub fn pipeline_sources(l: &Loaded) -> Result<BTreeMap<String, FileHash>, CliError> {
    let base = &l.pipeline.base_dir;
    let mut out = BTreeMap::new();
    for (path, text) in l.pipeline.source.texts() {
        let abs = if path.is_absolute() {
            path.to_path_buf()
        } else {
            base.join(path.file_name().unwrap_or_default())
        };
        out.insert(
            relative_to(&abs, base),
            FileHash {
                hash: dragflow_cache::hash_bytes(text.as_bytes()),
                size: text.len() as u64,
            },
        );
    }
    for axis in l.pipeline.axes.values() {
        if let Some(m) = &axis.manifest {
            let abs = if m.is_absolute() {
                m.clone()
            } else {
                base.join(m)
            };
            let bytes = std::fs::read(&abs).map_err(|e| {
                CliError::failed(format!("error: reading manifest {}: {e}", abs.display()))
            })?;
            out.insert(
                relative_to(&abs, base),
                FileHash {
                    hash: dragflow_cache::hash_bytes(&bytes),
                    size: bytes.len() as u64,
                },
            );
        }
    }
    Ok(out)
}

/// Every source instance's input files, as its scan sees them now.
pub fn source_inputs(
    l: &Loaded,
    store: &Store,
) -> Result<BTreeMap<String, BTreeMap<String, InputFile>>, CliError> {
    let mut out = BTreeMap::new();
    for inst in &l.graph.instances {
        let Some(scanned) = inst.kind.scan(&ScanContext {
            params: &inst.params,
            base_dir: &l.pipeline.base_dir,
            store,
        }) else {
            continue;
        };
        let outs =
            scanned.map_err(|e| CliError::failed(format!("error: {}: {}", inst.id, e.message)))?;
        let files = external_files(&outs, &l.pipeline.base_dir);
        if !files.is_empty() {
            out.insert(inst.id.clone(), files);
        }
    }
    Ok(out)
}

fn external_files(outs: &BTreeMap<String, Artifact>, base: &Path) -> BTreeMap<String, InputFile> {
    let mut files = BTreeMap::new();
    for (port, a) in outs {
        for (rel, abs) in &a.externals {
            if let Some(entry) = a.tree.files.get(rel) {
                let name = if outs.len() > 1 {
                    format!("{port}/{rel}")
                } else {
                    rel.clone()
                };
                files.insert(
                    name,
                    InputFile {
                        path: relative_to(abs, base),
                        hash: entry.hash,
                        size: entry.size,
                    },
                );
            }
        }
    }
    files
}

impl Lockfile {
    /// The lockfile of a finished run (or of a plan where everything is cached).
    pub fn of(l: &Loaded, store: &Store, records: &[NodeRecord]) -> Result<Lockfile, CliError> {
        let registry = dragflow_nodes::registry();
        Ok(Lockfile {
            format: LOCK_FORMAT,
            pipeline: l.pipeline.name.clone(),
            file: l
                .pipeline
                .abs_path
                .file_name()
                .map(|n| n.to_string_lossy().to_string())
                .unwrap_or_default(),
            pipeline_hash: Some(l.pipeline.hash()),
            overrides: l.pipeline.overrides.iter().map(|o| o.arg.clone()).collect(),
            program: Program::current(),
            sources: pipeline_sources(l)?,
            inputs: source_inputs(l, store)?,
            nodes: records
                .iter()
                .map(|r| {
                    (
                        r.id.clone(),
                        LockedNode {
                            kind: r.kind.clone(),
                            key: r.key,
                            outputs: r.outputs.clone(),
                            fields: r.fields.clone(),
                            tolerance: registry.get(&r.kind).and_then(|k| k.tolerance()),
                        },
                    )
                })
                .collect(),
        })
    }

    /// Reads a lockfile (exit 2 if it is not one).
    pub fn read(path: &Path) -> Result<Lockfile, CliError> {
        let text = std::fs::read_to_string(path).map_err(|e| {
            CliError::bad_input(format!("error: cannot read {}: {e}", path.display()))
        })?;
        serde_json::from_str(&text).map_err(|e| {
            CliError::bad_input(format!(
                "error: {} is not a dragflow lockfile: {e}",
                path.display()
            ))
        })
    }

    /// Writes it (pretty, sorted, with a final newline).
    pub fn write(&self, path: &Path) -> Result<(), CliError> {
        super::write_json(path, self)
    }
}

/// Registers a lockfile with the cache so that `cache gc` keeps what it references.
pub fn register(store: &Store, path: &Path) {
    let reg = store.roots_dir().join(format!(
        "{}.path",
        dragflow_cache::hash_bytes(path.to_string_lossy().as_bytes()).short()
    ));
    let _ =
        dragflow_cache::write_atomic(&store.tmp_root(), &reg, path.to_string_lossy().as_bytes());
}
