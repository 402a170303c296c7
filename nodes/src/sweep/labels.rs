//! Axis titles in words, with units, for a sweep's metrics and swept parameters.
//!
//! A parameter's words come from its kind's [`ParamSpec`] (its doc and unit). A metric's
//! come from the column vocabulary of the tables a sweep reads (the coefficient rows and
//! the distributions' statistics, whose column names are built as `QUANTITY_STATISTIC`
//! in `coeffs.distributions`), with the unit read from the column name's suffix
//! (`_m2`, `_mps`, ... , the project's naming rule) for any other column. The tables have
//! no declared schema yet; when they do, this vocabulary is where it plugs in.

use dragflow_engine::ParamSpec;

use super::metric::{Aggregate, Metric};

/// Quantities of the coefficient and distribution tables: column stem, words, unit.
const QUANTITIES: [(&str, &str, &str); 11] = [
    ("cd", "drag coefficient c_D", ""),
    ("cl", "lift coefficient c_L", ""),
    ("vy_mps", "settling velocity v_y", "m/s"),
    ("re", "Reynolds number Re", ""),
    ("flow_area_m2", "flow area", "m²"),
    ("n", "frames kept", ""),
    ("n_rows", "frames", ""),
    ("n_outliers", "frames removed as outliers", ""),
    ("n_particles", "particles", ""),
    ("valid", "valid frames", ""),
    ("alpha_deg", "flow angle α", "°"),
];

/// Statistic suffixes of the distributions' columns and how they read; the longest
/// suffix is tried first (`_mean_lo` before `_mean`).
const STATISTICS: [(&str, &str); 9] = [
    ("_mean_lo", "lower bound of the mean"),
    ("_mean_hi", "upper bound of the mean"),
    ("_median", "median"),
    ("_mean", "mean"),
    ("_std", "standard deviation of the"),
    ("_min", "smallest"),
    ("_max", "largest"),
    ("_q1", "first quartile of the"),
    ("_q3", "third quartile of the"),
];

/// Units by column-name suffix, the project's naming rule (`diameter_mm`, `t_s`).
const UNIT_SUFFIXES: [(&str, &str); 10] = [
    ("_kg_m3", "kg/m³"),
    ("_m2", "m²"),
    ("_mps", "m/s"),
    ("_mm", "mm"),
    ("_deg", "°"),
    ("_px", "px"),
    ("_ms", "ms"),
    ("_m", "m"),
    ("_s", "s"),
    ("_g", "g"),
];

fn quantity(stem: &str) -> Option<(&'static str, &'static str)> {
    QUANTITIES
        .iter()
        .find(|(s, _, _)| *s == stem)
        .map(|(_, words, unit)| (*words, *unit))
}

fn with_unit(words: &str, unit: &str) -> String {
    if unit.is_empty() {
        words.to_string()
    } else {
        format!("{words} ({unit})")
    }
}

/// A column in words with its unit: `cd_mean` → "mean drag coefficient c_D".
pub fn column_words(column: &str) -> (String, String) {
    if let Some((words, unit)) = quantity(column) {
        return (words.to_string(), unit.to_string());
    }
    for (suffix, stat) in STATISTICS {
        if let Some(stem) = column.strip_suffix(suffix)
            && let Some((words, unit)) = quantity(stem)
        {
            return (format!("{stat} {words}"), unit.to_string());
        }
    }
    let (bare, unit) = UNIT_SUFFIXES
        .iter()
        .find(|(s, _)| column.ends_with(s) && column.len() > s.len())
        .map_or((column, ""), |(s, u)| {
            (&column[..column.len() - s.len()], *u)
        });
    (bare.replace('_', " "), unit.to_string())
}

/// A metric's axis title: its column in words, the aggregate where one is named, the
/// unit, and the metric itself so the reader can find its column in the table.
pub fn metric_label(m: &Metric) -> String {
    let (words, unit) = column_words(&m.column);
    let words = match m.aggregate {
        Aggregate::Auto => words,
        Aggregate::Mean => format!("mean of {words}"),
        Aggregate::Sum => format!("sum of {words}"),
        Aggregate::Min => format!("smallest {words}"),
        Aggregate::Max => format!("largest {words}"),
        Aggregate::Count => format!("number of {words}"),
    };
    // A count has no unit, whatever it counts.
    let unit = if m.aggregate == Aggregate::Count {
        ""
    } else {
        &unit
    };
    with_unit(&words, unit)
}

/// A swept parameter's axis title: `NODE.PARAM: what it does (unit)`, the doc cut before
/// its first parenthesis (the detail the docs give) and dropped where it would make the
/// title longer than `max_chars`.
pub fn param_label(name: &str, spec: Option<&ParamSpec>, max_chars: usize) -> String {
    let Some(spec) = spec else {
        return name.to_string();
    };
    let doc = spec.doc.split(" (").next().unwrap_or("").trim();
    let doc = doc.split(';').next().unwrap_or("").trim();
    let unit = spec.unit.as_deref().unwrap_or("");
    let full = with_unit(&format!("{name}: {doc}"), unit);
    if !doc.is_empty() && full.chars().count() <= max_chars {
        full
    } else {
        with_unit(name, unit)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use dragflow_engine::ParamType;
    use serde_json::json;

    #[test]
    fn columns_read_as_words_with_units() {
        assert_eq!(column_words("cd_mean").0, "mean drag coefficient c_D");
        assert_eq!(
            column_words("cl_std").0,
            "standard deviation of the lift coefficient c_L"
        );
        assert_eq!(
            column_words("cd_mean_lo").0,
            "lower bound of the mean drag coefficient c_D"
        );
        assert_eq!(
            column_words("vy_mps_q3"),
            (
                "third quartile of the settling velocity v_y".into(),
                "m/s".into()
            )
        );
        assert_eq!(
            column_words("flow_area_m2"),
            ("flow area".into(), "m²".into())
        );
        // Outside the vocabulary: the name's words and the unit of its suffix.
        assert_eq!(column_words("tilt_deg"), ("tilt".into(), "°".into()));
        assert_eq!(column_words("speckle"), ("speckle".into(), String::new()));
        let m = Metric::parse("distributions.fractions.cd_mean").unwrap();
        assert_eq!(metric_label(&m), "mean drag coefficient c_D");
        let m = Metric::parse("flow.flow_area_m2:mean").unwrap();
        assert_eq!(metric_label(&m), "mean of flow area (m²)");
        let m = Metric::parse("track.valid:sum").unwrap();
        assert_eq!(metric_label(&m), "sum of valid frames");
    }

    #[test]
    fn parameters_read_from_their_spec() {
        let spec = ParamSpec::optional(
            "threshold",
            ParamType::Float,
            json!(40.0),
            "grey value above which a pixel is particle",
        )
        .unit("DN");
        assert_eq!(
            param_label("track.threshold", Some(&spec), 80),
            "track.threshold: grey value above which a pixel is particle (DN)"
        );
        assert_eq!(
            param_label("track.threshold", Some(&spec), 30),
            "track.threshold (DN)"
        );
        let views = ParamSpec::optional(
            "views",
            ParamType::Int,
            json!(2000),
            "N, directions on the Fibonacci sphere (spacing ≈ 193°/√N)",
        );
        assert_eq!(
            param_label("views.views", Some(&views), 80),
            "views.views: N, directions on the Fibonacci sphere"
        );
        assert_eq!(param_label("params.x", None, 80), "params.x");
    }
}
