//! A finished computation's outputs into the store: every file under `out/PORT/` staged
//! as an object, and one tree per port.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use dragflow_cache::{Hash, ObjectStamp, Store, Tree, TreeEntry};

use crate::artifact::Artifact;
use crate::spec::NodeError;

/// Output artifacts by port, and every object they need with its stamp.
pub(super) type Ingested = (BTreeMap<String, Artifact>, BTreeMap<Hash, ObjectStamp>);

/// Moves every file under `out_root/PORT/` into the store and builds the output trees.
pub(super) fn ingest(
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
