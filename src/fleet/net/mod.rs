//! A fleet across hosts over the Zenoh transport ([`crate::engine::net`]), in lockstep:
//! [`node`] is one host's share of the fleet (`uavbs node --host NAME`: the ground host's
//! coordinator, or an air host's plant shard and controllers), [`launcher`] starts every host
//! of a deployment as a `uavbs node` process on this machine (`uavbs run --engine net`) and
//! merges their output into one run directory, the same contract as the other engines.
//!
//! A host's output directory holds `node.json` ([`NodeReport`]); an air host's also
//! `rows.bin` (its rows at full precision, for the merge) and `telemetry.csv` (the same rows,
//! as the run directory writes them).
pub mod faults;
pub mod launcher;
pub mod netns;
pub mod node;
pub mod realtime;
pub mod rows;

use crate::engine::accounting::latency::LatencyBuckets;
use crate::engine::accounting::messages::Ledger;
use crate::roles::coordinator::AssignmentEvent;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

pub const NODE_JSON: &str = "node.json";

/// What one host did, as its `node.json` records it.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct NodeReport {
    /// Its `[[deployment.hosts]]` name.
    pub host: String,
    /// The process that ran it.
    pub pid: u32,
    /// The run id every host of the fleet shares (the key prefix `uavbs/{run_id}/`).
    pub run_id: String,
    /// Whether it ran the coordinator.
    pub coordinator: bool,
    /// The global ids of the vehicles it flew, in its plant shard's order.
    pub vehicles: Vec<u32>,
    /// What this host sent, by class, with the bytes on the wire.
    pub sent: Ledger,
    /// One-way wall latency of what this host received from the others, by class, from the
    /// sender's stamp to the hand-over (a simulated link delay included).
    #[serde(default)]
    pub latency: LatencyBuckets,
    /// The coordinator's assignments (ground host).
    pub assignments: Vec<AssignmentEvent>,
    /// Energy and distance of each vehicle in `vehicles`, in that order.
    pub energy_j: Vec<f64>,
    pub distance_m: Vec<f64>,
    /// Ticks flown by its plant shard (0 on a host without vehicles).
    pub ticks: u64,
    /// Air host: clocks sent to the ground host (its end-of-run clock included). Ground host:
    /// ticks at which it synced every shard.
    pub syncs: u64,
    pub rejected_commands: u64,
    pub rejected_updates: u64,
    pub rejected_clocks: u64,
    /// Wall time of its lockstep loop (air host) or of serving the shards (ground host),
    /// from the moment every host was up (the first sync) to its end.
    pub loop_wall_time_s: f64,
    /// Realtime mode only: pacing, latency and the hosts lost and back.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub realtime: Option<realtime::RealtimeReport>,
}

/// Why a host cannot run its share of the fleet. Each message names the key or option and the
/// fix.
#[derive(Debug, thiserror::Error)]
pub enum NodeError {
    #[error(
        "the configuration has no [deployment]: add [[deployment.hosts]] entries (docs/net.md), or fly it on one machine with `uavbs run --engine net`"
    )]
    NoDeployment,
    #[error("--host {name:?} is not in deployment.hosts: choose one of {}", configured.join(", "))]
    UnknownHost {
        name: String,
        configured: Vec<String>,
    },
    #[error(
        "deployment.hosts[{index}] ({name:?}) runs neither the coordinator nor a vehicle: give it `vehicles`, or remove it"
    )]
    NothingToRun { index: usize, name: String },
    #[error("{key} = {value}: {fix}")]
    Unsupported {
        key: &'static str,
        value: String,
        fix: &'static str,
    },
    #[error("{0}")]
    Plan(#[from] crate::core::mission::PlanError),
    #[error("{0}")]
    Net(#[from] crate::engine::net::NetError),
    #[error(
        "{}: {why} (the checkpoint of an earlier ground host of this fleet; start the ground host without --restarted to fly afresh)",
        .path.display()
    )]
    Checkpoint { path: PathBuf, why: String },
    #[error("lockstep: {0}")]
    Lockstep(String),
    #[error("{}: {source} (check that the folder is writable, or pass --out DIR)", .path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
}

pub(crate) fn io_error(path: &std::path::Path) -> impl FnOnce(std::io::Error) -> NodeError + '_ {
    move |source| NodeError::Io {
        path: path.to_path_buf(),
        source,
    }
}
