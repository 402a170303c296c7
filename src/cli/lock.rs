//! The command line's side of lockfiles, whose format, making, reading and writing are
//! `dragflow_engine::lockfile`: this program's identity, and lockfile errors as exit
//! codes (2 for a file that is not a lockfile or cannot be read, 1 for a failure while
//! making or writing one).

use std::path::Path;

use dragflow_cache::Store;
use dragflow_engine::lockfile::LockError;
pub use dragflow_engine::lockfile::{
    FileHash, LockedNode, Lockfile, Program, lockfile_path, register,
};
use dragflow_engine::record::NodeRecord;

use super::{CliError, Loaded};

/// This program: its version, the source revision it was built from, the BLAS it loaded.
pub fn program() -> Program {
    Program::this_process(env!("CARGO_PKG_VERSION"), env!("DRAGFLOW_REVISION"))
}

/// A lockfile error as the command line reports it.
fn cli_error(e: LockError) -> CliError {
    if e.is_bad_input() {
        CliError::bad_input(format!("error: {e}"))
    } else {
        CliError::failed(format!("error: {e}"))
    }
}

/// The lockfile of a finished run of `l` (or of a plan where everything is cached).
pub fn lock_of(l: &Loaded, store: &Store, records: &[NodeRecord]) -> Result<Lockfile, CliError> {
    Lockfile::of(
        &l.pipeline,
        &l.graph,
        &dragflow_nodes::registry(),
        store,
        records,
        program(),
    )
    .map_err(cli_error)
}

/// Reads a lockfile (exit 2 if it is not one).
pub fn read_lock(path: &Path) -> Result<Lockfile, CliError> {
    Lockfile::read(path).map_err(cli_error)
}

/// Writes a lockfile (pretty, sorted, with a final newline).
pub fn write_lock(lock: &Lockfile, path: &Path) -> Result<(), CliError> {
    lock.write(path).map_err(cli_error)
}
