//! The coordinator: walks the instance graph on an [`Executor`], submitting each instance
//! once its inputs are known, skipping the dependents of a failure. The same walk serves
//! a real run and the dry run ([`super::plan`]): an instance that finished without
//! outputs (one a dry run says would run) leaves its dependents waiting on it, and they
//! are recorded as such.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;
use std::sync::mpsc;

use super::executor::{Executor, Observer};
use super::job::{Job, JobResult};
use crate::artifact::{Artifact, InputItem};
use crate::graph::Graph;
use crate::record::{LatestIndex, NodeRecord, Status};
use crate::spec::NodeError;

/// Options of a run.
#[derive(Clone, Debug, Default)]
pub struct RunOptions {
    /// Instances to recompute even if cached.
    pub force: BTreeSet<usize>,
    /// Keep running independent instances after a failure.
    pub keep_going: bool,
}

/// Outcome of a whole run.
pub struct RunOutcome {
    /// One record per instance, in graph order.
    pub records: Vec<NodeRecord>,
    /// Failures, by instance index.
    pub errors: BTreeMap<usize, NodeError>,
    /// Output artifacts of the instances that finished.
    pub outputs: Vec<Option<BTreeMap<String, Artifact>>>,
}

/// Runs the graph on `executor`. Independent instances run in parallel; a failure skips
/// its dependents and, unless `keep_going`, stops new work (running jobs finish and stay
/// cached).
pub fn execute(
    graph: &Graph,
    base_dir: &Path,
    latest: &LatestIndex,
    opts: &RunOptions,
    executor: &dyn Executor,
    observer: &dyn Observer,
) -> RunOutcome {
    let mut walk = Walk::new(graph, observer, executor.computes_nothing());
    let (tx, rx) = mpsc::channel();
    let mut running = 0usize;
    let mut stop = false;
    loop {
        while let Some(i) = (!stop).then(|| walk.ready.pop_first()).flatten() {
            let Some(inputs) = walk.inputs_of(i) else {
                if walk.record_waiting(i) && !opts.keep_going {
                    stop = true;
                }
                continue;
            };
            let inst = &graph.instances[i];
            executor.submit(
                Job {
                    index: i,
                    id: inst.id.clone(),
                    kind: inst.kind.clone(),
                    params: inst.params.clone(),
                    inputs,
                    output_types: inst.output_types.clone(),
                    force: opts.force.contains(&i),
                    base_dir: base_dir.to_path_buf(),
                    previous: latest.get(&inst.id).cloned(),
                },
                tx.clone(),
            );
            running += 1;
            if executor.runs_inline() {
                break;
            }
        }
        executor.flush();
        if running == 0 {
            break;
        }
        let Ok(first) = rx.recv() else { break };
        // Take every result that is already there before submitting again, so that what
        // they make ready goes out as one wave (one Slurm job array, not one per result).
        let mut arrived = vec![first];
        arrived.extend(rx.try_iter());
        for result in arrived {
            running -= 1;
            if walk.accept(result) && !opts.keep_going {
                stop = true;
            }
        }
    }
    walk.finish()
}

/// The state of one walk over the graph.
struct Walk<'a> {
    graph: &'a Graph,
    observer: &'a dyn Observer,
    /// Per instance: how many distinct upstream instances have not finished.
    pending: Vec<usize>,
    /// Instances whose upstreams have all finished, not yet submitted.
    ready: BTreeSet<usize>,
    records: Vec<Option<NodeRecord>>,
    outputs: Vec<Option<BTreeMap<String, Artifact>>>,
    errors: BTreeMap<usize, NodeError>,
    /// A dry run: nothing is computed, outputs are known only where cached or scanned.
    dry: bool,
}

impl<'a> Walk<'a> {
    fn new(graph: &'a Graph, observer: &'a dyn Observer, dry: bool) -> Walk<'a> {
        let n = graph.instances.len();
        let pending: Vec<usize> = graph
            .instances
            .iter()
            .map(|inst| {
                inst.inputs
                    .iter()
                    .flat_map(|i| i.sources.iter().map(|s| s.instance))
                    .collect::<BTreeSet<_>>()
                    .len()
            })
            .collect();
        Walk {
            graph,
            observer,
            ready: (0..n).filter(|&i| pending[i] == 0).collect(),
            pending,
            records: vec![None; n],
            outputs: vec![None; n],
            errors: BTreeMap::new(),
            dry,
        }
    }

    /// The inputs of instance `i`, or `None` where an upstream finished without the
    /// output it needs (in a dry run: one that would run).
    fn inputs_of(&self, i: usize) -> Option<BTreeMap<String, Vec<InputItem>>> {
        let inst = &self.graph.instances[i];
        let mut inputs = BTreeMap::new();
        for input in &inst.inputs {
            let mut items = Vec::with_capacity(input.sources.len());
            for s in &input.sources {
                let artifact = self.outputs[s.instance].as_ref()?.get(&s.port)?.clone();
                let item = if input.gather {
                    self.graph.instances[s.instance]
                        .item
                        .as_ref()
                        .map(|(_, it)| it.key.clone())
                } else {
                    None
                };
                items.push(InputItem { item, artifact });
            }
            inputs.insert(input.port.clone(), items);
        }
        Some(inputs)
    }

    /// Records instance `i`, whose upstream finished without the output it needs. In a
    /// dry run the upstream would run: `i` waits on it, and so do its dependents. In a
    /// real run the upstream's result lacks a port its kind declares (a cache entry of
    /// another version of the kind, say): `i` fails, naming it. Whether it is a failure.
    fn record_waiting(&mut self, i: usize) -> bool {
        let upstream = self.graph.instances[i]
            .inputs
            .iter()
            .flat_map(|inp| inp.sources.iter())
            .find(|s| {
                self.outputs[s.instance]
                    .as_ref()
                    .is_none_or(|o| !o.contains_key(&s.port))
            })
            .map(|s| self.graph.instances[s.instance].id.clone())
            .unwrap_or_default();
        if !self.dry {
            let e = NodeError::new(format!(
                "upstream {upstream} finished without the output this node reads; rerun it with --force {upstream}"
            ));
            let mut rec = blank_record(self.graph, i, Status::Failed);
            rec.reason = e.message.clone();
            return self.accept(JobResult {
                index: i,
                record: rec,
                outputs: BTreeMap::new(),
                error: Some(e),
            });
        }
        let mut rec = blank_record(self.graph, i, Status::WouldRun);
        rec.reason = format!("upstream {upstream} will run");
        self.observer.finished(&rec, None);
        self.records[i] = Some(rec);
        self.release_dependents(i);
        false
    }

    /// Takes a result in; whether it is a failure.
    fn accept(&mut self, result: JobResult) -> bool {
        let i = result.index;
        self.observer
            .finished(&result.record, result.error.as_ref());
        if let Some(e) = result.error {
            self.errors.insert(i, e);
            self.records[i] = Some(result.record);
            self.skip_dependents(i);
            return true;
        }
        // A dry run's "would run" has no outputs: its dependents wait on it.
        self.outputs[i] = Some(result.outputs);
        self.records[i] = Some(result.record);
        self.release_dependents(i);
        false
    }

    /// One fewer upstream for each dependent of `i`; those with none left are ready.
    fn release_dependents(&mut self, i: usize) {
        for &d in &self.graph.dependents[i] {
            self.pending[d] -= 1;
            if self.pending[d] == 0 && self.records[d].is_none() {
                self.ready.insert(d);
            }
        }
    }

    /// Records every instance downstream of the failed `failed_idx` as skipped.
    fn skip_dependents(&mut self, failed_idx: usize) {
        let mut stack = self.graph.dependents[failed_idx].clone();
        let culprit = self.graph.instances[failed_idx].id.clone();
        while let Some(d) = stack.pop() {
            if self.records[d].is_some() {
                continue;
            }
            let mut rec = blank_record(self.graph, d, Status::Skipped);
            rec.reason = format!("upstream {culprit} failed");
            self.observer.finished(&rec, None);
            self.records[d] = Some(rec);
            stack.extend(self.graph.dependents[d].iter().copied());
        }
    }

    /// The outcome, with a record for every instance the run never reached.
    fn finish(self) -> RunOutcome {
        let (graph, observer) = (self.graph, self.observer);
        let records = self
            .records
            .into_iter()
            .enumerate()
            .map(|(i, r)| {
                r.unwrap_or_else(|| {
                    let mut rec = blank_record(graph, i, Status::Skipped);
                    rec.reason = "not started: the run stopped after a failure (use --keep-going to continue)".into();
                    observer.finished(&rec, None);
                    rec
                })
            })
            .collect();
        RunOutcome {
            records,
            errors: self.errors,
            outputs: self.outputs,
        }
    }
}

/// The record of instance `i` with `status`, nothing computed and no reason yet.
pub(super) fn blank_record(graph: &Graph, i: usize, status: Status) -> NodeRecord {
    NodeRecord {
        id: graph.instances[i].id.clone(),
        kind: graph.instances[i].kind.spec().name.clone(),
        status,
        key: None,
        seconds: 0.0,
        reason: String::new(),
        fields: None,
        outputs: BTreeMap::new(),
    }
}
