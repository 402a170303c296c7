//! `report.plots`: the study's figures (paper Figs. 11, 12, 14 and 17) as SVG and PNG,
//! from the distributions and, for the c_D along a track, one particle's coefficients.

use serde::{Deserialize, Serialize};
use serde_json::json;

use dragflow_engine::{KindSpec, NodeContext, NodeError, NodeKind, ParamSpec, ParamType, PortSpec};

use crate::coeffs::COEFFICIENTS;
use crate::coeffs::distributions::DISTRIBUTIONS;
use crate::table::Columns;
use dragflow_plot::charts::{self, Bar, BoxStat, HistPanel, Series};
use dragflow_plot::png::svg_to_png;

/// Artifact type of a set of plots.
pub const PLOTS: &str = "Plots";
/// The index of a plots artifact.
pub const PLOTS_INDEX: &str = "plots.json";

/// One plot of the index.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PlotEntry {
    /// File stem (`cd_histograms`).
    pub name: String,
    /// Title.
    pub title: String,
    /// What it shows and where its numbers come from.
    pub caption: String,
    /// The SVG file.
    pub svg: String,
    /// The PNG file.
    pub png: String,
}

/// The `report.plots` kind.
pub struct ReportPlots {
    spec: KindSpec,
}

#[derive(Deserialize)]
struct Params {
    model_fraction: String,
    literature_cd: Vec<String>,
    track_particle: String,
    png_scale: f64,
}

/// A named literature value range (low, high; equal for a single value).
pub type Literature = Vec<(String, (f64, f64))>;

/// The model particles' literature c_D (Hoerner 1965: sphere, subcritical; cube, edge-on
/// to face-on; cylinder, along its axis to broadside), as `literature_cd` takes them.
pub fn default_literature_cd() -> serde_json::Value {
    json!(["sphere=0.47", "cube=0.80..1.05", "cylinder=0.82..1.20"])
}

/// A literature value `name=0.47` or range `name=0.80..1.05`.
pub fn parse_literature(entries: &[String]) -> Result<Literature, NodeError> {
    entries
        .iter()
        .map(|e| {
            let bad = || {
                NodeError::new(format!(
                    "literature_cd: `{e}` is not NAME=VALUE or NAME=LOW..HIGH"
                ))
            };
            let (name, v) = e.split_once('=').ok_or_else(bad)?;
            let num = |s: &str| s.trim().parse::<f64>().ok().filter(|x| x.is_finite());
            let range = match v.split_once("..") {
                Some((a, b)) => (num(a).ok_or_else(bad)?, num(b).ok_or_else(bad)?),
                None => {
                    let x = num(v).ok_or_else(bad)?;
                    (x, x)
                }
            };
            if range.1 < range.0 {
                return Err(bad());
            }
            Ok((name.trim().to_string(), range))
        })
        .collect()
}

impl ReportPlots {
    /// The kind with its spec.
    pub fn new() -> ReportPlots {
        ReportPlots {
            spec: KindSpec {
                name: "report.plots".into(),
                version: 1,
                summary: "The study's figures (paper Figs. 11, 12, 14, 17) as SVG and PNG".into(),
                doc: "From coeffs.distributions: per-fraction histograms of c_D and c_L (Fig. 17, the \
                      histogram bins of the distributions), box plots of c_D of the particles of \
                      model_fraction with literature values (Fig. 12; quartiles, whiskers at the extremes of \
                      the rows the quartile rule keeps, the mean as a dot), mean v_y per fraction with ± one \
                      standard deviation (Fig. 14); from the coefficient tables, c_D along the track of \
                      track_particle with its ± σ band (Fig. 11). Text is drawn as outlines of the bundled \
                      DejaVu Sans, so no system font is used and the SVG and PNG look the same everywhere. \
                      plots.json lists the plots with titles and captions."
                    .into(),
                inputs: vec![
                    PortSpec::new("distributions", DISTRIBUTIONS, "coeffs.distributions"),
                    PortSpec::new("coefficients", COEFFICIENTS, "per-drop coefficients (coeffs.force_balance), for Fig. 11")
                        .many()
                        .optional(),
                ],
                any_inputs: None,
                outputs: vec![PortSpec::new("plots", PLOTS, "NAME.svg, NAME.png and plots.json")],
                params: vec![
                    ParamSpec::optional("model_fraction", ParamType::Str, json!("model"), "the fraction of the model particles (box plots; left out of the fraction figures)"),
                    ParamSpec::optional(
                        "literature_cd",
                        ParamType::List(Box::new(ParamType::Str)),
                        default_literature_cd(),
                        "literature c_D of model particles, NAME=VALUE or NAME=LOW..HIGH (Hoerner 1965: sphere, \
                         subcritical; cube, edge-on to face-on; cylinder, along its axis to broadside)",
                    ),
                    ParamSpec::optional("track_particle", ParamType::Str, json!("sphere"), "the particle whose c_D along the track is drawn (Fig. 11)"),
                    ParamSpec::optional("png_scale", ParamType::Float, json!(2.0), "PNG pixels per SVG pixel")
                        .range(Some(0.25), Some(8.0)),
                ],
            },
        }
    }
}

impl Default for ReportPlots {
    fn default() -> Self {
        ReportPlots::new()
    }
}

/// The histogram panels of `metric`, one per fraction except `skip`.
fn hist_panels(h: &Columns, metric: &str, skip: &str) -> Result<Vec<HistPanel>, NodeError> {
    let (fr, me) = (h.strs("fraction")?, h.strs("metric")?);
    let (lo, hi, n) = (h.f64("bin_lo")?, h.f64("bin_hi")?, h.f64("count")?);
    let mut panels: Vec<HistPanel> = Vec::new();
    for k in 0..h.len() {
        if me[k] != metric || fr[k] == skip {
            continue;
        }
        if panels.last().is_none_or(|p| p.name != fr[k]) {
            panels.push(HistPanel {
                name: fr[k].clone(),
                edges: vec![lo[k]],
                counts: vec![],
            });
        }
        if let Some(p) = panels.last_mut() {
            p.edges.push(hi[k]);
            p.counts.push(n[k]);
        }
    }
    Ok(panels)
}

impl NodeKind for ReportPlots {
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
        let literature = parse_literature(&p.literature_cd)?;
        let dist = ctx.input("distributions")?.clone();
        let hist = Columns::load_file(ctx, &dist, "histograms.parquet", "distributions")?;
        let parts = Columns::load_file(ctx, &dist, "particles.parquet", "distributions")?;
        let fracs = Columns::load_file(ctx, &dist, "fractions.parquet", "distributions")?;
        let mut plots: Vec<(PlotEntry, String)> = Vec::new();
        let mut add = |name: &str, title: &str, caption: String, svg: String| {
            plots.push((
                PlotEntry {
                    name: name.into(),
                    title: title.into(),
                    caption,
                    svg: format!("{name}.svg"),
                    png: format!("{name}.png"),
                },
                svg,
            ));
        };

        for (metric, label, fig) in [("cd", "c_D", "c_D"), ("cl", "c_L", "c_L")] {
            let panels = hist_panels(&hist, metric, &p.model_fraction)?;
            if panels.is_empty() {
                continue;
            }
            let title = format!("{fig} per fraction (Fig. 17)");
            add(
                &format!("{metric}_histograms"),
                &title,
                format!(
                    "Share of each fraction's frames per {label} bin, outliers of the quartile rule left out \
                     (coeffs.distributions histograms.parquet)."
                ),
                charts::histograms(&title, label, &panels),
            );
        }

        let (pf, pp) = (parts.strs("fraction")?, parts.strs("particle")?);
        let col = |c: &str| parts.f64(c);
        let (mn, q1, md, q3, mx, me) = (
            col("cd_min")?,
            col("cd_q1")?,
            col("cd_median")?,
            col("cd_q3")?,
            col("cd_max")?,
            col("cd_mean")?,
        );
        let boxes: Vec<BoxStat> = (0..parts.len())
            .filter(|&k| pf[k] == p.model_fraction)
            .map(|k| BoxStat {
                name: pp[k].clone(),
                min: mn[k],
                q1: q1[k],
                median: md[k],
                q3: q3[k],
                max: mx[k],
                mean: me[k],
                literature: literature
                    .iter()
                    .find(|(n, _)| *n == pp[k])
                    .map(|(_, r)| *r),
            })
            .collect();
        if !boxes.is_empty() {
            let title = "c_D of the model particles (Fig. 12)";
            add(
                "model_cd_boxes",
                title,
                "Quartiles and median of c_D per model particle, whiskers at the extremes of the frames \
                 kept by the quartile rule, the mean as a dot; beside each box the literature value or \
                 range (literature_cd)."
                    .into(),
                charts::boxes(title, "c_D", &boxes),
            );
        }

        let (ff, fm, fs, fnn) = (
            fracs.strs("fraction")?,
            fracs.f64("vy_mps_mean")?,
            fracs.f64("vy_mps_std")?,
            fracs.f64("n")?,
        );
        let bars: Vec<Bar> = (0..fracs.len())
            .filter(|&k| ff[k] != p.model_fraction)
            .map(|k| Bar {
                name: ff[k].clone(),
                mean: fm[k],
                std: fs[k],
                count: fnn[k] as i64,
            })
            .collect();
        if !bars.is_empty() {
            let title = "Mean fall velocity per fraction (Fig. 14)";
            add(
                "vy_fractions",
                title,
                "Mean v_y (along the fall axis) of each fraction's frames with ± one standard deviation \
                 (coeffs.distributions fractions.parquet)."
                    .into(),
                charts::bars(title, "v_y (m/s)", &bars),
            );
        }

        // Fig. 11: the first coefficient table of track_particle.
        for input in ctx.inputs_at("coefficients").to_vec() {
            let t = Columns::load(ctx, &input.artifact, "coefficients")?;
            let names = t.strs("particle").unwrap_or_default();
            let of_particle = names.first().is_some_and(|n| *n == p.track_particle)
                || (names.iter().all(String::is_empty)
                    && input.item.as_deref() == Some(p.track_particle.as_str()));
            if !of_particle {
                continue;
            }
            let (valid, ts, cd, sd) = (t.valid()?, t.f64("t_s")?, t.f64("cd")?, t.f64("sigma_cd")?);
            let points: Vec<(f64, f64, f64)> = (0..t.len())
                .filter(|&k| valid[k] && cd[k].is_finite())
                .map(|k| (ts[k], cd[k], sd[k]))
                .collect();
            if points.is_empty() {
                break;
            }
            let mean = points.iter().map(|q| q.1).sum::<f64>() / points.len() as f64;
            let mut references = vec![(mean, format!("mean {mean:.3} ({} frames)", points.len()))];
            if let Some((_, (lo, hi))) = literature.iter().find(|(n, _)| *n == p.track_particle)
                && lo == hi
            {
                references.push((*lo, format!("literature {lo:.2}")));
            }
            let title = format!("c_D along the track of {} (Fig. 11)", p.track_particle);
            add(
                "track_cd",
                &title,
                "c_D per frame of one drop with the ± σ band propagated from the velocity and the flow \
                 area (coeffs.force_balance), its mean and the literature value."
                    .into(),
                charts::series(&title, "t (s)", "c_D", &Series { points, references }),
            );
            break;
        }

        let dir = ctx.out_dir("plots")?;
        let write = |name: &str, bytes: &[u8]| {
            std::fs::write(dir.join(name), bytes)
                .map_err(|e| NodeError::new(format!("writing {name}: {e}")))
        };
        let mut index = Vec::new();
        for (entry, svg) in plots {
            write(&entry.svg, svg.as_bytes())?;
            let png = svg_to_png(&svg, p.png_scale as f32).map_err(NodeError::new)?;
            write(&entry.png, &png)?;
            index.push(entry);
        }
        let json = serde_json::to_vec_pretty(&index)
            .map_err(|e| NodeError::new(format!("{PLOTS_INDEX}: {e}")))?;
        write(PLOTS_INDEX, &json)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn literature_values_and_ranges_parse() {
        let l = parse_literature(&["sphere=0.47".into(), "cube = 0.80..1.05".into()]).unwrap();
        assert_eq!(l[0], ("sphere".into(), (0.47, 0.47)));
        assert_eq!(l[1], ("cube".into(), (0.80, 1.05)));
        for bad in ["sphere", "x=a", "x=1..", "x=2..1", "x=nan"] {
            assert!(parse_literature(&[bad.into()]).is_err(), "{bad}");
        }
    }
}
