//! Sweep matrices: `[sweep]` maps `NODE.PARAM` (or `params.NAME`) to a list of values;
//! the sweep is the cartesian product of all lists. Every value is checked when the
//! pipeline loads, so a sweep never fails half-way on a typo.

use serde_json::Value;

use crate::diag::{Diagnostic, Span, did_you_mean};
use crate::pipeline::raw::{Raw, RawValue};
use crate::pipeline::resolve::{Env, resolve_param};
use crate::pipeline::{Override, Pipeline};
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

/// One point of the matrix: the overrides that produce it.
pub type SweepPoint = Vec<Override>;

pub(crate) fn parse_sweep(
    p: &Pipeline,
    registry: &Registry,
    table: &[(String, Span, Raw)],
    errors: &mut Vec<Diagnostic>,
) -> Vec<SweepDim> {
    let src = &p.source;
    let mut dims = Vec::new();
    for (key, kspan, raw) in table {
        let Some((target, param)) = key.split_once('.') else {
            errors.push(
                src.error(*kspan, format!("sweep key `{key}` is not NODE.PARAM"))
                    .with_hint("quote the key: `\"track.threshold\" = [40, 45, 50]`"),
            );
            continue;
        };
        let RawValue::List(values) = &raw.value else {
            errors.push(
                src.error(raw.span, "a sweep dimension must be a list of values")
                    .with_hint(format!("e.g. `\"{key}\" = [1, 2, 3]`")),
            );
            continue;
        };
        if values.is_empty() {
            errors.push(src.error(raw.span, "a sweep dimension needs at least one value"));
            continue;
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
                continue;
            }
        } else {
            let Some(node) = p.nodes.get(target) else {
                errors.push(
                    src.error(*kspan, format!("sweep: no node `{target}`"))
                        .with_hint_opt(did_you_mean(target, p.nodes.keys().map(String::as_str))),
                );
                continue;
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
                continue;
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
                continue;
            }
        }
        dims.push(SweepDim {
            target: target.to_string(),
            param: param.to_string(),
            values: values.clone(),
        });
    }
    dims
}

impl Pipeline {
    /// All points of the sweep matrix (cartesian product, first dimension slowest), each
    /// as the overrides that produce it. Empty if the pipeline declares no sweep.
    pub fn sweep_points(&self) -> Vec<SweepPoint> {
        if self.sweep.is_empty() {
            return Vec::new();
        }
        let mut points: Vec<SweepPoint> = vec![Vec::new()];
        for dim in &self.sweep {
            let mut next = Vec::with_capacity(points.len() * dim.values.len());
            for point in &points {
                for v in &dim.values {
                    let mut p = point.clone();
                    let text = match &v.value {
                        RawValue::Str(s) => s.clone(),
                        _ => v.to_json().to_string(),
                    };
                    p.push(Override {
                        target: dim.target.clone(),
                        param: dim.param.clone(),
                        value: v.clone(),
                        arg: format!("{}.{}={}", dim.target, dim.param, text),
                    });
                    next.push(p);
                }
            }
            points = next;
        }
        points
    }

    /// A short label of a sweep point, e.g. `track.threshold=45,views.n=1000`.
    pub fn sweep_label(point: &SweepPoint) -> String {
        point
            .iter()
            .map(|o| {
                let v: Value = o.value.to_json();
                let t = match v {
                    Value::String(s) => s,
                    other => other.to_string(),
                };
                format!("{}.{}={t}", o.target, o.param)
            })
            .collect::<Vec<_>>()
            .join(",")
    }
}
