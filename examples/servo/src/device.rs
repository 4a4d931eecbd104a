//! Where device I/O goes: a thread of the application, not the task.
//!
//! A task's `step` must not block, so it cannot read a serial port or a fieldbus itself.
//! A driver thread (not real-time) does the I/O and hands the newest sample to the task
//! through a [`Mailbox`]: a single-writer seqlock over atomics. The writer never waits; the
//! reader never waits for the writer to finish anything but the few stores of one sample,
//! and retries only if it raced with one. No mutex, no allocation, no system call.
//! (ros2_control separates `read()`/`write()` from `update()` the same way.)
//!
//! The simulated servo does not use it (its plant is a task); a rig's encoder task would
//! hold an `Arc<Mailbox<2>>` and read it in `step`, see the README.

use std::sync::atomic::{fence, AtomicU64, Ordering};

/// The newest `N`-value sample (f64), written by one thread and read by others.
pub struct Mailbox<const N: usize> {
    seq: AtomicU64,
    values: [AtomicU64; N],
}

impl<const N: usize> Default for Mailbox<N> {
    fn default() -> Self {
        Mailbox {
            seq: AtomicU64::new(0),
            values: std::array::from_fn(|_| AtomicU64::new(0)),
        }
    }
}

impl<const N: usize> Mailbox<N> {
    /// Publishes a sample (one writer only).
    pub fn write(&self, v: [f64; N]) {
        let s = self.seq.load(Ordering::Relaxed);
        self.seq.store(s + 1, Ordering::Relaxed); // odd: a write is under way
        fence(Ordering::Release);
        for (a, x) in self.values.iter().zip(v) {
            a.store(x.to_bits(), Ordering::Relaxed);
        }
        self.seq.store(s + 2, Ordering::Release); // even: done
    }

    /// The newest sample and its number (0: nothing written yet).
    pub fn read(&self) -> (u64, [f64; N]) {
        loop {
            let s1 = self.seq.load(Ordering::Acquire);
            if s1 & 1 == 1 {
                std::hint::spin_loop();
                continue;
            }
            let v: [f64; N] =
                std::array::from_fn(|i| f64::from_bits(self.values[i].load(Ordering::Relaxed)));
            fence(Ordering::Acquire);
            if self.seq.load(Ordering::Relaxed) == s1 {
                return (s1 / 2, v);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Arc;

    #[test]
    fn a_reader_never_sees_a_torn_sample() {
        let m = Arc::new(Mailbox::<3>::default());
        assert_eq!(m.read(), (0, [0.0; 3]));
        let w = {
            let m = m.clone();
            std::thread::spawn(move || {
                for i in 1..=200_000u64 {
                    let x = i as f64;
                    m.write([x, 2.0 * x, 3.0 * x]);
                }
            })
        };
        let mut last = 0;
        while last < 200_000 {
            let (n, v) = m.read();
            assert!(n >= last, "samples go forward");
            assert_eq!(v[0], n as f64);
            assert_eq!([v[1], v[2]], [2.0 * v[0], 3.0 * v[0]], "torn sample {v:?}");
            last = n;
        }
        w.join().unwrap();
    }
}
