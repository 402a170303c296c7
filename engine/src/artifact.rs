//! Artifacts: the values on the edges of a pipeline.

use std::collections::BTreeMap;
use std::path::PathBuf;

use dragflow_cache::{Hash, Tree};

/// An artifact: a typed tree of files, plus, for files that live outside the cache (inputs
/// from disk, referenced by path and content hash), where each of them is.
#[derive(Clone, Debug, PartialEq)]
pub struct Artifact {
    /// Type and files.
    pub tree: Tree,
    /// Hash of the tree's canonical encoding: equal content, equal hash.
    pub hash: Hash,
    /// Relative path -> absolute file on disk, for files not stored in the cache.
    pub externals: BTreeMap<String, PathBuf>,
}

impl Artifact {
    /// An artifact whose files are all in the cache.
    pub fn stored(tree: Tree) -> Artifact {
        let hash = tree.hash();
        Artifact {
            tree,
            hash,
            externals: BTreeMap::new(),
        }
    }

    /// The artifact type.
    pub fn ty(&self) -> &str {
        &self.tree.kind
    }
}

/// One artifact arriving at an input port; `item` names the instance it came from when
/// the port gathers several (fan-in).
#[derive(Clone, Debug)]
pub struct InputItem {
    /// Item key of the producing instance (`p017`), if it was fanned out.
    pub item: Option<String>,
    /// The artifact.
    pub artifact: Artifact,
}
