//! Reading a text file that someone else may have written, with a limit: a pipeline's
//! includes, its manifests, a cache's registered roots. Without one, `include =
//! "/dev/zero"` or a root naming a huge file would read until memory runs out.

use std::io::Read;
use std::path::Path;

/// The largest pipeline file or include read (TOML written by people).
pub const PIPELINE_LIMIT: u64 = 16 << 20;
/// The largest manifest read (a CSV of particles or drops: millions of rows fit).
pub const MANIFEST_LIMIT: u64 = 512 << 20;
/// The largest small record read (a registered root, a lockfile).
pub const RECORD_LIMIT: u64 = 64 << 20;

/// The file's text, refused when it holds more than `limit` bytes (checked while
/// reading, so a device or a file that keeps growing is refused too) or is not UTF-8.
pub fn read_text(path: &Path, limit: u64) -> std::io::Result<String> {
    let f = std::fs::File::open(path)?;
    let mut text = String::new();
    f.take(limit + 1).read_to_string(&mut text)?;
    if text.len() as u64 > limit {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            format!(
                "the file holds more than {} MiB, more than this file may hold",
                limit >> 20
            ),
        ));
    }
    Ok(text)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn small_files_read_and_large_or_endless_ones_are_refused() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("a.toml");
        std::fs::write(&p, "x = 1\n").unwrap();
        assert_eq!(read_text(&p, 6).unwrap(), "x = 1\n");
        let e = read_text(&p, 5).unwrap_err();
        assert!(e.to_string().contains("more than"), "{e}");
        // A device that never ends.
        let e = read_text(Path::new("/dev/zero"), 1 << 20).unwrap_err();
        assert!(e.to_string().contains("more than 1 MiB"), "{e}");
    }
}
