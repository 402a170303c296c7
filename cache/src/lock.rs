//! Locks: one per node key (no two processes compute the same key), and one for the
//! whole store (runs share it, garbage collection takes it alone).
//!
//! On a local file system they are `flock`s, which the kernel drops when a process dies.
//! On a network file system (NFS, SMB, Lustre, GPFS, BeeGFS, Ceph, FUSE), where `flock`
//! may not be honoured between machines, they are leases instead (see [`crate::lease`]).
//! `DRAGFLOW_LOCKS=flock|lease|auto` overrides the choice; once a store has been used
//! with leases it keeps them (a process that took flocks would not see the others).

use std::fs::{File, OpenOptions};
use std::path::{Path, PathBuf};

use crate::lease::{Lease, lease_time, own_store, share_store};
use crate::stripe::StripeHold;
use crate::{CacheError, Hash, Result};

/// How a store locks.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Locking {
    /// `flock` (local file systems).
    Flock,
    /// Lease files created with `O_EXCL` (network file systems).
    Lease,
}

impl Locking {
    /// The locking for a store at `root`: leases once any process has used leases on it
    /// (recorded in `root/locking`, so that a `cache gc` on the file server itself, where
    /// the file system is local, still sees the runs of the cluster), else
    /// `DRAGFLOW_LOCKS`, else by file system type.
    pub fn for_store(root: &Path, tmp: &Path) -> Locking {
        let record = root.join("locking");
        if crate::private::read_no_follow(&record, 64).is_ok_and(|t| t.trim_ascii() == b"lease") {
            return Locking::Lease;
        }
        let chosen = match std::env::var("DRAGFLOW_LOCKS").as_deref() {
            Ok("lease") => Locking::Lease,
            Ok("flock") => Locking::Flock,
            _ if is_network_fs(root) => Locking::Lease,
            _ => Locking::Flock,
        };
        if chosen == Locking::Lease {
            // Best effort: without the record, each process still decides the same way
            // on the same mount.
            let _ = crate::write_atomic(tmp, &record, b"lease\n");
        }
        chosen
    }
}

/// Whether `path` is on a network or user-space file system.
fn is_network_fs(path: &Path) -> bool {
    const NETWORK: [i64; 9] = [
        0x6969,                 // NFS
        0x517B,                 // SMB
        0xFF53_4D42_u32 as i64, // CIFS
        0xFE53_4D42_u32 as i64, // SMB2
        0x0BD0_0BD0,            // Lustre
        0x4750_4653,            // GPFS
        0x1983_0326,            // BeeGFS
        0x00C3_6400,            // Ceph
        0x6573_5546,            // FUSE (sshfs, ...)
    ];
    let Ok(c) = std::ffi::CString::new(path.as_os_str().as_encoded_bytes()) else {
        return false;
    };
    // SAFETY: a valid C string and a zeroed out-parameter.
    let mut st: libc::statfs = unsafe { std::mem::zeroed() };
    if unsafe { libc::statfs(c.as_ptr(), &mut st) } != 0 {
        return false;
    }
    let ty = st.f_type as i64;
    NETWORK
        .iter()
        .any(|&n| n == ty || (n & 0xFFFF_FFFF) == (ty & 0xFFFF_FFFF))
}

#[derive(Debug)]
enum Hold {
    Flock(#[allow(dead_code)] File),
    Lease(#[allow(dead_code)] Lease),
}

#[derive(Debug)]
enum KeyHold {
    Stripe(#[allow(dead_code)] StripeHold),
    Lease(#[allow(dead_code)] Lease),
}

/// An exclusive lock on one node key, released when dropped (or when the process dies:
/// a `flock` goes with it, a lease runs out).
#[derive(Debug)]
pub struct KeyLock {
    _hold: KeyHold,
    path: PathBuf,
}

impl KeyLock {
    /// Blocks until `key`, whose lock is at `path` (a stripe file under flock, its own
    /// file under leases), is ours.
    pub(crate) fn acquire(path: &Path, key: Hash, locking: Locking) -> Result<KeyLock> {
        let hold = if locking == Locking::Lease {
            KeyHold::Lease(Lease::create(&lease_path(path), lease_time())?)
        } else {
            KeyHold::Stripe(StripeHold::acquire(path, key, open_lock_file)?)
        };
        Ok(KeyLock {
            _hold: hold,
            path: path.to_path_buf(),
        })
    }

    /// Takes the lock if nobody holds it.
    pub(crate) fn try_acquire(path: &Path, key: Hash, locking: Locking) -> Result<Option<KeyLock>> {
        let hold = if locking == Locking::Lease {
            Lease::try_create(&lease_path(path), lease_time())?.map(KeyHold::Lease)
        } else {
            StripeHold::try_acquire(path, key, open_lock_file)?.map(KeyHold::Stripe)
        };
        Ok(hold.map(|hold| KeyLock {
            _hold: hold,
            path: path.to_path_buf(),
        }))
    }

    /// The lock file.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

fn lease_path(lock: &Path) -> PathBuf {
    lock.with_extension("lease")
}

/// A shared (runs) or exclusive (gc) hold on the whole store.
#[derive(Debug)]
pub struct StoreGuard {
    _hold: Hold,
}

impl StoreGuard {
    /// `path` is the lock file; leases go into a `leases/` directory beside it.
    /// `on_wait` is called once, before waiting, if a collection holds the store.
    pub(crate) fn shared(
        path: &Path,
        locking: Locking,
        on_wait: &mut dyn FnMut(),
    ) -> Result<StoreGuard> {
        if locking == Locking::Lease {
            let lease = share_store(&leases_dir(path), lease_time(), on_wait)?;
            return Ok(StoreGuard {
                _hold: Hold::Lease(lease),
            });
        }
        let file = open_lock_file(path)?;
        match file.try_lock_shared() {
            Ok(()) => {}
            Err(std::fs::TryLockError::WouldBlock) => {
                on_wait();
                file.lock_shared()
                    .map_err(CacheError::io("locking", path))?;
            }
            Err(std::fs::TryLockError::Error(e)) => return Err(CacheError::io("locking", path)(e)),
        }
        Ok(StoreGuard {
            _hold: Hold::Flock(file),
        })
    }

    /// The store alone; `on_wait` is called once, before waiting, if runs hold it.
    pub(crate) fn exclusive(
        path: &Path,
        locking: Locking,
        on_wait: &mut dyn FnMut(),
    ) -> Result<StoreGuard> {
        if locking == Locking::Lease {
            let lease = own_store(&leases_dir(path), lease_time(), on_wait)?;
            return Ok(StoreGuard {
                _hold: Hold::Lease(lease),
            });
        }
        let file = open_lock_file(path)?;
        match file.try_lock() {
            Ok(()) => {}
            Err(std::fs::TryLockError::WouldBlock) => {
                on_wait();
                file.lock().map_err(CacheError::io("locking", path))?;
            }
            Err(std::fs::TryLockError::Error(e)) => return Err(CacheError::io("locking", path)(e)),
        }
        Ok(StoreGuard {
            _hold: Hold::Flock(file),
        })
    }
}

fn leases_dir(lock: &Path) -> PathBuf {
    lock.parent().unwrap_or(Path::new(".")).join("leases")
}

fn open_lock_file(path: &Path) -> Result<File> {
    let open = || {
        use std::os::unix::fs::OpenOptionsExt;
        // `locks/` is shared: a link planted at a lock's name is refused, not opened.
        OpenOptions::new()
            .create(true)
            .truncate(false)
            .write(true)
            .custom_flags(libc::O_NOFOLLOW)
            .open(path)
    };
    match open() {
        // The directory is made only when missing (`gc` removes it): one system call in
        // the usual case, for every node a run computes.
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            if let Some(parent) = path.parent() {
                std::fs::create_dir_all(parent)
                    .map_err(CacheError::io("creating directory", parent))?;
            }
            open()
        }
        other => other,
    }
    .map_err(CacheError::io("opening lock", path))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::sync::{Arc, Mutex};
    use std::time::Duration;

    #[test]
    fn a_collection_waits_for_runs_with_a_notice_and_runs_wait_for_it() {
        let d = tempfile::tempdir().unwrap();
        let lock = d.path().join("store.lock");
        let mut quiet = || panic!("nothing holds the store yet");
        let run = StoreGuard::shared(&lock, Locking::Flock, &mut quiet).unwrap();
        // A second run shares the store without waiting.
        let other = StoreGuard::shared(&lock, Locking::Flock, &mut quiet).unwrap();
        let order = Arc::new(Mutex::new(Vec::new()));
        let noticed = Arc::new(AtomicBool::new(false));
        let (o, n, l) = (order.clone(), noticed.clone(), lock.clone());
        let gc = std::thread::spawn(move || {
            let g =
                StoreGuard::exclusive(&l, Locking::Flock, &mut || n.store(true, Ordering::SeqCst))
                    .unwrap();
            o.lock().unwrap().push("gc");
            std::thread::sleep(Duration::from_millis(200));
            drop(g);
        });
        std::thread::sleep(Duration::from_millis(200));
        assert!(
            noticed.load(Ordering::SeqCst),
            "the collection says it waits"
        );
        order.lock().unwrap().push("runs end");
        drop((run, other));
        std::thread::sleep(Duration::from_millis(100));
        let mut late_waited = false;
        let late = StoreGuard::shared(&lock, Locking::Flock, &mut || late_waited = true).unwrap();
        assert!(
            late_waited,
            "a run started during the collection says it waits"
        );
        order.lock().unwrap().push("late run");
        gc.join().unwrap();
        drop(late);
        assert_eq!(*order.lock().unwrap(), ["runs end", "gc", "late run"]);
    }
}
