//! Cross-process tests of the iceoryx2 transport: typed latest-value pub/sub, wake events,
//! lockstep ping-pong, and that a run leaves nothing behind.

mod common;

use std::time::Duration;

use common::{helper, run_args, RunGuard};
use flotilla_runtime::metrics::LatencyRecorder;
use flotilla_runtime::transport::Probe;
use flotilla_runtime::{now_ns, ChildEvent, ChildSpec, Supervisor, Transport};

type P = Probe<256>;

#[test]
fn typed_pubsub_across_processes_keeps_order_and_cleans_up() {
    let guard = RunGuard::new("tps");
    let run = &guard.0;
    let n: u64 = 400;
    let mut fresh_count = 0u64;
    let mut last = 0u64;
    {
        let t = Transport::open(run, "reader").unwrap();
        let mut sub = t.subscriber::<P>("stream/data").unwrap();
        let wake = t.listener("stream/wake").unwrap();
        assert!(sub.latest().unwrap().is_none(), "nothing published yet");

        let mut sup = Supervisor::spawn([ChildSpec::new(
            "stream",
            helper(),
            run_args("stream", run, &[&n.to_string()]),
        )])
        .unwrap();

        let mut exited = None;
        loop {
            wake.wait(Duration::from_millis(100)).unwrap();
            let (value, fresh) = sub.latest_fresh().unwrap();
            if fresh {
                let p = value.expect("fresh implies a value");
                assert!(p.seq > last, "seq went from {last} to {}", p.seq);
                assert!(p.fill.iter().all(|&b| b == p.seq as u8), "torn block");
                last = p.seq;
                fresh_count += 1;
            } else if let Some(v) = value {
                assert_eq!(v.seq, last, "a stale read returns the held value");
            }
            if last == n {
                break;
            }
            // Once the publisher has exited, everything it sent is already queued.
            assert!(
                exited.is_none() || fresh,
                "publisher ended ({exited:?}) but the last seq seen is {last} < {n}"
            );
            if exited.is_none() {
                exited = sup.poll().pop();
            }
        }
        let ev = sup.wait_all(Duration::from_secs(30));
        let ended = exited.into_iter().chain(ev).collect::<Vec<_>>();
        assert_eq!(
            ended,
            vec![ChildEvent::Exited {
                name: "stream".into(),
                code: 0
            }]
        );
        // The newest sample stays readable after its publisher is gone, and is not fresh.
        let (v, fresh) = sub.latest_fresh().unwrap();
        assert_eq!(v.map(|p| p.seq), Some(n));
        assert!(!fresh);
        // One call may drain more than one sample (one arriving while it drains).
        assert!(sub.received() >= fresh_count && sub.received() <= n);
    }
    assert_eq!(last, n);
    assert!(fresh_count >= 1 && fresh_count <= n);
    run.cleanup();
    assert!(run.leftovers().is_empty(), "{:?}", run.leftovers());
}

#[test]
fn latest_value_semantics_buffer_one_and_history() {
    let guard = RunGuard::new("lvs");
    let run = &guard.0;
    {
        let tp = Transport::open(run, "producer").unwrap();
        let tc = Transport::open(run, "consumer").unwrap();
        let mut publ = tp.publisher::<P>("lv/data").unwrap();
        let mut sub = tc.subscriber::<P>("lv/data").unwrap();
        for seq in 1..=10u64 {
            publ.publish(&P {
                seq,
                ..Default::default()
            })
            .unwrap();
        }
        assert_eq!(publ.published(), 10);
        assert_eq!(sub.latest().unwrap().map(|p| p.seq), Some(10));
        assert!(sub.is_fresh());
        assert_eq!(sub.received(), 1, "buffer 1 keeps only the newest");
        assert_eq!(sub.latest().unwrap().map(|p| p.seq), Some(10));
        assert!(!sub.is_fresh());
        assert_eq!(sub.received(), 1);

        publ.publish_with(|p| p.seq = 11).unwrap();
        assert_eq!(sub.latest().unwrap().map(|p| p.seq), Some(11));
        assert!(sub.is_fresh());

        // A late subscriber gets the newest value (history 1) once the publisher notices it.
        let mut late = tc.subscriber::<P>("lv/data").unwrap();
        assert!(late.latest().unwrap().is_none());
        publ.update_connections().unwrap();
        assert_eq!(late.latest().unwrap().map(|p| p.seq), Some(11));

        // The zero-copy fill path writes straight into shared memory.
        // SAFETY: every field is written.
        unsafe {
            publ.publish_uninit(|slot| {
                slot.write(P {
                    seq: 12,
                    stamp_ns: 7,
                    fill: [12; 256],
                });
            })
            .unwrap();
        }
        let p = *late.latest().unwrap().unwrap();
        assert_eq!((p.seq, p.stamp_ns, p.fill[255]), (12, 7, 12));
        late.release();
        assert!(late.held().is_none());
    }
    run.cleanup();
    assert!(run.leftovers().is_empty(), "{:?}", run.leftovers());
}

#[test]
fn listener_wakes_on_notify_across_processes() {
    let guard = RunGuard::new("lwn");
    let run = &guard.0;
    {
        let t = Transport::open(run, "waiter").unwrap();
        let listener = t.listener("ev/a").unwrap();
        assert!(
            !listener.wait(Duration::from_millis(10)).unwrap(),
            "no event yet"
        );
        let mut sup = Supervisor::spawn([ChildSpec::new(
            "notify",
            helper(),
            run_args("notify", run, &["ev/a", "3"]),
        )])
        .unwrap();
        let t0 = now_ns();
        let mut woken = false;
        // Generous bound: only a hung notifier would take this long.
        while !woken && now_ns() - t0 < 30_000_000_000 {
            woken = listener.wait(Duration::from_secs(1)).unwrap();
        }
        assert!(woken);
        let ev = sup.wait_all(Duration::from_secs(30));
        assert!(ev.iter().all(ChildEvent::success), "{ev:?}");
        listener.drain().unwrap();
        assert!(
            !listener.wait(Duration::from_millis(20)).unwrap(),
            "all pending events were drained"
        );
    }
    run.cleanup();
    assert!(run.leftovers().is_empty(), "{:?}", run.leftovers());
}

#[test]
fn lockstep_ping_pong_across_processes() {
    let guard = RunGuard::new("ppg");
    let run = &guard.0;
    let n: u64 = 300;
    let mut rtt = LatencyRecorder::new();
    {
        let t = Transport::open(run, "pinger").unwrap();
        let mut ping = t.publisher::<P>("pp/ping").unwrap();
        ping.add_wake(t.notifier("pp/ping.wake").unwrap());
        let mut pong = t.subscriber::<P>("pp/pong").unwrap();
        let pong_wake = t.listener("pp/pong.wake").unwrap();
        let mut sup = Supervisor::spawn([ChildSpec::new(
            "echo",
            helper(),
            run_args("echo", run, &[&n.to_string()]),
        )])
        .unwrap();
        let mut last_pong = 0;
        for k in 1..=n {
            let sent = now_ns();
            ping.publish_with(|p| p.seq = k).unwrap();
            loop {
                let woken = pong_wake.wait(Duration::from_millis(20)).unwrap();
                if let Some(p) = pong.latest().unwrap() {
                    assert!(
                        p.seq >= last_pong && p.seq <= k,
                        "pong {} for ping {k}",
                        p.seq
                    );
                    last_pong = p.seq;
                    if p.seq == k {
                        break;
                    }
                }
                if !woken {
                    // The echo process may not have been connected yet: send again.
                    assert!(sup.poll().is_empty(), "echo died");
                    ping.publish_with(|p| p.seq = k).unwrap();
                }
            }
            rtt.record_between(sent, now_ns());
        }
        let ev = sup.wait_all(Duration::from_secs(30));
        assert!(ev.iter().all(ChildEvent::success), "{ev:?}");
        assert_eq!(last_pong, n);
    }
    assert_eq!(rtt.count(), n);
    let p = rtt.percentiles();
    eprintln!(
        "ping-pong with event wake, {n} round trips: p50 {} ns, p99 {} ns, max {} ns",
        p.p50, p.p99, p.max
    );
    run.cleanup();
    assert!(run.leftovers().is_empty(), "{:?}", run.leftovers());
}

#[test]
fn cleanup_stale_removes_what_a_killed_run_left() {
    // A run whose launcher pid (in the prefix) cannot exist, as after a SIGKILLed launcher.
    let dead_pid = 0x7fff_fff0u32;
    let prefix = format!("flstale-{dead_pid:x}-{:x}_", std::process::id());
    let run = flotilla_runtime::RunId::from_parts(
        prefix.clone(),
        flotilla_runtime::run::runs_dir().join(prefix.trim_end_matches('_')),
    );
    let guard = RunGuard(run.clone());
    let mut sup = Supervisor::spawn([ChildSpec::new(
        "stream",
        helper(),
        run_args("stream", &run, &["1000000"]),
    )])
    .unwrap();
    // Wait until the publisher has created its shared memory.
    let t = Transport::open(&run, "observer").unwrap();
    let mut sub = t.subscriber::<P>("stream/data").unwrap();
    let t0 = now_ns();
    while sub.latest().unwrap().is_none() {
        assert!(now_ns() - t0 < 30_000_000_000, "stream never published");
        std::thread::sleep(Duration::from_millis(5));
    }
    drop(sub);
    drop(t);
    let (_, pid) = sup.pids()[0].clone();
    // SAFETY: pid is our unreaped child.
    unsafe { libc::kill(pid as i32, libc::SIGKILL) };
    let ev = sup.wait_all(Duration::from_secs(30));
    assert_eq!(
        ev,
        vec![ChildEvent::Signaled {
            name: "stream".into(),
            signal: libc::SIGKILL
        }]
    );
    let left = run.leftovers();
    assert!(
        left.iter().any(|p| p.starts_with("/dev/shm")),
        "a SIGKILLed publisher leaves shared memory: {left:?}"
    );
    let removed = flotilla_runtime::cleanup_stale("stale");
    assert!(!removed.is_empty());
    assert!(run.leftovers().is_empty(), "{:?}", run.leftovers());
    drop(guard);
}

#[test]
fn every_wake_kind_wakes_its_listeners_times_out_and_leaves_nothing_behind() {
    use flotilla_runtime::transport::{TransportOptions, Wake};
    for wake in [Wake::Iceoryx2, Wake::Futex, Wake::Semaphore] {
        let guard = RunGuard::new(match wake {
            Wake::Iceoryx2 => "wki",
            Wake::Futex => "wkf",
            Wake::Semaphore => "wks",
        });
        let run = &guard.0;
        {
            let opts = TransportOptions {
                wake,
                ..TransportOptions::default()
            };
            let a = Transport::open_with(run, "waiter", opts.clone()).unwrap();
            let b = Transport::open_with(run, "waker", opts).unwrap();
            let l = a.listener("w/one").unwrap();
            let l2 = a.listener("w/one").unwrap();
            let n = b.notifier("w/one").unwrap();
            // Nothing sent: the wait ends by its timeout (for semaphore events, by a tick
            // of the listener's ticker; without it this would block for ever).
            let t0 = std::time::Instant::now();
            assert!(
                !l.wait(Duration::from_millis(5)).unwrap(),
                "{wake:?}: nothing yet"
            );
            assert!(
                !l.wait(Duration::from_millis(60)).unwrap(),
                "{wake:?}: still nothing"
            );
            assert!(
                t0.elapsed() < Duration::from_secs(10),
                "{wake:?}: a timed-out wait returned"
            );
            assert_eq!(n.notify().unwrap(), 2, "{wake:?}: both listeners reached");
            assert!(l.wait(Duration::from_secs(5)).unwrap(), "{wake:?}: woken");
            assert!(
                l2.wait(Duration::from_secs(5)).unwrap(),
                "{wake:?}: second woken"
            );
            assert!(
                !l.wait(Duration::from_millis(5)).unwrap(),
                "{wake:?}: drained"
            );
            let shm: Vec<String> = std::fs::read_dir("/dev/shm")
                .unwrap()
                .flatten()
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .filter(|f| f.starts_with(&run.prefix) && f.contains("wake."))
                .collect();
            // A futex word is a file of the run; iceoryx2 events are not.
            assert_eq!(!shm.is_empty(), wake == Wake::Futex, "{wake:?}: {shm:?}");
        }
        run.cleanup();
        assert!(
            run.leftovers().is_empty(),
            "{wake:?}: {:?}",
            run.leftovers()
        );
    }
}

#[test]
fn a_topic_takes_one_publisher_and_a_dead_ones_slot_is_free_again() {
    let guard = RunGuard::new("pub1");
    let run = &guard.0;
    {
        let mut sup = Supervisor::spawn([ChildSpec::new(
            "stream",
            helper(),
            run_args("stream", run, &["100000"]),
        )])
        .unwrap();
        // The helper publishes on stream/data; wait until it does.
        let t = Transport::open(run, "watcher").unwrap();
        let mut sub = t.subscriber::<P>("stream/data").unwrap();
        let start = std::time::Instant::now();
        while sub.latest().unwrap().is_none() {
            assert!(
                start.elapsed() < Duration::from_secs(20),
                "the helper never published"
            );
            std::thread::sleep(Duration::from_millis(10));
        }
        // A second publisher on the same topic is refused by iceoryx2's limit.
        let intruder = Transport::open(run, "intruder").unwrap();
        let Err(e) = intruder.publisher::<P>("stream/data") else {
            panic!("a second publisher is refused");
        };
        let msg = format!("{e:?}");
        assert!(msg.contains("ExceedsMaxSupportedPublishers"), "{msg}");
        drop(intruder);
        // Once the first one is dead, a replacement (a new node) gets the slot.
        sup.signal_all(libc::SIGKILL);
        let _ = sup.terminate_all(Duration::from_millis(500));
        let replacement = Transport::open(run, "replacement").unwrap();
        replacement
            .publisher::<P>("stream/data")
            .expect("the dead publisher's slot is free");
    }
}

#[test]
fn a_state_blob_is_written_in_place_and_a_declined_fill_sends_nothing() {
    use flotilla_runtime::block::StateBlob;
    let guard = RunGuard::new("inplace");
    let run = &guard.0;
    let tp = Transport::open(run, "producer").unwrap();
    let tc = Transport::open(run, "consumer").unwrap();
    let mut publ = tp.publisher::<StateBlob>("state/x").unwrap();
    let mut sub = tc.subscriber::<StateBlob>("state/x").unwrap();
    // A sample never written is zero: an empty blob. Declined, it is not sent.
    let sent = publ
        .publish_in_place(|s| {
            assert!(s.is_empty() && s.header.seq == 0);
            false
        })
        .unwrap();
    assert!(!sent);
    assert_eq!(publ.published(), 0);
    assert!(sub.latest().unwrap().is_none());
    for k in 1..=6u64 {
        let sent = publ
            .publish_in_place(|s| {
                s.header.seq = k;
                s.type_hash = 7;
                s.len = k as u32;
                s.bytes[..k as usize].fill(k as u8);
                true
            })
            .unwrap();
        assert!(sent);
        let got = sub.latest().unwrap().expect("sent");
        assert_eq!((got.header.seq, got.type_hash, got.len), (k, 7, k as u32));
        assert!(got.bytes[..k as usize].iter().all(|&b| b == k as u8));
    }
    assert_eq!(publ.published(), 6);
}

#[test]
fn latest_until_next_takes_the_newest_whether_it_stops_early_or_drains() {
    let guard = RunGuard::new("lun");
    let run = &guard.0;
    {
        let t = Transport::open(run, "both").unwrap();
        let mut publ = t.publisher::<P>("latest/data").unwrap();
        let mut sub = t.subscriber::<P>("latest/data").unwrap();
        let next = |held: &P, new: &P| new.seq == held.seq + 1;
        let probe = |seq: u64| P {
            seq,
            stamp_ns: 0,
            fill: [seq as u8; 256],
        };
        assert!(
            !sub.latest_until_next(next).unwrap(),
            "nothing published yet"
        );
        // The first sample, then the publisher's next ones (the early stop), then a gap
        // (drained as by `latest`), then nothing new.
        for (seq, received) in [(0, 1), (1, 2), (2, 3), (7, 4)] {
            publ.publish(&probe(seq)).unwrap();
            assert!(sub.latest_until_next(next).unwrap(), "seq {seq}");
            assert_eq!(sub.held().map(|p| p.seq), Some(seq));
            assert_eq!(sub.received(), received);
        }
        assert!(!sub.latest_until_next(next).unwrap());
        assert_eq!(
            sub.held().map(|p| p.seq),
            Some(7),
            "a stale read holds the value"
        );
        // Two publications between reads: the queue is one deep, so the newest is taken.
        publ.publish(&probe(8)).unwrap();
        publ.publish(&probe(9)).unwrap();
        assert!(sub.latest_until_next(next).unwrap());
        assert_eq!(sub.held().map(|p| p.seq), Some(9));
    }
    run.cleanup();
    assert!(run.leftovers().is_empty(), "{:?}", run.leftovers());
}
