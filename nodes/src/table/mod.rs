//! Tables: `table.csv` turns CSV files into a typed `Table`, `table.concat` gathers the
//! tables of many instances (fan-in) into one, with a column naming the item.
//!
//! A `Table` artifact is one Parquet file, `table.parquet` (see [`codec`]); `show --out`
//! writes it as CSV too. Re-encoding on the way in makes equal tables byte-identical,
//! whatever quoting or line ends the source used.

pub(crate) mod codec;
pub(crate) mod columns;

pub use codec::{TABLE_FILE, concat, read_csv, read_table, write_csv, write_table};
pub use columns::{Columns, frame_status_columns};

use dragflow_engine::{KindSpec, NodeContext, NodeError, NodeKind, ParamSpec, ParamType, PortSpec};
use polars::prelude::Column;
use serde::Deserialize;
use serde_json::json;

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
        let mut issues = crate::params::decode_issues::<TableCsvParams>(&self.spec, params);
        if let Some(d) = params.get("delimiter").and_then(|v| v.as_str())
            && d.len() != 1
        {
            issues.push(dragflow_engine::ParamIssue {
                param: "delimiter".into(),
                message: format!("delimiter `{d}` must be a single byte"),
                hint: Some("e.g. `delimiter = \";\"`".into()),
            });
        }
        issues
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
            let held = |names: &mut dyn Iterator<Item = &String>| {
                let shown: Vec<String> = names
                    .map(|n| {
                        input
                            .externals
                            .get(n)
                            .map_or_else(|| n.clone(), |p| p.display().to_string())
                    })
                    .collect();
                if shown.is_empty() {
                    "nothing".to_string()
                } else {
                    shown.join(", ")
                }
            };
            match csvs.as_slice() {
                [one] => (*one).clone(),
                [] => {
                    return Err(NodeError::new(format!(
                        "the input holds no .csv file; it holds: {}",
                        held(&mut input.tree.files.keys())
                    )));
                }
                many => {
                    return Err(NodeError::new(format!(
                        "the input holds {} .csv files; choose one with `file`: {}",
                        many.len(),
                        held(&mut many.iter().copied())
                    )));
                }
            }
        } else if input.tree.files.contains_key(&p.file) {
            p.file.clone()
        } else {
            let names: Vec<&str> = input.tree.files.keys().map(String::as_str).collect();
            return Err(NodeError::new(format!(
                "the input has no file `{}`; it holds: {}",
                p.file,
                names.join(", ")
            )));
        };
        let bytes = ctx.read_file(input, &name)?;
        let origin = input
            .externals
            .get(&name)
            .map(|p| p.display().to_string())
            .unwrap_or(name.clone());
        let mut table = read_csv(&bytes, p.delimiter.as_bytes()[0], &origin)?;
        write_table(&mut table, &ctx.out_dir("table")?.join(TABLE_FILE))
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

    fn check(
        &self,
        params: &dragflow_engine::Params,
        _wired: &[String],
    ) -> Vec<dragflow_engine::ParamIssue> {
        crate::params::decode_issues::<ConcatParams>(&self.spec, params)
    }

    fn run(&self, ctx: &mut NodeContext<'_>) -> Result<(), NodeError> {
        let p: ConcatParams = ctx.params_as()?;
        let items = ctx.inputs_at("tables");
        let with_item = items.iter().any(|i| i.item.is_some());
        let mut tables = Vec::with_capacity(items.len());
        for (n, it) in items.iter().enumerate() {
            let label = it.item.clone().unwrap_or_else(|| format!("#{n}"));
            let mut t = read_table(ctx.read_file(&it.artifact, TABLE_FILE)?, &label)?;
            if with_item {
                if t.get_column_names()
                    .iter()
                    .any(|c| c.as_str() == p.item_column)
                {
                    return Err(NodeError::new(format!(
                        "table of `{label}` already has a column `{}`; choose another `item_column`",
                        p.item_column
                    )));
                }
                let col = Column::new(
                    p.item_column.as_str().into(),
                    vec![label.clone(); t.height()],
                );
                t.insert_column(0, col)
                    .map_err(|e| NodeError::new(format!("{label}: {e}")))?;
            }
            tables.push((label, t));
        }
        let mut table = concat(tables)?;
        write_table(&mut table, &ctx.out_dir("table")?.join(TABLE_FILE))
    }
}
