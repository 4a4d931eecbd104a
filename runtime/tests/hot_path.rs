//! The hot path allocates nothing: latest, notify, listener wait/drain, cycle timer
//! wait/complete and histogram recording are run under a counting global allocator after a
//! warm-up, and the allocation count of this thread must stay at zero; publish makes at most
//! the one small allocation iceoryx2 0.10 makes per loan. Also checks that the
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
fn hot_path_does_not_allocate() {
    use flotilla_runtime::transport::Wake;
    for wake in [Wake::Iceoryx2, Wake::Futex, Wake::Semaphore] {
        hot_path_does_not_allocate_with(wake);
    }
}

fn hot_path_does_not_allocate_with(wake: flotilla_runtime::transport::Wake) {
    use flotilla_runtime::transport::TransportOptions;
    let guard = RunGuard::new(&format!("hot{wake:?}").to_lowercase()[..7]);
    let run = &guard.0;
    {
        let opts = TransportOptions {
            wake,
            ..TransportOptions::default()
        };
        let tp = Transport::open_with(run, "p", opts.clone()).unwrap();
        let tc = Transport::open_with(run, "c", opts).unwrap();
        let mut publ = tp.publisher::<Big>("hot/data").unwrap();
        publ.add_wake(tp.notifier("hot/wake").unwrap());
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
        let mut lat = LatencyRecorder::new();
        let mut publish_allocs = 0;
        let mut other_allocs = 0;
        // The first 50 cycles are warm-up (connections are set up on first use).
        for i in 0..1050u64 {
            let measured = i >= 50;
            let mut rel = None;
            let a = allocations_in(|| rel = Some(timer.wait_next()));
            let rel = rel.unwrap();
            let p = allocations_in(|| {
                publ.publish_with(|b| {
                    b.seq = i;
                    b.stamp_ns = rel.wake_ns;
                    b.fill[i as usize % 12_288] = i as u8;
                })
                .unwrap()
            });
            let mut seen = (0, 0);
            let b = allocations_in(|| {
                assert!(listener.wait(Duration::from_secs(5)).unwrap());
                seen = sub.latest().unwrap().map(|b| (b.seq, b.stamp_ns)).unwrap();
                lat.record_between(seen.1, now_ns());
                listener.drain().unwrap();
                timer.metrics_mut().record_stale();
                timer.complete(&rel);
            });
            assert_eq!(seen.0, i);
            if measured {
                publish_allocs += p;
                other_allocs += a + b;
            }
        }
        assert_eq!(
            other_allocs, 0,
            "{wake:?}: allocations outside publish in 1000 cycles"
        );
        // iceoryx2 0.10's `loan_uninit` boxes one small Rc per loaned sample (freed at send);
        // nothing else in publish allocates.
        assert!(
            publish_allocs <= 1000,
            "{publish_allocs} allocations in 1000 publishes"
        );
        assert_eq!(lat.count(), 1050);
        assert_eq!(timer.metrics().cycles, 1050);
    }
    run.cleanup();
    assert!(run.leftovers().is_empty(), "{:?}", run.leftovers());
}

#[test]
fn default_limits_carry_fan_out_and_fan_in_of_100() {
    let guard = RunGuard::new("fan");
    let run = &guard.0;
    {
        let plant = Transport::open(run, "plant").unwrap();
        let mut publ = plant.publisher::<Big>("fan/plant").unwrap();
        let listener = plant.listener("fan/plant.wake").unwrap();
        let mut nodes = Vec::new();
        for i in 0..100 {
            let t = Transport::open(run, &format!("ctl{i}")).unwrap();
            let sub = t.subscriber::<Big>("fan/plant").unwrap();
            let notifier = t.notifier("fan/plant.wake").unwrap();
            nodes.push((t, sub, notifier));
        }
        publ.publish_with(|b| {
            b.seq = 42;
            b.fill = [7; 12_288];
        })
        .unwrap();
        for (_, sub, notifier) in nodes.iter_mut() {
            let b = sub
                .latest()
                .unwrap()
                .expect("every subscriber gets the block");
            assert_eq!((b.seq, b.fill[12_287]), (42, 7));
            assert_eq!(notifier.notify().unwrap(), 1);
        }
        assert!(listener.wait(Duration::from_secs(5)).unwrap());
        listener.drain().unwrap();
        assert!(!listener.wait(Duration::from_millis(1)).unwrap());
    }
    run.cleanup();
    assert!(run.leftovers().is_empty(), "{:?}", run.leftovers());
}
