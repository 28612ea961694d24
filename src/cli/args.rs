//! The `uavbs` command line as clap parses it, and [`execute`], which runs one parsed command.
use super::fault::{fault_command, FaultAction, FaultRole};
use super::parsers::{speed_factor, ModeArg, WaitArg};
use super::CliError;
use clap::{Args, Parser, Subcommand, ValueEnum};
use std::path::PathBuf;

#[derive(Parser)]
#[command(
    name = "uavbs",
    version,
    about = "Formation control of fixed-wing UAV base stations (loose-coupling virtual structure)"
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Option<Command>,
}

#[derive(Subcommand)]
pub enum Command {
    /// Fly a scenario and write a run directory (default: the paper scenario, in process).
    Run(RunArgs),
    /// Inspect configurations.
    #[command(subcommand)]
    Config(ConfigCommand),
    /// Fly one scenario with every formation strategy and tabulate what each costs.
    Compare(CompareArgs),
    /// Regenerate the figures and report.html of a run directory from its CSV and JSON.
    Report { run_dir: PathBuf },
    /// Benchmarks that print figures.
    #[command(subcommand)]
    Bench(BenchCommand),
    /// A grid of in-process runs (every combination of --set values, times --seeds), in
    /// parallel, one row of summary figures per run in DIR/sweep.csv.
    Sweep(SweepArgs),
    /// Kill or restart one process of a running fleet (`uavbs run --engine ipc --out DIR`).
    Fault(FaultArgs),
    /// Terminal dashboard of a running fleet (`uavbs run --engine ipc --out DIR`): map, stage,
    /// per-vehicle error and message rates. It only reads RUN_DIR; q quits.
    Live { run_dir: PathBuf },
}

#[derive(Args)]
pub struct SweepArgs {
    /// Scenario file (TOML). Default: the built-in paper scenario.
    pub config: Option<PathBuf>,
    /// A swept key and its values, e.g. --set control.lookahead_m=40,60,80 (repeatable: the grid
    /// is every combination).
    #[arg(long = "set", value_name = "KEY=V1,V2,...")]
    pub sets: Vec<String>,
    /// Seeds per grid point: the configuration's scenario.seed, seed + 1, ...
    #[arg(long, default_value_t = 1)]
    pub seeds: u64,
    /// Sweep directory (sweep.csv and run-NNNN/). Default: runs/sweep-<UTC time>-<pid>.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Runs at a time.
    #[arg(long, default_value_t = 1)]
    pub threads: usize,
}

#[derive(Args)]
pub struct FaultArgs {
    /// kill (SIGKILL) or restart (start a killed process again; it rejoins).
    pub action: FaultAction,
    /// vehicle, coordinator or plant.
    pub role: FaultRole,
    /// Vehicle id (vehicle only).
    pub id: Option<u32>,
    /// Run directory of the running fleet (the --out of its `uavbs run --engine ipc`).
    #[arg(long)]
    pub run_dir: PathBuf,
}

#[derive(Args)]
pub struct RunArgs {
    /// Scenario file (TOML). Default: the built-in paper scenario (config/paper-hexagon.toml).
    pub config: Option<PathBuf>,
    /// Run directory to write. Default: runs/<scenario>-<UTC time>-<pid>.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Where the roles run.
    #[arg(long, value_enum, default_value_t = Engine::Inproc)]
    pub engine: Engine,
    /// ipc engine: lockstep (deterministic, as fast as possible) or realtime (wall-clock paced).
    #[arg(long, value_enum, default_value_t = ModeArg::Lockstep)]
    pub mode: ModeArg,
    /// ipc engine, realtime mode: speed factor over real time.
    #[arg(long, default_value_t = 1.0, value_parser = speed_factor)]
    pub speed: f64,
    /// ipc engine: wait for messages on events (default) or by busy-polling (spin).
    #[arg(long, value_enum, default_value_t = WaitArg::Event)]
    pub wait: WaitArg,
    /// Skip the figures and report.html (large sweeps).
    #[arg(long)]
    pub no_report: bool,
    /// In-process engine: threads for the vehicles' control steps (same results for any count).
    #[arg(long, default_value_t = 1)]
    pub threads: usize,
    /// Override a configuration value, e.g. --set control.lookahead_m=80 (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub overrides: Vec<String>,
    /// ipc engine: a live terminal dashboard of the fleet while it flies (map, stage, error
    /// and message rates per vehicle), e.g. with --mode realtime --speed 20. q closes it.
    #[arg(long)]
    pub live: bool,
}

#[derive(Clone, Copy, ValueEnum, Default)]
pub enum Engine {
    /// Every role in this process (deterministic, fastest).
    #[default]
    Inproc,
    /// One OS process per role (plant, coordinator, each vehicle) over iceoryx2.
    Ipc,
}

#[derive(Args)]
pub struct CompareArgs {
    /// Scenario file (TOML). Default: the built-in paper scenario.
    pub config: Option<PathBuf>,
    /// Folder for the runs and the comparison (comparison.md/.csv/.html, cost_vs_error.svg).
    #[arg(long, default_value = "runs/compare")]
    pub out: PathBuf,
    /// ipc (default) measures real latency between processes; inproc is faster and has none.
    #[arg(long, value_enum, default_value_t = Engine::Ipc)]
    pub engine: Engine,
    /// Override a configuration value for every variant (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub overrides: Vec<String>,
}

#[derive(Subcommand)]
pub enum BenchCommand {
    /// Lockstep fleet of N real vehicle processes at 10 Hz control: ticks/s and real-time factor.
    Fleet {
        #[arg(long, default_value_t = 6)]
        vehicles: usize,
        #[arg(long, default_value_t = 5000)]
        ticks: u64,
        #[arg(long, value_enum, default_value_t = WaitArg::Event)]
        wait: WaitArg,
    },
    /// The in-process engine on the scaled polygon scenario at 10 Hz, telemetry off: ticks/s,
    /// ns per vehicle step, real-time factor.
    Engine {
        #[arg(long, default_value_t = 10_000)]
        vehicles: usize,
        #[arg(long, default_value_t = 100)]
        ticks: u64,
        #[arg(long, default_value_t = 1)]
        threads: usize,
        /// Fly the whole mission instead (--ticks ignored) and time it phase by phase.
        #[arg(long)]
        mission: bool,
        /// With --mission: fly it this many times and print each phase's fastest and median.
        #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..=1000))]
        repeat: u64,
    },
    /// 64 B ping-pong between two processes, raw iceoryx2 against this project's transport and
    /// its virtual-point channel, event-driven and busy-poll: one-way p50/p99/max and ratios.
    Ipc {
        /// Measured pings per case and round.
        #[arg(long, default_value_t = 10_000)]
        iterations: u64,
        /// Unmeasured pings before them.
        #[arg(long, default_value_t = 1_000)]
        warmup: u64,
        /// Rounds (odd rounds run the cases in reverse order). Many short rounds spread the
        /// drifting load of a shared machine over every case alike.
        #[arg(long, default_value_t = 10)]
        rounds: u64,
        /// Internal: run as the echoing child of one case.
        #[arg(long, hide = true, num_args = 3, value_names = ["CASE", "MODE", "RUN_ID"])]
        child: Option<Vec<String>>,
    },
}

#[derive(Subcommand)]
pub enum ConfigCommand {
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

/// Runs one parsed command line (no subcommand: `run` with its defaults, the paper scenario in
/// process).
pub fn execute(cli: Cli) -> Result<(), CliError> {
    let command = match cli.command {
        Some(command) => command,
        None => Cli::parse_from(["uavbs", "run"])
            .command
            .expect("`run` parses"),
    };
    match command {
        Command::Fault(a) => {
            println!("{}", fault_command(a.action, a.role, a.id, &a.run_dir)?);
            Ok(())
        }
        Command::Run(a) => {
            let engine = match a.engine {
                Engine::Inproc => super::run::EngineChoice::InProcess,
                Engine::Ipc => super::run::EngineChoice::Processes {
                    mode: a.mode.with_speed(a.speed),
                    wait: a.wait.into(),
                },
            };
            super::run::run(&super::run::RunOptions {
                config: a.config,
                out: a.out,
                engine,
                overrides: a.overrides,
                report: !a.no_report,
                threads: a.threads,
                live: a.live,
            })
        }
        Command::Report { run_dir } => super::config::report(&run_dir),
        Command::Live { run_dir } => super::run::live(&run_dir),
        Command::Bench(BenchCommand::Engine {
            vehicles,
            ticks,
            threads,
            mission,
            repeat,
        }) => super::bench::bench_engine(vehicles, ticks, threads, mission, repeat as usize),
        Command::Bench(BenchCommand::Ipc {
            iterations,
            warmup,
            rounds,
            child,
        }) => {
            let options = crate::bench::ipc::BenchIpcOptions {
                iterations,
                warmup,
                rounds,
            };
            Ok(super::bench::bench_ipc(&options, child.as_deref())?)
        }
        Command::Bench(BenchCommand::Fleet {
            vehicles,
            ticks,
            wait,
        }) => super::bench::bench_fleet(vehicles, ticks, wait.into()),
        Command::Sweep(a) => {
            super::experiments::sweep(a.config.as_deref(), &a.sets, a.seeds, a.out, a.threads)
        }
        Command::Compare(a) => {
            super::experiments::compare(&crate::experiments::compare::CompareOptions {
                config: a.config,
                out: a.out,
                ipc: matches!(a.engine, Engine::Ipc),
                overrides: a.overrides,
            })
        }
        Command::Config(ConfigCommand::Show { config, overrides }) => {
            super::config::config_show(config.as_deref(), &overrides)
        }
        Command::Config(ConfigCommand::Check { config, overrides }) => {
            super::config::config_check(&config, &overrides)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::CommandFactory;

    #[test]
    fn the_command_line_is_well_formed() {
        Cli::command().debug_assert();
    }

    #[test]
    fn a_speed_that_is_not_a_factor_is_refused_by_the_parser() {
        let e = Cli::try_parse_from(["uavbs", "run", "--speed", "0"])
            .err()
            .expect("refused");
        assert!(e.to_string().contains("--speed 10"), "{e}");
        assert!(Cli::try_parse_from(["uavbs", "run", "--speed", "20"]).is_ok());
    }
}
