//! The Slurm executor: dragflow stays the controller (it walks the graph, keys instances
//! and settles sources and cache hits itself); each instance that must be computed
//! becomes one task of a Slurm job array, and each wave of ready instances is one
//! `sbatch --array` per set of resources. A task runs `dragflow exec-node TICKET` on a
//! compute node against the same cache on the shared file system, which writes the
//! result into the cache and an outcome file beside the ticket. A poller thread reads
//! the outcome files of a wave with one directory listing and asks Slurm about the rest
//! with one `squeue` call per poll; a task that Slurm ended abnormally is submitted again
//! (`retries`), and one that ends without an outcome fails with Slurm's state, reason
//! and the tail of its log.

mod commands;

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::Sender;
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use dragflow_cache::{Scratch, Store};

pub use commands::{Phase, Scheduler, SlurmCommands, TaskId, TaskState, parse_states};

use crate::commit::Committer;
use crate::executor_config::{ExecutorConfig, Resources};
use crate::run::{Executor, Job, JobResult, Observer, failed, settle};
use crate::seal::{KEY_ENV, Purpose, RunKey};
use crate::spec::NodeError;
use crate::ticket::{
    Outcome, Ticket, create_sealed_bytes, outcome_path, read_sealed, read_worker_error,
    worker_error_path,
};

/// Counts of what the executor asked of Slurm.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SlurmStats {
    /// `sbatch` calls (job arrays submitted).
    pub sbatch_calls: usize,
    /// Array tasks submitted, retries included.
    pub tasks: usize,
    /// Tasks submitted again after Slurm ended them abnormally.
    pub retried: usize,
    /// Status polls (`squeue` calls).
    pub polls: usize,
    /// Jobs settled without Slurm (sources, cache hits).
    pub settled_here: usize,
}

/// A job waiting to be submitted.
struct Waiting {
    index: usize,
    id: String,
    kind: String,
    resources: Resources,
    ticket: Vec<u8>,
    attempts: u32,
    done: Sender<JobResult>,
}

/// A submitted array task.
struct Task {
    waiting: Waiting,
    ticket_path: PathBuf,
    log: PathBuf,
    /// Polls in a row in which Slurm did not know the task, and since when.
    unknown: u32,
    unknown_since: Option<Instant>,
    /// When Slurm first said it completed while there was no outcome file yet.
    completed_at: Option<Instant>,
    /// Whether the observer was told it runs.
    started: bool,
}

#[derive(Default)]
struct State {
    buffer: Vec<Waiting>,
    tasks: BTreeMap<TaskId, Task>,
    waves: usize,
    stats: SlurmStats,
    closing: bool,
    cancelled: bool,
    /// Since when every status query failed (reset by one that works).
    status_failing_since: Option<Instant>,
}

struct Shared {
    store: Store,
    config: ExecutorConfig,
    worker: Vec<String>,
    scheduler: Box<dyn Scheduler>,
    dir: PathBuf,
    /// This run's key: seals the tickets, checks the outcomes (see [`crate::seal`]).
    key: RunKey,
    state: Mutex<State>,
    wake: Condvar,
    interrupt: Arc<AtomicBool>,
    observer: Arc<dyn Observer>,
}

/// Runs instances as Slurm array tasks; see the module documentation.
pub struct SlurmExecutor {
    shared: Arc<Shared>,
    committer: Committer,
    poller: Mutex<Option<JoinHandle<()>>>,
    _dir: Scratch,
}

/// Polls in a row a task may be unknown to `squeue` before `sacct` is asked.
const UNKNOWN_BEFORE_ACCOUNTING: u32 = 2;
/// How long a task may be unknown to Slurm (and how many polls, at least) before it
/// counts as lost.
const UNKNOWN_BEFORE_LOST: u32 = 5;
const LOST_AFTER: Duration = Duration::from_secs(60);
/// How long a completed task may take to show its outcome file: NFS clients cache
/// attributes and directory listings (30 s by default, `acdirmax` up to 60 s).
const COMPLETED_GRACE: Duration = Duration::from_secs(90);

impl SlurmExecutor {
    /// An executor that submits through `scheduler`. `worker` is the command line that
    /// runs one ticket, without the ticket (e.g. `dragflow --cache DIR exec-node`);
    /// `interrupt` is set by a signal handler to cancel every job; `observer` hears when
    /// a task starts running.
    pub fn new(
        store: Store,
        config: ExecutorConfig,
        worker: Vec<String>,
        scheduler: Box<dyn Scheduler>,
        interrupt: Arc<AtomicBool>,
        observer: Arc<dyn Observer>,
    ) -> Result<SlurmExecutor, String> {
        if worker.is_empty() {
            return Err("no worker command".into());
        }
        // Under the cache: the cache is on the shared file system, so the compute
        // nodes see the tickets, and a rename there is atomic.
        let dir = store.scratch("slurm").map_err(|e| e.to_string())?;
        let shared = Arc::new(Shared {
            store: store.clone(),
            config,
            worker,
            scheduler,
            dir: dir.path().to_path_buf(),
            key: RunKey::generate()?,
            state: Mutex::new(State::default()),
            wake: Condvar::new(),
            interrupt,
            observer,
        });
        let poller_shared = shared.clone();
        let poller = std::thread::Builder::new()
            .name("dragflow-slurm".into())
            .spawn(move || poll_loop(&poller_shared))
            .map_err(|e| format!("starting the Slurm poller: {e}"))?;
        Ok(SlurmExecutor {
            shared,
            committer: Committer::start(store),
            poller: Mutex::new(Some(poller)),
            _dir: dir,
        })
    }

    /// How the cache locks (leases on a network file system).
    pub fn locking(&self) -> dragflow_cache::Locking {
        self.shared.store.locking()
    }

    /// What was asked of Slurm so far.
    pub fn stats(&self) -> SlurmStats {
        self.shared.lock().stats
    }

    /// Waits for the poller and the local commits; returns what could not be stored.
    /// Jobs still known to Slurm (after an error) are cancelled.
    pub fn finish(&self) -> Vec<String> {
        {
            let mut st = self.shared.lock();
            st.closing = true;
            self.shared.wake.notify_all();
        }
        if let Some(h) = self.poller.lock().ok().and_then(|mut p| p.take()) {
            let _ = h.join();
        }
        self.committer.finish()
    }
}

impl Drop for SlurmExecutor {
    fn drop(&mut self) {
        let jobs: Vec<u64> = {
            let st = self.shared.lock();
            st.tasks
                .keys()
                .map(|(j, _)| *j)
                .collect::<BTreeSet<_>>()
                .into_iter()
                .collect()
        };
        self.shared.scheduler.cancel(&jobs);
    }
}

impl Executor for SlurmExecutor {
    fn submit(&self, job: Job, done: Sender<JobResult>) {
        let job = match settle(&self.shared.store, job, &self.committer) {
            Ok(result) => {
                self.shared.lock().stats.settled_here += 1;
                let _ = done.send(result);
                return;
            }
            Err(job) => job,
        };
        let kind = job.kind.spec().name.clone();
        let fail = |e: String| failed(job.index, &job.id, &kind, None, None, NodeError::new(e));
        let ticket = match serde_json::to_vec(&Ticket::of(&job)) {
            Ok(t) => t,
            Err(e) => {
                // E.g. an input file outside the cache whose path is not UTF-8.
                let _ = done.send(fail(format!(
                    "cannot be sent to Slurm: {e} (paths of input files must be UTF-8)"
                )));
                return;
            }
        };
        let waiting = Waiting {
            index: job.index,
            id: job.id.clone(),
            resources: self.shared.config.resources_of(&kind),
            kind,
            ticket,
            attempts: 0,
            done,
        };
        // Checked and queued under one hold: an interrupt cannot slip in between.
        let mut st = self.shared.lock();
        if st.cancelled || self.shared.interrupt.load(Ordering::SeqCst) {
            drop(st);
            let _ = waiting.done.send(failure(
                &waiting,
                "interrupted before it was submitted".into(),
                None,
            ));
            return;
        }
        st.buffer.push(waiting);
    }

    fn flush(&self) {
        let mut st = self.shared.lock();
        let batch = std::mem::take(&mut st.buffer);
        if st.cancelled || self.shared.interrupt.load(Ordering::SeqCst) {
            for w in batch {
                let r = failure(&w, "interrupted before it was submitted".into(), None);
                let _ = w.done.send(r);
            }
        } else {
            self.shared.submit_waves(&mut st, batch);
        }
        self.shared.wake.notify_all();
    }
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, State> {
        // A poisoned lock only means a thread panicked while holding it; the state is
        // plain bookkeeping and still consistent enough to cancel and report.
        self.state.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Submits `batch` as one job array per set of resources (split at `max_array`).
    fn submit_waves(&self, st: &mut State, batch: Vec<Waiting>) {
        let mut groups: BTreeMap<Resources, Vec<Waiting>> = BTreeMap::new();
        for w in batch {
            groups.entry(w.resources.clone()).or_default().push(w);
        }
        for (resources, group) in groups {
            let mut group = group.into_iter().peekable();
            while group.peek().is_some() {
                let chunk: Vec<Waiting> = group.by_ref().take(self.config.max_array).collect();
                self.submit_array(st, &resources, chunk);
            }
        }
    }

    fn submit_array(&self, st: &mut State, resources: &Resources, chunk: Vec<Waiting>) {
        let wave = self.dir.join(format!("w{:05}", st.waves));
        st.waves += 1;
        // A wave's directory and files are the user's alone (0700, 0600), whatever the
        // umask of a group cache; the seals make a forgery fail even where modes are not
        // honoured. `sbatch` copies the script when it submits, so it cannot be swapped
        // afterwards. Not synced (a sync per ticket is a round trip each on NFS, under
        // the state lock): the compute node opens a ticket after we closed it, which is
        // all NFS's close-to-open consistency needs.
        let written = dragflow_cache::create_private_dir(&wave)
            .map_err(|e| format!("creating {}: {e}", wave.display()))
            .and_then(|()| {
                for (t, w) in chunk.iter().enumerate() {
                    let p = wave.join(format!("{t}.json"));
                    create_sealed_bytes(&p, &self.key, Purpose::Ticket, &w.ticket)?;
                }
                let script = wave.join("job.sh");
                dragflow_cache::create_private_file(&script, self.script(&wave).as_bytes())
                    .map_err(|e| format!("writing {}: {e}", script.display()))?;
                Ok(script)
            });
        let kinds: BTreeSet<&str> = chunk.iter().map(|w| w.kind.as_str()).collect();
        let name = if kinds.len() == 1 {
            format!("dragflow-{}", kinds.iter().next().copied().unwrap_or("job"))
        } else {
            "dragflow".to_string()
        };
        let mut args = vec![
            format!("--array=0-{}", chunk.len() - 1),
            format!("--job-name={name}"),
            format!("--output={}", wave.join("%a.log").display()),
        ];
        args.extend(resources.sbatch_args());
        args.extend(exporting_key(
            &self.config.sbatch_args,
            std::env::var("SBATCH_EXPORT").ok().as_deref(),
        ));
        // The key travels in sbatch's environment, which Slurm hands to the job; never
        // on its command line (others may list it) or in a file.
        let env = [(KEY_ENV.to_string(), self.key.to_hex())];
        let submitted = written.and_then(|script| self.scheduler.sbatch(&script, &args, &env));
        st.stats.sbatch_calls += 1;
        match submitted {
            Ok(job) => {
                st.stats.tasks += chunk.len();
                for (t, w) in chunk.into_iter().enumerate() {
                    if w.attempts > 0 {
                        st.stats.retried += 1;
                    }
                    let ticket_path = wave.join(format!("{t}.json"));
                    let log = wave.join(format!("{t}.log"));
                    tracing::debug!(instance = %w.id, job, task = t, "submitted");
                    st.tasks.insert(
                        (job, t as u32),
                        Task {
                            waiting: w,
                            ticket_path,
                            log,
                            unknown: 0,
                            unknown_since: None,
                            completed_at: None,
                            started: false,
                        },
                    );
                }
            }
            Err(e) => {
                for w in chunk {
                    let r = failed(
                        w.index,
                        &w.id,
                        &w.kind,
                        None,
                        None,
                        NodeError::new(format!("submitting to Slurm: {e}")),
                    );
                    let _ = w.done.send(r);
                }
            }
        }
    }

    /// The batch script of a wave: task N runs ticket N.
    fn script(&self, wave: &Path) -> String {
        let mut cmd: Vec<String> = self.worker.iter().map(|a| shell_quote(a)).collect();
        cmd.push(format!(
            "{}/\"$SLURM_ARRAY_TASK_ID\".json",
            shell_quote(&wave.display().to_string())
        ));
        format!("#!/bin/sh\nexec {}\n", cmd.join(" "))
    }
}

/// The user's `sbatch_args`, with [`KEY_ENV`] added to an `--export` list that would
/// keep it from the job (`--export=NONE` or a list of names without `ALL`). Without
/// `--export`, Slurm hands the job all of sbatch's environment, unless the site sets
/// `SBATCH_EXPORT` (`env_export`): then an `--export` of that list with the key is added
/// (the command line wins over the variable).
fn exporting_key(args: &[String], env_export: Option<&str>) -> Vec<String> {
    let mut out: Vec<String> = Vec::with_capacity(args.len() + 1);
    let given = args
        .iter()
        .any(|a| a == "--export" || a.starts_with("--export="));
    if let Some(list) = env_export.filter(|_| !given) {
        out.push(format!("--export={}", with_key(list)));
    }
    let mut value_next = false;
    for a in args {
        let (prefix, list) = if value_next {
            ("", Some(a.as_str()))
        } else if let Some(v) = a.strip_prefix("--export=") {
            ("--export=", Some(v))
        } else {
            ("", None)
        };
        value_next = a == "--export";
        match list {
            Some(list) => out.push(format!("{prefix}{}", with_key(list))),
            None => out.push(a.clone()),
        }
    }
    out
}

/// An `--export` list that lets [`KEY_ENV`] through.
fn with_key(list: &str) -> String {
    let names: Vec<&str> = list.split(',').collect();
    if names.iter().any(|n| *n == "ALL" || *n == KEY_ENV) {
        list.to_string()
    } else if list == "NONE" || list.is_empty() {
        KEY_ENV.to_string()
    } else {
        format!("{list},{KEY_ENV}")
    }
}

/// `'text'` for sh, with single quotes inside escaped.
fn shell_quote(s: &str) -> String {
    format!("'{}'", s.replace('\'', "'\\''"))
}

/// The last part of a task's log, for the failure's details.
fn log_tail(path: &Path) -> String {
    const TAIL: usize = 2000;
    match std::fs::read(path) {
        Ok(b) => {
            let start = b.len().saturating_sub(TAIL);
            String::from_utf8_lossy(&b[start..]).trim().to_string()
        }
        Err(_) => format!("(no log at {})", path.display()),
    }
}

/// What one poll found for a task.
enum Found {
    Outcome(Box<Result<JobResult, String>>),
    /// The worker could not run the ticket at all (it says why in the error file); not
    /// worth another try.
    WorkerError(String),
    Retry(String),
    Fail(String),
    Wait,
}

fn poll_loop(shared: &Shared) {
    let poll = Duration::from_secs_f64(shared.config.poll_seconds);
    let mut last_poll = Instant::now();
    loop {
        let mut st = shared.lock();
        if shared.interrupt.load(Ordering::SeqCst) && !st.cancelled {
            cancel_all(shared, &mut st);
        }
        if st.tasks.is_empty() {
            if st.closing {
                return;
            }
            // Nothing out there: sleep until a wave is submitted (or an interrupt).
            let (guard, _) = shared
                .wake
                .wait_timeout(st, Duration::from_millis(100))
                .unwrap_or_else(|p| p.into_inner());
            drop(guard);
            last_poll = Instant::now();
            continue;
        }
        let since = last_poll.elapsed();
        if since < poll {
            let wait = (poll - since).min(Duration::from_millis(100));
            let (guard, _) = shared
                .wake
                .wait_timeout(st, wait)
                .unwrap_or_else(|p| p.into_inner());
            drop(guard);
            continue;
        }
        last_poll = Instant::now();
        st.stats.polls += 1;
        let snapshot: Snapshot = st
            .tasks
            .iter()
            .map(|(id, t)| (*id, (t.ticket_path.clone(), t.unknown)))
            .collect();
        drop(st);
        let found = poll_once(shared, &snapshot);
        let mut st = shared.lock();
        let mut retry = Vec::new();
        for (id, f) in found {
            let Some(task) = st.tasks.get_mut(&id) else {
                continue;
            };
            let result = match f {
                Found::Wait => continue,
                Found::Outcome(r) => match *r {
                    Ok(r) if r.index == task.waiting.index && r.record.id == task.waiting.id => r,
                    Ok(r) => failure(
                        &task.waiting,
                        format!(
                            "its outcome file is the outcome of another instance ({})",
                            r.record.id
                        ),
                        None,
                    ),
                    Err(e) => failure(&task.waiting, e, None),
                },
                Found::WorkerError(e) => failure(&task.waiting, e, Some(log_tail(&task.log))),
                Found::Retry(why) if task.waiting.attempts < shared.config.retries => {
                    tracing::warn!(
                        "{}: {why}; submitting it again (try {} of {})",
                        task.waiting.id,
                        task.waiting.attempts + 2,
                        shared.config.retries + 1
                    );
                    if let Some(mut t) = st.tasks.remove(&id) {
                        t.waiting.attempts += 1;
                        retry.push(t.waiting);
                    }
                    continue;
                }
                Found::Retry(why) | Found::Fail(why) => {
                    let tries = task.waiting.attempts + 1;
                    let why = if tries > 1 {
                        format!("{why} (after {tries} tries)")
                    } else {
                        why
                    };
                    failure(&task.waiting, why, Some(log_tail(&task.log)))
                }
            };
            if let Some(t) = st.tasks.remove(&id) {
                let _ = t.waiting.done.send(result);
            }
        }
        if !retry.is_empty() && !st.cancelled {
            shared.submit_waves(&mut st, retry);
        }
    }
}

fn failure(w: &Waiting, message: String, details: Option<String>) -> JobResult {
    let mut e = NodeError::new(message);
    e.details = details;
    failed(w.index, &w.id, &w.kind, None, None, e)
}

/// Cancels every job and fails everything outstanding.
fn cancel_all(shared: &Shared, st: &mut State) {
    st.cancelled = true;
    let jobs: Vec<u64> = st
        .tasks
        .keys()
        .map(|(j, _)| *j)
        .collect::<BTreeSet<_>>()
        .into_iter()
        .collect();
    shared.scheduler.cancel(&jobs);
    for (_, t) in std::mem::take(&mut st.tasks) {
        let r = failure(
            &t.waiting,
            "interrupted: its Slurm job was cancelled (scancel)".into(),
            None,
        );
        let _ = t.waiting.done.send(r);
    }
    for w in std::mem::take(&mut st.buffer) {
        let r = failure(&w, "interrupted before it was submitted".into(), None);
        let _ = w.done.send(r);
    }
}

/// One poll, without the state lock: outcome files first (one listing per wave), then
/// Slurm for the rest.
/// What the worker left beside `ticket`, if anything: its outcome, or why it could not
/// run the ticket. `exists` says whether a file is there.
fn read_back(ticket: &Path, key: &RunKey, exists: impl Fn(&Path) -> bool) -> Option<Found> {
    let out = outcome_path(ticket);
    if exists(&out) {
        let r = read_sealed::<Outcome>(&out, key, Purpose::Outcome).and_then(Outcome::into_result);
        return Some(Found::Outcome(Box::new(r)));
    }
    let err = worker_error_path(ticket);
    // An error file whose seal fails is itself the failure: someone else wrote it.
    exists(&err).then(|| Found::WorkerError(read_worker_error(ticket, key).unwrap_or_else(|e| e)))
}

/// The outstanding tasks at the start of a poll: ticket and polls unknown to Slurm.
type Snapshot = BTreeMap<TaskId, (PathBuf, u32)>;

fn poll_once(shared: &Shared, tasks: &Snapshot) -> Vec<(TaskId, Found)> {
    // Reading the directory of each wave (not stat-ing each file) also revalidates an
    // NFS client's cached view of it.
    let waves: BTreeSet<&Path> = tasks.values().filter_map(|(t, _)| t.parent()).collect();
    let mut present: BTreeSet<PathBuf> = BTreeSet::new();
    for w in waves {
        if let Ok(rd) = std::fs::read_dir(w) {
            present.extend(rd.flatten().map(|e| e.path()));
        }
    }
    let mut found = Vec::new();
    let mut rest = Vec::new();
    for (id, (ticket, _)) in tasks {
        match read_back(ticket, &shared.key, |p| present.contains(p)) {
            Some(f) => found.push((*id, f)),
            None => rest.push(*id),
        }
    }
    if rest.is_empty() {
        return found;
    }
    let jobs: Vec<u64> = rest
        .iter()
        .map(|(j, _)| *j)
        .collect::<BTreeSet<_>>()
        .into_iter()
        .collect();
    let mut states = match shared.scheduler.states(&jobs) {
        Ok(s) => {
            shared.lock().status_failing_since = None;
            s
        }
        Err(e) => {
            // Slurm's controller may be busy or restarting: try again next poll, up to a
            // point.
            tracing::warn!("asking Slurm for job states: {e}");
            let since = *shared
                .lock()
                .status_failing_since
                .get_or_insert_with(Instant::now);
            if since.elapsed().as_secs_f64() >= shared.config.give_up_seconds {
                let why = format!(
                    "Slurm has not answered for {} s ({e}); its job may still run",
                    since.elapsed().as_secs()
                );
                found.extend(rest.iter().map(|id| (*id, Found::Fail(why.clone()))));
            }
            return found;
        }
    };
    let long_unknown: Vec<u64> = rest
        .iter()
        .filter(|id| !states.contains_key(id) && tasks[id].1 + 1 >= UNKNOWN_BEFORE_ACCOUNTING)
        .map(|(j, _)| *j)
        .collect::<BTreeSet<_>>()
        .into_iter()
        .collect();
    if !long_unknown.is_empty() {
        for (id, s) in shared.scheduler.accounting(&long_unknown) {
            states.entry(id).or_insert(s);
        }
    }
    // The outcome (or the worker's error) is written before the task exits: a task that
    // ended since the listing above may have one now.
    let recheck = |id: &TaskId| read_back(&tasks[id].0, &shared.key, |p| p.exists());
    let mut st = shared.lock();
    for id in rest {
        let label = format!("Slurm job {}_{}", id.0, id.1);
        let Some(task) = st.tasks.get_mut(&id) else {
            continue;
        };
        let f = match states.get(&id) {
            None => {
                task.unknown += 1;
                let since = *task.unknown_since.get_or_insert_with(Instant::now);
                if task.unknown >= UNKNOWN_BEFORE_LOST && since.elapsed() >= LOST_AFTER {
                    recheck(&id).unwrap_or_else(|| {
                        Found::Retry(format!("{label} is no longer known to Slurm"))
                    })
                } else {
                    Found::Wait
                }
            }
            Some(s) => {
                task.unknown = 0;
                task.unknown_since = None;
                if !task.started && s.state == "RUNNING" {
                    task.started = true;
                    shared.observer.started(&task.waiting.id);
                }
                let said = if s.reason.is_empty() || s.reason == "None" {
                    s.state.clone()
                } else {
                    format!("{} ({})", s.state, s.reason)
                };
                match s.phase() {
                    Phase::Active => Found::Wait,
                    Phase::Completed => recheck(&id).unwrap_or_else(|| {
                        let at = *task.completed_at.get_or_insert_with(Instant::now);
                        if at.elapsed() >= COMPLETED_GRACE {
                            Found::Fail(format!("{label} completed but wrote no outcome"))
                        } else {
                            Found::Wait
                        }
                    }),
                    Phase::Retryable => recheck(&id)
                        .unwrap_or_else(|| Found::Retry(format!("{label} ended {said}"))),
                    Phase::Final => {
                        recheck(&id).unwrap_or_else(|| Found::Fail(format!("{label} ended {said}")))
                    }
                }
            }
        };
        found.push((id, f));
    }
    found
}

#[cfg(test)]
mod tests;
