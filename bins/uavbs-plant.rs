//! `uavbs-plant`: the physical world of one fleet (airframes, simulated time, telemetry).
use clap::Parser;
use std::process::ExitCode;
use uavbs::cli::parsers::{speed_factor, ModeArg};
use uavbs::cli::{finish, logging::init_role_logging, role::CommonArgs};
use uavbs::fleet::processes::plant::run_plant;
use uavbs::fleet::processes::StartedProcesses;

#[derive(Parser)]
#[command(
    name = "uavbs-plant",
    version,
    about = "Plant process of a uavbs fleet: owns simulated time and the airframes"
)]
struct Args {
    #[command(flatten)]
    common: CommonArgs,
    /// lockstep: wait for every vehicle each tick; realtime: pace ticks by the wall clock.
    #[arg(long, value_enum, default_value_t = ModeArg::Lockstep)]
    mode: ModeArg,
    /// Realtime speed factor (2 = twice real time).
    #[arg(long, default_value_t = 1.0, value_parser = speed_factor)]
    speed: f64,
    /// The pids of the coordinator and of vehicles 0, 1, … as the launcher started them
    /// (comma-separated): the plant then judges liveness and announcements by these
    /// processes, not by node names. Without it (roles started by hand) names are trusted.
    #[arg(long, value_delimiter = ',')]
    fleet_pids: Vec<u32>,
}

fn main() -> ExitCode {
    init_role_logging();
    let args = Args::parse();
    let mode = args.mode.with_speed(args.speed);
    let started = StartedProcesses::from_pids(&args.fleet_pids);
    finish(
        "uavbs-plant",
        run_plant(&args.common.role_args(), mode, started),
    )
}
