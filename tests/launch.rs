//! The real-time process graph: `flotilla launch` against the real binary, real processes
//! and real iceoryx2 shared memory.

mod common;

use std::collections::BTreeSet;
use std::time::{Duration, Instant};

use common::*;

fn ordered(p: &flotilla::report::Pct) -> bool {
    p.p50 <= p.p99 && p.p99 <= p.p999 && p.p999 <= p.max
}

#[test]
fn a_short_launch_runs_2n_plus_2_processes_reports_and_leaves_nothing() {
    let _graph = graph_slot();
    let d = TmpDir::new("short");
    let out = launch(
        &["launch", "--duration", "2"],
        d.path(),
        Duration::from_secs(60),
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.contains("sensor-to-actuator latency")
            && stdout.contains("timing against convergence"),
        "{stdout}"
    );
    let r = report(d.path());
    assert_eq!(r.outcome, "completed");
    let tasks = &r.tasks;
    assert_eq!(tasks.len(), 13);
    let pids: BTreeSet<u32> = tasks.iter().map(|t| t.pid).collect();
    assert_eq!(pids.len(), 13, "13 distinct processes");
    assert!(!pids.contains(&std::process::id()));
    for t in tasks {
        let x = t
            .run
            .as_ref()
            .unwrap_or_else(|| panic!("{} left a result", t.name));
        // The recorder is a drain task: its 10-ms period paces its pulls from the rings;
        // it still steps once per control step.
        let period = if t.name == "recorder" {
            10_000_000
        } else {
            1_000_000
        };
        assert_eq!(x.period_ns, period, "{}", t.name);
        // Releases run plus releases skipped close to duration / period: on a loaded
        // machine a skip-policy task (observers, controllers) skips whole releases, each
        // counted; a late start may lose a few (the recorder, a drain task, may pull a few
        // times more at the end).
        let cycles = x.cycles;
        let released = cycles + x.skipped;
        let want = 2_000_000_000 / period;
        assert!(
            (want * 95 / 100..=want * 103 / 100 + 3).contains(&released),
            "{}: {cycles} cycles and {} skipped",
            t.name,
            x.skipped
        );
        if x.miss_policy != flotilla_runtime::MissPolicy::Skip {
            assert_eq!(x.skipped, 0, "{}: skipped without the skip policy", t.name);
        }
        assert!(x.deadline_misses <= cycles);
        for (h, p) in [
            ("jitter_ns", &x.jitter_ns),
            ("exec_ns", &x.exec_ns),
            ("response_ns", &x.response_ns),
        ] {
            assert!(ordered(p), "{} {h}: {p:?}", t.name);
        }
        assert!(["SCHED_FIFO", "SCHED_OTHER"].contains(&x.policy.as_str()));
        assert!(x.completed);
        // Every task ran on a CPU: its process's scheduler count is there and nonzero
        // (this kernel has schedstats), and below the run's wall time on every CPU.
        let cpu = x.cpu_ns.unwrap_or_else(|| panic!("{}: no cpu_ns", t.name));
        let most = r.wall_time_s * 1e9 * r.machine.cpus as f64;
        assert!(cpu > 0 && (cpu as f64) < most, "{}: cpu_ns {cpu}", t.name);
        if t.name == "recorder" {
            // A drain task: no cycle timer, no sampling.
            assert_eq!(x.cpu_samples, 0);
            continue;
        }
        // The loop thread's CPU is part of the process's, and one cycle in 16 (the
        // default `graph.cpu_sample_every`) was sampled: cycles 0, 16, 32, ...
        let lp = x
            .loop_cpu_ns
            .unwrap_or_else(|| panic!("{}: no loop_cpu_ns", t.name));
        assert!(lp > 0 && lp <= cpu, "{}: loop {lp} of {cpu}", t.name);
        // Page faults of the loop's thread were read at both ends; the loop touches its
        // pages in its first cycles, so far fewer than one per cycle.
        let faults = x
            .loop_page_faults
            .unwrap_or_else(|| panic!("{}: no loop_page_faults", t.name));
        assert!(
            faults < cycles,
            "{}: {faults} faults in {cycles} cycles",
            t.name
        );
        assert!(
            x.cpu_samples.abs_diff(cycles.div_ceil(16)) <= 2,
            "{}: {} samples of {cycles} cycles",
            t.name,
            x.cpu_samples
        );
        assert!(x.cpu_preempted <= x.cpu_samples);
        let cc = x.cpu_cycle_ns.expect("sampled CPU per cycle");
        let rd = x.run_delay_ns.expect("sampled run delay");
        assert!(ordered(&cc) && ordered(&rd) && cc.count == x.cpu_samples);
        // The overhead counts only the cycles that ran in one piece.
        let co = x.cpu_overhead_ns.expect("sampled CPU overhead");
        assert!(ordered(&co) && co.count + x.cpu_preempted == x.cpu_samples);
        // The loop's CPU time is at most its wall time: about `cycles` periods.
        assert!(lp < (cycles + 50) * period, "{}: {lp}", t.name);
    }
    let latency = r.latency_ns.expect("a latency histogram");
    assert!(ordered(&latency));
    assert!(latency.count > 1000);
    assert!(r.machine.cpus > 0 && !r.machine.kernel.is_empty());
    // The machine's preflight, the checks `flotilla doctor` prints, with this machine's
    // answers (the clock source as the report's own field reads it).
    let names: Vec<&str> = r
        .machine
        .preflight
        .iter()
        .map(|c| c.name.as_str())
        .collect();
    assert_eq!(names.len(), 11, "{names:?}");
    let clock = r.machine.preflight.iter().find(|c| c.name == "clocksource");
    assert!(clock.is_some_and(|c| c.value.starts_with(&r.machine.clocksource)));
    assert_eq!(r.vessels.as_ref().unwrap().len(), 5);
    assert!(r.timing_vs_convergence.inprocess.constraint_ratio > 0.0);
    // Files of the run folder.
    for f in [
        "trajectory.csv",
        "histograms/latency.hgrm",
        "histograms/plant.jitter.hgrm",
        "histograms/controller.4.response.hgrm",
    ] {
        assert!(d.path().join(f).metadata().unwrap().len() > 0, "{f}");
    }
    let csv = std::fs::read_to_string(d.path().join("trajectory.csv")).unwrap();
    assert!(csv.lines().count() > 900, "rows recorded");
    assert_clean(&r);
}

#[test]
fn the_barrier_constraint_holds_in_the_real_time_run_of_scenario_4() {
    let _graph = graph_slot();
    // A run in which the machine stalled longer than the loop can ride out (a frozen VM)
    // does not count, and is run again, up to three attempts; a broken barrier in a run
    // that kept time fails at once.
    let mut stalls = Vec::new();
    let d = loop {
        let d = TmpDir::new(&format!("barrier-{}", stalls.len()));
        let out = launch(
            &["launch", "--duration", "4", "--scenario", "4"],
            d.path(),
            Duration::from_secs(60),
        );
        let r = report(d.path());
        // A broken barrier is the run's outcome (exit 1), judged below.
        assert!(
            out.status.success()
                || (out.status.code() == Some(1) && r.outcome == "constraint_violated"),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        assert_clean(&r);
        match barrier(&r) {
            Barrier::Held(_) => break d,
            Barrier::Broken(ratio) => {
                panic!(
                    "constraint ratio {ratio} without a long stall: {}",
                    timing_summary(&r)
                )
            }
            Barrier::BrokenAfterStall(ratio, late) => {
                eprintln!(
                    "note: the machine stalled {:.0} ms (tolerance {} ms) and the barrier \
                     broke (ratio {ratio:.3}); running again. {}",
                    late as f64 * 1e-6,
                    STALL_TOLERANCE_NS / 1_000_000,
                    timing_summary(&r)
                );
                stalls.push(late);
                assert!(
                    stalls.len() < 3,
                    "the machine stalled in all three attempts: {stalls:?} ns"
                );
            }
        }
    };
    // The disturbance estimate settles in real time as it does in-process: the median
    // surge and sway estimate error after 2 s stays well below the 1 N tolerance (about
    // 0.1-0.3 N; it was about 2 N when the plant sampled at its jittery wake-up, and a
    // median ignores the transients of the VM's occasional stalls).
    let csv = std::fs::read_to_string(d.path().join("trajectory.csv")).unwrap();
    let mut lines = csv.lines();
    let cols: Vec<&str> = lines.next().unwrap().split(',').collect();
    let at = |n: &str| cols.iter().position(|c| *c == n).unwrap();
    let (t, hu, u, hv, v) = (
        at("t"),
        at("taud_hat_u"),
        at("taud_u"),
        at("taud_hat_v"),
        at("taud_v"),
    );
    for (est, truth) in [(hu, u), (hv, v)] {
        let mut e: Vec<f64> = lines
            .clone()
            .map(|l| {
                l.split(',')
                    .map(|x| x.parse::<f64>().unwrap())
                    .collect::<Vec<_>>()
            })
            .filter(|r| r[t] >= 2.0)
            .map(|r| (r[est] - r[truth]).abs())
            .collect();
        assert!(e.len() > 500, "{} rows after 2 s", e.len());
        e.sort_by(f64::total_cmp);
        let median = e[e.len() / 2];
        assert!(
            median < 0.6,
            "median |DO error| {median} N in {}",
            cols[est]
        );
    }
}

#[test]
fn two_launches_at_once_do_not_interfere() {
    let _graph = graph_slot();
    let (a, b) = (TmpDir::new("twin-a"), TmpDir::new("twin-b"));
    let la = Launch::start(&["launch", "--duration", "2"], a.path());
    let lb = Launch::start(&["launch", "--duration", "2"], b.path());
    let (oa, ob) = (
        la.wait(Duration::from_secs(60)),
        lb.wait(Duration::from_secs(60)),
    );
    assert!(
        oa.status.success(),
        "{}",
        String::from_utf8_lossy(&oa.stderr)
    );
    assert!(
        ob.status.success(),
        "{}",
        String::from_utf8_lossy(&ob.stderr)
    );
    let (ra, rb) = (report(a.path()), report(b.path()));
    assert_ne!(ra.run.prefix, rb.run.prefix);
    let pids = |r: &RunReport| r.tasks.iter().map(|t| t.pid).collect::<BTreeSet<_>>();
    assert!(pids(&ra).is_disjoint(&pids(&rb)));
    for r in [&ra, &rb] {
        assert_eq!(r.outcome, "completed");
        assert_barrier(r);
        // Each plant took commands from its own five controllers: about one per vessel and
        // cycle (fewer when the machine stalls; never more, which crosstalk would give).
        let plant_cycles = r.task("plant").and_then(|t| t.run.as_ref()).unwrap().cycles;
        let commands = r.latency_ns.unwrap().count;
        assert!(
            commands <= 5 * plant_cycles + 5,
            "{commands} commands in {plant_cycles} cycles"
        );
        // (How many fewer depends on the machine: two graphs on two cores can stall each
        // other for long stretches, so only "some" is asserted.)
        assert!(commands > 0, "{commands} commands in {plant_cycles} cycles");
        assert_clean(r);
    }
}

#[test]
fn sigint_mid_run_stops_everything_within_a_second_and_writes_the_report() {
    let _graph = graph_slot();
    let d = TmpDir::new("sigint");
    let l = Launch::start(&["launch", "--duration", "30"], d.path());
    std::thread::sleep(Duration::from_millis(2500));
    let sent = Instant::now();
    unsafe {
        libc::kill(l.pid() as i32, libc::SIGINT);
    }
    let out = l.wait(Duration::from_secs(20));
    let r = report(d.path());
    assert_eq!(
        out.status.code(),
        Some(130),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(r.outcome.starts_with("interrupted"), "{}", r.outcome);
    // Every task wrote its partial result; the run stopped long before its 30 s.
    assert_eq!(r.tasks.len(), 13);
    for t in &r.tasks {
        let c = t.run.as_ref().expect("partial result").cycles;
        assert!(c > 100 && c < 20_000, "{}: {c}", t.name);
    }
    assert!(
        sent.elapsed() < Duration::from_secs(15),
        "report and oracle within seconds"
    );
    // From the stop request to the last child reaped.
    let teardown = r.teardown_ms;
    assert!(teardown < 1000.0, "all processes stopped in {teardown} ms");
    assert_clean(&r);
}

#[test]
fn a_wrong_graph_is_refused_before_any_process_starts() {
    let d = TmpDir::new("badgraph");
    let good = paper_toml();
    let cases: Vec<(&str, String, Vec<String>)> = vec![
        (
            "unknown task",
            good.replace("[graph.tasks.sensor]", "[graph.tasks.sonar]"),
            vec!["unknown field `sonar`".into(), "sensor".into()],
        ),
        (
            "zero period",
            good.replace(
                "[graph.tasks.plant]\n",
                "[graph.tasks.plant]\nperiod_us = 0.0\n",
            ),
            vec!["graph.tasks.plant.period_us".into(), "> 0".into()],
        ),
        (
            "phase not below the period",
            good.replace("phase_us = 450.0", "phase_us = 1000.0"),
            vec!["graph.tasks.controller.phase_us".into(), "1000".into()],
        ),
        (
            // Beyond what a cpu set holds. (A cpu this machine lacks is not refused: the task
            // runs unpinned, with a warning; tests/lockstep.rs.)
            "impossible cpu",
            good.replace(
                "stagger_us = 40.0\ncpu = \"auto\"",
                "stagger_us = 40.0\ncpu = 1024",
            ),
            vec![
                "graph.tasks.observer.cpu".into(),
                "1024".into(),
                "0..=1023".into(),
            ],
        ),
    ];
    for (what, text, needles) in cases {
        let cfg = d.path().join("bad.toml");
        std::fs::write(&cfg, text).unwrap();
        let out_dir = d.path().join("out");
        let before = std::fs::read_dir("/dev/shm").unwrap().count();
        let out = bin()
            .args(["launch", "--config"])
            .arg(&cfg)
            .arg("--out")
            .arg(&out_dir)
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(2), "{what}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(err.trim().lines().count(), 1, "{what}: {err}");
        for n in &needles {
            assert!(err.contains(n.as_str()), "{what}: `{n}` missing: {err}");
        }
        assert!(
            !out_dir.join("tasks").exists(),
            "{what}: no process may have started"
        );
        assert!(!out_dir.join("report.json").exists());
        let _ = before;
    }
}

#[test]
fn what_a_sigkilled_run_leaves_is_cleaned_by_the_next_launch() {
    let _graph = graph_slot();
    use std::io::BufRead;
    let d = TmpDir::new("sigkill");
    // The one launch not run through the harness: this test reads the launcher's stderr
    // while it runs and SIGKILLs it, which the harness never does.
    let mut child = bin()
        .args(["launch", "--duration", "30", "--out"])
        .arg(d.path().join("first"))
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let stderr = child.stderr.take().unwrap();
    let mut line = String::new();
    std::io::BufReader::new(stderr)
        .read_line(&mut line)
        .unwrap();
    let prefix = line
        .split("run prefix ")
        .nth(1)
        .and_then(|s| s.split(',').next())
        .expect("prefix printed")
        .to_string();
    std::thread::sleep(Duration::from_millis(2500));
    let leftovers = || {
        std::fs::read_dir("/dev/shm")
            .unwrap()
            .flatten()
            .filter(|e| e.file_name().to_string_lossy().starts_with(&prefix))
            .count()
    };
    assert!(leftovers() > 0, "the running graph has shared memory");
    child.kill().unwrap(); // SIGKILL: no cleanup by the launcher
    child.wait().unwrap();
    // Its children stop on their own (parent-death signal) but leave their files.
    let start = Instant::now();
    while !processes(None, &prefix).is_empty() {
        assert!(
            start.elapsed() < Duration::from_secs(10),
            "children of a killed launcher still run"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    assert!(
        leftovers() > 0,
        "a SIGKILLed run leaves shared memory behind"
    );
    // The next launch removes them and runs normally.
    let out = launch(
        &["launch", "--duration", "1"],
        &d.path().join("second"),
        Duration::from_secs(60),
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(String::from_utf8_lossy(&out.stderr).contains("leftovers of earlier runs"));
    assert_eq!(leftovers(), 0, "leftovers of the killed run removed");
    assert_clean(&report(&d.path().join("second")));
}

#[test]
fn a_period_shorter_than_the_measured_execution_time_is_refused_and_nothing_is_left() {
    let d = TmpDir::new("tooshort");
    let mut text = paper_toml();
    // A 0.1 us cycle (the shortest `step` allowed): no task of this graph steps that fast.
    text = text
        .replace("step = 0.001 ", "step = 0.0000001 ")
        .replace("duration = 20.0", "duration = 0.01");
    let mut fixed = String::new();
    for line in text.lines() {
        if line.starts_with("phase_us") || line.starts_with("stagger_us") {
            fixed += &format!("{} = 0.0\n", line.split('=').next().unwrap().trim());
        } else {
            fixed += line;
            fixed.push('\n');
        }
    }
    let cfg = d.path().join("short.toml");
    std::fs::write(&cfg, fixed).unwrap();
    let out_dir = d.path().join("out");
    let out = bin()
        .args(["launch", "--config"])
        .arg(&cfg)
        .arg("--out")
        .arg(&out_dir)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(
        err.contains("`step`") && err.contains("measured execution time") && err.contains("0.1 us"),
        "{err}"
    );
    assert!(!err.contains("panicked"));
    assert!(!out_dir.exists(), "nothing started, nothing left");
}

#[test]
fn a_task_slow_to_start_delays_t0_instead_of_starting_late() {
    let _graph = graph_slot();
    // controller.2 needs 1.5 s more to get ready. With a fixed start-up allowance (880 ms
    // for 12 tasks, before the start gate) it began 0.6 s past T0 and the barrier broke.
    let d = TmpDir::new("slowstart");
    let cfg = paper_with(
        d.path(),
        "slow",
        "[faults]\nslow_start_task = \"controller.2\"\nslow_start_ms = 1500\n",
    );
    let run = d.path().join("run");
    let out = launch(
        &[
            "launch",
            "--config",
            cfg.to_str().unwrap(),
            "--duration",
            "2",
        ],
        &run,
        Duration::from_secs(60),
    );
    let r = report_of_success(&out, &run);
    assert_eq!(r.outcome, "completed");
    let startup = r.startup_s.unwrap();
    assert!(startup >= 1.5, "start-up took {startup} s");
    for t in &r.tasks {
        let ready = t.run.as_ref().and_then(|x| x.ready_s).unwrap();
        assert!(ready < 0.0, "{} ready {ready} s after T0", t.name);
    }
    assert_barrier(&r);
    assert_clean(&r);
}

#[test]
fn a_task_never_ready_fails_the_run_naming_it_and_leaves_nothing() {
    // It starts a real-time graph too: twelve tasks get ready (mlockall, SCHED_FIFO) and
    // wait at the gate. Beside it, the short launch's controllers lost ~100 releases in 3
    // of about 6 suite runs (suspected cause, not proven); with the slot, 0 of 2.
    let _graph = graph_slot();
    let d = TmpDir::new("neverready");
    let cfg = paper_with(
        d.path(),
        "never",
        "[faults]\nslow_start_task = \"observer.3\"\nslow_start_ms = 5000\n",
    );
    let text = std::fs::read_to_string(&cfg).unwrap();
    std::fs::write(
        &cfg,
        text.replace("startup_timeout_s = 30.0", "startup_timeout_s = 0.5"),
    )
    .unwrap();
    let start = Instant::now();
    let out = launch(
        &["launch", "--config", cfg.to_str().unwrap()],
        &d.path().join("run"),
        Duration::from_secs(60),
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("not ready")
            && stderr.contains("graph.startup_timeout_s = 0.5 s")
            && stderr.contains("observer.3"),
        "{stderr}"
    );
    // The waiting tasks are let go at once; only the sleeping one needs SIGKILL.
    assert!(
        start.elapsed() < Duration::from_secs(10),
        "{:?}",
        start.elapsed()
    );
    let r = report(&d.path().join("run"));
    assert!(r.outcome.contains("not ready"), "{}", r.outcome);
    assert_clean(&r);
}
