//! `dragflow init lab DIR`: a laboratory's project folder, as `cargo new` makes a crate's.
//!
//! It writes the lab front end (`lab.toml`) and the measurement it includes
//! (`measure.toml`), both the very files in `pipelines/` (compiled in, so a project made
//! by this binary runs the measurement this binary was tested with), the two manifests
//! with their header rows, the calibration folders and a README of the layout. A folder
//! that exists and is not empty is refused: nothing of a user's is overwritten.

use std::io::Write;
use std::path::Path;

use super::{CliError, CmdResult};

/// The lab front end, as in `pipelines/lab.toml`.
const LAB_TOML: &str = include_str!("../../pipelines/lab.toml");
/// The measurement both front ends include, as in `pipelines/measure.toml`.
const MEASURE_TOML: &str = include_str!("../../pipelines/measure.toml");
/// The particle manifest's columns (lab.toml's header explains each).
pub const PARTICLES_HEADER: &str = "particle,fraction,mass_g,colmap,mesh,mesh_units,method,thickness_mm,smooth_k,voxel_spacing,normals,max_row_px\n";
/// The drop manifest's columns.
pub const DROPS_HEADER: &str =
    "drop,particle,recording,left,right,fps,right_offset_frames,sample_bits\n";
/// The README of a new lab folder.
const README: &str = include_str!("init_lab_readme.md");

/// What `init` can make.
#[derive(Clone, Copy, Debug, clap::ValueEnum)]
pub enum Template {
    /// A laboratory's recordings, photogrammetry and calibration (lab.toml).
    Lab,
}

/// `dragflow init TEMPLATE DIR`.
#[derive(clap::Args)]
pub struct InitCmd {
    /// What to make.
    template: Template,
    /// The folder (new, or empty).
    dir: std::path::PathBuf,
}

impl InitCmd {
    /// Runs the command.
    pub fn exec(self) -> CmdResult {
        init(self.template, &self.dir)
    }
}

/// Makes a project from `template` in `dir`.
pub fn init(template: Template, dir: &Path) -> CmdResult {
    match template {
        Template::Lab => init_lab(dir),
    }
}

fn init_lab(dir: &Path) -> CmdResult {
    match std::fs::symlink_metadata(dir) {
        Ok(m) if m.file_type().is_symlink() => {
            return Err(CliError::bad_input(format!(
                "error: {} is a symbolic link; give a new folder",
                dir.display()
            )));
        }
        Ok(m) if !m.is_dir() => {
            return Err(CliError::bad_input(format!(
                "error: {} exists and is not a folder",
                dir.display()
            )));
        }
        Ok(_) => {
            let mut entries = std::fs::read_dir(dir).map_err(|e| {
                CliError::bad_input(format!("error: reading {}: {e}", dir.display()))
            })?;
            if entries.next().is_some() {
                return Err(CliError::bad_input(format!(
                    "error: {} is not empty; `dragflow init lab` writes into a new or empty folder only",
                    dir.display()
                )));
            }
        }
        Err(_) => std::fs::create_dir_all(dir)
            .map_err(|e| CliError::failed(format!("error: creating {}: {e}", dir.display())))?,
    }
    for sub in [
        "lab",
        "lab/calibration",
        "lab/calibration/left",
        "lab/calibration/right",
    ] {
        let d = dir.join(sub);
        std::fs::create_dir(&d)
            .map_err(|e| CliError::failed(format!("error: creating {}: {e}", d.display())))?;
    }
    let files: [(&str, &str); 5] = [
        ("lab.toml", LAB_TOML),
        ("measure.toml", MEASURE_TOML),
        ("lab/particles.csv", PARTICLES_HEADER),
        ("lab/drops.csv", DROPS_HEADER),
        ("README.md", README),
    ];
    for (rel, text) in files {
        let path = dir.join(rel);
        // create_new: never through a link or over a file someone put there meanwhile.
        let mut f = std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&path)
            .map_err(|e| CliError::failed(format!("error: creating {}: {e}", path.display())))?;
        f.write_all(text.as_bytes())
            .map_err(|e| CliError::failed(format!("error: writing {}: {e}", path.display())))?;
    }
    println!(
        "created {}: lab.toml, measure.toml, lab/particles.csv, lab/drops.csv, lab/calibration/{{left,right}}/, README.md\n\
         fill in the manifests (README.md says what each column means), then: dragflow run {}",
        dir.display(),
        dir.join("lab.toml").display()
    );
    Ok(0)
}
