//! The lockstep executor: the full process graph over iceoryx2 at logical time must give
//! exactly the in-process result, and must never hang.

mod common;

use std::time::{Duration, Instant};

use common::*;

fn trajectories_equal(args: &[&str], name: &str) -> RunReport {
    // A lockstep graph pinned to cpu 0 at SCHED_FIFO: beside it, the timed stop of the
    // killed-controller tests was missed (reproduced), so it holds the graph slot too.
    let _graph = graph_slot();
    let (a, b) = (
        TmpDir::new(&format!("{name}-ls")),
        TmpDir::new(&format!("{name}-ip")),
    );
    let mut la = vec!["launch", "--mode", "lockstep", "--record-every", "1"];
    la.extend_from_slice(args);
    let out = launch(&la, a.path(), Duration::from_secs(120));
    assert!(
        out.status.success(),
        "{name}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let mut sa = vec!["sim", "--record-every", "1"];
    sa.extend_from_slice(args);
    let out = bin().args(&sa).arg("--out").arg(b.path()).output().unwrap();
    assert!(
        out.status.success(),
        "{name}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let ta = std::fs::read(a.path().join("trajectory.csv")).unwrap();
    let tb = std::fs::read(b.path().join("trajectory.csv")).unwrap();
    assert!(ta.len() > 1000);
    assert!(
        ta == tb,
        "{name}: lockstep trajectory differs from the in-process one"
    );
    let r = report(a.path());
    assert_eq!(r.mode, "lockstep");
    assert_eq!(r.tasks.len(), 13);
    assert_eq!(r.metrics.as_ref(), Some(&r.timing_vs_convergence.inprocess));
    // The determinism fingerprint: every published block, equal across the executors.
    let sim = flotilla::report::Summary::read(b.path()).unwrap();
    let digest = r.output_digest.as_deref().expect("a lockstep digest");
    assert_eq!(digest.len(), 16);
    assert_eq!(digest, sim.output_digest, "{name}: lockstep digest");
    assert_eq!(digest, r.inprocess_output_digest);
    assert_clean(&r);
    r
}

/// The report's wake-up kind as the configuration spells it.
fn wake(r: &RunReport) -> String {
    serde_json::to_value(r.lockstep_wake)
        .unwrap()
        .as_str()
        .unwrap_or("none")
        .to_string()
}

#[test]
fn lockstep_equals_in_process_for_the_paper_configuration() {
    let r = trajectories_equal(&[], "paper");
    assert_eq!(wake(&r), "futex", "the default wake-up kind");
    // The placement: the chain (every task but the recorder) on graph.lockstep_cpu = 0,
    // the recorder, a drain task, off it when the machine has another cpu, and there at
    // the lowest SCHED_FIFO priority when the chain got SCHED_FIFO (nothing else on that
    // cpu may starve what the chain waits for).
    let chain_fifo = r
        .tasks
        .iter()
        .filter(|t| t.name != "recorder")
        .all(|t| t.run.as_ref().unwrap().policy == "SCHED_FIFO");
    for t in &r.tasks {
        let run = t.run.as_ref().unwrap();
        assert!(run.rt.affinity_granted, "{}: {:?}", t.name, run.rt);
        if t.name == "recorder" {
            if flotilla_runtime::rt::allowed_cpus().len() > 1 {
                assert!(run.cpu.is_some_and(|c| c != 0), "recorder on {:?}", run.cpu);
                let want = if chain_fifo {
                    "SCHED_FIFO"
                } else {
                    "SCHED_OTHER"
                };
                assert_eq!(run.policy, want, "{:?}", run.rt);
            } else {
                assert_eq!(run.policy, "SCHED_OTHER");
            }
        } else {
            assert_eq!(run.cpu, Some(0), "{}", t.name);
        }
    }
    // The launcher's threads, kept off the chain's cpu while the tasks ran (report.json
    // `launcher_cpus`), where the machine has another cpu.
    if flotilla_runtime::rt::allowed_cpus().len() > 1 {
        let side = r.launcher_cpus.as_ref().expect("report.json launcher_cpus");
        assert!(!side.is_empty() && !side.contains(&0), "{side:?}");
    }
    // The start gate: T0 once every task was ready, so the report has the start-up time.
    assert!(r.startup_s.is_some_and(|s| s > 0.0), "{:?}", r.startup_s);
}

#[test]
fn lockstep_with_iceoryx2_datagram_events_equals_in_process() {
    equals_in_process_with_wake("iceoryx2");
}

/// A 2-s lockstep run with `graph.lockstep_wake = kind` equals `sim` and says its kind.
fn equals_in_process_with_wake(kind: &str) {
    let d = TmpDir::new(&format!("{kind}-cfg"));
    let cfg = wake_config(&d, kind);
    let r = trajectories_equal(
        &["--config", cfg.to_str().unwrap(), "--duration", "2"],
        kind,
    );
    assert_eq!(wake(&r), kind);
}

/// The paper configuration with `graph.lockstep_wake = kind`, written into `d`.
fn wake_config(d: &TmpDir, kind: &str) -> std::path::PathBuf {
    let cfg = d.path().join(format!("{kind}.toml"));
    let toml = paper_toml().replace(
        "lockstep_wake = \"futex\"",
        &format!("lockstep_wake = \"{kind}\""),
    );
    assert!(toml.contains(&format!("lockstep_wake = \"{kind}\"")));
    std::fs::write(&cfg, toml).unwrap();
    cfg
}

#[test]
fn lockstep_with_semaphore_events_equals_in_process_and_leaves_nothing() {
    equals_in_process_with_wake("semaphore");
}

/// Issue 15's options (anti-windup, rate limit, tangent heading, the recovery policy)
/// depend on the tasks' inputs only: lockstep stays bit-equal to in-process with them on.
#[test]
fn lockstep_equals_in_process_with_saturation_heading_and_recovery_options_on() {
    let d = TmpDir::new("i15-cfg");
    let cfg = d.path().join("i15.toml");
    let toml = paper_toml()
        .replace(
            "formation_heading = \"leader\"",
            "formation_heading = \"tangent\"",
        )
        .replace("anti_windup = \"off\"", "anti_windup = \"conditional\"")
        .replace(
            "rate_limit = [0.0, 0.0, 0.0]",
            "rate_limit = [20000.0, 20000.0, 5000.0]",
        )
        .replace("enabled = false\ngap_steps", "enabled = true\ngap_steps");
    for on in [
        "anti_windup = \"conditional\"",
        "rate_limit = [20000.0",
        "enabled = true\ngap_steps",
    ] {
        assert!(toml.contains(on), "{on}");
    }
    assert!(toml.contains("formation_heading = \"tangent\""));
    std::fs::write(&cfg, toml).unwrap();
    trajectories_equal(
        &["--config", cfg.to_str().unwrap(), "--duration", "2"],
        "i15",
    );
}

#[test]
fn lockstep_equals_in_process_for_every_scenario_and_disturbance() {
    for s in ["1", "2", "3", "4"] {
        for d in ["none", "eq73", "eq74"] {
            trajectories_equal(
                &["--scenario", s, "--disturbance", d, "--duration", "1.5"],
                &format!("s{s}-{d}"),
            );
        }
    }
}

#[test]
fn a_lockstep_process_that_dies_ends_the_run_within_a_second_without_orphans() {
    killed_controller_ends_the_run(None);
}

#[test]
fn with_semaphore_events_a_dead_process_still_ends_the_run_within_a_second() {
    // Its listeners block without a timeout; their ticker threads must still let them see
    // the stop.
    let c = TmpDir::new("sem-kill-cfg");
    killed_controller_ends_the_run(Some(&wake_config(&c, "semaphore")));
}

fn killed_controller_ends_the_run(config: Option<&std::path::Path>) {
    // Its one-second stop is timed: beside another graph on the same cpu it was not
    // met (reproduced beside the paper's lockstep run), so it holds the graph slot.
    let _graph = graph_slot();
    let d = TmpDir::new("ls-kill");
    let mut args = vec!["launch", "--mode", "lockstep", "--duration", "600"];
    if let Some(c) = config {
        args.extend(["--config", c.to_str().unwrap()]);
    }
    let l = Launch::start(&args, d.path());
    // Wait for the graph to run, then kill one controller.
    let start = Instant::now();
    let victim = loop {
        assert!(
            start.elapsed() < Duration::from_secs(20),
            "graph did not start"
        );
        std::thread::sleep(Duration::from_millis(100));
        if let Some(&pid) = processes(Some(l.pid()), "task --name controller.2 ").first() {
            break pid;
        }
    };
    std::thread::sleep(Duration::from_millis(1500));
    let killed = Instant::now();
    unsafe {
        libc::kill(victim, libc::SIGKILL);
    }
    let out = l.wait(Duration::from_secs(30));
    let noticed = killed.elapsed();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("controller.2") && err.contains("signal 9"),
        "clear error: {err}"
    );
    let r = report(d.path());
    assert!(r.outcome.contains("controller.2"));
    assert!(r.teardown_ms < 1000.0, "others stopped within a second");
    assert!(
        noticed < Duration::from_secs(15),
        "run ended (with report) {noticed:?} after the kill"
    );
    assert_clean(&r);
}

#[test]
fn the_built_in_configuration_runs_under_a_one_cpu_affinity_mask() {
    // One graph at a time in this binary (a lockstep chain holds cpu 0 while it runs).
    let _graph = graph_slot();
    // As under `taskset -c <last>` or in a one-cpu cpuset: the built-in configuration names
    // cpu 1, and must neither be refused nor panic (it used to count the mask's cpus).
    use std::os::unix::process::CommandExt;
    let last = flotilla_runtime::rt::cpu_count() - 1;
    let restrict = move || {
        // SAFETY: plain sched_setaffinity on the child between fork and exec, with a
        // cpu_set_t built on the stack.
        unsafe {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            libc::CPU_SET(last, &mut set);
            if libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) != 0 {
                return Err(std::io::Error::last_os_error());
            }
        }
        Ok(())
    };
    let d = TmpDir::new("one-cpu");
    for args in [
        vec!["sim", "--duration", "0.5"],
        vec!["launch", "--mode", "lockstep", "--duration", "0.5"],
    ] {
        let out_dir = d.path().join(args[0]);
        let mut cmd = bin();
        cmd.args(&args).arg("--out").arg(&out_dir);
        // SAFETY: the closure only makes an async-signal-safe system call.
        unsafe { cmd.pre_exec(restrict) };
        let out = cmd.output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success(), "{args:?} under one cpu: {err}");
        assert!(!err.contains("panicked"), "{args:?}: {err}");
        if args[0] == "launch" {
            let r = report(&out_dir);
            assert_eq!(r.outcome, "completed");
            assert_clean(&r);
        }
    }
}

#[test]
fn an_unprivileged_user_runs_the_graph_with_warnings_and_a_folder_of_its_own() {
    // One graph at a time in this binary (a lockstep chain holds cpu 0 while it runs).
    let _graph = graph_slot();
    // Runs of different users must not share the iceoryx2 root folder (a root-owned
    // /tmp/flotilla made every other user's run fail), and without privileges the tasks fall
    // back to SCHED_OTHER with warnings in the report.
    use std::os::unix::fs::PermissionsExt;
    use std::os::unix::process::CommandExt;
    if unsafe { libc::geteuid() } != 0 {
        eprintln!("skipped: needs root to switch to an unprivileged user");
        return;
    }
    const NOBODY: u32 = 65534;
    let d = TmpDir::new("nobody");
    std::fs::set_permissions(d.path(), std::fs::Permissions::from_mode(0o777)).unwrap();
    let out_dir = d.path().join("run");
    let mut cmd = bin();
    cmd.args(["launch", "--mode", "lockstep", "--duration", "0.5", "--out"])
        .arg(&out_dir)
        .current_dir(d.path());
    // SAFETY: only async-signal-safe system calls between fork and exec.
    unsafe {
        cmd.pre_exec(|| {
            if libc::setgroups(0, std::ptr::null()) != 0
                || libc::setgid(NOBODY) != 0
                || libc::setuid(NOBODY) != 0
            {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
    let out = cmd.output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "as nobody: {err}");
    let r = report(&out_dir);
    assert_eq!(r.outcome, "completed");
    let root = &r.run.root;
    assert!(
        root.starts_with(&format!("/tmp/flotilla-{NOBODY}/")),
        "{root}"
    );
    let t = r.tasks[0].run.as_ref().unwrap();
    assert!(!t.rt.fifo_granted, "{t:?}");
    assert!(!t.rt.warnings.is_empty(), "the fallback is reported: {t:?}");
    assert_clean(&r);
}

#[test]
fn a_cpu_the_machine_lacks_leaves_the_task_unpinned_with_a_warning() {
    // One graph at a time in this binary: a lockstep chain holds cpu 0 at SCHED_FIFO
    // while it runs, and a real-time graph beside it misses its deadlines (CI: the
    // real-time run below broke its barrier beside the lockstep runs).
    let _graph = graph_slot();
    // (Real time: lockstep pins every task to graph.lockstep_cpu instead.)
    let d = TmpDir::new("cpu-lacking");
    let cpu = flotilla_runtime::rt::cpu_count() + 62;
    let cfg = d.path().join("cpu.toml");
    // The observers' section (the only kind staggered by 40 us).
    let toml = paper_toml().replace(
        "stagger_us = 40.0\ncpu = \"auto\"",
        &format!("stagger_us = 40.0\ncpu = {cpu}"),
    );
    assert!(toml.contains(&format!("cpu = {cpu}")));
    std::fs::write(&cfg, toml).unwrap();
    let out_dir = d.path().join("run");
    let out = launch(
        &[
            "launch",
            "--config",
            cfg.to_str().unwrap(),
            "--duration",
            "0.5",
        ],
        &out_dir,
        Duration::from_secs(60),
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    let r = report(&out_dir);
    assert_eq!(r.outcome, "completed");
    for t in &r.tasks {
        let observer = t.name.starts_with("observer.");
        // The recorder (a drain task) asks for no cpu at all.
        let pinned = !observer && t.name != "recorder";
        let x = t.run.as_ref().unwrap();
        assert_eq!(x.rt.affinity_granted, pinned, "{t:?}");
        if observer {
            let w = x.rt.warnings.join("; ");
            assert!(w.contains(&format!("cpu pinning to {cpu} refused")), "{w}");
        }
    }
    assert_clean(&r);
}

#[test]
fn a_one_step_lockstep_run_is_refused_and_two_steps_equal_in_process() {
    let d = TmpDir::new("one-step");
    let out = bin()
        .args([
            "launch",
            "--mode",
            "lockstep",
            "--duration",
            "0.001",
            "--out",
        ])
        .arg(d.path().join("run"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("`duration`") && err.contains("at least 2 steps"),
        "{err}"
    );
    assert!(
        !d.path().join("run").join("tasks").exists(),
        "no process ran"
    );
    trajectories_equal(&["--duration", "0.002"], "two-steps");
}

/// The process graph's plant integrates the true vessels of `[plant]` (a lockstep run
/// equals the in-process one of the same file, and differs from the nominal run).
#[test]
fn lockstep_integrates_the_true_plant_as_in_process() {
    let d = TmpDir::new("plant-cfg");
    let cfg = paper_with(
        d.path(),
        "plant",
        "[plant]\nmass_scale = 1.3\n[[plant.vessels]]\nindex = 2\ndamping_scale = 0.6\n",
    );
    let r = trajectories_equal(
        &["--config", cfg.to_str().unwrap(), "--duration", "2"],
        "plant",
    );
    let nominal = TmpDir::new("plant-nominal");
    let out = bin()
        .args(["sim", "--duration", "2", "--record-every", "1", "--out"])
        .arg(nominal.path())
        .output()
        .unwrap();
    assert!(out.status.success());
    let sim = flotilla::report::Summary::read(nominal.path()).unwrap();
    assert_ne!(r.output_digest.as_deref(), Some(sim.output_digest.as_str()));
}
