//! Tolerances for `diff` and `baseline check`: a default and per-column overrides, from
//! `--rtol`/`--atol` and a TOML file:
//!
//! ```toml
//! rtol = 1e-9          # the default for every column
//! atol = 0.0
//! [columns]
//! cd_mean = { rtol = 1e-6 }                      # a column of any table
//! "distributions.fractions.cd_mean" = { rtol = 1e-4, atol = 1e-6 }   # one node's table
//! ```
//!
//! A column's tolerance is the most specific entry that names it (`NODE.TABLE.COLUMN`,
//! then `NODE.COLUMN`, then `COLUMN`), else the default.

use std::collections::BTreeMap;
use std::path::Path;

use dragflow_engine::Tolerance;
use serde::Deserialize;

use super::CliError;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct File {
    #[serde(default)]
    rtol: Option<f64>,
    #[serde(default)]
    atol: Option<f64>,
    #[serde(default)]
    columns: BTreeMap<String, Tolerance>,
}

/// `--rtol`/`--atol` as a tolerance, or exit 2 unless both are finite and ≥ 0.
pub fn checked(rtol: f64, atol: f64) -> Result<Tolerance, CliError> {
    for (name, v) in [("--rtol", rtol), ("--atol", atol)] {
        if !(v.is_finite() && v >= 0.0) {
            return Err(CliError::bad_input(format!(
                "error: {name} {v}: a tolerance is a finite number ≥ 0"
            )));
        }
    }
    Ok(Tolerance { rtol, atol })
}

/// The tolerances of one comparison.
#[derive(Clone, Debug, Default)]
pub struct Tolerances {
    /// For columns no entry names.
    pub default: Tolerance,
    /// `COLUMN`, `NODE.COLUMN` or `NODE.TABLE.COLUMN` -> tolerance.
    pub columns: BTreeMap<String, Tolerance>,
}

impl Tolerances {
    /// Reads a tolerances file (exit 2 on a bad one, naming it).
    pub fn read(path: &Path) -> Result<Tolerances, CliError> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| CliError::bad_input(format!("error: {}: {e}", path.display())))?;
        Tolerances::parse(&text, path)
    }

    /// The baseline folder's own tolerances file (someone else's: read as
    /// [`super::read_shared_text`] reads).
    fn read_shared(path: &Path) -> Result<Tolerances, CliError> {
        let text = super::read_shared_text(path)
            .map_err(|e| CliError::bad_input(format!("error: {}: {e}", path.display())))?;
        Tolerances::parse(&text, path)
    }

    /// A tolerances file's text, read from `path`.
    fn parse(text: &str, path: &Path) -> Result<Tolerances, CliError> {
        let f: File = toml::from_str(text)
            .map_err(|e| CliError::bad_input(format!("error: {}: {e}", path.display())))?;
        let default = Tolerance {
            rtol: f.rtol.unwrap_or(0.0),
            atol: f.atol.unwrap_or(0.0),
        };
        for (name, t) in f
            .columns
            .iter()
            .chain([(&"(default)".to_string(), &default)])
        {
            if !(t.rtol >= 0.0 && t.atol >= 0.0 && t.rtol.is_finite() && t.atol.is_finite()) {
                return Err(CliError::bad_input(format!(
                    "error: {}: tolerance of {name}: rtol and atol must be finite and ≥ 0",
                    path.display()
                )));
            }
        }
        Ok(Tolerances {
            default,
            columns: f.columns,
        })
    }

    /// The command line's `--tolerances FILE` (else `fallback`, a file that may be
    /// absent), then `--rtol`/`--atol` raising the default.
    pub fn from_args(
        file: Option<&Path>,
        fallback: Option<&Path>,
        rtol: f64,
        atol: f64,
    ) -> Result<Tolerances, CliError> {
        let given = checked(rtol, atol)?;
        let mut t = match (file, fallback) {
            (Some(f), _) => Tolerances::read(f)?,
            (None, Some(f)) if f.symlink_metadata().is_ok() => Tolerances::read_shared(f)?,
            _ => Tolerances::default(),
        };
        t.default = t.default.max(given);
        Ok(t)
    }

    /// The tolerance of `column` in table `table` of node `node`. In a JSON file the
    /// "column" is the value's path (`fraction_table[2].cd_mean`); an entry may name it
    /// whole, without its indices (`fraction_table.cd_mean`, every row) or by its last key
    /// (`cd_mean`, as a table's column), each of those most specific first.
    pub fn of(&self, node: &str, table: &str, column: &str) -> Tolerance {
        let mut names = vec![column.to_string()];
        let without_indices = strip_indices(column);
        if without_indices != column {
            names.push(without_indices.clone());
        }
        if let Some((_, leaf)) = without_indices.rsplit_once('.') {
            names.push(leaf.to_string());
        }
        names
            .iter()
            .flat_map(|c| {
                [
                    format!("{node}.{table}.{c}"),
                    format!("{node}.{c}"),
                    c.clone(),
                ]
            })
            .find_map(|k| self.columns.get(&k).copied())
            .unwrap_or(self.default)
    }
}

/// `a[3].b[0]` -> `a.b`.
fn strip_indices(path: &str) -> String {
    let mut out = String::with_capacity(path.len());
    let mut depth = 0usize;
    for c in path.chars() {
        match c {
            '[' => depth += 1,
            ']' => depth = depth.saturating_sub(1),
            _ if depth == 0 => out.push(c),
            _ => {}
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_most_specific_entry_wins() {
        let d = tempfile_dir();
        let p = d.join("t.toml");
        std::fs::write(
            &p,
            "rtol = 1e-9\n[columns]\ncd_mean = { rtol = 1e-6 }\n\"distributions.fractions.cd_mean\" = { rtol = 1e-3, atol = 1e-6 }\n",
        )
        .unwrap();
        let t = Tolerances::read(&p).unwrap();
        assert_eq!(t.of("distributions", "fractions", "cd_mean").rtol, 1e-3);
        assert_eq!(t.of("distributions", "particles", "cd_mean").rtol, 1e-6);
        assert_eq!(t.of("x", "table", "v").rtol, 1e-9);
        // JSON paths: whole, without indices, or by the last key.
        assert_eq!(
            t.of("v", "validation", "fraction_table[2].cd_mean").rtol,
            1e-6
        );
        assert_eq!(
            t.of("distributions", "fractions", "table[0].cd_mean").rtol,
            1e-3,
            "the node's and table's entry for the leaf"
        );
        std::fs::write(
            &p,
            "rtol = 1e-9\n[columns]\n\"fraction_table.frames\" = { rtol = 0.0 }\nframes = { rtol = 0.5 }\n",
        )
        .unwrap();
        let t = Tolerances::read(&p).unwrap();
        assert_eq!(t.of("v", "v", "fraction_table[1].frames").rtol, 0.0);
        assert_eq!(t.of("v", "v", "model_table[1].frames").rtol, 0.5);
        assert_eq!(t.of("v", "v", "frames").rtol, 0.5);
        assert_eq!(t.of("v", "v", "fraction_table[1].cd").rtol, 1e-9);
        assert_eq!(strip_indices("a[3].b[10].c"), "a.b.c");
        std::fs::write(&p, "rtl = 1\n").unwrap();
        assert!(
            Tolerances::read(&p)
                .unwrap_err()
                .message
                .contains("unknown field")
        );
        std::fs::write(&p, "rtol = -1\n").unwrap();
        assert!(Tolerances::read(&p).is_err());
        let _ = std::fs::remove_dir_all(d);
    }

    fn tempfile_dir() -> std::path::PathBuf {
        let d = std::env::temp_dir().join(format!("dragflow-tol-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d
    }
}
