//! `dragflow export`: a publication bundle, one folder and its `.tar.gz`, in the layout
//! of `dragflow_engine::bundle` (which holds the README, manifest and archive writers):
//! the pipeline's files and inputs from the lockfile, the final results exported from
//! the cache, all built in a private folder and renamed into place.

use std::collections::BTreeMap;
use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};

use dragflow_engine::Artifact;
use dragflow_engine::bundle::{
    self, BUNDLE_FILE, BundleInfo, MANIFEST_FILE, PIPELINE_DIR, RESULTS_DIR, instance_dir,
    output_key,
};

use super::lock::{lock_of, write_lock};
use super::{CliError, CmdResult, Ctx, load};

/// `dragflow export`.
#[derive(clap::Args)]
pub struct ExportCmd {
    #[command(flatten)]
    p: super::args::PipelineArgs,
    #[command(flatten)]
    args: ExportArgs,
}

impl ExportCmd {
    /// Runs the command.
    pub fn exec(self, ctx: &Ctx) -> CmdResult {
        export(ctx, &self.p.pipeline, &self.p.set, self.args)
    }
}

/// Options of `export`.
#[derive(clap::Args)]
pub struct ExportArgs {
    /// The bundle folder to create (and DIR.tar.gz beside it).
    #[arg(long, value_name = "DIR")]
    pub to: PathBuf,
    /// Also export this node's or instance's outputs. Repeatable.
    #[arg(long = "node", value_name = "ID")]
    pub nodes: Vec<String>,
    /// Outputs larger than this are listed in the README but not copied.
    #[arg(long, default_value_t = 64.0)]
    pub max_artifact_mb: f64,
}

fn io_err(what: &Path, e: impl std::fmt::Display) -> CliError {
    CliError::failed(format!("error: {}: {e}", what.display()))
}

/// An error of the bundle's writers (they name the path already).
fn failed(e: std::io::Error) -> CliError {
    CliError::failed(format!("error: {e}"))
}

/// DIR as given, without `.` parts (`out/.` is `out`; `.` is the current folder's own
/// path), so that it can be renamed into; refused when it is a symbolic link (a folder
/// someone prepared as a link to elsewhere is not exported into).
fn bundle_dir(given: &Path) -> Result<PathBuf, CliError> {
    let mut dir: PathBuf = given.components().collect();
    if dir.file_name().is_none() {
        dir = std::fs::canonicalize(given).map_err(|e| io_err(given, e))?;
    }
    if std::fs::symlink_metadata(&dir).is_ok_and(|m| m.file_type().is_symlink()) {
        return Err(CliError::bad_input(format!(
            "error: {} is a symbolic link; export into a folder of your own",
            dir.display()
        )));
    }
    Ok(dir)
}

/// `dragflow export`.
pub fn export(ctx: &Ctx, path: &Path, sets: &[String], args: ExportArgs) -> CmdResult {
    let l = load(path, sets)?;
    let (store, records) = super::run::computed(ctx, &l, path)?;
    let dir = &bundle_dir(&args.to)?;
    if dir.exists()
        && std::fs::read_dir(dir)
            .map(|mut d| d.next().is_some())
            .unwrap_or(true)
    {
        return Err(CliError::bad_input(format!(
            "error: {} exists and is not empty; export into a new folder",
            dir.display()
        )));
    }
    // Built in a private folder beside DIR (mode 0700, a random name made exclusively),
    // then renamed to DIR: DIR is often in a folder a group shares, and no one can plant
    // a link in the bundle while it is written.
    let parent = dragflow_cache::folder_of(dir).to_path_buf();
    std::fs::create_dir_all(&parent).map_err(|e| io_err(&parent, e))?;
    let staging = tempfile::Builder::new()
        .prefix(".dragflow-export-")
        .tempdir_in(&parent)
        .map_err(|e| io_err(&parent, e))?;
    let top = dir
        .file_name()
        .map(|n| n.to_string_lossy().to_string())
        .unwrap_or_else(|| "bundle".into());
    let stage = staging.path();
    let lock = lock_of(&l, &store, &records)?;
    let pdir = stage.join(PIPELINE_DIR);
    let mut not_copied =
        bundle::stage_pipeline(&lock, &l.pipeline.base_dir, &pdir).map_err(failed)?;
    write_lock(&lock, &pdir.join(bundle::lock_name(&lock)))?;
    // Results: instances nothing else consumes and those not fanned out (the study's
    // distributions, plots, report, calibration), plus what --node names.
    let mut chosen: Vec<usize> = (0..l.graph.instances.len())
        .filter(|&i| l.graph.dependents[i].is_empty() || l.graph.instances[i].item.is_none())
        .collect();
    for id in &args.nodes {
        chosen.extend(super::select(&l, id)?);
    }
    chosen.sort_unstable();
    chosen.dedup();
    let limit = (args.max_artifact_mb * 1e6) as u64;
    let mut exported = Vec::new();
    let mut outputs = BTreeMap::new();
    for i in chosen {
        let inst = &l.graph.instances[i];
        if super::run::is_source(&l, &store, i) {
            continue; // inputs are in pipeline/ already
        }
        for (port, hash) in &records[i].outputs {
            let tree = store
                .read_tree(hash)
                .map_err(|e| CliError::failed(format!("error: {e}")))?;
            let size = tree.total_size();
            if size > limit {
                not_copied.push(format!(
                    "results of {}.{port} ({}, over --max-artifact-mb)",
                    inst.id,
                    dragflow_nodes::artifacts::human(size)
                ));
                continue;
            }
            let dest = stage
                .join(RESULTS_DIR)
                .join(instance_dir(&inst.id))
                .join(port);
            outputs.insert(
                output_key(&inst.id, port),
                tree.files.keys().cloned().collect::<Vec<_>>(),
            );
            dragflow_nodes::artifacts::export(&store, &Artifact::stored(tree), &dest)
                .map_err(|e| CliError::failed(format!("error: {}.{port}: {e}", inst.id)))?;
            exported.push(format!("{}.{port}", inst.id));
        }
    }
    let info = BundleInfo {
        outputs,
        ..BundleInfo::of(&lock)
    };
    super::write_json(&stage.join(BUNDLE_FILE), &info)?;
    let readme_path = stage.join("README.md");
    let text = bundle::readme(&lock, &info, &exported, &not_copied);
    std::fs::write(&readme_path, text).map_err(|e| io_err(&readme_path, e))?;
    // The manifest covers every other file.
    let manifest = bundle::manifest(stage).map_err(failed)?;
    super::write_json(&stage.join(MANIFEST_FILE), &manifest)?;
    // Beside the folder, also when it is given as `out/`.
    let tar_path = parent.join(format!("{top}.tar.gz"));
    // Written now, put in place after the folder: a failed rename leaves neither.
    let tar = bundle::write_tar_gz(stage, &top, &tar_path, super::umask()).map_err(failed)?;
    // Into place, with the mode a folder made now would have. A DIR that is an empty
    // folder is replaced; a link there is an error, not followed.
    // The set-group-id bit a group folder passes on is kept.
    let inherited = std::fs::metadata(stage)
        .map(|m| m.permissions().mode() & 0o2000)
        .unwrap_or(0);
    let dir_mode = inherited | (0o777 & !super::umask());
    std::fs::set_permissions(stage, std::fs::Permissions::from_mode(dir_mode))
        .map_err(|e| io_err(stage, e))?;
    let stage = staging.keep();
    if let Err(e) = std::fs::rename(&stage, dir) {
        let _ = std::fs::remove_dir_all(&stage);
        return Err(io_err(dir, e));
    }
    tar.persist(&tar_path)
        .map_err(|e| io_err(&tar_path, e.error))?;
    if !ctx.quiet {
        eprintln!(
            "exported {} result(s) of `{}` to {} and {}",
            exported.len(),
            lock.pipeline,
            dir.display(),
            tar_path.display()
        );
        for n in &not_copied {
            eprintln!("  not included: {n}");
        }
    }
    Ok(0)
}
