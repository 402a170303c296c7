//! Cache keys: blake3 over the kind, its version, the canonical parameters, the
//! content hashes of the inputs and, for kinds that pass environment variables to a
//! program (`exec`), those variables' values. Upstream keys are deliberately not part of it: an
//! upstream node that reruns and yields the same bytes leaves its dependents cached.

use std::collections::BTreeMap;

use dragflow_cache::{Hash, hash_bytes};
use serde::{Deserialize, Serialize};

use crate::artifact::InputItem;
use crate::spec::{KindSpec, Params};

/// One input artifact as the key sees it.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct InputHash {
    /// Item key of the producer (for fan-in, where it names a subdirectory).
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub item: Option<String>,
    /// Tree hash of the artifact.
    pub hash: Hash,
}

/// Everything that goes into a key, kept in run records so `why` can compare fields.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct KeyFields {
    /// Kind name.
    pub kind: String,
    /// Kind version.
    pub version: u32,
    /// Resolved parameters (canonical JSON, sorted).
    pub params: Params,
    /// Input port -> artifact hashes. For source kinds: output port -> scanned hash.
    pub inputs: BTreeMap<String, Vec<InputHash>>,
    /// Environment variables the node's program sees ([`crate::NodeKind::environment`]),
    /// each with the blake3 hash of its value, so that run records and messages never
    /// hold the value itself (it may be a token); empty for most kinds, and then not
    /// encoded, so their keys are what they were before the field existed.
    #[serde(skip_serializing_if = "BTreeMap::is_empty", default)]
    pub env: BTreeMap<String, String>,
}

impl KeyFields {
    /// Fields of a node with the given inputs.
    pub fn new(
        spec: &KindSpec,
        params: &Params,
        inputs: &BTreeMap<String, Vec<InputItem>>,
    ) -> KeyFields {
        KeyFields {
            kind: spec.name.clone(),
            version: spec.version,
            params: params.clone(),
            inputs: inputs
                .iter()
                .map(|(port, items)| {
                    (
                        port.clone(),
                        items
                            .iter()
                            .map(|i| InputHash {
                                item: i.item.clone(),
                                hash: i.artifact.hash,
                            })
                            .collect(),
                    )
                })
                .collect(),
            env: BTreeMap::new(),
        }
    }

    /// The same fields with the environment the node's program will see (values are
    /// stored hashed).
    pub fn with_environment(mut self, env: BTreeMap<String, String>) -> KeyFields {
        self.env = env
            .into_iter()
            .map(|(k, v)| (k, hash_bytes(v.as_bytes()).to_string()))
            .collect();
        self
    }

    /// The key: blake3 over a domain tag and [`KeyFields::canonical`].
    pub fn key(&self) -> Hash {
        let mut domain = b"dragflow-key-v1\0".to_vec();
        domain.extend_from_slice(self.canonical().as_bytes());
        hash_bytes(&domain)
    }

    /// The canonical encoding the key hashes: the fields as compact JSON, in declaration
    /// order, maps sorted (BTreeMap), floats in shortest round-trip form, `env` and an
    /// input's `item` left out where empty. These are exactly the bytes serde_json writes
    /// for the struct (a test holds them equal), so keys made before this function
    /// existed still match; it is written out because serialising through serde can
    /// fail in principle, and a failure must not become one empty key shared by all.
    pub fn canonical(&self) -> String {
        use std::fmt::Write;
        let string = |s: &str| serde_json::Value::from(s).to_string();
        let mut out = String::with_capacity(256);
        // `write!` into a String cannot fail.
        let _ = write!(
            out,
            "{{\"kind\":{},\"version\":{},\"params\":{{",
            string(&self.kind),
            self.version
        );
        for (i, (name, value)) in self.params.iter().enumerate() {
            let sep = if i == 0 { "" } else { "," };
            let _ = write!(out, "{sep}{}:{value}", string(name));
        }
        out.push_str("},\"inputs\":{");
        for (i, (port, hashes)) in self.inputs.iter().enumerate() {
            let sep = if i == 0 { "" } else { "," };
            let _ = write!(out, "{sep}{}:[", string(port));
            for (j, h) in hashes.iter().enumerate() {
                out.push_str(if j == 0 { "{" } else { ",{" });
                if let Some(item) = &h.item {
                    let _ = write!(out, "\"item\":{},", string(item));
                }
                let _ = write!(out, "\"hash\":\"{}\"}}", h.hash.to_hex());
            }
            out.push(']');
        }
        out.push('}');
        if !self.env.is_empty() {
            out.push_str(",\"env\":{");
            for (i, (var, hashed)) in self.env.iter().enumerate() {
                let sep = if i == 0 { "" } else { "," };
                let _ = write!(out, "{sep}{}:{}", string(var), string(hashed));
            }
            out.push('}');
        }
        out.push('}');
        out
    }

    /// Human-readable differences from an earlier version of the same node, one per line
    /// ("parameter threshold changed 40 → 45").
    pub fn diff(&self, old: &KeyFields) -> Vec<String> {
        let mut out = Vec::new();
        if self.kind != old.kind {
            out.push(format!("kind changed {} → {}", old.kind, self.kind));
        }
        if self.version != old.version {
            out.push(format!(
                "kind version changed {} → {}",
                old.version, self.version
            ));
        }
        let names: std::collections::BTreeSet<&String> =
            self.params.keys().chain(old.params.keys()).collect();
        for name in names {
            match (old.params.get(name), self.params.get(name)) {
                (Some(a), Some(b)) if a != b => out.push(format!(
                    "parameter {name} changed {} → {}",
                    short(a),
                    short(b)
                )),
                (None, Some(b)) => out.push(format!("parameter {name} added ({})", short(b))),
                (Some(a), None) => out.push(format!("parameter {name} removed (was {})", short(a))),
                _ => {}
            }
        }
        let vars: std::collections::BTreeSet<&String> =
            self.env.keys().chain(old.env.keys()).collect();
        for var in vars {
            match (old.env.get(var), self.env.get(var)) {
                (Some(a), Some(b)) if a != b => {
                    out.push(format!("environment variable {var} changed"))
                }
                (None, Some(_)) => out.push(format!("environment variable {var} set")),
                (Some(_), None) => out.push(format!("environment variable {var} unset")),
                _ => {}
            }
        }
        let ports: std::collections::BTreeSet<&String> =
            self.inputs.keys().chain(old.inputs.keys()).collect();
        for port in ports {
            match (old.inputs.get(port), self.inputs.get(port)) {
                (Some(a), Some(b)) if a != b => {
                    if a.len() != b.len() {
                        out.push(format!(
                            "input {port} changed ({} → {} artifacts)",
                            a.len(),
                            b.len()
                        ));
                    } else {
                        let n = a.iter().zip(b).filter(|(x, y)| x != y).count();
                        if a.len() > 1 {
                            out.push(format!(
                                "input {port} changed ({n} of {} artifacts)",
                                a.len()
                            ));
                        } else {
                            out.push(format!("input {port} changed"));
                        }
                    }
                }
                (None, Some(_)) => out.push(format!("input {port} connected")),
                (Some(_), None) => out.push(format!("input {port} disconnected")),
                _ => {}
            }
        }
        out
    }
}

fn short(v: &serde_json::Value) -> String {
    let s = match v {
        serde_json::Value::String(s) => s.clone(),
        other => other.to_string(),
    };
    if s.chars().count() > 60 {
        format!("{}…", s.chars().take(57).collect::<String>())
    } else {
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn fields(t: i64) -> KeyFields {
        KeyFields {
            kind: "exec".into(),
            version: 1,
            params: [("threshold".to_string(), json!(t))].into(),
            inputs: [(
                "text".to_string(),
                vec![InputHash {
                    item: None,
                    hash: hash_bytes(b"x"),
                }],
            )]
            .into(),
            env: BTreeMap::new(),
        }
    }

    #[test]
    fn the_environment_enters_the_key_only_when_a_kind_passes_one() {
        // No environment: the encoding (and so every existing key) has no `env` field.
        assert!(
            !String::from_utf8(serde_json::to_vec(&fields(40)).unwrap())
                .unwrap()
                .contains("env")
        );
        let with =
            |v: &str| fields(40).with_environment([("PATH".to_string(), v.to_string())].into());
        assert_eq!(with("/usr/bin").key(), with("/usr/bin").key());
        assert_ne!(with("/usr/bin").key(), with("/opt/bin").key());
        assert_ne!(with("/usr/bin").key(), fields(40).key());
        assert_eq!(
            with("/opt/bin").diff(&with("/usr/bin")),
            vec!["environment variable PATH changed"]
        );
        assert_eq!(
            with("/a").diff(&fields(40)),
            vec!["environment variable PATH set"]
        );
        // Only hashes are kept: the value never appears in a record.
        assert!(
            !serde_json::to_string(&with("s3cr3t-token"))
                .unwrap()
                .contains("s3cr3t")
        );
    }

    #[test]
    fn key_depends_on_every_field_and_diff_names_them() {
        assert_eq!(fields(40).key(), fields(40).key());
        assert_ne!(fields(40).key(), fields(45).key());
        let mut v2 = fields(40);
        v2.version = 2;
        assert_ne!(v2.key(), fields(40).key());
        assert_eq!(
            fields(45).diff(&fields(40)),
            vec!["parameter threshold changed 40 → 45"]
        );
        assert_eq!(v2.diff(&fields(40)), vec!["kind version changed 1 → 2"]);
        let mut other_input = fields(40);
        other_input.inputs.get_mut("text").unwrap()[0].hash = hash_bytes(b"y");
        assert_eq!(other_input.diff(&fields(40)), vec!["input text changed"]);
    }

    #[test]
    fn the_canonical_encoding_is_serde_jsons_so_existing_keys_still_match() {
        let mut many = fields(40);
        many.params.insert("ratio".into(), json!(0.1 + 0.2));
        many.params.insert("tiny".into(), json!(1e-300));
        many.params
            .insert("name \"quoted\" é\n".into(), json!("a\\b\u{1}"));
        many.params.insert(
            "nested".into(),
            json!({"z": [1, 2.5, null, true], "a": {"b": "c"}}),
        );
        many.inputs.insert(
            "gathered".into(),
            vec![
                InputHash {
                    item: Some("p-01".into()),
                    hash: hash_bytes(b"1"),
                },
                InputHash {
                    item: None,
                    hash: hash_bytes(b"2"),
                },
            ],
        );
        many.inputs.insert("empty".into(), vec![]);
        let with_env = many
            .clone()
            .with_environment([("PATH".into(), "/bin".into()), ("A".into(), "".into())].into());
        let mut bare = fields(1);
        bare.params.clear();
        bare.inputs.clear();
        for f in [fields(40), many, with_env, bare] {
            assert_eq!(f.canonical(), serde_json::to_string(&f).unwrap());
        }
    }
}
