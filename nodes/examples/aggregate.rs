//! The aggregation of `coeffs.distributions` on a large table, for the benchmark against
//! pandas (bench/aggregate): N seeded coefficient rows (4 fractions, 50 particles each),
//! then the quartile outlier rule per fraction, the statistics per fraction and per
//! particle, and the c_D and c_L histograms, with the same functions the kind runs.
//!
//!   cargo run --release --example aggregate -- ROWS OUT_DIR
//!
//! Writes OUT_DIR/rows.parquet (the input, for the peer), fractions.csv, particles.csv,
//! histograms.csv, and prints `rows seconds` of the aggregation alone (not the generation
//! nor the writing).

use std::path::Path;
use std::time::Instant;

use polars::prelude::*;
use rand_core::SeedableRng;
use rand_distr::{Distribution, Normal};
use rand_pcg::Pcg64Mcg;

use dragflow_nodes::coeffs::distributions::{flag_outliers, histogram, statistics};
use dragflow_nodes::table::{write_csv, write_table};

const FRACTIONS: [(&str, f64, f64, f64); 4] = [
    // name, mean c_D, mean c_L, mean v_y
    ("cardboard", 1.5, 0.3, 2.8),
    ("foils", 1.6, 0.6, 1.5),
    ("plastics", 1.7, 0.2, 4.0),
    ("textiles", 1.4, 0.3, 2.5),
];

fn rows(n: usize) -> DataFrame {
    let mut rng = Pcg64Mcg::seed_from_u64(7);
    let unit = Normal::new(0.0, 1.0).unwrap_or_else(|_| unreachable!("σ = 1 is valid"));
    let (mut fr, mut pa, mut frame) = (
        Vec::with_capacity(n),
        Vec::with_capacity(n),
        Vec::with_capacity(n),
    );
    let (mut cd, mut cl, mut vy, mut re) = (
        Vec::with_capacity(n),
        Vec::with_capacity(n),
        Vec::with_capacity(n),
        Vec::with_capacity(n),
    );
    for k in 0..n {
        let (name, mcd, mcl, mvy) = FRACTIONS[k % 4];
        let particle = (k / 4) % 50;
        fr.push(name.to_string());
        pa.push(format!("{}{particle:02}", &name[..1]));
        frame.push((k / 200) as i64);
        // Heavy right tail of c_D: a few per cent of frames with a bad flow area.
        let tail = if unit.sample(&mut rng) > 2.0 {
            2.0
        } else {
            0.0
        };
        cd.push(mcd * (1.0 + 0.2 * unit.sample(&mut rng)) + tail);
        cl.push((mcl + 0.15 * unit.sample(&mut rng)).abs());
        let v = mvy * (1.0 + 0.1 * unit.sample(&mut rng));
        vy.push(v);
        re.push(1.204 * v * 0.03 / 1.813e-5);
    }
    DataFrame::new_infer_height(vec![
        Column::new("fraction".into(), fr),
        Column::new("particle".into(), pa),
        Column::new("frame".into(), frame),
        Column::new("cd".into(), cd),
        Column::new("cl".into(), cl),
        Column::new("vy_mps".into(), vy),
        Column::new("re".into(), re),
    ])
    .unwrap_or_else(|e| fail(&format!("rows: {e}")))
}

fn fail(msg: &str) -> ! {
    eprintln!("aggregate: {msg}");
    std::process::exit(1)
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let (Some(n), Some(out)) = (
        args.get(1).and_then(|s| s.parse::<usize>().ok()),
        args.get(2),
    ) else {
        eprintln!("usage: aggregate ROWS OUT_DIR");
        std::process::exit(2);
    };
    let out = Path::new(out);
    std::fs::create_dir_all(out).unwrap_or_else(|e| fail(&format!("{}: {e}", out.display())));
    let mut input = rows(n);
    write_table(&mut input, &out.join("rows.parquet")).unwrap_or_else(|e| fail(&e.to_string()));
    let cd_edges: Vec<f64> = (0..=20).map(|k| 0.2 * k as f64).collect();
    let cl_edges: Vec<f64> = (0..=20).map(|k| 0.1 * k as f64).collect();

    let start = Instant::now();
    let flagged =
        flag_outliers(input, 1.5, "fraction", true).unwrap_or_else(|e| fail(&e.to_string()));
    let fractions = statistics(&flagged, &["fraction"]).unwrap_or_else(|e| fail(&e.to_string()));
    let particles =
        statistics(&flagged, &["fraction", "particle"]).unwrap_or_else(|e| fail(&e.to_string()));
    let hist_cd = histogram(&flagged, "cd", &cd_edges).unwrap_or_else(|e| fail(&e.to_string()));
    let hist_cl = histogram(&flagged, "cl", &cl_edges).unwrap_or_else(|e| fail(&e.to_string()));
    let seconds = start.elapsed().as_secs_f64();

    let mut hist = hist_cd
        .vstack(&hist_cl)
        .unwrap_or_else(|e| fail(&format!("histograms: {e}")));
    for (mut df, name) in [(fractions, "fractions.csv"), (particles, "particles.csv")] {
        write_csv(&mut df, &out.join(name)).unwrap_or_else(|e| fail(&e.to_string()));
    }
    write_csv(&mut hist, &out.join("histograms.csv")).unwrap_or_else(|e| fail(&e.to_string()));
    println!("{n} {seconds:.6}");
}
