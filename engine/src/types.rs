//! Artifact types as the node kinds declare them: a name, the type it refines, what it
//! holds, and for tables a schema (columns with dtype, unit and meaning). The engine knows
//! no type by name (the kinds' crate declares them all, [`crate::Registry::declare_type`]);
//! it uses the declarations for two checks when a pipeline is loaded: whether an output
//! may feed an input port ([`TypeTable::compatible`]), and whether a table carries the
//! columns the consuming port needs ([`TypeTable::missing_columns`]).

use std::collections::BTreeMap;

use serde::Serialize;

use crate::spec::ANY;

/// A column's value type, as Polars stores it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum DType {
    /// 64-bit integer.
    Int,
    /// 64-bit float.
    Float,
    /// Boolean.
    Bool,
    /// UTF-8 text.
    Text,
}

impl DType {
    /// The name people read (`int`, `float`, `bool`, `text`).
    pub fn name(self) -> &'static str {
        match self {
            DType::Int => "int",
            DType::Float => "float",
            DType::Bool => "bool",
            DType::Text => "text",
        }
    }
}

/// One column of a table type.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct ColumnSpec {
    /// Column name.
    pub name: String,
    /// Value type.
    pub dtype: DType,
    /// Unit (`m`, `m/s`, `px`, `1` for a dimensionless number, `` for text or a flag).
    pub unit: String,
    /// What it holds.
    pub meaning: String,
    /// Present only in some tables of the type (which, the meaning says).
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub optional: bool,
}

/// One artifact type.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct TypeSpec {
    /// Type name (`Track`).
    pub name: String,
    /// The type it refines (`Table`): it feeds every port of that type.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub refines: Option<String>,
    /// Whether an artifact of the refined type feeds ports of this one too, the
    /// receiving kind checking the content when it runs (a `FileSet` of images feeds an
    /// `ImageSet` port; a plain `Table` does not feed a `Track` port).
    pub fed_by_base: bool,
    /// What it holds.
    pub doc: String,
    /// For a table: its columns (empty: not a table, or columns not fixed).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub columns: Vec<ColumnSpec>,
}

impl TypeSpec {
    /// A type `name` holding what `doc` says.
    pub fn new(name: &str, doc: &str) -> TypeSpec {
        TypeSpec {
            name: name.into(),
            refines: None,
            fed_by_base: false,
            doc: doc.into(),
            columns: Vec::new(),
        }
    }

    /// The same type, refining `base`.
    pub fn refines(mut self, base: &str) -> TypeSpec {
        self.refines = Some(base.into());
        self
    }

    /// The same type, fed by artifacts of the type it refines as well.
    pub fn fed_by_base(mut self) -> TypeSpec {
        self.fed_by_base = true;
        self
    }

    /// The same type with a column (`unit` "1": dimensionless; "": none).
    pub fn column(mut self, name: &str, dtype: DType, unit: &str, meaning: &str) -> TypeSpec {
        self.columns.push(ColumnSpec {
            name: name.into(),
            dtype,
            unit: unit.into(),
            meaning: meaning.into(),
            optional: false,
        });
        self
    }

    /// The same type with a column only some of its tables have.
    pub fn optional_column(
        mut self,
        name: &str,
        dtype: DType,
        unit: &str,
        meaning: &str,
    ) -> TypeSpec {
        self = self.column(name, dtype, unit, meaning);
        if let Some(c) = self.columns.last_mut() {
            c.optional = true;
        }
        self
    }
}

/// The declared types, by name.
#[derive(Clone, Debug, Default)]
pub struct TypeTable {
    types: BTreeMap<String, TypeSpec>,
}

impl TypeTable {
    /// Declares a type (replacing one of the same name).
    pub fn declare(&mut self, spec: TypeSpec) {
        self.types.insert(spec.name.clone(), spec);
    }

    /// The type called `name`.
    pub fn get(&self, name: &str) -> Option<&TypeSpec> {
        self.types.get(name)
    }

    /// Every declared type, sorted by name.
    pub fn iter(&self) -> impl Iterator<Item = &TypeSpec> {
        self.types.values()
    }

    /// The chain of types `name` refines, nearest first (stops at an undeclared type
    /// or a cycle).
    fn ancestors(&self, name: &str) -> Vec<&str> {
        let mut out: Vec<&str> = Vec::new();
        let mut at = self.types.get(name);
        while let Some(t) = at {
            let Some(base) = t.refines.as_deref() else {
                break;
            };
            if base == name || out.contains(&base) {
                break;
            }
            out.push(base);
            at = self.types.get(base);
        }
        out
    }

    /// The columns of a table of type `name`: its own, then those of the types it
    /// refines (a refinement inherits its base's columns and may add to them); empty
    /// where none declares any.
    pub fn columns(&self, name: &str) -> Vec<&ColumnSpec> {
        let mut out: Vec<&ColumnSpec> = Vec::new();
        let chain = std::iter::once(name).chain(self.ancestors(name));
        for t in chain.filter_map(|n| self.types.get(n)) {
            for c in &t.columns {
                if !out.iter().any(|o| o.name == c.name) {
                    out.push(c);
                }
            }
        }
        out
    }

    /// Whether `sub` reaches `base` through types that are each fed by their base.
    fn fed_from(&self, sub: &str, base: &str) -> bool {
        let mut at = sub;
        for _ in 0..self.types.len() {
            let Some(t) = self.types.get(at) else {
                return false;
            };
            if !t.fed_by_base {
                return false;
            }
            match t.refines.as_deref() {
                Some(b) if b == base => return true,
                Some(b) => at = b,
                None => return false,
            }
        }
        false
    }

    /// Whether an output of type `produced` may feed an input port of type `accepted`:
    /// the same type, `Any` on either side, a refinement of the accepted type, or the
    /// base of a type that its base feeds.
    pub fn compatible(&self, produced: &str, accepted: &str) -> bool {
        produced == accepted
            || produced == ANY
            || accepted == ANY
            || self.ancestors(produced).contains(&accepted)
            || self.fed_from(accepted, produced)
    }

    /// The columns of `needed` that a table of type `produced` does not have, or `None`
    /// where the type has no declared columns (a plain `Table`, an `exec` output): those
    /// the consuming kind checks when it runs.
    pub fn missing_columns<'a>(
        &self,
        produced: &str,
        needed: &'a [String],
    ) -> Option<Vec<&'a str>> {
        let columns = self.columns(produced);
        if columns.is_empty() {
            return None;
        }
        Some(
            needed
                .iter()
                .filter(|n| !columns.iter().any(|c| c.name == **n && !c.optional))
                .map(String::as_str)
                .collect(),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn table() -> TypeTable {
        let mut t = TypeTable::default();
        t.declare(TypeSpec::new("FileSet", "files"));
        t.declare(
            TypeSpec::new("Pictures", "images")
                .refines("FileSet")
                .fed_by_base(),
        );
        t.declare(TypeSpec::new("Table", "a table"));
        t.declare(
            TypeSpec::new("Path", "a path")
                .refines("Table")
                .column("t_s", DType::Float, "s", "time")
                .optional_column("z_m", DType::Float, "m", "depth, where measured"),
        );
        t.declare(TypeSpec::new("SmoothPath", "a smoothed path").refines("Path"));
        t
    }

    #[test]
    fn refinements_feed_their_base_and_a_base_feeds_only_where_declared() {
        let t = table();
        assert!(t.compatible("FileSet", "Pictures"));
        assert!(t.compatible("Pictures", "FileSet"));
        assert!(t.compatible("Path", "Table"));
        assert!(t.compatible("SmoothPath", "Table"), "through Path");
        assert!(!t.compatible("Table", "Path"));
        assert!(!t.compatible("Table", "SmoothPath"));
        assert!(!t.compatible("Pictures", "Table"));
        assert!(!t.compatible("FileSet", "Table"));
        assert!(t.compatible("Undeclared", "Undeclared"));
        assert!(t.compatible("Mesh", ANY) && t.compatible(ANY, "Path"));
        assert!(!t.compatible("Undeclared", "Table"));
    }

    #[test]
    fn missing_columns_are_named_and_an_optional_one_counts_as_missing() {
        let t = table();
        let need = |c: &[&str]| c.iter().map(|s| s.to_string()).collect::<Vec<_>>();
        assert_eq!(t.missing_columns("Path", &need(&["t_s"])), Some(vec![]));
        assert_eq!(
            t.missing_columns("Path", &need(&["t_s", "vy_mps", "z_m"])),
            Some(vec!["vy_mps", "z_m"])
        );
        assert_eq!(t.missing_columns("Table", &need(&["anything"])), None);
        // A refinement inherits its base's columns.
        assert_eq!(
            t.missing_columns("SmoothPath", &need(&["t_s"])),
            Some(vec![])
        );
        assert_eq!(
            t.missing_columns("SmoothPath", &need(&["t_s", "omega"])),
            Some(vec!["omega"])
        );
        let names = |ty: &str| {
            t.columns(ty)
                .iter()
                .map(|c| c.name.clone())
                .collect::<Vec<_>>()
        };
        assert_eq!(names("SmoothPath"), ["t_s", "z_m"]);
        assert_eq!(t.missing_columns("Undeclared", &need(&["x"])), None);
    }

    #[test]
    fn a_cycle_of_refinements_ends() {
        let mut t = TypeTable::default();
        t.declare(TypeSpec::new("A", "").refines("B").fed_by_base());
        t.declare(TypeSpec::new("B", "").refines("A").fed_by_base());
        assert!(t.compatible("A", "B") && t.compatible("B", "A"));
        assert!(!t.compatible("A", "C") && !t.compatible("C", "A"));
    }
}
