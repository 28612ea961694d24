//! `uavbs-coordinator`: assignment and virtual-point updates for one fleet.
use clap::Parser;
use std::process::ExitCode;
use uavbs::engine::processes::cli::{finish, init_role_logging, CommonArgs};
use uavbs::engine::processes::coordinator::run_coordinator;

#[derive(Parser)]
#[command(
    name = "uavbs-coordinator",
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
