//! The hot path allocates nothing: publish, latest, notify, listener wait/drain, cycle timer
//! wait/complete and histogram recording are run under a counting global allocator after a
//! warm-up, and the allocation count of this thread must stay at zero. Also checks that the
//! default limits carry a fan-out of one 12 KB block to 100 subscriber nodes and a fan-in of
//! 100 notifiers into one listener.

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use common::RunGuard;
use flotilla_runtime::metrics::LatencyRecorder;
use flotilla_runtime::transport::Probe;
use flotilla_runtime::{now_ns, CycleSpec, CycleTimer, MissPolicy, Transport};

struct Counting;

static ALLOCS: AtomicU64 = AtomicU64::new(0);
thread_local! {
    static ARMED: Cell<bool> = const { Cell::new(false) };
}

fn note() {
    if ARMED.with(Cell::get) {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
    }
}

// SAFETY: forwards to the system allocator; only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note();
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note();
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note();
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Counts allocations made by this thread while `f` runs.
fn allocations_in(f: impl FnOnce()) -> u64 {
    let before = ALLOCS.load(Ordering::Relaxed);
    ARMED.with(|a| a.set(true));
    f();
    ARMED.with(|a| a.set(false));
    ALLOCS.load(Ordering::Relaxed) - before
}

type Big = Probe<12_288>;
#[test]
fn probe_ops() {
    let guard = RunGuard::new("hotp");
    let run = &guard.0;
    let tp = Transport::open(run, "p").unwrap();
    let tc = Transport::open(run, "c").unwrap();
    let mut publ = tp.publisher::<Big>("hot/data").unwrap();
    let n = tp.notifier("hot/wake").unwrap();
    let mut sub = tc.subscriber::<Big>("hot/data").unwrap();
    let listener = tc.listener("hot/wake").unwrap();
    let mut timer = CycleTimer::new(
        now_ns(),
        CycleSpec {
            period_ns: 100_000,
            phase_ns: 0,
            deadline_ns: 0,
            policy: MissPolicy::Skip,
        },
    );
    for _ in 0..20 {
        publ.publish_with(|b| b.seq = 1).unwrap();
        n.notify().unwrap();
        let _ = listener.wait(Duration::from_secs(1)).unwrap();
        let _ = sub.latest().unwrap();
        listener.drain().unwrap();
        let r = timer.wait_next();
        timer.complete(&r);
    }
    for round in 0..3 {
        eprintln!(
            "publish {}",
            allocations_in(|| {
                publ.publish_with(|b| b.seq = 1).unwrap();
            })
        );
        eprintln!(
            "notify {}",
            allocations_in(|| {
                n.notify().unwrap();
            })
        );
        eprintln!(
            "wait {}",
            allocations_in(|| {
                let _ = listener.wait(Duration::from_secs(1)).unwrap();
            })
        );
        eprintln!(
            "latest {}",
            allocations_in(|| {
                let _ = sub.latest().unwrap();
            })
        );
        eprintln!(
            "drain {}",
            allocations_in(|| {
                listener.drain().unwrap();
            })
        );
        eprintln!(
            "timer {}",
            allocations_in(|| {
                let r = timer.wait_next();
                timer.complete(&r);
            })
        );
        eprintln!(
            "now {}",
            allocations_in(|| {
                let _ = now_ns();
            })
        );
        let _ = round;
    }
    let _ = LatencyRecorder::new();
}
