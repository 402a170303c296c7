//! The `dragflow` command line. All logic lives in the library crates; this is argument
//! parsing, reporting and exit codes: 0 success, 1 a node failed, 2 bad input.

mod cli;

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// Declarative, cached pipelines for drag and lift coefficients of falling particles.
#[derive(Parser)]
#[command(
    name = "dragflow",
    version = concat!(env!("CARGO_PKG_VERSION"), " (", env!("DRAGFLOW_REVISION"), ")"),
    about,
    propagate_version = true
)]
struct Cli {
    /// Cache directory (default: `.dragflow/` beside the pipeline file; env DRAGFLOW_CACHE).
    #[arg(long, global = true, env = "DRAGFLOW_CACHE")]
    cache: Option<PathBuf>,
    /// Print nothing but errors (and the JSON of --json).
    #[arg(long, short, global = true)]
    quiet: bool,
    /// More log output (-v info, -vv debug).
    #[arg(long, short, global = true, action = clap::ArgAction::Count)]
    verbose: u8,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run a pipeline: compute what is not cached.
    Run(cli::run::RunCmd),
    /// Dry run: what would run, and why.
    Plan(cli::run::PlanCmd),
    /// Run every point of a sweep (the file's `[sweep]`, or --grid/--zip) as one graph:
    /// shared work runs once, points run in parallel, and one table of metrics results.
    Sweep(cli::sweep::SweepCmd),
    /// Run one instance from a ticket file against the cache (what a Slurm task of
    /// `--executor slurm` runs on a compute node).
    #[command(hide = true)]
    ExecNode(cli::executor::ExecNodeCmd),
    /// Compare the key of a node now with its last run, field by field.
    Why(cli::run::WhyCmd),
    /// Print the pipeline graph.
    Dag(cli::dag::DagCmd),
    /// Summarise an artifact, or write it out as ordinary files.
    Show(cli::show::ShowCmd),
    /// Make a new project folder from a template: `dragflow init lab DIR` (a
    /// laboratory's manifests, calibration folders and pipelines).
    Init(cli::init::InitCmd),
    /// List node kinds, or describe one.
    Nodes(cli::nodes::NodesCmd),
    /// Recompute a locked pipeline from nothing in a temporary cache and compare every
    /// output with its lockfile (a pipeline file, its `.lock.json`, or an exported bundle).
    Verify(cli::verify::VerifyCmd),
    /// Write a publication bundle: final results, the pipeline and its inputs, the
    /// lockfile, a manifest with hashes and a provenance README, as a folder and .tar.gz.
    Export(cli::export::ExportCmd),
    /// Compare two lockfiles, run records, bundles or PIPELINE@N runs: per node
    /// changed or not and why, and per output column the largest differences.
    Diff(cli::diff::DiffCmd),
    /// Golden outputs for regression tests in CI.
    Baseline {
        #[command(subcommand)]
        command: cli::baseline::BaselineCmd,
    },
    /// List the recorded runs of a pipeline.
    Log(cli::log::LogCmd),
    /// Inspect and maintain the cache.
    Cache {
        #[command(subcommand)]
        command: cli::cache::CacheCmd,
    },
}

/// Overwrites the run key's value where the process's environment holds it, then
/// removes the variable. Removing alone (`unsetenv`) leaves the bytes in the initial
/// environment block, which `/proc/PID/environ` shows to every process of the user: a
/// program a node starts could read the key there.
fn scrub_key() {
    let Ok(name) = std::ffi::CString::new(dragflow_engine::seal::KEY_ENV) else {
        return;
    };
    // SAFETY: called first thing in `main`, before any thread starts, so nothing else
    // reads or changes the environment meanwhile. `getenv` returns a pointer to the
    // value's NUL-terminated bytes in writable memory (the initial environment or a
    // `setenv` copy), and exactly those bytes are overwritten, the NUL kept.
    unsafe {
        let value = libc::getenv(name.as_ptr());
        if !value.is_null() {
            let len = libc::strlen(value);
            std::ptr::write_bytes(value, b'0', len);
        }
        std::env::remove_var(dragflow_engine::seal::KEY_ENV);
    }
}

/// The process's signal policy, all of it here. Output into a closed pipe (`dragflow log
/// P | head`) ends the process quietly, as for other command-line tools, instead of a
/// panic in `println!`; everything dragflow stores is written atomically, so stopping at
/// any point loses nothing finished. SIGINT and SIGTERM are passed on to the commands of
/// running `exec` nodes before dragflow dies of them.
fn signal_policy() {
    // SAFETY: setting a signal's disposition to its default, before any thread starts.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    dragflow_nodes::exec::install_signal_forwarding();
}

fn main() -> ExitCode {
    signal_policy();
    // A Slurm worker's key (from its controller, through sbatch): kept here and taken out
    // of the environment, so that no program a node starts (ffmpeg, an `exec` command)
    // can read it and forge outcomes.
    let run_key = std::env::var_os(dragflow_engine::seal::KEY_ENV);
    if run_key.is_some() {
        scrub_key();
    }
    let cli = Cli::parse();
    cli::init_logging(cli.verbose, cli.quiet);
    let ctx = cli::Ctx {
        cache: cli.cache.clone(),
        quiet: cli.quiet,
        run_key,
    };
    let result = match cli.command {
        Command::Run(c) => c.exec(&ctx),
        Command::Plan(c) => c.exec(&ctx),
        Command::Sweep(c) => c.exec(&ctx),
        Command::ExecNode(c) => c.exec(&ctx),
        Command::Why(c) => c.exec(&ctx),
        Command::Dag(c) => c.exec(),
        Command::Show(c) => c.exec(&ctx),
        Command::Init(c) => c.exec(),
        Command::Nodes(c) => c.exec(),
        Command::Verify(c) => c.exec(&ctx),
        Command::Export(c) => c.exec(&ctx),
        Command::Diff(c) => c.exec(&ctx),
        Command::Baseline { command } => command.exec(&ctx),
        Command::Log(c) => c.exec(&ctx),
        Command::Cache { command } => command.exec(&ctx),
    };
    match result {
        Ok(code) => ExitCode::from(code),
        Err(e) => {
            eprint!("{}", e.message);
            if !e.message.ends_with('\n') {
                eprintln!();
            }
            ExitCode::from(e.code)
        }
    }
}
