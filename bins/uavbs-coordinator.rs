//! `uavbs-coordinator`: assignment and virtual-point updates for one fleet.
use clap::Parser;
use std::process::ExitCode;
use uavbs::cli::{finish, logging::init_role_logging, role::CommonArgs};
use uavbs::fleet::processes::coordinator::run_coordinator;

#[derive(Parser)]
#[command(
    name = "uavbs-coordinator",
    version,
    about = "Coordinator process of a uavbs fleet: assignment and virtual-point updates"
)]
struct Args {
    #[command(flatten)]
    common: CommonArgs,
}

fn main() -> ExitCode {
    init_role_logging();
    let args = Args::parse();
    finish(
        "uavbs-coordinator",
        run_coordinator(&args.common.role_args()),
    )
}
