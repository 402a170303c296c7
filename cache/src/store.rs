//! The store: objects, trees, action entries, locks and the stat cache.

use std::collections::BTreeMap;
use std::fs::{self, File};
use std::io::{Read, Write};
use std::os::unix::fs::MetadataExt;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use serde::{Deserialize, Serialize};

use crate::atomic::{fsync_dir, unique_name, write_atomic};
use crate::lock::{KeyLock, Locking, StoreGuard};
use crate::scratch::{Scratch, ScratchPool, layout_of};
use crate::stat::{FileSignature, StatEntry, now_ns};
use crate::{CacheError, Hash, Result, Tree, hash_bytes, hash_file};

/// The largest action or stat entry read (entries are a few hundred bytes; a file
/// beyond this in their place was not written by dragflow).
const ENTRY_LIMIT: u64 = 16 << 20;
/// What an object file looked like right after it was stored. If `stat` still says the
/// same on a later cache hit, the object was not touched since and need not be rehashed;
/// any write to it (even one that restores the mtime) changes its ctime.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct ObjectStamp {
    /// Inode number.
    pub ino: u64,
    /// Size in bytes.
    pub size: u64,
    /// Modification time, ns.
    pub mtime_ns: i128,
    /// Status change time, ns.
    pub ctime_ns: i128,
}

impl ObjectStamp {
    fn of(meta: &fs::Metadata) -> ObjectStamp {
        let s = FileSignature::of(meta);
        ObjectStamp {
            ino: s.ino,
            size: s.size,
            mtime_ns: s.mtime_ns,
            ctime_ns: s.ctime_ns,
        }
    }
}

/// Objects up to this size are checked and kept instead of replaced when staged again.
const SMALL_OBJECT: u64 = 64 * 1024;

/// Number of lock files keys are spread over.
const LOCK_STRIPES: u16 = 1024;

/// Renames `src` to `dest`, creating the shard directory only when it is missing (the
/// common case needs one system call).
fn rename_into(src: &Path, dest: &Path) -> Result<()> {
    match fs::rename(src, dest) {
        Ok(()) => Ok(()),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            if let Some(parent) = dest.parent() {
                fs::create_dir_all(parent).map_err(CacheError::io("creating directory", parent))?;
            }
            fs::rename(src, dest).map_err(CacheError::io("renaming into", dest))
        }
        Err(e) => Err(CacheError::io("renaming into", dest)(e)),
    }
}

/// An action entry: the result of computing one node key.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ActionEntry {
    /// Output port name -> tree hash.
    pub outputs: BTreeMap<String, Hash>,
    /// Every object the outputs need (trees and blobs) with its stamp at write time.
    pub objects: BTreeMap<Hash, ObjectStamp>,
    /// Free-form information from the engine (kind, seconds, ...).
    #[serde(default)]
    pub meta: serde_json::Value,
}

/// A content-addressed store rooted at a directory.
#[derive(Clone, Debug)]
pub struct Store {
    root: PathBuf,
    /// This user's private temporary directory, `tmp/u<uid>` (see `private`).
    tmp: PathBuf,
    locking: Locking,
    scratch_pool: Arc<ScratchPool>,
    /// Small objects this process found good, with their stamp then (see
    /// `existing_good`).
    checked_objects: Arc<Mutex<BTreeMap<Hash, ObjectStamp>>>,
}

const SUBDIRS: [&str; 7] = [
    "objects", "actions", "locks", "stat", "runs", "roots", "tmp",
];

impl Store {
    /// Opens (creating if needed) the store at `root`.
    pub fn open(root: impl Into<PathBuf>) -> Result<Store> {
        let root = root.into();
        fs::create_dir_all(&root).map_err(CacheError::io("creating directory", &root))?;
        // The root may be a link (the user's choice); what is inside may not.
        let root = root
            .canonicalize()
            .map_err(CacheError::io("resolving", &root))?;
        for d in SUBDIRS {
            crate::private::own_dir(&root.join(d), 0o777)?;
        }
        let tmp = crate::private::private_dir(&root.join("tmp"))?;
        let locking = Locking::for_store(&root, &tmp);
        Ok(Store {
            root,
            tmp,
            locking,
            scratch_pool: Arc::default(),
            checked_objects: Arc::default(),
        })
    }

    /// How this store locks (flock, or leases on a network file system).
    pub fn locking(&self) -> Locking {
        self.locking
    }

    /// The store directory.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// This user's private temporary directory, `tmp/u<uid>` (same file system as the
    /// objects, so renames are atomic; mode 0700, so nobody else can plant a link in it).
    pub fn tmp_root(&self) -> PathBuf {
        self.tmp.clone()
    }

    /// Directory of run records.
    pub fn runs_dir(&self) -> PathBuf {
        self.root.join("runs")
    }

    /// Directory of registered lockfiles.
    pub fn roots_dir(&self) -> PathBuf {
        self.root.join("roots")
    }

    /// An empty scratch directory under `tmp/`, emptied and given back for reuse when the
    /// returned guard drops.
    pub fn scratch(&self, label: &str) -> Result<Scratch> {
        self.scratch_with(label, &[], &[])
    }

    /// A scratch directory under `tmp/` that holds exactly the directories `dirs`
    /// (relative paths, with their parents), all empty, and perhaps the files `files`,
    /// empty: the caller creates those, truncating, before it reads any. A scratch given
    /// back with the same layout is reused as it is: see [`Scratch`].
    pub fn scratch_with(
        &self,
        label: &str,
        dirs: &[PathBuf],
        files: &[PathBuf],
    ) -> Result<Scratch> {
        self.scratch_pool
            .take(&self.tmp_root(), label, layout_of(dirs, files)?)
    }

    /// Hold shared for the length of a run; garbage collection waits for it. `on_wait`
    /// is called once, before waiting, if a collection holds the store.
    pub fn run_guard(&self, on_wait: &mut dyn FnMut()) -> Result<StoreGuard> {
        StoreGuard::shared(&self.root.join("store.lock"), self.locking, on_wait)
    }

    /// Exclusive hold for garbage collection. `on_wait` is called once, before waiting,
    /// if runs hold the store.
    pub fn gc_guard(&self, on_wait: &mut dyn FnMut()) -> Result<StoreGuard> {
        StoreGuard::exclusive(&self.root.join("store.lock"), self.locking, on_wait)
    }

    fn sharded(&self, dir: &str, h: &Hash) -> PathBuf {
        let hex = h.to_hex();
        self.root.join(dir).join(&hex[..2]).join(&hex[2..])
    }

    /// Where the object `h` lives.
    pub fn object_path(&self, h: &Hash) -> PathBuf {
        self.sharded("objects", h)
    }

    /// Whether the object exists (its content is not checked).
    pub fn has_object(&self, h: &Hash) -> bool {
        self.object_path(h).is_file()
    }

    // ----- objects -------------------------------------------------------------------

    /// Moves the file at `path` (on the store's file system, e.g. in a scratch directory)
    /// into the store under its hash, and returns the hash, size and stamp.
    pub fn put_file(&self, path: &Path) -> Result<(Hash, u64, ObjectStamp)> {
        let f = File::open(path).map_err(CacheError::io("opening", path))?;
        f.sync_all().map_err(CacheError::io("syncing", path))?;
        drop(f);
        let h = hash_file(path)?;
        let dest = self.object_path(&h);
        self.install(path, &dest)?;
        let meta = fs::metadata(&dest).map_err(CacheError::io("reading metadata of", &dest))?;
        Ok((h, meta.size(), ObjectStamp::of(&meta)))
    }

    /// Stores bytes as an object.
    pub fn put_bytes(&self, bytes: &[u8]) -> Result<(Hash, ObjectStamp)> {
        let h = hash_bytes(bytes);
        let dest = self.object_path(&h);
        write_atomic(&self.tmp_root(), &dest, bytes)?;
        let meta = fs::metadata(&dest).map_err(CacheError::io("reading metadata of", &dest))?;
        Ok((h, ObjectStamp::of(&meta)))
    }

    /// Like [`Store::put_file`], but without waiting for the disk: the object is visible
    /// at once and durable after the next [`Store::sync`]. Write entries naming staged
    /// objects only after that sync, so a crash never leaves an entry without its objects.
    /// The file is moved into the store, or left where it is when the store has a good
    /// copy already.
    pub fn stage_file(&self, path: &Path) -> Result<(Hash, u64, ObjectStamp)> {
        let h = hash_file(path)?;
        let dest = self.object_path(&h);
        if let Some(meta) = self.existing_good(&h, &dest) {
            // Left for the caller's scratch to reuse or remove (a new inode costs more
            // than keeping this one).
            return Ok((h, meta.size(), ObjectStamp::of(&meta)));
        }
        rename_into(path, &dest)?;
        let meta = fs::metadata(&dest).map_err(CacheError::io("reading metadata of", &dest))?;
        Ok((h, meta.size(), ObjectStamp::of(&meta)))
    }

    /// A small object that is already stored and still hashes right: staging it again
    /// would only cost a new inode. (Large ones are simply replaced: rehashing them would
    /// cost more than the rename.)
    ///
    /// An object checked once by this process is trusted while its stamp stays the same
    /// (the same rule as cache hits): a quick job's empty logs and its log tree are the
    /// same objects every time, and reading them again for every job showed in profiles.
    fn existing_good(&self, h: &Hash, dest: &Path) -> Option<fs::Metadata> {
        let meta = fs::symlink_metadata(dest).ok().filter(|m| m.is_file())?;
        if meta.len() > SMALL_OBJECT {
            return None;
        }
        let stamp = ObjectStamp::of(&meta);
        let checked = |known: &BTreeMap<Hash, ObjectStamp>| known.get(h) == Some(&stamp);
        if self.checked_objects.lock().is_ok_and(|k| checked(&k)) {
            return Some(meta);
        }
        let bytes = crate::private::read_no_follow(dest, SMALL_OBJECT).ok()?;
        if hash_bytes(&bytes) != *h {
            return None;
        }
        if let Ok(mut known) = self.checked_objects.lock() {
            known.insert(*h, stamp);
        }
        Some(meta)
    }

    /// Like [`Store::put_bytes`], durable after the next [`Store::sync`].
    pub fn stage_bytes(&self, bytes: &[u8]) -> Result<(Hash, ObjectStamp)> {
        let h = hash_bytes(bytes);
        let dest = self.object_path(&h);
        if let Some(meta) = self.existing_good(&h, &dest) {
            return Ok((h, ObjectStamp::of(&meta)));
        }
        let tmp = self.tmp_root().join(unique_name("s"));
        fs::write(&tmp, bytes).map_err(CacheError::io("writing", &tmp))?;
        rename_into(&tmp, &dest)?;
        let meta = fs::metadata(&dest).map_err(CacheError::io("reading metadata of", &dest))?;
        Ok((h, ObjectStamp::of(&meta)))
    }

    /// Stages a tree (see [`Store::stage_bytes`]).
    pub fn stage_tree(&self, tree: &Tree) -> Result<(Hash, ObjectStamp)> {
        self.stage_bytes(&tree.encode())
    }

    /// Writes an action entry atomically (temporary file, rename) without waiting for the
    /// disk; it is durable after the next [`Store::sync`]. Every object it names must
    /// already be durable.
    pub fn stage_action(&self, key: &Hash, entry: &ActionEntry) -> Result<()> {
        let dest = self.action_path(key);
        let tmp = self.tmp_root().join(unique_name("a"));
        fs::write(&tmp, encode_entry(entry)).map_err(CacheError::io("writing", &tmp))?;
        rename_into(&tmp, &dest)
    }

    /// Makes everything staged so far durable: one `syncfs` of the store's file system,
    /// which costs about one fsync however many files were staged (group commit).
    pub fn sync(&self) -> Result<()> {
        let dir = File::open(&self.root).map_err(CacheError::io("opening", &self.root))?;
        // SAFETY: syncfs only reads the file descriptor, which `dir` keeps open.
        let rc = unsafe { libc::syncfs(std::os::fd::AsRawFd::as_raw_fd(&dir)) };
        if rc == 0 {
            Ok(())
        } else {
            Err(CacheError::io("syncing the file system of", &self.root)(
                std::io::Error::last_os_error(),
            ))
        }
    }

    /// Renames a synced file into place. An existing object is replaced: the new bytes
    /// are known good, the old ones might have been damaged.
    fn install(&self, src: &Path, dest: &Path) -> Result<()> {
        let parent = dest.parent().unwrap_or(&self.root);
        fs::create_dir_all(parent).map_err(CacheError::io("creating directory", parent))?;
        fs::rename(src, dest).map_err(CacheError::io("renaming into", dest))?;
        fsync_dir(parent)
    }

    /// Reads an object and verifies its hash. A corrupt object is deleted.
    pub fn read_object(&self, h: &Hash) -> Result<Vec<u8>> {
        let path = self.object_path(h);
        let bytes = match crate::private::read_no_follow(&path, u64::MAX) {
            Ok(b) => b,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                return Err(CacheError::Missing(*h));
            }
            Err(e) if crate::private::is_planted(&e) => {
                // A link or FIFO in an object's place: removed (never followed), and the
                // object is missing, so it is computed again.
                self.discard_object(h);
                return Err(CacheError::Missing(*h));
            }
            Err(e) => return Err(CacheError::io("reading", &path)(e)),
        };
        let actual = hash_bytes(&bytes);
        if actual != *h {
            self.discard_object(h);
            return Err(CacheError::Corrupt { hash: *h, actual });
        }
        Ok(bytes)
    }

    /// Rehashes an object file; a corrupt one is deleted.
    pub fn verify_object(&self, h: &Hash) -> Result<()> {
        let path = self.object_path(h);
        if !path.is_file() {
            return Err(CacheError::Missing(*h));
        }
        let actual = hash_file(&path)?;
        if actual != *h {
            self.discard_object(h);
            return Err(CacheError::Corrupt { hash: *h, actual });
        }
        Ok(())
    }

    /// Cheap check for a cache hit: if the object's stat still equals the stamp taken when
    /// it was written, it is untouched; otherwise it is rehashed.
    pub fn check_object(&self, h: &Hash, stamp: &ObjectStamp) -> Result<()> {
        let path = self.object_path(h);
        match fs::metadata(&path) {
            Ok(meta) if ObjectStamp::of(&meta) == *stamp => Ok(()),
            Ok(_) => self.verify_object(h),
            Err(_) => Err(CacheError::Missing(*h)),
        }
    }

    /// Copies an object to `dest` (replacing the content of an existing file), hashing
    /// while copying; on a mismatch `dest` and the object are deleted and
    /// [`CacheError::Corrupt`] is returned.
    pub fn copy_object(&self, h: &Hash, dest: &Path) -> Result<()> {
        let src = self.open_object(h)?;
        if let Some(parent) = dest.parent()
            && !parent.is_dir()
        {
            fs::create_dir_all(parent).map_err(CacheError::io("creating directory", parent))?;
        }
        // Written in place and cut to length afterwards, not truncated first: an existing
        // `dest` is usually a reused scratch file (see `Scratch`), and truncating a file
        // with unwritten data makes ext4 write that data out first.
        let mut out = fs::OpenOptions::new()
            .write(true)
            .create(true)
            .truncate(false)
            .open(dest)
            .map_err(CacheError::io("creating", dest))?;
        let old_len = out
            .metadata()
            .map_err(CacheError::io("reading metadata of", dest))?
            .len();
        let copied = self.copy_checked(h, src, &mut out, dest);
        if let Err(e) = copied {
            drop(out);
            let _ = fs::remove_file(dest);
            return Err(e);
        }
        let written = copied?;
        if old_len > written {
            out.set_len(written)
                .map_err(CacheError::io("writing", dest))?;
        }
        Ok(())
    }

    /// [`Store::copy_object`] into a new file renamed over `dest` (see
    /// [`crate::write_new`]): for folders people name (`show --out`), where a link
    /// planted at `dest` must be replaced, not written through. The new file is written
    /// through the handle that created it, never reopened by name.
    pub fn copy_object_new(&self, h: &Hash, dest: &Path) -> Result<()> {
        let src = self.open_object(h)?;
        let tmp = crate::folder_of(dest).join(crate::atomic::unique_name(".new"));
        let result = fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&tmp)
            .map_err(CacheError::io("creating", &tmp))
            .and_then(|mut out| self.copy_checked(h, src, &mut out, &tmp))
            .and_then(|_| fs::rename(&tmp, dest).map_err(CacheError::io("renaming into", dest)));
        if result.is_err() {
            let _ = fs::remove_file(&tmp);
        }
        result
    }

    /// The object's file, opened for reading: [`CacheError::Missing`] where there is
    /// none, or where something else was planted in its place (then removed).
    fn open_object(&self, h: &Hash) -> Result<File> {
        let path = self.object_path(h);
        match crate::private::open_no_follow(&path) {
            Ok(f) => Ok(f),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Err(CacheError::Missing(*h)),
            Err(e) if crate::private::is_planted(&e) => {
                self.discard_object(h);
                Err(CacheError::Missing(*h))
            }
            Err(e) => Err(CacheError::io("opening", &path)(e)),
        }
    }

    /// Copies the open object `src` into `out` (named `dest` in messages), hashing on the
    /// way; the bytes written, or [`CacheError::Corrupt`] (the object is then deleted).
    fn copy_checked(&self, h: &Hash, mut src: File, out: &mut File, dest: &Path) -> Result<u64> {
        let path = self.object_path(h);
        let mut hasher = blake3::Hasher::new();
        let mut buf = vec![0u8; 1 << 16];
        let mut written = 0u64;
        loop {
            let n = src
                .read(&mut buf)
                .map_err(CacheError::io("reading", &path))?;
            if n == 0 {
                break;
            }
            hasher.update(&buf[..n]);
            out.write_all(&buf[..n])
                .map_err(CacheError::io("writing", dest))?;
            written += n as u64;
        }
        let actual: Hash = hasher.finalize().into();
        if actual != *h {
            self.discard_object(h);
            return Err(CacheError::Corrupt { hash: *h, actual });
        }
        Ok(written)
    }

    /// Deletes an object (used for corrupt ones).
    pub fn discard_object(&self, h: &Hash) {
        // A directory someone made in an object's place goes too (never through a link).
        crate::private::remove_entry(&self.object_path(h));
    }

    /// Stores a tree (as an object) and returns its hash and stamp.
    pub fn put_tree(&self, tree: &Tree) -> Result<(Hash, ObjectStamp)> {
        self.put_bytes(&tree.encode())
    }

    /// Reads and verifies a tree.
    pub fn read_tree(&self, h: &Hash) -> Result<Tree> {
        let bytes = self.read_object(h)?;
        Tree::decode(&bytes).map_err(|reason| CacheError::Damaged {
            path: self.object_path(h),
            reason,
        })
    }

    // ----- action entries ------------------------------------------------------------

    /// Path of the action entry for `key`.
    pub fn action_path(&self, key: &Hash) -> PathBuf {
        self.sharded("actions", key)
    }

    /// Reads the action entry for `key`. A damaged entry is deleted and reported.
    pub fn get_action(&self, key: &Hash) -> Result<Option<ActionEntry>> {
        let path = self.action_path(key);
        let bytes = match crate::private::read_no_follow(&path, ENTRY_LIMIT) {
            Ok(b) => b,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(e) if crate::private::is_planted(&e) => {
                // Not an entry (a planted link, FIFO, socket or directory): removed,
                // never followed.
                crate::private::remove_entry(&path);
                return Ok(None);
            }
            Err(e) if e.kind() == std::io::ErrorKind::InvalidData => {
                // Larger than any entry dragflow writes: damaged, like an undecodable one.
                let _ = fs::remove_file(&path);
                return Err(CacheError::Damaged {
                    path,
                    reason: format!("{e}"),
                });
            }
            Err(e) => return Err(CacheError::io("reading", &path)(e)),
        };
        match decode_entry(&bytes) {
            Ok(entry) => Ok(Some(entry)),
            Err(reason) => {
                let _ = fs::remove_file(&path);
                Err(CacheError::Damaged { path, reason })
            }
        }
    }

    /// Writes the action entry for `key`. Call it last, after every object it names is
    /// stored: the entry's appearance is what makes the result visible.
    pub fn put_action(&self, key: &Hash, entry: &ActionEntry) -> Result<()> {
        write_atomic(
            &self.tmp_root(),
            &self.action_path(key),
            &encode_entry(entry),
        )
    }

    /// Removes an action entry (e.g. after one of its objects turned out corrupt).
    pub fn remove_action(&self, key: &Hash) {
        crate::private::remove_entry(&self.action_path(key));
    }

    /// Blocks until this process holds the lock for `key`.
    pub fn lock_key(&self, key: &Hash) -> Result<KeyLock> {
        KeyLock::acquire(&self.lock_path(key), *key, self.locking)
    }

    /// Keys share a fixed set of flock files (striping), so locking costs no new inode
    /// per key; two keys on one stripe merely wait for each other. Leases are files that
    /// come and go with their holder, so each key has its own: on a cluster two keys on
    /// one stripe would keep a whole allocation idle.
    fn lock_path(&self, key: &Hash) -> PathBuf {
        if self.locking == Locking::Lease {
            return self.root.join("locks").join(key.to_hex());
        }
        let stripe = u16::from_le_bytes([key.0[0], key.0[1]]) % LOCK_STRIPES;
        self.root.join("locks").join(format!("{stripe:04}"))
    }

    /// Takes the lock for `key` if it is free.
    pub fn try_lock_key(&self, key: &Hash) -> Result<Option<KeyLock>> {
        KeyLock::try_acquire(&self.lock_path(key), *key, self.locking)
    }

    // ----- stat cache ----------------------------------------------------------------

    /// Content hash of an external file, through the stat cache.
    pub fn hash_external(&self, path: &Path) -> Result<(Hash, u64)> {
        let abs = path
            .canonicalize()
            .map_err(CacheError::io("resolving", path))?;
        let meta = fs::metadata(&abs).map_err(CacheError::io("reading metadata of", &abs))?;
        let sig = FileSignature::of(&meta);
        let key_str = abs.to_string_lossy().to_string();
        let entry_path = self.sharded("stat", &hash_bytes(key_str.as_bytes()));
        if let Ok(bytes) = crate::private::read_no_follow(&entry_path, ENTRY_LIMIT)
            && let Ok(entry) = serde_json::from_slice::<StatEntry>(&bytes)
            && entry.trusted_for(&key_str, &sig)
        {
            return Ok((entry.hash, sig.size));
        }
        let h = hash_file(&abs)?;
        // Only record the hash if the file did not change while we read it.
        if FileSignature::read(&abs).ok() == Some(sig) {
            let entry = StatEntry {
                path: key_str,
                sig,
                hash: h,
                recorded_ns: now_ns(),
            };
            if let Ok(bytes) = serde_json::to_vec(&entry) {
                // A failed stat-cache write only costs a rehash next time.
                let _ = write_atomic(&self.tmp_root(), &entry_path, &bytes);
            }
        }
        Ok((h, sig.size))
    }
}

/// Entry format: a line with the blake3 of the JSON that follows, then the JSON. A torn
/// or edited entry fails the check and is treated as absent.
fn encode_entry(entry: &ActionEntry) -> Vec<u8> {
    let json = serde_json::to_vec(entry).unwrap_or_default();
    let mut out = hash_bytes(&json).to_hex().into_bytes();
    out.push(b'\n');
    out.extend_from_slice(&json);
    out
}

fn decode_entry(bytes: &[u8]) -> std::result::Result<ActionEntry, String> {
    let nl = bytes
        .iter()
        .position(|&b| b == b'\n')
        .ok_or("no checksum line")?;
    let want: Hash = std::str::from_utf8(&bytes[..nl])
        .map_err(|e| e.to_string())?
        .parse()
        .map_err(|e: CacheError| e.to_string())?;
    let json = &bytes[nl + 1..];
    if hash_bytes(json) != want {
        return Err("checksum mismatch".into());
    }
    serde_json::from_slice(json).map_err(|e| e.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::TreeEntry;

    fn store() -> (tempfile::TempDir, Store) {
        let d = tempfile::tempdir().unwrap();
        let s = Store::open(d.path().join("c")).unwrap();
        (d, s)
    }

    #[test]
    fn objects_round_trip_and_corruption_is_detected() {
        let (_d, s) = store();
        let (h, stamp) = s.put_bytes(b"hello").unwrap();
        assert_eq!(s.read_object(&h).unwrap(), b"hello");
        s.check_object(&h, &stamp).unwrap();
        fs::write(s.object_path(&h), b"hellp").unwrap();
        assert!(matches!(
            s.check_object(&h, &stamp),
            Err(CacheError::Corrupt { .. })
        ));
        assert!(!s.has_object(&h), "corrupt object must be discarded");
        assert!(matches!(s.read_object(&h), Err(CacheError::Missing(_))));
    }

    #[test]
    fn copy_object_verifies() {
        let (d, s) = store();
        let (h, _) = s.put_bytes(b"payload").unwrap();
        let dest = d.path().join("out/x");
        s.copy_object(&h, &dest).unwrap();
        assert_eq!(fs::read(&dest).unwrap(), b"payload");
        // Over a longer file, and over a shorter one: exactly the object's bytes.
        let (short, _) = s.put_bytes(b"pay").unwrap();
        s.copy_object(&short, &dest).unwrap();
        assert_eq!(fs::read(&dest).unwrap(), b"pay");
        s.copy_object(&h, &dest).unwrap();
        assert_eq!(fs::read(&dest).unwrap(), b"payload");
        fs::write(s.object_path(&h), b"paylo4d").unwrap();
        assert!(matches!(
            s.copy_object(&h, &dest),
            Err(CacheError::Corrupt { .. })
        ));
        assert!(!dest.exists());
    }

    #[test]
    fn put_file_moves_into_store() {
        let (_d, s) = store();
        let scratch = s.scratch("t").unwrap();
        let p = scratch.path().join("f");
        fs::write(&p, b"abc").unwrap();
        let (h, size, _) = s.put_file(&p).unwrap();
        assert_eq!(size, 3);
        assert_eq!(h, hash_bytes(b"abc"));
        assert!(!p.exists());
        assert_eq!(s.read_object(&h).unwrap(), b"abc");
    }

    #[test]
    fn action_entries_round_trip_and_damage_is_detected() {
        let (_d, s) = store();
        let mut tree = Tree::new("FileSet");
        let (bh, bstamp) = s.put_bytes(b"x").unwrap();
        tree.insert("x", TreeEntry { hash: bh, size: 1 }).unwrap();
        let (th, tstamp) = s.put_tree(&tree).unwrap();
        let key = hash_bytes(b"key");
        assert!(s.get_action(&key).unwrap().is_none());
        let entry = ActionEntry {
            outputs: [("out".to_string(), th)].into(),
            objects: [(bh, bstamp), (th, tstamp)].into(),
            meta: serde_json::json!({"kind": "exec"}),
        };
        s.put_action(&key, &entry).unwrap();
        assert_eq!(s.get_action(&key).unwrap().unwrap(), entry);
        assert_eq!(s.read_tree(&th).unwrap(), tree);
        // A torn write (truncated entry) is detected and removed.
        let path = s.action_path(&key);
        let bytes = fs::read(&path).unwrap();
        fs::write(&path, &bytes[..bytes.len() - 3]).unwrap();
        assert!(matches!(
            s.get_action(&key),
            Err(CacheError::Damaged { .. })
        ));
        assert!(s.get_action(&key).unwrap().is_none());
    }

    #[test]
    fn staged_objects_and_entries_read_back_after_sync() {
        let (_d, s) = store();
        let scratch = s.scratch("t").unwrap();
        let p = scratch.path().join("f");
        fs::write(&p, b"staged").unwrap();
        let (h, size, stamp) = s.stage_file(&p).unwrap();
        assert_eq!((h, size), (hash_bytes(b"staged"), 6));
        let (th, tstamp) = s.stage_tree(&Tree::new("FileSet")).unwrap();
        s.sync().unwrap();
        let key = hash_bytes(b"staged-key");
        let entry = ActionEntry {
            outputs: [("out".to_string(), th)].into(),
            objects: [(h, stamp), (th, tstamp)].into(),
            meta: serde_json::Value::Null,
        };
        s.stage_action(&key, &entry).unwrap();
        s.sync().unwrap();
        assert_eq!(s.get_action(&key).unwrap().unwrap(), entry);
        s.check_object(&h, &stamp).unwrap();
        assert_eq!(s.read_object(&h).unwrap(), b"staged");
    }

    #[test]
    fn key_locks_exclude_each_other() {
        let (_d, s) = store();
        let key = hash_bytes(b"k");
        let held = s.lock_key(&key).unwrap();
        assert!(s.try_lock_key(&key).unwrap().is_none());
        drop(held);
        assert!(s.try_lock_key(&key).unwrap().is_some());
    }

    #[test]
    fn stat_cache_detects_changes() {
        let (d, s) = store();
        let p = d.path().join("input.bin");
        fs::write(&p, b"one").unwrap();
        assert_eq!(s.hash_external(&p).unwrap().0, hash_bytes(b"one"));
        fs::write(&p, b"two").unwrap();
        assert_eq!(s.hash_external(&p).unwrap().0, hash_bytes(b"two"));
        // Same size, same content length: still detected through mtime/ctime.
        std::thread::sleep(std::time::Duration::from_millis(60));
        fs::write(&p, b"tw0").unwrap();
        assert_eq!(s.hash_external(&p).unwrap().0, hash_bytes(b"tw0"));
        assert_eq!(s.hash_external(&p).unwrap().0, hash_bytes(b"tw0"));
    }
}
