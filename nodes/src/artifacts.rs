//! Artifact codecs for `show`: a short human summary, and export as ordinary files.
//!
//! Every artifact already is a directory of ordinary files (tables as Parquet, images as
//! PNG, meshes as PLY, structs as JSON), so export writes them out as they are. A table
//! (one `table.parquet`) is previewed and exported as CSV as well, whatever its type;
//! what a type says or writes beyond that is its declaration's hook (`types::TypeDecl`:
//! a calibration's summary, a view bank's masks as PNG), so this module names no type.

use std::fmt::Write as _;
use std::path::Path;

use dragflow_cache::Store;
use dragflow_engine::{Artifact, NodeError, context};

use crate::table::{TABLE_FILE, read_table, write_csv};

/// Rows shown in a table summary.
const PREVIEW_ROWS: usize = 10;
/// Files listed in a file-set summary.
const PREVIEW_FILES: usize = 20;

/// A byte count for people: `512 B`, `3.1 MiB`.
pub fn human(bytes: u64) -> String {
    const UNITS: [&str; 5] = ["B", "KiB", "MiB", "GiB", "TiB"];
    let mut v = bytes as f64;
    let mut u = 0;
    while v >= 1024.0 && u < UNITS.len() - 1 {
        v /= 1024.0;
        u += 1;
    }
    if u == 0 {
        format!("{bytes} B")
    } else {
        format!("{v:.1} {}", UNITS[u])
    }
}

/// A few lines describing an artifact.
pub fn summarize(store: &Store, a: &Artifact) -> Result<String, NodeError> {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "type {}  ·  {} file(s), {}  ·  hash {}",
        a.ty(),
        a.tree.files.len(),
        human(a.tree.total_size()),
        a.hash.short()
    );
    if a.tree.files.len() == 1
        && let Ok(bytes) = context::read_file(store, a, TABLE_FILE)
    {
        let t = read_table(bytes, TABLE_FILE)?;
        let _ = writeln!(s, "{} rows × {} columns", t.height(), t.width());
        let _ = writeln!(s, "{}", t.head(Some(PREVIEW_ROWS)));
        return Ok(s);
    }
    if let Some(text) = crate::types::decl_of(a.ty())
        .and_then(|d| d.summary)
        .and_then(|summary| summary(store, a))
    {
        let _ = write!(s, "{text}");
        return Ok(s);
    }
    for (name, e) in a.tree.files.iter().take(PREVIEW_FILES) {
        let place = a
            .externals
            .get(name)
            .map(|p| format!("  ({})", p.display()))
            .unwrap_or_default();
        let _ = writeln!(
            s,
            "  {name:<40} {:>10}  {}{place}",
            human(e.size),
            e.hash.short()
        );
    }
    if a.tree.files.len() > PREVIEW_FILES {
        let _ = writeln!(s, "  … {} more files", a.tree.files.len() - PREVIEW_FILES);
    }
    // Small text files (logs, JSON) are worth showing inline.
    if a.tree.files.len() <= 2 {
        for (name, e) in &a.tree.files {
            if e.size > 0
                && e.size <= 4096
                && let Ok(bytes) = context::read_file(store, a, name)
                && let Ok(text) = String::from_utf8(bytes)
            {
                let _ = writeln!(s, "--- {name}\n{}", text.trim_end());
            }
        }
    }
    Ok(s)
}

/// Writes an artifact's files into `dir` as ordinary files (copies, never links). Each
/// file is a new one renamed into place, and no link is followed on the way into `dir`:
/// a link someone planted in an output folder is replaced or refused, never written
/// through.
pub fn export(store: &Store, a: &Artifact, dir: &Path) -> Result<Vec<String>, NodeError> {
    let mut written = Vec::new();
    for name in a.tree.files.keys() {
        let dest = out_path(dir, name)?;
        match a.externals.get(name) {
            Some(src) => dragflow_cache::copy_new(src, &dest)
                .map_err(|e| NodeError::new(format!("copying {}: {e}", src.display())))?,
            None => store.copy_object_new(&a.tree.files[name].hash, &dest)?,
        }
        written.push(name.clone());
    }
    // What the type adds (a view bank's masks as PNG, ...).
    if let Some(export) = crate::types::decl_of(a.ty()).and_then(|d| d.export) {
        written.extend(export(store, a, dir)?);
    }
    // Tables also as CSV, for spreadsheets and scripts.
    if a.tree.files.len() == 1 && a.tree.files.contains_key(TABLE_FILE) {
        let mut t = read_table(context::read_file(store, a, TABLE_FILE)?, TABLE_FILE)?;
        let csv = dir.join("table.csv");
        write_csv(&mut t, &csv)?;
        written.push("table.csv".into());
    }
    Ok(written)
}

/// Where file `rel` of an artifact goes in `dir`: its folders made, none of them a link
/// (checked before anything is made; a tree's names are relative and plain, see the
/// cache's tree checks). A link at the file's own name is replaced by the writer.
pub(crate) fn out_path(dir: &Path, rel: &str) -> Result<std::path::PathBuf, NodeError> {
    let rel_path = Path::new(rel);
    let (Some(parent), Some(name)) = (rel_path.parent(), rel_path.file_name()) else {
        return Err(NodeError::new(format!("`{rel}` is not a file name")));
    };
    if parent.as_os_str().is_empty() {
        // `dir` itself is the user's choice (it may be a link).
        std::fs::create_dir_all(dir)
            .map_err(|e| NodeError::new(format!("creating {}: {e}", dir.display())))?;
        return Ok(dir.join(name));
    }
    let folder = dragflow_engine::confine::confined(dir, &parent.to_string_lossy())
        .map_err(|e| NodeError::new(format!("{}: {e}", dir.display())))?;
    std::fs::create_dir_all(&folder)
        .map_err(|e| NodeError::new(format!("creating {}: {e}", folder.display())))?;
    Ok(folder.join(name))
}
