//! Paths named by files others write (bundles, baselines, lockfiles, tickets) kept inside
//! the folder they belong to.
//!
//! A baseline edited in a pull request, a bundle from a reviewer or a ticket on a shared
//! file system may name `../keep.txt`, `/home/me/.ssh/config`, or a path through a link
//! someone planted in the folder. Every such path goes through [`confined`] before
//! anything is read, written or deleted at it: relative, normal components only, and no
//! link among the parts that exist.

use std::path::{Component, Path, PathBuf};

/// `rel` (as a file names it) below `base`: refused, with the path in the message, when
/// it is empty, absolute, has a `..` (or any component that is not a plain name), or
/// passes through a symbolic link below `base`. `base` itself may be a link (the user's
/// choice); the parts of `rel` that do not exist yet are fine (they will be created).
pub fn confined(base: &Path, rel: &str) -> Result<PathBuf, String> {
    let p = Path::new(rel);
    let mut out = base.to_path_buf();
    let mut parts = 0;
    for c in p.components() {
        match c {
            Component::Normal(name) => {
                out.push(name);
                parts += 1;
                match std::fs::symlink_metadata(&out) {
                    Ok(m) if m.file_type().is_symlink() => {
                        return Err(format!(
                            "`{rel}` passes through a symbolic link ({}): refused, a path named by \
                             a file must stay in {}",
                            out.display(),
                            base.display()
                        ));
                    }
                    _ => {}
                }
            }
            Component::CurDir => {}
            Component::ParentDir => {
                return Err(format!(
                    "`{rel}` leaves {} (`..`): refused, a path named by a file must stay in its folder",
                    base.display()
                ));
            }
            Component::RootDir | Component::Prefix(_) => {
                return Err(format!(
                    "`{rel}` is absolute: refused, a path named by a file must be relative to {}",
                    base.display()
                ));
            }
        }
    }
    if parts == 0 {
        return Err(format!("`{rel}` names no file"));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plain_relative_paths_stay_and_others_are_refused_by_name() {
        let d = tempfile::tempdir().unwrap();
        let base = d.path();
        assert_eq!(confined(base, "a/b.csv").unwrap(), base.join("a/b.csv"));
        assert_eq!(confined(base, "./a/./b.csv").unwrap(), base.join("a/b.csv"));
        for (bad, says) in [
            ("../keep.txt", "`../keep.txt` leaves"),
            ("a/../../x", "`a/../../x` leaves"),
            ("a/../b", "`a/../b` leaves"),
            ("/etc/passwd", "`/etc/passwd` is absolute"),
            ("", "names no file"),
            (".", "names no file"),
        ] {
            let e = confined(base, bad).unwrap_err();
            assert!(e.contains(says), "{bad}: {e}");
        }
    }

    #[test]
    fn a_planted_link_on_the_way_is_refused() {
        let d = tempfile::tempdir().unwrap();
        let base = d.path().join("baseline");
        std::fs::create_dir_all(base.join("real")).unwrap();
        std::fs::create_dir(d.path().join("elsewhere")).unwrap();
        std::os::unix::fs::symlink(d.path().join("elsewhere"), base.join("inst")).unwrap();
        std::os::unix::fs::symlink(d.path().join("elsewhere/f"), base.join("real/f.csv")).unwrap();
        assert!(
            confined(&base, "inst/out/t.csv")
                .unwrap_err()
                .contains("symbolic link")
        );
        assert!(
            confined(&base, "real/f.csv")
                .unwrap_err()
                .contains("symbolic link")
        );
        assert!(confined(&base, "real/new.csv").is_ok());
        // The base itself may be a link.
        let via = d.path().join("via");
        std::os::unix::fs::symlink(&base, &via).unwrap();
        assert!(confined(&via, "real/new.csv").is_ok());
    }
}
