//! What the roles do when something fails, as plain state machines shared by both engines:
//! the plant's view of which controllers are alive and the failsafe autopilot it flies on
//! orphaned airframes ([`PlantFaults`]), the coordinator's view of the fleet ([`FleetView`]),
//! and the faulty network between coordinator and vehicles that drop/delay windows inject
//! ([`UpdateNetwork`]). The validation of received messages is [`crate::roles::inbox`].
use crate::core::assignment::{assign, Assignment, AssignmentCost, AssignmentError};
use crate::core::config::Strategy;
use crate::core::faults::{Failsafe, Fate, LossPolicy, UpdateFaults};
use crate::core::geometry::{vec2, Turn, Vec2};
use crate::core::mission::{MissionPlan, PlanKind, Stage, VpLaw};
use crate::roles::inbox::{admit_command_in, OrderSlot, Ordering, Rejections};
use crate::roles::messages::{
    CommandMsg, FleetEventMsg, Header, VirtualPointMsg, FLEET_VEHICLE_LOST, FLEET_VEHICLE_REJOINED,
};
use crate::roles::telemetry::Status;
use crate::roles::vehicle::{Vehicle, VehicleSettings};

/// A change of the fleet, as the plant tells the coordinator.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum FleetEvent {
    Lost(u32),
    Rejoined(u32),
}

impl FleetEvent {
    pub fn vehicle(self) -> u32 {
        match self {
            FleetEvent::Lost(v) | FleetEvent::Rejoined(v) => v,
        }
    }

    pub fn encode(self, header: Header, noticed_tick: u64) -> FleetEventMsg {
        let (vehicle, event) = match self {
            FleetEvent::Lost(v) => (v, FLEET_VEHICLE_LOST),
            FleetEvent::Rejoined(v) => (v, FLEET_VEHICLE_REJOINED),
        };
        FleetEventMsg {
            header,
            vehicle,
            event,
            noticed_tick,
        }
    }

    pub fn decode(msg: &FleetEventMsg) -> Option<FleetEvent> {
        match msg.event {
            FLEET_VEHICLE_LOST => Some(FleetEvent::Lost(msg.vehicle)),
            FLEET_VEHICLE_REJOINED => Some(FleetEvent::Rejoined(msg.vehicle)),
            _ => None,
        }
    }
}

/// The plant's knowledge of who flies each airframe, the failsafe autopilots it runs for
/// orphaned ones, and the validation of the commands it receives.
#[derive(Debug)]
pub struct PlantFaults {
    status: Vec<Status>,
    pilots: Vec<Option<Vehicle>>,
    failsafe: Failsafe,
    radius_m: f64,
    turn: Turn,
    settings: Option<VehicleSettings>,
    order: Ordering,
    pub rejected: Rejections,
}

impl PlantFaults {
    pub fn new(vehicles: usize) -> Self {
        PlantFaults {
            status: vec![Status::Ok; vehicles],
            pilots: (0..vehicles).map(|_| None).collect(),
            failsafe: Failsafe::HoldLast,
            radius_m: 150.0,
            turn: Turn::Ccw,
            settings: None,
            order: Ordering::default(),
            rejected: Rejections::default(),
        }
    }

    /// Chooses the failsafe. `circle` needs the controller settings of the run (its autopilot
    /// is the same guidance law the vehicles fly); without them it degrades to `hold_last`.
    pub fn configure(
        &mut self,
        failsafe: Failsafe,
        radius_m: f64,
        turn: Turn,
        settings: VehicleSettings,
    ) {
        let mut settings = settings;
        // The failsafe talks to nobody.
        settings.strategy = Strategy::LooseCoupling;
        self.failsafe = failsafe;
        self.radius_m = radius_m;
        self.turn = turn;
        self.settings = Some(settings);
    }

    pub fn failsafe(&self) -> Failsafe {
        self.failsafe
    }

    pub fn status(&self, vehicle: usize) -> Status {
        self.status.get(vehicle).copied().unwrap_or(Status::Lost)
    }

    /// Whether the vehicle's own controller flies it (the plant waits for its command).
    pub fn is_live(&self, vehicle: usize) -> bool {
        self.status(vehicle) == Status::Ok
    }

    pub fn live_count(&self) -> usize {
        self.status.iter().filter(|s| **s == Status::Ok).count()
    }

    /// Takes the airframe away from its dead controller; `position` and `heading_rad` are where
    /// it is. Returns false if it was not live.
    pub fn mark_lost(&mut self, vehicle: usize, position: Vec2, heading_rad: f64) -> bool {
        if !self.is_live(vehicle) {
            return false;
        }
        let failsafe = match (&self.settings, self.failsafe) {
            (None, Failsafe::Circle) => Failsafe::HoldLast,
            (_, f) => f,
        };
        self.status[vehicle] = match failsafe {
            Failsafe::Remove => Status::Lost,
            _ => Status::Failsafe,
        };
        if let (Failsafe::Circle, Some(settings)) = (failsafe, &self.settings) {
            // Centre on the turning side, so that the airframe is already on the circle.
            let side = vec2(-heading_rad.sin(), heading_rad.cos()) * self.turn.sign();
            let mut pilot = Vehicle::new(vehicle as u32, settings.clone());
            pilot.set_law(VpLaw::Loiter {
                centre: position + self.radius_m * side,
                radius_m: self.radius_m,
                turn: self.turn,
                stage: Stage::Lost,
            });
            self.pilots[vehicle] = Some(pilot);
        }
        true
    }

    /// Gives the airframe back to a restarted controller. False if it was not flying on the
    /// failsafe (live already, or removed).
    pub fn revive(&mut self, vehicle: usize) -> bool {
        if self.status(vehicle) != Status::Failsafe {
            return false;
        }
        self.status[vehicle] = Status::Ok;
        self.pilots[vehicle] = None;
        // The new process numbers its commands from 0 again.
        self.order.forget(vehicle);
        true
    }

    /// Who flies each airframe, the command-order slots of its controllers (one each, to admit
    /// from several threads) and the rejection counts: what admitting a whole tick's commands
    /// at once needs, borrowed apart.
    pub fn admission(&mut self, vehicles: usize) -> (&[Status], &mut [OrderSlot], &mut Rejections) {
        (
            &self.status,
            self.order.slots_mut(vehicles),
            &mut self.rejected,
        )
    }

    /// The failsafe autopilot of `vehicle`, if it runs one.
    pub fn pilot(&mut self, vehicle: usize) -> Option<&mut Vehicle> {
        self.pilots.get_mut(vehicle).and_then(Option::as_mut)
    }

    /// Validates a command for the current `tick` of a fleet of `vehicles`; returns why not.
    #[inline(always)]
    pub fn admit_command(
        &mut self,
        cmd: &CommandMsg,
        tick: u64,
        vehicles: usize,
    ) -> Result<(), &'static str> {
        let index = cmd.vehicle as usize;
        let status = self.status(index);
        // An unknown vehicle has no slot (and `check_command` refuses it before any is read).
        let mut unknown = None;
        let slot = self
            .order
            .slots_mut(vehicles)
            .get_mut(index)
            .unwrap_or(&mut unknown);
        let verdict = admit_command_in(cmd, tick, vehicles, status, slot);
        if let Err(reason) = verdict {
            self.rejected.count(reason);
        }
        verdict
    }
}

/// The coordinator's view of the fleet: who is lost, where it was last meant to be, and how
/// the formation answers a loss.
#[derive(Debug, Clone, PartialEq)]
pub struct FleetView {
    pub lost: Vec<bool>,
    /// The virtual point a lost vehicle was following when it was lost (where its failsafe
    /// keeps the airframe): the position the assignment uses when it rejoins.
    pub last_known: Vec<Option<Vec2>>,
    pub policy: LossPolicy,
    /// The configured slot offsets (re-forming starts from these, not from an earlier re-form).
    pub configured_offsets: Vec<Vec2>,
    /// When the fault handling issued each vehicle's current straight-line (GoTo) law; None:
    /// the mission's assignment did, at t1.
    pub goto_issued_s: Vec<Option<f64>>,
    /// How fast vehicles fly a straight line (where a transiting vehicle is, is estimated from
    /// it); None: the group speed.
    pub cruise_speed_mps: Option<f64>,
}

impl FleetView {
    pub fn new(plan: &MissionPlan) -> Self {
        let configured_offsets = match &plan.kind {
            PlanKind::Formation(f) => f.slot_offsets.clone(),
            PlanKind::Follow(_) => Vec::new(),
        };
        FleetView {
            lost: vec![false; plan.vehicles],
            last_known: vec![None; plan.vehicles],
            policy: LossPolicy::default(),
            configured_offsets,
            goto_issued_s: vec![None; plan.vehicles],
            cruise_speed_mps: None,
        }
    }

    pub fn is_lost(&self, vehicle: usize) -> bool {
        self.lost.get(vehicle).copied().unwrap_or(false)
    }

    pub fn alive(&self) -> impl Iterator<Item = usize> + '_ {
        (0..self.lost.len()).filter(|&v| !self.lost[v])
    }

    /// The assignment of eq. 4–10 over the live vehicles only; pairs name vehicle ids. With
    /// nobody lost it is exactly [`assign`] (so fault-free runs are unchanged bit for bit).
    pub fn assign_alive(
        &self,
        positions: &[Vec2],
        slots: &[Vec2],
        cost: AssignmentCost,
    ) -> Result<Assignment, AssignmentError> {
        if !self.lost.iter().any(|l| *l) {
            return assign(positions, slots, cost);
        }
        let alive: Vec<usize> = self.alive().filter(|&v| v < positions.len()).collect();
        let subset: Vec<Vec2> = alive.iter().map(|&v| positions[v]).collect();
        let mut solved = assign(&subset, slots, cost)?;
        for pair in &mut solved.pairs {
            pair.0 = alive[pair.0];
        }
        solved.pairs.sort_unstable();
        Ok(solved)
    }
}

/// The network between coordinator and vehicles under drop/delay windows: a pure function of
/// the updates and the schedule, so both engines lose the same updates.
#[derive(Debug, Clone)]
pub struct UpdateNetwork {
    faults: UpdateFaults,
    delayed: Vec<(u64, VirtualPointMsg)>,
    pub dropped: u64,
    pub delayed_count: u64,
}

impl UpdateNetwork {
    pub fn new(faults: UpdateFaults) -> Self {
        UpdateNetwork {
            faults,
            delayed: Vec::new(),
            dropped: 0,
            delayed_count: 0,
        }
    }

    /// Applies the windows to the updates the coordinator issued at `tick` (in place) and puts
    /// the delayed updates now due in front of them (they are older).
    pub fn pass(&mut self, tick: u64, updates: &mut Vec<VirtualPointMsg>) {
        if self.faults.is_empty() {
            return;
        }
        let mut out: Vec<VirtualPointMsg> = Vec::with_capacity(updates.len());
        let mut due = Vec::new();
        self.delayed.retain(|(at, msg)| {
            if *at <= tick {
                due.push(*msg);
                false
            } else {
                true
            }
        });
        out.extend(due);
        for msg in updates.drain(..) {
            match self.faults.fate(tick, msg.vehicle, msg.header.seq) {
                Fate::Deliver => out.push(msg),
                Fate::Drop => self.dropped += 1,
                Fate::DelayUntil(at) => {
                    self.delayed_count += 1;
                    self.delayed.push((at, msg));
                }
            }
        }
        *updates = out;
    }

    /// The next tick at which a delayed update must go out (`u64::MAX`: none pending).
    pub fn next_release(&self) -> u64 {
        self.delayed
            .iter()
            .map(|(at, _)| *at)
            .min()
            .unwrap_or(u64::MAX)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::config::Config;
    use crate::core::faults::{FaultEvent, FaultKind, FaultTarget, FaultsConfig};
    use crate::roles::messages::COORDINATOR_ID;

    fn command(vehicle: u32, seq: u64, tick: u64) -> CommandMsg {
        CommandMsg::for_test(vehicle, seq, tick)
    }

    #[test]
    fn every_kind_of_bad_command_is_refused_and_counted_by_reason() {
        let mut faults = PlantFaults::new(3);
        assert_eq!(faults.admit_command(&command(1, 0, 5), 5, 3), Ok(()));
        let bad = [
            (
                CommandMsg {
                    header: Header {
                        version: 9,
                        ..command(1, 1, 5).header
                    },
                    ..command(1, 1, 5)
                },
                "version",
            ),
            (command(7, 1, 5), "out_of_range"),
            (
                CommandMsg {
                    vehicle: 2,
                    ..command(1, 1, 5)
                },
                "sender",
            ),
            (
                CommandMsg {
                    lat_accel_mps2: f64::NAN,
                    ..command(1, 1, 5)
                },
                "non_finite",
            ),
            (
                CommandMsg {
                    vp_x_m: f64::INFINITY,
                    ..command(1, 1, 5)
                },
                "non_finite",
            ),
            (
                CommandMsg {
                    stage: 99,
                    ..command(1, 1, 5)
                },
                "out_of_range",
            ),
            (command(1, 1, 4), "stale_tick"),
            (command(1, 0, 5), "sequence"),
        ];
        for (cmd, reason) in bad {
            assert_eq!(faults.admit_command(&cmd, 5, 3), Err(reason), "{cmd:?}");
        }
        assert_eq!(faults.rejected.total(), 8);
        assert_eq!(faults.rejected.get("non_finite"), 2);
        assert!(faults.mark_lost(2, Vec2::zeros(), 0.0));
        assert_eq!(
            faults.admit_command(&command(2, 0, 5), 5, 3),
            Err("not_alive")
        );
        assert!(faults.revive(2));
        assert_eq!(faults.admit_command(&command(2, 0, 5), 5, 3), Ok(()));
    }

    #[test]
    fn a_removed_airframe_cannot_be_revived_and_a_live_one_cannot_be_lost_twice() {
        let mut faults = PlantFaults::new(2);
        faults.configure(Failsafe::Remove, 100.0, Turn::Ccw, settings());
        assert!(faults.mark_lost(0, Vec2::zeros(), 0.0));
        assert!(!faults.mark_lost(0, Vec2::zeros(), 0.0));
        assert_eq!(faults.status(0), Status::Lost);
        assert!(!faults.revive(0));
        assert!(!faults.revive(1), "vehicle 1 is live: nothing to revive");
        assert_eq!(faults.live_count(), 1);
    }

    fn settings() -> VehicleSettings {
        let config = Config::paper();
        let plan = MissionPlan::from_config(&config).unwrap();
        VehicleSettings::from_config(&plan, &config)
    }

    #[test]
    fn the_circle_failsafe_centres_its_circle_on_the_turning_side() {
        let mut faults = PlantFaults::new(1);
        faults.configure(Failsafe::Circle, 150.0, Turn::Ccw, settings());
        // Flying north (heading π/2) and turning left: the centre is to the west.
        assert!(faults.mark_lost(0, vec2(10.0, 20.0), std::f64::consts::FRAC_PI_2));
        let Some(VpLaw::Loiter {
            centre,
            radius_m,
            stage,
            ..
        }) = faults.pilot(0).unwrap().law().copied()
        else {
            panic!("the failsafe loiters")
        };
        assert!((centre - vec2(-140.0, 20.0)).norm() < 1e-9, "{centre:?}");
        assert_eq!((radius_m, stage), (150.0, Stage::Lost));
    }

    #[test]
    fn the_network_drops_and_delays_what_the_schedule_says_and_releases_in_time() {
        let config = FaultsConfig {
            events: vec![
                FaultEvent {
                    t_s: 10.0,
                    kind: FaultKind::DropUpdates,
                    target: FaultTarget::Vehicle,
                    id: Some(1),
                    duration_s: Some(5.0),
                    fraction: Some(1.0),
                    delay_s: None,
                },
                FaultEvent {
                    t_s: 10.0,
                    kind: FaultKind::DelayUpdates,
                    target: FaultTarget::Vehicle,
                    id: Some(2),
                    duration_s: Some(5.0),
                    fraction: Some(1.0),
                    delay_s: Some(3.0),
                },
            ],
            ..Default::default()
        };
        let mut net = UpdateNetwork::new(config.update_faults(1.0, 1));
        let law = VpLaw::Follow;
        let mut updates: Vec<VirtualPointMsg> = (0..3)
            .map(|v| VirtualPointMsg::encode(Header::new(COORDINATOR_ID, v as u64, 11), v, &law))
            .collect();
        net.pass(11, &mut updates);
        assert_eq!(
            updates.iter().map(|u| u.vehicle).collect::<Vec<_>>(),
            vec![0]
        );
        assert_eq!(
            (net.dropped, net.delayed_count, net.next_release()),
            (1, 1, 14)
        );
        let mut later = Vec::new();
        net.pass(13, &mut later);
        assert!(later.is_empty());
        net.pass(14, &mut later);
        assert_eq!(
            later
                .iter()
                .map(|u| (u.vehicle, u.header.tick))
                .collect::<Vec<_>>(),
            vec![(2, 11)]
        );
        assert_eq!(net.next_release(), u64::MAX);
    }

    #[test]
    fn assignment_of_the_survivors_names_vehicle_ids_and_skips_the_lost() {
        let config = Config::paper();
        let plan = MissionPlan::from_config(&config).unwrap();
        let mut view = FleetView::new(&plan);
        let positions: Vec<Vec2> = (0..6).map(|k| vec2(k as f64 * 100.0, 0.0)).collect();
        let slots: Vec<Vec2> = (0..5).map(|k| vec2(k as f64 * 100.0 + 1.0, 0.0)).collect();
        view.lost[2] = true;
        let a = view
            .assign_alive(&positions, &slots, AssignmentCost::Distance)
            .unwrap();
        assert_eq!(
            a.pairs.iter().map(|p| p.0).collect::<Vec<_>>(),
            vec![0, 1, 3, 4, 5]
        );
        assert!(a.slot_of(2).is_none());
    }
}
