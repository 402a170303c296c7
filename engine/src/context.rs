//! What a node sees while it runs: its parameters, inputs, scratch and output directories.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use dragflow_cache::Store;
use serde::de::DeserializeOwned;

use crate::artifact::{Artifact, InputItem};
use crate::spec::{NodeError, Params};

/// Receives progress of long work inside a node (frames, views, particles).
pub trait Progress: Send + Sync {
    /// `done` of `total` units of `what` are finished.
    fn update(&self, done: u64, total: u64, what: &str);
}

/// A progress sink that ignores everything.
pub struct NoProgress;

impl Progress for NoProgress {
    fn update(&self, _done: u64, _total: u64, _what: &str) {}
}

/// Context of a source kind's scan.
pub struct ScanContext<'a> {
    /// Resolved parameters.
    pub params: &'a Params,
    /// Directory of the pipeline file; relative paths are relative to it.
    pub base_dir: &'a Path,
    /// The store (for its stat cache).
    pub store: &'a Store,
}

impl ScanContext<'_> {
    /// Deserialises all parameters into a kind's parameter struct.
    pub fn params_as<T: DeserializeOwned>(&self) -> Result<T, NodeError> {
        params_as(self.params)
    }
}

/// Context of a node run.
pub struct NodeContext<'a> {
    /// Resolved parameters.
    pub params: &'a Params,
    /// Input port -> the artifacts arriving there (one, or several for fan-in).
    pub inputs: &'a BTreeMap<String, Vec<InputItem>>,
    /// Directory of the pipeline file.
    pub base_dir: &'a Path,
    /// The instance id, for messages.
    pub instance: &'a str,
    pub(crate) store: &'a Store,
    pub(crate) scratch: PathBuf,
    pub(crate) out_root: PathBuf,
    pub(crate) progress: &'a dyn Progress,
}

impl NodeContext<'_> {
    /// Deserialises all parameters into a kind's parameter struct.
    pub fn params_as<T: DeserializeOwned>(&self) -> Result<T, NodeError> {
        params_as(self.params)
    }

    /// The single artifact at `port`.
    pub fn input(&self, port: &str) -> Result<&Artifact, NodeError> {
        match self.inputs.get(port).map(Vec::as_slice) {
            Some([one]) => Ok(&one.artifact),
            Some(many) if !many.is_empty() => Err(NodeError::new(format!(
                "input `{port}` has {} artifacts where one was expected",
                many.len()
            ))),
            _ => Err(NodeError::new(format!("input `{port}` is not connected"))),
        }
    }

    /// All artifacts at `port` (empty if unconnected).
    pub fn inputs_at(&self, port: &str) -> &[InputItem] {
        self.inputs.get(port).map(Vec::as_slice).unwrap_or(&[])
    }

    /// A private scratch directory, deleted after the node finishes.
    pub fn scratch(&self) -> &Path {
        &self.scratch
    }

    /// The directory whose files become output `port` (created on first use).
    pub fn out_dir(&self, port: &str) -> Result<PathBuf, NodeError> {
        let dir = self.out_root.join(port);
        ensure_dir(&dir).map_err(|e| NodeError::new(format!("creating {}: {e}", dir.display())))?;
        Ok(dir)
    }

    /// Reports progress.
    pub fn progress(&self, done: u64, total: u64, what: &str) {
        self.progress.update(done, total, what);
    }

    /// Writes the files of `artifact` into `dest` (created). Cached files are copied and
    /// verified on the way; external input files are symlinked, never copied, since
    /// recordings run to hundreds of gigabytes.
    pub fn materialize(&self, artifact: &Artifact, dest: &Path) -> Result<(), NodeError> {
        materialize(self.store, artifact, dest)
    }

    /// Writes copies of the files of `artifact` into `dest` (created), each verified
    /// against its hash: what a program outside dragflow is handed (`exec`), which
    /// through a link could change the user's originals. The copies are the program's
    /// to change (tools open inputs read-write, COLMAP's database for one). An input file
    /// outside the cache that changed since the pipeline scanned it is an error naming
    /// it.
    pub fn materialize_copies(&self, artifact: &Artifact, dest: &Path) -> Result<(), NodeError> {
        materialize_copies(self.store, artifact, dest)
    }

    /// The bytes of one file of an artifact, verified against its hash.
    pub fn read_file(&self, artifact: &Artifact, rel: &str) -> Result<Vec<u8>, NodeError> {
        read_file(self.store, artifact, rel)
    }
}

/// Deserialises a parameter map into a struct.
pub fn params_as<T: DeserializeOwned>(params: &Params) -> Result<T, NodeError> {
    let obj: serde_json::Map<String, serde_json::Value> =
        params.iter().map(|(k, v)| (k.clone(), v.clone())).collect();
    serde_json::from_value(serde_json::Value::Object(obj))
        .map_err(|e| NodeError::new(format!("parameters: {e}")))
}

/// `create_dir_all`, at the cost of one `stat` where the directory exists already (the
/// usual case in a reused scratch, where `create_dir_all` tries `mkdir` first).
pub fn ensure_dir(dir: &Path) -> std::io::Result<()> {
    if dir.is_dir() {
        Ok(())
    } else {
        std::fs::create_dir_all(dir)
    }
}

/// See [`NodeContext::materialize`].
pub fn materialize(store: &Store, artifact: &Artifact, dest: &Path) -> Result<(), NodeError> {
    each_target(artifact, dest, |rel, hash, target| {
        match artifact.externals.get(rel) {
            Some(src) => std::os::unix::fs::symlink(src, target).map_err(|e| {
                NodeError::new(format!(
                    "linking {} to {}: {e}",
                    src.display(),
                    target.display()
                ))
            })?,
            None => store.copy_object(&hash, target)?,
        }
        Ok(())
    })
}

/// See [`NodeContext::materialize_copies`].
pub fn materialize_copies(
    store: &Store,
    artifact: &Artifact,
    dest: &Path,
) -> Result<(), NodeError> {
    each_target(artifact, dest, |rel, hash, target| {
        match artifact.externals.get(rel) {
            Some(src) => copy_external(src, hash, target),
            None => Ok(store.copy_object(&hash, target)?),
        }
    })
}

/// Calls `place` with each file of `artifact` (its name, hash and path below `dest`),
/// once the folders of that path exist.
fn each_target(
    artifact: &Artifact,
    dest: &Path,
    mut place: impl FnMut(&str, dragflow_cache::Hash, &Path) -> Result<(), NodeError>,
) -> Result<(), NodeError> {
    ensure_dir(dest).map_err(|e| NodeError::new(format!("creating {}: {e}", dest.display())))?;
    for (rel, entry) in &artifact.tree.files {
        let target = dest.join(rel);
        if let Some(parent) = target.parent() {
            ensure_dir(parent)
                .map_err(|e| NodeError::new(format!("creating {}: {e}", parent.display())))?;
        }
        place(rel, entry.hash, &target)?;
    }
    Ok(())
}

/// Copies the user's file `src` to `target` and checks the copy against `hash`, the
/// hash the pipeline keyed it with when it scanned the file. The kernel copies
/// (`copy_file_range`: on btrfs or XFS a reflink, no data moved), and the copy is hashed
/// afterwards, so what is checked is exactly what the command will read.
fn copy_external(src: &Path, hash: dragflow_cache::Hash, target: &Path) -> Result<(), NodeError> {
    // A kept scratch file of the same name: replaced (`copy` would write into it, and
    // a command may have made it read-only).
    let _ = std::fs::remove_file(target);
    std::fs::copy(src, target).map_err(|e| {
        NodeError::new(format!(
            "copying {} to {}: {e}",
            src.display(),
            target.display()
        ))
    })?;
    let copied = dragflow_cache::hash_file(target)?;
    if copied != hash {
        let _ = std::fs::remove_file(target);
        return Err(NodeError::new(format!(
            "{} changed since the pipeline scanned it (its content is no longer what this \
             instance was keyed with); run again to use the file as it is now",
            src.display()
        )));
    }
    Ok(())
}

/// See [`NodeContext::read_file`].
pub fn read_file(store: &Store, artifact: &Artifact, rel: &str) -> Result<Vec<u8>, NodeError> {
    let entry = artifact
        .tree
        .files
        .get(rel)
        .ok_or_else(|| NodeError::new(format!("artifact has no file `{rel}`")))?;
    match artifact.externals.get(rel) {
        Some(path) => {
            let bytes = std::fs::read(path)
                .map_err(|e| NodeError::new(format!("reading {}: {e}", path.display())))?;
            if dragflow_cache::hash_bytes(&bytes) != entry.hash {
                return Err(NodeError::new(format!(
                    "{} changed while the pipeline was running",
                    path.display()
                )));
            }
            Ok(bytes)
        }
        None => Ok(store.read_object(&entry.hash)?),
    }
}
