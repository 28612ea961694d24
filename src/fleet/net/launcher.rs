//! `uavbs run --engine net`: every host of a deployment as a `uavbs node` process on this
//! machine, and their output merged into one run directory. Without a `[deployment]` it makes
//! one: a ground host and K air hosts, the vehicles in even blocks of consecutive ids.
//!
//! Where a host's process runs and how the hosts reach each other is a [`HostStarter`]'s
//! business: [`Loopback`] runs plain children talking TCP on 127.0.0.1;
//! [`TestHosts`](super::netns::TestHosts) runs each host in its own network namespace, gives
//! the deployment the namespaces' addresses and wraps the command (`ip netns exec NS …`). The
//! launcher owns the processes either way: each in its own process group, killed with the
//! launcher (`PR_SET_PDEATHSIG`), by the guard on every path out, panics included, and on
//! SIGINT, SIGTERM or SIGHUP, after which `run_net` returns an error (and the caller drops
//! the starter, with its test hosts).
//!
//! The hosts that listen start first, and the others only once each of those holds its
//! listening socket; a ground host that finds its port taken (Loopback's free port is picked,
//! released, then bound by the host) is started again on another.
//!
//! The merge feeds the shards' rows, tick by tick in vehicle order, into the same
//! [`Recorder`] the other engines write through, so telemetry.csv and summary.json are the
//! same contract (engine `net`); the messages are every host's ledger merged.
use super::faults::{fault_records, HostAction, HostControl, HostFaultDriver, HostsSeen};
use super::node::{check_supported, NodeMode, DEFAULT_PATIENCE};
use super::realtime::{RealtimeOptions, COORDINATOR_STATE};
use super::rows::{RowsReader, ROWS_BIN};
use super::{NodeReport, NODE_JSON};
use crate::core::config::{Config, Problems};
use crate::core::deployment::{Deployment, Host};
use crate::core::host_faults::{check_host_faults, HostFaultKind};
use crate::core::mission::MissionPlan;
use crate::core::testbed::{ConditionStart, LinkSpecs, TestbedReport};
use crate::engine::accounting::latency::LatencyRecorder;
use crate::engine::accounting::messages::Ledger;
use crate::engine::faults::RecoveryCriteria;
use crate::fleet::processes::launcher::role_bin_dir;
use crate::fleet::run::{
    assemble_summary, io_error, prepare_run_dir, write_summary, RunError, RunFigures,
};
use crate::output::run_dir::Recorder;
use crate::output::summary::{Rejected, Summary};
use crate::roles::lockstep::TickSink;
use crate::roles::setup::epsilon_of;
use crate::roles::telemetry::TelemetryRow;
use std::collections::BTreeSet;
use std::ffi::OsString;
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Air hosts when neither `--hosts` nor a `[deployment]` says: one per vehicle of the paper's
/// six, and no more processes than that for a larger fleet.
pub const DEFAULT_AIR_HOSTS: usize = 6;
const POLL_INTERVAL: Duration = Duration::from_millis(10);
/// Lines of a failed host's log quoted in the error.
const LOG_TAIL_LINES: usize = 12;

/// Where the launcher's hosts go before a starter gives them endpoints.
#[derive(Debug, Clone, PartialEq)]
pub struct Placement {
    /// The hosts, their roles and vehicles: the configuration's `[deployment]`, or the one the
    /// launcher made (the ground host listening on its transport's
    /// [`placeholder`](HostTransport::placeholder)).
    pub deployment: Deployment,
    /// Whether the launcher made it, so that its endpoints are placeholders a starter may
    /// change; otherwise they are the user's.
    pub made: bool,
    /// The link conditions asked for: `deployment.links`, then `--link` (later ones override
    /// earlier ones field by field).
    pub links: Vec<String>,
    /// When the links' loss starts: at the fleet's start over UDP ([`loss_starts`]).
    pub loss_starts: ConditionStart,
}

/// The Zenoh link between the hosts of a deployment the launcher makes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum HostTransport {
    /// Reliable: a lost packet is sent again, so loss on the link is delay to the fleet.
    #[default]
    Tcp,
    /// Best effort: a lost packet is a lost message, as on a radio without retries.
    Udp,
}

impl HostTransport {
    /// Its Zenoh endpoint scheme.
    pub fn scheme(self) -> &'static str {
        match self {
            HostTransport::Tcp => "tcp",
            HostTransport::Udp => "udp",
        }
    }

    /// The ground host's endpoint in a deployment the launcher makes, before a starter places
    /// it (port 0: the starter's choice).
    pub fn placeholder(self) -> &'static str {
        match self {
            HostTransport::Tcp => "tcp/127.0.0.1:0",
            HostTransport::Udp => "udp/127.0.0.1:0",
        }
    }

    fn of_placeholder(endpoint: &str) -> Option<HostTransport> {
        HostTransport::of_endpoint(endpoint).filter(|t| t.placeholder() == endpoint)
    }

    /// The transport an endpoint `SCHEME/ADDR:PORT` names, if tcp or udp.
    pub fn of_endpoint(endpoint: &str) -> Option<HostTransport> {
        let (scheme, _) = endpoint.split_once('/')?;
        [HostTransport::Tcp, HostTransport::Udp]
            .into_iter()
            .find(|t| t.scheme() == scheme)
    }
}

/// When the loss of `links` starts on `deployment`'s hosts: over UDP only once the fleet has
/// started, since Zenoh sends a session's handshake and declarations once, unrepeated (a
/// host whose declarations were lost would never hear the fleet); over TCP at setup (TCP sends
/// lost packets again). Lockstep over a lossy UDP link is refused: a lost tick would stall the
/// fleet until the hosts' patience ran out.
pub fn loss_starts(
    deployment: &Deployment,
    links: &[String],
    mode: NodeMode,
) -> Result<ConditionStart, RunError> {
    let specs = LinkSpecs::parse(links).map_err(|e| RunError::Runtime(e.to_string()))?;
    let lossy = deployment.hosts.iter().any(|h| {
        specs
            .for_host(&h.name)
            .loss_percent
            .is_some_and(|l| l > 0.0)
    });
    let udp = deployment
        .hosts
        .iter()
        .flat_map(|h| h.listen.iter().chain(&h.connect))
        .any(|e| HostTransport::of_endpoint(e) == Some(HostTransport::Udp));
    match (lossy && udp, mode) {
        (false, _) => Ok(ConditionStart::Setup),
        (true, NodeMode::Realtime(_)) => Ok(ConditionStart::FleetStart),
        (true, NodeMode::Lockstep) => Err(RunError::Runtime(format!(
            "a loss on the hosts' links ({}) over UDP would stall lockstep at the first lost tick: add --mode realtime, or use TCP (--transport tcp, or tcp/ endpoints in [deployment])",
            links.join(" ")
        ))),
    }
}

/// Refuses host faults after which a host may set its session up again (a partition, which
/// can outlast the lease, and a restart) where the loss is held until the fleet's start: the
/// second setup would cross the lossy link, and Zenoh over UDP sends it once.
fn check_no_rejoin(config: &Config, links: &[String]) -> Result<(), RunError> {
    let rejoining = config.faults.hosts.iter().enumerate().find(|(_, f)| {
        matches!(
            f.kind,
            HostFaultKind::Partition { .. } | HostFaultKind::Restart
        )
    });
    match rejoining {
        None => Ok(()),
        Some((i, fault)) => Err(RunError::Runtime(format!(
            "faults.hosts[{i}] ({} of host {:?}) over a lossy UDP link ({}): the host would set its session up again through the loss, which Zenoh over UDP sends once: use TCP (--transport tcp), or drop the loss from --link",
            fault.kind.name(),
            fault.host,
            links.join(" ")
        ))),
    }
}

/// How long after the fleet's start a held loss waits before it starts: the start
/// announcement's longest path through the links' delays, and a margin for the host that
/// takes it in.
fn held_loss_grace(links: &[String], deployment: &Deployment) -> Duration {
    let specs = LinkSpecs::parse(links).unwrap_or_default();
    let longest_ms = deployment
        .hosts
        .iter()
        .map(|h| specs.for_host(&h.name).delay_ms.unwrap_or(0.0))
        .fold(0.0, f64::max);
    Duration::from_secs_f64(2.0 * longest_ms / 1e3) + Duration::from_millis(50)
}

/// How the hosts of a run on this machine are placed and started.
pub trait HostStarter {
    /// The deployment the hosts run: `placement`'s hosts and roles on the endpoints this
    /// starter's hosts reach each other on. Asked again when a listening host could not bind
    /// its endpoint (another process took the port), for other endpoints if the starter has
    /// any.
    fn deployment(&self, placement: &Placement) -> Result<Deployment, RunError>;
    /// The command that runs `program` with `args` as host `host`.
    fn command(&self, host: &Host, program: &Path, args: &[OsString]) -> Command;
    /// The test hosts' report (namespaces, addresses, conditions and the mechanism of each),
    /// for summary.json; None for plain children.
    fn testbed(&self) -> Option<TestbedReport> {
        None
    }
    /// Whether [`partition`](Self::partition) can cut a host off.
    fn can_partition(&self) -> bool {
        false
    }
    /// Drops every packet of host `index` of the deployment, both ways (`cut`), or carries
    /// them again.
    fn partition(&self, index: usize, cut: bool) -> Result<(), String> {
        let _ = (index, cut);
        Err(PARTITION_NEEDS_TEST_HOSTS.into())
    }
    /// Called once the fleet has started, when [`Placement::loss_starts`] held the loss until
    /// then: starts it.
    fn fleet_started(&self) -> Result<(), String> {
        Ok(())
    }
}

const PARTITION_NEEDS_TEST_HOSTS: &str =
    "a partition needs test hosts in network namespaces: drop --net-hosts loopback (as root), or the partition from [[faults.hosts]]";

/// Every host a child process of the launcher, on 127.0.0.1. A deployment the launcher made
/// gets a free port of its transport, picked anew whenever the ground host finds it taken.
#[derive(Debug, Clone, Copy, Default)]
pub struct Loopback;

impl HostStarter for Loopback {
    fn deployment(&self, placement: &Placement) -> Result<Deployment, RunError> {
        if !placement.links.is_empty() {
            return Err(RunError::Runtime(format!(
                "link conditions ({}) need test hosts in network namespaces: drop --net-hosts loopback (as root), or drop --link and deployment.links",
                placement.links.join(" ")
            )));
        }
        if !placement.made {
            return Ok(placement.deployment.clone());
        }
        let mut deployment = placement.deployment.clone();
        // One port per transport: every host that connects to the placeholder meets there.
        let mut picked: Vec<(HostTransport, String)> = Vec::new();
        for host in &mut deployment.hosts {
            for e in host.listen.iter_mut().chain(host.connect.iter_mut()) {
                let Some(transport) = HostTransport::of_placeholder(e) else {
                    continue;
                };
                *e = match picked.iter().find(|(t, _)| *t == transport) {
                    Some((_, endpoint)) => endpoint.clone(),
                    None => {
                        let endpoint = loopback_endpoint(transport)?;
                        picked.push((transport, endpoint.clone()));
                        endpoint
                    }
                };
            }
        }
        Ok(deployment)
    }

    fn command(&self, _host: &Host, program: &Path, args: &[OsString]) -> Command {
        let mut command = Command::new(program);
        command.args(args);
        command
    }
}

/// The placeholder's endpoint on a free port of 127.0.0.1. The port is released for the
/// ground host to bind: should another process take it in between, the launcher sees the
/// ground host fail to bind and asks again.
fn loopback_endpoint(transport: HostTransport) -> Result<String, RunError> {
    let no_port = |e: std::io::Error| {
        RunError::Runtime(format!(
            "no free {} port on 127.0.0.1: {e}",
            transport.scheme()
        ))
    };
    let port = match transport {
        HostTransport::Tcp => std::net::TcpListener::bind("127.0.0.1:0")
            .and_then(|l| l.local_addr())
            .map_err(no_port)?
            .port(),
        HostTransport::Udp => std::net::UdpSocket::bind("127.0.0.1:0")
            .and_then(|s| s.local_addr())
            .map_err(no_port)?
            .port(),
    };
    Ok(format!("{}/127.0.0.1:{port}", transport.scheme()))
}

/// What `uavbs run --engine net` was asked for.
#[derive(Debug, Clone)]
pub struct NetLaunchOptions {
    /// Air hosts of the deployment it makes (None: [`DEFAULT_AIR_HOSTS`], at most one per
    /// vehicle); refused with a configuration that has its own `[deployment]`.
    pub air_hosts: Option<usize>,
    /// How long a host waits for another.
    pub patience: Duration,
    /// The `uavbs` executable the hosts run. Default: `uavbs` next to the running executable,
    /// or in $UAVBS_BIN_DIR.
    pub program: Option<PathBuf>,
    /// `--link` values, after the configuration's `deployment.links`.
    pub links: Vec<String>,
    /// The Zenoh link of the deployment the launcher makes (None: TCP); refused with a
    /// configuration that has its own `[deployment]`, whose endpoints say.
    pub transport: Option<HostTransport>,
    /// None: lockstep. Some: every host paced by its wall clock, and `[[faults.hosts]]`
    /// applied on it.
    pub realtime: Option<RealtimeLaunch>,
}

/// How the hosts of a realtime run fly.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RealtimeLaunch {
    /// Simulated seconds per wall-clock second.
    pub speed: f64,
    /// Zenoh's link lease of every host: a host silent that long is lost to the others
    /// (None: Zenoh's 10 s).
    pub lease: Option<Duration>,
}

impl NetLaunchOptions {
    /// How each host's ticks advance.
    pub fn node_mode(&self) -> NodeMode {
        match self.realtime {
            None => NodeMode::Lockstep,
            Some(r) => NodeMode::Realtime(RealtimeOptions {
                speed: r.speed,
                restarted: false,
            }),
        }
    }
}

impl Default for NetLaunchOptions {
    fn default() -> Self {
        Self {
            air_hosts: None,
            patience: DEFAULT_PATIENCE,
            program: None,
            links: Vec::new(),
            transport: None,
            realtime: None,
        }
    }
}

/// A finished run across hosts: its summary and what the launch itself took.
#[derive(Debug, Clone)]
pub struct NetRun {
    pub summary: Summary,
    pub deployment: Deployment,
    /// Wall time from the first process started to the run directory written (processes,
    /// sessions, flight and merge).
    pub launch_wall_time_s: f64,
    /// Times the ground host's endpoint was taken by another process and the hosts were
    /// started again on another.
    pub rebinds: u32,
}

/// One host's `uavbs node` process, killed with its process group when dropped if still
/// running.
struct HostProcess {
    host: String,
    child: Child,
    status: Option<ExitStatus>,
    log: PathBuf,
}

impl HostProcess {
    fn poll(&mut self) -> Option<ExitStatus> {
        if self.status.is_none() {
            self.status = self.child.try_wait().ok().flatten();
        }
        self.status
    }

    fn kill(&mut self) {
        if self.poll().is_none() {
            // SAFETY: kill(2) on the process group this launcher made for its own child
            // (`process_group(0)`: its id is the child's pid), which is not reaped yet.
            unsafe { libc::kill(-(self.child.id() as libc::pid_t), libc::SIGKILL) };
            self.status = self.child.wait().ok();
        }
    }
}

impl Drop for HostProcess {
    fn drop(&mut self) {
        self.kill();
    }
}

/// Flies `config` across hosts on this machine and writes `run_dir` (plus `hosts/NAME/`, each
/// host's own output, and `logs/NAME.log`).
pub fn run_net(
    config: &Config,
    run_dir: &Path,
    options: &NetLaunchOptions,
    starter: &dyn HostStarter,
) -> Result<NetRun, RunError> {
    check_supported(config, options.node_mode()).map_err(|e| RunError::Runtime(e.to_string()))?;
    let plan = MissionPlan::from_config(config)?;
    let mut config = config.clone();
    let (deployment, made, links) = match (&config.deployment, options.air_hosts) {
        (Some(_), Some(k)) => {
            return Err(RunError::Runtime(format!(
                "--hosts {k} and the configuration's [deployment] both place the hosts: drop --hosts, or the [deployment] table"
            )))
        }
        (Some(_), None) if options.transport.is_some() => {
            return Err(RunError::Runtime(
                "--transport and the configuration's [deployment] both choose the hosts' link: drop --transport (the [deployment]'s endpoints say tcp/ or udp/)".into(),
            ))
        }
        (Some(deployment), None) => (
            deployment.clone(),
            false,
            [deployment.links.clone(), options.links.clone()].concat(),
        ),
        (None, air_hosts) => {
            let k = air_hosts.unwrap_or(DEFAULT_AIR_HOSTS.min(plan.vehicles));
            if k == 0 || k > plan.vehicles {
                return Err(RunError::Runtime(format!(
                    "--hosts {k}: give 1 to {} air hosts (at least one vehicle each)",
                    plan.vehicles
                )));
            }
            let transport = options.transport.unwrap_or_default();
            let made = Deployment::on_one_machine(plan.vehicles, k, transport.placeholder());
            (made, true, options.links.clone())
        }
    };
    let placement = Placement {
        loss_starts: loss_starts(&deployment, &links, options.node_mode())?,
        deployment,
        made,
        links,
    };
    if !placement.loss_starts.is_setup() {
        check_no_rejoin(&config, &placement.links)?;
    }
    check_faults_placeable(&config, &placement.deployment, starter)?;
    let program = match &options.program {
        Some(p) => p.clone(),
        None => role_bin_dir(None)?.join("uavbs"),
    };
    if !program.exists() {
        return Err(RunError::Runtime(format!(
            "{} not found: build uavbs (cargo build --release), or set UAVBS_BIN_DIR to its folder",
            program.display()
        )));
    }
    watch_signals()?;
    let started = Instant::now();
    let run_id = crate::engine::ipc::new_run_id();
    let mut rebinds = 0;
    let (deployment, flown) = loop {
        let deployment = starter.deployment(&placement)?;
        config.deployment = Some(deployment.clone());
        prepare_run_dir(&config, run_dir)?;
        let launch = Launch {
            starter,
            program: &program,
            run_dir,
            run_id: &run_id,
            options,
            placement: &placement,
        };
        match launch.fly(&deployment, &config) {
            Ok(flown) => break (deployment, flown),
            Err(Launched::Taken(why)) if rebinds < MAX_REBINDS => {
                tracing::warn!(%why, "the ground host's port was taken: starting the hosts again on another");
                rebinds += 1;
                let hosts = run_dir.join("hosts");
                let _ = std::fs::remove_dir_all(&hosts);
            }
            Err(Launched::Taken(why)) => return Err(RunError::Runtime(why)),
            Err(Launched::Failed(e)) => return Err(e),
        }
    };
    let mut summary = merge_hosts(&config, &plan, &deployment, run_dir, &flown, options)?;
    summary.testbed = starter.testbed();
    write_summary(run_dir, &summary)?;
    Ok(NetRun {
        summary,
        deployment,
        launch_wall_time_s: started.elapsed().as_secs_f64(),
        rebinds,
    })
}

/// Times the launcher starts the hosts again after another process took the ground host's
/// port before it could bind it.
const MAX_REBINDS: u32 = 5;

/// Set by SIGINT, SIGTERM or SIGHUP: the launcher stops the hosts, and the starter's test
/// hosts are removed as it returns.
static INTERRUPTED: std::sync::LazyLock<Arc<AtomicBool>> =
    std::sync::LazyLock::new(|| Arc::new(AtomicBool::new(false)));

fn watch_signals() -> Result<(), RunError> {
    use signal_hook::consts::{SIGHUP, SIGINT, SIGTERM};
    for signal in [SIGINT, SIGTERM, SIGHUP] {
        signal_hook::flag::register(signal, Arc::clone(&INTERRUPTED))
            .map_err(|e| RunError::Runtime(format!("cannot handle signal {signal}: {e}")))?;
    }
    Ok(())
}

fn interrupted() -> Result<(), RunError> {
    if INTERRUPTED.load(Ordering::Relaxed) {
        Err(RunError::Runtime(
            "interrupted by a signal: the hosts were stopped (and the test hosts removed)".into(),
        ))
    } else {
        Ok(())
    }
}

/// How one start of the hosts ended, when not with every host done.
enum Launched {
    /// A listening host could not bind its endpoint: another process holds it.
    Taken(String),
    Failed(RunError),
}

impl From<RunError> for Launched {
    fn from(e: RunError) -> Self {
        Launched::Failed(e)
    }
}

/// One start of every host of a deployment.
struct Launch<'a> {
    starter: &'a dyn HostStarter,
    program: &'a Path,
    run_dir: &'a Path,
    run_id: &'a str,
    options: &'a NetLaunchOptions,
    /// Where the hosts went, with the link conditions and when their loss starts.
    placement: &'a Placement,
}

impl Launch<'_> {
    /// Starts the listening hosts, waits until each listens, starts the others, applies the
    /// host faults (realtime) and waits until all have exited.
    fn fly(&self, deployment: &Deployment, config: &Config) -> Result<Flown, Launched> {
        let (listening, connecting): (Vec<&Host>, Vec<&Host>) =
            deployment.hosts.iter().partition(|h| !h.listen.is_empty());
        let mut processes = Vec::with_capacity(deployment.hosts.len());
        for host in &listening {
            processes.push(self.spawn(host, false)?);
        }
        for (process, host) in processes.iter_mut().zip(&listening) {
            wait_until_listening(process, host, self.options.patience)?;
        }
        for host in &connecting {
            processes.push(self.spawn(host, false)?);
        }
        let mut hosts = LaunchedHosts {
            launch: self,
            deployment,
            processes,
            killed: BTreeSet::new(),
        };
        let faults = &config.faults.hosts;
        let held_loss = !self.placement.loss_starts.is_setup();
        let start = match self.options.realtime {
            Some(_) if held_loss || !faults.is_empty() => Some(hosts.wait_for_fleet_start()?),
            _ => None,
        };
        if held_loss {
            // The start announcement went out just before the checkpoint: let it through
            // before the loss starts.
            std::thread::sleep(held_loss_grace(&self.placement.links, deployment));
            self.starter.fleet_started().map_err(|why| {
                RunError::Runtime(format!(
                    "starting the links' loss at the fleet's start: {why}"
                ))
            })?;
        }
        let mut driver = match (self.options.realtime, start) {
            (Some(realtime), Some(start)) if !faults.is_empty() => {
                Some(HostFaultDriver::new(faults, realtime.speed, start))
            }
            _ => None,
        };
        hosts.wait_all(driver.as_mut())?;
        Ok(Flown {
            actions: driver.map(|d| d.actions).unwrap_or_default(),
            killed: hosts.killed,
        })
    }

    fn spawn(&self, host: &Host, restarted: bool) -> Result<HostProcess, RunError> {
        spawn_host(
            self.starter,
            host,
            self.program,
            self.run_dir,
            self.run_id,
            self.options,
            restarted,
        )
    }
}

/// What the hosts' flight did beyond their own output: the host faults applied, and the hosts
/// killed and not started again (whose output ends where they died).
#[derive(Debug, Default)]
struct Flown {
    actions: Vec<HostAction>,
    killed: BTreeSet<String>,
}

/// The processes of one start of the hosts, and what the fault driver did to them.
struct LaunchedHosts<'a> {
    launch: &'a Launch<'a>,
    deployment: &'a Deployment,
    processes: Vec<HostProcess>,
    /// Hosts killed by the driver and not restarted: their exit is no failure.
    killed: BTreeSet<String>,
}

impl LaunchedHosts<'_> {
    /// Waits until the ground host has started the fleet (its first checkpoint, written at
    /// tick 0 just after the start announcement went out), so that the fault schedule's times
    /// count from the same instant as the hosts' ticks.
    fn wait_for_fleet_start(&mut self) -> Result<Instant, RunError> {
        let ground = self
            .deployment
            .ground()
            .map(|g| g.name.clone())
            .ok_or_else(|| RunError::Runtime("the deployment has no ground host".into()))?;
        let checkpoint = host_dir(self.launch.run_dir, &ground).join(COORDINATOR_STATE);
        let patience = self.launch.options.patience;
        let deadline = Instant::now() + patience;
        while !checkpoint.exists() {
            interrupted()?;
            self.fail_on_exit()?;
            if Instant::now() >= deadline {
                return Err(RunError::Runtime(format!(
                    "the ground host did not start the fleet within {:.0} s (no {}); see {}",
                    patience.as_secs_f64(),
                    checkpoint.display(),
                    self.launch.run_dir.join("logs").display()
                )));
            }
            std::thread::sleep(POLL_INTERVAL);
        }
        Ok(Instant::now())
    }

    /// A host that ended while the others fly, and was not killed on purpose, fails the run.
    fn fail_on_exit(&mut self) -> Result<(), RunError> {
        for i in 0..self.processes.len() {
            let process = &mut self.processes[i];
            if self.killed.contains(&process.host) {
                continue;
            }
            if let Some(status) = process.poll() {
                if !status.success() {
                    let failed = host_failure(process, status);
                    self.kill_all();
                    return Err(failed);
                }
            }
        }
        Ok(())
    }

    fn kill_all(&mut self) {
        for process in &mut self.processes {
            process.kill();
        }
    }

    /// Waits until every host has exited, taking the driver's actions as they fall due; the
    /// first host that fails ends the others and is reported with the end of its log. Each
    /// host bounds its own waits by its patience, so this ends.
    fn wait_all(&mut self, mut driver: Option<&mut HostFaultDriver>) -> Result<(), RunError> {
        loop {
            if let Err(stopped) = interrupted() {
                self.kill_all();
                return Err(stopped);
            }
            if let Some(driver) = driver.as_deref_mut() {
                driver.apply_due(self);
            }
            self.fail_on_exit()?;
            let mut running = 0;
            for process in &mut self.processes {
                running += usize::from(process.poll().is_none());
            }
            // Actions still due once every host has ended have nothing left to act on.
            if running == 0 {
                return Ok(());
            }
            std::thread::sleep(POLL_INTERVAL);
        }
    }

    fn process_of(&mut self, host: &str) -> Result<&mut HostProcess, String> {
        self.processes
            .iter_mut()
            .find(|p| p.host == host)
            .ok_or_else(|| format!("no host {host:?} in this run"))
    }

    fn index_of(&self, host: &str) -> Result<usize, String> {
        self.deployment
            .hosts
            .iter()
            .position(|h| h.name == host)
            .ok_or_else(|| format!("no host {host:?} in this run"))
    }
}

impl HostControl for LaunchedHosts<'_> {
    type Error = String;

    fn partition(&mut self, host: &str) -> Result<(), String> {
        let index = self.index_of(host)?;
        self.launch.starter.partition(index, true)
    }

    fn restore(&mut self, host: &str) -> Result<(), String> {
        let index = self.index_of(host)?;
        self.launch.starter.partition(index, false)
    }

    fn kill(&mut self, host: &str) -> Result<(), String> {
        let process = self.process_of(host)?;
        if let Some(status) = process.poll() {
            return Err(format!("host {host} had already ended ({status})"));
        }
        process.kill();
        self.killed.insert(host.to_owned());
        Ok(())
    }

    fn restart(&mut self, host: &str) -> Result<(), String> {
        if !self.killed.contains(host) {
            return Err(format!("host {host} is not killed: nothing to restart"));
        }
        let entry = self
            .deployment
            .hosts
            .iter()
            .find(|h| h.name == host)
            .ok_or_else(|| format!("no host {host:?} in this run"))?;
        let process = self.launch.spawn(entry, true).map_err(|e| e.to_string())?;
        *self.process_of(host)? = process;
        self.killed.remove(host);
        Ok(())
    }
}

/// Refuses host faults this run cannot apply, before any host starts: faults of hosts the
/// deployment lacks, a restart of an air host, a partition without test hosts, and any host
/// fault in lockstep (`check_supported`).
fn check_faults_placeable(
    config: &Config,
    deployment: &Deployment,
    starter: &dyn HostStarter,
) -> Result<(), RunError> {
    let faults = &config.faults.hosts;
    let mut problems = Problems::default();
    check_host_faults("faults.hosts", faults, Some(deployment), &mut problems);
    let errors: Vec<String> = problems.errors().map(|p| p.to_string()).collect();
    if !errors.is_empty() {
        return Err(RunError::Runtime(errors.join("; ")));
    }
    let partitions = faults
        .iter()
        .any(|f| matches!(f.kind, HostFaultKind::Partition { .. }));
    if partitions && !starter.can_partition() {
        return Err(RunError::Runtime(PARTITION_NEEDS_TEST_HOSTS.into()));
    }
    Ok(())
}

/// Waits until `process` (host `host`) holds a socket on each of its listen endpoints (TCP
/// listening, UDP bound); a host that exits first because its address was taken is
/// [`Launched::Taken`].
fn wait_until_listening(
    process: &mut HostProcess,
    host: &Host,
    patience: Duration,
) -> Result<(), Launched> {
    let sockets: Vec<ListenSocket> = host
        .listen
        .iter()
        .filter_map(|e| ListenSocket::of_endpoint(e))
        .collect();
    let deadline = Instant::now() + patience;
    loop {
        interrupted()?;
        if let Some(status) = process.poll() {
            let log = std::fs::read_to_string(&process.log).unwrap_or_default();
            let failure = host_failure(process, status);
            let taken = log.contains("Address already in use") || log.contains("AddrInUse");
            return Err(if taken {
                Launched::Taken(failure.to_string())
            } else {
                Launched::Failed(failure)
            });
        }
        let pid = process.child.id();
        if sockets.iter().all(|&socket| listens_on(pid, socket)) {
            return Ok(());
        }
        if Instant::now() >= deadline {
            return Err(Launched::Failed(RunError::Runtime(format!(
                "host {:?} did not listen on {} within {:.0} s; see {}",
                host.name,
                host.listen.join(", "),
                patience.as_secs_f64(),
                process.log.display()
            ))));
        }
        std::thread::sleep(POLL_INTERVAL);
    }
}

/// A socket a host listens on: a TCP listener, or a bound UDP socket.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ListenSocket {
    pub transport: HostTransport,
    pub port: u16,
}

impl ListenSocket {
    /// The socket of a listen endpoint `tcp/ADDR:PORT` or `udp/ADDR:PORT`; None for others.
    pub fn of_endpoint(endpoint: &str) -> Option<ListenSocket> {
        let transport = HostTransport::of_endpoint(endpoint)?;
        let port = endpoint.rsplit_once(':')?.1.parse().ok()?;
        Some(ListenSocket { transport, port })
    }

    /// The `/proc/net` tables of its sockets, and the state a listening one shows there
    /// (TCP_LISTEN; an unconnected UDP socket shows TCP_CLOSE).
    fn tables(self) -> ([&'static str; 2], &'static str) {
        match self.transport {
            HostTransport::Tcp => (["tcp", "tcp6"], "0A"),
            HostTransport::Udp => (["udp", "udp6"], "07"),
        }
    }
}

/// Whether process `pid` holds `socket`, in its own network namespace (`/proc/PID/net/tcp{,6}`
/// and `udp{,6}` are that namespace's sockets; `/proc/PID/fd` says which are the process's).
pub fn listens_on(pid: u32, socket: ListenSocket) -> bool {
    let mut inodes = Vec::new();
    let (tables, state) = socket.tables();
    for table in tables {
        let Ok(text) = std::fs::read_to_string(format!("/proc/{pid}/net/{table}")) else {
            continue;
        };
        inodes.extend(listening_inodes(&text, socket.port, state));
    }
    if inodes.is_empty() {
        return false;
    }
    let Ok(fds) = std::fs::read_dir(format!("/proc/{pid}/fd")) else {
        return false;
    };
    fds.flatten().any(|fd| {
        std::fs::read_link(fd.path()).is_ok_and(|target| {
            let target = target.to_string_lossy();
            target
                .strip_prefix("socket:[")
                .and_then(|rest| rest.strip_suffix(']'))
                .and_then(|inode| inode.parse::<u64>().ok())
                .is_some_and(|inode| inodes.contains(&inode))
        })
    })
}

/// The inodes of the sockets a `/proc/net/tcp` or `udp` table lists in state `state` on
/// `port`.
fn listening_inodes(table: &str, port: u16, state: &str) -> Vec<u64> {
    table
        .lines()
        .skip(1)
        .filter_map(|line| {
            let fields: Vec<&str> = line.split_whitespace().collect();
            let local_port = fields.get(1)?.rsplit_once(':')?.1;
            let listening = *fields.get(3)? == state;
            let matches = u16::from_str_radix(local_port, 16).ok()? == port;
            (listening && matches)
                .then(|| fields.get(9)?.parse().ok())
                .flatten()
        })
        .collect()
}

/// Host `name`'s output folder in a run directory.
pub fn host_dir(run_dir: &Path, name: &str) -> PathBuf {
    run_dir.join("hosts").join(name)
}

fn spawn_host(
    starter: &dyn HostStarter,
    host: &Host,
    program: &Path,
    run_dir: &Path,
    run_id: &str,
    options: &NetLaunchOptions,
    restarted: bool,
) -> Result<HostProcess, RunError> {
    let logs = run_dir.join("logs");
    std::fs::create_dir_all(&logs).map_err(io_error(&logs))?;
    let log_path = logs.join(format!("{}.log", host.name));
    // A restarted host's log follows its predecessor's.
    let log = std::fs::OpenOptions::new()
        .create(true)
        .append(restarted)
        .write(true)
        .truncate(!restarted)
        .open(&log_path)
        .map_err(io_error(&log_path))?;
    let err = log.try_clone().map_err(io_error(&log_path))?;
    let mut args: Vec<OsString> = vec![
        "node".into(),
        "--host".into(),
        host.name.clone().into(),
        run_dir.join(crate::output::run_dir::CONFIG_TOML).into(),
        "--out".into(),
        host_dir(run_dir, &host.name).into(),
        "--run-id".into(),
        run_id.into(),
        "--patience".into(),
        options.patience.as_secs_f64().to_string().into(),
    ];
    if let Some(realtime) = options.realtime {
        args.extend(["--mode".into(), "realtime".into()]);
        args.extend(["--speed".into(), realtime.speed.to_string().into()]);
        if let Some(lease) = realtime.lease {
            args.extend(["--lease".into(), lease.as_secs_f64().to_string().into()]);
        }
        if restarted {
            args.push("--restarted".into());
        }
    }
    let mut command = starter.command(host, program, &args);
    command
        .stdin(Stdio::null())
        .stdout(log)
        .stderr(err)
        // Its own group: the launcher ends the host and whatever the starter put around it.
        .process_group(0);
    // A host dies with its launcher: no fleet is left flying by a killed `uavbs run`.
    crate::fleet::child::die_with_launcher(&mut command, libc::SIGKILL);
    let child = command.spawn().map_err(|e| {
        RunError::Runtime(format!(
            "cannot start host {:?} ({}): {e}",
            host.name,
            program.display()
        ))
    })?;
    Ok(HostProcess {
        host: host.name.clone(),
        child,
        status: None,
        log: log_path,
    })
}

fn host_failure(process: &HostProcess, status: ExitStatus) -> RunError {
    let how = match (status.code(), status.signal()) {
        (Some(code), _) => format!("exit {code}"),
        (None, Some(signal)) => format!("signal {signal}"),
        _ => status.to_string(),
    };
    let log = std::fs::read_to_string(&process.log).unwrap_or_default();
    let lines: Vec<&str> = log.lines().collect();
    let tail = lines[lines.len().saturating_sub(LOG_TAIL_LINES)..].join("\n");
    RunError::Runtime(format!(
        "host {:?} failed ({how}); the end of {}:\n{tail}",
        process.host,
        process.log.display()
    ))
}

fn read_report(run_dir: &Path, host: &str) -> Result<NodeReport, RunError> {
    let path = host_dir(run_dir, host).join(NODE_JSON);
    let text = std::fs::read_to_string(&path).map_err(io_error(&path))?;
    serde_json::from_str(&text).map_err(|e| {
        RunError::Runtime(format!(
            "{}: {e} (every host must run the same uavbs)",
            path.display()
        ))
    })
}

/// The run's summary from the hosts' output: their rows into telemetry.csv through the
/// recorder, tick by tick in vehicle order, and their ledgers, figures and assignments. A host
/// killed and not started again has no `node.json`, and its rows end where it died: its
/// vehicles leave telemetry.csv there, their energy and distance are not known (0), and what
/// it sent is not counted.
fn merge_hosts(
    config: &Config,
    plan: &MissionPlan,
    deployment: &Deployment,
    run_dir: &Path,
    flown: &Flown,
    options: &NetLaunchOptions,
) -> Result<Summary, RunError> {
    let mut reports = Vec::new();
    for host in &deployment.hosts {
        match read_report(run_dir, &host.name) {
            Ok(report) => reports.push(report),
            Err(_) if flown.killed.contains(&host.name) => {}
            Err(e) => return Err(e),
        }
    }
    let mut shards = Vec::new();
    for host in deployment.hosts.iter().filter(|h| !h.vehicles.is_empty()) {
        let path = host_dir(run_dir, &host.name).join(ROWS_BIN);
        let killed = flown.killed.contains(&host.name);
        match RowsReader::open(&path) {
            Ok(reader) => shards.push(ShardRows {
                host: &host.name,
                reader,
                killed,
                ended: false,
            }),
            Err(_) if killed => {}
            Err(e) => return Err(io_error(&path)(e)),
        }
    }
    let mut recorder = Recorder::with_output(run_dir, epsilon_of(config), config.output)
        .map_err(io_error(run_dir))?;
    // The merged ticks, kept only to time the host faults' recovery.
    let mut kept: Vec<Vec<TelemetryRow>> = Vec::new();
    let keep = !flown.actions.is_empty();
    let mut rows = Vec::with_capacity(plan.vehicles);
    loop {
        rows.clear();
        let mut with_tick = 0;
        for shard in shards.iter_mut().filter(|s| !s.ended) {
            with_tick += usize::from(shard.next_tick(&mut rows)?);
        }
        if with_tick == 0 {
            break;
        }
        if let Some(shard) = shards.iter().find(|s| s.ended && !s.killed) {
            return Err(RunError::Runtime(format!(
                "host {}'s rows.bin ends after {} ticks while other hosts flew on: it was cut short; see logs/",
                shard.host, recorder.ticks_recorded
            )));
        }
        rows.sort_by_key(|r| r.vehicle);
        recorder
            .on_tick(&rows)
            .map_err(|e| RunError::Runtime(e.to_string()))?;
        if keep {
            kept.push(rows.clone());
        }
    }
    let mut sent = Ledger::default();
    let (mut energy_j, mut distance_m) = (vec![0.0; plan.vehicles], vec![0.0; plan.vehicles]);
    let mut rejected = Rejected::default();
    let mut loop_wall_time_s: f64 = 0.0;
    let mut assignments = Vec::new();
    let mut latency = LatencyRecorder::default();
    for report in &reports {
        sent.merge(&report.sent);
        latency.merge(&report.latency);
        for (i, &v) in report.vehicles.iter().enumerate() {
            energy_j[v as usize] = report.energy_j.get(i).copied().unwrap_or_default();
            distance_m[v as usize] = report.distance_m.get(i).copied().unwrap_or_default();
        }
        rejected.commands += report.rejected_commands;
        rejected.virtual_point_updates += report.rejected_updates;
        loop_wall_time_s = loop_wall_time_s.max(report.loop_wall_time_s);
        if report.coordinator {
            assignments = report.assignments.clone();
        }
    }
    let mut summary = assemble_summary(
        config,
        plan,
        RunFigures {
            engine: "net",
            mode: match options.realtime {
                None => "lockstep",
                Some(_) => "realtime",
            },
            // As the ipc engine's: the flight (the slowest host's loop), not the processes'
            // start.
            wall_time_s: loop_wall_time_s,
            completed: recorder.ticks_recorded == plan.ticks,
            recorder: &recorder,
            assignments,
            energy_j,
            distance_m,
            ledger: &sent,
            latency_ns: Some(latency.summary()),
            rejected,
            links: None,
            // The hosts keep no per-message record yet: messages.csv is left out of net runs.
            message_log: None,
        },
    );
    summary.latency_histogram_ns = latency.histogram();
    if keep {
        let ground_host = deployment.ground().map_or("", |g| g.name.as_str());
        let ground = reports
            .iter()
            .find(|r| r.coordinator)
            .and_then(|r| r.realtime.as_ref());
        let air = reports
            .iter()
            .filter(|r| !r.coordinator)
            .filter_map(|r| r.realtime.as_ref().map(|rt| (r.host.as_str(), rt)))
            .collect();
        let seen = HostsSeen {
            ground_host,
            ground,
            air,
        };
        summary.faults = fault_records(
            &flown.actions,
            &seen,
            &RecoveryCriteria::of(config),
            kept.iter().map(|t| t.as_slice()),
        );
    }
    Ok(summary)
}

/// One air host's rows.bin in the merge.
struct ShardRows<'a> {
    host: &'a str,
    reader: RowsReader,
    /// Killed by the fault driver: its file may end in the middle of a tick.
    killed: bool,
    ended: bool,
}

impl ShardRows<'_> {
    /// Appends the shard's next tick to `rows`; false (and nothing appended) once it ended.
    fn next_tick(&mut self, rows: &mut Vec<TelemetryRow>) -> Result<bool, RunError> {
        let before = rows.len();
        match self.reader.next_tick(rows) {
            Ok(true) => Ok(true),
            Ok(false) => {
                self.ended = true;
                Ok(false)
            }
            // A host killed while writing leaves part of a tick.
            Err(e) if self.killed && e.kind() == std::io::ErrorKind::UnexpectedEof => {
                rows.truncate(before);
                self.ended = true;
                Ok(false)
            }
            Err(e) => Err(RunError::Runtime(format!(
                "merging host {}'s rows: {e}",
                self.host
            ))),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_listening_socket_is_found_by_port_and_owner() {
        let table = "  sl  local_address rem_address   st tx_queue rx_queue tr tm->when retrnsmt   uid  timeout inode\n   0: 0100007F:1D17 00000000:0000 0A 00000000:00000000 00:00000000 00000000     0        0 4242 1 0000000000000000 100 0 0 10 0\n   1: 0100007F:1D17 0100007F:9C40 01 00000000:00000000 00:00000000 00000000     0        0 4343 1 0000000000000000 20 4 30 10 -1\n";
        assert_eq!(listening_inodes(table, 7447, "0A"), [4242]);
        assert!(listening_inodes(table, 7448, "0A").is_empty());

        // Sockets of this very process, on loopback.
        let me = std::process::id();
        let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        let tcp = ListenSocket::of_endpoint(&format!("tcp/{}", listener.local_addr().unwrap()));
        let tcp = tcp.unwrap();
        assert!(listens_on(me, tcp));
        drop(listener);
        assert!(!listens_on(me, tcp));
        let bound = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
        let udp = ListenSocket::of_endpoint(&format!("udp/{}", bound.local_addr().unwrap()));
        let udp = udp.unwrap();
        assert_eq!(udp.transport, HostTransport::Udp);
        assert!(listens_on(me, udp));
        drop(bound);
        assert!(!listens_on(me, udp));
        assert_eq!(ListenSocket::of_endpoint("quic/127.0.0.1:7447"), None);
    }

    #[test]
    fn a_held_loss_waits_for_the_announcements_longest_path() {
        let deployment = Deployment::on_one_machine(6, 2, HostTransport::Udp.placeholder());
        let grace = |links: &[&str]| {
            let links: Vec<String> = links.iter().map(|l| l.to_string()).collect();
            held_loss_grace(&links, &deployment)
        };
        assert_eq!(grace(&["loss=20%"]), Duration::from_millis(50));
        assert_eq!(
            grace(&["loss=20%", "air-2:delay=40ms"]),
            Duration::from_millis(130)
        );
    }

    #[test]
    fn loss_over_udp_starts_with_the_fleet_and_is_refused_in_lockstep() {
        let realtime = NodeMode::Realtime(RealtimeOptions {
            speed: 20.0,
            restarted: false,
        });
        let udp = Deployment::on_one_machine(6, 2, HostTransport::Udp.placeholder());
        let tcp = Deployment::on_one_machine(6, 2, HostTransport::Tcp.placeholder());
        let lossy = ["ground:loss=20%".to_string()];
        let starts = |d: &Deployment, links: &[String], mode| loss_starts(d, links, mode);
        assert_eq!(
            starts(&udp, &lossy, realtime).unwrap(),
            ConditionStart::FleetStart
        );
        assert_eq!(
            starts(&tcp, &lossy, realtime).unwrap(),
            ConditionStart::Setup
        );
        assert_eq!(
            starts(&tcp, &lossy, NodeMode::Lockstep).unwrap(),
            ConditionStart::Setup
        );
        let rate = ["rate=1mbit".to_string()];
        assert_eq!(
            starts(&udp, &rate, NodeMode::Lockstep).unwrap(),
            ConditionStart::Setup
        );
        let err = starts(&udp, &lossy, NodeMode::Lockstep)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("ground:loss=20%") && err.contains("--mode realtime"),
            "{err}"
        );
    }

    #[test]
    fn loopback_gives_a_made_deployment_a_port_and_refuses_link_conditions() {
        let placeholder = HostTransport::Tcp.placeholder();
        let placement = Placement {
            deployment: Deployment::on_one_machine(6, 3, placeholder),
            made: true,
            links: vec![],
            loss_starts: ConditionStart::Setup,
        };
        let deployment = Loopback.deployment(&placement).unwrap();
        let listen = &deployment.hosts[0].listen[0];
        assert!(listen.starts_with("tcp/127.0.0.1:") && listen != placeholder);
        let over_udp = Placement {
            deployment: Deployment::on_one_machine(6, 3, HostTransport::Udp.placeholder()),
            ..placement.clone()
        };
        let udp = Loopback.deployment(&over_udp).unwrap();
        assert!(udp.hosts[0].listen[0].starts_with("udp/127.0.0.1:"));
        assert!(!udp.hosts[0].listen[0].ends_with(":0"));
        assert!(deployment.hosts[1..]
            .iter()
            .all(|h| &h.connect[0] == listen));
        let own = Placement {
            made: false,
            ..placement.clone()
        };
        assert_eq!(Loopback.deployment(&own).unwrap(), own.deployment);
        let conditioned = Placement {
            links: vec!["loss=5%".into()],
            ..placement
        };
        let err = Loopback.deployment(&conditioned).unwrap_err().to_string();
        assert!(
            err.contains("loss=5%") && err.contains("--net-hosts loopback"),
            "{err}"
        );
    }
}
