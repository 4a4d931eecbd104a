//! The limits the value checks hold a configuration to: magnitudes, the step, the run's
//! length and steps, its memory budget, the file's size, CPU indices.

/// The number of cpus a cpu set holds (glibc's `CPU_SETSIZE`): cpu indices are below it.
pub(super) const MAX_CPU_INDEX: usize = 1024;

/// The largest magnitude of any physical value of the configuration (masses, damping,
/// gains, bounds, positions, amplitudes, `tau_max`, ...): values beyond it overflow the
/// loop's arithmetic (1e308 gives NaN states at the first step) and are refused. 1e9 holds
/// any ship (the largest weigh about 5e8 kg); a value below it may still make the loop
/// diverge, which the run's verdict then reports (`numeric_fault`).
pub const MAX_MAGNITUDE: f64 = 1e9;

/// The shortest control step (s): 0.1 us (a launch also refuses a step shorter than its
/// tasks' measured execution time, and `duration` / `step` is bounded by [`MAX_STEPS`]).
pub const MIN_STEP_S: f64 = 1e-7;

/// The longest run (s): one day. Every task keeps a timeline of 0.1-s buckets (12 bytes
/// each) for the run's length, about 10 MB per task at this limit.
pub const MAX_DURATION_S: f64 = 86_400.0;

/// The most control steps of a run (duration / step), which bounds its time.
pub const MAX_STEPS: u64 = 100_000_000;

/// The memory budget of a run's preallocated buffers, summed over its processes (bytes):
/// 2 GiB. Each task preallocates its timeline (12 bytes per 0.1 s of the run) and its
/// timing log (8 bytes per word, 7 + inputs words per cycle, for `graph.timing_log_s`).
pub const MEMORY_BUDGET_BYTES: u64 = 2 << 30;

/// The largest configuration file read: 1 MiB.
pub const MAX_CONFIG_BYTES: u64 = flotilla_runtime::app::MAX_CONFIG_BYTES;

/// The most entries of `[[disturbance.sines]]` plus `[[disturbance.steps]]` (each is
/// evaluated by the plant at every step).
pub const MAX_DISTURBANCE_TERMS: usize = 64;
