//! The vehicle role: one UAV-BS's onboard controller (direction controller + error controller).
//! It knows its own state and its virtual-point law, nothing of the other vehicles.
use crate::core::config::{Config, Strategy};
use crate::core::error_feedback::{hold_speed_accel, track_accel, ErrorFeedbackParams, Motion};
use crate::core::geometry::{vec2, Vec2};
use crate::core::guidance::guide;
use crate::core::mission::{track_point_near, MissionPlan, MovingPoint, PlanKind, Stage, VpLaw};
use crate::core::path::{Path, PathHint};
use crate::roles::messages::{CommandMsg, Header, PeerStateMsg, StateMsg, VirtualPointMsg};
use std::borrow::Cow;
use std::sync::Arc;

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
    /// Latest state heard from each neighbour (baseline strategies), in id order.
    peers: Vec<(u32, Option<PeerStateMsg>)>,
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
        let peers = settings
            .strategy
            .neighbours(id, settings.vehicles)
            .into_iter()
            .map(|j| (j, None))
            .collect();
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
        self.peers.iter().map(|(j, _)| *j)
    }

    /// Takes a neighbour's state; anything else is counted and dropped. It is used from the
    /// next control step after the one it describes: over iceoryx2 a faster neighbour's state
    /// of the current tick may already be here, and using it would make results depend on
    /// process scheduling.
    pub fn on_peer_state(&mut self, msg: &PeerStateMsg) {
        if msg.is_valid() && self.peers.iter().any(|(j, _)| *j == msg.from) {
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
            if let Some((_, slot)) = peers.iter_mut().find(|(j, _)| *j == m.from) {
                if slot.is_none_or(|old| old.header.tick <= m.header.tick) {
                    *slot = Some(*m);
                }
            }
            false
        });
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
    pub fn on_state_into(&mut self, state: &StateMsg, command: &mut CommandMsg) {
        if !self.peer_inbox.is_empty() {
            self.settle_peer_states(state.header.tick);
        }
        let position = state.position();
        let velocity = state.ground_velocity();
        let t = state.t_s;
        let s = &self.settings;
        let mut along = hold_speed_accel(
            &s.error_feedback,
            state.airspeed_mps,
            s.cruise_speed_mps,
            s.dt_s,
        );
        // (stage, desired path, offset of the path from the shared group path, virtual point,
        // tracking error when it is the distance to the virtual point rather than to the path)
        let (stage, path, offset, vp, vp_error): (Stage, Cow<Path>, Vec2, Vec2, Option<f64>) =
            match self.law {
                None => {
                    // No law yet (a vehicle that starts before the coordinator): fly straight.
                    *command = self.command(
                        state.header.tick,
                        Stage::Spare,
                        0.0,
                        along,
                        position,
                        position,
                        0.0,
                    );
                    return;
                }
                Some(VpLaw::Loiter {
                    centre,
                    radius_m,
                    turn,
                    stage,
                }) => (
                    stage,
                    Cow::Owned(Path::circle(centre, radius_m, turn)),
                    Vec2::zeros(),
                    centre,
                    None,
                ),
                Some(VpLaw::Follow) => {
                    let path = s
                        .follow_path
                        .as_ref()
                        .expect("Follow laws exist only with a follow path");
                    (
                        Stage::Follow,
                        Cow::Borrowed(path),
                        Vec2::zeros(),
                        position,
                        None,
                    )
                }
                Some(VpLaw::GoTo {
                    from,
                    centre,
                    radius_m,
                    turn,
                }) => {
                    if self.leg == Leg::Line && (position - centre).norm() <= radius_m {
                        self.leg = Leg::Circle;
                        self.path_hint = None;
                    }
                    match self.leg {
                        Leg::Line => (
                            Stage::Transit,
                            Cow::Owned(Path::line(from, centre)),
                            Vec2::zeros(),
                            centre,
                            None,
                        ),
                        _ => (
                            Stage::ServeA,
                            Cow::Owned(Path::circle(centre, radius_m, turn)),
                            Vec2::zeros(),
                            centre,
                            None,
                        ),
                    }
                }
                Some(VpLaw::Track {
                    offset,
                    t_start_s,
                    s_start_m,
                    speed_mps,
                    end_radius_m,
                    turn,
                }) => {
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
                        t,
                        self.track_segment,
                    );
                    self.track_segment = Some(segment);
                    self.blend_with_peers(&mut point, offset, t);
                    if point.arrived {
                        if self.leg != Leg::Circle {
                            self.leg = Leg::Circle;
                            self.path_hint = None;
                        }
                        (
                            Stage::ServeB,
                            Cow::Owned(Path::circle(point.position, end_radius_m, turn)),
                            Vec2::zeros(),
                            point.position,
                            None,
                        )
                    } else {
                        let distance = (position - point.position).norm();
                        if self.leg == Leg::Joining && distance <= s.join_tolerance_m {
                            self.leg = Leg::Tracking;
                        }
                        along = track_accel(
                            &s.error_feedback,
                            s.lookahead_m,
                            &Motion { position, velocity },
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
                        (
                            stage,
                            Cow::Borrowed(&**group),
                            offset,
                            point.position,
                            Some(distance),
                        )
                    }
                }
            };
        let guidance = guide(
            &path,
            &(position - offset),
            &velocity,
            s.lookahead_m,
            self.path_hint,
        );
        // Only polyline queries take a hint (circles and lines leave it None).
        self.path_hint = guidance.aim.hint;
        let error = vp_error.unwrap_or(guidance.aim.distance_m);
        if self.settings.strategy.broadcasts(self.id) {
            self.outbox = Some(self.peer_state(state, vp_error.is_some().then_some(offset)));
        }
        *command = self.command(
            state.header.tick,
            stage,
            guidance.lat_accel_mps2,
            along,
            guidance.aim.point + offset,
            vp,
            error,
        );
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
        let mut implied_centres = self
            .peers
            .iter()
            .filter_map(|(_, p)| p.filter(|p| p.tracking == 1))
            .map(|p| {
                let velocity = vec2(p.vx_mps, p.vy_mps);
                (
                    vec2(p.x_m, p.y_m) + velocity * (t - p.t_s) - vec2(p.offset_x_m, p.offset_y_m),
                    velocity,
                )
            });
        match self.settings.strategy {
            Strategy::LeaderFollower { .. } => {
                if let Some((centre, velocity)) = implied_centres.next_back() {
                    point.position = centre + offset;
                    point.velocity = velocity;
                }
            }
            Strategy::Consensus { weight, .. } => {
                let (mut sum, mut n) = (Vec2::zeros(), 0usize);
                for (centre, _) in implied_centres {
                    sum += centre;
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

    #[allow(clippy::too_many_arguments)]
    fn command(
        &mut self,
        tick: u64,
        stage: Stage,
        lat: f64,
        along: f64,
        reference: Vec2,
        vp: Vec2,
        error: f64,
    ) -> CommandMsg {
        let header = Header::new(self.id, self.seq, tick);
        self.seq += 1;
        CommandMsg {
            header,
            vehicle: self.id,
            stage: stage.code(),
            lat_accel_mps2: lat,
            along_accel_mps2: along,
            ref_x_m: reference.x,
            ref_y_m: reference.y,
            vp_x_m: vp.x,
            vp_y_m: vp.y,
            tracking_error_m: error,
        }
    }
}
