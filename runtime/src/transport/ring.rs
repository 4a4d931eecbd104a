//! [`RingWriter`] / [`RingReader`]: a drain task's input ring, `depth` slots of one block
//! type in a private shared-memory file of the run, `/dev/shm/<prefix>ring.<name>`
//! ([`ShmMap`]), with one writer (the producer) and one reader (the drain task).
//!
//! A publication is a copy of the block's used bytes into slot `head % depth` and one
//! release store of `head`: no iceoryx2 loan, send or completion queue, no system call.
//! This replaced an iceoryx2 service with safe overflow per ring, whose loan and send were
//! a second publication of every block on the real-time (and lockstep) path.
//!
//! The writer never waits: when the ring is full it overwrites the oldest slot. The reader
//! copies a slot into its own memory and then checks that the writer has not begun to
//! overwrite it meanwhile (a sequence lock with the head as the sequence); a slot that was
//! overwritten is skipped, and the drain task counts what it lost from the blocks'
//! sequence numbers, as before. Samples written before the reader opened the ring are
//! still there (up to `depth`), so a reader that opens late loses nothing. The file has one
//! slot more than `depth`: the one the writer may be filling.
//!
//! A restarted writer continues at the ring's head; a writer that died between its copy
//! and its store left the head where it was, so its partial slot is never read.

use core::marker::PhantomData;
use core::mem::{align_of, size_of, MaybeUninit};
use core::sync::atomic::{fence, AtomicU64, Ordering};

use super::shm_file::ShmMap;
use super::{Block, Transport, TransportError};

/// The ring's shared header, at the start of its file (the slots follow at
/// [`SLOTS_AT`]; one more than the samples the ring keeps).
#[repr(C)]
struct RingShared {
    /// Samples written so far: the next one goes into slot `head % depth`.
    head: AtomicU64,
    _own_line: [u64; 7],
    /// Geometry, set by whichever end opens the ring first and checked by the other:
    /// slots, and bytes per slot.
    depth: AtomicU64,
    stride: AtomicU64,
}

/// Where the slots begin: the header's two cache lines.
const SLOTS_AT: usize = 128;

/// Each slot starts with the length of the bytes its block uses, on a line of its own.
const SLOT_HEAD: usize = 64;

/// Bytes of each slot's block that [`RingWriter::prefault`] maps in before the loop: the
/// used prefix of the paper's fleet block up to about 30 vessels. A longer used prefix
/// faults its further pages in during the ring's first lap.
const PREFAULT_BYTES: usize = 4096 - SLOT_HEAD;

fn stride_of<T>() -> usize {
    (SLOT_HEAD + size_of::<T>()).next_multiple_of(64)
}

/// The mapping of ring `name` of `depth` slots of `T`, its geometry checked.
fn open_ring<T: Block>(
    t: &Transport,
    name: &str,
    depth: usize,
) -> Result<(ShmMap, u64, usize), TransportError> {
    assert!(align_of::<T>() <= 64, "a ring slot is 64-byte aligned");
    // One slot more than the samples it keeps: the slot the writer may be filling, so
    // that the `depth` newest samples can always be read.
    let depth = depth.max(1) + 1;
    let stride = stride_of::<T>();
    let err = |path, source| TransportError::Ring {
        service: name.to_owned(),
        path,
        source,
    };
    let map = ShmMap::open(
        &t.prefix,
        "ring",
        name,
        SLOTS_AT + depth * stride,
        "ring name",
        err,
    )?;
    // SAFETY: the mapping holds at least the header; its fields are atomics.
    let shared = unsafe { map.ptr().cast::<RingShared>().as_ref() };
    for (field, want) in [
        (&shared.depth, depth as u64),
        (&shared.stride, stride as u64),
    ] {
        if let Err(had) = field.compare_exchange(0, want, Ordering::AcqRel, Ordering::Acquire) {
            if had != want {
                return Err(err(
                    ShmMap::path(&t.prefix, "ring", name),
                    std::io::Error::other(format!(
                        "opened with {depth} slots of {stride} bytes, but it has {} slots of {} bytes",
                        shared.depth.load(Ordering::Acquire),
                        shared.stride.load(Ordering::Acquire)
                    )),
                ));
            }
        }
    }
    Ok((map, depth as u64, stride))
}

impl Transport {
    /// The writing end of drain ring `name` of `depth` samples of `T` (opened or
    /// created; both ends must give the same `depth`).
    pub fn drain_ring_writer<T: Block>(
        &self,
        name: &str,
        depth: usize,
    ) -> Result<RingWriter<T>, TransportError> {
        let (map, depth, stride) = open_ring::<T>(self, name, depth)?;
        let mut w = RingWriter {
            map,
            depth,
            stride,
            head: 0,
            prefix_high: 0,
            _t: PhantomData,
        };
        // A restarted writer continues where its predecessor stopped.
        w.head = w.shared().head.load(Ordering::Acquire);
        w.prefault();
        Ok(w)
    }

    /// The reading end of drain ring `name` of `depth` samples of `T` (opened or
    /// created): it starts at the oldest sample the ring still holds.
    pub fn drain_ring_reader<T: Block>(
        &self,
        name: &str,
        depth: usize,
    ) -> Result<RingReader<T>, TransportError> {
        let (map, depth, stride) = open_ring::<T>(self, name, depth)?;
        let mut r = RingReader {
            map,
            depth,
            stride,
            next: 0,
            scratch: Box::new_uninit(),
            _t: PhantomData,
        };
        r.next = r
            .shared()
            .head
            .load(Ordering::Acquire)
            .saturating_sub(depth - 1);
        Ok(r)
    }
}

/// The one writer of a drain ring (see the module doc).
pub struct RingWriter<T: Block> {
    map: ShmMap,
    /// Slots (the samples kept, plus one).
    depth: u64,
    stride: usize,
    /// The ring's head as this writer last stored it.
    head: u64,
    /// The longest prefix [`RingWriter::publish_prefix`] copied so far.
    prefix_high: usize,
    _t: PhantomData<fn(T)>,
}

impl<T: Block> core::fmt::Debug for RingWriter<T> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("RingWriter")
            .field("depth", &self.depth)
            .field("head", &self.head)
            .finish_non_exhaustive()
    }
}

impl<T: Block> RingWriter<T> {
    #[inline]
    fn shared(&self) -> &RingShared {
        // SAFETY: the header stays mapped for the life of self; its fields are atomics.
        unsafe { self.map.ptr().cast::<RingShared>().as_ref() }
    }

    /// Maps in, before the first release, the pages that each slot's length word and the
    /// first [`PREFAULT_BYTES`] of its block lie on, without changing what they hold
    /// (`MADV_POPULATE_WRITE`). Under `mlockall(MCL_ONFAULT)` the ring's pages are
    /// otherwise faulted in by the publications of its first lap, in the real-time loop
    /// (a 2000-slot fleet ring: about 2500 page faults in the first 2 s). The rest of a
    /// slot (the unused vessels of a fleet block) stays unmapped, so the ring costs no more
    /// memory than its publications would touch. Best effort: an older kernel without
    /// the advice leaves the faults to the loop.
    fn prefault(&self) {
        const PAGE: usize = 4096;
        let base = self.map.ptr().as_ptr() as usize;
        for i in 0..self.depth as usize {
            let at = base + SLOTS_AT + i * self.stride;
            let start = at & !(PAGE - 1);
            let end = (at + self.stride.min(SLOT_HEAD + PREFAULT_BYTES)).next_multiple_of(PAGE);
            // SAFETY: [start, end) lies within the mapping's pages (the slot is inside
            // the mapping, which starts on a page boundary and spans whole pages); the
            // advice maps pages in and changes no byte of them.
            unsafe {
                libc::madvise(
                    start as *mut libc::c_void,
                    end - start,
                    libc::MADV_POPULATE_WRITE,
                )
            };
        }
    }

    /// Samples written into the ring so far (by this writer and its predecessors).
    pub fn published(&self) -> u64 {
        self.head
    }

    /// Copies `value` into the next slot and makes it visible to the reader.
    #[inline]
    pub fn publish(&mut self, value: &T) {
        self.put(value, size_of::<T>());
    }

    /// Like [`RingWriter::publish`], copying only the first `used` bytes of `value`, and
    /// at least as many as any earlier publication of this writer copied (so that a slot
    /// never keeps bytes of a longer earlier value past the new one's end). Readers must
    /// not read past `used`.
    #[inline]
    pub fn publish_prefix(&mut self, value: &T, used: crate::block::UsedPrefix<T>) {
        let n = used.len().max(self.prefix_high);
        self.prefix_high = n;
        self.put(value, n);
    }

    #[inline]
    fn put(&mut self, value: &T, n: usize) {
        let n = n.min(size_of::<T>());
        let at = SLOTS_AT + (self.head % self.depth) as usize * self.stride;
        // The writes into the slot below must not become visible before the head stored
        // by the previous publication: a reader that sees any of them then sees that head
        // too (this fence pairs with the reader's acquire fence after its copy), so it
        // knows its copy may be torn. A compiler barrier on x86; the memory model needs it.
        fence(Ordering::Release);
        // SAFETY: the slot lies within the mapping (SLOTS_AT + depth * stride bytes), its
        // length word is 64-byte aligned, and `n` bytes fit behind it. A reader may be
        // copying this slot meanwhile; it finds out from the head afterwards and drops
        // its copy.
        unsafe {
            let slot = self.map.ptr().as_ptr().add(at);
            (*slot.cast::<AtomicU64>()).store(n as u64, Ordering::Relaxed);
            core::ptr::copy_nonoverlapping(value as *const T as *const u8, slot.add(SLOT_HEAD), n);
        }
        self.head += 1;
        self.shared().head.store(self.head, Ordering::Release);
    }
}

/// The one reader of a drain ring (see the module doc).
pub struct RingReader<T: Block> {
    map: ShmMap,
    /// Slots (the samples kept, plus one).
    depth: u64,
    stride: usize,
    /// The next sample to take.
    next: u64,
    /// Where a slot is copied before it is known not to have been overwritten.
    scratch: Box<MaybeUninit<T>>,
    _t: PhantomData<fn() -> T>,
}

impl<T: Block> core::fmt::Debug for RingReader<T> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("RingReader")
            .field("depth", &self.depth)
            .field("next", &self.next)
            .finish_non_exhaustive()
    }
}

impl<T: Block> RingReader<T> {
    #[inline]
    fn shared(&self) -> &RingShared {
        // SAFETY: the header stays mapped for the life of self; its fields are atomics.
        unsafe { self.map.ptr().cast::<RingShared>().as_ref() }
    }

    /// Samples written and not yet taken (some may be overwritten before they are).
    pub fn pending(&self) -> u64 {
        self.shared()
            .head
            .load(Ordering::Acquire)
            .saturating_sub(self.next)
    }

    /// Takes the oldest sample not yet taken into `dst`: the bytes its writer copied (its
    /// used prefix), the rest of `dst` as it was. `false` when the ring holds nothing new.
    /// Samples the writer overwrote before they were taken are skipped.
    pub fn take_into(&mut self, dst: &mut T) -> bool {
        loop {
            let head = self.shared().head.load(Ordering::Acquire);
            if self.next >= head {
                return false;
            }
            // The slot of `head - depth` may be being overwritten with sample `head`.
            self.next = self.next.max(head - head.min(self.depth - 1));
            let i = self.next;
            let at = SLOTS_AT + (i % self.depth) as usize * self.stride;
            // SAFETY: the slot lies within the mapping; its length is clamped to the
            // block's size; the copy goes into private scratch memory, read as a `T` only
            // once the head shows that the writer did not touch the slot meanwhile.
            let n = unsafe {
                let slot = self.map.ptr().as_ptr().add(at);
                let n = ((*slot.cast::<AtomicU64>()).load(Ordering::Relaxed) as usize)
                    .min(size_of::<T>());
                core::ptr::copy_nonoverlapping(
                    slot.add(SLOT_HEAD),
                    self.scratch.as_mut_ptr() as *mut u8,
                    n,
                );
                n
            };
            fence(Ordering::Acquire);
            let now = self.shared().head.load(Ordering::Relaxed);
            self.next = i + 1;
            // Sample i + depth overwrites slot i; it is begun only once head = i + depth.
            if now < i + self.depth {
                // SAFETY: the `n` bytes are those the writer copied from a valid `T` (all
                // of it, or a used prefix, which exists only for plain-data types whose
                // any mix of two values is a value), and they were not overwritten.
                unsafe {
                    core::ptr::copy_nonoverlapping(
                        self.scratch.as_ptr() as *const u8,
                        dst as *mut T as *mut u8,
                        n,
                    );
                }
                return true;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::block::ZeroCopySend;
    use crate::run::RunId;

    #[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
    #[repr(C)]
    struct B {
        seq: u64,
        v: [u64; 3],
    }

    fn b(seq: u64) -> B {
        B {
            seq,
            v: [seq, 2 * seq, 3 * seq],
        }
    }

    fn take_all(r: &mut RingReader<B>) -> Vec<u64> {
        let mut out = Vec::new();
        let mut x = B::default();
        while r.take_into(&mut x) {
            assert_eq!(x, b(x.seq), "a taken sample is whole");
            out.push(x.seq);
        }
        out
    }

    #[test]
    fn ring_keeps_order_overwrites_the_oldest_and_survives_a_restarted_writer() {
        /// Removes the run's files also when an assertion below fails.
        struct Clean(RunId);
        impl Drop for Clean {
            fn drop(&mut self) {
                self.0.cleanup();
            }
        }
        let clean = Clean(RunId::new_unique("unitring"));
        let run = &clean.0;
        {
            let t = Transport::open(run, "ring-test").unwrap();
            let mut w = t.drain_ring_writer::<B>("ring/rec/0", 4).unwrap();
            // Written before the reader opens: still there.
            w.publish(&b(0));
            w.publish(&b(1));
            let mut r = t.drain_ring_reader::<B>("ring/rec/0", 4).unwrap();
            assert_eq!(take_all(&mut r), vec![0, 1]);
            assert_eq!(take_all(&mut r), Vec::<u64>::new());
            // Six more into four slots: the two oldest are overwritten and skipped.
            for s in 2..8 {
                w.publish(&b(s));
            }
            assert_eq!(r.pending(), 6);
            assert_eq!(take_all(&mut r), vec![4, 5, 6, 7]);
            // A restarted writer continues at the ring's head.
            drop(w);
            let mut w2 = t.drain_ring_writer::<B>("ring/rec/0", 4).unwrap();
            assert_eq!(w2.published(), 8);
            w2.publish(&b(8));
            assert_eq!(take_all(&mut r), vec![8]);
            // Another geometry is refused.
            let e = t.drain_ring_reader::<B>("ring/rec/0", 5).unwrap_err();
            assert!(matches!(e, TransportError::Ring { .. }), "{e}");
            let f = ShmMap::path(&t.prefix, "ring", "ring/rec/0");
            assert!(f.exists(), "{f:?}");
        }
        run.cleanup();
        assert!(run.leftovers().is_empty(), "{:?}", run.leftovers());
    }
}
