//! `uavbs-vehicle --id N`: the onboard controller of one UAV-BS.
use clap::Parser;
use std::process::ExitCode;
use uavbs::cli::{finish, logging::init_role_logging, role::CommonArgs};
use uavbs::fleet::processes::vehicle::run_vehicle;

#[derive(Parser)]
#[command(
    name = "uavbs-vehicle",
    version,
    about = "Vehicle process of a uavbs fleet: one UAV-BS's onboard controller"
)]
struct Args {
    #[command(flatten)]
    common: CommonArgs,
    /// Vehicle id, 0-based, below the fleet size.
    #[arg(long)]
    id: u32,
}

fn main() -> ExitCode {
    init_role_logging();
    let args = Args::parse();
    finish(
        "uavbs-vehicle",
        run_vehicle(&args.common.role_args(), args.id),
    )
}
