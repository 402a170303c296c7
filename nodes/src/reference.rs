//! The reference of every node kind and artifact type as Markdown, generated from the
//! declarations in the registry (ports, parameters, types, columns), so that the
//! documentation cannot drift from the code: `docs/reference.md` is this text, printed by
//! `dragflow nodes --markdown`, and a test fails when the two differ.

use std::fmt::Write as _;

use dragflow_engine::spec::{KindSpec, PortSpec};
use dragflow_engine::types::{TypeSpec, TypeTable};
use dragflow_engine::{Finer, Registry};

/// The reference, as Markdown.
pub fn markdown(registry: &Registry) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "# Node kinds and artifact types\n");
    let _ = writeln!(
        s,
        "Generated from the kinds' declarations by `dragflow nodes --markdown`; a test keeps \
         this page equal to its output, so edit the declarations, not the page. \
         `dragflow nodes KIND` prints the same for one kind.\n"
    );
    let _ = writeln!(s, "## Kinds\n");
    for k in registry.kinds() {
        let spec = k.spec();
        let _ = writeln!(
            s,
            "- [`{}`](#{}): {}",
            spec.name,
            anchor(&spec.name),
            cell(&spec.summary)
        );
    }
    s.push('\n');
    for k in registry.kinds() {
        kind(&mut s, k.spec(), registry.types());
    }
    let _ = writeln!(s, "## Artifact types\n");
    let _ = writeln!(
        s,
        "A type feeds ports of its own type and of every type it refines; a table type's \
         columns are checked against the columns a port reads when the pipeline is loaded.\n"
    );
    for t in registry.types().iter() {
        ty(&mut s, t);
    }
    s
}

/// The section of one kind.
fn kind(s: &mut String, spec: &KindSpec, types: &TypeTable) {
    let _ = writeln!(s, "### {}\n", spec.name);
    let _ = writeln!(s, "Version {}. {}\n", spec.version, spec.summary);
    if !spec.doc.is_empty() {
        let _ = writeln!(s, "{}\n", spec.doc);
    }
    ports(s, "Inputs", &spec.inputs, spec.any_inputs.as_deref(), types);
    ports(s, "Outputs", &spec.outputs, None, types);
    if spec.params.is_empty() {
        let _ = writeln!(s, "Parameters: none.\n");
        return;
    }
    let _ = writeln!(s, "| parameter | type | default | unit | range | meaning |");
    let _ = writeln!(s, "|---|---|---|---|---|---|");
    for p in &spec.params {
        let default = match &p.default {
            Some(d) => format!("`{d}`"),
            None => "required".into(),
        };
        let range = match (p.min, p.max) {
            (Some(a), Some(b)) => format!("{a} – {b}"),
            (Some(a), None) => format!("≥ {a}"),
            (None, Some(b)) => format!("≤ {b}"),
            _ => String::new(),
        };
        let resolution = match p.resolution {
            Some(Finer::Larger) => " (resolution: larger is finer)",
            Some(Finer::Smaller) => " (resolution: smaller is finer)",
            None => "",
        };
        let _ = writeln!(
            s,
            "| `{}` | {} | {} | {} | {} | {}{resolution} |",
            p.name,
            cell(&p.ty.to_string()),
            cell(&default),
            cell(p.unit.as_deref().unwrap_or("")),
            range,
            cell(&p.doc)
        );
    }
    s.push('\n');
}

/// A table of ports, each type linked to its section where it has one (`Any` has none).
fn ports(s: &mut String, title: &str, ports: &[PortSpec], any: Option<&str>, types: &TypeTable) {
    if ports.is_empty() && any.is_none() {
        let _ = writeln!(s, "{title}: none.\n");
        return;
    }
    let _ = writeln!(s, "| {} | type | meaning |", title.to_lowercase());
    let _ = writeln!(s, "|---|---|---|");
    for p in ports {
        let mut notes = Vec::new();
        if p.many {
            notes.push("many".to_string());
        }
        if p.optional {
            notes.push("optional".to_string());
        }
        if !p.columns.is_empty() {
            notes.push(format!("reads columns {}", p.columns.join(", ")));
        }
        let notes = if notes.is_empty() {
            String::new()
        } else {
            format!(" ({})", notes.join("; "))
        };
        let ty = if types.get(&p.ty).is_some() {
            format!("[`{}`](#{})", p.ty, anchor(&p.ty))
        } else {
            format!("`{}`", p.ty)
        };
        let _ = writeln!(
            s,
            "| `{}` | {ty} | {}{} |",
            p.name,
            cell(&p.doc),
            cell(&notes)
        );
    }
    if let Some(t) = any {
        let _ = writeln!(s, "| any name | `{t}` | any number of named inputs |");
    }
    s.push('\n');
}

/// The section of one artifact type.
fn ty(s: &mut String, t: &TypeSpec) {
    let _ = writeln!(s, "### {}\n", t.name);
    let refines = match &t.refines {
        Some(b) if t.fed_by_base => {
            format!(" Refines [`{b}`](#{}), which feeds it too.", anchor(b))
        }
        Some(b) => format!(" Refines [`{b}`](#{}).", anchor(b)),
        None => String::new(),
    };
    let _ = writeln!(s, "{}.{refines}\n", capitalised(&t.doc));
    if t.columns.is_empty() {
        return;
    }
    let _ = writeln!(s, "| column | dtype | unit | meaning |");
    let _ = writeln!(s, "|---|---|---|---|");
    for c in &t.columns {
        let optional = if c.optional { " (optional)" } else { "" };
        let _ = writeln!(
            s,
            "| `{}` | {} | {} | {}{optional} |",
            c.name,
            c.dtype.name(),
            cell(&c.unit),
            cell(&c.meaning)
        );
    }
    s.push('\n');
}

/// Text for a table cell: `|` escaped, line breaks as spaces.
fn cell(text: &str) -> String {
    text.replace('|', "\\|").replace('\n', " ")
}

/// The anchor GitHub and most renderers give a heading: lower case, spaces as `-`,
/// punctuation other than `-` and `_` dropped.
fn anchor(heading: &str) -> String {
    heading
        .to_lowercase()
        .chars()
        .filter_map(|c| match c {
            ' ' => Some('-'),
            c if c.is_alphanumeric() || c == '-' || c == '_' => Some(c),
            _ => None,
        })
        .collect()
}

/// `text` with its first letter in upper case.
fn capitalised(text: &str) -> String {
    let mut chars = text.chars();
    match chars.next() {
        Some(c) => c.to_uppercase().chain(chars).collect(),
        None => String::new(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_reference_in_docs_is_the_registrys() {
        let text = markdown(&crate::registry());
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../docs/reference.md");
        if std::env::var_os("DRAGFLOW_BLESS").is_some() {
            std::fs::write(&path, &text).unwrap();
        }
        let on_disk = std::fs::read_to_string(&path).unwrap_or_default();
        assert!(
            on_disk == text,
            "docs/reference.md differs from the declarations: regenerate it with \
             `DRAGFLOW_BLESS=1 cargo test -p dragflow-nodes --lib reference::`"
        );
    }

    #[test]
    fn every_kind_type_and_column_is_in_the_reference() {
        let r = crate::registry();
        let text = markdown(&r);
        for k in r.kinds() {
            let spec = k.spec();
            assert!(
                text.contains(&format!("### {}\n", spec.name)),
                "{}",
                spec.name
            );
            for p in &spec.params {
                assert!(
                    text.contains(&format!("| `{}` |", p.name)),
                    "{}.{}",
                    spec.name,
                    p.name
                );
            }
        }
        for t in r.types().iter() {
            assert!(text.contains(&format!("### {}\n", t.name)), "{}", t.name);
            for c in &t.columns {
                assert!(
                    text.contains(&format!("| `{}` | {} |", c.name, c.dtype.name())),
                    "{}.{}",
                    t.name,
                    c.name
                );
            }
        }
    }

    #[test]
    fn cells_and_anchors() {
        assert_eq!(cell("a | b\nc"), "a \\| b c");
        assert_eq!(anchor("match.orientation"), "matchorientation");
        assert_eq!(anchor("StereoCalibration"), "stereocalibration");
        assert_eq!(anchor("a b_c-d"), "a-b_c-d");
        assert_eq!(capitalised("a table"), "A table");
    }
}
