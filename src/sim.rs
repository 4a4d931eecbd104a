//! `flotilla sim`: the in-process executor from the command line, its summary table,
//! `summary.json`, and `--compare` (the paper's Tables I and II).

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use flotilla_tasks::disturbance::DisturbanceKind;
use flotilla_tasks::metrics::ControlMetrics;
use serde_json::json;

use crate::config::Config;
use crate::exec::inprocess::{self, RunResult};

/// Command-line overrides shared by `sim` and `launch`.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct Overrides {
    /// Configuration file (default: the built-in paper setup, configs/paper.toml).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Scenario 1..4 (1 DSC, 2 BLF, 3 finite time, 4 BLF + finite time).
    #[arg(long)]
    pub scenario: Option<u8>,
    /// Disturbance: none, eq73 or eq74.
    #[arg(long, value_parser = parse_disturbance)]
    pub disturbance: Option<DisturbanceKind>,
    /// Duration in seconds.
    #[arg(long)]
    pub duration: Option<f64>,
    /// Output folder (default runs/<local time>-<command>, e.g.
    /// runs/2026-12-17T05-49-23-launch).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Keep every N-th step in trajectory.csv.
    #[arg(long)]
    pub record_every: Option<u64>,
    /// Write into a non-empty `--out` folder that holds no run (a folder holding a run is
    /// never written over).
    #[arg(long)]
    pub force: bool,
    /// Serve the Foxglove live view on ADDR (host:port, default 127.0.0.1:8765) from the
    /// recorder while the graph runs (`launch`, `soak`; `record.live`).
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = "127.0.0.1:8765")]
    pub live: Option<String>,
    /// Keep every N-th step in record.mcap (`record.mcap_every`; 1: full rate).
    #[arg(long, value_name = "N")]
    pub mcap_every: Option<u64>,
    /// Write record.mcap (`record.mcap = true`; the default of `launch` and `soak`).
    #[arg(long, conflicts_with = "no_mcap")]
    pub mcap: bool,
    /// Write no record.mcap (`record.mcap = false`).
    #[arg(long)]
    pub no_mcap: bool,
}

fn parse_disturbance(s: &str) -> Result<DisturbanceKind, String> {
    match s {
        "none" => Ok(DisturbanceKind::None),
        "eq73" => Ok(DisturbanceKind::Eq73),
        "eq74" => Ok(DisturbanceKind::Eq74),
        _ => Err(format!("`{s}`: allowed are none, eq73, eq74")),
    }
}

/// Name of a disturbance kind as used on the command line and in JSON.
pub fn disturbance_name(k: DisturbanceKind) -> &'static str {
    match k {
        DisturbanceKind::None => "none",
        DisturbanceKind::Eq73 => "eq73",
        DisturbanceKind::Eq74 => "eq74",
        DisturbanceKind::Custom => "custom",
    }
}

impl Overrides {
    /// Loads the configuration and applies the overrides, validating the result.
    pub fn resolve(&self) -> Result<Config> {
        let (mut c, name) = match &self.config {
            Some(p) => (Config::load(p)?, p.display().to_string()),
            None => (Config::paper(), "<built-in configs/paper.toml>".to_string()),
        };
        if let Some(s) = self.scenario {
            c.scenario = s;
        }
        if let Some(d) = self.disturbance {
            c.disturbance.kind = d;
        }
        if let Some(d) = self.duration {
            c.duration = d;
        }
        if let Some(r) = self.record_every {
            c.record_every = r;
        }
        if let Some(a) = &self.live {
            c.record.live = Some(a.clone());
        }
        if let Some(e) = self.mcap_every {
            c.record.mcap_every = Some(e);
        }
        if self.mcap {
            c.record.mcap = Some(true);
        }
        if self.no_mcap {
            c.record.mcap = Some(false);
        }
        let src = format!("{name} with command-line overrides");
        c.validate(&src)
            .map_err(|e| anyhow::anyhow!(e.to_string().replace("--scenario", "scenario")))?;
        Ok(c)
    }

    /// The output folder, created.
    pub fn out_dir(&self, command: &str) -> Result<PathBuf> {
        let dir = match &self.out {
            Some(d) => d.clone(),
            None => {
                // Named by the local time and claimed (created) at once: two runs started
                // in the same second get different folders.
                let base = Path::new(flotilla_runtime::run_folder::DEFAULT_RUNS);
                flotilla_runtime::run_folder::create(base, command)
                    .with_context(|| format!("cannot create a run folder in {}", base.display()))?
            }
        };
        // The task processes get the folder on their command line, as text.
        if dir.to_str().is_none() {
            anyhow::bail!(
                "--out {}: the path is not valid UTF-8 (the run's processes are handed it as text); give a UTF-8 path (nothing was written)",
                flotilla_runtime::app::cut(&dir.to_string_lossy())
            );
        }
        // Never write over an earlier run: its files would be replaced or, worse, mixed
        // with this run's (a report of one run beside the trajectory of another). Nor
        // into a folder holding anything else, unless asked to (--force).
        refuse_if_holds(&dir, &RUN_FILES)?;
        if !self.force {
            refuse_if_not_empty(&dir)?;
        }
        std::fs::create_dir_all(&dir)
            .with_context(|| format!("cannot create output folder {}", dir.display()))?;
        Ok(dir)
    }
}

/// Fails, naming the folder and the file, when `dir` holds any of `files`.
pub fn refuse_if_holds(dir: &std::path::Path, files: &[&str]) -> Result<()> {
    if let Some(f) = files.iter().find(|f| dir.join(f).exists()) {
        anyhow::bail!(
            "output folder {} already holds a run ({f}); give another --out or remove it (nothing was written)",
            dir.display()
        );
    }
    Ok(())
}

/// Fails, naming the folder and one of its entries, when `dir` exists and is not an
/// empty folder.
pub fn refuse_if_not_empty(dir: &std::path::Path) -> Result<()> {
    let Ok(m) = dir.symlink_metadata() else {
        return Ok(()); // a new folder
    };
    if !m.is_dir() {
        anyhow::bail!(
            "output folder {} exists and is not a folder; give another --out (nothing was written)",
            dir.display()
        );
    }
    let first = std::fs::read_dir(dir)
        .with_context(|| format!("cannot read output folder {}", dir.display()))?
        .flatten()
        .next();
    if let Some(e) = first {
        anyhow::bail!(
            "output folder {} is not empty (it holds {}); give a new or empty --out, or --force to write into it (nothing was written)",
            dir.display(),
            flotilla_runtime::app::cut(&e.file_name().to_string_lossy())
        );
    }
    Ok(())
}

/// Files whose presence marks a folder as holding a run of some command.
pub const RUN_FILES: [&str; 7] = [
    "report.json",
    "record.mcap",
    "summary.json",
    "compare.json",
    "sweep.json",
    "trajectory.csv",
    "config.resolved.json",
];

fn opt(x: Option<f64>) -> String {
    x.map(|v| format!("{v:.3}"))
        .unwrap_or_else(|| "never".into())
}

/// The JSON object of one metrics record.
pub fn metrics_json(m: &ControlMetrics) -> serde_json::Value {
    serde_json::to_value(m).expect("serialisable")
}

/// `summary.json` of a run.
pub fn summary(cfg: &Config, r: &RunResult, executor: &str) -> crate::report::Summary {
    let (ending, verdict) = outcome(&r.fleet);
    crate::report::Summary {
        outcome: ending.to_string(),
        verdict,
        executor: executor.into(),
        scenario: cfg.scenario,
        disturbance: disturbance_name(cfg.disturbance.kind).into(),
        duration_s: cfg.duration,
        step_s: cfg.step,
        steps: r.steps,
        vessels_n: cfg.vessels.len(),
        wall_time_s: r.wall_s,
        config_hash: cfg.hash(),
        output_digest: r.output_digest.clone(),
        metrics: r.fleet.clone(),
        vessels: r.vessels.clone(),
        leader: r.leader.clone(),
    }
}

/// The outcome of an in-process run by the barrier: `numeric_fault` when a vessel's
/// state went non-finite, `constraint_violated` when max |z|/bound of the *true* pose
/// (`true_constraint_ratio`) reached 1, else `completed`; with what was found. The
/// recorded ratio, from the controllers' measured errors, reads higher under sensor
/// noise without the vessel leaving its bound (issue 15).
pub fn outcome(m: &ControlMetrics) -> (flotilla_runtime::launch::Ending, Option<String>) {
    use flotilla_runtime::launch::Ending;
    if m.nonfinite_state_samples > 0 {
        (
            Ending::NumericFault,
            Some(format!(
                "the true state went non-finite (NaN or infinity) in {} samples",
                m.nonfinite_state_samples
            )),
        )
    } else if m.true_constraint_ratio.is_nan() || m.true_constraint_ratio >= 1.0 {
        (
            Ending::ConstraintViolated,
            Some(format!(
                "max |z|/bound reached {:.4} (true state; measured errors {:.4}): the barrier constraint needs it below 1",
                m.true_constraint_ratio, m.constraint_ratio
            )),
        )
    } else {
        (Ending::Completed, None)
    }
}

/// Prints the per-vessel and fleet table; the first line is the outcome ([`outcome`]).
pub fn print_summary(cfg: &Config, r: &RunResult, title: &str) {
    match outcome(&r.fleet) {
        (e, Some(why)) => println!("outcome: {e} ({why})"),
        (e, None) => println!("outcome: {e}"),
    }
    println!("{title}: scenario {}, disturbance {}, {} vessels, {} s at h = {} s ({} steps, {:.3} s wall, {:.0}x real time)",
        cfg.scenario, disturbance_name(cfg.disturbance.kind), cfg.vessels.len(), cfg.duration, cfg.step, r.steps, r.wall_s, cfg.duration / r.wall_s.max(1e-9));
    println!(
        "{:>7} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9} {:>7} {:>8} {:>8} {:>8} {:>8}",
        "vessel",
        "IAE x",
        "IAE y",
        "IAE psi",
        "ISE x",
        "ISE y",
        "ISE psi",
        "ratio",
        "settle",
        "HGO",
        "DO",
        "t_ix"
    );
    let row =
        |name: String, m: &ControlMetrics| {
            println!(
            "{:>7} {:>9.5} {:>9.5} {:>9.5} {:>9.5} {:>9.5} {:>9.5} {:>7.3} {:>8} {:>8} {:>8} {:>8}",
            name,
            m.iae.x,
            m.iae.y,
            m.iae.psi,
            m.ise.x,
            m.ise.y,
            m.ise.psi,
            m.constraint_ratio,
            opt(m.settling_time_s),
            opt(m.hgo_convergence_s),
            opt(m.do_convergence_s),
            m.t_ix_s.map(|v| format!("{v:.3}")).unwrap_or_else(|| "n/a".into())
        );
        };
    for (i, m) in r.vessels.iter().enumerate() {
        row(i.to_string(), m);
    }
    row("fleet".into(), &r.fleet);
    crate::convergence_print::print_convergence(cfg, &r.fleet);
    let verdict = if r.fleet.true_constraint_ratio < 1.0 {
        "held"
    } else {
        "VIOLATED"
    };
    println!(
        "barrier constraint {verdict}: max |z|/bound = {:.4} (true state; measured errors {:.4})",
        r.fleet.true_constraint_ratio, r.fleet.constraint_ratio
    );
    let sat = &r.fleet.saturated_s;
    println!(
        "commands at their limits (worst vessel per axis): u {:.3} s, v {:.3} s, r {:.3} s",
        sat.u, sat.v, sat.r
    );
}

/// `flotilla sim`: returns the run's [`outcome`] (every file is written in any case).
pub fn sim(o: &Overrides) -> Result<flotilla_runtime::launch::Ending> {
    let cfg = o.resolve()?;
    let dir = o.out_dir("sim")?;
    let mut r = inprocess::run(&cfg, Some(&dir))?;
    print_summary(&cfg, &r, "in-process");
    // The two JSON files are written (and synced to the disk, which is mostly waiting) on
    // a thread of their own while the plots are drawn; report.md and record.mcap read
    // summary.json, so they wait for it.
    let summary_json = summary(&cfg, &r, "in-process").to_value();
    let config_json = serde_json::to_vec_pretty(&cfg)?;
    let json_dir = dir.clone();
    let json = std::thread::Builder::new()
        .name("summary.json".into())
        .spawn(move || -> Result<()> {
            write_json(&json_dir.join("summary.json"), &summary_json)?;
            flotilla_runtime::files::write_atomic(
                &json_dir.join("config.resolved.json"),
                &config_json,
            )?;
            Ok(())
        })
        .context("cannot start the thread writing summary.json")?;
    let mut json = Some(json);
    let mut wait_json = || -> Result<()> {
        match json.take().map(std::thread::JoinHandle::join) {
            Some(Ok(r)) => r,
            Some(Err(_)) => Err(anyhow::anyhow!("writing summary.json panicked")),
            None => Ok(()),
        }
    };
    if cfg.mcap_on(false) {
        wait_json()?;
        crate::record_mcap::finalize_and_print(&dir, &cfg, "summary.json");
    }
    // Drawn from the numbers written to trajectory.csv, not from parsing it again.
    let plots = crate::plots::write_plots_with(&dir, r.trajectory.take());
    wait_json()?;
    println!("wrote {}/trajectory.csv and summary.json", dir.display());
    let plots = plots?;
    println!("wrote {} plots in {}/plots", plots.len(), dir.display());
    let md = crate::report_md::write_report_md(&dir)?;
    println!("wrote {}", md.display());
    Ok(outcome(&r.fleet).0)
}

/// Writes pretty JSON through a temporary name renamed over `path` (a full disk leaves
/// the old file or none, never a part); the error names the file.
pub fn write_json(path: &Path, v: &serde_json::Value) -> Result<()> {
    let text = serde_json::to_string_pretty(v)? + "\n";
    flotilla_runtime::files::write_atomic(path, text.as_bytes())?;
    Ok(())
}

/// `flotilla sim --compare`: scenarios 1-4 without and with the eq 73 disturbance.
pub fn compare(o: &Overrides) -> Result<()> {
    let base = o.resolve()?;
    let dir = o.out_dir("compare")?;
    let mut tables = Vec::new();
    for (table, kind) in [("I", DisturbanceKind::None), ("II", DisturbanceKind::Eq73)] {
        println!(
            "\nTable {table}: four scenarios, disturbance {}",
            disturbance_name(kind)
        );
        println!(
            "{:>10} {:>9} {:>9} {:>8} {:>8} {:>8} {:>9} {:>9} {:>9} {:>7}",
            "scenario",
            "overshoot",
            "settle s",
            "IAE x",
            "IAE y",
            "IAE psi",
            "ISE",
            "IAE",
            "ITAE",
            "ratio"
        );
        let mut rows = Vec::new();
        for s in 1..=4u8 {
            let mut c = base.clone();
            c.scenario = s;
            c.disturbance.kind = kind;
            let r = inprocess::run(&c, None)?;
            let m = &r.fleet;
            let os = m.overshoot.x.max(m.overshoot.y).max(m.overshoot.psi);
            let ise = (m.ise.x + m.ise.y + m.ise.psi) / 3.0;
            let iae = (m.iae.x + m.iae.y + m.iae.psi) / 3.0;
            let itae = (m.itae.x + m.itae.y + m.itae.psi) / 3.0;
            println!(
                "{:>10} {:>9.4} {:>9} {:>8.4} {:>8.4} {:>8.4} {:>9.5} {:>9.5} {:>9.5} {:>7.3}",
                s,
                os,
                opt(m.settling_time_s),
                m.iae.x,
                m.iae.y,
                m.iae.psi,
                ise,
                iae,
                itae,
                m.constraint_ratio
            );
            rows.push(json!({"scenario": s, "overshoot": os, "settling_time_s": m.settling_time_s, "iae_mean": iae, "ise_mean": ise, "itae_mean": itae, "metrics": metrics_json(m)}));
        }
        tables.push(json!({"table": table, "disturbance": disturbance_name(kind), "rows": rows}));
    }
    // The model-uncertainty ablation (docs/paper-interpretation.md section 14).
    let uncertainty = crate::uncertainty::ablation_table(&base, &crate::uncertainty::LEVELS)?;
    crate::uncertainty::print_table(&uncertainty);
    write_json(
        &dir.join("compare.json"),
        &json!({"config_hash": base.hash(), "tables": tables, "uncertainty": uncertainty}),
    )?;
    println!("\nwrote {}/compare.json", dir.display());
    Ok(())
}
