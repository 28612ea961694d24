//! `uavbs`: fly a scenario, check a configuration, render a report.
use clap::{Args, Parser, Subcommand, ValueEnum};
use std::path::PathBuf;
use std::process::ExitCode;
use uavbs::cli;

#[derive(Parser)]
#[command(name = "uavbs", version, about = "Formation control of fixed-wing UAV base stations (loose-coupling virtual structure)")]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Subcommand)]
enum Command {
    /// Fly a scenario and write a run directory (default: the paper scenario, in process).
    Run(RunArgs),
    /// Inspect configurations.
    #[command(subcommand)]
    Config(ConfigCommand),
}

#[derive(Args, Default)]
struct RunArgs {
    /// Scenario file (TOML). Default: the built-in paper scenario (config/paper-hexagon.toml).
    config: Option<PathBuf>,
    /// Run directory to write. Default: runs/<scenario>-<UTC time>-<pid>.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Where the roles run.
    #[arg(long, value_enum, default_value_t = Engine::Inproc)]
    engine: Engine,
    /// Override a configuration value, e.g. --set control.lookahead_m=80 (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    overrides: Vec<String>,
}

#[derive(Clone, Copy, ValueEnum, Default)]
enum Engine {
    /// Every role in this process (deterministic, fastest).
    #[default]
    Inproc,
}

#[derive(Subcommand)]
enum ConfigCommand {
    /// Print the effective configuration with every default filled in.
    Show {
        config: Option<PathBuf>,
        #[arg(long = "set", value_name = "KEY=VALUE")]
        overrides: Vec<String>,
    },
    /// Validate a configuration; exit code 2 with every problem listed when it is invalid.
    Check {
        config: PathBuf,
        #[arg(long = "set", value_name = "KEY=VALUE")]
        overrides: Vec<String>,
    },
}

fn main() -> ExitCode {
    cli::init_logging();
    let parsed = Cli::parse();
    let result = match parsed.command.unwrap_or(Command::Run(RunArgs::default())) {
        Command::Run(a) => {
            let engine = match a.engine {
                Engine::Inproc => cli::EngineChoice::InProcess,
            };
            cli::run(&cli::RunOptions { config: a.config, out: a.out, engine, overrides: a.overrides })
        }
        Command::Config(ConfigCommand::Show { config, overrides }) => cli::config_show(config.as_deref(), &overrides),
        Command::Config(ConfigCommand::Check { config, overrides }) => cli::config_check(&config, &overrides),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("uavbs: {e}");
            ExitCode::from(e.exit_code())
        }
    }
}
