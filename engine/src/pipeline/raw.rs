//! Spanned TOML values: what a pipeline file says, with where it says it.

use std::borrow::Cow;

use serde_json::Value;
use toml::Spanned;
use toml::de::{DeTable, DeValue};

use crate::diag::Span;

/// A TOML value with its position in the file.
#[derive(Clone, Debug, PartialEq)]
pub struct Raw {
    /// The value.
    pub value: RawValue,
    /// Where it is.
    pub span: Span,
}

/// The TOML value types.
#[derive(Clone, Debug, PartialEq)]
pub enum RawValue {
    /// Integer.
    Int(i64),
    /// Float.
    Float(f64),
    /// Boolean.
    Bool(bool),
    /// String.
    Str(String),
    /// Date/time (kept as text; no kind takes one).
    Datetime(String),
    /// Array.
    List(Vec<Raw>),
    /// Table, in file order: (key, key span, value).
    Table(Vec<(String, Span, Raw)>),
}

impl Raw {
    /// A short name of the value's type, for messages.
    pub fn type_name(&self) -> &'static str {
        match &self.value {
            RawValue::Int(_) => "integer",
            RawValue::Float(_) => "float",
            RawValue::Bool(_) => "boolean",
            RawValue::Str(_) => "string",
            RawValue::Datetime(_) => "datetime",
            RawValue::List(_) => "array",
            RawValue::Table(_) => "table",
        }
    }

    /// The string, if this is one.
    pub fn as_str(&self) -> Option<&str> {
        match &self.value {
            RawValue::Str(s) => Some(s),
            _ => None,
        }
    }

    /// The entries, if this is a table.
    pub fn as_table(&self) -> Option<&[(String, Span, Raw)]> {
        match &self.value {
            RawValue::Table(t) => Some(t),
            _ => None,
        }
    }

    /// Plain JSON (no substitution), e.g. for pipeline-level parameters.
    pub fn to_json(&self) -> Value {
        match &self.value {
            RawValue::Int(i) => Value::from(*i),
            RawValue::Float(f) => float_json(*f),
            RawValue::Bool(b) => Value::Bool(*b),
            RawValue::Str(s) | RawValue::Datetime(s) => Value::String(s.clone()),
            RawValue::List(l) => Value::Array(l.iter().map(Raw::to_json).collect()),
            RawValue::Table(t) => {
                Value::Object(t.iter().map(|(k, _, v)| (k.clone(), v.to_json())).collect())
            }
        }
    }
}

/// JSON for a float; non-finite values (TOML allows `inf`, `nan`) become strings, since
/// JSON has no such numbers and canonical keys need a stable encoding.
pub fn float_json(f: f64) -> Value {
    serde_json::Number::from_f64(f)
        .map(Value::Number)
        .unwrap_or_else(|| Value::String(f.to_string()))
}

/// Converts the parser's tree. Fails only on integers or floats that do not fit.
pub fn from_de(v: &Spanned<DeValue<'_>>) -> Result<Raw, (Span, String)> {
    let span: Span = v.span().into();
    let value = match v.get_ref() {
        DeValue::String(s) => RawValue::Str(s.to_string()),
        DeValue::Integer(i) => {
            let digits: String = i.as_str().chars().filter(|c| *c != '_').collect();
            let (neg, digits) = match digits.strip_prefix('-') {
                Some(d) => (true, d.to_string()),
                None => (false, digits.trim_start_matches('+').to_string()),
            };
            let digits = digits
                .trim_start_matches("0x")
                .trim_start_matches("0o")
                .trim_start_matches("0b");
            let n = i64::from_str_radix(digits, i.radix())
                .map_err(|e| (span, format!("integer out of range: {e}")))?;
            RawValue::Int(if neg { -n } else { n })
        }
        DeValue::Float(f) => {
            let text: String = f.as_str().chars().filter(|c| *c != '_').collect();
            let parsed = match text.trim_start_matches('+') {
                "inf" => Ok(f64::INFINITY),
                "-inf" => Ok(f64::NEG_INFINITY),
                "nan" | "-nan" => Ok(f64::NAN),
                t => t.parse::<f64>(),
            };
            RawValue::Float(parsed.map_err(|e| (span, format!("bad float: {e}")))?)
        }
        DeValue::Boolean(b) => RawValue::Bool(*b),
        DeValue::Datetime(d) => RawValue::Datetime(d.to_string()),
        DeValue::Array(a) => RawValue::List(a.iter().map(from_de).collect::<Result<_, _>>()?),
        DeValue::Table(t) => RawValue::Table(table_from_de(t)?),
    };
    Ok(Raw { value, span })
}

/// A table's entries in file order: (key, key span, value).
pub type Entries = Vec<(String, Span, Raw)>;

/// Converts a parsed table, keeping key spans.
pub fn table_from_de(t: &DeTable<'_>) -> Result<Entries, (Span, String)> {
    t.iter()
        .map(|(k, v)| {
            let key: &Cow<'_, str> = k.get_ref();
            Ok((key.to_string(), Span::from(k.span()), from_de(v)?))
        })
        .collect()
}
