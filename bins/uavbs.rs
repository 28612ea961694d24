//! `uavbs`: fly a scenario, check a configuration, render a report.
use clap::{Args, Parser, Subcommand, ValueEnum};
use std::path::PathBuf;
use std::process::ExitCode;
use uavbs::cli;
use uavbs::engine::ipc::WaitMode;
use uavbs::engine::processes::TimeMode;

#[derive(Parser)]
#[command(
    name = "uavbs",
    version,
    about = "Formation control of fixed-wing UAV base stations (loose-coupling virtual structure)"
)]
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
struct SweepArgs {
    /// Scenario file (TOML). Default: the built-in paper scenario.
    config: Option<PathBuf>,
    /// A swept key and its values, e.g. --set control.lookahead_m=40,60,80 (repeatable: the grid
    /// is every combination).
    #[arg(long = "set", value_name = "KEY=V1,V2,...")]
    sets: Vec<String>,
    /// Seeds per grid point: the configuration's scenario.seed, seed + 1, ...
    #[arg(long, default_value_t = 1)]
    seeds: u64,
    /// Sweep directory (sweep.csv and run-NNNN/). Default: runs/sweep-<UTC time>-<pid>.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Runs at a time.
    #[arg(long, default_value_t = 1)]
    threads: usize,
}

#[derive(Args)]
struct FaultArgs {
    /// kill (SIGKILL) or restart (start a killed process again; it rejoins).
    action: uavbs::engine::processes::cli::FaultAction,
    /// vehicle, coordinator or plant.
    role: uavbs::engine::processes::cli::FaultRole,
    /// Vehicle id (vehicle only).
    id: Option<u32>,
    /// Run directory of the running fleet (the --out of its `uavbs run --engine ipc`).
    #[arg(long)]
    run_dir: PathBuf,
}

#[derive(Args)]
struct RunArgs {
    /// Scenario file (TOML). Default: the built-in paper scenario (config/paper-hexagon.toml).
    config: Option<PathBuf>,
    /// Run directory to write. Default: runs/<scenario>-<UTC time>-<pid>.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Where the roles run.
    #[arg(long, value_enum, default_value_t = Engine::Inproc)]
    engine: Engine,
    /// ipc engine: lockstep (deterministic, as fast as possible) or realtime (wall-clock paced).
    #[arg(long, value_enum, default_value_t = Mode::Lockstep)]
    mode: Mode,
    /// ipc engine, realtime mode: speed factor over real time.
    #[arg(long, default_value_t = 1.0)]
    speed: f64,
    /// ipc engine: wait for messages on events (default) or by busy-polling (spin).
    #[arg(long, value_enum, default_value_t = Wait::Event)]
    wait: Wait,
    /// Skip the figures and report.html (large sweeps).
    #[arg(long)]
    no_report: bool,
    /// In-process engine: threads for the vehicles' control steps (same results for any count).
    #[arg(long, default_value_t = 1)]
    threads: usize,
    /// Override a configuration value, e.g. --set control.lookahead_m=80 (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    overrides: Vec<String>,
    /// ipc engine: a live terminal dashboard of the fleet while it flies (map, stage, error
    /// and message rates per vehicle), e.g. with --mode realtime --speed 20. q closes it.
    #[arg(long)]
    live: bool,
}

#[derive(Clone, Copy, ValueEnum, Default)]
enum Engine {
    /// Every role in this process (deterministic, fastest).
    #[default]
    Inproc,
    /// One OS process per role (plant, coordinator, each vehicle) over iceoryx2.
    Ipc,
}

#[derive(Clone, Copy, ValueEnum, Default)]
enum Mode {
    #[default]
    Lockstep,
    Realtime,
}

#[derive(Clone, Copy, ValueEnum, Default)]
enum Wait {
    #[default]
    Event,
    Spin,
}

#[derive(Args)]
struct CompareArgs {
    /// Scenario file (TOML). Default: the built-in paper scenario.
    config: Option<PathBuf>,
    /// Folder for the runs and the comparison (comparison.md/.csv/.html, cost_vs_error.svg).
    #[arg(long, default_value = "runs/compare")]
    out: PathBuf,
    /// ipc (default) measures real latency between processes; inproc is faster and has none.
    #[arg(long, value_enum, default_value_t = Engine::Ipc)]
    engine: Engine,
    /// Override a configuration value for every variant (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    overrides: Vec<String>,
}

#[derive(Subcommand)]
enum BenchCommand {
    /// Lockstep fleet of N real vehicle processes at 10 Hz control: ticks/s and real-time factor.
    Fleet {
        #[arg(long, default_value_t = 6)]
        vehicles: usize,
        #[arg(long, default_value_t = 5000)]
        ticks: u64,
        #[arg(long, value_enum, default_value_t = Wait::Event)]
        wait: Wait,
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
    // `uavbs … | head` should end quietly, as other command-line tools do, not panic.
    // SAFETY: restoring the default disposition of SIGPIPE before any thread exists.
    unsafe { libc::signal(libc::SIGPIPE, libc::SIG_DFL) };
    cli::init_logging();
    // No subcommand means `run` with its defaults: the paper scenario, in process.
    let command = Cli::parse()
        .command
        .or_else(|| Cli::parse_from(["uavbs", "run"]).command)
        .expect("`run` parses");
    let result = match command {
        Command::Fault(a) => {
            return match uavbs::engine::processes::cli::fault_command(
                a.action, a.role, a.id, &a.run_dir,
            ) {
                Ok(done) => {
                    println!("{done}");
                    ExitCode::SUCCESS
                }
                Err(e) => {
                    eprintln!("uavbs fault: {e}");
                    ExitCode::from(e.exit_code())
                }
            };
        }
        Command::Run(a) => {
            if !(a.speed.is_finite() && a.speed > 0.0) {
                eprintln!("uavbs: --speed {} is not a speed factor: pass a number greater than 0, e.g. --speed 10", a.speed);
                return ExitCode::from(2);
            }
            let wait = match a.wait {
                Wait::Event => WaitMode::Event,
                Wait::Spin => WaitMode::Spin,
            };
            let mode = match a.mode {
                Mode::Lockstep => TimeMode::Lockstep,
                Mode::Realtime => TimeMode::Realtime { speed: a.speed },
            };
            let engine = match a.engine {
                Engine::Inproc => cli::EngineChoice::InProcess,
                Engine::Ipc => cli::EngineChoice::Processes { mode, wait },
            };
            cli::run(&cli::RunOptions {
                config: a.config,
                out: a.out,
                engine,
                overrides: a.overrides,
                report: !a.no_report,
                threads: a.threads,
                live: a.live,
            })
        }
        Command::Report { run_dir } => cli::report(&run_dir),
        Command::Live { run_dir } => cli::live(&run_dir),
        Command::Bench(BenchCommand::Engine {
            vehicles,
            ticks,
            threads,
            mission,
            repeat,
        }) => cli::bench_engine(vehicles, ticks, threads, mission, repeat as usize),
        Command::Bench(BenchCommand::Ipc {
            iterations,
            warmup,
            rounds,
            child,
        }) => {
            let options = uavbs::bench_ipc::BenchIpcOptions {
                iterations,
                warmup,
                rounds,
            };
            return match cli::bench_ipc(&options, child.as_deref()) {
                Ok(()) => ExitCode::SUCCESS,
                Err(e) => {
                    eprintln!("uavbs bench ipc: {e}");
                    ExitCode::from(e.exit_code())
                }
            };
        }
        Command::Sweep(a) => cli::sweep(a.config.as_deref(), &a.sets, a.seeds, a.out, a.threads),
        Command::Bench(BenchCommand::Fleet {
            vehicles,
            ticks,
            wait,
        }) => {
            let wait = match wait {
                Wait::Event => WaitMode::Event,
                Wait::Spin => WaitMode::Spin,
            };
            cli::bench_fleet(vehicles, ticks, wait)
        }
        Command::Compare(a) => {
            let options = uavbs::compare::CompareOptions {
                config: a.config,
                out: a.out,
                ipc: matches!(a.engine, Engine::Ipc),
                overrides: a.overrides,
            };
            uavbs::compare::compare(&options).map(|rows| {
                print!(
                    "{}",
                    uavbs::compare::markdown(&uavbs::compare::COLUMNS, &rows)
                );
                println!("comparison written to {}", options.out.display());
            })
        }
        Command::Config(ConfigCommand::Show { config, overrides }) => {
            cli::config_show(config.as_deref(), &overrides)
        }
        Command::Config(ConfigCommand::Check { config, overrides }) => {
            cli::config_check(&config, &overrides)
        }
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("uavbs: {e}");
            ExitCode::from(e.exit_code())
        }
    }
}
