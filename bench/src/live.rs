//! `flotilla-bench graph --live-pairs N`: what the live view with one connected client does
//! to the tasks' timing. N pairs of real-time launches of the paper's graph, alternated:
//! without `--live`, then with `--live` and a Foxglove WebSocket client (subprotocol
//! `foxglove.sdk.v1`) subscribed to every advertised channel and reading every message.
//! For each run the tasks' jitter p99 (wake - release of every cycle of every task but the
//! recorder, pooled); per pair the ratio with / without. Printed: the median ratio and the
//! spread of the ratios, beside the spread of the runs without (the noise the goal is held
//! against: no change beyond it).

use std::net::TcpStream;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{bail, Result};
use flotilla::config::Config;
use flotilla_runtime::TaskMetrics;
use serde_json::{json, Value};
use tungstenite::client::IntoClientRequest;
use tungstenite::Message;

use crate::graph::GraphArgs;
use crate::graphrun::{self, LaunchSpec};

/// The client: connects (retrying until `deadline`), subscribes to every channel of each
/// `advertise`, and counts the binary message frames until the server goes.
fn client(addr: String, stop: Arc<AtomicBool>, frames: Arc<AtomicU64>, deadline: Instant) {
    let sock = loop {
        if stop.load(Ordering::Relaxed) || Instant::now() > deadline {
            return;
        }
        match TcpStream::connect(&addr) {
            Ok(s) => break s,
            Err(_) => std::thread::sleep(Duration::from_millis(50)),
        }
    };
    let _ = sock.set_read_timeout(Some(Duration::from_millis(200)));
    let mut req = match format!("ws://{addr}").into_client_request() {
        Ok(r) => r,
        Err(_) => return,
    };
    req.headers_mut().insert(
        "sec-websocket-protocol",
        tungstenite::http::HeaderValue::from_static("foxglove.sdk.v1"),
    );
    let Ok((mut ws, _)) = tungstenite::client(req, sock) else {
        return;
    };
    let mut next_id = 1u64;
    while !stop.load(Ordering::Relaxed) {
        match ws.read() {
            Ok(Message::Text(t)) => {
                let Ok(v) = serde_json::from_str::<Value>(t.as_str()) else {
                    continue;
                };
                if v["op"] == "advertise" {
                    let subs: Vec<Value> = v["channels"]
                        .as_array()
                        .into_iter()
                        .flatten()
                        .map(|c| {
                            next_id += 1;
                            json!({"id": next_id, "channelId": c["id"]})
                        })
                        .collect();
                    let m = json!({"op": "subscribe", "subscriptions": subs}).to_string();
                    if ws.send(Message::text(m)).is_err() {
                        return;
                    }
                }
            }
            Ok(Message::Binary(_)) => {
                frames.fetch_add(1, Ordering::Relaxed);
            }
            Ok(_) => {}
            Err(tungstenite::Error::Io(e))
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) => {}
            Err(_) => return,
        }
    }
}

fn p99_us(tasks: &[graphrun::TaskData]) -> Result<f64> {
    let mut all = TaskMetrics::new();
    for t in tasks.iter().filter(|t| t.name != "recorder") {
        all.merge(&t.metrics)?;
    }
    Ok(all.jitter.value_at_quantile(0.99) as f64 / 1e3)
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        (v[n / 2 - 1] + v[n / 2]) / 2.0
    }
}

/// Runs the pairs.
pub fn run(a: &GraphArgs, pairs: u64) -> Result<Value> {
    if pairs == 0 || a.duration == 0 {
        bail!("--live-pairs and --duration must be positive");
    }
    let work = graphrun::WorkDir::new("live", a.keep)?;
    let mut cfg = Config::paper();
    cfg.duration = a.duration as f64;
    let cfg_path = work.path.join("paper.toml");
    graphrun::write_config(&cfg, &cfg_path)?;
    let port = 20000 + (std::process::id() % 20000) as u16;
    let addr = format!("127.0.0.1:{port}");
    println!(
        "flotilla-bench graph --live-pairs {pairs}: the paper's graph for {} s, without and with --live {addr} and one client subscribed to every channel, alternated",
        a.duration
    );
    let (mut without, mut with, mut ratios) = (Vec::new(), Vec::new(), Vec::new());
    let mut rows = Vec::new();
    for pair in 1..=pairs {
        let mut p = [0.0; 2];
        let mut got = 0;
        for (j, live) in [false, true].into_iter().enumerate() {
            let out = work.path.join(format!("run-{pair}-{j}"));
            let stop = Arc::new(AtomicBool::new(false));
            let frames = Arc::new(AtomicU64::new(0));
            let th = live.then(|| {
                let (s, f, ad) = (stop.clone(), frames.clone(), addr.clone());
                let deadline = Instant::now() + Duration::from_secs(a.duration + 30);
                std::thread::spawn(move || client(ad, s, f, deadline))
            });
            let run = graphrun::launch(&LaunchSpec {
                config: &cfg_path,
                duration: cfg.duration,
                out: &out,
                lockstep: false,
                timeout: Duration::from_secs(a.duration + 60),
                window: None,
                live: live.then(|| addr.clone()),
                memory: false,
            })?;
            stop.store(true, Ordering::Relaxed);
            if let Some(t) = th {
                let _ = t.join();
            }
            got = frames.load(Ordering::Relaxed);
            p[j] = p99_us(&run.tasks)?;
            if !a.keep {
                let _ = std::fs::remove_dir_all(&out);
            }
        }
        if got == 0 {
            bail!("pair {pair}: the client received no message from the live view");
        }
        let r = p[1] / p[0];
        println!(
            "pair {pair}: jitter p99 without {:.1} us, with {:.1} us ({got} frames received): ratio {r:.3}",
            p[0], p[1]
        );
        rows.push(json!({"pair": pair, "p99_us_without": p[0], "p99_us_with": p[1], "ratio": r, "frames": got}));
        without.push(p[0]);
        with.push(p[1]);
        ratios.push(r);
    }
    let (lo, hi) = ratios
        .iter()
        .fold((f64::MAX, f64::MIN), |(l, h), &x| (l.min(x), h.max(x)));
    let (wlo, whi) = without
        .iter()
        .fold((f64::MAX, f64::MIN), |(l, h), &x| (l.min(x), h.max(x)));
    let m = median(&mut ratios.clone());
    println!(
        "median ratio (with / without) of the tasks' jitter p99: {m:.3}, pairs {lo:.3} to {hi:.3}; the runs without span {wlo:.1} to {whi:.1} us (x{:.2})",
        whi / wlo
    );
    Ok(
        json!({"pairs": rows, "median_ratio": m, "ratio_min": lo, "ratio_max": hi,
              "without_p99_us_min": wlo, "without_p99_us_max": whi}),
    )
}
