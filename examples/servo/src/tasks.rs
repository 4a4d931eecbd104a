//! The servo's blocks and tasks: a DC motor (plant), its encoder, a Kalman filter, a PID
//! position controller and a setpoint profile. Each task is a plain deterministic state
//! machine over the runtime's `Task` trait: no clock, no I/O, no allocation in `step`.

use std::f64::consts::TAU;

use flotilla_runtime::block::{Digest, Header, Message, PortType, ZeroCopySend, FLAG_VALID};
use flotilla_runtime::message;
use flotilla_runtime::task::{Inputs, StepContext, Task};
use serde_json::json;

use crate::config::{EncoderCfg, KalmanCfg, Motor, PidCfg, SetpointCfg};

// ---------------------------------------------------------------------------------------
// Blocks: #[repr(C)] plain data, a Header first, a versioned type name.

/// The motor's state, published by the plant.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("servo::PlantState::v1")]
pub struct PlantState {
    /// Common header.
    pub header: Header,
    /// Shaft angle (rad).
    pub angle: f64,
    /// Shaft speed (rad/s).
    pub speed: f64,
    /// Applied voltage (V).
    pub voltage: f64,
    /// Armature current (A).
    pub current: f64,
}

/// A quantised encoder reading.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("servo::Counts::v1")]
pub struct Counts {
    /// Common header.
    pub header: Header,
    /// Encoder counts since zero.
    pub count: i64,
    /// The counts as an angle (rad).
    pub angle: f64,
}

/// The Kalman filter's estimate.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("servo::Estimate::v1")]
pub struct Estimate {
    /// Common header.
    pub header: Header,
    /// Estimated angle (rad).
    pub angle: f64,
    /// Estimated speed (rad/s).
    pub speed: f64,
    /// Variance of the angle estimate (rad^2).
    pub var_angle: f64,
    /// Last innovation (measurement minus prediction, rad).
    pub innovation: f64,
}

/// The position reference.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("servo::Setpoint::v1")]
pub struct Setpoint {
    /// Common header (`t`: the time `angle` holds at).
    pub header: Header,
    /// Reference angle (rad).
    pub angle: f64,
    /// Reference speed (rad/s), for feed-forward and extrapolation.
    pub speed: f64,
    /// The waypoint being approached (rad).
    pub target: f64,
}

/// The controller's voltage command. It ends with a `u32`, so the struct has 4 bytes of
/// padding: its `digest` is written field by field (padding bytes are undefined).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("servo::Command::v1")]
pub struct Command {
    /// Common header.
    pub header: Header,
    /// Voltage to apply (V).
    pub voltage: f64,
    /// The reference used (rad).
    pub setpoint: f64,
    /// Tracking error, reference minus estimate (rad).
    pub error: f64,
    /// 1 when the command was clipped to the voltage limit.
    pub saturated: u32,
}

message!(PlantState, Counts, Estimate, Setpoint);

impl Message for Command {
    fn header(&self) -> &Header {
        &self.header
    }
    fn header_mut(&mut self) -> &mut Header {
        &mut self.header
    }
    fn digest(&self, d: &mut Digest) {
        d.header(&self.header);
        d.words([
            self.voltage.to_bits(),
            self.setpoint.to_bits(),
            self.error.to_bits(),
        ]);
        d.value(&self.saturated);
    }
}

fn stamp(h: &mut Header, ctx: &StepContext) {
    h.t = ctx.t;
    h.flags = FLAG_VALID;
}

// ---------------------------------------------------------------------------------------
// Plant: the motor, integrated over each period (or, in real time, over the time that
// really passed since its previous release).

/// A DC motor with viscous and Coulomb friction; the inductance is neglected, which
/// leaves two states (angle, speed) and the voltage as input.
pub struct Plant {
    m: Motor,
    angle: f64,
    speed: f64,
    last_s: Option<f64>,
}

impl Plant {
    /// A motor at rest at angle 0.
    pub fn new(m: Motor) -> Plant {
        Plant {
            m,
            angle: 0.0,
            speed: 0.0,
            last_s: None,
        }
    }

    /// Net torque (N m) at speed `w` under voltage `v`, Coulomb friction aside.
    fn drive(&self, v: f64, w: f64) -> f64 {
        let i = (v - self.m.kt * w) / self.m.resistance;
        self.m.kt * i - self.m.viscous * w
    }

    /// Semi-implicit Euler over `dt` in `substeps` steps, with stiction: a shaft at rest
    /// stays at rest while the drive torque is within the Coulomb friction.
    fn integrate(&mut self, v: f64, dt: f64) {
        let n = self.m.substeps.max(1);
        let h = dt / n as f64;
        let (j, c) = (self.m.inertia, self.m.coulomb);
        for _ in 0..n {
            let tau = self.drive(v, self.speed);
            if self.speed == 0.0 {
                if tau.abs() > c {
                    self.speed += h * (tau - c * tau.signum()) / j;
                }
            } else {
                let w = self.speed + h * (tau - c * self.speed.signum()) / j;
                // Friction cannot reverse the motion: it stops it.
                self.speed = if w * self.speed < 0.0 { 0.0 } else { w };
            }
            self.angle += h * self.speed;
        }
    }
}

impl Task for Plant {
    type Output = PlantState;
    fn inputs(&self) -> Vec<PortType> {
        vec![PortType::of::<Command>()]
    }
    fn step(&mut self, ctx: &StepContext, inputs: &Inputs<'_>, out: &mut PlantState) {
        let v = inputs
            .get::<Command>(0)
            .map_or(0.0, |c| c.voltage)
            .clamp(-self.m.v_max, self.m.v_max);
        let dt = match ctx.elapsed_s() {
            None => ctx.period_s, // logical time: one period
            Some(now) => {
                let dt = self.last_s.map_or(ctx.period_s, |l| now - l);
                self.last_s = Some(now);
                dt.clamp(0.0, 50.0 * ctx.period_s)
            }
        };
        // Publish the state at the start of the period, then integrate over it: the
        // output of release k is the state at its release time.
        out.angle = self.angle;
        out.speed = self.speed;
        out.voltage = v;
        out.current = (v - self.m.kt * self.speed) / self.m.resistance;
        stamp(&mut out.header, ctx);
        self.integrate(v, dt);
    }
    fn report(&mut self) -> Option<serde_json::Value> {
        Some(json!({ "final_angle_rad": self.angle, "final_speed_rad_s": self.speed }))
    }
}

// ---------------------------------------------------------------------------------------
// Encoder: quantises the angle.

/// An incremental encoder of `counts_per_rev` counts per revolution.
pub struct Encoder {
    per_count: f64,
}

impl Encoder {
    /// An encoder of the given resolution.
    pub fn new(c: EncoderCfg) -> Encoder {
        Encoder {
            per_count: TAU / c.counts_per_rev as f64,
        }
    }
}

impl Task for Encoder {
    type Output = Counts;
    fn inputs(&self) -> Vec<PortType> {
        vec![PortType::of::<PlantState>()]
    }
    fn step(&mut self, ctx: &StepContext, inputs: &Inputs<'_>, out: &mut Counts) {
        if let Some(p) = inputs.get::<PlantState>(0) {
            out.count = (p.angle / self.per_count).floor() as i64;
            out.angle = out.count as f64 * self.per_count;
        }
        stamp(&mut out.header, ctx);
    }
}

// ---------------------------------------------------------------------------------------
// Kalman filter: constant-speed model, quantisation as measurement noise.

/// A two-state (angle, speed) Kalman filter on the encoder's angle.
pub struct Kalman {
    q: f64,
    r: f64,
    x: [f64; 2],
    p: [[f64; 2]; 2],
    last_seq: Option<u64>,
    innovation: f64,
}

impl Kalman {
    /// A filter with white acceleration noise of `accel_std` and the quantisation
    /// variance of a `counts_per_rev` encoder (step^2 / 12).
    pub fn new(k: KalmanCfg, e: EncoderCfg) -> Kalman {
        let step = TAU / e.counts_per_rev as f64;
        Kalman {
            q: k.accel_std * k.accel_std,
            r: step * step / 12.0,
            x: [0.0; 2],
            p: [[1.0, 0.0], [0.0, 100.0]],
            last_seq: None,
            innovation: 0.0,
        }
    }

    fn predict(&mut self, dt: f64) {
        let [a, w] = self.x;
        self.x = [a + dt * w, w];
        let p = self.p;
        // P = F P F' + Q, F = [[1, dt], [0, 1]], Q = q [[dt^3/3, dt^2/2], [dt^2/2, dt]].
        let p00 = p[0][0] + dt * (p[1][0] + p[0][1]) + dt * dt * p[1][1];
        let p01 = p[0][1] + dt * p[1][1];
        let p11 = p[1][1];
        let (d2, d3) = (dt * dt, dt * dt * dt);
        self.p = [
            [p00 + self.q * d3 / 3.0, p01 + self.q * d2 / 2.0],
            [p01 + self.q * d2 / 2.0, p11 + self.q * dt],
        ];
    }

    fn update(&mut self, z: f64) {
        let p = self.p;
        let s = p[0][0] + self.r;
        let k = [p[0][0] / s, p[1][0] / s];
        self.innovation = z - self.x[0];
        self.x[0] += k[0] * self.innovation;
        self.x[1] += k[1] * self.innovation;
        self.p = [
            [(1.0 - k[0]) * p[0][0], (1.0 - k[0]) * p[0][1]],
            [p[1][0] - k[1] * p[0][0], p[1][1] - k[1] * p[0][1]],
        ];
    }
}

impl Task for Kalman {
    type Output = Estimate;
    fn inputs(&self) -> Vec<PortType> {
        vec![PortType::of::<Counts>()]
    }
    fn step(&mut self, ctx: &StepContext, inputs: &Inputs<'_>, out: &mut Estimate) {
        self.predict(ctx.period_s);
        // A new sample is told by its sequence number: the same test holds in every
        // executor, whatever the rates of producer and consumer.
        if let Some(c) = inputs.get::<Counts>(0) {
            if self.last_seq != Some(c.header.seq) {
                if self.last_seq.is_none() {
                    self.x = [c.angle, 0.0];
                }
                self.last_seq = Some(c.header.seq);
                self.update(c.angle);
            }
        }
        out.angle = self.x[0];
        out.speed = self.x[1];
        out.var_angle = self.p[0][0];
        out.innovation = self.innovation;
        stamp(&mut out.header, ctx);
    }
}

// ---------------------------------------------------------------------------------------
// Setpoint profile: ramps from waypoint to waypoint at a limited speed.

/// Waypoints `(t, angle)`: from time `t` on, the reference ramps to `angle` at
/// `max_speed`.
pub struct Profile {
    c: SetpointCfg,
    angle: f64,
}

impl Profile {
    /// A profile starting at angle 0.
    pub fn new(c: SetpointCfg) -> Profile {
        Profile { c, angle: 0.0 }
    }
}

impl Task for Profile {
    type Output = Setpoint;
    fn inputs(&self) -> Vec<PortType> {
        vec![]
    }
    fn step(&mut self, ctx: &StepContext, _: &Inputs<'_>, out: &mut Setpoint) {
        let target = self
            .c
            .waypoints
            .iter()
            .take_while(|w| w[0] <= ctx.t)
            .last()
            .map_or(0.0, |w| w[1]);
        let gap = target - self.angle;
        let max_move = self.c.max_speed * ctx.period_s;
        let speed = if gap.abs() > max_move {
            self.c.max_speed * gap.signum()
        } else {
            0.0
        };
        out.angle = self.angle;
        out.speed = speed;
        out.target = target;
        stamp(&mut out.header, ctx);
        self.angle += gap.clamp(-max_move, max_move);
    }
    fn safe_output(&self, out: &mut Setpoint) {
        // Stopping: hold where the reference is.
        out.angle = self.angle;
        out.speed = 0.0;
        out.target = self.angle;
    }
}

// ---------------------------------------------------------------------------------------
// PID position controller with speed feedback from the filter and anti-windup.

/// A PID controller: `kp e + ki integral(e) + kd (speed reference - speed estimate)`,
/// plus the feed-forward `kff speed reference`.
pub struct Pid {
    c: PidCfg,
    integral: f64,
    last_error: f64,
    sum_sq: f64,
    steps: u64,
    saturated: u64,
}

impl Pid {
    /// A controller at rest.
    pub fn new(c: PidCfg) -> Pid {
        Pid {
            c,
            integral: 0.0,
            last_error: 0.0,
            sum_sq: 0.0,
            steps: 0,
            saturated: 0,
        }
    }
}

impl Task for Pid {
    type Output = Command;
    fn inputs(&self) -> Vec<PortType> {
        vec![PortType::of::<Estimate>(), PortType::of::<Setpoint>()]
    }
    fn step(&mut self, ctx: &StepContext, inputs: &Inputs<'_>, out: &mut Command) {
        let (Some(est), Some(sp)) = (inputs.get::<Estimate>(0), inputs.get::<Setpoint>(1)) else {
            *out = Command::default(); // nothing to act on yet: no voltage
            stamp(&mut out.header, ctx);
            return;
        };
        // The setpoint runs slower: extrapolate it to this release.
        let reference = sp.angle + sp.speed * (ctx.t - sp.header.t);
        let e = reference - est.angle;
        let integral = self.integral + self.c.ki * e * ctx.period_s;
        let u =
            self.c.kp * e + integral + self.c.kd * (sp.speed - est.speed) + self.c.kff * sp.speed;
        let v = u.clamp(-self.c.v_limit, self.c.v_limit);
        let saturated = v != u;
        // Anti-windup: integrate only while the output is not clipped.
        if !saturated {
            self.integral = integral;
        }
        self.last_error = e;
        self.sum_sq += e * e;
        self.steps += 1;
        self.saturated += saturated as u64;
        out.voltage = v;
        out.setpoint = reference;
        out.error = e;
        out.saturated = saturated as u32;
        stamp(&mut out.header, ctx);
    }
    fn gauge(&self) -> f64 {
        self.last_error.abs()
    }
    fn report(&mut self) -> Option<serde_json::Value> {
        let rms = (self.sum_sq / self.steps.max(1) as f64).sqrt();
        Some(json!({
            "final_error_rad": self.last_error,
            "rms_error_rad": rms,
            "saturated_steps": self.saturated,
        }))
    }
}
