//! `--executor`: which executor runs the instances (threads here, or Slurm), from the
//! command line, an `--executor-config` file or the pipeline's `[executor]` table; and
//! `exec-node`, the command a Slurm task runs.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use dragflow_cache::{Locking, Store};
use dragflow_engine::executor_config::{ExecutorConfig, ExecutorKind};
use dragflow_engine::run::{Executor, LocalExecutor, Observer};
use dragflow_engine::slurm::{SlurmCommands, SlurmExecutor};

use super::{CliError, CmdResult, Ctx, Loaded, open_store};

/// Executor options of `run` and `sweep`.
#[derive(clap::Args, Clone, Default)]
pub struct ExecutorArgs {
    /// Where instances run: `local` (threads in this process) or `slurm` (one Slurm array
    /// task each). Default: the `[executor]` table's `kind`, else local.
    #[arg(long, value_enum)]
    pub executor: Option<ExecutorChoice>,
    /// A TOML file whose `[executor]` table replaces the pipeline's.
    #[arg(long, value_name = "FILE")]
    pub executor_config: Option<PathBuf>,
    /// Slurm: how often a job that Slurm ended abnormally (node failure, time limit, out
    /// of memory) is submitted again (default: the table's `retries`, else 1).
    #[arg(long, value_name = "N")]
    pub retries: Option<u32>,
}

/// `--executor`.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum ExecutorChoice {
    /// Threads in this process.
    Local,
    /// Slurm array tasks.
    Slurm,
}

/// The executor of a run.
pub enum Chosen {
    /// Threads here.
    Local(LocalExecutor),
    /// Slurm.
    Slurm(SlurmExecutor),
}

impl Chosen {
    /// As the engine's trait.
    pub fn executor(&self) -> &dyn Executor {
        match self {
            Chosen::Local(e) => e,
            Chosen::Slurm(e) => e,
        }
    }

    /// Waits for everything to be stored; returns what could not be. Prints what was
    /// asked of Slurm unless `quiet`.
    pub fn finish(&self, quiet: bool) -> Vec<String> {
        match self {
            Chosen::Local(e) => e.finish(),
            Chosen::Slurm(e) => {
                let errors = e.finish();
                let s = e.stats();
                if !quiet {
                    eprintln!(
                        "slurm: {} task(s) in {} job array(s) (sbatch calls), {} retried, {} polls; {} settled here; cache locks: {}",
                        s.tasks,
                        s.sbatch_calls,
                        s.retried,
                        s.polls,
                        s.settled_here,
                        match e.locking() {
                            Locking::Flock => "flock",
                            Locking::Lease => "leases",
                        }
                    );
                }
                errors
            }
        }
    }
}

/// Reads the `[executor]` table of a file given with `--executor-config`.
fn config_file(path: &Path) -> Result<ExecutorConfig, CliError> {
    let text = std::fs::read_to_string(path).map_err(|e| {
        CliError::bad_input(format!("error: --executor-config {}: {e}", path.display()))
    })?;
    let table: toml::Table = toml::from_str(&text).map_err(|e| {
        CliError::bad_input(format!("error: --executor-config {}: {e}", path.display()))
    })?;
    let value = match table.get("executor") {
        Some(v) => serde_json::to_value(v),
        None => serde_json::to_value(&table),
    }
    .map_err(|e| CliError::bad_input(format!("error: {}: {e}", path.display())))?;
    let registry = dragflow_nodes::registry();
    ExecutorConfig::from_json(&value, &|k| registry.get(k).is_some())
        .map_err(|e| CliError::bad_input(format!("error: {}: {e}", path.display())))
}

/// Set by SIGINT/SIGTERM while a Slurm run is on: the executor's poller then cancels
/// every job.
static INTERRUPTED: std::sync::OnceLock<Arc<AtomicBool>> = std::sync::OnceLock::new();

extern "C" fn on_signal(_: libc::c_int) {
    // Only an atomic load and store: async-signal-safe.
    if let Some(flag) = INTERRUPTED.get() {
        flag.store(true, Ordering::SeqCst);
    }
}

/// Routes the first Ctrl-C or SIGTERM to the returned flag; a second one kills as usual
/// (the handler is installed with SA_RESETHAND).
fn route_signals() -> Arc<AtomicBool> {
    let flag = INTERRUPTED
        .get_or_init(|| Arc::new(AtomicBool::new(false)))
        .clone();
    // SAFETY: `on_signal` only touches an atomic; the struct is fully initialised.
    unsafe {
        let mut action: libc::sigaction = std::mem::zeroed();
        action.sa_sigaction = on_signal as *const () as usize;
        action.sa_flags = libc::SA_RESETHAND;
        libc::sigemptyset(&mut action.sa_mask);
        libc::sigaction(libc::SIGINT, &action, std::ptr::null_mut());
        libc::sigaction(libc::SIGTERM, &action, std::ptr::null_mut());
    }
    flag
}

/// Picks and starts the executor of a run of `l`.
pub fn choose(
    ctx: &Ctx,
    l: &Loaded,
    store: &Store,
    jobs: usize,
    observer: Arc<dyn Observer>,
    args: &ExecutorArgs,
) -> Result<Chosen, CliError> {
    let mut config = match &args.executor_config {
        Some(p) => config_file(p)?,
        None => l.pipeline.executor.clone().unwrap_or_default(),
    };
    match args.executor {
        Some(ExecutorChoice::Local) => config.kind = ExecutorKind::Local,
        Some(ExecutorChoice::Slurm) => config.kind = ExecutorKind::Slurm,
        None => {}
    }
    if let Some(r) = args.retries {
        config.retries = r;
    }
    match config.kind {
        ExecutorKind::Local => Ok(Chosen::Local(
            LocalExecutor::new(jobs, store.clone(), observer).map_err(CliError::failed)?,
        )),
        ExecutorKind::Slurm => {
            let exe = std::env::current_exe().map_err(|e| {
                CliError::failed(format!("error: finding this program's path: {e}"))
            })?;
            let mut worker = vec![exe.display().to_string()];
            if ctx.quiet {
                worker.push("--quiet".into());
            }
            worker.extend([
                "--cache".into(),
                store.root().display().to_string(),
                "exec-node".into(),
            ]);
            let interrupt = route_signals();
            SlurmExecutor::new(
                store.clone(),
                config,
                worker,
                Box::new(SlurmCommands),
                interrupt,
                observer,
            )
            .map(Chosen::Slurm)
            .map_err(|e| CliError::failed(format!("error: starting the Slurm executor: {e}")))
        }
    }
}

/// `dragflow exec-node`.
#[derive(clap::Args)]
pub struct ExecNodeCmd {
    /// The ticket (written by the controller).
    ticket: std::path::PathBuf,
}

impl ExecNodeCmd {
    /// Runs the command.
    pub fn exec(self, ctx: &Ctx) -> CmdResult {
        exec_node(ctx, &self.ticket)
    }
}

/// `dragflow exec-node TICKET`: runs one instance from a ticket against the cache (what a
/// Slurm task runs). Exit 0 when the outcome is written, whether the node failed or not.
pub fn exec_node(ctx: &Ctx, ticket: &Path) -> CmdResult {
    if ctx.cache.is_none() {
        return Err(CliError::bad_input(
            "error: exec-node needs --cache (the cache the controller uses)",
        ));
    }
    let key = dragflow_engine::seal::RunKey::from_env_value(ctx.run_key.as_deref())
        .map_err(|e| CliError::failed(format!("error: exec-node {}: {e}", ticket.display())))?;
    let store = open_store(ctx, None)?;
    // Shared with the controller's runs: `cache gc` waits for this one too.
    let _guard = super::hold_for_run(&store)?;
    let registry = dragflow_nodes::registry();
    let outcome = match dragflow_engine::ticket::work(&store, &registry, ticket, &key) {
        Ok(o) => o,
        Err(e) => {
            let message = format!("exec-node {}: {e}", ticket.display());
            // For the controller, which fails the instance with this instead of retrying.
            let _ = dragflow_engine::ticket::write_worker_error(ticket, &key, &message);
            return Err(CliError::failed(format!("error: {message}")));
        }
    };
    if !ctx.quiet {
        let r = &outcome.record;
        eprintln!(
            "{} {} {:.3} s: {}",
            r.id,
            r.status.as_str(),
            r.seconds,
            r.reason
        );
    }
    Ok(0)
}
