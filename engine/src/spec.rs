//! Node kinds as the engine sees them: their ports, parameters and behaviour, and the
//! registry that maps kind names to implementations.

use std::collections::BTreeMap;
use std::fmt;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use serde::{Deserialize, Serialize};
use serde_json::Value;

use crate::artifact::{Artifact, InputItem};
use crate::context::{NodeContext, ScanContext};
use crate::types::{TypeSpec, TypeTable};

/// Resolved parameters of one node instance: name -> canonical JSON value.
pub type Params = BTreeMap<String, Value>;

/// The artifact type that matches every other, for ports that take anything.
pub const ANY: &str = "Any";

/// Type of a parameter; values are checked against it before anything runs.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ParamType {
    /// A whole number.
    Int,
    /// A number (an integer literal is accepted and stored as a float).
    Float,
    /// `true` or `false`.
    Bool,
    /// Any string.
    Str,
    /// A path, relative to the pipeline file's directory.
    Path,
    /// One of a fixed set of strings.
    Choice(Vec<String>),
    /// A list of values of one type.
    List(Box<ParamType>),
    /// A table from string keys to values of one type.
    Map(Box<ParamType>),
}

impl fmt::Display for ParamType {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ParamType::Int => f.write_str("integer"),
            ParamType::Float => f.write_str("number"),
            ParamType::Bool => f.write_str("boolean"),
            ParamType::Str => f.write_str("string"),
            ParamType::Path => f.write_str("path"),
            ParamType::Choice(c) => write!(f, "one of {}", c.join(" | ")),
            ParamType::List(t) => write!(f, "list of {t}"),
            ParamType::Map(t) => write!(f, "table of {t}"),
        }
    }
}

/// One parameter of a kind.
#[derive(Clone, Debug, Serialize)]
pub struct ParamSpec {
    /// Name as written in the pipeline file (units in the name: `square_mm`).
    pub name: String,
    /// Type.
    #[serde(rename = "type")]
    pub ty: ParamType,
    /// Default; `None` means the parameter is required.
    pub default: Option<Value>,
    /// Unit, for documentation (`mm`, `s`, `px`).
    pub unit: Option<String>,
    /// Smallest allowed value (numbers) or length (lists, strings).
    pub min: Option<f64>,
    /// Largest allowed value (numbers) or length (lists, strings).
    pub max: Option<f64>,
    /// What it does.
    pub doc: String,
    /// For a resolution-like parameter (a bank size, a grid spacing): which way of it the
    /// computation gets finer, so that a sweep can check convergence between its two
    /// finest values. `None` for every other parameter.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub resolution: Option<Finer>,
}

/// Which values of a resolution-like parameter are the finer ones.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Finer {
    /// Larger values resolve more (a number of views, of points).
    Larger,
    /// Smaller values resolve more (a spacing, a tolerance).
    Smaller,
}

impl ParamSpec {
    /// A required parameter.
    pub fn required(name: &str, ty: ParamType, doc: &str) -> ParamSpec {
        ParamSpec {
            name: name.into(),
            ty,
            default: None,
            unit: None,
            min: None,
            max: None,
            doc: doc.into(),
            resolution: None,
        }
    }

    /// An optional parameter with a default.
    pub fn optional(name: &str, ty: ParamType, default: Value, doc: &str) -> ParamSpec {
        ParamSpec {
            default: Some(default),
            ..ParamSpec::required(name, ty, doc)
        }
    }

    /// Sets the unit.
    pub fn unit(mut self, unit: &str) -> ParamSpec {
        self.unit = Some(unit.into());
        self
    }

    /// Marks a resolution-like parameter: `finer` says which of its values resolve more.
    pub fn resolution(mut self, finer: Finer) -> ParamSpec {
        self.resolution = Some(finer);
        self
    }

    /// Sets the allowed range.
    pub fn range(mut self, min: Option<f64>, max: Option<f64>) -> ParamSpec {
        self.min = min;
        self.max = max;
        self
    }
}

/// One input or output port of a kind.
#[derive(Clone, Debug, Serialize)]
pub struct PortSpec {
    /// Port name.
    pub name: String,
    /// Artifact type (`FileSet`, `Table`, `Mesh`, ... or `Any`).
    #[serde(rename = "type")]
    pub ty: String,
    /// Input ports only: takes a list (fan-in of all instances of a fanned-out node).
    pub many: bool,
    /// Input ports only: may be left unconnected.
    pub optional: bool,
    /// What flows through it.
    pub doc: String,
    /// Input ports only: columns the kind reads from the table it receives. Checked when
    /// the pipeline is loaded against the producer's declared columns (where its type
    /// declares them, [`crate::types::TypeSpec::columns`]).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub columns: Vec<String>,
}

impl PortSpec {
    /// A port carrying one artifact of type `ty`.
    pub fn new(name: &str, ty: &str, doc: &str) -> PortSpec {
        PortSpec {
            name: name.into(),
            ty: ty.into(),
            many: false,
            optional: false,
            doc: doc.into(),
            columns: Vec::new(),
        }
    }

    /// Says which columns an input port's kind reads from the table it receives.
    pub fn needs_columns(mut self, columns: &[&str]) -> PortSpec {
        self.columns = columns.iter().map(|c| c.to_string()).collect();
        self
    }

    /// Marks an input port as taking a list (fan-in).
    pub fn many(mut self) -> PortSpec {
        self.many = true;
        self
    }

    /// Marks an input port as optional.
    pub fn optional(mut self) -> PortSpec {
        self.optional = true;
        self
    }
}

/// The static description of a kind.
#[derive(Clone, Debug, Serialize)]
pub struct KindSpec {
    /// Name used in pipeline files (`track.stereo`).
    pub name: String,
    /// Bumped whenever the kind's results change, so old cache entries stop matching.
    pub version: u32,
    /// One line.
    pub summary: String,
    /// Longer description.
    pub doc: String,
    /// Fixed input ports.
    pub inputs: Vec<PortSpec>,
    /// If set, any input port name is accepted, with this artifact type (used by `exec`).
    pub any_inputs: Option<String>,
    /// Output ports.
    pub outputs: Vec<PortSpec>,
    /// Parameters.
    pub params: Vec<ParamSpec>,
}

impl KindSpec {
    /// The parameter called `name`.
    pub fn param(&self, name: &str) -> Option<&ParamSpec> {
        self.params.iter().find(|p| p.name == name)
    }

    /// The input port called `name` (or a synthesised one for kinds with `any_inputs`).
    pub fn input(&self, name: &str) -> Option<PortSpec> {
        self.inputs
            .iter()
            .find(|p| p.name == name)
            .cloned()
            .or_else(|| {
                self.any_inputs
                    .as_ref()
                    .map(|ty| PortSpec::new(name, ty, "").many())
            })
    }
}

/// A problem a kind finds in its own parameters beyond their types.
#[derive(Clone, Debug)]
pub struct ParamIssue {
    /// The parameter at fault (its value is pointed at).
    pub param: String,
    /// What is wrong.
    pub message: String,
    /// How to fix it.
    pub hint: Option<String>,
}

/// Why a node failed.
#[derive(Clone, Debug, thiserror::Error)]
#[error("{message}")]
pub struct NodeError {
    /// One line.
    pub message: String,
    /// More (e.g. the tail of a command's stderr).
    pub details: Option<String>,
}

impl NodeError {
    /// A failure with a message.
    pub fn new(message: impl Into<String>) -> NodeError {
        NodeError {
            message: message.into(),
            details: None,
        }
    }

    /// Adds details.
    pub fn with_details(mut self, details: impl Into<String>) -> NodeError {
        self.details = Some(details.into());
        self
    }
}

impl From<dragflow_cache::CacheError> for NodeError {
    fn from(e: dragflow_cache::CacheError) -> Self {
        NodeError::new(e.to_string())
    }
}

/// A node kind: what the engine needs to validate, key and run it.
pub trait NodeKind: Send + Sync {
    /// Ports, parameters, version.
    fn spec(&self) -> &KindSpec;

    /// Output port -> artifact type for these parameters (default: as in the spec).
    fn output_types(&self, _params: &Params) -> BTreeMap<String, String> {
        self.spec()
            .outputs
            .iter()
            .map(|p| (p.name.clone(), p.ty.clone()))
            .collect()
    }

    /// Whether each instance reads exactly one of its wired inputs, the others' producers
    /// having no instance for its item (`choose`): the graph then refuses an item for
    /// which none or several exist, naming them, instead of leaving the item out.
    fn chooses_one_input(&self) -> bool {
        false
    }

    /// Checks beyond parameter types, given the names of the wired input ports.
    fn check(&self, _params: &Params, _wired_inputs: &[String]) -> Vec<ParamIssue> {
        Vec::new()
    }

    /// For source kinds (files from disk): produce the outputs directly from the outside
    /// world on every run. Their hashes form the key, so a source is "cached" when the
    /// outside world did not change. Other kinds return `None`.
    fn scan(
        &self,
        _ctx: &ScanContext<'_>,
    ) -> Option<Result<BTreeMap<String, Artifact>, NodeError>> {
        None
    }

    /// Environment variables (name → value, read from this process's environment now)
    /// that `run` will pass to a program it starts. They are part of the key, so that a
    /// cached result is only reused when the program would have seen the same values.
    /// Default: none (kinds that start no program, or pass it nothing).
    fn environment(&self, _params: &Params) -> BTreeMap<String, String> {
        BTreeMap::new()
    }

    /// How far this kind's outputs may differ between machines (OpenCV and BLAS builds,
    /// CPUs) while meaning the same result: `verify` compares a differing output's
    /// numbers within it and says so. On one machine every kind is bit-stable (run to
    /// run and across `-j`); `None` (the default) means bit-identical everywhere.
    fn tolerance(&self) -> Option<Tolerance> {
        None
    }

    /// What `run` creates in its scratch and output directories before it reads
    /// anything there, for these parameters and inputs. The engine hands `run` these
    /// ready, and scratch space is reused between jobs of the same layout, which spares
    /// every job the creation and removal of its directories (about 0.2 ms each on ext4,
    /// the bulk of a quick job's overhead) and of the inodes of the files listed. Default:
    /// nothing beyond the output directories.
    fn scratch_layout(
        &self,
        _params: &Params,
        _inputs: &BTreeMap<String, Vec<InputItem>>,
    ) -> ScratchLayout {
        ScratchLayout::default()
    }

    /// Computes the outputs: each output port's files go into `ctx.out_dir(port)`.
    fn run(&self, ctx: &mut NodeContext<'_>) -> Result<(), NodeError>;
}

/// Directories and files a kind creates in a job's scratch (`ctx.scratch()`) and output
/// directories (`ctx.out_dir(port)`) before it reads anything there: see
/// [`NodeKind::scratch_layout`]. Paths are relative, without `..`; others are ignored
/// (`run` makes those itself, as it would anyway).
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct ScratchLayout {
    dirs: Vec<PathBuf>,
    files: Vec<PathBuf>,
}

impl ScratchLayout {
    /// A directory below `ctx.scratch()`; it is there, empty, when `run` starts.
    pub fn dir(&mut self, rel: impl AsRef<Path>) {
        if let Some(p) = plain(rel.as_ref()) {
            self.dirs.push(Path::new(WORK_DIR).join(p));
        }
    }

    /// A file below `ctx.scratch()` that `run` creates, truncating, before it reads it:
    /// its directory is there when `run` starts, and the file may be, empty.
    pub fn file(&mut self, rel: impl AsRef<Path>) {
        if let Some(p) = plain(rel.as_ref()) {
            self.files.push(Path::new(WORK_DIR).join(p));
        }
    }

    /// A file of output `port` that `run` creates, truncating, before it reads it.
    pub fn output_file(&mut self, port: &str, rel: impl AsRef<Path>) {
        if let (Some(port), Some(p)) = (plain(Path::new(port)), plain(rel.as_ref())) {
            self.files.push(Path::new(OUT_DIR).join(port).join(p));
        }
    }

    /// The directories and files, relative to the job's scratch root.
    pub(crate) fn into_parts(self) -> (Vec<PathBuf>, Vec<PathBuf>) {
        (self.dirs, self.files)
    }
}

/// Below a job's scratch root: the kind's scratch, and the output directories.
pub(crate) const WORK_DIR: &str = "work";
/// See [`WORK_DIR`].
pub(crate) const OUT_DIR: &str = "out";

/// `p` if it is a plain relative path (names only, at least one).
fn plain(p: &Path) -> Option<&Path> {
    let names = p
        .components()
        .all(|c| matches!(c, std::path::Component::Normal(_)));
    (names && p.components().next().is_some()).then_some(p)
}

/// A numeric tolerance: `a` and `b` agree when `|a − b| ≤ atol + rtol·|b|` (NumPy's
/// `isclose`, `b` the reference).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Tolerance {
    /// Relative part.
    #[serde(default)]
    pub rtol: f64,
    /// Absolute part.
    #[serde(default)]
    pub atol: f64,
}

impl Tolerance {
    /// Whether `a` agrees with the reference `b` (NaN agrees with NaN, infinities with
    /// themselves).
    pub fn agrees(&self, a: f64, b: f64) -> bool {
        if a == b || (a.is_nan() && b.is_nan()) {
            return true;
        }
        // `inf ≤ atol + rtol·inf` would hold for any finite `a`.
        if a.is_infinite() || b.is_infinite() {
            return false;
        }
        (a - b).abs() <= self.atol + self.rtol * b.abs()
    }

    /// The looser of two tolerances, part by part.
    pub fn max(self, other: Tolerance) -> Tolerance {
        Tolerance {
            rtol: self.rtol.max(other.rtol),
            atol: self.atol.max(other.atol),
        }
    }
}

/// All known kinds, by name, and the artifact types they declare.
#[derive(Clone, Default)]
pub struct Registry {
    kinds: BTreeMap<String, Arc<dyn NodeKind>>,
    types: TypeTable,
}

impl Registry {
    /// An empty registry.
    pub fn new() -> Registry {
        Registry::default()
    }

    /// Adds a kind (replacing one of the same name).
    pub fn register(&mut self, kind: impl NodeKind + 'static) {
        let name = kind.spec().name.clone();
        self.kinds.insert(name, Arc::new(kind));
    }

    /// The kind called `name`.
    pub fn get(&self, name: &str) -> Option<&Arc<dyn NodeKind>> {
        self.kinds.get(name)
    }

    /// All kind names, sorted.
    pub fn names(&self) -> impl Iterator<Item = &str> {
        self.kinds.keys().map(String::as_str)
    }

    /// All kinds, sorted by name.
    pub fn kinds(&self) -> impl Iterator<Item = &Arc<dyn NodeKind>> {
        self.kinds.values()
    }

    /// Declares an artifact type (replacing one of the same name).
    pub fn declare_type(&mut self, spec: TypeSpec) {
        self.types.declare(spec);
    }

    /// The declared artifact types.
    pub fn types(&self) -> &TypeTable {
        &self.types
    }
}
