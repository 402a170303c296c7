//! Running a pipeline: "what to run" (the coordinator walking the instance graph, keys,
//! early cutoff, failure handling) kept apart from "where it runs" (an [`Executor`]; the
//! local one uses worker threads, a Slurm one can take the same [`Job`]s).
//!
//! - [`job`]: one instance's unit of work and the one place its key fields are computed
//!   ([`Job::key_fields`]), with running it here ([`run_job`]) and settling it without
//!   computing ([`settle`]);
//! - [`executor`]: the [`Executor`] trait and the [`Observer`] of a run;
//! - [`local`]: the executor on this machine's threads (Slurm's is `crate::slurm`);
//! - [`coordinator`]: [`execute`], which walks the graph on any executor;
//! - [`plan`](mod@plan): the dry run, the same coordinator over an executor that computes
//!   nothing.

mod coordinator;
mod executor;
mod ingest;
mod job;
mod local;
mod plan;

pub use coordinator::{RunOptions, RunOutcome, execute};
pub use executor::{Executor, Observer, Silent};
pub(crate) use job::failed;
pub use job::{Job, JobResult, run_job, settle};
pub use local::LocalExecutor;
pub use plan::plan;
