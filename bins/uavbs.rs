//! `uavbs`: fly a scenario, check a configuration, render a report, benchmark, compare.
use clap::Parser;
use std::process::ExitCode;
use uavbs::cli::{self, args::Cli};

fn main() -> ExitCode {
    // `uavbs … | head` should end quietly, as other command-line tools do, not panic.
    // SAFETY: restoring the default disposition of SIGPIPE before any thread exists.
    unsafe { libc::signal(libc::SIGPIPE, libc::SIG_DFL) };
    cli::logging::init_logging();
    cli::finish("uavbs", cli::args::execute(Cli::parse()))
}
