//! Smoke tests: both measuring subcommands run in a tiny configuration, exit 0, print their
//! tables, write JSON with the expected keys and leave nothing in /dev/shm.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Mutex;

use serde_json::Value;

/// The benchmarks pin and busy-poll: never run two at once.
static SERIAL: Mutex<()> = Mutex::new(());

fn bench() -> Command {
    Command::new(env!("CARGO_BIN_EXE_flotilla-bench"))
}

fn json_path(name: &str) -> PathBuf {
    std::env::temp_dir().join(format!(
        "flotilla-bench-smoke-{}-{name}.json",
        std::process::id()
    ))
}

fn shm_with_prefix(prefix: &str) -> Vec<String> {
    std::fs::read_dir("/dev/shm")
        .map(|d| {
            d.flatten()
                .filter_map(|e| e.file_name().to_str().map(str::to_owned))
                .filter(|n| n.starts_with(prefix))
                .collect()
        })
        .unwrap_or_default()
}

fn run(args: &[&str]) -> (String, Value) {
    let out = bench().args(args).output().expect("run flotilla-bench");
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(
        out.status.success(),
        "flotilla-bench {args:?} failed with {}\nstdout:\n{stdout}\nstderr:\n{stderr}",
        out.status
    );
    let json_file = args
        .iter()
        .position(|a| *a == "--json")
        .map(|i| args[i + 1])
        .expect("--json given");
    let text = std::fs::read_to_string(json_file).expect("JSON written");
    let _ = std::fs::remove_file(json_file);
    (stdout, serde_json::from_str(&text).expect("valid JSON"))
}

fn has_cyclictest() -> bool {
    std::env::var_os("PATH")
        .map(|p| std::env::split_paths(&p).any(|d| d.join("cyclictest").is_file()))
        .unwrap_or(false)
        || Path::new("/usr/bin/cyclictest").is_file()
}

#[test]
fn transport_runs_tiny_and_cleans_up() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let path = json_path("transport");
    let (stdout, v) = run(&[
        "transport",
        "--round-trips",
        "50",
        "--batch",
        "25",
        "--payloads",
        "64",
        "--json",
        path.to_str().unwrap(),
    ]);
    for needle in [
        "transport payload mode",
        "p50 us",
        "p99.9 us",
        "p50/(a)",
        "# ping",
        "# pong",
        "clocksource",
        "goal",
    ] {
        assert!(stdout.contains(needle), "missing {needle:?} in\n{stdout}");
    }
    for t in ["typed", "raw-iox2", "uds", "udp", "pipe"] {
        for m in ["busy", "blocking"] {
            assert!(
                stdout
                    .lines()
                    .any(|l| l.starts_with(t) && l.contains(" 64 B ") && l.contains(m)),
                "no {t} {m} row in\n{stdout}"
            );
        }
    }

    assert_eq!(v["bench"], "transport");
    for k in ["cpus", "kernel", "cpu_model", "clocksource"] {
        assert!(!v["machine"][k].is_null(), "machine.{k}");
    }
    for side in ["ping", "pong"] {
        for k in ["fifo_granted", "affinity_granted"] {
            assert!(v["conditions"][side]["rt"][k].is_boolean(), "{side}.{k}");
        }
    }
    let rows = v["rows"].as_array().expect("rows");
    assert_eq!(rows.len(), 10);
    for r in rows {
        assert_eq!(r["round_trips"], 50, "{r}");
        assert_eq!(r["payload_bytes"], 64);
        for k in ["p50", "p99", "p999", "max"] {
            let x = r["one_way_us"][k].as_f64().expect(k);
            assert!(x > 0.0, "{k} = {x}");
        }
        assert!(r["ratio_to_typed"]["p50"].is_number());
        assert!(r["ratio_to_typed"]["p99"].is_number());
    }
    let goals = v["goals"].as_array().expect("goals");
    assert_eq!(goals.len(), 2);
    assert!(goals[0]["typed_over_raw_p50"].is_number());
    assert!(goals[0]["uds_over_typed_p50"].is_number());

    // Nothing left behind: this run's files, and any file of the bench process's runs.
    assert_eq!(v["leftovers"], Value::Array(vec![]));
    let prefix = v["iceoryx2_prefix"].as_str().expect("prefix");
    assert!(prefix.starts_with("flbench-"));
    assert!(
        shm_with_prefix(prefix).is_empty(),
        "{:?}",
        shm_with_prefix(prefix)
    );
    let pid = v["conditions"]["ping"]["pid"].as_u64().expect("ping pid");
    let own = format!("flbench-{pid:x}-");
    assert!(
        shm_with_prefix(&own).is_empty(),
        "{:?}",
        shm_with_prefix(&own)
    );
    let root = v["iceoryx2_root"].as_str().expect("root");
    assert!(!Path::new(root).exists(), "{root} left behind");
    // The peer was reaped.
    let peer = v["conditions"]["pong"]["pid"].as_u64().expect("pong pid");
    let cmdline = std::fs::read(format!("/proc/{peer}/cmdline")).unwrap_or_default();
    assert!(
        !String::from_utf8_lossy(&cmdline).contains("transport-peer"),
        "peer {peer} still there"
    );
}

#[test]
fn timer_runs_tiny() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let with_ct = has_cyclictest();
    let path = json_path("timer");
    let mut args = vec![
        "timer",
        "--duration",
        "1",
        "--no-install",
        "--json",
        path.to_str().unwrap(),
    ];
    if !with_ct {
        args.push("--no-cyclictest");
    }
    let (stdout, v) = run(&args);
    for needle in [
        "jitter (us)",
        "ours part 1",
        "ours, all 1 part",
        "> period",
        "goal",
    ] {
        assert!(stdout.contains(needle), "missing {needle:?} in\n{stdout}");
    }
    assert_eq!(v["bench"], "timer");
    assert!(v["conditions"]["ours_fifo_granted"].is_boolean());
    for k in [
        "p50_us",
        "p99_us",
        "p999_us",
        "max_us",
        "later_than_period_share",
    ] {
        assert!(!v["ours"]["figures"][k].is_null(), "ours.figures.{k}");
    }
    let samples = v["ours"]["figures"]["samples"].as_u64().unwrap();
    assert!(
        samples > 500 && samples <= 1000,
        "{samples} wake-ups in 1 s at 1 kHz"
    );
    if with_ct {
        assert!(stdout.contains("cyclictest part 1"), "{stdout}");
        assert!(stdout.contains("ours / cyclictest"), "{stdout}");
        assert!(!v["cyclictest"]["figures"]["p50_us"].is_null());
        assert!(v["ratio_ours_over_cyclictest"]["max"].is_number());
        let n = v["cyclictest"]["figures"]["samples"].as_u64().unwrap();
        assert!(n > 500 && n <= 1001, "{n} cyclictest wake-ups in 1 s");
    } else {
        assert!(v["cyclictest"].is_null());
        assert!(stdout.contains("NOT RUN"));
    }
}
