//! Reading and writing the canonical CSV encoding of tables.

use std::path::Path;

use dragflow_engine::NodeError;

/// A table of strings: a header and rows of the same width.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Table {
    /// Column names.
    pub header: Vec<String>,
    /// Rows.
    pub rows: Vec<Vec<String>>,
}

/// Parses CSV bytes, naming `origin` and the line in any error.
pub fn read_table(bytes: &[u8], delimiter: u8, origin: &str) -> Result<Table, NodeError> {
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
    let mut rows = Vec::new();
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
        rows.push(rec.iter().map(str::to_string).collect());
    }
    Ok(Table { header, rows })
}

/// Writes the canonical encoding.
pub fn write_table(table: &Table, path: &Path) -> Result<(), NodeError> {
    let mut w = csv::WriterBuilder::new()
        .terminator(csv::Terminator::Any(b'\n'))
        .from_path(path)
        .map_err(|e| NodeError::new(format!("writing {}: {e}", path.display())))?;
    let err = |e: csv::Error| NodeError::new(format!("writing {}: {e}", path.display()));
    w.write_record(&table.header).map_err(err)?;
    for r in &table.rows {
        w.write_record(r).map_err(err)?;
    }
    w.flush()
        .map_err(|e| NodeError::new(format!("writing {}: {e}", path.display())))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn canonical_round_trip_and_ragged_rows() {
        let t = read_table(b"a,b\r\n1,\"x, y\"\r\n2,z\r\n", b',', "t.csv").unwrap();
        assert_eq!(t.rows, vec![vec!["1", "x, y"], vec!["2", "z"]]);
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("t.csv");
        write_table(&t, &p).unwrap();
        assert_eq!(
            std::fs::read_to_string(&p).unwrap(),
            "a,b\n1,\"x, y\"\n2,z\n"
        );
        let e = read_table(b"a,b\n1,2\n3\n", b',', "t.csv").unwrap_err();
        assert!(
            e.message
                .contains("t.csv:3: row has 1 fields, the header has 2"),
            "{}",
            e.message
        );
    }
}
