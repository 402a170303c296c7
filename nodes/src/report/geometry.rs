//! The geometry part of `validation.json` (paper Table 1): a reconstructed particle's
//! surface area, volume and inertia against the mesh it was photographed from.

use std::collections::BTreeMap;

use serde_json::{Value, json};

use crate::mesh::{Geometry, TriMesh, geometry};

/// Quantities compared, as rows of `geometry_table`.
struct Row {
    quantity: String,
    unit: &'static str,
    model: f64,
    actual: f64,
}

impl Row {
    fn deviation_pct(&self) -> f64 {
        (self.model / self.actual - 1.0) * 100.0
    }
}

/// Compares the reconstruction `measured` of particle `name` with its true mesh; keys
/// `{name}_area_dev_pct`, `{name}_volume_dev_pct`, `{name}_inertia_dev_pct_max` and
/// the rows for `geometry_table`. Inertia: the diagonal of the tensor for the cube
/// (isotropic, so any frame; Table 1 lists it), the principal moments otherwise (the
/// reconstruction's frame is its own). The true inertia uses the true mass
/// `truth_mass_kg` (the simulated particle's), so a wrong measured mass shows as an
/// inertia deviation and in the `mass` row instead of cancelling out.
pub fn compare(
    name: &str,
    measured: &Geometry,
    truth_mesh: &TriMesh,
    truth_mass_kg: f64,
) -> Result<(BTreeMap<String, Value>, Vec<Value>), String> {
    let truth = geometry(truth_mesh, truth_mass_kg).map_err(|e| format!("{name}_truth: {e}"))?;
    let mut rows = vec![
        Row {
            quantity: "surface area".into(),
            unit: "mm²",
            model: measured.area_m2 * 1e6,
            actual: truth.area_m2 * 1e6,
        },
        Row {
            quantity: "volume".into(),
            unit: "mm³",
            model: measured.volume_m3 * 1e9,
            actual: truth.volume_m3 * 1e9,
        },
    ];
    let inertia: Vec<(String, f64, f64)> = if name == "cube" {
        (0..3)
            .map(|k| {
                (
                    format!("I{0}{0}", ["x", "y", "z"][k]),
                    measured.inertia_kg_m2[k][k],
                    truth.inertia_kg_m2[k][k],
                )
            })
            .collect()
    } else {
        (0..3)
            .map(|k| {
                (
                    format!("I{}", k + 1),
                    measured.principal_moments_kg_m2[k],
                    truth.principal_moments_kg_m2[k],
                )
            })
            .collect()
    };
    rows.push(Row {
        quantity: "mass".into(),
        unit: "g",
        model: measured.mass_kg * 1e3,
        actual: truth_mass_kg * 1e3,
    });
    for (q, m, a) in &inertia {
        rows.push(Row {
            quantity: format!("inertia {q}"),
            unit: "1e-9 kg·m²",
            model: m * 1e9,
            actual: a * 1e9,
        });
    }
    let mut keys = BTreeMap::new();
    keys.insert(
        format!("{name}_area_dev_pct"),
        json!(rows[0].deviation_pct().abs()),
    );
    keys.insert(
        format!("{name}_volume_dev_pct"),
        json!(rows[1].deviation_pct().abs()),
    );
    keys.insert(
        format!("{name}_mass_dev_pct"),
        json!(rows[2].deviation_pct().abs()),
    );
    let worst = rows[3..]
        .iter()
        .map(|r| r.deviation_pct().abs())
        .fold(0.0, f64::max);
    keys.insert(format!("{name}_inertia_dev_pct_max"), json!(worst));
    let table = rows
        .iter()
        .map(|r| {
            json!({"particle": name, "quantity": r.quantity, "unit": r.unit, "model": r.model,
                   "actual": r.actual, "deviation_pct": r.deviation_pct()})
        })
        .collect();
    Ok((keys, table))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::shapes::cuboid;

    fn key(k: &BTreeMap<String, Value>, name: &str) -> f64 {
        k[name].as_f64().unwrap()
    }

    #[test]
    fn deviations_of_a_scaled_cube_follow_the_closed_forms() {
        // Measured: a 20.2 mm cube weighed at 0.25 g; truth: 20 mm, 0.245 g.
        // Area (1.01² − 1) = 2.01 %, volume (1.01³ − 1) = 3.0301 %, inertia
        // m a²/6: (0.25/0.245 · 1.01² − 1).
        let measured = crate::mesh::geometry(&cuboid(0.0202, 0.0202, 0.0202), 0.25e-3).unwrap();
        let (k, rows) = compare("cube", &measured, &cuboid(0.02, 0.02, 0.02), 0.245e-3).unwrap();
        assert!((key(&k, "cube_area_dev_pct") - 2.01).abs() < 1e-9);
        assert!((key(&k, "cube_volume_dev_pct") - 3.0301).abs() < 1e-9);
        let mass = (0.25 / 0.245 - 1.0) * 100.0;
        assert!((key(&k, "cube_mass_dev_pct") - mass).abs() < 1e-9);
        let inertia = (0.25 / 0.245 * 1.01f64.powi(2) - 1.0) * 100.0;
        assert!((key(&k, "cube_inertia_dev_pct_max") - inertia).abs() < 1e-7);
        // Table 1's row: the true Ixx of the 0.245 g, 20 mm cube, 16.333e-9 kg·m².
        let ixx = rows
            .iter()
            .find(|r| r["quantity"] == "inertia Ixx")
            .unwrap();
        assert!((ixx["actual"].as_f64().unwrap() - 0.245e-3 * 4e-4 / 6.0 * 1e9).abs() < 1e-9);
        let area = rows
            .iter()
            .find(|r| r["quantity"] == "surface area")
            .unwrap();
        assert!((area["actual"].as_f64().unwrap() - 2400.0).abs() < 1e-9);
        assert!((area["deviation_pct"].as_f64().unwrap() - 2.01).abs() < 1e-9);
    }

    #[test]
    fn principal_moments_for_other_shapes_and_signed_rows() {
        // A 30 × 20 × 10 mm box measured 1 % too short along x: the rows keep the
        // sign (−), the keys the magnitude.
        let truth = cuboid(0.03, 0.02, 0.01);
        let measured = crate::mesh::geometry(&cuboid(0.0297, 0.02, 0.01), 1e-3).unwrap();
        let (k, rows) = compare("sphere", &measured, &truth, 1e-3).unwrap();
        let vol = rows.iter().find(|r| r["quantity"] == "volume").unwrap();
        assert!((vol["deviation_pct"].as_f64().unwrap() + 1.0).abs() < 1e-9);
        assert!((key(&k, "sphere_volume_dev_pct") - 1.0).abs() < 1e-9);
        // I1 (smallest, about x): m (b² + c²)/12 is unchanged; I3 = m (a² + b²)/12.
        let i3 = rows.iter().find(|r| r["quantity"] == "inertia I3").unwrap();
        let want = ((0.0297f64.powi(2) + 4e-4) / (9e-4 + 4e-4) - 1.0) * 100.0;
        assert!((i3["deviation_pct"].as_f64().unwrap() - want).abs() < 1e-7);
        assert_eq!(key(&k, "sphere_mass_dev_pct"), 0.0);
    }
}
