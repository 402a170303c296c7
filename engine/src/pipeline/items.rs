//! Item axes: the lists a node can fan out over (one instance per item), from a literal
//! list, from a CSV manifest (one item per row), or grouped from another axis by a field
//! (e.g. the fractions of a particle manifest, for fan-in per fraction).

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

use crate::diag::{Diagnostic, Source, Span, did_you_mean};
use crate::pipeline::raw::{Raw, RawValue};

/// One item of an axis.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Item {
    /// The item's name, used in instance ids (`track[particle=p017]`).
    pub key: String,
    /// Fields, available as `${axis.field}` (`key` is always one of them).
    pub fields: BTreeMap<String, String>,
    /// The item's line in its CSV manifest (1-based; 0 for literal and grouped axes), so
    /// that a bad cell is reported where it is written.
    pub line: usize,
}

/// An axis: an ordered list of items.
#[derive(Clone, Debug)]
pub struct Axis {
    /// Name (`particle`).
    pub name: String,
    /// Where it is declared.
    pub span: Span,
    /// Items in manifest order (grouped axes: sorted by key).
    pub items: Vec<Item>,
    /// For a grouped axis: (parent axis, field grouped by).
    pub group_of: Option<(String, String)>,
    /// For a CSV axis: the manifest's content hash, so a changed manifest is noticed.
    pub manifest: Option<std::path::PathBuf>,
}

impl Axis {
    /// Where cell `field` of the item on manifest line `line` is: the line's text, the
    /// cell's 1-based column in characters and its width, found again in the file (only
    /// on the error path, so items need not carry every cell's position). `None` where
    /// the axis has no manifest.
    pub fn cell_at(&self, line: usize, field: &str) -> Option<(String, usize, usize)> {
        let path = self.manifest.as_ref()?;
        let text = crate::bounded::read_text(path, crate::bounded::MANIFEST_LIMIT).ok()?;
        let header = text.lines().next()?;
        let index = split_cells(header)
            .iter()
            .position(|(_, h)| h.trim() == field)?;
        let row = text.lines().nth(line.checked_sub(1)?)?;
        let (col, cell) = split_cells(row).get(index)?.clone();
        Some((row.to_string(), col, cell.chars().count().max(1)))
    }

    /// Field names every item has.
    pub fn field_names(&self) -> BTreeSet<String> {
        self.items
            .first()
            .map(|i| i.fields.keys().cloned().collect())
            .unwrap_or_else(|| ["key".to_string()].into())
    }
}

const AXIS_KEYS: [&str; 5] = ["values", "csv", "key", "from", "field"];

/// Parses all `[items.NAME]` tables. Grouped axes are resolved after their parents.
pub fn parse_axes(
    src: &Source,
    base_dir: &Path,
    table: &[(String, Span, Raw)],
    params: &BTreeMap<String, serde_json::Value>,
    errors: &mut Vec<Diagnostic>,
) -> BTreeMap<String, Axis> {
    let mut axes = BTreeMap::new();
    let mut groups = Vec::new();
    for (name, name_span, raw) in table {
        let Some(entries) = raw.as_table() else {
            errors.push(
                src.error(raw.span, format!("`items.{name}` must be a table"))
                    .with_hint(format!(
                        "write `[items.{name}]` with `values`, `csv` or `from`"
                    )),
            );
            continue;
        };
        let get = |k: &str| {
            entries
                .iter()
                .find(|(key, _, _)| key == k)
                .map(|(_, _, v)| v)
        };
        for (k, kspan, _) in entries {
            if !AXIS_KEYS.contains(&k.as_str()) {
                errors.push(
                    src.error(*kspan, format!("unknown key `{k}` in `items.{name}`"))
                        .with_hint(did_you_mean(k, AXIS_KEYS).unwrap_or_else(|| {
                            "an axis takes `values`, `csv` (+ `key`) or `from` + `field`".into()
                        })),
                );
            }
        }
        let axis = |items, group_of, manifest| Axis {
            name: name.clone(),
            span: *name_span,
            items,
            group_of,
            manifest,
        };
        if let Some(values) = get("values") {
            match literal_items(src, values, errors) {
                Some(items) => {
                    axes.insert(name.clone(), axis(items, None, None));
                }
                None => continue,
            }
        } else if let Some(csv) = get("csv") {
            let Some(rel) = csv.as_str() else {
                errors.push(src.error(csv.span, "`csv` must be a path string"));
                continue;
            };
            let key_col = get("key").and_then(Raw::as_str);
            let rel = match with_params(rel, params) {
                Ok(rel) => rel,
                Err(name) => {
                    errors.push(
                        src.error(
                            csv.span,
                            format!("`csv` names unknown parameter `params.{name}`"),
                        )
                        .with_hint_opt(did_you_mean(&name, params.keys().map(String::as_str))),
                    );
                    continue;
                }
            };
            let path = base_dir.join(rel);
            match csv_items(src, csv.span, &path, key_col, get("key").map(|k| k.span)) {
                Ok(items) => {
                    axes.insert(name.clone(), axis(items, None, Some(path)));
                }
                Err(d) => errors.push(d),
            }
        } else if let (Some(from), Some(field)) = (get("from"), get("field")) {
            match (from.as_str(), field.as_str()) {
                (Some(f), Some(fl)) => groups.push((
                    name.clone(),
                    *name_span,
                    f.to_string(),
                    from.span,
                    fl.to_string(),
                    field.span,
                )),
                _ => errors.push(src.error(raw.span, "`from` and `field` must be strings")),
            }
        } else {
            errors.push(
                src.error(*name_span, format!("axis `{name}` has no items"))
                    .with_hint("give `values = [...]`, `csv = \"manifest.csv\"`, or `from = \"axis\"` with `field`"),
            );
        }
    }
    for (name, span, from, from_span, field, field_span) in groups {
        let Some(parent) = axes.get(&from) else {
            errors.push(
                src.error(
                    from_span,
                    format!("axis `{name}` groups unknown axis `{from}`"),
                )
                .with_hint_opt(did_you_mean(&from, axes.keys().map(String::as_str))),
            );
            continue;
        };
        if parent.group_of.is_some() {
            errors.push(src.error(from_span, "an axis can only group a list or manifest axis"));
            continue;
        }
        if !parent.field_names().contains(&field) {
            let names: Vec<String> = parent.field_names().into_iter().collect();
            errors.push(
                src.error(field_span, format!("axis `{from}` has no field `{field}`"))
                    .with_hint(format!("fields are: {}", names.join(", "))),
            );
            continue;
        }
        let keys: BTreeSet<String> = parent
            .items
            .iter()
            .filter_map(|i| i.fields.get(&field).cloned())
            .collect();
        let items = keys
            .into_iter()
            .map(|k| Item {
                fields: [("key".to_string(), k.clone())].into(),
                key: k,
                line: 0,
            })
            .collect();
        axes.insert(
            name.clone(),
            Axis {
                name,
                span,
                items,
                group_of: Some((from, field)),
                manifest: None,
            },
        );
    }
    check_references(&axes, errors);
    axes
}

/// A manifest column named after another axis names that axis's items (`drops.csv`'s
/// `particle`): each cell must be one of them. Checked here, once per bad cell and at
/// the cell, before any node reads it (which would report it once per node that does).
fn check_references(axes: &BTreeMap<String, Axis>, errors: &mut Vec<Diagnostic>) {
    for axis in axes.values() {
        let Some(path) = &axis.manifest else {
            continue;
        };
        for (other, target) in axes {
            if other == &axis.name || !axis.field_names().contains(other) {
                continue;
            }
            let keys: BTreeSet<&str> = target.items.iter().map(|i| i.key.as_str()).collect();
            for item in &axis.items {
                let named = item
                    .fields
                    .get(other)
                    .map(String::as_str)
                    .unwrap_or_default();
                if keys.contains(named) {
                    continue;
                }
                let (excerpt, col) = match axis.cell_at(item.line, other) {
                    Some((text, col, width)) => {
                        (Some(crate::diag::Excerpt { text, col, width }), col)
                    }
                    None => (None, 1),
                };
                let listed = target
                    .manifest
                    .as_ref()
                    .map_or_else(|| format!("axis `{other}`"), |m| m.display().to_string());
                let hint = did_you_mean(named, target.items.iter().map(|i| i.key.as_str()))
                    .unwrap_or_else(|| {
                        format!("add a row for `{named}` to {listed}, or correct this cell")
                    });
                errors.push(Diagnostic {
                    line: item.line,
                    col,
                    excerpt,
                    hint: Some(hint),
                    ..Diagnostic::at_file(
                        path,
                        format!(
                            "{} `{}` names {other} `{named}`, which {listed} does not list",
                            axis.name, item.key
                        ),
                    )
                });
            }
        }
    }
}

/// `text` with every `${params.NAME}` replaced by the parameter's value (strings as they
/// are, other values as JSON); the unknown name as the error.
fn with_params(text: &str, params: &BTreeMap<String, serde_json::Value>) -> Result<String, String> {
    let mut out = String::new();
    let mut rest = text;
    while let Some(at) = rest.find("${params.") {
        out.push_str(&rest[..at]);
        let after = &rest[at + "${params.".len()..];
        let Some(end) = after.find('}') else {
            out.push_str(&rest[at..]);
            return Ok(out);
        };
        let name = &after[..end];
        match params.get(name) {
            Some(serde_json::Value::String(v)) => out.push_str(v),
            Some(v) => out.push_str(&v.to_string()),
            None => return Err(name.to_string()),
        }
        rest = &after[end + 1..];
    }
    out.push_str(rest);
    Ok(out)
}

fn literal_items(src: &Source, values: &Raw, errors: &mut Vec<Diagnostic>) -> Option<Vec<Item>> {
    let RawValue::List(list) = &values.value else {
        errors.push(src.error(values.span, "`values` must be an array"));
        return None;
    };
    let mut seen = BTreeSet::new();
    let mut items = Vec::new();
    for v in list {
        let key = match &v.value {
            RawValue::Str(s) => s.clone(),
            RawValue::Int(i) => i.to_string(),
            _ => {
                errors.push(src.error(
                    v.span,
                    format!(
                        "item names must be strings or integers, found {}",
                        v.type_name()
                    ),
                ));
                return None;
            }
        };
        if let Err(msg) = check_item_key(&key) {
            errors.push(src.error(v.span, msg));
            return None;
        }
        if !seen.insert(key.clone()) {
            errors.push(src.error(v.span, format!("item `{key}` is listed twice")));
            return None;
        }
        items.push(Item {
            fields: [("key".to_string(), key.clone())].into(),
            key,
            line: 0,
        });
    }
    Some(items)
}

/// Item keys appear in instance ids and file names, so keep them tame.
fn check_item_key(key: &str) -> Result<(), String> {
    if key.is_empty() {
        return Err("an item name is empty".into());
    }
    if let Some(c) = key
        .chars()
        .find(|c| !(c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.' | '+')))
    {
        return Err(format!(
            "item name `{key}` contains `{c}`; use letters, digits, `_`, `-`, `.` or `+`"
        ));
    }
    Ok(())
}

fn csv_items(
    src: &Source,
    span: Span,
    path: &Path,
    key_col: Option<&str>,
    key_span: Option<Span>,
) -> Result<Vec<Item>, Diagnostic> {
    let text = crate::bounded::read_text(path, crate::bounded::MANIFEST_LIMIT).map_err(|e| {
        src.error(
            span,
            format!("cannot read manifest {}: {e}", path.display()),
        )
        .with_hint("the path is relative to the pipeline file")
    })?;
    let mut reader = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .from_reader(text.as_bytes());
    let headers: Vec<String> = reader
        .headers()
        .map_err(|e| Diagnostic::at_file(path, format!("bad CSV header: {e}")))?
        .iter()
        .map(str::to_string)
        .collect();
    if headers.is_empty() || headers.iter().all(String::is_empty) {
        return Err(Diagnostic::at_file(path, "manifest has no header row"));
    }
    let key_idx = match key_col {
        Some(k) => headers.iter().position(|h| h == k).ok_or_else(|| {
            src.error(
                key_span.unwrap_or(span),
                format!("manifest {} has no column `{k}`", path.display()),
            )
            .with_hint(format!("columns are: {}", headers.join(", ")))
        })?,
        None => 0,
    };
    let mut items = Vec::new();
    let mut seen: BTreeMap<String, u64> = BTreeMap::new();
    for rec in reader.records() {
        let rec = rec.map_err(|e| {
            let line = e.position().map(|p| p.line()).unwrap_or(0);
            at_line(path, line as usize, format!("bad CSV row: {e}"))
        })?;
        let line = rec.position().map(|p| p.line()).unwrap_or(0);
        let key = rec.get(key_idx).unwrap_or_default().to_string();
        check_item_key(&key).map_err(|m| at_line(path, line as usize, m))?;
        if let Some(first) = seen.insert(key.clone(), line) {
            return Err(at_line(
                path,
                line as usize,
                format!("item `{key}` appears twice (first on line {first})"),
            ));
        }
        let mut fields: BTreeMap<String, String> = headers
            .iter()
            .zip(rec.iter())
            .map(|(h, v)| (h.clone(), v.to_string()))
            .collect();
        fields.insert("key".into(), key.clone());
        items.push(Item {
            key,
            fields,
            line: line as usize,
        });
    }
    if items.is_empty() {
        return Err(src.error(span, format!("manifest {} has no rows", path.display())));
    }
    Ok(items)
}

fn at_line(path: &Path, line: usize, message: String) -> Diagnostic {
    Diagnostic {
        line,
        col: 1,
        ..Diagnostic::at_file(path, message)
    }
}

/// The cells of one CSV line with the 1-based character column where each starts
/// (commas inside double quotes do not split).
fn split_cells(line: &str) -> Vec<(usize, String)> {
    let mut out = Vec::new();
    let (mut start, mut cur, mut quoted) = (1, String::new(), false);
    for (i, c) in line.chars().enumerate() {
        match c {
            '"' => quoted = !quoted,
            ',' if !quoted => {
                out.push((start, std::mem::take(&mut cur)));
                start = i + 2;
            }
            c => cur.push(c),
        }
    }
    out.push((start, cur));
    out
}
