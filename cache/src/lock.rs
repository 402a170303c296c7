//! Locks: one per node key (no two processes compute the same key), and one for the
//! whole store (runs share it, garbage collection takes it alone).

use std::fs::{File, OpenOptions};
use std::path::{Path, PathBuf};

use crate::{CacheError, Result};

/// An exclusive lock on one node key, released when dropped (or when the process dies,
/// since it is an `flock`: a `kill -9` never leaves a stale lock behind).
#[derive(Debug)]
pub struct KeyLock {
    _file: File,
    path: PathBuf,
}

impl KeyLock {
    /// Blocks until the lock at `path` is ours.
    pub(crate) fn acquire(path: &Path) -> Result<KeyLock> {
        let file = open_lock_file(path)?;
        file.lock().map_err(CacheError::io("locking", path))?;
        Ok(KeyLock {
            _file: file,
            path: path.to_path_buf(),
        })
    }

    /// Takes the lock if nobody holds it.
    pub(crate) fn try_acquire(path: &Path) -> Result<Option<KeyLock>> {
        let file = open_lock_file(path)?;
        match file.try_lock() {
            Ok(()) => Ok(Some(KeyLock {
                _file: file,
                path: path.to_path_buf(),
            })),
            Err(std::fs::TryLockError::WouldBlock) => Ok(None),
            Err(std::fs::TryLockError::Error(e)) => Err(CacheError::io("locking", path)(e)),
        }
    }

    /// The lock file.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

/// A shared (runs) or exclusive (gc) hold on the whole store.
#[derive(Debug)]
pub struct StoreGuard {
    _file: File,
}

impl StoreGuard {
    pub(crate) fn shared(path: &Path) -> Result<StoreGuard> {
        let file = open_lock_file(path)?;
        file.lock_shared()
            .map_err(CacheError::io("locking", path))?;
        Ok(StoreGuard { _file: file })
    }

    pub(crate) fn exclusive(path: &Path) -> Result<StoreGuard> {
        let file = open_lock_file(path)?;
        file.lock().map_err(CacheError::io("locking", path))?;
        Ok(StoreGuard { _file: file })
    }
}

fn open_lock_file(path: &Path) -> Result<File> {
    if let Some(parent) = path.parent() {
        std::fs::create_dir_all(parent).map_err(CacheError::io("creating directory", parent))?;
    }
    OpenOptions::new()
        .create(true)
        .truncate(false)
        .write(true)
        .open(path)
        .map_err(CacheError::io("opening lock", path))
}
