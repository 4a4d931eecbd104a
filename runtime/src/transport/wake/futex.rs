//! The futex wake-up ([`Wake::Futex`](crate::transport::Wake::Futex)): a futex word in a
//! small shared-memory file of the run, `/dev/shm/<prefix>wake.<name>` ([`WakeWord`],
//! [`WakeShared`]), its notifier and its listener with the tick-bounded wait.

use core::cell::Cell;
use core::sync::atomic::{AtomicU32, Ordering};
use core::time::Duration;

use super::{Notify, Wait};
use crate::ticker::{Ticker, TICK};
use crate::transport::{Transport, TransportError};

/// The shared part of a wake-up word, at the start of its shared-memory file.
#[repr(C)]
struct WakeShared {
    /// Notification count (wrapping): the futex word.
    seq: AtomicU32,
    /// 1 when a listener may be inside a futex wait: a listener sets it before it sleeps,
    /// and the notify that finds it set clears it and calls `FUTEX_WAKE` (for all). So of
    /// several notifies while the woken listeners have not yet run (on one CPU, below the
    /// notifiers in priority) only the first makes a system call.
    sleepers: AtomicU32,
    /// Listeners that exist (what [`Notifier::notify`](crate::transport::Notifier::notify)
    /// reports).
    listeners: AtomicU32,
}

/// Size of a wake-up word's file and mapping: one page.
const WAKE_FILE_LEN: usize = 4096;

/// One mapping of a wake-up word's file `/dev/shm/<prefix>wake.<name>` ('/' in the name
/// as '+'). Every process opens it with `O_CREAT | O_NOFOLLOW` (a planted symlink is
/// refused), checks that it is a regular file of this user with mode 0600, and sizes it to
/// one page; the zeros of a new file are a valid initial state, so creation needs no
/// handshake. The names hold the run's prefix and its 64 random bits.
struct WakeWord {
    ptr: core::ptr::NonNull<WakeShared>,
}

impl WakeWord {
    fn path(prefix: &str, name: &str) -> std::path::PathBuf {
        std::path::Path::new(crate::run::SHM_DIR)
            .join(format!("{prefix}wake.{}", name.replace('/', "+")))
    }

    fn open(prefix: &str, name: &str) -> Result<WakeWord, TransportError> {
        use std::os::unix::fs::OpenOptionsExt;
        use std::os::unix::io::AsRawFd;
        if name.is_empty() || name.contains(['+', '\0']) || name.len() > 200 {
            return Err(TransportError::InvalidName {
                what: "wake-up word name",
                name: name.to_owned(),
            });
        }
        let path = Self::path(prefix, name);
        let err = |source| TransportError::Wake {
            service: name.to_owned(),
            path: path.clone(),
            source,
        };
        // Never through a symlink planted at the path (O_NOFOLLOW fails with ELOOP), and
        // only a regular file of this user that nobody else may open: a file that another
        // user created first is refused, not written into.
        let file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .mode(0o600)
            .custom_flags(libc::O_NOFOLLOW | libc::O_NONBLOCK)
            .open(&path)
            .map_err(|e| {
                if e.raw_os_error() == Some(libc::ELOOP) {
                    err(std::io::Error::other(
                        "is a symbolic link; refusing to follow it (a run's files are never opened through links)",
                    ))
                } else {
                    err(e)
                }
            })?;
        {
            use std::os::unix::fs::MetadataExt;
            let m = file.metadata().map_err(err)?;
            // SAFETY: geteuid has no preconditions and cannot fail.
            let uid = unsafe { libc::geteuid() };
            if !m.file_type().is_file() || m.uid() != uid || m.mode() & 0o077 != 0 {
                return Err(err(std::io::Error::other(format!(
                    "is not a private regular file of this user (uid {}, mode {:04o}); refusing to use it",
                    m.uid(),
                    m.mode() & 0o7777
                ))));
            }
        }
        // Growing to the same length from several processes is harmless; never shrink.
        if file.metadata().map_err(err)?.len() < WAKE_FILE_LEN as u64 {
            file.set_len(WAKE_FILE_LEN as u64).map_err(err)?;
        }
        // SAFETY: maps a file of at least WAKE_FILE_LEN bytes, shared, read-write.
        let p = unsafe {
            libc::mmap(
                core::ptr::null_mut(),
                WAKE_FILE_LEN,
                libc::PROT_READ | libc::PROT_WRITE,
                libc::MAP_SHARED,
                file.as_raw_fd(),
                0,
            )
        };
        if p == libc::MAP_FAILED {
            return Err(err(std::io::Error::last_os_error()));
        }
        // The mapping outlives the descriptor.
        Ok(WakeWord {
            ptr: core::ptr::NonNull::new(p.cast()).expect("mmap returned a mapping"),
        })
    }

    #[inline]
    fn shared(&self) -> &WakeShared {
        // SAFETY: the page stays mapped for the life of self; its fields are atomics, which
        // every process only accesses atomically.
        unsafe { self.ptr.as_ref() }
    }

    /// Wakes the listeners of this word that sleep with a bit of `bits` (a ticker's
    /// wake-up of its own listener), without counting a notification: the woken listener
    /// finds none, reads the clock and sleeps again or returns as timed out.
    fn wake_bits(&self, bits: u32) {
        // SAFETY: FUTEX_WAKE_BITSET on an aligned u32 of a shared mapping; the other
        // arguments are unused by this operation. Errors (none expected) change nothing:
        // the listener is woken by the next tick or notification.
        unsafe {
            libc::syscall(
                libc::SYS_futex,
                self.shared().seq.as_ptr(),
                libc::FUTEX_WAKE_BITSET,
                i32::MAX,
                core::ptr::null::<libc::timespec>(),
                core::ptr::null::<u32>(),
                bits,
            )
        };
    }
}

impl Drop for WakeWord {
    fn drop(&mut self) {
        // SAFETY: unmaps exactly the mapping made in `open`; nothing refers to it any more.
        unsafe { libc::munmap(self.ptr.as_ptr().cast(), WAKE_FILE_LEN) };
    }
}

/// The notifying side: a mapping of the word.
pub(super) struct FutexNotifier(WakeWord);

impl FutexNotifier {
    /// A notifier on the wake-up word `name` of `t`'s run.
    pub(super) fn open(t: &Transport, name: &str) -> Result<FutexNotifier, TransportError> {
        Ok(FutexNotifier(WakeWord::open(&t.prefix, name)?))
    }
}

impl Notify for FutexNotifier {
    #[inline]
    fn notify(&self) -> Result<usize, TransportError> {
        let w = self.0.shared();
        // SeqCst on both sides: either the listener sees this increment before it sleeps,
        // or this swap sees its flag (and FUTEX_WAIT rechecks the word in the kernel).
        w.seq.fetch_add(1, Ordering::SeqCst);
        if w.sleepers.swap(0, Ordering::SeqCst) != 0 {
            // SAFETY: FUTEX_WAKE on an aligned u32 of a shared mapping; no other pointer.
            let rc = unsafe {
                libc::syscall(
                    libc::SYS_futex,
                    w.seq.as_ptr(),
                    libc::FUTEX_WAKE,
                    i32::MAX,
                    core::ptr::null::<libc::timespec>(),
                    core::ptr::null::<u32>(),
                    0u32,
                )
            };
            if rc < 0 {
                return Err(TransportError::Futex {
                    op: "wake",
                    source: std::io::Error::last_os_error(),
                });
            }
        }
        Ok(w.listeners.load(Ordering::Relaxed) as usize)
    }
}

/// The sleeping side: a mapping of the word, the count seen so far, and the ticker that
/// bounds its waits.
pub(super) struct FutexListener {
    /// Bounds the wait (see [`Wake::Futex`](crate::transport::Wake::Futex)); stops when the
    /// listener drops.
    _ticker: Ticker,
    word: WakeWord,
    /// The notification count up to which this listener has been woken.
    seen: Cell<u32>,
    /// This listener's bit of the word's `FUTEX_WAIT_BITSET` waiters.
    bit: u32,
}

impl FutexListener {
    /// A listener on the wake-up word `name` of `t`'s run, with a ticker thread that wakes
    /// it (its bit) every [`TICK`].
    pub(super) fn open(t: &Transport, name: &str) -> Result<FutexListener, TransportError> {
        let word = WakeWord::open(&t.prefix, name)?;
        let w = word.shared();
        // This listener's bit: its ticker wakes it and no other listener of the
        // word (unless more than 32 share it; an extra wake-up is harmless).
        let bit = 1u32 << (w.listeners.fetch_add(1, Ordering::SeqCst) % 32);
        let seen = Cell::new(w.seq.load(Ordering::SeqCst));
        // The ticker maps the word again, in its own thread.
        let (prefix, word_name) = (t.prefix.clone(), name.to_owned());
        let ticker = Ticker::start::<_, _, TransportError>(format!("tick {name}"), move || {
            let own = WakeWord::open(&prefix, &word_name)?;
            Ok(move || own.wake_bits(bit))
        })?;
        Ok(FutexListener {
            _ticker: ticker,
            word,
            seen,
            bit,
        })
    }
}

impl Drop for FutexListener {
    fn drop(&mut self) {
        self.word.shared().listeners.fetch_sub(1, Ordering::SeqCst);
    }
}

impl Wait for FutexListener {
    fn wait(&self, timeout: Duration) -> Result<bool, TransportError> {
        let (word, seen, bit) = (&self.word, &self.seen, self.bit);
        let w = word.shared();
        if self.drain()? > 0 {
            return Ok(true);
        }
        let mut start = None;
        loop {
            w.sleepers.store(1, Ordering::SeqCst);
            let rc = if w.seq.load(Ordering::SeqCst) == seen.get() {
                // SAFETY: FUTEX_WAIT_BITSET on an aligned u32 of a shared mapping, no
                // timeout, a non-zero bit set.
                unsafe {
                    libc::syscall(
                        libc::SYS_futex,
                        w.seq.as_ptr(),
                        libc::FUTEX_WAIT_BITSET,
                        seen.get(),
                        core::ptr::null::<libc::timespec>(),
                        core::ptr::null::<u32>(),
                        bit,
                    )
                }
            } else {
                0
            };
            if rc < 0 {
                let e = std::io::Error::last_os_error();
                match e.raw_os_error() {
                    // The word changed before the kernel looked: see below.
                    Some(libc::EAGAIN) => {}
                    // A signal: let the caller look at its stop flag.
                    Some(libc::EINTR) => return Ok(self.drain()? > 0),
                    _ => {
                        return Err(TransportError::Futex {
                            op: "wait",
                            source: e,
                        })
                    }
                }
            }
            if self.drain()? > 0 {
                return Ok(true);
            }
            // A tick (or a spurious wake-up): only now is the clock read.
            let now = std::time::Instant::now();
            if now - *start.get_or_insert(now) + TICK >= timeout {
                return Ok(false);
            }
        }
    }

    fn wait_until(&self, deadline_ns: u64) -> Result<bool, TransportError> {
        let (seen, bit) = (&self.seen, self.bit);
        let w = self.word.shared();
        if self.drain()? > 0 {
            return Ok(true);
        }
        // FUTEX_WAIT_BITSET takes an absolute CLOCK_MONOTONIC timeout (without
        // FUTEX_CLOCK_REALTIME): the deadline itself, nothing to compute per wake-up.
        let ts = libc::timespec {
            tv_sec: (deadline_ns / 1_000_000_000) as libc::time_t,
            tv_nsec: (deadline_ns % 1_000_000_000) as libc::c_long,
        };
        loop {
            w.sleepers.store(1, Ordering::SeqCst);
            if w.seq.load(Ordering::SeqCst) != seen.get() {
                return Ok(self.drain()? > 0);
            }
            // SAFETY: FUTEX_WAIT_BITSET on an aligned u32 of a shared mapping, a valid
            // absolute timespec, a non-zero bit set.
            let rc = unsafe {
                libc::syscall(
                    libc::SYS_futex,
                    w.seq.as_ptr(),
                    libc::FUTEX_WAIT_BITSET,
                    seen.get(),
                    &ts as *const libc::timespec,
                    core::ptr::null::<u32>(),
                    bit,
                )
            };
            if rc < 0 {
                let e = std::io::Error::last_os_error();
                match e.raw_os_error() {
                    Some(libc::EAGAIN) => {}
                    Some(libc::ETIMEDOUT) | Some(libc::EINTR) => return Ok(self.drain()? > 0),
                    _ => {
                        return Err(TransportError::Futex {
                            op: "wait",
                            source: e,
                        })
                    }
                }
            }
            if self.drain()? > 0 {
                return Ok(true);
            }
            // A ticker's wake-up of this listener, or a spurious one: sleep again unless
            // the deadline has passed.
            if crate::clock::now_ns() >= deadline_ns {
                return Ok(false);
            }
        }
    }

    #[inline]
    fn drain(&self) -> Result<u64, TransportError> {
        let now = self.word.shared().seq.load(Ordering::SeqCst);
        let n = now.wrapping_sub(self.seen.get());
        self.seen.set(now);
        Ok(n as u64)
    }
}
