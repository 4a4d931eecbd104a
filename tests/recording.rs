//! The recorder as a drain task, against the real binary and the real process graph: it
//! streams off the real-time path, so a dead plant leaves its trajectory behind and a
//! stopped recorder holds nobody up and counts what it lost.

mod common;

use std::path::Path;
use std::time::Duration;

use common::*;

/// The distinct times of trajectory.csv's rows, in order, and the number of rows.
fn row_times(out: &Path) -> (Vec<f64>, usize) {
    let text = std::fs::read_to_string(out.join("trajectory.csv")).expect("trajectory.csv");
    let mut times: Vec<f64> = Vec::new();
    let mut rows = 0;
    for line in text.lines().skip(1) {
        let t: f64 = line.split(',').next().unwrap().parse().unwrap();
        rows += 1;
        if times.last() != Some(&t) {
            times.push(t);
        }
    }
    (times, rows)
}

/// The largest step between two recorded times (s).
fn widest_gap(times: &[f64]) -> f64 {
    times.windows(2).map(|w| w[1] - w[0]).fold(0.0, f64::max)
}

#[test]
fn a_killed_plant_leaves_the_trajectory_recorded_up_to_its_death() {
    let _graph = graph_slot();
    let d = TmpDir::new("rec-kill-plant");
    let l = Launch::start(&["launch", "--duration", "30"], d.path());
    let pid = task_pid(l.pid(), "plant");
    // The plant's process appears before the start gate opens: 6 s after it, the run is
    // more than 5 s old.
    std::thread::sleep(Duration::from_secs(6));
    signal(pid, libc::SIGKILL);
    let out = l.wait(Duration::from_secs(60));
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    let (times, rows) = row_times(d.path());
    let last = times.last().copied().unwrap_or(0.0);
    assert!(
        last >= 4.0,
        "the trajectory ends at t = {last} s ({rows} rows)"
    );
    // Every recorded step is there, for every vessel (5), up to the end.
    assert_eq!(rows % 5, 0, "{rows} rows");
    assert!(
        widest_gap(&times) < 0.1,
        "a gap of {} s",
        widest_gap(&times)
    );
    let r = report(d.path());
    assert_clean(&r);
}

#[test]
fn a_stopped_recorder_holds_up_no_task_and_counts_the_samples_it_lost() {
    let _graph = graph_slot();
    let d = TmpDir::new("rec-stop");
    let l = Launch::start(&["launch", "--duration", "9"], d.path());
    let pid = task_pid(l.pid(), "recorder");
    std::thread::sleep(Duration::from_millis(3000));
    // Longer than its rings hold (2 s): the producers overwrite what it does not take.
    signal(pid, libc::SIGSTOP);
    std::thread::sleep(Duration::from_millis(3000));
    signal(pid, libc::SIGCONT);
    let out = l.wait(Duration::from_secs(60));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    let r = report(d.path());
    assert_eq!(r.outcome, "completed", "{err}");
    let task = |name: &str| {
        r.task(name)
            .and_then(|t| t.run.as_ref())
            .unwrap_or_else(|| panic!("no result of task {name} in the report"))
    };
    let rec = task("recorder");
    let lost = rec.lost_inputs;
    // About 1 s of 12 inputs at 1 kHz; at least a quarter second of one.
    assert!(lost >= 250, "the recorder lost {lost} samples: {rec:?}");
    assert!(
        r.outages.iter().any(|o| o.task == "recorder"),
        "the recorder's silence is an outage of the report: {:?}",
        r.outages
    );
    // Nobody waited for it: the plant and the controllers published at every release
    // (their samples in the other tasks' inputs are not missing beyond what lateness
    // explains), and the recording resumed after the stop.
    for name in ["plant", "controller.0"] {
        let t = task(name);
        assert!(t.completed, "{t:?}");
    }
    let (times, _) = row_times(d.path());
    let last = times.last().copied().unwrap_or(0.0);
    assert!(
        last > 8.0,
        "recording resumed: the last row is at t = {last}"
    );
    assert!(
        widest_gap(&times) > 0.5,
        "the lost second shows as a gap in the rows"
    );
    // record.mcap, the recorder's other output, has the same steps as the CSV (both every
    // 10th by default): what the rings overwrote is missing from both, and counted.
    let bytes = std::fs::read(d.path().join("record.mcap")).unwrap();
    let poses = mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(|m| m.unwrap())
        .filter(|m| m.channel.topic == "/fleet/poses")
        .count();
    assert_eq!(poses, times.len(), "one pose message per CSV step");
    let m = r.record_mcap.as_ref().expect("the recorder's MCAP figures");
    assert_eq!(m.errors, 0, "{m:?}");
    // Nobody waited for it: a task held up while the recorder was stopped would miss its
    // deadlines for those 3 s, a third of the run's 9; here no task misses more than one
    // cycle in 20 (a quiet run misses a few per thousand on these 2-core machines; CI's
    // load has cost the plant 1.8 %).
    for t in r.tasks.iter().filter(|t| t.name != "recorder") {
        let run = task(&t.name);
        assert!(
            run.deadline_misses * 20 <= run.cycles,
            "{}: {} misses in {} cycles",
            t.name,
            run.deadline_misses,
            run.cycles
        );
    }
    assert_clean(&r);
}
