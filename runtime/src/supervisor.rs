//! Launching and supervising the child processes of a run, and the process-wide stop flag.
//!
//! # Signals and Ctrl-C
//!
//! Each child is started in a process group of its own (by default) and with
//! `PR_SET_PDEATHSIG = SIGTERM`:
//!
//! * A terminal's Ctrl-C sends SIGINT to the foreground group, i.e. the launcher only. The
//!   launcher's [`install_stop_handler`] flag goes up, it calls
//!   [`Supervisor::terminate_all`] (SIGTERM to every child's group, a grace period, then
//!   SIGKILL) and still gathers every child's exit status and results. Children thus stop
//!   in an order the launcher controls, not all at once mid-write.
//! * If the launcher itself dies (even by SIGKILL), the kernel sends each child SIGTERM
//!   (the parent-death signal), so no child outlives it; [`crate::run::cleanup_stale`]
//!   removes what the dead run left in shared memory at the next launch.
//! * Signalling the child's group also reaches grandchildren a child may have started.
//!
//! The parent-death signal fires when the *thread* that spawned the child exits: spawn from
//! the main thread or from a thread that lives as long as the run.
//!
//! Children are reaped with `waitpid` (never left as zombies, which iceoryx2 would still
//! count as alive); dropping a [`Supervisor`] kills and reaps whatever still runs.

use std::io;
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::PathBuf;
use std::process::{Child, ChildStdin, ChildStdout, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Once;
use std::time::Duration;

use crate::clock::now_ns;

/// What to start: a name for reports, the program and its arguments.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChildSpec {
    /// Name of the child in events and reports (unique within a supervisor).
    pub name: String,
    /// Program to execute.
    pub program: PathBuf,
    /// Command-line arguments.
    pub args: Vec<String>,
}

impl ChildSpec {
    /// Convenience constructor.
    pub fn new(
        name: impl Into<String>,
        program: impl Into<PathBuf>,
        args: impl IntoIterator<Item = impl Into<String>>,
    ) -> ChildSpec {
        ChildSpec {
            name: name.into(),
            program: program.into(),
            args: args.into_iter().map(Into::into).collect(),
        }
    }
}

/// How children are started.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SpawnOptions {
    /// Put each child in a process group of its own (see the module docs).
    pub own_process_group: bool,
    /// Signal the kernel sends a child when the spawning thread dies (`None`: none).
    pub parent_death_signal: Option<i32>,
    /// Pipe each child's stdout to the supervisor (see [`Supervisor::take_stdout`]);
    /// otherwise it is inherited.
    pub capture_stdout: bool,
    /// Pipe the supervisor to each child's stdin (see [`Supervisor::take_stdin`]);
    /// otherwise stdin is /dev/null.
    pub pipe_stdin: bool,
    /// Extra environment variables for every child.
    pub env: Vec<(String, String)>,
}

impl Default for SpawnOptions {
    fn default() -> Self {
        SpawnOptions {
            own_process_group: true,
            parent_death_signal: Some(libc::SIGTERM),
            capture_stdout: false,
            pipe_stdin: false,
            env: Vec::new(),
        }
    }
}

/// Errors of the supervisor.
#[derive(Debug, thiserror::Error)]
pub enum SupervisorError {
    /// A child could not be started (the ones already started are killed and reaped).
    #[error("cannot start child {name:?} ({program:?})")]
    Spawn {
        /// Child name.
        name: String,
        /// Program.
        program: PathBuf,
        /// The OS error.
        #[source]
        source: io::Error,
    },
    /// Two specs share a name.
    #[error("duplicate child name {0:?}")]
    DuplicateName(String),
}

/// A child's end, as reaped.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ChildEvent {
    /// The child exited with `code`.
    Exited {
        /// Child name.
        name: String,
        /// Exit code.
        code: i32,
    },
    /// The child was ended by `signal`.
    Signaled {
        /// Child name.
        name: String,
        /// Signal number.
        signal: i32,
    },
}

impl ChildEvent {
    /// Name of the child.
    pub fn name(&self) -> &str {
        match self {
            ChildEvent::Exited { name, .. } | ChildEvent::Signaled { name, .. } => name,
        }
    }

    /// True for `Exited { code: 0 }`.
    pub fn success(&self) -> bool {
        matches!(self, ChildEvent::Exited { code: 0, .. })
    }

    fn from_status(name: &str, status: ExitStatus) -> ChildEvent {
        match (status.code(), status.signal()) {
            (Some(code), _) => ChildEvent::Exited {
                name: name.to_owned(),
                code,
            },
            (None, Some(signal)) => ChildEvent::Signaled {
                name: name.to_owned(),
                signal,
            },
            (None, None) => ChildEvent::Exited {
                name: name.to_owned(),
                code: -1,
            },
        }
    }
}

struct Slot {
    name: String,
    pid: u32,
    child: Child,
    ended: Option<ChildEvent>,
}

/// Owns the children of a run: starts, polls, terminates and reaps them.
pub struct Supervisor {
    slots: Vec<Slot>,
    own_group: bool,
}

impl std::fmt::Debug for Supervisor {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Supervisor")
            .field("children", &self.pids())
            .field("running", &self.running())
            .finish()
    }
}

impl Supervisor {
    /// Starts every spec with [`SpawnOptions::default`].
    pub fn spawn(
        specs: impl IntoIterator<Item = ChildSpec>,
    ) -> Result<Supervisor, SupervisorError> {
        Self::spawn_with(specs, &SpawnOptions::default())
    }

    /// Starts every spec with explicit options. On failure the children already started
    /// are killed and reaped before the error is returned.
    pub fn spawn_with(
        specs: impl IntoIterator<Item = ChildSpec>,
        options: &SpawnOptions,
    ) -> Result<Supervisor, SupervisorError> {
        let mut sup = Supervisor {
            slots: Vec::new(),
            own_group: options.own_process_group,
        };
        for spec in specs {
            sup.add(spec, options)?;
        }
        Ok(sup)
    }

    /// Starts one more child. A name may be reused once its previous child has ended and
    /// been reaped (a restart): the new child replaces it.
    pub fn add(&mut self, spec: ChildSpec, options: &SpawnOptions) -> Result<u32, SupervisorError> {
        if self
            .slots
            .iter()
            .any(|s| s.name == spec.name && s.ended.is_none())
        {
            return Err(SupervisorError::DuplicateName(spec.name));
        }
        self.slots.retain(|s| s.name != spec.name);
        let mut cmd = Command::new(&spec.program);
        cmd.args(&spec.args).stdin(if options.pipe_stdin {
            Stdio::piped()
        } else {
            Stdio::null()
        });
        if options.capture_stdout {
            cmd.stdout(Stdio::piped());
        }
        for (k, v) in &options.env {
            cmd.env(k, v);
        }
        if options.own_process_group {
            cmd.process_group(0);
        }
        if let Some(sig) = options.parent_death_signal {
            // SAFETY: getpid is async-signal-safe; evaluated here in the parent.
            let parent = unsafe { libc::getpid() };
            // SAFETY: the closure only makes async-signal-safe system calls (prctl, getppid,
            // raise) between fork and exec.
            unsafe {
                cmd.pre_exec(move || {
                    if libc::prctl(libc::PR_SET_PDEATHSIG, sig as libc::c_ulong, 0, 0, 0) != 0 {
                        return Err(io::Error::last_os_error());
                    }
                    // The parent may have died before the prctl took effect.
                    if libc::getppid() != parent {
                        libc::raise(sig);
                    }
                    Ok(())
                });
            }
        }
        let child = cmd.spawn().map_err(|source| SupervisorError::Spawn {
            name: spec.name.clone(),
            program: spec.program.clone(),
            source,
        })?;
        let pid = child.id();
        self.slots.push(Slot {
            name: spec.name,
            pid,
            child,
            ended: None,
        });
        Ok(pid)
    }

    /// Name and pid of every child started (running or not).
    pub fn pids(&self) -> Vec<(String, u32)> {
        self.slots.iter().map(|s| (s.name.clone(), s.pid)).collect()
    }

    /// Number of children not yet reaped.
    pub fn running(&self) -> usize {
        self.slots.iter().filter(|s| s.ended.is_none()).count()
    }

    /// How each child ended (`None` while it runs), in start order.
    pub fn outcomes(&self) -> Vec<(String, Option<ChildEvent>)> {
        self.slots
            .iter()
            .map(|s| (s.name.clone(), s.ended.clone()))
            .collect()
    }

    /// The piped stdout of child `name` (with [`SpawnOptions::capture_stdout`]), once.
    pub fn take_stdout(&mut self, name: &str) -> Option<ChildStdout> {
        self.slots
            .iter_mut()
            .find(|s| s.name == name)
            .and_then(|s| s.child.stdout.take())
    }

    /// The piped stdin of child `name` (with [`SpawnOptions::pipe_stdin`]), once.
    pub fn take_stdin(&mut self, name: &str) -> Option<ChildStdin> {
        self.slots
            .iter_mut()
            .find(|s| s.name == name)
            .and_then(|s| s.child.stdin.take())
    }

    /// Reaps (waitpid WNOHANG) every child that ended since the last call and reports it.
    pub fn poll(&mut self) -> Vec<ChildEvent> {
        let mut events = Vec::new();
        for slot in self.slots.iter_mut().filter(|s| s.ended.is_none()) {
            if let Ok(Some(status)) = slot.child.try_wait() {
                events.push(Self::finish(slot, status, self.own_group));
            }
        }
        events
    }

    fn finish(slot: &mut Slot, status: ExitStatus, own_group: bool) -> ChildEvent {
        let ev = ChildEvent::from_status(&slot.name, status);
        slot.ended = Some(ev.clone());
        if own_group {
            // Whatever the child left running in its group goes with it. The group id
            // cannot be reused while members remain; with none left this is ESRCH.
            // SAFETY: plain kill(2) on a negative pid (process group).
            unsafe {
                libc::kill(-(slot.pid as libc::pid_t), libc::SIGKILL);
            }
        }
        ev
    }

    /// Polls until every child has ended or `timeout` passes; returns the events.
    pub fn wait_all(&mut self, timeout: Duration) -> Vec<ChildEvent> {
        let deadline = now_ns().saturating_add(timeout.as_nanos() as u64);
        let mut events = self.poll();
        while self.running() > 0 && now_ns() < deadline {
            std::thread::sleep(Duration::from_millis(5));
            events.extend(self.poll());
        }
        events
    }

    fn signal_running(&self, sig: i32) {
        for slot in self.slots.iter().filter(|s| s.ended.is_none()) {
            let target = if self.own_group {
                -(slot.pid as libc::pid_t)
            } else {
                slot.pid as libc::pid_t
            };
            // SAFETY: plain kill(2) on a child (or its group) that has not been reaped, so
            // its pid cannot have been reused.
            unsafe {
                libc::kill(target, sig);
            }
        }
    }

    /// Sends `sig` to every running child (its group when children have their own).
    pub fn signal_all(&self, sig: i32) {
        self.signal_running(sig);
    }

    /// Stops every child: SIGTERM, up to `grace` for them to exit, then SIGKILL, and reaps
    /// all of them. Returns the events of the children that ended during the call.
    pub fn terminate_all(&mut self, grace: Duration) -> Vec<ChildEvent> {
        let mut events = self.poll();
        if self.running() == 0 {
            return events;
        }
        self.signal_running(libc::SIGTERM);
        events.extend(self.wait_all(grace));
        if self.running() > 0 {
            self.signal_running(libc::SIGKILL);
        }
        let own_group = self.own_group;
        for slot in self.slots.iter_mut().filter(|s| s.ended.is_none()) {
            match slot.child.wait() {
                Ok(status) => events.push(Self::finish(slot, status, own_group)),
                Err(_) => {
                    // Already reaped elsewhere (e.g. SIGCHLD ignored): record as killed.
                    let ev = ChildEvent::Signaled {
                        name: slot.name.clone(),
                        signal: libc::SIGKILL,
                    };
                    slot.ended = Some(ev.clone());
                    events.push(ev);
                }
            }
        }
        events
    }
}

impl Drop for Supervisor {
    /// Kills (SIGKILL) and reaps every child still running.
    fn drop(&mut self) {
        self.poll();
        if self.running() > 0 {
            self.signal_running(libc::SIGKILL);
            let own_group = self.own_group;
            for slot in self.slots.iter_mut().filter(|s| s.ended.is_none()) {
                if let Ok(status) = slot.child.wait() {
                    Self::finish(slot, status, own_group);
                }
            }
        }
    }
}

static STOP: AtomicBool = AtomicBool::new(false);
static STOP_INSTALL: Once = Once::new();
static SIGNALS: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);

/// How long a process may take to stop after the first stop signal (teardown, report,
/// plots) before it exits anyway: a stop never hangs, whatever a library below it does
/// (a deadlocked Zenoh session's teardown held a launcher for good; docs/multi-host.md).
/// [`STOP_GRACE_ENV`] sets another, in whole seconds.
pub const STOP_GRACE: Duration = Duration::from_secs(60);

/// The environment variable that sets the stop's grace in whole seconds (at least 1).
pub const STOP_GRACE_ENV: &str = "FLOTILLA_STOP_GRACE_S";

static GRACE_S: std::sync::atomic::AtomicU64 =
    std::sync::atomic::AtomicU64::new(STOP_GRACE.as_secs());

/// The grace [`STOP_GRACE_ENV`] asks for: `Err` names the variable, the value and what
/// is allowed.
pub fn stop_grace_from(v: Option<&str>) -> Result<Duration, String> {
    match v {
        None => Ok(STOP_GRACE),
        Some(v) => match v.trim().parse::<u64>() {
            Ok(s) if s >= 1 => Ok(Duration::from_secs(s)),
            _ => Err(format!(
                "{STOP_GRACE_ENV} = {v:?}: not a whole number of seconds of at least 1; \
                 using {} s",
                STOP_GRACE.as_secs()
            )),
        },
    }
}

/// What a stop signal does, given how many came before it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OnSignal {
    /// The first: raise the stop flag, and exit anyway after [`STOP_GRACE`].
    Stop,
    /// A later one: exit now.
    Exit,
}

/// The action of the `n`-th stop signal (1 for the first).
pub fn on_signal(n: u32) -> OnSignal {
    if n <= 1 {
        OnSignal::Stop
    } else {
        OnSignal::Exit
    }
}

/// The exit status of a stop that could not finish (128 + SIGTERM, as a shell reports it).
pub const FORCED_EXIT: i32 = 143;

fn handle_signal() {
    let n = SIGNALS.fetch_add(1, Ordering::SeqCst) + 1;
    match on_signal(n) {
        OnSignal::Stop => {
            STOP.store(true, Ordering::SeqCst);
            // The watchdog of the stop: the process normally ends long before it fires.
            let _ = std::thread::Builder::new()
                .name("stop-grace".into())
                .spawn(|| {
                    let grace = GRACE_S.load(Ordering::SeqCst);
                    std::thread::sleep(Duration::from_secs(grace));
                    eprintln!(
                        "flotilla: still not stopped {grace} s after the stop signal; exiting \
                         (what this run wrote so far stays; the next launch cleans what \
                         it left; {STOP_GRACE_ENV} sets the grace)"
                    );
                    std::process::exit(FORCED_EXIT);
                });
        }
        OnSignal::Exit => {
            eprintln!("flotilla: second stop signal; exiting now");
            std::process::exit(FORCED_EXIT);
        }
    }
}

/// Installs (once per process) a SIGINT/SIGTERM/SIGHUP handler that raises the returned
/// flag, and returns the flag. Later calls return the same flag without reinstalling. If
/// another handler was installed through `ctrlc` already, a warning is printed and the flag
/// is still returned (it then only moves through [`request_stop`]).
///
/// A stop never hangs: a second signal exits at once, and a process still running
/// [`STOP_GRACE`] after the first exits with [`FORCED_EXIT`] ([`on_signal`]).
pub fn install_stop_handler() -> &'static AtomicBool {
    STOP_INSTALL.call_once(|| {
        let v = std::env::var(STOP_GRACE_ENV).ok();
        let grace = stop_grace_from(v.as_deref()).unwrap_or_else(|e| {
            eprintln!("flotilla-runtime: {e}");
            STOP_GRACE
        });
        GRACE_S.store(grace.as_secs(), Ordering::SeqCst);
        if let Err(e) = ctrlc::set_handler(handle_signal) {
            eprintln!("flotilla-runtime: cannot install stop handler: {e}");
        }
    });
    &STOP
}

/// Whether a stop was requested (by signal or [`request_stop`]).
pub fn stop_requested() -> bool {
    STOP.load(Ordering::SeqCst)
}

/// Raises the stop flag from code (e.g. an aborting task).
pub fn request_stop() {
    STOP.store(true, Ordering::SeqCst);
}
