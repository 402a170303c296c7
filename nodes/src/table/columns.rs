//! Named columns of a table artifact as plain vectors, with the artifact's origin in
//! every message (what the measurement and report kinds read from tracks and truth).

use polars::prelude::{Column, DataFrame, DataType};

use dragflow_engine::{Artifact, NodeContext, NodeError};

use super::{TABLE_FILE, read_table};

/// A table read from an input port.
pub struct Columns {
    /// The table.
    pub df: DataFrame,
    /// `input `port``, for messages.
    pub origin: String,
}

impl Columns {
    /// A table of `cols` with `origin` for its messages (frames already in memory, and
    /// the tests' tables). Columns of unequal length are an error.
    pub fn from_columns(cols: Vec<Column>, origin: &str) -> Result<Columns, NodeError> {
        let df = DataFrame::new_infer_height(cols)
            .map_err(|e| NodeError::new(format!("{origin}: {e}")))?;
        Ok(Columns {
            df,
            origin: origin.to_string(),
        })
    }

    /// Reads the table of `a`, an input on `port`.
    pub fn load(ctx: &NodeContext<'_>, a: &Artifact, port: &str) -> Result<Columns, NodeError> {
        let origin = format!("input `{port}`");
        let df = read_table(ctx.read_file(a, TABLE_FILE)?, &origin)?;
        Ok(Columns { df, origin })
    }

    /// Reads the table `file` (Parquet) of `a`, an input on `port` (artifacts with
    /// several tables, e.g. distributions).
    pub fn load_file(
        ctx: &NodeContext<'_>,
        a: &Artifact,
        file: &str,
        port: &str,
    ) -> Result<Columns, NodeError> {
        let origin = format!("input `{port}`, {file}");
        let df = read_table(ctx.read_file(a, file)?, &origin)?;
        Ok(Columns { df, origin })
    }

    /// A text column (nulls as empty strings).
    pub fn strs(&self, name: &str) -> Result<Vec<String>, NodeError> {
        let c = self.column(name)?;
        let ca = c
            .str()
            .map_err(|e| NodeError::new(format!("{}: column `{name}`: {e}", self.origin)))?;
        Ok((0..ca.len())
            .map(|i| ca.get(i).unwrap_or_default().to_string())
            .collect())
    }

    /// Column `name`, or an error naming the table.
    fn column(&self, name: &str) -> Result<&Column, NodeError> {
        self.df
            .column(name)
            .map_err(|_| NodeError::new(format!("{}: no column `{name}`", self.origin)))
    }

    /// Rows.
    pub fn len(&self) -> usize {
        self.df.height()
    }

    /// Whether the table has no rows.
    pub fn is_empty(&self) -> bool {
        self.df.height() == 0
    }

    /// A numeric column as f64 (nulls as NaN).
    pub fn f64(&self, name: &str) -> Result<Vec<f64>, NodeError> {
        let c = self.column(name)?;
        let c = c
            .cast(&DataType::Float64)
            .map_err(|e| NodeError::new(format!("{}: column `{name}`: {e}", self.origin)))?;
        let ca = c
            .f64()
            .map_err(|e| NodeError::new(format!("{}: column `{name}`: {e}", self.origin)))?;
        Ok((0..ca.len())
            .map(|i| ca.get(i).unwrap_or(f64::NAN))
            .collect())
    }

    /// Three numeric columns as vectors (e.g. `["vx_mps", "vy_mps", "vz_mps"]`).
    pub fn vec3(&self, names: [&str; 3]) -> Result<Vec<nalgebra::Vector3<f64>>, NodeError> {
        let [x, y, z] = [
            self.f64(names[0])?,
            self.f64(names[1])?,
            self.f64(names[2])?,
        ];
        Ok((0..x.len())
            .map(|k| nalgebra::Vector3::new(x[k], y[k], z[k]))
            .collect())
    }

    /// A boolean column (nulls as false).
    pub fn bool(&self, name: &str) -> Result<Vec<bool>, NodeError> {
        let c = self.column(name)?;
        let ca = c
            .bool()
            .map_err(|e| NodeError::new(format!("{}: column `{name}`: {e}", self.origin)))?;
        Ok((0..ca.len()).map(|i| ca.get(i).unwrap_or(false)).collect())
    }

    /// An integer column (frame numbers); non-integers are an error naming the row.
    pub fn i64(&self, name: &str) -> Result<Vec<i64>, NodeError> {
        self.f64(name)?
            .into_iter()
            .enumerate()
            .map(|(k, v)| {
                if v.is_finite() && v.fract() == 0.0 {
                    Ok(v as i64)
                } else {
                    Err(NodeError::new(format!(
                        "{}: column `{name}`, row {k}: {v} is not a whole number",
                        self.origin
                    )))
                }
            })
            .collect()
    }

    /// The `valid` column.
    pub fn valid(&self) -> Result<Vec<bool>, NodeError> {
        self.bool("valid")
    }

    /// The row of each frame number (`frame` column), to join per-frame tables. A frame
    /// that appears twice is an error: a join would silently keep one of its rows.
    pub fn row_of_frame(&self) -> Result<std::collections::BTreeMap<i64, usize>, NodeError> {
        let mut rows = std::collections::BTreeMap::new();
        for (k, f) in self.i64("frame")?.into_iter().enumerate() {
            if let Some(first) = rows.insert(f, k) {
                return Err(NodeError::new(format!(
                    "{}: frame {f} appears twice (rows {first} and {k})",
                    self.origin
                )));
            }
        }
        Ok(rows)
    }
}

/// The `frame`, `valid` and `reason` columns that every per-frame table starts with
/// (tracks, orientations, flow areas): a skipped frame keeps its row and says why.
pub fn frame_status_columns(rows: impl Iterator<Item = (i64, bool, String)>) -> [Column; 3] {
    let (mut frame, mut valid, mut reason) = (Vec::new(), Vec::new(), Vec::new());
    for (f, v, r) in rows {
        frame.push(f);
        valid.push(v);
        reason.push(r);
    }
    [
        Column::new("frame".into(), frame),
        Column::new("valid".into(), valid),
        Column::new("reason".into(), reason),
    ]
}
