//! One way to run `flotilla launch` (or `soak`) as a child process, for the tests, the
//! benchmarks and `flotilla sweep`: started with its arguments, its stdout and stderr kept
//! (in memory, or in a log file), waited for within a limit with a hook called while it
//! runs, reaped with its resource usage, and stopped (SIGTERM, a grace period, SIGKILL)
//! when the caller gives up, returns early or panics.

use std::ffi::OsStr;
use std::io::Read;
use std::os::unix::process::ExitStatusExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// Where the child's stdout and stderr go.
#[derive(Debug, Clone)]
pub enum Streams {
    /// Kept in memory (read by two threads, so a chatty child never blocks on a pipe).
    Capture,
    /// Both appended to this file.
    File(PathBuf),
    /// Discarded.
    Null,
}

/// Why a launch child could not be run to its end.
#[derive(Debug, thiserror::Error)]
pub enum HarnessError {
    /// It could not be started.
    #[error("cannot start {command}: {source}")]
    Start {
        /// The command line.
        command: String,
        /// The operating system's error.
        source: std::io::Error,
    },
    /// It ran past its limit and was stopped.
    #[error("{command} did not end within {limit:?}; stopped it. stderr: {stderr}")]
    Timeout {
        /// The command line.
        command: String,
        /// The limit.
        limit: Duration,
        /// What it wrote on stderr (captured streams only), on one line.
        stderr: String,
    },
    /// Waiting for it failed.
    #[error("waiting for {command}: {source}")]
    Wait {
        /// The command line.
        command: String,
        /// The operating system's error.
        source: std::io::Error,
    },
}

/// How a launch child ended.
#[derive(Debug)]
pub struct Ended {
    /// Its exit status.
    pub status: ExitStatus,
    /// What it wrote on stdout ([`Streams::Capture`]; empty otherwise).
    pub stdout: String,
    /// What it wrote on stderr ([`Streams::Capture`]; empty otherwise).
    pub stderr: String,
    /// From the start to the reaping (s).
    pub wall_s: f64,
    /// CPU time of the child and of its reaped children (its tasks), user + system (s),
    /// from `wait4`.
    pub rusage_s: f64,
}

/// A running launch (or any `flotilla` command) that is stopped if it is dropped before it
/// ended.
pub struct LaunchChild {
    child: Option<Child>,
    command: String,
    started: Instant,
    readers: Option<(JoinHandle<String>, JoinHandle<String>)>,
}

fn read_all(p: Option<impl Read + Send + 'static>) -> JoinHandle<String> {
    std::thread::spawn(move || {
        let mut s = String::new();
        if let Some(mut p) = p {
            let _ = p.read_to_string(&mut s);
        }
        s
    })
}

impl LaunchChild {
    /// Starts `exe` with `args`, its output to `streams`, stdin closed.
    pub fn start<S: AsRef<OsStr>>(
        exe: &Path,
        args: &[S],
        streams: Streams,
    ) -> Result<LaunchChild, HarnessError> {
        let command = std::iter::once(exe.as_os_str())
            .chain(args.iter().map(AsRef::as_ref))
            .map(|a| a.to_string_lossy().into_owned())
            .collect::<Vec<_>>()
            .join(" ");
        let start_err = |source| HarnessError::Start {
            command: command.clone(),
            source,
        };
        let mut cmd = Command::new(exe);
        cmd.args(args).stdin(Stdio::null());
        match &streams {
            Streams::Capture => {
                cmd.stdout(Stdio::piped()).stderr(Stdio::piped());
            }
            Streams::File(p) => {
                let f = std::fs::OpenOptions::new()
                    .create(true)
                    .append(true)
                    .open(p)
                    .map_err(start_err)?;
                cmd.stdout(f.try_clone().map_err(start_err)?).stderr(f);
            }
            Streams::Null => {
                cmd.stdout(Stdio::null()).stderr(Stdio::null());
            }
        }
        let mut child = cmd.spawn().map_err(start_err)?;
        let readers = matches!(streams, Streams::Capture)
            .then(|| (read_all(child.stdout.take()), read_all(child.stderr.take())));
        Ok(LaunchChild {
            child: Some(child),
            command,
            started: Instant::now(),
            readers,
        })
    }

    /// The child's pid.
    pub fn pid(&self) -> u32 {
        self.child.as_ref().map_or(0, Child::id)
    }

    /// The command line.
    pub fn command(&self) -> &str {
        &self.command
    }

    /// Waits up to `limit` for the child to end.
    pub fn wait(self, limit: Duration) -> Result<Ended, HarnessError> {
        self.wait_polling(limit, |_, _| {})
    }

    /// Waits up to `limit`, calling `poll(pid, time since the start)` about every 20 ms
    /// while the child runs (before each look, so `/proc/<pid>` is still there). Past
    /// the limit the child is stopped and the wait fails with [`HarnessError::Timeout`].
    pub fn wait_polling(
        mut self,
        limit: Duration,
        mut poll: impl FnMut(u32, Duration),
    ) -> Result<Ended, HarnessError> {
        let pid = self.pid();
        let mut status = 0i32;
        // SAFETY: an all-zero rusage is a valid value.
        let mut ru: libc::rusage = unsafe { std::mem::zeroed() };
        loop {
            poll(pid, self.started.elapsed());
            // SAFETY: `pid` is our child; `status` and `ru` are valid for writes.
            let r = unsafe { libc::wait4(pid as i32, &mut status, libc::WNOHANG, &mut ru) };
            if r == pid as i32 {
                break;
            }
            if r < 0 {
                return Err(HarnessError::Wait {
                    command: self.command.clone(),
                    source: std::io::Error::last_os_error(),
                });
            }
            if self.started.elapsed() > limit {
                self.stop();
                let (_, stderr) = self.streams();
                return Err(HarnessError::Timeout {
                    command: self.command.clone(),
                    limit,
                    stderr: stderr.replace('\n', " | "),
                });
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        // Reaped by wait4: the `Child` must not be waited for or signalled again.
        self.child = None;
        let wall_s = self.started.elapsed().as_secs_f64();
        let (stdout, stderr) = self.streams();
        let t = |v: libc::timeval| v.tv_sec as f64 + v.tv_usec as f64 * 1e-6;
        Ok(Ended {
            status: ExitStatus::from_raw(status),
            stdout,
            stderr,
            wall_s,
            rusage_s: t(ru.ru_utime) + t(ru.ru_stime),
        })
    }

    /// What the reader threads collected (empty unless captured).
    fn streams(&mut self) -> (String, String) {
        match self.readers.take() {
            Some((o, e)) => (o.join().unwrap_or_default(), e.join().unwrap_or_default()),
            None => (String::new(), String::new()),
        }
    }

    /// Stops the child if it still runs: SIGTERM (the launcher tears its graph down), up to
    /// 3 s of grace, then SIGKILL; and reaps it.
    pub fn stop(&mut self) {
        let Some(mut c) = self.child.take() else {
            return;
        };
        // SAFETY: a plain signal to our own, not yet reaped, child.
        unsafe { libc::kill(c.id() as i32, libc::SIGTERM) };
        let t0 = Instant::now();
        while t0.elapsed() < Duration::from_secs(3) {
            if let Ok(Some(_)) = c.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let _ = c.kill();
        let _ = c.wait();
    }
}

impl Drop for LaunchChild {
    fn drop(&mut self) {
        self.stop();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_child_is_waited_for_captured_and_stopped_past_its_limit() {
        let sh = Path::new("/bin/sh");
        let e = LaunchChild::start(
            sh,
            &["-c", "echo out; echo err >&2; exit 3"],
            Streams::Capture,
        )
        .unwrap()
        .wait(Duration::from_secs(10))
        .unwrap();
        assert_eq!(e.status.code(), Some(3));
        assert_eq!((e.stdout.as_str(), e.stderr.as_str()), ("out\n", "err\n"));
        let mut polls = 0;
        let slow = LaunchChild::start(sh, &["-c", "sleep 30"], Streams::Null).unwrap();
        let pid = slow.pid();
        let r = slow.wait_polling(Duration::from_millis(200), |_, _| polls += 1);
        assert!(matches!(r, Err(HarnessError::Timeout { .. })), "{r:?}");
        assert!(polls >= 2);
        assert!(!flotilla_runtime::procfs::alive(pid), "stopped and reaped");
    }
}
