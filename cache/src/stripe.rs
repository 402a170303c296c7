//! Key locks on shared stripe files, shared within this process.
//!
//! Keys are spread over a fixed set of lock files (stripes), and `flock` excludes open
//! files, not processes: two keys of one stripe locked through two `open`s wait for each
//! other even inside one process. With group commit a key stays locked until its batch
//! is durable, a few milliseconds after its node finished, so a chain's next step would
//! stall behind an earlier step whose key happens to share its stripe. Here the process
//! takes each stripe's `flock` once, through one open file, for as long as any of its
//! threads holds a key of that stripe; keys themselves exclude each other in memory.
//! Other processes still wait for the whole stripe, as before.

use std::collections::{HashMap, HashSet};
use std::fs::File;
use std::path::{Path, PathBuf};
use std::sync::{Condvar, Mutex, MutexGuard, OnceLock};

use crate::{CacheError, Hash, Result};

/// What this process holds of one stripe.
enum Stripe {
    /// One thread is blocked in `flock`; the others wait for it.
    Taking,
    /// Locked, through this file, for this many keys.
    Held(#[allow(dead_code)] File, usize),
}

#[derive(Default)]
struct Table {
    /// Held keys, with their stripe (so that two stores never wait for each other).
    keys: HashSet<(PathBuf, Hash)>,
    stripes: HashMap<PathBuf, Stripe>,
}

struct Local {
    table: Mutex<Table>,
    changed: Condvar,
}

fn local() -> &'static Local {
    static LOCAL: OnceLock<Local> = OnceLock::new();
    LOCAL.get_or_init(|| Local {
        table: Mutex::new(Table::default()),
        changed: Condvar::new(),
    })
}

fn table() -> MutexGuard<'static, Table> {
    // A panic while holding the table leaves it consistent (every change is one step).
    local().table.lock().unwrap_or_else(|p| p.into_inner())
}

fn wait(t: MutexGuard<'static, Table>) -> MutexGuard<'static, Table> {
    local().changed.wait(t).unwrap_or_else(|p| p.into_inner())
}

/// A key of a stripe, held by this process; released on drop.
#[derive(Debug)]
pub(crate) struct StripeHold {
    /// The stripe file and the key.
    id: (PathBuf, Hash),
}

impl StripeHold {
    /// Blocks until `key` is ours, taking the stripe file's `flock` (opened by `open`)
    /// if this process does not hold it yet.
    pub(crate) fn acquire(
        stripe: &Path,
        key: Hash,
        open: impl Fn(&Path) -> Result<File>,
    ) -> Result<StripeHold> {
        let id = (stripe.to_path_buf(), key);
        let mut t = table();
        while t.keys.contains(&id) {
            t = wait(t);
        }
        t.keys.insert(id.clone());
        loop {
            match t.stripes.get_mut(stripe) {
                Some(Stripe::Held(_, n)) => {
                    *n += 1;
                    return Ok(StripeHold { id });
                }
                Some(Stripe::Taking) => t = wait(t),
                None => break,
            }
        }
        t.stripes.insert(stripe.to_path_buf(), Stripe::Taking);
        drop(t);
        // Outside the table: another process may hold the stripe for long.
        let taken = open(stripe).and_then(|file| {
            file.lock()
                .map(|()| file)
                .map_err(CacheError::io("locking", stripe))
        });
        let mut t = table();
        let result = match taken {
            Ok(file) => {
                t.stripes
                    .insert(stripe.to_path_buf(), Stripe::Held(file, 1));
                Ok(StripeHold { id })
            }
            Err(e) => {
                t.stripes.remove(stripe);
                t.keys.remove(&id);
                Err(e)
            }
        };
        drop(t);
        local().changed.notify_all();
        result
    }

    /// Takes `key` if neither a thread of this process nor another process holds it
    /// (or its stripe) now.
    pub(crate) fn try_acquire(
        stripe: &Path,
        key: Hash,
        open: impl Fn(&Path) -> Result<File>,
    ) -> Result<Option<StripeHold>> {
        let id = (stripe.to_path_buf(), key);
        let mut t = table();
        if t.keys.contains(&id) {
            return Ok(None);
        }
        match t.stripes.get_mut(stripe) {
            Some(Stripe::Held(_, n)) => *n += 1,
            Some(Stripe::Taking) => return Ok(None),
            None => {
                // Never blocks, so the table may stay locked.
                let file = open(stripe)?;
                match file.try_lock() {
                    Ok(()) => {}
                    Err(std::fs::TryLockError::WouldBlock) => return Ok(None),
                    Err(std::fs::TryLockError::Error(e)) => {
                        return Err(CacheError::io("locking", stripe)(e));
                    }
                }
                t.stripes
                    .insert(stripe.to_path_buf(), Stripe::Held(file, 1));
            }
        }
        t.keys.insert(id.clone());
        Ok(Some(StripeHold { id }))
    }
}

impl Drop for StripeHold {
    fn drop(&mut self) {
        let mut t = table();
        t.keys.remove(&self.id);
        let stripe = &self.id.0;
        if let Some(Stripe::Held(_, n)) = t.stripes.get_mut(stripe) {
            *n -= 1;
            if *n == 0 {
                // Closing the file releases the flock.
                t.stripes.remove(stripe);
            }
        }
        drop(t);
        local().changed.notify_all();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Arc;
    use std::sync::atomic::{AtomicUsize, Ordering};
    use std::time::Duration;

    fn open(p: &Path) -> Result<File> {
        std::fs::OpenOptions::new()
            .create(true)
            .truncate(false)
            .write(true)
            .open(p)
            .map_err(CacheError::io("opening lock", p))
    }

    fn key(n: u8) -> Hash {
        crate::hash_bytes(&[n, 0x5a, n])
    }

    #[test]
    fn keys_of_one_stripe_do_not_wait_for_each_other_in_one_process() {
        let d = tempfile::tempdir().unwrap();
        let stripe = d.path().join("0001");
        let a = StripeHold::acquire(&stripe, key(1), open).unwrap();
        // Another key of the same stripe: at once, without blocking.
        let b = StripeHold::try_acquire(&stripe, key(2), open).unwrap();
        assert!(b.is_some());
        // The same key again: taken.
        assert!(
            StripeHold::try_acquire(&stripe, key(1), open)
                .unwrap()
                .is_none()
        );
        // Another open file (as another process has) sees the stripe locked while any
        // key of it is held, and free after the last is released.
        let other = open(&stripe).unwrap();
        assert!(matches!(
            other.try_lock(),
            Err(std::fs::TryLockError::WouldBlock)
        ));
        drop(a);
        assert!(matches!(
            other.try_lock(),
            Err(std::fs::TryLockError::WouldBlock)
        ));
        drop(b);
        other.try_lock().unwrap();
        // Now this process cannot take the stripe (the other file holds it).
        assert!(
            StripeHold::try_acquire(&stripe, key(3), open)
                .unwrap()
                .is_none()
        );
    }

    #[test]
    fn one_key_excludes_threads_and_waits_are_released() {
        let d = tempfile::tempdir().unwrap();
        let stripe = Arc::new(d.path().join("0002"));
        let inside = Arc::new(AtomicUsize::new(0));
        let most = Arc::new(AtomicUsize::new(0));
        let threads: Vec<_> = (0..4)
            .map(|_| {
                let (s, i, m) = (stripe.clone(), inside.clone(), most.clone());
                std::thread::spawn(move || {
                    for _ in 0..20 {
                        let h = StripeHold::acquire(&s, key(9), open).unwrap();
                        let now = i.fetch_add(1, Ordering::SeqCst) + 1;
                        m.fetch_max(now, Ordering::SeqCst);
                        std::thread::sleep(Duration::from_micros(200));
                        i.fetch_sub(1, Ordering::SeqCst);
                        drop(h);
                    }
                })
            })
            .collect();
        for t in threads {
            t.join().unwrap();
        }
        assert_eq!(
            most.load(Ordering::SeqCst),
            1,
            "one holder of a key at a time"
        );
        // Everything was released: another open file takes the stripe.
        open(&stripe).unwrap().try_lock().unwrap();
    }
}
