//! What the ping side holds while it runs: the run's iceoryx2 files, the peer process, and
//! the watchdog that ends everything when the measurement stalls.

use std::process::Child;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

use anyhow::{bail, Context, Result};
use flotilla_runtime::RunId;

use super::STALL_LIMIT;

/// Removes the run's iceoryx2 files when dropped, also on error.
pub(super) struct RunGuard(pub(super) RunId);

impl Drop for RunGuard {
    fn drop(&mut self) {
        self.0.cleanup();
    }
}

/// Kills and reaps the peer when dropped unless it already exited.
pub(super) struct PeerGuard(pub(super) Option<Child>);

impl PeerGuard {
    pub(super) fn pid(&self) -> u32 {
        self.0.as_ref().map_or(0, Child::id)
    }

    /// Waits up to `timeout` for a clean exit; kills it otherwise.
    pub(super) fn finish(&mut self, timeout: Duration) -> Result<std::process::ExitStatus> {
        let child = self.0.as_mut().context("peer already reaped")?;
        let deadline = std::time::Instant::now() + timeout;
        loop {
            if let Some(status) = child.try_wait()? {
                self.0 = None;
                return Ok(status);
            }
            if std::time::Instant::now() > deadline {
                bail!("peer did not exit within {timeout:?}");
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }
}

impl Drop for PeerGuard {
    fn drop(&mut self) {
        if let Some(mut c) = self.0.take() {
            if matches!(c.try_wait(), Ok(None)) {
                let _ = c.kill();
            }
            let _ = c.wait();
        }
    }
}

/// Kills the peer, removes the run's files and ends the process when the measurement makes
/// no progress for [`STALL_LIMIT`] (a peer stuck in a blocking call would block us too).
pub(super) struct Watchdog {
    progress: Arc<AtomicU64>,
    done: Arc<AtomicBool>,
    handle: Option<std::thread::JoinHandle<()>>,
}

impl Watchdog {
    pub(super) fn start(pid: u32, run: RunId) -> Watchdog {
        let progress = Arc::new(AtomicU64::new(0));
        let done = Arc::new(AtomicBool::new(false));
        let (p, d) = (progress.clone(), done.clone());
        let handle = std::thread::spawn(move || {
            let mut last = 0;
            let mut since = std::time::Instant::now();
            while !d.load(Ordering::SeqCst) {
                std::thread::sleep(Duration::from_millis(250));
                let now = p.load(Ordering::SeqCst);
                let died = flotilla_runtime::procfs::is_zombie(pid);
                if now != last && !died {
                    last = now;
                    since = std::time::Instant::now();
                } else if (died || since.elapsed() > STALL_LIMIT) && !d.load(Ordering::SeqCst) {
                    if died {
                        eprintln!(
                            "flotilla-bench transport: the peer {pid} died; cleaning up, exiting"
                        );
                    } else {
                        eprintln!(
                            "flotilla-bench transport: no progress for {STALL_LIMIT:?}; killing peer {pid}, cleaning up, exiting"
                        );
                    }
                    // SAFETY: signalling and reaping our own child.
                    unsafe {
                        libc::kill(pid as libc::pid_t, libc::SIGKILL);
                        libc::waitpid(pid as libc::pid_t, core::ptr::null_mut(), 0);
                    }
                    run.cleanup();
                    std::process::exit(3);
                }
            }
        });
        Watchdog {
            progress,
            done,
            handle: Some(handle),
        }
    }

    pub(super) fn tick(&self) {
        self.progress.fetch_add(1, Ordering::SeqCst);
    }
}

impl Drop for Watchdog {
    fn drop(&mut self) {
        self.done.store(true, Ordering::SeqCst);
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}
