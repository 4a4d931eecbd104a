//! The blocks tasks exchange: the common [`Header`], the [`Message`] trait every block
//! implements, the runtime's own blocks ([`StatusBlock`], [`Tick`], [`StateBlob`]) and the
//! [`Digest`] that fingerprints what a run published.
//!
//! A block is `#[repr(C)]`, fixed-size plain data with an iceoryx2 type name that carries
//! a layout version, so processes of different builds refuse to connect instead of
//! misreading memory. Its first field is a [`Header`].

use core::any::TypeId;

pub use iceoryx2::prelude::ZeroCopySend;

pub use crate::transport::Block;

/// Header flag: the block holds valid data.
pub const FLAG_VALID: u32 = 1;
/// Header flag: the producer's state became NaN or infinite; it holds its safe output.
pub const FLAG_NUMERIC_ERROR: u32 = 1 << 1;
/// Header flag: the producer stepped on an input older than expected.
pub const FLAG_STALE_INPUT: u32 = 1 << 2;
/// Header flag: the block is the task's safe output (published when it stops).
pub const FLAG_SAFE_OUTPUT: u32 = 1 << 4;

/// Common header of every block.
///
/// The executor stamps `seq`, `step`, `source`, `publish_ns` and `sample_ns`; the task
/// fills `t` (its own notion of the block's time) and `flags`.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("flotilla::Header::v1")]
pub struct Header {
    /// Sequence number of this publication, counting from 0 per publisher.
    pub seq: u64,
    /// The base tick the producing release belongs to (its logical time is
    /// `step * tick`).
    pub step: u64,
    /// Time of the block in seconds, as the task defines it (logical time in-process and
    /// in lockstep).
    pub t: f64,
    /// CLOCK_MONOTONIC time at which the block was published, in ns (0 in-process).
    pub publish_ns: u64,
    /// CLOCK_MONOTONIC time of the sample this block derives from (the first input's, or
    /// the release of a task without inputs), in ns; 0 in-process.
    pub sample_ns: u64,
    /// Index of the publishing task in the graph.
    pub source: u32,
    /// Status flags, see the `FLAG_*` constants.
    pub flags: u32,
}

/// A block a task publishes or reads: plain data that starts with a [`Header`].
///
/// [`Message::digest`] feeds the block into a run's [`Digest`]; the default hashes every
/// byte except the two clock stamps of the header. A block with large unused arrays may
/// hash only what it uses.
pub trait Message: Block + Default + Send + Sync {
    /// The block's header.
    fn header(&self) -> &Header;
    /// The block's header, to stamp.
    fn header_mut(&mut self) -> &mut Header;
    /// Feeds the block's payload (not its clock stamps) into `d`.
    fn digest(&self, d: &mut Digest) {
        d.block_without_stamps(self);
    }
    /// The leading bytes that hold this block's value, when its tail is unused and zero
    /// (a fleet block's slots beyond the vessel count): the process executors then copy
    /// only those into shared memory (issue 17: a 12-KB fleet block of 5 vessels holds
    /// 1 KB). `None`, the default: the whole block. Readers must not read the tail.
    fn used_prefix(&self) -> Option<UsedPrefix<Self>> {
        None
    }
}

/// How many leading bytes of a [`PlainData`] block hold its value
/// ([`Message::used_prefix`]). It exists only for plain-data types, so that any bytes the
/// unused tail of a shared-memory sample holds are a valid value.
pub struct UsedPrefix<T> {
    len: usize,
    _t: core::marker::PhantomData<fn() -> T>,
}

impl<T: PlainData> UsedPrefix<T> {
    /// The first `len` bytes of a `T` (at most its size).
    pub fn of(len: usize) -> Self {
        Self {
            len: len.min(core::mem::size_of::<T>()),
            _t: core::marker::PhantomData,
        }
    }
}

impl<T> UsedPrefix<T> {
    /// The length in bytes.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether no byte is used.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
}

/// Copies `src` into `dst`: only [`Message::used_prefix`] when the block has one (the
/// rest of `dst` keeps its bytes, which readers do not read), else the whole block.
#[inline]
pub fn copy_used<T: Message>(src: &T, dst: &mut T) {
    match src.used_prefix() {
        // SAFETY: the prefix lies within both blocks, and `UsedPrefix<T>` exists only for
        // plain-data `T`, so any mix of two values' bytes is a value.
        Some(u) => unsafe {
            core::ptr::copy_nonoverlapping(
                src as *const T as *const u8,
                dst as *mut T as *mut u8,
                u.len(),
            )
        },
        None => *dst = *src,
    }
}

impl<T> Clone for UsedPrefix<T> {
    fn clone(&self) -> Self {
        *self
    }
}
impl<T> Copy for UsedPrefix<T> {}
impl<T> core::fmt::Debug for UsedPrefix<T> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "UsedPrefix({})", self.len)
    }
}

/// Implements [`Message`] for blocks whose header field is named `header`.
#[macro_export]
macro_rules! message {
    ($($t:ty),* $(,)?) => {$(
        impl $crate::block::Message for $t {
            #[inline]
            fn header(&self) -> &$crate::block::Header {
                &self.header
            }
            #[inline]
            fn header_mut(&mut self) -> &mut $crate::block::Header {
                &mut self.header
            }
        }
    )*};
}

/// The output of a task that publishes nothing but its progress (a sink such as a
/// recorder): a bare header.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("flotilla::Tick::v1")]
pub struct Tick {
    /// Common header.
    pub header: Header,
}

/// A task's heartbeat and running counters, published every few cycles on
/// `status/<task>` for the launcher's progress line and watchdog.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("flotilla::StatusBlock::v1")]
pub struct StatusBlock {
    /// Common header (`step` is the task's last completed tick).
    pub header: Header,
    /// Completed cycles.
    pub cycles: u64,
    /// Deadline misses so far.
    pub deadline_misses: u64,
    /// Skipped releases so far.
    pub skipped: u64,
    /// Stale inputs so far.
    pub stale_inputs: u64,
    /// A figure of the task's own choosing ([`crate::task::Task::gauge`]), the worst so
    /// far; 0 for most tasks.
    pub gauge: f64,
}

/// Bytes a [`StateBlob`] holds.
pub const STATE_BYTES: usize = 16 * 1024;

/// A task's saved state ([`crate::task::Task::save`]): a typed plain-data value written
/// into fixed-size bytes, tagged with its type name so that a state of another type or
/// layout is refused on restore. Published on `state/<task>` after every real-time step
/// of a task that has state, and kept by the launcher for a restart.
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("flotilla::StateBlob::v2")]
pub struct StateBlob {
    /// Common header.
    pub header: Header,
    /// FNV-1a hash of the stored value's type name (0: empty).
    pub type_hash: u64,
    /// Valid bytes in `bytes`.
    pub len: u32,
    /// Keeps `bytes` 8-byte aligned, so that [`StateBlob::put_with`] writes a value in
    /// place (v2; v1 had `bytes` at offset 60).
    pub _pad: u32,
    /// The value's bytes.
    pub bytes: [u8; STATE_BYTES],
}

// SAFETY: `#[repr(C)]`, made of integers and a byte array (the header's too), without
// padding: every bit pattern is a valid blob. The real-time loop writes a task's state
// straight into a loaned sample ([`crate::transport::Publisher::publish_in_place`]).
unsafe impl PlainData for StateBlob {}
const _: () =
    assert!(core::mem::size_of::<StateBlob>() == core::mem::size_of::<Header>() + 16 + STATE_BYTES);

// `put_with` views `bytes` as a plain-data value of alignment up to 8.
const _: () = assert!(core::mem::offset_of!(StateBlob, bytes) % 8 == 0);
const _: () = assert!(core::mem::align_of::<StateBlob>() >= 8);

/// The tag that starts a state file ([`StateBlob::to_file_bytes`]): the file format is
/// that of the first layout and did not change with the block's (v2 only moved `bytes`
/// in memory), so files written before still load.
const STATE_FILE_TAG: &str = "flotilla::StateBlob::v1";

impl Default for StateBlob {
    fn default() -> Self {
        Self {
            header: Header::default(),
            type_hash: 0,
            len: 0,
            _pad: 0,
            bytes: [0; STATE_BYTES],
        }
    }
}

/// Plain data that may be stored as bytes and read back (every bit pattern of its fields
/// is a valid value).
///
/// # Safety
///
/// Implement only for `#[repr(C)]` types made of integers, floats and arrays of them.
pub unsafe trait PlainData: Copy + ZeroCopySend {}

fn fnv1a(s: &str) -> u64 {
    s.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
        (h ^ b as u64).wrapping_mul(0x0100_0000_01b3)
    })
}

fn type_name_of<T: ZeroCopySend>() -> &'static str {
    // SAFETY: type_name only returns a static string.
    unsafe { <T as ZeroCopySend>::type_name() }
}

impl StateBlob {
    /// Stores `v`; false when it does not fit (the blob is left empty).
    pub fn put<T: PlainData>(&mut self, v: &T) -> bool {
        let n = core::mem::size_of::<T>();
        if n > STATE_BYTES {
            self.len = 0;
            self.type_hash = 0;
            return false;
        }
        // SAFETY: T is plain data, so all of its bytes are initialised values.
        let src = unsafe { core::slice::from_raw_parts(v as *const T as *const u8, n) };
        self.bytes[..n].copy_from_slice(src);
        self.len = n as u32;
        self.type_hash = fnv1a(type_name_of::<T>());
        true
    }

    /// Writes a `T` in place: `fill` gets the stored value's bytes as a `&mut T`, with no
    /// copy and no allocation (a 12-KB controller state was built in a heap box, copied
    /// in, and copied out again every cycle before). Fields `fill` leaves alone keep the
    /// value of the previous `put_with` of the same type, or zero the first time (and
    /// after a value of another type). `false`, and the blob empty, if a `T` does not fit
    /// or needs an alignment above 8.
    pub fn put_with<T: PlainData>(&mut self, fill: impl FnOnce(&mut T)) -> bool {
        let n = core::mem::size_of::<T>();
        if n > STATE_BYTES || core::mem::align_of::<T>() > 8 {
            self.len = 0;
            self.type_hash = 0;
            return false;
        }
        let hash = fnv1a(type_name_of::<T>());
        if self.type_hash != hash || self.len as usize != n {
            self.bytes[..n].fill(0);
        }
        // SAFETY: `bytes` is 8-byte aligned (asserted above) and holds n bytes, T needs
        // at most 8, and every bit pattern (zero included) is a valid T (PlainData).
        let v = unsafe { &mut *(self.bytes.as_mut_ptr() as *mut T) };
        fill(v);
        self.len = n as u32;
        self.type_hash = hash;
        true
    }

    /// The stored value, if it is a `T` of this layout.
    pub fn get<T: PlainData>(&self) -> Option<T> {
        let n = core::mem::size_of::<T>();
        if self.type_hash != fnv1a(type_name_of::<T>()) || self.len as usize != n {
            return None;
        }
        // SAFETY: the length matches and every bit pattern is a valid T (PlainData).
        Some(unsafe { core::ptr::read_unaligned(self.bytes.as_ptr() as *const T) })
    }

    /// Whether the blob holds a value.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The blob as file bytes: its type name, a NUL, then the used part.
    pub fn to_file_bytes(&self) -> Vec<u8> {
        let name = STATE_FILE_TAG;
        let mut out = Vec::with_capacity(name.len() + 13 + self.len as usize);
        out.extend_from_slice(name.as_bytes());
        out.push(0);
        out.extend_from_slice(&self.type_hash.to_le_bytes());
        out.extend_from_slice(&self.len.to_le_bytes());
        out.extend_from_slice(&self.bytes[..self.len as usize]);
        out
    }

    /// Reads what [`StateBlob::to_file_bytes`] wrote; `None` for anything else.
    pub fn from_file_bytes(bytes: &[u8]) -> Option<StateBlob> {
        let name = STATE_FILE_TAG;
        let rest = bytes.strip_prefix(name.as_bytes())?.strip_prefix(&[0u8])?;
        if rest.len() < 12 {
            return None;
        }
        let type_hash = u64::from_le_bytes(rest[..8].try_into().ok()?);
        let len = u32::from_le_bytes(rest[8..12].try_into().ok()?);
        let body = &rest[12..];
        if body.len() != len as usize || body.len() > STATE_BYTES {
            return None;
        }
        let mut b = StateBlob {
            type_hash,
            len,
            ..StateBlob::default()
        };
        b.bytes[..body.len()].copy_from_slice(body);
        Some(b)
    }
}

crate::message!(Tick, StatusBlock, StateBlob);

/// The type of a port: a block type's name, size and identity, and how to open a
/// subscriber for it. Made with [`PortType::of`]; edges are type-checked by it.
#[derive(Clone, Copy)]
pub struct PortType {
    /// The block's iceoryx2 type name (with its layout version).
    pub name: &'static str,
    /// Size of the block in bytes.
    pub size: usize,
    pub(crate) id: TypeId,
    pub(crate) open: crate::exec::ports::OpenSubscriber,
    pub(crate) open_stage: crate::exec::ports::OpenStage,
    pub(crate) open_bytes: crate::exec::ports::OpenBytesPublisher,
    pub(crate) open_ring: crate::exec::ports::OpenRingBytes,
    /// Where the block's [`Header`] starts within its bytes.
    pub(crate) header_offset: usize,
}

impl core::fmt::Debug for PortType {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "{} ({} bytes)", self.name, self.size)
    }
}

impl PartialEq for PortType {
    fn eq(&self, o: &Self) -> bool {
        self.id == o.id
    }
}

impl PortType {
    /// The port type of block `T`.
    pub fn of<T: Message>() -> PortType {
        PortType {
            name: type_name_of::<T>(),
            size: core::mem::size_of::<T>(),
            id: TypeId::of::<T>(),
            open: crate::exec::ports::open_subscriber::<T>,
            open_stage: crate::exec::ports::open_stage::<T>,
            open_bytes: crate::exec::ports::open_bytes_publisher::<T>,
            open_ring: crate::exec::ports::open_ring_bytes::<T>,
            header_offset: {
                let b = T::default();
                (b.header() as *const Header as usize) - (&b as *const T as usize)
            },
        }
    }

    /// The block's header, read from its bytes (`None` when `bytes` is not one block of
    /// this type): what a bridge needs of a block it forwards as bytes.
    pub fn header_in(&self, bytes: &[u8]) -> Option<Header> {
        if bytes.len() != self.size {
            return None;
        }
        let h =
            bytes.get(self.header_offset..self.header_offset + core::mem::size_of::<Header>())?;
        // SAFETY: `h` holds `size_of::<Header>()` bytes of a block of this type, at its
        // header's offset; `Header` is plain data, and the read is unaligned.
        Some(unsafe { core::ptr::read_unaligned(h.as_ptr() as *const Header) })
    }

    /// The block's type name with its layout version, as a Zenoh key-expression chunk
    /// (`::` becomes `.`, e.g. `flotilla.PlantBlock.v1`): an edge's key carries it, so
    /// that two builds of other layouts never match.
    pub fn key_chunk(&self) -> String {
        self.name.replace("::", ".")
    }
}

/// A run's determinism fingerprint: an xxh3 hash (the `twox-hash` crate, which picks its
/// AVX2 code at run time where the CPU has it; the value is the same either way) over
/// published blocks, their payload only (clock stamps left out). One per task, combined in graph order
/// ([`combine`]), so that every executor, whatever its process layout, computes the same
/// value for the same outputs.
pub struct Digest {
    state: u64,
    total: u64,
    len: usize,
    buf: Box<[u8; DIGEST_BUF]>,
}

/// Bytes a [`Digest`] gathers before it hashes them (one xxh3 call per this many bytes
/// instead of one per field: the paper's blocks feed 40 small pieces per tick).
const DIGEST_BUF: usize = 4096;

impl Default for Digest {
    fn default() -> Self {
        Self::new()
    }
}

impl Digest {
    /// An empty digest (allocates its buffer once).
    pub fn new() -> Digest {
        Digest {
            state: 0,
            total: 0,
            len: 0,
            buf: Box::new([0; DIGEST_BUF]),
        }
    }

    fn flush(&mut self) {
        if self.len > 0 {
            self.state =
                twox_hash::XxHash3_64::oneshot_with_seed(self.state, &self.buf[..self.len]);
            self.len = 0;
        }
    }

    /// Feeds raw bytes.
    #[inline(always)]
    pub fn bytes(&mut self, b: &[u8]) {
        let n = b.len();
        self.total += n as u64;
        if self.len + n > DIGEST_BUF {
            self.spill(b);
            return;
        }
        // SAFETY: `len + n <= DIGEST_BUF`, the buffer's size, and `b` cannot overlap the
        // buffer (it is borrowed while the buffer is borrowed mutably).
        unsafe {
            core::ptr::copy_nonoverlapping(b.as_ptr(), self.buf.as_mut_ptr().add(self.len), n);
        }
        self.len += n;
    }

    /// The rare path of [`Digest::bytes`]: the buffer is full.
    #[cold]
    #[inline(never)]
    fn spill(&mut self, b: &[u8]) {
        self.flush();
        if b.len() > DIGEST_BUF {
            self.state = twox_hash::XxHash3_64::oneshot_with_seed(self.state, b);
        } else {
            self.buf[..b.len()].copy_from_slice(b);
            self.len = b.len();
        }
    }

    /// Feeds 8-byte words, as their little-endian bytes (the same bytes as
    /// [`Digest::value`] of the array on this target), written straight into the buffer:
    /// no temporary on the stack, so no store that a wider load has to wait for (a
    /// store-forwarding stall cost the digest of a 64-byte block a third of its time).
    #[inline(always)]
    pub fn words<const K: usize>(&mut self, w: [u64; K]) {
        let n = 8 * K;
        if self.len + n > DIGEST_BUF {
            self.spill_words(&w);
            return;
        }
        self.total += n as u64;
        for (j, x) in w.iter().enumerate() {
            // SAFETY: `len + 8 K <= DIGEST_BUF`: every word lies inside the buffer.
            unsafe {
                self.buf
                    .as_mut_ptr()
                    .add(self.len + 8 * j)
                    .cast::<u64>()
                    .write_unaligned(x.to_le());
            }
        }
        self.len += n;
    }

    /// The rare path of [`Digest::words`]: the buffer is full.
    #[cold]
    #[inline(never)]
    fn spill_words(&mut self, w: &[u64]) {
        for x in w {
            self.bytes(&x.to_le_bytes());
        }
    }

    /// Feeds the bytes of a plain value.
    #[inline(always)]
    pub fn value<T: Copy>(&mut self, v: &T) {
        self.slice(core::slice::from_ref(v));
    }

    /// Feeds the bytes of a slice of plain values (without padding).
    #[inline(always)]
    pub fn slice<T: Copy>(&mut self, v: &[T]) {
        // SAFETY: reads the values' own bytes for hashing; every caller passes repr(C)
        // plain data without padding (a block or a part of one).
        let b = unsafe {
            core::slice::from_raw_parts(v.as_ptr() as *const u8, core::mem::size_of_val(v))
        };
        self.bytes(b);
    }

    /// Feeds a header without its clock stamps (one piece).
    #[inline(always)]
    pub fn header(&mut self, h: &Header) {
        self.words([
            h.seq,
            h.step,
            h.t.to_bits(),
            ((h.source as u64) << 32) | h.flags as u64,
        ]);
    }

    /// Feeds a whole block except the two clock stamps of its header.
    pub fn block_without_stamps<T: Message>(&mut self, b: &T) {
        let base = b as *const T as usize;
        let hdr = b.header() as *const Header as usize;
        let size = core::mem::size_of::<T>();
        // SAFETY: the bytes of a repr(C) plain-data block; the header lies inside it.
        let all = unsafe { core::slice::from_raw_parts(base as *const u8, size) };
        let off = hdr - base;
        let stamps = off + core::mem::offset_of!(Header, publish_ns);
        self.bytes(&all[..stamps]);
        self.bytes(&all[stamps + 16..]);
    }

    /// The hash so far.
    pub fn finish(&self) -> u64 {
        twox_hash::XxHash3_64::oneshot_with_seed(self.state ^ self.total, &self.buf[..self.len])
    }
}

/// Combines per-task digests (in graph order) into a run's `output_digest`, as 16 hex
/// digits.
pub fn combine(per_task: &[u64]) -> String {
    let mut d = Digest::new();
    for v in per_task {
        d.value(v);
    }
    format!("{:016x}", d.finish())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_state_blob_returns_only_its_own_type() {
        #[repr(C)]
        #[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
        #[type_name("test::A::v1")]
        struct A {
            x: f64,
            n: u32,
        }
        unsafe impl PlainData for A {}
        #[repr(C)]
        #[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
        #[type_name("test::B::v1")]
        struct B {
            x: f64,
            n: u32,
        }
        unsafe impl PlainData for B {}
        let mut s = StateBlob::default();
        assert!(s.put(&A { x: 1.5, n: 7 }));
        assert_eq!(s.get::<A>(), Some(A { x: 1.5, n: 7 }));
        assert_eq!(s.get::<B>(), None);
        let back = StateBlob::from_file_bytes(&s.to_file_bytes()).unwrap();
        assert_eq!(back.get::<A>(), Some(A { x: 1.5, n: 7 }));
        assert!(StateBlob::from_file_bytes(b"garbage").is_none());
        // The file format is the first layout's: a file written by v1 still loads.
        let mut v1 = b"flotilla::StateBlob::v1\0".to_vec();
        v1.extend_from_slice(&s.type_hash.to_le_bytes());
        v1.extend_from_slice(&s.len.to_le_bytes());
        v1.extend_from_slice(&s.bytes[..s.len as usize]);
        assert_eq!(v1, s.to_file_bytes());
        // In place: the same value as `put`; a field left alone keeps the previous
        // value of the same type, and is zero after a value of another type.
        let mut p = StateBlob::default();
        assert!(p.put_with(|a: &mut A| *a = A { x: 1.5, n: 7 }));
        assert_eq!(
            (p.get::<A>(), p.type_hash, p.len),
            (s.get::<A>(), s.type_hash, s.len)
        );
        assert!(p.put_with(|a: &mut A| a.x = 2.5));
        assert_eq!(p.get::<A>(), Some(A { x: 2.5, n: 7 }));
        assert!(p.put_with(|b: &mut B| b.x = 3.0));
        assert!(p.put_with(|a: &mut A| a.x = 4.0));
        assert_eq!(p.get::<A>(), Some(A { x: 4.0, n: 0 }));
        #[repr(C)]
        #[derive(Debug, Clone, Copy, ZeroCopySend)]
        #[type_name("test::Big::v1")]
        struct Big {
            b: [u8; STATE_BYTES + 1],
        }
        unsafe impl PlainData for Big {}
        assert!(!p.put_with(|_: &mut Big| ()));
        assert!(p.is_empty() && p.get::<A>().is_none());
    }

    #[test]
    fn the_digest_ignores_clock_stamps_and_sees_every_other_bit() {
        let a = StatusBlock {
            cycles: 3,
            ..Default::default()
        };
        let d = |b: &StatusBlock| {
            let mut d = Digest::new();
            b.digest(&mut d);
            d.finish()
        };
        let base = d(&a);
        let mut b = a;
        b.header.publish_ns = 123;
        b.header.sample_ns = 456;
        assert_eq!(d(&b), base);
        let mut c = a;
        c.gauge = f64::from_bits(1);
        assert_ne!(d(&c), base);
        let mut e = a;
        e.header.seq ^= 1;
        assert_ne!(d(&e), base);
    }
}
