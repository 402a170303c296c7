//! Trees: the stored form of an artifact, a typed set of named files.
//!
//! Every artifact is a directory of ordinary files (PNG, PLY, Parquet, JSON, ...). A tree
//! records each file's relative path, content hash and size, plus the artifact type. Its
//! canonical encoding is sorted JSON, so equal artifacts have equal tree hashes on every
//! machine, which is what makes early cutoff work.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::{CacheError, Hash, Result, hash_bytes};

/// One file of a tree.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct TreeEntry {
    /// blake3 of the file's content.
    pub hash: Hash,
    /// Size in bytes.
    pub size: u64,
}

/// A typed set of files, keyed by relative path (`/`-separated, no `..`).
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Tree {
    /// The artifact type, e.g. `FileSet`, `Table`, `Mesh`.
    #[serde(rename = "type")]
    pub kind: String,
    /// The files, sorted by path.
    pub files: BTreeMap<String, TreeEntry>,
}

impl Tree {
    /// An empty tree of the given artifact type.
    pub fn new(kind: impl Into<String>) -> Self {
        Tree {
            kind: kind.into(),
            files: BTreeMap::new(),
        }
    }

    /// Adds a file, refusing paths that could escape the directory it is written to.
    pub fn insert(&mut self, path: &str, entry: TreeEntry) -> Result<()> {
        check_relative(path)?;
        self.files.insert(path.to_string(), entry);
        Ok(())
    }

    /// The canonical encoding (sorted, compact JSON).
    pub fn encode(&self) -> Vec<u8> {
        // Serialising a struct of strings and BTreeMaps cannot fail.
        serde_json::to_vec(self).unwrap_or_default()
    }

    /// The tree hash: blake3 of the canonical encoding.
    pub fn hash(&self) -> Hash {
        hash_bytes(&self.encode())
    }

    /// Decodes a tree and checks every path.
    pub fn decode(bytes: &[u8]) -> std::result::Result<Tree, String> {
        let tree: Tree = serde_json::from_slice(bytes).map_err(|e| e.to_string())?;
        for path in tree.files.keys() {
            check_relative(path).map_err(|e| e.to_string())?;
        }
        Ok(tree)
    }

    /// Total size of the files in bytes.
    pub fn total_size(&self) -> u64 {
        self.files.values().map(|e| e.size).sum()
    }
}

/// Accepts only `a/b/c` style relative paths without `.`/`..`/empty components.
pub(crate) fn check_relative(path: &str) -> Result<()> {
    let ok = !path.is_empty()
        && !path.starts_with('/')
        && !path.contains('\\')
        && !path.contains('\0')
        && path
            .split('/')
            .all(|c| !c.is_empty() && c != "." && c != "..");
    if ok {
        Ok(())
    } else {
        Err(CacheError::UnsafePath(path.to_string()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn canonical_encoding_is_order_independent() {
        let e = |b: &[u8]| TreeEntry {
            hash: hash_bytes(b),
            size: b.len() as u64,
        };
        let mut a = Tree::new("FileSet");
        a.insert("b.txt", e(b"b")).unwrap();
        a.insert("a/x.txt", e(b"a")).unwrap();
        let mut b = Tree::new("FileSet");
        b.insert("a/x.txt", e(b"a")).unwrap();
        b.insert("b.txt", e(b"b")).unwrap();
        assert_eq!(a.encode(), b.encode());
        assert_eq!(Tree::decode(&a.encode()).unwrap(), a);
        let mut c = b.clone();
        c.kind = "Table".into();
        assert_ne!(c.hash(), b.hash());
    }

    #[test]
    fn unsafe_paths_are_refused() {
        for p in [
            "",
            "/etc/passwd",
            "../x",
            "a/../../x",
            "a//b",
            "./a",
            "a\\b",
        ] {
            assert!(check_relative(p).is_err(), "{p}");
        }
        assert!(check_relative("a/b.c").is_ok());
    }
}
