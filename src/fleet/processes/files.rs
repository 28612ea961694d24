//! The files a process fleet keeps in its run directory besides telemetry and summary: the
//! coordinator's restart snapshot, `fleet.json` (what `uavbs fault` needs to find a running
//! fleet) and the plant's growing fault log. Each is replaced atomically, so a reader or a
//! process restarted after a kill at any moment sees the old file or the new one.
use crate::engine::faults::FaultRecord;
use crate::roles::coordinator::CoordinatorState;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// `RUN_DIR/coordinator.state`: the coordinator's snapshot (bincode, so that every number
/// round-trips exactly), tagged with the run id so that a stale file of an earlier run in the
/// same directory is never resumed.
pub fn snapshot_path(run_dir: &Path) -> PathBuf {
    run_dir.join("coordinator.state")
}

#[derive(Serialize, Deserialize)]
struct Snapshot {
    run_id: String,
    state: CoordinatorState,
}

pub fn write_snapshot(
    run_dir: &Path,
    run_id: &str,
    state: &CoordinatorState,
) -> std::io::Result<()> {
    let snapshot = Snapshot {
        run_id: run_id.to_string(),
        state: state.clone(),
    };
    let bytes = bincode::serde::encode_to_vec(&snapshot, bincode::config::standard())
        .map_err(std::io::Error::other)?;
    write_atomically(&snapshot_path(run_dir), &bytes)
}

/// The snapshot of run `run_id`, if there is one.
pub fn read_snapshot(run_dir: &Path, run_id: &str) -> Result<Option<CoordinatorState>, String> {
    let path = snapshot_path(run_dir);
    let bytes = match std::fs::read(&path) {
        Ok(b) => b,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(format!("{}: {e}", path.display())),
    };
    let (snapshot, _): (Snapshot, usize) =
        bincode::serde::decode_from_slice(&bytes, bincode::config::standard())
            .map_err(|e| format!("{}: not a coordinator snapshot ({e})", path.display()))?;
    Ok((snapshot.run_id == run_id).then_some(snapshot.state))
}

pub use crate::output::atomic::write_atomically;

/// `RUN_DIR/fleet.json`: a running fleet as the launcher describes it.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct FleetFile {
    pub run_id: String,
    pub launcher_pid: u32,
    pub vehicles: usize,
    /// pid of each running process by name (`plant`, `coordinator`, `vehicle-3`).
    pub processes: std::collections::BTreeMap<String, u32>,
    /// Every process that ended, in order.
    pub exits: Vec<ProcessExit>,
    /// Set once the launcher has finished.
    pub finished: bool,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ProcessExit {
    pub name: String,
    pub pid: u32,
    /// Milliseconds since the launch, as measured by the launcher (its supervision loop polls
    /// every 20 ms, so each figure is late by up to that much).
    pub at_ms: f64,
    /// `exit 0`, `exit 1`, `signal 9`, ...
    pub status: String,
    /// Whether the launcher ended it (a fault action or the final stop).
    pub expected: bool,
}

pub fn fleet_file_path(run_dir: &Path) -> PathBuf {
    run_dir.join("fleet.json")
}

impl FleetFile {
    pub fn write(&self, run_dir: &Path) -> std::io::Result<()> {
        let text = serde_json::to_string_pretty(self).map_err(std::io::Error::other)?;
        write_atomically(&fleet_file_path(run_dir), text.as_bytes())
    }

    pub fn read(run_dir: &Path) -> std::io::Result<FleetFile> {
        let text = std::fs::read_to_string(fleet_file_path(run_dir))?;
        serde_json::from_str(&text)
            .map_err(|e| std::io::Error::new(std::io::ErrorKind::InvalidData, e))
    }
}

/// `RUN_DIR/processes/plant-faults.json`: the plant's fault log as it grows, so that it
/// survives the plant's own death (the launcher merges it into summary.json).
pub fn faults_path(run_dir: &Path) -> PathBuf {
    run_dir.join("processes").join("plant-faults.json")
}

pub fn write_faults(run_dir: &Path, records: &[FaultRecord]) -> std::io::Result<()> {
    let path = faults_path(run_dir);
    if let Some(parent) = path.parent() {
        std::fs::create_dir_all(parent)?;
    }
    write_atomically(
        &path,
        serde_json::to_string_pretty(records)
            .map_err(std::io::Error::other)?
            .as_bytes(),
    )
}

pub fn read_faults(run_dir: &Path) -> Vec<FaultRecord> {
    std::fs::read_to_string(faults_path(run_dir))
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
        .unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::config::Config;

    #[test]
    fn a_snapshot_is_resumed_only_by_its_own_run() {
        let config = Config::paper();
        let plan = crate::core::mission::MissionPlan::from_config(&config).unwrap();
        let mut c = crate::roles::setup::coordinator_for(&config, &plan);
        let mut out = Vec::new();
        c.on_clock(0, &mut out);
        let mut state = c.export_state();
        state.seq += 5;
        let dir = tempfile::tempdir().unwrap();
        write_snapshot(dir.path(), "run-a", &state).unwrap();
        assert_eq!(read_snapshot(dir.path(), "run-a").unwrap(), Some(state));
        assert_eq!(
            read_snapshot(dir.path(), "run-b").unwrap(),
            None,
            "another run's snapshot is not resumed"
        );
        std::fs::write(snapshot_path(dir.path()), b"garbage").unwrap();
        assert!(read_snapshot(dir.path(), "run-a").is_err());
    }
}
