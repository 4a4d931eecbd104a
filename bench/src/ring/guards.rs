//! What the bench process holds while it runs: the run's files, and the watchdog that kills
//! every peer when one dies or the run stalls.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

use anyhow::{Context, Result};
use flotilla_runtime::RunId;

use super::{STALL_LIMIT, WATCHDOG_GRACE};

/// Removes the run's files when dropped (declared first, so dropped last).
pub(super) struct RunGuard(pub(super) RunId);

impl Drop for RunGuard {
    fn drop(&mut self) {
        self.0.cleanup();
    }
}

/// Kills every peer when one dies or the run stalls (a peer stuck in a blocking call would
/// block the bench too); the bench then fails on the closed pipes or the ring's timeouts.
pub(super) struct Watchdog {
    progress: Arc<AtomicU64>,
    done: Arc<AtomicBool>,
    /// Why the watchdog killed the peers, once it has.
    fired: Arc<std::sync::Mutex<Option<String>>>,
    handle: Option<std::thread::JoinHandle<()>>,
}

impl Watchdog {
    pub(super) fn start(pids: Vec<(usize, u32)>, run: RunId) -> Result<Watchdog> {
        let progress = Arc::new(AtomicU64::new(0));
        let done = Arc::new(AtomicBool::new(false));
        let fired = Arc::new(std::sync::Mutex::new(None));
        let (p, d, f) = (progress.clone(), done.clone(), fired.clone());
        let handle = std::thread::Builder::new()
            .name("wake-ring watchdog".into())
            .spawn(move || {
                let mut last = 0;
                let mut since = std::time::Instant::now();
                while !d.load(Ordering::SeqCst) {
                    std::thread::sleep(Duration::from_millis(100));
                    let dead = pids.iter().find(|(_, pid)| flotilla_runtime::procfs::is_zombie(*pid));
                    let now = p.load(Ordering::SeqCst);
                    if now != last {
                        last = now;
                        since = std::time::Instant::now();
                    }
                    let stalled = since.elapsed() > STALL_LIMIT;
                    if (dead.is_none() && !stalled) || d.load(Ordering::SeqCst) {
                        continue;
                    }
                    let why = match dead {
                        Some((i, pid)) => format!(
                            "ring member {i} (pid {pid}) exited; the watchdog killed the others"
                        ),
                        None => format!(
                            "no progress for {STALL_LIMIT:?}; the watchdog killed every ring member"
                        ),
                    };
                    eprintln!("flotilla-bench wake-ring: {why}");
                    if let Ok(mut g) = f.lock() {
                        *g = Some(why);
                    }
                    for (_, pid) in &pids {
                        // SAFETY: kill(2) on the process group of our own child, which the
                        // bench reaps only after this thread has ended.
                        unsafe { libc::kill(-(*pid as libc::pid_t), libc::SIGKILL) };
                    }
                    let t = std::time::Instant::now();
                    while t.elapsed() < WATCHDOG_GRACE {
                        if d.load(Ordering::SeqCst) {
                            return;
                        }
                        std::thread::sleep(Duration::from_millis(50));
                    }
                    eprintln!(
                        "flotilla-bench wake-ring: the bench did not end by itself; removing the run's files, exiting"
                    );
                    run.cleanup();
                    std::process::exit(3);
                }
            })
            .context("starting the watchdog thread")?;
        Ok(Watchdog {
            progress,
            done,
            fired,
            handle: Some(handle),
        })
    }

    #[inline]
    pub(super) fn tick(&self) {
        self.progress.fetch_add(1, Ordering::Relaxed);
    }

    /// Why the watchdog killed the peers, if it has.
    pub(super) fn fired(&self) -> Option<String> {
        self.fired.lock().ok().and_then(|g| g.clone())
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
