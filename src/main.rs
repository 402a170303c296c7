//! The `dragflow` command line. All logic lives in the library crates; this is argument
//! parsing, reporting and exit codes: 0 success, 1 a node failed, 2 bad input.

mod cli;

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand, ValueEnum};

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

#[derive(clap::Args, Clone)]
struct PipelineArgs {
    /// The pipeline file.
    pipeline: PathBuf,
    /// Override a parameter: ID.PARAM=VALUE (VALUE is TOML; `params.NAME=VALUE` for
    /// pipeline parameters). Repeatable.
    #[arg(long = "set", value_name = "ID.PARAM=VALUE")]
    set: Vec<String>,
}

/// Sweep dimensions from the command line; either replaces the file's `[sweep]`.
#[derive(clap::Args, Clone, Default)]
struct SweepDims {
    /// A crossed dimension: NODE.PARAM=v1,v2,... (every combination). Repeatable.
    #[arg(long, value_name = "NODE.PARAM=V1,V2")]
    grid: Vec<String>,
    /// A paired dimension: NODE.PARAM=v1,v2,... (all --zip lists side by side, crossed
    /// with the --grid ones). Repeatable.
    #[arg(long, value_name = "NODE.PARAM=V1,V2")]
    zip: Vec<String>,
}

#[derive(Subcommand)]
enum Command {
    /// Run a pipeline: compute what is not cached.
    Run {
        #[command(flatten)]
        p: PipelineArgs,
        /// Parallel jobs (default: all cores).
        #[arg(short = 'j', long = "jobs")]
        jobs: Option<usize>,
        /// Recompute this node (all its instances) or instance even if cached. Repeatable.
        #[arg(long, value_name = "ID")]
        force: Vec<String>,
        /// After a failure, keep running everything that does not depend on it.
        #[arg(long)]
        keep_going: bool,
        /// Print one JSON object describing the run on stdout.
        #[arg(long)]
        json: bool,
        /// Write a lockfile (`<pipeline>.lock.json`) with every key and output hash.
        #[arg(long)]
        lock: bool,
        /// Fail unless every output equals the lockfile's (bit-for-bit reproduction).
        #[arg(long, conflicts_with = "lock")]
        locked: bool,
        #[command(flatten)]
        executor: cli::executor::ExecutorArgs,
    },
    /// Dry run: what would run, and why.
    Plan {
        #[command(flatten)]
        p: PipelineArgs,
        /// Print one JSON object on stdout.
        #[arg(long)]
        json: bool,
        /// Plan the sweep (the file's `[sweep]`, or --grid/--zip), point by point.
        #[arg(long)]
        sweep: bool,
        #[command(flatten)]
        dims: SweepDims,
    },
    /// Run every point of a sweep (the file's `[sweep]`, or --grid/--zip) as one graph:
    /// shared work runs once, points run in parallel, and one table of metrics results.
    Sweep {
        #[command(flatten)]
        p: PipelineArgs,
        #[command(flatten)]
        dims: SweepDims,
        /// A metric to tabulate: NODE.COLUMN or NODE.TABLE.COLUMN, optionally
        /// :mean|sum|min|max|count (replaces the file's `metrics`). Repeatable.
        #[arg(long = "metric", value_name = "NODE.COLUMN")]
        metrics: Vec<String>,
        /// Parallel jobs (default: all cores).
        #[arg(short = 'j', long = "jobs")]
        jobs: Option<usize>,
        /// Results folder (default: `<pipeline>.sweep/` beside the pipeline file).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Stop the whole sweep at the first failure (default: the other points go on).
        #[arg(long)]
        fail_fast: bool,
        /// Only show what would run, per point.
        #[arg(long)]
        plan: bool,
        /// Print one JSON object on stdout.
        #[arg(long)]
        json: bool,
        #[command(flatten)]
        executor: cli::executor::ExecutorArgs,
        #[command(flatten)]
        summary: cli::sweep::SummaryArgs,
    },
    /// Run one instance from a ticket file against the cache (what a Slurm task of
    /// `--executor slurm` runs on a compute node).
    #[command(hide = true)]
    ExecNode {
        /// The ticket (written by the controller).
        ticket: PathBuf,
    },
    /// Compare the key of a node now with its last run, field by field.
    Why {
        #[command(flatten)]
        p: PipelineArgs,
        /// Node or instance id.
        id: String,
        /// Compare with this run of `dragflow log` (N, latest, or -K for K runs back)
        /// instead of each instance's last successful run.
        #[arg(long, value_name = "N")]
        run: Option<String>,
    },
    /// Print the pipeline graph.
    Dag {
        #[command(flatten)]
        p: PipelineArgs,
        /// Output format.
        #[arg(long, value_enum, default_value = "dot")]
        format: DagFormat,
    },
    /// Summarise an artifact, or write it out as ordinary files.
    Show {
        #[command(flatten)]
        p: PipelineArgs,
        /// ID or ID.PORT (instances: `track[particle=p017].out`).
        target: String,
        /// Write the files into this directory.
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Make a new project folder from a template: `dragflow init lab DIR` (a
    /// laboratory's manifests, calibration folders and pipelines).
    Init {
        /// What to make.
        template: cli::init::Template,
        /// The folder (new, or empty).
        dir: PathBuf,
    },
    /// List node kinds, or describe one.
    Nodes {
        /// A kind name.
        kind: Option<String>,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
    /// Recompute a locked pipeline from nothing in a temporary cache and compare every
    /// output with its lockfile (a pipeline file, its `.lock.json`, or an exported bundle).
    Verify {
        /// Pipeline file, lockfile or bundle folder.
        target: PathBuf,
        /// Parallel jobs (default: all cores).
        #[arg(short = 'j', long = "jobs")]
        jobs: Option<usize>,
        /// Also accept outputs within this relative tolerance (besides the kinds' own).
        #[arg(long, default_value_t = 0.0)]
        rtol: f64,
        /// Also accept outputs within this absolute tolerance.
        #[arg(long, default_value_t = 0.0)]
        atol: f64,
        /// Recompute into this folder and keep it (default: a temporary one, removed).
        #[arg(long, value_name = "DIR")]
        keep_cache: Option<PathBuf>,
    },
    /// Write a publication bundle: final results, the pipeline and its inputs, the
    /// lockfile, a manifest with hashes and a provenance README, as a folder and .tar.gz.
    Export {
        #[command(flatten)]
        p: PipelineArgs,
        /// The bundle folder to create (and DIR.tar.gz beside it).
        #[arg(long, value_name = "DIR")]
        to: PathBuf,
        /// Also export this node's or instance's outputs. Repeatable.
        #[arg(long = "node", value_name = "ID")]
        nodes: Vec<String>,
        /// Outputs larger than this are listed in the README but not copied.
        #[arg(long, default_value_t = 64.0)]
        max_artifact_mb: f64,
    },
    /// Compare two lockfiles, run records, bundles or PIPELINE@N runs: per node
    /// changed or not and why, and per output column the largest differences.
    Diff {
        /// First (A): a lockfile, run record, bundle folder or PIPELINE@N.
        a: String,
        /// Second (B).
        b: String,
        #[command(flatten)]
        tol: TolArgs,
    },
    /// Golden outputs for regression tests in CI.
    Baseline {
        #[command(subcommand)]
        command: BaselineCommand,
    },
    /// List the recorded runs of a pipeline.
    Log {
        /// The pipeline file.
        pipeline: PathBuf,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
    /// Inspect and maintain the cache.
    Cache {
        #[command(subcommand)]
        command: CacheCommand,
    },
}

/// Tolerances of numeric comparisons.
#[derive(clap::Args, Clone)]
struct TolArgs {
    /// Relative tolerance for every column (|a − b| ≤ atol + rtol·|b|).
    #[arg(long, default_value_t = 0.0)]
    rtol: f64,
    /// Absolute tolerance for every column.
    #[arg(long, default_value_t = 0.0)]
    atol: f64,
    /// A TOML file of tolerances: `rtol`, `atol` and a `[columns]` table.
    #[arg(long, value_name = "FILE")]
    tolerances: Option<PathBuf>,
}

#[derive(Subcommand)]
enum BaselineCommand {
    /// Store the pipeline's small outputs (tables as CSV, JSON) as golden files.
    Save {
        #[command(flatten)]
        p: PipelineArgs,
        /// The baseline folder.
        dir: PathBuf,
        /// Only these nodes or instances. Repeatable.
        #[arg(long = "node", value_name = "ID")]
        nodes: Vec<String>,
        /// Leave out files larger than this.
        #[arg(long, default_value_t = 1024)]
        max_file_kb: u64,
    },
    /// Compare the pipeline's outputs with the golden files: exit 1 on drift.
    Check {
        #[command(flatten)]
        p: PipelineArgs,
        /// The baseline folder.
        dir: PathBuf,
        /// Only these nodes or instances. Repeatable.
        #[arg(long = "node", value_name = "ID")]
        nodes: Vec<String>,
        #[command(flatten)]
        tol: TolArgs,
    },
}

#[derive(Subcommand)]
enum CacheCommand {
    /// Rehash every object; remove corrupt ones and the entries that need them.
    Verify {
        /// Use the cache beside this pipeline file.
        pipeline: Option<PathBuf>,
    },
    /// Remove everything the last N runs and the registered lockfiles do not reference.
    Gc {
        /// Use the cache beside this pipeline file.
        pipeline: Option<PathBuf>,
        /// How many recent runs to keep.
        #[arg(long, default_value_t = 10)]
        keep_runs: usize,
        /// Only report what would be removed.
        #[arg(long)]
        dry_run: bool,
    },
    /// Disk usage of the cache.
    Du {
        /// Use the cache beside this pipeline file.
        pipeline: Option<PathBuf>,
    },
}

/// `dag --format`.
#[derive(Clone, Copy, ValueEnum)]
enum DagFormat {
    /// Graphviz.
    Dot,
    /// Mermaid flowchart.
    Mermaid,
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

fn main() -> ExitCode {
    // Output into a closed pipe (`dragflow log P | head`) ends the process quietly, as for
    // other command-line tools, instead of a panic in `println!`. Everything dragflow
    // stores is written atomically, so stopping at any point loses nothing finished.
    // SAFETY: setting a signal's disposition to its default, before any thread starts.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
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
        Command::Run {
            p,
            jobs,
            force,
            keep_going,
            json,
            lock,
            locked,
            executor,
        } => cli::run::run(
            &ctx,
            &p.pipeline,
            &p.set,
            cli::run::RunArgs {
                jobs,
                force,
                keep_going,
                json,
                lock,
                locked,
                executor,
            },
        ),
        Command::Plan {
            p,
            json,
            sweep,
            dims,
        } => {
            if sweep || !dims.grid.is_empty() || !dims.zip.is_empty() {
                let args = cli::sweep::SweepArgs {
                    grid: dims.grid,
                    zip: dims.zip,
                    json,
                    plan: true,
                    ..Default::default()
                };
                cli::sweep::sweep(&ctx, &p.pipeline, &p.set, args)
            } else {
                cli::run::plan(&ctx, &p.pipeline, &p.set, json)
            }
        }
        Command::Sweep {
            p,
            dims,
            metrics,
            jobs,
            out,
            fail_fast,
            plan,
            json,
            executor,
            summary,
        } => cli::sweep::sweep(
            &ctx,
            &p.pipeline,
            &p.set,
            cli::sweep::SweepArgs {
                grid: dims.grid,
                zip: dims.zip,
                metrics,
                jobs,
                out,
                fail_fast,
                json,
                plan,
                executor,
                summary,
            },
        ),
        Command::ExecNode { ticket } => cli::executor::exec_node(&ctx, &ticket),
        Command::Why { p, id, run } => {
            cli::run::why(&ctx, &p.pipeline, &p.set, &id, run.as_deref())
        }
        Command::Diff { a, b, tol } => cli::tolerances::Tolerances::from_args(
            tol.tolerances.as_deref(),
            None,
            tol.rtol,
            tol.atol,
        )
        .and_then(|t| cli::diff::diff(&ctx, &a, &b, &t)),
        Command::Log { pipeline, json } => cli::log::log(&ctx, &pipeline, json),
        Command::Baseline { command } => match command {
            BaselineCommand::Save {
                p,
                dir,
                nodes,
                max_file_kb,
            } => cli::baseline::save(
                &ctx,
                &p.pipeline,
                &p.set,
                &dir,
                &cli::baseline::BaselineArgs {
                    nodes,
                    max_file_kb,
                    tolerances: None,
                    rtol: 0.0,
                    atol: 0.0,
                },
            ),
            BaselineCommand::Check { p, dir, nodes, tol } => cli::baseline::check(
                &ctx,
                &p.pipeline,
                &p.set,
                &dir,
                &cli::baseline::BaselineArgs {
                    nodes,
                    max_file_kb: 0,
                    tolerances: tol.tolerances,
                    rtol: tol.rtol,
                    atol: tol.atol,
                },
            ),
        },
        Command::Dag { p, format } => {
            cli::dag::dag(&p.pipeline, &p.set, matches!(format, DagFormat::Mermaid))
        }
        Command::Show { p, target, out } => {
            cli::show::show(&ctx, &p.pipeline, &p.set, &target, out.as_deref())
        }
        Command::Verify {
            target,
            jobs,
            rtol,
            atol,
            keep_cache,
        } => cli::tolerances::checked(rtol, atol).and_then(|tolerance| {
            cli::verify::verify(
                &ctx,
                &target,
                cli::verify::VerifyArgs {
                    jobs,
                    tolerance,
                    keep_cache,
                },
            )
        }),
        Command::Export {
            p,
            to,
            nodes,
            max_artifact_mb,
        } => cli::export::export(
            &ctx,
            &p.pipeline,
            &p.set,
            cli::export::ExportArgs {
                to,
                nodes,
                max_artifact_mb,
            },
        ),
        Command::Nodes { kind, json } => cli::nodes::nodes(kind.as_deref(), json),
        Command::Init { template, dir } => cli::init::init(template, &dir),
        Command::Cache { command } => match command {
            CacheCommand::Verify { pipeline } => cli::cache::verify(&ctx, pipeline.as_deref()),
            CacheCommand::Gc {
                pipeline,
                keep_runs,
                dry_run,
            } => cli::cache::gc(&ctx, pipeline.as_deref(), keep_runs, dry_run),
            CacheCommand::Du { pipeline } => cli::cache::du(&ctx, pipeline.as_deref()),
        },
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
