//! The timing budget derived from the control: how long a stall, how late a command and
//! how many missing commands the barrier of *this* configuration rides out, found by a
//! small in-process search, and a launch's measured timing held against it as margins
//! (`report.json` `margins`, docs/report-format.md "Timing margins").
//!
//! Why a search and not a table: the tolerances depend on every gain, bound, disturbance
//! and the fail-safe of the configuration, so a table measured once for the paper's
//! setup would silently be wrong for any other. The search runs after the real-time run
//! (when the report is written, beside the in-process oracle run it already makes), so
//! it takes no CPU from the loop, or beside a lockstep run (whose tasks share one cpu,
//! `graph.lockstep_cpu`); it runs tens of short in-process runs in a few independent
//! searches side by side, its CPU time is in the report (`search_cpu_s`).
//!
//! The models, each the in-process executor's of `flotilla sweep`:
//! - **stall**: every controller stops for L steps from onset t0, and the plant applies
//!   the real-time fail-safe (`graph.stale_after`, `graph.failsafe`) as it would in real
//!   time. The tolerance is the largest L the barrier holds through, bisected, and the
//!   minimum over the onsets `budget.stall_onsets_s` (start-up transient against steady
//!   state). Held against: the longest run of plant cycles a vessel got no fresh command.
//! - **lateness**: a constant extra command delay of D steps from t = 0. Held against:
//!   the sustained release jitter of the control tasks, their worst 99th percentile (a
//!   lateness that 1 % of the cycles reach at least). A single late release is not a
//!   constant delay but a stall of that length: the worst jitter (the maximum) is held
//!   against the stall tolerance, beside the longest run without a fresh command.
//! - **misses**: independent dropped commands of probability p (seed 1). Held against:
//!   the share of all task cycles that missed their deadline.
//!
//! The search depends on the configuration and the build alone, so its result is kept on
//! disk ([`tolerances_cached`]): keyed by a hash of the parsed configuration and the
//! executable's fingerprint, in [`cache_dir`]. A second launch of the same configuration
//! by the same build takes the tolerances from there (`tolerances.from_cache`).

use std::path::PathBuf;

use anyhow::Result;
use flotilla_runtime::exec::inject::Injection;
use serde::{Deserialize, Serialize};

use crate::config::{Config, Study};
use crate::exec::inprocess::{self, TimingModel};

/// The largest stall the barrier held at one onset.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StallTolerance {
    /// When the stall began (s).
    pub onset_s: f64,
    /// The longest stall held (s).
    pub tolerated_s: f64,
    /// The shortest stall tried that broke the barrier (s; `None`: none up to
    /// `budget.max_stall_s`).
    pub broke_at_s: Option<f64>,
}

/// What the control tolerates, from the in-process search.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Tolerances {
    /// Per onset.
    pub stall_onsets: Vec<StallTolerance>,
    /// The stall tolerance: the minimum over the onsets (s).
    pub stall_s: f64,
    /// The longest constant extra command delay held (s).
    pub delay_s: f64,
    /// The largest probability of a dropped command held.
    pub drop_prob: f64,
    /// In-process runs made.
    pub runs: u64,
    /// CPU time the search took (s): the sum of its searches' thread CPU times (they run
    /// side by side, a thread each). From the cache: the time of the search that filled
    /// it.
    pub search_cpu_s: f64,
    /// The tolerances came from the cache ([`tolerances_cached`]), not a search made by
    /// this run (absent in reports written before the cache: false).
    #[serde(default)]
    pub from_cache: bool,
}

impl Tolerances {
    /// Where the tolerances came from, as printed: `searched in-process: 49 runs, 2.5 s`,
    /// or `from the cache (searched in-process before: ...)`.
    pub fn source(&self) -> String {
        let searched = format!("{} runs, {:.1} s", self.runs, self.search_cpu_s);
        match self.from_cache {
            true => format!("from the cache (searched in-process before: {searched})"),
            false => format!("searched in-process: {searched}"),
        }
    }
}

/// One measured figure against its tolerance.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Margin {
    /// What the launch measured (s, or a share of cycles for misses).
    pub measured: f64,
    /// What the control tolerates (same unit).
    pub tolerated: f64,
    /// `tolerated / measured`.
    pub margin: f64,
    /// The margin is a lower bound: the search found no break up to its cap, or the
    /// measured figure is below its resolution (no miss at all: one miss assumed).
    pub at_least: bool,
}

/// `report.json` `margins`: the launch's timing against the control's tolerances.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Margins {
    /// The tolerances found.
    pub tolerances: Tolerances,
    /// The longest time a vessel went without a fresh command, or the worst release jitter
    /// of a control task if longer, against the stall tolerance.
    pub stall: Margin,
    /// The sustained release jitter (worst p99 of the control tasks), against the delay
    /// tolerance.
    pub lateness: Margin,
    /// The deadline-miss share of all cycles, against the drop tolerance.
    pub misses: Margin,
    /// `budget.min_margin`: the smallest margin `flotilla soak` accepts.
    pub min_margin: f64,
}

impl Margins {
    /// The margins below `min_margin`, by name.
    pub fn below(&self) -> Vec<&'static str> {
        [
            ("stall", &self.stall),
            ("lateness", &self.lateness),
            ("misses", &self.misses),
        ]
        .into_iter()
        .filter(|(_, m)| m.margin.is_nan() || m.margin < self.min_margin)
        .map(|(n, _)| n)
        .collect()
    }

    /// One line per margin, as printed and in report.md.
    pub fn lines(&self) -> Vec<String> {
        let t = &self.tolerances;
        let ms = |s: f64| format!("{:.1} ms", s * 1e3);
        let x = |m: &Margin| {
            format!(
                "margin {}{:.1}x",
                if m.at_least { ">= " } else { "" },
                m.margin
            )
        };
        let worst_onset = t
            .stall_onsets
            .iter()
            .min_by(|a, b| a.tolerated_s.total_cmp(&b.tolerated_s))
            .map_or(f64::NAN, |o| o.onset_s);
        vec![
            format!(
                "worst stall {} (without a fresh command, or a task released that late), the barrier tolerates about {} (least at onset {} s): {}",
                ms(self.stall.measured),
                ms(self.stall.tolerated),
                worst_onset,
                x(&self.stall)
            ),
            format!(
                "sustained lateness {} (p99 release jitter), the barrier tolerates a constant command delay of about {}: {}",
                ms(self.lateness.measured),
                ms(self.lateness.tolerated),
                x(&self.lateness)
            ),
            format!(
                "miss rate {:.2e}, the barrier tolerates about {:.2} of the commands dropped: {}",
                self.misses.measured,
                self.misses.tolerated,
                x(&self.misses)
            ),
        ]
    }
}

/// Whether the barrier held (and the state stayed finite) in one in-process run.
fn holds(cfg: &Config, tm: &TimingModel, runs: &mut u64) -> Result<bool> {
    *runs += 1;
    let (r, _) = inprocess::run_with(cfg, None, tm)?;
    Ok(r.fleet.constraint_ratio < 1.0 && r.fleet.nonfinite_state_samples == 0)
}

/// `cfg` shortened to `duration` (at least one step).
fn shortened(cfg: &Config, duration: f64) -> Config {
    let mut c = cfg.clone();
    c.duration = duration.min(cfg.duration).max(cfg.step);
    c
}

/// The largest integer in `[lo, cap]` for which `ok` holds, given `ok(lo)`: doubling from
/// `start`, then bisecting to within 5 % (at least one step). Returns (largest held,
/// smallest broken).
fn search(
    lo: u64,
    start: u64,
    cap: u64,
    mut ok: impl FnMut(u64) -> Result<bool>,
) -> Result<(u64, Option<u64>)> {
    let (mut lo, mut hi) = (lo, None);
    let mut x = start.max(lo + 1).min(cap);
    loop {
        if ok(x)? {
            lo = x;
            if x >= cap {
                break;
            }
            x = (x * 2).min(cap);
        } else {
            hi = Some(x);
            break;
        }
    }
    if let Some(mut h) = hi {
        while h - lo > (lo / 20).max(1) {
            let mid = lo + (h - lo) / 2;
            if ok(mid)? {
                lo = mid;
            } else {
                h = mid;
            }
        }
        hi = Some(h);
    }
    Ok((lo, hi))
}

/// One of the searches of [`tolerances`], independent of the others.
#[derive(Debug, Clone, Copy)]
enum Search {
    /// The stall tolerance at this onset (s).
    Stall(f64),
    /// The constant command delay.
    Delay,
    /// The drop probability.
    Drop,
}

/// What one search found: (largest held, smallest broken), in steps or percent.
type Found = (u64, Option<u64>);

/// The control's tolerances for `cfg`, searched in-process: the searches (one per stall
/// onset, the delay and the drops) are independent and run side by side, a thread each;
/// `search_cpu_s` is the sum of their CPU times.
pub fn tolerances(cfg: &Config) -> Result<Tolerances> {
    Ok(assemble(cfg, &searched(cfg)?))
}

/// The searches of [`tolerances`] for `cfg`, in [`jobs`] order.
fn jobs(cfg: &Config) -> Vec<Search> {
    let mut onsets: Vec<f64> = cfg
        .budget
        .stall_onsets_s
        .iter()
        .copied()
        .filter(|&t| t < cfg.duration)
        .collect();
    if onsets.is_empty() {
        onsets.push(cfg.duration / 2.0);
    }
    // The longest first: the late onsets' runs are the longest.
    let mut jobs: Vec<Search> = onsets.iter().rev().map(|&t| Search::Stall(t)).collect();
    jobs.extend([Search::Delay, Search::Drop]);
    jobs
}

/// What the searches found, as integers (steps or percent, one per [`jobs`] entry), and
/// what they cost: what the cache keeps, so that the tolerances assembled from it are
/// those of the search, bit for bit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct Searched {
    found: Vec<Found>,
    runs: u64,
    cpu_s: f64,
}

/// The CPU time of the calling thread (s; 0 without schedstats): the scheduler's own
/// count ([`flotilla_runtime::procfs::ThreadSched`]).
fn thread_cpu_s() -> f64 {
    flotilla_runtime::procfs::ThreadSched::open()
        .and_then(|t| t.read())
        .map_or(0.0, |c| c.exec_ns as f64 * 1e-9)
}

/// Runs the searches of `cfg` side by side, one thread each (at most 10: 8 onsets, the
/// delay and the drops). Not one thread per cpu: beside a lockstep run the launcher's
/// threads are kept on the cpus the chain leaves (one, on two cpus), and a pool sized
/// then would stay that small after the loop, when both cpus are free again and the
/// launcher waits for the search; threads of their own are spread over every cpu the
/// moment the launcher's mask is restored. Each search is deterministic and independent
/// of the others, so how they share the cpus changes no result.
fn searched(cfg: &Config) -> Result<Searched> {
    let jobs = jobs(cfg);
    let out: Vec<(Result<Found>, u64, f64)> = std::thread::scope(|s| {
        let handles: Vec<_> = jobs
            .iter()
            .map(|&j| {
                s.spawn(move || {
                    let c0 = thread_cpu_s();
                    let mut runs = 0;
                    let r = run_search(cfg, j, &mut runs);
                    (r, runs, thread_cpu_s() - c0)
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| h.join().unwrap_or_else(|p| std::panic::resume_unwind(p)))
            .collect()
    });
    let (mut runs, mut cpu_s, mut found) = (0, 0.0, Vec::with_capacity(jobs.len()));
    for (r, n, s) in out {
        runs += n;
        cpu_s += s;
        found.push(r?);
    }
    Ok(Searched { found, runs, cpu_s })
}

/// The tolerances of `cfg` from what its searches found.
fn assemble(cfg: &Config, s: &Searched) -> Tolerances {
    let h = cfg.step;
    let (mut stall_onsets, mut delay, mut drop) = (Vec::new(), 0, 0);
    for (&j, &(lo, hi)) in jobs(cfg).iter().zip(&s.found) {
        match j {
            Search::Stall(onset) => stall_onsets.push(StallTolerance {
                onset_s: onset,
                tolerated_s: lo as f64 * h,
                broke_at_s: hi.map(|x| x as f64 * h),
            }),
            Search::Delay => delay = lo,
            Search::Drop => drop = lo,
        }
    }
    stall_onsets.reverse(); // in the onsets' order
    Tolerances {
        stall_s: stall_onsets
            .iter()
            .map(|o| o.tolerated_s)
            .fold(f64::INFINITY, f64::min),
        stall_onsets,
        delay_s: delay as f64 * h,
        drop_prob: drop as f64 / 100.0,
        runs: s.runs,
        search_cpu_s: s.cpu_s,
        from_cache: false,
    }
}

/// The format of a cache entry; a new one makes every older entry a miss.
const CACHE_FORMAT: u32 = 1;

/// The folder the timing budget's cache lives in: `$FLOTILLA_CACHE`, else
/// `$XDG_CACHE_HOME/flotilla`, else `~/.cache/flotilla` (`None`: none of them is set).
pub fn cache_dir() -> Option<PathBuf> {
    let var = |k: &str| {
        std::env::var_os(k)
            .filter(|v| !v.is_empty())
            .map(PathBuf::from)
    };
    var("FLOTILLA_CACHE")
        .or_else(|| var("XDG_CACHE_HOME").map(|d| d.join("flotilla")))
        .or_else(|| var("HOME").map(|d| d.join(".cache").join("flotilla")))
}

/// The cache key of `cfg`'s tolerances searched by build `build_id`: SHA-256 (hex) of
/// the entry format, the build's fingerprint and the configuration's own hash
/// ([`Config::hash`]: every field but `[record]`, which says what is written, not what
/// runs); `None` for a configuration carrying a study (never read from a file: the
/// search sets its own).
pub fn cache_key(cfg: &Config, build_id: &str) -> Option<String> {
    use sha2::{Digest, Sha256};
    if cfg.study != Study::default() {
        return None;
    }
    let d = Sha256::digest(
        format!(
            "flotilla budget cache {CACHE_FORMAT}\n{build_id}\n{}",
            cfg.hash()
        )
        .as_bytes(),
    );
    Some(d.iter().map(|b| format!("{b:02x}")).collect())
}

/// One cache file: the key it was written for, and what the searches found.
#[derive(Serialize, Deserialize)]
struct CacheEntry {
    format: u32,
    key: String,
    searched: Searched,
}

/// [`tolerances`], through the cache in `dir` ([`cache_dir`] when a launch calls it) for
/// the build `build_id` ([`crate::launch::build_id`]): an entry for this configuration
/// and build gives the tolerances, with `from_cache` set; otherwise the search runs and
/// its result is stored. The entry keeps the searches' integer results, and the
/// tolerances are assembled from them as after a search, so they are the same to the
/// bit (the time the search took, `search_cpu_s`, is read back to within a rounding).
/// Without a build fingerprint or a folder it only searches. A cache that cannot be read
/// or written is a warning on stderr, never an error; an entry that does not parse, or
/// names another key, or does not fit the configuration, is ignored and written over.
pub fn tolerances_cached(
    cfg: &Config,
    build_id: Option<&str>,
    dir: Option<&std::path::Path>,
) -> Result<Tolerances> {
    let (Some(dir), Some(key)) = (dir, build_id.and_then(|b| cache_key(cfg, b))) else {
        return tolerances(cfg);
    };
    let path = dir.join(format!("budget-{key}.json"));
    match std::fs::read(&path) {
        Ok(bytes) => match serde_json::from_slice::<CacheEntry>(&bytes) {
            Ok(e)
                if e.format == CACHE_FORMAT
                    && e.key == key
                    && e.searched.found.len() == jobs(cfg).len() =>
            {
                return Ok(Tolerances {
                    from_cache: true,
                    ..assemble(cfg, &e.searched)
                });
            }
            _ => eprintln!(
                "flotilla: warning: ignoring the unreadable timing-budget cache entry {} (searching again)",
                path.display()
            ),
        },
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
        Err(e) => eprintln!(
            "flotilla: warning: cannot read the timing-budget cache {}: {e} (searching again)",
            path.display()
        ),
    }
    let searched = searched(cfg)?;
    let t = assemble(cfg, &searched);
    let entry = CacheEntry {
        format: CACHE_FORMAT,
        key,
        searched,
    };
    let stored = std::fs::create_dir_all(dir)
        .map_err(|e| format!("{e}"))
        .and_then(|()| serde_json::to_vec_pretty(&entry).map_err(|e| format!("{e}")))
        .and_then(|bytes| {
            // Over an entry that did not parse, too (a rename replaces it).
            flotilla_runtime::files::write_atomic(&path, &bytes).map_err(|e| format!("{e}"))
        });
    match stored {
        Ok(()) => prune_cache(dir, CACHE_KEEP),
        Err(e) => eprintln!(
            "flotilla: warning: cannot write the timing-budget cache {}: {e}",
            path.display()
        ),
    }
    Ok(t)
}

/// Entries the cache keeps: every build and configuration searched is a new entry
/// (a few KB), so without a bound a developer's cache would grow with every rebuild.
const CACHE_KEEP: usize = 32;

/// Removes all but the `keep` newest (by modification time) `budget-*.json` entries of
/// the cache folder `dir`, after a store. Other files are left alone; a file that cannot
/// be listed or removed is skipped (another launch may be pruning the same folder).
fn prune_cache(dir: &std::path::Path, keep: usize) {
    let Ok(list) = std::fs::read_dir(dir) else {
        return;
    };
    let mut entries: Vec<(std::time::SystemTime, PathBuf)> = list
        .filter_map(|e| e.ok())
        .filter(|e| {
            let name = e.file_name();
            let name = name.to_string_lossy();
            name.starts_with("budget-") && name.ends_with(".json")
        })
        .filter_map(|e| {
            let meta = e.metadata().ok().filter(|m| m.is_file())?;
            Some((meta.modified().ok()?, e.path()))
        })
        .collect();
    if entries.len() <= keep {
        return;
    }
    // Newest first; the name breaks ties, so that the order does not depend on the
    // listing's.
    entries.sort_by(|a, b| b.0.cmp(&a.0).then_with(|| a.1.cmp(&b.1)));
    for (_, path) in entries.into_iter().skip(keep) {
        let _ = std::fs::remove_file(path);
    }
}

/// One search of [`tolerances`], counting its in-process runs into `runs`.
fn run_search(cfg: &Config, job: Search, runs: &mut u64) -> Result<Found> {
    let h = cfg.step;
    let cap = ((cfg.budget.max_stall_s / h).round() as u64).max(1);
    let ideal = TimingModel::ideal();
    let short = shortened(cfg, 10.0);
    match job {
        Search::Stall(onset) => {
            let at = (onset / h).round() as u64;
            let start = ((0.01 / h).round() as u64).max(1);
            search(0, start, cap, |len| {
                let mut c = shortened(cfg, onset + len as f64 * h + 2.0);
                c.study = Study {
                    failsafe: true,
                    inject: vec![Injection {
                        tasks: vec!["controller".into()],
                        stall_cycles: len.min(u32::MAX as u64) as u32,
                        stall_at: Some(at),
                        ..Injection::default()
                    }],
                    ..Study::default()
                };
                holds(&c, &ideal, runs)
            })
        }
        Search::Delay => search(0, 1, cap, |d| {
            let tm = TimingModel {
                delay_steps: d as usize,
                ..TimingModel::ideal()
            };
            holds(&short, &tm, runs)
        }),
        // Drop probabilities in percent, up to 90 %.
        Search::Drop => search(0, 5, 90, |p| {
            let tm = TimingModel {
                drop_prob: p as f64 / 100.0,
                ..TimingModel::ideal()
            };
            holds(&short, &tm, runs)
        }),
    }
}

/// What a launch measured, for [`margins`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measured {
    /// The longest run of plant cycles a vessel got no fresh command.
    pub longest_stale_cycles: u64,
    /// The worst release jitter of any control task (ns): a one-off stall of that length.
    pub worst_jitter_ns: u64,
    /// The worst 99th percentile of release jitter of any control task (ns): a lateness
    /// sustained over 1 % of the cycles.
    pub sustained_jitter_ns: u64,
    /// Deadline misses over all tasks.
    pub misses: u64,
    /// Cycles over all tasks.
    pub cycles: u64,
}

/// The margins of a launch of `cfg` that measured `m`, against tolerances `t`.
pub fn margins(cfg: &Config, t: Tolerances, m: Measured) -> Margins {
    let h = cfg.step;
    let capped_stall = t.stall_onsets.iter().any(|o| o.broke_at_s.is_none());
    let margin = |measured: f64, floor: f64, tolerated: f64, capped: bool| {
        let at = measured.max(floor);
        Margin {
            measured,
            tolerated,
            margin: tolerated / at,
            at_least: capped || measured < floor,
        }
    };
    let cap = cfg.budget.max_stall_s;
    Margins {
        // A gap between fresh commands is the stale run plus the cycle that ends it; a
        // task released that late once stalls its output as long.
        stall: margin(
            ((m.longest_stale_cycles + 1) as f64 * h).max(m.worst_jitter_ns as f64 * 1e-9),
            h,
            t.stall_s,
            capped_stall && t.stall_s >= cap - h,
        ),
        lateness: margin(
            m.sustained_jitter_ns as f64 * 1e-9,
            1e-6,
            t.delay_s,
            t.delay_s >= cap - h,
        ),
        misses: margin(
            m.misses as f64 / m.cycles.max(1) as f64,
            1.0 / m.cycles.max(1) as f64,
            t.drop_prob,
            t.drop_prob >= 0.9,
        ),
        min_margin: cfg.budget.min_margin,
        tolerances: t,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_search_brackets_the_threshold_within_five_percent() {
        for threshold in [1u64, 7, 130, 999] {
            let (lo, hi) = search(0, 10, 2000, |x| Ok(x <= threshold)).unwrap();
            let hi = hi.unwrap();
            // lo held, hi broke, and they are within 5 % (one step at least).
            assert!(lo <= threshold && hi > threshold, "{threshold}: {lo} {hi}");
            assert!(hi - lo <= (lo / 20).max(1), "{threshold}: {lo} {hi}");
        }
        // Never broken up to the cap: the cap, and no break.
        assert_eq!(search(0, 10, 2000, |_| Ok(true)).unwrap(), (2000, None));
        // Broken at once: nothing held beyond the known-good lower end.
        assert_eq!(search(0, 10, 2000, |_| Ok(false)).unwrap().0, 0);
    }

    #[test]
    fn a_cached_budget_equals_a_fresh_one_and_a_bad_cache_is_no_error() {
        let dir =
            std::env::temp_dir().join(format!("flotilla-budget-cache-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let mut cfg = Config::paper();
        cfg.duration = 1.5;
        let fresh = tolerances(&cfg).unwrap();
        assert!(!fresh.from_cache && fresh.runs > 0);
        // A miss searches and stores; the next call reads what the miss found.
        let first = tolerances_cached(&cfg, Some("build-a"), Some(&dir)).unwrap();
        assert!(!first.from_cache);
        let again = tolerances_cached(&cfg, Some("build-a"), Some(&dir)).unwrap();
        assert!(again.from_cache);
        // Bit for bit, but the time the search took (read back to within a rounding).
        assert!((again.search_cpu_s - first.search_cpu_s).abs() <= 1e-9 * first.search_cpu_s);
        assert_eq!(
            Tolerances {
                from_cache: false,
                search_cpu_s: first.search_cpu_s,
                ..again.clone()
            },
            first
        );
        // The search is deterministic: the cached figures are those of a fresh search.
        let same = |a: &Tolerances, b: &Tolerances| {
            (&a.stall_onsets, a.stall_s, a.delay_s, a.drop_prob, a.runs)
                == (&b.stall_onsets, b.stall_s, b.delay_s, b.drop_prob, b.runs)
        };
        assert!(same(&again, &fresh), "{again:?} against {fresh:?}");
        // Another build or another configuration is another key.
        let key = cache_key(&cfg, "build-a").unwrap();
        assert_ne!(cache_key(&cfg, "build-b").unwrap(), key);
        let mut other = cfg.clone();
        other.budget.min_margin += 1.0;
        assert_ne!(cache_key(&other, "build-a").unwrap(), key);
        assert!(
            !tolerances_cached(&cfg, Some("build-b"), Some(&dir))
                .unwrap()
                .from_cache
        );
        // A corrupt entry is ignored and written over.
        let path = dir.join(format!("budget-{key}.json"));
        std::fs::write(&path, b"{\"format\": 1, \"key\": tru").unwrap();
        let redone = tolerances_cached(&cfg, Some("build-a"), Some(&dir)).unwrap();
        assert!(!redone.from_cache && same(&redone, &fresh));
        assert!(
            tolerances_cached(&cfg, Some("build-a"), Some(&dir))
                .unwrap()
                .from_cache
        );
        // An entry of another key under this name (a copied file) is not taken.
        let other_key = cache_key(&cfg, "build-b").unwrap();
        std::fs::copy(dir.join(format!("budget-{other_key}.json")), &path).unwrap();
        assert!(
            !tolerances_cached(&cfg, Some("build-a"), Some(&dir))
                .unwrap()
                .from_cache
        );
        // A folder that cannot be written (a file in its place) is a warning, not an error.
        let blocked = dir.join("blocked");
        std::fs::write(&blocked, b"a file").unwrap();
        let t = tolerances_cached(&cfg, Some("build-a"), Some(&blocked.join("sub"))).unwrap();
        assert!(!t.from_cache && same(&t, &fresh));
        // No fingerprint, no cache.
        assert!(
            !tolerances_cached(&cfg, None, Some(&dir))
                .unwrap()
                .from_cache
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn the_cache_keeps_its_newest_entries_and_nothing_else_is_touched() {
        let dir =
            std::env::temp_dir().join(format!("flotilla-budget-prune-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let base = std::time::SystemTime::now() - std::time::Duration::from_secs(10_000);
        let entry = |i: u64| dir.join(format!("budget-{i:04}.json"));
        for i in 0..40u64 {
            let f = std::fs::File::create(entry(i)).unwrap();
            // Entry i is i seconds newer than entry 0.
            f.set_modified(base + std::time::Duration::from_secs(i))
                .unwrap();
        }
        // Not an entry: never removed, however old.
        let other = dir.join("notes.txt");
        std::fs::write(&other, b"keep me").unwrap();
        std::fs::File::options()
            .write(true)
            .open(&other)
            .unwrap()
            .set_modified(base - std::time::Duration::from_secs(1))
            .unwrap();
        prune_cache(&dir, 32);
        for i in 0..40u64 {
            assert_eq!(entry(i).exists(), i >= 8, "entry {i}");
        }
        assert!(other.exists());
        // Under the bound nothing goes.
        prune_cache(&dir, 32);
        assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 33);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn margins_are_tolerance_over_measured_and_flag_lower_bounds() {
        let cfg = Config::paper();
        let t = Tolerances {
            stall_onsets: vec![StallTolerance {
                onset_s: 5.0,
                tolerated_s: 0.3,
                broke_at_s: Some(0.31),
            }],
            stall_s: 0.3,
            delay_s: 0.006,
            drop_prob: 0.4,
            runs: 1,
            search_cpu_s: 0.0,
            from_cache: false,
        };
        let m = margins(
            &cfg,
            t,
            Measured {
                longest_stale_cycles: 3,
                worst_jitter_ns: 2_000_000,
                sustained_jitter_ns: 2_000_000,
                misses: 0,
                cycles: 1000,
            },
        );
        assert!((m.stall.measured - 0.004).abs() < 1e-12);
        assert!((m.stall.margin - 75.0).abs() < 1e-9 && !m.stall.at_least);
        assert!((m.lateness.margin - 3.0).abs() < 1e-9);
        // No miss: against one miss in the run, as a lower bound.
        assert!((m.misses.margin - 400.0).abs() < 1e-9 && m.misses.at_least);
        assert!(m.below().is_empty());
        let strict = Margins {
            min_margin: 100.0,
            ..m.clone()
        };
        assert_eq!(strict.below(), ["stall", "lateness"]);
        assert!(m.lines()[0].contains("margin 75.0x"), "{:?}", m.lines());
        // One release 60 ms late is a 60-ms stall, not a constant delay of 60 ms: it is
        // held against the stall tolerance; the lateness margin takes the 99th percentile.
        let once = margins(
            &cfg,
            m.tolerances.clone(),
            Measured {
                longest_stale_cycles: 3,
                worst_jitter_ns: 60_000_000,
                sustained_jitter_ns: 200_000,
                misses: 0,
                cycles: 1000,
            },
        );
        assert!((once.stall.measured - 0.06).abs() < 1e-12);
        assert!((once.stall.margin - 5.0).abs() < 1e-9);
        assert!((once.lateness.measured - 0.0002).abs() < 1e-12);
        assert!((once.lateness.margin - 30.0).abs() < 1e-9);
    }
}
