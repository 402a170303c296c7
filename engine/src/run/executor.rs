//! Where jobs run ([`Executor`]) and who watches a run ([`Observer`]).

use std::sync::mpsc;

use super::job::{Job, JobResult};
use crate::record::NodeRecord;
use crate::spec::NodeError;

/// Receives events while a pipeline runs (progress bars, logs).
pub trait Observer: Send + Sync {
    /// An instance started computing (not called for cache hits).
    fn started(&self, _id: &str) {}
    /// An instance finished, whatever the outcome.
    fn finished(&self, _record: &NodeRecord, _error: Option<&NodeError>) {}
    /// Progress inside a running instance.
    fn progress(&self, _id: &str, _done: u64, _total: u64, _what: &str) {}
}

/// An observer that ignores everything.
pub struct Silent;
impl Observer for Silent {}

/// Where jobs run.
pub trait Executor {
    /// Starts `job`; its result must be sent on `done` exactly once.
    fn submit(&self, job: Job, done: mpsc::Sender<JobResult>);

    /// Called after each wave of submissions, before the coordinator waits for results:
    /// an executor that batches (one Slurm job array per wave) sends the batch now.
    fn flush(&self) {}

    /// Whether `submit` runs the job to its end before it returns: the coordinator then
    /// looks at each result before it submits the next job (so that a failure stops the
    /// run where a worker thread would have).
    fn runs_inline(&self) -> bool {
        false
    }

    /// Whether this executor computes nothing (a plan): an instance whose upstream comes
    /// back without outputs is then waiting on it ("would run"), not a failure.
    fn computes_nothing(&self) -> bool {
        false
    }
}
