//! Stat cache: avoids rehashing input files that did not change.
//!
//! An entry maps a file's absolute path to its signature (device, inode, size, mtime,
//! ctime) and content hash. A changed signature means the file is hashed again. As in
//! git's index, an entry recorded within a few milliseconds of the file's last change is
//! "racy" (a second write in the same timestamp tick would leave the signature alone), so
//! it is not trusted.

use std::os::unix::fs::MetadataExt;
use std::path::Path;

use serde::{Deserialize, Serialize};

/// Entries recorded less than this long after the file's mtime are not trusted.
const RACY_WINDOW_NS: i128 = 50_000_000;

/// What `stat` says about a file; any change means the content may have changed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct FileSignature {
    /// Device number.
    pub dev: u64,
    /// Inode number.
    pub ino: u64,
    /// Size in bytes.
    pub size: u64,
    /// Modification time, ns since the epoch.
    pub mtime_ns: i128,
    /// Status change time, ns since the epoch.
    pub ctime_ns: i128,
}

impl FileSignature {
    /// The signature of a file from its metadata.
    pub fn of(meta: &std::fs::Metadata) -> FileSignature {
        FileSignature {
            dev: meta.dev(),
            ino: meta.ino(),
            size: meta.size(),
            mtime_ns: meta.mtime() as i128 * 1_000_000_000 + meta.mtime_nsec() as i128,
            ctime_ns: meta.ctime() as i128 * 1_000_000_000 + meta.ctime_nsec() as i128,
        }
    }

    /// The signature of the file at `path` (following symlinks).
    pub fn read(path: &Path) -> std::io::Result<FileSignature> {
        std::fs::metadata(path).map(|m| FileSignature::of(&m))
    }
}

/// One stored stat-cache entry.
#[derive(Debug, Serialize, Deserialize)]
pub(crate) struct StatEntry {
    pub path: String,
    pub sig: FileSignature,
    pub hash: crate::Hash,
    /// When the entry was recorded, ns since the epoch.
    pub recorded_ns: i128,
}

impl StatEntry {
    /// Whether this entry may stand in for hashing a file whose signature is `sig`.
    pub fn trusted_for(&self, path: &str, sig: &FileSignature) -> bool {
        self.path == path
            && self.sig == *sig
            && self.recorded_ns - sig.mtime_ns.max(sig.ctime_ns) > RACY_WINDOW_NS
    }
}

pub(crate) fn now_ns() -> i128 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos() as i128)
        .unwrap_or(0)
}
