//! Progress that a person reads, for the launcher's side only (the supervise loop of a
//! launch or soak, the rows of a sweep; never a task's step): an `indicatif` bar with its
//! ETA, the misses so far and the worst gauge so far (for the paper, |z|/bound) when stderr
//! is a terminal; a plain line at most every [`PLAIN_EVERY`] (or at every step of a
//! sweep) when it is not, so that a log of CI holds a readable trace and no escape codes.
//!
//! Lines that the launcher prints meanwhile (a restart, an outage, a resource check) go
//! through [`ProgressView::say`], which prints them above the bar.

use std::time::{Duration, Instant};

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

/// How often the plain line is printed when stderr is not a terminal.
pub const PLAIN_EVERY: Duration = Duration::from_secs(10);

/// Writes `text` to stderr, ignoring a failure: a reader of the launcher's stderr that
/// went away (a closed pipe) must not end the run, as `eprintln!` would (it panics).
fn err(text: &str) {
    use std::io::Write;
    let _ = std::io::stderr().write_all(text.as_bytes());
}

/// What the bar counts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Unit {
    /// Run time, in milliseconds (shown in seconds).
    RunMillis,
    /// Steps of a sweep (points, spot checks), each printed as a plain line.
    Steps,
}

/// A progress bar on a terminal, plain lines elsewhere, nothing when disabled.
#[derive(Debug)]
pub struct ProgressView {
    bar: Option<ProgressBar>,
    plain: bool,
    unit: Unit,
    total: u64,
    gauge: String,
    what: String,
    misses: u64,
    worst: f64,
    pos: u64,
    last_plain: Option<Instant>,
}

impl ProgressView {
    /// A view of `total` units of `unit` for `what` (e.g. `"run"`, `"sweep"`), with the
    /// gauge's name (e.g. `"|z|/bound"`). `enabled` false: prints nothing (but
    /// [`ProgressView::say`]). `bar` false on a terminal: the plain line, shown at most
    /// every 250 ms and redrawn in place (the launcher's short runs).
    pub fn new(what: &str, total: u64, unit: Unit, gauge: &str, enabled: bool, bar: bool) -> Self {
        let tty = std::io::IsTerminal::is_terminal(&std::io::stderr());
        let bar = (enabled && tty && bar).then(|| {
            let b = ProgressBar::with_draw_target(Some(total), ProgressDrawTarget::stderr());
            let template = match unit {
                Unit::RunMillis => "  {bar:32.cyan/blue} {percent:>3}%  {msg}  ETA {eta}",
                Unit::Steps => "  {bar:32.cyan/blue} {pos}/{len}  {msg}  ETA {eta}",
            };
            b.set_style(
                ProgressStyle::with_template(template)
                    .expect("a valid template")
                    .progress_chars("=> "),
            );
            b.enable_steady_tick(Duration::from_millis(250));
            b
        });
        ProgressView {
            bar,
            plain: enabled,
            unit,
            total,
            gauge: gauge.to_string(),
            what: what.to_string(),
            misses: 0,
            worst: 0.0,
            pos: 0,
            last_plain: None,
        }
    }

    /// Whether a bar is drawn.
    pub fn has_bar(&self) -> bool {
        self.bar.is_some()
    }

    /// The worst gauge so far.
    pub fn worst(&self) -> f64 {
        self.worst
    }

    fn text(&self, pos: u64) -> String {
        let what = if self.what.is_empty() {
            String::new()
        } else {
            format!("{} ", self.what)
        };
        let at = match self.unit {
            Unit::RunMillis => format!(
                "{what}t = {:6.2} / {:.1} s",
                pos as f64 / 1e3,
                self.total as f64 / 1e3
            ),
            Unit::Steps => format!("{what}{pos}/{}", self.total),
        };
        format!(
            "{at}   deadline misses {}   worst {} {:.3}",
            self.misses, self.gauge, self.worst
        )
    }

    /// The position now, the misses so far (a running total) and the gauge now (the view
    /// keeps its worst). `note` is appended to a sweep's plain line (the step just done).
    pub fn update(&mut self, pos: u64, misses: u64, gauge: f64, note: &str) {
        self.misses = self.misses.max(misses);
        // A NaN gauge is a broken state: the worst there is.
        self.worst = if gauge.is_nan() {
            f64::INFINITY
        } else {
            self.worst.max(gauge)
        };
        let pos = pos.min(self.total);
        self.pos = pos;
        if let Some(b) = &self.bar {
            b.set_position(pos);
            b.set_message(match self.unit {
                Unit::RunMillis => format!(
                    "t = {:.1} s  misses {}  worst {} {:.3}",
                    pos as f64 / 1e3,
                    self.misses,
                    self.gauge,
                    self.worst
                ),
                Unit::Steps => format!(
                    "misses {}  worst {} {:.3}",
                    self.misses, self.gauge, self.worst
                ),
            });
            return;
        }
        if !self.plain {
            return;
        }
        let tty = std::io::IsTerminal::is_terminal(&std::io::stderr());
        let every = match (self.unit, tty) {
            (Unit::Steps, _) => Duration::ZERO,
            (Unit::RunMillis, true) => Duration::from_millis(250),
            (Unit::RunMillis, false) => PLAIN_EVERY,
        };
        if self.last_plain.is_some_and(|t| t.elapsed() < every) {
            return;
        }
        self.last_plain = Some(Instant::now());
        let mut line = format!("  {}", self.text(pos));
        if !note.is_empty() {
            line.push_str(&format!("   ({note})"));
        }
        if tty && self.unit == Unit::RunMillis {
            err(&format!("\r{line}"));
        } else {
            err(&format!("{line}\n"));
        }
    }

    /// Steps done (the position last given to [`ProgressView::update`]).
    pub fn position(&self) -> u64 {
        self.pos
    }

    /// Prints `line` on stdout, with the bar (if any) hidden meanwhile.
    pub fn println(&self, line: &str) {
        match &self.bar {
            Some(b) => b.suspend(|| println!("{line}")),
            None => println!("{line}"),
        }
    }

    /// Prints `line` on stderr, above the bar if there is one.
    pub fn say(&self, line: &str) {
        match &self.bar {
            Some(b) => b.suspend(|| err(&format!("{line}\n"))),
            None => err(&format!("\r{line}\n")),
        }
    }

    /// Removes the bar (or ends the line redrawn in place).
    pub fn finish(&mut self) {
        if let Some(b) = self.bar.take() {
            b.finish_and_clear();
        } else if self.plain
            && self.unit == Unit::RunMillis
            && self.last_plain.is_some()
            && std::io::IsTerminal::is_terminal(&std::io::stderr())
        {
            err("\n");
        }
    }
}

impl Drop for ProgressView {
    fn drop(&mut self) {
        self.finish();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_view_keeps_the_worst_and_the_misses_so_far() {
        // Not a terminal under the test harness's capture, or disabled: no bar either way.
        let mut v = ProgressView::new("run", 5000, Unit::RunMillis, "|z|/bound", false, true);
        assert!(!v.has_bar());
        v.update(1000, 3, 0.4, "");
        v.update(2000, 5, 0.2, "");
        assert_eq!(v.worst(), 0.4);
        assert_eq!(v.misses, 5);
        assert!(v.text(2000).contains("t =   2.00 / 5.0 s"));
        assert!(v
            .text(2000)
            .contains("deadline misses 5   worst |z|/bound 0.400"));
        v.update(3000, 5, f64::INFINITY, "");
        assert_eq!(v.worst(), f64::INFINITY);
        let s = ProgressView::new("sweep", 7, Unit::Steps, "ratio", false, true);
        assert_eq!(
            s.text(3),
            "sweep 3/7   deadline misses 0   worst ratio 0.000"
        );
    }
}
