//! Scratch directories for jobs, handed back and reused.
//!
//! Directories are what a quick job's overhead is mostly made of: on ext4 a `mkdir` and
//! its `rmdir` cost about 0.2 ms together (an inode and a directory block allocated, then
//! freed and discarded, and the next allocation scans past the recently freed inodes),
//! and an `exec` job uses eight of them. A file costs a tenth of that. So a scratch that
//! is given back is emptied right away down to the directories its job asked for (its
//! *layout*), and kept; the next job that asks for the same layout gets it without any
//! directory being made or removed. A job always starts from exactly its layout, every
//! directory in it empty: nothing a previous job wrote survives, not even an empty
//! directory, a symbolic link in place of a directory or a changed permission.
//!
//! A layout may also name files that its job writes whole before it reads them, such as
//! the copies of its inputs and its logs. Small ones are kept instead of removed, so
//! that the next job writes into the same inodes: on a file system without a journal,
//! ext4 makes every new inode skip the inodes freed in the last few seconds (reading the
//! inode table for each), which made file creation the largest kernel cost of a chain of
//! quick jobs. They are not emptied either: truncating a file that still has unwritten
//! data makes ext4 write it out first (about 1 ms), so the next job overwrites them in
//! place ([`crate::Store::copy_object`] does) or truncates them when they are empty
//! already. A kept file is one link, of a regular file, with the mode a new one would
//! get; anything else is removed.

use std::collections::BTreeSet;
use std::fs;
use std::os::unix::fs::PermissionsExt;
use std::path::{Component, Path, PathBuf};
use std::sync::{Arc, Mutex};

use crate::atomic::unique_name;
use crate::{CacheError, Result};

/// The most emptied scratch directories kept for reuse; more are removed.
const MAX_POOLED: usize = 64;

/// The mode of every scratch directory (set explicitly, so that a reused one can be
/// checked against it; `tmp/` above keeps the user's umask).
const DIR_MODE: u32 = 0o755;

/// What a scratch holds between jobs: directories (each with all its ancestors) and the
/// files kept empty, all relative to the scratch root.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub(crate) struct Layout {
    dirs: BTreeSet<PathBuf>,
    files: BTreeSet<PathBuf>,
}

/// A scratch directory under the store's `tmp/`. Dropping it empties it down to its
/// layout and gives it back for reuse (or removes it, if it cannot be emptied).
#[derive(Debug)]
pub struct Scratch {
    path: PathBuf,
    layout: Layout,
    pool: Arc<ScratchPool>,
}

impl Scratch {
    /// The directory.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let layout = std::mem::take(&mut self.layout);
        // Empty it now, so what the job wrote does not hold disk space while it waits.
        if reset(&self.path, &layout).is_ok() && self.pool.give_back(&self.path, &layout) {
            return;
        }
        let _ = fs::remove_dir_all(&self.path);
    }
}

/// Emptied scratch directories waiting for their next job; shared by clones of a store.
#[derive(Debug, Default)]
pub(crate) struct ScratchPool {
    free: Mutex<Vec<(PathBuf, Layout)>>,
}

impl ScratchPool {
    /// A scratch under `tmp` holding exactly the directories of `layout`, each empty.
    pub(crate) fn take(
        self: &Arc<Self>,
        tmp: &Path,
        label: &str,
        layout: Layout,
    ) -> Result<Scratch> {
        let reused = self.free.lock().ok().and_then(|mut free| {
            // The same layout if there is one (nothing to change), else the most recent.
            let i = free
                .iter()
                .rposition(|(_, l)| *l == layout)
                .or_else(|| free.len().checked_sub(1))?;
            Some(free.swap_remove(i))
        });
        let path = match reused {
            Some((path, had)) if had == layout => path,
            Some((path, _)) => {
                if reset(&path, &layout).is_err() {
                    let _ = fs::remove_dir_all(&path);
                    return self.fresh(tmp, label, layout);
                }
                path
            }
            None => return self.fresh(tmp, label, layout),
        };
        Ok(Scratch {
            path,
            layout,
            pool: Arc::clone(self),
        })
    }

    fn fresh(self: &Arc<Self>, tmp: &Path, label: &str, layout: Layout) -> Result<Scratch> {
        let safe: String = label
            .chars()
            .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
            .take(40)
            .collect();
        let path = tmp.join(unique_name(&safe));
        fs::create_dir_all(&path).map_err(CacheError::io("creating directory", &path))?;
        set_mode(&path)?;
        // Held from here on, so a failure below still removes the directory.
        let mut scratch = Scratch {
            path,
            layout: Layout::default(),
            pool: Arc::clone(self),
        };
        make_layout(&scratch.path, &layout, &BTreeSet::new())?;
        scratch.layout = layout;
        Ok(scratch)
    }

    /// Keeps an emptied scratch for reuse; false when the pool is full.
    fn give_back(&self, path: &Path, layout: &Layout) -> bool {
        let Ok(mut free) = self.free.lock() else {
            return false;
        };
        if free.len() >= MAX_POOLED {
            return false;
        }
        free.push((path.to_path_buf(), layout.clone()));
        true
    }
}

impl Drop for ScratchPool {
    fn drop(&mut self) {
        if let Ok(free) = self.free.get_mut() {
            for (path, _) in free.drain(..) {
                let _ = fs::remove_dir_all(&path);
            }
        }
    }
}

/// The layout of `dirs` and `files` (relative paths without `..`); a file's directory
/// belongs to the layout too. A path that is absolute or leaves the scratch is an error.
pub(crate) fn layout_of(dirs: &[PathBuf], files: &[PathBuf]) -> Result<Layout> {
    let mut layout = Layout::default();
    for (path, is_file) in dirs
        .iter()
        .map(|d| (d, false))
        .chain(files.iter().map(|f| (f, true)))
    {
        let mut at = PathBuf::new();
        let mut names = Vec::new();
        for c in path.components() {
            match c {
                Component::Normal(name) => names.push(name),
                Component::CurDir => {}
                _ => return Err(CacheError::UnsafePath(path.display().to_string())),
            }
        }
        let last = if is_file { names.pop() } else { None };
        if is_file && last.is_none() {
            return Err(CacheError::UnsafePath(path.display().to_string()));
        }
        for name in names {
            at.push(name);
            layout.dirs.insert(at.clone());
        }
        if let Some(name) = last {
            layout.files.insert(at.join(name));
        }
    }
    if let Some(both) = layout.files.iter().find(|f| layout.dirs.contains(*f)) {
        return Err(CacheError::UnsafePath(format!(
            "{} is both a file and a directory of the scratch",
            both.display()
        )));
    }
    Ok(layout)
}

/// Makes the scratch at `root` hold exactly the directories of `layout`, empty, with
/// their mode.
fn reset(root: &Path, layout: &Layout) -> Result<()> {
    let io = |e: std::io::Error| CacheError::io("emptying scratch directory", root)(e);
    let meta = fs::symlink_metadata(root).map_err(io)?;
    if !meta.is_dir() {
        // Replaced by a link (or a file): never emptied through it; the caller removes
        // the link itself.
        return Err(CacheError::Unsafe {
            path: root.to_path_buf(),
            why: "is no longer a directory (a link?): not emptied through it".into(),
        });
    }
    if meta.permissions().mode() & 0o7777 != DIR_MODE {
        set_mode(root)?;
    }
    let mut found = BTreeSet::new();
    prune(root, Path::new(""), layout, &mut found).map_err(io)?;
    make_layout(root, layout, &found)
}

/// Removes everything below `dir` that is not in `layout` (`rel` is `dir` relative to
/// the scratch root); the directories of the layout are kept, emptied, and get their
/// mode back; its files are kept where [`keepable`]. Symbolic links are
/// removed, never followed. The layout's directories that were there go into `found`.
fn prune(
    dir: &Path,
    rel: &Path,
    layout: &Layout,
    found: &mut BTreeSet<PathBuf>,
) -> std::io::Result<()> {
    for entry in fs::read_dir(dir)? {
        let entry = entry?;
        let path = entry.path();
        let child = rel.join(entry.file_name());
        let ty = entry.file_type()?;
        if ty.is_dir() && layout.dirs.contains(&child) {
            if entry.metadata()?.permissions().mode() & 0o7777 != DIR_MODE {
                fs::set_permissions(&path, fs::Permissions::from_mode(DIR_MODE))?;
            }
            prune(&path, &child, layout, found)?;
            found.insert(child);
        } else if ty.is_file() && layout.files.contains(&child) && keepable(&entry.metadata()?) {
            // Kept as it is, for the next job to overwrite.
        } else if ty.is_dir() {
            fs::remove_dir_all(&path)?;
        } else {
            fs::remove_file(&path)?;
        }
    }
    Ok(())
}

/// Makes the directories of `layout` below `root` that are not in `found`.
fn make_layout(root: &Path, layout: &Layout, found: &BTreeSet<PathBuf>) -> Result<()> {
    // Sorted, so every parent comes before its children.
    for rel in layout.dirs.difference(found) {
        let path = root.join(rel);
        match fs::create_dir(&path) {
            Ok(()) => set_mode(&path)?,
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists && path.is_dir() => {}
            Err(e) => return Err(CacheError::io("creating directory", &path)(e)),
        }
    }
    Ok(())
}

/// Files larger than this are removed, not kept: a pooled scratch should not hold on to
/// the disk space of big inputs, and for those the inode is the smaller cost.
const MAX_KEPT_FILE: u64 = 1 << 20;

/// Whether a file of a layout may be kept for the next job: a small regular file whose
/// only link is this one (overwriting a file that is also linked elsewhere, say into
/// the store, would change that too) and whose mode is what `create` gives a new file.
fn keepable(meta: &fs::Metadata) -> bool {
    use std::os::unix::fs::MetadataExt;
    meta.is_file()
        && meta.len() <= MAX_KEPT_FILE
        && meta.nlink() == 1
        && new_file_mode().is_some_and(|m| meta.permissions().mode() & 0o7777 == m)
}

/// The mode `create` gives a new file: 0o666 less the umask, read from
/// `/proc/self/status` (setting the umask is the only other way to read it, and not
/// safe with other threads about). `None` where it cannot be read: then no file is kept.
fn new_file_mode() -> Option<u32> {
    crate::umask().map(|mask| 0o666 & !mask)
}

fn set_mode(dir: &Path) -> Result<()> {
    fs::set_permissions(dir, fs::Permissions::from_mode(DIR_MODE))
        .map_err(CacheError::io("setting the mode of", dir))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Store;

    /// Every path below `root`, relative, with a `/` after directories, sorted.
    fn listing(root: &Path) -> Vec<String> {
        fn walk(root: &Path, dir: &Path, out: &mut Vec<String>) {
            for e in fs::read_dir(dir).unwrap() {
                let e = e.unwrap();
                let rel = e.path().strip_prefix(root).unwrap().display().to_string();
                if e.file_type().unwrap().is_dir() {
                    out.push(format!("{rel}/"));
                    walk(root, &e.path(), out);
                } else {
                    out.push(rel);
                }
            }
        }
        let mut out = Vec::new();
        walk(root, root, &mut out);
        out.sort();
        out
    }

    fn dirs(list: &[&str]) -> Vec<PathBuf> {
        list.iter().map(PathBuf::from).collect()
    }

    #[test]
    fn a_reused_scratch_holds_exactly_its_layout_whatever_the_last_job_left() {
        let d = tempfile::tempdir().unwrap();
        let store = Store::open(d.path().join("c")).unwrap();
        let layout = dirs(&["out/out", "work/in/prev", "work/home"]);
        let s = store.scratch_with("job", &layout, &[]).unwrap();
        let root = s.path().to_path_buf();
        let want = [
            "out/",
            "out/out/",
            "work/",
            "work/home/",
            "work/in/",
            "work/in/prev/",
        ];
        assert_eq!(listing(&root), want);
        // A job leaves files, directories, a link in place of a layout directory, a
        // layout directory it may not write to, and removes another.
        fs::write(root.join("out/x.txt"), b"x").unwrap();
        fs::create_dir_all(root.join("work/home/.cache/deep")).unwrap();
        fs::write(root.join("work/home/.cache/deep/f"), b"f").unwrap();
        fs::remove_dir(root.join("work/in/prev")).unwrap();
        std::os::unix::fs::symlink(d.path(), root.join("work/in/prev")).unwrap();
        fs::set_permissions(root.join("work/home"), fs::Permissions::from_mode(0o500)).unwrap();
        fs::remove_dir(root.join("out/out")).unwrap();
        fs::write(root.join("stray"), b"s").unwrap();
        drop(s);
        // What the link pointed to is untouched.
        assert!(d.path().join("c").is_dir());
        let again = store.scratch_with("next", &layout, &[]).unwrap();
        assert_eq!(again.path(), root, "the same directory is reused");
        assert_eq!(listing(&root), want);
        for rel in want {
            let meta = fs::symlink_metadata(root.join(rel)).unwrap();
            assert!(meta.is_dir());
            assert_eq!(meta.permissions().mode() & 0o7777, DIR_MODE, "{rel}");
        }
    }

    #[test]
    fn a_scratch_replaced_by_a_link_is_not_emptied_through_it() {
        let d = tempfile::tempdir().unwrap();
        let store = Store::open(d.path().join("cache")).unwrap();
        let outside = d.path().join("outside");
        fs::create_dir_all(outside.join("out")).unwrap();
        fs::write(outside.join("out/precious"), b"keep").unwrap();
        let s = store.scratch_with("job", &dirs(&["out"]), &[]).unwrap();
        let root = s.path().to_path_buf();
        fs::remove_dir_all(&root).unwrap();
        std::os::unix::fs::symlink(&outside, &root).unwrap();
        drop(s);
        assert_eq!(fs::read(outside.join("out/precious")).unwrap(), b"keep");
        assert!(fs::symlink_metadata(&root).is_err(), "the link stays");
        // The next scratch is a real directory again.
        let next = store.scratch_with("job", &dirs(&["out"]), &[]).unwrap();
        assert!(fs::symlink_metadata(next.path()).unwrap().is_dir());
    }

    #[test]
    fn another_layout_is_pruned_and_completed_and_the_pool_goes_with_the_store() {
        let d = tempfile::tempdir().unwrap();
        let store = Store::open(d.path().join("c")).unwrap();
        let a = store
            .scratch_with("a", &dirs(&["out/log", "work/in/x/0", "work/in/x/1"]), &[])
            .unwrap();
        let root = a.path().to_path_buf();
        drop(a);
        let b = store
            .scratch_with("b", &dirs(&["out/table", "work/in/x/1"]), &[])
            .unwrap();
        assert_eq!(b.path(), root);
        assert_eq!(
            listing(&root),
            [
                "out/",
                "out/table/",
                "work/",
                "work/in/",
                "work/in/x/",
                "work/in/x/1/"
            ]
        );
        // Two at once are two directories; both come back.
        let c = store.scratch("c").unwrap();
        assert_ne!(c.path(), root);
        assert!(listing(c.path()).is_empty());
        drop((b, c));
        let tmp = store.tmp_root();
        assert_eq!(fs::read_dir(&tmp).unwrap().count(), 2);
        let clone = store.clone();
        drop(store);
        assert_eq!(
            fs::read_dir(&tmp).unwrap().count(),
            2,
            "a clone keeps the pool"
        );
        drop(clone);
        assert_eq!(fs::read_dir(&tmp).unwrap().count(), 0);
    }

    #[test]
    fn small_files_of_the_layout_keep_their_inode_unless_shared_changed_or_large() {
        use std::os::unix::fs::MetadataExt;
        let d = tempfile::tempdir().unwrap();
        let store = Store::open(d.path().join("c")).unwrap();
        let files = dirs(&[
            "work/in/a.txt",
            "work/in/b.txt",
            "work/in/c.txt",
            "work/in/big.bin",
            "out/log/stdout.txt",
        ]);
        let s = store.scratch_with("job", &[], &files).unwrap();
        let root = s.path().to_path_buf();
        assert_eq!(listing(&root), ["out/", "out/log/", "work/", "work/in/"]);
        for f in &files {
            fs::write(root.join(f), b"content").unwrap();
        }
        let ino = |rel: &str| fs::metadata(root.join(rel)).unwrap().ino();
        let (a, stdout) = (ino("work/in/a.txt"), ino("out/log/stdout.txt"));
        // b is linked elsewhere too (emptying it would empty that), c was chmod-ed.
        fs::hard_link(root.join("work/in/b.txt"), d.path().join("b-elsewhere")).unwrap();
        fs::set_permissions(
            root.join("work/in/c.txt"),
            fs::Permissions::from_mode(0o600),
        )
        .unwrap();
        fs::write(root.join("work/in/extra.txt"), b"x").unwrap();
        fs::File::create(root.join("work/in/big.bin"))
            .unwrap()
            .set_len(MAX_KEPT_FILE + 1)
            .unwrap();
        drop(s);
        let again = store.scratch_with("next", &[], &files).unwrap();
        assert_eq!(again.path(), root);
        assert_eq!(
            listing(&root),
            [
                "out/",
                "out/log/",
                "out/log/stdout.txt",
                "work/",
                "work/in/",
                "work/in/a.txt"
            ]
        );
        assert_eq!(
            (ino("work/in/a.txt"), ino("out/log/stdout.txt")),
            (a, stdout)
        );
        assert_eq!(fs::read(d.path().join("b-elsewhere")).unwrap(), b"content");
        // Without the files in its layout, a job gets none of them.
        drop(again);
        let other = store
            .scratch_with("other", &dirs(&["work/in"]), &[])
            .unwrap();
        assert_eq!(listing(other.path()), ["work/", "work/in/"]);
    }

    #[test]
    fn layouts_stay_inside_the_scratch() {
        assert!(layout_of(&dirs(&["work/../../etc"]), &[]).is_err());
        assert!(layout_of(&dirs(&["/etc"]), &[]).is_err());
        assert!(layout_of(&[], &dirs(&["work/../x"])).is_err());
        assert!(layout_of(&dirs(&["work/a"]), &dirs(&["work/a"])).is_err());
        let l = layout_of(&dirs(&["./work/./in"]), &dirs(&["out/log/stdout.txt"])).unwrap();
        let paths = |v: &[&str]| v.iter().map(PathBuf::from).collect::<BTreeSet<_>>();
        assert_eq!(l.dirs, paths(&["out", "out/log", "work", "work/in"]));
        assert_eq!(l.files, paths(&["out/log/stdout.txt"]));
    }
}
