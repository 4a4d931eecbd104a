//! Why a cycle missed (issue 17, goal 8): a real-time launch with a foreign CPU hog pinned
//! to the controllers' cpu at a SCHED_FIFO priority above theirs. Every miss the tasks
//! counted is in the report's `misses` section, explained or unknown; with the scheduler
//! trace, the hog is what ran instead; the ftrace instance is gone after the run.

mod common;

use std::process::{Child, Command, Stdio};
use std::time::Duration;

use common::*;

/// A busy loop of 4 ms every 60 ms on cpu 1 at SCHED_FIFO 95 (when permitted), named
/// `flotilla-hog`; killed on drop.
struct Hog(Child);

impl Hog {
    fn start() -> Option<Hog> {
        let script = r#"
import os, time
open('/proc/self/comm', 'w').write('flotilla-hog')
os.sched_setaffinity(0, {1})
try:
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(95))
except OSError:
    pass
while True:
    end = time.monotonic() + 0.004
    while time.monotonic() < end:
        pass
    time.sleep(0.06)
"#;
        Command::new("python3")
            .args(["-c", script])
            .stdin(Stdio::null())
            .spawn()
            .ok()
            .map(Hog)
    }
}

impl Drop for Hog {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

#[test]
fn every_miss_is_explained_or_unknown_and_a_pinned_hog_is_what_ran_instead() {
    let _slot = graph_slot();
    let d = TmpDir::new("misses");
    let Some(hog) = Hog::start() else {
        eprintln!("skipped: python3 is not available to run the CPU hog");
        return;
    };
    let out = d.path().join("run");
    let cfg = paper_with(d.path(), "misses", "");
    let cfg_text = std::fs::read_to_string(&cfg).unwrap().replacen(
        "[graph]\n",
        "[graph]\nmiss_context = true\n",
        1,
    );
    std::fs::write(&cfg, cfg_text).unwrap();
    let cfg = cfg.display().to_string();
    let l = Launch::start(&["launch", "--config", &cfg, "--duration", "3"], &out);
    let launcher = l.pid();
    let o = l.wait(Duration::from_secs(120));
    drop(hog);
    assert!(
        out.join("report.json").exists(),
        "no report: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let r = report(&out);
    let m = r
        .misses
        .as_ref()
        .expect("a real-time launch has a misses section");
    // Every counted miss is in the timing logs (3 s < graph.timing_log_s), and every
    // logged miss has exactly one cause.
    assert_eq!(m.logged, m.counted, "{:?}", m.notes);
    assert_eq!(m.counted, r.deadline_misses_total);
    assert_eq!(m.causes.total(), m.logged);
    assert!(m.causes.without_context <= m.causes.unknown);
    // Itemised: the first 32, then one in 16, at most 128.
    let n = m.logged as usize;
    let expected = (0..n).filter(|&i| i < 32 || i % 16 == 0).count().min(128);
    assert_eq!(m.misses.len(), expected);
    for x in &m.misses {
        assert!(x.lateness_ns > 0 && x.response_ns > x.lateness_ns, "{x:?}");
        assert!(r.tasks.iter().any(|t| t.name == x.task));
    }
    // The instance is removed, whatever the trace found.
    let left: Vec<_> = ["/sys/kernel/tracing", "/sys/kernel/debug/tracing"]
        .iter()
        .filter_map(|t| std::fs::read_dir(format!("{t}/instances")).ok())
        .flat_map(|d| d.flatten())
        .filter(|e| {
            e.file_name()
                .to_string_lossy()
                .starts_with(&format!("flotilla-{launcher}-"))
        })
        .collect();
    assert!(left.is_empty(), "ftrace instances left: {left:?}");
    if !m.trace_available {
        assert!(m.trace.starts_with("unavailable: "), "{}", m.trace);
        eprintln!(
            "skipped the ran_instead assertion: the trace is {}",
            m.trace
        );
        return;
    }
    if m.logged == 0 {
        eprintln!("skipped the ran_instead assertion: the hog caused no miss");
        return;
    }
    let hog_seen = m
        .misses
        .iter()
        .flat_map(|x| &x.ran_instead)
        .any(|r| r.comm == "flotilla-hog" && r.kind == "process");
    assert!(
        hog_seen,
        "the hog is in no miss's ran_instead: {:?} {} windows for {} rises; {:#?}",
        m.causes,
        m.windows,
        m.rises,
        m.misses
            .iter()
            .map(|x| (&x.task, x.release_s, x.cause, &x.ran_instead))
            .collect::<Vec<_>>()
    );
    assert!(m.causes.foreign_process > 0, "{:?}", m.causes);
}
