//! `choose`: the one artifact, of its inputs, that exists for this item.
//!
//! A pipeline that takes a particle's geometry from a COLMAP workspace for some rows and
//! from a mesh file for others gives each branch a `when` (docs/pipelines.md,
//! "Conditions"); the nodes after the branches read one `choose` node, whose instance for
//! a row receives whichever branch ran for it. Its ports are named freely (any name is an
//! input); exactly one of them must be connected for an item, and the artifact passes
//! through unchanged (same files, same content hash). A front end with a single branch
//! wires one input: the readers of the shared nodes stay the same in every front end.

use serde::Deserialize;
use serde_json::json;

use dragflow_engine::context::ensure_dir;
use dragflow_engine::spec::ANY;
use dragflow_engine::{
    KindSpec, NodeContext, NodeError, NodeKind, ParamIssue, ParamSpec, ParamType, Params, PortSpec,
};

/// The `choose` kind.
pub struct Choose {
    spec: KindSpec,
}

#[derive(Deserialize)]
struct ChooseParams {
    #[serde(rename = "type")]
    ty: String,
    output: String,
}

impl Choose {
    /// The kind with its spec.
    pub fn new() -> Choose {
        Choose {
            spec: KindSpec {
                name: "choose".into(),
                version: 1,
                summary: "Pass on the one input that exists for this item".into(),
                doc: "Any input port name is accepted (e.g. `inputs = { colmap = \"surface\", file = \"imported\" }`). \
                      For each item exactly one of the inputs must be connected, i.e. its producer's `when` held \
                      for the item; that artifact is passed on unchanged as `out`, of the type the `type` \
                      parameter names (Mesh, StereoFrames, StereoCalibration, ...), which is checked."
                    .into(),
                inputs: vec![],
                any_inputs: Some(ANY.into()),
                outputs: vec![PortSpec::new("out", ANY, "the chosen artifact (named by `output`)")],
                params: vec![
                    ParamSpec::required("type", ParamType::Str, "the artifact type passed on, e.g. Mesh"),
                    ParamSpec::optional(
                        "output",
                        ParamType::Str,
                        json!("out"),
                        "the output port's name, so that readers of a node this one replaces keep their references (`mesh`, `frames`)",
                    ),
                ],
            },
        }
    }
}

impl Default for Choose {
    fn default() -> Self {
        Choose::new()
    }
}

impl NodeKind for Choose {
    fn spec(&self) -> &KindSpec {
        &self.spec
    }

    fn output_types(&self, params: &Params) -> std::collections::BTreeMap<String, String> {
        let ty = params
            .get("type")
            .and_then(|v| v.as_str())
            .unwrap_or(ANY)
            .to_string();
        let port = params
            .get("output")
            .and_then(|v| v.as_str())
            .unwrap_or("out")
            .to_string();
        [(port, ty)].into_iter().collect()
    }

    fn chooses_one_input(&self) -> bool {
        true
    }

    fn check(&self, params: &Params, wired_inputs: &[String]) -> Vec<ParamIssue> {
        let mut out = crate::params::decode_issues::<ChooseParams>(&self.spec, params);
        if wired_inputs.is_empty() {
            out.push(ParamIssue {
                param: "type".into(),
                message: "`choose` has no inputs to choose from".into(),
                hint: Some("wire one input per branch: `inputs = { a = \"X\", b = \"Y\" }`".into()),
            });
        }
        if params
            .get("type")
            .and_then(|v| v.as_str())
            .is_some_and(str::is_empty)
        {
            out.push(ParamIssue {
                param: "type".into(),
                message: "`type` is empty".into(),
                hint: Some("name the artifact type, e.g. `type = \"Mesh\"`".into()),
            });
        }
        out
    }

    fn run(&self, ctx: &mut NodeContext<'_>) -> Result<(), NodeError> {
        let p: ChooseParams = ctx.params_as()?;
        let present: Vec<(&String, usize)> = ctx
            .inputs
            .iter()
            .map(|(port, items)| (port, items.len()))
            .filter(|(_, n)| *n > 0)
            .collect();
        let chosen = match present.as_slice() {
            [(port, 1)] => (*port).clone(),
            [] => {
                return Err(NodeError::new(format!(
                    "{}: none of the branches exists for this item (each input's `when` was false); \
                     make exactly one branch's `when` hold for every item",
                    ctx.instance
                )));
            }
            many => {
                let names: Vec<String> = many.iter().map(|(p, n)| format!("`{p}` ({n})")).collect();
                return Err(NodeError::new(format!(
                    "{}: exactly one input must exist for this item, found {}; the branches' `when` \
                     conditions overlap, make them exclusive",
                    ctx.instance,
                    names.join(", ")
                )));
            }
        };
        let artifact = ctx.input(&chosen)?.clone();
        if artifact.ty() != p.ty {
            return Err(NodeError::new(format!(
                "input `{chosen}` is a {}, but this `choose` passes on {} (its `type`)",
                artifact.ty(),
                p.ty
            )));
        }
        let out = ctx.out_dir(&p.output)?;
        for rel in artifact.tree.files.keys() {
            let bytes = ctx.read_file(&artifact, rel)?;
            let dest = out.join(rel);
            if let Some(dir) = dest.parent() {
                ensure_dir(dir)
                    .map_err(|e| NodeError::new(format!("creating {}: {e}", dir.display())))?;
            }
            std::fs::write(&dest, bytes)
                .map_err(|e| NodeError::new(format!("writing {}: {e}", dest.display())))?;
        }
        Ok(())
    }
}
