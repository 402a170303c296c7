//! `dragflow diff A B`: two lockfiles, run records or bundles (or `PIPELINE@N`, the Nth
//! run in `dragflow log`), node by node: unchanged, or changed and why (parameters, kind
//! version, inputs), and for outputs that differ, per file and column the largest
//! absolute and relative difference. Exit 1 when an output differs beyond the
//! tolerances (`--rtol`, `--atol`, `--tolerances FILE`), else 0.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use dragflow_cache::Hash;
use dragflow_engine::record::{self, RunRecord};
use dragflow_nodes::compare::compare_file;

use super::lock::{LockedNode, read_lock};
use super::tolerances::Tolerances;
use super::verify::Originals;
use super::{CliError, CmdResult, Ctx, EXIT_FAILED, cache_dir};

/// One side of a diff.
pub struct Snapshot {
    /// What it is, for the report.
    pub label: String,
    /// Instance id -> what it computed.
    pub nodes: BTreeMap<String, LockedNode>,
    /// Where its outputs' contents can be read.
    pub originals: Originals,
}

fn from_record(r: &RunRecord) -> BTreeMap<String, LockedNode> {
    r.nodes
        .iter()
        .filter(|n| !n.outputs.is_empty())
        .map(|n| {
            (
                n.id.clone(),
                LockedNode {
                    kind: n.kind.clone(),
                    key: n.key,
                    outputs: n.outputs.clone(),
                    fields: n.fields.clone(),
                    tolerance: None,
                },
            )
        })
        .collect()
}

/// The runs of `pipeline` recorded in `cache`, oldest first, with their files.
pub fn runs_of(cache: &Path, pipeline: &Path) -> Vec<(PathBuf, RunRecord)> {
    let Ok(store) = dragflow_cache::Store::open(cache) else {
        return Vec::new();
    };
    record::list_records(&store)
        .into_iter()
        .filter_map(|p| record::read_record(&p).map(|r| (p, r)))
        .filter(|(_, r)| r.pipeline == pipeline)
        .collect()
}

/// Picks run `which` (`N` from 1, `latest`, or `-K` counting back from the latest).
pub fn pick_run(
    runs: &[(PathBuf, RunRecord)],
    which: &str,
    pipeline: &Path,
) -> Result<usize, CliError> {
    let n = runs.len() as i64;
    let idx = match which {
        "latest" => n,
        w => match w.parse::<i64>() {
            Ok(k) if k < 0 => n + k,
            Ok(k) => k,
            Err(_) => 0,
        },
    };
    if idx < 1 || idx > n {
        return Err(CliError::bad_input(format!(
            "error: {}@{which}: {n} run(s) are recorded for it (see `dragflow log {}`)",
            pipeline.display(),
            pipeline.display()
        )));
    }
    Ok((idx - 1) as usize)
}

/// Opens one operand of `diff`.
pub fn snapshot(ctx: &Ctx, arg: &str) -> Result<Snapshot, CliError> {
    let path = Path::new(arg);
    if let Some((file, which)) = arg.rsplit_once('@')
        && Path::new(file).is_file()
    {
        let pipeline = Path::new(file)
            .canonicalize()
            .map_err(|e| CliError::bad_input(format!("error: {file}: {e}")))?;
        let cache = cache_dir(ctx, Some(&pipeline));
        let runs = runs_of(&cache, &pipeline);
        let i = pick_run(&runs, which, Path::new(file))?;
        return Ok(Snapshot {
            label: format!(
                "{file}@{} ({})",
                i + 1,
                super::log::utc(runs[i].1.started_unix)
            ),
            nodes: from_record(&runs[i].1),
            originals: Originals::at(None, Some(&cache)),
        });
    }
    if path.is_dir() {
        let t = super::verify::resolve(path)?;
        let lock = read_lock(&t.lockfile)?;
        return Ok(Snapshot {
            label: format!("bundle {arg}"),
            nodes: lock.nodes,
            originals: Originals::at(t.bundle, None),
        });
    }
    if arg.ends_with(".lock.json") {
        let t = super::verify::resolve(path)?;
        let lock = read_lock(&t.lockfile)?;
        return Ok(Snapshot {
            label: arg.to_string(),
            nodes: lock.nodes,
            originals: Originals::at(None, Some(&cache_dir(ctx, Some(&t.pipeline)))),
        });
    }
    let r = record::read_record(path).ok_or_else(|| {
        CliError::bad_input(format!(
            "error: {arg} is not a lockfile, a bundle, a run record or PIPELINE@N"
        ))
    })?;
    // A run record lives in CACHE/runs/.
    let cache = path
        .canonicalize()
        .unwrap_or_else(|_| path.to_path_buf())
        .parent()
        .and_then(Path::parent)
        .map(Path::to_path_buf)
        .unwrap_or_default();
    Ok(Snapshot {
        label: arg.to_string(),
        nodes: from_record(&r),
        originals: Originals::at(None, Some(&cache)),
    })
}

/// The files of one output, from the cache's tree or the bundle.
fn files_of(s: &Snapshot, id: &str, port: &str, tree: &Hash) -> Option<BTreeSet<String>> {
    s.originals
        .files(id, port, tree)
        .map(|f| f.into_iter().collect())
}

/// Compares one output's files; lines of differences, and whether any is beyond
/// tolerance (or could not be compared).
fn compare_output(
    a: &Snapshot,
    b: &Snapshot,
    id: &str,
    port: &str,
    ha: &Hash,
    hb: &Hash,
    tol: &Tolerances,
) -> (Vec<String>, bool) {
    let node = id.split(['[', '@']).next().unwrap_or(id);
    let files: BTreeSet<String> = match (files_of(a, id, port, ha), files_of(b, id, port, hb)) {
        (Some(x), Some(y)) => x.union(&y).cloned().collect(),
        (Some(x), None) | (None, Some(x)) => x,
        (None, None) => {
            return (
                vec![format!(
                    "{port}: {} → {}; contents not available to compare (cached results removed?)",
                    ha.short(),
                    hb.short()
                )],
                true,
            );
        }
    };
    let mut lines = Vec::new();
    let mut beyond = false;
    for rel in files {
        let (x, y) = (
            a.originals.file(id, port, ha, &rel),
            b.originals.file(id, port, hb, &rel),
        );
        match (x, y) {
            (Some(x), Some(y)) => {
                if x == y {
                    continue;
                }
                let table = rel.rsplit('/').next().unwrap_or(&rel);
                let table = table.rsplit_once('.').map_or(table, |(s, _)| s);
                let c = compare_file(&rel, &y, &x, &|col| tol.of(node, table, col));
                beyond |= !c.within();
                lines.extend(c.describe().into_iter().map(|l| format!("{port}/{l}")));
            }
            (None, Some(_)) => {
                lines.push(format!("{port}/{rel}: only in B"));
                beyond = true;
            }
            (Some(_), None) => {
                lines.push(format!("{port}/{rel}: only in A"));
                beyond = true;
            }
            (None, None) => {
                lines.push(format!("{port}/{rel}: contents not available to compare"));
                beyond = true;
            }
        }
    }
    (lines, beyond)
}

/// `dragflow diff`.
#[derive(clap::Args)]
pub struct DiffCmd {
    /// First (A): a lockfile, run record, bundle folder or PIPELINE@N.
    a: String,
    /// Second (B).
    b: String,
    #[command(flatten)]
    tol: super::args::TolArgs,
}

impl DiffCmd {
    /// Runs the command.
    pub fn exec(self, ctx: &Ctx) -> CmdResult {
        let t = Tolerances::from_args(
            self.tol.tolerances.as_deref(),
            None,
            self.tol.rtol,
            self.tol.atol,
        )?;
        diff(ctx, &self.a, &self.b, &t)
    }
}

/// Compares two snapshots (see [`DiffCmd`]) with tolerances `tol`.
pub fn diff(ctx: &Ctx, a: &str, b: &str, tol: &Tolerances) -> CmdResult {
    let (a, b) = (snapshot(ctx, a)?, snapshot(ctx, b)?);
    println!("A: {}\nB: {}", a.label, b.label);
    let ids: BTreeSet<&String> = a.nodes.keys().chain(b.nodes.keys()).collect();
    let (mut unchanged, mut by_params, mut by_inputs, mut added, mut removed) = (0, 0, 0, 0, 0);
    let mut beyond_any = false;
    for id in ids {
        let (na, nb) = (a.nodes.get(id), b.nodes.get(id));
        let (Some(na), Some(nb)) = (na, nb) else {
            if na.is_some() {
                removed += 1;
                println!("removed    {id}");
            } else {
                added += 1;
                println!("added      {id}");
            }
            continue;
        };
        if na.key == nb.key && na.outputs == nb.outputs {
            unchanged += 1;
            continue;
        }
        let reasons = match (&na.fields, &nb.fields) {
            (Some(fa), Some(fb)) => fb.diff(fa),
            _ => Vec::new(),
        };
        let own = reasons
            .iter()
            .any(|r| !r.starts_with("input ") && !r.starts_with("environment"));
        if own {
            by_params += 1;
        } else {
            by_inputs += 1;
        }
        let what = if own { "parameters" } else { "inputs" };
        let why = if reasons.is_empty() {
            if na.key == nb.key {
                "same key, different outputs (not reproducible)".to_string()
            } else {
                "key changed".to_string()
            }
        } else {
            reasons.join("; ")
        };
        println!("changed    {id} ({what}): {why}");
        let ports: BTreeSet<&String> = na.outputs.keys().chain(nb.outputs.keys()).collect();
        for port in ports {
            match (na.outputs.get(port), nb.outputs.get(port)) {
                (Some(ha), Some(hb)) if hb == ha => println!("             {port}: identical"),
                (Some(ha), Some(hb)) => {
                    let (lines, beyond) = compare_output(&a, &b, id, port, ha, hb, tol);
                    beyond_any |= beyond;
                    if lines.is_empty() {
                        println!("             {port}: equal content");
                    }
                    for l in lines {
                        println!("             {l}");
                    }
                }
                (Some(_), None) | (None, Some(_)) => {
                    beyond_any = true;
                    let side = if na.outputs.contains_key(port) {
                        "A"
                    } else {
                        "B"
                    };
                    println!("             {port}: only in {side}");
                }
                (None, None) => {}
            }
        }
    }
    println!(
        "{unchanged} unchanged, {} changed ({by_params} by their own parameters or version, {by_inputs} by their inputs), {added} added, {removed} removed",
        by_params + by_inputs
    );
    Ok(if beyond_any { EXIT_FAILED } else { 0 })
}
