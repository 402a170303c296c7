//! Build script of the `dragflow` binary.
//!
//! - `DRAGFLOW_REVISION`: the source revision (`git describe`-like: the commit, `+dirty`
//!   if tracked files had uncommitted changes when built, `unknown` outside a git
//!   checkout), recorded in lockfiles and run records.
//! - A library search path that prefers the reference BLAS and LAPACK where Debian and
//!   Ubuntu install them. OpenCV hands its larger linear solves (the Levenberg–Marquardt
//!   steps of stereo calibration) to LAPACK; with ATLAS, which Debian prefers when it is
//!   installed, their last digits depend on where the heap puts the buffers, so the same
//!   calibration differed between runs (~1e-11). The reference kernels do not. The path
//!   is an RPATH (not RUNPATH) so that it also applies to OpenCV's own dependencies; where
//!   the directories do not exist the system's choice stands.

use std::path::Path;
use std::process::Command;

fn git(args: &[&str]) -> Option<String> {
    let out = Command::new("git").args(args).output().ok()?;
    out.status
        .success()
        .then(|| String::from_utf8_lossy(&out.stdout).trim().to_string())
}

fn main() {
    let revision = match git(&["rev-parse", "--short=12", "HEAD"]) {
        Some(rev) => {
            let dirty = git(&["status", "--porcelain", "--untracked-files=no"])
                .is_some_and(|s| !s.is_empty());
            if dirty { format!("{rev}+dirty") } else { rev }
        }
        None => "unknown".to_string(),
    };
    println!("cargo:rustc-env=DRAGFLOW_REVISION={revision}");
    if let Some(git_dir) = git(&["rev-parse", "--git-dir"]) {
        let git_dir = Path::new(&git_dir);
        for f in ["HEAD", "index"] {
            println!("cargo:rerun-if-changed={}", git_dir.join(f).display());
        }
        if let Some(head_ref) = git(&["symbolic-ref", "-q", "HEAD"]) {
            println!(
                "cargo:rerun-if-changed={}",
                git_dir.join(head_ref).display()
            );
        }
    }
    // A tracked file edited without `git add` makes the tree dirty too.
    for dir in ["build.rs", "Cargo.toml", "src", "engine", "nodes", "cache"] {
        println!("cargo:rerun-if-changed={dir}");
    }

    let os = std::env::var("CARGO_CFG_TARGET_OS").unwrap_or_default();
    let arch = std::env::var("CARGO_CFG_TARGET_ARCH").unwrap_or_default();
    if os == "linux" {
        let lib = format!("/usr/lib/{arch}-linux-gnu");
        println!(
            "cargo:rustc-link-arg-bins=-Wl,--disable-new-dtags,-rpath,{lib}/blas:{lib}/lapack"
        );
    }
}
