//! Sweep matrices: `[sweep]` maps `NODE.PARAM` (or `params.NAME`) to a list of values;
//! the sweep is the cartesian product of all lists (`mode = "grid"`, the default) or the
//! lists read side by side (`mode = "zip"`, all of one length). `metrics` names the
//! output columns the sweep command tabulates. Every value is checked when the pipeline
//! loads, so a sweep never fails half-way on a typo; dimensions given on the command line
//! (`--grid`, `--zip`) get the same checks.

use crate::diag::{Diagnostic, Source, Span, did_you_mean};
use crate::pipeline::raw::{Raw, RawValue};
use crate::pipeline::resolve::{Env, resolve_param};
use crate::pipeline::{Override, Pipeline, command_line_source};
use crate::spec::Registry;

/// One dimension of the sweep matrix.
#[derive(Clone, Debug)]
pub struct SweepDim {
    /// Node id or `params`.
    pub target: String,
    /// Parameter.
    pub param: String,
    /// Values to try.
    pub values: Vec<Raw>,
}

impl SweepDim {
    /// `NODE.PARAM`.
    pub fn name(&self) -> String {
        format!("{}.{}", self.target, self.param)
    }
}

/// One point of the matrix: the overrides that produce it.
pub type SweepPoint = Vec<Override>;

/// The `[sweep]` table's settings besides its dimensions.
#[derive(Clone, Debug, Default)]
pub struct SweepSettings {
    /// `mode = "zip"`: the file's dimensions are paired, not crossed.
    pub zip: bool,
    /// `metrics = ["NODE.COLUMN", ...]`: what the sweep's table reports per point.
    pub metrics: Vec<String>,
    /// `reference = ["NODE.PARAM=VALUE", ...]`: the point relative figures refer to.
    pub reference: Vec<String>,
    /// `resolution = ["NODE.PARAM", "NODE.PARAM:smaller"]`: resolution-like dimensions
    /// whose two finest values are checked for convergence.
    pub resolution: Vec<String>,
    /// `converged_rtol = 0.01`: the convergence check's relative tolerance.
    pub converged_rtol: Option<f64>,
    /// `relative = true`: also draw each metric relative to the reference point.
    pub relative: bool,
}

/// The keys of `[sweep]` that are settings, not dimensions.
const SETTING_KEYS: [&str; 6] = [
    "mode",
    "metrics",
    "reference",
    "resolution",
    "converged_rtol",
    "relative",
];

/// A list of strings, or an error at its span naming the setting and an example.
fn string_list(
    src: &Source,
    raw: &Raw,
    what: &str,
    example: &str,
    errors: &mut Vec<Diagnostic>,
) -> Vec<String> {
    let list = match &raw.value {
        RawValue::List(l) => l.iter().map(|v| v.as_str()).collect::<Option<Vec<_>>>(),
        _ => None,
    };
    match list {
        Some(l) => l.into_iter().map(str::to_string).collect(),
        None => {
            errors.push(
                src.error(
                    raw.span,
                    format!("sweep `{what}` must be a list of strings"),
                )
                .with_hint(format!("e.g. `{what} = {example}`")),
            );
            Vec::new()
        }
    }
}

pub(crate) fn parse_settings(
    src: &Source,
    table: &[(String, Span, Raw)],
    errors: &mut Vec<Diagnostic>,
) -> SweepSettings {
    let mut s = SweepSettings::default();
    for (key, _, raw) in table {
        match key.as_str() {
            "mode" => match raw.as_str() {
                Some("grid") => s.zip = false,
                Some("zip") => s.zip = true,
                _ => errors.push(
                    src.error(raw.span, "sweep `mode` is \"grid\" or \"zip\"")
                        .with_hint("grid: every combination; zip: the lists side by side"),
                ),
            },
            "metrics" => {
                s.metrics = string_list(src, raw, "metrics", "[\"distributions.cd_mean\"]", errors)
            }
            "reference" => {
                s.reference = string_list(src, raw, "reference", "[\"track.threshold=40\"]", errors)
            }
            "resolution" => {
                s.resolution = string_list(src, raw, "resolution", "[\"views.views\"]", errors)
            }
            "converged_rtol" => match raw.value {
                RawValue::Float(v) if v.is_finite() && v >= 0.0 => s.converged_rtol = Some(v),
                RawValue::Int(v) if v >= 0 => s.converged_rtol = Some(v as f64),
                _ => errors.push(
                    src.error(raw.span, "sweep `converged_rtol` must be a number ≥ 0")
                        .with_hint("e.g. `converged_rtol = 0.01` (1 %)"),
                ),
            },
            "relative" => match &raw.value {
                RawValue::Bool(b) => s.relative = *b,
                _ => errors.push(src.error(raw.span, "sweep `relative` must be true or false")),
            },
            _ => {}
        }
    }
    s
}

pub(crate) fn parse_sweep(
    p: &Pipeline,
    registry: &Registry,
    table: &[(String, Span, Raw)],
    errors: &mut Vec<Diagnostic>,
) -> Vec<SweepDim> {
    table
        .iter()
        .filter(|(key, _, _)| !SETTING_KEYS.contains(&key.as_str()))
        .filter_map(|(key, kspan, raw)| check_dim(p, registry, &p.source, key, *kspan, raw, errors))
        .collect()
}

/// Checks one dimension: the node, its parameter and every value.
fn check_dim(
    p: &Pipeline,
    registry: &Registry,
    src: &Source,
    key: &str,
    kspan: Span,
    raw: &Raw,
    errors: &mut Vec<Diagnostic>,
) -> Option<SweepDim> {
    let kspan = &kspan;
    let Some((target, param)) = key.split_once('.') else {
        errors.push(
            src.error(*kspan, format!("sweep key `{key}` is not NODE.PARAM"))
                .with_hint("quote the key: `\"track.threshold\" = [40, 45, 50]`"),
        );
        return None;
    };
    let RawValue::List(values) = &raw.value else {
        errors.push(
            src.error(raw.span, "a sweep dimension must be a list of values")
                .with_hint(format!("e.g. `\"{key}\" = [1, 2, 3]`")),
        );
        return None;
    };
    if values.is_empty() {
        errors.push(src.error(raw.span, "a sweep dimension needs at least one value"));
        return None;
    }
    if target == "params" {
        if !p.params.contains_key(param) {
            errors.push(
                src.error(
                    *kspan,
                    format!("sweep: unknown pipeline parameter `{param}`"),
                )
                .with_hint_opt(did_you_mean(param, p.params.keys().map(String::as_str))),
            );
            return None;
        }
    } else {
        let Some(node) = p.nodes.get(target) else {
            errors.push(
                src.error(*kspan, format!("sweep: no node `{target}`"))
                    .with_hint_opt(did_you_mean(target, p.nodes.keys().map(String::as_str))),
            );
            return None;
        };
        let Some(spec) = registry
            .get(&node.kind)
            .and_then(|k| k.spec().param(param).cloned())
        else {
            errors.push(
                src.error(
                    *kspan,
                    format!("sweep: kind `{}` has no parameter `{param}`", node.kind),
                )
                .with_hint_opt(registry.get(&node.kind).and_then(|k| {
                    did_you_mean(param, k.spec().params.iter().map(|s| s.name.as_str()))
                })),
            );
            return None;
        };
        let env = Env {
            params: &p.params,
            item: None,
            axes: None,
            pipeline: None,
        };
        let mut ok = true;
        for v in values {
            // Values that refer to items can only be checked per instance.
            if v.as_str().is_some_and(|s| s.contains("${")) {
                continue;
            }
            if let Err(e) = resolve_param(v, &spec, &env) {
                errors.push(
                    src.error(e.span, format!("sweep value: {}", e.message))
                        .with_hint_opt(e.hint),
                );
                ok = false;
            }
        }
        if !ok {
            return None;
        }
    }
    Some(SweepDim {
        target: target.to_string(),
        param: param.to_string(),
        values: values.clone(),
    })
}

fn override_of(dim: &SweepDim, v: &Raw) -> Override {
    Override {
        target: dim.target.clone(),
        param: dim.param.clone(),
        value: v.clone(),
        arg: format!(
            "{}.{}={}",
            dim.target,
            dim.param,
            crate::sweep::value_text(&v.to_json())
        ),
    }
}

/// The points of a sweep: every combination of the `grid` dimensions (first slowest),
/// each combined with every position of the `zip` dimensions, which are read side by
/// side. Errs, with a message, if the zip lists differ in length.
pub fn sweep_points_of(grid: &[SweepDim], zip: &[SweepDim]) -> Result<Vec<SweepPoint>, String> {
    if grid.is_empty() && zip.is_empty() {
        return Ok(Vec::new());
    }
    if let Some(first) = zip.first()
        && let Some(other) = zip.iter().find(|d| d.values.len() != first.values.len())
    {
        return Err(format!(
            "zipped sweep lists differ in length: {} has {} values, {} has {}",
            first.name(),
            first.values.len(),
            other.name(),
            other.values.len()
        ));
    }
    let mut points: Vec<SweepPoint> = vec![Vec::new()];
    for dim in grid {
        let mut next = Vec::with_capacity(points.len() * dim.values.len());
        for point in &points {
            for v in &dim.values {
                let mut p = point.clone();
                p.push(override_of(dim, v));
                next.push(p);
            }
        }
        points = next;
    }
    if let Some(first) = zip.first() {
        let mut next = Vec::with_capacity(points.len() * first.values.len());
        for point in &points {
            for k in 0..first.values.len() {
                let mut p = point.clone();
                p.extend(zip.iter().map(|d| override_of(d, &d.values[k])));
                next.push(p);
            }
        }
        points = next;
    }
    Ok(points)
}

impl Pipeline {
    /// All points of the file's sweep (cartesian product, first dimension slowest, or
    /// the lists side by side with `mode = "zip"`), each as the overrides that produce
    /// it. Empty if the pipeline declares no sweep.
    pub fn sweep_points(&self) -> Vec<SweepPoint> {
        let r = if self.sweep_settings.zip {
            sweep_points_of(&[], &self.sweep)
        } else {
            sweep_points_of(&self.sweep, &[])
        };
        r.unwrap_or_default()
    }

    /// A sweep dimension from the command line, `NODE.PARAM=v1,v2,...` (or a TOML list,
    /// `NODE.PARAM=[[1, 2], [3, 4]]`), checked like one in the file.
    pub fn parse_dimension(
        &self,
        registry: &Registry,
        arg: &str,
    ) -> Result<SweepDim, Vec<Diagnostic>> {
        let src = command_line_source(arg);
        let Some((key, rhs)) = arg.split_once('=') else {
            return Err(vec![
                src.error(
                    Span::new(0, arg.len()),
                    format!("`{arg}` is not NODE.PARAM=v1,v2,..."),
                )
                .with_hint("e.g. --grid track.threshold=30,40,50"),
            ]);
        };
        let kspan = Span::new(0, key.len());
        let vspan = Span::new(key.len() + 1, arg.len());
        let text = rhs.trim();
        let parse = |t: &str| match toml::de::DeValue::parse(t) {
            Ok(v) => crate::pipeline::raw::from_de(&v).ok(),
            Err(_) => None,
        };
        let values: Vec<Raw> = match parse(text).filter(|r| matches!(r.value, RawValue::List(_))) {
            Some(Raw {
                value: RawValue::List(l),
                ..
            }) => l,
            _ => text
                .split(',')
                .map(|t| {
                    let t = t.trim();
                    parse(t).unwrap_or(Raw {
                        value: RawValue::Str(t.to_string()),
                        span: vspan,
                    })
                })
                .collect(),
        };
        let values = values
            .into_iter()
            .map(|mut r| {
                crate::pipeline::shift_spans(&mut r, vspan);
                r
            })
            .collect();
        let raw = Raw {
            value: RawValue::List(values),
            span: vspan,
        };
        let mut errors = Vec::new();
        match check_dim(self, registry, &src, key.trim(), kspan, &raw, &mut errors) {
            Some(d) if errors.is_empty() => Ok(d),
            _ => Err(errors),
        }
    }

    /// A short label of a sweep point, e.g. `track.threshold=45,views.n=1000`.
    pub fn sweep_label(point: &SweepPoint) -> String {
        point
            .iter()
            .map(|o| {
                format!(
                    "{}.{}={}",
                    o.target,
                    o.param,
                    crate::sweep::value_text(&o.value.to_json())
                )
            })
            .collect::<Vec<_>>()
            .join(",")
    }
}
