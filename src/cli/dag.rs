//! `dragflow dag`: the node-level graph as Graphviz dot or a Mermaid flowchart.

use std::path::Path;

use super::{CmdResult, load};

fn esc(s: &str) -> String {
    s.replace('\\', "\\\\").replace('"', "\\\"")
}

/// `dragflow dag`.
#[derive(clap::Args)]
pub struct DagCmd {
    #[command(flatten)]
    p: super::args::PipelineArgs,
    /// Output format.
    #[arg(long, value_enum, default_value = "dot")]
    format: DagFormat,
}

/// `dag --format`.
#[derive(Clone, Copy, clap::ValueEnum)]
enum DagFormat {
    /// Graphviz.
    Dot,
    /// Mermaid flowchart.
    Mermaid,
}

impl DagCmd {
    /// Runs the command.
    pub fn exec(self) -> CmdResult {
        dag(
            &self.p.pipeline,
            &self.p.set,
            matches!(self.format, DagFormat::Mermaid),
        )
    }
}

/// Prints the graph of `path` as Graphviz, or Mermaid.
pub fn dag(path: &Path, sets: &[String], mermaid: bool) -> CmdResult {
    let l = load(path, sets)?;
    let p = &l.pipeline;
    let label = |id: &str| {
        let n = &p.nodes[id];
        let fan = n
            .foreach
            .as_ref()
            .map(|(a, _)| {
                format!(
                    " ×{} {a}",
                    p.axes.get(a).map(|x| x.items.len()).unwrap_or(0)
                )
            })
            .unwrap_or_default();
        (n.kind.clone(), fan)
    };
    let mut out = String::new();
    if mermaid {
        out.push_str("flowchart LR\n");
        for id in p.nodes.keys() {
            let (kind, fan) = label(id);
            out.push_str(&format!(
                "  {id}[\"{}<br/><i>{}</i>{}\"]\n",
                esc(id),
                esc(&kind),
                esc(&fan)
            ));
        }
        for (from, to, port) in &l.graph.edges {
            out.push_str(&format!("  {from} -->|{}| {to}\n", esc(port)));
        }
    } else {
        out.push_str(&format!(
            "digraph \"{}\" {{\n  rankdir=LR;\n  node [shape=box, fontname=\"sans-serif\"];\n",
            esc(&p.name)
        ));
        for id in p.nodes.keys() {
            let (kind, fan) = label(id);
            let style = if fan.is_empty() {
                ""
            } else {
                ", style=\"rounded,bold\""
            };
            out.push_str(&format!(
                "  \"{}\" [label=\"{}\\n{}{}\"{style}];\n",
                esc(id),
                esc(id),
                esc(&kind),
                esc(&fan)
            ));
        }
        for (from, to, port) in &l.graph.edges {
            out.push_str(&format!(
                "  \"{}\" -> \"{}\" [label=\"{}\"];\n",
                esc(from),
                esc(to),
                esc(port)
            ));
        }
        out.push_str("}\n");
    }
    print!("{out}");
    Ok(0)
}
