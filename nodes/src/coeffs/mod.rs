//! Drag and lift coefficients (paper §3, eqs. 9–13): the force balance of one frame
//! (`balance`), the `coeffs.force_balance` kind, one row per frame of the track, and
//! their per-particle and per-fraction statistics (`distributions`).

pub(crate) mod balance;
pub(crate) mod correlations;
pub mod distributions;

use std::collections::BTreeMap;

use polars::prelude::{Column, DataFrame};
use serde::Deserialize;
use serde_json::json;

use dragflow_engine::{KindSpec, NodeContext, NodeError, NodeKind, ParamSpec, ParamType, PortSpec};

use crate::flow::FLOW_AREAS;
use crate::mesh::{GEOMETRY, load_geometry};
use crate::table::{Columns, TABLE_FILE, frame_status_columns};
use crate::track::TRACK;
use balance::{Air, FrameCoefficients, FrameInput, Model, Particle, fitted_acceleration, frame};

/// Artifact type of per-frame coefficients (a table).
pub const COEFFICIENTS: &str = "Coefficients";

/// The `coeffs.force_balance` kind.
pub struct ForceBalance {
    spec: KindSpec,
}

#[derive(Deserialize)]
struct Params {
    model: String,
    air_density_kg_m3: f64,
    air_viscosity_pa_s: f64,
    g_mps2: f64,
    flow_area_sigma_pct: f64,
    accel_half_window_s: f64,
    particle: String,
    fraction: String,
}

impl ForceBalance {
    /// The kind with its spec.
    pub fn new() -> ForceBalance {
        ForceBalance {
            spec: KindSpec {
                name: "coeffs.force_balance".into(),
                version: 3,
                summary: "Drag and lift coefficients per frame from the track, the flow area and the mass".into(),
                doc: "Paper §3 (docs/coefficients.md). Per frame with a velocity (track) and a flow area \
                      (flow.area): alpha_deg = arcsin(|v_y|/|v|) (eq. 9; y is the fall axis), the drag and \
                      lift forces, cd and cl = 2F/(ρ|v|²A_flow) (eqs. 12, 13), re = ρ|v|d_v/μ, and σ of cd \
                      and cl propagated from the track's σ of v_y, the flow area's relative σ \
                      (flow_area_sigma_pct) and, for `full`, the fitted acceleration's standard error. \
                      model = \"paper\": constant velocity, no buoyancy, F_D = m·g·sin α (10), F_L = m·g·cos α \
                      (11). model = \"full\": F_aero = m·a − (m − ρV)·g with a the least-squares slope of the \
                      velocity over the valid frames within ± accel_half_window_s (0.05 s: a tracked velocity's errors drift \
                      over tens of milliseconds, so a narrower window turns them into accelerations, a wider one \
                      smooths away a tumbling particle's real ones); F_D = −F_aero·v̂, F_L = |F_aero − (F_aero·v̂)v̂|. \
                      Mass, volume and d_v come from the geometry (mesh.properties)."
                    .into(),
                inputs: vec![
                    PortSpec::new("track", TRACK, "velocities and σ of v_y (track.stereo)").needs_columns(&[
                        "frame", "valid", "t_s", "vx_mps", "vy_mps", "vz_mps", "sigma_vy_mps",
                    ]),
                    PortSpec::new("flow", FLOW_AREAS, "flow areas (flow.area)")
                        .needs_columns(&["frame", "valid", "flow_area_m2", "ex", "ey", "ez"]),
                    PortSpec::new("geometry", GEOMETRY, "mass, volume, d_v (mesh.properties)"),
                ],
                any_inputs: None,
                outputs: vec![PortSpec::new("coefficients", COEFFICIENTS, "one row per frame")],
                params: vec![
                    ParamSpec::optional(
                        "model",
                        ParamType::Choice(vec!["paper".into(), "full".into()]),
                        json!("paper"),
                        "paper: eqs. 9–13 (constant velocity, no buoyancy); full: m·a − (m − ρV)·g",
                    ),
                    ParamSpec::optional("air_density_kg_m3", ParamType::Float, json!(1.204), "ρ of the air (20 °C, 1013 hPa)")
                        .unit("kg/m³")
                        .range(Some(1e-6), Some(100.0)),
                    ParamSpec::optional("air_viscosity_pa_s", ParamType::Float, json!(1.813e-5), "μ of the air (20 °C)")
                        .unit("Pa·s")
                        .range(Some(1e-9), Some(1.0)),
                    ParamSpec::optional("g_mps2", ParamType::Float, json!(9.81), "gravitational acceleration")
                        .unit("m/s²")
                        .range(Some(0.0), Some(100.0)),
                    ParamSpec::optional(
                        "flow_area_sigma_pct",
                        ParamType::Float,
                        json!(2.0),
                        "relative σ of the flow area (the matching's error on the validation drops is 1–2 %)",
                    )
                    .unit("%")
                    .range(Some(0.0), Some(100.0)),
                    ParamSpec::optional(
                        "accel_half_window_s",
                        ParamType::Float,
                        json!(0.05),
                        "full: the acceleration is the velocity's least-squares slope over the valid frames within this time on either side",
                    )
                    .unit("s")
                    .range(Some(1e-4), Some(100.0)),
                    ParamSpec::optional("particle", ParamType::Str, json!(""), "label of the particle in the `particle` column (coeffs.distributions groups by it)"),
                    ParamSpec::optional("fraction", ParamType::Str, json!(""), "label of its fraction in the `fraction` column (e.g. 3D plastics, foils)"),
                ],
            },
        }
    }
}

impl Default for ForceBalance {
    fn default() -> Self {
        ForceBalance::new()
    }
}

impl NodeKind for ForceBalance {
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
        let model = if p.model == "full" {
            Model::Full
        } else {
            Model::Paper
        };
        let track = Columns::load(ctx, ctx.input("track")?, "track")?;
        let flow = Columns::load(ctx, ctx.input("flow")?, "flow")?;
        let geometry = load_geometry(ctx, ctx.input("geometry")?)?;
        let particle = Particle {
            mass: geometry.mass_kg,
            volume: geometry.volume_m3,
            d_v: geometry.d_v_m,
        };
        if !(particle.mass > 0.0 && particle.volume > 0.0 && particle.d_v > 0.0) {
            return Err(NodeError::new(format!(
                "input `geometry`: mass {} kg, volume {} m³, d_v {} m: all must be positive",
                particle.mass, particle.volume, particle.d_v
            )));
        }
        let air = Air {
            rho: p.air_density_kg_m3,
            mu: p.air_viscosity_pa_s,
            g: p.g_mps2,
        };
        let (frames, valid, t) = (track.i64("frame")?, track.valid()?, track.f64("t_s")?);
        let v = track.vec3(["vx_mps", "vy_mps", "vz_mps"])?;
        let sigma_vy = track.f64("sigma_vy_mps")?;
        let accel = fitted_acceleration(&t, &v, &valid, &sigma_vy, p.accel_half_window_s);
        let (ff, fv, fa) = (flow.i64("frame")?, flow.valid()?, flow.f64("flow_area_m2")?);
        // The flow direction in the body frame travels with the row: the shape
        // correlations need the particle's projections across and along it.
        let fe = flow.vec3(["ex", "ey", "ez"])?;
        let flow_reason = flow
            .df
            .column("reason")
            .ok()
            .and_then(|c| c.str().ok().cloned());
        let by_frame: BTreeMap<i64, usize> = ff.iter().enumerate().map(|(k, f)| (*f, k)).collect();
        let rows: Vec<(i64, Result<FrameCoefficients, String>, usize)> = (0..track.len())
            .map(|k| {
                let out = if !valid[k] {
                    Err("not a valid frame of the track".to_string())
                } else {
                    match by_frame.get(&frames[k]) {
                        None => Err("no flow area for this frame".to_string()),
                        Some(&j) if !fv[j] => Err(format!(
                            "no flow area: {}",
                            flow_reason
                                .as_ref()
                                .and_then(|c| c.get(j))
                                .unwrap_or("not valid")
                        )),
                        Some(&j) => frame(
                            model,
                            &air,
                            &particle,
                            &FrameInput {
                                v: v[k],
                                sigma_vy: sigma_vy[k],
                                a: accel[k],
                                area: fa[j],
                                area_rel_sigma: p.flow_area_sigma_pct / 100.0,
                            },
                        ),
                    }
                };
                (frames[k], out, k)
            })
            .collect();
        let used = rows.iter().filter(|r| r.1.is_ok()).count();
        tracing::info!(
            "coefficients for {used} of {} frames ({})",
            rows.len(),
            p.model
        );
        let f = |name: &str, g: &dyn Fn(&FrameCoefficients) -> f64| {
            Column::new(
                name.into(),
                rows.iter()
                    .map(|r| r.1.as_ref().map_or(f64::NAN, g))
                    .collect::<Vec<f64>>(),
            )
        };
        let area_of = |k: usize| by_frame.get(&frames[k]).map_or(f64::NAN, |&j| fa[j]);
        let dir_of =
            |k: usize, axis: usize| by_frame.get(&frames[k]).map_or(f64::NAN, |&j| fe[j][axis]);
        let acc = |axis: usize| {
            rows.iter()
                .map(|r| match (model, accel[r.2]) {
                    (Model::Full, Some((a, _))) => a[axis],
                    _ => f64::NAN,
                })
                .collect::<Vec<f64>>()
        };
        let mut columns = Vec::from(frame_status_columns(rows.iter().map(|r| {
            (
                r.0,
                r.1.is_ok(),
                r.1.as_ref().err().cloned().unwrap_or_default(),
            )
        })));
        columns.extend([
            Column::new(
                "t_s".into(),
                rows.iter().map(|r| t[r.2]).collect::<Vec<f64>>(),
            ),
            Column::new(
                "speed_mps".into(),
                rows.iter().map(|r| v[r.2].norm()).collect::<Vec<f64>>(),
            ),
            Column::new(
                "vy_mps".into(),
                rows.iter().map(|r| v[r.2].y).collect::<Vec<f64>>(),
            ),
            Column::new(
                "flow_area_m2".into(),
                rows.iter().map(|r| area_of(r.2)).collect::<Vec<f64>>(),
            ),
            Column::new(
                "ex".into(),
                rows.iter().map(|r| dir_of(r.2, 0)).collect::<Vec<f64>>(),
            ),
            Column::new(
                "ey".into(),
                rows.iter().map(|r| dir_of(r.2, 1)).collect::<Vec<f64>>(),
            ),
            Column::new(
                "ez".into(),
                rows.iter().map(|r| dir_of(r.2, 2)).collect::<Vec<f64>>(),
            ),
            f("alpha_deg", &|c| c.alpha_deg),
            f("drag_n", &|c| c.drag_n),
            f("lift_n", &|c| c.lift_n),
            f("cd", &|c| c.cd),
            f("cl", &|c| c.cl),
            f("sigma_cd", &|c| c.sigma_cd),
            f("sigma_cl", &|c| c.sigma_cl),
            f("re", &|c| c.re),
            Column::new("ax_mps2".into(), acc(0)),
            Column::new("ay_mps2".into(), acc(1)),
            Column::new("az_mps2".into(), acc(2)),
            Column::new(
                "model".into(),
                rows.iter()
                    .map(|_| p.model.clone())
                    .collect::<Vec<String>>(),
            ),
            Column::new("particle".into(), vec![p.particle.clone(); rows.len()]),
            Column::new("fraction".into(), vec![p.fraction.clone(); rows.len()]),
        ]);
        let mut table = DataFrame::new_infer_height(columns)
            .map_err(|e| NodeError::new(format!("coefficients table: {e}")))?;
        crate::types::write_typed_table(
            COEFFICIENTS,
            &mut table,
            &ctx.out_dir("coefficients")?.join(TABLE_FILE),
        )
    }
}
