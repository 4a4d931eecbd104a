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

/// Starts the helper's `hang` mode (a stop handler, then a teardown that never ends) with
/// `env`, and waits for its `ready`.
fn hanging(env: &[(&str, &str)]) -> std::process::Child {
    let mut c = std::process::Command::new(helper());
    c.arg("hang")
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped());
    for (k, v) in env {
        c.env(k, v);
    }
    let mut child = c.spawn().unwrap();
    let mut line = String::new();
    BufReader::new(child.stdout.as_mut().unwrap())
        .read_line(&mut line)
        .unwrap();
    assert_eq!(line.trim(), "ready");
    child
}

/// Waits up to `limit` for `child` to end; kills it (and fails) if it does not.
fn ends_within(child: &mut std::process::Child, limit: Duration) -> (i32, String) {
    let t0 = std::time::Instant::now();
    loop {
        if let Some(st) = child.try_wait().unwrap() {
            let mut err = String::new();
            std::io::Read::read_to_string(child.stderr.as_mut().unwrap(), &mut err).unwrap();
            return (st.code().unwrap_or(-1), err);
        }
        if t0.elapsed() > limit {
            let _ = child.kill();
            let _ = child.wait();
            panic!("still running {limit:?} after the stop signal");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn a_second_stop_signal_ends_a_teardown_that_hangs() {
    // The grace is long, so only the second signal can end it within the limit.
    let mut child = hanging(&[("FLOTILLA_STOP_GRACE_S", "3600")]);
    let pid = child.id() as i32;
    // SAFETY: pid is our unreaped child.
    unsafe { libc::kill(pid, libc::SIGTERM) };
    std::thread::sleep(Duration::from_millis(300));
    assert!(child.try_wait().unwrap().is_none(), "one signal: it hangs");
    unsafe { libc::kill(pid, libc::SIGINT) };
    let (code, err) = ends_within(&mut child, Duration::from_secs(30));
    assert_eq!(code, flotilla_runtime::supervisor::FORCED_EXIT, "{err}");
    assert!(err.contains("second stop signal"), "{err}");
}

#[test]
fn a_teardown_that_hangs_ends_after_the_grace_of_one_signal() {
    let mut child = hanging(&[("FLOTILLA_STOP_GRACE_S", "1")]);
    // SAFETY: pid is our unreaped child.
    unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
    let (code, err) = ends_within(&mut child, Duration::from_secs(60));
    assert_eq!(code, flotilla_runtime::supervisor::FORCED_EXIT, "{err}");
    assert!(err.contains("still not stopped 1 s after"), "{err}");
}

#[test]
fn a_bad_stop_grace_is_named_and_the_default_kept() {
    use flotilla_runtime::supervisor::{on_signal, stop_grace_from, OnSignal, STOP_GRACE};
    assert_eq!(stop_grace_from(None), Ok(STOP_GRACE));
    assert_eq!(stop_grace_from(Some(" 5 ")), Ok(Duration::from_secs(5)));
    for bad in ["0", "-3", "1.5", "soon", ""] {
        let e = stop_grace_from(Some(bad)).unwrap_err();
        assert!(
            e.contains("FLOTILLA_STOP_GRACE_S") && e.contains(&format!("{bad:?}")),
            "{e}"
        );
    }
    assert_eq!(
        [on_signal(1), on_signal(2), on_signal(3)],
        [OnSignal::Stop, OnSignal::Exit, OnSignal::Exit]
    );
    // A bad value in the environment: the process says so and keeps the default.
    let mut child = hanging(&[("FLOTILLA_STOP_GRACE_S", "soon")]);
    // SAFETY: pid is our unreaped child.
    unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
    // Apart, so that the kernel does not merge the two into one pending signal.
    std::thread::sleep(Duration::from_millis(300));
    unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
    let (code, err) = ends_within(&mut child, Duration::from_secs(30));
    assert_eq!(code, flotilla_runtime::supervisor::FORCED_EXIT, "{err}");
    assert!(err.contains("FLOTILLA_STOP_GRACE_S = \"soon\""), "{err}");
}
