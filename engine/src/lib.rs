//! dragflow's engine: pipeline files, the node-kind registry, typed ports, the instance
//! graph, cache keys, planning and scheduling. It knows nothing of computer vision; the
//! node kinds live in `dragflow-nodes`.
//!
//! The flow is: [`pipeline::load`] (parse, overrides, structural checks) →
//! [`graph::build`] (expand fan-outs, wire instances, check types, cycles and values) →
//! [`run::plan`] (dry run) or [`run::execute`] (on an [`run::Executor`]) → a
//! [`record::RunRecord`].

// Diagnostics are large (they carry the source line), but only travel on the error path
// of loading, once per problem; boxing them would buy nothing.
#![allow(clippy::result_large_err)]

pub mod artifact;
pub mod bounded;
pub mod bundle;
pub mod commit;
pub mod confine;
pub mod context;
pub mod diag;
pub mod executor_config;
pub mod graph;
pub mod key;
pub mod lockfile;
pub mod pipeline;
pub mod record;
pub mod run;
pub mod seal;
pub mod slurm;
pub mod spec;
pub mod sweep;
#[cfg(test)]
mod test_kinds;
pub mod ticket;
pub mod types;

pub use artifact::{Artifact, InputItem};
pub use context::{NodeContext, ScanContext};
pub use diag::Diagnostic;
pub use spec::{
    Finer, KindSpec, NodeError, NodeKind, ParamIssue, ParamSpec, ParamType, Params, PortSpec,
    Registry, ScratchLayout, Tolerance,
};
