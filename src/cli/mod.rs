//! Command implementations and what they share: loading, error reporting, the cache.

pub mod args;
pub mod baseline;
pub mod cache;
pub mod dag;
pub mod diff;
pub mod executor;
pub mod export;
pub mod init;
pub mod lock;
pub mod log;
pub mod nodes;
pub mod observer;
pub mod run;
pub mod show;
pub mod sweep;
pub mod tolerances;
pub mod verify;

use std::path::{Path, PathBuf};

use dragflow_cache::Store;
use dragflow_engine::Diagnostic;
use dragflow_engine::graph::{Graph, build};
use dragflow_engine::pipeline::{self, Pipeline};

/// Exit code: a node failed.
pub const EXIT_FAILED: u8 = 1;
/// Exit code: bad input (pipeline, parameters, command line).
pub const EXIT_BAD_INPUT: u8 = 2;

/// Global options.
pub struct Ctx {
    /// `--cache` / `DRAGFLOW_CACHE`.
    pub cache: Option<PathBuf>,
    /// `--quiet`.
    pub quiet: bool,
    /// The Slurm run's key, taken out of the environment at start (see `exec-node`), so
    /// that no program a node starts inherits it.
    pub run_key: Option<std::ffi::OsString>,
}

/// A command's failure: what to print and the exit code.
#[derive(Debug)]
pub struct CliError {
    /// Exit code.
    pub code: u8,
    /// Message (already formatted).
    pub message: String,
}

impl CliError {
    /// Bad input (exit 2).
    pub fn bad_input(message: impl Into<String>) -> CliError {
        CliError {
            code: EXIT_BAD_INPUT,
            message: message.into(),
        }
    }

    /// A failure (exit 1).
    pub fn failed(message: impl Into<String>) -> CliError {
        CliError {
            code: EXIT_FAILED,
            message: message.into(),
        }
    }
}

/// Result of a command: the exit code on success.
pub type CmdResult = Result<u8, CliError>;

/// Diagnostics as printed, with the closing count.
pub fn render(diags: &[Diagnostic]) -> String {
    let mut s = String::new();
    for d in diags {
        s.push_str(&d.to_string());
        s.push('\n');
    }
    let n = diags.len();
    s.push_str(&format!(
        "{n} error{} in the pipeline; nothing was run\n",
        if n == 1 { "" } else { "s" }
    ));
    s
}

/// A pipeline, loaded and expanded, with the registry it was checked against.
pub struct Loaded {
    /// The pipeline.
    pub pipeline: Pipeline,
    /// Its instance graph.
    pub graph: Graph,
}

/// Loads and validates a pipeline, or reports every problem (exit 2).
pub fn load(path: &Path, sets: &[String]) -> Result<Loaded, CliError> {
    let registry = dragflow_nodes::registry();
    let mut overrides = Vec::new();
    let mut diags = Vec::new();
    for s in sets {
        match pipeline::parse_override(s) {
            Ok(o) => overrides.push(o),
            Err(d) => diags.push(d),
        }
    }
    if !diags.is_empty() {
        return Err(CliError::bad_input(render(&diags)));
    }
    let p =
        pipeline::load(path, &overrides, &registry).map_err(|d| CliError::bad_input(render(&d)))?;
    let graph = build(&p, &registry).map_err(|d| CliError::bad_input(render(&d)))?;
    Ok(Loaded { pipeline: p, graph })
}

/// Where the cache is: `--cache`/`DRAGFLOW_CACHE`, else `.dragflow/` beside the pipeline
/// (or in the current directory when there is no pipeline).
pub fn cache_dir(ctx: &Ctx, pipeline: Option<&Path>) -> PathBuf {
    if let Some(c) = &ctx.cache {
        return c.clone();
    }
    let base = pipeline
        .and_then(|p| p.canonicalize().ok())
        .and_then(|p| p.parent().map(Path::to_path_buf))
        .unwrap_or_else(|| PathBuf::from("."));
    base.join(".dragflow")
}

/// Opens the cache (exit 1 if that fails: the disk, not the user, is at fault).
pub fn open_store(ctx: &Ctx, pipeline: Option<&Path>) -> Result<Store, CliError> {
    let dir = cache_dir(ctx, pipeline);
    Store::open(&dir)
        .map_err(|e| CliError::failed(format!("error: cannot open cache {}: {e}", dir.display())))
}

/// Writes `value` as pretty JSON with a final newline (lockfiles, bundle and baseline
/// descriptions, sweep points: files people read and diff). Exit 1 naming the file if
/// it cannot be written.
///
/// The write is atomic (a temporary file beside it, synced, then renamed over it): a
/// process killed meanwhile leaves the old file or the new one, never half of one.
pub fn write_json(path: &Path, value: &impl serde::Serialize) -> Result<(), CliError> {
    let mut bytes = serde_json::to_vec_pretty(value).unwrap_or_default();
    bytes.push(b'\n');
    // A random name created exclusively, synced, renamed over `path`: a link planted at
    // `path` or at a temporary name is replaced, never written through.
    dragflow_cache::write_atomic(dragflow_cache::folder_of(path), path, &bytes)
        .map_err(|e| CliError::failed(format!("error: writing {}: {e}", path.display())))
}

/// The text of a file inside a folder others may write (a baseline's, a bundle's): not
/// through a link, not from a FIFO or device, at most 64 MiB. A link planted there is an
/// error, not a way to make the user read another of their files.
pub fn read_shared_text(path: &Path) -> std::io::Result<String> {
    let bytes = dragflow_cache::read_no_follow(path, dragflow_engine::bounded::RECORD_LIMIT)
        .map_err(|e| {
            if e.raw_os_error() == Some(libc::ELOOP) {
                std::io::Error::other(
                    "is a symbolic link: refused (a file in a folder others may write must not be a link)",
                )
            } else {
                e
            }
        })?;
    String::from_utf8(bytes)
        .map_err(|_| std::io::Error::new(std::io::ErrorKind::InvalidData, "is not UTF-8"))
}

/// The process's umask (the cache reads it); 0o077 where it cannot be read (nothing is
/// opened wider than asked).
pub fn umask() -> u32 {
    dragflow_cache::umask().unwrap_or(0o077)
}

/// Takes the cache for a run (shared with other runs), saying so on stderr when it has to
/// wait for a `cache gc` to finish first.
pub fn hold_for_run(store: &Store) -> Result<dragflow_cache::StoreGuard, CliError> {
    store
        .run_guard(&mut || {
            eprintln!(
                "waiting: `dragflow cache gc` is collecting {}; this run starts when it ends",
                store.root().display()
            )
        })
        .map_err(|e| {
            let read_only = matches!(
                &e,
                dragflow_cache::CacheError::Io { source, .. }
                    if matches!(source.raw_os_error(), Some(libc::EROFS | libc::EACCES | libc::EPERM))
            );
            let hint = if read_only {
                "\nhint: a run writes its results and locks into the cache; point it at a writable one with --cache DIR (or DRAGFLOW_CACHE). `show` and `cache verify` read a read-only cache"
            } else {
                ""
            };
            CliError::failed(format!("error: {e}{hint}"))
        })
}

/// Sets up `tracing` (env `DRAGFLOW_LOG` overrides the level).
pub fn init_logging(verbose: u8, quiet: bool) {
    let level = match (quiet, verbose) {
        (true, _) => "error",
        (false, 0) => "warn",
        (false, 1) => "info",
        _ => "debug",
    };
    let filter = tracing_subscriber::EnvFilter::try_from_env("DRAGFLOW_LOG")
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(level));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .without_time()
        .try_init();
}

/// The pipeline hash recorded in runs (docs/pipelines.md: the files and the overrides).
pub fn pipeline_hash(l: &Loaded) -> dragflow_cache::Hash {
    l.pipeline.hash()
}

/// Instances selected by a node or instance id (exit 2 if none).
pub fn select(l: &Loaded, id: &str) -> Result<Vec<usize>, CliError> {
    let sel = l.graph.select(id);
    if sel.is_empty() {
        let hint =
            dragflow_engine::diag::did_you_mean(id, l.pipeline.nodes.keys().map(String::as_str))
                .map(|h| format!("\n  = hint: {h}"))
                .unwrap_or_default();
        return Err(CliError::bad_input(format!(
            "error: no node or instance `{id}` in {}{hint}",
            l.pipeline.path.display()
        )));
    }
    Ok(sel)
}
