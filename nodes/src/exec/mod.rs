//! `exec`: runs an external command (COLMAP, MeshLab, a script) as a pipeline node.
//!
//! `argv` is executed as given, never through a shell. `{in.PORT}` expands to a directory
//! holding copies of the files of that input (one subdirectory per item when the port gathers a
//! fanned-out node), `{out}` to the output directory. The command runs in a private
//! scratch directory; afterwards every path listed in `outputs` must exist under `{out}`
//! and must not resolve outside it. The output is exactly the declared files.
//!
//! The command sees only the environment it is given: the variables named in
//! `inherit_env` (their values are part of the cache key, so a changed PATH reruns it),
//! the `env` table, and HOME and TMPDIR pointing into the scratch directory unless
//! inherited or given. It runs in a process group of its own: on a timeout, or when it
//! writes more than `max_output_mb`, the group gets SIGTERM, then SIGKILL after
//! `kill_grace_s`; when the command exits, whatever it left running in its group is
//! killed, so nothing keeps writing after the node has finished.

mod placeholders;

use std::collections::BTreeMap;
use std::fs;
use std::io::{Read, Seek, SeekFrom};
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use dragflow_engine::{
    InputItem, KindSpec, NodeContext, NodeError, NodeKind, ParamIssue, ParamSpec, ParamType,
    Params, PortSpec, ScratchLayout,
};
use serde::Deserialize;
use serde_json::json;

use placeholders::{Piece, parse_arg};

/// Lines of stderr shown when a command fails.
const STDERR_TAIL_LINES: usize = 20;

/// The `exec` kind.
pub struct Exec {
    spec: KindSpec,
}

#[derive(Deserialize)]
struct ExecParams {
    argv: Vec<String>,
    outputs: Vec<String>,
    env: BTreeMap<String, String>,
    inherit_env: Vec<String>,
    timeout_s: f64,
    kill_grace_s: f64,
    max_output_mb: f64,
    /// The type of the `out` artifact (read by `output_types`).
    output_type: String,
}

/// How often the size of `{out}` is measured while the command runs (a directory walk).
const OUT_SIZE_EVERY: Duration = Duration::from_millis(500);

impl Exec {
    /// The kind with its spec.
    pub fn new() -> Exec {
        Exec {
            spec: KindSpec {
                name: "exec".into(),
                version: 2, // 2: environment cleared but for inherit_env, process group, output limit
                summary: "Runs an external command; its declared output files become an artifact".into(),
                doc: "argv is executed literally (no shell; call `sh -c` yourself if you want one). \
                      `{in.PORT}` is a directory with the files of input PORT, `{out}` the output directory. \
                      stdout and stderr are kept as the `log` output. The command sees only the variables \
                      named in inherit_env (their values are part of the cache key), the `env` table, and \
                      HOME and TMPDIR in its scratch directory unless inherited or given. On timeout_s, or \
                      beyond max_output_mb of output and logs, its process group gets SIGTERM, then SIGKILL \
                      after kill_grace_s; whatever it leaves running when it exits is killed."
                    .into(),
                inputs: vec![],
                any_inputs: Some(dragflow_engine::spec::ANY.into()),
                outputs: vec![
                    PortSpec::new("out", "FileSet", "the declared output files (type: `output_type`)"),
                    PortSpec::new("log", "FileSet", "stdout.txt and stderr.txt of the command"),
                ],
                params: vec![
                    ParamSpec::required("argv", ParamType::List(Box::new(ParamType::Str)), "program and arguments")
                        .range(Some(1.0), None),
                    ParamSpec::optional(
                        "outputs",
                        ParamType::List(Box::new(ParamType::Str)),
                        json!([]),
                        "paths under {out} that must exist afterwards (a trailing / declares a directory)",
                    ),
                    ParamSpec::optional("env", ParamType::Map(Box::new(ParamType::Str)), json!({}), "extra environment variables"),
                    ParamSpec::optional(
                        "inherit_env",
                        ParamType::List(Box::new(ParamType::Str)),
                        json!(["PATH"]),
                        "variables passed on from dragflow's environment (their values enter the key); the rest is cleared",
                    ),
                    ParamSpec::optional(
                        "output_type",
                        ParamType::Str,
                        json!("FileSet"),
                        "artifact type of `out`, e.g. `Mesh` when the command writes a mesh for typed nodes",
                    ),
                    ParamSpec::optional("timeout_s", ParamType::Float, json!(0.0), "kill the command after this long (0: never)")
                        .unit("s")
                        .range(Some(0.0), Some(1e8)),
                    ParamSpec::optional("kill_grace_s", ParamType::Float, json!(5.0), "between SIGTERM and SIGKILL when the command is stopped")
                        .unit("s")
                        .range(Some(0.0), Some(3600.0)),
                    ParamSpec::optional("max_output_mb", ParamType::Float, json!(16384.0), "most output plus logs the command may write (0: no limit)")
                        .unit("MB")
                        .range(Some(0.0), None),
                ],
            },
        }
    }
}

impl Default for Exec {
    fn default() -> Self {
        Exec::new()
    }
}

/// Whether a declared output path is a plain relative path that stays below `{out}`.
fn output_path_ok(p: &str) -> bool {
    let trimmed = p.trim_end_matches('/');
    !trimmed.is_empty()
        && !trimmed.starts_with('/')
        && trimmed
            .split('/')
            .all(|c| !c.is_empty() && c != "." && c != "..")
}

impl NodeKind for Exec {
    fn spec(&self) -> &KindSpec {
        &self.spec
    }

    fn output_types(&self, params: &Params) -> BTreeMap<String, String> {
        // Parameters that do not decode are refused by `check` before this is used.
        let ty = dragflow_engine::context::params_as::<ExecParams>(params)
            .map(|p| p.output_type)
            .unwrap_or_else(|_| "FileSet".into());
        [
            ("out".to_string(), ty),
            ("log".to_string(), "FileSet".to_string()),
        ]
        .into()
    }

    fn environment(&self, params: &Params) -> BTreeMap<String, String> {
        let Ok(p) = dragflow_engine::context::params_as::<ExecParams>(params) else {
            return BTreeMap::new();
        };
        // A variable the `env` table sets is a parameter already; the inherited value
        // would not reach the command.
        inherited(&p.inherit_env)
            .into_iter()
            .filter(|(k, _)| !p.env.contains_key(k))
            .collect()
    }

    fn check(&self, params: &Params, wired: &[String]) -> Vec<ParamIssue> {
        let mut issues = crate::params::decode_issues::<ExecParams>(&self.spec, params);
        let Ok(p) = dragflow_engine::context::params_as::<ExecParams>(params) else {
            return issues;
        };
        for arg in &p.argv {
            for piece in parse_arg(arg) {
                if let Piece::Input(port) = piece
                    && !wired.iter().any(|w| w == port)
                {
                    issues.push(ParamIssue {
                        param: "argv".into(),
                        message: format!(
                            "argv uses `{{in.{port}}}` but no input `{port}` is connected"
                        ),
                        hint: Some(format!("add `inputs = {{ {port} = \"NODE\" }}`")),
                    });
                }
            }
        }
        for o in &p.outputs {
            if !output_path_ok(o) {
                issues.push(ParamIssue {
                    param: "outputs".into(),
                    message: format!("output `{o}` is not a relative path inside {{out}}"),
                    hint: Some(
                        "list paths relative to {out}, without `..` or a leading `/`".into(),
                    ),
                });
            }
        }
        issues
    }

    fn scratch_layout(
        &self,
        _params: &Params,
        inputs: &BTreeMap<String, Vec<InputItem>>,
    ) -> ScratchLayout {
        let mut layout = ScratchLayout::default();
        layout.dir(HOME_DIR);
        for (port, items) in inputs {
            layout.dir(input_dir(port, None));
            for item in items {
                let dest = input_dir(port, item.item.as_deref());
                layout.dir(&dest);
                // Copies of every file (small ones are kept for the next job to
                // overwrite, see the cache's scratch).
                for rel in item.artifact.tree.files.keys() {
                    layout.file(dest.join(rel));
                }
            }
        }
        for log in [STDOUT_LOG, STDERR_LOG] {
            layout.output_file("log", log);
        }
        layout
    }

    fn run(&self, ctx: &mut NodeContext<'_>) -> Result<(), NodeError> {
        let p: ExecParams = ctx.params_as()?;
        // The command runs in the scratch directory, with its inputs below `in/`; `{out}`
        // is the output directory itself and its logs go straight to the `log` output, so
        // nothing is copied or moved afterwards.
        let cwd = ctx.scratch().to_path_buf();
        let out = ctx.out_dir("out")?;
        let log = ctx.out_dir("log")?;
        let mut in_dirs: BTreeMap<String, PathBuf> = BTreeMap::new();
        for (port, items) in ctx.inputs.iter() {
            let dir = cwd.join(input_dir(port, None));
            for item in items {
                let dest = cwd.join(input_dir(port, item.item.as_deref()));
                // Copies, never links: the command cannot change a cached object or
                // the user's own file through its input.
                ctx.materialize_copies(&item.artifact, &dest)?;
            }
            dragflow_engine::context::ensure_dir(&dir)
                .map_err(|e| NodeError::new(format!("creating {}: {e}", dir.display())))?;
            in_dirs.insert(port.clone(), dir);
        }
        let argv: Vec<String> = p
            .argv
            .iter()
            .map(|a| expand(a, &in_dirs, &out))
            .collect::<Result<_, _>>()?;
        let (program, args) = argv
            .split_first()
            .ok_or_else(|| NodeError::new("argv is empty"))?;
        let stdout_path = log.join(STDOUT_LOG);
        let stderr_path = log.join(STDERR_LOG);
        let open = |p: &Path| {
            fs::File::create(p)
                .map_err(|e| NodeError::new(format!("creating {}: {e}", p.display())))
        };
        let home = cwd.join(HOME_DIR);
        dragflow_engine::context::ensure_dir(&home)
            .map_err(|e| NodeError::new(format!("creating {}: {e}", home.display())))?;
        let mut env = inherited(&p.inherit_env);
        for (var, dir) in [("HOME", &home), ("TMPDIR", &home)] {
            env.entry(var.to_string())
                .or_insert_with(|| dir.to_string_lossy().into_owned());
        }
        env.extend(p.env.clone());
        let limits = Limits {
            timeout: seconds(p.timeout_s, "timeout_s")?,
            grace: seconds(p.kill_grace_s, "kill_grace_s")?.unwrap_or_default(),
            max_bytes: (p.max_output_mb > 0.0).then_some((p.max_output_mb * 1e6) as u64),
        };
        let mut command = Command::new(resolve_program(
            program,
            env.get("PATH").map(String::as_str),
        ));
        // The program sees the name it was given as argv[0], not the resolved path.
        command
            .arg0(program)
            .args(args)
            .current_dir(&cwd)
            .env_clear()
            .envs(&env)
            .process_group(0)
            .stdin(Stdio::null())
            .stdout(open(&stdout_path)?)
            .stderr(open(&stderr_path)?);
        let (child, live) = spawn_registered(&mut command)
            .map_err(|e| NodeError::new(format!("cannot start `{program}`: {e}")))?;
        let status = supervise(child, live, &limits, &[&out, &log]).map_err(|stop| {
            let what = match stop {
                Stop::TimedOut => format!("`{program}` timed out after {} s", p.timeout_s),
                Stop::TooMuchOutput(n) => format!(
                    "`{program}` wrote {:.1} MB, more than max_output_mb = {}; stopped",
                    n as f64 / 1e6,
                    p.max_output_mb
                ),
                Stop::Wait(e) => format!("waiting for `{program}`: {e}"),
            };
            NodeError::new(format!("{what}{}", full_disk_note(&cwd)))
                .with_details(tail(&stderr_path))
        })?;
        if let Some(max) = limits.max_bytes {
            let written = tree_size(&out) + tree_size(&log);
            if written > max {
                return Err(NodeError::new(format!(
                    "`{program}` wrote {:.1} MB, more than max_output_mb = {}",
                    written as f64 / 1e6,
                    p.max_output_mb
                ))
                .with_details(tail(&stderr_path)));
            }
        }
        if !status.success() {
            let what = match status.code() {
                Some(c) => format!("exit status {c}"),
                None => "a signal".to_string(),
            };
            return Err(NodeError::new(format!(
                "`{program}` failed with {what}{}",
                full_disk_note(&cwd)
            ))
            .with_details(tail(&stderr_path)));
        }
        keep_declared_outputs(&p.outputs, &out)
    }
}

/// The command's `HOME` and `TMPDIR`, relative to its working directory.
const HOME_DIR: &str = "home";

/// The command's standard output and error, in its `log` output.
const STDOUT_LOG: &str = "stdout.txt";
/// See [`STDOUT_LOG`].
const STDERR_LOG: &str = "stderr.txt";

/// Where input `port` (item `item` of a fan-in) is materialized, relative to the
/// command's working directory.
fn input_dir(port: &str, item: Option<&str>) -> PathBuf {
    let dir = Path::new("in").join(port);
    match item {
        Some(key) => dir.join(key),
        None => dir,
    }
}

/// `program` as the child's `PATH` finds it, looked up once per process: otherwise every
/// step's `execvp` tries each `PATH` entry in turn (eight failing `execve`s per step for
/// `sh` on a usual `PATH`). Names with a `/`, and `PATH`s with a relative entry (which
/// would be relative to the command's working directory), are left to `execvp`; so is a
/// program that is not found, for its error message.
fn resolve_program(program: &str, path: Option<&str>) -> PathBuf {
    use std::collections::HashMap;
    use std::os::unix::fs::PermissionsExt;
    use std::sync::{Mutex, OnceLock};
    static FOUND: OnceLock<Mutex<HashMap<(String, String), PathBuf>>> = OnceLock::new();
    let Some(path) = path.filter(|_| !program.contains('/') && !program.is_empty()) else {
        return PathBuf::from(program);
    };
    let key = (program.to_string(), path.to_string());
    let found = FOUND.get_or_init(Default::default);
    if let Some(p) = found.lock().ok().and_then(|m| m.get(&key).cloned()) {
        return p;
    }
    for dir in path.split(':') {
        if !dir.starts_with('/') {
            return PathBuf::from(program);
        }
        let candidate = Path::new(dir).join(program);
        let executable = fs::metadata(&candidate)
            .is_ok_and(|m| m.is_file() && m.permissions().mode() & 0o111 != 0);
        if executable {
            if let Ok(mut m) = found.lock() {
                m.insert(key, candidate.clone());
            }
            return candidate;
        }
    }
    PathBuf::from(program)
}

/// The values of the inherited variables that are set in this process's environment.
fn inherited(names: &[String]) -> BTreeMap<String, String> {
    names
        .iter()
        .filter_map(|n| std::env::var(n).ok().map(|v| (n.clone(), v)))
        .collect()
}

/// When a running command is stopped.
struct Limits {
    timeout: Option<Duration>,
    grace: Duration,
    max_bytes: Option<u64>,
}

/// Why a command was stopped.
enum Stop {
    TimedOut,
    TooMuchOutput(u64),
    Wait(std::io::Error),
}

/// A duration parameter in seconds; 0 is none.
fn seconds(v: f64, name: &str) -> Result<Option<Duration>, NodeError> {
    if v == 0.0 {
        return Ok(None);
    }
    Duration::try_from_secs_f64(v)
        .map(Some)
        .map_err(|_| NodeError::new(format!("{name} = {v} is not a usable number of seconds")))
}

/// Signals the process group `pgid` (the child's pid: `process_group(0)`). Only called
/// while the leader is unreaped (running or a zombie), so the id cannot have been
/// reused by another group.
fn signal_group(pgid: u32, signal: i32) {
    let Ok(pgid) = i32::try_from(pgid) else {
        return;
    };
    // SAFETY: kill(2) on a process group we created; a group already gone gives ESRCH.
    unsafe {
        libc::kill(-pgid, signal);
    }
}

/// Blocks until process `pid` has exited, leaving it unreaped (WNOWAIT): its pid, and
/// so its group id, stays taken until `Child::wait` reaps it.
fn wait_exited(pid: u32) -> std::io::Result<()> {
    loop {
        // SAFETY: a zeroed siginfo_t is a valid out-parameter for waitid(2).
        let mut info: libc::siginfo_t = unsafe { std::mem::zeroed() };
        // SAFETY: waitid on our own child with a valid siginfo pointer.
        let r = unsafe {
            libc::waitid(
                libc::P_PID,
                pid as libc::id_t,
                &mut info,
                libc::WEXITED | libc::WNOWAIT,
            )
        };
        if r == 0 {
            return Ok(());
        }
        let e = std::io::Error::last_os_error();
        if e.kind() != std::io::ErrorKind::Interrupted {
            return Err(e);
        }
    }
}

/// Process groups of the commands running now, for the interrupt handler (0: free).
static LIVE_GROUPS: [std::sync::atomic::AtomicI32; 64] =
    [const { std::sync::atomic::AtomicI32::new(0) }; 64];

/// Commands being started now, between `spawn` and the registration of their group.
static STARTING: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);

/// The signal that came while a command was being started (0: none), for the thread
/// that starts it to pass on once its group is registered.
static HELD: std::sync::atomic::AtomicI32 = std::sync::atomic::AtomicI32::new(0);

/// On SIGINT or SIGTERM to dragflow: pass it on to every running command's group (they
/// are in groups of their own, so the terminal's Ctrl-C does not reach them), then die
/// of it as before. Only async-signal-safe calls.
///
/// A command just spawned is not registered yet, and would outlive dragflow: while one
/// is being started the signal is held instead, and [`spawn_registered`] passes it on
/// once the group is known. The order of the atomics makes that exact: the handler
/// holds the signal before it looks for starting commands; a starter counts itself
/// before it looks for a held signal (and then starts nothing), and stops counting
/// itself before it looks again once its group is registered. Whichever comes first,
/// one of the two sees the other. (A spawn that blocks, an `execve` on a hung mount,
/// delays dragflow's death until it returns.)
extern "C" fn forward_and_die(signal: libc::c_int) {
    HELD.store(signal, std::sync::atomic::Ordering::SeqCst);
    if STARTING.load(std::sync::atomic::Ordering::SeqCst) > 0 {
        return;
    }
    for slot in &LIVE_GROUPS {
        let g = slot.load(std::sync::atomic::Ordering::SeqCst);
        if g > 0 {
            // SAFETY: kill(2) and signal(2) are async-signal-safe.
            unsafe {
                libc::kill(-g, signal);
            }
        }
    }
    // SAFETY: restoring the default action and raising the signal again.
    unsafe {
        libc::signal(signal, libc::SIG_DFL);
        libc::raise(signal);
    }
}

/// Installs [`forward_and_die`] for SIGINT and SIGTERM once, where no other handler is
/// installed. A process-wide policy, so the program decides it (the `dragflow` binary
/// calls this at its start), not the library behind its back; without it, a Ctrl-C
/// stops dragflow but not the commands of running `exec` nodes, which sit in process
/// groups of their own.
pub fn install_signal_forwarding() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        for signal in [libc::SIGINT, libc::SIGTERM] {
            // SAFETY: querying and setting a signal disposition with sigaction(2).
            unsafe {
                let mut old: libc::sigaction = std::mem::zeroed();
                if libc::sigaction(signal, std::ptr::null(), &mut old) == 0
                    && old.sa_sigaction == libc::SIG_DFL
                {
                    let mut new: libc::sigaction = std::mem::zeroed();
                    new.sa_sigaction = forward_and_die as *const () as usize;
                    libc::sigemptyset(&mut new.sa_mask);
                    libc::sigaction(signal, &new, std::ptr::null_mut());
                }
            }
        }
    });
}

/// Spawns `command` (in a process group of its own) and registers its group for the
/// interrupt handler, passing on a signal that came in between (see
/// [`forward_and_die`]).
fn spawn_registered(command: &mut Command) -> std::io::Result<(Child, LiveGroup)> {
    use std::sync::atomic::Ordering::SeqCst;
    STARTING.fetch_add(1, SeqCst);
    // A signal the handler took before it could see this count: its work may be under
    // way, so nothing more is started.
    let held = HELD.load(SeqCst);
    if held != 0 {
        STARTING.fetch_sub(1, SeqCst);
        forward_and_die(held);
        return Err(std::io::Error::new(
            std::io::ErrorKind::Interrupted,
            "interrupted before the command started",
        ));
    }
    let spawned = command.spawn();
    let live = spawned.as_ref().ok().map(|c| LiveGroup::register(c.id()));
    STARTING.fetch_sub(1, SeqCst);
    let held = HELD.load(SeqCst);
    if held != 0 {
        // Registered now: the handler's work, done here (it returns where another
        // command is still starting, whose thread does it then).
        forward_and_die(held);
    }
    let child = spawned?;
    Ok((child, live.unwrap_or(LiveGroup(None))))
}

/// A running command's group, registered for the interrupt handler while it lives.
struct LiveGroup(Option<usize>);

impl LiveGroup {
    fn register(pgid: u32) -> LiveGroup {
        let g = i32::try_from(pgid).unwrap_or(0);
        LiveGroup(LIVE_GROUPS.iter().position(|slot| {
            slot.compare_exchange(
                0,
                g,
                std::sync::atomic::Ordering::SeqCst,
                std::sync::atomic::Ordering::SeqCst,
            )
            .is_ok()
        }))
    }
}

impl Drop for LiveGroup {
    fn drop(&mut self) {
        if let Some(i) = self.0 {
            LIVE_GROUPS[i].store(0, std::sync::atomic::Ordering::SeqCst);
        }
    }
}

/// Stops the group: SIGTERM, up to `grace` for the command to exit, then SIGKILL.
fn stop_group(pgid: u32, exit: &ExitWatch, grace: Duration) {
    signal_group(pgid, libc::SIGTERM);
    if !matches!(exit.wait(Some(grace)), Ok(true)) {
        signal_group(pgid, libc::SIGKILL);
        let _ = exit.wait(None);
    }
    // What the command started and left in its group goes too.
    signal_group(pgid, libc::SIGKILL);
}

/// Waits for the command within the limits; whatever it leaves running in its group
/// afterwards is killed, and only then is the command reaped.
fn supervise(
    mut child: Child,
    _live: LiveGroup,
    limits: &Limits,
    written: &[&Path],
) -> Result<ExitStatus, Stop> {
    let pgid = child.id();
    let exit = ExitWatch::new(pgid);
    let start = Instant::now();
    let outcome = loop {
        // Sleep until the command exits or the next check is due.
        let mut wait = limits.max_bytes.map(|_| OUT_SIZE_EVERY);
        if let Some(t) = limits.timeout {
            let left = t.saturating_sub(start.elapsed());
            wait = Some(wait.map_or(left, |w| w.min(left)));
        }
        match exit.wait(wait) {
            Ok(true) => {
                signal_group(pgid, libc::SIGKILL);
                break Ok(());
            }
            Ok(false) => {}
            Err(e) => {
                signal_group(pgid, libc::SIGKILL);
                break Err(Stop::Wait(e));
            }
        }
        if limits.timeout.is_some_and(|t| start.elapsed() >= t) {
            stop_group(pgid, &exit, limits.grace);
            break Err(Stop::TimedOut);
        }
        if let Some(max) = limits.max_bytes {
            let n: u64 = written.iter().map(|d| tree_size(d)).sum();
            if n > max {
                stop_group(pgid, &exit, limits.grace);
                break Err(Stop::TooMuchOutput(n));
            }
        }
    };
    // Reaped last: until here the group id could not be reused.
    let status = child.wait();
    outcome?;
    status.map_err(Stop::Wait)
}

/// Notice of the child's exit, leaving it unreaped: a pidfd to poll where the kernel has
/// them (Linux 5.3 on), else a thread blocked in `waitid`. The pidfd spares every
/// command a thread (its stack mapped and unmapped, two wake-ups).
enum ExitWatch {
    Pidfd(std::os::fd::OwnedFd),
    Thread(mpsc::Receiver<std::io::Result<()>>),
}

impl ExitWatch {
    fn new(pid: u32) -> ExitWatch {
        // SAFETY: pidfd_open(2) on our own child, which is not reaped before the watch
        // is dropped; a descriptor it returns is ours to own.
        let fd = unsafe { libc::syscall(libc::SYS_pidfd_open, pid as libc::pid_t, 0) };
        if let Ok(fd) = i32::try_from(fd)
            && fd >= 0
        {
            // SAFETY: a fresh descriptor nobody else owns.
            return ExitWatch::Pidfd(unsafe { std::os::fd::FromRawFd::from_raw_fd(fd) });
        }
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            let _ = tx.send(wait_exited(pid));
        });
        ExitWatch::Thread(rx)
    }

    /// Waits up to `timeout` (`None`: as long as it takes); true once the child exited.
    fn wait(&self, timeout: Option<Duration>) -> std::io::Result<bool> {
        match self {
            ExitWatch::Pidfd(fd) => {
                let until = timeout.map(|t| Instant::now() + t);
                loop {
                    let ms = until.map_or(-1, |u| {
                        let left = u.saturating_duration_since(Instant::now());
                        // Rounded up, so that a wait never ends before the deadline.
                        i32::try_from(left.as_nanos().div_ceil(1_000_000)).unwrap_or(i32::MAX)
                    });
                    let mut p = libc::pollfd {
                        fd: std::os::fd::AsRawFd::as_raw_fd(fd),
                        events: libc::POLLIN,
                        revents: 0,
                    };
                    // SAFETY: one valid pollfd, for the length of the call.
                    match unsafe { libc::poll(&mut p, 1, ms) } {
                        0 => return Ok(false),
                        r if r > 0 => return Ok(true),
                        _ => {
                            let e = std::io::Error::last_os_error();
                            if e.kind() != std::io::ErrorKind::Interrupted {
                                return Err(e);
                            }
                        }
                    }
                }
            }
            ExitWatch::Thread(rx) => {
                let got = match timeout {
                    Some(t) => rx.recv_timeout(t),
                    None => rx.recv().map_err(|_| mpsc::RecvTimeoutError::Disconnected),
                };
                match got {
                    Ok(r) => r.map(|()| true),
                    Err(mpsc::RecvTimeoutError::Timeout) => Ok(false),
                    Err(mpsc::RecvTimeoutError::Disconnected) => {
                        Err(std::io::Error::other("the waiting thread ended"))
                    }
                }
            }
        }
    }
}

/// Bytes of the files below `dir` (symbolic links not followed).
fn tree_size(dir: &Path) -> u64 {
    let Ok(rd) = fs::read_dir(dir) else {
        return 0;
    };
    rd.flatten()
        .map(|e| match e.file_type() {
            Ok(t) if t.is_dir() => tree_size(&e.path()),
            Ok(t) if t.is_file() => e.metadata().map(|m| m.len()).unwrap_or(0),
            _ => 0,
        })
        .sum()
}

fn expand(arg: &str, in_dirs: &BTreeMap<String, PathBuf>, out: &Path) -> Result<String, NodeError> {
    let mut s = String::new();
    for piece in parse_arg(arg) {
        match piece {
            Piece::Text(t) => s.push_str(t),
            Piece::Out => s.push_str(&out.to_string_lossy()),
            Piece::Input(port) => match in_dirs.get(port) {
                Some(d) => s.push_str(&d.to_string_lossy()),
                None => {
                    return Err(NodeError::new(format!(
                        "argv uses `{{in.{port}}}` but no input `{port}` is connected"
                    )));
                }
            },
        }
    }
    Ok(s)
}

/// Checks that every declared output exists under `{out}` and resolves inside it (no
/// symlink may lead out), then removes everything that was not declared: the output is
/// exactly the declared files.
fn keep_declared_outputs(declared: &[String], out: &Path) -> Result<(), NodeError> {
    // Resolved only when needed: a path with no symbolic link on the way cannot leave
    // `{out}`, and `canonicalize` costs a `readlink` per component of the whole path.
    let mut out_real: Option<PathBuf> = None;
    let mut resolved_out = || -> Result<PathBuf, NodeError> {
        if let Some(r) = &out_real {
            return Ok(r.clone());
        }
        let r = out
            .canonicalize()
            .map_err(|e| NodeError::new(format!("resolving {{out}}: {e}")))?;
        out_real = Some(r.clone());
        Ok(r)
    };
    let mut keep: Vec<PathBuf> = Vec::with_capacity(declared.len());
    for o in declared {
        let want_dir = o.ends_with('/');
        let rel = o.trim_end_matches('/');
        let path = out.join(rel);
        let is_dir = match without_links(out, rel) {
            Some(meta) => meta.is_dir(),
            None => {
                let root = resolved_out()?;
                let real = path.canonicalize().map_err(|_| {
                    NodeError::new(format!(
                        "declared output `{o}` was not created under {{out}}"
                    ))
                })?;
                if !real.starts_with(&root) {
                    return Err(NodeError::new(format!(
                        "declared output `{o}` resolves to {}, outside {{out}}; refused",
                        real.display()
                    )));
                }
                real.is_dir()
            }
        };
        if want_dir != is_dir {
            return Err(NodeError::new(if want_dir {
                format!("declared output `{o}` should be a directory but is a file")
            } else {
                format!("declared output `{o}` is a directory; declare it as `{rel}/`")
            }));
        }
        if want_dir {
            check_inside(&path, &resolved_out()?)?;
        }
        keep.push(path);
    }
    prune(out, &keep)
}

/// The metadata of `root/rel` when it exists and no component of `rel` is a symbolic
/// link (one `lstat` per component); `None` otherwise.
fn without_links(root: &Path, rel: &str) -> Option<fs::Metadata> {
    let mut at = root.to_path_buf();
    let mut meta = None;
    for c in Path::new(rel).components() {
        let std::path::Component::Normal(name) = c else {
            return None;
        };
        at.push(name);
        let m = fs::symlink_metadata(&at).ok()?;
        if m.file_type().is_symlink() {
            return None;
        }
        meta = Some(m);
    }
    meta
}

/// Every file below `dir` must resolve inside `root`.
fn check_inside(dir: &Path, root: &Path) -> Result<(), NodeError> {
    let rd =
        fs::read_dir(dir).map_err(|e| NodeError::new(format!("reading {}: {e}", dir.display())))?;
    for entry in rd {
        let entry = entry.map_err(|e| NodeError::new(e.to_string()))?;
        let real = entry
            .path()
            .canonicalize()
            .map_err(|e| NodeError::new(format!("{}: {e}", entry.path().display())))?;
        if !real.starts_with(root) {
            return Err(NodeError::new(format!(
                "output file {} resolves outside {{out}}; refused",
                entry.path().display()
            )));
        }
        if real.is_dir() {
            check_inside(&entry.path(), root)?;
        }
    }
    Ok(())
}

/// Removes everything below `dir` that is neither a kept path nor on the way to one.
fn prune(dir: &Path, keep: &[PathBuf]) -> Result<(), NodeError> {
    let rd =
        fs::read_dir(dir).map_err(|e| NodeError::new(format!("reading {}: {e}", dir.display())))?;
    for entry in rd {
        let entry = entry.map_err(|e| NodeError::new(e.to_string()))?;
        let path = entry.path();
        if keep.iter().any(|k| k == &path) {
            continue;
        }
        let is_dir = entry.file_type().map(|t| t.is_dir()).unwrap_or(false);
        if is_dir && keep.iter().any(|k| k.starts_with(&path)) {
            prune(&path, keep)?;
        } else if is_dir {
            fs::remove_dir_all(&path)
                .map_err(|e| NodeError::new(format!("removing {}: {e}", path.display())))?;
        } else {
            fs::remove_file(&path)
                .map_err(|e| NodeError::new(format!("removing {}: {e}", path.display())))?;
        }
    }
    Ok(())
}

/// The last lines of a log file.
/// Below this many free bytes a failed command's file system counts as full.
const FULL_DISK_BYTES: u64 = 64 * 1024;

/// "; the file system holding its scratch directory DIR is full …" when the file system holding `dir` (the command's
/// scratch directory) has next to no room left: a command that fails for that reason
/// often cannot even write its error message into its log there.
fn full_disk_note(dir: &Path) -> String {
    let Ok(c) = std::ffi::CString::new(dir.as_os_str().as_encoded_bytes()) else {
        return String::new();
    };
    // SAFETY: statvfs fills the zeroed struct; the path is NUL-terminated.
    let mut st: libc::statvfs = unsafe { std::mem::zeroed() };
    if unsafe { libc::statvfs(c.as_ptr(), &mut st) } != 0 {
        return String::new();
    }
    let free = st.f_bavail as u64 * st.f_frsize as u64;
    if free >= FULL_DISK_BYTES {
        return String::new();
    }
    format!(
        "; the file system holding its scratch directory {} is full ({free} bytes free): No space left on device",
        dir.display()
    )
}

fn tail(path: &Path) -> String {
    let Ok(mut f) = fs::File::open(path) else {
        return String::new();
    };
    let len = f.metadata().map(|m| m.len()).unwrap_or(0);
    let _ = f.seek(SeekFrom::Start(len.saturating_sub(16 * 1024)));
    let mut buf = Vec::new();
    let _ = f.read_to_end(&mut buf);
    let text = String::from_utf8_lossy(&buf);
    let lines: Vec<&str> = text.lines().collect();
    lines[lines.len().saturating_sub(STDERR_TAIL_LINES)..].join("\n")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn output_paths() {
        for ok in ["a.txt", "d/", "a/b/c.txt"] {
            assert!(output_path_ok(ok), "{ok}");
        }
        for bad in ["", "/etc/passwd", "../x", "a/../../x", "./a", "a//b"] {
            assert!(!output_path_ok(bad), "{bad}");
        }
    }

    #[test]
    fn programs_are_found_on_the_childs_path_as_execvp_would() {
        let d = std::env::temp_dir().join(format!("dragflow-path-{}", std::process::id()));
        let (a, b) = (d.join("a"), d.join("b"));
        fs::create_dir_all(&a).unwrap();
        fs::create_dir_all(&b).unwrap();
        let tool = |dir: &Path, mode: u32| {
            use std::os::unix::fs::PermissionsExt;
            let p = dir.join("tool");
            fs::write(&p, "#!/bin/sh\n").unwrap();
            fs::set_permissions(&p, fs::Permissions::from_mode(mode)).unwrap();
        };
        tool(&a, 0o644); // not executable: skipped, as execvp skips it
        tool(&b, 0o755);
        let path = format!("{}:{}", a.display(), b.display());
        assert_eq!(resolve_program("tool", Some(&path)), b.join("tool"));
        // Found once, then from memory.
        assert_eq!(resolve_program("tool", Some(&path)), b.join("tool"));
        // Left to execvp: names with a slash, relative PATH entries, unknown programs.
        assert_eq!(
            resolve_program("./tool", Some(&path)),
            PathBuf::from("./tool")
        );
        let relative = format!("bin:{}", b.display());
        assert_eq!(
            resolve_program("tool", Some(&relative)),
            PathBuf::from("tool")
        );
        assert_eq!(
            resolve_program("no-such-tool", Some(&path)),
            PathBuf::from("no-such-tool")
        );
        assert_eq!(resolve_program("tool", None), PathBuf::from("tool"));
        let _ = fs::remove_dir_all(&d);
    }
}
