//! `dragflow verify`: recompute a locked pipeline from nothing and compare every output
//! with the lockfile.
//!
//! The inputs come first: the pipeline's own files, its manifests and every external
//! input file must hash as the lockfile says, or nothing is recomputed. Then every
//! instance runs in a fresh temporary cache (the pipeline's cache is not read), and each
//! output is bit-identical, within the tolerance its kind declares for other machines
//! (compared number by number against the original, from the bundle or the pipeline's
//! cache), or it differs.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use dragflow_cache::{Hash, Store};
use dragflow_engine::confine::confined;
use dragflow_engine::record::NodeRecord;
use dragflow_engine::run::{LocalExecutor, RunOptions, execute};
use dragflow_engine::{Artifact, Tolerance};
use dragflow_nodes::compare::{FileComparison, compare_file};

use super::lock::{lockfile_path, read_lock};
use super::observer::CliObserver;
use super::{CliError, CmdResult, Ctx, EXIT_FAILED, cache_dir};

/// `dragflow verify`.
#[derive(clap::Args)]
pub struct VerifyCmd {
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
}

impl VerifyCmd {
    /// Runs the command.
    pub fn exec(self, ctx: &Ctx) -> CmdResult {
        let tolerance = super::tolerances::checked(self.rtol, self.atol)?;
        let args = VerifyArgs {
            jobs: self.jobs,
            tolerance,
            keep_cache: self.keep_cache,
        };
        verify(ctx, &self.target, args)
    }
}

/// Options of `verify`.
pub struct VerifyArgs {
    /// `-j`.
    pub jobs: Option<usize>,
    /// `--rtol`/`--atol`: allowed besides the kinds' own tolerances.
    pub tolerance: Tolerance,
    /// `--keep-cache DIR`: recompute into this directory and keep it.
    pub keep_cache: Option<PathBuf>,
}

/// What `verify` was pointed at.
pub struct Target {
    /// The pipeline file.
    pub pipeline: PathBuf,
    /// Its lockfile.
    pub lockfile: PathBuf,
    /// The bundle's root, when verifying an exported bundle.
    pub bundle: Option<PathBuf>,
}

/// Resolves a pipeline file, a lockfile or a bundle directory.
pub fn resolve(target: &Path) -> Result<Target, CliError> {
    if target.is_dir() {
        let info = target.join(dragflow_engine::bundle::BUNDLE_FILE);
        let text = super::read_shared_text(&info).map_err(|_| {
            CliError::bad_input(format!(
                "error: {} is a directory but not a dragflow bundle (no {})",
                target.display(),
                dragflow_engine::bundle::BUNDLE_FILE
            ))
        })?;
        let b: dragflow_engine::bundle::BundleInfo = serde_json::from_str(&text)
            .map_err(|e| CliError::bad_input(format!("error: {}: {e}", info.display())))?;
        // A bundle is someone else's: the files it names must be inside it.
        let inside = |rel: &str| {
            confined(target, rel)
                .map_err(|e| CliError::bad_input(format!("error: {}: {e}", info.display())))
        };
        return Ok(Target {
            pipeline: inside(&b.pipeline)?,
            lockfile: inside(&b.lockfile)?,
            bundle: Some(target.to_path_buf()),
        });
    }
    let name = target.to_string_lossy();
    if let Some(pipeline) = name.strip_suffix(".lock.json") {
        let lock = read_lock(target)?;
        let pipeline = if lock.file.is_empty() {
            PathBuf::from(pipeline)
        } else {
            target.with_file_name(&lock.file)
        };
        return Ok(Target {
            pipeline,
            lockfile: target.to_path_buf(),
            bundle: None,
        });
    }
    Ok(Target {
        pipeline: target.to_path_buf(),
        lockfile: lockfile_path(target),
        bundle: None,
    })
}

/// Where the original outputs can be read for a numeric comparison: the bundle's
/// results, then the pipeline's cache.
pub struct Originals {
    bundle: Option<PathBuf>,
    /// The bundle's record of each exported output's files.
    bundle_files: BTreeMap<String, Vec<String>>,
    store: Option<Store>,
}

impl Originals {
    /// For a target: its bundle and the cache beside the pipeline (or `--cache`).
    pub fn new(ctx: &Ctx, target: &Target) -> Originals {
        let dir = cache_dir(ctx, Some(&target.pipeline));
        Originals::at(target.bundle.clone(), Some(&dir))
    }

    /// A bundle's results (if any), then the cache in `cache` (if there is one).
    pub fn at(bundle: Option<PathBuf>, cache: Option<&Path>) -> Originals {
        let bundle_files = bundle
            .as_ref()
            .and_then(|b| {
                super::read_shared_text(&b.join(dragflow_engine::bundle::BUNDLE_FILE)).ok()
            })
            .and_then(|t| serde_json::from_str::<dragflow_engine::bundle::BundleInfo>(&t).ok())
            .map(|info| info.outputs)
            .unwrap_or_default();
        Originals {
            bundle,
            bundle_files,
            store: cache
                .filter(|c| c.is_dir())
                .and_then(|c| Store::open(c).ok()),
        }
    }

    /// The files of tree `tree` (from the cache), if it is there.
    pub fn tree(&self, tree: &Hash) -> Option<dragflow_cache::Tree> {
        self.store.as_ref()?.read_tree(tree).ok()
    }

    /// The files of an output: its tree's, or those the bundle exported of it.
    pub fn files(&self, instance: &str, port: &str, tree: &Hash) -> Option<Vec<String>> {
        if let Some(t) = self.tree(tree) {
            return Some(t.files.keys().cloned().collect());
        }
        self.bundle_files
            .get(&dragflow_engine::bundle::output_key(instance, port))
            .cloned()
    }

    /// The original bytes of `rel` in output `port` of `instance`, tree `tree`.
    pub fn file(&self, instance: &str, port: &str, tree: &Hash, rel: &str) -> Option<Vec<u8>> {
        if let Some(b) = &self.bundle {
            // Names from the bundle's own files: inside its results, or not read.
            let inside = format!(
                "{}/{port}/{rel}",
                dragflow_engine::bundle::instance_dir(instance)
            );
            if let Ok(p) = confined(&b.join(dragflow_engine::bundle::RESULTS_DIR), &inside)
                && let Ok(bytes) = std::fs::read(p)
            {
                return Some(bytes);
            }
        }
        let store = self.store.as_ref()?;
        let t = store.read_tree(tree).ok()?;
        let a = Artifact::stored(t);
        dragflow_engine::context::read_file(store, &a, rel).ok()
    }
}

/// The verdict on one output.
enum Verdict {
    Identical,
    Within(Vec<FileComparison>),
    Differs(Vec<String>),
}

/// Compares a recomputed output with the lockfile's, file by file.
fn judge(
    store: &Store,
    originals: &Originals,
    instance: &str,
    port: &str,
    want: &Hash,
    now: &Artifact,
    tolerance: Option<Tolerance>,
) -> Verdict {
    if &now.hash == want {
        return Verdict::Identical;
    }
    let Some(tol) = tolerance else {
        // Name the files that differ where the original tree is at hand.
        let files = originals
            .tree(want)
            .map(|t| {
                let mut differ: Vec<&str> = now
                    .tree
                    .files
                    .iter()
                    .filter(|(rel, e)| t.files.get(*rel).is_none_or(|o| o.hash != e.hash))
                    .map(|(rel, _)| rel.as_str())
                    .collect();
                differ.extend(
                    t.files
                        .keys()
                        .filter(|r| !now.tree.files.contains_key(*r))
                        .map(String::as_str),
                );
                format!(": {}", differ.join(", "))
            })
            .unwrap_or_default();
        return Verdict::Differs(vec![format!(
            "{} in the lockfile, {} now (bit-identical expected: no tolerance applies){files}",
            want.short(),
            now.hash.short()
        )]);
    };
    let mut comparisons = Vec::new();
    let mut problems = Vec::new();
    let tree_then = originals
        .store
        .as_ref()
        .and_then(|s| s.read_tree(want).ok());
    for (rel, entry) in &now.tree.files {
        if let Some(t) = &tree_then
            && t.files.get(rel).is_some_and(|e| e.hash == entry.hash)
        {
            continue;
        }
        let Ok(bytes_now) = dragflow_engine::context::read_file(store, now, rel) else {
            problems.push(format!("{rel}: cannot read the recomputed file"));
            continue;
        };
        let Some(bytes_then) = originals.file(instance, port, want, rel) else {
            problems.push(format!(
                "{rel}: differs, and the original is not available to compare within rtol {:e} (verify an exported bundle, or keep the pipeline's cache)",
                tol.rtol
            ));
            continue;
        };
        if bytes_now == bytes_then {
            continue;
        }
        let c = compare_file(rel, &bytes_now, &bytes_then, &|_| tol);
        if c.within() {
            comparisons.push(c);
        } else {
            problems.extend(c.describe());
        }
    }
    for rel in originals
        .files(instance, port, want)
        .unwrap_or_default()
        .iter()
        .filter(|r| !now.tree.files.contains_key(*r))
    {
        problems.push(format!("{rel}: in the original, not recomputed"));
    }
    if problems.is_empty() {
        Verdict::Within(comparisons)
    } else {
        Verdict::Differs(problems)
    }
}

fn max_rel(c: &[FileComparison]) -> f64 {
    c.iter()
        .flat_map(|f| f.columns.iter().map(|c| c.max_rel))
        .fold(0.0, f64::max)
}

/// `dragflow verify`.
pub fn verify(ctx: &Ctx, target: &Path, args: VerifyArgs) -> CmdResult {
    let t = resolve(target)?;
    let lock = read_lock(&t.lockfile)?;
    let base = t
        .pipeline
        .canonicalize()
        .ok()
        .and_then(|p| p.parent().map(Path::to_path_buf))
        .unwrap_or_else(|| PathBuf::from("."));
    let quiet = ctx.quiet;
    let say = |s: String| {
        if !quiet {
            println!("{s}");
        }
    };
    say(format!(
        "verify {} (pipeline `{}`, locked by {})",
        t.lockfile.display(),
        lock.pipeline,
        lock.program.describe()
    ));
    let problems = lock.input_problems(&base, t.bundle.is_some());
    if !problems.is_empty() {
        return Err(CliError::failed(format!(
            "error: the inputs differ from the lockfile; nothing was recomputed:\n  {}",
            problems.join("\n  ")
        )));
    }
    let n_inputs: usize = lock.inputs.values().map(BTreeMap::len).sum();
    say(format!(
        "inputs: {} pipeline file(s) and {n_inputs} input file(s) as locked",
        lock.sources.len()
    ));
    let l = super::load(&t.pipeline, &lock.overrides)?;
    let (scratch, _private) = match &args.keep_cache {
        // A cache with results in it would turn the recomputation into lookups.
        Some(d) if std::fs::read_dir(d).is_ok_and(|mut e| e.next().is_some()) => {
            return Err(CliError::bad_input(format!(
                "error: --keep-cache {}: the folder is not empty; verify recomputes into an empty one",
                d.display()
            )));
        }
        Some(d) => (d.clone(), None),
        // A private directory (0700) under a random name made exclusively: a cache
        // someone prepared at a predictable name in /tmp would be opened as it is and
        // its entries trusted. Removed on every way out.
        None => {
            let private = tempfile::Builder::new()
                .prefix("dragflow-verify-")
                .tempdir()
                .map_err(|e| {
                    CliError::failed(format!(
                        "error: cannot create a private temporary cache in {}: {e}",
                        std::env::temp_dir().display()
                    ))
                })?;
            (private.path().to_path_buf(), Some(private))
        }
    };
    let store = Store::open(&scratch).map_err(|e| {
        CliError::failed(format!("error: cannot create {}: {e}", scratch.display()))
    })?;
    say(format!(
        "recomputing {} instances from nothing in {}",
        l.graph.instances.len(),
        scratch.display()
    ));
    let observer = Arc::new(CliObserver::new(l.graph.instances.len(), true));
    let executor = LocalExecutor::new(args.jobs.unwrap_or(0), store.clone(), observer.clone())
        .map_err(CliError::failed)?;
    let outcome = execute(
        &l.graph,
        &l.pipeline.base_dir,
        &BTreeMap::new(),
        &RunOptions::default(),
        &executor,
        observer.as_ref(),
    );
    let commit_errors = executor.finish();
    observer.finish();
    let originals = Originals::new(ctx, &t);
    let registry = dragflow_nodes::registry();
    let (mut identical, mut within, mut differ) = (0usize, 0usize, Vec::new());
    for (i, r) in outcome.records.iter().enumerate() {
        let Some(locked) = lock.nodes.get(&r.id) else {
            differ.push(format!("{}: not in the lockfile", r.id));
            continue;
        };
        let Some(outs) = outcome.outputs[i].as_ref() else {
            differ.push(format!("{}: {} ({})", r.id, r.status.as_str(), r.reason));
            continue;
        };
        let declared = registry.get(&r.kind).and_then(|k| k.tolerance());
        let tolerance = match declared {
            Some(d) => Some(d.max(args.tolerance)),
            None if args.tolerance != Tolerance::default() => Some(args.tolerance),
            None => None,
        };
        let mut node_ok = true;
        let mut node_within = false;
        for (port, want) in &locked.outputs {
            let Some(now) = outs.get(port) else {
                differ.push(format!("{}.{port}: not produced now", r.id));
                node_ok = false;
                continue;
            };
            match judge(&store, &originals, &r.id, port, want, now, tolerance) {
                Verdict::Identical => {}
                Verdict::Within(c) => {
                    node_within = true;
                    let by = match declared {
                        Some(d) if d.rtol >= args.tolerance.rtol => {
                            format!("{} declares rtol {:e}", r.kind, d.rtol)
                        }
                        _ => format!("--rtol {:e}", args.tolerance.rtol),
                    };
                    say(format!(
                        "  within tolerance  {}.{port}: max rel {:.2e} ({by})",
                        r.id,
                        max_rel(&c)
                    ));
                }
                Verdict::Differs(why) => {
                    node_ok = false;
                    for w in why {
                        differ.push(format!("{}.{port}: {w}", r.id));
                    }
                }
            }
        }
        if node_ok && node_within {
            within += 1;
        } else if node_ok {
            identical += 1;
        }
    }
    for id in lock.nodes.keys() {
        if !outcome.records.iter().any(|r: &NodeRecord| &r.id == id) {
            differ.push(format!("{id}: in the lockfile, not in the pipeline"));
        }
    }
    for e in &commit_errors {
        differ.push(format!("storing a result: {e}"));
    }
    let total = outcome.records.len();
    if differ.is_empty() {
        say(format!(
            "verified: {identical} of {total} instances bit-identical, {within} within tolerance"
        ));
        Ok(0)
    } else {
        eprintln!(
            "error: {} output(s) differ from the lockfile:",
            differ.len()
        );
        for d in &differ {
            eprintln!("  {d}");
        }
        eprintln!("{identical} of {total} instances bit-identical, {within} within tolerance");
        Ok(EXIT_FAILED)
    }
}
