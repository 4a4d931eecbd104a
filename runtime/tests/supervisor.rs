//! Supervisor tests with real child processes: reaping, exit codes, graceful stop,
//! escalation to SIGKILL, and no process left behind.

mod common;

use std::io::{BufRead, BufReader};
use std::time::Duration;

use common::{helper, process_running};
use flotilla_runtime::supervisor::SupervisorError;
use flotilla_runtime::{ChildEvent, ChildSpec, SpawnOptions, Supervisor};

fn read_line(sup: &mut Supervisor, name: &str) -> String {
    let out = sup.take_stdout(name).expect("captured stdout");
    let mut line = String::new();
    BufReader::new(out).read_line(&mut line).unwrap();
    line.trim().to_owned()
}

#[test]
fn reaps_a_child_killed_with_sigkill() {
    let mut sup =
        Supervisor::spawn([ChildSpec::new("sleeper", helper(), ["sleep", "30000"])]).unwrap();
    let (name, pid) = sup.pids()[0].clone();
    assert_eq!(name, "sleeper");
    assert_eq!(sup.running(), 1);
    // SAFETY: pid is our unreaped child.
    unsafe { libc::kill(pid as i32, libc::SIGKILL) };
    let ev = sup.wait_all(Duration::from_secs(30));
    assert_eq!(
        ev,
        vec![ChildEvent::Signaled {
            name: "sleeper".into(),
            signal: libc::SIGKILL
        }]
    );
    assert_eq!(sup.running(), 0);
    assert!(!process_running(pid));
    // Reaped: not even a zombie is left.
    assert!(flotilla_runtime::procfs::stat(pid).is_none());
    assert!(sup.poll().is_empty(), "each end is reported once");
}

#[test]
fn exit_codes_are_reported() {
    let mut sup = Supervisor::spawn([
        ChildSpec::new("ok", helper(), ["exit", "0"]),
        ChildSpec::new("three", helper(), ["exit", "3"]),
    ])
    .unwrap();
    let mut ev = sup.wait_all(Duration::from_secs(30));
    ev.sort_by(|a, b| a.name().cmp(b.name()));
    assert_eq!(
        ev,
        vec![
            ChildEvent::Exited {
                name: "ok".into(),
                code: 0
            },
            ChildEvent::Exited {
                name: "three".into(),
                code: 3
            },
        ]
    );
    assert!(ev[0].success() && !ev[1].success());
    let outcomes = sup.outcomes();
    assert!(outcomes.iter().all(|(_, e)| e.is_some()));
}

#[test]
fn terminate_all_escalates_and_leaves_no_process() {
    let opts = SpawnOptions {
        capture_stdout: true,
        ..SpawnOptions::default()
    };
    let mut sup = Supervisor::spawn_with(
        [
            ChildSpec::new("stubborn", helper(), ["stubborn", "30000"]),
            ChildSpec::new("graceful", helper(), ["graceful"]),
            ChildSpec::new("sleeper", helper(), ["sleep", "30000"]),
            ChildSpec::new("parent", helper(), ["parent", "30000"]),
        ],
        &opts,
    )
    .unwrap();
    assert_eq!(read_line(&mut sup, "stubborn"), "ready");
    let graceful_out = sup.take_stdout("graceful").unwrap();
    let mut graceful_out = BufReader::new(graceful_out);
    let mut line = String::new();
    graceful_out.read_line(&mut line).unwrap();
    assert_eq!(line.trim(), "ready");
    let grandchild: u32 = read_line(&mut sup, "parent").parse().unwrap();
    assert!(process_running(grandchild));
    let pids: Vec<u32> = sup.pids().into_iter().map(|(_, p)| p).collect();

    let mut ev = sup.terminate_all(Duration::from_millis(500));
    ev.sort_by(|a, b| a.name().cmp(b.name()));
    assert_eq!(
        ev,
        vec![
            ChildEvent::Exited {
                name: "graceful".into(),
                code: 0
            },
            ChildEvent::Signaled {
                name: "parent".into(),
                signal: libc::SIGTERM
            },
            ChildEvent::Signaled {
                name: "sleeper".into(),
                signal: libc::SIGTERM
            },
            ChildEvent::Signaled {
                name: "stubborn".into(),
                signal: libc::SIGKILL
            },
        ]
    );
    line.clear();
    graceful_out.read_line(&mut line).unwrap();
    assert_eq!(line.trim(), "stopped", "the stop handler saw SIGTERM");
    assert_eq!(sup.running(), 0);
    for pid in pids {
        assert!(flotilla_runtime::procfs::stat(pid).is_none(), "{pid} left");
    }
    // The grandchild was in its parent's group and got the signal too. It is re-parented
    // to init, which may reap it a little later: wait for it to stop running.
    let t0 = flotilla_runtime::now_ns();
    while process_running(grandchild) {
        assert!(
            flotilla_runtime::now_ns() - t0 < 30_000_000_000,
            "grandchild {grandchild} survived"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
}

#[test]
fn sigint_reaches_the_stop_handler() {
    let opts = SpawnOptions {
        capture_stdout: true,
        ..SpawnOptions::default()
    };
    let mut sup =
        Supervisor::spawn_with([ChildSpec::new("g", helper(), ["graceful"])], &opts).unwrap();
    let out = sup.take_stdout("g").unwrap();
    let mut out = BufReader::new(out);
    let mut line = String::new();
    out.read_line(&mut line).unwrap();
    assert_eq!(line.trim(), "ready");
    sup.signal_all(libc::SIGINT);
    let ev = sup.wait_all(Duration::from_secs(30));
    assert_eq!(
        ev,
        vec![ChildEvent::Exited {
            name: "g".into(),
            code: 0
        }]
    );
    line.clear();
    out.read_line(&mut line).unwrap();
    assert_eq!(line.trim(), "stopped");
}

#[test]
fn drop_kills_and_reaps() {
    let pid;
    {
        let sup =
            Supervisor::spawn([ChildSpec::new("s", helper(), ["stubborn", "30000"])]).unwrap();
        pid = sup.pids()[0].1;
        assert!(process_running(pid));
    }
    assert!(flotilla_runtime::procfs::stat(pid).is_none());
}

#[test]
fn spawn_errors_are_typed_and_duplicates_refused() {
    let err = Supervisor::spawn([ChildSpec::new(
        "missing",
        "/nonexistent/flotilla-xyz",
        Vec::<String>::new(),
    )])
    .unwrap_err();
    assert!(matches!(err, SupervisorError::Spawn { ref name, .. } if name == "missing"));
    let err = Supervisor::spawn([
        ChildSpec::new("a", helper(), ["exit", "0"]),
        ChildSpec::new("a", helper(), ["exit", "0"]),
    ])
    .unwrap_err();
    assert!(matches!(err, SupervisorError::DuplicateName(ref n) if n == "a"));
}
