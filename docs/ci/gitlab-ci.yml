# Flotilla's soak in GitLab CI: copy to .gitlab-ci.yml (or include it).
# For a 2-core runner; the steps are the ones .ci/run runs. The soak's checks go to the
# JUnit file, which GitLab shows in the merge request's test report; report.md, the plots
# and the MCAP recording are kept as artifacts.
soak:
  image: rust:latest
  timeout: 1h
  variables:
    FLOTILLA_SOAK_S: "120"
  before_script:
    - rustup component add rustfmt clippy
  script:
    - cargo fmt --all -- --check
    - cargo clippy --workspace --all-targets --release -- -D warnings
    - cargo test --workspace --release
    - rm -rf target/ci-soak
    - >
      cargo run --release -q -- soak --duration "$FLOTILLA_SOAK_S" --check-every 30
      --out target/ci-soak --junit target/ci-soak.junit.xml
  artifacts:
    when: always
    expire_in: 30 days
    paths:
      - target/ci-soak.junit.xml
      - target/ci-soak/report.md
      - target/ci-soak/report.json
      - target/ci-soak/plots/
      - target/ci-soak/recording.mcap
    reports:
      junit: target/ci-soak.junit.xml
