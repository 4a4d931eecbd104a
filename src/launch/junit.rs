//! `flotilla soak --junit FILE`: the soak's checks as JUnit XML (the `quick-junit`
//! crate), which CI systems show as tests: one suite `flotilla soak`, one test case per
//! check of the report's `soak.checks`, in order, a failed check as a `<failure>` whose
//! message is the check's figures (`detail`). docs/ci.md has example jobs.

use std::path::Path;
use std::time::Duration;

use anyhow::{Context, Result};
use quick_junit::{NonSuccessKind, Report, TestCase, TestCaseStatus, TestSuite};

use crate::report::SoakReport;

/// The JUnit XML of `soak`'s checks, for the run in `run_dir` that took `wall_s`.
pub fn junit_xml(soak: &SoakReport, run_dir: &Path, wall_s: f64) -> Result<String> {
    let mut suite = TestSuite::new("flotilla soak");
    suite.set_time(Duration::from_secs_f64(wall_s.max(0.0)));
    suite.add_property(("run", run_dir.display().to_string().as_str()));
    suite.add_property(("duration_s", soak.duration_s.to_string().as_str()));
    for c in &soak.checks {
        let status = if c.pass {
            TestCaseStatus::success()
        } else {
            let mut s = TestCaseStatus::non_success(NonSuccessKind::Failure);
            s.set_message(c.detail.as_str());
            s.set_type("soak check failed");
            s
        };
        let mut case = TestCase::new(c.name.as_str(), status);
        case.set_classname("flotilla.soak");
        case.set_system_out(c.detail.as_str());
        suite.add_test_case(case);
    }
    let mut report = Report::new("flotilla");
    report.add_test_suite(suite);
    report
        .to_string()
        .context("cannot write the soak checks as JUnit XML")
}

/// Writes [`junit_xml`] to `path` (atomically: whole or not at all).
pub fn write_junit(path: &Path, soak: &SoakReport, run_dir: &Path, wall_s: f64) -> Result<()> {
    let xml = junit_xml(soak, run_dir, wall_s)?;
    flotilla_runtime::files::write_atomic(path, xml.as_bytes())
        .with_context(|| format!("--junit {}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::report::SoakCheck;

    #[test]
    fn one_case_per_check_and_failures_carry_the_message() {
        let soak = SoakReport {
            duration_s: 3.0,
            checks: vec![
                SoakCheck {
                    name: "no process died".into(),
                    pass: true,
                    detail: "ok".into(),
                },
                SoakCheck {
                    name: "deadline-miss rate".into(),
                    pass: false,
                    detail: "5 misses in 10 cycles = 500000 per million (limit 0) <&>".into(),
                },
            ],
            resources: vec![],
            growth: vec![],
            misses_per_million: Some(5e5),
            lost_inputs: 0,
        };
        let xml = junit_xml(&soak, Path::new("runs/x"), 3.5).unwrap();
        assert_eq!(xml.matches("<testcase ").count(), 2, "{xml}");
        assert_eq!(xml.matches("<failure ").count(), 1, "{xml}");
        assert!(
            xml.contains("tests=\"2\"") && xml.contains("failures=\"1\""),
            "{xml}"
        );
        // Escaped, not raw.
        assert!(xml.contains("(limit 0) &lt;&amp;&gt;"), "{xml}");
    }
}
