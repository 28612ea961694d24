//! The configuration schema. Every table rejects unknown keys; every value not written in the file
//! takes the default documented here (`uavbs config show` prints them all).
use crate::core::airframe::AirframeParams;
use crate::core::assignment::AssignmentCost;
use crate::core::energy::EnergyParams;
use crate::core::error_feedback::ErrorFeedbackParams;
use crate::core::formation::FormationShape;
use crate::core::geometry::Turn;
use crate::core::path::SinePiece;
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Config {
    pub scenario: Scenario,
    #[serde(default)]
    pub control: Control,
    #[serde(default)]
    pub error_feedback: ErrorFeedbackParams,
    #[serde(default)]
    pub airframe: AirframeParams,
    #[serde(default)]
    pub energy: EnergyParams,
    pub mission: Mission,
    #[serde(default)]
    pub updates: UpdatePolicy,
    #[serde(default)]
    pub strategy: Strategy,
    /// Fault injection and failsafe behaviour (`[faults]`, see [`crate::core::faults`]).
    #[serde(default)]
    pub faults: crate::core::faults::FaultsConfig,
    /// The radio that carries coordination messages (`[links]`, see [`crate::core::link`]):
    /// latency, loss and a shared channel's rate. Default: ideal (as over shared memory).
    #[serde(default)]
    pub links: crate::core::link::LinksConfig,
    /// What the run writes (`[output]`, see [`OutputConfig`](super::OutputConfig)).
    #[serde(default)]
    pub output: super::OutputConfig,
    /// The machines a fleet across hosts runs on (`[deployment]`, see
    /// [`crate::core::deployment`]). Default: none, every role on one host.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub deployment: Option<crate::core::deployment::Deployment>,
}

/// `[scenario]`: the run's name, seed, duration and place on the Earth.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Names the run directory (`runs/NAME-…`): one path component, no `/` or `..`.
    pub name: String,
    /// Seeds turbulence and anything else random; a run is a pure function of config and seed.
    #[serde(default = "default_seed")]
    pub seed: u64,
    /// Simulated duration. Default: the end of the mission timeline.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub duration_s: Option<f64>,
    /// Where the local frame's (0, 0, 0) is on the Earth (WGS84), so that exports can put the
    /// run on a map: `origin = { lat_deg = 48.85, lon_deg = 2.35, alt_m = 35 }`. Default:
    /// none, and exports that need one ask for it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub origin: Option<crate::core::geodesy::GeodeticOrigin>,
}

fn default_seed() -> u64 {
    1
}

/// Table 3 of the paper: the onboard controller's settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct Control {
    /// ΔT, the control (sampling) interval.
    pub dt_s: f64,
    /// L, the guidance look-ahead distance.
    pub lookahead_m: f64,
    /// V, the cruise speed.
    pub cruise_speed_mps: f64,
    /// H, the flight altitude.
    pub altitude_m: f64,
}

impl Default for Control {
    fn default() -> Self {
        Control {
            dt_s: 1.0,
            lookahead_m: 60.0,
            cruise_speed_mps: 30.0,
            altitude_m: 50.0,
        }
    }
}

/// What the fleet does: the formation mission of the paper, or one vehicle following a path.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Mission {
    /// The paper's timeline: start circles → assignment and transit → serve → transfer → serve.
    Formation(FormationMission),
    /// One vehicle follows one path from one initial state (guidance tuning and theory checks).
    FollowPath(FollowPathMission),
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct FormationMission {
    /// Where each vehicle starts, circling (the paper's Table 1). One entry per vehicle.
    pub start_positions: Vec<[f64; 2]>,
    /// r_f: circle radius before the formation is complete.
    #[serde(default = "default_start_radius")]
    pub start_radius_m: f64,
    /// Direction every circle is flown in.
    #[serde(default)]
    pub turn: Turn,
    /// The formation's shape (slot offsets from its centre).
    pub formation: FormationShape,
    /// Centre of mission area A, where the formation first serves.
    pub area_a: [f64; 2],
    /// r_u: circle radius while serving area A.
    #[serde(default = "default_serve_radius")]
    pub serve_radius_m: f64,
    /// t1: when the coordinator solves the assignment and sends vehicles to their slots.
    pub assign_at_s: f64,
    /// What the assignment minimises (paper eq. 6–7): distance, bottleneck or energy.
    #[serde(default)]
    pub assignment: AssignmentCost,
    /// What to do with vehicles beyond the number of slots.
    #[serde(default)]
    pub surplus: SurplusPolicy,
    /// t2: when the formation starts to transfer along the group path.
    pub transfer_at_s: f64,
    /// The formation centre's path from area A to area B.
    pub group_path: GroupPath,
    /// Speed of the formation centre along the group path.
    #[serde(default = "default_group_speed")]
    pub group_speed_mps: f64,
    /// A vehicle counts as joined to its moving virtual point within this distance.
    #[serde(default = "default_join_tolerance")]
    pub join_tolerance_m: f64,
    /// Circle radius while serving the new area at the end of the group path.
    #[serde(default = "default_serve_b_radius")]
    pub serve_b_radius_m: f64,
    /// How long the fleet serves the new area before the run ends.
    #[serde(default = "default_serve_b_duration")]
    pub serve_b_duration_s: f64,
    /// ε of eq. 2: allowed |d − R| while serving.
    #[serde(default = "default_epsilon")]
    pub loose_coupling_epsilon_m: f64,
    /// What the coordinator does with the formation when a vehicle is lost or rejoins.
    #[serde(default)]
    pub on_vehicle_loss: crate::core::faults::LossPolicy,
}

fn default_start_radius() -> f64 {
    100.0
}
fn default_serve_radius() -> f64 {
    400.0
}
fn default_group_speed() -> f64 {
    30.0
}
fn default_join_tolerance() -> f64 {
    30.0
}
fn default_serve_b_radius() -> f64 {
    100.0
}
fn default_serve_b_duration() -> f64 {
    300.0
}
fn default_epsilon() -> f64 {
    10.0
}

/// What vehicles beyond the number of slots do.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum SurplusPolicy {
    /// More vehicles than slots is a configuration error.
    #[default]
    Reject,
    /// Vehicles left without a slot keep circling where they are, as spares.
    Spare,
}

/// The path of the formation centre during transfer. It starts at area A's centre; a straight
/// join leads to the first point of the curve (eq. 16's circle and first branch do not meet).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct GroupPath {
    /// Pieces of `y = a·sin(k·x) + m·x + b`, in order (the form of eq. 16).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub pieces: Vec<SinePiece>,
    /// Or explicit polyline vertices, after the start at area A.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub points: Vec<[f64; 2]>,
    /// Curves are sampled so that no chord exceeds this.
    #[serde(default = "default_max_chord")]
    pub max_chord_m: f64,
}

fn default_max_chord() -> f64 {
    2.0
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct FollowPathMission {
    /// Where and how the single vehicle starts.
    pub initial: InitialState,
    /// The path it follows.
    pub path: PathSpec,
    /// How long it flies, s.
    pub duration_s: f64,
}

/// A follow mission's starting state.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct InitialState {
    /// `[x, y]` where the vehicle starts, m.
    pub position: [f64; 2],
    /// Initial heading, degrees counter-clockwise from +x (east).
    pub heading_deg: f64,
    /// Initial airspeed, m/s. Default: the cruise speed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub speed_mps: Option<f64>,
}

/// A desired path for a follow mission.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum PathSpec {
    /// A circle flown round and round.
    Circle {
        /// `[x, y]` of the centre, m.
        centre: [f64; 2],
        /// Radius, m.
        radius_m: f64,
        /// Direction the circle is flown in.
        #[serde(default)]
        turn: Turn,
    },
    /// A straight line from `from` towards `to` (and on beyond it).
    Line {
        /// `[x, y]` where the line starts, m.
        from: [f64; 2],
        /// `[x, y]` of a second point that gives its direction, m.
        to: [f64; 2],
    },
    /// Straight segments through `[x, y]` points, m.
    Polyline {
        /// At least two `[x, y]` vertices, m.
        points: Vec<[f64; 2]>,
    },
    /// Pieces of y = a·sin(k·x) + m·x + b (the paper's eq. 16), sampled into a polyline.
    Sine {
        /// The pieces, in order of x.
        pieces: Vec<SinePiece>,
        /// Longest chord of the sampled polyline, m.
        #[serde(default = "default_max_chord")]
        max_chord_m: f64,
    },
}

/// When the coordinator sends virtual-point updates.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default, schemars::JsonSchema)]
#[serde(tag = "policy", rename_all = "snake_case", deny_unknown_fields)]
pub enum UpdatePolicy {
    /// Only when a vehicle's virtual-point law changes (loiter centre set, transfer start,
    /// reassignment); vehicles extrapolate the law in between.
    #[default]
    Event,
    /// Additionally re-send every vehicle's current law at `rate_hz`.
    Periodic {
        /// Re-sends per second of simulated time.
        rate_hz: f64,
    },
}

/// How the formation is held together, and so what the fleet sends (issue 4's comparison).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default, schemars::JsonSchema)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Strategy {
    /// The paper: virtual-point laws sent only when they change; vehicles extrapolate.
    #[default]
    LooseCoupling,
    /// Classical virtual structure: every vehicle reports its position every control step, the
    /// coordinator answers with every virtual point every step, and slows the structure by
    /// `feedback_per_m` × mean position error (the structure waits for stragglers).
    TightVirtualStructure {
        /// How much the structure slows per metre of mean position error, 1/m.
        #[serde(default = "default_structure_feedback")]
        feedback_per_m: f64,
    },
    /// The leader broadcasts its state every step; followers hold their slot offset to it.
    /// A follower that has heard nothing from its leader for `peer_timeout_s` of simulated time
    /// takes it for lost and answers by `on_leader_loss` (docs/baselines.md), with no help from
    /// the coordinator.
    LeaderFollower {
        /// The leader's vehicle id.
        #[serde(default)]
        leader: u32,
        /// What followers do once the leader is silent: `hold` its last state or `elect` a new
        /// leader (docs/baselines.md).
        #[serde(default)]
        on_leader_loss: LeaderLoss,
        /// Simulated seconds of silence after which a follower takes its leader for lost, s.
        #[serde(default = "default_peer_timeout_s")]
        peer_timeout_s: f64,
    },
    /// Every vehicle broadcasts its state to its neighbours every step; each blends its virtual
    /// point with the formation centre its neighbours imply (weight in [0, 1]). A neighbour
    /// silent for `peer_timeout_s` of simulated time leaves the graph (a ring closes over it).
    Consensus {
        #[serde(default)]
        graph: ConsensusGraph,
        /// Share of the neighbours' implied centre in each vehicle's virtual point, 0 to 1.
        #[serde(default = "default_consensus_weight")]
        weight: f64,
        /// Simulated seconds of silence after which a neighbour leaves the graph, s.
        #[serde(default = "default_peer_timeout_s")]
        peer_timeout_s: f64,
    },
}

/// What leader–follower followers do once their leader is silent (docs/baselines.md).
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum LeaderLoss {
    /// Keep flying the slot offset from the leader's last state, dead-reckoned at its last
    /// velocity.
    #[default]
    Hold,
    /// Elect the lowest id not yet taken for lost; the elected vehicle flies the group path by
    /// the mission law it holds and broadcasts from the next step.
    Elect,
}

/// Three broadcasts missed at the paper's 1 Hz control step.
fn default_peer_timeout_s() -> f64 {
    3.0
}

fn default_structure_feedback() -> f64 {
    0.01
}
fn default_consensus_weight() -> f64 {
    0.5
}

/// Who listens to whom under the consensus strategy.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum ConsensusGraph {
    /// Each vehicle talks to the two with adjacent ids.
    #[default]
    Ring,
    /// Each vehicle talks to every other.
    Complete,
}

impl Strategy {
    pub fn name(&self) -> &'static str {
        match self {
            Strategy::LooseCoupling => "loose_coupling",
            Strategy::TightVirtualStructure { .. } => "tight_virtual_structure",
            Strategy::LeaderFollower { .. } => "leader_follower",
            Strategy::Consensus {
                graph: ConsensusGraph::Ring,
                ..
            } => "consensus_ring",
            Strategy::Consensus {
                graph: ConsensusGraph::Complete,
                ..
            } => "consensus_complete",
        }
    }

    /// Vehicles whose state messages vehicle `id` listens to.
    pub fn neighbours(&self, id: u32, vehicles: u32) -> Vec<u32> {
        match *self {
            Strategy::LooseCoupling | Strategy::TightVirtualStructure { .. } => Vec::new(),
            // Under election any follower may become the leader, so each listens to every
            // channel; only the leader in office sends, so what is sent does not change.
            Strategy::LeaderFollower {
                on_leader_loss: LeaderLoss::Elect,
                ..
            } => (0..vehicles).filter(|&j| j != id).collect(),
            Strategy::LeaderFollower { leader, .. } => {
                if id == leader {
                    Vec::new()
                } else {
                    vec![leader]
                }
            }
            Strategy::Consensus {
                graph: ConsensusGraph::Complete,
                ..
            } => (0..vehicles).filter(|&j| j != id).collect(),
            Strategy::Consensus {
                graph: ConsensusGraph::Ring,
                ..
            } => {
                let mut n = vec![(id + vehicles - 1) % vehicles, (id + 1) % vehicles];
                n.sort_unstable();
                n.dedup();
                n.retain(|&j| j != id);
                n
            }
        }
    }

    /// Whether vehicle `id` publishes its state every step, and whether the coordinator listens.
    pub fn broadcasts(&self, id: u32) -> bool {
        match *self {
            Strategy::LooseCoupling => false,
            Strategy::TightVirtualStructure { .. } | Strategy::Consensus { .. } => true,
            Strategy::LeaderFollower { leader, .. } => id == leader,
        }
    }

    /// Whether vehicle `id` may publish its state at some point of a run: the leader, and
    /// under election every vehicle (any may take office).
    pub fn may_broadcast(&self, id: u32) -> bool {
        match *self {
            Strategy::LeaderFollower {
                on_leader_loss: LeaderLoss::Elect,
                ..
            } => true,
            other => other.broadcasts(id),
        }
    }

    pub fn coordinator_listens(&self) -> bool {
        matches!(self, Strategy::TightVirtualStructure { .. })
    }
}
