//! The control core through the in-process executor and the `flotilla sim` binary.

use std::path::PathBuf;
use std::process::Command;

use flotilla::config::Config;
use flotilla::exec::inprocess;
use flotilla_tasks::disturbance::DisturbanceKind;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_flotilla"))
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("flotilla-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn barrier_scenarios_keep_every_error_inside_its_bound_and_converge() {
    for scenario in [2u8, 4] {
        for kind in [
            DisturbanceKind::None,
            DisturbanceKind::Eq73,
            DisturbanceKind::Eq74,
        ] {
            let mut c = Config::paper();
            c.scenario = scenario;
            c.disturbance.kind = kind;
            let r = inprocess::run(&c, None).unwrap();
            // constraint_ratio is the max over every step, vessel and component.
            assert!(
                r.fleet.constraint_ratio < 1.0,
                "scenario {scenario} {kind:?}: ratio {}",
                r.fleet.constraint_ratio
            );
            // Converged: every vessel's error is inside the settle band (the final bound)
            // from some time on, well before the end.
            let settle = r.fleet.settling_time_s.expect("formation settles");
            assert!(
                settle < c.duration / 2.0,
                "scenario {scenario} {kind:?}: settles at {settle}"
            );
            assert!(r.fleet.hgo_convergence_s.is_some());
        }
    }
}

#[test]
fn two_runs_of_one_configuration_are_bit_identical() {
    let (a, b) = (tmp("det-a"), tmp("det-b"));
    for d in [&a, &b] {
        let out = bin()
            .args(["sim", "--duration", "3", "--record-every", "1", "--out"])
            .arg(d)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    let ta = std::fs::read(a.join("trajectory.csv")).unwrap();
    let tb = std::fs::read(b.join("trajectory.csv")).unwrap();
    assert_eq!(ta.len(), tb.len());
    assert!(ta == tb, "trajectories differ");
    // 3000 steps x 5 vessels + header.
    assert_eq!(ta.iter().filter(|&&c| c == b'\n').count(), 3000 * 5 + 1);
    let sa: serde_json::Value =
        serde_json::from_slice(&std::fs::read(a.join("summary.json")).unwrap()).unwrap();
    let sb: serde_json::Value =
        serde_json::from_slice(&std::fs::read(b.join("summary.json")).unwrap()).unwrap();
    assert_eq!(sa["metrics"], sb["metrics"]);
    for d in [a, b] {
        std::fs::remove_dir_all(d).unwrap();
    }
}

#[test]
fn sim_writes_the_documented_files() {
    let d = tmp("files");
    let out = bin()
        .args([
            "sim",
            "--scenario",
            "2",
            "--disturbance",
            "eq74",
            "--duration",
            "2",
            "--out",
        ])
        .arg(&d)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("barrier constraint held"), "{stdout}");
    let csv = std::fs::read_to_string(d.join("trajectory.csv")).unwrap();
    let header = csv.lines().next().unwrap();
    assert!(header.starts_with("t,vessel,x,y,psi,u,v,r,x_d,y_d,psi_d,z_x,z_y,z_psi,lo_x,hi_x,lo_y,hi_y,lo_psi,hi_psi,tau_u,tau_v,tau_r,taud_u,taud_v,taud_r,taud_hat_u,taud_hat_v,taud_hat_r,u_hat,v_hat,r_hat"));
    let cols = header.split(',').count();
    // Values round-trip: parse every field of the first data row back.
    let row: Vec<f64> = csv
        .lines()
        .nth(1)
        .unwrap()
        .split(',')
        .map(|x| x.parse().unwrap())
        .collect();
    assert_eq!(row.len(), cols);
    assert_eq!(&row[2..5], &[1.0, -8.0, -1.0]); // vessel 0's initial pose
    let s = flotilla::report::Summary::read(&d).unwrap();
    assert_eq!(s.scenario, 2);
    assert_eq!(s.disturbance, "eq74");
    let m = &s.metrics;
    for (k, v) in [("ise", &m.ise), ("iae", &m.iae), ("itae", &m.itae)] {
        for (a, x) in [("x", v.x), ("y", v.y), ("psi", v.psi)] {
            assert!(x > 0.0, "{k}.{a}");
        }
    }
    assert!(m.constraint_ratio > 0.0 && m.constraint_ratio < 1.0);
    assert!(m.hgo_convergence_s.is_some() && m.t_ix_s.is_some());
    assert_eq!(s.vessels.len(), 5);
    assert_eq!(s.config_hash.len(), 64);
    std::fs::remove_dir_all(d).unwrap();
}

#[test]
fn compare_lays_out_both_tables() {
    let d = tmp("compare");
    let out = bin()
        .args(["sim", "--compare", "--duration", "2", "--out"])
        .arg(&d)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("Table I:") && stdout.contains("Table II:"));
    let c: serde_json::Value =
        serde_json::from_slice(&std::fs::read(d.join("compare.json")).unwrap()).unwrap();
    let tables = c["tables"].as_array().unwrap();
    assert_eq!(tables.len(), 2);
    for t in tables {
        let rows = t["rows"].as_array().unwrap();
        assert_eq!(
            rows.iter()
                .map(|r| r["scenario"].as_u64().unwrap())
                .collect::<Vec<_>>(),
            vec![1, 2, 3, 4]
        );
    }
    std::fs::remove_dir_all(d).unwrap();
}

#[test]
fn bad_configurations_stop_with_one_message_naming_the_field() {
    let d = tmp("badcfg");
    let good = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/configs/paper.toml"))
        .unwrap();
    let cases: Vec<(&str, String, &[&str])> = vec![
        (
            "unknown key",
            good.replace("[hgo]\n", "[hgo]\nmm = 3\n"),
            &["unknown field `mm`", "m1"],
        ),
        (
            "wrong type",
            good.replace("duration = 20.0", "duration = \"twenty\""),
            &["duration", "invalid type"],
        ),
        (
            "non-positive step",
            good.replace("step = 0.001", "step = 0.0"),
            &["`step`", "= 0", "> 0"],
        ),
        (
            "initial error",
            good.replace("initial = [1.0, -8.0, -1.0]", "initial = [1.0, -8.0, 1.5]"),
            &["vessels[0].initial[2]", "initial bound"],
        ),
        (
            "zero vessels",
            good.split("[[vessels]]").next().unwrap().to_string()
                + &good[good.find("[reference]").unwrap()..],
            &["vessels"],
        ),
    ];
    for (what, text, needles) in cases {
        let p = d.join("bad.toml");
        std::fs::write(&p, text).unwrap();
        let out = bin()
            .args(["sim", "--config"])
            .arg(&p)
            .arg("--out")
            .arg(d.join("out"))
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(2), "{what}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!err.contains("panicked"), "{what}: {err}");
        assert_eq!(err.trim().lines().count(), 1, "{what}: one message: {err}");
        for n in needles {
            assert!(err.contains(n), "{what}: `{n}` missing in: {err}");
        }
        assert!(err.contains("bad.toml"), "{what}: names the file: {err}");
    }
    std::fs::remove_dir_all(d).unwrap();
}

#[test]
fn an_output_folder_that_holds_a_run_is_never_written_over() {
    let d = tmp("no-overwrite");
    let out = d.join("run");
    let first = bin()
        .args(["sim", "--duration", "0.2", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(first.status.success());
    let before = std::fs::read(out.join("trajectory.csv")).unwrap();
    for cmd in [
        vec!["sim", "--duration", "0.1"],
        vec!["launch", "--mode", "lockstep", "--duration", "0.1"],
    ] {
        let again = bin().args(&cmd).arg("--out").arg(&out).output().unwrap();
        let err = String::from_utf8_lossy(&again.stderr);
        assert_eq!(again.status.code(), Some(2), "{cmd:?}: {err}");
        assert!(err.contains("already holds a run"), "{cmd:?}: {err}");
        assert!(!out.join("report.json").exists(), "{cmd:?} wrote a report");
    }
    assert_eq!(
        std::fs::read(out.join("trajectory.csv")).unwrap(),
        before,
        "the first run's trajectory is untouched"
    );
    let _ = std::fs::remove_dir_all(&d);
}
