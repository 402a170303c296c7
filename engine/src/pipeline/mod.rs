//! Pipeline files: loading, `--set` overrides and validation of everything that can be
//! checked before anything runs. See `docs/pipelines.md` for the format.

pub mod items;
pub mod raw;
pub mod resolve;
mod sweep;

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use serde_json::Value;
use toml::de::DeTable;

use crate::diag::{Diagnostic, Source, Span, did_you_mean};
use crate::spec::Registry;
use items::Axis;
use raw::{Entries, Raw, RawValue, table_from_de};
pub use sweep::{SweepDim, SweepPoint, SweepSettings, sweep_points_of};

/// The reserved keys of a node table; every other key is a parameter of its kind.
pub const RESERVED_NODE_KEYS: [&str; 4] = ["kind", "inputs", "foreach", "when"];
const TOP_LEVEL_KEYS: [&str; 6] = ["pipeline", "params", "items", "nodes", "sweep", "executor"];

/// A reference from an input port to another node's output.
#[derive(Clone, Debug)]
pub struct InputRef {
    /// The producing node.
    pub node: String,
    /// Its output port, if named (`"node.port"`).
    pub port: Option<String>,
    /// Where the reference is written.
    pub span: Span,
}

/// One `[nodes.ID]` table.
#[derive(Clone, Debug)]
pub struct NodeDecl {
    /// Node id.
    pub id: String,
    /// Where the id is written.
    pub id_span: Span,
    /// Kind name.
    pub kind: String,
    /// Where the kind is written.
    pub kind_span: Span,
    /// Axis this node fans out over.
    pub foreach: Option<(String, Span)>,
    /// Input port -> reference.
    pub inputs: BTreeMap<String, InputRef>,
    /// Parameter -> (key span, raw value), after `--set` overrides.
    pub params: BTreeMap<String, (Span, Raw)>,
    /// `when = "..."`: the condition (interpolated per item) under which an instance
    /// exists (see `graph::enabled`); `None` means always.
    pub when: Option<Raw>,
}

/// A `--set ID.PARAM=VALUE` override (or `params.NAME=VALUE`).
#[derive(Clone, Debug)]
pub struct Override {
    /// Node id, or `params` for a pipeline parameter.
    pub target: String,
    /// Parameter name.
    pub param: String,
    /// The value, parsed as TOML (falling back to a plain string).
    pub value: Raw,
    /// The argument as given, for diagnostics.
    pub arg: String,
}

/// A loaded and structurally validated pipeline.
#[derive(Clone, Debug)]
pub struct Pipeline {
    /// The file as given.
    pub path: PathBuf,
    /// The file, absolute.
    pub abs_path: PathBuf,
    /// Its directory: relative paths in the pipeline are relative to it.
    pub base_dir: PathBuf,
    /// Its text.
    pub source: Source,
    /// Pipeline name (`[pipeline] name`, default: file stem).
    pub name: String,
    /// Pipeline-level parameters after overrides.
    pub params: BTreeMap<String, Value>,
    /// Item axes.
    pub axes: BTreeMap<String, Axis>,
    /// Nodes by id.
    pub nodes: BTreeMap<String, NodeDecl>,
    /// Sweep matrix dimensions (run by the sweep command).
    pub sweep: Vec<SweepDim>,
    /// The `[sweep]` table's mode and metrics.
    pub sweep_settings: SweepSettings,
    /// The overrides applied.
    pub overrides: Vec<Override>,
    /// The `[executor]` table (where instances run), checked at load time.
    pub executor: Option<crate::executor_config::ExecutorConfig>,
}

/// Where `--set` diagnostics point.
pub fn command_line_source(arg: &str) -> Source {
    Source::new("<command line>", arg.to_string())
}

/// Parses `ID.PARAM=VALUE`.
pub fn parse_override(arg: &str) -> Result<Override, Diagnostic> {
    let src = command_line_source(arg);
    let whole = Span::new(0, arg.len());
    let Some((lhs, rhs)) = arg.split_once('=') else {
        return Err(src
            .error(whole, format!("`--set {arg}` is not ID.PARAM=VALUE"))
            .with_hint("e.g. --set track.threshold=45 or --set params.seed=7"));
    };
    let Some((target, param)) = lhs.trim().split_once('.') else {
        return Err(src
            .error(Span::new(0, lhs.len()), format!("`{lhs}` is not ID.PARAM"))
            .with_hint("name the node and the parameter: --set track.threshold=45"));
    };
    let vstart = lhs.len() + 1;
    let vspan = Span::new(vstart, arg.len());
    let text = rhs.trim();
    let value = match toml::de::DeValue::parse(text) {
        Ok(v) => raw::from_de(&v).map(|mut r| {
            r.span = vspan;
            shift_spans(&mut r, vspan);
            r
        }),
        Err(_) => Ok(Raw {
            value: RawValue::Str(text.to_string()),
            span: vspan,
        }),
    }
    .map_err(|(_, m)| src.error(vspan, m))?;
    Ok(Override {
        target: target.trim().to_string(),
        param: param.to_string(),
        value,
        arg: arg.to_string(),
    })
}

pub(crate) fn shift_spans(r: &mut Raw, span: Span) {
    r.span = span;
    match &mut r.value {
        RawValue::List(l) => l.iter_mut().for_each(|x| shift_spans(x, span)),
        RawValue::Table(t) => t.iter_mut().for_each(|(_, s, x)| {
            *s = span;
            shift_spans(x, span)
        }),
        _ => {}
    }
}

fn valid_id(id: &str) -> bool {
    let mut chars = id.chars();
    chars
        .next()
        .is_some_and(|c| c.is_ascii_alphabetic() || c == '_')
        && chars.all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
}

/// Reads and validates a pipeline file. All problems found are returned at once.
pub fn load(
    path: &Path,
    overrides: &[Override],
    registry: &Registry,
) -> Result<Pipeline, Vec<Diagnostic>> {
    let text = crate::bounded::read_text(path, crate::bounded::PIPELINE_LIMIT).map_err(|e| {
        vec![Diagnostic::at_file(
            path,
            format!("cannot read pipeline: {e}"),
        )]
    })?;
    let abs_path = path.canonicalize().map_err(|e| {
        vec![Diagnostic::at_file(
            path,
            format!("cannot resolve path: {e}"),
        )]
    })?;
    let base_dir = abs_path
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_else(|| PathBuf::from("/"));
    let source = Source::new(path, text);
    let doc = match DeTable::parse(&source.text) {
        Ok(d) => d,
        Err(e) => {
            let span = e.span().map(Span::from).unwrap_or_default();
            let mut msg = e.message().trim().to_string();
            let line_start = source.text[..span.start.min(source.text.len())]
                .rfind('\n')
                .map_or(0, |i| i + 1);
            let key = source
                .text
                .get(span.start..span.end)
                .unwrap_or_default()
                .trim_matches('"');
            if msg.contains("duplicate key") && source.text[line_start..].starts_with("[nodes.") {
                msg = format!("duplicate node id `{key}`");
            }
            let hint = if msg.contains("duplicate") {
                "each `[nodes.ID]` table and each key may appear only once; rename one of them"
            } else {
                "this is not valid TOML"
            };
            let msg = if msg.starts_with("duplicate node") {
                msg
            } else {
                format!("TOML syntax: {msg}")
            };
            return Err(vec![source.error(span, msg).with_hint(hint)]);
        }
    };
    let top = table_from_de(doc.get_ref()).map_err(|(s, m)| vec![source.error(s, m)])?;
    let mut errors = Vec::new();
    let mut source = source;
    // Included files' tables come first (an included file's own includes before it), so
    // a file's parameters override those of the files it includes.
    let mut top_all = Vec::new();
    let list = include_list(&top, &source, &mut errors);
    let mut includes = Includes {
        base_dir: &base_dir,
        stack: vec![path.canonicalize().unwrap_or_else(|_| path.to_path_buf())],
        done: BTreeSet::new(),
        tables: &mut top_all,
        errors: &mut errors,
    };
    let includer = source.clone();
    includes.load(&includer, list, &mut source);
    top_all.extend(top);
    let top = top_all;
    let mut p = Pipeline {
        name: path
            .file_stem()
            .map(|s| s.to_string_lossy().to_string())
            .unwrap_or_default(),
        path: path.to_path_buf(),
        abs_path,
        base_dir,
        source: Source::new(path, String::new()),
        params: BTreeMap::new(),
        axes: BTreeMap::new(),
        nodes: BTreeMap::new(),
        sweep: Vec::new(),
        sweep_settings: SweepSettings::default(),
        overrides: overrides.to_vec(),
        executor: None,
    };
    let mut sweep_raw: Option<Vec<_>> = None;
    let mut items_raw: Option<Vec<(String, Span, Raw)>> = None;
    for (key, kspan, value) in &top {
        let as_table = |what: &str, errors: &mut Vec<Diagnostic>| match value.as_table() {
            Some(t) => Some(t.to_vec()),
            None => {
                errors.push(
                    source
                        .error(value.span, format!("`{key}` must be a table"))
                        .with_hint(format!("write `[{what}]`")),
                );
                None
            }
        };
        match key.as_str() {
            "pipeline" => {
                if let Some(t) = as_table("pipeline", &mut errors) {
                    for (k, ks, v) in t {
                        match (k.as_str(), v.as_str()) {
                            ("name", Some(n)) => p.name = n.to_string(),
                            ("description", Some(_)) | ("include", _) => {}
                            _ => errors.push(
                                source
                                    .error(ks, format!("unknown or ill-typed key `pipeline.{k}`"))
                                    .with_hint("`[pipeline]` takes `name`, `description` (strings) and `include` (file names)"),
                            ),
                        }
                    }
                }
            }
            "params" => {
                if let Some(t) = as_table("params", &mut errors) {
                    for (k, _, v) in t {
                        p.params.insert(k, v.to_json());
                    }
                }
            }
            // Axes are read after the overrides: a manifest path may name a pipeline
            // parameter (`csv = "${params.particles}"`) that `--set` changes.
            "items" => {
                for (name, span, raw) in as_table("items.NAME", &mut errors).unwrap_or_default() {
                    let all = items_raw.get_or_insert_with(Vec::new);
                    if let Some((_, first, _)) = all.iter().find(|(n, _, _)| *n == name) {
                        errors.push(twice(&source, "axis", &name, span, *first));
                    } else {
                        all.push((name, span, raw));
                    }
                }
            }
            "nodes" => {
                if let Some(t) = as_table("nodes.ID", &mut errors) {
                    for (id, id_span, v) in t {
                        if let Some(first) = p.nodes.get(&id) {
                            errors.push(twice(&source, "node", &id, id_span, first.id_span));
                        } else if let Some(n) =
                            parse_node(&source, registry, &id, id_span, &v, &mut errors)
                        {
                            p.nodes.insert(id, n);
                        }
                    }
                }
            }
            "sweep" => {
                if let Some(t) = as_table("sweep", &mut errors) {
                    sweep_raw.get_or_insert_with(Vec::new).extend(t);
                }
            }
            "executor" => {
                if as_table("executor", &mut errors).is_some() {
                    let known = |k: &str| registry.get(k).is_some();
                    match crate::executor_config::ExecutorConfig::from_json(&value.to_json(), &known) {
                        Ok(c) => p.executor = Some(c),
                        Err(m) => errors.push(source.error(*kspan, m)),
                    }
                }
            }
            _ => errors.push(
                source
                    .error(*kspan, format!("unknown top-level key `{key}`"))
                    .with_hint(did_you_mean(key, TOP_LEVEL_KEYS).unwrap_or_else(|| {
                        "top-level tables are [pipeline], [params], [items.*], [nodes.*], [sweep] and [executor]".into()
                    })),
            ),
        }
    }
    if p.nodes.is_empty() && errors.is_empty() {
        errors.push(
            Diagnostic::at_file(path, "pipeline has no nodes")
                .with_hint("add a `[nodes.ID]` table with a `kind`"),
        );
    }
    p.source = source.clone();
    apply_overrides(&mut p, registry, &mut errors);
    if let Some(t) = items_raw {
        p.axes = items::parse_axes(&source, &p.base_dir, &t, &p.params, &mut errors);
    }
    if let Some(t) = sweep_raw {
        p.sweep = sweep::parse_sweep(&p, registry, &t, &mut errors);
        p.sweep_settings = sweep::parse_settings(&source, &t, &mut errors);
        if p.sweep_settings.zip
            && let Err(m) = sweep_points_of(&[], &p.sweep)
        {
            errors.push(Diagnostic::at_file(
                path,
                format!("[sweep] mode = \"zip\": {m}"),
            ));
        }
    }
    if errors.is_empty() {
        Ok(p)
    } else {
        errors.sort_by_key(|d| (d.file.clone(), d.line, d.col));
        Err(errors)
    }
}

/// The files `[pipeline] include` names, with where each is written.
fn include_list(
    top: &[(String, Span, Raw)],
    source: &Source,
    errors: &mut Vec<Diagnostic>,
) -> Vec<(String, Span)> {
    let Some(raw) = top
        .iter()
        .filter(|(k, _, _)| k == "pipeline")
        .filter_map(|(_, _, v)| v.as_table())
        .flat_map(|t| t.iter())
        .find(|(k, _, _)| k == "include")
        .map(|(_, _, v)| v)
    else {
        return Vec::new();
    };
    let items: Vec<&Raw> = match &raw.value {
        RawValue::List(l) => l.iter().collect(),
        _ => vec![raw],
    };
    let mut out = Vec::new();
    for r in items {
        match r.as_str() {
            Some(name) => out.push((name.to_string(), r.span)),
            None => errors.push(
                source
                    .error(r.span, "`include` takes file names")
                    .with_hint("e.g. `include = [\"study.toml\"]`"),
            ),
        }
    }
    out
}

/// The walk over `[pipeline] include` lists: depth first, each file once (a file two
/// others include is read once), a file that includes itself through others refused.
struct Includes<'a> {
    base_dir: &'a Path,
    /// The files being included, outermost first (the top-level pipeline at the bottom).
    stack: Vec<PathBuf>,
    /// Files already read.
    done: BTreeSet<PathBuf>,
    /// Top-level tables read so far, spans moved into the combined source.
    tables: &'a mut Entries,
    errors: &'a mut Vec<Diagnostic>,
}

impl Includes<'_> {
    /// Reads the files `includer` lists (and theirs) into `source` and `tables`.
    fn load(&mut self, includer: &Source, list: Vec<(String, Span)>, source: &mut Source) {
        for (name, span) in list {
            let path = self.base_dir.join(&name);
            let canon = path.canonicalize().unwrap_or_else(|_| path.clone());
            if self.stack.contains(&canon) {
                self.errors.push(
                    includer
                        .error(
                            span,
                            format!("{name} includes itself (through the files it includes)"),
                        )
                        .with_hint("an include chain must not come back to a file in it"),
                );
                continue;
            }
            if self.done.contains(&canon) {
                continue;
            }
            match read_included(self.base_dir, &name, includer, span) {
                Ok((part, entries)) => {
                    let nested = include_list(&entries, &part, self.errors);
                    self.stack.push(canon.clone());
                    self.load(&part, nested, source);
                    self.stack.pop();
                    self.done.insert(canon);
                    let offset = source.include(part);
                    for (key, kspan, mut value) in entries {
                        if key == "pipeline" {
                            continue;
                        }
                        offset_spans(&mut value, offset);
                        self.tables.push((key, offset_span(kspan, offset), value));
                    }
                }
                Err(d) => self.errors.push(d),
            }
        }
    }
}

/// Reads an included pipeline file: its source and top-level tables. It must lie in the
/// including file's directory (so relative paths mean the same in both).
fn read_included(
    base_dir: &Path,
    name: &str,
    includer: &Source,
    span: Span,
) -> Result<(Source, Entries), Diagnostic> {
    let path = base_dir.join(name);
    let text = crate::bounded::read_text(&path, crate::bounded::PIPELINE_LIMIT).map_err(|e| {
        includer.error(
            span,
            format!("cannot read included file {}: {e}", path.display()),
        )
    })?;
    let same_dir = path
        .canonicalize()
        .ok()
        .and_then(|p| p.parent().map(Path::to_path_buf))
        .is_some_and(|d| d == base_dir);
    if !same_dir {
        return Err(includer
            .error(
                span,
                format!("included file {name} is not in this pipeline's directory"),
            )
            .with_hint("relative paths in both files must mean the same: keep them side by side"));
    }
    let shown = includer
        .path
        .parent()
        .map(|d| d.join(name))
        .unwrap_or_else(|| PathBuf::from(name));
    let part = Source::new(shown, text);
    let doc = DeTable::parse(&part.text).map_err(|e| {
        let at = e.span().map(Span::from).unwrap_or_default();
        part.error(at, format!("TOML syntax: {}", e.message().trim()))
            .with_hint("this is not valid TOML")
    })?;
    let entries = table_from_de(doc.get_ref()).map_err(|(s, m)| part.error(s, m))?;
    Ok((part, entries))
}

/// A span moved into an included file's range.
fn offset_span(s: Span, offset: usize) -> Span {
    Span::new(s.start + offset, s.end + offset)
}

/// Moves every span of `r` into an included file's range.
fn offset_spans(r: &mut Raw, offset: usize) {
    r.span = offset_span(r.span, offset);
    match &mut r.value {
        RawValue::List(l) => l.iter_mut().for_each(|x| offset_spans(x, offset)),
        RawValue::Table(t) => t.iter_mut().for_each(|(_, s, x)| {
            *s = offset_span(*s, offset);
            offset_spans(x, offset)
        }),
        _ => {}
    }
}

/// A name declared in two files (or twice): points at the second, names the first.
fn twice(src: &Source, what: &str, name: &str, second: Span, first: Span) -> Diagnostic {
    let at = src.error(first, "");
    src.error(second, format!("{what} `{name}` is declared twice"))
        .with_hint(format!(
            "it is already declared at {}:{}; rename one of them",
            at.file.display(),
            at.line
        ))
}

fn parse_node(
    src: &Source,
    registry: &Registry,
    id: &str,
    id_span: Span,
    v: &Raw,
    errors: &mut Vec<Diagnostic>,
) -> Option<NodeDecl> {
    if !valid_id(id) {
        errors.push(
            src.error(id_span, format!("node id `{id}` is not valid"))
                .with_hint(
                    "ids start with a letter or `_` and contain letters, digits, `_` or `-`",
                ),
        );
        return None;
    }
    let Some(entries) = v.as_table() else {
        errors.push(
            src.error(v.span, format!("node `{id}` must be a table"))
                .with_hint(format!("write `[nodes.{id}]` followed by `kind = \"...\"`")),
        );
        return None;
    };
    let Some((_, kind_raw)) = entries
        .iter()
        .find(|(k, _, _)| k == "kind")
        .map(|(_, s, v)| (s, v))
    else {
        errors.push(
            src.error(id_span, format!("node `{id}` has no `kind`"))
                .with_hint("add e.g. `kind = \"exec\"`; `dragflow nodes` lists the kinds"),
        );
        return None;
    };
    let Some(kind) = kind_raw.as_str() else {
        errors.push(src.error(
            kind_raw.span,
            format!("`kind` must be a string, found {}", kind_raw.type_name()),
        ));
        return None;
    };
    let Some(k) = registry.get(kind) else {
        errors.push(
            src.error(kind_raw.span, format!("unknown kind `{kind}`"))
                .with_hint(
                    did_you_mean(kind, registry.names())
                        .unwrap_or_else(|| "`dragflow nodes` lists the known kinds".into()),
                ),
        );
        return None;
    };
    let spec = k.spec();
    let mut node = NodeDecl {
        id: id.to_string(),
        id_span,
        kind: kind.to_string(),
        kind_span: kind_raw.span,
        foreach: None,
        inputs: BTreeMap::new(),
        params: BTreeMap::new(),
        when: None,
    };
    for (key, kspan, val) in entries {
        match key.as_str() {
            "kind" => {}
            "when" => match val.as_str() {
                Some(_) => node.when = Some(val.clone()),
                None => errors.push(
                    src.error(val.span, "`when` must be a string")
                        .with_hint("e.g. `when = \"${particle.colmap}\"` (a non-empty cell) or `when = \"${params.calibration} == file\"`"),
                ),
            },
            "foreach" => match val.as_str() {
                Some(a) => node.foreach = Some((a.to_string(), val.span)),
                None => errors.push(
                    src.error(val.span, "`foreach` must be the name of an axis")
                        .with_hint("e.g. `foreach = \"particle\"` with `[items.particle]`"),
                ),
            },
            "inputs" => {
                match val.as_table() {
                    Some(ins) => {
                        for (port, pspan, r) in ins {
                            let Some(target) = r.as_str() else {
                                errors.push(
                                src.error(r.span, format!("input `{port}` must be a string \"NODE\" or \"NODE.PORT\""))
                                    .with_hint(format!("e.g. `{port} = \"frames\"`")),
                            );
                                continue;
                            };
                            if spec.any_inputs.is_none()
                                && !spec.inputs.iter().any(|p| &p.name == port)
                            {
                                let names: Vec<&str> =
                                    spec.inputs.iter().map(|p| p.name.as_str()).collect();
                                errors.push(
                                    src.error(
                                        *pspan,
                                        format!("kind `{kind}` has no input port `{port}`"),
                                    )
                                    .with_hint(
                                        did_you_mean(port, names.iter().copied()).unwrap_or_else(
                                            || {
                                                if names.is_empty() {
                                                    format!("`{kind}` takes no inputs")
                                                } else {
                                                    format!("input ports are: {}", names.join(", "))
                                                }
                                            },
                                        ),
                                    ),
                                );
                                continue;
                            }
                            let (n, p) = match target.split_once('.') {
                                Some((n, p)) => (n.to_string(), Some(p.to_string())),
                                None => (target.to_string(), None),
                            };
                            node.inputs.insert(
                                port.clone(),
                                InputRef {
                                    node: n,
                                    port: p,
                                    span: r.span,
                                },
                            );
                        }
                    }
                    None => errors.push(
                        src.error(
                            val.span,
                            "`inputs` must be a table of PORT = \"NODE[.PORT]\"",
                        )
                        .with_hint("e.g. `inputs = { text = \"words\" }`"),
                    ),
                }
            }
            _ => {
                if spec.param(key).is_none() {
                    let names: Vec<&str> = spec.params.iter().map(|p| p.name.as_str()).collect();
                    errors.push(
                        src.error(*kspan, format!("kind `{kind}` has no parameter `{key}`"))
                            .with_hint(did_you_mean(key, names.iter().copied()).unwrap_or_else(
                                || format!("parameters are: {}", names.join(", ")),
                            )),
                    );
                    continue;
                }
                node.params.insert(key.clone(), (*kspan, val.clone()));
            }
        }
    }
    Some(node)
}

fn apply_overrides(p: &mut Pipeline, registry: &Registry, errors: &mut Vec<Diagnostic>) {
    for o in p.overrides.clone() {
        let src = command_line_source(&o.arg);
        let lhs = Span::new(0, o.arg.find('=').unwrap_or(o.arg.len()));
        if o.target == "params" {
            if !p.params.contains_key(&o.param) {
                errors.push(
                    src.error(
                        lhs,
                        format!("--set: unknown pipeline parameter `{}`", o.param),
                    )
                    .with_hint_opt(did_you_mean(&o.param, p.params.keys().map(String::as_str))),
                );
                continue;
            }
            p.params.insert(o.param.clone(), o.value.to_json());
            continue;
        }
        let Some(node) = p.nodes.get_mut(&o.target) else {
            errors.push(
                src.error(lhs, format!("--set: no node `{}`", o.target))
                    .with_hint(
                        did_you_mean(&o.target, p.nodes.keys().map(String::as_str))
                            .unwrap_or_else(|| "use `params.NAME` for pipeline parameters".into()),
                    ),
            );
            continue;
        };
        let known = registry
            .get(&node.kind)
            .is_some_and(|k| k.spec().param(&o.param).is_some());
        if !known {
            errors.push(
                src.error(
                    lhs,
                    format!("--set: kind `{}` has no parameter `{}`", node.kind, o.param),
                )
                .with_hint_opt(registry.get(&node.kind).and_then(|k| {
                    did_you_mean(&o.param, k.spec().params.iter().map(|p| p.name.as_str()))
                })),
            );
            continue;
        }
        node.params
            .insert(o.param.clone(), (o.value.span, o.value.clone()));
    }
}

impl Pipeline {
    /// The source a span of node `id`'s parameter `param` refers to: the file, or the
    /// command line if the value came from `--set`.
    pub fn source_for(&self, node: &str, param: &str) -> Source {
        match self
            .overrides
            .iter()
            .rev()
            .find(|o| o.target == node && o.param == param)
        {
            Some(o) => command_line_source(&o.arg),
            None => self.source.clone(),
        }
    }

    /// The pipeline's hash: the bytes of its file and of the files it includes, and the
    /// `--set` arguments, each part separated by a zero byte (run records keep it, and
    /// `${pipeline.hash}` gives it to a node, e.g. for a report's provenance).
    pub fn hash(&self) -> dragflow_cache::Hash {
        let mut bytes = Vec::new();
        for (i, (_, text)) in self.source.texts().enumerate() {
            if i > 0 {
                bytes.push(0);
            }
            bytes.extend_from_slice(text.as_bytes());
        }
        for o in &self.overrides {
            bytes.push(0);
            bytes.extend_from_slice(o.arg.as_bytes());
        }
        dragflow_cache::hash_bytes(&bytes)
    }

    /// What `${pipeline.NAME}` names: `hash` (hex) and `name`.
    pub fn info(&self) -> BTreeMap<String, Value> {
        [
            ("hash".to_string(), Value::String(self.hash().to_hex())),
            ("name".to_string(), Value::String(self.name.clone())),
        ]
        .into()
    }

    /// Ids of nodes in a stable order.
    pub fn node_ids(&self) -> BTreeSet<String> {
        self.nodes.keys().cloned().collect()
    }
}
