//! Process helpers shared by the benchmarks that start peer processes.

/// True when our child `pid` has exited and waits to be reaped (state `Z` in
/// `/proc/<pid>/stat`); false when it runs, or cannot be read.
pub fn is_zombie(pid: u32) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/stat"))
        .ok()
        .and_then(|s| {
            s.rsplit(')')
                .next()
                .and_then(|r| r.split_whitespace().next().map(|st| st == "Z"))
        })
        .unwrap_or(false)
}
