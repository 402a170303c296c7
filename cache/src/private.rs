//! The store's own directories, checked: none may be a symbolic link, and temporary and
//! scratch space is a directory private to the user (`tmp/u<uid>/`, mode 0700).
//!
//! A cache shared by a group (`chmod g+ws`, umask 002) is writable by every member. If
//! `tmp/` were shared, a colleague could plant a link under a name a run is about to
//! write, or swap `tmp/` itself for a link, and the run (or `gc`, emptying it) would
//! write or delete through it wherever the victim may. In a directory only its owner can
//! enter, nobody else can plant anything, so every name in it is safe to create, reuse
//! and remove; and a directory that is a link, or belongs to someone else, or lets others
//! in, is refused by name before anything is written into it.

use std::fs;
use std::os::unix::fs::{DirBuilderExt, MetadataExt, PermissionsExt};
use std::path::{Path, PathBuf};

use crate::{CacheError, Result};

/// The real directory at `path` (created if missing, with `mode`): refused when it is a
/// symbolic link or not a directory.
pub(crate) fn own_dir(path: &Path, mode: u32) -> Result<()> {
    match fs::DirBuilder::new()
        .recursive(true)
        .mode(mode)
        .create(path)
    {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {}
        Err(e) => return Err(CacheError::io("creating directory", path)(e)),
    }
    let meta = fs::symlink_metadata(path).map_err(CacheError::io("reading metadata of", path))?;
    if meta.file_type().is_symlink() {
        let to = fs::read_link(path)
            .map(|t| format!(" (to {})", t.display()))
            .unwrap_or_default();
        return Err(CacheError::Unsafe {
            path: path.to_path_buf(),
            why: format!(
                "is a symbolic link{to}: a cache's own directories must not be links (someone may \
                 have replaced it); remove the link and run again"
            ),
        });
    }
    if !meta.is_dir() {
        return Err(CacheError::Unsafe {
            path: path.to_path_buf(),
            why: "is not a directory".into(),
        });
    }
    Ok(())
}

/// The effective user id of this process.
pub(crate) fn euid() -> u32 {
    // SAFETY: geteuid has no preconditions and cannot fail.
    unsafe { libc::geteuid() }
}

/// This user's private directory inside `parent` (`parent/u<uid>`, mode 0700): created
/// if missing; refused when it is a link, belongs to another user, or cannot be made
/// private.
pub(crate) fn private_dir(parent: &Path) -> Result<PathBuf> {
    own_dir(parent, 0o777)?;
    let uid = euid();
    // Sticky, where it is ours to set: in a group-writable directory anyone may otherwise
    // rename another member's private directory away and put a link in its place
    // between the checks here and a later write.
    if let Ok(meta) = fs::symlink_metadata(parent)
        && meta.uid() == uid
        && meta.mode() & 0o1000 == 0
    {
        let _ = fs::set_permissions(
            parent,
            fs::Permissions::from_mode((meta.mode() & 0o7777) | 0o1000),
        );
    }
    let path = parent.join(format!("u{uid}"));
    own_dir(&path, 0o700)?;
    let meta = fs::symlink_metadata(&path).map_err(CacheError::io("reading metadata of", &path))?;
    if meta.uid() != uid {
        return Err(CacheError::Unsafe {
            path,
            why: format!(
                "belongs to user {} but is this user's ({uid}) private temporary directory: \
                 someone made it first; remove it and run again",
                meta.uid()
            ),
        });
    }
    if meta.mode() & 0o077 != 0 {
        // Ours, but others may enter (an older layout, or a umask-less copy): close it,
        // then empty it, since anything in it may have been planted.
        fs::set_permissions(&path, fs::Permissions::from_mode(0o700))
            .map_err(CacheError::io("making private", &path))?;
        empty_dir(&path);
    }
    Ok(path)
}

/// Removes what `dir` holds without following links: a link is removed, not what it
/// points to (`remove_dir_all` removes a link to a directory as a link).
pub(crate) fn empty_dir(dir: &Path) {
    if let Ok(rd) = fs::read_dir(dir) {
        for e in rd.flatten() {
            remove_entry(&e.path());
        }
    }
}

/// Removes one entry without following it if it is a link.
pub(crate) fn remove_entry(p: &Path) {
    let is_real_dir = fs::symlink_metadata(p).is_ok_and(|m| m.is_dir());
    let _ = if is_real_dir {
        fs::remove_dir_all(p)
    } else {
        fs::remove_file(p)
    };
}

/// The regular file at `path`, opened for reading without following a link and without
/// blocking on a FIFO: in a directory others may write to (a group cache), a planted link
/// or FIFO is an error, not a way to make the reader read elsewhere or wait forever.
pub fn open_no_follow(path: &Path) -> std::io::Result<fs::File> {
    use std::os::unix::fs::OpenOptionsExt;
    let f = fs::OpenOptions::new()
        .read(true)
        .custom_flags(libc::O_NOFOLLOW | libc::O_NONBLOCK)
        .open(path)?;
    if !f.metadata()?.is_file() {
        return Err(not_a_file());
    }
    Ok(f)
}

/// The error of [`open_no_follow`] for a path that is not a regular file.
fn not_a_file() -> std::io::Error {
    std::io::Error::new(std::io::ErrorKind::InvalidInput, "is not a regular file")
}

/// Whether `e`, from [`open_no_follow`], says the path is a link or no regular file
/// (something planted, to be removed), rather than missing or unreadable.
pub(crate) fn is_planted(e: &std::io::Error) -> bool {
    // ELOOP: a link; ENXIO: a socket; InvalidInput: a directory, FIFO or device.
    matches!(e.raw_os_error(), Some(libc::ELOOP | libc::ENXIO))
        || e.kind() == std::io::ErrorKind::InvalidInput
}

/// The bytes of the file at `path` (see [`open_no_follow`]), refused past `limit` bytes.
pub fn read_no_follow(path: &Path, limit: u64) -> std::io::Result<Vec<u8>> {
    use std::io::Read;
    let f = open_no_follow(path)?;
    let mut bytes = Vec::new();
    f.take(limit.saturating_add(1)).read_to_end(&mut bytes)?;
    if bytes.len() as u64 > limit {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            format!("holds more than {limit} bytes"),
        ));
    }
    Ok(bytes)
}

/// A new file only its owner may read or write (mode 0600 whatever the umask) holding
/// `bytes`: created exclusively (an existing file or link at `path` is an error), not
/// synced. For files in a directory just made private, read by another process once
/// this one has closed them (a Slurm wave's tickets and script).
pub fn create_private_file(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    use std::io::Write;
    use std::os::unix::fs::OpenOptionsExt;
    let mut f = fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .mode(0o600)
        .open(path)?;
    f.write_all(bytes)
}

/// A directory only its owner may enter (mode 0700 whatever the umask), made anew: an
/// existing file or link at `path` is an error, never used.
pub fn create_private_dir(path: &Path) -> std::io::Result<()> {
    fs::DirBuilder::new().mode(0o700).create(path)?;
    // The umask may have taken bits away, never added any; set it exactly all the same.
    fs::set_permissions(path, fs::Permissions::from_mode(0o700))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::fs::symlink;

    #[test]
    fn a_private_directory_is_made_once_and_closed() {
        let d = tempfile::tempdir().unwrap();
        let p = private_dir(&d.path().join("tmp")).unwrap();
        assert_eq!(p, d.path().join("tmp").join(format!("u{}", euid())));
        let mode = fs::symlink_metadata(&p).unwrap().mode() & 0o777;
        assert_eq!(mode, 0o700);
        // Opened to the group, with something planted: closed and emptied.
        fs::write(p.join("planted"), b"x").unwrap();
        fs::set_permissions(&p, fs::Permissions::from_mode(0o770)).unwrap();
        let again = private_dir(&d.path().join("tmp")).unwrap();
        assert_eq!(again, p);
        assert_eq!(fs::symlink_metadata(&p).unwrap().mode() & 0o777, 0o700);
        assert!(!p.join("planted").exists());
    }

    #[test]
    fn links_in_place_of_the_directories_are_refused_and_left_alone() {
        let d = tempfile::tempdir().unwrap();
        let elsewhere = d.path().join("elsewhere");
        fs::create_dir(&elsewhere).unwrap();
        fs::write(elsewhere.join("precious"), b"keep").unwrap();
        // tmp/ itself a link.
        symlink(&elsewhere, d.path().join("tmp")).unwrap();
        let e = private_dir(&d.path().join("tmp")).unwrap_err().to_string();
        assert!(
            e.contains("is a symbolic link (to ") && e.contains("tmp"),
            "{e}"
        );
        // The private directory a link.
        let t2 = d.path().join("tmp2");
        fs::create_dir(&t2).unwrap();
        symlink(&elsewhere, t2.join(format!("u{}", euid()))).unwrap();
        let e = private_dir(&t2).unwrap_err().to_string();
        assert!(e.contains("is a symbolic link"), "{e}");
        assert_eq!(fs::read(elsewhere.join("precious")).unwrap(), b"keep");
    }

    #[test]
    fn a_store_whose_tmp_is_a_link_does_not_open_and_gc_follows_no_link() {
        let d = tempfile::tempdir().unwrap();
        let victim = d.path().join("victim");
        fs::create_dir(&victim).unwrap();
        fs::write(victim.join("thesis.tex"), b"keep").unwrap();
        let root = d.path().join("cache");
        crate::Store::open(&root).unwrap();
        // A colleague swaps tmp/ for a link to the victim's folder.
        fs::rename(root.join("tmp"), d.path().join("old-tmp")).unwrap();
        symlink(&victim, root.join("tmp")).unwrap();
        let e = crate::Store::open(&root).unwrap_err().to_string();
        assert!(
            e.contains(&format!("{}", root.join("tmp").display())) && e.contains("symbolic link"),
            "{e}"
        );
        assert_eq!(fs::read(victim.join("thesis.tex")).unwrap(), b"keep");
        // Put back; then links planted in the private directory and in the old shared
        // layout: gc removes the links, never what they point to.
        fs::remove_file(root.join("tmp")).unwrap();
        fs::rename(d.path().join("old-tmp"), root.join("tmp")).unwrap();
        let store = crate::Store::open(&root).unwrap();
        symlink(&victim, store.tmp_root().join("s-1-2-3")).unwrap();
        symlink(&victim, root.join("tmp").join("a-4-5-6")).unwrap();
        let guard = store.gc_guard(&mut || {}).unwrap();
        store.gc(&guard, &Default::default(), false).unwrap();
        assert_eq!(fs::read(victim.join("thesis.tex")).unwrap(), b"keep");
        assert!(fs::symlink_metadata(store.tmp_root().join("s-1-2-3")).is_err());
        assert!(fs::symlink_metadata(root.join("tmp").join("a-4-5-6")).is_err());
        assert!(store.tmp_root().is_dir());
    }

    #[test]
    fn emptying_removes_links_not_their_targets() {
        let d = tempfile::tempdir().unwrap();
        let outside = d.path().join("outside");
        fs::create_dir(&outside).unwrap();
        fs::write(outside.join("precious"), b"keep").unwrap();
        let dir = d.path().join("scratch");
        fs::create_dir_all(dir.join("real/deep")).unwrap();
        fs::write(dir.join("real/deep/f"), b"x").unwrap();
        symlink(&outside, dir.join("link-to-dir")).unwrap();
        symlink(outside.join("precious"), dir.join("link-to-file")).unwrap();
        symlink(&outside, dir.join("real/inner-link")).unwrap();
        empty_dir(&dir);
        assert_eq!(fs::read_dir(&dir).unwrap().count(), 0);
        assert_eq!(fs::read(outside.join("precious")).unwrap(), b"keep");
    }

    #[test]
    fn private_files_and_directories_let_no_one_else_in_and_no_link_through() {
        let d = tempfile::tempdir().unwrap();
        let wave = d.path().join("w00000");
        create_private_dir(&wave).unwrap();
        assert_eq!(fs::symlink_metadata(&wave).unwrap().mode() & 0o777, 0o700);
        // Made anew: a directory (or a link) already there is an error.
        assert!(create_private_dir(&wave).is_err());
        symlink(d.path(), d.path().join("w00001")).unwrap();
        assert!(create_private_dir(&d.path().join("w00001")).is_err());
        let f = wave.join("0.json");
        crate::write_private(&wave, &f, b"ticket").unwrap();
        assert_eq!(fs::symlink_metadata(&f).unwrap().mode() & 0o777, 0o600);
        assert_eq!(read_no_follow(&f, 6).unwrap(), b"ticket");
        let e = read_no_follow(&f, 5).unwrap_err().to_string();
        assert!(e.contains("more than 5 bytes"), "{e}");
        // A link planted in a file's place is not read through.
        fs::write(d.path().join("forged"), b"forged").unwrap();
        symlink(d.path().join("forged"), wave.join("1.json")).unwrap();
        assert!(read_no_follow(&wave.join("1.json"), 100).is_err());
        assert!(
            read_no_follow(&wave, 100).is_err(),
            "a directory is not a file"
        );
    }

    #[test]
    fn links_and_fifos_in_place_of_objects_and_entries_are_removed_not_read() {
        let d = tempfile::tempdir().unwrap();
        let store = crate::Store::open(d.path().join("c")).unwrap();
        let (h, _) = store.put_bytes(b"result").unwrap();
        let path = store.object_path(&h);
        // A co-tenant swaps the object for a link to an endless device, then a FIFO.
        fs::remove_file(&path).unwrap();
        symlink("/dev/zero", &path).unwrap();
        assert!(matches!(store.read_object(&h), Err(CacheError::Missing(_))));
        assert!(fs::symlink_metadata(&path).is_err(), "the link is removed");
        let fifo = std::ffi::CString::new(path.as_os_str().as_encoded_bytes()).unwrap();
        // SAFETY: a valid NUL-terminated path.
        assert_eq!(unsafe { libc::mkfifo(fifo.as_ptr(), 0o666) }, 0);
        let dest = d.path().join("copy");
        assert!(matches!(
            store.copy_object(&h, &dest),
            Err(CacheError::Missing(_))
        ));
        assert!(fs::symlink_metadata(&path).is_err(), "the FIFO is removed");
        // A directory, then a socket, in the object's place: removed too.
        fs::create_dir_all(path.join("deep")).unwrap();
        assert!(matches!(store.read_object(&h), Err(CacheError::Missing(_))));
        assert!(
            fs::symlink_metadata(&path).is_err(),
            "the directory is removed"
        );
        let socket = std::os::unix::net::UnixListener::bind(&path).unwrap();
        assert!(matches!(store.read_object(&h), Err(CacheError::Missing(_))));
        assert!(
            fs::symlink_metadata(&path).is_err(),
            "the socket is removed"
        );
        drop(socket);
        // Stored again, it is copied out over a link planted at the destination, which
        // is replaced (the victim keeps its bytes).
        store.put_bytes(b"result").unwrap();
        let victim = d.path().join("victim");
        fs::write(&victim, b"keep").unwrap();
        symlink(&victim, d.path().join("out")).unwrap();
        store.copy_object_new(&h, &d.path().join("out")).unwrap();
        assert_eq!(fs::read(&victim).unwrap(), b"keep");
        assert_eq!(fs::read(d.path().join("out")).unwrap(), b"result");
        assert!(
            fs::symlink_metadata(d.path().join("out"))
                .unwrap()
                .is_file()
        );
        // An action entry that is a link: no entry, and the link goes.
        let key = crate::hash_bytes(b"key");
        let entry = store.action_path(&key);
        fs::create_dir_all(entry.parent().unwrap()).unwrap();
        symlink("/dev/zero", &entry).unwrap();
        assert!(store.get_action(&key).unwrap().is_none());
        assert!(fs::symlink_metadata(&entry).is_err());
    }
}
