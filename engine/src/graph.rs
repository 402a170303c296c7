//! The instance graph: every node expanded over its axis (one instance per item), inputs
//! wired instance to instance, with the checks that need the whole graph: dangling
//! references, port types, fan-out/fan-in compatibility, cycles, parameter values.

use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::sync::Arc;

use petgraph::algo::{tarjan_scc, toposort};
use petgraph::graph::{DiGraph, NodeIndex};

use crate::diag::{Diagnostic, did_you_mean};
use crate::pipeline::items::Item;
use crate::pipeline::resolve::{Env, resolve_param};
use crate::pipeline::{NodeDecl, Pipeline};
use crate::spec::{NodeKind, Params, Registry};
use crate::types::TypeTable;

/// Where one input artifact comes from.
#[derive(Clone, Debug)]
pub struct SourceRef {
    /// Index of the producing instance.
    pub instance: usize,
    /// Its output port.
    pub port: String,
}

/// One wired input port of an instance.
#[derive(Clone, Debug)]
pub struct InstanceInput {
    /// The port.
    pub port: String,
    /// The producers, in item order (several for fan-in).
    pub sources: Vec<SourceRef>,
    /// Whether the port gathers the instances of a fanned-out producer (fan-in); each
    /// artifact then carries the item key of its producer.
    pub gather: bool,
}

/// One runnable unit: a node, or a node for one item of its axis.
#[derive(Clone)]
pub struct Instance {
    /// `node` or `node[axis=item]`.
    pub id: String,
    /// The node id.
    pub node: String,
    /// The kind.
    pub kind: Arc<dyn NodeKind>,
    /// The axis and item, for fanned-out nodes.
    pub item: Option<(String, Item)>,
    /// Resolved parameters (defaults filled in).
    pub params: Params,
    /// Wired inputs, sorted by port.
    pub inputs: Vec<InstanceInput>,
    /// Output port -> artifact type.
    pub output_types: BTreeMap<String, String>,
}

/// The expanded pipeline.
pub struct Graph {
    /// Instances in a topological order (producers before consumers).
    pub instances: Vec<Instance>,
    /// Node id -> its instances.
    pub by_node: BTreeMap<String, Vec<usize>>,
    /// Instance -> instances that consume it.
    pub dependents: Vec<Vec<usize>>,
    /// Node-level edges (producer, consumer, consumer port), for `dag`.
    pub edges: Vec<(String, String, String)>,
}

impl Graph {
    /// Index of the instance called `id`.
    pub fn find(&self, id: &str) -> Option<usize> {
        self.instances.iter().position(|i| i.id == id)
    }

    /// Instances matching a node id or an instance id.
    pub fn select(&self, id: &str) -> Vec<usize> {
        match self.by_node.get(id) {
            Some(v) => v.clone(),
            None => self.find(id).into_iter().collect(),
        }
    }
}

fn instance_id(node: &str, item: Option<&(String, Item)>) -> String {
    match item {
        Some((axis, it)) => format!("{node}[{axis}={}]", it.key),
        None => node.to_string(),
    }
}

/// Expands and checks a loaded pipeline.
pub fn build(p: &Pipeline, registry: &Registry) -> Result<Graph, Vec<Diagnostic>> {
    let mut errors = Vec::new();
    let src = &p.source;
    let info = p.info();

    // Node-level graph, dangling references, axes.
    let mut g: DiGraph<String, ()> = DiGraph::new();
    let idx: HashMap<&str, NodeIndex> = p
        .nodes
        .keys()
        .map(|id| (id.as_str(), g.add_node(id.clone())))
        .collect();
    let mut edges = Vec::new();
    for (id, n) in &p.nodes {
        for (port, r) in &n.inputs {
            match idx.get(r.node.as_str()) {
                Some(&from) => {
                    g.add_edge(from, idx[id.as_str()], ());
                    edges.push((r.node.clone(), id.clone(), port.clone()));
                }
                None => errors.push(
                    src.error(
                        r.span,
                        format!(
                            "input `{port}` of `{id}` refers to unknown node `{}`",
                            r.node
                        ),
                    )
                    .with_hint(
                        did_you_mean(&r.node, p.nodes.keys().map(String::as_str)).unwrap_or_else(
                            || {
                                format!(
                                    "nodes are: {}",
                                    p.nodes.keys().cloned().collect::<Vec<_>>().join(", ")
                                )
                            },
                        ),
                    ),
                ),
            }
        }
        if let Some((axis, span)) = &n.foreach
            && !p.axes.contains_key(axis)
        {
            errors.push(
                src.error(
                    *span,
                    format!("node `{id}` iterates over unknown axis `{axis}`"),
                )
                .with_hint(
                    did_you_mean(axis, p.axes.keys().map(String::as_str))
                        .unwrap_or_else(|| format!("declare it with `[items.{axis}]`")),
                ),
            );
        }
    }
    for scc in tarjan_scc(&g) {
        let is_cycle = scc.len() > 1 || g.contains_edge(scc[0], scc[0]);
        if !is_cycle {
            continue;
        }
        let members: BTreeSet<NodeIndex> = scc.iter().copied().collect();
        let start = *members.iter().min_by_key(|i| &g[**i]).unwrap_or(&scc[0]);
        let path = cycle_path(&g, start, &members);
        let names: Vec<&str> = path.iter().map(|i| g[*i].as_str()).collect();
        // Point at the reference that closes the cycle.
        let last = names.last().copied().unwrap_or_default();
        let first = names.first().copied().unwrap_or_default();
        let span = p.nodes[first]
            .inputs
            .values()
            .find(|r| r.node == last || names.len() == 1)
            .map(|r| r.span)
            .unwrap_or(p.nodes[first].id_span);
        let mut shown = names.clone();
        shown.push(first);
        errors.push(
            src.error(
                span,
                format!("the pipeline has a cycle: {}", shown.join(" -> ")),
            )
            .with_hint("a node cannot depend on its own output; remove one of these inputs"),
        );
    }
    if !errors.is_empty() {
        return Err(errors);
    }
    let order: Vec<String> = match toposort(&g, None) {
        Ok(o) => o.into_iter().map(|i| g[i].clone()).collect(),
        Err(_) => {
            return Err(vec![Diagnostic::at_file(
                &p.path,
                "the pipeline has a cycle",
            )]);
        }
    };

    let mut instances: Vec<Instance> = Vec::new();
    let mut by_node: BTreeMap<String, Vec<usize>> = BTreeMap::new();
    let conditional = conditional_nodes(p, &order);
    // Nodes whose parameters failed: their dependents are not expanded, so that one bad
    // manifest cell gives one error, not one per node downstream.
    let mut failed: BTreeSet<String> = BTreeSet::new();
    for id in &order {
        let n = &p.nodes[id];
        let Some(kind) = registry.get(&n.kind).cloned() else {
            continue;
        };
        if n.inputs.values().any(|r| failed.contains(&r.node)) {
            failed.insert(id.clone());
            by_node.insert(id.clone(), Vec::new());
            continue;
        }
        let items: Vec<Option<(String, Item)>> = match &n.foreach {
            Some((axis, _)) => p.axes[axis]
                .items
                .iter()
                .map(|it| Some((axis.clone(), it.clone())))
                .collect(),
            None => vec![None],
        };
        let mut node_failed = false;
        let mut reported: BTreeSet<String> = BTreeSet::new();
        let mut first = Vec::new();
        for item in items {
            match enabled(p, &info, n, item.as_ref()) {
                Ok(true) => {}
                Ok(false) => continue,
                Err((why, d)) => {
                    if reported.insert(format!("when:{why}")) {
                        errors.push(d);
                    }
                    node_failed = true;
                    continue;
                }
            }
            if kind.chooses_one_input() {
                if let Err(d) = one_branch(p, &conditional, n, item.as_ref(), &instances, &by_node)
                {
                    errors.push(d);
                    node_failed = true;
                    continue;
                }
            } else if lacks_required_input(
                p,
                &conditional,
                n,
                kind.as_ref(),
                item.as_ref(),
                &instances,
                &by_node,
            ) {
                continue;
            }
            let Some(params) = resolve_all(
                p,
                &info,
                n,
                kind.as_ref(),
                item.as_ref(),
                &mut errors,
                &mut reported,
            ) else {
                node_failed = true;
                continue;
            };
            let wired: Vec<String> = n.inputs.keys().cloned().collect();
            for issue in kind.check(&params, &wired) {
                if reported.insert(format!("check:{}:{}", issue.param, issue.message)) {
                    let (s, span) = match n.params.get(&issue.param) {
                        Some((_, raw)) => (p.source_for(id, &issue.param), raw.span),
                        None => (src.clone(), n.id_span),
                    };
                    errors.push(s.error(span, issue.message).with_hint_opt(issue.hint));
                }
                node_failed = true;
            }
            let output_types = kind.output_types(&params);
            instances.push(Instance {
                id: instance_id(id, item.as_ref()),
                node: id.clone(),
                kind: kind.clone(),
                item,
                params,
                inputs: Vec::new(),
                output_types,
            });
            first.push(instances.len() - 1);
        }
        by_node.insert(id.clone(), first);
        if node_failed {
            failed.insert(id.clone());
            continue;
        }
        wire_inputs(
            p,
            registry.types(),
            &conditional,
            n,
            kind.as_ref(),
            &mut instances,
            &by_node,
            &mut errors,
        );
    }
    if !errors.is_empty() {
        return Err(errors);
    }
    let mut dependents = vec![Vec::new(); instances.len()];
    for (i, inst) in instances.iter().enumerate() {
        let mut seen = BTreeSet::new();
        for input in &inst.inputs {
            for s in &input.sources {
                if seen.insert(s.instance) {
                    dependents[s.instance].push(i);
                }
            }
        }
    }
    edges.sort();
    Ok(Graph {
        instances,
        by_node,
        dependents,
        edges,
    })
}

/// Whether node `n` has an instance for `item`: its `when` (interpolated like a
/// parameter) is true. A condition is `A == B` or `A != B` (sides trimmed, compared as
/// text) or a single value, true unless empty, `false`, `no`, `off` or `0`, so
/// `when = "${particle.mesh}"` means "where this row names a mesh".
fn enabled(
    p: &Pipeline,
    info: &BTreeMap<String, serde_json::Value>,
    n: &NodeDecl,
    item: Option<&(String, Item)>,
) -> Result<bool, (String, Diagnostic)> {
    let Some(raw) = &n.when else {
        return Ok(true);
    };
    let env = Env {
        params: &p.params,
        item: item.map(|(a, i)| (a.as_str(), i)),
        axes: Some(&p.axes),
        pipeline: Some(info),
    };
    let spec = crate::spec::ParamSpec::required("when", crate::spec::ParamType::Str, "condition");
    // The error is reported once per node (keyed by the message without the item).
    let value = resolve_param(raw, &spec, &env).map_err(|e| {
        let mut msg = format!("`when` of node `{}`: {}", n.id, e.message);
        if let Some((axis, it)) = item {
            msg = format!("{msg} (item `{}` of axis `{axis}`)", it.key);
        }
        (e.message, p.source.error(e.span, msg).with_hint_opt(e.hint))
    })?;
    Ok(condition_holds(value.as_str().unwrap_or_default()))
}

/// The truth of an interpolated `when` (see [`enabled`]).
fn condition_holds(text: &str) -> bool {
    if let Some((a, b)) = text.split_once("!=") {
        return a.trim() != b.trim();
    }
    if let Some((a, b)) = text.split_once("==") {
        return a.trim() == b.trim();
    }
    let t = text.trim().to_ascii_lowercase();
    !matches!(t.as_str(), "" | "false" | "no" | "off" | "0")
}

/// Whether a required input of `n` for `item` (or every input it has) would come from a
/// producer that has no instance for it (its own `when` false, or its inputs missing):
/// then `n` has no instance for that item either. A producer that does not exist for
/// other reasons (an item the producer's axis lacks, a parameter that failed) is left to
/// the wiring, which names it.
fn lacks_required_input(
    p: &Pipeline,
    conditional: &BTreeSet<String>,
    n: &NodeDecl,
    kind: &dyn NodeKind,
    item: Option<&(String, Item)>,
    instances: &[Instance],
    by_node: &BTreeMap<String, Vec<usize>>,
) -> bool {
    let spec = kind.spec();
    let exists = |r: &crate::pipeline::InputRef| {
        producer_exists(p, conditional, r.node.as_str(), item, instances, by_node)
    };
    let required_missing = n
        .inputs
        .iter()
        .any(|(port, r)| spec.input(port).is_some_and(|ps| !ps.optional) && !exists(r));
    // A node whose ports are all optional (one of several is enough, as with
    // `mesh.scale`'s mesh or cloud) lacks its input when none of them exists.
    let all_missing = !n.inputs.is_empty() && n.inputs.values().all(|r| !exists(r));
    required_missing || all_missing
}

/// For a node that reads one of its inputs (`choose`): exactly one of them must exist for
/// `item`; none or several is an error naming the branches.
fn one_branch(
    p: &Pipeline,
    conditional: &BTreeSet<String>,
    n: &NodeDecl,
    item: Option<&(String, Item)>,
    instances: &[Instance],
    by_node: &BTreeMap<String, Vec<usize>>,
) -> Result<(), Diagnostic> {
    let present: Vec<&str> = n
        .inputs
        .values()
        .filter(|r| producer_exists(p, conditional, r.node.as_str(), item, instances, by_node))
        .map(|r| r.node.as_str())
        .collect();
    if present.len() == 1 {
        return Ok(());
    }
    let which = match item {
        Some((axis, it)) => {
            let row = p
                .axes
                .get(axis)
                .and_then(|a| a.manifest.as_ref())
                .filter(|_| it.line > 0)
                .map(|m| format!(" ({}, line {})", m.display(), it.line))
                .unwrap_or_default();
            format!("{axis} `{}`{row}", it.key)
        }
        None => "the pipeline".to_string(),
    };
    let branches: Vec<&str> = n.inputs.values().map(|r| r.node.as_str()).collect();
    let (message, hint) = if present.is_empty() {
        (
            format!(
                "`{}` has no branch for {which}: none of {} exists for it",
                n.id,
                branches.join(", ")
            ),
            "exactly one branch's `when` must hold for each item: check that row's cells",
        )
    } else {
        (
            format!(
                "`{}` has several branches for {which}: {} all exist for it",
                n.id,
                present.join(", ")
            ),
            "the branches' `when` conditions overlap for that row (both a COLMAP workspace and a mesh file, say): keep one",
        )
    };
    Err(p.source.error(n.id_span, message).with_hint(hint))
}

/// Whether node `producer` has the instance an input of a node at `item` reads, as far
/// as conditions decide it: `false` only when the producer has a `when` somewhere up its
/// chain that left that instance out.
fn producer_exists(
    p: &Pipeline,
    conditional: &BTreeSet<String>,
    producer: &str,
    item: Option<&(String, Item)>,
    instances: &[Instance],
    by_node: &BTreeMap<String, Vec<usize>>,
) -> bool {
    let Some(decl) = p.nodes.get(producer) else {
        return true;
    };
    if !conditional.contains(producer) {
        return true;
    }
    let made = by_node.get(producer).map(Vec::as_slice).unwrap_or_default();
    let Some((pa, _)) = &decl.foreach else {
        return !made.is_empty();
    };
    let Some((ma, it)) = item else {
        return true; // a gather: whatever instances there are
    };
    // The producer item this consumer item reads: the same key on the same axis, or the
    // one its row names in a column called after the producer's axis.
    let wanted = if pa == ma {
        Some(it.key.as_str())
    } else {
        it.fields.get(pa.as_str()).map(String::as_str)
    };
    let Some(wanted) = wanted else {
        return true; // grouped or gathered: wiring decides
    };
    let axis_has = p
        .axes
        .get(pa)
        .is_some_and(|a| a.items.iter().any(|i| i.key == wanted));
    !axis_has
        || made.iter().any(|&i| {
            instances[i]
                .item
                .as_ref()
                .is_some_and(|(_, pi)| pi.key == wanted)
        })
}

/// The nodes that have a `when` or read one that is conditional, so that some of their
/// instances may be missing on purpose (`order` is topological).
fn conditional_nodes(p: &Pipeline, order: &[String]) -> BTreeSet<String> {
    let mut out = BTreeSet::new();
    for id in order {
        let n = &p.nodes[id];
        if n.when.is_some() || n.inputs.values().any(|r| out.contains(&r.node)) {
            out.insert(id.clone());
        }
    }
    out
}

/// A simple cycle through `start` inside one strongly connected component.
fn cycle_path(
    g: &DiGraph<String, ()>,
    start: NodeIndex,
    members: &BTreeSet<NodeIndex>,
) -> Vec<NodeIndex> {
    // Depth-first search for a path start -> ... -> start, neighbours in name order.
    fn dfs(
        g: &DiGraph<String, ()>,
        at: NodeIndex,
        start: NodeIndex,
        members: &BTreeSet<NodeIndex>,
        path: &mut Vec<NodeIndex>,
        seen: &mut BTreeSet<NodeIndex>,
    ) -> bool {
        let mut next: Vec<NodeIndex> = g.neighbors(at).filter(|n| members.contains(n)).collect();
        next.sort_by_key(|n| g[*n].clone());
        for n in next {
            if n == start {
                return true;
            }
            if seen.insert(n) {
                path.push(n);
                if dfs(g, n, start, members, path, seen) {
                    return true;
                }
                path.pop();
            }
        }
        false
    }
    let mut path = vec![start];
    let mut seen = BTreeSet::from([start]);
    dfs(g, start, start, members, &mut path, &mut seen);
    path
}

fn resolve_all(
    p: &Pipeline,
    info: &BTreeMap<String, serde_json::Value>,
    n: &NodeDecl,
    kind: &dyn NodeKind,
    item: Option<&(String, Item)>,
    errors: &mut Vec<crate::diag::Diagnostic>,
    reported: &mut BTreeSet<String>,
) -> Option<Params> {
    let env = Env {
        params: &p.params,
        item: item.map(|(a, i)| (a.as_str(), i)),
        axes: Some(&p.axes),
        pipeline: Some(info),
    };
    let mut params = Params::new();
    let mut ok = true;
    for spec in &kind.spec().params {
        match n.params.get(&spec.name) {
            Some((_, raw)) => match resolve_param(raw, spec, &env) {
                Ok(v) => {
                    params.insert(spec.name.clone(), v);
                }
                Err(e) => {
                    ok = false;
                    if reported.insert(format!("{}:{}", spec.name, e.message)) {
                        let at = p.source_for(&n.id, &spec.name);
                        if let Some(d) = cell_error(p, &at, n, &spec.name, &e) {
                            errors.push(d);
                            continue;
                        }
                        let mut msg = e.message;
                        if let Some((axis, it)) = item
                            && raw.as_str().is_some_and(|s| s.contains("${"))
                        {
                            msg = format!("{msg} (item `{}` of axis `{axis}`)", it.key);
                        }
                        errors.push(at.error(e.span, msg).with_hint_opt(e.hint));
                    }
                }
            },
            None => match &spec.default {
                Some(d) => {
                    params.insert(spec.name.clone(), d.clone());
                }
                None => {
                    ok = false;
                    if reported.insert(format!("missing:{}", spec.name)) {
                        let unit = spec
                            .unit
                            .as_deref()
                            .map(|u| format!(" [{u}]"))
                            .unwrap_or_default();
                        errors.push(
                            p.source
                                .error(
                                    n.id_span,
                                    format!(
                                        "node `{}` lacks required parameter `{}` of kind `{}`",
                                        n.id, spec.name, n.kind
                                    ),
                                )
                                .with_hint(format!(
                                    "add `{} = ...` ({}{unit}): {}",
                                    spec.name, spec.ty, spec.doc
                                )),
                        );
                    }
                }
            },
        }
    }
    ok.then_some(params)
}

/// A bad value read whole from a manifest cell, reported at that cell (file, line,
/// column), with where the pipeline reads it in the hint.
fn cell_error(
    p: &Pipeline,
    at: &crate::diag::Source,
    n: &NodeDecl,
    param: &str,
    e: &crate::pipeline::resolve::ResolveError,
) -> Option<Diagnostic> {
    let cell = e.cell.as_ref()?;
    let axis = p.axes.get(&cell.axis)?;
    let file = axis.manifest.clone()?;
    if cell.line == 0 {
        return None;
    }
    let (excerpt, col) = match axis.cell_at(cell.line, &cell.field) {
        Some((text, col, width)) => (Some(crate::diag::Excerpt { text, col, width }), col),
        None => (None, 1),
    };
    let reader = at.error(e.span, "");
    let reads = format!(
        "`{param}` of node `{}` reads it ({}:{}:{})",
        n.id,
        reader.file.display(),
        reader.line,
        reader.col
    );
    let hint = match &e.hint {
        Some(h) => format!("{h}; {reads}"),
        None => reads,
    };
    Some(Diagnostic {
        file,
        line: cell.line,
        col,
        message: format!(
            "{} (column `{}` of {} `{}`)",
            e.message, cell.field, cell.axis, cell.item
        ),
        hint: Some(hint),
        excerpt,
    })
}

#[allow(clippy::too_many_arguments)]
fn wire_inputs(
    p: &Pipeline,
    types: &TypeTable,
    conditional: &BTreeSet<String>,
    n: &NodeDecl,
    kind: &dyn NodeKind,
    instances: &mut [Instance],
    by_node: &BTreeMap<String, Vec<usize>>,
    errors: &mut Vec<Diagnostic>,
) {
    let src = &p.source;
    let spec = kind.spec();
    for port in &spec.inputs {
        if !port.optional && !n.inputs.contains_key(&port.name) {
            errors.push(
                src.error(
                    n.id_span,
                    format!(
                        "node `{}` leaves required input `{}` ({}) unconnected",
                        n.id, port.name, port.ty
                    ),
                )
                .with_hint(format!("add `inputs = {{ {} = \"NODE\" }}`", port.name)),
            );
        }
    }
    let mine = by_node[&n.id].clone();
    for (port_name, r) in &n.inputs {
        let Some(port) = spec.input(port_name) else {
            continue;
        };
        let Some(producers) = by_node.get(&r.node) else {
            continue;
        };
        let Some(&first_prod) = producers.first() else {
            continue;
        };
        let out_types = instances[first_prod].output_types.clone();
        let out_port = match &r.port {
            Some(op) => {
                if !out_types.contains_key(op) {
                    errors.push(
                        src.error(
                            r.span,
                            format!("node `{}` has no output port `{op}`", r.node),
                        )
                        .with_hint(
                            did_you_mean(op, out_types.keys().map(String::as_str)).unwrap_or_else(
                                || {
                                    format!(
                                        "its outputs are: {}",
                                        out_types.keys().cloned().collect::<Vec<_>>().join(", ")
                                    )
                                },
                            ),
                        ),
                    );
                    continue;
                }
                op.clone()
            }
            None => {
                if out_types.len() == 1 {
                    out_types.keys().next().cloned().unwrap_or_default()
                } else if out_types.contains_key("out") {
                    "out".to_string()
                } else {
                    errors.push(
                        src.error(
                            r.span,
                            format!("node `{}` has several outputs; say which", r.node),
                        )
                        .with_hint(format!(
                            "write one of: {}",
                            out_types
                                .keys()
                                .map(|o| format!("\"{}.{o}\"", r.node))
                                .collect::<Vec<_>>()
                                .join(", ")
                        )),
                    );
                    continue;
                }
            }
        };
        let produced = &out_types[&out_port];
        if !types.compatible(produced, &port.ty) {
            errors.push(
                src.error(r.span, format!(
                    "type mismatch: `{}.{out_port}` produces {produced}, but input `{port_name}` of `{}` ({}) takes {}",
                    r.node, n.id, n.kind, port.ty
                ))
                .with_hint(format!("connect a node that produces {}", port.ty)),
            );
            continue;
        }
        if let Some(missing) = types.missing_columns(produced, &port.columns)
            && !missing.is_empty()
        {
            errors.push(
                src.error(r.span, format!(
                    "`{}.{out_port}` produces a {produced} without column{} {}, which input `{port_name}` of `{}` ({}) reads",
                    r.node,
                    if missing.len() == 1 { "" } else { "s" },
                    missing.iter().map(|c| format!("`{c}`")).collect::<Vec<_>>().join(", "),
                    n.id,
                    n.kind
                ))
                .with_hint(format!("`dragflow nodes {}` lists the columns each port needs", n.kind)),
            );
            continue;
        }
        let prod_axis = p.nodes[&r.node].foreach.as_ref().map(|(a, _)| a.clone());
        let my_axis = n.foreach.as_ref().map(|(a, _)| a.clone());
        // How consumer items find their producers: by item key (same axis) or by the
        // grouping field (grouped axis). An index keeps this linear in the item count.
        // A manifest whose rows name the consumer's items (drops.csv's `particle` column,
        // read by a node over particles) groups the same way, by that column.
        let group_field = match (&prod_axis, &my_axis) {
            (Some(pa), Some(ma)) if pa != ma => p.axes[ma]
                .group_of
                .as_ref()
                .filter(|(parent, _)| parent == pa)
                .map(|(_, f)| f.clone())
                .or_else(|| p.axes[pa].field_names().contains(ma).then(|| ma.clone())),
            _ => None,
        };
        // A lookup: the consumer's items name a producer item in a field called after the
        // producer's axis (`drops.csv` with a `particle` column reads `particle`-axis
        // outputs), so each consumer instance receives that one artifact.
        let lookup_field = match (&prod_axis, &my_axis) {
            (Some(pa), Some(ma)) if pa != ma && group_field.is_none() => {
                p.axes[ma].field_names().contains(pa).then(|| pa.clone())
            }
            _ => None,
        };
        let mut by_match: HashMap<&str, Vec<usize>> = HashMap::new();
        if prod_axis.is_some() && my_axis.is_some() {
            for &pi in producers {
                if let Some((_, it)) = &instances[pi].item {
                    let k = match (&group_field, &lookup_field) {
                        (Some(f), _) => it.fields.get(f).map(String::as_str),
                        _ => Some(it.key.as_str()),
                    };
                    if let Some(k) = k {
                        by_match.entry(k).or_default().push(pi);
                    }
                }
            }
        }
        let by_match: HashMap<String, Vec<usize>> = by_match
            .into_iter()
            .map(|(k, v)| (k.to_string(), v))
            .collect();
        for &me in &mine {
            let my_key = instances[me].item.as_ref().map(|(_, it)| it.key.clone());
            let lookup = || {
                my_key
                    .as_ref()
                    .and_then(|k| by_match.get(k))
                    .cloned()
                    .unwrap_or_default()
            };
            let sources: Vec<usize> = match (&prod_axis, &my_axis) {
                (None, _) => vec![first_prod],
                (Some(pa), Some(ma)) if pa == ma => lookup(),
                (Some(_), Some(_)) if group_field.is_some() => lookup(),
                (Some(pa), Some(ma)) if lookup_field.is_some() => {
                    let named = instances[me]
                        .item
                        .as_ref()
                        .and_then(|(_, it)| it.fields.get(pa.as_str()))
                        .cloned()
                        .unwrap_or_default();
                    match by_match.get(&named) {
                        Some(found) => found.clone(),
                        // An optional input whose producer left this item out.
                        None if conditional.contains(&r.node)
                            && p.axes[pa].items.iter().any(|i| i.key == named) =>
                        {
                            continue;
                        }
                        None => {
                            errors.push(
                                src.error(
                                    r.span,
                                    format!(
                                        "`{}` item `{}` names {pa} `{named}`, which axis `{pa}` does not have",
                                        ma,
                                        my_key.clone().unwrap_or_default()
                                    ),
                                )
                                .with_hint_opt(did_you_mean(
                                    &named,
                                    p.axes[pa].items.iter().map(|i| i.key.as_str()),
                                )),
                            );
                            continue;
                        }
                    }
                }
                (Some(_), None) => producers.clone(),
                (Some(pa), Some(ma)) => {
                    errors.push(
                        src.error(r.span, format!(
                            "node `{}` iterates over `{ma}` but its input `{}` iterates over `{pa}`",
                            n.id, r.node
                        ))
                        .with_hint(format!(
                            "use the same axis, drop `foreach` to gather all `{pa}` items, or group: `[items.{ma}] from = \"{pa}\"`"
                        )),
                    );
                    return;
                }
            };
            let gathers = prod_axis.is_some()
                && my_axis.as_ref() != prod_axis.as_ref()
                && lookup_field.is_none();
            // An optional input whose producer has no instance for this item stays
            // unconnected (required ones removed the instance before wiring).
            if sources.is_empty() && !gathers && conditional.contains(&r.node) {
                continue;
            }
            if gathers && !port.many {
                errors.push(
                    src.error(
                        r.span,
                        format!(
                            "input `{port_name}` of `{}` takes one {}, but `{}` fans out over `{}`",
                            n.id,
                            port.ty,
                            r.node,
                            prod_axis.clone().unwrap_or_default()
                        ),
                    )
                    .with_hint(format!(
                        "add `foreach = \"{}\"` to `{}`, or gather into a port that takes many",
                        prod_axis.clone().unwrap_or_default(),
                        n.id
                    )),
                );
                return;
            }
            instances[me].inputs.push(InstanceInput {
                port: port_name.clone(),
                gather: gathers,
                sources: sources
                    .into_iter()
                    .map(|s| crate::graph::SourceRef {
                        instance: s,
                        port: out_port.clone(),
                    })
                    .collect(),
            });
        }
    }
    for &me in &mine {
        instances[me].inputs.sort_by(|a, b| a.port.cmp(&b.port));
    }
}
