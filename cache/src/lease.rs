//! Lease locks for caches on network file systems, where `flock` may not be honoured
//! (NFS clients differ; some map it to byte-range locks, some keep it local to the
//! client).
//!
//! A lease is a file created with `O_CREAT | O_EXCL`, which the file server decides
//! atomically for all clients. Its holder refreshes its modification time every third of
//! the lease time with `futimens(fd, NULL)`, which NFS turns into "set to the server's
//! time"; a lease whose time is older than the lease time, measured against the server's
//! time (the modification time of a file we have just written), belongs to a holder that
//! died and is broken. Breaking renames the file away first, so that of two breakers
//! only one wins; one that finds it moved a fresh lease puts it back.
//!
//! Correctness of results never rests on a key lock: objects are content-addressed and
//! entries are written by atomic rename, so two processes computing one key at once
//! cost time, not a wrong result. The store lease (runs against `cache gc`) is what
//! keeps a collection from deleting objects a run is about to name.

use std::fs::{self, File, OpenOptions};
use std::io::Write;
use std::os::fd::AsRawFd;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Condvar, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, SystemTime};

use crate::atomic::unique_name;
use crate::{CacheError, Result};

/// How long a lease lives without a refresh (env `DRAGFLOW_LEASE_SECONDS`, default 30,
/// kept within 1 s to 1 h).
pub fn lease_time() -> Duration {
    std::env::var("DRAGFLOW_LEASE_SECONDS")
        .ok()
        .and_then(|s| s.parse::<f64>().ok())
        .filter(|s| s.is_finite())
        .map_or(Duration::from_secs(30), |s| {
            Duration::from_secs_f64(s.clamp(1.0, 3600.0))
        })
}

/// How much longer than the lease time a collection waits for a run's lease before it
/// takes the run for dead: a run that is only stopped (Ctrl-Z, a suspended job, a long
/// file-server stall) must not have its new results collected under it.
const RUN_LEASE_PATIENCE: u32 = 20;

/// A held lease: refreshed by a thread of its own, removed when dropped (if it is still
/// ours: a lease broken while its holder was stopped may have been taken by another).
#[derive(Debug)]
pub struct Lease {
    path: PathBuf,
    ino: u64,
    stop: Arc<(Mutex<bool>, Condvar)>,
    beat: Option<JoinHandle<()>>,
}

impl Lease {
    /// Creates the lease at `path` if nobody holds it (breaking a stale one).
    pub fn try_create(path: &Path, ttl: Duration) -> Result<Option<Lease>> {
        for _ in 0..2 {
            match create_exclusive(path) {
                Ok(file) => return Lease::hold(path, file, ttl).map(Some),
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
                    if !is_stale(path, ttl)? {
                        return Ok(None);
                    }
                    break_stale(path, ttl);
                }
                Err(e) => return Err(CacheError::io("creating lease", path)(e)),
            }
        }
        Ok(None)
    }

    /// Waits until the lease at `path` is ours.
    pub fn create(path: &Path, ttl: Duration) -> Result<Lease> {
        let mut wait = Duration::from_millis(5);
        loop {
            if let Some(l) = Lease::try_create(path, ttl)? {
                return Ok(l);
            }
            std::thread::sleep(wait);
            wait = (wait * 2).min(Duration::from_millis(250));
        }
    }

    fn hold(path: &Path, file: File, ttl: Duration) -> Result<Lease> {
        use std::os::unix::fs::MetadataExt;
        let ino = file
            .metadata()
            .map_err(CacheError::io("reading the lease", path))?
            .ino();
        let stop = Arc::new((Mutex::new(false), Condvar::new()));
        let stop2 = stop.clone();
        let every = ttl / 3;
        let beat = std::thread::Builder::new()
            .name("dragflow-lease".into())
            .spawn(move || {
                let (lock, cv) = &*stop2;
                let mut stopped = lock.lock().unwrap_or_else(|p| p.into_inner());
                while !*stopped {
                    let (guard, timeout) = cv
                        .wait_timeout(stopped, every)
                        .unwrap_or_else(|p| p.into_inner());
                    stopped = guard;
                    if timeout.timed_out() && !*stopped {
                        touch(&file);
                    }
                }
            })
            .map_err(CacheError::io("starting the heartbeat of", path))?;
        Ok(Lease {
            path: path.to_path_buf(),
            ino,
            stop,
            beat: Some(beat),
        })
    }

    /// The lease file.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

impl Drop for Lease {
    fn drop(&mut self) {
        let (lock, cv) = &*self.stop;
        *lock.lock().unwrap_or_else(|p| p.into_inner()) = true;
        cv.notify_all();
        if let Some(h) = self.beat.take() {
            let _ = h.join();
        }
        use std::os::unix::fs::MetadataExt;
        if fs::symlink_metadata(&self.path).is_ok_and(|m| m.ino() == self.ino) {
            let _ = fs::remove_file(&self.path);
        }
    }
}

fn create_exclusive(path: &Path) -> std::io::Result<File> {
    if let Some(parent) = path.parent() {
        fs::create_dir_all(parent)?;
    }
    let mut f = OpenOptions::new().write(true).create_new(true).open(path)?;
    // Who holds it: people looking at a stuck cache read it, and a process on the same
    // machine breaks it at once when that process is gone.
    let _ = write!(f, "{}", holder_line());
    Ok(f)
}

/// `host NAME pid N\n`, this process's.
fn holder_line() -> String {
    format!("host {} pid {}\n", host_name(), std::process::id())
}

fn host_name() -> String {
    let mut buf = [0u8; 256];
    // SAFETY: a buffer of the given length.
    let rc = unsafe { libc::gethostname(buf.as_mut_ptr().cast(), buf.len()) };
    if rc != 0 {
        return String::new();
    }
    let end = buf.iter().position(|&b| b == 0).unwrap_or(buf.len());
    String::from_utf8_lossy(&buf[..end]).into_owned()
}

/// Whether the lease at `path` names a process on this machine that no longer exists.
fn holder_gone(path: &Path) -> bool {
    // Not through a link, and no more than a holder line: a colleague's link to
    // /dev/zero in a shared `locks/` must not make us read forever.
    let Ok(bytes) = crate::private::read_no_follow(path, 1024) else {
        return false;
    };
    let text = String::from_utf8_lossy(&bytes);
    let mut words = text.split_whitespace();
    let (Some("host"), Some(host), Some("pid"), Some(pid)) =
        (words.next(), words.next(), words.next(), words.next())
    else {
        return false;
    };
    let Ok(pid) = pid.parse::<libc::pid_t>() else {
        return false;
    };
    if host != host_name() || pid <= 0 {
        return false;
    }
    // SAFETY: signal 0 only checks that the process exists.
    let rc = unsafe { libc::kill(pid, 0) };
    rc != 0 && std::io::Error::last_os_error().raw_os_error() == Some(libc::ESRCH)
}

/// Sets the file's times to now, the server's now on NFS.
fn touch(file: &File) {
    // SAFETY: a valid open descriptor; a null `times` means "now".
    unsafe {
        libc::futimens(file.as_raw_fd(), std::ptr::null());
    }
}

/// The file server's current time: the modification time of a file just written in
/// `dir` (local and server clocks may differ by more than a lease).
fn server_now(dir: &Path) -> Result<SystemTime> {
    let probe = dir.join(unique_name(".now"));
    // Exclusive (the lease directory is shared): never through a planted link.
    let f = fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(&probe)
        .map_err(CacheError::io("creating", &probe))?;
    touch(&f);
    let t = f
        .metadata()
        .and_then(|m| m.modified())
        .map_err(CacheError::io("reading the time of", &probe));
    drop(f);
    let _ = fs::remove_file(&probe);
    t
}

/// The time of the lease at `path`; `None` when there is none, or when what is there is
/// not a regular file (a planted link is no lease: it counts as stale and is removed,
/// never followed).
fn modified(path: &Path) -> Option<SystemTime> {
    fs::symlink_metadata(path)
        .ok()
        .filter(|m| m.is_file())
        .and_then(|m| m.modified().ok())
}

/// Whether the lease at `path` was not refreshed for longer than `ttl`, or names a
/// process of this machine that is gone (a lease that vanished meanwhile counts as
/// stale: it is free).
pub fn is_stale(path: &Path, ttl: Duration) -> Result<bool> {
    let Some(t) = modified(path) else {
        return Ok(true);
    };
    if holder_gone(path) {
        return Ok(true);
    }
    let dir = path.parent().unwrap_or(Path::new("."));
    let now = server_now(dir)?;
    Ok(now.duration_since(t).is_ok_and(|age| age > ttl))
}

/// Breaks a stale lease. Breakers take turns (a `.break` lease of their own, itself
/// broken after the lease time) and check again with the turn held, so that one does not
/// move aside the lease another has just broken and retaken; should that still happen (a
/// creator does not wait for the turn), what was moved is put back when it is fresh.
fn break_stale(path: &Path, ttl: Duration) {
    let turn = path.with_extension("break");
    let held = match create_exclusive(&turn) {
        Ok(f) => f,
        Err(_) => {
            if modified(&turn).is_some_and(|t| {
                SystemTime::now()
                    .duration_since(t)
                    .is_ok_and(|age| age > ttl)
            }) {
                let _ = fs::remove_file(&turn);
            }
            return; // another breaker is at it; the caller tries again
        }
    };
    if is_stale(path, ttl).unwrap_or(false) {
        break_now(path, ttl);
    }
    drop(held);
    let _ = fs::remove_file(&turn);
}

fn break_now(path: &Path, ttl: Duration) {
    let aside = path.with_file_name(unique_name(".broken"));
    if fs::rename(path, &aside).is_err() {
        return; // gone already
    }
    if !is_stale(&aside, ttl).unwrap_or(true) {
        // Hard link back: fails if a third party created a new one meanwhile, in which
        // case the one we moved is lost to its holder (the cost: one key computed twice).
        let _ = fs::hard_link(&aside, path);
    }
    let _ = fs::remove_file(&aside);
}

/// The leases named `prefix*` in `dir`; stale ones are removed (their holders died).
pub fn live_leases(dir: &Path, prefix: &str, ttl: Duration) -> Result<Vec<PathBuf>> {
    let mut live = Vec::new();
    let rd = match fs::read_dir(dir) {
        Ok(rd) => rd,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(live),
        Err(e) => return Err(CacheError::io("listing", dir)(e)),
    };
    for e in rd.flatten() {
        if !e.file_name().to_string_lossy().starts_with(prefix) {
            continue;
        }
        let p = e.path();
        if is_stale(&p, ttl)? {
            let _ = fs::remove_file(&p);
        } else {
            live.push(p);
        }
    }
    live.sort();
    Ok(live)
}

/// A run's share of the store: a lease of its own, taken only while no collection holds
/// the store. Published first and checked after, so a run and a starting `gc` cannot
/// both go ahead.
/// `on_wait` is called once, before the first wait, if a collection holds the store.
pub fn share_store(dir: &Path, ttl: Duration, on_wait: &mut dyn FnMut()) -> Result<Lease> {
    let gc = dir.join("gc");
    let mut wait = Duration::from_millis(5);
    let mut noticed = false;
    loop {
        while !is_stale(&gc, ttl)? {
            if !std::mem::replace(&mut noticed, true) {
                on_wait();
            }
            std::thread::sleep(wait);
            wait = (wait * 2).min(Duration::from_millis(250));
        }
        let mine = dir.join(unique_name("run"));
        let file = create_exclusive(&mine).map_err(CacheError::io("creating lease", &mine))?;
        let lease = Lease::hold(&mine, file, ttl)?;
        if is_stale(&gc, ttl)? {
            return Ok(lease);
        }
        drop(lease); // a collection started meanwhile: let it finish
    }
}

/// The store to a collection alone: the `gc` lease, then a wait until no live run lease
/// is left.
/// `on_wait` is called once, before the first wait, if another collection or a run
/// holds the store.
pub fn own_store(dir: &Path, ttl: Duration, on_wait: &mut dyn FnMut()) -> Result<Lease> {
    let gc = dir.join("gc");
    let mut noticed = false;
    let lease = match Lease::try_create(&gc, ttl)? {
        Some(l) => l,
        None => {
            noticed = true;
            on_wait();
            Lease::create(&gc, ttl)?
        }
    };
    let mut wait = Duration::from_millis(5);
    while !live_leases(dir, "run-", ttl * RUN_LEASE_PATIENCE)?.is_empty() {
        if !std::mem::replace(&mut noticed, true) {
            on_wait();
        }
        std::thread::sleep(wait);
        wait = (wait * 2).min(Duration::from_millis(250));
    }
    Ok(lease)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn age(path: &Path, seconds: i64) {
        let t = libc::timespec {
            tv_sec: (SystemTime::now()
                .duration_since(SystemTime::UNIX_EPOCH)
                .unwrap()
                .as_secs() as i64
                - seconds) as libc::time_t,
            tv_nsec: 0,
        };
        let c = std::ffi::CString::new(path.as_os_str().as_encoded_bytes()).unwrap();
        // SAFETY: valid path and two timespecs.
        let rc = unsafe { libc::utimensat(libc::AT_FDCWD, c.as_ptr(), [t, t].as_ptr(), 0) };
        assert_eq!(rc, 0);
    }

    #[test]
    fn a_lease_is_exclusive_refreshed_while_held_and_free_once_dropped() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("k");
        let ttl = Duration::from_millis(600);
        let a = Lease::try_create(&p, ttl).unwrap().unwrap();
        assert!(Lease::try_create(&p, ttl).unwrap().is_none());
        // Held across three lease times: the heartbeat keeps it fresh.
        std::thread::sleep(ttl * 3);
        assert!(!is_stale(&p, ttl).unwrap());
        assert!(Lease::try_create(&p, ttl).unwrap().is_none());
        drop(a);
        assert!(!p.exists());
        assert!(Lease::try_create(&p, ttl).unwrap().is_some());
    }

    #[test]
    fn the_lease_of_a_dead_holder_is_broken_after_the_lease_time() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("k");
        // A holder that died: a lease file nobody refreshes.
        std::fs::write(&p, "pid 1\n").unwrap();
        let ttl = Duration::from_secs(10);
        assert!(Lease::try_create(&p, ttl).unwrap().is_none(), "fresh: held");
        age(&p, 11);
        let l = Lease::try_create(&p, ttl).unwrap();
        assert!(l.is_some(), "stale: broken and taken");
        let names: Vec<_> = std::fs::read_dir(d.path()).unwrap().flatten().collect();
        assert_eq!(names.len(), 1, "nothing left aside: {names:?}");
    }

    #[test]
    fn links_planted_among_the_leases_are_removed_never_followed() {
        let d = tempfile::tempdir().unwrap();
        let dir = d.path().join("locks");
        std::fs::create_dir(&dir).unwrap();
        let precious = d.path().join("precious");
        std::fs::write(&precious, "host x pid 1\n").unwrap();
        std::os::unix::fs::symlink("/dev/zero", dir.join("run-zero")).unwrap();
        std::os::unix::fs::symlink(&precious, dir.join("run-file")).unwrap();
        std::os::unix::fs::symlink(&precious, dir.join("key")).unwrap();
        // Listing does not read /dev/zero forever; both links go, their targets stay.
        let live = live_leases(&dir, "run-", Duration::from_secs(30)).unwrap();
        assert!(live.is_empty(), "{live:?}");
        assert!(std::fs::symlink_metadata(dir.join("run-zero")).is_err());
        assert!(std::fs::symlink_metadata(dir.join("run-file")).is_err());
        // A lease wanted where a link was planted is taken, in place of the link.
        let l = Lease::create(&dir.join("key"), Duration::from_secs(30)).unwrap();
        assert!(std::fs::symlink_metadata(l.path()).unwrap().is_file());
        drop(l);
        assert_eq!(
            std::fs::read_to_string(&precious).unwrap(),
            "host x pid 1\n"
        );
    }

    #[test]
    fn a_lease_of_a_gone_process_on_this_machine_is_broken_at_once() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("k");
        let mut child = std::process::Command::new("true").spawn().unwrap();
        let pid = child.id();
        child.wait().unwrap();
        std::fs::write(&p, format!("host {} pid {pid}\n", host_name())).unwrap();
        let ttl = Duration::from_secs(60);
        assert!(Lease::try_create(&p, ttl).unwrap().is_some());
        // One of a live process (this one) holds.
        let q = d.path().join("q");
        std::fs::write(&q, holder_line()).unwrap();
        assert!(Lease::try_create(&q, ttl).unwrap().is_none());
    }

    #[test]
    fn collections_wait_for_runs_and_runs_wait_for_collections() {
        let d = tempfile::tempdir().unwrap();
        let dir = d.path().to_path_buf();
        let ttl = Duration::from_secs(5);
        let run = share_store(&dir, ttl, &mut || {}).unwrap();
        let order = Arc::new(Mutex::new(Vec::new()));
        let (o, dir2) = (order.clone(), dir.clone());
        let gc = std::thread::spawn(move || {
            let mut waited = false;
            let g = own_store(&dir2, ttl, &mut || waited = true).unwrap();
            assert!(waited, "the collection says it waits");
            o.lock().unwrap().push("gc starts");
            std::thread::sleep(Duration::from_millis(300));
            o.lock().unwrap().push("gc ends");
            drop(g);
        });
        std::thread::sleep(Duration::from_millis(300));
        order.lock().unwrap().push("run ends");
        drop(run);
        std::thread::sleep(Duration::from_millis(100));
        // A run starting during the collection waits for its end.
        let mut waited = false;
        let late = share_store(&dir, ttl, &mut || waited = true).unwrap();
        assert!(waited, "the late run says it waits");
        order.lock().unwrap().push("late run starts");
        gc.join().unwrap();
        drop(late);
        assert_eq!(
            *order.lock().unwrap(),
            ["run ends", "gc starts", "gc ends", "late run starts"]
        );
        // A run lease whose holder died does not hold a collection up past its time.
        std::fs::write(dir.join("run-dead"), "pid 1\n").unwrap();
        age(&dir.join("run-dead"), 6 * i64::from(RUN_LEASE_PATIENCE));
        drop(own_store(&dir, ttl, &mut || {}).unwrap());
        assert!(!dir.join("run-dead").exists());
    }
}
