//! `dragflow baseline save|check PIPELINE DIR`: golden outputs for regression tests.
//!
//! `save` copies the small outputs of the computed pipeline (tables as CSV, JSON, CSV,
//! text and Markdown files up to `--max-file-kb`) into `DIR/INSTANCE/PORT/FILE`, with `baseline.json`
//! listing them and a `tolerances.toml` to edit. `check` compares the computed outputs
//! with them value by value and exits 1 with one line per drift beyond tolerance.
//! The paths a `baseline.json` names are confined to DIR (`dragflow_engine::confine`):
//! one edited to name `../keep.txt` or an absolute path is refused, never followed.
//! Both read the cache: run the pipeline first (`dragflow run P && dragflow baseline
//! check P DIR` in CI).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use dragflow_engine::Artifact;
use dragflow_engine::confine::confined;
use dragflow_engine::record::NodeRecord;
use dragflow_nodes::compare::{FileComparison, compare_tables};
use dragflow_nodes::table::{read_csv, read_table, write_csv};
use serde::{Deserialize, Serialize};

use super::args::{PipelineArgs, TolArgs};
use super::lock::{FileHash, Program, program};
use super::tolerances::Tolerances;
use super::{CliError, CmdResult, Ctx, EXIT_FAILED, Loaded, load};

/// `DIR/baseline.json`.
#[derive(Serialize, Deserialize)]
struct Baseline {
    format: u32,
    pipeline: String,
    program: Program,
    /// `INSTANCE/PORT/FILE` (as stored: tables as `.csv`) -> its hash.
    files: BTreeMap<String, BaselineFile>,
}

#[derive(Serialize, Deserialize)]
struct BaselineFile {
    instance: String,
    port: String,
    /// The file in the artifact (`fractions.parquet`).
    file: String,
    /// The stored copy's hash and size.
    stored: FileHash,
}

const BASELINE_FILE: &str = "baseline.json";
const TOLERANCES_FILE: &str = "tolerances.toml";
const DEFAULT_TOLERANCES: &str = "# Tolerances of `dragflow baseline check` (|now − baseline| ≤ atol + rtol·|baseline|).\n\
# A column may get its own: cd_mean, NODE.cd_mean or NODE.TABLE.cd_mean.\n\
rtol = 1e-9\n\
atol = 0.0\n\
\n\
[columns]\n";

/// `dragflow baseline`.
#[derive(clap::Subcommand)]
pub enum BaselineCmd {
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

impl BaselineCmd {
    /// Runs the command.
    pub fn exec(self, ctx: &Ctx) -> CmdResult {
        match self {
            BaselineCmd::Save {
                p,
                dir,
                nodes,
                max_file_kb,
            } => {
                let args = BaselineArgs {
                    nodes,
                    max_file_kb,
                    tolerances: None,
                    rtol: 0.0,
                    atol: 0.0,
                };
                save(ctx, &p.pipeline, &p.set, &dir, &args)
            }
            BaselineCmd::Check { p, dir, nodes, tol } => {
                let args = BaselineArgs {
                    nodes,
                    max_file_kb: 0,
                    tolerances: tol.tolerances,
                    rtol: tol.rtol,
                    atol: tol.atol,
                };
                check(ctx, &p.pipeline, &p.set, &dir, &args)
            }
        }
    }
}

/// Options of both commands.
pub struct BaselineArgs {
    /// `--node`: only these nodes or instances (default: all but sources).
    pub nodes: Vec<String>,
    /// `--max-file-kb` (save).
    pub max_file_kb: u64,
    /// `--tolerances`, `--rtol`, `--atol` (check).
    pub tolerances: Option<PathBuf>,
    /// `--rtol` (check).
    pub rtol: f64,
    /// `--atol` (check).
    pub atol: f64,
}

fn selected(l: &Loaded, nodes: &[String]) -> Result<Vec<usize>, CliError> {
    if nodes.is_empty() {
        return Ok((0..l.graph.instances.len()).collect());
    }
    let mut v = Vec::new();
    for n in nodes {
        v.extend(super::select(l, n)?);
    }
    v.sort_unstable();
    v.dedup();
    Ok(v)
}

/// The files a baseline keeps: tables, JSON and text (Markdown reports too), all of which
/// `check` compares value by value.
fn golden_ext(file: &str) -> bool {
    [".parquet", ".json", ".csv", ".txt", ".md"]
        .iter()
        .any(|e| file.ends_with(e))
}

fn stored_name(file: &str) -> String {
    match file.strip_suffix(".parquet") {
        Some(stem) => format!("{stem}.csv"),
        None => file.to_string(),
    }
}

fn err(e: impl std::fmt::Display) -> CliError {
    CliError::failed(format!("error: {e}"))
}

/// `dragflow baseline save`.
pub fn save(ctx: &Ctx, path: &Path, sets: &[String], dir: &Path, args: &BaselineArgs) -> CmdResult {
    let l = load(path, sets)?;
    let (store, records) = super::run::computed(ctx, &l, path)?;
    let mut files = BTreeMap::new();
    let limit = args.max_file_kb.saturating_mul(1024);
    let mut skipped_large = 0;
    // Written first into a private folder inside DIR (mode 0700, a random name made
    // exclusively; DIR is often shared in a repository or group folder), then renamed
    // into place.
    std::fs::create_dir_all(dir).map_err(err)?;
    let saving = tempfile::Builder::new()
        .prefix(".saving-")
        .tempdir_in(dir)
        .map_err(err)?;
    let tmp = saving.path().to_path_buf();
    for i in selected(&l, &args.nodes)? {
        if super::run::is_source(&l, &store, i) {
            continue;
        }
        let id = &records[i].id;
        for (port, hash) in &records[i].outputs {
            let a = Artifact::stored(store.read_tree(hash).map_err(err)?);
            for file in a.tree.files.keys() {
                if !golden_ext(file) {
                    continue;
                }
                let rel = format!(
                    "{}/{port}/{}",
                    dragflow_engine::bundle::instance_dir(id),
                    stored_name(file)
                );
                let dest = confined(&tmp, &rel).map_err(err)?;
                if let Some(p) = dest.parent() {
                    std::fs::create_dir_all(p).map_err(err)?;
                }
                let bytes = dragflow_engine::context::read_file(&store, &a, file)
                    .map_err(|e| err(e.message))?;
                if file.ends_with(".parquet") {
                    let mut df = read_table(bytes, file).map_err(|e| err(e.message))?;
                    write_csv(&mut df, &dest).map_err(|e| err(e.message))?;
                } else {
                    std::fs::write(&dest, &bytes).map_err(err)?;
                }
                let written = std::fs::read(&dest).map_err(err)?;
                if written.len() as u64 > limit {
                    skipped_large += 1;
                    let _ = std::fs::remove_file(&dest);
                    continue;
                }
                files.insert(
                    rel,
                    BaselineFile {
                        instance: id.clone(),
                        port: port.clone(),
                        file: file.clone(),
                        stored: FileHash::of(&written),
                    },
                );
            }
        }
    }
    if files.is_empty() {
        let _ = std::fs::remove_dir_all(&tmp);
        return Err(CliError::failed(format!(
            "error: no tables or JSON outputs to save (of {} selected instances)",
            records.len()
        )));
    }
    let b = Baseline {
        format: 1,
        pipeline: l.pipeline.name.clone(),
        program: program(),
        files,
    };
    super::write_json(&tmp.join(BASELINE_FILE), &b)?;
    // Replace the previous baseline's files, keep an edited tolerances file. The old
    // baseline.json is someone's input (edited in pull requests): only the files it
    // names inside DIR, not through a link, are removed.
    if let Ok(old) = super::read_shared_text(&dir.join(BASELINE_FILE))
        && let Ok(old) = serde_json::from_str::<Baseline>(&old)
    {
        for rel in old.files.keys() {
            match confined(dir, rel) {
                Ok(p) => {
                    let _ = std::fs::remove_file(p);
                }
                Err(e) => eprintln!(
                    "warning: {}: {e}; left alone",
                    dir.join(BASELINE_FILE).display()
                ),
            }
        }
    }
    for rel in b.files.keys().map(String::as_str).chain([BASELINE_FILE]) {
        let dest = confined(dir, rel).map_err(err)?;
        if let Some(p) = dest.parent() {
            std::fs::create_dir_all(p).map_err(err)?;
        }
        std::fs::rename(tmp.join(rel), &dest).map_err(err)?;
    }
    let _ = std::fs::remove_dir_all(&tmp);
    // Made only where there is none: `create_new` keeps an edited file, and does not
    // write through a link planted in its place (dangling or not).
    let tolerances = dir.join(TOLERANCES_FILE);
    match std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(&tolerances)
    {
        Ok(mut f) => {
            use std::io::Write;
            f.write_all(DEFAULT_TOLERANCES.as_bytes()).map_err(err)?;
        }
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {}
        Err(e) => return Err(err(format!("{}: {e}", tolerances.display()))),
    }
    if !ctx.quiet {
        eprintln!(
            "saved {} file(s) of `{}` to {}{}",
            b.files.len(),
            b.pipeline,
            dir.display(),
            if skipped_large > 0 {
                format!(" ({skipped_large} over --max-file-kb left out)")
            } else {
                String::new()
            }
        );
    }
    Ok(0)
}

/// `dragflow baseline check`.
pub fn check(
    ctx: &Ctx,
    path: &Path,
    sets: &[String],
    dir: &Path,
    args: &BaselineArgs,
) -> CmdResult {
    let text = super::read_shared_text(&dir.join(BASELINE_FILE)).map_err(|e| {
        CliError::bad_input(format!(
            "error: {}: {e} (save one with `dragflow baseline save {} {}`)",
            dir.join(BASELINE_FILE).display(),
            path.display(),
            dir.display()
        ))
    })?;
    let b: Baseline = serde_json::from_str(&text).map_err(|e| {
        CliError::bad_input(format!("error: {}: {e}", dir.join(BASELINE_FILE).display()))
    })?;
    let tol = Tolerances::from_args(
        args.tolerances.as_deref(),
        Some(&dir.join(TOLERANCES_FILE)),
        args.rtol,
        args.atol,
    )?;
    let l = load(path, sets)?;
    let (store, records) = super::run::computed(ctx, &l, path)?;
    let by_id: BTreeMap<&str, &NodeRecord> = records.iter().map(|r| (r.id.as_str(), r)).collect();
    let mut drifts: Vec<String> = Vec::new();
    let mut checked = 0usize;
    for (rel, f) in &b.files {
        if !args.nodes.is_empty()
            && !args
                .nodes
                .iter()
                .any(|n| f.instance == *n || f.instance.split(['[', '@']).next() == Some(n))
        {
            continue;
        }
        checked += 1;
        let Some(r) = by_id.get(f.instance.as_str()) else {
            drifts.push(format!(
                "{rel}: instance `{}` is not in the pipeline now",
                f.instance
            ));
            continue;
        };
        let Some(hash) = r.outputs.get(&f.port) else {
            drifts.push(format!(
                "{rel}: `{}` has no output `{}` now",
                f.instance, f.port
            ));
            continue;
        };
        let a = Artifact::stored(store.read_tree(hash).map_err(err)?);
        let Ok(now) = dragflow_engine::context::read_file(&store, &a, &f.file) else {
            drifts.push(format!(
                "{rel}: `{}`.{} has no file {} now",
                f.instance, f.port, f.file
            ));
            continue;
        };
        let golden_path = confined(dir, rel).map_err(|e| {
            CliError::bad_input(format!("error: {}: {e}", dir.join(BASELINE_FILE).display()))
        })?;
        let golden = std::fs::read(&golden_path)
            .map_err(|e| CliError::failed(format!("error: {}: {e}", golden_path.display())))?;
        let node = f.instance.split(['[', '@']).next().unwrap_or(&f.instance);
        let table = f.file.rsplit('/').next().unwrap_or(&f.file);
        let table = table.rsplit_once('.').map_or(table, |(s, _)| s);
        let cmp = if f.file.ends_with(".parquet") {
            let now = read_table(now, &f.file).map_err(|e| err(e.message))?;
            let golden = read_csv(&golden, b',', rel).map_err(|e| err(e.message))?;
            let mut c = FileComparison {
                file: rel.clone(),
                columns: Vec::new(),
                problem: None,
            };
            match compare_tables(&now, &golden, &|col| tol.of(node, table, col)) {
                Ok(cols) => c.columns = cols,
                Err(p) => c.problem = Some(p),
            }
            c
        } else {
            dragflow_nodes::compare::compare_file(rel, &now, &golden, &|col| {
                tol.of(node, table, col)
            })
        };
        if !cmp.within() {
            drifts.extend(cmp.describe());
        }
    }
    let new: Vec<&str> = records
        .iter()
        .filter(|r| !b.files.values().any(|f| f.instance == r.id))
        .map(|r| r.id.as_str())
        .collect();
    if drifts.is_empty() {
        if !ctx.quiet {
            println!(
                "baseline {}: {checked} file(s) within tolerance (default rtol {:e}, atol {:e})",
                dir.display(),
                tol.default.rtol,
                tol.default.atol
            );
            if !new.is_empty() && args.nodes.is_empty() {
                println!("  {} instance(s) have no baseline file", new.len());
            }
        }
        return Ok(0);
    }
    println!(
        "baseline {}: {} drift(s) beyond tolerance in {checked} file(s):",
        dir.display(),
        drifts.len()
    );
    for d in &drifts {
        println!("  {d}");
    }
    Ok(EXIT_FAILED)
}
