//! Crash-safe file writes: temporary file, fsync, rename, fsync of the directory.

use std::fs::{self, File};
use std::io::Write;
use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering};

use crate::{CacheError, Result};

static COUNTER: AtomicU64 = AtomicU64::new(0);

/// A name for a temporary file that no other thread or process uses, on this machine or
/// on another one sharing the cache over a network file system (process ids repeat
/// across machines, so a random token of this process is part of the name).
pub(crate) fn unique_name(prefix: &str) -> String {
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    format!(
        "{prefix}-{}-{:016x}-{n}",
        std::process::id(),
        process_token()
    )
}

/// 64 random bits, drawn once per process.
fn process_token() -> u64 {
    static TOKEN: std::sync::OnceLock<u64> = std::sync::OnceLock::new();
    *TOKEN.get_or_init(|| {
        let mut b = [0u8; 8];
        let random = File::open("/dev/urandom")
            .and_then(|mut f| std::io::Read::read_exact(&mut f, &mut b))
            .is_ok();
        if random {
            u64::from_le_bytes(b)
        } else {
            // No /dev/urandom: the clock's nanoseconds, mixed with the pid.
            let t = std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map(|d| d.as_nanos() as u64)
                .unwrap_or(0);
            t ^ (u64::from(std::process::id()) << 40)
        }
    })
}

/// The process's umask, read once from `/proc/self/status` (setting the umask is the
/// only other way to learn it, and not safe with other threads about); `None` where it
/// cannot be read.
pub fn umask() -> Option<u32> {
    static MASK: std::sync::OnceLock<Option<u32>> = std::sync::OnceLock::new();
    *MASK.get_or_init(|| {
        let status = fs::read_to_string("/proc/self/status").ok()?;
        let mask = status.lines().find_map(|l| l.strip_prefix("Umask:"))?;
        u32::from_str_radix(mask.trim(), 8).ok()
    })
}

/// The folder `path` is in: its parent, or `.` for a bare name (whose parent is "").
pub fn folder_of(path: &Path) -> &Path {
    match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    }
}

/// Fsyncs a directory so that a rename inside it is durable.
pub fn fsync_dir(dir: &Path) -> Result<()> {
    let f = File::open(dir).map_err(CacheError::io("opening directory", dir))?;
    f.sync_all()
        .map_err(CacheError::io("syncing directory", dir))
}

/// Writes `bytes` to `dest` atomically: readers see the old file or the whole new one.
/// `tmp_dir` must be on the same file system as `dest`.
pub fn write_atomic(tmp_dir: &Path, dest: &Path, bytes: &[u8]) -> Result<()> {
    write_atomic_mode(tmp_dir, dest, bytes, 0o666)
}

/// [`write_atomic`] of a file only its owner may read or write (mode 0600 whatever the
/// umask): the tickets and outcomes a Slurm run leaves on a shared file system.
pub fn write_private(tmp_dir: &Path, dest: &Path, bytes: &[u8]) -> Result<()> {
    write_atomic_mode(tmp_dir, dest, bytes, 0o600)
}

/// [`write_atomic`] with the new file's mode (less the umask).
fn write_atomic_mode(tmp_dir: &Path, dest: &Path, bytes: &[u8], mode: u32) -> Result<()> {
    use std::os::unix::fs::OpenOptionsExt;
    let tmp = tmp_dir.join(unique_name("w"));
    let result = (|| {
        // Exclusive: never through a link or over a file someone put there.
        let mut f = fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .mode(mode)
            .open(&tmp)
            .map_err(CacheError::io("creating", &tmp))?;
        f.write_all(bytes)
            .map_err(CacheError::io("writing", &tmp))?;
        f.sync_all().map_err(CacheError::io("syncing", &tmp))?;
        drop(f);
        if let Some(parent) = dest.parent() {
            fs::create_dir_all(parent).map_err(CacheError::io("creating directory", parent))?;
        }
        fs::rename(&tmp, dest).map_err(CacheError::io("renaming into", dest))?;
        if let Some(parent) = dest.parent() {
            fsync_dir(parent)?;
        }
        Ok(())
    })();
    if result.is_err() {
        let _ = fs::remove_file(&tmp);
    }
    result
}

/// Writes `bytes` to `dest` through a new file beside it (a random name, created
/// exclusively) renamed over `dest`: whatever was at `dest`, a file or a link someone
/// planted, is replaced, never written through. Not synced: for results written out
/// for people (`show --out`, exports), where a crash loses nothing that cannot be
/// written again.
pub fn write_new(dest: &Path, bytes: &[u8]) -> Result<()> {
    replace_with(dest, |f| f.write_all(bytes))
}

/// Copies the file `src` to `dest` as [`write_new`] writes: never through a link at
/// `dest`.
pub fn copy_new(src: &Path, dest: &Path) -> Result<()> {
    let mut from = File::open(src).map_err(CacheError::io("opening", src))?;
    replace_with(dest, |f| std::io::copy(&mut from, f).map(|_| ()))
}

/// A new file beside `dest` filled by `fill`, then renamed over `dest`.
pub(crate) fn replace_with(
    dest: &Path,
    fill: impl FnOnce(&mut File) -> std::io::Result<()>,
) -> Result<()> {
    let tmp = folder_of(dest).join(unique_name(".new"));
    let result = (|| {
        let mut f = fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&tmp)
            .map_err(CacheError::io("creating", &tmp))?;
        fill(&mut f).map_err(CacheError::io("writing", &tmp))?;
        drop(f);
        fs::rename(&tmp, dest).map_err(CacheError::io("renaming into", dest))
    })();
    if result.is_err() {
        let _ = fs::remove_file(&tmp);
    }
    result
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::fs::symlink;

    #[test]
    fn new_files_replace_planted_links_and_never_write_through_them() {
        let d = tempfile::tempdir().unwrap();
        let victim = d.path().join("thesis.tex");
        fs::write(&victim, b"keep").unwrap();
        let out = d.path().join("out");
        fs::create_dir(&out).unwrap();
        symlink(&victim, out.join("table.csv")).unwrap();
        symlink(d.path().join("absent"), out.join("dangling.csv")).unwrap();
        write_new(&out.join("table.csv"), b"a,b\n").unwrap();
        copy_new(&out.join("table.csv"), &out.join("dangling.csv")).unwrap();
        assert_eq!(fs::read(&victim).unwrap(), b"keep");
        assert!(
            !d.path().join("absent").exists(),
            "no file made at a link's target"
        );
        for f in ["table.csv", "dangling.csv"] {
            let m = fs::symlink_metadata(out.join(f)).unwrap();
            assert!(m.is_file(), "{f}");
            assert_eq!(fs::read(out.join(f)).unwrap(), b"a,b\n");
        }
        // Nothing left beside them.
        assert_eq!(fs::read_dir(&out).unwrap().count(), 2);
    }
}
