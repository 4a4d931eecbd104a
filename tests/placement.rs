//! The automatic placement and the schedulability check (issue 17, goal 3) on the real
//! process graph: a graph the check cannot schedule is refused before anything starts
//! (exit 2, one line with the figures, nothing left in /dev/shm), and the placement a
//! launch chose is the one its tasks ran with.

mod common;

use std::path::Path;
use std::time::Duration;

use common::*;

/// The paper's configuration with each task's per-cycle runtime cost estimated at
/// `overhead_us` and the check set to `check`.
fn config(d: &TmpDir, name: &str, overhead_us: f64, check: &str) -> std::path::PathBuf {
    let toml = paper_toml()
        .replace(
            "cycle_overhead_us = 28.0",
            &format!("cycle_overhead_us = {overhead_us:.1}"),
        )
        .replace(
            "schedulability = \"refuse\"",
            &format!("schedulability = \"{check}\""),
        );
    assert!(toml.contains(&format!("cycle_overhead_us = {overhead_us:.1}")));
    assert!(toml.contains(&format!("schedulability = \"{check}\"")));
    let path = d.path().join(format!("{name}.toml"));
    std::fs::write(&path, toml).unwrap();
    path
}

/// What the launcher with pid `pid` left in /dev/shm and the runs folder.
fn leftovers(pid: u32) -> Vec<String> {
    let shm = format!("flfl-{pid:x}-");
    let root = format!("fl-{pid:x}-");
    let mut v: Vec<String> = std::fs::read_dir("/dev/shm")
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with(&shm))
        .collect();
    if let Ok(rd) = std::fs::read_dir(flotilla_runtime::run::runs_dir()) {
        v.extend(
            rd.flatten()
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .filter(|n| n.starts_with(&root)),
        );
    }
    v
}

#[test]
fn a_graph_the_check_cannot_schedule_is_refused_with_the_figures_and_nothing_started() {
    let d = TmpDir::new("place-refused");
    // 12 real-time tasks of at least 900 us each per 1-ms period on the machine's cpus.
    let cfg = config(&d, "heavy", 900.0, "refuse");
    let run = d.path().join("run");
    let l = Launch::start(&["launch", "--config", cfg.to_str().unwrap()], &run);
    let pid = l.pid();
    let o = l.wait(Duration::from_secs(60));
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    let line = err
        .lines()
        .find(|l| l.contains("schedulability"))
        .unwrap_or_else(|| panic!("no refusal line: {err}"));
    for want in [
        "not schedulable",
        "cpu 0:",
        "tasks, utilization",
        "Liu-Layland bound",
        "response-time analysis fails",
        "misses its 1000-us deadline",
        // The estimate's source, with the per-cycle cost it used.
        "900.0 us per cycle",
    ] {
        assert!(line.contains(want), "{line} lacks {want:?}");
    }
    assert!(
        !Path::new(&run).join("report.json").exists(),
        "it ran: {err}"
    );
    assert!(processes(Some(pid), "task --name").is_empty());
    let left = leftovers(pid);
    assert!(left.is_empty(), "left behind: {left:?}");
}

#[test]
fn the_placement_chosen_is_the_one_the_tasks_ran_with_and_a_forced_run_records_its_verdict() {
    let _slot = graph_slot();
    let d = TmpDir::new("place-forced");
    // The default estimates: schedulable, every task placed automatically.
    let run = d.path().join("auto");
    let o = launch(
        &["launch", "--duration", "1"],
        &run,
        Duration::from_secs(120),
    );
    let r = report_of_success(&o, &run);
    assert_clean(&r);
    let p = r
        .placement
        .as_ref()
        .expect("a real-time report has its placement");
    assert_eq!(p.tasks.len(), 12, "the recorder is off the real-time path");
    assert!(p.tasks.iter().all(|t| t.cpu_auto && t.priority_auto));
    for t in &p.tasks {
        let row = r.tasks.iter().find(|x| x.name == t.name).unwrap();
        let ran = row.run.as_ref().unwrap();
        assert_eq!((ran.cpu, ran.priority), (t.cpu, t.priority), "{}", t.name);
    }
    // Deadline-monotonic with equal deadlines: by depth, producers first.
    let prio = |n: &str| p.tasks.iter().find(|t| t.name == n).unwrap().priority;
    assert_eq!(
        [
            prio("plant"),
            prio("sensor"),
            prio("observer.2"),
            prio("controller.2")
        ],
        [Some(80), Some(79), Some(78), Some(77)]
    );
    // Each vessel's observer and controller share a cpu.
    for i in 0..5 {
        let cpu = |n: String| p.tasks.iter().find(|t| t.name == n).unwrap().cpu;
        assert_eq!(cpu(format!("observer.{i}")), cpu(format!("controller.{i}")));
    }
    // Forced: an estimate the check refuses, with the check at "warn", starts and says so.
    let cfg = config(&d, "warn", 900.0, "warn");
    let run = d.path().join("warn");
    let o = launch(
        &[
            "launch",
            "--config",
            cfg.to_str().unwrap(),
            "--duration",
            "1",
        ],
        &run,
        Duration::from_secs(120),
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("not schedulable, started anyway"), "{err}");
    let r = report(&run);
    let p = r.placement.as_ref().unwrap();
    assert_eq!(
        p.verdict,
        flotilla_runtime::placement::Verdict::Unschedulable
    );
    assert!(p.cpus.iter().any(|c| !c.schedulable));
    assert_clean(&r);
}
