//! The servo over two hosts, as real processes with real Zenoh sessions: the plant on a
//! "rig" host, the encoder, filter, setpoint and controller on a "ctl" host, the plant and
//! command edges crossing between them. With network namespaces (root only; skipped with
//! a message otherwise) and without (plain processes over loopback). Every test checks
//! that nothing is left behind: processes, `/dev/shm` files, namespaces, links.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

mod common;

use common::{json, processes_in, SERVO};

fn folder(test: &str) -> PathBuf {
    common::folder("hosts", test)
}

fn is_root() -> bool {
    // SAFETY: geteuid has no preconditions.
    unsafe { libc::geteuid() == 0 }
}

/// `/dev/shm` entries of runs tagged with one of `hosts` (the nodes' run prefixes).
fn shm_of(hosts: &[&str]) -> Vec<String> {
    let tags: Vec<String> = hosts.iter().map(|h| format!("flservo{h}-")).collect();
    std::fs::read_dir("/dev/shm")
        .map(|rd| {
            rd.flatten()
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .filter(|n| tags.iter().any(|t| n.starts_with(t)))
                .collect()
        })
        .unwrap_or_default()
}

/// Namespaces and links of the launcher `pid`.
fn net_leftovers(pid: u32) -> Vec<String> {
    flotilla_runtime::hosts::netns::leftovers_of(pid)
}

/// Writes a hosts file and runs `servo launch --hosts` into `dir`; checks that nothing is
/// left behind and returns the output and the report.
fn launch(
    dir: &Path,
    isolation: &str,
    rig: &str,
    ctl: &str,
    extra: &str,
) -> (Output, serde_json::Value) {
    launch_in(dir, isolation, rig, ctl, extra, "realtime")
}

/// [`launch`] in `mode` (`realtime` or `lockstep`).
fn launch_in(
    dir: &Path,
    isolation: &str,
    rig: &str,
    ctl: &str,
    extra: &str,
    mode: &str,
) -> (Output, serde_json::Value) {
    let hosts = dir.join("hosts.toml");
    std::fs::write(
        &hosts,
        format!(
            "isolation = \"{isolation}\"\n{extra}\n\
             [[hosts]]\nname = \"{rig}\"\ntasks = [\"plant\"]\n\
             [[hosts]]\nname = \"{ctl}\"\ntasks = [\"encoder\", \"kalman\", \"setpoint\", \"controller\"]\n"
        ),
    )
    .unwrap();
    let out = dir.join("run");
    let (pid, o) = common::run(&[
        "launch".as_ref(),
        "--mode".as_ref(),
        mode.as_ref(),
        "--duration".as_ref(),
        "2".as_ref(),
        "--hosts".as_ref(),
        hosts.as_os_str(),
        "--out".as_ref(),
        out.as_os_str(),
    ]);
    assert_eq!(
        processes_in(dir),
        Vec::<u32>::new(),
        "processes left behind"
    );
    assert_eq!(
        shm_of(&[rig, ctl]),
        Vec::<String>::new(),
        "/dev/shm files left behind"
    );
    assert_eq!(
        net_leftovers(pid),
        Vec::<String>::new(),
        "namespaces or links left behind"
    );
    let log = |h: &str| {
        std::fs::read_to_string(out.join("hosts").join(h).join("node.log")).unwrap_or_default()
    };
    let r_path = out.join("report.json");
    assert!(
        r_path.exists(),
        "no report: {}{}\nrig: {}\nctl: {}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr),
        log(rig),
        log(ctl)
    );
    let r = json(&r_path);
    assert_eq!(
        r["outcome"],
        "completed",
        "{}{}\nrig: {}\nctl: {}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr),
        log(rig),
        log(ctl)
    );
    (o, r)
}

/// What holds of every two-host run: each task on its host and running, both crossing
/// edges carried, the counts adding up.
fn check_two_hosts(r: &serde_json::Value, rig: &str, ctl: &str) {
    let tasks = r["tasks"].as_array().unwrap();
    assert_eq!(tasks.len(), 5);
    for t in tasks {
        let want = if t["name"] == "plant" { rig } else { ctl };
        assert_eq!(t["host"], want, "task {}", t["name"]);
        assert!(
            t["cycles"].as_u64().unwrap() > 0,
            "task {} never ran",
            t["name"]
        );
        assert_eq!(t["completed"], true, "task {}", t["name"]);
    }
    let hosts = r["hosts"].as_array().unwrap();
    assert_eq!(hosts.len(), 2);
    // Zenoh message counts equal the publications: every block the producer of a
    // crossing edge published was sent or counted missed (its ring to the bridge holds
    // 5 ms: only a bridge that late misses any); none is in flight: the bridge sends
    // what is left once its tasks are gone.
    for h in hosts {
        for e in h["bridge"]["edges"].as_array().unwrap() {
            if e["direction"] != "send" {
                continue;
            }
            let producer = if e["topic"] == "plant" {
                "plant"
            } else {
                "controller"
            };
            let row = tasks.iter().find(|t| t["name"] == producer).unwrap();
            let (sent, missed) = (
                e["forwarded"].as_u64().unwrap(),
                e["missed"].as_u64().unwrap(),
            );
            let published = row["published"].as_u64().unwrap();
            assert_eq!(sent + missed, published, "{e} {row}");
            assert!(missed * 10 <= published, "{e} {row}");
        }
    }
    let z = &r["zenoh"];
    assert!(z["sent"].as_u64().unwrap() > 100, "{z}");
    // Nothing arrives that was not sent (blocks sent before the other side's subscriber
    // was matched, and the last ones in flight, never arrive); the gaps the receivers see
    // are blocks the sending bridge never saw (a latest-value service overwritten between
    // two of its cycles) or blocks that did not arrive.
    let n = |f: &str| z[f].as_u64().unwrap();
    let (sent, arrived, lost, missed) = (n("sent"), n("arrived"), n("lost"), n("missed"));
    assert!(arrived <= sent && 2 * arrived > sent, "{z}");
    assert!(lost <= missed + (sent - arrived), "{z}");
    for h in hosts {
        let b = &h["bridge"];
        let edges = b["edges"]
            .as_array()
            .unwrap_or_else(|| panic!("no bridge edges: {b}"));
        // rig sends the plant and receives the command; ctl the other way round.
        assert_eq!(edges.len(), 2, "{b}");
        for e in edges {
            if e["direction"] == "receive" {
                assert!(e["forwarded"].as_u64().unwrap() > 0, "{e}");
                let l = &e["latency"];
                assert_eq!(l["count"], e["forwarded"], "{e}");
                assert!(l["p50"].as_u64().unwrap() > 0, "{e}");
                let a = e["arrived"].as_u64().unwrap();
                let kept = e["forwarded"].as_u64().unwrap()
                    + e["injected_lost"].as_u64().unwrap()
                    + e["overflow"].as_u64().unwrap();
                assert_eq!(
                    a, kept,
                    "every arrival forwarded, dropped by a fault or overflowed: {e}"
                );
            }
        }
    }
}

#[test]
fn two_hosts_as_processes_over_loopback() {
    let d = folder("loopback");
    let (_, r) = launch(&d, "none", "rigl", "ctll", "");
    check_two_hosts(&r, "rigl", "ctll");
    assert_eq!(r["isolation"], "none");
    for h in r["hosts"].as_array().unwrap() {
        assert!(h["namespace"].is_null());
    }
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn two_hosts_in_network_namespaces() {
    if !is_root() {
        eprintln!("skipped: two_hosts_in_network_namespaces needs root (ip netns, veth pairs)");
        return;
    }
    let d = folder("netns");
    let (_, r) = launch(&d, "netns", "rign", "ctln", "");
    check_two_hosts(&r, "rign", "ctln");
    for h in r["hosts"].as_array().unwrap() {
        assert!(h["namespace"].as_str().unwrap().starts_with("fl"), "{h}");
        // One machine: both clocks are CLOCK_MONOTONIC of one kernel, so the measured
        // offset lies within half the round trip.
        let off = h["clock_offset_ns"].as_i64().unwrap();
        let rtt = h["clock_rtt_ns"].as_u64().unwrap();
        assert!(
            off.unsigned_abs() <= rtt / 2 + 1,
            "offset {off} ns, rtt {rtt} ns"
        );
    }
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn injected_link_loss_is_counted_and_the_loop_goes_on() {
    let d = folder("loss");
    let extra = "[[links]]\nhosts = [\"rigf\"]\ntopics = [\"command\"]\nloss = 0.2\nseed = 3\n";
    let isolation = if is_root() { "netns" } else { "none" };
    let (_, r) = launch(&d, isolation, "rigf", "ctlf", extra);
    check_two_hosts(&r, "rigf", "ctlf");
    let rig = r["hosts"]
        .as_array()
        .unwrap()
        .iter()
        .find(|h| h["name"] == "rigf")
        .unwrap();
    let e = rig["bridge"]["edges"]
        .as_array()
        .unwrap()
        .iter()
        .find(|e| e["topic"] == "command")
        .unwrap();
    let rate = e["injected_lost"].as_f64().unwrap() / e["arrived"].as_f64().unwrap();
    assert!((0.1..0.3).contains(&rate), "injected loss rate {rate}: {e}");
    // The controller's side saw no injected loss: the model names the rig only.
    let ctl = r["hosts"]
        .as_array()
        .unwrap()
        .iter()
        .find(|h| h["name"] == "ctlf")
        .unwrap();
    for e in ctl["bridge"]["edges"].as_array().unwrap() {
        assert_eq!(e["injected_lost"], 0, "{e}");
    }
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn a_host_that_dies_is_named_and_the_other_runs_on() {
    if !is_root() {
        eprintln!("skipped: a_host_that_dies_is_named_and_the_other_runs_on needs root (ip netns)");
        return;
    }
    let d = folder("kill");
    let hosts = d.join("hosts.toml");
    std::fs::write(
        &hosts,
        "[[hosts]]\nname = \"rigk\"\ntasks = [\"plant\"]\n\
         [[hosts]]\nname = \"ctlk\"\ntasks = [\"encoder\", \"kalman\", \"setpoint\", \"controller\"]\n",
    )
    .unwrap();
    let out = d.join("run");
    let child = Command::new(SERVO)
        .args(["launch", "--duration", "3", "--hosts"])
        .arg(&hosts)
        .arg("--out")
        .arg(&out)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let pid = child.id();
    // Once the run is going (both hosts' reports reserved), kill the ctl node.
    let t0 = std::time::Instant::now();
    let node = loop {
        use flotilla_runtime::procfs;
        let found = procfs::pids().into_iter().find(|&p| {
            procfs::cmdline(p).is_some_and(|c| {
                c.contains("node")
                    && c.contains("ctlk")
                    && c.contains(&out.display().to_string())
                    && !c.contains("unshare")
            })
        });
        if let Some(p) = found {
            if t0.elapsed() > std::time::Duration::from_millis(1500) {
                break p;
            }
        }
        assert!(
            t0.elapsed() < std::time::Duration::from_secs(20),
            "no ctl node"
        );
        std::thread::sleep(std::time::Duration::from_millis(50));
    };
    // SAFETY: kill has no memory preconditions.
    unsafe { libc::kill(node as i32, libc::SIGKILL) };
    let o = child.wait_with_output().unwrap();
    assert_eq!(processes_in(&d), Vec::<u32>::new(), "processes left behind");
    assert_eq!(
        net_leftovers(pid),
        Vec::<String>::new(),
        "namespaces or links left behind"
    );
    let r = json(&out.join("report.json"));
    assert_eq!(
        r["lost_hosts"],
        serde_json::json!(["ctlk"]),
        "{}",
        String::from_utf8_lossy(&o.stdout)
    );
    assert!(
        r["outcome"]
            .as_str()
            .unwrap()
            .contains("host ctlk was lost"),
        "{}",
        r["outcome"]
    );
    let rig = &r["hosts"][0];
    assert_eq!(rig["name"], "rigk");
    assert_eq!(
        rig["outcome"], "completed",
        "the plant's host runs to its end: {rig}"
    );
    let plant = &r["tasks"][0];
    assert_eq!(plant["name"], "plant");
    assert_eq!(plant["completed"], true);
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn two_hosts_in_lockstep_give_the_in_process_digest() {
    if !is_root() {
        eprintln!(
            "skipped: two_hosts_in_lockstep_give_the_in_process_digest needs root (ip netns, veth pairs)"
        );
        return;
    }
    let d = folder("lockstep");
    let sim = d.join("sim");
    let (_, o) = common::run(&[
        "sim".as_ref(),
        "--duration".as_ref(),
        "2".as_ref(),
        "--out".as_ref(),
        sim.as_os_str(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let want = json(&sim.join("summary.json"))["output_digest"].clone();
    let (_, r) = launch_in(&d, "netns", "rigs", "ctls", "", "lockstep");
    assert_eq!(r["mode"], "lockstep");
    assert_eq!(r["output_digest"], want, "the two hosts' digest is sim's");
    for t in r["tasks"].as_array().unwrap() {
        assert_eq!(t["completed"], true, "task {}", t["name"]);
    }
    // Reliable delivery: every block sent arrived; the only gaps the receiver sees are
    // blocks the sending bridge never took (no release on the other host reads them).
    let z = &r["zenoh"];
    assert_eq!(z["sent"], z["arrived"], "{z}");
    assert_eq!(z["lost"], z["missed"], "{z}");
    assert_eq!(z["injected_lost"], 0, "{z}");
    assert!(z["sent"].as_u64().unwrap() > 100, "{z}");
    let _ = std::fs::remove_dir_all(&d);
}
