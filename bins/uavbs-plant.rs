//! `uavbs-plant`: the physical world of one fleet (airframes, simulated time, telemetry).
use clap::Parser;
use std::process::ExitCode;
use uavbs::engine::processes::cli::{finish, init_role_logging, CommonArgs};
use uavbs::engine::processes::{plant::run_plant, TimeMode};

#[derive(Parser)]
#[command(
    name = "uavbs-plant",
    about = "Plant process of a uavbs fleet: owns simulated time and the airframes"
)]
struct Args {
    #[command(flatten)]
    common: CommonArgs,
    /// lockstep: wait for every vehicle each tick; realtime: pace ticks by the wall clock.
    #[arg(long, value_parser = ["lockstep", "realtime"], default_value = "lockstep")]
    mode: String,
    /// Realtime speed factor (2 = twice real time).
    #[arg(long, default_value_t = 1.0, value_parser = positive_speed)]
    speed: f64,
}

fn positive_speed(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 => Ok(v),
        _ => Err(format!(
            "`{s}` is not a speed factor: pass a number greater than 0, e.g. --speed 10"
        )),
    }
}

fn main() -> ExitCode {
    init_role_logging();
    let args = Args::parse();
    let mode = if args.mode == "realtime" {
        TimeMode::Realtime { speed: args.speed }
    } else {
        TimeMode::Lockstep
    };
    finish("uavbs-plant", run_plant(&args.common.role_args(), mode))
}
