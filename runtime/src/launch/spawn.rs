//! Starting the task processes: their command lines, how they are spawned, and the start
//! gate that fixes the common epoch once every one of them is ready.

use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use crate::clock::now_ns;
use crate::exec::process::Mode;
use crate::run::RunId;
use crate::supervisor::{ChildEvent, ChildSpec, SpawnOptions, Supervisor};

use super::{Ending, LaunchOptions};

/// The `--mode` argument of a task process.
pub(super) fn mode_arg(mode: Mode) -> &'static str {
    match mode {
        Mode::Realtime => "realtime",
        Mode::Lockstep => "lockstep",
    }
}

/// The command line of every task: `[leading args] task --name N --config C --epoch-ns E
/// --mode M --out O` (without `--start-gate`, which only the first start gets, nor
/// `--join`/`--resume`, which only restarts get). The run's prefix and root go in the
/// environment ([`run_spawn_options`]), so `ps` does not show them to other users.
pub(super) fn child_specs(
    o: &LaunchOptions,
    names: &[String],
    mode: Mode,
    cfg_path: &Path,
    out: &Path,
    epoch_ns: u64,
) -> Vec<ChildSpec> {
    names
        .iter()
        .map(|n| {
            let mut args = o.leading_args.clone();
            args.extend(
                [
                    "task",
                    "--name",
                    n,
                    "--config",
                    &cfg_path.display().to_string(),
                    "--epoch-ns",
                    &epoch_ns.to_string(),
                    "--mode",
                    mode_arg(mode),
                    "--out",
                    &out.display().to_string(),
                ]
                .map(String::from),
            );
            if o.host.as_ref().is_some_and(|h| h.bridged.contains(n)) {
                args.push("--bridged".into());
            }
            ChildSpec::new(n.clone(), o.program.clone(), args)
        })
        .collect()
}

/// Adds the cpu and priority the placement chose for each task (`--place-cpu`,
/// `--place-priority`) to its command line; restarts keep them.
pub(super) fn place_args(specs: &mut [ChildSpec], names: &[String], plan: &crate::placement::Plan) {
    for (s, n) in specs.iter_mut().zip(names) {
        let (cpu, prio) = plan.chosen(n);
        if let Some(c) = cpu {
            s.args.extend(["--place-cpu".to_string(), c.to_string()]);
        }
        if let Some(p) = prio {
            s.args
                .extend(["--place-priority".to_string(), p.to_string()]);
        }
    }
}

/// Sets a task command line's `--epoch-ns` value (restarts join at the gate's epoch).
pub(super) fn set_epoch_arg(spec: &mut ChildSpec, epoch_ns: u64) {
    if let Some(i) = spec.args.iter().position(|a| a == "--epoch-ns") {
        if let Some(v) = spec.args.get_mut(i + 1) {
            *v = epoch_ns.to_string();
        }
    }
}

/// [`task_spawn_options`] with the run's prefix and root in the environment
/// ([`crate::run::RUN_PREFIX_ENV`], [`crate::run::RUN_ROOT_ENV`]).
pub fn run_spawn_options(run: &RunId) -> SpawnOptions {
    let mut o = task_spawn_options();
    o.env
        .push((crate::run::RUN_PREFIX_ENV.to_owned(), run.prefix.clone()));
    o.env.push((
        crate::run::RUN_ROOT_ENV.to_owned(),
        run.root.display().to_string(),
    ));
    o
}

/// How task processes are started: [`SpawnOptions::default`] (own process group,
/// parent-death signal), and glibc's restartable sequences (rseq) off
/// (`GLIBC_TUNABLES=glibc.pthread.rseq=0`, appended to any tunables of the launcher's
/// environment unless they set rseq themselves). Nothing in the runtime uses rseq, and
/// with it registered the kernel updates every process's rseq area on each return to user
/// space after a switch: a lockstep step of the paper's graph (a dozen switches) is
/// faster without (figures in docs/BENCHMARKS.md).
pub fn task_spawn_options() -> SpawnOptions {
    let mut o = SpawnOptions::default();
    let current = std::env::var("GLIBC_TUNABLES").unwrap_or_default();
    if !current.contains("glibc.pthread.rseq") {
        let v = if current.is_empty() {
            "glibc.pthread.rseq=0".to_owned()
        } else {
            format!("{current}:glibc.pthread.rseq=0")
        };
        o.env.push(("GLIBC_TUNABLES".to_owned(), v));
    }
    o
}

/// A fingerprint of the running executable, so that a replay can tell whether a run was
/// recorded by the same build; `None` if the executable cannot be read.
///
/// The linker's GNU build ID (`NT_GNU_BUILD_ID`, a hash the linker computed over the
/// linked output; rustc asks for it on Linux), read from the ELF notes without loading the
/// file: hashing the executable itself (some 220 MB with debug lines) took a tenth of a
/// second of every launch (issue 17, goal 6: the whole lockstep command). An executable
/// without the note is hashed whole (xxh3-64 in 1-MiB pieces), as before. Both are hex;
/// the build ID has 40 digits, the hash 16.
pub fn build_id() -> Option<String> {
    let exe = std::env::current_exe().ok()?;
    gnu_build_id(&exe).or_else(|| hash_file(&exe))
}

/// The GNU build ID of the ELF file at `path`, as hex (`None`: not ELF, no such note, or
/// unreadable).
fn gnu_build_id(path: &Path) -> Option<String> {
    use object::Object;
    let f = std::fs::File::open(path).ok()?;
    let cache = object::read::ReadCache::new(f);
    let elf = object::File::parse(&cache).ok()?;
    let id = elf.build_id().ok()??;
    if id.is_empty() {
        return None;
    }
    Some(id.iter().map(|b| format!("{b:02x}")).collect())
}

/// xxh3-64 of the bytes of the file at `path`, hex.
fn hash_file(path: &Path) -> Option<String> {
    use std::hash::Hasher;
    use std::io::Read;
    let mut f = std::fs::File::open(path).ok()?;
    let mut h = twox_hash::XxHash3_64::new();
    let mut buf = vec![0u8; 1 << 20];
    loop {
        match f.read(&mut buf) {
            Ok(0) => break,
            Ok(n) => h.write(&buf[..n]),
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(_) => return None,
        }
    }
    Some(format!("{:016x}", h.finish()))
}

/// What the start gate gave: the epoch, how long start-up took, children that ended
/// before it opened (handed on to the supervise loop), or why the run cannot start.
#[derive(Debug, Default)]
pub(super) struct Gate {
    pub epoch_ns: u64,
    pub startup_s: Option<f64>,
    pub early: Vec<ChildEvent>,
    pub failure: Option<Ending>,
}

/// How far after the last task was ready the gate puts T0: in real time 50 ms + 2 ms per
/// task (the tasks only have to wake and start their timers, but every one must be
/// waiting for its first release by then); in lockstep none, as every step waits for its
/// inputs anyway and a task that reads the epoch late only starts late.
pub(super) fn gate_margin(mode: Mode, tasks: usize) -> Duration {
    match mode {
        Mode::Realtime => Duration::from_millis(50 + 2 * tasks as u64),
        Mode::Lockstep => Duration::ZERO,
    }
}

/// Waits until every task announced readiness (or one ended, or the time ran out, or a
/// stop was requested), then fixes T0 `margin` from now ([`gate_margin`]) and sends it
/// to every task.
pub(super) fn open_gate(
    sup: &mut Supervisor,
    run: &RunId,
    names: &[String],
    o: &LaunchOptions,
    stop: &AtomicBool,
    common: Option<&dyn super::HostHooks>,
    margin: Duration,
) -> Gate {
    let spawned = Instant::now();
    let mut gate = Gate::default();
    loop {
        let waiting = crate::gate::not_ready(&run.root, names.iter().map(String::as_str));
        if waiting.is_empty() {
            break;
        }
        if stop.load(Ordering::Relaxed) {
            gate.failure = Some(Ending::Interrupted);
            break;
        }
        gate.early.extend(sup.poll());
        if !gate.early.is_empty() {
            // The supervise loop reports (or restarts) it; the others start as planned.
            break;
        }
        if spawned.elapsed() > o.startup_timeout {
            let within = match &o.startup_timeout_setting {
                Some(s) => format!("{s} = {} s", o.startup_timeout.as_secs_f64()),
                None => format!("{} s", o.startup_timeout.as_secs_f64()),
            };
            gate.failure = Some(Ending::Failed(format!(
                "{} not ready (ports open) within {within} of being started: {}",
                if waiting.len() == 1 {
                    "a task was"
                } else {
                    "tasks were"
                },
                waiting.join(", ")
            )));
            break;
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    gate.startup_s = Some(spawned.elapsed().as_secs_f64());
    gate.epoch_ns = now_ns() + margin.as_nanos() as u64;
    // A host of a multi-host run: every host starts at the launcher's epoch.
    if let (Some(hook), None) = (common, &gate.failure) {
        match hook.epoch(gate.epoch_ns) {
            Ok(e) => gate.epoch_ns = e,
            Err(why) => gate.failure = Some(Ending::Failed(format!("no common epoch: {why}"))),
        }
    }
    for name in names {
        if let Some(mut stdin) = sup.take_stdin(name) {
            if gate.failure.is_none() {
                // A task that died meanwhile shows in the supervise loop; EPIPE is moot.
                let _ = crate::gate::send_epoch(&mut stdin, gate.epoch_ns);
            }
            // Dropped: closed. Without an epoch a waiting task reads end-of-file and
            // leaves with an error at once, instead of waiting for SIGKILL.
        }
    }
    gate
}

#[cfg(test)]
mod build_id_tests {
    use super::*;

    #[test]
    fn the_build_id_is_the_linkers_note_and_the_same_twice() {
        let exe = std::env::current_exe().expect("the test's executable");
        let id = build_id().expect("a build id");
        assert_eq!(build_id().as_deref(), Some(id.as_str()));
        // rustc links with a GNU build ID on Linux: 20 bytes of the linker's hash.
        let note = gnu_build_id(&exe).expect("the executable has a GNU build ID note");
        assert_eq!(id, note);
        assert_eq!(note.len(), 40, "{note}");
        assert!(note.bytes().all(|b| b.is_ascii_hexdigit()), "{note}");
    }

    #[test]
    fn a_file_without_the_note_is_hashed_whole() {
        let dir = std::env::temp_dir().join(format!("flotilla-build-id-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        let a = dir.join("a");
        std::fs::write(&a, b"not an executable").expect("write");
        assert_eq!(gnu_build_id(&a), None);
        let h = hash_file(&a).expect("hashed");
        assert_eq!(h.len(), 16);
        std::fs::write(&a, b"not an executable!").expect("write");
        assert_ne!(hash_file(&a), Some(h), "another content, another hash");
        assert_eq!(gnu_build_id(&dir.join("missing")), None);
        std::fs::remove_dir_all(&dir).ok();
    }
}
