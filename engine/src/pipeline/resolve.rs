//! Parameter resolution: substitution of `${params.NAME}` and `${AXIS.FIELD}`, then type
//! and range checks against the kind's parameter spec, giving canonical JSON values.
//!
//! A string that is exactly one reference takes the referenced value with its type
//! (`threshold = "${params.threshold}"` stays an integer); references inside a longer
//! string are formatted into it. `$${` writes a literal `${`.

use std::collections::BTreeMap;

use serde_json::Value;

use crate::diag::{Span, did_you_mean};
use crate::pipeline::items::Item;
use crate::pipeline::raw::{Raw, RawValue, float_json};
use crate::spec::{ParamSpec, ParamType};

/// What references can see.
pub struct Env<'a> {
    /// Pipeline-level parameters.
    pub params: &'a BTreeMap<String, Value>,
    /// The node's axis name and the current item, for fanned-out nodes.
    pub item: Option<(&'a str, &'a Item)>,
    /// Every axis, for references through a lookup: in a node over `drop` whose rows
    /// have a `particle` column, `${particle.fraction}` is that particle's field.
    pub axes: Option<&'a BTreeMap<String, crate::pipeline::items::Axis>>,
    /// What `${pipeline.NAME}` can name: `hash` (of the files and the overrides, as run
    /// records have it) and `name`.
    pub pipeline: Option<&'a BTreeMap<String, Value>>,
}

/// A resolution error: where, what, and a hint.
#[derive(Debug, Clone)]
pub struct ResolveError {
    /// The offending value.
    pub span: Span,
    /// What is wrong.
    pub message: String,
    /// How to fix it.
    pub hint: Option<String>,
    /// The manifest cell the offending value came from, when it is one cell read whole
    /// (`mass_g = "${particle.mass_g}"`): the error belongs at that cell.
    pub cell: Option<Cell>,
}

/// One cell of a manifest: the axis, the item (row) and the field (column).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Cell {
    /// The axis whose manifest holds it.
    pub axis: String,
    /// The item's key.
    pub item: String,
    /// The column.
    pub field: String,
    /// The item's line in the manifest (0 if unknown).
    pub line: usize,
}

fn err(span: Span, message: impl Into<String>, hint: Option<String>) -> ResolveError {
    ResolveError {
        span,
        message: message.into(),
        hint,
        cell: None,
    }
}

/// One `${...}` reference's value; `from_item` marks text from a manifest, which may be
/// read as a number or boolean where the parameter wants one.
struct Looked {
    value: Value,
    from_item: bool,
}

/// Field `name` of `item` (of axis `axis`), manifest text.
fn field_of(item: &Item, axis: &str, name: &str, span: Span) -> Result<Looked, ResolveError> {
    item.fields
        .get(name)
        .map(|v| Looked {
            value: Value::String(v.clone()),
            from_item: true,
        })
        .ok_or_else(|| {
            err(
                span,
                format!("axis `{axis}` has no field `{name}`"),
                did_you_mean(name, item.fields.keys().map(String::as_str)).or(Some(format!(
                    "fields are: {}",
                    item.fields.keys().cloned().collect::<Vec<_>>().join(", ")
                ))),
            )
        })
}

fn lookup(reference: &str, span: Span, env: &Env<'_>) -> Result<Looked, ResolveError> {
    let Some((scope, name)) = reference.split_once('.') else {
        return Err(err(
            span,
            format!("reference `${{{reference}}}` needs a scope"),
            Some("write `${params.NAME}` or `${AXIS.FIELD}`".into()),
        ));
    };
    if scope == "params" {
        return env
            .params
            .get(name)
            .map(|v| Looked {
                value: v.clone(),
                from_item: false,
            })
            .ok_or_else(|| {
                err(
                    span,
                    format!("unknown pipeline parameter `{name}`"),
                    did_you_mean(name, env.params.keys().map(String::as_str))
                        .or(Some("declare it under `[params]`".into())),
                )
            });
    }
    if scope == "pipeline" {
        let known = env.pipeline.map(|p| p.keys().cloned().collect::<Vec<_>>());
        return env
            .pipeline
            .and_then(|p| p.get(name))
            .map(|v| Looked {
                value: v.clone(),
                from_item: false,
            })
            .ok_or_else(|| {
                err(
                    span,
                    format!("unknown `${{pipeline.{name}}}`"),
                    Some(match known {
                        Some(k) => format!("`pipeline` has: {}", k.join(", ")),
                        None => "`${pipeline.…}` is known only in node parameters".into(),
                    }),
                )
            });
    }
    match env.item {
        Some((axis, item)) if axis == scope => field_of(item, axis, name, span),
        Some((_, item))
            if item.fields.contains_key(scope)
                && env.axes.is_some_and(|a| a.contains_key(scope)) =>
        {
            let key = &item.fields[scope];
            let other = env
                .axes
                .and_then(|a| a.get(scope))
                .and_then(|a| a.items.iter().find(|i| &i.key == key));
            let Some(other) = other else {
                return Err(err(
                    span,
                    format!("this item names {scope} `{key}`, which axis `{scope}` does not have"),
                    None,
                ));
            };
            field_of(other, scope, name, span)
        }
        Some((axis, _)) => Err(err(
            span,
            format!("unknown reference scope `{scope}`"),
            Some(format!(
                "this node iterates over `{axis}`; use `${{{axis}.FIELD}}` or `${{params.NAME}}`"
            )),
        )),
        None => Err(err(
            span,
            format!("`${{{reference}}}` refers to an item, but this node has no `foreach`"),
            Some(format!("add `foreach = \"{scope}\"` to the node")),
        )),
    }
}

/// Splits a string into literal text and references. Returns `None` for the whole-string
/// single reference case's inner name via `Single`.
enum Piece<'s> {
    Text(String),
    Ref(&'s str),
}

fn pieces(s: &str, span: Span) -> Result<Vec<Piece<'_>>, ResolveError> {
    let mut out = Vec::new();
    let mut text = String::new();
    let mut rest = s;
    while let Some(i) = rest.find('$') {
        text.push_str(&rest[..i]);
        let after = &rest[i..];
        if let Some(r) = after.strip_prefix("$${") {
            text.push_str("${");
            rest = r;
        } else if let Some(r) = after.strip_prefix("${") {
            let Some(end) = r.find('}') else {
                return Err(err(
                    span,
                    "unclosed `${` in string",
                    Some("close it with `}`, or write `$${` for a literal".into()),
                ));
            };
            if !text.is_empty() {
                out.push(Piece::Text(std::mem::take(&mut text)));
            }
            out.push(Piece::Ref(r[..end].trim()));
            rest = &r[end + 1..];
        } else {
            text.push('$');
            rest = &after[1..];
        }
    }
    text.push_str(rest);
    if !text.is_empty() {
        out.push(Piece::Text(text));
    }
    Ok(out)
}

fn display(v: &Value) -> String {
    match v {
        Value::String(s) => s.clone(),
        other => other.to_string(),
    }
}

/// Resolves references in a raw value and checks it against `spec`.
pub fn resolve_param(raw: &Raw, spec: &ParamSpec, env: &Env<'_>) -> Result<Value, ResolveError> {
    let at_cell = |mut e: ResolveError| {
        if e.cell.is_none() {
            e.cell = manifest_cell(raw, env);
        }
        e
    };
    let v = resolve_typed(raw, &spec.ty, env).map_err(at_cell)?;
    check_range(&v, spec, raw.span).map_err(at_cell)?;
    Ok(v)
}

/// The manifest cell a value written as one whole reference (`"${particle.mass_g}"`)
/// reads, if it reads one that exists (through a lookup too: `${particle.fraction}` in a
/// node over drops).
fn manifest_cell(raw: &Raw, env: &Env<'_>) -> Option<Cell> {
    let RawValue::Str(s) = &raw.value else {
        return None;
    };
    let ps = pieces(s, raw.span).ok()?;
    let [Piece::Ref(r)] = ps.as_slice() else {
        return None;
    };
    let (scope, name) = r.split_once('.')?;
    let (axis, item) = env.item?;
    let item = if axis == scope {
        item
    } else {
        let key = item.fields.get(scope)?;
        env.axes?.get(scope)?.items.iter().find(|i| &i.key == key)?
    };
    item.fields.contains_key(name).then(|| Cell {
        axis: scope.to_string(),
        item: item.key.clone(),
        field: name.to_string(),
        line: item.line,
    })
}

fn resolve_typed(raw: &Raw, ty: &ParamType, env: &Env<'_>) -> Result<Value, ResolveError> {
    // Substitute first.
    let (value, from_item) = match &raw.value {
        RawValue::Str(s) => {
            let ps = pieces(s, raw.span)?;
            match ps.as_slice() {
                [Piece::Ref(r)] => {
                    let l = lookup(r, raw.span, env)?;
                    (l.value, l.from_item)
                }
                _ => {
                    let mut out = String::new();
                    for p in &ps {
                        match p {
                            Piece::Text(t) => out.push_str(t),
                            Piece::Ref(r) => {
                                out.push_str(&display(&lookup(r, raw.span, env)?.value))
                            }
                        }
                    }
                    (Value::String(out), false)
                }
            }
        }
        RawValue::List(items) => {
            let ParamType::List(elem) = ty else {
                return Err(type_error(raw.span, ty, "array"));
            };
            let vals = items
                .iter()
                .map(|i| resolve_typed(i, elem, env))
                .collect::<Result<Vec<_>, _>>()?;
            return Ok(Value::Array(vals));
        }
        RawValue::Table(entries) => {
            let ParamType::Map(elem) = ty else {
                return Err(type_error(raw.span, ty, "table"));
            };
            let mut map = serde_json::Map::new();
            for (k, _, v) in entries {
                map.insert(k.clone(), resolve_typed(v, elem, env)?);
            }
            return Ok(Value::Object(map));
        }
        _ => (raw.to_json(), false),
    };
    coerce(value, from_item, ty, raw.span)
}

fn json_type(v: &Value) -> &'static str {
    match v {
        Value::Null => "nothing",
        Value::Bool(_) => "boolean",
        Value::Number(n) if n.is_i64() || n.is_u64() => "integer",
        Value::Number(_) => "float",
        Value::String(_) => "string",
        Value::Array(_) => "array",
        Value::Object(_) => "table",
    }
}

fn type_error(span: Span, ty: &ParamType, found: &str) -> ResolveError {
    let hint = match (ty, found) {
        (ParamType::Int | ParamType::Float, "string") => {
            Some("write the number without quotes".to_string())
        }
        (ParamType::Str | ParamType::Path | ParamType::Choice(_), _) => {
            Some("put the value in quotes".to_string())
        }
        (ParamType::List(_), _) => Some("write a list: `[a, b]`".to_string()),
        (ParamType::Float, "integer") => None,
        _ => None,
    };
    err(span, format!("expected {ty}, found {found}"), hint)
}

/// Checks (and where it is lossless, converts) a substituted value against a type.
fn coerce(v: Value, from_item: bool, ty: &ParamType, span: Span) -> Result<Value, ResolveError> {
    let found = json_type(&v);
    match (ty, &v) {
        (ParamType::Int, Value::Number(n)) if n.is_i64() => Ok(v),
        (ParamType::Int, Value::String(s)) if from_item => {
            s.parse::<i64>().map(Value::from).map_err(|_| {
                err(
                    span,
                    format!("expected integer, manifest gives `{s}`"),
                    None,
                )
            })
        }
        (ParamType::Float, Value::Number(n)) => Ok(n.as_f64().map(float_json).unwrap_or(v)),
        (ParamType::Float, Value::String(s)) if from_item => match s.parse::<f64>() {
            Ok(f) if f.is_finite() => Ok(float_json(f)),
            // `nan` and `inf` parse, but no parameter means them.
            Ok(_) => Err(err(
                span,
                format!("expected a finite number, manifest gives `{s}`"),
                None,
            )),
            Err(_) => Err(err(
                span,
                format!("expected number, manifest gives `{s}`"),
                None,
            )),
        },
        (ParamType::Bool, Value::Bool(_)) => Ok(v),
        (ParamType::Bool, Value::String(s)) if from_item => {
            s.parse::<bool>().map(Value::Bool).map_err(|_| {
                err(
                    span,
                    format!("expected true or false, manifest gives `{s}`"),
                    None,
                )
            })
        }
        (ParamType::Str | ParamType::Path, Value::String(_)) => Ok(v),
        (ParamType::Str | ParamType::Path, Value::Number(_) | Value::Bool(_)) if from_item => Ok(v),
        (ParamType::Choice(choices), Value::String(s)) => {
            if choices.iter().any(|c| c == s) {
                Ok(v)
            } else {
                Err(err(
                    span,
                    format!("`{s}` is not one of {}", choices.join(", ")),
                    did_you_mean(s, choices.iter().map(String::as_str)),
                ))
            }
        }
        // A single string where a list of strings is expected: `glob = "*.png"`.
        (ParamType::List(elem), Value::String(_))
            if matches!(**elem, ParamType::Str | ParamType::Path) =>
        {
            Ok(Value::Array(vec![v]))
        }
        (ParamType::List(elem), Value::Array(items)) => Ok(Value::Array(
            items
                .iter()
                .map(|i| coerce(i.clone(), from_item, elem, span))
                .collect::<Result<_, _>>()?,
        )),
        (ParamType::Map(elem), Value::Object(map)) => {
            let mut out = serde_json::Map::new();
            for (k, val) in map {
                out.insert(k.clone(), coerce(val.clone(), from_item, elem, span)?);
            }
            Ok(Value::Object(out))
        }
        _ => Err(type_error(span, ty, found)),
    }
}

fn check_range(v: &Value, spec: &ParamSpec, span: Span) -> Result<(), ResolveError> {
    let (measure, what) = match v {
        Value::Number(n) => (n.as_f64(), "value"),
        Value::Array(a) => (Some(a.len() as f64), "length"),
        _ => (None, ""),
    };
    let Some(x) = measure else { return Ok(()) };
    let unit = spec
        .unit
        .as_deref()
        .map(|u| format!(" {u}"))
        .unwrap_or_default();
    let show = |b: f64| {
        if b.fract() == 0.0 {
            format!("{}", b as i64)
        } else {
            b.to_string()
        }
    };
    if let Some(min) = spec.min
        && x < min
    {
        return Err(err(
            span,
            format!(
                "{what} of `{}` is {}, below the minimum {}{unit}",
                spec.name,
                show(x),
                show(min)
            ),
            Some(range_hint(spec)),
        ));
    }
    if let Some(max) = spec.max
        && x > max
    {
        return Err(err(
            span,
            format!(
                "{what} of `{}` is {}, above the maximum {}{unit}",
                spec.name,
                show(x),
                show(max)
            ),
            Some(range_hint(spec)),
        ));
    }
    Ok(())
}

fn range_hint(spec: &ParamSpec) -> String {
    match (spec.min, spec.max) {
        (Some(a), Some(b)) => format!("`{}` must be between {a} and {b}", spec.name),
        (Some(a), None) => format!("`{}` must be at least {a}", spec.name),
        (None, Some(b)) => format!("`{}` must be at most {b}", spec.name),
        _ => String::new(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn raw(v: RawValue) -> Raw {
        Raw {
            value: v,
            span: Span::default(),
        }
    }

    #[test]
    fn whole_reference_keeps_type_and_partial_interpolates() {
        let params: BTreeMap<String, Value> = [("t".to_string(), json!(40))].into();
        let item = Item {
            line: 0,
            key: "p1".into(),
            fields: [
                ("key".into(), "p1".into()),
                ("mass_g".into(), "0.25".into()),
            ]
            .into(),
        };
        let env = Env {
            params: &params,
            item: Some(("particle", &item)),
            axes: None,
            pipeline: None,
        };
        let int = ParamSpec::required("x", ParamType::Int, "");
        assert_eq!(
            resolve_param(&raw(RawValue::Str("${params.t}".into())), &int, &env).unwrap(),
            json!(40)
        );
        let s = ParamSpec::required("x", ParamType::Str, "");
        assert_eq!(
            resolve_param(
                &raw(RawValue::Str(
                    "thr_${params.t}_${particle.key}, $${x}".into()
                )),
                &s,
                &env
            )
            .unwrap(),
            json!("thr_40_p1, ${x}")
        );
        let f = ParamSpec::required("m", ParamType::Float, "");
        assert_eq!(
            resolve_param(&raw(RawValue::Str("${particle.mass_g}".into())), &f, &env).unwrap(),
            json!(0.25)
        );
        // Integer literals for float parameters give the same canonical value as floats.
        assert_eq!(
            resolve_param(&raw(RawValue::Int(3)), &f, &env).unwrap(),
            json!(3.0)
        );
        assert!(resolve_param(&raw(RawValue::Str("${params.nope}".into())), &int, &env).is_err());
        assert!(resolve_param(&raw(RawValue::Str("40".into())), &int, &env).is_err());
    }

    #[test]
    fn ranges_and_choices() {
        let env = Env {
            params: &BTreeMap::new(),
            item: None,
            axes: None,
            pipeline: None,
        };
        let spec = ParamSpec::required("thr", ParamType::Int, "").range(Some(0.0), Some(255.0));
        assert!(
            resolve_param(&raw(RawValue::Int(300)), &spec, &env)
                .unwrap_err()
                .message
                .contains("above the maximum 255")
        );
        let c = ParamSpec::required("m", ParamType::Choice(vec!["fit".into(), "ptv".into()]), "");
        let e = resolve_param(&raw(RawValue::Str("fitt".into())), &c, &env).unwrap_err();
        assert_eq!(e.hint.as_deref(), Some("did you mean `fit`?"));
    }
}
