//! The event-chained schedule (configs/paper-chained.toml: the sensor, observers and
//! controllers released by the arrival of their chain input): lockstep and the replay of a
//! real-time run still equal in-process, a chain whose upstream task stalls neither hangs
//! nor goes uncounted, and a chain that cannot work is refused before anything starts.

mod common;

use std::path::{Path, PathBuf};
use std::time::Duration;

use common::*;

fn chained_toml() -> PathBuf {
    PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/configs/paper-chained.toml"
    ))
}

fn task<'a>(r: &'a RunReport, name: &str) -> &'a flotilla::report::TaskRun {
    r.tasks
        .iter()
        .find(|t| t.name == name)
        .and_then(|t| t.run.as_ref())
        .unwrap_or_else(|| panic!("task {name} in the report"))
}

#[test]
fn chained_lockstep_and_its_real_time_replay_equal_in_process() {
    let _graph = graph_slot();
    let cfg = chained_toml();
    let cfg = cfg.to_str().unwrap();
    let (ls, ip, rt) = (
        TmpDir::new("chained-ls"),
        TmpDir::new("chained-ip"),
        TmpDir::new("chained-rt"),
    );
    let common = ["--config", cfg, "--duration", "2", "--record-every", "1"];
    let mut a = vec!["launch", "--mode", "lockstep"];
    a.extend_from_slice(&common);
    let r = report_of_success(&launch(&a, ls.path(), Duration::from_secs(120)), ls.path());
    let mut s = vec!["sim"];
    s.extend_from_slice(&common);
    let o = bin().args(&s).arg("--out").arg(ip.path()).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let sim = flotilla::report::Summary::read(ip.path()).unwrap();
    // The chained schedule changes no logical tick and no sample: the same blocks.
    let digest = r.output_digest.as_deref().expect("a lockstep digest");
    assert_eq!(digest, sim.output_digest);
    assert_eq!(digest, r.inprocess_output_digest);
    assert!(
        std::fs::read(ls.path().join("trajectory.csv")).unwrap()
            == std::fs::read(ip.path().join("trajectory.csv")).unwrap(),
        "the chained lockstep trajectory differs from the in-process one"
    );
    // And the paper's own schedule gives that digest too (the releases are real time's).
    let plain = TmpDir::new("chained-plain");
    let o = bin()
        .args(["sim", "--duration", "2", "--record-every", "1", "--out"])
        .arg(plain.path())
        .output()
        .unwrap();
    assert!(o.status.success());
    assert_eq!(
        flotilla::report::Summary::read(plain.path())
            .unwrap()
            .output_digest,
        sim.output_digest
    );
    assert_clean(&r);
    // Real time, chained: every task ran its cycles (none hung on a trigger), and the
    // replay of its timing log reproduces every block it published.
    let out = rt.path().join("run");
    let o = launch(
        &["launch", "--config", cfg, "--duration", "2"],
        &out,
        Duration::from_secs(60),
    );
    let r = report_of_success(&o, &out);
    for name in ["sensor", "observer.0", "controller.4"] {
        let t = task(&r, name);
        // (A skip at the very end may count a release or two past it.)
        assert!(t.completed && t.cycles + t.skipped >= 2000, "{name}: {t:?}");
    }
    assert_clean(&r);
    let o = bin().arg("replay").arg(&out).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let doc: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("replay/replay.json")).unwrap()).unwrap();
    assert_eq!(doc["digest_matched"], true, "{doc}");
    assert_eq!(doc["output_digest"].as_str(), r.output_digest.as_deref());
}

#[test]
fn a_chain_whose_source_stalls_does_not_hang_and_counts_its_misses() {
    let _graph = graph_slot();
    let d = TmpDir::new("chained-stall");
    let cfg = chained_toml();
    let l = Launch::start(
        &[
            "launch",
            "--config",
            cfg.to_str().unwrap(),
            "--duration",
            "5",
        ],
        d.path(),
    );
    // The sensor triggers the observers, and through them the controllers: frozen for 1 s
    // (below the watchdog), it sends nothing, and each chained task must be released by
    // its deadline instead, on the newest (stale) inputs.
    let pid = task_pid(l.pid(), "sensor");
    std::thread::sleep(Duration::from_millis(2000));
    signal(pid, libc::SIGSTOP);
    std::thread::sleep(Duration::from_millis(1000));
    signal(pid, libc::SIGCONT);
    let out = l.wait(Duration::from_secs(60));
    let err = String::from_utf8_lossy(&out.stderr);
    let r = report(d.path());
    for i in 0..5 {
        for kind in ["observer", "controller"] {
            let name = format!("{kind}.{i}");
            let t = task(&r, &name);
            // Released every period through the stall: no hang, and the misses and stale
            // inputs of the frozen second are there to see.
            assert!(
                t.completed && t.cycles + t.skipped >= 5000,
                "{name}: {t:?}; {err}"
            );
            assert!(t.deadline_misses >= 100, "{name}: {t:?}");
            assert!(t.stale_inputs >= 100, "{name}: {t:?}");
        }
    }
    // As with time-triggered controllers: their commands are stale, and the plant's
    // fail-safe engages.
    assert!(r.commands_from_stale_data.unwrap() > 0, "{err}");
    assert!(r.failsafe_engagements.unwrap() >= 1, "{err}");
    match r.outcome.as_str() {
        "constraint_violated" => assert_eq!(out.status.code(), Some(1), "{err}"),
        "completed" => assert!(out.status.success(), "{err}"),
        o => panic!("outcome {o}: {err}"),
    }
    assert_clean(&r);
}

#[test]
fn a_chained_plant_or_recorder_is_refused_before_anything_starts() {
    let d = TmpDir::new("chained-bad");
    for kind in ["plant", "recorder"] {
        let head = format!("[graph.tasks.{kind}]\n");
        let mut toml = paper_toml();
        if toml.contains(&head) {
            toml = toml.replace(&head, &format!("{head}release = \"chained\"\n"));
        } else {
            toml.push_str(&format!("\n{head}release = \"chained\"\n"));
        }
        let cfg = d.path().join(format!("{kind}.toml"));
        std::fs::write(&cfg, toml).unwrap();
        let run = d.path().join(format!("{kind}-run"));
        let o = launch(
            &[
                "launch",
                "--config",
                cfg.to_str().unwrap(),
                "--duration",
                "1",
            ],
            &run,
            Duration::from_secs(30),
        );
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{kind}: {err}");
        assert!(
            err.contains(&format!("graph.tasks.{kind}.release")),
            "{kind}: {err}"
        );
        assert!(
            !Path::new(&run).join("report.json").exists(),
            "{kind}: it ran"
        );
    }
}
