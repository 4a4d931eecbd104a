//! Model uncertainty (docs/paper-interpretation.md section 14): the true plant of
//! `[plant]` against the nominal `[vessel]`, and the 2 x 2 ablation of `sim --compare`.

mod common;

use common::{bin, TmpDir};
use flotilla::config::{Config, PlantParams};
use flotilla::exec::inprocess;
use flotilla::uncertainty::{Table, CELLS, LEVELS};

fn mean_iae(m: &flotilla_tasks::metrics::ControlMetrics) -> f64 {
    (m.iae.x + m.iae.y + m.iae.psi) / 3.0
}

#[test]
fn a_true_plant_thirty_percent_heavier_keeps_the_barrier_in_scenario_4() {
    let nominal = Config::paper();
    assert_eq!(nominal.scenario, 4);
    let mut heavy = nominal.clone();
    heavy.plant.mass_scale = 1.3;
    heavy.validate("test").unwrap();
    let (a, b) = (
        inprocess::run(&nominal, None).unwrap(),
        inprocess::run(&heavy, None).unwrap(),
    );
    assert!(
        b.fleet.constraint_ratio < 1.0,
        "ratio {}",
        b.fleet.constraint_ratio
    );
    assert_eq!(b.fleet.nonfinite_state_samples, 0);
    // The plant really integrated another vessel than the nominal one.
    assert_ne!(a.output_digest, b.output_digest);
    assert_ne!(mean_iae(&a.fleet), mean_iae(&b.fleet));
    // Factors of 1 are the nominal vessel, bit for bit.
    let mut one = nominal.clone();
    one.plant = PlantParams::uniform(1.0);
    assert_eq!(
        inprocess::run(&one, None).unwrap().output_digest,
        a.output_digest
    );
}

/// `sim --compare` writes the ablation into compare.json, and its figures go the way
/// docs/paper-interpretation.md section 14 states, with margin.
#[test]
fn compare_json_holds_the_ablation_in_the_documented_direction() {
    let d = TmpDir::new("unc-compare");
    let out = bin()
        .args(["sim", "--compare", "--out"])
        .arg(d.path())
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("Model uncertainty"), "{stdout}");
    let v: serde_json::Value =
        serde_json::from_slice(&std::fs::read(d.path().join("compare.json")).unwrap()).unwrap();
    let t: Table = serde_json::from_value(v["uncertainty"].clone()).unwrap();
    assert_eq!(t.rows.len(), LEVELS.len());
    for r in &t.rows {
        assert_eq!(r.cells.len(), 4, "four IAE figures per level");
        for (c, (rbf, dob)) in r.cells.iter().zip(CELLS) {
            assert_eq!((c.rbf, c.disturbance_observer), (rbf, dob));
            assert!(c.iae.is_finite() && c.iae > 0.0);
        }
    }
    let cell = |l: f64, rbf: bool, dob: bool| t.cell(l, rbf, dob).unwrap();
    let nominal = cell(0.0, true, true).iae;
    for &l in &LEVELS {
        let full = cell(l, true, true);
        // 1. With every part on, the IAE stays within 10 % of nominal, and the barrier holds.
        assert!(
            (full.iae / nominal - 1.0).abs() < 0.10,
            "error {l}: IAE {} against {nominal}",
            full.iae
        );
        assert!(full.constraint_ratio < 1.0);
        // 2. (The expectation was wrong.) The RBF term lowers the IAE by at least 10 %
        // even with the DO on.
        let do_only = cell(l, false, true).iae;
        assert!(
            full.iae < 0.9 * do_only,
            "error {l}: RBF + DO {} against DO only {do_only}",
            full.iae
        );
        // 3. Without the DO's estimate the IAE is larger, RBF on or off (by 18 % at
        // least in the documented run; asserted: 10 %).
        for rbf in [true, false] {
            let off = cell(l, rbf, false).iae;
            let on = cell(l, rbf, true).iae;
            assert!(off > 1.1 * on, "error {l}, RBF {rbf}: {off} against {on}");
        }
    }
    // 3. With the DO off, the IAE grows with the model scale.
    for w in t.rows.windows(2) {
        for rbf in [true, false] {
            let (a, b) = (
                cell(w[0].relative, rbf, false).iae,
                cell(w[1].relative, rbf, false).iae,
            );
            assert!(a < b, "RBF {rbf}: {} -> {}", w[0].relative, w[1].relative);
        }
    }
}
