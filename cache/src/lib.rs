//! Content-addressed store for dragflow.
//!
//! Layout of a store directory (default `.dragflow/` beside the pipeline file):
//!
//! ```text
//! objects/ab/cdef…   immutable blobs named by their blake3 hash (trees are blobs too)
//! actions/ab/cdef…   action entries: node key -> output tree hashes (written last)
//! locks/ab/cdef…     per-key lock files (flock), so two processes never compute one key twice
//! stat/ab/cdef…      stat cache: (device, inode, size, mtime, ctime) -> content hash
//! runs/              run records written by the engine
//! roots/             registered lockfiles that garbage collection must keep alive
//! tmp/u<uid>/        this user's scratch space (mode 0700; reused between jobs); everything is created here and renamed into place
//! store.lock         shared by runs, exclusive for gc
//! ```
//!
//! None of these directories may be a symbolic link, and temporary space is private to
//! each user (`private`), so a colleague sharing the cache cannot plant a link where a
//! run writes. Every write goes to a temporary file under `tmp/u<uid>/` and is renamed into place, so readers
//! see a whole file or none. Durability comes in one of two ways: `put_*` fsyncs the file
//! and its directory; `stage_*` leaves that to [`Store::sync`] (one `syncfs` for a whole
//! batch: group commit). Either way an action entry is written only after every object it
//! names is durable, and entries carry a checksum, so a crash or `kill -9` at any moment
//! leaves either the old state or the new one, never half of an entry. Every read of an
//! object verifies its hash (or, on cache hits, its stat stamp, falling back to a rehash);
//! a corrupt object is deleted and reported so the caller recomputes it.

mod atomic;
mod error;
mod hash;
pub mod lease;
mod lock;
mod maintenance;
mod private;
mod scratch;
mod stat;
mod store;
mod stripe;
mod tree;

pub use atomic::{copy_new, folder_of, fsync_dir, umask, write_atomic, write_new, write_private};
pub use error::{CacheError, Result};
pub use hash::{Hash, hash_bytes, hash_file};
pub use lock::{KeyLock, Locking, StoreGuard};
pub use maintenance::{DuReport, GcReport, VerifyReport};
pub use private::{create_private_dir, create_private_file, open_no_follow, read_no_follow};
pub use scratch::Scratch;
pub use stat::FileSignature;
pub use store::{ActionEntry, ObjectStamp, Store};
pub use tree::{Tree, TreeEntry};
