//! `record.mcap` read back by the `mcap` Python package (installed from PyPI by this
//! harness), the live view followed by a Foxglove WebSocket protocol client, and
//! `flotilla export` of a folder without MCAP. The Python side is tests/py/*.py.

mod common;

use std::collections::BTreeMap;
use std::path::Path;
use std::process::Command;
use std::sync::OnceLock;
use std::time::Duration;

use common::*;
use serde_json::Value;

/// Installs the Python packages once; `Err` (the test then skips, saying why) only when
/// they cannot be had (no network to PyPI).
fn python() -> Result<(), String> {
    static READY: OnceLock<Result<(), String>> = OnceLock::new();
    READY
        .get_or_init(|| {
            let have = || {
                Command::new("python3")
                    .args(["-c", "import mcap, mcap_protobuf, websockets"])
                    .output()
                    .is_ok_and(|o| o.status.success())
            };
            if have() {
                return Ok(());
            }
            let pkgs = ["mcap", "mcap-protobuf-support", "websockets"];
            let mut last = String::new();
            for extra in [&[][..], &["--break-system-packages"][..]] {
                let o = Command::new("python3")
                    .args(["-m", "pip", "install", "--quiet"])
                    .args(extra)
                    .args(pkgs)
                    .output()
                    .map_err(|e| format!("python3 -m pip: {e}"))?;
                last = String::from_utf8_lossy(&o.stderr).into_owned();
                if have() {
                    return Ok(());
                }
            }
            Err(format!("pip install {pkgs:?} failed: {last}"))
        })
        .clone()
}

macro_rules! need_python {
    () => {
        if let Err(e) = python() {
            eprintln!(
                "SKIPPED: the Python mcap packages are not available (no network to PyPI?): {e}"
            );
            return;
        }
    };
}

fn py(script: &str, args: &[&str]) -> Value {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/py/");
    let o = Command::new("python3")
        .arg(format!("{path}{script}"))
        .args(args)
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "{script} failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    serde_json::from_slice(&o.stdout).unwrap()
}

/// The summary of `dir/record.mcap` (every message decoded by its schema).
fn read_back(dir: &Path) -> Value {
    py("mcap_read.py", &[dir.join("record.mcap").to_str().unwrap()])
}

fn count(s: &Value, topic: &str) -> u64 {
    s["topics"][topic]["count"].as_u64().unwrap_or(0)
}

/// trajectory.csv's rows of the last time: vessel -> (x, y, psi).
fn last_rows(dir: &Path) -> (f64, BTreeMap<usize, [f64; 3]>) {
    let text = std::fs::read_to_string(dir.join("trajectory.csv")).unwrap();
    let rows: Vec<Vec<f64>> = text
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(|x| x.parse().unwrap()).collect())
        .collect();
    let t = rows.last().unwrap()[0];
    let last = rows
        .iter()
        .filter(|r| r[0] == t)
        .map(|r| (r[1] as usize, [r[2], r[3], r[4]]))
        .collect();
    (t, last)
}

/// Every channel decodes (the script decodes every message), zstd chunks, the report and
/// the configuration inside, and the fleet's last poses are trajectory.csv's last rows.
fn check_common(s: &Value, dir: &Path, report_file: &str, vessels: usize) {
    assert_eq!(s["chunk_compression"], serde_json::json!(["zstd"]), "{s}");
    assert_eq!(
        s["metadata"]["report"],
        serde_json::json!([report_file]),
        "{s}"
    );
    assert!(
        s["attachments"]
            .as_array()
            .unwrap()
            .iter()
            .any(|a| a == "config.resolved.json"),
        "{s}"
    );
    let topics = s["topics"].as_object().unwrap();
    for (name, t) in topics {
        assert!(t["log_time_monotonic"].as_bool().unwrap(), "{name}: {t}");
        assert!(
            t["schema"].as_str().is_some_and(|x| !x.is_empty()),
            "{name}: {t}"
        );
        assert_eq!(t["encoding"], "protobuf", "{name}");
    }
    assert_eq!(topics["/tf"]["schema"], "foxglove.FrameTransform");
    assert_eq!(topics["/fleet/poses"]["schema"], "foxglove.PosesInFrame");
    for i in 0..vessels {
        for k in ["plant", "sensor", "disturbance", "command", "error"] {
            assert!(topics.contains_key(&format!("/{k}/{i}")), "/{k}/{i}: {s}");
        }
    }
    let (t, last) = last_rows(dir);
    let fleet = &topics["/fleet/poses"];
    assert_eq!(
        fleet["last_publish_time"].as_u64().unwrap(),
        (t * 1e9).round() as u64,
        "the last poses are of the CSV's last time"
    );
    let poses = fleet["last_poses"].as_array().unwrap();
    assert_eq!(poses.len(), vessels);
    for (i, p) in poses.iter().enumerate() {
        let f = |j: usize| p[j].as_str().unwrap().parse::<f64>().unwrap();
        let (x, y, qz, qw) = (f(0), f(1), f(2), f(3));
        let want = last[&i];
        assert_eq!((x, y), (want[0], want[1]), "vessel {i}");
        let psi = 2.0 * qz.atan2(qw);
        let d = (psi - want[2]).rem_euclid(std::f64::consts::TAU);
        assert!(
            d.min(std::f64::consts::TAU - d) < 1e-9,
            "vessel {i}: psi {psi} vs {}",
            want[2]
        );
    }
}

#[test]
fn the_mcap_of_a_sim_reads_back_with_every_step_of_the_csv() {
    need_python!();
    let d = TmpDir::new("mcap-sim");
    let o = bin()
        .args(["sim", "--duration", "1", "--mcap", "--out"])
        .arg(d.path())
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s = read_back(d.path());
    check_common(&s, d.path(), "summary.json", 5);
    // 1000 steps, every 10th (record_every): the CSV's steps, on every channel.
    for topic in [
        "/fleet/poses",
        "/fleet/desired",
        "/plant/0",
        "/error/4",
        "/command/2",
    ] {
        assert_eq!(count(&s, topic), 100, "{topic}");
    }
    assert_eq!(count(&s, "/tf"), 1);
    // In-process there is no timing.
    assert!(!s["topics"]
        .as_object()
        .unwrap()
        .keys()
        .any(|k| k.starts_with("/timing/")));
}

#[test]
fn the_mcap_of_a_launch_counts_every_cycle_and_the_recorders_drops() {
    need_python!();
    let _graph = graph_slot();
    let d = TmpDir::new("mcap-launch");
    let out = launch(
        &[
            "launch",
            "--duration",
            "1",
            "--mcap-every",
            "1",
            "--record-every",
            "1",
        ],
        d.path(),
        Duration::from_secs(60),
    );
    let r = report_of_success(&out, d.path());
    let s = read_back(d.path());
    check_common(&s, d.path(), "report.json", 5);
    let run = |name: &str| r.task(name).and_then(|t| t.run.clone()).unwrap();
    // Every plant block the recorder stepped on is a message: all of them from its first
    // step (once every input had a sample, a few ticks in) on, but for what its rings
    // overwrote, which it counts as lost.
    let plant = run("plant");
    let rec = run("recorder");
    let poses = count(&s, "/fleet/poses");
    let first = s["topics"]["/fleet/poses"]["first_publish_time"]
        .as_u64()
        .unwrap();
    let k0 = (first as f64 / 1e6).round() as u64;
    assert!(k0 < 50, "the recording starts at step {k0}");
    assert!(
        poses + k0 <= plant.cycles && poses + k0 + rec.lost_inputs >= plant.cycles,
        "poses {poses} from step {k0}, plant cycles {}, recorder lost {}",
        plant.cycles,
        rec.lost_inputs
    );
    let m = r
        .record_mcap
        .as_ref()
        .expect("the recorder reports its MCAP output");
    assert_eq!(m.errors, 0, "{m:?}");
    // The timing of every task, one message per cycle (--mcap-every 1), from its log.
    for t in &r.tasks {
        if t.name == "recorder" {
            continue;
        }
        let c = run(&t.name).cycles;
        assert_eq!(count(&s, &format!("/timing/{}", t.name)), c, "{}", t.name);
    }
    let timing = &s["topics"]["/timing/plant"];
    assert_eq!(timing["schema"], "taskcycles.TaskCycles");
    assert!(
        timing["last"]["done_us"].as_f64().unwrap() > 0.0,
        "{timing}"
    );
    assert_clean(&r);
}

#[test]
fn a_live_client_subscribes_to_the_fleet_and_gets_increasing_times() {
    need_python!();
    let _graph = graph_slot();
    let d = TmpDir::new("mcap-live");
    // A port of our own: the pid keeps parallel test binaries apart.
    let port = 20000 + (std::process::id() % 20000) as u16;
    let addr = format!("127.0.0.1:{port}");
    let l = Launch::start(&["launch", "--duration", "4", "--live", &addr], d.path());
    let got = py("live_client.py", &[&addr, "/fleet/poses", "20", "20"]);
    let out = l.wait(Duration::from_secs(60));
    let r = report_of_success(&out, d.path());
    assert!(got.get("error").is_none(), "{got}");
    let times: Vec<u64> = got["times"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t.as_u64().unwrap())
        .collect();
    assert_eq!(times.len(), 20, "{got}");
    assert!(times.windows(2).all(|w| w[0] < w[1]), "{times:?}");
    // 50 Hz: consecutive messages about 20 ms apart (log times are publish times).
    let span = (times[19] - times[0]) as f64 * 1e-9;
    assert!(
        span > 19.0 * 0.02 * 0.5 && span < 19.0 * 0.02 * 4.0,
        "{span} s"
    );
    assert_clean(&r);
}

#[test]
fn export_writes_the_mcap_of_a_folder_without_one() {
    need_python!();
    let d = TmpDir::new("mcap-export");
    // A folder as an older build left it: no record.mcap.
    let o = bin()
        .args(["sim", "--duration", "0.5", "--out"])
        .arg(d.path())
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(!d.path().join("record.mcap").exists());
    {
        let dir = d.path().to_path_buf();
        let o = bin()
            .arg("export")
            .arg(&dir)
            .arg("--mcap")
            .arg("--force")
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let s = read_back(&dir);
        check_common(&s, &dir, "summary.json", 5);
        let rows = std::fs::read_to_string(dir.join("trajectory.csv"))
            .unwrap()
            .lines()
            .count()
            - 1;
        assert_eq!(count(&s, "/fleet/poses") as usize * 5, rows);
    }
    // A second export is refused without --force (the folder's recording is kept).
    let o = bin()
        .arg("export")
        .arg(d.path())
        .arg("--mcap")
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("--force"));
}
