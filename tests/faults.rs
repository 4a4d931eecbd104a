//! Process faults against the real binary and the real process graph: killed, stopped and
//! numerically broken tasks.

mod common;

use std::time::{Duration, Instant};

use common::*;

fn killed_and_restarted(task: &str) {
    let _graph = graph_slot();
    let d = TmpDir::new(&format!("kill-{task}"));
    let l = Launch::start(&["launch", "--duration", "6"], d.path());
    let pid = task_pid(l.pid(), task);
    std::thread::sleep(Duration::from_millis(2500));
    signal(pid, libc::SIGKILL);
    let out = l.wait(Duration::from_secs(60));
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let r = report(d.path());
    assert_eq!(r.outcome, "completed");
    // Its own outage, one; other tasks may have been reported frozen by a stall of the
    // machine (60 cycles), which is no failure.
    let all = &r.outages;
    let outages: Vec<_> = all.iter().filter(|o| o.task == task).collect();
    assert_eq!(outages.len(), 1, "{all:?}");
    assert!(
        all.iter()
            .all(|o| o.task == task || o.cause.contains("frozen")),
        "{all:?}"
    );
    let o = outages[0];
    assert!(o.cause.contains("signal 9"));
    let (noticed, restarted, recovered) =
        (o.noticed_s, o.restarted_s.unwrap(), o.recovered_s.unwrap());
    // The kill lands 2.5 s after the launch started, which is 1-2 s into the run when
    // a loaded machine takes that long to start the graph: only the order is asserted.
    assert!(
        noticed > 0.0 && noticed <= restarted && restarted <= recovered && recovered < 6.0,
        "{o:?}"
    );
    let row = r.task(task).unwrap();
    let t = row.run.as_ref().unwrap();
    assert_eq!(t.restarts, 1);
    assert!(t.resumed, "the replacement resumed from the saved state");
    assert_ne!(
        row.pid as i64, pid as i64,
        "the report names the replacement"
    );
    // The plant held the vessel safe meanwhile, and the formation stayed inside its bounds.
    if task.starts_with("controller") {
        assert!(r.failsafe_engagements.unwrap() >= 1);
    }
    let true_ratio = r.true_constraint_ratio.unwrap();
    assert!(true_ratio < 1.0, "{true_ratio}");
    assert!(r.failsafe_constraint_ratio.unwrap() < 1.0);
    assert_clean(&r);
}

#[test]
fn a_killed_controller_is_restarted_from_its_state_while_the_plant_holds_its_vessel_safe() {
    killed_and_restarted("controller.2");
}

#[test]
fn a_killed_observer_is_restarted_from_its_state() {
    killed_and_restarted("observer.1");
}

#[test]
fn a_stopped_controller_is_reported_and_rejoins_after_sigcont() {
    let _graph = graph_slot();
    let d = TmpDir::new("sigstop");
    let l = Launch::start(&["launch", "--duration", "7"], d.path());
    let pid = task_pid(l.pid(), "controller.1");
    std::thread::sleep(Duration::from_millis(2000));
    signal(pid, libc::SIGSTOP);
    std::thread::sleep(Duration::from_millis(2500)); // past the 1 s watchdog
    signal(pid, libc::SIGCONT);
    let out = l.wait(Duration::from_secs(60));
    let err = String::from_utf8_lossy(&out.stderr);
    let r = report(d.path());
    // 2.5 s without its controller, under the plant's fail-safe, vessel 1 drifts out of
    // its bounds: the processes all did their job, but the run did not hold its barrier,
    // and says so (exit 1), unless the drift stayed inside (then it completed).
    match r.outcome.as_str() {
        "constraint_violated" => {
            assert_eq!(out.status.code(), Some(1), "{err}");
            let v = r.verdict.as_deref().unwrap();
            assert!(v.contains("max |z|/bound"), "{v}");
        }
        "completed" => assert!(out.status.success(), "{err}"),
        o => panic!("outcome {o}: {err}"),
    }
    let o = r
        .outages
        .iter()
        .find(|o| o.task == "controller.1")
        .expect("outage recorded");
    assert!(o.cause.contains("stopped publishing"), "{o:?}");
    assert!(o.recovered_s.unwrap() > o.noticed_s);
    assert!(
        r.failsafe_engagements.unwrap() >= 1,
        "the plant applied the fail-safe"
    );
    let t = r.task("controller.1").and_then(|t| t.run.as_ref()).unwrap();
    assert_eq!(t.restarts, 0);
    assert!(t.completed, "it rejoined and ran to the end");
    assert_clean(&r);
}

#[test]
fn a_second_controller_started_by_hand_is_refused_and_the_run_is_unaffected() {
    let _graph = graph_slot();
    let d = TmpDir::new("intruder");
    let l = Launch::start(&["launch", "--duration", "5"], d.path());
    let pid = task_pid(l.pid(), "controller.0");
    std::thread::sleep(Duration::from_millis(1500));
    // The same command line as the real controller.0 (the run's prefix and root are in
    // it), joining the running graph as a restarted task would.
    let mut args: Vec<String> = flotilla_runtime::procfs::args(pid as u32)
        .expect("the controller's arguments")
        .into_iter()
        .skip(1)
        .collect();
    if !args.iter().any(|a| a == "--join") {
        args.push("--join".into());
    }
    // The run's prefix and root are not on the command line (`ps` shows it to every
    // user) but in the environment, which only this user can read: take them from there.
    let environ = std::fs::read(format!("/proc/{pid}/environ")).unwrap();
    let env: Vec<(String, String)> = environ
        .split(|b| *b == 0)
        .filter_map(|kv| {
            let kv = String::from_utf8_lossy(kv);
            let (k, v) = kv.split_once('=')?;
            k.starts_with("FLOTILLA_RUN_")
                .then(|| (k.to_string(), v.to_string()))
        })
        .collect();
    assert_eq!(env.len(), 2, "prefix and root in the environment: {env:?}");
    for (_, v) in &env {
        assert!(
            !args.iter().any(|a| a.contains(v.as_str())),
            "{v} is on the command line: {args:?}"
        );
    }
    let mut intruder = bin()
        .args(&args)
        .envs(env)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let started = Instant::now();
    while intruder.try_wait().unwrap().is_none() {
        if started.elapsed() > Duration::from_secs(20) {
            let _ = intruder.kill();
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let iout = intruder.wait_with_output().unwrap();
    let ierr = String::from_utf8_lossy(&iout.stderr);
    assert!(!iout.status.success(), "the intruder ran: {ierr}");
    // Not started by the run's launcher: refused before it opens a port (had it been,
    // the topic's one-publisher limit would refuse it: runtime/tests/transport.rs).
    assert!(
        ierr.contains("a task joins only a run whose launcher started it"),
        "refused as foreign: {ierr}"
    );
    assert!(
        started.elapsed() < Duration::from_secs(10),
        "refused at once, not after running"
    );
    let out = l.wait(Duration::from_secs(60));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    let r = report(d.path());
    assert_eq!(r.outcome, "completed", "{err}");
    let t = r.task("controller.0").unwrap();
    assert_eq!(
        t.pid as u64, pid as u64,
        "the real controller's result: {t:?}"
    );
    assert!(t.run.as_ref().unwrap().completed);
    assert_clean(&r);
}

#[test]
fn a_frozen_sensor_engages_the_fail_safe_although_the_controllers_keep_publishing() {
    frozen_upstream_engages_the_fail_safe("sensor");
}

#[test]
fn a_frozen_observer_engages_its_vessels_fail_safe() {
    // The controller's command carries the oldest sample time of its inputs: the
    // frozen observer's.
    frozen_upstream_engages_the_fail_safe("observer.2");
}

fn frozen_upstream_engages_the_fail_safe(task: &str) {
    let _graph = graph_slot();
    let d = TmpDir::new(&format!("{task}-stop"));
    let l = Launch::start(&["launch", "--duration", "6"], d.path());
    let pid = task_pid(l.pid(), task);
    std::thread::sleep(Duration::from_millis(2500));
    // Shorter than the watchdog (1 s + 0.5 s): the controllers go on publishing, from the
    // frozen sensor's last block; their commands must not pass for fresh.
    signal(pid, libc::SIGSTOP);
    std::thread::sleep(Duration::from_millis(1000));
    signal(pid, libc::SIGCONT);
    let out = l.wait(Duration::from_secs(60));
    let err = String::from_utf8_lossy(&out.stderr);
    let r = report(d.path());
    let stale = r.commands_from_stale_data.unwrap();
    assert!(stale > 0, "commands from stale data: {stale}; {err}");
    let engaged = r.failsafe_engagements.unwrap();
    assert!(engaged >= 1, "the plant applied the fail-safe: {engaged}");
    // The launcher saw the freeze (100 cycles), long before its 1.5-s watchdog, and the
    // sensor's return.
    let o = r
        .outages
        .iter()
        .find(|o| o.task == task)
        .unwrap_or_else(|| panic!("an outage of {task}: {:?}", r.outages));
    assert!(o.cause.contains("frozen or stalled"), "{o:?}");
    let (noticed, back) = (o.noticed_s, o.recovered_s.unwrap());
    assert!(back > noticed && back - noticed < 1.0, "{o:?}");
    // The outcome says whether the barrier held through it.
    match r.outcome.as_str() {
        "constraint_violated" => assert_eq!(out.status.code(), Some(1), "{err}"),
        "completed" => assert!(out.status.success(), "{err}"),
        o => panic!("outcome {o}: {err}"),
    }
    assert_clean(&r);
}

#[test]
fn a_frozen_machine_is_measured_and_the_barrier_rides_out_a_150_ms_freeze() {
    let _graph = graph_slot();
    // Every task stopped at once for 150 ms, as a stalled VM would: the plant then
    // integrates the whole gap (the vessels drift under the fail-safe), and the graph
    // catches up.
    let d = TmpDir::new("freeze");
    let l = Launch::start(&["launch", "--duration", "4", "--scenario", "4"], d.path());
    // About 1.6 s into the run.
    freeze_graph(
        l.pid(),
        5,
        Duration::from_millis(2500),
        Duration::from_millis(150),
    );
    let r = report_of_success(&l.wait(Duration::from_secs(60)), d.path());
    assert_eq!(r.outcome, "completed");
    let late = worst_lateness_ns(&r);
    assert!(late >= 150_000_000, "the freeze is measured: {late} ns");
    assert!(
        r.failsafe_engagements.unwrap() >= 1,
        "150 ms without commands is past stale_after: {}",
        timing_summary(&r)
    );
    assert_barrier(&r);
    assert_clean(&r);
}

#[test]
fn a_killed_plant_or_sensor_stops_the_whole_graph_with_a_clear_error() {
    let _graph = graph_slot();
    for task in ["plant", "sensor"] {
        let d = TmpDir::new(&format!("kill-{task}"));
        let l = Launch::start(&["launch", "--duration", "30"], d.path());
        let pid = task_pid(l.pid(), task);
        std::thread::sleep(Duration::from_millis(2000));
        let killed = Instant::now();
        signal(pid, libc::SIGKILL);
        let out = l.wait(Duration::from_secs(30));
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{err}");
        assert!(
            err.contains(&format!("task {task} was killed by signal 9")),
            "{err}"
        );
        assert!(killed.elapsed() < Duration::from_secs(20));
        let r = report(d.path());
        assert!(r.outcome.starts_with("failed"), "{}", r.outcome);
        assert!(r.teardown_ms < 1000.0);
        assert_clean(&r);
    }
}

#[test]
fn a_non_finite_value_is_held_safe_flagged_and_named_in_the_report() {
    let _graph = graph_slot();
    let d = TmpDir::new("nan");
    let cfg = paper_with(
        d.path(),
        "nan",
        "[faults]\nnan_task = \"controller.1\"\nnan_at_s = 1.5\n",
    );
    let out = launch(
        &[
            "launch",
            "--config",
            cfg.to_str().unwrap(),
            "--duration",
            "3",
        ],
        &d.path().join("run"),
        Duration::from_secs(60),
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let r = report(&d.path().join("run"));
    let t = r.task("controller.1").and_then(|t| t.run.as_ref()).unwrap();
    let faults = &t.faults;
    assert_eq!(faults.len(), 1, "{faults:?}");
    let (at, cause) = (faults[0].0, faults[0].1.as_str());
    assert!((1.5..1.6).contains(&at), "at {at}");
    assert!(
        cause.contains("non-finite") && cause.contains("held the last safe command"),
        "{cause}"
    );
    // Nothing else broke: every other task has no fault and the constraint held.
    assert!(r
        .tasks
        .iter()
        .filter(|t| t.name != "controller.1")
        .all(|t| t.run.as_ref().unwrap().faults.is_empty()));
    let m = r.metrics.as_ref().unwrap();
    assert!(m.constraint_ratio < 1.0);
    // The faulty sample, if the plant took it (a later command may overwrite it first on a
    // loaded machine), is left out of the metrics and counted: once per plant cycle that
    // held it, so more than once when the next command was late (seen under load; 20 is
    // far above what a controller that keeps publishing gives). Only vessel 1 has any.
    assert!(m.invalid_samples <= 20);
    for (i, v) in r.vessels.as_ref().unwrap().iter().enumerate() {
        if i != 1 {
            assert_eq!(v.invalid_samples, 0, "vessel {i}");
        }
    }
    assert!(m.iae.x.is_finite());
    assert_clean(&r);
}

#[test]
fn injected_delays_and_stalls_show_in_the_latency_and_the_miss_counts() {
    let _graph = graph_slot();
    let d = TmpDir::new("inject");
    let base = paper_toml();
    let cfg = d.path().join("inject.toml");
    std::fs::write(&cfg, format!("{base}\n[inject]\ntasks = [\"controller\"]\ntransport_delay_cycles = 5\nstall_prob = 0.005\nstall_cycles = 10\nseed = 7\n")).unwrap();
    let out = launch(
        &[
            "launch",
            "--config",
            cfg.to_str().unwrap(),
            "--duration",
            "3",
        ],
        &d.path().join("run"),
        Duration::from_secs(60),
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let r = report(&d.path().join("run"));
    // Five cycles of transport delay: the sample-to-application latency exceeds 5 periods.
    let latency = r.latency_ns.unwrap();
    assert!(latency.p50 > 5_000_000, "{latency:?}");
    // Stalls of 10 cycles in every controller are counted, not hidden.
    for t in r.tasks.iter().filter(|t| t.name.starts_with("controller")) {
        assert!(t.run.as_ref().unwrap().deadline_misses > 0, "{}", t.name);
    }
    assert_clean(&r);
    // A misspelt task is refused before anything starts.
    std::fs::write(
        &cfg,
        format!("{base}\n[inject]\ntasks = [\"controler.1\"]\n"),
    )
    .unwrap();
    let out = bin()
        .args(["launch", "--config"])
        .arg(&cfg)
        .arg("--out")
        .arg(d.path().join("bad"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("inject.tasks[0]") && err.contains("controler.1"),
        "{err}"
    );
}

/// Unmounts a test's tmpfs (lazily, so that nothing left open keeps it).
struct Mounted(std::path::PathBuf);

impl Drop for Mounted {
    fn drop(&mut self) {
        let _ = std::process::Command::new("umount")
            .arg("-l")
            .arg(&self.0)
            .status();
    }
}

#[test]
fn a_full_disk_still_leaves_a_report_that_says_what_failed() {
    // A run folder on a 400-KiB tmpfs: the run's files fill it within a second.
    // SAFETY: geteuid has no preconditions and cannot fail.
    if unsafe { libc::geteuid() } != 0 {
        eprintln!("skipped: mounting a small tmpfs needs root");
        return;
    }
    let _graph = graph_slot();
    let d = TmpDir::new("diskfull");
    let mnt = d.path().join("mnt");
    std::fs::create_dir_all(&mnt).unwrap();
    let mounted = std::process::Command::new("mount")
        .args(["-t", "tmpfs", "-o", "size=400k", "tmpfs"])
        .arg(&mnt)
        .status()
        .unwrap();
    assert!(mounted.success(), "mount a tmpfs at {}", mnt.display());
    let _m = Mounted(mnt.clone());
    let out_dir = mnt.join("run");
    let out = launch(
        &["launch", "--duration", "3"],
        &out_dir,
        Duration::from_secs(60),
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    let text = std::fs::read(out_dir.join("report.json")).expect("a report.json");
    let r: serde_json::Value = serde_json::from_slice(&text).expect("a parseable report");
    let outcome = r["outcome"].as_str().unwrap();
    assert!(outcome.starts_with("failed"), "{outcome}");
    assert!(
        err.contains("No space left on device") || outcome.contains("No space left on device"),
        "says why: {err} / {outcome}"
    );
    // Nothing of the run is left in /dev/shm or the run's root.
    let prefix = r["run"]["prefix"].as_str().unwrap();
    let left: Vec<_> = std::fs::read_dir("/dev/shm")
        .unwrap()
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().starts_with(prefix))
        .collect();
    assert!(left.is_empty(), "{left:?}");
}
