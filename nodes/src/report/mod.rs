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

use std::collections::BTreeMap;

use serde::Deserialize;
use serde_json::{Value, json};

use dragflow_engine::{KindSpec, NodeContext, NodeError, NodeKind, ParamSpec, ParamType, PortSpec};

use crate::coeffs::COEFFICIENTS;
use crate::flow::FLOW_AREAS;
use crate::matching::ORIENTATIONS;
use crate::mesh::{GEOMETRY, MESH, load_geometry, load_mesh};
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
                version: 3,
                summary: "The paper's accuracy checks against simulator truth, as validation.json".into(),
                doc: "Position (static sphere at several depths, Table 2): position_table and \
                      position_mean_dev_pct = mean over depths of |mean measured y − true y| / true y. \
                      Velocity (falling sphere, Table 3): terminal_velocity_mps = mean measured v_y over the \
                      valid track within max_depth_m, against √(2mg/(ρ·A·c_D)) from the parameters \
                      (terminal_velocity_dev_pct); velocity_rms_error_mps = RMS of |v − v_true| for eq. 7 \
                      (ptv) and the fitted velocity (fit) over the same frames. Drag (the falling sphere, \
                      §4.1): sphere_cd_mean and _median of the measured c_D (coeffs.force_balance) against \
                      sphere_cd_truth, the simulator's mean c_D over the same frames (sphere_cd_dev_pct), \
                      with sphere_cd_frames used and sphere_cd_frames_skipped; sphere_cd is the mean. The \
                      study (fraction_coefficients with fraction_truth, the drops paired by item): the rows coeffs.distributions keeps (valid, outside the quartile \
                      rule of outliers, iqr_factor, outlier_scope), per fraction measured and true mean c_D, \
                      c_L and v_y over the same frames (fraction_table), the worst deviations \
                      fraction_cd_mean_dev_pct_max and fraction_cl_mean_dev_pct_max, their _paper twins from \
                      fraction_coefficients_paper, and the particles of model_fraction one by one against \
                      literature_cd (model_table, model_cd_within_literature). paper_vs_dragflow (also \
                      validation.md): a Markdown table of every figure beside the paper's."
                    .into(),
                inputs: vec![
                    PortSpec::new("static_track", TRACK, "track of the static sphere").optional(),
                    PortSpec::new("static_truth", "Table", "its truth").optional(),
                    PortSpec::new("drop_track", TRACK, "track of the falling sphere").optional(),
                    PortSpec::new("drop_truth", "Table", "its truth").optional(),
                    PortSpec::new("sphere_coefficients", COEFFICIENTS, "coefficients of the falling sphere (with drop_truth)").optional(),
                    PortSpec::new("fraction_coefficients", COEFFICIENTS, "the study's coefficients, every drop").many().optional(),
                    PortSpec::new("fraction_coefficients_paper", COEFFICIENTS, "the same drops through the paper's balance").many().optional(),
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
                    ParamSpec::optional("mass_g", ParamType::Float, json!(0.3), "sphere mass (Table 3)").unit("g").range(Some(0.0), None),
                    ParamSpec::optional("diameter_mm", ParamType::Float, json!(30.0), "sphere diameter").unit("mm").range(Some(0.0), None),
                    ParamSpec::optional("cd", ParamType::Float, json!(0.47), "sphere drag coefficient (literature)").range(Some(0.0), None),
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

/// Track rows joined to truth rows by frame number.
fn join(track: &Columns, truth: &Columns) -> Result<Vec<(usize, usize)>, NodeError> {
    let tf = track.f64("frame")?;
    let by_frame: BTreeMap<i64, usize> = truth
        .f64("frame")?
        .iter()
        .enumerate()
        .map(|(k, f)| (*f as i64, k))
        .collect();
    Ok(tf
        .iter()
        .enumerate()
        .filter_map(|(k, f)| by_frame.get(&(*f as i64)).map(|&j| (k, j)))
        .collect())
}

fn position(track: &Columns, truth: &Columns) -> Result<BTreeMap<String, Value>, NodeError> {
    let (valid, y) = (track.valid()?, track.f64("y_m")?);
    let y_true = truth.f64("y_m")?;
    // depth (µm, to group exactly) -> (true depth, measured values)
    let mut groups: BTreeMap<i64, (f64, Vec<f64>, usize)> = BTreeMap::new();
    for (k, j) in join(track, truth)? {
        let g =
            groups
                .entry((y_true[j] * 1e6).round() as i64)
                .or_insert((y_true[j], Vec::new(), 0));
        g.2 += 1;
        if valid[k] && y[k].is_finite() {
            g.1.push(y[k]);
        }
    }
    let mut rows = Vec::new();
    let mut devs = Vec::new();
    for (truth_y, measured, frames) in groups.values() {
        if measured.is_empty() {
            rows.push(json!({"true_depth_mm": truth_y * 1e3, "measured_depth_mm": null, "deviation_pct": null,
                             "frames": frames, "valid_frames": 0}));
            continue;
        }
        let mean = measured.iter().sum::<f64>() / measured.len() as f64;
        let dev = (mean - truth_y).abs() / truth_y * 100.0;
        devs.push(dev);
        rows.push(json!({"true_depth_mm": truth_y * 1e3, "measured_depth_mm": mean * 1e3, "deviation_pct": dev,
                         "frames": frames, "valid_frames": measured.len()}));
    }
    if devs.is_empty() {
        return Err(NodeError::new("static track: no valid frame at any depth"));
    }
    let mut out = BTreeMap::new();
    out.insert("position_table".into(), Value::Array(rows));
    out.insert(
        "position_mean_dev_pct".into(),
        json!(devs.iter().sum::<f64>() / devs.len() as f64),
    );
    Ok(out)
}

fn velocity(
    p: &Params,
    track: &Columns,
    truth: &Columns,
) -> Result<BTreeMap<String, Value>, NodeError> {
    let valid = track.valid()?;
    let y = track.f64("y_m")?;
    let fit: Vec<Vec<f64>> = ["vx_mps", "vy_mps", "vz_mps"]
        .iter()
        .map(|c| track.f64(c))
        .collect::<Result<_, _>>()?;
    let raw: Vec<Vec<f64>> = ["vx_ptv_mps", "vy_ptv_mps", "vz_ptv_mps"]
        .iter()
        .map(|c| track.f64(c))
        .collect::<Result<_, _>>()?;
    let tru: Vec<Vec<f64>> = ["vx_mps", "vy_mps", "vz_mps"]
        .iter()
        .map(|c| truth.f64(c))
        .collect::<Result<_, _>>()?;
    let (mut vy, mut vy_true) = (Vec::new(), Vec::new());
    let (mut e_fit, mut e_ptv) = (0.0, 0.0);
    let mut n_both = 0usize;
    for (k, j) in join(track, truth)? {
        if !valid[k] || y[k].is_nan() || y[k] > p.max_depth_m {
            continue;
        }
        if fit[1][k].is_finite() {
            vy.push(fit[1][k]);
            vy_true.push(tru[1][j]);
        }
        let err = |v: &[Vec<f64>]| (0..3).map(|a| (v[a][k] - tru[a][j]).powi(2)).sum::<f64>();
        let (ef, ep) = (err(&fit), err(&raw));
        if ef.is_finite() && ep.is_finite() {
            e_fit += ef;
            e_ptv += ep;
            n_both += 1;
        }
    }
    if vy.is_empty() || n_both == 0 {
        return Err(NodeError::new(format!(
            "drop track: no valid frame with a velocity within max_depth_m = {} m",
            p.max_depth_m
        )));
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let r = p.diameter_mm * 1e-3 / 2.0;
    let area = std::f64::consts::PI * r * r;
    let reference = (2.0 * p.mass_g * 1e-3 * p.g_mps2 / (p.rho_air_kg_m3 * area * p.cd)).sqrt();
    let measured = mean(&vy);
    let (rms_fit, rms_ptv) = (
        (e_fit / n_both as f64).sqrt(),
        (e_ptv / n_both as f64).sqrt(),
    );
    let mut out = BTreeMap::new();
    out.insert("terminal_velocity_mps".into(), json!(measured));
    out.insert("terminal_velocity_reference_mps".into(), json!(reference));
    out.insert("terminal_velocity_truth_mps".into(), json!(mean(&vy_true)));
    out.insert(
        "terminal_velocity_dev_pct".into(),
        json!((measured - reference).abs() / reference * 100.0),
    );
    out.insert("terminal_velocity_frames".into(), json!(vy.len()));
    out.insert(
        "velocity_rms_error_mps".into(),
        json!({"ptv": rms_ptv, "fit": rms_fit, "ptv_over_fit": rms_ptv / rms_fit, "frames": n_both}),
    );
    Ok(out)
}

impl NodeKind for ReportValidation {
    fn spec(&self) -> &KindSpec {
        &self.spec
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
            report.extend(position(&track, &truth)?);
        }
        if let Some((track, truth)) = pair("drop_track", "drop_truth")? {
            report.extend(velocity(&p, &track, &truth)?);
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
            let rule = fractions::OutlierRule {
                k: p.iqr_factor,
                scope: p.outlier_scope.clone(),
                enabled: p.outliers == "iqr",
            };
            let literature = plots::parse_literature(&p.literature_cd)?;
            report.extend(fractions::keys(
                &full,
                (!paper.is_empty()).then_some(paper.as_slice()),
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
                    let truth = load_mesh(ctx, &y.artifact)?;
                    let (keys, rows) =
                        geometry::compare(name, &measured, &truth.mesh).map_err(NodeError::new)?;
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
