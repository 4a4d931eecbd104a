//! `flotilla replay DIR`: re-runs the timing a real-time run recorded, in one process.
//!
//! Every real-time task logs, per cycle, its release, wake-up, output and completion times
//! and the sequence number of each input sample its step used (`exec::timing_log`). The
//! roles are deterministic, so replaying every step in the order the outputs were produced,
//! each on exactly the inputs it used, reproduces the run: the plant runs the same
//! real-time cycle code (`exec::sea`) on the recorded wake-up times and command publication
//! times, the sensor, observers and controllers step on the recorded samples. The replayed
//! `trajectory.csv` is compared with the recorded one, value by value.
//!
//! A run in which a task was restarted cannot be replayed (the restart resumed from a
//! state the log does not hold), nor a lockstep or `sim` run (they have no timing log:
//! lockstep already equals the in-process run).

use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use flotilla_ipc_types::{CommandBlock, DisturbanceBlock, PlantBlock, SensorBlock};
use flotilla_tasks::roles::{ControllerTask, ObserverTask, PlantTask, SensorTask};
use serde_json::json;

use crate::config::Config;
use crate::exec::graph::{self, Role};
use crate::exec::sea::{Arrival, Sea};
use crate::exec::task::nan_due;
use crate::exec::timing_log::{self, col, LoadedLog, FLAG_RESTARTED, FLAG_TRUNCATED, NONE};
use crate::record::Recorder;

/// Options of `flotilla replay`.
#[derive(Debug, Clone, clap::Args)]
pub struct ReplayArgs {
    /// Run folder of a real-time `flotilla launch` (config.resolved.json, timing/,
    /// trajectory.csv).
    pub dir: PathBuf,
    /// Folder for the replay's files (default: DIR/replay).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Largest absolute difference accepted between a replayed and a recorded value.
    #[arg(long, default_value_t = 1e-9)]
    pub tolerance: f64,
    /// Write steps.csv: every task step released from this time on (s since the epoch).
    #[arg(long)]
    pub from: Option<f64>,
    /// ... up to this time (s since the epoch).
    #[arg(long)]
    pub to: Option<f64>,
}

/// Samples of one publisher by sequence number, the newest `len` of them.
struct Ring<T> {
    slots: Vec<(u64, T)>,
}

/// Samples kept per publisher: a consumer uses a sample at most a few cycles (or a
/// transport delay) older than the publisher's newest.
const RING: usize = 1024;

impl<T: Copy + Default> Ring<T> {
    fn new() -> Self {
        Self {
            slots: vec![(NONE, T::default()); RING],
        }
    }

    fn put(&mut self, seq: u64, b: &T) {
        self.slots[(seq % RING as u64) as usize] = (seq, *b);
    }

    fn get(&self, seq: u64, what: &str, user: &str) -> Result<&T> {
        let (s, b) = &self.slots[(seq % RING as u64) as usize];
        if *s != seq {
            bail!(
                "{user} used {what} sample {seq}, which the replay has not produced before it \
                 (the timing log is inconsistent or the sample is more than {RING} samples old)"
            );
        }
        Ok(b)
    }
}

/// A replayed step for steps.csv: task name, its log record, and its two inputs as
/// (name, seq, logical time).
type Trace<'a> = (String, &'a [u64], [(&'static str, u64, f64); 2]);

#[derive(Debug, Clone, Copy)]
enum Ev {
    Plant(usize),
    PlantRow(usize),
    Sensor(usize),
    Observer(usize, usize),
    Controller(usize, usize),
}

/// What a replay found.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Comparison {
    /// Data rows of the recorded trajectory.csv.
    pub rows_recorded: usize,
    /// Data rows the replay produced.
    pub rows_replayed: usize,
    /// Rows compared (the shorter of the two).
    pub rows_compared: usize,
    /// Compared rows identical as text.
    pub rows_identical: usize,
    /// Largest absolute difference of any value.
    pub max_abs_diff: f64,
    /// The first value that differs by more than the tolerance: (row, column, recorded,
    /// replayed).
    pub first_mismatch: Option<(usize, String, String, String)>,
}

/// Compares two trajectory.csv files value by value.
pub fn compare_csv(recorded: &Path, replayed: &Path, tolerance: f64) -> Result<Comparison> {
    let a = std::fs::read_to_string(recorded)
        .with_context(|| format!("cannot read {}", recorded.display()))?;
    let b = std::fs::read_to_string(replayed)
        .with_context(|| format!("cannot read {}", replayed.display()))?;
    let (mut la, mut lb) = (a.lines(), b.lines());
    let (ha, hb) = (la.next().unwrap_or(""), lb.next().unwrap_or(""));
    if ha != hb {
        bail!(
            "{} and {} have different columns",
            recorded.display(),
            replayed.display()
        );
    }
    let names: Vec<&str> = ha.split(',').collect();
    let ra: Vec<&str> = la.collect();
    let rb: Vec<&str> = lb.collect();
    let mut c = Comparison {
        rows_recorded: ra.len(),
        rows_replayed: rb.len(),
        rows_compared: ra.len().min(rb.len()),
        rows_identical: 0,
        max_abs_diff: 0.0,
        first_mismatch: None,
    };
    for (r, (x, y)) in ra.iter().zip(&rb).enumerate() {
        if x == y {
            c.rows_identical += 1;
            continue;
        }
        let (fx, fy): (Vec<&str>, Vec<&str>) = (x.split(',').collect(), y.split(',').collect());
        for (j, name) in names.iter().enumerate() {
            let (sx, sy) = (
                fx.get(j).copied().unwrap_or(""),
                fy.get(j).copied().unwrap_or(""),
            );
            let d = match (sx.parse::<f64>(), sy.parse::<f64>()) {
                (Ok(u), Ok(v)) if u == v || (u.is_nan() && v.is_nan()) => 0.0,
                (Ok(u), Ok(v)) => (u - v).abs(),
                _ if sx == sy => 0.0,
                _ => f64::INFINITY,
            };
            let d = if d.is_nan() { f64::INFINITY } else { d };
            c.max_abs_diff = c.max_abs_diff.max(d);
            if d > tolerance && c.first_mismatch.is_none() {
                c.first_mismatch = Some((r + 1, name.to_string(), sx.into(), sy.into()));
            }
        }
    }
    Ok(c)
}

/// `flotilla replay`: returns whether the replay reproduced the recorded trajectory.
pub fn replay(a: &ReplayArgs) -> Result<bool> {
    if !(a.tolerance.is_finite() && a.tolerance >= 0.0) {
        bail!(
            "--tolerance must be a finite number >= 0, not {}",
            a.tolerance
        );
    }
    let dir = &a.dir;
    let cfg_path = dir.join("config.resolved.json");
    let text = std::fs::read(&cfg_path).with_context(|| {
        format!(
            "{} is not a run folder of `flotilla launch` (cannot read {})",
            dir.display(),
            cfg_path.display()
        )
    })?;
    let cfg: Config = serde_json::from_slice(&text)
        .with_context(|| format!("{}: not a configuration of this build", cfg_path.display()))?;
    // Another build may round differently in the last bits, and those bits grow.
    let recorded_by = std::fs::read(dir.join("report.json"))
        .ok()
        .and_then(|b| serde_json::from_slice::<serde_json::Value>(&b).ok())
        .and_then(|r| r["build_id"].as_str().map(str::to_string));
    let this_build = crate::launch::build_id();
    let same_build = match (&recorded_by, &this_build) {
        (Some(a), Some(b)) => Some(a == b),
        _ => None,
    };
    if same_build == Some(false) {
        eprintln!(
            "flotilla: warning: {} was recorded by another build of flotilla (build {}, this is {}): expect differences in the last bits that the loop's gains amplify",
            dir.display(),
            recorded_by.as_deref().unwrap_or("?"),
            this_build.as_deref().unwrap_or("?")
        );
    }
    let out = a.out.clone().unwrap_or_else(|| dir.join("replay"));
    // A replay folder may be replayed into again (its files are derived), a run's may not.
    crate::sim::refuse_if_holds(
        &out,
        &[
            "report.json",
            "summary.json",
            "config.resolved.json",
            "sweep.json",
            "compare.json",
        ],
    )?;
    std::fs::create_dir_all(&out).with_context(|| format!("cannot create {}", out.display()))?;

    let n = cfg.vessels.len();
    let tasks = graph::instances(&cfg);
    let mut logs = Vec::with_capacity(tasks.len());
    for t in &tasks {
        let p = timing_log::path(dir, &t.name);
        if !p.exists() {
            bail!(
                "{} has no timing log for task {} ({}): replay needs a real-time run of \
                 `flotilla launch` with graph.timing_log_s > 0 (lockstep and sim runs have none)",
                dir.display(),
                t.name,
                p.display()
            );
        }
        let l = LoadedLog::read(&p, t.role, t.index, n)?;
        if l.flags & FLAG_RESTARTED != 0 {
            bail!(
                "task {} was restarted during the run (it resumed from a saved state the log \
                 does not hold): a run with restarts cannot be replayed",
                t.name
            );
        }
        logs.push(l);
    }
    let epoch_ns = logs[0].epoch_ns;
    if logs.iter().any(|l| l.epoch_ns != epoch_ns) {
        bail!(
            "the timing logs in {} are from different runs",
            dir.display()
        );
    }
    let truncated = logs.iter().any(|l| l.flags & FLAG_TRUNCATED != 0);
    // Every log covers the run up to its task's last cycle; replay up to the earliest end.
    let end_ns = logs
        .iter()
        .map(|l| {
            if l.is_empty() {
                0
            } else {
                l.record(l.len() - 1)[col::DONE]
            }
        })
        .min()
        .unwrap_or(0);

    // Every step, keyed by the time its output was produced.
    let mut events: Vec<(u64, u8, Ev)> = Vec::new();
    for (t, l) in tasks.iter().zip(&logs) {
        for r in 0..l.len() {
            let w = l.record(r);
            let key = w[col::OUTPUT];
            let stepped = match t.role {
                Role::Plant => true,
                Role::Sensor | Role::Controller => w[col::IN0] != NONE,
                Role::Observer => w[col::IN0] != NONE && w[col::IN1] != NONE,
            };
            if !stepped || key == NONE || key > end_ns {
                continue;
            }
            match t.role {
                Role::Plant => {
                    events.push((key, 0, Ev::Plant(r)));
                    if w[col::PLANT_ROW] <= end_ns {
                        events.push((w[col::PLANT_ROW], 1, Ev::PlantRow(r)));
                    }
                }
                Role::Sensor => events.push((key, 2, Ev::Sensor(r))),
                Role::Observer => events.push((key, 3, Ev::Observer(t.index, r))),
                Role::Controller => events.push((key, 4, Ev::Controller(t.index, r))),
            }
        }
    }
    events.sort_by_key(|&(k, o, _)| (k, o));

    let setup = cfg.setup();
    let h = cfg.step;
    let log_of = |role: Role, i: usize| {
        tasks
            .iter()
            .position(|t| t.role == role && t.index == i)
            .map(|p| &logs[p])
            .expect("every task has a log")
    };
    let plant_log = log_of(Role::Plant, 0);
    let sensor_log = log_of(Role::Sensor, 0);
    let observer_logs: Vec<&LoadedLog> = (0..n).map(|i| log_of(Role::Observer, i)).collect();
    let controller_logs: Vec<&LoadedLog> = (0..n).map(|i| log_of(Role::Controller, i)).collect();

    let mut plant = PlantTask::new(&setup);
    let mut sensor = SensorTask::new(&setup);
    let mut observers: Vec<ObserverTask> = (0..n).map(|i| ObserverTask::new(&setup, i)).collect();
    let mut controllers: Vec<ControllerTask> =
        (0..n).map(|i| ControllerTask::new(&setup, i)).collect();
    let mut sea = Sea::new(&cfg, epoch_ns);
    let mut plant_ring: Box<Ring<PlantBlock>> = Box::new(Ring::new());
    let mut sensor_ring: Box<Ring<SensorBlock>> = Box::new(Ring::new());
    let mut dist_rings: Vec<Ring<DisturbanceBlock>> = (0..n).map(|_| Ring::new()).collect();
    let mut cmd_rings: Vec<Ring<CommandBlock>> = (0..n).map(|_| Ring::new()).collect();
    let mut pb = Box::<PlantBlock>::default();
    let mut sb = Box::<SensorBlock>::default();
    let mut faulty = Box::<SensorBlock>::default();
    let mut db = DisturbanceBlock::default();
    let mut cb = CommandBlock::default();
    let zero = DisturbanceBlock::default();
    let mut cmds = vec![CommandBlock::default(); n];
    let mut seen = vec![false; n];
    let mut dists = vec![DisturbanceBlock::default(); n];
    let mut injected = vec![false; n];
    let mut last_dt = 0.0;
    let mut rec = Recorder::new(&cfg, Some(&out), cfg.record_every)?;
    let mut steps = match (a.from, a.to) {
        (None, None) => None,
        (from, to) => {
            let p = out.join("steps.csv");
            let f = std::fs::File::create(&p)
                .with_context(|| format!("cannot create {}", p.display()))?;
            let mut w = BufWriter::new(f);
            writeln!(
                w,
                "task,k,release_s,jitter_us,output_us,exec_us,in0,in0_seq,in0_t,in1,in1_seq,in1_t"
            )?;
            Some((
                w,
                from.unwrap_or(f64::NEG_INFINITY),
                to.unwrap_or(f64::INFINITY),
            ))
        }
    };
    let sec = |ns: u64| ns.saturating_sub(epoch_ns) as f64 * 1e-9;

    for &(_, _, ev) in &events {
        // (task name, its record, inputs as (name, seq, t)) for steps.csv.
        let mut trace: Option<Trace> = None;
        match ev {
            Ev::Plant(r) => {
                let w = plant_log.record(r);
                let k = w[col::K];
                sea.begin(w[col::RELEASE]);
                let mut fresh = 0u64;
                for i in 0..n {
                    let v = col::PLANT_VESSELS + 3 * i;
                    if w[v] == NONE {
                        sea.vessel(&mut plant, i, k, None);
                        continue;
                    }
                    let user = format!("plant cycle {k}");
                    let mut c = *cmd_rings[i].get(w[v], &format!("command/{i}"), &user)?;
                    c.header.publish_ns = w[v + 1];
                    if !matches!(
                        sea.vessel(&mut plant, i, k, Some(&c)),
                        Arrival::Fresh { .. }
                    ) {
                        bail!(
                            "{user}: command/{i} sample {} was logged fresh but is not",
                            w[v]
                        );
                    }
                    cmds[i] = c;
                    seen[i] = true;
                    fresh += 1;
                }
                last_dt = sea.end(&mut plant, k, &mut pb);
                pb.header.sample_ns = w[col::RELEASE];
                pb.header.publish_ns = w[col::OUTPUT];
                plant_ring.put(pb.header.seq, &pb);
                trace = Some((
                    "plant".into(),
                    w,
                    [("fresh_commands", fresh, f64::NAN), ("", NONE, f64::NAN)],
                ));
            }
            Ev::PlantRow(r) => {
                let w = plant_log.record(r);
                let k = w[col::K];
                let user = format!("plant cycle {k} (its trajectory row)");
                for (i, d) in dists.iter_mut().enumerate() {
                    let s = w[col::PLANT_VESSELS + 3 * i + 2];
                    if s != NONE {
                        *d = *dist_rings[i].get(s, &format!("disturbance/{i}"), &user)?;
                    }
                }
                if w[col::PLANT_SENSOR] != NONE {
                    if !seen.iter().all(|&s| s) {
                        bail!("{user}: a row was logged before every vessel had a command");
                    }
                    let s = sensor_ring.get(w[col::PLANT_SENSOR], "sensor", &user)?;
                    rec.record(k, last_dt, &pb, s, &dists, &cmds)?;
                }
            }
            Ev::Sensor(r) => {
                let w = sensor_log.record(r);
                let user = format!("sensor cycle {}", w[col::K]);
                let p = plant_ring.get(w[col::IN0], "plant", &user)?;
                sensor.step(p, h, &mut sb);
                sb.header.sample_ns = p.header.sample_ns;
                sb.header.publish_ns = w[col::OUTPUT];
                sensor_ring.put(sb.header.seq, &sb);
                let pt = p.header.t;
                trace = Some((
                    "sensor".into(),
                    w,
                    [("plant", w[col::IN0], pt), ("", NONE, f64::NAN)],
                ));
            }
            Ev::Observer(i, r) => {
                let w = observer_logs[i].record(r);
                let user = format!("observer.{i} cycle {}", w[col::K]);
                let s = sensor_ring.get(w[col::IN0], "sensor", &user)?;
                let p = plant_ring.get(w[col::IN1], "plant", &user)?;
                observers[i].step(s, p, h, &mut db);
                dist_rings[i].put(db.header.seq, &db);
                let (st, pt) = (s.header.t, p.header.t);
                trace = Some((
                    format!("observer.{i}"),
                    w,
                    [("sensor", w[col::IN0], st), ("plant", w[col::IN1], pt)],
                ));
            }
            Ev::Controller(i, r) => {
                let w = controller_logs[i].record(r);
                let name = format!("controller.{i}");
                let user = format!("{name} cycle {}", w[col::K]);
                let mut s = sensor_ring.get(w[col::IN0], "sensor", &user)?;
                if nan_due(&cfg.faults, &name, s.header.t, &mut injected[i]) {
                    *faulty = *s;
                    faulty.vessels[i].eta[0] = f64::NAN;
                    s = &*faulty;
                }
                let d = if w[col::IN1] == NONE {
                    &zero
                } else {
                    dist_rings[i].get(w[col::IN1], &format!("disturbance/{i}"), &user)?
                };
                controllers[i].step(s, d, h, &mut cb);
                cmd_rings[i].put(cb.header.seq, &cb);
                let (st, dtt) = (s.header.t, d.header.t);
                trace = Some((
                    name,
                    w,
                    [
                        ("sensor", w[col::IN0], st),
                        ("disturbance", w[col::IN1], dtt),
                    ],
                ));
            }
        }
        if let (Some((w, from, to)), Some((name, r, ins))) = (steps.as_mut(), trace) {
            let t = sec(r[col::RELEASE]);
            if t >= *from && t <= *to {
                let us = |a: u64, b: u64| b.saturating_sub(a) as f64 * 1e-3;
                write!(
                    w,
                    "{name},{},{t:.9},{:.3},{:.3},{:.3}",
                    r[col::K],
                    us(r[col::RELEASE], r[col::WAKE]),
                    us(r[col::WAKE], r[col::OUTPUT]),
                    us(r[col::WAKE], r[col::DONE]),
                )?;
                for (what, seq, it) in ins {
                    match (seq == NONE, it.is_nan()) {
                        (true, _) => write!(w, ",{what},,")?,
                        (false, true) => write!(w, ",{what},{seq},")?,
                        (false, false) => write!(w, ",{what},{seq},{it}")?,
                    }
                }
                writeln!(w)?;
            }
        }
    }
    if let Some((mut w, _, _)) = steps {
        w.flush()?;
    }
    let (_, fleet) = rec.finish()?;
    let c = compare_csv(
        &dir.join("trajectory.csv"),
        &out.join("trajectory.csv"),
        a.tolerance,
    )?;
    let covered = c.rows_compared == c.rows_recorded || (truncated && c.rows_compared > 0);
    let matched = covered && c.first_mismatch.is_none();
    let doc = json!({
        "run": dir.display().to_string(),
        "events": events.len(),
        "replayed_until_s": sec(end_ns),
        "log_truncated": truncated,
        "same_build": same_build,
        "tolerance": a.tolerance,
        "comparison": c,
        "matched": matched,
        "metrics": crate::sim::metrics_json(&fleet),
    });
    crate::sim::write_json(&out.join("replay.json"), &doc)?;
    println!(
        "replayed {} task steps of {} (up to t = {:.3} s{}) in-process",
        events.len(),
        dir.display(),
        sec(end_ns),
        if truncated {
            ", where the timing log ends"
        } else {
            ""
        }
    );
    println!(
        "trajectory.csv: {} of {} recorded rows compared, {} identical, max |difference| {:e} (tolerance {:e})",
        c.rows_compared, c.rows_recorded, c.rows_identical, c.max_abs_diff, a.tolerance
    );
    if let Some((r, col, x, y)) = &c.first_mismatch {
        println!("first difference: row {r}, column {col}: recorded {x}, replayed {y}");
    }
    if !covered {
        println!(
            "the replay produced {} rows where the run recorded {}",
            c.rows_replayed, c.rows_recorded
        );
    }
    println!(
        "{}: wrote {}/replay.json and trajectory.csv{}",
        if matched {
            "reproduced"
        } else {
            "NOT reproduced"
        },
        out.display(),
        if a.from.is_some() || a.to.is_some() {
            " and steps.csv"
        } else {
            ""
        }
    );
    Ok(matched)
}
