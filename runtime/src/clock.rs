//! CLOCK_MONOTONIC time in nanoseconds and absolute sleeps on it.
//!
//! Everything in the runtime speaks `u64` nanoseconds of `CLOCK_MONOTONIC`: the epoch handed
//! to every process, release times, publish and sample stamps. Neither function allocates,
//! locks or does I/O beyond the system call itself.

/// Nanoseconds in one second.
pub const NS_PER_SEC: u64 = 1_000_000_000;

/// Current `CLOCK_MONOTONIC` time in nanoseconds.
#[inline]
pub fn now_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; CLOCK_MONOTONIC always exists on Linux.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    debug_assert_eq!(rc, 0, "clock_gettime(CLOCK_MONOTONIC) failed");
    (ts.tv_sec as u64) * NS_PER_SEC + ts.tv_nsec as u64
}

/// Sleeps until `CLOCK_MONOTONIC` reaches `t` (absolute, `TIMER_ABSTIME`).
///
/// Returns at once when `t` has already passed. An interrupted sleep (`EINTR`, e.g. a signal
/// handled by the stop handler) is resumed against the same absolute target, so the call
/// never returns early and never drifts.
#[inline]
pub fn sleep_until_ns(t: u64) {
    let ts = libc::timespec {
        tv_sec: (t / NS_PER_SEC) as libc::time_t,
        tv_nsec: (t % NS_PER_SEC) as libc::c_long,
    };
    loop {
        // SAFETY: `ts` is a valid timespec; the remaining-time pointer may be null with
        // TIMER_ABSTIME.
        let rc = unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &ts,
                core::ptr::null_mut(),
            )
        };
        // clock_nanosleep returns the error number instead of setting errno.
        if rc != libc::EINTR {
            debug_assert_eq!(rc, 0, "clock_nanosleep failed with {rc}");
            return;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn now_is_monotone() {
        let mut last = now_ns();
        for _ in 0..10_000 {
            let t = now_ns();
            assert!(t >= last);
            last = t;
        }
    }

    #[test]
    fn sleep_until_never_returns_early() {
        for i in 0..20u64 {
            let target = now_ns() + 50_000 + i * 10_000;
            sleep_until_ns(target);
            assert!(now_ns() >= target);
        }
    }

    #[test]
    fn sleep_until_past_returns() {
        let before = now_ns();
        sleep_until_ns(before.saturating_sub(NS_PER_SEC));
        sleep_until_ns(0);
        assert!(now_ns() >= before);
    }
}
