//! docs/ci.md's example jobs run the commands that our own .ci/run runs.

fn read(rel: &str) -> String {
    std::fs::read_to_string(std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(rel)).unwrap()
}

/// The shell lines of a file with their `\` continuations joined (YAML's folded `>`
/// blocks are joined by the caller), whitespace collapsed, the soak length's variable
/// without its default.
fn normalized(text: &str) -> String {
    text.replace("\\\n", " ")
        .replace("${FLOTILLA_SOAK_S:-120}", "$FLOTILLA_SOAK_S")
        .replace('"', "")
        .split_whitespace()
        .collect::<Vec<_>>()
        .join(" ")
}

#[test]
fn the_example_ci_jobs_run_what_ci_run_runs() {
    let ci = read(".ci/run").replace("\\\n", " ");
    let commands: Vec<String> = ci
        .lines()
        .map(str::trim)
        .filter(|l| l.starts_with("cargo "))
        .map(normalized)
        .collect();
    assert!(commands.len() >= 4, "{commands:?}");
    assert!(commands
        .iter()
        .any(|c| c.contains("soak") && c.contains("--junit")));
    for job in ["docs/ci/github-actions.yml", "docs/ci/gitlab-ci.yml"] {
        let text = normalized(&read(job));
        for c in &commands {
            assert!(text.contains(c.as_str()), "{job} does not run `{c}`");
        }
        for artifact in ["ci-soak.junit.xml", "report.md", "plots/", "recording.mcap"] {
            assert!(text.contains(artifact), "{job} does not keep {artifact}");
        }
    }
}
