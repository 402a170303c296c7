//! Two small kinds for the engine's own tests (`emit` writes its `value` parameter,
//! `total` sums the values at its `values` input) and a `scan` source (`listed` names
//! the files of its `paths` parameter, which stay where they are), in one registry.

use std::collections::BTreeMap;

use dragflow_cache::{Tree, TreeEntry};
use serde_json::json;

use crate::spec::{KindSpec, NodeKind, ParamSpec, ParamType, PortSpec, Registry};
use crate::{Artifact, NodeContext, NodeError, ScanContext};

struct Emit(KindSpec);
impl NodeKind for Emit {
    fn spec(&self) -> &KindSpec {
        &self.0
    }
    fn run(&self, ctx: &mut NodeContext<'_>) -> Result<(), NodeError> {
        let v = ctx.params["value"].as_i64().unwrap_or(0);
        std::fs::write(ctx.out_dir("value")?.join("v.txt"), v.to_string())
            .map_err(|e| NodeError::new(e.to_string()))
    }
}

struct Total(KindSpec);
impl NodeKind for Total {
    fn spec(&self) -> &KindSpec {
        &self.0
    }
    fn run(&self, ctx: &mut NodeContext<'_>) -> Result<(), NodeError> {
        let mut sum = 0i64;
        for it in ctx.inputs_at("values") {
            let b = ctx.read_file(&it.artifact, "v.txt")?;
            sum += String::from_utf8_lossy(&b).parse::<i64>().unwrap_or(0);
        }
        std::fs::write(ctx.out_dir("total")?.join("v.txt"), sum.to_string())
            .map_err(|e| NodeError::new(e.to_string()))
    }
}

pub(crate) fn spec(
    name: &str,
    inputs: Vec<PortSpec>,
    outputs: Vec<PortSpec>,
    params: Vec<ParamSpec>,
) -> KindSpec {
    KindSpec {
        name: name.into(),
        version: 1,
        summary: String::new(),
        doc: String::new(),
        inputs,
        any_inputs: None,
        outputs,
        params,
    }
}

pub(crate) fn registry() -> Registry {
    let mut r = Registry::new();
    r.register(Emit(spec(
        "emit",
        vec![],
        vec![PortSpec::new("value", "FileSet", "")],
        vec![ParamSpec::optional("value", ParamType::Int, json!(0), "")],
    )));
    r.register(Total(spec(
        "total",
        vec![PortSpec::new("values", "FileSet", "").many()],
        vec![PortSpec::new("total", "FileSet", "")],
        vec![],
    )));
    r.register(Listed(spec(
        "listed",
        vec![],
        vec![PortSpec::new("files", "FileSet", "")],
        vec![ParamSpec::optional(
            "paths",
            ParamType::List(Box::new(ParamType::Str)),
            json!([]),
            "",
        )],
    )));
    r
}

/// A source: the files its `paths` name (relative to the pipeline), hashed where they
/// are.
struct Listed(KindSpec);
impl NodeKind for Listed {
    fn spec(&self) -> &KindSpec {
        &self.0
    }
    fn scan(&self, ctx: &ScanContext<'_>) -> Option<Result<BTreeMap<String, Artifact>, NodeError>> {
        let mut tree = Tree::new("FileSet");
        let mut externals = BTreeMap::new();
        for p in ctx.params["paths"].as_array().into_iter().flatten() {
            let rel = p.as_str().unwrap_or_default();
            let abs = ctx.base_dir.join(rel);
            let bytes = match std::fs::read(&abs) {
                Ok(b) => b,
                Err(e) => return Some(Err(NodeError::new(format!("{rel}: {e}")))),
            };
            let entry = TreeEntry {
                hash: dragflow_cache::hash_bytes(&bytes),
                size: bytes.len() as u64,
            };
            if let Err(e) = tree.insert(rel, entry) {
                return Some(Err(NodeError::new(e.to_string())));
            }
            externals.insert(rel.to_string(), abs);
        }
        let mut a = Artifact::stored(tree);
        a.externals = externals;
        Some(Ok([("files".to_string(), a)].into()))
    }
    fn run(&self, _ctx: &mut NodeContext<'_>) -> Result<(), NodeError> {
        Err(NodeError::new("a source is scanned, not run"))
    }
}
