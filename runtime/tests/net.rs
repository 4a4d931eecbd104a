//! Edges between hosts over real Zenoh sessions (tcp on 127.0.0.1) and real iceoryx2
//! services of two runs (two "hosts" that share nothing but Zenoh): the transport trait,
//! and two bridges forwarding a topic from one run to the other, with link faults.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use flotilla_runtime::block::{Message, PortType, StatusBlock};
use flotilla_runtime::graph::{BridgePlan, Graph};
use flotilla_runtime::net::bridge::{self, BridgeOptions};
use flotilla_runtime::net::{EdgeReceiver, EdgeSender, LinkFaults, ZenohNet, ZenohOptions};
use flotilla_runtime::transport::TransportOptions;
use flotilla_runtime::{RunId, Transport};

/// A free TCP port on 127.0.0.1 (bound, then released for Zenoh to take).
fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

fn pair(domain: &str) -> (ZenohNet, ZenohNet) {
    let ep = format!("tcp/127.0.0.1:{}", free_port());
    let a = ZenohNet::open(
        &ZenohOptions {
            listen: vec![ep.clone()],
            connect: vec![],
            lowlatency: true,
        },
        domain,
    )
    .unwrap();
    let b = ZenohNet::open(
        &ZenohOptions {
            listen: vec![],
            connect: vec![ep],
            lowlatency: true,
        },
        domain,
    )
    .unwrap();
    let t0 = Instant::now();
    while (a.peers() == 0 || b.peers() == 0) && t0.elapsed() < Duration::from_secs(10) {
        std::thread::sleep(Duration::from_millis(10));
    }
    assert!(
        a.peers() >= 1 && b.peers() >= 1,
        "the two sessions never connected"
    );
    (a, b)
}

fn status(seq: u64) -> StatusBlock {
    let mut s = StatusBlock::default();
    s.header.seq = seq;
    s.header.step = seq * 3;
    s.header.publish_ns = flotilla_runtime::now_ns();
    s.cycles = seq + 7;
    s
}

fn bytes_of(s: &StatusBlock) -> Vec<u8> {
    // SAFETY: a plain #[repr(C)] block, read as its bytes for the comparison.
    unsafe {
        core::slice::from_raw_parts(
            s as *const StatusBlock as *const u8,
            core::mem::size_of::<StatusBlock>(),
        )
    }
    .to_vec()
}

#[test]
fn a_block_crosses_zenoh_as_its_bytes_on_a_key_with_its_layout() {
    let (a, b) = pair("nettest-bytes");
    let port = PortType::of::<StatusBlock>();
    let mut tx = a.sender("status/x", &port).unwrap();
    let mut rx = b.receiver("status/x", &port, 16).unwrap();
    assert!(tx.key().ends_with(&port.key_chunk()), "{}", tx.key());
    assert!(
        tx.key().contains(".v"),
        "the key carries the layout version: {}",
        tx.key()
    );
    // The subscriber's declaration takes a moment to reach the publisher's side:
    // publish until something arrives, then check every block that does.
    let mut got: Vec<Vec<u8>> = Vec::new();
    let mut sent = Vec::new();
    let t0 = Instant::now();
    let mut seq = 0;
    while got.len() < 20 && t0.elapsed() < Duration::from_secs(10) {
        let s = status(seq);
        tx.send(&bytes_of(&s)).unwrap();
        sent.push(bytes_of(&s));
        seq += 1;
        std::thread::sleep(Duration::from_millis(2));
        while rx.recv(&mut |b| got.push(b.to_vec())).unwrap() {}
    }
    assert!(got.len() >= 20, "only {} blocks arrived", got.len());
    assert_eq!(tx.sent(), seq);
    assert_eq!(rx.received(), got.len() as u64);
    let mut last = None;
    for g in &got {
        let h = port.header_in(g).expect("one block of the type");
        assert!(sent.contains(g), "a block arrived that was not sent");
        assert!(last.is_none_or(|l| h.seq > l), "out of order");
        last = Some(h.seq);
    }
    // Another block type on the same topic is another key: never read as this one.
    let other = PortType::of::<flotilla_runtime::block::Tick>();
    let mut tx2 = a.sender("status/x", &other).unwrap();
    for _ in 0..50 {
        tx2.send(&vec![0u8; other.size]).unwrap();
        std::thread::sleep(Duration::from_millis(1));
    }
    std::thread::sleep(Duration::from_millis(50));
    while rx.recv(&mut |b| assert_eq!(b.len(), port.size)).unwrap() {}
}

struct Host {
    run: RunId,
    tr: Transport,
}

impl Drop for Host {
    fn drop(&mut self) {
        self.run.cleanup();
    }
}

fn host(tag: &str) -> Host {
    let run = RunId::new_unique(tag);
    let tr = Transport::open(&run, "test").unwrap();
    Host { run, tr }
}

/// Runs `plan` as a bridge on `run` and Zenoh session `net`, in a thread of its own,
/// until `stop` is set; the thread returns the bridge's report.
fn spawn_bridge(
    plan: BridgePlan,
    run: RunId,
    net: ZenohNet,
    opts: BridgeOptions,
    stop: Arc<AtomicBool>,
) -> std::thread::JoinHandle<bridge::BridgeReport> {
    std::thread::spawn(move || {
        bridge::run(
            &plan,
            &run,
            &TransportOptions::default(),
            &net,
            &opts,
            &stop,
        )
        .unwrap()
    })
}

/// Publishes `n` status blocks on run `a`'s `topic`, bridged to run `b` (whose bridge
/// cycles every `receive_period_ns`); returns what arrived there (by seq) and the
/// receiving bridge's report.
fn bridged(
    n: u64,
    faults: Vec<LinkFaults>,
    receive_period_ns: u64,
) -> (Vec<u64>, bridge::BridgeReport) {
    let (seen, r, _) = bridged_with(n, faults, receive_period_ns, false);
    (seen, r)
}

/// [`bridged`], and with `chained` a task on b released by the topic's arrival: the
/// receiving bridge notifies its chain word; returns also the notifications b's listener
/// of that word took.
fn bridged_with(
    n: u64,
    faults: Vec<LinkFaults>,
    receive_period_ns: u64,
    chained: bool,
) -> (Vec<u64>, bridge::BridgeReport, u64) {
    let (za, zb) = pair(&format!("nettest-bridge-{}", std::process::id()));
    let port = PortType::of::<StatusBlock>();
    let topic = "status/probe";
    let stop = Arc::new(AtomicBool::new(false));
    let a = host("neta");
    // Host a's bridge opens its own node on a's run: give it a's identity.
    let a_run = a.run.clone();
    let stop_a = stop.clone();
    let plan_a = BridgePlan {
        send: vec![(topic.into(), port)],
        receive: vec![],
        ..BridgePlan::default()
    };
    let ta = spawn_bridge(
        plan_a,
        a_run,
        za,
        BridgeOptions {
            host: "a".into(),
            period_ns: 200_000,
            ..BridgeOptions::default()
        },
        stop_a,
    );
    let b = host("netb");
    let b_run = b.run.clone();
    let stop_b = stop.clone();
    let word = format!("chain/{topic}");
    let plan_b = BridgePlan {
        send: vec![],
        receive: vec![(topic.into(), port)],
        chain: vec![chained.then(|| word.clone())],
        ..BridgePlan::default()
    };
    // The chained task's listener, there before the bridge's notifier.
    let listener = b.tr.listener(&word).unwrap();
    let tb = spawn_bridge(
        plan_b,
        b_run,
        zb,
        BridgeOptions {
            host: "b".into(),
            period_ns: receive_period_ns,
            faults,
            ..BridgeOptions::default()
        },
        stop_b,
    );
    let mut topic_pub = a.tr.publisher::<StatusBlock>(topic).unwrap();
    // The producer of a bridged topic feeds the bridge through its ring too.
    let mut ring_pub =
        a.tr.ring_publisher::<StatusBlock>(&Graph::bridge_ring_name(topic), 4)
            .unwrap();
    let mut publish = |b: &StatusBlock| {
        topic_pub.publish(b).unwrap();
        ring_pub.publish(b).unwrap();
    };
    let mut sub = b.tr.subscriber::<StatusBlock>(topic).unwrap();
    // Wait until the path is up (a block published on a arrives on b), then publish `n`
    // more, 1 ms apart, reading b's latest-value service in between.
    let t0 = Instant::now();
    let mut seq = 0u64;
    loop {
        publish(&status(seq));
        seq += 1;
        std::thread::sleep(Duration::from_millis(2));
        if sub.latest().unwrap().is_some() || t0.elapsed() > Duration::from_secs(10) {
            break;
        }
    }
    assert!(
        sub.held().is_some(),
        "nothing crossed the bridges within 10 s"
    );
    let first = seq;
    let mut seen = Vec::new();
    for _ in 0..n {
        publish(&status(seq));
        seq += 1;
        std::thread::sleep(Duration::from_millis(1));
        let (b, fresh) = sub.latest_fresh().unwrap();
        if fresh {
            let s = b.unwrap();
            assert_eq!(s.cycles, s.header.seq + 7, "the payload crossed intact");
            seen.push(s.header().seq);
        }
    }
    std::thread::sleep(Duration::from_millis(50));
    stop.store(true, Ordering::Relaxed);
    let ra = ta.join().unwrap();
    let rb = tb.join().unwrap();
    assert_eq!(ra.edges.len(), 1);
    assert_eq!(ra.edges[0].direction, "send");
    assert!(ra.edges[0].forwarded >= n / 2, "{:?}", ra.edges[0]);
    let notified = listener.drain().unwrap();
    drop(listener);
    drop((a, b));
    (
        seen.into_iter().filter(|&s| s >= first).collect(),
        rb,
        notified,
    )
}

#[test]
fn a_received_block_is_published_when_it_arrives_not_at_the_next_cycle() {
    // The receiving bridge's cycle is 100 s: only its first cycle, at its start, falls
    // in this test. Blocks still cross as they come: each arrival wakes it.
    let (seen, r) = bridged(300, Vec::new(), 100_000_000_000);
    let e = &r.edges[0];
    // A bridge that sends nothing has no send side, so no send cycle at all.
    assert_eq!(r.cycles, 0, "{r:?}");
    assert!(seen.len() > 100, "only {} of 300 blocks seen", seen.len());
    assert!(r.wakes > 100, "{r:?}");
    assert_eq!(
        e.arrived,
        e.forwarded + e.injected_lost + e.overflow,
        "{e:?}"
    );
}

#[test]
fn the_bridge_notifies_a_task_chained_on_a_received_topic_and_no_other() {
    let (seen, r, notified) = bridged_with(200, Vec::new(), 200_000, true);
    assert!(seen.len() > 50, "only {} of 200 blocks seen", seen.len());
    assert!(r.edges[0].forwarded > 0, "{r:?}");
    assert!(notified > 0, "a chained task's word was never notified");
    let (_, _, notified) = bridged_with(50, Vec::new(), 200_000, false);
    assert_eq!(notified, 0, "no task chained: no notification");
}

#[test]
fn two_bridges_carry_a_topic_from_one_run_to_another() {
    let (seen, r) = bridged(300, Vec::new(), 200_000);
    let e = &r.edges[0];
    assert_eq!(e.direction, "receive");
    // Latest-value at both ends, polled every 200 us: most blocks arrive, in order.
    assert!(seen.len() > 100, "only {} of 300 blocks seen", seen.len());
    assert!(seen.windows(2).all(|w| w[0] < w[1]), "out of order");
    // Every arrival is forwarded, lost to a fault, or overflowed: nothing vanishes.
    assert_eq!(
        e.arrived,
        e.forwarded + e.injected_lost + e.overflow,
        "{e:?}"
    );
    assert_eq!(e.injected_lost, 0);
    assert_eq!(e.latency.count, e.forwarded);
    assert!(e.latency.p50 > 0 && e.latency.p50 <= e.latency.max);
}

#[test]
fn injected_loss_and_delay_are_counted_and_held() {
    let faults = vec![LinkFaults {
        loss: 0.2,
        delay_us: 5_000.0,
        jitter_us: 1_000.0,
        seed: 7,
        ..LinkFaults::default()
    }];
    let (_, r) = bridged(400, faults, 200_000);
    let e = &r.edges[0];
    assert_eq!(
        e.arrived,
        e.forwarded + e.injected_lost + e.overflow,
        "{e:?}"
    );
    let rate = e.injected_lost as f64 / e.arrived as f64;
    assert!((0.1..0.3).contains(&rate), "loss rate {rate}: {e:?}");
    // Held for 5 ms +- 1 ms after arrival: the forward latency is at least 4 ms.
    assert!(e.latency.min >= 4_000_000, "{:?}", e.latency);
    assert!(
        e.queue_max >= 2,
        "a 5-ms hold of 1-ms blocks queues several: {e:?}"
    );
}

#[test]
fn a_published_block_is_sent_when_its_producer_rings_not_at_the_next_cycle() {
    // The sending bridge's cycle is 100 s: only its first pass, at its start, falls in
    // this test. A block crosses only when its producer rings the bridge's doorbell after
    // publishing it into the bridge's ring, as a bridged task of the process executor
    // does in real time.
    let (za, zb) = pair(&format!("nettest-doorbell-{}", std::process::id()));
    let port = PortType::of::<StatusBlock>();
    let topic = "status/rung";
    let stop = Arc::new(AtomicBool::new(false));
    let a = host("netbella");
    let b = host("netbellb");
    let (a_run, b_run) = (a.run.clone(), b.run.clone());
    let (stop_a, stop_b) = (stop.clone(), stop.clone());
    let ta = spawn_bridge(
        BridgePlan {
            send: vec![(topic.into(), port)],
            ..BridgePlan::default()
        },
        a_run,
        za,
        BridgeOptions {
            host: "a".into(),
            period_ns: 100_000_000_000,
            ..BridgeOptions::default()
        },
        stop_a,
    );
    let tb = spawn_bridge(
        BridgePlan {
            receive: vec![(topic.into(), port)],
            chain: vec![None],
            ..BridgePlan::default()
        },
        b_run,
        zb,
        BridgeOptions {
            host: "b".into(),
            ..BridgeOptions::default()
        },
        stop_b,
    );
    let mut ring =
        a.tr.ring_publisher::<StatusBlock>(&Graph::bridge_ring_name(topic), 4)
            .unwrap();
    let bell = a.tr.notifier(bridge::DOORBELL).unwrap();
    let mut sub = b.tr.subscriber::<StatusBlock>(topic).unwrap();
    let seq = std::cell::Cell::new(0u64);
    let mut publish = |ring_it: bool| {
        ring.publish(&status(seq.get())).unwrap();
        seq.set(seq.get() + 1);
        if ring_it {
            bell.notify().unwrap();
        }
    };
    // The path is up once a rung block arrives on b.
    let t0 = Instant::now();
    while sub.latest().unwrap().is_none() && t0.elapsed() < Duration::from_secs(10) {
        publish(true);
        std::thread::sleep(Duration::from_millis(2));
    }
    assert!(sub.held().is_some(), "nothing crossed within 10 s");
    // Let the last rung block arrive and any ring still pending be taken.
    let t0 = Instant::now();
    while sub.held().map(|s| s.header.seq) != Some(seq.get() - 1)
        && t0.elapsed() < Duration::from_secs(10)
    {
        std::thread::sleep(Duration::from_millis(5));
        sub.latest().unwrap();
    }
    std::thread::sleep(Duration::from_millis(50));
    sub.latest_fresh().unwrap();
    // Blocks published without a ring wait for the cycle, 100 s away: none crosses.
    for _ in 0..30 {
        publish(false);
        std::thread::sleep(Duration::from_millis(1));
    }
    std::thread::sleep(Duration::from_millis(60));
    let (_, fresh) = sub.latest_fresh().unwrap();
    assert!(!fresh, "a block crossed without its producer ringing");
    // Rung, they cross as they are published.
    let mut seen = 0;
    for _ in 0..300 {
        publish(true);
        std::thread::sleep(Duration::from_millis(1));
        let (s, fresh) = sub.latest_fresh().unwrap();
        if fresh {
            let s = s.unwrap();
            assert_eq!(s.cycles, s.header.seq + 7, "the payload crossed intact");
            seen += 1;
        }
    }
    let published = seq.get();
    std::thread::sleep(Duration::from_millis(50));
    stop.store(true, Ordering::Relaxed);
    let ra = ta.join().unwrap();
    let rb = tb.join().unwrap();
    drop((a, b));
    let e = &ra.edges[0];
    assert_eq!(ra.cycles, 1, "only the first pass of the cycle: {ra:?}");
    assert!(ra.doorbells > 100, "{ra:?}");
    assert!(seen > 100, "only {seen} of 300 rung blocks seen");
    // Every publication was sent or counted missed (the ring of 4 overwritten while the
    // bridge was not running): the last ones went out when it stopped.
    assert_eq!(e.forwarded + e.missed, published, "{e:?}");
    let r = &rb.edges[0];
    assert_eq!(
        r.arrived,
        r.forwarded + r.injected_lost + r.overflow,
        "{r:?}"
    );
}
