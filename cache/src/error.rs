//! Errors of the store.

use std::path::PathBuf;

use crate::Hash;

/// Result alias of this crate.
pub type Result<T, E = CacheError> = std::result::Result<T, E>;

/// Everything that can go wrong in the store.
#[derive(Debug, thiserror::Error)]
pub enum CacheError {
    /// An I/O operation failed; `path` names the file or directory involved.
    #[error("{op} {path}: {source}")]
    Io {
        /// What was being done ("reading", "renaming", ...).
        op: &'static str,
        /// The file or directory involved.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// An object's bytes no longer hash to its name. It has been deleted.
    #[error("cache object {hash} is corrupt (its content hashes to {actual}); it was removed")]
    Corrupt {
        /// The name (expected hash) of the object.
        hash: Hash,
        /// What the bytes actually hash to.
        actual: Hash,
    },
    /// An object that an entry refers to is not in the store.
    #[error("cache object {0} is missing")]
    Missing(Hash),
    /// A stored record (action entry, tree, stat entry) could not be decoded.
    #[error("cache record {path} is damaged: {reason}")]
    Damaged {
        /// The file holding the record.
        path: PathBuf,
        /// Why decoding failed.
        reason: String,
    },
    /// A string is not a valid 64-digit hex hash.
    #[error("not a blake3 hash: {0:?}")]
    BadHash(String),
    /// A directory of the store is not what it must be (a link, someone else's, …).
    #[error("{path} {why}")]
    Unsafe {
        /// The directory.
        path: PathBuf,
        /// What is wrong with it.
        why: String,
    },
    /// A tree entry name is not a safe relative path.
    #[error("unsafe path in tree: {0:?}")]
    UnsafePath(String),
}

impl CacheError {
    /// Builds an [`CacheError::Io`] for `path`.
    pub fn io(op: &'static str, path: impl Into<PathBuf>) -> impl FnOnce(std::io::Error) -> Self {
        let path = path.into();
        move |source| CacheError::Io { op, path, source }
    }
}
