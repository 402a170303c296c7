//! Artifact codecs for `show`: a short human summary, and export as ordinary files.
//!
//! Every artifact already is a directory of ordinary files (tables as Parquet, later images
//! as PNG, meshes as PLY, structs as JSON), so export writes them out as they are; the
//! summary knows the types it can say more about (tables, calibrations). Tables are
//! exported as CSV as well; calibrations already hold their FileStorage YAML and JSON.

use std::fmt::Write as _;
use std::path::Path;

use dragflow_cache::Store;
use dragflow_engine::{Artifact, NodeError, context};

use crate::calib;
use crate::image::encode_gray_png;
use crate::render;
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
    if let Some(text) = calibration_summary(store, a) {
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

/// The summary of a calibration artifact, from its JSON.
fn calibration_summary(store: &Store, a: &Artifact) -> Option<String> {
    let json = context::read_file(store, a, calib::JSON_FILE).ok()?;
    match a.ty() {
        calib::STEREO_CALIBRATION => serde_json::from_slice::<calib::StereoCalibration>(&json)
            .ok()
            .map(|c| c.summary()),
        calib::CALIBRATION => serde_json::from_slice::<calib::MonoCalibration>(&json)
            .ok()
            .map(|c| c.summary()),
        _ => None,
    }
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
    // View banks also as one PNG per mask, and their descriptors as CSV.
    if a.ty() == render::VIEW_BANK {
        written.extend(export_view_masks(store, a, dir)?);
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
fn out_path(dir: &Path, rel: &str) -> Result<std::path::PathBuf, NodeError> {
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

/// The masks of a view bank as `masks/NNNNNN.png` and its table as `views.csv`.
fn export_view_masks(store: &Store, a: &Artifact, dir: &Path) -> Result<Vec<String>, NodeError> {
    let info = context::read_file(store, a, render::BANK_FILE)?;
    let masks = context::read_file(store, a, render::MASKS_FILE)?;
    let (_, masks) = render::ViewBank::decode_masks(&info, &masks).map_err(NodeError::new)?;
    let mut written = Vec::new();
    for (k, m) in masks.iter().enumerate() {
        let name = format!("masks/{k:06}.png");
        let png = encode_gray_png(&m.to_gray(), m.width as u32, m.height as u32)
            .map_err(NodeError::new)?;
        let path = out_path(dir, &name)?;
        dragflow_cache::write_new(&path, &png).map_err(|e| NodeError::new(e.to_string()))?;
        written.push(name);
    }
    let mut t = read_table(
        context::read_file(store, a, render::VIEWS_FILE)?,
        render::VIEWS_FILE,
    )?;
    write_csv(&mut t, &dir.join("views.csv"))?;
    written.push("views.csv".into());
    Ok(written)
}
