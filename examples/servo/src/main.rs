//! `servo`: a DC motor position servo on Flotilla. Five tasks at four rates: the motor
//! (plant) at 2 kHz, its encoder and a Kalman filter at 1 kHz, a PID controller at
//! 250 Hz whose command reaches the plant through a delay edge (closing the loop), and a
//! setpoint profile at 100 Hz. The graph and the parameters come from `servo.toml`
//! (compiled in; `--config FILE` for another).
//!
//! ```text
//! servo sim                        in-process, logical time (the oracle)
//! servo launch [--mode lockstep]   one process per task (real time by default)
//! servo replay DIR                 re-runs a real-time run's timing logs
//! ```

mod config;
// The lock-free hand-over from a device thread to a task; a rig's encoder task would use
// it (see the README), the simulated servo does not.
#[allow(dead_code)]
mod device;
mod tasks;

use std::path::Path;

use flotilla_runtime::app::{App, BuildEnv, RunOptions};
use flotilla_runtime::cli::CliApp;
use flotilla_runtime::graph::{GraphSpec, TaskSpec};
use flotilla_runtime::task::{boxed, AnyTask};

use config::Config;

/// The application: its configuration, graph and task types.
struct Servo;

impl App for Servo {
    type Config = Config;

    fn graph(cfg: &Config) -> GraphSpec {
        cfg.graph()
    }

    fn build(cfg: &Config, spec: &TaskSpec, _env: &BuildEnv) -> Result<Box<dyn AnyTask>, String> {
        Ok(match spec.kind.as_str() {
            "plant" => boxed(tasks::Plant::new(cfg.motor)),
            "encoder" => boxed(tasks::Encoder::new(cfg.encoder)),
            "kalman" => boxed(tasks::Kalman::new(cfg.kalman, cfg.encoder)),
            "pid" => boxed(tasks::Pid::new(cfg.pid)),
            "setpoint" => boxed(tasks::Profile::new(cfg.setpoint.clone())),
            other => {
                return Err(format!(
                    "`kind` {other:?} is not a task type of servo (known: plant, encoder, kalman, pid, setpoint)"
                ))
            }
        })
    }

    fn run_options(cfg: &Config) -> RunOptions {
        let mut o = RunOptions::new(cfg.duration_s);
        o.timing_log_s = cfg.run.timing_log_s;
        o.mlockall = cfg.run.mlockall;
        o
    }
}

impl CliApp for Servo {
    const NAME: &'static str = "servo";

    fn default_config() -> Config {
        Config::from_toml(config::DEFAULT_TOML).expect("the built-in servo.toml is valid")
    }

    fn load_config(path: &Path) -> Result<Config, String> {
        Config::load(path)
    }

    fn set_duration(cfg: &mut Config, duration_s: f64) {
        cfg.duration_s = duration_s;
    }
}

fn main() -> std::process::ExitCode {
    flotilla_runtime::cli::main::<Servo>()
}
