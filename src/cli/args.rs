//! Arguments several commands share: the pipeline file with its `--set` overrides, a
//! sweep's dimensions, and the tolerances of numeric comparisons.

use std::path::PathBuf;

/// The pipeline file and its overrides.
#[derive(clap::Args, Clone)]
pub struct PipelineArgs {
    /// The pipeline file.
    pub pipeline: PathBuf,
    /// Override a parameter: ID.PARAM=VALUE (VALUE is TOML; `params.NAME=VALUE` for
    /// pipeline parameters). Repeatable.
    #[arg(long = "set", value_name = "ID.PARAM=VALUE")]
    pub set: Vec<String>,
}

/// Sweep dimensions from the command line; either replaces the file's `[sweep]`.
#[derive(clap::Args, Clone, Default)]
pub struct SweepDims {
    /// A crossed dimension: NODE.PARAM=v1,v2,... (every combination). Repeatable.
    #[arg(long, value_name = "NODE.PARAM=V1,V2")]
    pub grid: Vec<String>,
    /// A paired dimension: NODE.PARAM=v1,v2,... (all --zip lists side by side, crossed
    /// with the --grid ones). Repeatable.
    #[arg(long, value_name = "NODE.PARAM=V1,V2")]
    pub zip: Vec<String>,
}

impl SweepDims {
    /// Whether any dimension is given.
    pub fn is_empty(&self) -> bool {
        self.grid.is_empty() && self.zip.is_empty()
    }
}

/// Tolerances of numeric comparisons.
#[derive(clap::Args, Clone)]
pub struct TolArgs {
    /// Relative tolerance for every column (|a − b| ≤ atol + rtol·|b|).
    #[arg(long, default_value_t = 0.0)]
    pub rtol: f64,
    /// Absolute tolerance for every column.
    #[arg(long, default_value_t = 0.0)]
    pub atol: f64,
    /// A TOML file of tolerances: `rtol`, `atol` and a `[columns]` table.
    #[arg(long, value_name = "FILE")]
    pub tolerances: Option<PathBuf>,
}
