//! summary.json: the figures of one run.
use crate::output::messages::ClassSummary;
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
}

/// One entry of `faults` in summary.json.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FaultRecord {
    /// Simulated time at which the fault took effect (the tick it was injected or noticed).
    pub t_s: f64,
    /// `kill`, `restart`, `drop_updates`, `delay_updates`, or `died` (a process that ended
    /// without being told to).
    pub kind: String,
    /// `vehicle`, `coordinator` or `plant`.
    pub target: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub id: Option<u32>,
    /// Wall-clock time from the fault (the process reaped by the launcher) to its detection by
    /// the fleet (the plant's dead-node scan; for the plant: the last other process's exit).
    /// 0 in the in-process engine, which has no transport to notice it through.
    #[serde(default)]
    pub detected_after_ms: Option<f64>,
    /// Simulated time from the fault until the formation was in order again: every live
    /// vehicle serving within eq. 2's ε (and circle centres apart), or tracking its moving
    /// virtual point within `faults.recovery_error_m`. None: not recovered before the run ended.
    #[serde(default)]
    pub recovered_after_s: Option<f64>,
    /// What happened, in words (e.g. "lost at tick 300, failsafe circle; 5 survivors re-formed").
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub detail: String,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct LatencySummary {
    pub samples: u64,
    pub p50: u64,
    pub p99: u64,
    pub p999: u64,
    pub max: u64,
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
