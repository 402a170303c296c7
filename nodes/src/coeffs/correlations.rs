//! Drag correlations for non-spherical particles beside the measured drag: Haider &
//! Levenspiel (1989), Ganser (1993) and Hölzer & Sommerfeld (2008), evaluated per frame
//! at the measured Reynolds number with the particle's shape seen along that frame's flow
//! direction, and converted to the projected-area basis the measurement uses.
//!
//! The correlations give c_D on the reference area of the volume-equivalent sphere,
//! A_v = π d_v² / 4; the measurement divides by the flow area A⊥ (the silhouette along the
//! flow), so c_D,A = c_D,dv · A_v / A⊥ = c_D,dv · φ⊥ (φ⊥: crosswise sphericity).

use polars::prelude::{Column, DataFrame};
use rayon::prelude::*;
use serde::Deserialize;
use serde_json::json;

use dragflow_engine::{KindSpec, NodeContext, NodeError, NodeKind, ParamSpec, ParamType, PortSpec};
use nalgebra::Vector3;

use super::COEFFICIENTS;
use crate::matching::{load_bank, load_body, simplified_like_bank};
use crate::mesh::{GEOMETRY, MESH, load_geometry};
use crate::render::{AreaBuffers, SilhouetteBody, VIEW_BANK};
use crate::table::{Columns, write_csv, write_table};

/// Artifact type of the correlation tables (`frames` and `summary`, Parquet and CSV).
pub const CORRELATIONS: &str = "Correlations";

/// The shape of a particle as the correlations see it for one flow direction.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Shape {
    /// Sphericity ψ: surface of the volume-equivalent sphere over the particle's surface.
    pub sphericity: f64,
    /// Crosswise sphericity φ⊥ = A_v / A⊥ (A⊥: projected area along the flow).
    pub crosswise: f64,
    /// Lengthwise sphericity φ∥ = A_v / (S/2 − Ā∥) (Ā∥: mean projected area over the
    /// directions perpendicular to the flow, S: surface area).
    pub lengthwise: f64,
}

impl Shape {
    /// The shape of a sphere (every sphericity 1), for the tests against the spheres'
    /// published values.
    #[cfg(test)]
    pub const SPHERE: Shape = Shape {
        sphericity: 1.0,
        crosswise: 1.0,
        lengthwise: 1.0,
    };

    /// The shape from the mass properties and two projected areas: `d_v` (m), surface
    /// `area` (m²), sphericity ψ, the flow area `a_cross` and the mean lengthwise
    /// projection `a_long` (m²).
    pub fn from_areas(d_v: f64, area: f64, sphericity: f64, a_cross: f64, a_long: f64) -> Shape {
        let a_v = std::f64::consts::PI * d_v * d_v / 4.0;
        let long = area / 2.0 - a_long;
        Shape {
            sphericity,
            crosswise: a_v / a_cross,
            lengthwise: if long > 0.0 { a_v / long } else { f64::NAN },
        }
    }
}

/// Haider & Levenspiel (1989), eq. 10: c_D on the volume-equivalent sphere's cross
/// section from the sphericity alone; Re with d_v.
pub fn haider_levenspiel(re: f64, s: &Shape) -> f64 {
    let p = s.sphericity;
    let a = (2.3288 - 6.4581 * p + 2.4486 * p * p).exp();
    let b = 0.0964 + 0.5565 * p;
    let c = (4.905 - 13.8944 * p + 18.4222 * p * p - 10.2599 * p * p * p).exp();
    let d = (1.4681 + 12.2584 * p - 20.7322 * p * p + 15.8855 * p * p * p).exp();
    24.0 / re * (1.0 + a * re.powf(b)) + c / (1.0 + d / re)
}

/// Ganser (1993), eq. 18 with the Stokes factor of an isometric particle,
/// K₁ = (d_n / (3 d_v) + ⅔ ψ^−½)^−1, d_n / d_v = φ⊥^−½ (d_n: the diameter of the
/// circle of the projected area), and the Newton factor K₂ = 10^(1.8148 (−log ψ)^0.5743);
/// no wall correction. c_D on the volume-equivalent sphere's cross section; Re with d_v.
pub fn ganser(re: f64, s: &Shape) -> f64 {
    let dn_dv = s.crosswise.powf(-0.5);
    let k1 = 1.0 / (dn_dv / 3.0 + 2.0 / 3.0 * s.sphericity.powf(-0.5));
    let k2 = 10f64.powf(1.8148 * (-s.sphericity.log10()).max(0.0).powf(0.5743));
    let r = re * k1 * k2;
    24.0 / (re * k1) * (1.0 + 0.1118 * r.powf(0.6567)) + 0.4305 * k2 / (1.0 + 3305.0 / r)
}

/// Hölzer & Sommerfeld (2008), eq. 14: c_D on the volume-equivalent sphere's cross
/// section from ψ, φ⊥ and φ∥; Re with d_v.
pub fn holzer_sommerfeld(re: f64, s: &Shape) -> f64 {
    8.0 / re / s.lengthwise.sqrt()
        + 16.0 / re / s.sphericity.sqrt()
        + 3.0 / re.sqrt() / s.sphericity.powf(0.75)
        + 0.42 * 10f64.powf(0.4 * (-s.sphericity.log10()).max(0.0).powf(0.2)) / s.crosswise
}

/// The three correlations' c_D on the projected-area basis (× φ⊥), in the order of
/// [`CORRELATION_NAMES`].
pub fn predicted_on_flow_area(re: f64, s: &Shape) -> [f64; 3] {
    [
        haider_levenspiel(re, s) * s.crosswise,
        ganser(re, s) * s.crosswise,
        holzer_sommerfeld(re, s) * s.crosswise,
    ]
}

/// Column suffixes of the correlations.
pub const CORRELATION_NAMES: [&str; 3] = ["haider_levenspiel", "ganser", "holzer_sommerfeld"];

/// Directions perpendicular to unit `e`: `n` of them, half a turn, midpoints (a
/// projection along d and along −d is the same).
pub fn perpendicular_directions(e: &Vector3<f64>, n: usize) -> Vec<Vector3<f64>> {
    let helper = if e.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let u = e.cross(&helper).normalize();
    let w = e.cross(&u);
    (0..n)
        .map(|k| {
            let t = std::f64::consts::PI * (k as f64 + 0.5) / n as f64;
            u * t.cos() + w * t.sin()
        })
        .collect()
}

/// Mean projected area of `body` over `n` directions perpendicular to `e` (m²).
pub fn mean_lengthwise_area(
    body: &SilhouetteBody,
    e: &Vector3<f64>,
    n: usize,
    grid: usize,
    buf: &mut AreaBuffers,
) -> f64 {
    let dirs = perpendicular_directions(e, n);
    dirs.iter()
        .map(|d| body.projected_area(d, grid, buf))
        .sum::<f64>()
        / n as f64
}

/// The median of the finite values (NaN when there are none).
fn median(values: impl Iterator<Item = f64>) -> f64 {
    crate::stats::median(values).unwrap_or(f64::NAN)
}

/// The mean of the finite values (NaN when there are none).
fn mean(values: impl Iterator<Item = f64>) -> f64 {
    crate::stats::mean(values).unwrap_or(f64::NAN)
}

/// The `coeffs.correlations` kind.
pub struct Correlations {
    spec: KindSpec,
}

#[derive(Deserialize)]
struct Params {
    lengthwise_views: usize,
    area_grid: usize,
}

impl Correlations {
    /// The kind with its spec.
    pub fn new() -> Correlations {
        Correlations {
            spec: KindSpec {
                name: "coeffs.correlations".into(),
                version: 1,
                summary: "c_D of the particle by Haider–Levenspiel, Ganser and Hölzer–Sommerfeld beside the measured one".into(),
                doc: "Per valid frame of the particle's coefficient tables (coeffs.force_balance, one per drop): \
                      the crosswise sphericity φ⊥ = A_v/A_flow (A_v = π d_v²/4, A_flow the frame's flow area), the \
                      lengthwise sphericity φ∥ = A_v/(S/2 − Ā∥) with Ā∥ the mean silhouette area over \
                      lengthwise_views directions perpendicular to the frame's flow direction (exact silhouettes \
                      of the mesh, or of the view bank's simplified copy when `views` is connected), the \
                      sphericity ψ from the geometry, and c_D by Haider & Levenspiel (1989, ψ), Ganser (1993, ψ and \
                      φ⊥, isometric Stokes factor) and Hölzer & Sommerfeld (2008, ψ, φ⊥, φ∥) at the frame's Re \
                      (d_v), converted to the flow-area basis the measurement uses: c_D,A = c_D,dv · φ⊥. Outputs \
                      `frames` (one row per frame) and `summary` (one row: medians and means of measured and \
                      predicted c_D, the deviation of each correlation's median from the measured median)."
                    .into(),
                inputs: vec![
                    PortSpec::new("coefficients", COEFFICIENTS, "the particle's drops (coeffs.force_balance)").many(),
                    PortSpec::new("mesh", MESH, "the particle's metric mesh (as for flow.area)"),
                    PortSpec::new("geometry", GEOMETRY, "d_v, surface area, sphericity (mesh.properties)"),
                    PortSpec::new("views", VIEW_BANK, "the mesh's view bank: draw its simplified copy (faster for reconstructed meshes)").optional(),
                ],
                any_inputs: None,
                outputs: vec![PortSpec::new(
                    "correlations",
                    CORRELATIONS,
                    "frames.parquet/.csv and summary.parquet/.csv",
                )],
                params: vec![
                    ParamSpec::optional("lengthwise_views", ParamType::Int, json!(12), "directions perpendicular to the flow averaged for Ā∥")
                        .range(Some(2.0), Some(720.0)),
                    ParamSpec::optional("area_grid", ParamType::Int, json!(512), "samples per side of each silhouette")
                        .range(Some(64.0), Some(8192.0)),
                ],
            },
        }
    }
}

impl Default for Correlations {
    fn default() -> Self {
        Correlations::new()
    }
}

/// One frame's measured and predicted values.
struct FrameRow {
    particle: String,
    fraction: String,
    drop: String,
    frame: i64,
    re: f64,
    cd: f64,
    shape: Shape,
    predicted: [f64; 3],
}

impl NodeKind for Correlations {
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
        let geometry = load_geometry(ctx, ctx.input("geometry")?)?;
        let (full, _) = load_body(ctx, ctx.input("mesh")?)?;
        let body = match ctx.inputs_at("views").first().map(|i| i.artifact.clone()) {
            Some(a) => {
                let bank = load_bank(ctx, &a, &full)?;
                simplified_like_bank(&full, &bank).unwrap_or(full)
            }
            None => full,
        };
        if !(geometry.d_v_m > 0.0 && geometry.area_m2 > 0.0 && geometry.sphericity > 0.0) {
            return Err(NodeError::new(format!(
                "input `geometry`: d_v {} m, area {} m², sphericity {}: all must be positive",
                geometry.d_v_m, geometry.area_m2, geometry.sphericity
            )));
        }
        let inputs = ctx.inputs_at("coefficients").to_vec();
        if inputs.is_empty() {
            return Err(NodeError::new(
                "connect at least one coefficient table to `coefficients`",
            ));
        }
        // The frames to evaluate: valid rows with a Reynolds number, a flow area and a
        // flow direction, labelled by particle, fraction and drop.
        let mut todo = Vec::new();
        for (k, input) in inputs.iter().enumerate() {
            let t = Columns::load(ctx, &input.artifact, "coefficients")?;
            let drop = input.item.clone().unwrap_or_else(|| format!("input {k}"));
            let text = |name: &str| -> Vec<String> {
                let col = t.df.column(name).ok().and_then(|c| c.str().ok().cloned());
                (0..t.len())
                    .map(|r| {
                        col.as_ref()
                            .and_then(|c| c.get(r))
                            .unwrap_or_default()
                            .to_string()
                    })
                    .collect()
            };
            let (particle, fraction) = (text("particle"), text("fraction"));
            let (frames, valid) = (t.i64("frame")?, t.valid()?);
            let (re, cd, area) = (t.f64("re")?, t.f64("cd")?, t.f64("flow_area_m2")?);
            let e = t.vec3(["ex", "ey", "ez"]).map_err(|err| {
                NodeError::new(format!(
                    "{err} (coefficient tables from coeffs.force_balance version 2 carry the flow direction)"
                ))
            })?;
            for r in 0..t.len() {
                let finite = re[r].is_finite()
                    && cd[r].is_finite()
                    && area[r] > 0.0
                    && e[r].iter().all(|c| c.is_finite());
                if valid[r] && finite && e[r].norm() > 0.5 {
                    todo.push((
                        particle[r].clone(),
                        fraction[r].clone(),
                        drop.clone(),
                        frames[r],
                        re[r],
                        cd[r],
                        area[r],
                        e[r].normalize(),
                    ));
                }
            }
        }
        let rows: Vec<FrameRow> = todo
            .into_par_iter()
            .map_init(
                AreaBuffers::default,
                |buf, (particle, fraction, drop, frame, re, cd, area, e)| {
                    let a_long =
                        mean_lengthwise_area(&body, &e, p.lengthwise_views, p.area_grid, buf);
                    let shape = Shape::from_areas(
                        geometry.d_v_m,
                        geometry.area_m2,
                        geometry.sphericity,
                        area,
                        a_long,
                    );
                    FrameRow {
                        particle,
                        fraction,
                        drop,
                        frame,
                        re,
                        cd,
                        shape,
                        predicted: predicted_on_flow_area(re, &shape),
                    }
                },
            )
            .collect();
        tracing::info!("correlations for {} frames", rows.len());

        let f = |name: &str, g: &dyn Fn(&FrameRow) -> f64| {
            Column::new(name.into(), rows.iter().map(g).collect::<Vec<f64>>())
        };
        let s = |name: &str, g: &dyn Fn(&FrameRow) -> String| {
            Column::new(name.into(), rows.iter().map(g).collect::<Vec<String>>())
        };
        let mut cols = vec![
            s("particle", &|r| r.particle.clone()),
            s("fraction", &|r| r.fraction.clone()),
            s("drop", &|r| r.drop.clone()),
            Column::new(
                "frame".into(),
                rows.iter().map(|r| r.frame).collect::<Vec<i64>>(),
            ),
            f("re", &|r| r.re),
            f("phi_perp", &|r| r.shape.crosswise),
            f("phi_par", &|r| r.shape.lengthwise),
            f("cd", &|r| r.cd),
        ];
        for (k, name) in CORRELATION_NAMES.iter().enumerate() {
            cols.push(f(&format!("cd_{name}"), &|r| r.predicted[k]));
        }
        let mut frames = DataFrame::new_infer_height(cols)
            .map_err(|e| NodeError::new(format!("correlation frames: {e}")))?;

        let first = |g: &dyn Fn(&FrameRow) -> String| rows.first().map(g).unwrap_or_default();
        let cd_median = median(rows.iter().map(|r| r.cd));
        let one = |name: &str, v: f64| Column::new(name.into(), vec![v]);
        let mut cols = vec![
            Column::new("particle".into(), vec![first(&|r| r.particle.clone())]),
            Column::new("fraction".into(), vec![first(&|r| r.fraction.clone())]),
            Column::new("frames".into(), vec![rows.len() as i64]),
            one("sphericity", geometry.sphericity),
            one("d_v_m", geometry.d_v_m),
            one("re_median", median(rows.iter().map(|r| r.re))),
            one(
                "phi_perp_median",
                median(rows.iter().map(|r| r.shape.crosswise)),
            ),
            one(
                "phi_par_median",
                median(rows.iter().map(|r| r.shape.lengthwise)),
            ),
            one("cd_median", cd_median),
            one("cd_mean", mean(rows.iter().map(|r| r.cd))),
        ];
        for (k, name) in CORRELATION_NAMES.iter().enumerate() {
            let m = median(rows.iter().map(|r| r.predicted[k]));
            cols.push(one(&format!("cd_{name}_median"), m));
            cols.push(one(
                &format!("cd_{name}_mean"),
                mean(rows.iter().map(|r| r.predicted[k])),
            ));
            cols.push(one(
                &format!("cd_{name}_dev_pct"),
                100.0 * (m - cd_median) / cd_median,
            ));
        }
        let mut summary = DataFrame::new_infer_height(cols)
            .map_err(|e| NodeError::new(format!("correlation summary: {e}")))?;
        let dir = ctx.out_dir("correlations")?;
        for (name, df) in [("frames", &mut frames), ("summary", &mut summary)] {
            write_table(df, &dir.join(format!("{name}.parquet")))?;
            write_csv(df, &dir.join(format!("{name}.csv")))?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::shapes;

    fn rel(a: f64, b: f64) -> f64 {
        (a - b).abs() / b.abs()
    }

    #[test]
    fn sphere_values_of_the_three_correlations() {
        // Closed forms at ψ = φ⊥ = φ∥ = 1.
        for re in [1.0f64, 10.0, 100.0, 1e3, 1e4, 5e4] {
            let hs = 24.0 / re + 3.0 / re.sqrt() + 0.42;
            assert!(rel(holzer_sommerfeld(re, &Shape::SPHERE), hs) < 1e-12);
            let g = 24.0 / re * (1.0 + 0.1118 * re.powf(0.6567)) + 0.4305 / (1.0 + 3305.0 / re);
            assert!(rel(ganser(re, &Shape::SPHERE), g) < 1e-12);
        }
        // The standard drag curve of a sphere (Clift, Grace & Weber's table): how far
        // each correlation lies from it at Re = 1e2 … 1e4 (Haider–Levenspiel fitted
        // spheres closely; Hölzer–Sommerfeld and Ganser trade the sphere for shapes).
        for (re, cd) in [(100.0f64, 1.09), (1e3, 0.471), (1e4, 0.408)] {
            assert!(
                rel(haider_levenspiel(re, &Shape::SPHERE), cd) < 0.09,
                "HL {re}"
            );
            assert!(
                rel(holzer_sommerfeld(re, &Shape::SPHERE), cd) < 0.15,
                "HS {re}"
            );
        }
        assert!(rel(ganser(1e4, &Shape::SPHERE), 0.408) < 0.1);
        // In Stokes flow every one tends to 24/Re.
        let re: f64 = 1e-4;
        for c in [haider_levenspiel, ganser, holzer_sommerfeld] {
            assert!(rel(c(re, &Shape::SPHERE), 24.0 / re) < 0.01);
        }
    }

    #[test]
    fn non_spherical_particles_drag_more_and_the_area_basis_converts() {
        let cube = Shape {
            sphericity: std::f64::consts::PI.cbrt() * 6f64.powf(2.0 / 3.0) / 6.0,
            crosswise: 1.209,
            lengthwise: 0.70,
        };
        assert!(rel(cube.sphericity, 0.806) < 1e-3);
        for re in [1e3f64, 1e4, 3e4] {
            for c in [haider_levenspiel, ganser, holzer_sommerfeld] {
                assert!(c(re, &cube) > c(re, &Shape::SPHERE));
            }
            let [h, g, s] = predicted_on_flow_area(re, &cube);
            assert!(rel(h, haider_levenspiel(re, &cube) * 1.209) < 1e-12);
            assert!(rel(g, ganser(re, &cube) * 1.209) < 1e-12);
            assert!(rel(s, holzer_sommerfeld(re, &cube) * 1.209) < 1e-12);
        }
    }

    #[test]
    fn sphericities_of_a_cube_along_a_face_normal_are_the_closed_forms() {
        let a = 0.02;
        let mesh = shapes::cuboid(a, a, a);
        let body = SilhouetteBody::new(&mesh).unwrap();
        let mut buf = AreaBuffers::default();
        let e = Vector3::z();
        let cross = body.projected_area(&e, 1024, &mut buf);
        assert!(rel(cross, a * a) < 0.005, "{cross}");
        // Perpendicular projections a²(|cos θ| + |sin θ|) average to a² · 4/π.
        let long = mean_lengthwise_area(&body, &e, 24, 1024, &mut buf);
        assert!(
            rel(long, a * a * 4.0 / std::f64::consts::PI) < 0.005,
            "{long}"
        );
        let d_v = (6.0 * a * a * a / std::f64::consts::PI).cbrt();
        let s = Shape::from_areas(d_v, 6.0 * a * a, 0.806, cross, long);
        let a_v = std::f64::consts::PI * d_v * d_v / 4.0;
        assert!(rel(s.crosswise, a_v / (a * a)) < 0.01, "{s:?}");
        assert!(
            rel(
                s.lengthwise,
                a_v / (3.0 * a * a - 4.0 * a * a / std::f64::consts::PI)
            ) < 0.01
        );
        assert!(
            rel(s.crosswise, 1.209) < 0.01 && rel(s.lengthwise, 0.700) < 0.01,
            "{s:?}"
        );
        // A sphere's three sphericities are 1.
        let ball = shapes::sphere(0.03, 5);
        let body = SilhouetteBody::new(&ball).unwrap();
        let e = Vector3::new(0.3, -0.5, 0.8).normalize();
        let vi = ball.volume_integrals();
        let d_v = (6.0 * vi.volume / std::f64::consts::PI).cbrt();
        let s = Shape::from_areas(
            d_v,
            ball.area(),
            1.0,
            body.projected_area(&e, 1024, &mut buf),
            mean_lengthwise_area(&body, &e, 12, 1024, &mut buf),
        );
        assert!(
            rel(s.crosswise, 1.0) < 0.01 && rel(s.lengthwise, 1.0) < 0.02,
            "{s:?}"
        );
    }

    #[test]
    fn perpendicular_directions_are_unit_and_perpendicular() {
        let e = Vector3::new(0.95, 0.1, -0.3).normalize();
        let d = perpendicular_directions(&e, 7);
        assert_eq!(d.len(), 7);
        for v in &d {
            assert!((v.norm() - 1.0).abs() < 1e-12 && v.dot(&e).abs() < 1e-12);
        }
    }
}
