//! `report.html`: one self-contained page per run: the per-fraction and per-particle
//! statistics, the correlations beside the measured drag, the plots (PNG inside the page),
//! the validation figures when connected, and the provenance (program and kind versions,
//! the content hash of every input).

use std::fmt::Write;

use serde::Deserialize;
use serde_json::{Value, json};

use dragflow_engine::{
    Artifact, KindSpec, NodeContext, NodeError, NodeKind, ParamSpec, ParamType, PortSpec,
};

use super::plots::{PLOTS, PLOTS_INDEX, PlotEntry};
use super::{REPORT, VALIDATION_FILE};
use crate::coeffs::correlations::{CORRELATION_NAMES, CORRELATIONS};
use crate::coeffs::distributions::DISTRIBUTIONS;
use crate::table::Columns;

/// Artifact type of the HTML report.
pub const HTML_REPORT: &str = "HtmlReport";
/// Its file.
pub const HTML_FILE: &str = "report.html";

/// Standard base64 (RFC 4648, with padding).
pub fn base64(bytes: &[u8]) -> String {
    const A: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut out = String::with_capacity(bytes.len().div_ceil(3) * 4);
    for c in bytes.chunks(3) {
        let n = (c[0] as u32) << 16
            | (*c.get(1).unwrap_or(&0) as u32) << 8
            | *c.get(2).unwrap_or(&0) as u32;
        out.push(A[(n >> 18) as usize & 63] as char);
        out.push(A[(n >> 12) as usize & 63] as char);
        out.push(if c.len() > 1 {
            A[(n >> 6) as usize & 63] as char
        } else {
            '='
        });
        out.push(if c.len() > 2 {
            A[n as usize & 63] as char
        } else {
            '='
        });
    }
    out
}

/// `s` with the HTML special characters escaped.
pub fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// A number for a table cell: significant digits, NaN as a dash.
pub(crate) fn num(v: f64, digits: usize) -> String {
    if !v.is_finite() {
        return "–".into();
    }
    if v != 0.0 && (v.abs() >= 1e5 || v.abs() < 1e-3) {
        return format!("{v:.*e}", digits.saturating_sub(1));
    }
    // Decimals for `digits` significant digits (none dropped left of the point).
    let lead = v.abs().log10().floor() as i64;
    let decimals = (digits as i64 - 1 - lead).max(0) as usize;
    format!("{v:.decimals$}")
}

/// An HTML table from a header and rows of cells (cells are escaped).
pub(crate) fn table(head: &[&str], rows: &[Vec<String>]) -> String {
    let mut s = String::from("<table>\n<thead><tr>");
    for h in head {
        let _ = write!(s, "<th>{}</th>", esc(h));
    }
    s.push_str("</tr></thead>\n<tbody>\n");
    for r in rows {
        s.push_str("<tr>");
        for c in r {
            let _ = write!(s, "<td>{}</td>", esc(c));
        }
        s.push_str("</tr>\n");
    }
    s.push_str("</tbody>\n</table>\n");
    s
}

/// The statistics rows of a distributions table (per fraction or per particle).
fn statistics_rows(t: &Columns, keys: &[&str]) -> Result<Vec<Vec<String>>, NodeError> {
    let labels: Vec<Vec<String>> = keys.iter().map(|k| t.strs(k)).collect::<Result<_, _>>()?;
    let f = |c: &str| t.f64(c);
    let (n, out) = (f("n")?, f("n_outliers")?);
    let (cdm, cds, cdl, cdh, cdmed) = (
        f("cd_mean")?,
        f("cd_std")?,
        f("cd_mean_lo")?,
        f("cd_mean_hi")?,
        f("cd_median")?,
    );
    let (clm, cls, cll, clh) = (
        f("cl_mean")?,
        f("cl_std")?,
        f("cl_mean_lo")?,
        f("cl_mean_hi")?,
    );
    let (vym, vys, rem) = (f("vy_mps_mean")?, f("vy_mps_std")?, f("re_median")?);
    Ok((0..t.len())
        .map(|k| {
            let mut r: Vec<String> = labels.iter().map(|l| l[k].clone()).collect();
            r.extend([
                format!("{}", n[k] as i64),
                format!("{}", out[k] as i64),
                format!("{} ± {}", num(cdm[k], 3), num(cds[k], 2)),
                format!("{} … {}", num(cdl[k], 3), num(cdh[k], 3)),
                num(cdmed[k], 3),
                format!("{} ± {}", num(clm[k], 3), num(cls[k], 2)),
                format!("{} … {}", num(cll[k], 3), num(clh[k], 3)),
                format!("{} ± {}", num(vym[k], 3), num(vys[k], 2)),
                num(rem[k], 3),
            ]);
            r
        })
        .collect())
}

const STAT_HEAD: [&str; 9] = [
    "frames",
    "outliers",
    "c_D mean ± std",
    "c_D mean, interval",
    "c_D median",
    "c_L mean ± std",
    "c_L mean, interval",
    "v_y (m/s) mean ± std",
    "Re median",
];

pub(crate) const STYLE: &str = "body{font-family:sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;color:#111}\
table{border-collapse:collapse;margin:1em 0;font-size:0.9em}th,td{border:1px solid #ccc;padding:0.25em 0.6em;text-align:right}\
th{background:#f2f2f2}td:first-child,th:first-child{text-align:left}figure{margin:1.5em 0}\
img{max-width:100%;border:1px solid #ddd}figcaption{font-size:0.9em;color:#444}code{font-size:0.9em}\
.note{color:#555;font-size:0.9em}";

/// The `report.html` kind.
pub struct ReportHtml {
    spec: KindSpec,
}

#[derive(Deserialize)]
struct Params {
    title: String,
    pipeline: String,
}

impl ReportHtml {
    /// The kind with its spec.
    pub fn new() -> ReportHtml {
        ReportHtml {
            spec: KindSpec {
                name: "report.html".into(),
                version: 2,
                summary: "One self-contained HTML page of a run: statistics, correlations, plots, validation, provenance".into(),
                doc: "report.html holds everything inline (styles, the plots as PNG data), so it can be mailed \
                      or archived alone. Sections: per-fraction and per-particle statistics \
                      (coeffs.distributions), each particle's measured c_D beside Haider–Levenspiel, Ganser and \
                      Hölzer–Sommerfeld (coeffs.correlations, when connected), the plots (report.plots), the \
                      validation figures (report.validation, when connected; measured on simulated data), and \
                      the provenance: the pipeline (`pipeline`: its name and hash), dragflow's version, this \
                      kind's version and the content hash (blake3) of every input, which identifies the results \
                      exactly. The validation's paper-vs-dragflow table is drawn as a table. No timestamps or host names: the same \
                      inputs give the same bytes."
                    .into(),
                inputs: vec![
                    PortSpec::new("distributions", DISTRIBUTIONS, "coeffs.distributions"),
                    PortSpec::new("plots", PLOTS, "report.plots").optional(),
                    PortSpec::new("correlations", CORRELATIONS, "coeffs.correlations, one per particle").many().optional(),
                    PortSpec::new("validation", REPORT, "report.validation's validation.json").optional(),
                ],
                any_inputs: None,
                outputs: vec![PortSpec::new("report", HTML_REPORT, "report.html")],
                params: vec![
                    ParamSpec::optional("title", ParamType::Str, json!("dragflow study"), "heading of the page"),
                    ParamSpec::optional(
                        "pipeline",
                        ParamType::Str,
                        json!(""),
                        "the pipeline as run, for the provenance: write `${pipeline.name} ${pipeline.hash}` \
                         (its files and overrides; the report reruns when they change)",
                    ),
                ],
            },
        }
    }
}

impl Default for ReportHtml {
    fn default() -> Self {
        ReportHtml::new()
    }
}

impl NodeKind for ReportHtml {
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
        let dist = ctx.input("distributions")?.clone();
        let fractions = Columns::load_file(ctx, &dist, "fractions.parquet", "distributions")?;
        let particles = Columns::load_file(ctx, &dist, "particles.parquet", "distributions")?;
        let mut h = String::new();
        let _ = write!(
            h,
            "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n<title>{t}</title>\n<style>{STYLE}</style>\n</head>\n<body>\n<h1>{t}</h1>\n",
            t = esc(&p.title)
        );
        h.push_str(
            "<p class=\"note\">Drag and lift coefficients per frame by the force balance of Streier et al. \
             (c_D, c_L on the flow area, the projected area along the velocity), the quartile outlier rule \
             per fraction, means with percentile-bootstrap intervals.</p>\n",
        );
        h.push_str("<h2>Fractions</h2>\n");
        let mut head = vec!["fraction"];
        head.extend(STAT_HEAD);
        h.push_str(&table(&head, &statistics_rows(&fractions, &["fraction"])?));
        h.push_str("<h2>Particles</h2>\n");
        let mut head = vec!["fraction", "particle"];
        head.extend(STAT_HEAD);
        h.push_str(&table(
            &head,
            &statistics_rows(&particles, &["fraction", "particle"])?,
        ));

        let corr = ctx.inputs_at("correlations").to_vec();
        if !corr.is_empty() {
            correlations_section(ctx, &corr, &mut h)?;
        }
        if let Some(plots) = ctx.inputs_at("plots").first().map(|i| i.artifact.clone()) {
            plots_section(ctx, &plots, &mut h)?;
        }
        if let Some(v) = ctx
            .inputs_at("validation")
            .first()
            .map(|i| i.artifact.clone())
        {
            let json: Value = serde_json::from_slice(&ctx.read_file(&v, VALIDATION_FILE)?)
                .map_err(|e| {
                    NodeError::new(format!("input `validation`, {VALIDATION_FILE}: {e}"))
                })?;
            validation_section(&json, &mut h);
        }
        provenance_section(ctx, &p, self.spec.version, &mut h);
        h.push_str("</body>\n</html>\n");
        std::fs::write(ctx.out_dir("report")?.join(HTML_FILE), h.as_bytes())
            .map_err(|e| NodeError::new(format!("writing {HTML_FILE}: {e}")))
    }
}

/// The correlations' table: per particle, the measured median c_D beside each
/// correlation's, from every `correlations` input.
fn correlations_section(
    ctx: &NodeContext<'_>,
    corr: &[dragflow_engine::InputItem],
    h: &mut String,
) -> Result<(), NodeError> {
    h.push_str(
        "<h2>Correlations</h2>\n<p class=\"note\">Medians over each particle's frames of c_D by the \
         correlations at the measured Re and the frame's crosswise and lengthwise sphericities, on the \
         flow-area basis (c_D,A = c_D,dv · φ⊥); in brackets their deviation from the measured \
         median.</p>\n",
    );
    let mut rows = Vec::new();
    for input in corr {
        let t = Columns::load_file(ctx, &input.artifact, "summary.parquet", "correlations")?;
        let (pa, fr) = (t.strs("particle")?, t.strs("fraction")?);
        let g = |c: &str| t.f64(c);
        let (n, psi, re, pp, pl, cd) = (
            g("frames")?,
            g("sphericity")?,
            g("re_median")?,
            g("phi_perp_median")?,
            g("phi_par_median")?,
            g("cd_median")?,
        );
        let pred: Vec<(Vec<f64>, Vec<f64>)> = CORRELATION_NAMES
            .iter()
            .map(|c| {
                Ok((
                    g(&format!("cd_{c}_median"))?,
                    g(&format!("cd_{c}_dev_pct"))?,
                ))
            })
            .collect::<Result<_, NodeError>>()?;
        for k in 0..t.len() {
            let mut r = vec![
                fr[k].clone(),
                pa[k].clone(),
                format!("{}", n[k] as i64),
                num(psi[k], 3),
                num(re[k], 3),
                num(pp[k], 3),
                num(pl[k], 3),
                num(cd[k], 3),
            ];
            for (m, d) in &pred {
                r.push(format!("{} ({:+.0} %)", num(m[k], 3), d[k]));
            }
            rows.push(r);
        }
    }
    rows.sort();
    h.push_str(&table(
        &[
            "fraction",
            "particle",
            "frames",
            "ψ",
            "Re",
            "φ⊥",
            "φ∥",
            "c_D measured",
            "Haider–Levenspiel",
            "Ganser",
            "Hölzer–Sommerfeld",
        ],
        &rows,
    ));
    Ok(())
}

/// The plots, each a figure with its PNG inline and its caption, in the index's order.
fn plots_section(ctx: &NodeContext<'_>, plots: &Artifact, h: &mut String) -> Result<(), NodeError> {
    let index: Vec<PlotEntry> = serde_json::from_slice(&ctx.read_file(plots, PLOTS_INDEX)?)
        .map_err(|e| NodeError::new(format!("input `plots`, {PLOTS_INDEX}: {e}")))?;
    h.push_str("<h2>Plots</h2>\n");
    for e in index {
        let png = ctx.read_file(plots, &e.png)?;
        let _ = write!(
            h,
            "<figure id=\"{id}\">\n<img alt=\"{t}\" src=\"data:image/png;base64,{b}\">\n<figcaption><b>{t}.</b> {c}</figcaption>\n</figure>\n",
            id = esc(&e.name),
            t = esc(&e.title),
            b = base64(&png),
            c = esc(&e.caption)
        );
    }
    Ok(())
}

/// The validation's figures: the paper-against-dragflow table, then every other number,
/// string or flag of `validation.json`.
fn validation_section(json: &Value, h: &mut String) {
    h.push_str(
        "<h2>Validation</h2>\n<p class=\"note\">Every figure below is measured on simulated data \
         (the drop-shaft simulator's truth), not on real recordings.</p>\n",
    );
    let mut rows = Vec::new();
    if let Some(md) = json.get("paper_vs_dragflow").and_then(Value::as_str) {
        let cells = |l: &str| -> Vec<String> {
            l.trim()
                .trim_matches('|')
                .split('|')
                .map(|c| c.trim().to_string())
                .collect()
        };
        let mut lines = md.lines();
        if let Some(head) = lines.next() {
            let head = cells(head);
            let body: Vec<Vec<String>> = lines.skip(1).map(cells).collect();
            let head: Vec<&str> = head.iter().map(String::as_str).collect();
            h.push_str("<h3>Paper vs dragflow</h3>\n");
            h.push_str(&table(&head, &body));
        }
    }
    if let Some(map) = json.as_object() {
        for (k, val) in map {
            if k == "paper_vs_dragflow" {
                continue;
            }
            let cell = match val {
                Value::Number(n) => n.as_f64().map_or_else(|| n.to_string(), |x| num(x, 4)),
                Value::String(s) => s.clone(),
                Value::Bool(b) => b.to_string(),
                _ => continue,
            };
            rows.push(vec![k.clone(), cell]);
        }
    }
    h.push_str(&table(&["figure", "value (simulated data)"], &rows));
}

/// Provenance: the pipeline, the program, this kind's version and every input's hash.
fn provenance_section(ctx: &NodeContext<'_>, p: &Params, version: u32, h: &mut String) {
    h.push_str("<h2>Provenance</h2>\n");
    let mut rows = Vec::new();
    if !p.pipeline.is_empty() {
        rows.push(vec!["pipeline".to_string(), p.pipeline.clone()]);
    }
    rows.extend([
        vec![
            "dragflow".to_string(),
            env!("CARGO_PKG_VERSION").to_string(),
        ],
        vec!["report.html".to_string(), format!("version {version}")],
    ]);
    for port in ["distributions", "plots", "correlations", "validation"] {
        for (k, input) in ctx.inputs_at(port).iter().enumerate() {
            let name = match &input.item {
                Some(item) => format!("{port} [{item}]"),
                None if ctx.inputs_at(port).len() > 1 => format!("{port} [{k}]"),
                None => port.to_string(),
            };
            rows.push(vec![
                name,
                format!("blake3 {}", input.artifact.hash.to_hex()),
            ]);
        }
    }
    h.push_str(&table(&["input", "content"], &rows));
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn base64_matches_rfc_4648() {
        for (i, o) in [
            ("", ""),
            ("f", "Zg=="),
            ("fo", "Zm8="),
            ("foo", "Zm9v"),
            ("foob", "Zm9vYg=="),
            ("fooba", "Zm9vYmE="),
            ("foobar", "Zm9vYmFy"),
        ] {
            assert_eq!(base64(i.as_bytes()), o);
        }
        assert_eq!(base64(&[0xff, 0xfe, 0xfd]), "//79");
    }

    #[test]
    fn cells_escape_and_numbers_round() {
        assert_eq!(
            esc("<a href=\"x\">&</a>"),
            "&lt;a href=&quot;x&quot;&gt;&amp;&lt;/a&gt;"
        );
        assert_eq!(num(0.47123, 3), "0.471");
        assert_eq!(num(1.4567, 3), "1.46");
        assert_eq!(num(15234.0, 3), "15234");
        assert_eq!(num(2.5e-5, 3), "2.50e-5");
        assert_eq!(num(f64::NAN, 3), "–");
        let t = table(&["a", "b"], &[vec!["1".into(), "<2>".into()]]);
        assert!(t.contains("<td>&lt;2&gt;</td>"));
    }
}
