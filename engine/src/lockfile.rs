//! Lockfiles: what a pipeline computed, written by `run --lock` and `export`, checked by
//! `run --locked` and `verify`, compared by `diff`. Sorted JSON (every map is a
//! `BTreeMap`), one field per line, so that two lockfiles diff well in review.
//!
//! Besides every instance's key and output hashes it records what is needed to redo the
//! computation elsewhere: the program (version, source revision, the BLAS in use), the
//! `--set` overrides, the pipeline's own files and manifests, and every external input
//! file with its hash, so `verify` can check the inputs before recomputing anything.
//!
//! A lockfile is input from someone else (a colleague's, a bundle's): reading it trusts
//! nothing but its JSON shape, and errors name the file.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use dragflow_cache::{Hash, Store};
use serde::{Deserialize, Serialize};

use crate::graph::Graph;
use crate::key::KeyFields;
use crate::pipeline::Pipeline;
use crate::record::NodeRecord;
use crate::{Artifact, Registry, ScanContext, Tolerance};

/// The lockfile format written now (1: keys and outputs only).
pub const LOCK_FORMAT: u32 = 2;

/// Why a lockfile could not be read, made or written.
#[derive(Debug, thiserror::Error)]
pub enum LockError {
    /// The file cannot be read.
    #[error("cannot read {}: {source}", path.display())]
    Read {
        /// The lockfile.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The file is not a lockfile's JSON.
    #[error("{} is not a dragflow lockfile: {message}", path.display())]
    NotALockfile {
        /// The file.
        path: PathBuf,
        /// The parser's words.
        message: String,
    },
    /// An item manifest of the pipeline cannot be read.
    #[error("reading manifest {}: {source}", path.display())]
    Manifest {
        /// The manifest.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// A source instance cannot scan its input files.
    #[error("{instance}: {message}")]
    Scan {
        /// The instance.
        instance: String,
        /// The kind's words.
        message: String,
    },
    /// The lockfile cannot be written.
    #[error("writing {}: {source}", path.display())]
    Write {
        /// The lockfile.
        path: PathBuf,
        /// Why.
        source: dragflow_cache::CacheError,
    },
}

impl LockError {
    /// Whether the fault is in a file the user gave (not a lockfile, unreadable), as
    /// opposed to a failure while making or writing one.
    pub fn is_bad_input(&self) -> bool {
        matches!(
            self,
            LockError::Read { .. } | LockError::NotALockfile { .. }
        )
    }
}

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
    /// This process, built as `version` from `revision` (the binary knows both).
    pub fn this_process(version: &str, revision: &str) -> Program {
        Program {
            version: version.to_string(),
            revision: revision.to_string(),
            blas: blas_of_maps(&std::fs::read_to_string("/proc/self/maps").unwrap_or_default()),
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

/// The BLAS a process has loaded, from the text of its `/proc/self/maps` (Linux;
/// `unknown` where no BLAS library is mapped).
fn blas_of_maps(maps: &str) -> String {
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

impl FileHash {
    /// The hash and size of `bytes`.
    pub fn of(bytes: &[u8]) -> FileHash {
        FileHash {
            hash: dragflow_cache::hash_bytes(bytes),
            size: bytes.len() as u64,
        }
    }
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
pub fn pipeline_sources(p: &Pipeline) -> Result<BTreeMap<String, FileHash>, LockError> {
    let base = &p.base_dir;
    let mut out = BTreeMap::new();
    for (path, text) in p.source.texts() {
        let abs = if path.is_absolute() {
            path.to_path_buf()
        } else {
            base.join(path.file_name().unwrap_or_default())
        };
        out.insert(relative_to(&abs, base), FileHash::of(text.as_bytes()));
    }
    for axis in p.axes.values() {
        if let Some(m) = &axis.manifest {
            let abs = if m.is_absolute() {
                m.clone()
            } else {
                base.join(m)
            };
            let bytes = std::fs::read(&abs).map_err(|source| LockError::Manifest {
                path: abs.clone(),
                source,
            })?;
            out.insert(relative_to(&abs, base), FileHash::of(&bytes));
        }
    }
    Ok(out)
}

/// Every source instance's input files, as its scan sees them now.
pub fn source_inputs(
    p: &Pipeline,
    graph: &Graph,
    store: &Store,
) -> Result<BTreeMap<String, BTreeMap<String, InputFile>>, LockError> {
    let mut out = BTreeMap::new();
    for inst in &graph.instances {
        let Some(scanned) = inst.kind.scan(&ScanContext {
            params: &inst.params,
            base_dir: &p.base_dir,
            store,
        }) else {
            continue;
        };
        let outs = scanned.map_err(|e| LockError::Scan {
            instance: inst.id.clone(),
            message: e.message,
        })?;
        let files = external_files(&outs, &p.base_dir);
        if !files.is_empty() {
            out.insert(inst.id.clone(), files);
        }
    }
    Ok(out)
}

/// The files of a source's outputs that live outside the cache, by name in the
/// artifact (`PORT/NAME` where the source has several outputs).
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
    /// The lockfile of a finished run (or of a plan where everything is cached) of
    /// `pipeline`, whose instances are `graph`, by `program`.
    pub fn of(
        pipeline: &Pipeline,
        graph: &Graph,
        registry: &Registry,
        store: &Store,
        records: &[NodeRecord],
        program: Program,
    ) -> Result<Lockfile, LockError> {
        Ok(Lockfile {
            format: LOCK_FORMAT,
            pipeline: pipeline.name.clone(),
            file: pipeline
                .abs_path
                .file_name()
                .map(|n| n.to_string_lossy().to_string())
                .unwrap_or_default(),
            pipeline_hash: Some(pipeline.hash()),
            overrides: pipeline.overrides.iter().map(|o| o.arg.clone()).collect(),
            program,
            sources: pipeline_sources(pipeline)?,
            inputs: source_inputs(pipeline, graph, store)?,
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

    /// Checks the pipeline's files and every input file against the lockfile; one line per
    /// difference. With `confine` (a bundle's lockfile, someone else's) every path must lie
    /// inside `base`; one that does not is refused, not read.
    pub fn input_problems(&self, base: &Path, confine: bool) -> Vec<String> {
        let mut problems = Vec::new();
        let hash_file = |p: &Path| std::fs::read(p).map(|b| dragflow_cache::hash_bytes(&b));
        let path_of = |rel: &str| -> Result<PathBuf, String> {
            if confine {
                crate::confine::confined(base, rel)
            } else {
                Ok(base.join(rel))
            }
        };
        for (rel, want) in &self.sources {
            let path = match path_of(rel) {
                Ok(p) => p,
                Err(e) => {
                    problems.push(format!("pipeline file {e}"));
                    continue;
                }
            };
            match hash_file(&path) {
                Ok(h) if h == want.hash => {}
                Ok(h) => problems.push(format!(
                    "pipeline file {rel} changed since the lockfile ({} then, {} now)",
                    want.hash.short(),
                    h.short()
                )),
                Err(e) => problems.push(format!("pipeline file {rel}: {e}")),
            }
        }
        for (node, files) in &self.inputs {
            for (name, f) in files {
                let path = match path_of(&f.path) {
                    Ok(p) => p,
                    Err(e) => {
                        problems.push(format!("input of `{node}`: {e}"));
                        continue;
                    }
                };
                match hash_file(&path) {
                    Ok(h) if h == f.hash => {}
                    Ok(h) => problems.push(format!(
                        "input of `{node}` changed since the lockfile: {} ({name}: {} then, {} now)",
                        f.path,
                        f.hash.short(),
                        h.short()
                    )),
                    Err(e) => problems.push(format!("input of `{node}`: {}: {e}", f.path)),
                }
            }
        }
        problems
    }

    /// Reads a lockfile.
    pub fn read(path: &Path) -> Result<Lockfile, LockError> {
        let text = std::fs::read_to_string(path).map_err(|source| LockError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        Lockfile::parse(&text, path)
    }

    /// A lockfile from its text; `path` names it in errors.
    pub fn parse(text: &str, path: &Path) -> Result<Lockfile, LockError> {
        serde_json::from_str(text).map_err(|e| LockError::NotALockfile {
            path: path.to_path_buf(),
            message: e.to_string(),
        })
    }

    /// Its text: pretty, sorted, with a final newline.
    pub fn to_text(&self) -> String {
        let mut text = serde_json::to_string_pretty(self).unwrap_or_default();
        text.push('\n');
        text
    }

    /// Writes it: a new file renamed over `path`, so that a link planted at `path` is
    /// replaced, never written through.
    pub fn write(&self, path: &Path) -> Result<(), LockError> {
        dragflow_cache::write_atomic(
            dragflow_cache::folder_of(path),
            path,
            self.to_text().as_bytes(),
        )
        .map_err(|source| LockError::Write {
            path: path.to_path_buf(),
            source,
        })
    }
}

/// Registers a lockfile with the cache so that `cache gc` keeps what it references
/// (best effort: a registration that fails only leaves gc free to collect).
pub fn register(store: &Store, path: &Path) {
    let reg = store.roots_dir().join(format!(
        "{}.path",
        dragflow_cache::hash_bytes(path.to_string_lossy().as_bytes()).short()
    ));
    let _ =
        dragflow_cache::write_atomic(&store.tmp_root(), &reg, path.to_string_lossy().as_bytes());
}

#[cfg(test)]
mod tests;
