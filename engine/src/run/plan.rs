//! The dry run: what would run and why, without computing anything. It is the
//! coordinator's own walk ([`execute`]) over [`DryRun`], an executor that settles what
//! can be settled (sources are scanned, through the stat cache, so changed input files are
//! noticed; cache hits are looked up) and reports the rest as "would run", so that a plan
//! and a run cannot disagree on keys, order or what counts as cached.

use std::collections::BTreeSet;
use std::path::Path;
use std::sync::mpsc;

use dragflow_cache::Store;

use super::coordinator::{RunOptions, execute};
use super::executor::{Executor, Silent};
use super::job::{Job, JobResult, cache_hit, failed, reason_for};
use crate::context::ScanContext;
use crate::graph::Graph;
use crate::record::{LatestIndex, NodeRecord, Status};

/// Dry run of `graph`: one record per instance, in graph order. `force` names the
/// instances a run would recompute even if cached.
pub fn plan(
    graph: &Graph,
    store: &Store,
    base_dir: &Path,
    latest: &LatestIndex,
    force: &BTreeSet<usize>,
) -> Vec<NodeRecord> {
    let opts = RunOptions {
        force: force.clone(),
        // A plan reports every instance, also those beside a failing source.
        keep_going: true,
    };
    execute(graph, base_dir, latest, &opts, &DryRun { store }, &Silent).records
}

/// An executor that computes nothing: each job comes back cached (with its outputs, so
/// that its dependents can be keyed), failed (a source that cannot be scanned), or "would
/// run" without outputs.
struct DryRun<'a> {
    store: &'a Store,
}

impl Executor for DryRun<'_> {
    fn submit(&self, job: Job, done: mpsc::Sender<JobResult>) {
        let _ = done.send(dry_run(self.store, job));
    }

    fn runs_inline(&self) -> bool {
        true
    }

    fn computes_nothing(&self) -> bool {
        true
    }
}

/// What a run would do with `job`.
fn dry_run(store: &Store, job: Job) -> JobResult {
    let spec = job.kind.spec();
    let mut result = JobResult {
        index: job.index,
        record: NodeRecord {
            id: job.id.clone(),
            kind: spec.name.clone(),
            status: Status::WouldRun,
            key: None,
            seconds: 0.0,
            reason: String::new(),
            fields: None,
            outputs: Default::default(),
        },
        outputs: Default::default(),
        error: None,
    };
    let rec = &mut result.record;
    if let Some(scanned) = job.kind.scan(&ScanContext {
        params: &job.params,
        base_dir: &job.base_dir,
        store,
    }) {
        let outs = match scanned {
            Ok(outs) => outs,
            Err(e) => return failed(job.index, &job.id, &spec.name, None, None, e),
        };
        let (fields, key, hit) = job.source_hit(store, &outs);
        // Not cached, a run would store the scan ("would run"); its outputs are known
        // either way, so its dependents can be keyed.
        if hit {
            rec.status = Status::Cached;
            rec.reason = "unchanged".into();
        } else {
            rec.reason = reason_for(&fields, job.previous.as_ref(), false);
        }
        rec.key = Some(key);
        rec.outputs = outs.iter().map(|(p, a)| (p.clone(), a.hash)).collect();
        rec.fields = Some(fields);
        result.outputs = outs;
        return result;
    }
    let fields = job.key_fields();
    let key = fields.key();
    rec.key = Some(key);
    if job.force {
        rec.reason = "forced (--force)".into();
    } else {
        match cache_hit(store, &key) {
            Ok(Some(outs)) => {
                rec.status = Status::Cached;
                rec.reason = "cached".into();
                rec.outputs = outs.iter().map(|(p, a)| (p.clone(), a.hash)).collect();
                result.outputs = outs;
            }
            Ok(None) => rec.reason = reason_for(&fields, job.previous.as_ref(), false),
            Err(msg) => rec.reason = msg,
        }
    }
    rec.fields = Some(fields);
    result
}
