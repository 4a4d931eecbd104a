# Flotilla's soak in GitHub Actions: copy to .github/workflows/soak.yml.
# A 2-core runner (ubuntu-latest has 4 on public repositories; the soak's limits hold on 2).
# The steps are the ones .ci/run runs; the soak's checks go to the JUnit file, which the
# job keeps with report.md, the plots and the MCAP recording as artifacts.
name: soak
on: [push, pull_request]
jobs:
  soak:
    runs-on: ubuntu-latest
    timeout-minutes: 60
    env:
      FLOTILLA_SOAK_S: "120"
    steps:
      - uses: actions/checkout@v4
      - uses: dtolnay/rust-toolchain@stable
        with:
          components: rustfmt, clippy
      - uses: Swatinem/rust-cache@v2
      - name: Formatting and lints
        run: |
          cargo fmt --all -- --check
          cargo clippy --workspace --all-targets --release -- -D warnings
      - name: Tests
        run: cargo test --workspace --release
      - name: Soak (exit 1 when a check fails)
        run: |
          rm -rf target/ci-soak
          cargo run --release -q -- soak --duration "$FLOTILLA_SOAK_S" --check-every 30 \
            --out target/ci-soak --junit target/ci-soak.junit.xml
      - name: Keep the soak's report, plots, recording and JUnit file
        if: always()
        uses: actions/upload-artifact@v4
        with:
          name: soak
          path: |
            target/ci-soak.junit.xml
            target/ci-soak/report.md
            target/ci-soak/report.json
            target/ci-soak/plots/
            target/ci-soak/recording.mcap
          if-no-files-found: warn
      - name: Show the soak checks as tests
        if: always()
        uses: mikepenz/action-junit-report@v4
        with:
          report_paths: target/ci-soak.junit.xml
