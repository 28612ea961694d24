//! summary.json: the figures of one run.
use crate::engine::accounting::latency::LatencySummary;
use crate::engine::accounting::message_log::MessageLogSummary;
use crate::engine::accounting::messages::ClassSummary;
use crate::engine::faults::FaultRecord;
use crate::output::stats::{FormationStats, LooseCouplingStats, StageStats};
use crate::roles::coordinator::AssignmentEvent;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    pub scenario: String,
    pub engine: String,
    pub mode: String,
    pub vehicles: usize,
    pub dt_s: f64,
    pub ticks: u64,
    pub sim_time_s: f64,
    pub wall_time_s: f64,
    pub real_time_factor: f64,
    /// False when the run was cut short (interrupted, or a process died).
    pub completed: bool,
    pub assignments: Vec<AssignmentEvent>,
    pub stages: Vec<StageStats>,
    pub formation: FormationStats,
    pub loose_coupling: LooseCouplingStats,
    pub energy_j: Vec<f64>,
    pub distance_m: Vec<f64>,
    pub messages: BTreeMap<String, ClassSummary>,
    /// The rows of messages.csv and those left out past `output.messages_max_rows` (absent
    /// when no messages.csv was written).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub message_log: Option<MessageLogSummary>,
    /// What the radio did with the coordination traffic (absent with ideal links).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub links: Option<crate::core::link::LinksSummary>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub latency_ns: Option<BTreeMap<String, LatencySummary>>,
    /// Messages per second per class over simulated time, `[bin centre s, msgs/s]`, one point
    /// per bin of [`Summary::message_rate_bin_s`] (whole fleet; integrates to `messages`' counts).
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub message_rate: BTreeMap<String, Vec<[f64; 2]>>,
    /// Width of the bins of `message_rate`, s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub message_rate_bin_s: Option<f64>,
    /// One-way latency per class, `[bucket upper bound ns, messages]` in log-spaced buckets
    /// (engines with a transport only; the counts add up to `latency_ns`' samples).
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub latency_histogram_ns: BTreeMap<String, Vec<[u64; 2]>>,
    pub rejected: Rejected,
    /// Realtime mode: vehicle commands (and coordinator acknowledgements) that missed their tick.
    pub deadline_misses: u64,
    /// The formation centre's path, decimated for plotting.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub group_path: Vec<[f64; 2]>,
    /// Every injected fault and what the fleet made of it, in the order they happened.
    #[serde(default)]
    pub faults: Vec<FaultRecord>,
    /// How an unfinished run's summary was completed (absent for a run that ended normally).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub note: Option<String>,
    /// Baseline strategies: every vehicle's answer to a neighbour gone silent (leader held or
    /// elected, consensus graph re-formed), in the order decided.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub peer_losses: Vec<crate::roles::vehicle::PeerLoss>,
    /// `--engine net` on test hosts in network namespaces: each host's namespace and address,
    /// the link conditions asked for and the mechanism that applied each (`tbf`, `netem`,
    /// `nftables`, or `simulated`: at the Zenoh link); absent otherwise.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub testbed: Option<crate::core::testbed::TestbedReport>,
}

/// Messages validated and dropped.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct Rejected {
    pub commands: u64,
    pub virtual_point_updates: u64,
}

impl Summary {
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).expect("the summary holds only serialisable values")
    }
}

/// Keeps at most `max_points` of a polyline, always including both ends.
pub fn decimate(points: &[[f64; 2]], max_points: usize) -> Vec<[f64; 2]> {
    if points.len() <= max_points || max_points < 2 {
        return points.to_vec();
    }
    let step = (points.len() - 1) as f64 / (max_points - 1) as f64;
    (0..max_points)
        .map(|i| points[((i as f64 * step).round() as usize).min(points.len() - 1)])
        .collect()
}
