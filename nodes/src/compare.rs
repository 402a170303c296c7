//! Numeric comparison of two versions of an output file, for `verify`, `diff` and
//! `baseline check`: tables (Parquet, CSV) column by column, JSON value by value, other
//! text number by number with the words between them equal, anything else byte for byte.
//! Each numeric column (or JSON path, or text) gets its largest absolute and relative
//! difference and the number of values outside the tolerance.

use std::collections::BTreeSet;

use dragflow_engine::Tolerance;
use polars::prelude::{DataFrame, DataType};
use serde_json::Value;

use crate::table::{read_csv, read_table};

/// How one column (or JSON path, or a text's numbers) differs.
#[derive(Clone, Debug, PartialEq)]
pub struct ColumnDiff {
    /// Column name, JSON path (`K1[0][0]`) or `numbers` for text.
    pub column: String,
    /// Largest |now − reference|.
    pub max_abs: f64,
    /// Largest |now − reference| / |reference| (∞ where the reference is 0).
    pub max_rel: f64,
    /// Values outside the tolerance.
    pub beyond: usize,
    /// Values compared.
    pub values: usize,
    /// Row (or position) of the largest relative difference.
    pub worst: usize,
    /// The tolerance applied.
    pub tolerance: Tolerance,
    /// For non-numeric columns: the first differing value, which fails regardless.
    pub mismatch: Option<String>,
}

impl ColumnDiff {
    /// Whether every value is within the tolerance.
    pub fn within(&self) -> bool {
        self.beyond == 0 && self.mismatch.is_none()
    }
}

/// The comparison of one file.
#[derive(Clone, Debug, PartialEq)]
pub struct FileComparison {
    /// The file's path in its artifact.
    pub file: String,
    /// Per column, only those that differ.
    pub columns: Vec<ColumnDiff>,
    /// Why the versions cannot be compared value by value (shape, type, binary), if so.
    pub problem: Option<String>,
}

impl FileComparison {
    /// Whether the versions agree within the tolerances.
    pub fn within(&self) -> bool {
        self.problem.is_none() && self.columns.iter().all(ColumnDiff::within)
    }

    /// One line per differing column: `cd_mean: max abs 3.1e-12, max rel 2.0e-12 (value 4), 0 of 9 beyond rtol 1e-6`.
    pub fn describe(&self) -> Vec<String> {
        if let Some(p) = &self.problem {
            return vec![format!("{}: {p}", self.file)];
        }
        self.columns
            .iter()
            .map(|c| match &c.mismatch {
                Some(m) => format!("{}: {}: {m}", self.file, c.column),
                None => format!(
                    "{}: {}: max abs {:.3e}, max rel {:.3e} (value {}), {} of {} beyond rtol {:e} atol {:e}",
                    self.file, c.column, c.max_abs, c.max_rel, c.worst, c.beyond, c.values,
                    c.tolerance.rtol, c.tolerance.atol
                ),
            })
            .collect()
    }
}

/// Accumulates the differences of one numeric column.
struct Acc {
    diff: ColumnDiff,
}

impl Acc {
    fn new(column: &str, tolerance: Tolerance) -> Acc {
        Acc {
            diff: ColumnDiff {
                column: column.to_string(),
                max_abs: 0.0,
                max_rel: 0.0,
                beyond: 0,
                values: 0,
                worst: 0,
                tolerance,
                mismatch: None,
            },
        }
    }

    fn push(&mut self, at: usize, now: f64, reference: f64) {
        let d = &mut self.diff;
        d.values += 1;
        if now == reference || (now.is_nan() && reference.is_nan()) {
            return;
        }
        let abs = (now - reference).abs();
        let rel = if reference == 0.0 {
            f64::INFINITY
        } else {
            abs / reference.abs()
        };
        let abs = if abs.is_nan() { f64::INFINITY } else { abs };
        let rel = if rel.is_nan() { f64::INFINITY } else { rel };
        if !d.tolerance.agrees(now, reference) {
            d.beyond += 1;
        }
        d.max_abs = d.max_abs.max(abs);
        if rel > d.max_rel || (d.max_rel == 0.0 && abs > 0.0) {
            d.max_rel = rel;
            d.worst = at;
        }
    }

    fn finish(self) -> Option<ColumnDiff> {
        (self.diff.max_abs > 0.0 || self.diff.mismatch.is_some()).then_some(self.diff)
    }
}

fn is_numeric(t: &DataType) -> bool {
    t.is_primitive_numeric() || matches!(t, DataType::Boolean)
}

fn as_f64(df: &DataFrame, name: &str) -> Result<Vec<f64>, String> {
    let c = df
        .column(name)
        .map_err(|e| e.to_string())?
        .cast(&DataType::Float64)
        .map_err(|e| e.to_string())?;
    let ca = c.f64().map_err(|e| e.to_string())?;
    Ok((0..ca.len())
        .map(|i| ca.get(i).unwrap_or(f64::NAN))
        .collect())
}

fn as_text(df: &DataFrame, name: &str) -> Result<Vec<String>, String> {
    let c = df
        .column(name)
        .map_err(|e| e.to_string())?
        .cast(&DataType::String)
        .map_err(|e| e.to_string())?;
    let ca = c.str().map_err(|e| e.to_string())?;
    Ok((0..ca.len())
        .map(|i| ca.get(i).unwrap_or("null").to_string())
        .collect())
}

/// Compares two tables column by column. Columns present in only one, or a different
/// number of rows, make them incomparable.
pub fn compare_tables(
    now: &DataFrame,
    reference: &DataFrame,
    tolerance: &dyn Fn(&str) -> Tolerance,
) -> Result<Vec<ColumnDiff>, String> {
    let names = |df: &DataFrame| -> BTreeSet<String> {
        df.get_column_names()
            .iter()
            .map(|c| c.to_string())
            .collect()
    };
    let (a, b) = (names(now), names(reference));
    if a != b {
        let only_now: Vec<&String> = a.difference(&b).collect();
        let only_ref: Vec<&String> = b.difference(&a).collect();
        return Err(format!(
            "columns differ: only now [{}], only in the reference [{}]",
            only_now
                .iter()
                .map(|s| s.as_str())
                .collect::<Vec<_>>()
                .join(", "),
            only_ref
                .iter()
                .map(|s| s.as_str())
                .collect::<Vec<_>>()
                .join(", ")
        ));
    }
    if now.height() != reference.height() {
        return Err(format!(
            "{} rows now, {} in the reference",
            now.height(),
            reference.height()
        ));
    }
    let mut out = Vec::new();
    for name in reference.get_column_names() {
        let name = name.as_str();
        let (ta, tb) = (
            now.column(name).map_err(|e| e.to_string())?.dtype().clone(),
            reference
                .column(name)
                .map_err(|e| e.to_string())?
                .dtype()
                .clone(),
        );
        let mut acc = Acc::new(name, tolerance(name));
        if is_numeric(&ta) && is_numeric(&tb) {
            let (x, y) = (as_f64(now, name)?, as_f64(reference, name)?);
            for (i, (p, q)) in x.into_iter().zip(y).enumerate() {
                acc.push(i, p, q);
            }
        } else {
            let (x, y) = (as_text(now, name)?, as_text(reference, name)?);
            acc.diff.values = x.len();
            if let Some(i) = (0..x.len()).find(|&i| x[i] != y[i]) {
                acc.diff.mismatch = Some(format!(
                    "row {i}: {:?} now, {:?} in the reference",
                    x[i], y[i]
                ));
                acc.diff.beyond = 1;
            }
        }
        if let Some(d) = acc.finish() {
            out.push(d);
        }
    }
    Ok(out)
}

fn walk_json(
    now: &Value,
    reference: &Value,
    path: &str,
    tol: &dyn Fn(&str) -> Tolerance,
    out: &mut Vec<ColumnDiff>,
) {
    match (now, reference) {
        (Value::Number(a), Value::Number(b)) => {
            let mut acc = Acc::new(path, tol(path));
            acc.push(
                0,
                a.as_f64().unwrap_or(f64::NAN),
                b.as_f64().unwrap_or(f64::NAN),
            );
            out.extend(acc.finish());
        }
        (Value::Array(a), Value::Array(b)) if a.len() == b.len() => {
            for (i, (x, y)) in a.iter().zip(b).enumerate() {
                walk_json(x, y, &format!("{path}[{i}]"), tol, out);
            }
        }
        (Value::Object(a), Value::Object(b)) if a.keys().eq(b.keys()) => {
            for (k, x) in a {
                let p = if path.is_empty() {
                    k.clone()
                } else {
                    format!("{path}.{k}")
                };
                walk_json(x, &b[k], &p, tol, out);
            }
        }
        (a, b) if a == b => {}
        (a, b) => {
            let mut acc = Acc::new(if path.is_empty() { "(root)" } else { path }, tol(path));
            acc.diff.values = 1;
            acc.diff.beyond = 1;
            let short = |v: &Value| {
                let s = v.to_string();
                match s.char_indices().nth(60) {
                    Some((cut, _)) => format!("{}…", &s[..cut]),
                    None => s,
                }
            };
            acc.diff.mismatch = Some(format!("{} now, {} in the reference", short(a), short(b)));
            out.extend(acc.finish());
        }
    }
}

/// Splits text into the words between numbers and the numbers.
fn numbers_of(text: &str) -> (Vec<&str>, Vec<f64>) {
    let bytes = text.as_bytes();
    let (mut words, mut numbers) = (Vec::new(), Vec::new());
    let (mut i, mut start) = (0, 0);
    while i < bytes.len() {
        let c = bytes[i];
        let prev_is_word = i > 0
            && (bytes[i - 1].is_ascii_alphanumeric()
                || bytes[i - 1] == b'_'
                || bytes[i - 1] == b'.');
        let starts_number = !prev_is_word
            && (c.is_ascii_digit()
                || ((c == b'-' || c == b'+' || c == b'.')
                    && bytes
                        .get(i + 1)
                        .is_some_and(|d| d.is_ascii_digit() || *d == b'.')));
        if !starts_number {
            i += 1;
            continue;
        }
        let mut j = i;
        if bytes[j] == b'-' || bytes[j] == b'+' {
            j += 1;
        }
        while j < bytes.len() && (bytes[j].is_ascii_digit() || bytes[j] == b'.') {
            j += 1;
        }
        if j < bytes.len() && (bytes[j] == b'e' || bytes[j] == b'E') {
            let mut k = j + 1;
            if k < bytes.len() && (bytes[k] == b'-' || bytes[k] == b'+') {
                k += 1;
            }
            if k < bytes.len() && bytes[k].is_ascii_digit() {
                while k < bytes.len() && bytes[k].is_ascii_digit() {
                    k += 1;
                }
                j = k;
            }
        }
        if let Ok(v) = text[i..j].parse::<f64>() {
            words.push(&text[start..i]);
            numbers.push(v);
            start = j;
        }
        i = j.max(i + 1);
    }
    words.push(&text[start..]);
    (words, numbers)
}

fn compare_text(now: &str, reference: &str, tol: Tolerance) -> Result<Vec<ColumnDiff>, String> {
    let (wa, na) = numbers_of(now);
    let (wb, nb) = numbers_of(reference);
    if wa != wb {
        let line = now
            .lines()
            .zip(reference.lines())
            .position(|(a, b)| {
                let (x, _) = numbers_of(a);
                let (y, _) = numbers_of(b);
                x != y
            })
            .map(|l| format!(" (line {})", l + 1))
            .unwrap_or_default();
        return Err(format!("the text differs besides its numbers{line}"));
    }
    let mut acc = Acc::new("numbers", tol);
    for (i, (a, b)) in na.into_iter().zip(nb).enumerate() {
        acc.push(i, a, b);
    }
    Ok(acc.finish().into_iter().collect())
}

/// Compares two versions of the file `file` (its extension says how).
pub fn compare_file(
    file: &str,
    now: &[u8],
    reference: &[u8],
    tolerance: &dyn Fn(&str) -> Tolerance,
) -> FileComparison {
    let mut cmp = FileComparison {
        file: file.to_string(),
        columns: Vec::new(),
        problem: None,
    };
    if now == reference {
        return cmp;
    }
    let ext = file
        .rsplit('.')
        .next()
        .unwrap_or_default()
        .to_ascii_lowercase();
    let result = match ext.as_str() {
        "parquet" => read_table(now.to_vec(), file)
            .and_then(|a| read_table(reference.to_vec(), file).map(|b| (a, b)))
            .map_err(|e| e.message)
            .and_then(|(a, b)| compare_tables(&a, &b, tolerance)),
        "csv" => read_csv(now, b',', file)
            .and_then(|a| read_csv(reference, b',', file).map(|b| (a, b)))
            .map_err(|e| e.message)
            .and_then(|(a, b)| compare_tables(&a, &b, tolerance)),
        "json" => match (
            serde_json::from_slice::<Value>(now),
            serde_json::from_slice::<Value>(reference),
        ) {
            (Ok(a), Ok(b)) => {
                let mut out = Vec::new();
                walk_json(&a, &b, "", tolerance, &mut out);
                Ok(out)
            }
            _ => Err("not valid JSON".to_string()),
        },
        _ => match (std::str::from_utf8(now), std::str::from_utf8(reference)) {
            (Ok(a), Ok(b)) => compare_text(a, b, tolerance("numbers")),
            _ => Err("binary file: compared byte for byte, and the bytes differ".to_string()),
        },
    };
    match result {
        Ok(columns) => cmp.columns = columns,
        Err(p) => cmp.problem = Some(p),
    }
    cmp
}

#[cfg(test)]
mod tests {
    use super::*;
    use polars::prelude::Column;

    fn tol(rtol: f64) -> impl Fn(&str) -> Tolerance {
        move |_| Tolerance { rtol, atol: 0.0 }
    }

    #[test]
    fn tables_report_the_largest_differences_per_column() {
        let a = DataFrame::new_infer_height(vec![
            Column::new("x".into(), [1.0, 2.0, 3.0]),
            Column::new("n".into(), [1i64, 2, 3]),
            Column::new("s".into(), ["a", "b", "c"]),
        ])
        .unwrap();
        let b = DataFrame::new_infer_height(vec![
            Column::new("x".into(), [1.0, 2.0 * (1.0 + 1e-9), 3.3]),
            Column::new("n".into(), [1i64, 2, 3]),
            Column::new("s".into(), ["a", "b", "d"]),
        ])
        .unwrap();
        let d = compare_tables(&a, &b, &tol(1e-6)).unwrap();
        assert_eq!(d.len(), 2, "{d:?}");
        let x = &d[0];
        assert_eq!(x.column, "x");
        assert!((x.max_abs - 0.3).abs() < 1e-12);
        assert!((x.max_rel - 0.3 / 3.3).abs() < 1e-12);
        assert_eq!((x.worst, x.beyond, x.values), (2, 1, 3));
        assert_eq!(
            d[1].mismatch.as_deref(),
            Some("row 2: \"c\" now, \"d\" in the reference")
        );
        // Within a looser tolerance the numeric column passes; text never does.
        let d = compare_tables(&a, &b, &tol(0.1)).unwrap();
        assert!(d[0].within() && !d[1].within());
        let short = DataFrame::new_infer_height(vec![Column::new("x".into(), [1.0])]).unwrap();
        assert!(
            compare_tables(&short, &b, &tol(0.0))
                .unwrap_err()
                .contains("columns differ")
        );
    }

    #[test]
    fn json_is_compared_by_path_and_text_by_its_numbers() {
        let a = br#"{"K": [[1066.6584712662536, 0.0]], "name": "left"}"#;
        let b = br#"{"K": [[1066.658471271105, 0.0]], "name": "left"}"#;
        let c = compare_file("calibration.json", a, b, &tol(1e-9));
        assert!(c.within(), "{c:?}");
        assert_eq!(c.columns[0].column, "K[0][0]");
        assert!(
            (c.columns[0].max_rel - 4.55e-12).abs() < 1e-13,
            "{}",
            c.columns[0].max_rel
        );
        let c = compare_file("calibration.json", a, b, &tol(1e-13));
        assert!(!c.within());
        let y1 = "%YAML:1.0\nK1: !!opencv-matrix\n   data: [ 1.0666584712662536e+03, -5.0e-02 ]\n";
        let y2 = "%YAML:1.0\nK1: !!opencv-matrix\n   data: [ 1.066658471271105e+03, -5.0e-02 ]\n";
        let c = compare_file("c.yml", y1.as_bytes(), y2.as_bytes(), &tol(1e-9));
        assert!(c.within(), "{c:?}");
        assert_eq!((c.columns[0].values, c.columns[0].worst), (3, 1));
        let c = compare_file(
            "c.yml",
            y1.as_bytes(),
            y1.replace("K1", "K2").as_bytes(),
            &tol(1.0),
        );
        assert_eq!(
            c.problem.as_deref(),
            Some("the text differs besides its numbers (line 2)")
        );
        let c = compare_file("x.png", &[0, 159, 146, 150], &[0, 159, 146, 151], &tol(1.0));
        assert!(c.problem.unwrap().contains("binary"));
    }

    #[test]
    fn infinity_agrees_only_with_itself() {
        let t = Tolerance {
            rtol: 1.0,
            atol: 1.0,
        };
        assert!(!t.agrees(1.0, f64::INFINITY));
        assert!(!t.agrees(f64::INFINITY, 1.0));
        assert!(!t.agrees(f64::NEG_INFINITY, f64::INFINITY));
        assert!(t.agrees(f64::INFINITY, f64::INFINITY));
        assert!(t.agrees(f64::NAN, f64::NAN) && t.agrees(1.5, 1.0));
    }

    #[test]
    fn numbers_are_found_but_not_inside_names() {
        let (words, numbers) = numbers_of("v2 = -1.5e-3, x_1 3 .5 1e5 p01");
        assert_eq!(numbers, [-1.5e-3, 3.0, 0.5, 1e5]);
        assert_eq!(words, ["v2 = ", ", x_1 ", " ", " ", " p01"]);
    }
}
