//! A sweep as one graph. Each point of the sweep is the pipeline with some overrides; its
//! instance graph is built as for `run`, and the graphs of all points are merged so that
//! an instance that is the same in several points (same kind, parameters, item and
//! producers) appears once. Shared upstream work then runs once for the whole sweep, and
//! the points run in parallel under one scheduler and one `-j`.
//!
//! The identity used for merging is structural, not the cache key: keys depend on input
//! hashes that are only known after the producers run, while two instances with equal
//! kind, parameters and (merged) producers always get equal keys.

use std::collections::{BTreeMap, BTreeSet, HashMap};

use serde_json::Value;

use crate::graph::{Graph, Instance, SourceRef};

/// One point of a sweep, before merging.
pub struct PointGraph {
    /// The swept `NODE.PARAM` names and this point's values, in dimension order.
    pub values: Vec<(String, Value)>,
    /// The pipeline's graph at this point.
    pub graph: Graph,
}

/// Where one point's instances are in the merged graph.
#[derive(Clone, Debug)]
pub struct PointMap {
    /// The swept values of the point, in dimension order.
    pub values: Vec<(String, Value)>,
    /// A short label: `track.threshold=40,views.views=500`.
    pub label: String,
    /// Instance id in the point's own graph -> index in the merged graph.
    pub instances: BTreeMap<String, usize>,
}

/// The merged graph of a sweep.
pub struct SweepGraph {
    /// All distinct instances of all points, in a topological order.
    pub graph: Graph,
    /// The points, in sweep order.
    pub points: Vec<PointMap>,
    /// Merged index -> the points (indices into `points`) that use it.
    pub users: Vec<Vec<usize>>,
}

/// How a value reads in a label: strings bare, everything else as JSON.
pub fn value_text(v: &Value) -> String {
    match v {
        Value::String(s) => s.clone(),
        other => other.to_string(),
    }
}

fn label_of(values: &[(String, Value)]) -> String {
    values
        .iter()
        .map(|(k, v)| format!("{k}={}", value_text(v)))
        .collect::<Vec<_>>()
        .join(",")
}

/// What makes two instances the same: node, kind, version, parameters, item and
/// producers (already mapped into the merged graph). The node is part of it so that two
/// nodes that happen to be configured alike stay two instances.
fn identity(inst: &Instance, merged_sources: &[Vec<(usize, String)>]) -> String {
    let spec = inst.kind.spec();
    let params = serde_json::to_string(&inst.params).unwrap_or_default();
    let item = inst
        .item
        .as_ref()
        .map(|(axis, it)| format!("{axis}={}", it.key))
        .unwrap_or_default();
    let mut s = format!(
        "{}\u{0}{}\u{0}{}\u{0}{params}\u{0}{item}",
        inst.node, spec.name, spec.version
    );
    for (input, sources) in inst.inputs.iter().zip(merged_sources) {
        s.push('\u{0}');
        s.push_str(&input.port);
        s.push(if input.gather { '*' } else { '=' });
        for (i, port) in sources {
            s.push_str(&format!("{i}.{port},"));
        }
    }
    s
}

/// Merges the graphs of a sweep's points. Instance ids stay as they are where only one
/// variant of an instance exists across the sweep; variants are told apart by the swept
/// values they depend on: `views[particle=p1]@views.views=500`.
pub fn merge(points: Vec<PointGraph>) -> SweepGraph {
    let mut instances: Vec<Instance> = Vec::new();
    let mut users: Vec<Vec<usize>> = Vec::new();
    let mut seen: HashMap<String, usize> = HashMap::new();
    let mut maps = Vec::with_capacity(points.len());
    let mut edges = Vec::new();
    for (pi, point) in points.into_iter().enumerate() {
        if pi == 0 {
            edges = point.graph.edges.clone();
        }
        let mut local_to_merged = Vec::with_capacity(point.graph.instances.len());
        let mut ids = BTreeMap::new();
        for inst in &point.graph.instances {
            // Producers come first in each point's order, so they are already mapped.
            let merged_sources: Vec<Vec<(usize, String)>> = inst
                .inputs
                .iter()
                .map(|inp| {
                    inp.sources
                        .iter()
                        .map(|s| (local_to_merged[s.instance], s.port.clone()))
                        .collect()
                })
                .collect();
            let id = identity(inst, &merged_sources);
            let m = *seen.entry(id).or_insert_with(|| {
                let mut copy = inst.clone();
                for (inp, srcs) in copy.inputs.iter_mut().zip(&merged_sources) {
                    inp.sources = srcs
                        .iter()
                        .map(|(i, port)| SourceRef {
                            instance: *i,
                            port: port.clone(),
                        })
                        .collect();
                }
                instances.push(copy);
                users.push(Vec::new());
                instances.len() - 1
            });
            if users[m].last() != Some(&pi) {
                users[m].push(pi);
            }
            local_to_merged.push(m);
            ids.insert(inst.id.clone(), m);
        }
        maps.push(PointMap {
            label: label_of(&point.values),
            values: point.values,
            instances: ids,
        });
    }
    rename_variants(&mut instances, &users, &maps);
    let n = instances.len();
    let mut dependents: Vec<Vec<usize>> = vec![Vec::new(); n];
    let mut by_node: BTreeMap<String, Vec<usize>> = BTreeMap::new();
    for (i, inst) in instances.iter().enumerate() {
        by_node.entry(inst.node.clone()).or_default().push(i);
        let producers: BTreeSet<usize> = inst
            .inputs
            .iter()
            .flat_map(|inp| inp.sources.iter().map(|s| s.instance))
            .collect();
        for p in producers {
            dependents[p].push(i);
        }
    }
    SweepGraph {
        graph: Graph {
            instances,
            by_node,
            dependents,
            edges,
        },
        points: maps,
        users,
    }
}

/// Gives every variant of an instance id a distinct name: the id, then the swept values
/// on which all the points that use the variant agree (a variant used by one point gets
/// all its values). A clash left after that (a parameter that maps several swept values
/// to one instance) gets a number.
fn rename_variants(instances: &mut [Instance], users: &[Vec<usize>], points: &[PointMap]) {
    let mut variants: BTreeMap<String, Vec<usize>> = BTreeMap::new();
    for (i, inst) in instances.iter().enumerate() {
        variants.entry(inst.id.clone()).or_default().push(i);
    }
    for (id, list) in variants {
        if list.len() < 2 {
            continue;
        }
        let mut taken = BTreeSet::new();
        for m in list {
            let first = &points[users[m][0]].values;
            let agreed: Vec<(String, Value)> = first
                .iter()
                .enumerate()
                .filter(|(d, (_, v))| users[m].iter().all(|&p| &points[p].values[*d].1 == v))
                .map(|(_, kv)| kv.clone())
                .collect();
            let mut name = format!("{id}@{}", label_of(&agreed));
            let mut k = 2;
            while taken.contains(&name) {
                name = format!("{id}@{}#{k}", label_of(&agreed));
                k += 1;
            }
            taken.insert(name.clone());
            instances[m].id = name;
        }
    }
}
