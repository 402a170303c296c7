//! "Paper vs dragflow": every validation figure beside the paper's (Streier et al.
//! §4.1–4.3, measured on real recordings), as a Markdown table. dragflow's figures are
//! measured on simulated recordings against the simulator's truth, and say so: the two
//! columns compare methods, not data.

use std::collections::BTreeMap;

use serde_json::Value;

/// The report's value at `key`, a number.
fn num(r: &BTreeMap<String, Value>, key: &str) -> Option<f64> {
    r.get(key).and_then(Value::as_f64)
}

/// A fraction's row of `fraction_table`.
fn fraction<'a>(r: &'a BTreeMap<String, Value>, name: &str) -> Option<&'a Value> {
    r.get("fraction_table")?
        .as_array()?
        .iter()
        .find(|row| row["fraction"] == name)
}

/// A model particle's row of `model_table`.
fn model<'a>(r: &'a BTreeMap<String, Value>, name: &str) -> Option<&'a Value> {
    r.get("model_table")?
        .as_array()?
        .iter()
        .find(|row| row["particle"] == name)
}

fn f(x: f64, digits: usize) -> String {
    format!("{x:.digits$}")
}

/// One figure: its name, the paper's value, and dragflow's from the report (None when
/// the report lacks it, e.g. an input was not connected).
type Figure = (String, &'static str, Option<String>);

fn figures(r: &BTreeMap<String, Value>) -> Vec<Figure> {
    let pct = |k: &str| num(r, k).map(|x| format!("{} %", f(x, 2)));
    let mut rows: Vec<(&str, &'static str, Option<String>)> = vec![
        (
            "20 mm cube: surface area from photogrammetry",
            "4.58 % (2290.09 vs 2400 mm²)",
            pct("cube_area_dev_pct"),
        ),
        (
            "20 mm cube: volume from photogrammetry",
            "not reported",
            pct("cube_volume_dev_pct"),
        ),
        (
            "20 mm cube: inertia tensor, worst component",
            "3.03–4.61 %",
            pct("cube_inertia_dev_pct_max"),
        ),
        (
            "static sphere 0.6–4.0 m: mean position deviation (Table 2)",
            "2.73 %",
            num(r, "position_mean_dev_pct").map(|x| {
                let used = num(r, "position_depths_used").unwrap_or(f64::NAN);
                let missing = num(r, "position_depths_missing").unwrap_or(0.0);
                let mut s = format!("{} % ({used} depths", f(x, 2));
                if missing > 0.0 {
                    s.push_str(&format!("; {missing} without a valid frame: check fails"));
                }
                s + ")"
            }),
        ),
        (
            "sphere terminal velocity (Table 3: 0.3 g, 30 mm)",
            "4.02 vs 3.84 m/s, 4.78 %",
            match (
                num(r, "terminal_velocity_mps"),
                num(r, "terminal_velocity_reference_mps"),
                num(r, "terminal_velocity_dev_pct"),
            ) {
                (Some(m), Some(t), Some(d)) => {
                    Some(format!("{} vs {} m/s, {} %", f(m, 2), f(t, 2), f(d, 2)))
                }
                _ => None,
            },
        ),
        (
            "sphere drag coefficient",
            "0.48 vs 0.47, 2.08 %",
            match (
                num(r, "sphere_cd"),
                num(r, "sphere_cd_truth"),
                num(r, "sphere_cd_dev_pct"),
            ) {
                (Some(m), Some(t), Some(d)) => {
                    Some(format!("{} vs {}, {} %", f(m, 3), f(t, 3), f(d, 2)))
                }
                _ => None,
            },
        ),
        (
            "tumbling cube and cylinder: median orientation error",
            "not reported",
            num(r, "orientation_median_err_deg").map(|x| format!("{}°", f(x, 2))),
        ),
        (
            "tumbling cube and cylinder: median flow-area error",
            "not reported",
            pct("flow_area_median_err_pct"),
        ),
    ];
    for (name, paper, label) in [
        (
            "cube",
            "0.80 (diagonal) – 1.05 (face-on)",
            "cube c_D (literature range)",
        ),
        (
            "cylinder",
            "0.82 (along) – 1.20 (across)",
            "cylinder c_D (literature range)",
        ),
    ] {
        rows.push((
            label,
            paper,
            model(r, name).and_then(|m| {
                let v = m["cd_mean"].as_f64()?;
                let within = match m["within_literature"].as_bool() {
                    Some(true) => ", within",
                    Some(false) => ", outside",
                    None => "",
                };
                Some(format!("{}{within}", f(v, 3)))
            }),
        ));
    }
    let mut out: Vec<Figure> = rows
        .into_iter()
        .map(|(n, p, v)| (n.to_string(), p, v))
        .collect();
    let vy = |name: &str| {
        fraction(r, name)
            .and_then(|m| m["vy_mean"].as_f64())
            .map(|v| f(v, 2))
    };
    out.push((
        "mean vertical velocity, plastics / cardboard / foils".into(),
        "≈ 4 / 3 / 1.5 m/s",
        match (vy("plastics"), vy("cardboard"), vy("foils")) {
            (Some(a), Some(b), Some(c)) => Some(format!("{a} / {b} / {c} m/s")),
            _ => None,
        },
    ));
    for (name, paper_cd, paper_cl) in [
        ("plastics", "1.4–1.7, the largest", "≈ 0.2"),
        ("cardboard", "1.4–1.7", "not reported"),
        ("foils", "1.4–1.7", "≈ 0.6, the largest"),
        ("textiles", "1.4–1.7", "not reported"),
    ] {
        let row = fraction(r, name);
        let pair = |m: &str| -> Option<String> {
            let row = row?;
            let (v, t, d) = (
                row[format!("{m}_mean").as_str()].as_f64()?,
                row[format!("{m}_true_mean").as_str()].as_f64()?,
                row[format!("{m}_dev_pct").as_str()].as_f64()?,
            );
            let mut paper = row[format!("{m}_dev_pct_paper").as_str()]
                .as_f64()
                .map(|p| format!("; paper's balance {} %", f(p, 1)))
                .unwrap_or_default();
            if let Some(p) = row[format!("{m}_dev_pct_fixed").as_str()].as_f64() {
                paper.push_str(&format!("; paper's fixed threshold {} %", f(p, 1)));
            }
            Some(format!(
                "{} vs true {}, {} %{paper}",
                f(v, 3),
                f(t, 3),
                f(d, 1)
            ))
        };
        let label = if name == "plastics" {
            "3D plastics"
        } else {
            name
        };
        out.push((format!("{label}: mean c_D"), paper_cd, pair("cd")));
        out.push((format!("{label}: mean c_L"), paper_cl, pair("cl")));
    }
    out
}

/// The Markdown table of every figure the report has, beside the paper's.
pub fn paper_vs_dragflow(r: &BTreeMap<String, Value>) -> String {
    let mut out = String::from(
        "| figure | paper (real recordings) | dragflow (simulated recordings, against the simulator's truth) |\n|---|---|---|\n",
    );
    for (name, paper, ours) in figures(r) {
        if let Some(v) = ours {
            out.push_str(&format!("| {name} | {paper} | {v} (simulated) |\n"));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn every_present_figure_is_a_row_marked_simulated_and_absent_ones_are_left_out() {
        let mut r = BTreeMap::new();
        r.insert("sphere_cd".to_string(), json!(0.4712));
        r.insert("sphere_cd_truth".to_string(), json!(0.47));
        r.insert("sphere_cd_dev_pct".to_string(), json!(0.2553));
        r.insert("cube_area_dev_pct".to_string(), json!(1.234));
        r.insert(
            "fraction_table".to_string(),
            json!([{"fraction": "foils", "cd_mean": 1.5, "cd_true_mean": 1.6, "cd_dev_pct": 6.26,
                    "cl_mean": 0.61, "cl_true_mean": 0.6, "cl_dev_pct": 1.6667, "cl_dev_pct_paper": 12.0,
                    "vy_mean": 1.55}]),
        );
        r.insert(
            "model_table".to_string(),
            json!([{"particle": "cube", "cd_mean": 0.861, "within_literature": true}]),
        );
        let md = paper_vs_dragflow(&r);
        let lines: Vec<&str> = md.lines().collect();
        // Header, rule, and one row per figure present: area, sphere c_D, cube c_D,
        // foils c_D and c_L (v_y needs all three fractions).
        assert_eq!(lines.len(), 2 + 5, "{md}");
        assert!(md.contains("| sphere drag coefficient | 0.48 vs 0.47, 2.08 % | 0.471 vs 0.470, 0.26 % (simulated) |"), "{md}");
        assert!(md.contains("| 20 mm cube: surface area from photogrammetry | 4.58 % (2290.09 vs 2400 mm²) | 1.23 % (simulated) |"), "{md}");
        assert!(md.contains("| cube c_D (literature range) | 0.80 (diagonal) – 1.05 (face-on) | 0.861, within (simulated) |"), "{md}");
        assert!(
            md.contains("| foils: mean c_D | 1.4–1.7 | 1.500 vs true 1.600, 6.3 % (simulated) |"),
            "{md}"
        );
        assert!(
            md.contains("0.610 vs true 0.600, 1.7 %; paper's balance 12.0 % (simulated)"),
            "{md}"
        );
        for l in &lines[2..] {
            assert!(l.ends_with("(simulated) |"), "{l}");
        }
    }
}
