//! A parallel map over a few coarse jobs (the figures of a run, the timing budget's
//! searches): as many threads as there are cpus, at most one per job, each taking the next
//! job not yet taken.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

/// `f` of every item, in the items' order, computed on up to as many threads as there are
/// cpus (the calling thread is one of them). A job that panics panics the caller once every
/// thread has ended, as a sequential loop would.
pub fn map<T: Sync, R: Send>(items: &[T], f: impl Fn(&T) -> R + Sync) -> Vec<R> {
    let threads = std::thread::available_parallelism()
        .map_or(1, |n| n.get())
        .min(items.len());
    if threads <= 1 {
        return items.iter().map(f).collect();
    }
    let next = AtomicUsize::new(0);
    let slots: Vec<Mutex<Option<R>>> = items.iter().map(|_| Mutex::new(None)).collect();
    let work = || loop {
        let i = next.fetch_add(1, Ordering::Relaxed);
        let Some(item) = items.get(i) else {
            break;
        };
        let r = f(item);
        *slots[i].lock().unwrap_or_else(|p| p.into_inner()) = Some(r);
    };
    std::thread::scope(|s| {
        for _ in 1..threads {
            s.spawn(work);
        }
        work();
    });
    slots
        .into_iter()
        .map(|m| {
            m.into_inner()
                .unwrap_or_else(|p| p.into_inner())
                .expect("every job ran (a panic would have ended the scope)")
        })
        .collect()
}

#[cfg(test)]
mod tests {
    #[test]
    fn every_item_is_mapped_once_in_order() {
        let items: Vec<u64> = (0..37).collect();
        let calls = std::sync::atomic::AtomicUsize::new(0);
        let out = super::map(&items, |&x| {
            calls.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            x * x
        });
        assert_eq!(out, items.iter().map(|x| x * x).collect::<Vec<_>>());
        assert_eq!(calls.into_inner(), items.len());
        assert!(super::map(&[] as &[u64], |&x| x).is_empty());
    }
}
