//! Smoke tests: every measuring subcommand runs in a tiny configuration, exits 0, prints its
//! tables, writes JSON with the expected keys and leaves nothing in /dev/shm.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Mutex;

use serde_json::{json, Value};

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
    let cmdline = flotilla_runtime::procfs::cmdline(peer as u32).unwrap_or_default();
    assert!(
        !cmdline.contains("transport-peer"),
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

/// The graph benchmarks drive target/release/flotilla (built by `cargo test --workspace`).
fn assert_runs_clean(runs: &[Value]) {
    assert!(!runs.is_empty(), "no runs in the JSON");
    for r in runs {
        let prefix = r["run"]["prefix"].as_str().expect("run.prefix");
        assert!(prefix.starts_with("fl"), "{prefix}");
        assert!(
            shm_with_prefix(prefix).is_empty(),
            "{prefix}: {:?}",
            shm_with_prefix(prefix)
        );
        let root = r["run"]["root"].as_str().expect("run.root");
        assert!(!Path::new(root).exists(), "{root} left behind");
        assert_eq!(r["leftovers"], Value::Array(vec![]), "{r}");
        assert_eq!(r["exit_code"], 0, "{r}");
        for k in ["sched_fifo_granted", "affinity_granted", "mlockall_granted"] {
            assert!(r["machine"][k].is_boolean(), "machine.{k} in {r}");
        }
        assert!(r["machine"]["kernel"].is_string());
        assert!(r["machine"]["clocksource"].is_string());
        assert!(r["cpu"]["tasks_user_s"].is_number());
    }
}

fn assert_work_dir_removed(v: &Value) {
    assert_eq!(v["kept"], false);
    let dir = v["work_dir"].as_str().expect("work_dir");
    assert!(!Path::new(dir).exists(), "run folders left in {dir}");
}

#[test]
fn graph_runs_tiny_and_cleans_up() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let path = json_path("graph");
    let (stdout, v) = run(&[
        "graph",
        "--duration",
        "1",
        "--no-cyclictest",
        "--json",
        path.to_str().unwrap(),
    ]);
    for needle in [
        "jitter (us), all threads",
        "graph run 1",
        "graph run 2",
        "graph, all 2 runs",
        "jit p50",
        "p99.9",
        "ovh p50",
        "ovh p99",
        "controller.4",
        "sensor-to-actuator latency (us)",
        "pickup",
        "deadline misses: graph",
        "goal: graph jitter within 1.2x cyclictest",
        "not decidable",
        "goal: runtime overhead p99 < 5 us",
        "goal: CPU per task cycle at most 1.5x the floor",
        "goal: runtime overhead p99 < 5 us of CPU",
        "# floor 2",
        "cpu/cycle",
        "NOT RUN",
        "clocksource",
        "SCHED_FIFO",
    ] {
        assert!(stdout.contains(needle), "missing {needle:?} in\n{stdout}");
    }
    assert_eq!(v["bench"], "graph");
    for k in ["cpus", "kernel", "cpu_model", "clocksource"] {
        assert!(!v["machine"][k].is_null(), "machine.{k}");
    }
    assert!(v["conditions"]["all_rt_granted"].is_boolean());
    let runs = v["runs"].as_array().expect("runs");
    assert_eq!(runs.len(), 2);
    assert_runs_clean(runs);
    assert!(v["cyclictest"].is_null());
    let tasks = v["tasks"].as_array().expect("tasks");
    assert_eq!(tasks.len(), 13);
    for t in tasks {
        for k in ["p50", "p99", "p999", "max"] {
            assert!(t["jitter_us"][k].is_number(), "{k} of {t}");
        }
        let cycles = t["cycles"].as_u64().unwrap();
        if t["name"] == "recorder" {
            // A drain task: it pulls its rings every 10 ms, off the real-time path, and
            // has no runtime overhead of its own to report.
            assert!(
                (100..=240).contains(&cycles),
                "{cycles} pulls in 2 x 1 s: {t}"
            );
            continue;
        }
        assert!(t["overhead_us"]["p99"].is_number(), "{t}");
        assert!(
            cycles > 1000 && cycles <= 2000,
            "{cycles} cycles in 2 x 1 s"
        );
    }
    let g = &v["graph"]["pooled_jitter"];
    assert!(g["p50_us"].is_object(), "{g}");
    assert!(g["samples"].as_u64().unwrap() > 12_000);
    for k in ["latency_us", "controller_response_us", "pickup_us"] {
        assert!(v["latency"][k]["p50"].is_number(), "latency.{k}");
    }
    assert!(v["goals"]["jitter_p50_within_1_2x"].is_null());
    assert!(v["goals"]["overhead_p99_below_5us"].is_boolean());
    // The CPU inside the loops against the process floor, run beside it: both measured,
    // one floor process per real-time task, and a sampled cycle per task.
    let c = &v["loop_cpu"];
    assert!(
        c["graph_us_per_cycle"].as_f64().is_some_and(|x| x > 0.0),
        "{c}"
    );
    assert!(
        c["floor_us_per_wakeup"].as_f64().is_some_and(|x| x > 0.0),
        "{c}"
    );
    assert!(c["ratio_graph_over_floor"].is_number(), "{c}");
    assert_eq!(c["floor_processes"], 12);
    let ct = c["tasks"].as_array().expect("loop_cpu.tasks");
    assert_eq!(ct.len(), 12);
    for t in ct {
        assert!(t["samples"].as_u64().is_some_and(|s| s > 50), "{t}");
        assert!(t["cpu_cycle_us"]["p99"].is_number(), "{t}");
    }
    assert_work_dir_removed(&v);
}

#[test]
fn throughput_runs_tiny_and_cleans_up() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let path = json_path("throughput");
    let (stdout, v) = run(&[
        "throughput",
        "--n",
        "1",
        "--duration",
        "0.5",
        "--wake",
        "futex,semaphore",
        "--json",
        path.to_str().unwrap(),
    ]);
    for needle in [
        "lockstep s",
        "x real",
        "steps/s",
        "in-process s",
        "ls / ip",
        "us / step",
        "plant wait",
        "sum exec",
        "wall - ip",
        "goal: paper setup (N = 5)",
        "not decidable",
        "SCHED_FIFO",
    ] {
        assert!(stdout.contains(needle), "missing {needle:?} in\n{stdout}");
    }
    assert_eq!(v["bench"], "throughput");
    let rows = v["rows"].as_array().expect("rows");
    assert_eq!(rows.len(), 2, "one row per wake-up kind");
    assert_runs_clean(rows);
    assert_eq!(
        (&rows[0]["wake"], &rows[1]["wake"]),
        (&json!("futex"), &json!("semaphore"))
    );
    let r = &rows[0];
    assert_eq!(r["n"], 1);
    assert_eq!(r["processes"], 5);
    assert_eq!(r["steps"], 500);
    for k in ["loop_s", "realtime_factor", "steps_per_s"] {
        assert!(r["lockstep"][k].as_f64().unwrap() > 0.0, "lockstep.{k}");
    }
    assert!(r["inprocess"]["steps_per_s"].as_f64().unwrap() > 0.0);
    assert!(r["ratio_lockstep_over_inprocess"].is_number());
    for k in ["wall", "plant_wait_mean", "sum_exec_mean", "inprocess"] {
        assert!(
            r["per_step_us"][k].as_f64().unwrap() > 0.0,
            "per_step_us.{k}"
        );
    }
    assert!(v["goals"]["paper_at_least_20x"].is_null());
    assert_work_dir_removed(&v);
}

#[test]
fn scale_runs_tiny_plots_and_cleans_up() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let path = json_path("scale");
    let plot = json_path("scale").with_extension("png");
    let _ = std::fs::remove_file(&plot);
    let (stdout, v) = run(&[
        "scale",
        "--n",
        "1,2",
        "--duration",
        "1",
        "--plot",
        plot.to_str().unwrap(),
        "--json",
        path.to_str().unwrap(),
    ]);
    for needle in [
        "procs",
        "cpu s",
        "cpu %",
        "jit p99 all",
        "jit p99 worst",
        "jit max",
        "miss %",
        "lat p99",
        "outcome",
        "wrote plot",
        "goal: 50 vessels",
        "not decidable",
        "cutime + cstime",
    ] {
        assert!(stdout.contains(needle), "missing {needle:?} in\n{stdout}");
    }
    assert_eq!(v["bench"], "scale");
    let rows = v["rows"].as_array().expect("rows");
    assert_eq!(rows.len(), 2);
    assert_runs_clean(rows);
    for (r, procs) in rows.iter().zip([5, 7]) {
        assert_eq!(r["processes"], procs);
        assert!(r["cpu_tasks_s"].as_f64().unwrap() > 0.0, "{r}");
        assert!(r["jitter_p99_worst_task_us"].as_f64().unwrap() > 0.0);
        assert!(r["jitter_pooled_us"]["p99"].as_f64().unwrap() > 0.0);
        assert!(r["miss_percent"].is_number());
        assert!(r["latency_p99_us"].as_f64().unwrap() > 0.0);
    }
    let png = std::fs::read(&plot).expect("plot written");
    assert!(png.starts_with(b"\x89PNG"), "not a PNG");
    let _ = std::fs::remove_file(&plot);
    assert_eq!(v["plot"], plot.to_str().unwrap());
    assert!(v["goals"]["n50_p99_within_2x_of_n5"].is_null());
    assert_work_dir_removed(&v);
}

#[test]
fn wake_ring_runs_tiny_and_cleans_up() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let path = json_path("wake-ring");
    let (stdout, v) = run(&[
        "wake-ring",
        "--procs",
        "3",
        "--rounds",
        "200",
        "--reps",
        "1",
        "--wake",
        "futex,semaphore",
        "--json",
        path.to_str().unwrap(),
    ]);
    for needle in [
        "hop us med",
        "round us min",
        "# member 0",
        "# members",
        "clocksource",
        "iceoryx2 files left after cleanup: none",
    ] {
        assert!(stdout.contains(needle), "missing {needle:?} in\n{stdout}");
    }
    assert_eq!(v["bench"], "wake-ring");
    for k in ["cpus", "kernel", "cpu_model", "clocksource"] {
        assert!(!v["machine"][k].is_null(), "machine.{k}");
    }
    let members = v["conditions"]["members"].as_array().expect("members");
    assert_eq!(members.len(), 3);
    for m in members {
        for k in ["fifo_granted", "affinity_granted"] {
            assert!(m["rt"][k].is_boolean(), "{k} of {m}");
        }
    }
    let rows = v["rows"].as_array().expect("rows");
    assert_eq!(rows.len(), 2, "one row per wake-up kind");
    assert_eq!(
        (&rows[0]["wake"], &rows[1]["wake"]),
        (&json!("futex"), &json!("semaphore"))
    );
    for r in rows {
        assert_eq!(r["reps"], 1, "{r}");
        for k in ["median", "min"] {
            let hop = r["hop_us"][k].as_f64().expect(k);
            let round = r["round_us"][k].as_f64().expect(k);
            assert!(hop > 0.0, "hop {k} = {hop} in {r}");
            assert!((round - 3.0 * hop).abs() < 1e-6 * round, "{r}");
        }
        assert_eq!(r["round_distribution_us"]["count"], 200, "{r}");
    }

    // Nothing left behind, and every ring member was reaped.
    assert_eq!(v["leftovers"], Value::Array(vec![]));
    let prefix = v["iceoryx2_prefix"].as_str().expect("prefix");
    assert!(prefix.starts_with("flring-"), "{prefix}");
    assert!(
        shm_with_prefix(prefix).is_empty(),
        "{:?}",
        shm_with_prefix(prefix)
    );
    let root = v["iceoryx2_root"].as_str().expect("root");
    assert!(!Path::new(root).exists(), "{root} left behind");
    for m in &members[1..] {
        let pid = m["pid"].as_u64().expect("pid");
        let cmdline = flotilla_runtime::procfs::cmdline(pid as u32).unwrap_or_default();
        assert!(
            !cmdline.contains("wake-ring-peer"),
            "ring member {pid} still there"
        );
    }
}

#[test]
fn freeze_runs_tiny_measures_the_stall_and_cleans_up() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let path = json_path("freeze");
    let (stdout, v) = run(&[
        "freeze",
        "--stall-ms",
        "100",
        "--reps",
        "1",
        "--duration",
        "3",
        "--json",
        path.to_str().unwrap(),
    ]);
    for needle in ["stall ms", "worst late ms", "max z/bound", "fail-safe"] {
        assert!(stdout.contains(needle), "missing {needle:?} in\n{stdout}");
    }
    assert_eq!(v["bench"], "freeze");
    let rows = v["rows"].as_array().expect("rows");
    assert_eq!(rows.len(), 1);
    let r = &rows[0];
    assert_eq!(r["outcome"], "completed", "{r}");
    assert_eq!(r["exit_code"], 0, "{r}");
    // The runtime measured the 100-ms stall, and 100 ms without commands (more than
    // graph.stale_after = 20 cycles) engaged the plant's fail-safe.
    assert!(r["worst_lateness_ms"].as_f64().unwrap() >= 100.0, "{r}");
    assert!(r["failsafe_engagements"].as_u64().unwrap() >= 1, "{r}");
    assert!(r["constraint_ratio"].as_f64().unwrap() > 0.0, "{r}");
    let prefix = r["run"]["prefix"].as_str().expect("run.prefix");
    assert!(shm_with_prefix(prefix).is_empty(), "{prefix}");
    assert_eq!(r["leftovers"], json!([]), "{r}");
    assert_work_dir_removed(&v);
    let bad = bench()
        .args(["freeze", "--which", "plants"])
        .output()
        .unwrap();
    assert!(!bad.status.success());
    let e = String::from_utf8_lossy(&bad.stderr);
    assert!(e.contains("--which") && e.contains("controllers"), "{e}");
}

/// The in-process benchmark's floor (the same tasks stepped by a hand-written loop)
/// computes the executor's fleet metrics (the command refuses to report otherwise), at a
/// fleet size that needs fitted phases too.
#[test]
fn inprocess_runs_tiny_beside_its_hand_written_floor() {
    let path = json_path("inprocess");
    let (stdout, v) = run(&[
        "inprocess",
        "--n",
        "1,10",
        "--reps",
        "2",
        "--duration",
        "0.3",
        "--json",
        path.to_str().unwrap(),
    ]);
    assert!(
        stdout.contains("/ direct") && stdout.contains("/ +digest"),
        "{stdout}"
    );
    let rows = v["rows"].as_array().expect("rows");
    assert_eq!(rows.len(), 2);
    for r in rows {
        for k in [
            "direct_ms_median",
            "direct_digest_ms_median",
            "generic_over_direct_median",
            "generic_over_direct_digest_median",
        ] {
            assert!(r[k].as_f64().unwrap() > 0.0, "{k}: {r}");
        }
    }
}

#[test]
fn memory_runs_tiny_and_cleans_up() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let path = json_path("memory");
    let (stdout, v) = run(&[
        "memory",
        "--duration",
        "3",
        "--long",
        "4",
        "--n",
        "7",
        "--json",
        path.to_str().unwrap(),
    ]);
    for needle in [
        "PSS MiB",
        "per proc",
        "floor",
        "goal 5:",
        "grows with:",
        "SCHED_FIFO",
    ] {
        assert!(stdout.contains(needle), "missing {needle:?} in\n{stdout}");
    }
    assert_eq!(v["bench"], "memory");
    let cases = v["cases"].as_array().expect("cases");
    assert_runs_clean(cases);
    let labels: Vec<&str> = cases.iter().map(|c| c["label"].as_str().unwrap()).collect();
    assert_eq!(labels, ["paper", "no log", "N", "long"]);
    // The launcher and the paper graph's 13 tasks; N = 7 adds four tasks.
    assert_eq!(cases[0]["processes"], 14);
    assert_eq!(cases[2]["processes"], 18);
    for c in cases {
        // The sum is the sum of the per-process figures, each part at most the whole.
        let per: u64 = c["per_process"]
            .as_array()
            .unwrap()
            .iter()
            .map(|p| p[1]["total_kib"].as_u64().unwrap())
            .sum();
        assert_eq!(
            c["pss"]["total_kib"].as_u64().unwrap(),
            per,
            "{}",
            c["label"]
        );
        let parts = ["anon_kib", "file_kib", "shmem_kib"]
            .iter()
            .map(|k| c["pss"][k].as_u64().unwrap())
            .sum::<u64>();
        assert!(parts <= per, "{}: parts {parts} > {per}", c["label"]);
    }
    // Four more processes hold more memory (a task costs megabytes).
    assert!(
        cases[2]["pss"]["total_kib"].as_u64() > cases[1]["pss"]["total_kib"].as_u64(),
        "{v}"
    );
    assert_eq!(v["floor"]["processes"], 13);
    assert!(v["floor"]["pss"]["total_kib"].as_u64().unwrap() > 0);
    assert!(v["floor_ratio"].as_f64().unwrap() > 1.0);
    assert_work_dir_removed(&v);
}
