//! The paper's messages in `record.mcap` and the live view: the encodings of one
//! recorded step (a trajectory.csv row per vessel) on the runtime's generic sinks
//! ([`flotilla_runtime::mcap_sink`]), and the run's end (the report as a metadata record,
//! the configuration as an attachment, the tasks' timing channels).
//!
//! Channels (protobuf; Foxglove decodes every one without plugins):
//!
//! | topic | schema | what |
//! |---|---|---|
//! | `/tf` | `foxglove.FrameTransform` | `enu` (Foxglove's world) -> `ned` (the paper's frame): a 180 degree turn about (1, 1, 0)/sqrt 2, so the picture is not mirrored |
//! | `/fleet/poses` | `foxglove.PosesInFrame` | every vessel's pose eta = (x, y, psi) in `ned` (the 3D panel draws the formation) |
//! | `/fleet/desired` | `foxglove.PosesInFrame` | every vessel's desired pose eta_d (eqs 1-3, the leader and the offsets) |
//! | `/plant/<i>` | `vesselstate.VesselState` | true eta, nu (eq 1) and the true disturbance tau_d (eq 73) |
//! | `/sensor/<i>` | `estimate.Estimate` | the high-gain observer's nu_hat (eq 47) |
//! | `/disturbance/<i>` | `disturbanceestimate.DisturbanceEstimate` | the disturbance observer's tau_d_hat (eqs 51-55) |
//! | `/command/<i>` | `command.Command` | tau (eq 46, saturated), eta_d, the RBF weight norms theta |
//! | `/error/<i>` | `errorbounds.ErrorBounds` | z_1 = eta - eta_d against its bounds (eqs 20-21) and the ratio max_j |z_j|/bound_j |
//! | `/timing/<task>` | `taskcycles.TaskCycles` | each task's cycles ([`flotilla_runtime::mcap_sink::timing`]) |
//!
//! Log time is the block's publish time (Unix ns; in-process: the run's start plus the
//! logical time), publish time the block's logical time t (ns).

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::Context;

type Result<T, E = anyhow::Error> = core::result::Result<T, E>;
use flotilla_runtime::mcap_sink::{self, Chan, McapSink, Sinks};
use foxglove::messages::{FrameTransform, Pose, PosesInFrame, Quaternion, Timestamp, Vector3};
use foxglove::Encode;

use crate::config::Config;

/// True state of one vessel (`/plant/<i>`).
#[derive(Debug, Clone, Default, foxglove::Encode)]
pub struct VesselState {
    /// Logical time (s).
    pub t: f64,
    /// North position x (m).
    pub x: f64,
    /// East position y (m).
    pub y: f64,
    /// Heading psi (rad).
    pub psi: f64,
    /// Surge velocity u (m/s).
    pub u: f64,
    /// Sway velocity v (m/s).
    pub v: f64,
    /// Yaw rate r (rad/s).
    pub r: f64,
    /// True disturbance, surge (N).
    pub taud_u: f64,
    /// True disturbance, sway (N).
    pub taud_v: f64,
    /// True disturbance, yaw (N m).
    pub taud_r: f64,
}

/// Velocity estimate of the high-gain observer (`/sensor/<i>`, eq 47).
#[derive(Debug, Clone, Default, foxglove::Encode)]
pub struct Estimate {
    /// Logical time (s).
    pub t: f64,
    /// u_hat.
    pub u_hat: f64,
    /// v_hat.
    pub v_hat: f64,
    /// r_hat.
    pub r_hat: f64,
}

/// Disturbance estimate (`/disturbance/<i>`, eqs 51-55) beside the true value.
#[derive(Debug, Clone, Default, foxglove::Encode)]
pub struct DisturbanceEstimate {
    /// Logical time (s).
    pub t: f64,
    /// tau_d_hat, surge.
    pub u: f64,
    /// tau_d_hat, sway.
    pub v: f64,
    /// tau_d_hat, yaw.
    pub r: f64,
}

/// The controller's output (`/command/<i>`, eq 46).
#[derive(Debug, Clone, Default, foxglove::Encode)]
pub struct Command {
    /// Logical time (s).
    pub t: f64,
    /// tau, surge (N).
    pub tau_u: f64,
    /// tau, sway (N).
    pub tau_v: f64,
    /// tau, yaw (N m).
    pub tau_r: f64,
    /// Desired x_d (m).
    pub x_d: f64,
    /// Desired y_d (m).
    pub y_d: f64,
    /// Desired psi_d (rad).
    pub psi_d: f64,
    /// RBF weight norm, surge.
    pub theta_u: f64,
    /// RBF weight norm, sway.
    pub theta_v: f64,
    /// RBF weight norm, yaw.
    pub theta_r: f64,
}

/// The tracking error against its bounds (`/error/<i>`, eqs 20-21).
#[derive(Debug, Clone, Default, foxglove::Encode)]
pub struct ErrorBounds {
    /// Logical time (s).
    pub t: f64,
    /// z_x (m).
    pub z_x: f64,
    /// z_y (m).
    pub z_y: f64,
    /// z_psi (rad).
    pub z_psi: f64,
    /// Lower bound, x.
    pub lo_x: f64,
    /// Upper bound, x.
    pub hi_x: f64,
    /// Lower bound, y.
    pub lo_y: f64,
    /// Upper bound, y.
    pub hi_y: f64,
    /// Lower bound, psi.
    pub lo_psi: f64,
    /// Upper bound, psi.
    pub hi_psi: f64,
    /// max_j |z_j| / bound_j (1: the barrier is reached).
    pub ratio: f64,
}

/// One vessel's values of a recorded step, in trajectory.csv's column order after `t`
/// and `vessel`: eta, nu, eta_d, z, (lo, hi) interleaved, tau, tau_d, tau_d_hat, nu_hat,
/// theta_norm.
pub type RowValues = [f64; 33];

/// When each block of a step was published (CLOCK_MONOTONIC ns; 0: in-process).
#[derive(Debug, Clone, Default)]
pub struct Stamps {
    /// The plant block.
    pub plant: u64,
    /// The sensor block.
    pub sensor: u64,
    /// Each vessel's disturbance block.
    pub dist: Vec<u64>,
    /// Each vessel's command block.
    pub cmd: Vec<u64>,
}

/// Channels of one vessel.
struct VesselChans {
    plant: Chan,
    sensor: Chan,
    dist: Chan,
    cmd: Chan,
    err: Chan,
}

/// The paper's channels on a set of sinks, and reused messages (no allocation per step
/// once the buffers have grown).
pub struct PaperMcap {
    sinks: Sinks,
    tf: Chan,
    poses: Chan,
    desired: Chan,
    vessels: Vec<VesselChans>,
    buf: Vec<u8>,
    fleet: PosesInFrame,
    fleet_d: PosesInFrame,
    /// Unix - monotonic (ns).
    offset: i128,
    /// Unix ns of logical time 0 (in-process runs and exports).
    start_unix_ns: u64,
    /// The live view's next `/tf` (every second, for clients that join late).
    next_tf_k: u64,
    /// `/tf` went to the file.
    tf_written: bool,
    steps_per_s: u64,
}

fn pose(x: f64, y: f64, psi: f64) -> Pose {
    Pose {
        position: Some(Vector3 { x, y, z: 0.0 }),
        orientation: Some(Quaternion {
            x: 0.0,
            y: 0.0,
            z: (psi / 2.0).sin(),
            w: (psi / 2.0).cos(),
        }),
    }
}

fn stamp(ns: u64) -> Timestamp {
    Timestamp::new((ns / 1_000_000_000) as u32, (ns % 1_000_000_000) as u32)
}

impl PaperMcap {
    /// Registers the channels of `n` vessels on `sinks`; `start_unix_ns` is logical time
    /// 0 in Unix ns.
    pub fn new(mut sinks: Sinks, n: usize, step_s: f64, start_unix_ns: u64) -> Result<Self> {
        let ft = FrameTransform::get_schema().context("FrameTransform schema")?;
        let pf = PosesInFrame::get_schema().context("PosesInFrame schema")?;
        let tf = sinks.channel("/tf", &ft)?;
        let poses = sinks.channel("/fleet/poses", &pf)?;
        let desired = sinks.channel("/fleet/desired", &pf)?;
        let s = |x: Option<mcap_sink::Schema>| x.context("a derived message has a schema");
        let (vs, es, ds, cs, bs) = (
            s(VesselState::get_schema())?,
            s(Estimate::get_schema())?,
            s(DisturbanceEstimate::get_schema())?,
            s(Command::get_schema())?,
            s(ErrorBounds::get_schema())?,
        );
        let mut vessels = Vec::with_capacity(n);
        for i in 0..n {
            vessels.push(VesselChans {
                plant: sinks.channel(&format!("/plant/{i}"), &vs)?,
                sensor: sinks.channel(&format!("/sensor/{i}"), &es)?,
                dist: sinks.channel(&format!("/disturbance/{i}"), &ds)?,
                cmd: sinks.channel(&format!("/command/{i}"), &cs)?,
                err: sinks.channel(&format!("/error/{i}"), &bs)?,
            });
        }
        let frame = |id: &str| PosesInFrame {
            timestamp: None,
            frame_id: id.into(),
            poses: vec![pose(0.0, 0.0, 0.0); n],
        };
        Ok(Self {
            sinks,
            tf,
            poses,
            desired,
            vessels,
            buf: Vec::with_capacity(1024),
            fleet: frame("ned"),
            fleet_d: frame("ned"),
            offset: mcap_sink::unix_offset_ns(),
            start_unix_ns,
            next_tf_k: 0,
            tf_written: false,
            steps_per_s: ((1.0 / step_s).round() as u64).max(1),
        })
    }

    /// Whether step `k` is written anywhere (the caller builds its rows only then).
    pub fn wants(&self, k: u64) -> bool {
        self.sinks.wants(k)
    }

    fn unix(&self, mono_ns: u64, t_ns: u64) -> u64 {
        if mono_ns == 0 {
            self.start_unix_ns + t_ns
        } else {
            (mono_ns as i128 + self.offset).max(0) as u64
        }
    }

    fn put<M: Encode>(&mut self, k: u64, ch: Chan, log: u64, t_ns: u64, m: &M) {
        self.buf.clear();
        if m.encode(&mut self.buf).is_ok() {
            self.sinks.write(k, ch, log, t_ns, &self.buf);
        } else {
            self.sinks.errors += 1;
        }
    }

    /// Writes step `k` at logical time `t` (s): `rows[i]` is vessel i's values.
    pub fn step(&mut self, k: u64, t: f64, st: &Stamps, rows: &[RowValues]) {
        let t_ns = (t * 1e9).round().max(0.0) as u64;
        let lp = self.unix(st.plant, t_ns);
        let first = !self.tf_written;
        if first || (self.sinks.live.is_some() && k >= self.next_tf_k) {
            let tf = FrameTransform {
                timestamp: Some(stamp(lp)),
                parent_frame_id: "enu".into(),
                child_frame_id: "ned".into(),
                translation: Some(Vector3::default()),
                rotation: Some(Quaternion {
                    x: std::f64::consts::FRAC_1_SQRT_2,
                    y: std::f64::consts::FRAC_1_SQRT_2,
                    z: 0.0,
                    w: 0.0,
                }),
            };
            // The file gets it once (at step 0, or the first step written); the live
            // view every second.
            let ch = self.tf;
            self.buf.clear();
            if tf.encode(&mut self.buf).is_ok() {
                if let (true, Some(f)) = (first, self.sinks.file.as_mut()) {
                    if f.write(ch, lp, t_ns, &self.buf).is_err() {
                        self.sinks.errors += 1;
                    }
                }
                if let Some(l) = self.sinks.live.as_ref() {
                    l.write(ch, lp, &self.buf);
                }
            }
            self.next_tf_k = k + self.steps_per_s;
            self.tf_written = true;
        }
        let ts = Some(stamp(lp));
        self.fleet.timestamp = ts;
        self.fleet_d.timestamp = ts;
        for (i, r) in rows.iter().enumerate() {
            self.fleet.poses[i] = pose(r[0], r[1], r[2]);
            self.fleet_d.poses[i] = pose(r[6], r[7], r[8]);
        }
        let (fleet, fleet_d) = (
            std::mem::take(&mut self.fleet),
            std::mem::take(&mut self.fleet_d),
        );
        self.put(k, self.poses, lp, t_ns, &fleet);
        self.put(k, self.desired, lp, t_ns, &fleet_d);
        self.fleet = fleet;
        self.fleet_d = fleet_d;
        let ls = self.unix(st.sensor, t_ns);
        for (i, r) in rows.iter().enumerate() {
            let ld = self.unix(st.dist.get(i).copied().unwrap_or(0), t_ns);
            let lc = self.unix(st.cmd.get(i).copied().unwrap_or(0), t_ns);
            let c = &self.vessels[i];
            let (pc, sc, dc, cc, ec) = (c.plant, c.sensor, c.dist, c.cmd, c.err);
            let state = VesselState {
                t,
                x: r[0],
                y: r[1],
                psi: r[2],
                u: r[3],
                v: r[4],
                r: r[5],
                taud_u: r[21],
                taud_v: r[22],
                taud_r: r[23],
            };
            self.put(k, pc, lp, t_ns, &state);
            let est = Estimate {
                t,
                u_hat: r[27],
                v_hat: r[28],
                r_hat: r[29],
            };
            self.put(k, sc, ls, t_ns, &est);
            let dist = DisturbanceEstimate {
                t,
                u: r[24],
                v: r[25],
                r: r[26],
            };
            self.put(k, dc, ld, t_ns, &dist);
            let cmd = Command {
                t,
                tau_u: r[18],
                tau_v: r[19],
                tau_r: r[20],
                x_d: r[6],
                y_d: r[7],
                psi_d: r[8],
                theta_u: r[30],
                theta_v: r[31],
                theta_r: r[32],
            };
            self.put(k, cc, lc, t_ns, &cmd);
            let v3 = |a: f64, b: f64, c: f64| flotilla_tasks::V3::new(a, b, c);
            let b = flotilla_tasks::controller::BoundsAt {
                lo: v3(r[12], r[14], r[16]),
                hi: v3(r[13], r[15], r[17]),
                dlo: flotilla_tasks::V3::zeros(),
                dhi: flotilla_tasks::V3::zeros(),
            };
            let err = ErrorBounds {
                t,
                z_x: r[9],
                z_y: r[10],
                z_psi: r[11],
                lo_x: r[12],
                hi_x: r[13],
                lo_y: r[14],
                hi_y: r[15],
                lo_psi: r[16],
                hi_psi: r[17],
                ratio: flotilla_tasks::controller::Bounds::ratio(&b, &v3(r[9], r[10], r[11])),
            };
            self.put(k, ec, lc, t_ns, &err);
        }
    }

    /// Messages written to the file so far.
    pub fn messages(&self) -> u64 {
        self.sinks.file.as_ref().map_or(0, |f| f.messages)
    }

    /// Closes the file (and stops the live view); returns (messages, errors, first error).
    pub fn finish(mut self) -> (u64, u64, Option<String>) {
        let n = self.messages();
        self.sinks.live = None;
        if let Some(f) = self.sinks.file.take() {
            if let Err(e) = f.finish() {
                self.sinks.errors += 1;
                self.sinks.error.get_or_insert_with(|| e.to_string());
            }
        }
        (n, self.sinks.errors, self.sinks.error)
    }
}

/// Unix ns now.
pub fn unix_now_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0)
}

/// What [`finalize`] wrote.
#[derive(Debug, Clone, Default, serde::Serialize, serde::Deserialize)]
pub struct Finalized {
    /// Size of `record.mcap` (bytes).
    pub bytes: u64,
    /// Messages in it.
    pub messages: u64,
    /// Timing messages among them.
    pub timing_messages: u64,
}

/// The run's end, off every task's path: rewrites `dir/record.mcap` (the recorder's
/// stream) with the tasks' timing channels from `dir/timing/` (one message per
/// `mcap_every` cycles), the run's report (`report_file`: report.json or summary.json) as
/// a metadata record `report` and `config.resolved.json` as an attachment.
pub fn finalize(dir: &Path, cfg: &Config, report_file: &str) -> Result<Finalized> {
    let path = dir.join(mcap_sink::FILE_NAME);
    let tmp = dir.join("record.mcap.tmp");
    let mut sink = McapSink::create(&tmp)?;
    let mut messages = 0;
    if path.exists() {
        messages += mcap_sink::copy_file(&path, &mut sink)
            .with_context(|| format!("cannot read the recorder's {}", path.display()))?;
    }
    let t = mcap_sink::timing::write(
        &mut sink,
        &cfg.graph_spec(),
        dir,
        cfg.mcap_every(),
        mcap_sink::unix_offset_ns(),
    )?;
    let timing_messages: u64 = t.tasks.iter().map(|(_, n)| n).sum();
    messages += timing_messages;
    let now = unix_now_ns();
    let rp = dir.join(report_file);
    if let Ok(text) = std::fs::read_to_string(&rp) {
        let mut m = BTreeMap::new();
        m.insert(report_file.to_string(), text);
        sink.metadata("report", m)?;
    }
    let config = serde_json::to_vec_pretty(cfg)?;
    sink.attach("config.resolved.json", "application/json", now, &config)?;
    let bytes = sink.finish()?;
    std::fs::rename(&tmp, &path)
        .with_context(|| format!("cannot rename {} to {}", tmp.display(), path.display()))?;
    Ok(Finalized {
        bytes,
        messages,
        timing_messages,
    })
}

/// [`finalize`], printing what it wrote, or a warning (the run's other files stand).
pub fn finalize_and_print(dir: &Path, cfg: &Config, report_file: &str) {
    match finalize(dir, cfg, report_file) {
        Ok(f) => println!(
            "wrote {}/record.mcap ({} messages, {:.2} MB)",
            dir.display(),
            f.messages,
            f.bytes as f64 / 1e6
        ),
        Err(e) => eprintln!("flotilla: warning: record.mcap is incomplete: {e:#}"),
    }
}
