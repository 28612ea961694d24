//! `uavbs run --engine net`: every host of a deployment as a `uavbs node` process on this
//! machine, and their output merged into one run directory. Without a `[deployment]` it makes
//! one: a ground host and K air hosts, the vehicles in even blocks of consecutive ids.
//!
//! Where a host's process runs and how the hosts reach each other is a [`HostStarter`]'s
//! business: [`Loopback`] runs plain children talking TCP on 127.0.0.1; a starter that runs
//! each host in its own network namespace gives the deployment its addresses and wraps the
//! command (`ip netns exec NS …`). The launcher owns the processes either way: each in its own
//! process group, killed with the launcher (`PR_SET_PDEATHSIG`) and by the guard on every path
//! out, panics included.
//!
//! The merge feeds the shards' rows, tick by tick in vehicle order, into the same
//! [`Recorder`] the other engines write through, so telemetry.csv and summary.json are the
//! same contract (engine `net`); the messages are every host's ledger merged.
use super::node::{check_supported, DEFAULT_PATIENCE};
use super::rows::{RowsReader, ROWS_BIN};
use super::{NodeReport, NODE_JSON};
use crate::core::config::Config;
use crate::core::deployment::{Deployment, Host};
use crate::core::mission::MissionPlan;
use crate::engine::accounting::messages::Ledger;
use crate::fleet::processes::launcher::role_bin_dir;
use crate::fleet::run::{
    assemble_summary, io_error, prepare_run_dir, write_summary, RunError, RunFigures,
};
use crate::output::run_dir::Recorder;
use crate::output::summary::{Rejected, Summary};
use crate::roles::lockstep::TickSink;
use crate::roles::setup::epsilon_of;
use std::ffi::OsString;
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

/// Air hosts when neither `--hosts` nor a `[deployment]` says: one per vehicle of the paper's
/// six, and no more processes than that for a larger fleet.
pub const DEFAULT_AIR_HOSTS: usize = 6;
const POLL_INTERVAL: Duration = Duration::from_millis(10);
/// Lines of a failed host's log quoted in the error.
const LOG_TAIL_LINES: usize = 12;

/// How the hosts of a run on this machine are placed and started.
pub trait HostStarter {
    /// The deployment of a fleet of `vehicles` over `air_hosts` air hosts and a ground host,
    /// with the endpoints this starter's hosts reach each other on.
    fn deployment(&self, vehicles: usize, air_hosts: usize) -> Result<Deployment, RunError>;
    /// The command that runs `program` with `args` as host `host`.
    fn command(&self, host: &Host, program: &Path, args: &[OsString]) -> Command;
}

/// Every host a child process of the launcher, over TCP on 127.0.0.1.
#[derive(Debug, Clone, Copy, Default)]
pub struct Loopback;

impl HostStarter for Loopback {
    fn deployment(&self, vehicles: usize, air_hosts: usize) -> Result<Deployment, RunError> {
        let listener = std::net::TcpListener::bind("127.0.0.1:0")
            .map_err(|e| RunError::Runtime(format!("no free TCP port on 127.0.0.1: {e}")))?;
        let port = listener
            .local_addr()
            .map_err(|e| RunError::Runtime(format!("no free TCP port on 127.0.0.1: {e}")))?
            .port();
        // Released for the ground host to bind; another process taking it in between makes
        // the ground host fail with the address in its log.
        drop(listener);
        Ok(Deployment::on_one_machine(
            vehicles,
            air_hosts,
            &format!("tcp/127.0.0.1:{port}"),
        ))
    }

    fn command(&self, _host: &Host, program: &Path, args: &[OsString]) -> Command {
        let mut command = Command::new(program);
        command.args(args);
        command
    }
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
}

impl Default for NetLaunchOptions {
    fn default() -> Self {
        Self {
            air_hosts: None,
            patience: DEFAULT_PATIENCE,
            program: None,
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
    check_supported(config).map_err(|e| RunError::Runtime(e.to_string()))?;
    let plan = MissionPlan::from_config(config)?;
    let mut config = config.clone();
    let deployment = match (&config.deployment, options.air_hosts) {
        (Some(_), Some(k)) => {
            return Err(RunError::Runtime(format!(
                "--hosts {k} and the configuration's [deployment] both place the hosts: drop --hosts, or the [deployment] table"
            )))
        }
        (Some(deployment), None) => deployment.clone(),
        (None, air_hosts) => {
            let k = air_hosts.unwrap_or(DEFAULT_AIR_HOSTS.min(plan.vehicles));
            if k == 0 || k > plan.vehicles {
                return Err(RunError::Runtime(format!(
                    "--hosts {k}: give 1 to {} air hosts (at least one vehicle each)",
                    plan.vehicles
                )));
            }
            starter.deployment(plan.vehicles, k)?
        }
    };
    config.deployment = Some(deployment.clone());
    prepare_run_dir(&config, run_dir)?;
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
    let started = Instant::now();
    let run_id = crate::engine::ipc::new_run_id();
    let mut processes = Vec::with_capacity(deployment.hosts.len());
    for host in &deployment.hosts {
        processes.push(spawn_host(
            starter, host, &program, run_dir, &run_id, options,
        )?);
    }
    wait_for_hosts(&mut processes)?;
    drop(processes);
    let summary = merge_hosts(&config, &plan, &deployment, run_dir)?;
    write_summary(run_dir, &summary)?;
    Ok(NetRun {
        summary,
        deployment,
        launch_wall_time_s: started.elapsed().as_secs_f64(),
    })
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
) -> Result<HostProcess, RunError> {
    let logs = run_dir.join("logs");
    std::fs::create_dir_all(&logs).map_err(io_error(&logs))?;
    let log_path = logs.join(format!("{}.log", host.name));
    let log = std::fs::File::create(&log_path).map_err(io_error(&log_path))?;
    let err = log.try_clone().map_err(io_error(&log_path))?;
    let args: Vec<OsString> = vec![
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

/// Waits until every host has exited; the first that fails ends the others and is reported
/// with the end of its log. Each host bounds its own waits by its patience, so this ends.
fn wait_for_hosts(processes: &mut [HostProcess]) -> Result<(), RunError> {
    loop {
        let mut running = 0;
        for process in processes.iter_mut() {
            match process.poll() {
                None => running += 1,
                Some(status) if status.success() => {}
                Some(status) => {
                    let failed = host_failure(process, status);
                    for other in processes.iter_mut() {
                        other.kill();
                    }
                    return Err(failed);
                }
            }
        }
        if running == 0 {
            return Ok(());
        }
        std::thread::sleep(POLL_INTERVAL);
    }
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
/// recorder, tick by tick in vehicle order, and their ledgers, figures and assignments.
fn merge_hosts(
    config: &Config,
    plan: &MissionPlan,
    deployment: &Deployment,
    run_dir: &Path,
) -> Result<Summary, RunError> {
    let reports = deployment
        .hosts
        .iter()
        .map(|h| read_report(run_dir, &h.name))
        .collect::<Result<Vec<_>, _>>()?;
    let mut shards = Vec::new();
    for report in reports.iter().filter(|r| !r.vehicles.is_empty()) {
        let path = host_dir(run_dir, &report.host).join(ROWS_BIN);
        shards.push(RowsReader::open(&path).map_err(io_error(&path))?);
    }
    let mut recorder = Recorder::with_output(run_dir, epsilon_of(config), config.output)
        .map_err(io_error(run_dir))?;
    let mut rows = Vec::with_capacity(plan.vehicles);
    loop {
        rows.clear();
        let mut with_tick = 0;
        for shard in &mut shards {
            let more = shard
                .next_tick(&mut rows)
                .map_err(|e| RunError::Runtime(format!("merging the shards' rows: {e}")))?;
            with_tick += usize::from(more);
        }
        if with_tick == 0 {
            break;
        }
        if with_tick != shards.len() || rows.len() != plan.vehicles {
            return Err(RunError::Runtime(format!(
                "the shards' rows.bin end at different ticks (after {} ticks): a host was cut short; see logs/",
                recorder.ticks_recorded
            )));
        }
        rows.sort_by_key(|r| r.vehicle);
        recorder
            .on_tick(&rows)
            .map_err(|e| RunError::Runtime(e.to_string()))?;
    }
    let mut sent = Ledger::default();
    let (mut energy_j, mut distance_m) = (vec![0.0; plan.vehicles], vec![0.0; plan.vehicles]);
    let mut rejected = Rejected::default();
    let mut loop_wall_time_s: f64 = 0.0;
    let mut assignments = Vec::new();
    for report in &reports {
        sent.merge(&report.sent);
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
    Ok(assemble_summary(
        config,
        plan,
        RunFigures {
            engine: "net",
            mode: "lockstep",
            // As the ipc engine's: the flight (the slowest host's lockstep loop), not the
            // processes' start.
            wall_time_s: loop_wall_time_s,
            completed: recorder.ticks_recorded == plan.ticks,
            recorder: &recorder,
            assignments,
            energy_j,
            distance_m,
            ledger: &sent,
            latency_ns: None,
            rejected,
            links: None,
            // The hosts keep no per-message record yet: messages.csv is left out of net runs.
            message_log: None,
        },
    ))
}
