//! `dragflow nodes`: the node-kind registry.

use dragflow_engine::types::TypeSpec;

use super::{CliError, CmdResult};

/// `dragflow nodes`.
#[derive(clap::Args)]
pub struct NodesCmd {
    /// A kind name.
    kind: Option<String>,
    /// Print JSON.
    #[arg(long)]
    json: bool,
    /// Print the reference of every kind and artifact type as Markdown (docs/reference.md).
    #[arg(long, conflicts_with_all = ["kind", "json"])]
    markdown: bool,
}

impl NodesCmd {
    /// Runs the command.
    pub fn exec(self) -> CmdResult {
        if self.markdown {
            print!(
                "{}",
                dragflow_nodes::reference::markdown(&dragflow_nodes::registry())
            );
            return Ok(0);
        }
        nodes(self.kind.as_deref(), self.json)
    }
}

/// `dragflow nodes [KIND]`.
pub fn nodes(kind: Option<&str>, json: bool) -> CmdResult {
    let reg = dragflow_nodes::registry();
    let Some(name) = kind else {
        if json {
            let all: Vec<_> = reg.kinds().map(|k| k.spec().clone()).collect();
            println!("{}", serde_json::to_string_pretty(&all).unwrap_or_default());
        } else {
            for k in reg.kinds() {
                let s = k.spec();
                println!("{:<16} v{:<3} {}", s.name, s.version, s.summary);
            }
        }
        return Ok(0);
    };
    let Some(k) = reg.get(name) else {
        let hint = dragflow_engine::diag::did_you_mean(name, reg.names())
            .map(|h| format!("\n  = hint: {h}"))
            .unwrap_or_default();
        return Err(CliError::bad_input(format!(
            "error: unknown kind `{name}`{hint}"
        )));
    };
    let s = k.spec();
    // The declared types of the kind's ports, once each, in port order.
    let mut types: Vec<&TypeSpec> = Vec::new();
    for p in s.inputs.iter().chain(&s.outputs) {
        if let Some(t) = reg.types().get(&p.ty)
            && !types.iter().any(|u| u.name == t.name)
        {
            types.push(t);
        }
    }
    if json {
        let mut v = serde_json::to_value(s).unwrap_or_default();
        if let Some(o) = v.as_object_mut() {
            o.insert(
                "types".into(),
                serde_json::to_value(&types).unwrap_or_default(),
            );
        }
        println!("{}", serde_json::to_string_pretty(&v).unwrap_or_default());
        return Ok(0);
    }
    println!("{} (version {})\n  {}\n", s.name, s.version, s.summary);
    if !s.doc.is_empty() {
        println!("  {}\n", s.doc);
    }
    println!("inputs:");
    if s.inputs.is_empty() && s.any_inputs.is_none() {
        println!("  (none)");
    }
    for p in &s.inputs {
        let extra = match (p.many, p.optional) {
            (true, true) => " (many, optional)",
            (true, false) => " (many)",
            (false, true) => " (optional)",
            _ => "",
        };
        println!("  {:<14} {:<18} {}{extra}", p.name, p.ty, p.doc);
        if !p.columns.is_empty() {
            println!("                 reads columns {}", p.columns.join(", "));
        }
    }
    if let Some(t) = &s.any_inputs {
        println!("  <any name>     {t:<18} any number of named inputs");
    }
    println!("outputs:");
    for p in &s.outputs {
        println!("  {:<14} {:<18} {}", p.name, p.ty, p.doc);
    }
    println!("parameters:");
    for p in &s.params {
        let default = match &p.default {
            Some(d) => format!("default {d}"),
            None => "required".into(),
        };
        let unit = p
            .unit
            .as_deref()
            .map(|u| format!(" [{u}]"))
            .unwrap_or_default();
        let range = match (p.min, p.max) {
            (Some(a), Some(b)) => format!(", {a}..{b}"),
            (Some(a), None) => format!(", ≥ {a}"),
            (None, Some(b)) => format!(", ≤ {b}"),
            _ => String::new(),
        };
        let resolution = match p.resolution {
            Some(dragflow_engine::Finer::Larger) => ", resolution-like: larger is finer",
            Some(dragflow_engine::Finer::Smaller) => ", resolution-like: smaller is finer",
            None => "",
        };
        println!(
            "  {:<14} {}{unit} ({default}{range}{resolution})\n                 {}",
            p.name, p.ty, p.doc
        );
    }
    print_types(&types);
    Ok(0)
}

/// The declarations of the types a kind's ports carry, with the columns of tables.
fn print_types(types: &[&TypeSpec]) {
    if types.is_empty() {
        return;
    }
    println!("types:");
    for t in types {
        let refines = t
            .refines
            .as_deref()
            .map(|b| format!(" (a {b})"))
            .unwrap_or_default();
        println!("  {}{refines}: {}", t.name, t.doc);
        for c in &t.columns {
            let unit = if c.unit.is_empty() {
                String::new()
            } else {
                format!(" [{}]", c.unit)
            };
            let optional = if c.optional { ", optional" } else { "" };
            println!(
                "    {:<20} {}{unit}{optional}  {}",
                c.name,
                c.dtype.name(),
                c.meaning
            );
        }
    }
}
