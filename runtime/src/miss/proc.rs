//! Parsers of the two `/proc` files the miss sampler reads: the per-cpu times of
//! `/proc/stat` (steal, irq, softirq) and the per-cpu counts of `/proc/interrupts`.
//!
//! Both parse text (fixed text in the tests) and never fail: a line they do not
//! understand is skipped, a cpu they do not find reads as absent.

/// One cpu's line of `/proc/stat`, the fields the sampler keeps, in ns (the file counts
/// in `USER_HZ` ticks, converted with [`TICK_NS`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CpuTimes {
    /// Time servicing hardware interrupts (field 6).
    pub irq_ns: u64,
    /// Time servicing softirqs (field 7).
    pub softirq_ns: u64,
    /// Time stolen by the hypervisor for other guests (field 8).
    pub steal_ns: u64,
}

/// ns per `USER_HZ` tick of `/proc/stat` (`USER_HZ` is 100 on every Linux ABI).
pub const TICK_NS: u64 = 10_000_000;

/// Parses the `cpuN` lines of `/proc/stat` into `out` (index N); the aggregate `cpu`
/// line is skipped. `out` is resized to the highest cpu seen plus one (cpus missing from
/// the text stay zero), without allocating when it is large enough already.
pub fn parse_stat(text: &str, out: &mut Vec<CpuTimes>) {
    out.iter_mut().for_each(|c| *c = CpuTimes::default());
    for line in text.lines() {
        let Some(rest) = line
            .strip_prefix("cpu")
            .filter(|r| r.starts_with(|c: char| c.is_ascii_digit()))
        else {
            continue; // the aggregate `cpu` line, or not a cpu
        };
        let mut f = rest.split_ascii_whitespace();
        let Some(Ok(cpu)) = f.next().map(str::parse::<usize>) else {
            continue;
        };
        // user nice system idle iowait irq softirq steal ...
        let mut v = [0u64; 8];
        let mut n = 0;
        for (slot, x) in v.iter_mut().zip(f) {
            match x.parse() {
                Ok(x) => {
                    *slot = x;
                    n += 1;
                }
                Err(_) => break,
            }
        }
        if n < 7 {
            continue;
        }
        if out.len() <= cpu {
            out.resize(cpu + 1, CpuTimes::default());
        }
        out[cpu] = CpuTimes {
            irq_ns: v[5] * TICK_NS,
            softirq_ns: v[6] * TICK_NS,
            steal_ns: v[7] * TICK_NS, // absent before Linux 2.6.11: 0
        };
    }
}

/// The layout of `/proc/interrupts`: its cpu columns and its sources (the first column
/// with a short description), read once at the start; later samples are parsed against it
/// ([`parse_interrupts`]).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct IrqLayout {
    /// The cpu of each count column (`CPU0 CPU1 ...` of the header).
    pub cpus: Vec<usize>,
    /// One name per source line, e.g. `LOC (Local timer interrupts)` or
    /// `28 (virtio0-config)`.
    pub sources: Vec<String>,
}

impl IrqLayout {
    /// The layout of a `/proc/interrupts` text (no cpu header: empty).
    pub fn of(text: &str) -> IrqLayout {
        let mut lines = text.lines();
        let cpus: Vec<usize> = lines
            .next()
            .unwrap_or("")
            .split_ascii_whitespace()
            .filter_map(|c| c.strip_prefix("CPU")?.parse().ok())
            .collect();
        if cpus.is_empty() {
            return IrqLayout::default();
        }
        let mut sources = Vec::new();
        for line in lines {
            let Some((id, rest)) = line.split_once(':') else {
                continue;
            };
            let id = id.trim();
            let mut f = rest.split_ascii_whitespace();
            // Skip the counts (as many as there are cpus, fewer on ERR/MIS lines).
            let mut counts = 0;
            let mut desc = Vec::new();
            for x in f.by_ref() {
                if counts < cpus.len() && x.parse::<u64>().is_ok() {
                    counts += 1;
                } else {
                    desc.push(x);
                    break;
                }
            }
            desc.extend(f);
            let desc = desc.join(" ");
            sources.push(if desc.is_empty() {
                id.to_owned()
            } else {
                format!("{id} ({desc})")
            });
        }
        IrqLayout { cpus, sources }
    }

    /// Number of counts of one sample: one per source and cpu column.
    pub fn words(&self) -> usize {
        self.cpus.len() * self.sources.len()
    }
}

/// Parses the counts of a `/proc/interrupts` text into `out` (source-major: the count of
/// source s on column c at `s * cpus + c`, [`IrqLayout::words`] words), against the
/// `layout` read at the start. A source line that is missing or new (a device added
/// meanwhile) leaves its words zero; returns whether the text matched the layout exactly.
pub fn parse_interrupts(text: &str, layout: &IrqLayout, out: &mut [u64]) -> bool {
    out.iter_mut().for_each(|w| *w = 0);
    let nc = layout.cpus.len();
    let mut exact = true;
    let mut s = 0usize;
    for line in text.lines().skip(1) {
        let Some((_, rest)) = line.split_once(':') else {
            continue;
        };
        if s >= layout.sources.len() {
            exact = false;
            break;
        }
        for (c, x) in rest.split_ascii_whitespace().take(nc).enumerate() {
            match x.parse::<u64>() {
                Ok(v) => out[s * nc + c] = v,
                Err(_) => break,
            }
        }
        s += 1;
    }
    exact && s == layout.sources.len()
}

#[cfg(test)]
mod tests {
    use super::*;

    const STAT: &str = "cpu  6852918 0 755788 3037858 75575 0 29704 39426 0 0
cpu0 3317989 0 367429 1676076 24385 3 19598 20161 0 0
cpu1 3534928 0 388358 1361781 51189 0 10105 19265 0 0
intr 123 4 5
ctxt 99
";

    const IRQ: &str = "           CPU0       CPU1       
 24:          2          0  IO-APIC   5-edge      ACPI:Ged
 28:          0          7 PCI-MSIX-0000:00:01.0   0-edge      virtio0-config
NMI:          1          2   Non-maskable interrupts
LOC:    4005675    3980036   Local timer interrupts
RES:     812345     790001   Rescheduling interrupts
ERR:          0
MIS:          0
";

    #[test]
    fn stat_keeps_the_cpu_lines_in_ns() {
        let mut v = Vec::new();
        parse_stat(STAT, &mut v);
        assert_eq!(v.len(), 2);
        assert_eq!(
            v[0],
            CpuTimes {
                irq_ns: 3 * TICK_NS,
                softirq_ns: 19598 * TICK_NS,
                steal_ns: 20161 * TICK_NS
            }
        );
        assert_eq!(v[1].steal_ns, 19265 * TICK_NS);
        // A second parse reuses the vector; a truncated line is skipped.
        parse_stat("cpu1 1 2 3 4 5 6 7 8\ncpu0 1 2\n", &mut v);
        assert_eq!(v[0], CpuTimes::default());
        assert_eq!(v[1].steal_ns, 8 * TICK_NS);
        parse_stat("garbage\ncpux 1 2 3 4 5 6 7 8\n", &mut v);
        assert!(v.iter().all(|c| *c == CpuTimes::default()));
    }

    #[test]
    fn interrupts_parse_against_their_layout() {
        let l = IrqLayout::of(IRQ);
        assert_eq!(l.cpus, vec![0, 1]);
        assert_eq!(l.sources.len(), 7);
        assert_eq!(l.sources[0], "24 (IO-APIC 5-edge ACPI:Ged)");
        assert_eq!(l.sources[3], "LOC (Local timer interrupts)");
        assert_eq!(l.sources[5], "ERR");
        let mut w = vec![9; l.words()];
        assert!(parse_interrupts(IRQ, &l, &mut w));
        assert_eq!(&w[..4], &[2, 0, 0, 7]);
        assert_eq!(&w[6..8], &[4005675, 3980036]);
        assert_eq!(&w[10..], &[0, 0, 0, 0]);
        // A source added meanwhile: the known ones still read, the match is not exact.
        let more = format!("{IRQ}PIW:          5          6   Posted-interrupt wakeup event\n");
        assert!(!parse_interrupts(&more, &l, &mut w));
        assert_eq!(w[7], 3980036);
        assert_eq!(IrqLayout::of("no header\n"), IrqLayout::default());
    }
}
