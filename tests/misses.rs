//! Why a cycle missed (issue 17, goal 8): real-time launches with a foreign CPU hog pinned
//! to cpu 1 at a SCHED_FIFO priority above the tasks'. By default every miss the tasks
//! counted is in the report's `misses` section with its task, lateness and its cpu's
//! steal, softirq and interrupt context; `graph.miss_context = false` leaves the section
//! out; with the opt-in scheduler trace (`graph.miss_trace = true`) the hog is what ran
//! instead, and the ftrace instance is gone after the run.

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

/// A launch of the paper's graph for `secs` s with `graph_lines` added to its `[graph]`
/// table (and the hog beside it when `hog`): its report and the launcher's pid.
fn launch(
    d: &TmpDir,
    name: &str,
    graph_lines: &str,
    secs: &str,
    hog: bool,
) -> Option<(RunReport, u32)> {
    let hog = if hog {
        let Some(h) = Hog::start() else {
            eprintln!("skipped: python3 is not available to run the CPU hog");
            return None;
        };
        Some(h)
    } else {
        None
    };
    let out = d.path().join(name);
    let cfg = paper_with(d.path(), name, "");
    let cfg_text = std::fs::read_to_string(&cfg).unwrap().replacen(
        "[graph]\n",
        &format!("[graph]\n{graph_lines}"),
        1,
    );
    std::fs::write(&cfg, cfg_text).unwrap();
    let cfg = cfg.display().to_string();
    let l = Launch::start(&["launch", "--config", &cfg, "--duration", secs], &out);
    let launcher = l.pid();
    let o = l.wait(Duration::from_secs(120));
    drop(hog);
    assert!(
        out.join("report.json").exists(),
        "no report: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    Some((report(&out), launcher))
}

/// What holds of every misses section: every counted miss logged, one cause each, the
/// itemised ones named by task and lateness.
fn check_accounting(r: &RunReport) -> &flotilla_runtime::miss::MissReport {
    let m = r
        .misses
        .as_ref()
        .expect("a real-time launch has a misses section by default");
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
    m
}

#[test]
fn by_default_every_miss_is_recorded_with_its_cpus_steal_and_interrupt_context() {
    let _slot = graph_slot();
    let d = TmpDir::new("misses-default");
    let Some((r, _)) = launch(&d, "default", "", "3", true) else {
        return;
    };
    let m = check_accounting(&r);
    // The default: /proc samples, no trace.
    assert!(!m.trace_available, "{}", m.trace);
    assert!(m.trace.starts_with("off"), "{}", m.trace);
    assert!(m.sample_ms > 0.0 && m.irq_ms >= m.sample_ms, "{m:?}");
    assert!(m.notes.iter().any(|n| n.contains("no scheduler trace")));
    if m.logged == 0 {
        eprintln!("skipped the context assertions: the hog caused no miss");
        return;
    }
    // The first misses are inside the first windows: some have their cpu's steal and
    // irq time over the samples around them, and interrupt counts over the rarer reads.
    assert!(m.windows > 0 && m.rises > 0, "{m:?}");
    assert!(m.causes.without_context < m.logged, "{:?}", m.causes);
    let with = m
        .misses
        .iter()
        .filter(|x| x.cpu.is_some() && x.steal_ns.is_some() && x.sample_span_ns.is_some())
        .count();
    assert!(with > 0, "no itemised miss has context: {:#?}", m.misses);
    for x in m.misses.iter().filter(|x| x.sample_span_ns.is_some()) {
        assert!(x.irq_span_ns.is_some_and(|s| s >= x.response_ns), "{x:?}");
        assert!(x.sample_span_ns.unwrap() >= x.response_ns, "{x:?}");
        assert!(x.ran_instead.is_empty(), "{x:?}");
    }
    let md = std::fs::read_to_string(d.path().join("default/report.md")).unwrap();
    assert!(md.contains("## Why cycles missed"), "{md}");
}

#[test]
fn miss_context_false_leaves_the_misses_section_out() {
    let _slot = graph_slot();
    let d = TmpDir::new("misses-off");
    let Some((r, _)) = launch(&d, "off", "miss_context = false\n", "1", false) else {
        return;
    };
    assert!(r.misses.is_none(), "{:?}", r.misses);
    let md = std::fs::read_to_string(d.path().join("off/report.md")).unwrap();
    assert!(!md.contains("## Why cycles missed"), "{md}");
}

#[test]
fn with_the_trace_every_miss_is_explained_or_unknown_and_a_pinned_hog_is_what_ran_instead() {
    let _slot = graph_slot();
    let d = TmpDir::new("misses");
    let Some((r, launcher)) = launch(&d, "trace", "miss_trace = true\n", "3", true) else {
        return;
    };
    let m = check_accounting(&r);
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
