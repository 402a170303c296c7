//! `dragflow sweep` (and `plan --sweep`): every point of a sweep as one merged graph, run
//! under one scheduler, then one table of the chosen metrics across points.

use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use dragflow_cache::Store;
use dragflow_engine::Artifact;
use dragflow_engine::Finer;
use dragflow_engine::pipeline::{self, SweepDim, sweep_points_of};
use dragflow_engine::record::{self, NodeRecord, RunCommand, Status};
use dragflow_engine::run::{RunOptions, execute};
use dragflow_engine::sweep::{PointGraph, SweepGraph, merge};
use dragflow_nodes::sweep::labels::param_label;
use dragflow_nodes::sweep::plot::metric_plot;
use dragflow_nodes::sweep::report::{PagePlot, sweep_page};
use dragflow_nodes::sweep::results::{find_point, same_value};
use dragflow_nodes::sweep::sensitivity::{
    SensitivityRow, sensitivity, sensitivity_table, summary_text,
};
use dragflow_nodes::sweep::{Dimension, Metric, NamedTable, PointRow, SweepResults, sweep_table};
use dragflow_nodes::table::{read_table, write_csv, write_table};
use serde::Serialize;

use super::args::{PipelineArgs, SweepDims};
use super::observer::CliObserver;
use super::{CliError, CmdResult, Ctx, EXIT_FAILED, Loaded, load, open_store, render};

/// `dragflow sweep`.
#[derive(clap::Args)]
pub struct SweepCmd {
    #[command(flatten)]
    p: PipelineArgs,
    #[command(flatten)]
    args: SweepArgs,
}

impl SweepCmd {
    /// Runs the command.
    pub fn exec(self, ctx: &Ctx) -> CmdResult {
        sweep(ctx, &self.p.pipeline, &self.p.set, self.args)
    }
}

/// Options of `sweep` (and of `plan --sweep`).
#[derive(clap::Args, Default)]
pub struct SweepArgs {
    #[command(flatten)]
    pub dims: SweepDims,
    /// A metric to tabulate: NODE.COLUMN or NODE.TABLE.COLUMN, optionally
    /// :mean|sum|min|max|count (replaces the file's `metrics`). Repeatable.
    #[arg(long = "metric", value_name = "NODE.COLUMN")]
    pub metrics: Vec<String>,
    /// Parallel jobs (default: all cores).
    #[arg(short = 'j', long = "jobs")]
    pub jobs: Option<usize>,
    /// Results folder (default: `<pipeline>.sweep/` beside the pipeline file).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Stop the whole sweep at the first failure (default: the other points go on).
    #[arg(long)]
    pub fail_fast: bool,
    /// Only show what would run, per point.
    #[arg(long)]
    pub plan: bool,
    /// Print one JSON object on stdout.
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub executor: super::executor::ExecutorArgs,
    #[command(flatten)]
    pub summary: SummaryArgs,
}

/// How a sweep's results are summarised and drawn (`sweep` only).
#[derive(clap::Args, Clone, Default)]
pub struct SummaryArgs {
    /// The point that relative figures refer to: NODE.PARAM=VALUE for any swept parameter
    /// (repeatable); the others take the pipeline's own value where the sweep has it, else
    /// their first value.
    #[arg(long = "reference", value_name = "NODE.PARAM=VALUE")]
    pub reference: Vec<String>,
    /// A resolution-like swept parameter whose two finest values are checked for
    /// convergence: NODE.PARAM (larger is finer) or NODE.PARAM:smaller. Kinds declare
    /// their own (render.views' `views`); this adds to them. Repeatable.
    #[arg(long = "resolution", value_name = "NODE.PARAM[:smaller]")]
    pub resolution: Vec<String>,
    /// Relative tolerance of the convergence check (0.01, the default: the metric changes
    /// by at most 1 % between the two finest values).
    #[arg(long, value_name = "RTOL")]
    pub converged_rtol: Option<f64>,
    /// Also draw each metric as its change, in %, from the reference point
    /// (`METRIC_relative.svg`).
    #[arg(long)]
    pub relative: bool,
}

/// The summary's settings in effect: the command line's where given, else the file's
/// `[sweep]` ones, else the defaults; each with where it came from, for messages.
struct Summary {
    reference: Vec<String>,
    resolution: Vec<String>,
    converged_rtol: f64,
    relative: bool,
    /// `--reference` or `[sweep] reference in FILE`.
    reference_origin: String,
    /// `--resolution` or `[sweep] resolution in FILE`.
    resolution_origin: String,
}

impl Summary {
    fn of(base: &Loaded, args: &SummaryArgs) -> Result<Summary, CliError> {
        let file = &base.pipeline.sweep_settings;
        let origin = |cli: bool, flag: &str, key: &str| {
            if cli {
                flag.to_string()
            } else {
                format!("[sweep] {key} in {}", base.pipeline.path.display())
            }
        };
        let pick = |cli: &Vec<String>, file: &Vec<String>| {
            if cli.is_empty() {
                file.clone()
            } else {
                cli.clone()
            }
        };
        let converged_rtol = args.converged_rtol.or(file.converged_rtol).unwrap_or(0.01);
        if !(converged_rtol.is_finite() && converged_rtol >= 0.0) {
            return Err(CliError::bad_input(format!(
                "error: --converged-rtol {converged_rtol}: not a relative tolerance (0.01 is 1 %)"
            )));
        }
        Ok(Summary {
            reference: pick(&args.reference, &file.reference),
            resolution: pick(&args.resolution, &file.resolution),
            converged_rtol,
            relative: args.relative || file.relative,
            reference_origin: origin(!args.reference.is_empty(), "--reference", "reference"),
            resolution_origin: origin(!args.resolution.is_empty(), "--resolution", "resolution"),
        })
    }
}

/// A sweep ready to run: its dimensions, metrics and merged graph, and how its results
/// will be summarised.
struct Prepared {
    base: Loaded,
    dims: Vec<SweepDim>,
    metrics: Vec<Metric>,
    sweep: SweepGraph,
    /// The dimensions as the plots and the summary describe them.
    described: Vec<Dimension>,
    /// The point relative figures refer to (an index into the sweep's points).
    reference: usize,
    /// The summary's settings.
    summary: Summary,
}

fn dims_of(base: &Loaded, args: &SweepArgs) -> Result<(Vec<SweepDim>, Vec<SweepDim>), CliError> {
    let p = &base.pipeline;
    if args.dims.is_empty() {
        return Ok(if p.sweep_settings.zip {
            (Vec::new(), p.sweep.clone())
        } else {
            (p.sweep.clone(), Vec::new())
        });
    }
    let registry = dragflow_nodes::registry();
    let mut diags = Vec::new();
    let mut parse = |args: &[String]| -> Vec<SweepDim> {
        args.iter()
            .filter_map(|a| match p.parse_dimension(&registry, a) {
                Ok(d) => Some(d),
                Err(d) => {
                    diags.extend(d);
                    None
                }
            })
            .collect()
    };
    let grid = parse(&args.dims.grid);
    let zip = parse(&args.dims.zip);
    if !diags.is_empty() {
        return Err(CliError::bad_input(render(&diags)));
    }
    Ok((grid, zip))
}

fn metrics_of(base: &Loaded, args: &SweepArgs) -> Result<Vec<Metric>, CliError> {
    let names = if args.metrics.is_empty() {
        &base.pipeline.sweep_settings.metrics
    } else {
        &args.metrics
    };
    let mut out = Vec::new();
    for n in names {
        let m = Metric::parse(n).map_err(|e| CliError::bad_input(format!("error: {e}")))?;
        if !base.pipeline.nodes.contains_key(&m.node) {
            let hint = dragflow_engine::diag::did_you_mean(
                &m.node,
                base.pipeline.nodes.keys().map(String::as_str),
            )
            .map(|h| format!("\n  = hint: {h}"))
            .unwrap_or_default();
            return Err(CliError::bad_input(format!(
                "error: metric `{n}`: no node `{}` in {}{hint}",
                m.node,
                base.pipeline.path.display()
            )));
        }
        out.push(m);
    }
    Ok(out)
}

fn prepare(path: &Path, sets: &[String], args: &SweepArgs) -> Result<Prepared, CliError> {
    let base = load(path, sets)?;
    let (grid, zip) = dims_of(&base, args)?;
    let metrics = metrics_of(&base, args)?;
    let points =
        sweep_points_of(&grid, &zip).map_err(|m| CliError::bad_input(format!("error: {m}")))?;
    if points.is_empty() {
        return Err(CliError::bad_input(format!(
            "error: {} has no [sweep] table and no --grid or --zip was given\n  = hint: e.g. dragflow sweep {} --grid track.threshold=30,40,50",
            path.display(),
            path.display()
        )));
    }
    let registry = dragflow_nodes::registry();
    let mut sets_parsed = Vec::new();
    for s in sets {
        sets_parsed
            .push(pipeline::parse_override(s).map_err(|d| CliError::bad_input(render(&[d])))?);
    }
    let mut graphs = Vec::with_capacity(points.len());
    for point in points {
        let mut overrides = sets_parsed.clone();
        overrides.extend(point.iter().cloned());
        let label = pipeline::Pipeline::sweep_label(&point);
        let at = |d: Vec<dragflow_engine::Diagnostic>| {
            CliError::bad_input(format!("sweep point {label}:\n{}", render(&d)))
        };
        let p = pipeline::load(path, &overrides, &registry).map_err(at)?;
        let graph = dragflow_engine::graph::build(&p, &registry).map_err(at)?;
        graphs.push(PointGraph {
            values: point
                .iter()
                .map(|o| (format!("{}.{}", o.target, o.param), o.value.to_json()))
                .collect(),
            graph,
        });
    }
    let mut dims = grid;
    dims.extend(zip);
    // Each names a column of the table: a name twice would only fail after the sweep.
    let mut seen = BTreeSet::new();
    for name in dims
        .iter()
        .map(SweepDim::name)
        .chain(metrics.iter().map(|m| m.name.clone()))
    {
        if !seen.insert(name.clone()) {
            return Err(CliError::bad_input(format!(
                "error: `{name}` is given twice (as a sweep dimension or metric)"
            )));
        }
    }
    let sweep = merge(graphs);
    let summary = Summary::of(&base, &args.summary)?;
    let described = dimensions(&base, &dims, &summary)?;
    let values: Vec<Vec<serde_json::Value>> = sweep
        .points
        .iter()
        .map(|p| p.values.iter().map(|(_, v)| v.clone()).collect())
        .collect();
    let reference = reference_point(&base, &dims, &summary, &values)?;
    Ok(Prepared {
        base,
        dims,
        metrics,
        sweep,
        described,
        reference,
        summary,
    })
}

/// Each point's status: `ok`, or the first of its instances that failed or was skipped.
fn point_status(sweep: &SweepGraph, records: &[NodeRecord], point: usize) -> String {
    let mine: BTreeSet<usize> = sweep.points[point].instances.values().copied().collect();
    for want in [Status::Failed, Status::Skipped] {
        if let Some(&i) = mine.iter().find(|&&i| records[i].status == want) {
            return format!("{}: {}", want.as_str(), records[i].id);
        }
    }
    "ok".into()
}

/// The tables (Parquet files) among an instance's outputs.
fn tables_of(
    store: &Store,
    outputs: &BTreeMap<String, Artifact>,
) -> Result<Vec<NamedTable>, String> {
    let mut out = Vec::new();
    for (port, a) in outputs {
        for rel in a.tree.files.keys() {
            let Some(stem) = rel.strip_suffix(".parquet") else {
                continue;
            };
            let bytes =
                dragflow_engine::context::read_file(store, a, rel).map_err(|e| e.message)?;
            let df = read_table(bytes, rel).map_err(|e| e.message)?;
            out.push(NamedTable {
                name: stem.to_string(),
                port: port.clone(),
                df,
            });
        }
    }
    Ok(out)
}

/// Reads every metric at every point; metric errors are collected, once each.
fn point_rows(
    store: &Store,
    prep: &Prepared,
    records: &[NodeRecord],
    outputs: &[Option<BTreeMap<String, Artifact>>],
    errors: &mut BTreeSet<String>,
) -> Vec<PointRow> {
    let sweep = &prep.sweep;
    let mut cache: HashMap<usize, Vec<NamedTable>> = HashMap::new();
    let mut rows = Vec::new();
    for (pi, point) in sweep.points.iter().enumerate() {
        let status = point_status(sweep, records, pi);
        let mut metrics = Vec::new();
        for m in &prep.metrics {
            let instances: Vec<usize> = point
                .instances
                .values()
                .copied()
                .filter(|&i| sweep.graph.instances[i].node == m.node)
                .collect();
            let mut tables = Vec::new();
            let mut complete = true;
            for i in instances {
                let Some(outs) = outputs[i].as_ref() else {
                    complete = false;
                    continue;
                };
                if let std::collections::hash_map::Entry::Vacant(e) = cache.entry(i) {
                    match tables_of(store, outs) {
                        Ok(t) => {
                            e.insert(t);
                        }
                        Err(msg) => {
                            errors.insert(format!("metric `{}`: {}: {msg}", m.name, records[i].id));
                            complete = false;
                            continue;
                        }
                    }
                }
                tables.extend(cache[&i].iter().cloned());
            }
            if !complete {
                metrics.push(None);
                continue;
            }
            match m.values(&tables) {
                Ok(v) => metrics.push(Some(v)),
                Err(e) => {
                    errors.insert(e);
                    metrics.push(None);
                }
            }
        }
        rows.push(PointRow {
            values: point.values.iter().map(|(_, v)| v.clone()).collect(),
            status,
            metrics,
        });
    }
    rows
}

fn file_name_of(metric: &str) -> String {
    metric
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '_' || c == '-' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

/// The sweep's results folder: `--out`, else `<pipeline file>.sweep/` beside it.
fn out_dir(path: &Path, args: &SweepArgs) -> PathBuf {
    args.out.clone().unwrap_or_else(|| {
        let name = path
            .file_name()
            .map(|n| n.to_string_lossy().to_string())
            .unwrap_or_default();
        path.with_file_name(format!("{name}.sweep"))
    })
}

/// The kind's spec of parameter `param` of node `target`, if the node exists.
fn param_spec(
    registry: &dragflow_engine::Registry,
    base: &Loaded,
    target: &str,
    param: &str,
) -> Option<dragflow_engine::ParamSpec> {
    let decl = base.pipeline.nodes.get(target)?;
    let kind = registry.get(&decl.kind)?;
    kind.spec().params.iter().find(|p| p.name == param).cloned()
}

/// The swept parameters with their axis titles and, for resolution-like ones, which way
/// is finer (the kind's declaration, or `--resolution`).
fn dimensions(
    base: &Loaded,
    dims: &[SweepDim],
    args: &Summary,
) -> Result<Vec<Dimension>, CliError> {
    let names: Vec<String> = dims.iter().map(SweepDim::name).collect();
    let mut declared: BTreeMap<String, Finer> = BTreeMap::new();
    for r in &args.resolution {
        let (name, finer) = match r.rsplit_once(':') {
            Some((n, "smaller")) => (n, Finer::Smaller),
            Some((n, "larger")) => (n, Finer::Larger),
            Some((_, other)) => {
                return Err(CliError::bad_input(format!(
                    "error: {} {r}: `{other}` is not `larger` or `smaller`",
                    args.resolution_origin
                )));
            }
            None => (r.as_str(), Finer::Larger),
        };
        if !names.iter().any(|n| n == name) {
            return Err(CliError::bad_input(format!(
                "error: {} {r}: `{name}` is not swept (swept: {})",
                args.resolution_origin,
                names.join(", ")
            )));
        }
        declared.insert(name.to_string(), finer);
    }
    let registry = dragflow_nodes::registry();
    Ok(dims
        .iter()
        .map(|d| {
            let name = d.name();
            let spec = param_spec(&registry, base, &d.target, &d.param);
            Dimension {
                label: param_label(&name, spec.as_ref(), 72),
                resolution: declared
                    .get(&name)
                    .copied()
                    .or(spec.and_then(|s| s.resolution)),
                name,
            }
        })
        .collect())
}

/// The pipeline's own value of a swept parameter (without the sweep's overrides).
fn base_value(base: &Loaded, dim: &SweepDim) -> Option<serde_json::Value> {
    if dim.target == "params" {
        return base.pipeline.params.get(&dim.param).cloned();
    }
    let first = *base.graph.by_node.get(&dim.target)?.first()?;
    base.graph.instances[first].params.get(&dim.param).cloned()
}

/// The reference point among the points (`values`: each one's swept values): the first
/// with the `--reference` values and the pipeline's own values where the sweep has them;
/// where those do not occur together (a zipped sweep), the first with the given ones;
/// else the first point. Checked before anything runs.
fn reference_point(
    base: &Loaded,
    dims: &[SweepDim],
    args: &Summary,
    values: &[Vec<serde_json::Value>],
) -> Result<usize, CliError> {
    let mut wanted: Vec<Option<serde_json::Value>> = vec![None; dims.len()];
    for r in &args.reference {
        let bad = |why: String| {
            CliError::bad_input(format!("error: {} {r}: {why}", args.reference_origin))
        };
        let (name, text) = r
            .split_once('=')
            .ok_or_else(|| bad("not NODE.PARAM=VALUE".into()))?;
        let d = dims
            .iter()
            .position(|d| d.name() == name.trim())
            .ok_or_else(|| bad(format!("`{name}` is not swept")))?;
        let text = text.trim();
        let value = values
            .iter()
            .map(|p| &p[d])
            .find(|v| {
                dragflow_engine::sweep::value_text(v) == text
                    || text
                        .parse::<f64>()
                        .ok()
                        .zip(v.as_f64())
                        .is_some_and(|(a, b)| a == b)
            })
            .cloned()
            .ok_or_else(|| {
                bad(format!(
                    "`{text}` is not one of the swept values of `{name}`"
                ))
            })?;
        wanted[d] = Some(value);
    }
    let given = find_point(values, &wanted);
    if !args.reference.is_empty() && given.is_none() {
        return Err(CliError::bad_input(format!(
            "error: {} {}: no point of the sweep has these values together",
            args.reference_origin,
            args.reference.join(", ")
        )));
    }
    for (d, dim) in dims.iter().enumerate() {
        if wanted[d].is_none()
            && let Some(v) = base_value(base, dim)
            && values.iter().any(|p| same_value(&p[d], &v))
        {
            wanted[d] = Some(v);
        }
    }
    Ok(find_point(values, &wanted).or(given).unwrap_or(0))
}

/// One point in `points.json`.
#[derive(Serialize)]
struct PointJson<'a> {
    point: usize,
    label: &'a str,
    status: &'a str,
    /// The point's instance id -> its id in the merged graph (its run record).
    instances: BTreeMap<&'a str, &'a str>,
}

/// Writes the table, the plots, the sensitivity summary, the page and `points.json`;
/// returns the table and the summary.
fn write_results(
    prep: &Prepared,
    dir: &Path,
    rows: &[PointRow],
) -> Result<(polars::prelude::DataFrame, String), CliError> {
    let dims: Vec<String> = prep.dims.iter().map(SweepDim::name).collect();
    let metric_names: Vec<String> = prep.metrics.iter().map(|m| m.name.clone()).collect();
    let mut df = sweep_table(&dims, &metric_names, rows).map_err(CliError::failed)?;
    let io = |e: String| {
        CliError::failed(format!(
            "error: writing the sweep's results to {}: {e}",
            dir.display()
        ))
    };
    std::fs::create_dir_all(dir).map_err(|e| io(e.to_string()))?;
    write_table(&mut df, &dir.join("sweep.parquet")).map_err(|e| io(e.message))?;
    write_csv(&mut df, &dir.join("sweep.csv")).map_err(|e| io(e.message))?;
    let args = &prep.summary;
    let results = SweepResults {
        dims: &prep.described,
        metrics: &prep.metrics,
        points: rows,
        reference: prep.reference,
    };
    let mut plots = Vec::new();
    for (k, m) in prep.metrics.iter().enumerate() {
        for relative in [false, true] {
            if relative && !args.relative {
                continue;
            }
            let Some(svg) = metric_plot(&results, k, relative) else {
                continue;
            };
            let file = format!(
                "{}{}.svg",
                file_name_of(&m.name),
                if relative { "_relative" } else { "" }
            );
            dragflow_cache::write_new(&dir.join(&file), svg.as_bytes())
                .map_err(|e| io(e.to_string()))?;
            plots.push(PagePlot {
                caption: if relative {
                    format!("{}: change from the reference point ({file})", m.name)
                } else {
                    format!("{} ({file})", m.name)
                },
                svg,
            });
        }
    }
    let summary: Vec<SensitivityRow> = sensitivity(&results, args.converged_rtol);
    let mut table = sensitivity_table(&summary).map_err(CliError::failed)?;
    write_csv(&mut table, &dir.join("sensitivity.csv")).map_err(|e| io(e.message))?;
    let title = format!("Sweep of {}", prep.base.pipeline.path.display());
    let page = sweep_page(&title, &results, &summary, args.converged_rtol, &plots);
    dragflow_cache::write_new(&dir.join("report.html"), page.as_bytes())
        .map_err(|e| io(e.to_string()))?;
    let text = summary_text(&results, &summary);
    let sweep = &prep.sweep;
    let points: Vec<PointJson> = sweep
        .points
        .iter()
        .zip(rows)
        .enumerate()
        .map(|(i, (p, r))| PointJson {
            point: i,
            label: &p.label,
            status: &r.status,
            instances: p
                .instances
                .iter()
                .map(|(id, &m)| (id.as_str(), sweep.graph.instances[m].id.as_str()))
                .collect(),
        })
        .collect();
    super::write_json(&dir.join("points.json"), &points)?;
    Ok((df, text))
}

/// The `--json` of a sweep: the instances (as for `run`) and the points.
#[derive(Serialize)]
struct JsonSweep<'a> {
    pipeline: String,
    nodes: Vec<super::run::JsonNode<'a>>,
    points: Vec<JsonPoint<'a>>,
}

#[derive(Serialize)]
struct JsonPoint<'a> {
    label: &'a str,
    status: String,
    /// Instances of the point that other points share.
    shared: usize,
    instances: usize,
}

fn json_points<'a>(sweep: &'a SweepGraph, records: &[NodeRecord]) -> Vec<JsonPoint<'a>> {
    (0..sweep.points.len())
        .map(|pi| {
            let p = &sweep.points[pi];
            let mine: BTreeSet<usize> = p.instances.values().copied().collect();
            JsonPoint {
                label: &p.label,
                status: point_status(sweep, records, pi),
                shared: mine.iter().filter(|&&i| sweep.users[i].len() > 1).count(),
                instances: mine.len(),
            }
        })
        .collect()
}

/// `dragflow sweep`.
pub fn sweep(ctx: &Ctx, path: &Path, sets: &[String], args: SweepArgs) -> CmdResult {
    let prep = prepare(path, sets, &args)?;
    if args.plan {
        return plan(ctx, path, &prep, args.json);
    }
    let graph = &prep.sweep.graph;
    let store = open_store(ctx, Some(path))?;
    let _guard = super::hold_for_run(&store)?;
    let abs = &prep.base.pipeline.abs_path;
    let latest = record::read_latest(&store, &record::latest_key(abs, RunCommand::Sweep));
    let quiet = ctx.quiet || args.json;
    let observer = Arc::new(CliObserver::new(graph.instances.len(), quiet));
    let executor = super::executor::choose(
        ctx,
        &prep.base,
        &store,
        args.jobs.unwrap_or(0),
        observer.clone(),
        &args.executor,
    )?;
    let t0 = Instant::now();
    let started_unix = super::run::now_unix();
    let outcome = execute(
        graph,
        &prep.base.pipeline.base_dir,
        &latest,
        &RunOptions {
            force: BTreeSet::new(),
            keep_going: !args.fail_fast,
        },
        executor.executor(),
        observer.as_ref(),
    );
    let commit_errors = executor.finish(ctx.quiet);
    observer.finish();
    let seconds = t0.elapsed().as_secs_f64();
    super::run::record_run(
        &store,
        RunCommand::Sweep,
        &prep.base,
        started_unix,
        seconds,
        &outcome.records,
        &commit_errors,
    );
    let mut metric_errors = BTreeSet::new();
    let rows = point_rows(
        &store,
        &prep,
        &outcome.records,
        &outcome.outputs,
        &mut metric_errors,
    );
    let dir = out_dir(path, &args);
    let (df, summary) = write_results(&prep, &dir, &rows)?;
    for e in &metric_errors {
        eprintln!("error: {e}");
    }
    let failed_points = rows.iter().filter(|r| r.status != "ok").count();
    if args.json {
        let report = JsonSweep {
            pipeline: prep.base.pipeline.path.display().to_string(),
            nodes: outcome
                .records
                .iter()
                .map(super::run::JsonNode::of)
                .collect(),
            points: json_points(&prep.sweep, &outcome.records),
        };
        println!("{}", serde_json::to_string(&report).unwrap_or_default());
    } else if !ctx.quiet {
        println!("{df}");
        print!("{summary}");
        let shared = prep.sweep.users.iter().filter(|u| u.len() > 1).count();
        eprintln!(
            "{} points ({} failed): {}; {shared} instance(s) shared between points",
            rows.len(),
            failed_points,
            super::run::summary(&outcome.records, seconds)
        );
        eprintln!("wrote {}", dir.display());
    }
    let failed =
        !outcome.errors.is_empty() || !commit_errors.is_empty() || !metric_errors.is_empty();
    Ok(if failed { EXIT_FAILED } else { 0 })
}

/// `sweep --plan` / `plan --sweep`: per point, what would run and what is shared.
fn plan(ctx: &Ctx, path: &Path, prep: &Prepared, json: bool) -> CmdResult {
    let store = open_store(ctx, Some(path))?;
    let abs = &prep.base.pipeline.abs_path;
    let latest = record::read_latest(&store, &record::latest_key(abs, RunCommand::Sweep));
    let sweep = &prep.sweep;
    let records = dragflow_engine::run::plan(
        &sweep.graph,
        &store,
        &prep.base.pipeline.base_dir,
        &latest,
        &BTreeSet::new(),
    );
    if json {
        let report = JsonSweep {
            pipeline: prep.base.pipeline.path.display().to_string(),
            nodes: records.iter().map(super::run::JsonNode::of).collect(),
            points: json_points(sweep, &records),
        };
        println!("{}", serde_json::to_string(&report).unwrap_or_default());
        return Ok(0);
    }
    for (pi, p) in sweep.points.iter().enumerate() {
        let mine: BTreeSet<usize> = p.instances.values().copied().collect();
        let run: Vec<usize> = mine
            .iter()
            .copied()
            .filter(|&i| records[i].status != Status::Cached)
            .collect();
        println!(
            "point {pi}  {}: {} of {} instances would run, {} cached",
            p.label,
            run.len(),
            mine.len(),
            mine.len() - run.len()
        );
        for i in run {
            let shared = if sweep.users[i].len() > 1 {
                format!(" (shared by {} points, runs once)", sweep.users[i].len())
            } else {
                String::new()
            };
            println!(
                "  {:<10} {:<40} {}{shared}",
                records[i].status.as_str(),
                records[i].id,
                records[i].reason
            );
        }
    }
    let would = records
        .iter()
        .filter(|r| r.status != Status::Cached)
        .count();
    let separate: usize = sweep
        .points
        .iter()
        .map(|p| {
            p.instances
                .values()
                .collect::<BTreeSet<_>>()
                .iter()
                .filter(|&&&i| records[i].status != Status::Cached)
                .count()
        })
        .sum();
    println!(
        "{} points: {would} of {} distinct instances would run ({separate} if each point ran on its own), {} cached",
        sweep.points.len(),
        records.len(),
        records.len() - would
    );
    Ok(0)
}
