//! `uavbs fault kill|restart ROLE [ID] --run-dir DIR` against a running fleet.

/// What `uavbs fault` does.
#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum FaultAction {
    /// SIGKILL the process.
    Kill,
    /// Start the (dead) process again; it rejoins the running fleet.
    Restart,
}

/// Which process `uavbs fault` acts on.
#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum FaultRole {
    /// One vehicle process (give its id).
    Vehicle,
    /// The coordinator process.
    Coordinator,
    /// The plant process (killing it ends the run; it cannot be restarted).
    Plant,
}

/// Why `uavbs fault` failed; `exit_code` is 2 for input that cannot work, 1 otherwise.
#[derive(Debug, thiserror::Error)]
pub enum FaultCliError {
    #[error("{0}")]
    Usage(String),
    #[error("{0}")]
    Failed(String),
}

impl super::Failure for FaultCliError {
    fn exit_code(&self) -> u8 {
        match self {
            FaultCliError::Usage(_) => 2,
            FaultCliError::Failed(_) => 1,
        }
    }
}

/// `uavbs fault kill|restart ROLE [ID] --run-dir DIR`: asks the launcher of the fleet running
/// in `run_dir` (found through its `fleet.json`) to kill or restart one process, and waits
/// for its answer. Returns what was done, in words.
pub fn fault_command(
    action: FaultAction,
    role: FaultRole,
    id: Option<u32>,
    run_dir: &std::path::Path,
) -> Result<String, FaultCliError> {
    use crate::engine::ipc::{monotonic_ns, Endpoint, RunScope, WaitOutcome};
    use crate::fleet::processes::files::FleetFile;
    use crate::fleet::processes::{Channels, CONTROL, CONTROL_DONE};
    use crate::roles::messages::{
        ControlMsg, Header, CONTROL_CLIENT_ID, CONTROL_COORDINATOR, CONTROL_KILL, CONTROL_PLANT,
        CONTROL_RESTART, CONTROL_VEHICLE,
    };
    let fleet = FleetFile::read(run_dir).map_err(|e| {
        FaultCliError::Usage(format!(
            "{}: no running fleet there ({e}); start one with `uavbs run --engine ipc --out {}`",
            run_dir.join("fleet.json").display(),
            run_dir.display()
        ))
    })?;
    // SAFETY: kill(pid, 0) only checks that the process exists.
    let launcher_alive = unsafe { libc::kill(fleet.launcher_pid as libc::pid_t, 0) } == 0;
    if fleet.finished || !launcher_alive {
        return Err(FaultCliError::Usage(format!(
            "the fleet of {} is not running any more (its launcher, pid {}, has {}): start a new one with `uavbs run --engine ipc`",
            run_dir.display(),
            fleet.launcher_pid,
            if fleet.finished { "finished" } else { "gone" }
        )));
    }
    let (target, vehicle) = match (role, id) {
        (FaultRole::Vehicle, None) => {
            return Err(FaultCliError::Usage(format!("`vehicle` needs its id: e.g. `uavbs fault kill vehicle 3 --run-dir DIR` (this fleet has vehicles 0..{})", fleet.vehicles)))
        }
        (FaultRole::Vehicle, Some(id)) if id as usize >= fleet.vehicles => {
            return Err(FaultCliError::Usage(format!("vehicle {id} is out of range: this fleet has vehicles 0..{}", fleet.vehicles)))
        }
        (FaultRole::Vehicle, Some(id)) => (CONTROL_VEHICLE, id),
        (_, Some(id)) => return Err(FaultCliError::Usage(format!("only `vehicle` takes an id; remove `{id}`"))),
        (FaultRole::Coordinator, None) => (CONTROL_COORDINATOR, 0),
        (FaultRole::Plant, None) if action == FaultAction::Restart => {
            return Err(FaultCliError::Usage("the plant owns simulated time and cannot be restarted; restart a vehicle or the coordinator".into()))
        }
        (FaultRole::Plant, None) => (CONTROL_PLANT, 0),
    };
    let failed = |e: crate::engine::ipc::IpcError| {
        FaultCliError::Failed(format!(
            "cannot reach the fleet's launcher over iceoryx2: {e}"
        ))
    };
    let scope = RunScope::new(&fleet.run_id).map_err(failed)?;
    let endpoint =
        Endpoint::new(&scope, &format!("fault-{}", std::process::id())).map_err(failed)?;
    let mut replies = endpoint
        .subscriber::<ControlMsg>(CONTROL_DONE, Channels::control_reports())
        .map_err(failed)?;
    let mut requests = endpoint
        .publisher::<ControlMsg>(CONTROL, Channels::control())
        .map_err(failed)?;
    let nonce = monotonic_ns() ^ (u64::from(std::process::id()) << 40);
    let mut request = ControlMsg {
        header: Header::new(CONTROL_CLIENT_ID, 0, 0),
        nonce,
        action: match action {
            FaultAction::Kill => CONTROL_KILL,
            FaultAction::Restart => CONTROL_RESTART,
        },
        target,
        id: vehicle,
        status: 0,
        done_ns: 0,
        pid: 0,
        _reserved: 0,
    };
    request.header.send_ns = monotonic_ns();
    requests.send(&request).map_err(failed)?;
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(10);
    let what = match role {
        FaultRole::Vehicle => format!("vehicle-{vehicle}"),
        FaultRole::Coordinator => "coordinator".into(),
        FaultRole::Plant => "plant".into(),
    };
    loop {
        let mut reply = None;
        replies
            .drain(|m| {
                if m.nonce == nonce {
                    reply = Some(m)
                }
            })
            .map_err(failed)?;
        if let Some(r) = reply {
            return match r.status {
                ControlMsg::DONE => Ok(format!(
                    "{} {what} (pid {})",
                    match action {
                        FaultAction::Kill => "killed",
                        FaultAction::Restart => "restarted",
                    },
                    r.pid
                )),
                status => Err(FaultCliError::Failed(format!(
                    "{what}: {}",
                    ControlMsg::status_text(status)
                ))),
            };
        }
        let left = deadline.saturating_duration_since(std::time::Instant::now());
        if left.is_zero() {
            return Err(FaultCliError::Failed(format!(
                "the launcher (pid {}) did not answer within 10 s",
                fleet.launcher_pid
            )));
        }
        if let WaitOutcome::Terminated = endpoint.wait_any(&[&replies], left).map_err(failed)? {
            return Err(FaultCliError::Failed("interrupted".into()));
        }
    }
}
