//! Helper process for the runtime's own cross-process tests and the ping-pong measurement.
//! Not part of the application. Usage: `flotilla-runtime-helper <mode> [args...]`:
//!
//! * `stream <prefix> <root> <count>`: publishes `Probe` seq 1..=count on `stream/data`
//!   (fill bytes = seq as u8), notifying `stream/wake` after each, ~100 us apart.
//! * `echo <prefix> <root> <count>`: for each new `Probe` on `pp/ping` (woken by
//!   `pp/ping.wake`) publishes the same seq on `pp/pong`, notifying `pp/pong.wake`; exits after
//!   echoing seq `count`.
//! * `notify <prefix> <root> <service> <times>`: notifies the event service `times` times.
//! * `sleep <ms>`: sleeps.
//! * `stubborn <ms>`: ignores SIGTERM and sleeps.
//! * `graceful`: waits for the stop handler's flag, prints `stopped` and exits 0.
//! * `hang`: installs the stop handler, prints `ready`, then never stops (a teardown
//!   that hangs): only the handler's second signal or its grace ends it.
//! * `parent <ms>`: starts a `sleep 30` grandchild (in the same group), prints its pid, sleeps.
//! * `exit <code>`: exits with `code`.

use std::io::Write;
use std::sync::atomic::Ordering;
use std::time::Duration;

use flotilla_runtime::transport::Probe;
use flotilla_runtime::{install_stop_handler, RunId, Transport};

/// Probe size used by the helper and the tests.
type P = Probe<256>;

fn arg(args: &[String], i: usize) -> &str {
    args.get(i)
        .map(String::as_str)
        .unwrap_or_else(|| panic!("missing argument {i}"))
}

fn num(args: &[String], i: usize) -> u64 {
    arg(args, i).parse().expect("numeric argument")
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    match arg(&args, 0) {
        "stream" => {
            let run = RunId::from_parts(arg(&args, 1), arg(&args, 2));
            let t = Transport::open(&run, "stream").expect("transport");
            let mut publisher = t.publisher::<P>("stream/data").expect("publisher");
            publisher.add_wake(t.notifier("stream/wake").expect("notifier"));
            for seq in 1..=num(&args, 3) {
                publisher
                    .publish_with(|p| {
                        p.seq = seq;
                        p.stamp_ns = flotilla_runtime::now_ns();
                        p.fill = [seq as u8; 256];
                    })
                    .expect("publish");
                std::thread::sleep(Duration::from_micros(100));
            }
        }
        "echo" => {
            let run = RunId::from_parts(arg(&args, 1), arg(&args, 2));
            let count = num(&args, 3);
            let t = Transport::open(&run, "echo").expect("transport");
            let mut ping = t.subscriber::<P>("pp/ping").expect("subscriber");
            let wake = t.listener("pp/ping.wake").expect("listener");
            let mut pong = t.publisher::<P>("pp/pong").expect("publisher");
            pong.add_wake(t.notifier("pp/pong.wake").expect("notifier"));
            let mut last = 0;
            while last < count {
                wake.wait(Duration::from_millis(50)).expect("wait");
                if let Some(p) = ping.latest().expect("latest") {
                    if p.seq > last {
                        last = p.seq;
                        let echoed = *p;
                        pong.publish(&echoed).expect("publish");
                    }
                }
            }
        }
        "notify" => {
            let run = RunId::from_parts(arg(&args, 1), arg(&args, 2));
            let t = Transport::open(&run, "notify").expect("transport");
            let n = t.notifier(arg(&args, 3)).expect("notifier");
            for _ in 0..num(&args, 4) {
                n.notify().expect("notify");
                std::thread::sleep(Duration::from_millis(1));
            }
        }
        "sleep" => std::thread::sleep(Duration::from_millis(num(&args, 1))),
        "stubborn" => {
            // SAFETY: ignoring SIGTERM is a plain signal disposition change.
            unsafe {
                libc::signal(libc::SIGTERM, libc::SIG_IGN);
            }
            println!("ready");
            std::io::stdout().flush().ok();
            std::thread::sleep(Duration::from_millis(num(&args, 1)));
        }
        "graceful" => {
            let stop = install_stop_handler();
            println!("ready");
            std::io::stdout().flush().ok();
            while !stop.load(Ordering::SeqCst) {
                std::thread::sleep(Duration::from_millis(2));
            }
            println!("stopped");
        }
        "hang" => {
            let _stop = install_stop_handler();
            println!("ready");
            std::io::stdout().flush().ok();
            loop {
                std::thread::sleep(Duration::from_secs(3600));
            }
        }
        "parent" => {
            let mut child = std::process::Command::new("sleep")
                .arg("30")
                .spawn()
                .expect("grandchild");
            println!("{}", child.id());
            std::io::stdout().flush().ok();
            std::thread::sleep(Duration::from_millis(num(&args, 1)));
            // Only reached when nobody killed us first.
            let _ = child.kill();
            let _ = child.wait();
        }
        "exit" => std::process::exit(num(&args, 1) as i32),
        other => {
            eprintln!("unknown mode {other}");
            std::process::exit(2);
        }
    }
}
