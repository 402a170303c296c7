//! Figures a test measures that the docs print (a calibration's errors on a second rig,
//! the coefficients of a tumbling drop, a perturbed station's mesh errors). Each test
//! hands its figures to `record` under a name; they are compared with the committed
//! `tests/baselines/figures/NAME.json`, so the test fails when they move, and
//! `scripts/figures.py` makes the docs' text from those files, so the docs cannot print a
//! figure the code no longer produces.
//!
//! After a change that is meant to move them: `DRAGFLOW_BLESS=1 cargo test --test integration NAME::`
//! writes the files anew; then `python3 scripts/figures.py`, review and commit together.
//!
//! The comparison is `baseline check`'s for a JSON file (dragflow_nodes::compare): numbers
//! agree within 1e-6 relative (plus 1e-12), the tolerance the study's golden outputs use
//! (tests/baselines/study/tolerances.toml says why); everything else, the structure
//! included, must be equal.

use std::path::PathBuf;

use dragflow_engine::Tolerance;
use dragflow_nodes::compare::compare_file;
use serde_json::Value;

/// The committed file of figures `name`.
pub fn path(name: &str) -> PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/baselines/figures")
        .join(format!("{name}.json"))
}

/// Compares the measured `figures` with the committed ones (or, with DRAGFLOW_BLESS=1,
/// writes them); panics naming every figure that moved.
pub fn record(name: &str, figures: &Value) {
    let file = path(name);
    let text = serde_json::to_string_pretty(figures).unwrap() + "\n";
    if std::env::var_os("DRAGFLOW_BLESS").is_some_and(|v| v == "1") {
        std::fs::create_dir_all(file.parent().unwrap()).unwrap();
        std::fs::write(&file, text).unwrap();
        eprintln!("figures: wrote {}", file.display());
        return;
    }
    let committed = std::fs::read(&file).unwrap_or_else(|e| {
        panic!(
            "{}: {e}; measured now:\n{text}(DRAGFLOW_BLESS=1 writes it)",
            file.display()
        )
    });
    // The comparison `baseline check` makes of a JSON file, value by value by path.
    let tolerance = Tolerance {
        rtol: 1e-6,
        atol: 1e-12,
    };
    let cmp = compare_file(
        &format!("{name}.json"),
        text.as_bytes(),
        &committed,
        &|_| tolerance,
    );
    let out = cmp.describe();
    assert!(
        cmp.within(),
        "the figures `{name}` moved from {} (the docs print them; after a change meant to \
         move them: DRAGFLOW_BLESS=1 cargo test, then python3 scripts/figures.py):\n  {}",
        file.display(),
        out.join("\n  ")
    );
}
