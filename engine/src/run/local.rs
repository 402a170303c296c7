//! The executor on this machine: jobs on worker threads of its own, or inline.

use std::sync::Arc;
use std::sync::mpsc;

use dragflow_cache::Store;

use super::executor::{Executor, Observer};
use super::job::{Job, JobResult, failed, run_job};
use crate::commit::Committer;
use crate::spec::NodeError;

/// A job and where its result goes.
type Queued = (Job, mpsc::Sender<JobResult>);

/// Runs jobs on `jobs` dedicated threads of its own (one job at a time: on the calling
/// thread).
///
/// Not on a rayon pool: the nodes' own parallel work runs on rayon, and a rayon thread
/// that waits inside one node's `join` takes up other queued work meanwhile, which
/// would then be a whole other job. If that job blocks on a key lock the first one holds
/// (keys share lock stripes), neither ever finishes; a job started that way would also
/// hold up the one below it on the stack until it is done.
pub struct LocalExecutor {
    queue: std::sync::Mutex<Option<mpsc::Sender<Queued>>>,
    committer: Arc<Committer>,
    /// With one job at a time, jobs run on the coordinating thread itself: handing each
    /// to a worker thread and its result back costs two thread wake-ups per job (tens
    /// of microseconds each on a virtual machine), a measurable part of a quick step.
    inline: Option<(Store, Arc<dyn Observer>)>,
}

impl LocalExecutor {
    /// `jobs` worker threads (0: one per core; 1: none, jobs run inside `submit`).
    pub fn new(
        jobs: usize,
        store: Store,
        observer: Arc<dyn Observer>,
    ) -> Result<LocalExecutor, String> {
        let jobs = if jobs == 0 {
            std::thread::available_parallelism().map_or(1, |n| n.get())
        } else {
            jobs
        };
        let committer = Arc::new(Committer::start(store.clone()));
        if jobs == 1 {
            return Ok(LocalExecutor {
                queue: std::sync::Mutex::new(None),
                committer,
                inline: Some((store, observer)),
            });
        }
        let (tx, rx) = mpsc::channel::<Queued>();
        let rx = Arc::new(std::sync::Mutex::new(rx));
        for i in 0..jobs {
            let (rx, store, observer, committer) = (
                rx.clone(),
                store.clone(),
                observer.clone(),
                committer.clone(),
            );
            std::thread::Builder::new()
                .name(format!("dragflow-{i}"))
                .spawn(move || worker(&rx, &store, observer.as_ref(), &committer))
                .map_err(|e| format!("starting worker thread {i}: {e}"))?;
        }
        Ok(LocalExecutor {
            queue: std::sync::Mutex::new(Some(tx)),
            committer,
            inline: None,
        })
    }

    /// Waits until every result is durably in the cache; returns what could not be
    /// stored. Call it once, after [`execute`].
    pub fn finish(&self) -> Vec<String> {
        // Workers stop once the queue is closed and empty.
        if let Ok(mut q) = self.queue.lock() {
            q.take();
        }
        self.committer.finish()
    }
}

/// A worker: takes jobs off the queue until it is closed.
fn worker(
    rx: &std::sync::Mutex<mpsc::Receiver<Queued>>,
    store: &Store,
    observer: &dyn Observer,
    committer: &Committer,
) {
    loop {
        let next = match rx.lock() {
            Ok(guard) => guard.recv(),
            Err(_) => return,
        };
        let Ok((job, done)) = next else { return };
        let _ = done.send(run_caught(store, job, observer, committer));
    }
}

/// [`run_job`], with a panicking node reported as its failure: it must not take the run
/// down with it.
fn run_caught(
    store: &Store,
    job: Job,
    observer: &dyn Observer,
    committer: &Committer,
) -> JobResult {
    let index = job.index;
    let id = job.id.clone();
    let kind = job.kind.spec().name.clone();
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        run_job(store, job, observer, committer)
    }))
    .unwrap_or_else(|_| {
        failed(
            index,
            &id,
            &kind,
            None,
            None,
            NodeError::new("the node panicked (a bug in dragflow)"),
        )
    })
}

impl Executor for LocalExecutor {
    fn submit(&self, job: Job, done: mpsc::Sender<JobResult>) {
        if let Some((store, observer)) = &self.inline {
            let _ = done.send(run_caught(store, job, observer.as_ref(), &self.committer));
            return;
        }
        if let Ok(q) = self.queue.lock()
            && let Some(tx) = q.as_ref()
        {
            let _ = tx.send((job, done));
        }
    }

    fn runs_inline(&self) -> bool {
        self.inline.is_some()
    }
}
