//! Parameters declared once, read once: a kind declares its parameters as `ParamSpec`s
//! (names, types, defaults, ranges: what the engine checks, keys and documents) and
//! reads them into a serde struct. Nothing in the compiler ties the two, so every kind's
//! `check` decodes the resolved parameters into its struct at load time
//! ([`decode_issues`]): a value the struct cannot take (an unknown shape name, a list
//! where a table was meant) is then an error with the parameter's line before anything
//! runs, instead of a failure of each instance, and the tests below hold every kind's
//! struct to its declaration: each declared parameter is read by the struct (a value
//! it cannot take is refused) and the declared defaults decode.

use serde::de::DeserializeOwned;

use dragflow_engine::context::params_as;
use dragflow_engine::{KindSpec, ParamIssue, Params};

/// The issue of decoding `params` into `P`, the parameter struct of the kind `spec`
/// (none where it decodes). The parameter at fault is the one whose default makes the
/// others decode; where that finds none, the issue points at the node.
pub(crate) fn decode_issues<P: DeserializeOwned>(
    spec: &KindSpec,
    params: &Params,
) -> Vec<ParamIssue> {
    let Err(e) = params_as::<P>(params) else {
        return Vec::new();
    };
    let culprit = spec
        .params
        .iter()
        .filter(|p| params.contains_key(&p.name))
        .find(|p| {
            p.default.as_ref().is_some_and(|d| {
                let mut fixed = params.clone();
                fixed.insert(p.name.clone(), d.clone());
                params_as::<P>(&fixed).is_ok()
            })
        });
    let (param, hint) = match culprit {
        Some(p) => (p.name.clone(), Some(format!("`{}`: {}", p.name, p.doc))),
        None => (String::new(), None),
    };
    // The engine's message reads "parameters: ..." already.
    vec![ParamIssue {
        param,
        message: format!("`{}` cannot take these {e}", spec.name),
        hint,
    }]
}

#[cfg(test)]
mod tests {
    use serde_json::{Value, json};

    use dragflow_engine::ParamType;

    /// A value for each required parameter (they have no default to decode).
    fn required_value(kind: &str, name: &str, ty: &ParamType) -> Value {
        match (kind, name) {
            ("exec", "argv") => json!(["true"]),
            ("synth.shape", "shape") => json!("cube"),
            ("choose", "type") => json!("Mesh"),
            _ => match ty {
                ParamType::Int => json!(7),
                ParamType::Float => json!(20.0),
                other => panic!("{kind}.{name}: no sample value for a required {other:?}"),
            },
        }
    }

    /// A value no parameter struct takes: an object with a key nothing declares.
    fn foreign() -> Value {
        json!({ "no such field": [[1]] })
    }

    #[test]
    fn every_kind_reads_every_declared_parameter_and_its_defaults() {
        let r = crate::registry();
        let mut checked = 0;
        let mut wrong = Vec::new();
        for kind in r.kinds() {
            let spec = kind.spec();
            let wired: Vec<String> = spec.inputs.iter().map(|p| p.name.clone()).collect();
            let base: dragflow_engine::Params = spec
                .params
                .iter()
                .map(|p| {
                    let v = p
                        .default
                        .clone()
                        .unwrap_or_else(|| required_value(&spec.name, &p.name, &p.ty));
                    (p.name.clone(), v)
                })
                .collect();
            let decode = |issues: Vec<dragflow_engine::ParamIssue>| {
                issues
                    .into_iter()
                    .filter(|i| i.message.contains("cannot take these parameters"))
                    .collect::<Vec<_>>()
            };
            let at_defaults = decode(kind.check(&base, &wired));
            if let Some(issue) = at_defaults.first() {
                wrong.push(format!(
                    "{}: the declared defaults do not decode: {}",
                    spec.name, issue.message
                ));
            }
            for p in &spec.params {
                let mut probed = base.clone();
                probed.insert(p.name.clone(), foreign());
                let issues = decode(kind.check(&probed, &wired));
                match issues.first() {
                    None => wrong.push(format!(
                        "{}: `{}` is declared but its struct does not read it (or takes any value)",
                        spec.name, p.name
                    )),
                    Some(i) if p.default.is_some() && i.param != p.name => wrong.push(format!(
                        "{}: a bad `{}` is blamed on `{}`",
                        spec.name, p.name, i.param
                    )),
                    Some(_) => {}
                }
                checked += 1;
            }
        }
        assert!(wrong.is_empty(), "{}", wrong.join("\n"));
        assert!(checked > 150, "only {checked} parameters checked");
    }
}
