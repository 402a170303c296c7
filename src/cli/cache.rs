//! `dragflow cache verify|gc|du`.

use std::collections::BTreeSet;
use std::path::Path;

use dragflow_cache::Hash;
use dragflow_engine::record;

use dragflow_nodes::artifacts::human;

use super::{CliError, CmdResult, Ctx, open_store};

/// `dragflow cache`.
#[derive(clap::Subcommand)]
pub enum CacheCmd {
    /// Rehash every object; remove corrupt ones and the entries that need them.
    Verify {
        /// Use the cache beside this pipeline file.
        pipeline: Option<std::path::PathBuf>,
    },
    /// Remove everything the last N runs and the registered lockfiles do not reference.
    Gc {
        /// Use the cache beside this pipeline file.
        pipeline: Option<std::path::PathBuf>,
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
        pipeline: Option<std::path::PathBuf>,
    },
}

impl CacheCmd {
    /// Runs the command.
    pub fn exec(self, ctx: &Ctx) -> CmdResult {
        match self {
            CacheCmd::Verify { pipeline } => verify(ctx, pipeline.as_deref()),
            CacheCmd::Gc {
                pipeline,
                keep_runs,
                dry_run,
            } => gc(ctx, pipeline.as_deref(), keep_runs, dry_run),
            CacheCmd::Du { pipeline } => du(ctx, pipeline.as_deref()),
        }
    }
}

/// `dragflow cache verify`.
pub fn verify(ctx: &Ctx, pipeline: Option<&Path>) -> CmdResult {
    let store = open_store(ctx, pipeline)?;
    let r = store
        .verify()
        .map_err(|e| CliError::failed(format!("error: {e}")))?;
    println!(
        "checked {} objects and {} action entries in {}",
        r.objects_checked,
        r.actions_checked,
        store.root().display()
    );
    for h in &r.corrupt_objects {
        println!("  corrupt object {h} (removed)");
    }
    for k in &r.broken_actions {
        println!("  entry {k} needed a missing or corrupt object (removed; it will be recomputed)");
    }
    if r.corrupt_objects.is_empty() && r.broken_actions.is_empty() {
        println!("all good");
        Ok(0)
    } else {
        Ok(super::EXIT_FAILED)
    }
}

/// Keys referenced by registered lockfiles that still exist.
fn lockfile_keys(store: &dragflow_cache::Store) -> BTreeSet<Hash> {
    let mut keys = BTreeSet::new();
    let Ok(rd) = std::fs::read_dir(store.roots_dir()) else {
        return keys;
    };
    for root in rd.flatten() {
        // Roots are written by anyone who shares the cache: read with a limit.
        let limit = dragflow_engine::bounded::RECORD_LIMIT;
        let Ok(target) = dragflow_engine::bounded::read_text(&root.path(), 64 << 10) else {
            continue;
        };
        let text = match dragflow_engine::bounded::read_text(Path::new(target.trim()), limit) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                // The lockfile is gone: it no longer holds anything alive.
                let _ = std::fs::remove_file(root.path());
                continue;
            }
            Err(_) => continue,
        };
        let Ok(v) = serde_json::from_str::<serde_json::Value>(&text) else {
            continue;
        };
        if let Some(nodes) = v.get("nodes").and_then(|n| n.as_object()) {
            for n in nodes.values() {
                if let Some(k) = n
                    .get("key")
                    .and_then(|k| k.as_str())
                    .and_then(|k| k.parse().ok())
                {
                    keys.insert(k);
                }
            }
        }
    }
    keys
}

/// `dragflow cache gc`.
pub fn gc(ctx: &Ctx, pipeline: Option<&Path>, keep_runs: usize, dry_run: bool) -> CmdResult {
    let store = open_store(ctx, pipeline)?;
    // The store alone first, then what to keep: a run that ends while this waits has
    // written its record by then, so its results are kept.
    let guard = store
        .gc_guard(&mut || {
            eprintln!(
                "waiting: runs are using {}; the collection starts when they end (Ctrl-C to give up: nothing is deleted before then)",
                store.root().display()
            )
        })
        .map_err(|e| CliError::failed(format!("error: {e}")))?;
    let records = record::list_records(&store);
    let split = records.len().saturating_sub(keep_runs);
    let (old, recent) = records.split_at(split);
    let mut keep: BTreeSet<Hash> = lockfile_keys(&store);
    for path in recent {
        if let Some(r) = record::read_record(path) {
            keep.extend(r.nodes.iter().filter_map(|n| n.key));
        }
    }
    let report = store
        .gc(&guard, &keep, dry_run)
        .map_err(|e| CliError::failed(format!("error: {e}")))?;
    if !dry_run {
        for p in old {
            let _ = std::fs::remove_file(p);
        }
    }
    let verb = if dry_run { "would remove" } else { "removed" };
    println!(
        "{verb} {} action entries and {} objects ({}), and {} old run records; kept {} entries and {} objects",
        report.actions_removed,
        report.objects_removed,
        human(report.bytes_freed),
        old.len(),
        report.actions_kept,
        report.objects_kept
    );
    Ok(0)
}

/// `dragflow cache du`.
pub fn du(ctx: &Ctx, pipeline: Option<&Path>) -> CmdResult {
    let store = open_store(ctx, pipeline)?;
    let r = store.du();
    println!("{}", store.root().display());
    for (name, (n, b)) in [
        ("objects", r.objects),
        ("actions", r.actions),
        ("stat cache", r.stat),
        ("run records", r.runs),
        ("scratch", r.tmp),
    ] {
        println!("  {name:<12} {n:>8} files  {:>10}", human(b));
    }
    println!(
        "  {:<12} {:>8}        {:>10}",
        "total",
        "",
        human(r.total_bytes())
    );
    Ok(0)
}
