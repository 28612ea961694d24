//! The command line: one module per subcommand family, each turning parsed arguments into a
//! call of the layers below and printing what it did. The binaries in `bins/` only parse
//! arguments ([`args`]) and end through [`finish`], the one exit-code policy of every binary:
//! 0 success, 2 input that cannot work (the user must change something), 1 a run that failed.
pub mod args;
pub mod bench;
pub mod config;
pub mod experiments;
pub mod fault;
pub mod logging;
pub mod node;
pub mod parsers;
pub mod role;
pub mod run;

use crate::fleet::run::RunError;
use crate::fleet::scenario::ScenarioError;
use std::process::ExitCode;

/// An error that knows how its program ends: [`finish`] prints it after the program's name and
/// exits with its code.
pub trait Failure: std::fmt::Display {
    /// 2 when the user's input cannot work as given, 1 when a run or action failed.
    fn exit_code(&self) -> u8;
}

/// How every binary ends: success, or the error on stderr as `PROGRAM: message` and its exit
/// code.
pub fn finish<E: Failure>(program: &str, result: Result<(), E>) -> ExitCode {
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("{program}: {e}");
            ExitCode::from(e.exit_code())
        }
    }
}

/// Errors of the `uavbs` command line.
#[derive(Debug, thiserror::Error)]
pub enum CliError {
    #[error("{0}")]
    Scenario(#[from] ScenarioError),
    #[error("{0}")]
    Run(#[from] RunError),
    #[error("{0}")]
    Sweep(#[from] crate::experiments::sweep::SweepError),
    #[error("{0}")]
    Compare(#[from] crate::experiments::compare::CompareError),
    #[error("{0}")]
    Fault(#[from] fault::FaultCliError),
    #[error("{0}")]
    BenchIpc(#[from] crate::bench::ipc::BenchIpcError),
    #[error("{0}")]
    BenchNet(#[from] crate::bench::net::BenchNetError),
    #[error("{0}")]
    Node(#[from] crate::fleet::net::NodeError),
    #[error("{0}")]
    OutputDir(#[from] crate::output::run_dir::OutputDirError),
    /// Arguments that cannot work as given (a missing run directory, --live without a
    /// terminal, ...): the message says what to pass instead.
    #[error("{0}")]
    Usage(String),
}

impl From<crate::core::config::ConfigError> for CliError {
    fn from(e: crate::core::config::ConfigError) -> Self {
        CliError::Scenario(ScenarioError::Config(e))
    }
}

impl Failure for CliError {
    fn exit_code(&self) -> u8 {
        use crate::experiments::sweep::SweepError;
        match self {
            CliError::Scenario(_) | CliError::Usage(_) => 2,
            CliError::Run(_) => 1,
            CliError::Sweep(SweepError::Run { .. } | SweepError::Io { .. }) => 1,
            CliError::Sweep(SweepError::Output(e)) => e.exit_code(),
            CliError::OutputDir(e) => e.exit_code(),
            CliError::Node(e) => e.exit_code(),
            CliError::Sweep(_) => 2,
            CliError::Compare(e) => e.exit_code(),
            CliError::Fault(e) => e.exit_code(),
            CliError::BenchIpc(e) => crate::bench::ipc::BenchIpcError::exit_code(e),
            CliError::BenchNet(e) => e.exit_code(),
        }
    }
}
