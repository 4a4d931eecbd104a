//! A thread that ticks every [`TICK`]: what bounds the untimed waits of the futex and
//! semaphore listeners of [`crate::transport`].
//!
//! A listener of those kinds blocks without a timeout: a timed `futex(FUTEX_WAIT)` arms and
//! cancels a kernel timer on every wait, a measurable cost per lockstep step
//! (docs/BENCHMARKS.md, `flotilla-bench wake-ring`), and iceoryx2's timed wait on a
//! semaphore polls. A [`Ticker`] thread of the listening process wakes
//! its listener every [`TICK`] instead, and the listener, finding no notification, reads
//! the clock and returns once its timeout has passed. The ticker is a normal
//! (`SCHED_OTHER`) thread: on a core whose real-time tasks hand it on without idling (a
//! lockstep chain) it runs only when that chain stalls, which is when a timeout matters.

use core::fmt::Debug;
use core::time::Duration;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;

/// How often a [`Ticker`] wakes its listener: the longest a futex or semaphore listener
/// sleeps without a real notification, and so the granularity of their timeouts.
pub const TICK: Duration = Duration::from_millis(25);

/// Stack of a ticker thread: half of Rust's default 2 MiB, which `mlockall(MCL_FUTURE)`
/// would lock in memory. Opening an iceoryx2 node and notifier needs more than 128 KiB.
const TICKER_STACK: usize = 1024 * 1024;

/// Why a [`Ticker`] could not be started, other than by the error of its `open`; the
/// transport turns it into its own error (`TransportError::Thread`). The ticker's own
/// error type keeps it free of the transport, which depends on it.
#[derive(Debug, thiserror::Error)]
pub enum TickerError {
    /// The thread could not be spawned, or ended (panicked) while opening.
    #[error("cannot start a ticker thread")]
    Thread(#[source] std::io::Error),
}

/// A thread that calls a tick function every [`TICK`] until dropped.
pub struct Ticker {
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl Debug for Ticker {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Ticker").finish_non_exhaustive()
    }
}

impl Ticker {
    /// Starts a thread named `thread_name` that runs `open` once and then the tick function
    /// it returns every [`TICK`]. `open` runs in the new thread, so what the tick needs
    /// (an iceoryx2 port of the single-threaded policy, a mapping) is made and kept there.
    /// Returns once `open` has succeeded, or with its error (or with a [`TickerError`],
    /// converted to `E`, when the thread cannot start).
    pub fn start<F, T, E>(thread_name: String, open: F) -> Result<Ticker, E>
    where
        F: FnOnce() -> Result<T, E> + Send + 'static,
        T: FnMut() + 'static,
        E: From<TickerError> + Send + 'static,
    {
        let stop = Arc::new(AtomicBool::new(false));
        let (ready_tx, ready_rx) = std::sync::mpsc::channel::<Result<(), E>>();
        let flag = stop.clone();
        let thread = std::thread::Builder::new()
            .name(thread_name)
            .stack_size(TICKER_STACK)
            .spawn(move || {
                // A normal thread, whatever the spawning thread's policy: it must never
                // delay a real-time task (it runs when the core would idle).
                let param = libc::sched_param { sched_priority: 0 };
                // SAFETY: plain system call on the calling thread, valid parameter.
                unsafe { libc::sched_setscheduler(0, libc::SCHED_OTHER, &param) };
                let mut tick = match open() {
                    Ok(t) => {
                        let _ = ready_tx.send(Ok(()));
                        t
                    }
                    Err(e) => {
                        let _ = ready_tx.send(Err(e));
                        return;
                    }
                };
                loop {
                    std::thread::park_timeout(TICK);
                    if flag.load(Ordering::Acquire) {
                        break;
                    }
                    tick();
                }
            })
            .map_err(|e| E::from(TickerError::Thread(e)))?;
        let outcome = ready_rx.recv();
        let ticker = Ticker {
            stop,
            thread: Some(thread),
        };
        match outcome {
            Ok(Ok(())) => Ok(ticker),
            Ok(Err(e)) => Err(e),
            // The thread ended without a word: it panicked while opening.
            Err(_) => Err(E::from(TickerError::Thread(std::io::Error::other(
                "the ticker thread ended while opening what it ticks",
            )))),
        }
    }
}

impl Drop for Ticker {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Release);
        if let Some(t) = self.thread.take() {
            t.thread().unpark();
            let _ = t.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::AtomicU32;

    #[test]
    fn ticks_until_dropped_and_reports_open_errors() {
        let n = Arc::new(AtomicU32::new(0));
        let m = n.clone();
        let t = Ticker::start("tick test".into(), move || {
            Ok::<_, TickerError>(move || {
                m.fetch_add(1, Ordering::Relaxed);
            })
        })
        .unwrap();
        std::thread::sleep(TICK * 6);
        drop(t);
        let ticks = n.load(Ordering::Relaxed);
        assert!(ticks >= 1, "ticked {ticks} times in six ticks' time");
        std::thread::sleep(TICK * 3);
        assert_eq!(n.load(Ordering::Relaxed), ticks, "no tick after drop");

        let e = Ticker::start("tick fail".into(), || -> Result<fn(), TickerError> {
            Err(TickerError::Thread(std::io::Error::other("cannot open")))
        })
        .unwrap_err();
        assert!(e.to_string().contains("ticker"), "{e}");
    }
}
