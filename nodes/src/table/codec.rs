//! The `Table` artifact: one Parquet file, `table.parquet`, written by Polars.
//!
//! Tables come in as CSV (parsed with the `csv` crate, so errors name the file and line),
//! get a type per column (integer, number, boolean or text: the narrowest that fits every
//! non-empty value; empty fields are nulls), and are stored as Parquet with fixed writer
//! options, so equal tables are equal bytes and hash the same on every machine.

use std::fs::File;
use std::io::Cursor;
use std::path::Path;

use dragflow_engine::NodeError;
use polars::prelude::*;
use polars_io::prelude::*;

/// The file name of a `Table` artifact.
pub const TABLE_FILE: &str = "table.parquet";

fn polars_err(what: &str) -> impl Fn(PolarsError) -> NodeError + '_ {
    move |e| NodeError::new(format!("{what}: {e}"))
}

/// The narrowest type that holds every non-empty value of a column.
fn infer(values: &[&str]) -> DataType {
    let present: Vec<&str> = values.iter().copied().filter(|v| !v.is_empty()).collect();
    if present.is_empty() {
        DataType::String
    } else if present.iter().all(|v| v.parse::<i64>().is_ok()) {
        DataType::Int64
    } else if present.iter().all(|v| v.parse::<f64>().is_ok()) {
        DataType::Float64
    } else if present.iter().all(|v| *v == "true" || *v == "false") {
        DataType::Boolean
    } else {
        DataType::String
    }
}

fn column(name: &str, values: &[&str]) -> Column {
    let name = PlSmallStr::from(name);
    fn opt<'a>(v: &&'a str) -> Option<&'a str> {
        (!v.is_empty()).then_some(*v)
    }
    match infer(values) {
        DataType::Int64 => Column::new(
            name,
            values
                .iter()
                .map(|v| opt(v).and_then(|x| x.parse::<i64>().ok()))
                .collect::<Vec<_>>(),
        ),
        DataType::Float64 => Column::new(
            name,
            values
                .iter()
                .map(|v| opt(v).and_then(|x| x.parse::<f64>().ok()))
                .collect::<Vec<_>>(),
        ),
        DataType::Boolean => Column::new(
            name,
            values
                .iter()
                .map(|v| opt(v).map(|x| x == "true"))
                .collect::<Vec<_>>(),
        ),
        _ => Column::new(
            name,
            values
                .iter()
                .map(|v| opt(v).map(str::to_string))
                .collect::<Vec<_>>(),
        ),
    }
}

/// Parses CSV bytes into a typed table, naming `origin` and the line in any error.
pub fn read_csv(bytes: &[u8], delimiter: u8, origin: &str) -> Result<DataFrame, NodeError> {
    let mut reader = csv::ReaderBuilder::new()
        .delimiter(delimiter)
        .flexible(true)
        .from_reader(bytes);
    let header: Vec<String> = reader
        .headers()
        .map_err(|e| NodeError::new(format!("{origin}: bad header: {e}")))?
        .iter()
        .map(str::to_string)
        .collect();
    if header.is_empty() || header.iter().all(String::is_empty) {
        return Err(NodeError::new(format!("{origin}: no header row")));
    }
    let mut seen = std::collections::BTreeSet::new();
    for h in &header {
        if !seen.insert(h) {
            return Err(NodeError::new(format!(
                "{origin}:1: column `{h}` appears twice"
            )));
        }
    }
    let mut cells: Vec<Vec<String>> = vec![Vec::new(); header.len()];
    for rec in reader.records() {
        let rec = rec.map_err(|e| {
            let line = e.position().map(|p| p.line()).unwrap_or(0);
            NodeError::new(format!("{origin}:{line}: bad CSV: {e}"))
        })?;
        if rec.len() != header.len() {
            let line = rec.position().map(|p| p.line()).unwrap_or(0);
            return Err(NodeError::new(format!(
                "{origin}:{line}: row has {} fields, the header has {}",
                rec.len(),
                header.len()
            )));
        }
        for (c, v) in cells.iter_mut().zip(rec.iter()) {
            c.push(v.to_string());
        }
    }
    let columns: Vec<Column> = header
        .iter()
        .zip(&cells)
        .map(|(h, vals)| column(h, &vals.iter().map(String::as_str).collect::<Vec<_>>()))
        .collect();
    DataFrame::new_infer_height(columns).map_err(polars_err(origin))
}

/// Writes the canonical encoding of a table.
pub fn write_table(df: &mut DataFrame, path: &Path) -> Result<(), NodeError> {
    let what = path.display().to_string();
    let f = File::create(path).map_err(|e| NodeError::new(format!("writing {what}: {e}")))?;
    ParquetWriter::new(f)
        .with_compression(ParquetCompression::Zstd(None))
        .finish(df)
        .map_err(polars_err(&what))?;
    Ok(())
}

/// Reads a table from the bytes of its Parquet file.
pub fn read_table(bytes: Vec<u8>, origin: &str) -> Result<DataFrame, NodeError> {
    ParquetReader::new(Cursor::new(bytes))
        .finish()
        .map_err(polars_err(origin))
}

/// Writes a table as CSV (for `show --out`).
pub fn write_csv(df: &mut DataFrame, path: &Path) -> Result<(), NodeError> {
    let what = path.display().to_string();
    let mut bytes = Vec::new();
    CsvWriter::new(&mut bytes)
        .include_header(true)
        .finish(df)
        .map_err(polars_err(&what))?;
    // Through a new file renamed into place: a link planted at `path` (in a folder
    // others may write to) is replaced, not written through.
    dragflow_cache::write_new(path, &bytes).map_err(|e| NodeError::new(e.to_string()))
}

/// Stacks tables with the same column names. Integer and float columns of one name
/// become floats; other type differences become text.
pub fn concat(mut tables: Vec<(String, DataFrame)>) -> Result<DataFrame, NodeError> {
    let Some((_, first)) = tables.first() else {
        return Err(NodeError::new("no tables to concatenate"));
    };
    let names: Vec<PlSmallStr> = first.get_column_names_owned();
    let mut types: Vec<DataType> = first.columns().iter().map(|c| c.dtype().clone()).collect();
    for (label, t) in &tables {
        let theirs = t.get_column_names_owned();
        if theirs != names {
            return Err(NodeError::new(format!(
                "table of `{label}` has columns [{}], expected [{}]",
                theirs.join(", "),
                names.join(", ")
            )));
        }
        for (ty, c) in types.iter_mut().zip(t.columns()) {
            *ty = match (&*ty, c.dtype()) {
                (a, b) if a == b => a.clone(),
                (DataType::Null, b) => b.clone(),
                (a, DataType::Null) => a.clone(),
                (DataType::Int64 | DataType::Float64, DataType::Int64 | DataType::Float64) => {
                    DataType::Float64
                }
                _ => DataType::String,
            };
        }
    }
    let mut out: Option<DataFrame> = None;
    for (label, t) in tables.iter_mut() {
        let cast: Vec<Column> = t
            .columns()
            .iter()
            .zip(&types)
            .map(|(c, ty)| c.cast(ty))
            .collect::<PolarsResult<_>>()
            .map_err(polars_err(label))?;
        let t = DataFrame::new_infer_height(cast).map_err(polars_err(label))?;
        match &mut out {
            None => out = Some(t),
            Some(acc) => {
                acc.vstack_mut_owned(t).map_err(polars_err(label))?;
            }
        }
    }
    let mut df = out.ok_or_else(|| NodeError::new("no tables to concatenate"))?;
    df.rechunk_mut();
    Ok(df)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn types_are_inferred_and_parquet_is_deterministic() {
        let df = read_csv(
            b"id,n,x,ok,s\r\na,1,1.5,true,\"p, q\"\r\nb,2,,false,r\r\n",
            b',',
            "t.csv",
        )
        .unwrap();
        let types: Vec<String> = df.columns().iter().map(|c| c.dtype().to_string()).collect();
        assert_eq!(types, ["str", "i64", "f64", "bool", "str"]);
        assert_eq!(df.column("x").unwrap().null_count(), 1);
        let d = tempfile::tempdir().unwrap();
        let (a, b) = (d.path().join("a.parquet"), d.path().join("b.parquet"));
        write_table(&mut df.clone(), &a).unwrap();
        write_table(&mut df.clone(), &b).unwrap();
        assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
        let back = read_table(std::fs::read(&a).unwrap(), "a").unwrap();
        assert!(back.equals_missing(&df));
        let e = read_csv(b"a,b\n1,2\n3\n", b',', "t.csv").unwrap_err();
        assert!(
            e.message
                .contains("t.csv:3: row has 1 fields, the header has 2"),
            "{}",
            e.message
        );
    }

    #[test]
    fn concat_widens_numbers_and_checks_columns() {
        let a = read_csv(b"m\n4\n", b',', "a").unwrap();
        let b = read_csv(b"m\n2.5\n", b',', "b").unwrap();
        let c = concat(vec![("a".into(), a.clone()), ("b".into(), b)]).unwrap();
        assert_eq!(c.column("m").unwrap().dtype(), &DataType::Float64);
        assert_eq!(c.height(), 2);
        let bad = read_csv(b"n\n1\n", b',', "c").unwrap();
        let e = concat(vec![("a".into(), a), ("c".into(), bad)]).unwrap_err();
        assert!(
            e.message
                .contains("table of `c` has columns [n], expected [m]"),
            "{}",
            e.message
        );
    }
}
