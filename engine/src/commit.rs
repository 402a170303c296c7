//! Group commit of action entries.
//!
//! A node's objects are staged (renamed into the store without waiting for the disk) and
//! its result is used downstream at once; a committer thread then makes a whole batch of
//! staged objects durable with one `syncfs` and only then writes the batch's entries and
//! releases their key locks. Entries therefore never name objects that a crash could
//! lose, and the fsync cost (≈ 0.5 ms per file here, a dozen files per node) leaves the
//! critical path: it overlaps with the next nodes and is shared by everything in a batch.

use std::sync::Mutex;
use std::sync::mpsc::{Receiver, Sender, channel};
use std::thread::JoinHandle;

use dragflow_cache::{ActionEntry, Hash, KeyLock, Store};

/// An entry waiting for its objects to become durable.
pub struct PendingCommit {
    /// Instance id, for messages.
    pub id: String,
    /// The key.
    pub key: Hash,
    /// The entry to write.
    pub entry: ActionEntry,
    /// The key's lock, released once the entry is visible.
    pub lock: Option<KeyLock>,
}

/// The committer thread and its queue.
pub struct Committer {
    tx: Mutex<Option<Sender<PendingCommit>>>,
    handle: Mutex<Option<JoinHandle<Vec<String>>>>,
}

impl Committer {
    /// Starts the committer for `store`.
    pub fn start(store: Store) -> Committer {
        let (tx, rx) = channel();
        let handle = std::thread::Builder::new()
            .name("dragflow-commit".into())
            .spawn(move || commit_loop(&store, rx))
            .ok();
        Committer {
            tx: Mutex::new(Some(tx)),
            handle: Mutex::new(handle),
        }
    }

    /// Queues an entry. If the committer is gone (it never is while running), the entry
    /// is simply not written and the node recomputes next time.
    pub fn submit(&self, c: PendingCommit) {
        if let Ok(guard) = self.tx.lock()
            && let Some(tx) = guard.as_ref()
        {
            let _ = tx.send(c);
        }
    }

    /// Waits until every queued entry is written and durable; returns the failures.
    pub fn finish(&self) -> Vec<String> {
        if let Ok(mut tx) = self.tx.lock() {
            tx.take();
        }
        let handle = self.handle.lock().ok().and_then(|mut h| h.take());
        match handle.map(JoinHandle::join) {
            Some(Ok(errors)) => errors,
            Some(Err(_)) => vec!["the commit thread panicked; some results were not cached".into()],
            None => Vec::new(),
        }
    }
}

/// How long the committer gathers entries before a `syncfs`. Each `syncfs` writes back
/// every dirty inode and block of the file system, and the next nodes' file work
/// (creating, renaming) waits behind it: at 5 ms a chain of quick nodes paid one per
/// node, at 50 ms one per ten (the 200-step chain of `bench/` ran ~15 % faster; longer
/// gained nothing). Results are used downstream at once either way; only their cache
/// entries appear, and their key locks are released, up to this much later. Keys of one
/// lock stripe do not wait for each other within a process, so a key held by a pending
/// entry stalls no other node of this run (see `dragflow_cache`'s `stripe`).
const LINGER: std::time::Duration = std::time::Duration::from_millis(50);

/// The most entries one `syncfs` covers before it is issued without waiting longer.
const MAX_BATCH: usize = 256;

fn commit_loop(store: &Store, rx: Receiver<PendingCommit>) -> Vec<String> {
    let mut errors = Vec::new();
    while let Ok(first) = rx.recv() {
        let mut batch = vec![first];
        let until = std::time::Instant::now() + LINGER;
        while batch.len() < MAX_BATCH {
            let left = until.saturating_duration_since(std::time::Instant::now());
            match rx.recv_timeout(left) {
                Ok(c) => batch.push(c),
                Err(_) => break,
            }
        }
        match store.sync() {
            Ok(()) => {
                for c in batch {
                    if let Err(e) = store.stage_action(&c.key, &c.entry) {
                        errors.push(format!("{}: result not cached: {e}", c.id));
                    }
                    drop(c.lock);
                }
            }
            Err(e) => errors.extend(
                batch
                    .into_iter()
                    .map(|c| format!("{}: result not cached: {e}", c.id)),
            ),
        }
    }
    // Make the last entries durable too.
    if let Err(e) = store.sync() {
        errors.push(format!("syncing the cache: {e}"));
    }
    errors
}
