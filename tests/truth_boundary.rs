//! The boundary between the simulator's truth and the measurement: only the simulator
//! (`synth.*`), the reports that compare with the truth (`report.*`) and the mesh
//! generator that writes it (`synth.shape` in mesh/kind.rs) may read or write
//! `particle.json`. A measurement kind that reached for it (as `mesh.properties` once
//! did for the mass) would pass its validation by reading the answer. The scan covers
//! the node kinds (`nodes/src`; the binary in `src/` only dispatches commands) and
//! allows all of `report/`, whose kinds exist to compare with the truth.

use std::path::{Path, PathBuf};

/// Source files allowed to touch the simulated particle's truth.
fn allowed(rel: &str) -> bool {
    rel.starts_with("synth/")
        || rel.starts_with("report/")
        || rel == "mesh/particle.rs"
        || rel == "mesh/kind.rs"
        || rel == "mesh/mod.rs"
}

/// What reading or writing the truth looks like in code (the `mesh::Particle` type is
/// only had through these; `coeffs` has a `Particle` of its own, the measured one).
const TRUTH_API: [&str; 3] = ["load_particle", "PARTICLE_FILE", "particle.json"];

fn sources(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            sources(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

/// Whether `line` uses `word` as a whole identifier, outside a comment.
fn uses(line: &str, word: &str) -> bool {
    let code = line.split("//").next().unwrap_or("");
    code.match_indices(word).any(|(at, _)| {
        let before = code[..at].chars().next_back();
        let after = code[at + word.len()..].chars().next();
        let ident = |c: Option<char>| c.is_some_and(|c| c.is_alphanumeric() || c == '_');
        !ident(before) && !ident(after)
    })
}

#[test]
fn measurement_kinds_do_not_read_the_simulators_truth() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("nodes/src");
    let mut files = Vec::new();
    sources(&root, &mut files);
    files.sort();
    assert!(files.len() > 50, "found {} sources", files.len());
    let mut offences = Vec::new();
    let mut seen_allowed = 0;
    for file in &files {
        let rel = file
            .strip_prefix(&root)
            .unwrap()
            .to_string_lossy()
            .replace('\\', "/");
        let text = std::fs::read_to_string(file).unwrap();
        for (n, line) in text.lines().enumerate() {
            for word in TRUTH_API {
                if uses(line, word) {
                    if allowed(&rel) {
                        seen_allowed += 1;
                    } else {
                        offences.push(format!("nodes/src/{rel}:{}: {}", n + 1, line.trim()));
                    }
                }
            }
        }
    }
    assert!(
        offences.is_empty(),
        "measurement code touches the simulated particle's truth:\n{}",
        offences.join("\n")
    );
    // The scan sees the truth where it is meant to be (the simulator reads it).
    assert!(seen_allowed >= 5, "{seen_allowed}");
}

#[test]
fn the_scan_finds_what_it_looks_for() {
    assert!(uses(
        "let (m, p) = load_particle(ctx, a)?;",
        "load_particle"
    ));
    assert!(uses("ctx.read_file(a, PARTICLE_FILE)?", "PARTICLE_FILE"));
    assert!(!uses(
        "// load_particle is for the simulator",
        "load_particle"
    ));
    assert!(!uses("reload_particles(x)", "load_particle"));
}
