//! `report.validation`: the paper's accuracy checks (§4.1, Tables 1, 2 and 3)
//! reproduced against the simulator's truth, written as `validation.json`. Each group
//! of keys appears when its inputs are connected, so later stages add theirs.

mod coefficients;
pub mod fractions;
mod geometry;
pub mod html;
pub mod markdown;
pub mod orientation;
pub mod plots;
pub mod tracking;

use std::collections::BTreeMap;

use serde::Deserialize;
use serde_json::{Value, json};

use dragflow_engine::{KindSpec, NodeContext, NodeError, NodeKind, ParamSpec, ParamType, PortSpec};

use crate::coeffs::COEFFICIENTS;
use crate::flow::FLOW_AREAS;
use crate::matching::ORIENTATIONS;
use crate::mesh::{GEOMETRY, MESH, load_geometry, load_particle};
use crate::table::Columns;
use crate::track::TRACK;

/// Artifact type of a report.
pub const REPORT: &str = "Report";
/// The file of a validation report.
pub const VALIDATION_FILE: &str = "validation.json";
/// Its "paper vs dragflow" table.
pub const COMPARISON_FILE: &str = "validation.md";

/// The `report.validation` kind.
pub struct ReportValidation {
    spec: KindSpec,
}

#[derive(Deserialize)]
struct Params {
    mass_g: f64,
    diameter_mm: f64,
    cd: f64,
    rho_air_kg_m3: f64,
    g_mps2: f64,
    max_depth_m: f64,
    model_fraction: String,
    literature_cd: Vec<String>,
    outliers: String,
    iqr_factor: f64,
    outlier_scope: String,
}

impl ReportValidation {
    /// The kind with its spec.
    pub fn new() -> ReportValidation {
        ReportValidation {
            spec: KindSpec {
                name: "report.validation".into(),
                version: 5,
                summary: "The paper's accuracy checks against simulator truth, as validation.json".into(),
                doc: "Position (static sphere at several depths, Table 2): position_table and \
                      position_mean_dev_pct = mean over depths of |mean measured y − true y| / true y, beside \
                      position_depths_used and position_depths_missing (a depth without a valid frame: the check \
                      fails) and the frame counts. Velocity (falling sphere, Table 3): terminal_velocity_mps = mean \
                      fitted v_y over the truth's frames within max_depth_m, against √(2mg/(ρ·A·c_D)) with m from \
                      drop_particle (the simulated particle; mass_g where none is connected) and A·c_D the truth's \
                      over the same frames (terminal_velocity_dev_pct), and against the simulator's mean v_y \
                      (terminal_velocity_truth_dev_pct); stated diameter_mm and cd are checked against the truth and \
                      refused beyond 1 %; terminal_velocity_frames used and _frames_skipped; \
                      velocity_rms_error_mps = RMS of |v − v_true| for eq. 7 (ptv) and the fitted velocity (fit) \
                      over the same frames. Geometry (Table 1): area, volume and inertia against the true mesh, \
                      whose inertia uses the true mass (its particle.json). Drag (the falling sphere, \
                      §4.1): sphere_cd_mean and _median of the measured c_D (coeffs.force_balance) against \
                      sphere_cd_truth, the simulator's mean c_D over the same frames (sphere_cd_dev_pct), \
                      with sphere_cd_frames used and sphere_cd_frames_skipped; sphere_cd is the mean. The \
                      study (fraction_coefficients with fraction_truth, the drops paired by item): the rows coeffs.distributions keeps (valid, outside the quartile \
                      rule of outliers, iqr_factor, outlier_scope), per fraction measured and true mean c_D, \
                      c_L and v_y over the same frames (fraction_table), the worst deviations \
                      fraction_cd_mean_dev_pct_max and fraction_cl_mean_dev_pct_max, their _paper twins from \
                      fraction_coefficients_paper and _fixed twins from fraction_coefficients_fixed (the \
                      paper's fixed threshold), and the particles of model_fraction one by one against \
                      literature_cd (model_table, model_cd_within_literature). paper_vs_dragflow (also \
                      validation.md): a Markdown table of every figure beside the paper's."
                    .into(),
                inputs: vec![
                    PortSpec::new("static_track", TRACK, "track of the static sphere").optional(),
                    PortSpec::new("static_truth", "Table", "its truth").optional(),
                    PortSpec::new("drop_track", TRACK, "track of the falling sphere").optional(),
                    PortSpec::new("drop_truth", "Table", "its truth").optional(),
                    PortSpec::new("drop_particle", MESH, "the simulated particle that fell (its mass for the reference)").optional(),
                    PortSpec::new("sphere_coefficients", COEFFICIENTS, "coefficients of the falling sphere (with drop_truth)").optional(),
                    PortSpec::new("fraction_coefficients", COEFFICIENTS, "the study's coefficients, every drop").many().optional(),
                    PortSpec::new("fraction_coefficients_paper", COEFFICIENTS, "the same drops through the paper's balance").many().optional(),
                    PortSpec::new("fraction_coefficients_fixed", COEFFICIENTS, "the same drops measured with the paper's fixed threshold").many().optional(),
                    PortSpec::new("fraction_truth", "Table", "the truth of every drop (synth.drop)").many().optional(),
                    PortSpec::new("cube_geometry", GEOMETRY, "reconstructed cube (Table 1)").optional(),
                    PortSpec::new("cube_truth", MESH, "the cube it was photographed from").optional(),
                    PortSpec::new("sphere_geometry", GEOMETRY, "reconstructed sphere").optional(),
                    PortSpec::new("sphere_truth", MESH, "its true mesh").optional(),
                    PortSpec::new("foil_geometry", GEOMETRY, "reconstructed foil").optional(),
                    PortSpec::new("foil_truth", MESH, "its true mesh").optional(),
                    PortSpec::new("cube_tumble_truth", "Table", "truth of a tumbling cube's drop").optional(),
                    PortSpec::new("cube_orientations", ORIENTATIONS, "its orientations, refined, headline bank").optional(),
                    PortSpec::new("cube_orientations_paper", ORIENTATIONS, "its orientations by the paper's method").optional(),
                    PortSpec::new("cube_orientations_sweep", ORIENTATIONS, "refined orientations from other bank sizes").many().optional(),
                    PortSpec::new("cube_flow", FLOW_AREAS, "flow areas from the refined orientations").optional(),
                    PortSpec::new("cube_flow_paper", FLOW_AREAS, "flow areas from the paper's orientations").optional(),
                    PortSpec::new("cube_flow_reconstructed", FLOW_AREAS, "flow areas through the reconstructed mesh").optional(),
                    PortSpec::new("cylinder_tumble_truth", "Table", "truth of a tumbling cylinder's drop").optional(),
                    PortSpec::new("cylinder_orientations", ORIENTATIONS, "as for the cube").optional(),
                    PortSpec::new("cylinder_orientations_paper", ORIENTATIONS, "as for the cube").optional(),
                    PortSpec::new("cylinder_orientations_sweep", ORIENTATIONS, "as for the cube").many().optional(),
                    PortSpec::new("cylinder_flow", FLOW_AREAS, "as for the cube").optional(),
                    PortSpec::new("cylinder_flow_paper", FLOW_AREAS, "as for the cube").optional(),
                    PortSpec::new("cylinder_flow_reconstructed", FLOW_AREAS, "as for the cube").optional(),
                ],
                any_inputs: None,
                outputs: vec![PortSpec::new("report", REPORT, "validation.json")],
                params: vec![
                    ParamSpec::optional("mass_g", ParamType::Float, json!(0.0), "falling sphere's mass where no drop_particle is connected; else a check (0: not stated)").unit("g").range(Some(0.0), None),
                    ParamSpec::optional("diameter_mm", ParamType::Float, json!(0.0), "a check of drop_particle's diameter (0: not stated)").unit("mm").range(Some(0.0), None),
                    ParamSpec::optional("cd", ParamType::Float, json!(0.0), "a check of the truth's c_D (0: not stated)").range(Some(0.0), None),
                    ParamSpec::optional("rho_air_kg_m3", ParamType::Float, json!(1.204), "air density").unit("kg/m³"),
                    ParamSpec::optional("g_mps2", ParamType::Float, json!(9.81), "gravity").unit("m/s²"),
                    ParamSpec::optional("max_depth_m", ParamType::Float, json!(2.0), "part of the drop track used (the paper: 2 m)")
                        .unit("m"),
                    ParamSpec::optional("model_fraction", ParamType::Str, json!("model"), "the fraction of the model particles (compared with literature_cd, not in the fraction figures)"),
                    ParamSpec::optional("literature_cd", ParamType::List(Box::new(ParamType::Str)), plots::default_literature_cd(), "literature c_D of model particles, NAME=VALUE or NAME=LOW..HIGH"),
                    ParamSpec::optional("outliers", ParamType::Choice(vec!["iqr".into(), "none".into()]), json!("iqr"), "as coeffs.distributions"),
                    ParamSpec::optional("iqr_factor", ParamType::Float, json!(1.5), "as coeffs.distributions").range(Some(0.0), Some(100.0)),
                    ParamSpec::optional("outlier_scope", ParamType::Choice(vec!["fraction".into(), "particle".into()]), json!("fraction"), "as coeffs.distributions"),
                ],
            },
        }
    }
}

impl Default for ReportValidation {
    fn default() -> Self {
        ReportValidation::new()
    }
}

impl NodeKind for ReportValidation {
    fn spec(&self) -> &KindSpec {
        &self.spec
    }

    fn check(
        &self,
        params: &dragflow_engine::Params,
        _wired: &[String],
    ) -> Vec<dragflow_engine::ParamIssue> {
        crate::params::decode_issues::<Params>(&self.spec, params)
    }

    fn run(&self, ctx: &mut NodeContext<'_>) -> Result<(), NodeError> {
        let p: Params = ctx.params_as()?;
        let pair = |a: &str, b: &str| -> Result<Option<(Columns, Columns)>, NodeError> {
            match (ctx.inputs_at(a).first(), ctx.inputs_at(b).first()) {
                (Some(x), Some(y)) => Ok(Some((
                    Columns::load(ctx, &x.artifact, a)?,
                    Columns::load(ctx, &y.artifact, b)?,
                ))),
                (None, None) => Ok(None),
                _ => Err(NodeError::new(format!(
                    "connect both `{a}` and `{b}`, or neither"
                ))),
            }
        };
        let mut report: BTreeMap<String, Value> = BTreeMap::new();
        if let Some((track, truth)) = pair("static_track", "static_truth")? {
            report.extend(tracking::position(&track, &truth)?);
        }
        if let Some((track, truth)) = pair("drop_track", "drop_truth")? {
            let inputs = reference_inputs(ctx, &p)?;
            report.extend(tracking::velocity(&inputs, p.max_depth_m, &track, &truth)?);
        } else if !ctx.inputs_at("drop_particle").is_empty() {
            return Err(NodeError::new(
                "`drop_particle` needs `drop_track` and `drop_truth`",
            ));
        }
        if let Some(c) = ctx.inputs_at("sphere_coefficients").first() {
            let truth = ctx.inputs_at("drop_truth").first().ok_or_else(|| {
                NodeError::new("`sphere_coefficients` needs `drop_truth`, the truth of its drop")
            })?;
            report.extend(coefficients::sphere_drag(
                &Columns::load(ctx, &c.artifact, "sphere_coefficients")?,
                &Columns::load(ctx, &truth.artifact, "drop_truth")?,
            )?);
        }
        if let Some(m) = report.get("sphere_cd_mean").cloned() {
            report.insert("sphere_cd".into(), m);
        }
        let full = study_drops(ctx, "fraction_coefficients")?;
        if !full.is_empty() {
            let paper = study_drops(ctx, "fraction_coefficients_paper")?;
            let fixed = study_drops(ctx, "fraction_coefficients_fixed")?;
            let variants: Vec<(&str, &[fractions::Drop])> =
                [("paper", paper.as_slice()), ("fixed", fixed.as_slice())]
                    .into_iter()
                    .filter(|(_, d)| !d.is_empty())
                    .collect();
            let rule = fractions::OutlierRule {
                k: p.iqr_factor,
                scope: p.outlier_scope.clone(),
                enabled: p.outliers == "iqr",
            };
            let literature = plots::parse_literature(&p.literature_cd)?;
            report.extend(fractions::keys(
                &full,
                &variants,
                &rule,
                &p.model_fraction,
                &literature,
            )?);
        } else if !ctx.inputs_at("fraction_truth").is_empty() {
            return Err(NodeError::new(
                "`fraction_truth` needs `fraction_coefficients`",
            ));
        }
        let mut table = Vec::new();
        for name in ["cube", "sphere", "foil"] {
            let (g, t) = (format!("{name}_geometry"), format!("{name}_truth"));
            match (ctx.inputs_at(&g).first(), ctx.inputs_at(&t).first()) {
                (Some(x), Some(y)) => {
                    let measured = load_geometry(ctx, &x.artifact)?;
                    let (truth_mesh, truth) = load_particle(ctx, &y.artifact)
                        .map_err(|e| NodeError::new(format!("`{t}`: {e}")))?;
                    let (keys, rows) =
                        geometry::compare(name, &measured, &truth_mesh, truth.mass_kg)
                            .map_err(NodeError::new)?;
                    report.extend(keys);
                    table.extend(rows);
                }
                (None, None) => {}
                _ => {
                    return Err(NodeError::new(format!(
                        "connect both `{g}` and `{t}`, or neither"
                    )));
                }
            }
        }
        if !table.is_empty() {
            report.insert("geometry_table".into(), Value::Array(table));
        }
        let mut shapes = Vec::new();
        for (name, sym) in [
            ("cube", orientation::Symmetry::Cube),
            ("cylinder", orientation::Symmetry::Axis),
        ] {
            let t = format!("{name}_tumble_truth");
            let Some(truth) = ctx.inputs_at(&t).first() else {
                continue;
            };
            let truth = Columns::load(ctx, &truth.artifact, &t)?;
            let orient = |suffix: &str| -> Result<Vec<orientation::OrientationFigures>, NodeError> {
                let port = format!("{name}_orientations{suffix}");
                ctx.inputs_at(&port)
                    .iter()
                    .map(|i| {
                        orientation::orientation_figures(
                            sym,
                            &truth,
                            &Columns::load(ctx, &i.artifact, &port)?,
                        )
                    })
                    .collect()
            };
            let flow = |suffix: &str| -> Result<Option<orientation::FlowFigures>, NodeError> {
                let port = format!("{name}_flow{suffix}");
                ctx.inputs_at(&port)
                    .first()
                    .map(|i| {
                        orientation::flow_figures(&truth, &Columns::load(ctx, &i.artifact, &port)?)
                    })
                    .transpose()
            };
            shapes.push(orientation::ShapeFigures {
                shape: name.into(),
                refined: orient("")?.into_iter().next(),
                paper: orient("_paper")?.into_iter().next(),
                sweep: orient("_sweep")?,
                flow: flow("")?,
                flow_paper: flow("_paper")?,
                flow_reconstructed: flow("_reconstructed")?,
            });
        }
        if !shapes.is_empty() {
            report.extend(orientation::keys(&shapes));
        }
        let comparison = markdown::paper_vs_dragflow(&report);
        report.insert("paper_vs_dragflow".into(), json!(comparison));
        let json = serde_json::to_vec_pretty(&report)
            .map_err(|e| NodeError::new(format!("{VALIDATION_FILE}: {e}")))?;
        let dir = ctx.out_dir("report")?;
        for (file, bytes) in [
            (VALIDATION_FILE, json),
            (COMPARISON_FILE, comparison.into_bytes()),
        ] {
            let path = dir.join(file);
            std::fs::write(&path, bytes)
                .map_err(|e| NodeError::new(format!("writing {}: {e}", path.display())))?;
        }
        Ok(())
    }
}

/// The terminal-velocity reference's mass: the simulated particle's (`drop_particle`,
/// its truth; a stated `mass_g` must agree with it), else the stated `mass_g`.
fn reference_inputs(
    ctx: &NodeContext<'_>,
    p: &Params,
) -> Result<tracking::ReferenceInputs, NodeError> {
    let (mass_kg, mass_source, true_diameter_mm) = match ctx.inputs_at("drop_particle").first() {
        Some(a) => {
            let (_, particle) = load_particle(ctx, &a.artifact)
                .map_err(|e| NodeError::new(format!("`drop_particle`: {e}")))?;
            tracking::check_stated(
                "mass_g",
                p.mass_g,
                particle.mass_kg * 1e3,
                "the simulated particle's mass (g)",
            )?;
            let diameter = particle.extent_mm.iter().copied().fold(0.0, f64::max);
            (
                particle.mass_kg,
                "drop_particle (simulated truth)".to_string(),
                Some(diameter),
            )
        }
        None if p.diameter_mm > 0.0 => {
            return Err(NodeError::new(
                "diameter_mm is checked against the simulated particle: connect `drop_particle` \
                 or remove diameter_mm (the reference's A·c_D comes from the drop's truth)",
            ));
        }
        None if p.mass_g > 0.0 => (p.mass_g * 1e-3, "parameter mass_g".to_string(), None),
        None => {
            return Err(NodeError::new(
                "the terminal-velocity reference needs the particle's mass: connect \
                 `drop_particle` (the simulated particle) or set mass_g",
            ));
        }
    };
    Ok(tracking::ReferenceInputs {
        mass_kg,
        mass_source,
        rho_kg_m3: p.rho_air_kg_m3,
        g_mps2: p.g_mps2,
        stated_diameter_mm: p.diameter_mm,
        stated_cd: p.cd,
        true_diameter_mm,
    })
}

/// The study's drops at `port` (coefficients) with their truth (`fraction_truth`),
/// paired by the fan-out item (by position where the inputs carry none).
fn study_drops(ctx: &NodeContext<'_>, port: &str) -> Result<Vec<fractions::Drop>, NodeError> {
    let coeffs = ctx.inputs_at(port);
    if coeffs.is_empty() {
        return Ok(Vec::new());
    }
    let truths = ctx.inputs_at("fraction_truth");
    if truths.is_empty() {
        return Err(NodeError::new(format!(
            "`{port}` needs `fraction_truth`, the truth of its drops"
        )));
    }
    coeffs
        .iter()
        .enumerate()
        .map(|(k, c)| {
            let truth = match &c.item {
                Some(item) => truths.iter().find(|t| t.item.as_ref() == Some(item)),
                None => truths.get(k),
            }
            .ok_or_else(|| {
                NodeError::new(format!(
                    "`{port}`: no truth among `fraction_truth` for drop {}",
                    c.item.clone().unwrap_or_else(|| format!("#{k}"))
                ))
            })?;
            let label = c.item.clone().unwrap_or_else(|| k.to_string());
            Ok(fractions::Drop {
                coefficients: Columns::load(ctx, &c.artifact, &format!("{port}[{label}]"))?,
                truth: Columns::load(ctx, &truth.artifact, &format!("fraction_truth[{label}]"))?,
            })
        })
        .collect()
}
