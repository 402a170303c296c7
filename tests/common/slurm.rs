//! The local Slurm the Slurm tests share (`scripts/slurm-local.sh` starts it): whether it
//! answers, and the turn each test takes with it.

use std::process::Command;
use std::sync::{Mutex, MutexGuard};

/// The tests take turns: several count the job arrays that appear in Slurm meanwhile, so
/// another module's jobs must not appear then. One lock for every module of the binary.
static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

/// Whether a Slurm controller answers and has a usable node. Where
/// `DRAGFLOW_REQUIRE_SLURM` is set, one that does not is a failure, not a skip.
pub fn slurm_up() -> bool {
    let up = Command::new("sinfo")
        .args(["-h", "-o", "%T"])
        .output()
        .is_ok_and(|o| {
            o.status.success()
                && String::from_utf8_lossy(&o.stdout)
                    .lines()
                    .any(|l| ["idle", "mixed", "allocated"].contains(&l.trim()))
        });
    if !up {
        assert!(
            std::env::var_os("DRAGFLOW_REQUIRE_SLURM").is_none(),
            "DRAGFLOW_REQUIRE_SLURM is set but no Slurm answers (sinfo); see scripts/slurm-local.sh"
        );
        eprintln!(
            "skipping: no Slurm here (start one with `source scripts/slurm-local.sh`, as root)"
        );
    }
    up
}

/// Takes this test's turn with Slurm; `None` (the test skips) where no Slurm answers.
pub fn slurm_turn() -> Option<MutexGuard<'static, ()>> {
    let turn = ONE_AT_A_TIME.lock().unwrap_or_else(|p| p.into_inner());
    slurm_up().then_some(turn)
}
