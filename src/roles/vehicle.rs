//! The vehicle role: one UAV-BS's onboard controller (direction controller + error controller).
//! It knows its own state and its virtual-point law, nothing of the other vehicles.
use crate::core::config::{Config, ConsensusGraph, LeaderLoss, Strategy};
use crate::core::error_feedback::{hold_speed_accel, track_accel, ErrorFeedbackParams, Motion};
use crate::core::geometry::{vec2, Turn, Vec2};
use crate::core::guidance::guide;
use crate::core::mission::{track_point_near, MissionPlan, MovingPoint, PlanKind, Stage, VpLaw};
use crate::core::path::{Path, PathHint};
use crate::roles::messages::{CommandMsg, Header, PeerStateMsg, StateMsg, VirtualPointMsg};
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// One vehicle's answer to a neighbour gone silent (baseline strategies): an entry of
/// `peer_losses` in summary.json. Each vehicle decides from what it hears alone.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PeerLoss {
    /// The vehicle that decided.
    pub vehicle: u32,
    /// The neighbour taken for lost.
    pub peer: u32,
    /// Whether `peer` was this vehicle's leader (leader–follower).
    pub was_leader: bool,
    /// Simulated time of the last state heard from `peer` (None: never heard).
    pub last_heard_s: Option<f64>,
    /// Simulated time of the control step at which `vehicle` took `peer` for lost.
    pub detected_s: f64,
    /// `hold` (fly on from the leader's last state), `elect` (a new leader), `drop` (the
    /// neighbour leaves the graph) or `ring` (the ring closes over it to `new_peer`).
    pub response: String,
    /// The new leader (elect) or the new ring neighbour (ring).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub new_peer: Option<u32>,
    /// Simulated time of the control step that first used a state of `new_peer` (for the
    /// elected leader itself: the step it took office).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub new_peer_heard_s: Option<f64>,
}

/// A neighbour this vehicle listens to.
#[derive(Debug, Clone)]
struct Peer {
    id: u32,
    /// Its latest state that a control step may use.
    last: Option<PeerStateMsg>,
    /// Set when the link is new (an elected leader, a ring closed over a gap): the peer counts
    /// as silent if nothing comes within the timeout from this tick.
    linked_at: Option<u64>,
    /// A ring closed over a gap subscribes anew: states of this tick or before are ignored
    /// (a transport may deliver them or not, depending on who ran first).
    ignore_until: Option<u64>,
    /// Ring: the direction (−1 or +1 in id order) in which this neighbour was reached.
    side: i64,
}

/// The lowest id in 0..`vehicles` not in `silent`: who leads after an election.
pub fn elect_leader(vehicles: u32, silent: &[u32]) -> Option<u32> {
    (0..vehicles).find(|v| !silent.contains(v))
}

/// The ring neighbour that replaces `gone` for vehicle `me`: the next id beyond `gone` on
/// `side` (−1 or +1, modulo `vehicles`) that is not silent. None when the walk comes back to
/// `me` (no one else is left on that side).
pub fn ring_replacement(
    me: u32,
    gone: u32,
    side: i64,
    vehicles: u32,
    silent: &[u32],
) -> Option<u32> {
    let n = i64::from(vehicles);
    let mut k = i64::from(gone);
    for _ in 0..vehicles {
        k = (k + side).rem_euclid(n);
        let id = k as u32;
        if id == me {
            return None;
        }
        if !silent.contains(&id) {
            return Some(id);
        }
    }
    None
}

/// Controller settings shared by every vehicle of a run.
#[derive(Debug, Clone)]
pub struct VehicleSettings {
    pub dt_s: f64,
    pub lookahead_m: f64,
    pub cruise_speed_mps: f64,
    pub error_feedback: ErrorFeedbackParams,
    pub join_tolerance_m: f64,
    /// The formation centre's path (Track laws ride it).
    pub group_path: Option<Arc<Path>>,
    /// The path of a single-vehicle mission (Follow law).
    pub follow_path: Option<Path>,
    pub strategy: Strategy,
    pub vehicles: u32,
}

impl VehicleSettings {
    pub fn from_config(plan: &MissionPlan, config: &Config) -> Self {
        let (control, error_feedback) = (&config.control, config.error_feedback);
        let (group_path, follow_path, join_tolerance_m) = match &plan.kind {
            PlanKind::Formation(f) => (
                Some(Arc::new(Path::Polyline(f.group_path.clone()))),
                None,
                f.join_tolerance_m,
            ),
            PlanKind::Follow(f) => (None, Some(f.path.clone()), control.lookahead_m),
        };
        VehicleSettings {
            dt_s: control.dt_s,
            lookahead_m: control.lookahead_m,
            cruise_speed_mps: control.cruise_speed_mps,
            error_feedback,
            join_tolerance_m,
            group_path,
            follow_path,
            strategy: config.strategy,
            vehicles: plan.vehicles as u32,
        }
    }
}

/// Progress within the current law, which the vehicle decides on its own.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Leg {
    /// Loiter, Follow, and GoTo/Track once they reach their final circle.
    Circle,
    /// GoTo: still on the straight line.
    Line,
    /// Track: catching the moving virtual point.
    Joining,
    /// Track: within the join tolerance at least once.
    Tracking,
}

/// The path a step's guidance follows.
#[derive(Debug, Clone, Copy)]
enum DesiredPath {
    /// A circle of the law itself (built where guidance reads it: a small description
    /// travels cheaper than a whole `Path`).
    Circle {
        centre: Vec2,
        radius_m: f64,
        turn: Turn,
    },
    /// The straight line of a GoTo law.
    Line { from: Vec2, to: Vec2 },
    /// The single-vehicle mission's path (in the settings).
    Follow,
    /// The shared group path, queried at the vehicle's position minus the slot's offset.
    Group,
}

/// What the law in force asks of one control step.
#[derive(Debug)]
struct Target {
    stage: Stage,
    path: DesiredPath,
    /// The offset of the slot's path from `path` (zero but on the moving structure).
    offset: Vec2,
    /// The virtual point.
    vp: Vec2,
    /// The tracking error when it is the distance to the virtual point rather than to the
    /// path (while the structure moves).
    vp_error: Option<f64>,
    /// The error controller's along-track command, or the speed hold's.
    along_accel_mps2: f64,
}

/// The outputs of one control step, before they are addressed as a command.
#[derive(Debug, Clone, Copy)]
struct Steering {
    stage: Stage,
    lat_accel_mps2: f64,
    along_accel_mps2: f64,
    /// The guidance reference point (eq. 11), in the world frame.
    reference: Vec2,
    vp: Vec2,
    tracking_error_m: f64,
}

impl Steering {
    /// Straight on at the current speed, for a vehicle without a law.
    fn straight_ahead(state: &StateMsg, hold: f64) -> Steering {
        Steering {
            stage: Stage::Spare,
            lat_accel_mps2: 0.0,
            along_accel_mps2: hold,
            reference: state.position(),
            vp: state.position(),
            tracking_error_m: 0.0,
        }
    }
}

#[derive(Debug)]
pub struct Vehicle {
    id: u32,
    /// Shared by the fleet: one copy instead of one per vehicle keeps a tick's working set
    /// small (thousands of vehicles stream through the caches every tick).
    settings: Arc<VehicleSettings>,
    law: Option<VpLaw>,
    leg: Leg,
    /// Where the last closest point was, keeping polyline searches local.
    path_hint: Option<PathHint>,
    /// The group-path segment of the last Track law's virtual point, for the same reason.
    track_segment: Option<usize>,
    seq: u64,
    /// Virtual-point updates (and peer states) refused because they failed validation.
    pub rejected_updates: u64,
    /// The neighbours listened to (baseline strategies), in id order.
    peers: Vec<Peer>,
    /// Leader–follower: the leader in office as this vehicle knows it.
    leader: Option<u32>,
    /// Leader–follower: the state the followers' virtual point is taken from (the leader's
    /// latest; after a loss, the last one heard until a new leader is heard).
    reference: Option<PeerStateMsg>,
    /// Peers taken for lost, in the order they went silent.
    silent: Vec<u32>,
    /// Simulated ticks of silence after which a neighbour is taken for lost.
    peer_timeout_ticks: u64,
    /// Set when the set of neighbours changed (a transport then listens to the new ones).
    neighbours_changed: bool,
    pub peer_losses: Vec<PeerLoss>,
    /// The state this vehicle tells its peers after its last control step, if its strategy talks.
    outbox: Option<PeerStateMsg>,
    peer_inbox: Vec<PeerStateMsg>,
    peer_seq: u64,
}

impl Vehicle {
    pub fn new(id: u32, settings: VehicleSettings) -> Vehicle {
        Vehicle::with_shared_settings(id, Arc::new(settings))
    }

    /// [`Vehicle::new`] with settings shared with other vehicles of the fleet.
    pub fn with_shared_settings(id: u32, settings: Arc<VehicleSettings>) -> Vehicle {
        let law = settings.follow_path.as_ref().map(|_| VpLaw::Follow);
        let n = settings.vehicles;
        let peers = settings
            .strategy
            .neighbours(id, n)
            .into_iter()
            .map(|j| Peer {
                id: j,
                last: None,
                linked_at: None,
                ignore_until: None,
                side: if (id + n - 1) % n == j { -1 } else { 1 },
            })
            .collect();
        let (leader, timeout_s) = match settings.strategy {
            Strategy::LeaderFollower {
                leader,
                peer_timeout_s,
                ..
            } => (Some(leader), peer_timeout_s),
            Strategy::Consensus { peer_timeout_s, .. } => (None, peer_timeout_s),
            _ => (None, f64::INFINITY),
        };
        let peer_timeout_ticks = if timeout_s.is_finite() {
            ((timeout_s / settings.dt_s).round() as u64).max(1)
        } else {
            u64::MAX
        };
        Vehicle {
            id,
            settings,
            law,
            leg: Leg::Circle,
            path_hint: None,
            track_segment: None,
            seq: 0,
            rejected_updates: 0,
            peers,
            leader,
            reference: None,
            silent: Vec::new(),
            peer_timeout_ticks,
            neighbours_changed: false,
            peer_losses: Vec::new(),
            outbox: None,
            peer_inbox: Vec::new(),
            peer_seq: 0,
        }
    }

    pub fn id(&self) -> u32 {
        self.id
    }

    pub fn law(&self) -> Option<&VpLaw> {
        self.law.as_ref()
    }

    /// Applies a virtual-point update addressed to this vehicle; invalid ones are counted and dropped.
    pub fn on_virtual_point(&mut self, msg: &VirtualPointMsg) {
        if msg.vehicle != self.id {
            self.rejected_updates += 1;
            return;
        }
        match msg.decode() {
            Ok(law) => self.set_law(law),
            Err(reason) => {
                self.rejected_updates += 1;
                tracing::warn!(
                    vehicle = self.id,
                    reason,
                    "dropped an invalid virtual-point update"
                );
            }
        }
    }

    /// The channels this vehicle listens to for peer states (empty for the paper's strategy).
    pub fn neighbours(&self) -> impl Iterator<Item = u32> + '_ {
        self.peers.iter().map(|p| p.id)
    }

    /// Whether the neighbours changed since the last call (a ring closed over a gap).
    pub fn take_neighbours_changed(&mut self) -> bool {
        std::mem::take(&mut self.neighbours_changed)
    }

    /// Leader–follower: the leader in office as this vehicle knows it.
    pub fn leader(&self) -> Option<u32> {
        self.leader
    }

    /// Whether this vehicle sends its state to its peers at its next control step.
    fn broadcasts(&self) -> bool {
        match self.settings.strategy {
            Strategy::LeaderFollower { .. } => self.leader == Some(self.id),
            other => other.broadcasts(self.id),
        }
    }

    /// Takes a neighbour's state; anything else is counted and dropped. It is used from the
    /// next control step after the one it describes: over iceoryx2 a faster neighbour's state
    /// of the current tick may already be here, and using it would make results depend on
    /// process scheduling.
    pub fn on_peer_state(&mut self, msg: &PeerStateMsg) {
        if msg.is_valid() && self.peers.iter().any(|p| p.id == msg.from) {
            self.peer_inbox.push(*msg);
        } else {
            self.rejected_updates += 1;
        }
    }

    /// Promotes the peer states that describe ticks before `tick`.
    fn settle_peer_states(&mut self, tick: u64) {
        let peers = &mut self.peers;
        self.peer_inbox.retain(|m| {
            if m.header.tick >= tick {
                return true;
            }
            if let Some(peer) = peers.iter_mut().find(|p| p.id == m.from) {
                let fresh = peer.ignore_until.is_none_or(|at| m.header.tick > at);
                if fresh && peer.last.is_none_or(|old| old.header.tick <= m.header.tick) {
                    peer.last = Some(*m);
                }
            }
            false
        });
    }

    /// Whether `peer` has been silent for longer than the timeout at `tick`.
    fn is_silent(&self, peer: &Peer, tick: u64) -> bool {
        let since = match (peer.last, peer.linked_at) {
            (Some(m), _) => m.header.tick,
            (None, Some(at)) => at,
            (None, None) => return false,
        };
        tick.saturating_sub(since) > self.peer_timeout_ticks
    }

    /// Takes silent neighbours for lost and answers as the strategy's literature does
    /// (docs/baselines.md): a follower holds or elects, a consensus graph drops the neighbour
    /// or closes the ring over it. `t_s` is the control step's time.
    fn watch_peers(&mut self, tick: u64, t_s: f64) {
        match self.settings.strategy {
            Strategy::LeaderFollower { on_leader_loss, .. } => {
                self.watch_leader(on_leader_loss, tick, t_s)
            }
            Strategy::Consensus { graph, .. } => self.watch_graph(graph, tick, t_s),
            _ => {}
        }
    }

    fn watch_leader(&mut self, rule: LeaderLoss, tick: u64, t_s: f64) {
        let Some(leader) = self.leader.filter(|&l| l != self.id) else {
            return;
        };
        let Some(index) = self.peers.iter().position(|p| p.id == leader) else {
            return;
        };
        let peer = &self.peers[index];
        // The leader in office: its states become the reference as they come.
        if let Some(m) = peer.last {
            if self
                .reference
                .is_none_or(|r| r.from != leader || r.header.tick < m.header.tick)
            {
                if let Some(record) = self
                    .peer_losses
                    .iter_mut()
                    .rev()
                    .find(|r| r.new_peer == Some(leader) && r.new_peer_heard_s.is_none())
                {
                    record.new_peer_heard_s = Some(t_s);
                }
                self.reference = Some(m);
            }
        }
        if self.silent.contains(&leader) || !self.is_silent(peer, tick) {
            return;
        }
        let last_heard_s = peer.last.map(|m| m.t_s);
        self.silent.push(leader);
        let mut record = PeerLoss {
            vehicle: self.id,
            peer: leader,
            was_leader: true,
            last_heard_s,
            detected_s: t_s,
            response: "hold".into(),
            new_peer: None,
            new_peer_heard_s: None,
        };
        if rule == LeaderLoss::Elect {
            let elected = elect_leader(self.settings.vehicles, &self.silent);
            record.response = "elect".into();
            record.new_peer = elected;
            self.leader = elected;
            if elected == Some(self.id) {
                record.new_peer_heard_s = Some(t_s);
            } else if let Some(p) = self.peers.iter_mut().find(|p| Some(p.id) == elected) {
                p.last = None;
                p.linked_at = Some(tick);
            }
            tracing::info!(
                vehicle = self.id,
                lost = leader,
                elected = ?elected,
                t_s,
                "leader silent: new leader elected"
            );
        } else {
            tracing::info!(
                vehicle = self.id,
                lost = leader,
                t_s,
                "leader silent: holding its last state"
            );
        }
        self.peer_losses.push(record);
    }

    fn watch_graph(&mut self, graph: ConsensusGraph, tick: u64, t_s: f64) {
        let mut i = 0;
        while i < self.peers.len() {
            if !self.is_silent(&self.peers[i], tick) {
                i += 1;
                continue;
            }
            let gone = self.peers.remove(i);
            self.silent.push(gone.id);
            self.neighbours_changed = true;
            let n = self.settings.vehicles;
            let replacement = match graph {
                ConsensusGraph::Complete => None,
                ConsensusGraph::Ring => {
                    ring_replacement(self.id, gone.id, gone.side, n, &self.silent)
                        .filter(|k| self.peers.iter().all(|p| p.id != *k))
                }
            };
            self.peer_losses.push(PeerLoss {
                vehicle: self.id,
                peer: gone.id,
                was_leader: false,
                last_heard_s: gone.last.map(|m| m.t_s),
                detected_s: t_s,
                response: if replacement.is_some() {
                    "ring"
                } else {
                    "drop"
                }
                .into(),
                new_peer: replacement,
                new_peer_heard_s: None,
            });
            if let Some(k) = replacement {
                let at = self.peers.partition_point(|p| p.id < k);
                self.peers.insert(
                    at,
                    Peer {
                        id: k,
                        last: None,
                        linked_at: Some(tick),
                        ignore_until: Some(tick),
                        side: gone.side,
                    },
                );
                if at <= i {
                    i += 1;
                }
            }
        }
        // The first state used from a new ring neighbour.
        for record in self
            .peer_losses
            .iter_mut()
            .filter(|r| r.new_peer_heard_s.is_none())
        {
            if let Some(k) = record.new_peer {
                if self.peers.iter().any(|p| p.id == k && p.last.is_some()) {
                    record.new_peer_heard_s = Some(t_s);
                }
            }
        }
    }

    /// The state to tell peers after the last control step (consumed).
    pub fn take_peer_state(&mut self) -> Option<PeerStateMsg> {
        self.outbox.take()
    }

    pub fn set_law(&mut self, law: VpLaw) {
        // A re-send of the law in force (periodic updates, or the tight virtual structure's
        // every-step update that only moves the structure along) must not restart the leg: a
        // joined vehicle would fall back to "joining". Only a new anchor resets progress.
        let same_anchor = match (self.law, law) {
            (Some(VpLaw::Track { offset: a, .. }), VpLaw::Track { offset: b, .. }) => a == b,
            (Some(old), new) => old == new,
            (None, _) => false,
        };
        if same_anchor {
            self.law = Some(law);
            return;
        }
        self.leg = match law {
            VpLaw::GoTo { .. } => Leg::Line,
            VpLaw::Track { .. } => Leg::Joining,
            VpLaw::Loiter { .. } | VpLaw::Follow => Leg::Circle,
        };
        self.law = Some(law);
        self.path_hint = None;
        self.track_segment = None;
    }

    /// One control step: state in, command out.
    pub fn on_state(&mut self, state: &StateMsg) -> CommandMsg {
        let mut command = CommandMsg::default();
        self.on_state_into(state, &mut command);
        command
    }

    /// [`Vehicle::on_state`] writing the command into `command`, for a caller that keeps it
    /// where it will read it (a copy of a command just written stalls on its stores).
    ///
    /// One step is: what the law asks for now ([`Vehicle::target`]), the direction controller
    /// on the desired path (eq. 11–12), and the command that carries both controllers' output.
    pub fn on_state_into(&mut self, state: &StateMsg, command: &mut CommandMsg) {
        if !self.peer_inbox.is_empty() {
            self.settle_peer_states(state.header.tick);
        }
        if !self.peers.is_empty() {
            self.watch_peers(state.header.tick, state.t_s);
        }
        let s = &self.settings;
        let hold = hold_speed_accel(
            &s.error_feedback,
            state.airspeed_mps,
            s.cruise_speed_mps,
            s.dt_s,
        );
        let Some(target) = self.target(state, hold) else {
            // No law yet (a vehicle that starts before the coordinator): fly straight.
            *command = self.command(state.header.tick, Steering::straight_ahead(state, hold));
            return;
        };
        let s = &self.settings;
        let own;
        let path: &Path = match target.path {
            DesiredPath::Circle {
                centre,
                radius_m,
                turn,
            } => {
                own = Path::circle(centre, radius_m, turn);
                &own
            }
            DesiredPath::Line { from, to } => {
                own = Path::line(from, to);
                &own
            }
            DesiredPath::Follow => s
                .follow_path
                .as_ref()
                .expect("Follow laws exist only with a follow path"),
            DesiredPath::Group => s
                .group_path
                .as_deref()
                .expect("Track laws exist only with a group path"),
        };
        let guidance = guide(
            path,
            &(state.position() - target.offset),
            &state.ground_velocity(),
            s.lookahead_m,
            self.path_hint,
        );
        // Only polyline queries take a hint (circles and lines leave it None).
        self.path_hint = guidance.aim.hint;
        if self.broadcasts() {
            let tracking_offset = target.vp_error.is_some().then_some(target.offset);
            self.outbox = Some(self.peer_state(state, tracking_offset));
        }
        let steering = Steering {
            stage: target.stage,
            lat_accel_mps2: guidance.lat_accel_mps2,
            along_accel_mps2: target.along_accel_mps2,
            reference: guidance.aim.point + target.offset,
            vp: target.vp,
            tracking_error_m: target.vp_error.unwrap_or(guidance.aim.distance_m),
        };
        *command = self.command(state.header.tick, steering);
    }

    /// What the law in force asks for at `state` (None: no law yet), advancing the vehicle's
    /// progress within it (line to circle, joining to tracking). `hold` is the speed-hold
    /// acceleration, the along-track command everywhere but on the moving structure, where the
    /// error controller (eq. 13–15) replaces it.
    fn target(&mut self, state: &StateMsg, hold: f64) -> Option<Target> {
        let position = state.position();
        let s = &self.settings;
        let on_own_path = |stage, path, vp| Target {
            stage,
            path,
            offset: Vec2::zeros(),
            vp,
            vp_error: None,
            along_accel_mps2: hold,
        };
        Some(match self.law? {
            VpLaw::Loiter {
                centre,
                radius_m,
                turn,
                stage,
            } => on_own_path(
                stage,
                DesiredPath::Circle {
                    centre,
                    radius_m,
                    turn,
                },
                centre,
            ),
            VpLaw::Follow => Target {
                stage: Stage::Follow,
                path: DesiredPath::Follow,
                offset: Vec2::zeros(),
                vp: position,
                vp_error: None,
                along_accel_mps2: hold,
            },
            VpLaw::GoTo {
                from,
                centre,
                radius_m,
                turn,
            } => {
                if self.leg == Leg::Line && (position - centre).norm() <= radius_m {
                    self.leg = Leg::Circle;
                    self.path_hint = None;
                }
                match self.leg {
                    Leg::Line => on_own_path(
                        Stage::Transit,
                        DesiredPath::Line { from, to: centre },
                        centre,
                    ),
                    _ => on_own_path(
                        Stage::ServeA,
                        DesiredPath::Circle {
                            centre,
                            radius_m,
                            turn,
                        },
                        centre,
                    ),
                }
            }
            VpLaw::Track {
                offset,
                t_start_s,
                s_start_m,
                speed_mps,
                end_radius_m,
                turn,
            } => {
                let group = s
                    .group_path
                    .as_ref()
                    .expect("Track laws exist only with a group path");
                let Path::Polyline(polyline) = &**group else {
                    unreachable!("the group path is a polyline")
                };
                let (mut point, segment) = track_point_near(
                    polyline,
                    offset,
                    t_start_s,
                    s_start_m,
                    speed_mps,
                    state.t_s,
                    self.track_segment,
                );
                self.track_segment = Some(segment);
                self.blend_with_peers(&mut point, offset, state.t_s);
                if point.arrived {
                    if self.leg != Leg::Circle {
                        self.leg = Leg::Circle;
                        self.path_hint = None;
                    }
                    on_own_path(
                        Stage::ServeB,
                        DesiredPath::Circle {
                            centre: point.position,
                            radius_m: end_radius_m,
                            turn,
                        },
                        point.position,
                    )
                } else {
                    let distance = (position - point.position).norm();
                    if self.leg == Leg::Joining && distance <= s.join_tolerance_m {
                        self.leg = Leg::Tracking;
                    }
                    let along_accel_mps2 = track_accel(
                        &s.error_feedback,
                        s.lookahead_m,
                        &Motion {
                            position,
                            velocity: state.ground_velocity(),
                        },
                        state.airspeed_mps,
                        &Motion {
                            position: point.position,
                            velocity: point.velocity,
                        },
                        s.dt_s,
                    );
                    let stage = if self.leg == Leg::Joining {
                        Stage::Join
                    } else {
                        Stage::Transfer
                    };
                    // The slot's path is the group path moved by the offset; querying the group
                    // path at (p − offset) spares every vehicle a copy of it.
                    Target {
                        stage,
                        path: DesiredPath::Group,
                        offset,
                        vp: point.position,
                        vp_error: Some(distance),
                        along_accel_mps2,
                    }
                }
            }
        })
    }

    fn peer_state(&mut self, state: &StateMsg, tracking_offset: Option<Vec2>) -> PeerStateMsg {
        let header = Header::new(self.id, self.peer_seq, state.header.tick);
        self.peer_seq += 1;
        let offset = tracking_offset.unwrap_or_else(Vec2::zeros);
        PeerStateMsg {
            header,
            from: self.id,
            tracking: u32::from(tracking_offset.is_some()),
            t_s: state.t_s,
            x_m: state.x_m,
            y_m: state.y_m,
            vx_mps: state.ground_vx_mps,
            vy_mps: state.ground_vy_mps,
            offset_x_m: offset.x,
            offset_y_m: offset.y,
        }
    }

    /// Baseline strategies replace or blend the law's virtual point with what peers say:
    /// leader–follower holds the slot offset to the leader's (extrapolated) position; consensus
    /// blends with the formation centre the neighbours imply. Peer states are one step old, so
    /// each is extrapolated to `t` with its velocity.
    fn blend_with_peers(&self, point: &mut MovingPoint, offset: Vec2, t: f64) {
        if point.arrived {
            return;
        }
        let implied_centre = |p: &PeerStateMsg| {
            let velocity = vec2(p.vx_mps, p.vy_mps);
            (
                vec2(p.x_m, p.y_m) + velocity * (t - p.t_s) - vec2(p.offset_x_m, p.offset_y_m),
                velocity,
            )
        };
        match self.settings.strategy {
            Strategy::LeaderFollower { .. } => {
                // The leader in office flies its own law.
                if self.leader == Some(self.id) {
                    return;
                }
                if let Some((centre, velocity)) = self
                    .reference
                    .filter(|p| p.tracking == 1)
                    .map(|p| implied_centre(&p))
                {
                    point.position = centre + offset;
                    point.velocity = velocity;
                }
            }
            Strategy::Consensus { weight, .. } => {
                let (mut sum, mut n) = (Vec2::zeros(), 0usize);
                for p in self
                    .peers
                    .iter()
                    .filter_map(|p| p.last.filter(|p| p.tracking == 1))
                {
                    sum += implied_centre(&p).0;
                    n += 1;
                }
                if n > 0 {
                    let consensus = sum / n as f64 + offset;
                    point.position = (1.0 - weight) * point.position + weight * consensus;
                }
            }
            Strategy::LooseCoupling | Strategy::TightVirtualStructure { .. } => {}
        }
    }

    fn command(&mut self, tick: u64, steering: Steering) -> CommandMsg {
        let header = Header::new(self.id, self.seq, tick);
        self.seq += 1;
        CommandMsg {
            header,
            vehicle: self.id,
            stage: steering.stage.code(),
            lat_accel_mps2: steering.lat_accel_mps2,
            along_accel_mps2: steering.along_accel_mps2,
            ref_x_m: steering.reference.x,
            ref_y_m: steering.reference.y,
            vp_x_m: steering.vp.x,
            vp_y_m: steering.vp.y,
            tracking_error_m: steering.tracking_error_m,
        }
    }
}
