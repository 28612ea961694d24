//! The launcher: starts plant, coordinator and one vehicle process per UAV as its own direct
//! children, supervises them, forwards Ctrl-C, carries out kill/restart requests (from the
//! plant's fault schedule and from `uavbs fault`), and merges what the processes leave into one
//! run directory.
//!
//! A vehicle or the coordinator that dies does not stop the fleet (the plant flies on without
//! it); only the plant's end does. When the plant dies, every other process notices (a
//! dead-notifier event once the launcher has cleaned up the plant's node, or its own scan) and
//! exits; the launcher records when each one went in `fleet.json` and reports the plant's death
//! in `summary.json`. At start it removes what SIGKILLed fleets left behind
//! ([`sweep_dead_runs`]).
use super::files::{faults_path, read_faults, read_snapshot, FleetFile, ProcessExit};
use super::report::ProcessReport;
use super::{Channels, TimeMode, CONTROL, CONTROL_DONE};
use crate::core::config::Config;
use crate::engine::accounting::latency::LatencyRecorder;
use crate::engine::accounting::messages::Ledger;
use crate::engine::faults::FaultRecord;
use crate::engine::faults::Who;
use crate::engine::ipc::{
    monotonic_ns, new_run_id, Endpoint, Receiver, RunScope, Sender, WaitMode,
};
use crate::fleet::run::{io_error, prepare_run_dir, write_summary, RunError};
use crate::output::run_dir::SUMMARY_JSON;
use crate::output::summary::Summary;
use crate::roles::messages::{
    ControlMsg, Header, CONTROL_COORDINATOR, CONTROL_EXITED, CONTROL_KILL, CONTROL_PLANT,
    CONTROL_RESTART, CONTROL_VEHICLE, LAUNCHER_ID, PROTOCOL_VERSION,
};
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant, SystemTime};

/// How long children get to exit by themselves after the run ends or after SIGTERM.
const GRACE: Duration = Duration::from_secs(5);
const SUPERVISE_INTERVAL: Duration = Duration::from_millis(20);
/// Leftovers of a run are swept only once its newest file is this old (a fleet being started
/// or torn down right now is never touched).
const SWEEP_MIN_AGE: Duration = Duration::from_secs(5);

/// Set by SIGINT/SIGTERM until the launcher's own iceoryx2 node takes the signals over.
static INTERRUPTED: std::sync::LazyLock<std::sync::Arc<AtomicBool>> =
    std::sync::LazyLock::new(|| std::sync::Arc::new(AtomicBool::new(false)));

#[derive(Debug, Clone)]
pub struct LaunchOptions {
    pub mode: TimeMode,
    pub wait: WaitMode,
    /// Folder holding uavbs-plant, uavbs-coordinator and uavbs-vehicle. Default: the folder of
    /// the running executable, or $UAVBS_BIN_DIR.
    pub bin_dir: Option<PathBuf>,
}

/// One child process, killed (SIGKILL) when dropped if still running, so that no path out of
/// the launcher, panics included, leaves orphans.
struct RoleProcess {
    name: String,
    child: Child,
    status: Option<ExitStatus>,
    /// The launcher ended it (fault action or final stop): not worth a warning.
    expected: bool,
    /// Its exit has been recorded.
    recorded: bool,
}

impl RoleProcess {
    fn poll(&mut self) -> Option<ExitStatus> {
        if self.status.is_none() {
            self.status = self.child.try_wait().ok().flatten();
        }
        self.status
    }

    fn signal(&self, signal: libc::c_int) {
        if self.status.is_none() {
            // SAFETY: kill(2) on our own child's pid; an already-reaped pid only yields ESRCH.
            unsafe { libc::kill(self.child.id() as libc::pid_t, signal) };
        }
    }

    /// SIGKILL and reap.
    fn kill_now(&mut self) {
        self.expected = true;
        if self.poll().is_none() {
            let _ = self.child.kill();
            self.status = self.child.wait().ok();
        }
    }
}

impl Drop for RoleProcess {
    fn drop(&mut self) {
        if self.poll().is_none() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

pub fn role_bin_dir(explicit: Option<&Path>) -> Result<PathBuf, RunError> {
    if let Some(dir) = explicit {
        return Ok(dir.to_path_buf());
    }
    if let Some(dir) = std::env::var_os("UAVBS_BIN_DIR") {
        return Ok(PathBuf::from(dir));
    }
    let exe = std::env::current_exe()
        .map_err(|e| RunError::Runtime(format!("cannot locate the running executable: {e}")))?;
    Ok(exe.parent().map(Path::to_path_buf).unwrap_or_default())
}

fn status_text(status: ExitStatus) -> String {
    match (status.code(), status.signal()) {
        (Some(code), _) => format!("exit {code}"),
        (None, Some(signal)) => format!("signal {signal}"),
        _ => status.to_string(),
    }
}

/// Everything the launcher needs to start (and restart) the processes of one fleet.
struct Spawner {
    bin_dir: PathBuf,
    logs: PathBuf,
    common: Vec<String>,
    plant_args: Vec<String>,
}

impl Spawner {
    fn binary(who: Who) -> &'static str {
        match who {
            Who::Vehicle(_) => "uavbs-vehicle",
            Who::Coordinator => "uavbs-coordinator",
            Who::Plant => "uavbs-plant",
        }
    }

    /// Starts `who`; a restarted process appends to the log of its predecessor.
    fn spawn(&self, who: Who, restarted: bool) -> Result<RoleProcess, RunError> {
        let name = who.process_name();
        let path = self.bin_dir.join(Self::binary(who));
        if !path.exists() {
            return Err(RunError::Runtime(format!(
                "{} not found: build it with `cargo build --release` (it sits next to `uavbs`), or set UAVBS_BIN_DIR",
                path.display()
            )));
        }
        let mut args = match who {
            Who::Plant => self.plant_args.clone(),
            _ => self.common.clone(),
        };
        if let Who::Vehicle(id) = who {
            args.extend(["--id".to_string(), id.to_string()]);
        }
        if restarted {
            args.push("--restarted".into());
        }
        let log_path = self.logs.join(format!("{name}.log"));
        let log = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .truncate(false)
            .open(&log_path)
            .map_err(io_error(&log_path))?;
        let err = log.try_clone().map_err(io_error(&log_path))?;
        let mut command = Command::new(&path);
        command
            .args(&args)
            .stdin(Stdio::null())
            .stdout(log)
            .stderr(err)
            // Its own process group: the terminal's signals reach the launcher, which forwards
            // them (SIGTERM, then SIGKILL after the grace period).
            .process_group(0);
        // A role dies with its launcher: SIGTERM, so that it ends its run cleanly (the plant
        // writes its report, from which `uavbs report` finishes the summary).
        crate::fleet::child::die_with_launcher(&mut command, libc::SIGTERM);
        let child = command
            .spawn()
            .map_err(|e| RunError::Runtime(format!("cannot start {}: {e}", path.display())))?;
        Ok(RoleProcess {
            name,
            child,
            status: None,
            expected: false,
            recorded: false,
        })
    }
}

/// Runs a fleet as processes and writes the run directory (same contract as the in-process
/// engine, plus `logs/`, `processes/` and `fleet.json`).
pub fn run_ipc(
    config: &Config,
    run_dir: &Path,
    options: &LaunchOptions,
) -> Result<Summary, RunError> {
    crate::fleet::run::refuse_host_faults(config, "ipc")?;
    if let Some(why) = config.links.process_engine_problem(&config.strategy) {
        return Err(RunError::Runtime(why));
    }
    // Every file and directory of the run is the fleet user's only (the role processes inherit
    // the mask): another user can neither write a file of it nor look into its directories.
    // SAFETY: umask(2) cannot fail; it only changes this process's file-creation mask.
    unsafe { libc::umask(libc::umask(0o077) | 0o077) };
    prepare_run_dir(config, run_dir)?;
    let run_dir = run_dir.canonicalize().map_err(io_error(run_dir))?;
    std::fs::set_permissions(
        &run_dir,
        std::os::unix::fs::PermissionsExt::from_mode(0o700),
    )
    .map_err(io_error(&run_dir))?;
    let logs = run_dir.join("logs");
    std::fs::create_dir_all(&logs).map_err(io_error(&logs))?;
    // A reused run directory must not resume an older run's coordinator or faults.
    let _ = std::fs::remove_file(super::files::snapshot_path(&run_dir));
    let _ = std::fs::remove_file(faults_path(&run_dir));
    let bin_dir = role_bin_dir(options.bin_dir.as_deref())?;
    let vehicles = crate::core::mission::MissionPlan::from_config(config)?.vehicles;
    let swept = sweep_dead_runs();
    if swept > 0 {
        tracing::info!(
            swept,
            "removed the iceoryx2 leftovers of fleets that were killed"
        );
    }
    let run_id = new_run_id();
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, std::sync::Arc::clone(&INTERRUPTED))
            .map_err(|e| RunError::Runtime(format!("cannot handle signal {signal}: {e}")))?;
    }
    let scope = RunScope::new(&run_id).map_err(|e| RunError::Runtime(e.to_string()))?;
    let ipc = |e: crate::engine::ipc::IpcError| RunError::Runtime(e.to_string());
    // The launcher's own node: the control channels, and dead-node cleanup when a child dies.
    // (From here on iceoryx2's signal handler reports SIGINT/SIGTERM.)
    let endpoint = Endpoint::new(&scope, "launcher").map_err(ipc)?;
    let requests = endpoint
        .subscriber::<ControlMsg>(CONTROL, Channels::control())
        .map_err(ipc)?;
    let reports = endpoint
        .publisher::<ControlMsg>(CONTROL_DONE, Channels::control_reports())
        .map_err(ipc)?;
    let mut common = vec![
        "--run-id".to_string(),
        run_id.clone(),
        "--run-dir".to_string(),
        run_dir.display().to_string(),
    ];
    common.extend([
        "--wait".to_string(),
        match options.wait {
            WaitMode::Event => "event",
            WaitMode::Spin => "spin",
        }
        .to_string(),
    ]);
    let mut plant_args = common.clone();
    match options.mode {
        TimeMode::Lockstep => plant_args.extend(["--mode".to_string(), "lockstep".to_string()]),
        TimeMode::Realtime { speed } => plant_args.extend([
            "--mode".into(),
            "realtime".into(),
            "--speed".into(),
            speed.to_string(),
        ]),
    }
    let mut spawner = Spawner {
        bin_dir,
        logs,
        common,
        plant_args,
    };
    let started = Instant::now();
    let mut children = vec![spawner.spawn(Who::Coordinator, false)?];
    for id in 0..vehicles {
        children.push(spawner.spawn(Who::Vehicle(id as u32), false)?);
    }
    // The plant judges its peers by these processes, not by the names of their nodes.
    let pids: Vec<String> = children.iter().map(|c| c.child.id().to_string()).collect();
    spawner
        .plant_args
        .extend(["--fleet-pids".to_string(), pids.join(",")]);
    children.push(spawner.spawn(Who::Plant, false)?);
    let mut supervisor = Supervisor {
        children,
        endpoint,
        requests,
        reports,
        spawner,
        vehicles,
        started,
        run_dir: run_dir.clone(),
        fleet: FleetFile {
            run_id: run_id.clone(),
            launcher_pid: std::process::id(),
            vehicles,
            ..Default::default()
        },
        report_seq: 0,
    };
    supervisor.save_fleet();
    let plan = crate::core::mission::MissionPlan::from_config(config)?;
    let progress =
        crate::output::progress::TelemetryProgress::watch(&run_dir, plan.ticks as f64 * plan.dt_s);
    let outcome = supervisor.supervise();
    drop(progress);
    supervisor.fleet.finished = true;
    supervisor.save_fleet();
    let Supervisor {
        children,
        endpoint,
        requests,
        reports,
        ..
    } = supervisor;
    drop(children);
    drop((requests, reports, endpoint));
    // The processes are gone; remove anything of this run that a killed one left in /tmp.
    let _ = scope.remove_leftovers();
    if let Err(RunError::Runtime(why)) = &outcome {
        if why.starts_with("interrupted") {
            let mut summary =
                unfinished_summary(&run_dir, &run_id, vehicles, started.elapsed().as_secs_f64());
            if let Some(summary) = summary.as_mut() {
                summary.note = Some(
                    "the run was interrupted; finished by the launcher from processes/*.json"
                        .into(),
                );
                write_summary(&run_dir, summary)?;
            }
        }
    }
    outcome?;
    let summary = merge_reports(&run_dir, &run_id, vehicles, started.elapsed().as_secs_f64())?;
    write_summary(&run_dir, &summary)?;
    Ok(summary)
}

struct Supervisor {
    children: Vec<RoleProcess>,
    endpoint: Endpoint,
    requests: Receiver<ControlMsg>,
    reports: Sender<ControlMsg>,
    spawner: Spawner,
    vehicles: usize,
    started: Instant,
    run_dir: PathBuf,
    fleet: FleetFile,
    report_seq: u64,
}

impl Supervisor {
    fn save_fleet(&mut self) {
        self.fleet.processes = self
            .children
            .iter_mut()
            .filter_map(|c| c.poll().is_none().then(|| (c.name.clone(), c.child.id())))
            .collect();
        if let Err(e) = self.fleet.write(&self.run_dir) {
            tracing::warn!(error = %e, "cannot write fleet.json");
        }
    }

    fn interrupted(&self) -> bool {
        INTERRUPTED.load(Ordering::SeqCst) || self.endpoint.termination_requested()
    }

    fn index_of(&self, who: Who) -> Option<usize> {
        let name = who.process_name();
        self.children.iter().position(|c| c.name == name)
    }

    /// Records the exits not recorded yet; returns the plant's status if it ended.
    fn record_exits(&mut self) -> Option<ExitStatus> {
        let mut changed = false;
        let mut killed = false;
        let mut plant = None;
        let mut died = Vec::new();
        for c in &mut self.children {
            let Some(status) = c.poll() else { continue };
            if c.name == "plant" {
                plant = Some(status);
            }
            if c.recorded {
                continue;
            }
            c.recorded = true;
            changed = true;
            killed |= !status.success();
            self.fleet.exits.push(ProcessExit {
                name: c.name.clone(),
                pid: c.child.id(),
                at_ms: self.started.elapsed().as_secs_f64() * 1e3,
                status: status_text(status),
                expected: c.expected,
            });
            if !c.expected && c.name != "plant" && !status.success() {
                tracing::warn!(process = %c.name, status = %status_text(status), "a process ended by itself; the fleet flies on");
                died.push(c.name.clone());
            }
        }
        for name in died {
            if let Some(who) = Who::from_process_name(&name) {
                self.report(0, CONTROL_EXITED, who, ControlMsg::DONE, 0);
            }
        }
        if killed {
            // Release the dead nodes' ports now, and wake their peers' dead-notifier listeners.
            // Only for deaths: a process that exits by itself drops its node, and a scan per
            // exit (≈77 ms with 500 nodes) made a 500-vehicle fleet take 30 s to shut down.
            let _ = self.endpoint.scan_peers();
        }
        if changed {
            self.save_fleet();
        }
        plant
    }

    /// Publishes the outcome of an action (to its requester and to the plant).
    /// `at_ns`: when the action took effect (a kill: just before SIGKILL; a restart: just
    /// before the spawn).
    fn report_at(&mut self, nonce: u64, action: u32, who: Who, status: u32, pid: u32, at_ns: u64) {
        let (target, id) = match who {
            Who::Vehicle(id) => (CONTROL_VEHICLE, id),
            Who::Coordinator => (CONTROL_COORDINATOR, 0),
            Who::Plant => (CONTROL_PLANT, 0),
        };
        let mut msg = ControlMsg {
            header: Header::new(LAUNCHER_ID, self.report_seq, 0),
            nonce,
            action,
            target,
            id,
            status,
            done_ns: at_ns,
            pid,
            _reserved: 0,
        };
        msg.header.send_ns = monotonic_ns();
        self.report_seq += 1;
        if let Err(e) = self.reports.send(&msg) {
            tracing::warn!(error = %e, "cannot report a control action");
        }
    }

    fn report(&mut self, nonce: u64, action: u32, who: Who, status: u32, pid: u32) {
        self.report_at(nonce, action, who, status, pid, monotonic_ns());
    }

    fn handle(&mut self, request: ControlMsg) {
        let who = match request.target {
            CONTROL_VEHICLE if (request.id as usize) < self.vehicles => {
                Some(Who::Vehicle(request.id))
            }
            CONTROL_COORDINATOR => Some(Who::Coordinator),
            CONTROL_PLANT => Some(Who::Plant),
            _ => None,
        };
        let valid = request.header.version == PROTOCOL_VERSION
            && matches!(request.action, CONTROL_KILL | CONTROL_RESTART);
        let Some(who) = who.filter(|_| valid) else {
            tracing::warn!(?request, "refused an invalid control request");
            self.report(
                request.nonce,
                request.action,
                Who::Plant,
                ControlMsg::INVALID,
                0,
            );
            return;
        };
        let index = self.index_of(who);
        let running = index.is_some_and(|i| self.children[i].poll().is_none());
        match request.action {
            CONTROL_KILL if !running => {
                self.report(request.nonce, CONTROL_KILL, who, ControlMsg::NOT_RUNNING, 0)
            }
            CONTROL_KILL => {
                let i = index.expect("running implies known");
                let pid = self.children[i].child.id();
                tracing::info!(process = %who.process_name(), pid, "killing (SIGKILL) on request");
                let at = monotonic_ns();
                self.children[i].kill_now();
                self.report_at(request.nonce, CONTROL_KILL, who, ControlMsg::DONE, pid, at);
                self.record_exits();
            }
            CONTROL_RESTART if running => self.report(
                request.nonce,
                CONTROL_RESTART,
                who,
                ControlMsg::STILL_RUNNING,
                0,
            ),
            CONTROL_RESTART if who == Who::Plant => {
                self.report(request.nonce, CONTROL_RESTART, who, ControlMsg::INVALID, 0)
            }
            _ => match (monotonic_ns(), self.spawner.spawn(who, true)) {
                (at, Ok(process)) => {
                    let pid = process.child.id();
                    tracing::info!(process = %who.process_name(), pid, "restarted on request");
                    match index {
                        Some(i) => self.children[i] = process,
                        None => self.children.push(process),
                    }
                    self.report_at(
                        request.nonce,
                        CONTROL_RESTART,
                        who,
                        ControlMsg::DONE,
                        pid,
                        at,
                    );
                    self.save_fleet();
                }
                (_, Err(e)) => {
                    tracing::error!(error = %e, "restart failed");
                    self.report(
                        request.nonce,
                        CONTROL_RESTART,
                        who,
                        ControlMsg::SPAWN_FAILED,
                        0,
                    );
                }
            },
        }
    }

    /// Waits for the plant to finish, then for the rest; stops everything on Ctrl-C.
    fn supervise(&mut self) -> Result<(), RunError> {
        loop {
            if self.interrupted() {
                stop_all(&mut self.children);
                self.record_exits();
                return Err(RunError::Runtime(
                    "interrupted: the fleet was stopped (logs/ has each process's log)".into(),
                ));
            }
            let _ = self
                .endpoint
                .wait_any(&[&self.requests], SUPERVISE_INTERVAL);
            let mut requests = Vec::new();
            let _ = self.requests.drain(|r| requests.push(r));
            for r in requests {
                self.handle(r);
            }
            if let Some(status) = self.record_exits() {
                return self.after_plant(status);
            }
            // Bad input (exit code 2) cannot get better by waiting: stop at once.
            if let Some(name) = self
                .children
                .iter_mut()
                .find_map(|c| (c.poll().and_then(|s| s.code()) == Some(2)).then(|| c.name.clone()))
            {
                stop_all(&mut self.children);
                self.record_exits();
                return Err(RunError::Runtime(format!(
                    "{name} refused its input (exit code 2); see logs/{name}.log"
                )));
            }
        }
    }

    /// The plant ended: the others exit by themselves (end-of-run message, or they notice the
    /// plant's death); whatever still runs after the grace period is stopped.
    fn after_plant(&mut self, status: ExitStatus) -> Result<(), RunError> {
        let plant_gone_ms = self
            .fleet
            .exits
            .iter()
            .rev()
            .find(|e| e.name == "plant")
            .map_or(self.started.elapsed().as_secs_f64() * 1e3, |e| e.at_ms);
        let deadline = Instant::now() + GRACE;
        while Instant::now() < deadline && self.children.iter_mut().any(|c| c.poll().is_none()) {
            std::thread::sleep(SUPERVISE_INTERVAL);
            self.record_exits();
        }
        let stragglers: Vec<String> = self
            .children
            .iter_mut()
            .filter_map(|c| c.poll().is_none().then(|| c.name.clone()))
            .collect();
        stop_all(&mut self.children);
        self.record_exits();
        if status.success() {
            let failed: Vec<String> = self
                .fleet
                .exits
                .iter()
                .filter(|e| !e.expected && e.status != "exit 0" && e.name != "plant")
                .map(|e| format!("{} ({})", e.name, e.status))
                .collect();
            if !failed.is_empty() {
                tracing::warn!(
                    ?failed,
                    "processes ended abnormally during the run (the fleet flew on)"
                );
            }
            return Ok(());
        }
        // The plant died: how long the others took to notice, as this launcher measured it.
        let others: Vec<&ProcessExit> = self
            .fleet
            .exits
            .iter()
            .filter(|e| e.at_ms >= plant_gone_ms && e.name != "plant" && !e.expected)
            .collect();
        let slowest_ms = others
            .iter()
            .map(|e| e.at_ms - plant_gone_ms)
            .fold(0.0, f64::max);
        let killed = self
            .fleet
            .exits
            .iter()
            .any(|e| e.name == "plant" && e.expected);
        let record = FaultRecord {
            t_s: last_sim_time(&self.run_dir),
            kind: if killed { "kill" } else { "died" }.into(),
            target: "plant".into(),
            id: None,
            detected_after_ms: Some(slowest_ms),
            recovered_after_s: None,
            detail: format!(
                "{} other process(es) exited by themselves within {:.0} ms of the plant's end{}",
                others.len(),
                slowest_ms,
                if stragglers.is_empty() {
                    String::new()
                } else {
                    format!("; stopped by the launcher: {stragglers:?}")
                }
            ),
        };
        record_plant_death(
            &self.run_dir,
            &self.fleet.run_id,
            self.vehicles,
            self.started.elapsed().as_secs_f64(),
            record.clone(),
        );
        Err(RunError::Runtime(format!(
            "the plant died ({}); {} (telemetry.csv holds every completed tick; summary.json says completed: false)",
            status_text(status),
            record.detail
        )))
    }
}

/// SIGTERM, a grace period, then SIGKILL for whatever still runs.
fn stop_all(children: &mut [RoleProcess]) {
    for c in children.iter_mut() {
        if c.poll().is_none() {
            c.expected = true;
            c.signal(libc::SIGTERM);
        }
    }
    let deadline = Instant::now() + GRACE;
    while Instant::now() < deadline && children.iter_mut().any(|c| c.poll().is_none()) {
        std::thread::sleep(SUPERVISE_INTERVAL);
    }
    for c in children.iter_mut() {
        if c.poll().is_none() {
            c.signal(libc::SIGKILL);
            c.status = c.child.wait().ok();
        }
    }
}

/// Simulated time of the last tick in telemetry.csv (0 if none).
fn last_sim_time(run_dir: &Path) -> f64 {
    let Ok(text) = std::fs::read_to_string(run_dir.join(crate::output::run_dir::TELEMETRY_CSV))
    else {
        return 0.0;
    };
    text.lines()
        .rev()
        .find_map(|l| l.split(',').next()?.parse::<f64>().ok())
        .unwrap_or(0.0)
}

/// Adds the plant's death (and the faults the plant had logged) to the summary of what was
/// flown ([`unfinished_summary`]).
fn record_plant_death(
    run_dir: &Path,
    run_id: &str,
    vehicles: usize,
    wall_time_s: f64,
    record: FaultRecord,
) {
    let Some(mut summary) = unfinished_summary(run_dir, run_id, vehicles, wall_time_s) else {
        tracing::warn!("no summary.json to record the plant's death in");
        return;
    };
    if summary.faults.is_empty() {
        summary.faults = read_faults(run_dir);
    }
    summary.faults.push(record);
    if let Err(e) = crate::output::atomic::write_atomically(
        &run_dir.join(SUMMARY_JSON),
        summary.to_json().as_bytes(),
    ) {
        tracing::warn!(error = %e, "cannot update summary.json");
    }
}

/// The summary of a run that did not end normally (`completed: false`): the processes'
/// reports merged when the plant left one (it does when it ends by a signal it can handle or an
/// error), otherwise the summary.json the plant wrote at the start with the ticks telemetry.csv
/// holds (rows / vehicles) and the plant's fault log. None without a summary.json.
fn unfinished_summary(
    run_dir: &Path,
    run_id: &str,
    vehicles: usize,
    wall_time_s: f64,
) -> Option<Summary> {
    if let Ok(mut summary) = merge_reports(run_dir, run_id, vehicles, wall_time_s) {
        summary.completed = false;
        return Some(summary);
    }
    let text = std::fs::read_to_string(run_dir.join(SUMMARY_JSON)).ok()?;
    let mut summary = serde_json::from_str::<Summary>(&text).ok()?;
    summary.completed = false;
    summary.ticks = telemetry_rows(run_dir) / vehicles.max(1) as u64;
    summary.sim_time_s = summary.ticks as f64 * summary.dt_s;
    summary.faults = read_faults(run_dir);
    Some(summary)
}

/// Data rows of telemetry.csv (0 if none).
fn telemetry_rows(run_dir: &Path) -> u64 {
    use std::io::BufRead;
    let Ok(file) = std::fs::File::open(run_dir.join(crate::output::run_dir::TELEMETRY_CSV)) else {
        return 0;
    };
    let lines = std::io::BufReader::new(file).lines();
    // A row cut off by the kill has no line end and is not counted by the report either.
    (lines.map_while(Result::ok).count() as u64).saturating_sub(1)
}

/// What finishing the summary of a run directory did.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Finished {
    /// The summary was complete, or its launcher finished (or still runs): nothing to do.
    Nothing,
    /// summary.json was finished from the processes' reports after its launcher died.
    Finished { ticks: u64 },
}

/// Finishes the summary.json of a process fleet whose launcher died (SIGKILL) before it could
/// merge the processes' reports: `completed: false`, the ticks flown, and a note saying how it
/// was made. `uavbs report` calls it first.
pub fn finish_after_launcher_death(run_dir: &Path) -> Result<Finished, RunError> {
    let Ok(fleet) = FleetFile::read(run_dir) else {
        return Ok(Finished::Nothing);
    };
    let launcher_alive = std::fs::read_to_string(format!("/proc/{}/stat", fleet.launcher_pid))
        .is_ok_and(|stat| {
            stat.rsplit_once(") ")
                .is_some_and(|(_, rest)| !rest.starts_with('Z'))
        });
    let complete = std::fs::read_to_string(run_dir.join(SUMMARY_JSON))
        .ok()
        .and_then(|t| serde_json::from_str::<Summary>(&t).ok())
        .is_some_and(|s| s.completed || s.note.is_some());
    if fleet.finished || launcher_alive || complete {
        return Ok(Finished::Nothing);
    }
    let Some(mut summary) = unfinished_summary(run_dir, &fleet.run_id, fleet.vehicles, 0.0) else {
        return Ok(Finished::Nothing);
    };
    summary.note = Some(format!(
        "finished by `uavbs report` from processes/*.json after the launcher (pid {}) died",
        fleet.launcher_pid
    ));
    write_summary(run_dir, &summary)?;
    Ok(Finished::Finished {
        ticks: summary.ticks,
    })
}

fn merge_reports(
    run_dir: &Path,
    run_id: &str,
    vehicles: usize,
    wall_time_s: f64,
) -> Result<Summary, RunError> {
    let read = |role: &str| ProcessReport::read(run_dir, role);
    let plant =
        read("plant").map_err(|e| RunError::Runtime(format!("plant left no report ({e})")))?;
    let mut summary = plant
        .summary
        .clone()
        .ok_or_else(|| RunError::Runtime("the plant's report has no summary".into()))?;
    let mut sent = Ledger::default();
    let mut latency = LatencyRecorder::default();
    let mut reports = vec![plant];
    // A killed process leaves no report (a restarted one leaves its own).
    let coordinator = read("coordinator").ok();
    summary.assignments = match &coordinator {
        Some(c) => c.assignments.clone(),
        None => read_snapshot(run_dir, run_id)
            .ok()
            .flatten()
            .map(|s| s.assignments)
            .unwrap_or_default(),
    };
    reports.extend(coordinator);
    let mut missing = Vec::new();
    for id in 0..vehicles {
        match read(&format!("vehicle-{id}")) {
            Ok(r) => reports.push(r),
            Err(_) => missing.push(id),
        }
    }
    if !missing.is_empty() {
        tracing::info!(
            ?missing,
            "vehicles without a report (killed and not restarted): their messages are not counted"
        );
    }
    for r in &reports {
        sent.merge(&r.sent);
        latency.merge(&r.latency);
        summary.rejected.virtual_point_updates += r.rejected_updates;
        summary.deadline_misses += r.deadline_misses;
        summary.peer_losses.extend(r.peer_losses.iter().cloned());
    }
    crate::fleet::run::sort_peer_losses(&mut summary.peer_losses);
    summary.messages = sent.summary(vehicles, summary.sim_time_s);
    summary.message_rate = sent.rate().series(summary.sim_time_s);
    summary.message_rate_bin_s = Some(sent.rate().bin_s);
    if let Ok(config) = super::read_run_config(run_dir) {
        if !config.links.is_ideal() {
            summary.links = Some(crate::core::link::LinksSummary::of(
                &config.links,
                reports.iter().map(|r| &r.links),
                reports.iter().map(|r| r.links_out_of_order).sum(),
                summary.sim_time_s,
            ));
        }
    }
    summary.latency_ns = Some(latency.summary());
    summary.latency_histogram_ns = latency.histogram();
    summary.message_log = merge_message_logs(run_dir, &reports, summary.dt_s)?;
    tracing::info!(
        wall_time_s,
        "fleet finished (the summary's wall time is the plant's run loop)"
    );
    Ok(summary)
}

/// Merges the processes' `processes/ROLE.messages.csv` into messages.csv, in time order and at
/// most `output.messages_max_rows` rows; None when the run keeps no message log.
fn merge_message_logs(
    run_dir: &Path,
    reports: &[ProcessReport],
    dt_s: f64,
) -> Result<Option<crate::engine::accounting::message_log::MessageLogSummary>, RunError> {
    let max_rows = super::read_run_config(run_dir)
        .map(|c| c.output.messages_max_rows)
        .unwrap_or(crate::engine::accounting::message_log::DEFAULT_MAX_ROWS);
    if max_rows == 0 {
        return Ok(None);
    }
    let mut merged = crate::engine::accounting::message_log::MessageLog::new(max_rows);
    for r in reports {
        let path = super::report::messages_path(run_dir, &r.role);
        match crate::output::messages::read_messages(&path, dt_s, max_rows) {
            Ok(log) => merged.merge(log),
            // The plant receives no coordination messages; a process of an older build
            // wrote none.
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(e) => return Err(io_error(&path)(e)),
        }
    }
    let path = run_dir.join(crate::output::run_dir::MESSAGES_CSV);
    crate::output::messages::write_messages(&path, &mut merged, dt_s).map_err(io_error(&path))?;
    Ok(Some(merged.summary()))
}

/// Removes what SIGKILLed fleets left in `/dev/shm` and under the private iceoryx2 root: every run
/// whose id has the launcher's format ([`new_run_id`]), none of whose iceoryx2 nodes is alive,
/// and whose newest file is older than a few seconds. Returns how many runs it swept. Runs
/// with ids chosen by hand are never touched (their prefix could be shared with another run).
pub fn sweep_dead_runs() -> usize {
    let root = crate::engine::ipc::private_root();
    let mut newest: std::collections::BTreeMap<String, SystemTime> = Default::default();
    for dir in [
        PathBuf::from("/dev/shm"),
        root.clone(),
        root.join("nodes"),
        root.join("services"),
    ] {
        let Ok(entries) = std::fs::read_dir(&dir) else {
            continue;
        };
        for entry in entries.flatten() {
            let name = entry.file_name().to_string_lossy().into_owned();
            let Some(id) = name
                .strip_prefix("uavbs_")
                .and_then(|rest| rest.split('_').next())
            else {
                continue;
            };
            if !looks_generated(id) {
                continue;
            }
            let modified = entry
                .metadata()
                .and_then(|m| m.modified())
                .unwrap_or_else(|_| SystemTime::now());
            let slot = newest
                .entry(id.to_string())
                .or_insert(SystemTime::UNIX_EPOCH);
            *slot = (*slot).max(modified);
        }
    }
    let mut swept = 0;
    for (id, modified) in newest {
        if modified.elapsed().unwrap_or_default() < SWEEP_MIN_AGE {
            continue;
        }
        let Ok(scope) = RunScope::new(&id) else {
            continue;
        };
        if run_is_dead(&scope) && scope.remove_leftovers().is_ok() {
            swept += 1;
        }
    }
    swept
}

/// True when no node of the run is alive (cleaning up the dead ones' resources on the way).
fn run_is_dead(scope: &RunScope) -> bool {
    use iceoryx2::prelude::*;
    let Ok(config) = scope.iceoryx_config() else {
        return false;
    };
    let mut alive = false;
    let listed = Node::<ipc::Service>::list(&config, |state| {
        match state {
            NodeState::Dead(view) => {
                let _ = view.try_remove_stale_resources();
            }
            // Alive, half-created, or another user's: leave the run alone.
            _ => alive = true,
        }
        CallbackProgression::Continue
    });
    listed.is_ok() && !alive
}

/// `{base36}-{base36}-{base36}`, the shape of [`new_run_id`].
fn looks_generated(id: &str) -> bool {
    let parts: Vec<&str> = id.split('-').collect();
    parts.len() == 3
        && parts.iter().all(|p| {
            !p.is_empty()
                && p.chars()
                    .all(|c| c.is_ascii_digit() || c.is_ascii_lowercase())
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_launcher_made_run_ids_are_swept() {
        assert!(looks_generated(&new_run_id()));
        for id in ["my_run", "a-b", "A-b-c", "a-b-c-d", "a--b", "run.1-2-3"] {
            assert!(!looks_generated(id), "{id}");
        }
    }
}
