//! Finding (or installing), running and parsing cyclictest (rt-tests).

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};

use crate::stats::UsBuckets;

/// Where cyclictest is, if anywhere on `PATH` or in the usual folders.
pub fn locate() -> Option<PathBuf> {
    let mut dirs: Vec<PathBuf> = std::env::var_os("PATH")
        .map(|p| std::env::split_paths(&p).collect())
        .unwrap_or_default();
    for d in ["/usr/bin", "/usr/sbin", "/usr/local/bin", "/usr/local/sbin"] {
        dirs.push(PathBuf::from(d));
    }
    dirs.into_iter()
        .map(|d| d.join("cyclictest"))
        .find(|p| p.is_file())
}

/// Finds cyclictest; when it is missing, `install` is set and we are root, runs
/// `apt-get install -y rt-tests` (after `apt-get update` if the first attempt fails).
/// Returns the path or why there is none, and what was done.
pub fn ensure(install: bool) -> (Result<PathBuf, String>, Vec<String>) {
    let mut notes = Vec::new();
    if let Some(p) = locate() {
        return (Ok(p), notes);
    }
    // SAFETY: geteuid has no failure mode.
    let root = unsafe { libc::geteuid() } == 0;
    if !install {
        return (
            Err("cyclictest not installed (installation not requested)".into()),
            notes,
        );
    }
    if !root {
        return (
            Err("cyclictest not installed and not root: cannot apt-get install rt-tests".into()),
            notes,
        );
    }
    let apt = |args: &[&str]| {
        Command::new("apt-get")
            .args(args)
            .env("DEBIAN_FRONTEND", "noninteractive")
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .status()
            .map(|s| s.success())
            .unwrap_or(false)
    };
    notes.push("cyclictest missing: running apt-get install -y rt-tests".into());
    let mut ok = apt(&["install", "-y", "rt-tests"]);
    if !ok {
        notes.push("apt-get install failed: running apt-get update and retrying".into());
        ok = apt(&["update"]) && apt(&["install", "-y", "rt-tests"]);
    }
    match (ok, locate()) {
        (true, Some(p)) => {
            notes.push(format!("installed rt-tests: {}", p.display()));
            (Ok(p), notes)
        }
        _ => (
            Err("cyclictest not installed and apt-get install -y rt-tests failed".into()),
            notes,
        ),
    }
}

/// First line of `cyclictest --help` (e.g. `cyclictest V 2.40`).
pub fn version(path: &Path) -> String {
    Command::new(path)
        .arg("--help")
        .output()
        .ok()
        .and_then(|o| {
            let text = String::from_utf8_lossy(&o.stdout).into_owned()
                + &String::from_utf8_lossy(&o.stderr);
            text.lines()
                .find(|l| l.contains("cyclictest V"))
                .map(|l| l.trim().to_owned())
        })
        .unwrap_or_else(|| "unknown version".into())
}

/// What one cyclictest run printed, per thread.
#[derive(Debug, Clone, PartialEq)]
pub struct Parsed {
    /// Histogram per thread (overflow count and max from the footer).
    pub threads: Vec<UsBuckets>,
    /// `# Min Latencies` per thread, us.
    pub min_us: Vec<u64>,
    /// `# Avg Latencies` per thread, us.
    pub avg_us: Vec<u64>,
    /// The `# /dev/cpu_dma_latency set to ...` line, if printed.
    pub dma_latency: Option<String>,
}

fn footer_numbers(line: &str) -> Result<Vec<u64>> {
    let (_, rest) = line.split_once(':').context("footer line without ':'")?;
    rest.split_whitespace()
        .map(|v| v.parse::<u64>().with_context(|| format!("number {v:?}")))
        .collect()
}

/// Parses the output of `cyclictest -q -h H -t N`: `H` bucket lines of `index count...` and
/// the `# Total/Min/Avg/Max Latencies/Histogram Overflows` footer.
pub fn parse(text: &str, hist_len: usize, threads: usize) -> Result<Parsed> {
    let mut hist: Vec<UsBuckets> = (0..threads).map(|_| UsBuckets::new(hist_len)).collect();
    let mut totals = None;
    let mut max = None;
    let mut min = None;
    let mut avg = None;
    let mut overflows = None;
    let mut dma_latency = None;
    let mut bucket_lines = 0usize;
    for line in text.lines() {
        let l = line.trim();
        if l.is_empty() {
            continue;
        }
        if let Some(tail) = l.strip_prefix('#') {
            let tail = tail.trim();
            if tail.starts_with("/dev/cpu_dma_latency") {
                dma_latency = Some(tail.to_owned());
            } else if tail.starts_with("Total:") {
                totals = Some(footer_numbers(tail)?);
            } else if tail.starts_with("Min Latencies:") {
                min = Some(footer_numbers(tail)?);
            } else if tail.starts_with("Avg Latencies:") {
                avg = Some(footer_numbers(tail)?);
            } else if tail.starts_with("Max Latencies:") {
                max = Some(footer_numbers(tail)?);
            } else if tail.starts_with("Histogram Overflows:") {
                overflows = Some(footer_numbers(tail)?);
            }
            continue;
        }
        if !l.as_bytes()[0].is_ascii_digit() {
            continue;
        }
        let mut it = l.split_whitespace();
        let idx: usize = it
            .next()
            .and_then(|v| v.parse().ok())
            .with_context(|| format!("bucket line {l:?}"))?;
        let counts: Vec<u64> = it
            .map(|v| {
                v.parse::<u64>()
                    .with_context(|| format!("bucket line {l:?}"))
            })
            .collect::<Result<_>>()?;
        if counts.len() != threads {
            bail!(
                "bucket line {l:?} has {} counts, expected {threads}",
                counts.len()
            );
        }
        if idx >= hist_len {
            bail!("bucket {idx} beyond the histogram length {hist_len}");
        }
        for (h, c) in hist.iter_mut().zip(counts) {
            h.counts[idx] += c;
        }
        bucket_lines += 1;
    }
    if bucket_lines == 0 {
        bail!("no histogram lines in cyclictest's output");
    }
    let need = |v: Option<Vec<u64>>, what: &str| -> Result<Vec<u64>> {
        let v = v.with_context(|| format!("cyclictest printed no '# {what}' line"))?;
        if v.len() != threads {
            bail!("'# {what}' has {} values, expected {threads}", v.len());
        }
        Ok(v)
    };
    let totals = need(totals, "Total")?;
    let max = need(max, "Max Latencies")?;
    let overflows = need(overflows, "Histogram Overflows")?;
    let min = need(min, "Min Latencies")?;
    let avg = need(avg, "Avg Latencies")?;
    for (j, h) in hist.iter_mut().enumerate() {
        let in_hist: u64 = h.counts.iter().sum();
        if in_hist != totals[j] {
            bail!(
                "thread {j}: histogram holds {in_hist} samples but '# Total' says {}",
                totals[j]
            );
        }
        h.overflow = overflows[j];
        h.max_us = max[j];
    }
    Ok(Parsed {
        threads: hist,
        min_us: min,
        avg_us: avg,
        dma_latency,
    })
}

/// Kills and reaps cyclictest when dropped before it finished.
struct Guard(Option<Child>);

impl Drop for Guard {
    fn drop(&mut self) {
        if let Some(mut c) = self.0.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// Output of one cyclictest run.
pub struct RunOutput {
    /// The command line.
    pub command: String,
    /// Parsed histogram.
    pub parsed: Parsed,
    /// Whatever it wrote to stderr (warnings).
    pub stderr: String,
}

/// Runs `path args...`, expecting it to finish within `expected + 30 s`, and parses its
/// histogram.
pub fn run(
    path: &Path,
    args: &[String],
    expected: Duration,
    hist_len: usize,
    threads: usize,
) -> Result<RunOutput> {
    let command = std::iter::once(path.display().to_string())
        .chain(args.iter().cloned())
        .collect::<Vec<_>>()
        .join(" ");
    let mut guard = Guard(Some(
        Command::new(path)
            .args(args)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .with_context(|| format!("starting {command}"))?,
    ));
    let child = guard.0.as_mut().expect("just spawned");
    let mut out_pipe = child.stdout.take().expect("piped");
    let mut err_pipe = child.stderr.take().expect("piped");
    // Read both pipes while it runs (its histogram is larger than a pipe buffer).
    let out_reader = std::thread::spawn(move || {
        let mut s = String::new();
        let _ = out_pipe.read_to_string(&mut s);
        s
    });
    let err_reader = std::thread::spawn(move || {
        let mut s = String::new();
        let _ = err_pipe.read_to_string(&mut s);
        s
    });
    let deadline = Instant::now() + expected + Duration::from_secs(30);
    let status = loop {
        if let Some(s) = child.try_wait()? {
            guard.0 = None;
            break s;
        }
        if Instant::now() > deadline {
            drop(guard);
            bail!("{command} did not finish in time; killed");
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let stdout = out_reader.join().unwrap_or_default();
    let stderr = err_reader.join().unwrap_or_default();
    if !status.success() {
        bail!(
            "{command} exited with {status}: {}",
            stderr.trim().replace('\n', " | ")
        );
    }
    let parsed = parse(&stdout, hist_len, threads)
        .with_context(|| format!("parsing the output of {command}"))?;
    Ok(RunOutput {
        command,
        parsed,
        stderr,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::stats::BucketValue;

    const SAMPLE: &str = "# /dev/cpu_dma_latency set to 0us
# Histogram
000000 000000\t000000
000001 000002\t000000
000002 000005\t000001
000003 000001\t000003
# Total: 000000008 000000004
# Min Latencies: 00001 00002
# Avg Latencies: 00002 00002
# Max Latencies: 00057 00003
# Histogram Overflows: 00001 00000
# Histogram Overflow at cycle number:
# Thread 0: 00007
# Thread 1:
";

    #[test]
    fn parses_two_threads() {
        let p = parse(SAMPLE, 4, 2).unwrap();
        assert_eq!(p.threads.len(), 2);
        assert_eq!(p.threads[0].counts, vec![0, 2, 5, 1]);
        assert_eq!(p.threads[0].overflow, 1);
        assert_eq!(p.threads[0].max_us, 57);
        assert_eq!(p.threads[0].total(), 9);
        assert_eq!(p.threads[1].counts, vec![0, 0, 1, 3]);
        assert_eq!(p.threads[1].max_us, 3);
        assert_eq!(p.min_us, vec![1, 2]);
        assert_eq!(p.avg_us, vec![2, 2]);
        assert_eq!(
            p.dma_latency.as_deref(),
            Some("/dev/cpu_dma_latency set to 0us")
        );
        assert_eq!(p.threads[0].quantile(0.5), Some(BucketValue::Us(2)));
        assert_eq!(p.threads[0].quantile(0.99), Some(BucketValue::AtLeast(4)));
    }

    #[test]
    fn rejects_inconsistent_output() {
        assert!(parse(SAMPLE, 4, 1).is_err(), "thread count mismatch");
        assert!(parse(&SAMPLE.replace("000000008", "000000009"), 4, 2).is_err());
        assert!(parse("# Total: 1\n", 4, 1).is_err());
        assert!(parse(SAMPLE, 3, 2).is_err(), "bucket beyond length");
    }
}
