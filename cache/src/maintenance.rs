//! Store maintenance: full verification, garbage collection and disk usage.

use std::collections::BTreeSet;
use std::fs;
use std::path::{Path, PathBuf};

use rayon::prelude::*;
use serde::Serialize;

use crate::{CacheError, Hash, Result, Store, StoreGuard};

/// Outcome of [`Store::verify`].
#[derive(Debug, Default, Serialize)]
pub struct VerifyReport {
    /// Objects rehashed.
    pub objects_checked: u64,
    /// Objects whose bytes did not match their name (deleted).
    pub corrupt_objects: Vec<Hash>,
    /// Action entries read.
    pub actions_checked: u64,
    /// Action entries that were damaged or referred to a missing/corrupt object (deleted,
    /// so the node is recomputed on the next run).
    pub broken_actions: Vec<Hash>,
}

/// Outcome of [`Store::gc`].
#[derive(Debug, Default, Serialize)]
pub struct GcReport {
    /// Action entries removed (or that would be, on a dry run).
    pub actions_removed: u64,
    /// Objects removed.
    pub objects_removed: u64,
    /// Bytes freed.
    pub bytes_freed: u64,
    /// Action entries kept.
    pub actions_kept: u64,
    /// Objects kept.
    pub objects_kept: u64,
}

/// Outcome of [`Store::du`].
#[derive(Debug, Default, Serialize)]
pub struct DuReport {
    /// Number of objects and their bytes.
    pub objects: (u64, u64),
    /// Number of action entries and their bytes.
    pub actions: (u64, u64),
    /// Number of stat-cache entries and their bytes.
    pub stat: (u64, u64),
    /// Number of run records and their bytes.
    pub runs: (u64, u64),
    /// Leftover scratch files and their bytes.
    pub tmp: (u64, u64),
}

impl DuReport {
    /// Total bytes.
    pub fn total_bytes(&self) -> u64 {
        self.objects.1 + self.actions.1 + self.stat.1 + self.runs.1 + self.tmp.1
    }
}

/// All (hash, path) pairs in a sharded directory.
fn sharded_entries(dir: &Path) -> Vec<(Hash, PathBuf)> {
    let mut out = Vec::new();
    let Ok(shards) = fs::read_dir(dir) else {
        return out;
    };
    for shard in shards.flatten() {
        let prefix = shard.file_name().to_string_lossy().to_string();
        let Ok(files) = fs::read_dir(shard.path()) else {
            continue;
        };
        for f in files.flatten() {
            let name = format!("{prefix}{}", f.file_name().to_string_lossy());
            if let Ok(h) = name.parse::<Hash>() {
                out.push((h, f.path()));
            }
        }
    }
    out.sort();
    out
}

/// (count, bytes) of all files below `dir`.
fn usage(dir: &Path) -> (u64, u64) {
    let mut count = 0;
    let mut bytes = 0;
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        let Ok(rd) = fs::read_dir(&d) else { continue };
        for e in rd.flatten() {
            match e.file_type() {
                Ok(t) if t.is_dir() => stack.push(e.path()),
                Ok(_) => {
                    count += 1;
                    bytes += e.metadata().map(|m| m.len()).unwrap_or(0);
                }
                Err(_) => {}
            }
        }
    }
    (count, bytes)
}

impl Store {
    /// All action keys in the store, sorted.
    pub fn action_keys(&self) -> Vec<Hash> {
        sharded_entries(&self.root().join("actions"))
            .into_iter()
            .map(|(h, _)| h)
            .collect()
    }

    /// Rehashes every object (on all cores) and checks every action entry. Corrupt objects
    /// and the entries that depend on them are removed so the next run recomputes them.
    pub fn verify(&self) -> Result<VerifyReport> {
        let objects = sharded_entries(&self.root().join("objects"));
        let corrupt: Vec<Hash> = objects
            .par_iter()
            .filter_map(|(h, _)| match self.verify_object(h) {
                Err(CacheError::Corrupt { .. }) => Some(*h),
                _ => None,
            })
            .collect();
        let mut report = VerifyReport {
            objects_checked: objects.len() as u64,
            corrupt_objects: corrupt,
            ..Default::default()
        };
        for key in self.action_keys() {
            report.actions_checked += 1;
            let broken = match self.get_action(&key) {
                Ok(Some(entry)) => entry.objects.keys().any(|h| !self.has_object(h)),
                Ok(None) => false,
                Err(_) => true,
            };
            if broken {
                self.remove_action(&key);
                report.broken_actions.push(key);
            }
        }
        Ok(report)
    }

    /// Deletes every action entry not in `keep` and every object no kept entry needs,
    /// plus leftover scratch files and stat entries of vanished files. The caller holds
    /// the store alone (`guard`, from [`Store::gc_guard`]) and computed `keep` after it
    /// took it: a run that ended while the collection waited has its results kept.
    pub fn gc(
        &self,
        _guard: &StoreGuard,
        keep: &BTreeSet<Hash>,
        dry_run: bool,
    ) -> Result<GcReport> {
        let mut report = GcReport::default();
        let mut live: BTreeSet<Hash> = BTreeSet::new();
        for key in self.action_keys() {
            let entry = self.get_action(&key).ok().flatten();
            match entry {
                Some(entry) if keep.contains(&key) => {
                    report.actions_kept += 1;
                    live.extend(entry.objects.keys().copied());
                }
                _ => {
                    report.actions_removed += 1;
                    if !dry_run {
                        self.remove_action(&key);
                    }
                }
            }
        }
        for (h, path) in sharded_entries(&self.root().join("objects")) {
            if live.contains(&h) {
                report.objects_kept += 1;
                continue;
            }
            report.objects_removed += 1;
            report.bytes_freed += fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
            if !dry_run {
                let _ = fs::remove_file(&path);
            }
        }
        if !dry_run {
            // No run holds the store now, so scratch space and lock files are unused.
            // Only this user's private space: links in it are removed, never followed.
            crate::private::empty_dir(&self.tmp_root());
            self.remove_old_layout_tmp();
            let _ = fs::remove_dir_all(self.root().join("locks"));
            let _ = fs::create_dir_all(self.root().join("locks"));
            self.prune_stat_cache();
        }
        Ok(report)
    }

    /// Removes what this user left directly in `tmp/` under the layout before private
    /// temporary directories (`s-…`, `a-…`, `w-…`, scratch folders): entries of this
    /// user's only, links as links. Other users' entries and private directories are
    /// theirs to clean.
    fn remove_old_layout_tmp(&self) {
        use std::os::unix::fs::MetadataExt;
        let Ok(rd) = fs::read_dir(self.root().join("tmp")) else {
            return;
        };
        let uid = crate::private::euid();
        for e in rd.flatten() {
            let p = e.path();
            let Ok(meta) = fs::symlink_metadata(&p) else {
                continue;
            };
            let name = e.file_name();
            let name = name.to_string_lossy();
            let private = meta.is_dir()
                && name
                    .strip_prefix('u')
                    .is_some_and(|n| !n.is_empty() && n.bytes().all(|b| b.is_ascii_digit()));
            if meta.uid() == uid && !private {
                crate::private::remove_entry(&p);
            }
        }
    }

    /// Removes stat-cache entries of files that no longer exist.
    fn prune_stat_cache(&self) {
        for (_, path) in sharded_entries(&self.root().join("stat")) {
            let target = crate::private::read_no_follow(&path, 16 << 20)
                .ok()
                .and_then(|b| serde_json::from_slice::<crate::stat::StatEntry>(&b).ok())
                .map(|e| PathBuf::from(e.path));
            if !target.is_some_and(|t| t.exists()) {
                let _ = fs::remove_file(&path);
            }
        }
    }

    /// Disk usage by part of the store.
    pub fn du(&self) -> DuReport {
        let r = self.root();
        DuReport {
            objects: usage(&r.join("objects")),
            actions: usage(&r.join("actions")),
            stat: usage(&r.join("stat")),
            runs: usage(&r.join("runs")),
            tmp: usage(&r.join("tmp")),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{ActionEntry, hash_bytes};

    #[test]
    fn gc_keeps_only_what_kept_entries_need() {
        let d = tempfile::tempdir().unwrap();
        let s = Store::open(d.path()).unwrap();
        let (a, sa) = s.put_bytes(b"a").unwrap();
        let (b, sb) = s.put_bytes(b"b").unwrap();
        let (shared, ss) = s.put_bytes(b"shared").unwrap();
        let ka = hash_bytes(b"ka");
        let kb = hash_bytes(b"kb");
        let entry = |h, st, sh, sst| ActionEntry {
            outputs: [("out".into(), h)].into(),
            objects: [(h, st), (sh, sst)].into(),
            meta: serde_json::Value::Null,
        };
        s.put_action(&ka, &entry(a, sa, shared, ss)).unwrap();
        s.put_action(&kb, &entry(b, sb, shared, ss)).unwrap();
        let keep: BTreeSet<Hash> = [ka].into();
        let guard = s
            .gc_guard(&mut || panic!("nobody else holds the store"))
            .unwrap();
        let dry = s.gc(&guard, &keep, true).unwrap();
        assert_eq!((dry.actions_removed, dry.objects_removed), (1, 1));
        assert!(s.has_object(&b), "dry run deletes nothing");
        let r = s.gc(&guard, &keep, false).unwrap();
        assert_eq!(
            (r.actions_removed, r.objects_removed, r.objects_kept),
            (1, 1, 2)
        );
        assert!(s.has_object(&a) && s.has_object(&shared) && !s.has_object(&b));
        assert!(s.get_action(&kb).unwrap().is_none());
        assert!(s.get_action(&ka).unwrap().is_some());
    }

    #[test]
    fn verify_finds_corruption_and_drops_dependent_entries() {
        let d = tempfile::tempdir().unwrap();
        let s = Store::open(d.path()).unwrap();
        let (a, sa) = s.put_bytes(b"aaaa").unwrap();
        let key = hash_bytes(b"k");
        s.put_action(
            &key,
            &ActionEntry {
                outputs: [("out".into(), a)].into(),
                objects: [(a, sa)].into(),
                meta: serde_json::Value::Null,
            },
        )
        .unwrap();
        fs::write(s.object_path(&a), b"aaab").unwrap();
        let r = s.verify().unwrap();
        assert_eq!(r.corrupt_objects, vec![a]);
        assert_eq!(r.broken_actions, vec![key]);
        assert!(s.get_action(&key).unwrap().is_none());
        let du = s.du();
        assert_eq!(du.objects.0, 0);
    }
}
