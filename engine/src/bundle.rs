//! Publication bundles, as `dragflow export` writes them and `dragflow verify DIR`
//! reads them: one folder and its `.tar.gz`,
//!
//! ```text
//! DIR/README.md          provenance and how to verify
//! DIR/bundle.json        where the pipeline and lockfile are (read by `verify DIR`)
//! DIR/manifest.json      every file of the bundle with its blake3 hash and size
//! DIR/pipeline/          the pipeline file(s), manifests, input files, the lockfile
//! DIR/results/ID/PORT/   the final outputs (tables also as CSV, plots, report)
//! ```
//!
//! This module holds the layout and the parts that are functions of their inputs: the
//! pipeline folder staged from a lockfile, the README, the manifest and the archive.
//! Everything in a bundle is a function of the cached results and the pipeline's files:
//! no times, paths relative to the pipeline's folder (inputs outside it keep their
//! absolute path in the lockfile), files in sorted order, so the same results export to
//! the same bytes.
//!
//! A bundle is someone else's when it is read: the paths `bundle.json` names are confined
//! to the bundle by whoever follows them (`confine::confined`).

use std::collections::BTreeMap;
use std::io::Write as _;
use std::os::unix::fs::PermissionsExt;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::confine::confined;
use crate::lockfile::{FileHash, Lockfile, relative_to};

/// The bundle's description file.
pub const BUNDLE_FILE: &str = "bundle.json";
/// The folder of exported results.
pub const RESULTS_DIR: &str = "results";
/// The folder of the pipeline and its inputs.
pub const PIPELINE_DIR: &str = "pipeline";
/// The manifest of every other file.
pub const MANIFEST_FILE: &str = "manifest.json";
/// The `bundle.json` format written now.
pub const BUNDLE_FORMAT: u32 = 1;

/// `bundle.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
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

impl BundleInfo {
    /// The description of a bundle of `lock`'s pipeline, with its lockfile beside the
    /// pipeline file in `pipeline/`, and no outputs yet.
    pub fn of(lock: &Lockfile) -> BundleInfo {
        BundleInfo {
            format: BUNDLE_FORMAT,
            pipeline: format!("{PIPELINE_DIR}/{}", lock.file),
            lockfile: format!("{PIPELINE_DIR}/{}", lock_name(lock)),
            outputs: BTreeMap::new(),
        }
    }
}

/// The lockfile's name in a bundle: beside the pipeline file, as `run --lock` puts it.
pub fn lock_name(lock: &Lockfile) -> String {
    format!("{}.lock.json", lock.file)
}

/// The folder of an instance's results (ids are file-name safe but for `/`).
pub fn instance_dir(id: &str) -> String {
    id.replace('/', "_")
}

/// The key of an output in [`BundleInfo::outputs`].
pub fn output_key(instance: &str, port: &str) -> String {
    format!("{}/{port}", instance_dir(instance))
}

/// An I/O error with the path it concerns, in the words of the other messages.
fn at(path: &Path) -> impl FnOnce(std::io::Error) -> std::io::Error + '_ {
    move |e| std::io::Error::new(e.kind(), format!("{}: {e}", path.display()))
}

/// Copies `src` to `dest`, making `dest`'s folders.
fn copy_into(src: &Path, dest: &Path) -> std::io::Result<()> {
    if let Some(p) = dest.parent() {
        std::fs::create_dir_all(p).map_err(at(p))?;
    }
    std::fs::copy(src, dest).map_err(at(src))?;
    Ok(())
}

/// Copies the pipeline's files, manifests and input files that `lock` lists from `base`
/// (the pipeline's folder) into `pdir` at the same relative paths, so that the bundle's
/// pipeline finds them. A file outside the pipeline's folder (absolute, or `../…`) has
/// no place in the bundle the bundle's pipeline would find, and copying it to its
/// relative path would write outside the bundle: it is returned as not copied, for the
/// README.
pub fn stage_pipeline(lock: &Lockfile, base: &Path, pdir: &Path) -> std::io::Result<Vec<String>> {
    let mut not_copied = Vec::new();
    let inputs = lock
        .inputs
        .values()
        .flat_map(|files| files.values())
        .map(|f| &f.path);
    for rel in lock.sources.keys().chain(inputs) {
        match confined(pdir, rel) {
            Ok(dest) => copy_into(&base.join(rel), &dest)?,
            Err(_) => not_copied.push(format!("{rel} (outside the pipeline's folder)")),
        }
    }
    Ok(not_copied)
}

/// Every file under `root`, relative, sorted.
pub fn files_under(root: &Path) -> std::io::Result<Vec<String>> {
    let mut out = Vec::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(dir) = stack.pop() {
        for e in std::fs::read_dir(&dir).map_err(at(&dir))? {
            let p = e.map_err(at(&dir))?.path();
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

/// The manifest of the folder `root`: every file under it with its hash and size.
pub fn manifest(root: &Path) -> std::io::Result<BTreeMap<String, FileHash>> {
    let mut manifest = BTreeMap::new();
    for rel in files_under(root)? {
        let path = root.join(&rel);
        let bytes = std::fs::read(&path).map_err(at(&path))?;
        manifest.insert(rel, FileHash::of(&bytes));
    }
    Ok(manifest)
}

/// Writes the folder `dir` as a deterministic `.tar.gz` whose entries lie under `top/`:
/// sorted entries, mode 644, owner 0, time 0, and a gzip header without a time or name.
/// The archive is written to a new file beside `dest`, returned for the caller to rename
/// over `dest` (`persist`), so that a link planted at `dest` is replaced, not written
/// through; its mode is the one a file made now would have under `umask`.
pub fn write_tar_gz(
    dir: &Path,
    top: &str,
    dest: &Path,
    umask: u32,
) -> std::io::Result<tempfile::NamedTempFile> {
    let beside = dragflow_cache::folder_of(dest);
    let tmp = tempfile::Builder::new()
        .prefix(".dragflow-tar-")
        .tempfile_in(beside)
        .map_err(at(beside))?;
    let file = tmp.as_file().try_clone().map_err(at(dest))?;
    let gz = flate2::GzBuilder::new()
        .mtime(0)
        .write(file, flate2::Compression::default());
    let mut tar = tar::Builder::new(gz);
    for rel in files_under(dir)? {
        let path = dir.join(&rel);
        let bytes = std::fs::read(&path).map_err(at(&path))?;
        let mut h = tar::Header::new_gnu();
        h.set_size(bytes.len() as u64);
        h.set_mode(0o644);
        h.set_mtime(0);
        h.set_uid(0);
        h.set_gid(0);
        h.set_entry_type(tar::EntryType::Regular);
        tar.append_data(&mut h, format!("{top}/{rel}"), bytes.as_slice())
            .map_err(at(dest))?;
    }
    let gz = tar.into_inner().map_err(at(dest))?;
    let mut file = gz.finish().map_err(at(dest))?;
    file.flush().map_err(at(dest))?;
    drop(file);
    // The temporary file is 0600.
    std::fs::set_permissions(tmp.path(), std::fs::Permissions::from_mode(0o666 & !umask))
        .map_err(at(dest))?;
    Ok(tmp)
}

/// The bundle's README: provenance (program, pipeline hash, overrides), contents, what
/// was left out and why, and how to verify.
pub fn readme(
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

#[cfg(test)]
mod tests;
