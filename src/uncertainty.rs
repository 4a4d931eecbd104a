//! The model-uncertainty study (docs/paper-interpretation.md section 14): the true plant
//! (`[plant]`) at nominal -50 % .. +50 % in mass and damping together, against the
//! nominal model the controllers and observers are given, as a 2 x 2 ablation of the
//! control law (eq 46): the RBF term on/off x the disturbance observer's estimate on/off.
//! `sim --compare` prints the table and writes it into `compare.json` (`uncertainty`);
//! `flotilla sweep` has the full design along an `uncertainty` axis.

use anyhow::Result;
use serde::{Deserialize, Serialize};

use crate::config::{Ablation, Config, PlantParams};
use crate::exec::inprocess::{self, ObserverInput};
use crate::sweep::Point;

/// The relative model errors of `sim --compare` and the sweep's default: the true mass
/// and damping are (1 + level) times the nominal ones.
pub const LEVELS: [f64; 7] = [-0.5, -0.3, -0.1, 0.0, 0.1, 0.3, 0.5];

/// The four cells of the ablation, in table order: (RBF, DO).
pub const CELLS: [(bool, bool); 4] = [(true, true), (false, true), (true, false), (false, false)];

/// One cell: a run of the configuration with the true plant of its row.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Cell {
    /// The RBF term was on.
    pub rbf: bool,
    /// The controller used the disturbance observer's estimate.
    pub disturbance_observer: bool,
    /// Fleet IAE, mean of the x, y and psi components (eq 72).
    pub iae: f64,
    /// Fleet max |z| / bound (1 or more: the barrier was broken).
    pub constraint_ratio: f64,
}

/// One row: a true plant.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Row {
    /// Relative model error: true = (1 + relative) x nominal, in mass and in damping.
    pub relative: f64,
    /// Factor on the nominal mass.
    pub mass_scale: f64,
    /// Factor on the nominal damping.
    pub damping_scale: f64,
    /// The four cells, in the order of [`CELLS`].
    pub cells: Vec<Cell>,
}

/// The table of `sim --compare`, written as `compare.json`'s `uncertainty`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Table {
    /// The scenario of every run (the configuration's).
    pub scenario: u8,
    /// The disturbance of every run (the configuration's).
    pub disturbance: String,
    /// One row per level.
    pub rows: Vec<Row>,
}

impl Table {
    /// The cell of level `relative` with the given parts on.
    pub fn cell(&self, relative: f64, rbf: bool, disturbance_observer: bool) -> Option<&Cell> {
        self.rows
            .iter()
            .find(|r| r.relative == relative)?
            .cells
            .iter()
            .find(|c| c.rbf == rbf && c.disturbance_observer == disturbance_observer)
    }
}

/// `cfg` with the whole fleet's true mass and damping (1 + relative) x nominal.
pub fn with_error(cfg: &Config, relative: f64) -> Config {
    let mut c = cfg.clone();
    c.plant = PlantParams::uniform(1.0 + relative);
    c
}

/// Mean of the three IAE components.
fn iae(m: &flotilla_tasks::metrics::ControlMetrics) -> f64 {
    (m.iae.x + m.iae.y + m.iae.psi) / 3.0
}

/// Refuses a level whose true plant `[plant]` would refuse.
fn check(cfg: &Config, levels: &[f64]) -> Result<()> {
    for &l in levels {
        with_error(cfg, l)
            .validate("the uncertainty study")
            .map_err(|e| anyhow::anyhow!("model error {l}: {e}"))?;
    }
    Ok(())
}

/// Runs the 2 x 2 ablation at every level, in-process.
pub fn ablation_table(base: &Config, levels: &[f64]) -> Result<Table> {
    check(base, levels)?;
    let mut rows = Vec::new();
    for &l in levels {
        let mut cells = Vec::new();
        for (rbf, dob) in CELLS {
            let mut c = with_error(base, l);
            c.ablation = Ablation {
                rbf,
                disturbance_observer: dob,
            };
            let r = inprocess::run(&c, None)?;
            cells.push(Cell {
                rbf,
                disturbance_observer: dob,
                iae: iae(&r.fleet),
                constraint_ratio: r.fleet.constraint_ratio,
            });
        }
        rows.push(Row {
            relative: l,
            mass_scale: 1.0 + l,
            damping_scale: 1.0 + l,
            cells,
        });
    }
    Ok(Table {
        scenario: base.scenario,
        disturbance: crate::sim::disturbance_name(base.disturbance.kind).into(),
        rows,
    })
}

/// Prints the table: per level, the fleet mean IAE and the ratio of each cell.
pub fn print_table(t: &Table) {
    println!(
        "\nModel uncertainty: scenario {}, disturbance {}; true mass and damping (1 + error) x nominal, the controller and observers given the nominal model",
        t.scenario, t.disturbance
    );
    println!(
        "{:>6} | {:>19} | {:>19} | {:>19} | {:>19}",
        "", "RBF + DO", "DO only", "RBF only", "neither"
    );
    println!(
        "{:>6} | {:>9} {:>9} | {:>9} {:>9} | {:>9} {:>9} | {:>9} {:>9}",
        "error", "IAE", "ratio", "IAE", "ratio", "IAE", "ratio", "IAE", "ratio"
    );
    for r in &t.rows {
        print!("{:>+5.0}%", r.relative * 100.0);
        for c in &r.cells {
            print!(" | {:>9.5} {:>9.4}", c.iae, c.constraint_ratio);
        }
        println!();
    }
}

/// The sweep's `uncertainty` axis: the configured design (every part as configured)
/// with the true plant at each level; deterministic, one run per point.
pub fn sweep_points(cfg: &Config, levels: &[f64]) -> Result<Vec<Point>> {
    check(cfg, levels)?;
    let mut out = Vec::new();
    for &l in levels {
        let r = inprocess::run(&with_error(cfg, l), None)?;
        let m = &r.fleet;
        out.push(Point {
            factor: "uncertainty",
            value: l,
            observer: ObserverInput::Applied,
            late_share: 0.0,
            constraint_ratio: m.constraint_ratio,
            constraint_ratio_max: m.constraint_ratio,
            iae: iae(m),
            do_convergence_s: m.do_convergence_s,
            do_failed: m.do_convergence_s.is_none() as u64,
            hgo_convergence_s: m.hgo_convergence_s,
            seeds: 1,
        });
    }
    Ok(out)
}
