//! Arguments every role binary shares, and the exit-code policy (2: bad input, 1: run failed).
use super::{ProcessError, RoleArgs};
use crate::engine::ipc::WaitMode;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(clap::Args, Debug, Clone)]
pub struct CommonArgs {
    /// Run id shared by every process of one fleet (the launcher prints it; any short name works
    /// when starting processes by hand).
    #[arg(long)]
    pub run_id: String,
    /// Run directory holding config.toml; outputs are written there.
    #[arg(long)]
    pub run_dir: PathBuf,
    /// How to wait for messages: event (WaitSet, default) or spin (busy-poll, for latency experiments).
    #[arg(long, value_enum, default_value_t = WaitArg::Event)]
    pub wait: WaitArg,
}

#[derive(clap::ValueEnum, Debug, Clone, Copy)]
pub enum WaitArg {
    Event,
    Spin,
}

impl CommonArgs {
    pub fn role_args(&self) -> RoleArgs {
        let wait = match self.wait {
            WaitArg::Event => WaitMode::Event,
            WaitArg::Spin => WaitMode::Spin,
        };
        RoleArgs {
            run_id: self.run_id.clone(),
            run_dir: self.run_dir.clone(),
            wait,
        }
    }
}

/// Logs to stderr (the launcher sends it to logs/ROLE.log); level from RUST_LOG, default info.
pub fn init_role_logging() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(false)
        .try_init();
}

pub fn finish(role: &str, result: Result<(), ProcessError>) -> ExitCode {
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("{role}: {e}");
            ExitCode::from(e.exit_code())
        }
    }
}
