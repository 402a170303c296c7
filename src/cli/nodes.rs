//! `dragflow nodes`: the node-kind registry.

use super::{CliError, CmdResult};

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
    if json {
        println!("{}", serde_json::to_string_pretty(s).unwrap_or_default());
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
    Ok(0)
}
