//! Tables: `table.csv` turns CSV files into a typed `Table`, `table.concat` gathers the
//! tables of many instances (fan-in) into one, with a column naming the item.
//!
//! A `Table` artifact is one file, `table.csv`: RFC 4180, comma-separated, `\n` line
//! ends, a header row, every row as wide as the header. Re-encoding on the way in makes
//! equal tables byte-identical, whatever quoting or line ends the source used.

mod codec;

pub use codec::{Table, read_table, write_table};

use dragflow_engine::{KindSpec, NodeContext, NodeError, NodeKind, ParamSpec, ParamType, PortSpec};
use serde::Deserialize;
use serde_json::json;

/// The file name of a `Table` artifact.
pub const TABLE_FILE: &str = "table.csv";

/// The `table.csv` kind.
pub struct TableCsv {
    spec: KindSpec,
}

#[derive(Deserialize)]
struct TableCsvParams {
    file: String,
    delimiter: String,
}

impl TableCsv {
    /// The kind with its spec.
    pub fn new() -> TableCsv {
        TableCsv {
            spec: KindSpec {
                name: "table.csv".into(),
                version: 1,
                summary: "Reads a CSV file into a Table, checking that every row has every column"
                    .into(),
                doc: "Takes the file named `file`, or the only `.csv` file of the input.".into(),
                inputs: vec![PortSpec::new("files", "FileSet", "files holding the CSV")],
                any_inputs: None,
                outputs: vec![PortSpec::new("table", "Table", "the table")],
                params: vec![
                    ParamSpec::optional(
                        "file",
                        ParamType::Str,
                        json!(""),
                        "which file (default: the only .csv)",
                    ),
                    ParamSpec::optional(
                        "delimiter",
                        ParamType::Str,
                        json!(","),
                        "field delimiter (one character)",
                    )
                    .range(Some(1.0), Some(1.0)),
                ],
            },
        }
    }
}

impl Default for TableCsv {
    fn default() -> Self {
        TableCsv::new()
    }
}

impl NodeKind for TableCsv {
    fn spec(&self) -> &KindSpec {
        &self.spec
    }

    fn check(
        &self,
        params: &dragflow_engine::Params,
        _wired: &[String],
    ) -> Vec<dragflow_engine::ParamIssue> {
        match params.get("delimiter").and_then(|v| v.as_str()) {
            Some(d) if d.len() != 1 => vec![dragflow_engine::ParamIssue {
                param: "delimiter".into(),
                message: format!("delimiter `{d}` must be a single byte"),
                hint: Some("e.g. `delimiter = \";\"`".into()),
            }],
            _ => vec![],
        }
    }

    fn run(&self, ctx: &mut NodeContext<'_>) -> Result<(), NodeError> {
        let p: TableCsvParams = ctx.params_as()?;
        let input = ctx.input("files")?;
        let name = if p.file.is_empty() {
            let csvs: Vec<&String> = input
                .tree
                .files
                .keys()
                .filter(|k| k.ends_with(".csv"))
                .collect();
            match csvs.as_slice() {
                [one] => (*one).clone(),
                [] => return Err(NodeError::new("the input holds no .csv file")),
                many => {
                    return Err(NodeError::new(format!(
                        "the input holds {} .csv files; choose one with `file`",
                        many.len()
                    )));
                }
            }
        } else {
            p.file.clone()
        };
        let bytes = ctx.read_file(input, &name)?;
        let origin = input
            .externals
            .get(&name)
            .map(|p| p.display().to_string())
            .unwrap_or(name.clone());
        let table = read_table(&bytes, p.delimiter.as_bytes()[0], &origin)?;
        write_table(&table, &ctx.out_dir("table")?.join(TABLE_FILE))
    }
}

/// The `table.concat` kind.
pub struct TableConcat {
    spec: KindSpec,
}

#[derive(Deserialize)]
struct ConcatParams {
    item_column: String,
}

impl TableConcat {
    /// The kind with its spec.
    pub fn new() -> TableConcat {
        TableConcat {
            spec: KindSpec {
                name: "table.concat".into(),
                version: 1,
                summary: "Stacks tables with equal columns; gathers all instances of a fanned-out node".into(),
                doc: "When the input gathers a fanned-out node, a first column (`item_column`) holds each row's item."
                    .into(),
                inputs: vec![PortSpec::new("tables", "Table", "the tables").many()],
                any_inputs: None,
                outputs: vec![PortSpec::new("table", "Table", "all rows, in item order")],
                params: vec![ParamSpec::optional(
                    "item_column",
                    ParamType::Str,
                    json!("item"),
                    "name of the column holding the item key (fan-in only)",
                )],
            },
        }
    }
}

impl Default for TableConcat {
    fn default() -> Self {
        TableConcat::new()
    }
}

impl NodeKind for TableConcat {
    fn spec(&self) -> &KindSpec {
        &self.spec
    }

    fn run(&self, ctx: &mut NodeContext<'_>) -> Result<(), NodeError> {
        let p: ConcatParams = ctx.params_as()?;
        let items = ctx.inputs_at("tables");
        let with_item = items.iter().any(|i| i.item.is_some());
        let mut out: Option<Table> = None;
        for (n, it) in items.iter().enumerate() {
            let t = read_table(&ctx.read_file(&it.artifact, TABLE_FILE)?, b',', TABLE_FILE)?;
            let label = it.item.clone().unwrap_or_else(|| format!("#{n}"));
            let acc = out.get_or_insert_with(|| Table {
                header: if with_item {
                    std::iter::once(p.item_column.clone())
                        .chain(t.header.iter().cloned())
                        .collect()
                } else {
                    t.header.clone()
                },
                rows: Vec::new(),
            });
            let expected = if with_item {
                &acc.header[1..]
            } else {
                &acc.header[..]
            };
            if expected != t.header.as_slice() {
                return Err(NodeError::new(format!(
                    "table of item `{label}` has columns [{}], expected [{}]",
                    t.header.join(", "),
                    expected.join(", ")
                )));
            }
            for row in t.rows {
                acc.rows.push(if with_item {
                    std::iter::once(label.clone()).chain(row).collect()
                } else {
                    row
                });
            }
        }
        let table = out.ok_or_else(|| NodeError::new("no tables to concatenate"))?;
        write_table(&table, &ctx.out_dir("table")?.join(TABLE_FILE))
    }
}
