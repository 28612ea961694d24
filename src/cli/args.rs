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
    #[command(
        after_help = "Examples:\n  uavbs run config/paper-hexagon.toml --out runs/demo\n  uavbs run --engine net --hosts 6 --out runs/net\n  uavbs run --engine ipc --mode realtime --speed 20 --live\n  uavbs run --set control.lookahead_m=80 --set airframe.model=realistic"
    )]
    Run(RunArgs),
    /// Run one host's share of a fleet across hosts: the roles its `[[deployment.hosts]]`
    /// entry gives it (the coordinator, or the plant shard and controllers of its vehicles),
    /// in lockstep over Zenoh on its listen/connect endpoints. Run it on every host with the
    /// same CONFIG; each writes its own output (node.json; an air host rows.bin and
    /// telemetry.csv of its vehicles).
    #[command(
        after_help = "Example (two machines, the deployment in fleet.toml):\n  ground$ uavbs node --host ground fleet.toml --out runs/ground\n  air-1$  uavbs node --host air-1 fleet.toml --out runs/air-1"
    )]
    Node(NodeArgs),
    /// Inspect configurations.
    #[command(subcommand)]
    Config(ConfigCommand),
    /// Fly one scenario with every formation strategy, without a loss and with a vehicle lost
    /// in serve and mid-transfer, and tabulate what each costs and how each survives.
    #[command(
        after_help = "Examples:\n  uavbs compare --engine inproc --out runs/compare\n  uavbs compare --loss-at 650 --out runs/compare-650\n  uavbs compare --engine inproc --link-sweep --out runs/compare-links"
    )]
    Compare(CompareArgs),
    /// Regenerate the figures and report.html of a run directory from its CSV and JSON.
    #[command(after_help = "Example: uavbs report runs/demo")]
    Report {
        /// The run directory (the --out of a `uavbs run`).
        run_dir: PathBuf,
    },
    /// Write a run directory in another tool's format (maps).
    #[command(subcommand)]
    Export(ExportCommand),
    /// Benchmarks that print figures.
    #[command(subcommand)]
    Bench(BenchCommand),
    /// A grid of in-process runs (every combination of --set values, times --seeds), in
    /// parallel, one row of summary figures per run in DIR/sweep.csv.
    #[command(
        after_help = "Example: uavbs sweep --set control.lookahead_m=40,60,80 --set error_feedback.gamma=0,1,3 --seeds 2 --threads 2"
    )]
    Sweep(SweepArgs),
    /// Kill or restart one process of a running fleet (`uavbs run --engine ipc --out DIR`).
    #[command(
        after_help = "Examples:\n  uavbs fault kill vehicle 3 --run-dir runs/live\n  uavbs fault restart coordinator --run-dir runs/live"
    )]
    Fault(FaultArgs),
    /// Terminal dashboard of a running fleet (`uavbs run --engine ipc --out DIR`): map, stage,
    /// per-vehicle error and message rates. It only reads RUN_DIR; q quits.
    #[command(
        after_help = "Example: uavbs run --engine ipc --mode realtime --speed 20 --out runs/live &\n         uavbs live runs/live"
    )]
    Live {
        /// The run directory of a running (or finished) fleet.
        run_dir: PathBuf,
    },
    /// Print a shell completion script for SHELL on stdout.
    #[command(
        after_help = "Example: uavbs completions bash > ~/.local/share/bash-completion/completions/uavbs"
    )]
    Completions {
        /// The shell to complete for.
        shell: clap_complete::Shell,
    },
    /// Print the uavbs(1) man page (roff) on stdout.
    #[command(after_help = "Example: uavbs manpage > uavbs.1 && man ./uavbs.1")]
    Manpage,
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
    /// Clear --out first when it holds an earlier sweep (refused otherwise).
    #[arg(long)]
    pub force: bool,
}

#[derive(Args)]
pub struct NodeArgs {
    /// This host's name in the configuration's `[[deployment.hosts]]`.
    #[arg(long)]
    pub host: String,
    /// Scenario file (TOML) with a `[deployment]`: the same file on every host.
    pub config: PathBuf,
    /// Where this host's output goes. Default: runs/node-HOST. It must be absent or empty,
    /// unless --force.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Clear --out first when it holds an earlier run (refused otherwise).
    #[arg(long)]
    pub force: bool,
    /// The run id all hosts of the fleet share (their Zenoh keys start uavbs/RUN_ID/).
    /// Default: derived from the configuration, so hosts started from the same file meet.
    #[arg(long)]
    pub run_id: Option<String>,
    /// Seconds any wait for another host may last before the node gives up, naming the key.
    #[arg(long, default_value_t = 60.0, value_parser = super::parsers::positive_seconds)]
    pub patience: f64,
    /// Override a configuration value (repeatable; give every host the same).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub overrides: Vec<String>,
    /// lockstep (every shard syncs with the ground host at the coordinator's ticks) or
    /// realtime (every host paced by its wall clock; give every host the same --speed).
    #[arg(long, value_enum, default_value_t = ModeArg::Lockstep)]
    pub mode: ModeArg,
    /// realtime: speed factor over real time, 0.01 to 10000.
    #[arg(long, default_value_t = 1.0, value_parser = speed_factor)]
    pub speed: f64,
    /// realtime, ground host: resume from the checkpoint in --out and take back the fleet in
    /// flight (after the ground host was killed).
    #[arg(long)]
    pub restarted: bool,
    /// Seconds of silence after which a host is lost to the others (Zenoh's link lease;
    /// default 10). Give every host the same.
    #[arg(long, value_name = "SECONDS", value_parser = super::parsers::positive_seconds)]
    pub lease: Option<f64>,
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
    /// Run directory to write. Default: runs/<scenario>-<UTC time>-<pid>. It must be absent or
    /// empty, unless --force.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Clear --out first when it holds an earlier run (refused otherwise).
    #[arg(long)]
    pub force: bool,
    /// Where the roles run.
    #[arg(long, value_enum, default_value_t = Engine::Inproc)]
    pub engine: Engine,
    /// net engine: air hosts of the deployment it makes on this machine when the
    /// configuration has no `[deployment]` (default: 6, at most one per vehicle); the
    /// vehicles go to them in even blocks of consecutive ids.
    #[arg(long, value_name = "K", value_parser = clap::value_parser!(u32).range(1..))]
    pub hosts: Option<u32>,
    /// net engine: where the hosts run. netns (default): each host in its own network
    /// namespace (test hosts, root needed), links conditioned by --link; loopback: plain child
    /// processes on 127.0.0.1 (no root, no --link).
    #[arg(long, value_enum, default_value_t = NetHostsArg::Netns)]
    pub net_hosts: NetHostsArg,
    /// net engine on test hosts: link conditions, `rate=250kbit,loss=5%,delay=50ms` for every
    /// host's link or `HOST:…` for one (repeatable; a host's fields override the all-hosts
    /// ones). Rate by tc's tbf, loss by netem or nftables, delay by netem or, where the kernel
    /// has none, at the Zenoh link (summary.json `testbed` says which).
    #[arg(long = "link", value_name = "[HOST:]SPEC")]
    pub links: Vec<String>,
    /// net engine: the Zenoh link between the hosts of the deployment it makes. tcp (default):
    /// a lost packet is sent again (loss is delay); udp: a lost packet is a lost message (a
    /// `--link` loss then starts with the fleet, and needs --mode realtime).
    #[arg(long, value_enum)]
    pub transport: Option<TransportArg>,
    /// ipc and net engines: lockstep (deterministic, as fast as possible) or realtime
    /// (wall-clock paced; the net engine applies `[[faults.hosts]]` in realtime only).
    #[arg(long, value_enum, default_value_t = ModeArg::Lockstep)]
    pub mode: ModeArg,
    /// Realtime mode: speed factor over real time, 0.01 to 10000.
    #[arg(long, default_value_t = 1.0, value_parser = speed_factor)]
    pub speed: f64,
    /// net engine, realtime mode: seconds of silence after which a host is lost to the others
    /// (Zenoh's link lease; default 10). A partition shorter than this in wall time goes
    /// unnoticed.
    #[arg(long, value_name = "SECONDS", value_parser = super::parsers::positive_seconds)]
    pub lease: Option<f64>,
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
    /// Record the run as RUN_DIR/run.mcap while it flies (the channels of `uavbs export mcap`).
    #[arg(long)]
    pub mcap: bool,
    /// Serve the same channels live to Foxglove on a WebSocket server at ADDR:PORT while the
    /// fleet flies (open ws://ADDR:PORT in Foxglove); best with --engine ipc --mode realtime.
    /// Alone it serves 127.0.0.1:8765; another address goes after `=` (`--foxglove=ADDR:PORT`),
    /// so that a scenario file after the flag stays a scenario file.
    #[arg(
        long,
        value_name = "ADDR:PORT",
        num_args = 0..=1,
        require_equals = true,
        default_missing_value = "127.0.0.1:8765"
    )]
    pub foxglove: Option<std::net::SocketAddr>,
}

/// `run --transport`.
#[derive(Clone, Copy, ValueEnum, Debug, PartialEq, Eq)]
pub enum TransportArg {
    /// Zenoh over TCP: reliable, a lost packet is sent again.
    Tcp,
    /// Zenoh over UDP: best effort, a lost packet is a lost message.
    Udp,
}

impl From<TransportArg> for crate::fleet::net::launcher::HostTransport {
    fn from(t: TransportArg) -> Self {
        match t {
            TransportArg::Tcp => Self::Tcp,
            TransportArg::Udp => Self::Udp,
        }
    }
}

/// `run --net-hosts`.
#[derive(Clone, Copy, ValueEnum, Debug, PartialEq, Eq)]
pub enum NetHostsArg {
    /// Each host in its own network namespace of a testbed made for the run (root).
    Netns,
    /// Each host a plain child process, on 127.0.0.1.
    Loopback,
}

#[derive(Clone, Copy, ValueEnum, Default)]
pub enum Engine {
    /// Every role in this process (deterministic, fastest).
    #[default]
    Inproc,
    /// One OS process per role (plant, coordinator, each vehicle) over iceoryx2.
    Ipc,
    /// A fleet across hosts in lockstep: one `uavbs node` process per host (ground host with
    /// the coordinator, air hosts with their plant shards) over Zenoh on 127.0.0.1.
    Net,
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
    /// Fly every variant over this radio: a preset (telemetry_radio, wifi_mesh, lte,
    /// satellite) or KEY=VALUE,… over [links] (preset=lte,loss.p=0.2). See docs/links.md.
    #[arg(long, value_name = "PRESET|SPEC")]
    pub link: Option<String>,
    /// Clear --out first when it holds an earlier comparison (refused otherwise).
    #[arg(long)]
    pub force: bool,
    /// Simulated time of the second loss (default: midway through the transfer); the first is
    /// always in serve, before the transfer.
    #[arg(long, value_name = "SECONDS")]
    pub loss_at: Option<f64>,
    /// Also fly five strategies in process over loss 0–0.5, latency 0–1000 ms and the telemetry
    /// radio at N = 6, 24 and ΔT = 1, 0.1 s: link_sweep.csv, error_vs_loss.svg,
    /// error_vs_latency.svg, offered_load_vs_capacity.svg in the report (docs/links.md).
    #[arg(long)]
    pub link_sweep: bool,
}

#[derive(Subcommand)]
pub enum ExportCommand {
    /// The run as a GeoJSON FeatureCollection for any map tool: tracks per stage, slots, the
    /// served areas, the group path and the faults, in WGS84 through `[scenario] origin`.
    #[command(
        after_help = "Examples:\n  uavbs export geojson runs/demo\n  uavbs export geojson runs/demo --origin 48.8566,2.3522,35 --out demo.geojson"
    )]
    Geojson {
        /// The run directory (the --out of a `uavbs run`).
        run_dir: PathBuf,
        /// Where to write. Default: RUN_DIR/run.geojson.
        #[arg(long)]
        out: Option<PathBuf>,
        /// The local frame's origin as LAT,LON[,ALT] (degrees, degrees, metres above the WGS84
        /// ellipsoid), for a run whose config has no `[scenario] origin` (or to move it).
        #[arg(
            long,
            value_name = "LAT,LON[,ALT]",
            allow_hyphen_values = true,
            value_parser = super::parsers::geodetic_origin
        )]
        origin: Option<crate::core::geodesy::GeodeticOrigin>,
        /// Keep a track point at most every this many simulated seconds (each stage's last
        /// point always).
        #[arg(long, default_value_t = 1.0, value_parser = super::parsers::positive_seconds)]
        every_s: f64,
    },
    /// The run as an MCAP file in Foxglove's schemas (Foxglove, Rerun and other MCAP readers):
    /// per vehicle a frame transform, a pose, a location fix (with `[scenario] origin`) and
    /// plot series; the scene (virtual points, slots, serving circles, group path); the
    /// message traffic; a log of stages, assignments and faults.
    #[command(
        after_help = "Examples:\n  uavbs export mcap runs/demo\n  uavbs export mcap runs/demo --out demo.mcap"
    )]
    Mcap {
        /// The run directory (the --out of a `uavbs run`).
        run_dir: PathBuf,
        /// Where to write. Default: RUN_DIR/run.mcap.
        #[arg(long)]
        out: Option<PathBuf>,
    },
}

#[derive(Subcommand)]
pub enum BenchCommand {
    /// Lockstep fleet of N real vehicle processes at 10 Hz control: ticks/s and real-time factor.
    #[command(after_help = "Example: uavbs bench fleet --vehicles 100 --ticks 2000")]
    Fleet {
        /// Vehicle processes to start.
        #[arg(long, default_value_t = 6)]
        vehicles: usize,
        /// Ticks to fly (10 per simulated second).
        #[arg(long, default_value_t = 5000)]
        ticks: u64,
        /// How the processes wait for messages.
        #[arg(long, value_enum, default_value_t = WaitArg::Event)]
        wait: WaitArg,
    },
    /// The in-process engine on the scaled polygon scenario at 10 Hz, telemetry off: ticks/s,
    /// ns per vehicle step, real-time factor.
    #[command(
        after_help = "Examples:\n  uavbs bench engine --vehicles 10000 --ticks 300\n  uavbs bench engine --vehicles 10000 --mission --repeat 4\n  uavbs bench engine --vehicles 10000 --mission --link lte --repeat 2"
    )]
    Engine {
        /// Vehicles of the scaled polygon scenario.
        #[arg(long, default_value_t = 10_000)]
        vehicles: usize,
        /// Ticks to time after one warm-up tick.
        #[arg(long, default_value_t = 100)]
        ticks: u64,
        /// Threads for the vehicles' control steps (results are the same for any count).
        #[arg(long, default_value_t = 1)]
        threads: usize,
        /// Fly the whole mission instead (--ticks ignored) and time it phase by phase.
        #[arg(long)]
        mission: bool,
        /// With --mission: fly it this many times and print each phase's fastest and median.
        #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..=1000))]
        repeat: u64,
        /// Also time the same fleet over this radio (a preset or KEY=VALUE,… over [links],
        /// as `uavbs compare --link`), alternating ideal and radio runs, and print the cost;
        /// with --mission, phase by phase.
        #[arg(long, value_name = "PRESET|SPEC")]
        link: Option<String>,
        /// With --link: `--set` overrides for both runs (e.g. strategy.kind=consensus).
        #[arg(long = "set", value_name = "KEY=VALUE")]
        overrides: Vec<String>,
    },
    /// 64 B ping-pong between two processes, raw iceoryx2 against this project's transport and
    /// its virtual-point channel, event-driven and busy-poll: one-way p50/p99/max and ratios.
    #[command(after_help = "Example: uavbs bench ipc --iterations 5000 --rounds 6")]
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
    /// The cross-host transport: one-way latency of the virtual-point channel over Zenoh
    /// against raw Zenoh (between two network namespaces, and on loopback) and iceoryx2, and
    /// lockstep ticks/s of the paper scenario at 10 Hz on 7 hosts; a table and a JSON file.
    #[command(
        after_help = "Example: uavbs bench net --iterations 2000 --rounds 4 --json runs/bench-net.json
Without root the namespace row is skipped (UAVBS_REQUIRE_TESTBED=1 makes that an error)."
    )]
    Net {
        /// Measured pings per case and round.
        #[arg(long, default_value_t = 5_000)]
        iterations: u64,
        /// Unmeasured pings before them.
        #[arg(long, default_value_t = 500)]
        warmup: u64,
        /// Rounds (odd rounds run the cases in reverse order).
        #[arg(long, default_value_t = 4)]
        rounds: u64,
        /// Ticks of each lockstep run (default: the whole paper mission at 10 Hz).
        #[arg(long)]
        ticks: Option<u64>,
        /// Where the JSON report goes.
        #[arg(long, default_value = "runs/bench-net.json")]
        json: PathBuf,
        /// Internal: run as one end of a latency link.
        #[arg(long, hide = true, num_args = 6, value_names = ["ROLE", "RUN_ID", "ENDPOINT", "ITERATIONS", "WARMUP", "ROUNDS"])]
        child: Option<Vec<String>>,
    },
}

#[derive(Subcommand)]
pub enum ConfigCommand {
    /// Print the effective configuration with every default filled in.
    #[command(
        after_help = "Example: uavbs config show --set airframe.model=realistic > my-scenario.toml"
    )]
    Show {
        /// Scenario file (TOML). Default: the built-in paper scenario.
        config: Option<PathBuf>,
        /// Override a configuration value, e.g. --set control.lookahead_m=80 (repeatable).
        #[arg(long = "set", value_name = "KEY=VALUE")]
        overrides: Vec<String>,
    },
    /// Validate a configuration; exit code 2 with every problem listed when it is invalid.
    #[command(
        after_help = "Examples:\n  uavbs config check my-scenario.toml --set control.dt_s=0.1\n  uavbs config check my-scenario.toml --format json | jq '.problems[].key'"
    )]
    Check {
        /// Scenario file (TOML).
        config: PathBuf,
        /// Override a configuration value before checking (repeatable).
        #[arg(long = "set", value_name = "KEY=VALUE")]
        overrides: Vec<String>,
        /// How to print the problems.
        #[arg(long, value_enum, default_value_t = CheckFormat::Text)]
        format: CheckFormat,
    },
    /// Print the JSON Schema of a scenario file (every key, its type, default and meaning), for
    /// editors that complete TOML keys.
    #[command(
        after_help = "Example: uavbs config schema > uavbs.schema.json\n         then add `#:schema ./uavbs.schema.json` as the first line of a scenario for Taplo"
    )]
    Schema,
}

/// `config check --format`.
#[derive(ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum CheckFormat {
    /// One line per problem, `FILE:LINE: error: …`.
    Text,
    /// One JSON object on stdout: `{file, valid, problems: [{severity, key, line, value, message}]}`.
    Json,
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
        Command::Node(a) => super::node::node(&super::node::NodeCommand {
            config: &a.config,
            host: &a.host,
            out: a.out,
            run_id: a.run_id,
            patience_s: a.patience,
            overrides: &a.overrides,
            existing: existing_output(a.force),
            mode: match a.mode {
                ModeArg::Lockstep => crate::fleet::net::node::NodeMode::Lockstep,
                ModeArg::Realtime => crate::fleet::net::node::NodeMode::Realtime(
                    crate::fleet::net::realtime::RealtimeOptions {
                        speed: a.speed,
                        restarted: a.restarted,
                    },
                ),
            },
            lease_s: a.lease,
        }),
        Command::Run(a) => {
            if a.hosts.is_some() && !matches!(a.engine, Engine::Net) {
                return Err(CliError::Usage(
                    "--hosts places the hosts of --engine net: add --engine net, or drop --hosts"
                        .into(),
                ));
            }
            if !a.links.is_empty() && !matches!(a.engine, Engine::Net) {
                return Err(CliError::Usage(
                    "--link conditions the links between the test hosts of --engine net: add --engine net, or drop --link (the radio model of one machine is [links], see docs/links.md)"
                        .into(),
                ));
            }
            if !a.links.is_empty() && a.net_hosts == NetHostsArg::Loopback {
                return Err(CliError::Usage(
                    "--link needs test hosts in network namespaces: drop --net-hosts loopback (run as root), or drop --link".into(),
                ));
            }
            if let Err(e) = crate::core::testbed::LinkSpecs::parse(&a.links) {
                return Err(CliError::Usage(e.to_string()));
            }
            if a.transport.is_some() && !matches!(a.engine, Engine::Net) {
                return Err(CliError::Usage(
                    "--transport chooses the Zenoh link between the hosts of --engine net: add --engine net, or drop --transport".into(),
                ));
            }
            if a.lease.is_some()
                && !(matches!(a.engine, Engine::Net) && matches!(a.mode, ModeArg::Realtime))
            {
                return Err(CliError::Usage(
                    "--lease sets how soon the hosts of --engine net --mode realtime see one another lost: add both, or drop --lease".into(),
                ));
            }
            let engine = match a.engine {
                Engine::Net => super::run::EngineChoice::Net {
                    air_hosts: a.hosts.map(|k| k as usize),
                    test_hosts: a.net_hosts == NetHostsArg::Netns,
                    links: a.links,
                    transport: a.transport.map(Into::into),
                    realtime: matches!(a.mode, ModeArg::Realtime).then(|| {
                        crate::fleet::net::launcher::RealtimeLaunch {
                            speed: a.speed,
                            lease: a.lease.map(std::time::Duration::from_secs_f64),
                        }
                    }),
                },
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
                existing: existing_output(a.force),
                mcap: a.mcap,
                foxglove: a.foxglove,
            })
        }
        Command::Report { run_dir } => super::config::report(&run_dir),
        Command::Export(ExportCommand::Geojson {
            run_dir,
            out,
            origin,
            every_s,
        }) => super::config::export_geojson(
            &run_dir,
            out.as_deref(),
            &crate::report::geojson::GeoJsonOptions {
                origin,
                min_interval_s: every_s,
            },
        ),
        Command::Export(ExportCommand::Mcap { run_dir, out }) => {
            super::config::export_mcap(&run_dir, out.as_deref())
        }
        Command::Live { run_dir } => super::run::live(&run_dir),
        Command::Bench(BenchCommand::Engine {
            vehicles,
            ticks,
            threads,
            mission,
            repeat,
            link: Some(spec),
            overrides,
        }) => {
            let link =
                crate::experiments::compare::link_overrides(&spec).map_err(CliError::Usage)?;
            super::bench::bench_engine_links(&super::bench::RadioBench {
                vehicles,
                ticks,
                mission,
                threads,
                repeat: repeat as usize,
                overrides: &overrides,
                link: &link,
            })
        }
        Command::Bench(BenchCommand::Engine {
            vehicles,
            ticks,
            threads,
            mission,
            repeat,
            ..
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
        Command::Bench(BenchCommand::Net {
            iterations,
            warmup,
            rounds,
            ticks,
            json,
            child,
        }) => {
            let options = crate::bench::net::BenchNetOptions {
                iterations,
                warmup,
                rounds,
                ticks,
                json,
            };
            Ok(super::bench::bench_net(&options, child.as_deref())?)
        }
        Command::Sweep(a) => super::experiments::sweep(&super::experiments::SweepCommand {
            config: a.config.as_deref(),
            sets: &a.sets,
            seeds: a.seeds,
            out: a.out,
            threads: a.threads,
            existing: existing_output(a.force),
        }),
        Command::Compare(a) => {
            if matches!(a.engine, Engine::Net) {
                return Err(CliError::Usage(
                    "compare flies --engine inproc or ipc: it kills a vehicle in every strategy's runs, and the net engine injects no faults yet".into(),
                ));
            }
            let mut overrides = a.overrides;
            if let Some(spec) = &a.link {
                overrides.extend(
                    crate::experiments::compare::link_overrides(spec).map_err(CliError::Usage)?,
                );
            }
            super::experiments::compare(&crate::experiments::compare::CompareOptions {
                config: a.config,
                out: a.out,
                ipc: matches!(a.engine, Engine::Ipc),
                overrides,
                existing: existing_output(a.force),
                loss_at_s: a.loss_at,
                link_sweep: a.link_sweep,
            })
        }
        Command::Completions { shell } => {
            let mut command = <Cli as clap::CommandFactory>::command();
            clap_complete::generate(shell, &mut command, "uavbs", &mut std::io::stdout());
            Ok(())
        }
        Command::Manpage => {
            let page = clap_mangen::Man::new(<Cli as clap::CommandFactory>::command());
            let mut out = Vec::new();
            page.render(&mut out)
                .and_then(|()| std::io::Write::write_all(&mut std::io::stdout(), &out))
                .map_err(|e| {
                    crate::fleet::run::RunError::Runtime(format!("writing the man page: {e}"))
                })?;
            Ok(())
        }
        Command::Config(ConfigCommand::Show { config, overrides }) => {
            super::config::config_show(config.as_deref(), &overrides)
        }
        Command::Config(ConfigCommand::Check {
            config,
            overrides,
            format,
        }) => match format {
            CheckFormat::Text => super::config::config_check(&config, &overrides),
            CheckFormat::Json => super::config::config_check_json(&config, &overrides),
        },
        Command::Config(ConfigCommand::Schema) => {
            println!(
                "{}",
                serde_json::to_string_pretty(&crate::core::config::json_schema())
                    .expect("a schema serialises")
            );
            Ok(())
        }
    }
}

fn existing_output(force: bool) -> crate::output::run_dir::ExistingOutput {
    use crate::output::run_dir::ExistingOutput;
    if force {
        ExistingOutput::Clear
    } else {
        ExistingOutput::Refuse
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

    /// `--foxglove` takes its address only after `=`: a scenario file after it stays the file.
    #[test]
    fn foxglove_takes_an_address_only_after_an_equals_sign() {
        let run = |args: &[&str]| match Cli::try_parse_from(args).expect("parses").command {
            Some(Command::Run(a)) => (a.config, a.foxglove),
            _ => panic!("not a run"),
        };
        let (config, served) = run(&["uavbs", "run", "--foxglove", "config/paper-hexagon.toml"]);
        assert_eq!(config, Some(PathBuf::from("config/paper-hexagon.toml")));
        assert_eq!(served, Some("127.0.0.1:8765".parse().unwrap()));
        let (config, served) = run(&["uavbs", "run", "--foxglove=0.0.0.0:9000"]);
        assert_eq!(config, None);
        assert_eq!(served, Some("0.0.0.0:9000".parse().unwrap()));
        assert_eq!(run(&["uavbs", "run"]).1, None);
    }

    /// Every argument and every value of an argument says what it is for, and every command
    /// that does something shows an example.
    #[test]
    fn every_argument_value_and_command_is_explained() {
        fn visit(command: &clap::Command, path: &str, missing: &mut Vec<String>) {
            let path = format!("{path} {}", command.get_name());
            let leaf = command.get_subcommands().next().is_none();
            if leaf
                && command
                    .get_after_help()
                    .is_none_or(|h| !h.to_string().contains("Example"))
            {
                missing.push(format!("{path}: no example"));
            }
            for arg in command.get_arguments() {
                if arg.is_hide_set() || ["help", "version"].contains(&arg.get_id().as_str()) {
                    continue;
                }
                if arg.get_help().is_none() {
                    missing.push(format!("{path} {}: no help", arg.get_id()));
                }
                // A flag's true/false are clap's own.
                let values = match arg.get_action().takes_values() {
                    true => arg.get_possible_values(),
                    false => Vec::new(),
                };
                for value in values {
                    if value.get_help().is_none() && !is_shell(arg) {
                        missing.push(format!(
                            "{path} {}={}: no help",
                            arg.get_id(),
                            value.get_name()
                        ));
                    }
                }
            }
            for sub in command.get_subcommands() {
                if sub.get_name() != "help" {
                    visit(sub, &path, missing);
                }
            }
        }
        // Shell names are their own explanation (clap_complete does not document them).
        fn is_shell(arg: &clap::Arg) -> bool {
            arg.get_id() == "shell"
        }
        let mut missing = Vec::new();
        visit(&Cli::command(), "", &mut missing);
        assert!(missing.is_empty(), "unexplained:\n{}", missing.join("\n"));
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
