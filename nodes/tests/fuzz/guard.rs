//! What the harness does when a target does not return: a crash (signal) or a huge
//! allocation. Either way the input that caused it is written to the findings directory
//! first, with nothing but system calls, so that it is never lost.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::OnceLock;
use std::sync::atomic::{AtomicPtr, AtomicU64, AtomicUsize, Ordering};
use std::time::{Duration, Instant};

/// The largest single allocation a reader may make while fuzzed (a hostile header that
/// declares billions of elements must be refused before anything is reserved).
pub const MAX_ALLOCATION: usize = 1 << 30;

static INPUT: AtomicPtr<u8> = AtomicPtr::new(std::ptr::null_mut());
static INPUT_LEN: AtomicUsize = AtomicUsize::new(0);
/// Milliseconds since [`EPOCH`] when the running input started; 0 when none runs.
static STARTED_MS: AtomicU64 = AtomicU64::new(0);
static EPOCH: OnceLock<Instant> = OnceLock::new();

/// How long one input may run before the harness calls it a hang.
pub const HANG: Duration = Duration::from_secs(20);
/// NUL-terminated path the input is dumped to (leaked once at start-up).
static DUMP_PATH: AtomicPtr<libc::c_char> = AtomicPtr::new(std::ptr::null_mut());

/// The system allocator, refusing (and reporting) allocations over [`MAX_ALLOCATION`].
pub struct Guarded;

// SAFETY: forwards to the system allocator; the oversized path never returns.
unsafe impl GlobalAlloc for Guarded {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if layout.size() > MAX_ALLOCATION {
            die(b"allocation over 1 GiB\n");
        }
        unsafe { System.alloc(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        if layout.size() > MAX_ALLOCATION {
            die(b"allocation over 1 GiB\n");
        }
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if new_size > MAX_ALLOCATION {
            die(b"allocation over 1 GiB\n");
        }
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

/// Sets where a crashing input goes, and installs the signal handlers and a watchdog
/// that ends the process (saving the input) when one input runs longer than [`HANG`].
pub fn install(dump: &std::path::Path) {
    let epoch = *EPOCH.get_or_init(Instant::now);
    static WATCHDOG: OnceLock<()> = OnceLock::new();
    WATCHDOG.get_or_init(|| {
        std::thread::spawn(move || {
            loop {
                std::thread::sleep(Duration::from_secs(1));
                let started = STARTED_MS.load(Ordering::SeqCst);
                let now = epoch.elapsed().as_millis() as u64;
                if started > 0 && now.saturating_sub(started) > HANG.as_millis() as u64 {
                    die(b"an input ran for over 20 s (a hang)\n");
                }
            }
        });
    });
    let c = std::ffi::CString::new(dump.as_os_str().as_encoded_bytes()).unwrap_or_default();
    DUMP_PATH.store(c.into_raw(), Ordering::SeqCst);
    for sig in [
        libc::SIGSEGV,
        libc::SIGBUS,
        libc::SIGABRT,
        libc::SIGILL,
        libc::SIGFPE,
    ] {
        // SAFETY: a plain handler that only makes async-signal-safe calls.
        unsafe {
            let mut sa: libc::sigaction = std::mem::zeroed();
            sa.sa_sigaction = on_signal as extern "C" fn(libc::c_int) as usize;
            sa.sa_flags = libc::SA_RESETHAND | libc::SA_ONSTACK;
            libc::sigaction(sig, &sa, std::ptr::null_mut());
        }
    }
}

/// The input being run now (the caller keeps it alive until [`clear`]).
pub fn set_input(bytes: &[u8]) {
    INPUT_LEN.store(bytes.len(), Ordering::SeqCst);
    INPUT.store(bytes.as_ptr() as *mut u8, Ordering::SeqCst);
    let now = EPOCH.get_or_init(Instant::now).elapsed().as_millis() as u64;
    STARTED_MS.store(now.max(1), Ordering::SeqCst);
}

/// No input is running.
pub fn clear() {
    STARTED_MS.store(0, Ordering::SeqCst);
    INPUT.store(std::ptr::null_mut(), Ordering::SeqCst);
}

extern "C" fn on_signal(sig: libc::c_int) {
    dump();
    // SAFETY: the handler was reset (SA_RESETHAND): this ends the process with `sig`.
    unsafe {
        libc::raise(sig);
    }
}

fn die(why: &[u8]) -> ! {
    dump();
    // SAFETY: write(2) and abort(3) are async-signal-safe and allocate nothing.
    unsafe {
        libc::write(2, why.as_ptr().cast(), why.len());
        libc::signal(libc::SIGABRT, libc::SIG_DFL);
        libc::abort()
    }
}

fn dump() {
    let path = DUMP_PATH.load(Ordering::SeqCst);
    let input = INPUT.load(Ordering::SeqCst);
    if path.is_null() || input.is_null() {
        return;
    }
    let len = INPUT_LEN.load(Ordering::SeqCst);
    // SAFETY: open/write/close with a valid NUL-terminated path and the live input.
    unsafe {
        let fd = libc::open(path, libc::O_WRONLY | libc::O_CREAT | libc::O_TRUNC, 0o644);
        if fd >= 0 {
            libc::write(fd, input.cast(), len);
            libc::close(fd);
        }
        let msg = b"fuzz: the crashing input was saved to the findings directory\n";
        libc::write(2, msg.as_ptr().cast(), msg.len());
    }
}
