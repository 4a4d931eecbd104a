//! The `servo` binary end to end, as real processes: sim against lockstep, a changed gain,
//! a real-time launch and its replay, refused graphs. Every test uses its own run folder
//! under the temp folder and short runs, and checks that no process and nothing in
//! `/dev/shm` of its launch is left behind.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

mod common;

use common::{json, processes_in, SERVO};

const DEFAULT: &str = include_str!("../servo.toml");

/// A fresh folder for one test.
fn folder(test: &str) -> PathBuf {
    common::folder("test", test)
}

/// Files and folders a launcher of pid `pid` left in `/dev/shm` and the runs folders.
fn leftovers(pid: u32) -> Vec<PathBuf> {
    let prefix = format!("flservo-{pid:x}-");
    let mut dirs = vec![PathBuf::from("/dev/shm")];
    if let Ok(rd) = std::fs::read_dir("/tmp") {
        dirs.extend(rd.flatten().map(|e| e.path()).filter(|p| {
            p.file_name()
                .is_some_and(|n| n.to_string_lossy().starts_with("flotilla-"))
        }));
    }
    let mut out = Vec::new();
    for d in dirs {
        if let Ok(rd) = std::fs::read_dir(&d) {
            out.extend(
                rd.flatten()
                    .filter(|e| e.file_name().to_string_lossy().starts_with(&prefix))
                    .map(|e| e.path()),
            );
        }
    }
    out
}

/// Runs `servo args...`, then checks that it left nothing behind.
fn servo(args: &[&str], dir: &Path) -> Output {
    let os: Vec<&std::ffi::OsStr> = args.iter().map(std::ffi::OsStr::new).collect();
    let (pid, out) = common::run(&os);
    assert_eq!(
        leftovers(pid),
        Vec::<PathBuf>::new(),
        "servo {args:?} left files behind"
    );
    assert_eq!(
        processes_in(dir),
        Vec::<u32>::new(),
        "servo {args:?} left processes behind"
    );
    out
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

fn sim_digest(dir: &Path, extra: &[&str]) -> String {
    let out_dir = dir.display().to_string();
    let mut args = vec!["sim", "--duration", "0.5", "--out", &out_dir];
    args.extend_from_slice(extra);
    let o = servo(&args, dir);
    assert!(o.status.success(), "sim failed: {}", text(&o.stderr));
    json(&dir.join("summary.json"))["output_digest"]
        .as_str()
        .unwrap()
        .to_string()
}

#[test]
fn sim_and_lockstep_publish_the_same_blocks() {
    let d = folder("lockstep");
    let sim = sim_digest(&d.join("sim"), &[]);
    let run = d.join("lockstep");
    let run_s = run.display().to_string();
    let o = servo(
        &[
            "launch",
            "--mode",
            "lockstep",
            "--duration",
            "0.5",
            "--out",
            &run_s,
        ],
        &run,
    );
    assert!(
        o.status.success(),
        "lockstep failed: {}{}",
        text(&o.stdout),
        text(&o.stderr)
    );
    let r = json(&run.join("report.json"));
    assert_eq!(r["outcome"], "completed");
    assert_eq!(r["mode"], "lockstep");
    assert_eq!(
        r["output_digest"].as_str().unwrap(),
        sim,
        "lockstep differs from sim"
    );
    // Each task's digest equals sim's too.
    let s = json(&d.join("sim").join("summary.json"));
    for (a, b) in r["tasks"]
        .as_array()
        .unwrap()
        .iter()
        .zip(s["tasks"].as_array().unwrap())
    {
        assert_eq!(a["name"], b["name"]);
        assert_eq!(a["digest"], b["digest"], "task {}", a["name"]);
        assert_eq!(a["cycles"], b["steps"], "task {}", a["name"]);
    }
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn a_changed_gain_changes_the_digest() {
    let d = folder("gain");
    let base = sim_digest(&d.join("a"), &[]);
    let cfg = d.join("kp.toml");
    std::fs::write(&cfg, DEFAULT.replace("kp = 0.9 ", "kp = 1.2 ")).unwrap();
    let changed = sim_digest(&d.join("b"), &["--config", cfg.to_str().unwrap()]);
    assert_ne!(base, changed);
    // And the same file with the default gain gives the default digest.
    let same = d.join("same.toml");
    std::fs::write(&same, DEFAULT).unwrap();
    assert_eq!(
        sim_digest(&d.join("c"), &["--config", same.to_str().unwrap()]),
        base
    );
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn a_real_time_launch_runs_every_task_at_its_own_rate_and_its_replay_reproduces_it() {
    let d = folder("realtime");
    let run = d.join("rt");
    let run_s = run.display().to_string();
    let o = servo(&["launch", "--duration", "1", "--out", &run_s], &run);
    assert!(
        o.status.success(),
        "launch failed: {}{}",
        text(&o.stdout),
        text(&o.stderr)
    );
    let r = json(&run.join("report.json"));
    assert_eq!(r["version"], 1);
    assert_eq!(r["outcome"], "completed");
    assert_eq!(r["mode"], "realtime");
    let tasks = r["tasks"].as_array().unwrap();
    assert_eq!(tasks.len(), 5);
    let mut periods: Vec<u64> = tasks
        .iter()
        .map(|t| t["period_ns"].as_u64().unwrap())
        .collect();
    for t in tasks {
        let expected = (1e9 / t["period_ns"].as_f64().unwrap()).round() as u64;
        assert_eq!(
            t["cycles"].as_u64().unwrap(),
            expected,
            "task {}",
            t["name"]
        );
        assert_eq!(t["completed"], true);
    }
    periods.sort_unstable();
    periods.dedup();
    assert_eq!(periods, [500_000, 1_000_000, 4_000_000, 10_000_000]);
    // The automatic placement (servo.toml sets no cpu or priority): its four rates get
    // rate-monotonic SCHED_FIFO priorities (every deadline is its period), the two 1-kHz
    // tasks in data-flow order (encoder, then kalman), every task pinned.
    let placed = r["placement"]["tasks"].as_array().unwrap();
    assert_eq!(placed.len(), 5);
    let prio = |n: &str| {
        let t = placed.iter().find(|t| t["name"] == n).unwrap();
        assert_eq!(t["priority_auto"], true, "{n}");
        assert!(t["cpu"].is_u64(), "{n}: {t}");
        t["priority"].as_i64().unwrap()
    };
    for a in placed {
        for b in placed {
            if a["period_ns"].as_u64() < b["period_ns"].as_u64() {
                let (pa, pb) = (
                    prio(a["name"].as_str().unwrap()),
                    prio(b["name"].as_str().unwrap()),
                );
                assert!(pa > pb, "{} {pa} vs {} {pb}", a["name"], b["name"]);
            }
        }
    }
    assert!(prio("encoder") > prio("kalman"));
    assert_eq!(
        ["plant", "encoder", "kalman", "controller", "setpoint"].map(prio),
        [80, 79, 78, 77, 76]
    );
    assert_eq!(r["placement"]["verdict"], "schedulable");
    let by_name = |n: &str| tasks.iter().find(|t| t["name"] == n).unwrap();
    assert!(by_name("controller")["extras"]["final_error_rad"].is_f64());
    assert!(by_name("plant")["extras"]["final_angle_rad"].is_f64());

    let o = servo(&["replay", &run_s], &run);
    assert!(
        o.status.success(),
        "replay failed: {}{}",
        text(&o.stdout),
        text(&o.stderr)
    );
    let digest = r["output_digest"].as_str().unwrap();
    assert!(
        text(&o.stdout).contains(&format!("output_digest {digest} (run: {digest})")),
        "{}",
        text(&o.stdout)
    );
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn a_bad_graph_exits_2_with_one_line_naming_the_task_and_field_and_starts_nothing() {
    let d = folder("bad");
    let cases = [
        (
            "cycle",
            DEFAULT.replace(
                r#"inputs = [{ topic = "command", delay = true }]"#,
                r#"inputs = [{ topic = "command" }]"#,
            ),
            r#"task "encoder": `inputs` close a cycle without a delay"#,
        ),
        (
            "producer",
            DEFAULT.replace(r#"topic = "counts""#, r#"topic = "count""#),
            r#"task "kalman": `inputs` topic "count" has no producer"#,
        ),
        (
            "field",
            DEFAULT.replace("kp = 0.9 ", "kpp = 0.9 "),
            "unknown field `kpp`",
        ),
        (
            "period",
            DEFAULT.replace("period_us = 4000", "period_us = 4100"),
            r#"task "controller": `period_us` = 4100"#,
        ),
        (
            "trigger-input",
            DEFAULT.replace(
                "name = \"kalman\"\n",
                "name = \"kalman\"\ntrigger = \"command\"\n",
            ),
            r#"task "kalman": `trigger` = "command" is not one of its inputs"#,
        ),
        (
            "trigger-period",
            DEFAULT.replace(
                "name = \"encoder\"\n",
                "name = \"encoder\"\ntrigger = \"plant\"\n",
            ),
            r#"task "encoder": `trigger` = "plant" comes from "plant" with period 500000 ns"#,
        ),
    ];
    for (name, toml, expected) in cases {
        let cfg = d.join(format!("{name}.toml"));
        std::fs::write(&cfg, toml).unwrap();
        let cfg_s = cfg.display().to_string();
        for mode in ["realtime", "lockstep"] {
            let run = d.join(format!("{name}-{mode}"));
            let run_s = run.display().to_string();
            let o = servo(
                &[
                    "launch",
                    "--mode",
                    mode,
                    "--duration",
                    "0.5",
                    "--out",
                    &run_s,
                    "--config",
                    &cfg_s,
                ],
                &run,
            );
            let err = text(&o.stderr);
            assert_eq!(o.status.code(), Some(2), "{name} {mode}: {err}");
            assert_eq!(err.lines().count(), 1, "{name} {mode}: not one line: {err}");
            assert!(err.contains(expected), "{name} {mode}: {err}");
            assert!(
                err.contains(&cfg_s),
                "{name} {mode}: the file is not named: {err}"
            );
            assert!(
                !run.join("report.json").exists(),
                "{name} {mode}: something ran"
            );
        }
    }
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn an_interrupted_launch_stops_its_tasks_and_still_writes_the_report() {
    let d = folder("interrupt");
    let run = d.join("rt");
    let run_s = run.display().to_string();
    let child = Command::new(SERVO)
        .args(["launch", "--duration", "5", "--out", &run_s])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let pid = child.id();
    std::thread::sleep(std::time::Duration::from_millis(1200));
    let k = Command::new("kill")
        .args(["-INT", &pid.to_string()])
        .status()
        .unwrap();
    assert!(k.success());
    let started = std::time::Instant::now();
    let o = child.wait_with_output().unwrap();
    assert!(
        started.elapsed().as_secs_f64() < 3.0,
        "the launcher took long to stop"
    );
    assert_eq!(o.status.code(), Some(1), "{}", text(&o.stderr));
    assert_eq!(leftovers(pid), Vec::<PathBuf>::new());
    assert_eq!(processes_in(&run), Vec::<u32>::new());
    let r = json(&run.join("report.json"));
    assert_eq!(r["outcome"], "interrupted");
    assert_eq!(r["tasks"].as_array().unwrap().len(), 5);
    let _ = std::fs::remove_dir_all(&d);
}
