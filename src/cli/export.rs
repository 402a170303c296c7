//! `dragflow export`: a publication bundle, one folder and its `.tar.gz`:
//!
//! ```text
//! DIR/README.md          provenance and how to verify
//! DIR/bundle.json        where the pipeline and lockfile are (read by `verify DIR`)
//! DIR/manifest.json      every file of the bundle with its blake3 hash and size
//! DIR/pipeline/          the pipeline file(s), manifests, input files, the lockfile
//! DIR/results/ID/PORT/   the final outputs (tables also as CSV, plots, report)
//! ```
//!
//! Everything in it is a function of the cached results and the pipeline's files: no
//! times, paths relative to the pipeline's folder (inputs outside it keep their absolute
//! path in the lockfile), files
//! in sorted order, so the same results export to the same bytes.

use std::collections::BTreeMap;
use std::io::Write;
use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};

use dragflow_engine::Artifact;
use dragflow_engine::confine::confined;
use serde::{Deserialize, Serialize};

use super::lock::{FileHash, Lockfile, relative_to};
use super::{CliError, CmdResult, Ctx, load};

/// The bundle's description file.
pub const BUNDLE_FILE: &str = "bundle.json";
/// The folder of exported results.
pub const RESULTS_DIR: &str = "results";
/// The folder of the pipeline and its inputs.
pub const PIPELINE_DIR: &str = "pipeline";

/// `bundle.json`.
#[derive(Serialize, Deserialize)]
pub struct BundleInfo {
    /// Format version.
    pub format: u32,
    /// The pipeline file, relative to the bundle.
    pub pipeline: String,
    /// Its lockfile, relative to the bundle.
    pub lockfile: String,
    /// `results/` folder of each exported output (`ID/PORT`) -> the files of the output
    /// itself (the folder also holds CSV copies of tables and other conveniences).
    #[serde(default)]
    pub outputs: BTreeMap<String, Vec<String>>,
}

/// The key of an output in [`BundleInfo::outputs`].
pub fn output_key(instance: &str, port: &str) -> String {
    format!("{}/{port}", instance_dir(instance))
}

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

/// The folder of an instance's results (ids are file-name safe but for `/`).
pub fn instance_dir(id: &str) -> String {
    id.replace('/', "_")
}

fn io_err(what: &Path, e: impl std::fmt::Display) -> CliError {
    CliError::failed(format!("error: {}: {e}", what.display()))
}

fn copy_into(src: &Path, dest: &Path) -> Result<(), CliError> {
    if let Some(p) = dest.parent() {
        std::fs::create_dir_all(p).map_err(|e| io_err(p, e))?;
    }
    std::fs::copy(src, dest).map_err(|e| io_err(src, e))?;
    Ok(())
}

/// Every file under `root`, relative, sorted.
pub fn files_under(root: &Path) -> Result<Vec<String>, CliError> {
    let mut out = Vec::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(dir) = stack.pop() {
        for e in std::fs::read_dir(&dir).map_err(|e| io_err(&dir, e))? {
            let e = e.map_err(|e| io_err(&dir, e))?;
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.push(relative_to(&p, root));
            }
        }
    }
    out.sort();
    Ok(out)
}

/// Writes `dir` as a deterministic `.tar.gz`: sorted entries, mode 644, owner 0,
/// time 0, and a gzip header without a time or name.
/// The archive is written to a new file beside `dest`, returned for the caller to rename
/// over `dest` (`persist`), so that a link planted at `dest` is replaced, not written
/// through.
fn write_tar_gz(dir: &Path, top: &str, dest: &Path) -> Result<tempfile::NamedTempFile, CliError> {
    let beside = dragflow_cache::folder_of(dest);
    let tmp = tempfile::Builder::new()
        .prefix(".dragflow-tar-")
        .tempfile_in(beside)
        .map_err(|e| io_err(beside, e))?;
    let file = tmp.as_file().try_clone().map_err(|e| io_err(dest, e))?;
    let gz = flate2::GzBuilder::new()
        .mtime(0)
        .write(file, flate2::Compression::default());
    let mut tar = tar::Builder::new(gz);
    for rel in files_under(dir)? {
        let bytes = std::fs::read(dir.join(&rel)).map_err(|e| io_err(&dir.join(&rel), e))?;
        let mut h = tar::Header::new_gnu();
        h.set_size(bytes.len() as u64);
        h.set_mode(0o644);
        h.set_mtime(0);
        h.set_uid(0);
        h.set_gid(0);
        h.set_entry_type(tar::EntryType::Regular);
        tar.append_data(&mut h, format!("{top}/{rel}"), bytes.as_slice())
            .map_err(|e| io_err(dest, e))?;
    }
    let gz = tar.into_inner().map_err(|e| io_err(dest, e))?;
    let mut file = gz.finish().map_err(|e| io_err(dest, e))?;
    file.flush().map_err(|e| io_err(dest, e))?;
    drop(file);
    // The mode a file made now would have (the temporary one is 0600).
    std::fs::set_permissions(
        tmp.path(),
        std::fs::Permissions::from_mode(0o666 & !super::umask()),
    )
    .map_err(|e| io_err(dest, e))?;
    Ok(tmp)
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
    let lock = Lockfile::of(&l, &store, &records)?;
    let base = &l.pipeline.base_dir;
    let pdir = stage.join(PIPELINE_DIR);
    let mut not_copied: Vec<String> = Vec::new();
    // The pipeline's files and manifests, as the lockfile lists them.
    // A file outside the pipeline's folder (absolute, or `../…`) has no place in the
    // bundle that the bundle's pipeline would find, and copying it to its relative
    // path would write outside DIR: it is listed in the README as not copied.
    for rel in lock.sources.keys() {
        match confined(&pdir, rel) {
            Ok(dest) => copy_into(&base.join(rel), &dest)?,
            Err(_) => not_copied.push(format!("{rel} (outside the pipeline's folder)")),
        }
    }
    // Input files at the same paths, so the bundle's pipeline finds them.
    for files in lock.inputs.values() {
        for f in files.values() {
            match confined(&pdir, &f.path) {
                Ok(dest) => copy_into(&base.join(&f.path), &dest)?,
                Err(_) => not_copied.push(format!("{} (outside the pipeline's folder)", f.path)),
            }
        }
    }
    let lock_name = format!("{}.lock.json", lock.file);
    lock.write(&pdir.join(&lock_name))?;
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
        format: 1,
        pipeline: format!("{PIPELINE_DIR}/{}", lock.file),
        lockfile: format!("{PIPELINE_DIR}/{lock_name}"),
        outputs,
    };
    super::write_json(&stage.join(BUNDLE_FILE), &info)?;
    let readme_path = stage.join("README.md");
    std::fs::write(&readme_path, readme(&lock, &info, &exported, &not_copied))
        .map_err(|e| io_err(&readme_path, e))?;
    // The manifest covers every other file.
    let mut manifest = BTreeMap::new();
    for rel in files_under(stage)? {
        let bytes = std::fs::read(stage.join(&rel)).map_err(|e| io_err(&stage.join(&rel), e))?;
        manifest.insert(
            rel,
            FileHash {
                hash: dragflow_cache::hash_bytes(&bytes),
                size: bytes.len() as u64,
            },
        );
    }
    super::write_json(&stage.join("manifest.json"), &manifest)?;
    // Beside the folder, also when it is given as `out/`.
    let tar_path = parent.join(format!("{top}.tar.gz"));
    // Written now, put in place after the folder: a failed rename leaves neither.
    let tar = write_tar_gz(stage, &top, &tar_path)?;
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

fn readme(
    lock: &Lockfile,
    info: &BundleInfo,
    exported: &[String],
    not_copied: &[String],
) -> String {
    let mut s = format!(
        "# Results of the dragflow pipeline `{}`\n\n\
         Exported by {} (the lockfile names the same program).\n\
         Pipeline hash: `{}`.\n",
        lock.pipeline,
        lock.program.describe(),
        lock.pipeline_hash.map(|h| h.to_hex()).unwrap_or_default()
    );
    if !lock.overrides.is_empty() {
        s.push_str("Run with:");
        for o in &lock.overrides {
            s.push_str(&format!(" `--set {o}`"));
        }
        s.push('\n');
    }
    s.push_str(&format!(
        "\n## Contents\n\n\
         - `{}`: the pipeline, its manifests and input files; `{}`: every instance's key and \
         output hashes, the input files' hashes and the program that computed them.\n\
         - `results/ID/PORT/`: the final outputs ({} of them; tables also as CSV).\n\
         - `manifest.json`: every file of this folder with its blake3 hash and size.\n",
        PIPELINE_DIR,
        info.lockfile,
        exported.len()
    ));
    if !not_copied.is_empty() {
        s.push_str("\nNot included:\n\n");
        for n in not_copied {
            s.push_str(&format!("- {n}\n"));
        }
    }
    s.push_str(
        "\n## Reproducing\n\n\
         With dragflow installed, in this folder:\n\n\
         ```\n\
         dragflow verify .\n\
         ```\n\n\
         checks the input files against their hashes, recomputes every node from nothing in a \
         temporary cache and reports, node by node, whether each output is bit-identical to the \
         lockfile (or within the tolerance its kind declares for other machines, compared with \
         the results here).\n",
    );
    s
}
