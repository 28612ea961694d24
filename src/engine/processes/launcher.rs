//! The launcher: starts plant, coordinator and one vehicle process per UAV as its own direct
//! children, supervises them, forwards Ctrl-C, and merges what they leave into one run directory.
use super::report::ProcessReport;
use super::TimeMode;
use crate::core::config::Config;
use crate::engine::ipc::{new_run_id, RunScope, WaitMode};
use crate::engine::run::{io_error, prepare_run_dir, write_summary, RunError};
use crate::output::latency::LatencyRecorder;
use crate::output::messages::Ledger;
use crate::output::summary::Summary;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// How long children get to exit by themselves after the run ends or after SIGTERM.
const GRACE: Duration = Duration::from_secs(5);
const SUPERVISE_INTERVAL: Duration = Duration::from_millis(20);

static INTERRUPTED: AtomicBool = AtomicBool::new(false);

extern "C" fn on_interrupt(_signal: libc::c_int) {
    INTERRUPTED.store(true, Ordering::SeqCst);
}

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

fn spawn(
    bin_dir: &Path,
    binary: &str,
    name: &str,
    args: &[String],
    logs: &Path,
) -> Result<RoleProcess, RunError> {
    let path = bin_dir.join(binary);
    if !path.exists() {
        return Err(RunError::Runtime(format!(
            "{} not found: build it with `cargo build --release` (it sits next to `uavbs`), or set UAVBS_BIN_DIR",
            path.display()
        )));
    }
    let log_path = logs.join(format!("{name}.log"));
    let log = std::fs::File::create(&log_path).map_err(io_error(&log_path))?;
    let err = log.try_clone().map_err(io_error(&log_path))?;
    let child = Command::new(&path)
        .args(args)
        .stdin(Stdio::null())
        .stdout(log)
        .stderr(err)
        .spawn()
        .map_err(|e| RunError::Runtime(format!("cannot start {}: {e}", path.display())))?;
    Ok(RoleProcess {
        name: name.to_string(),
        child,
        status: None,
    })
}

/// Runs a fleet as processes and writes the run directory (same contract as the in-process
/// engine, plus `logs/` and `processes/`).
pub fn run_ipc(
    config: &Config,
    run_dir: &Path,
    options: &LaunchOptions,
) -> Result<Summary, RunError> {
    prepare_run_dir(config, run_dir)?;
    let run_dir = run_dir.canonicalize().map_err(io_error(run_dir))?;
    let logs = run_dir.join("logs");
    std::fs::create_dir_all(&logs).map_err(io_error(&logs))?;
    let bin_dir = role_bin_dir(options.bin_dir.as_deref())?;
    let vehicles = crate::core::mission::MissionPlan::from_config(config)?.vehicles;
    let run_id = new_run_id();
    // SAFETY: installing a handler that only stores to an atomic is async-signal-safe.
    unsafe {
        libc::signal(
            libc::SIGINT,
            on_interrupt as *const () as libc::sighandler_t,
        );
        libc::signal(
            libc::SIGTERM,
            on_interrupt as *const () as libc::sighandler_t,
        );
    }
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
    let started = Instant::now();
    let mut children = vec![spawn(
        &bin_dir,
        "uavbs-coordinator",
        "coordinator",
        &common,
        &logs,
    )?];
    for id in 0..vehicles {
        let mut args = common.clone();
        args.extend(["--id".to_string(), id.to_string()]);
        children.push(spawn(
            &bin_dir,
            "uavbs-vehicle",
            &format!("vehicle-{id}"),
            &args,
            &logs,
        )?);
    }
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
    children.push(spawn(&bin_dir, "uavbs-plant", "plant", &plant_args, &logs)?);
    let outcome = supervise(&mut children);
    drop(children);
    // The processes are gone; remove anything of this run that a killed one left in /tmp.
    if let Ok(scope) = RunScope::new(&run_id) {
        let _ = scope.remove_leftovers();
    }
    outcome?;
    let summary = merge_reports(&run_dir, vehicles, started.elapsed().as_secs_f64())?;
    write_summary(&run_dir, &summary)?;
    Ok(summary)
}

/// Waits for the plant to finish, then for the rest; stops everything on Ctrl-C or a failure.
fn supervise(children: &mut [RoleProcess]) -> Result<(), RunError> {
    let plant = children.len() - 1;
    loop {
        if INTERRUPTED.load(Ordering::SeqCst) {
            stop_all(children);
            return Err(RunError::Runtime(
                "interrupted: the fleet was stopped (logs/ has each process's log)".into(),
            ));
        }
        if let Some(status) = children[plant].poll() {
            let deadline = Instant::now() + GRACE;
            while Instant::now() < deadline && children.iter_mut().any(|c| c.poll().is_none()) {
                std::thread::sleep(SUPERVISE_INTERVAL);
            }
            stop_all(children);
            if !status.success() {
                return Err(RunError::Runtime(format!(
                    "the plant failed ({status}); see logs/plant.log"
                )));
            }
            let failed: Vec<String> = children
                .iter_mut()
                .filter_map(|c| {
                    c.poll()
                        .is_some_and(|s| !s.success())
                        .then(|| c.name.clone())
                })
                .collect();
            if !failed.is_empty() {
                return Err(RunError::Runtime(format!(
                    "processes failed: {failed:?}; see their logs/"
                )));
            }
            return Ok(());
        }
        if let Some(name) = children.iter_mut().find_map(|c| {
            c.poll()
                .is_some_and(|s| !s.success())
                .then(|| c.name.clone())
        }) {
            stop_all(children);
            return Err(RunError::Runtime(format!(
                "{name} failed before the run ended; see logs/{name}.log"
            )));
        }
        std::thread::sleep(SUPERVISE_INTERVAL);
    }
}

/// SIGTERM, a grace period, then SIGKILL for whatever still runs.
fn stop_all(children: &mut [RoleProcess]) {
    for c in children.iter() {
        c.signal(libc::SIGTERM);
    }
    let deadline = Instant::now() + GRACE;
    while Instant::now() < deadline && children.iter_mut().any(|c| c.poll().is_none()) {
        std::thread::sleep(SUPERVISE_INTERVAL);
    }
    for c in children.iter_mut() {
        if c.poll().is_none() {
            c.signal(libc::SIGKILL);
            let _ = c.child.wait();
        }
    }
}

fn merge_reports(run_dir: &Path, vehicles: usize, wall_time_s: f64) -> Result<Summary, RunError> {
    let read = |role: &str| {
        ProcessReport::read(run_dir, role)
            .map_err(|e| RunError::Runtime(format!("{role} left no report ({e})")))
    };
    let plant = read("plant")?;
    let coordinator = read("coordinator")?;
    let mut summary = plant
        .summary
        .clone()
        .ok_or_else(|| RunError::Runtime("the plant's report has no summary".into()))?;
    let mut sent = Ledger::default();
    let mut latency = LatencyRecorder::default();
    let mut reports = vec![plant, coordinator];
    for id in 0..vehicles {
        reports.push(read(&format!("vehicle-{id}"))?);
    }
    for r in &reports {
        sent.merge(&r.sent);
        latency.merge(&r.latency);
        summary.rejected.virtual_point_updates += r.rejected_updates;
        summary.deadline_misses += r.deadline_misses;
    }
    summary.assignments = reports[1].assignments.clone();
    summary.messages = sent.summary(vehicles, summary.sim_time_s);
    summary.latency_ns = Some(latency.summary());
    tracing::info!(
        wall_time_s,
        "fleet finished (the summary's wall time is the plant's run loop)"
    );
    Ok(summary)
}
