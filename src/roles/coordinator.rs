//! The coordinator role: runs the mission timeline, solves the assignment (eq. 4–10) and issues
//! virtual-point laws. In the spirit of loose coupling it never asks where vehicles are: what it
//! needs (the positions the assignment starts from) it derives from the laws it has issued.
use crate::core::assignment::AssignmentCost;
use crate::core::config::{Strategy, UpdatePolicy};
use crate::core::geometry::{vec2, Vec2};
use crate::core::mission::{track_point, FormationPlan, MissionPlan, PlanKind, Stage, VpLaw};
use crate::roles::failsafe::{FleetEvent, FleetView};
use crate::roles::messages::{Header, PeerStateMsg, VirtualPointMsg, COORDINATOR_ID};
use serde::{Deserialize, Serialize};

/// One solved assignment, as reported in summary.json.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AssignmentEvent {
    pub t_s: f64,
    /// One [x, y] per vehicle id: the positions the solver used.
    pub positions: Vec<[f64; 2]>,
    /// One [x, y] per slot.
    pub slots: Vec<[f64; 2]>,
    /// [vehicle, slot] pairs.
    pub pairs: Vec<[usize; 2]>,
    pub total_distance_m: f64,
    pub cost: f64,
}

/// What the coordinator does at a point of the mission timeline.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MissionEvent {
    /// t0: every vehicle circles its start point (or, single-vehicle, follows its path).
    Start,
    /// t1: solve the assignment and send vehicles to their slots.
    Assign,
    /// t2: the formation starts along the group path.
    Transfer,
}

fn timeline(plan: &MissionPlan) -> Vec<(u64, MissionEvent)> {
    match &plan.kind {
        PlanKind::Follow(_) => vec![(0, MissionEvent::Start)],
        PlanKind::Formation(f) => {
            let mut events = vec![
                (0, MissionEvent::Start),
                (f.assign_tick, MissionEvent::Assign),
                (f.transfer_tick, MissionEvent::Transfer),
            ];
            // Stable: events due at the same tick keep their mission order.
            events.sort_by_key(|&(tick, _)| tick);
            events
        }
    }
}

#[derive(Debug)]
pub struct Coordinator {
    dt_s: f64,
    kind: PlanKind,
    cost: AssignmentCost,
    /// Ticks between periodic re-sends of every law (None: event-driven only).
    resend_every_ticks: Option<u64>,
    /// Mission events in tick order, and the index of the next one to run.
    timeline: Vec<(u64, MissionEvent)>,
    next_event: usize,
    laws: Vec<Option<VpLaw>>,
    slot_of: Vec<Option<usize>>,
    assignments: Vec<AssignmentEvent>,
    seq: u64,
    strategy: Strategy,
    min_structure_speed_mps: f64,
    /// Latest position report of each vehicle (tight virtual structure).
    reports: Vec<Option<PeerStateMsg>>,
    pub rejected_reports: u64,
    /// Who is lost, and how the formation answers it (see the fault impl block below).
    fleet: FleetView,
}

impl Coordinator {
    /// `min_structure_speed_mps`: the tight virtual structure never slows below it (a fixed wing
    /// cannot fly slower than its minimum speed, so a slower structure would run away from it).
    pub fn new(
        plan: &MissionPlan,
        cost: AssignmentCost,
        policy: UpdatePolicy,
        strategy: Strategy,
        min_structure_speed_mps: f64,
    ) -> Coordinator {
        let resend_every_ticks = match (strategy, policy) {
            // The classical virtual structure answers every vehicle every control step.
            (Strategy::TightVirtualStructure { .. }, _) => Some(1),
            (_, UpdatePolicy::Event) => None,
            (_, UpdatePolicy::Periodic { rate_hz }) => {
                Some(((1.0 / (rate_hz * plan.dt_s)).round() as u64).max(1))
            }
        };
        Coordinator {
            dt_s: plan.dt_s,
            kind: plan.kind.clone(),
            cost,
            resend_every_ticks,
            timeline: timeline(plan),
            next_event: 0,
            laws: vec![None; plan.vehicles],
            slot_of: vec![None; plan.vehicles],
            assignments: Vec::new(),
            seq: 0,
            strategy,
            min_structure_speed_mps,
            reports: vec![None; plan.vehicles],
            rejected_reports: 0,
            fleet: FleetView::new(plan),
        }
    }

    pub fn listens_to_peers(&self) -> bool {
        self.strategy.coordinator_listens()
    }

    /// A vehicle's position report (tight virtual structure only); others are counted and dropped.
    pub fn on_peer_state(&mut self, msg: &PeerStateMsg) {
        match self.reports.get_mut(msg.from as usize) {
            Some(slot) if msg.is_valid() && self.strategy.coordinator_listens() => {
                *slot = Some(*msg)
            }
            _ => self.rejected_reports += 1,
        }
    }

    /// Tight virtual structure: move the structure on along the group path at a speed reduced
    /// by the vehicles' mean reported position error, so the structure waits for stragglers.
    fn advance_structure(&mut self, t_s: f64) {
        let Strategy::TightVirtualStructure { feedback_per_m } = self.strategy else {
            return;
        };
        let PlanKind::Formation(plan) = &self.kind else {
            return;
        };
        let (mut sum, mut n) = (0.0, 0usize);
        for (law, report) in self.laws.iter().zip(&self.reports) {
            if let (
                Some(VpLaw::Track {
                    offset,
                    t_start_s,
                    s_start_m,
                    speed_mps,
                    ..
                }),
                Some(r),
            ) = (law, report)
            {
                let vp = track_point(
                    &plan.group_path,
                    *offset,
                    *t_start_s,
                    *s_start_m,
                    *speed_mps,
                    r.t_s,
                );
                sum += (vec2(r.x_m, r.y_m) - vp.position).norm();
                n += 1;
            }
        }
        let mean_error = if n > 0 { sum / n as f64 } else { 0.0 };
        let slowest = self.min_structure_speed_mps.min(plan.group_speed_mps);
        let speed = (plan.group_speed_mps * (1.0 - feedback_per_m * mean_error))
            .clamp(slowest, plan.group_speed_mps);
        for law in self.laws.iter_mut() {
            if let Some(VpLaw::Track {
                t_start_s,
                s_start_m,
                speed_mps,
                ..
            }) = law
            {
                *s_start_m += *speed_mps * (t_s - *t_start_s).max(0.0);
                *t_start_s = t_s;
                *speed_mps = speed;
            }
        }
    }

    pub fn assignments(&self) -> &[AssignmentEvent] {
        &self.assignments
    }

    pub fn laws(&self) -> &[Option<VpLaw>] {
        &self.laws
    }

    /// Runs every timeline event due at or before `tick`, appending the virtual-point updates
    /// it issues to `out`. Returns the next tick at which the coordinator has something to do
    /// (`u64::MAX`: nothing more), so that the plant need not wake it every tick.
    pub fn on_clock(&mut self, tick: u64, out: &mut Vec<VirtualPointMsg>) -> u64 {
        let t_s = tick as f64 * self.dt_s;
        let before = out.len();
        while let Some(&(due, event)) = self.timeline.get(self.next_event) {
            if due > tick {
                break;
            }
            self.next_event += 1;
            for (vehicle, law) in self.run_event(event, t_s) {
                self.laws[vehicle] = Some(law);
                self.emit(tick, vehicle, &law, out);
            }
        }
        self.advance_structure(t_s);
        if let Some(every) = self.resend_every_ticks {
            if tick.is_multiple_of(every) {
                let already: Vec<u32> = out[before..].iter().map(|m| m.vehicle).collect();
                for vehicle in 0..self.laws.len() {
                    if let Some(law) = self.laws[vehicle] {
                        if !already.contains(&(vehicle as u32)) {
                            self.emit(tick, vehicle, &law, out);
                        }
                    }
                }
            }
        }
        self.next_tick_after(tick)
    }

    /// The first tick after `tick` with a timeline event or a periodic re-send.
    pub fn next_tick_after(&self, tick: u64) -> u64 {
        let event = self
            .timeline
            .get(self.next_event)
            .map_or(u64::MAX, |&(due, _)| due.max(tick + 1));
        let resend = self
            .resend_every_ticks
            .map_or(u64::MAX, |every| (tick / every + 1) * every);
        event.min(resend)
    }

    fn emit(&mut self, tick: u64, vehicle: usize, law: &VpLaw, out: &mut Vec<VirtualPointMsg>) {
        out.push(VirtualPointMsg::encode(
            Header::new(COORDINATOR_ID, self.seq, tick),
            vehicle as u32,
            law,
        ));
        self.seq += 1;
    }

    fn run_event(&mut self, event: MissionEvent, t_s: f64) -> Vec<(usize, VpLaw)> {
        let vehicles = self.laws.len();
        let plan = match &self.kind {
            PlanKind::Follow(_) => return vec![(0, VpLaw::Follow)],
            PlanKind::Formation(plan) => plan.clone(),
        };
        match event {
            MissionEvent::Start => (0..vehicles)
                .map(|v| {
                    (
                        v,
                        VpLaw::Loiter {
                            centre: plan.starts[v],
                            radius_m: plan.start_radius_m,
                            turn: plan.turn,
                            stage: Stage::Start,
                        },
                    )
                })
                .collect(),
            MissionEvent::Assign => self.assign_slots(&plan, t_s),
            MissionEvent::Transfer => (0..vehicles)
                .filter_map(|v| {
                    let slot = self.slot_of[v]?;
                    let law = VpLaw::Track {
                        offset: plan.slot_offsets[slot],
                        t_start_s: t_s,
                        s_start_m: 0.0,
                        speed_mps: plan.group_speed_mps,
                        end_radius_m: plan.serve_b_radius_m,
                        turn: plan.turn,
                    };
                    Some((v, law))
                })
                .collect(),
        }
    }

    /// Eq. 4–10 over the positions the coordinator itself issued (the circle centres).
    fn assign_slots(&mut self, plan: &FormationPlan, t_s: f64) -> Vec<(usize, VpLaw)> {
        let positions: Vec<Vec2> = self
            .laws
            .iter()
            .enumerate()
            .map(|(v, law)| law.and_then(|l| l.centre()).unwrap_or(plan.starts[v]))
            .collect();
        let slots = plan.slots_a();
        let assignment = match self.fleet.assign_alive(&positions, &slots, self.cost) {
            Ok(a) => a,
            Err(e) => {
                // Inputs come from a validated plan, so this means a bug; keep flying the old laws.
                tracing::error!(error = %e, "assignment failed; vehicles keep their current laws");
                return Vec::new();
            }
        };
        let mut changed = Vec::new();
        for (v, &position) in positions.iter().enumerate() {
            self.slot_of[v] = assignment.slot_of(v);
            if self.fleet.is_lost(v) {
                continue;
            }
            let law = match self.slot_of[v] {
                Some(slot) => VpLaw::GoTo {
                    from: position,
                    centre: slots[slot],
                    radius_m: plan.serve_radius_m,
                    turn: plan.turn,
                },
                None => VpLaw::Loiter {
                    centre: position,
                    radius_m: plan.start_radius_m,
                    turn: plan.turn,
                    stage: Stage::Spare,
                },
            };
            changed.push((v, law));
        }
        self.assignments.push(AssignmentEvent {
            t_s,
            positions: positions.iter().map(|p| [p.x, p.y]).collect(),
            slots: slots.iter().map(|p| [p.x, p.y]).collect(),
            pairs: assignment.pairs.iter().map(|&(v, s)| [v, s]).collect(),
            total_distance_m: assignment.total_distance_m,
            cost: assignment.cost,
        });
        changed
    }
}

/// A coordinator's state, saved so that a restarted coordinator continues where the dead one
/// stopped: everything it derived from the laws it issued and the fleet events it heard.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CoordinatorState {
    pub vehicles: usize,
    /// Index of the next mission-timeline event to run.
    pub next_event: usize,
    pub laws: Vec<Option<WireLaw>>,
    pub slot_of: Vec<Option<usize>>,
    /// The slot offsets in force (they differ from the configured ones after a re-form).
    pub slot_offsets: Vec<[f64; 2]>,
    pub assignments: Vec<AssignmentEvent>,
    pub seq: u64,
    pub lost: Vec<bool>,
    pub last_known: Vec<Option<[f64; 2]>>,
    pub goto_issued_s: Vec<Option<f64>>,
}

/// A [`VpLaw`] in the fields of its wire format (so that a saved state round-trips exactly).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct WireLaw {
    pub law: u32,
    pub stage: u32,
    pub turn: i32,
    pub point: [f64; 2],
    pub from: [f64; 2],
    pub radius_m: f64,
    pub t_start_s: f64,
    pub s_start_m: f64,
    pub speed_mps: f64,
}

impl WireLaw {
    pub fn encode(law: &VpLaw) -> WireLaw {
        let m = VirtualPointMsg::encode(Header::new(COORDINATOR_ID, 0, 0), 0, law);
        WireLaw {
            law: m.law,
            stage: m.stage,
            turn: m.turn,
            point: [m.point_x_m, m.point_y_m],
            from: [m.from_x_m, m.from_y_m],
            radius_m: m.radius_m,
            t_start_s: m.t_start_s,
            s_start_m: m.s_start_m,
            speed_mps: m.speed_mps,
        }
    }

    pub fn decode(&self) -> Result<VpLaw, &'static str> {
        VirtualPointMsg {
            header: Header::new(COORDINATOR_ID, 0, 0),
            vehicle: 0,
            law: self.law,
            stage: self.stage,
            turn: self.turn,
            point_x_m: self.point[0],
            point_y_m: self.point[1],
            from_x_m: self.from[0],
            from_y_m: self.from[1],
            radius_m: self.radius_m,
            t_start_s: self.t_start_s,
            s_start_m: self.s_start_m,
            speed_mps: self.speed_mps,
        }
        .decode()
    }
}

/// Faults: vehicles lost and rejoining, and restarting the coordinator itself. The coordinator
/// still never asks where a vehicle is: a survivor is where its last law puts its virtual
/// point, a lost vehicle where its virtual point was when it was lost (the plant's failsafe
/// circles it there).
impl Coordinator {
    /// How the formation answers a loss (`mission.on_vehicle_loss`).
    pub fn set_loss_policy(&mut self, policy: crate::core::faults::LossPolicy) {
        self.fleet.policy = policy;
    }

    /// The vehicles' cruise speed: where a vehicle lost in transit is, is estimated from it.
    pub fn set_cruise_speed(&mut self, speed_mps: f64) {
        self.fleet.cruise_speed_mps = Some(speed_mps);
    }

    pub fn is_lost(&self, vehicle: usize) -> bool {
        self.fleet.is_lost(vehicle)
    }

    /// Applies a fleet event from the plant (repeats are no-ops).
    pub fn on_fleet_event(&mut self, tick: u64, event: FleetEvent, out: &mut Vec<VirtualPointMsg>) {
        match event {
            FleetEvent::Lost(v) => self.vehicle_lost(tick, v as usize, out),
            FleetEvent::Rejoined(v) => self.vehicle_rejoined(tick, v as usize, out),
        }
    }

    /// `vehicle`'s controller died: under loose coupling, re-solves the assignment of the
    /// survivors over the formation (keep the shape with a hole, or re-form; see `LossPolicy`)
    /// and issues the laws that change: in serve a straight line to the new slot, in transfer a
    /// new offset riding the group path from where the formation is now. The baselines answer
    /// a loss as their literature does (docs/baselines.md), so the coordinator sends them
    /// nothing: the tight virtual structure stays rigid with a hole and leaves the lost
    /// vehicle out of its feedback; leader–follower and consensus vehicles decide among
    /// themselves.
    pub fn vehicle_lost(&mut self, tick: u64, vehicle: usize, out: &mut Vec<VirtualPointMsg>) {
        if vehicle >= self.laws.len() || self.fleet.is_lost(vehicle) {
            return;
        }
        let t_s = tick as f64 * self.dt_s;
        self.fleet.last_known[vehicle] = Some(self.virtual_point_at(vehicle, t_s));
        self.fleet.lost[vehicle] = true;
        self.laws[vehicle] = None;
        self.slot_of[vehicle] = None;
        self.reports[vehicle] = None;
        if self.strategy == Strategy::LooseCoupling {
            self.reform(tick, &[], out);
        }
    }

    /// A restarted `vehicle` took its airframe back: it gets a slot (the hole, or a place in
    /// the re-formed polygon) and the formation re-forms around it.
    pub fn vehicle_rejoined(&mut self, tick: u64, vehicle: usize, out: &mut Vec<VirtualPointMsg>) {
        if vehicle >= self.laws.len() || !self.fleet.is_lost(vehicle) {
            return;
        }
        self.fleet.lost[vehicle] = false;
        self.reform(tick, &[vehicle], out);
    }

    /// Several vehicles lost at once (every vehicle of a host that went silent): one re-form
    /// of the survivors, as [`vehicle_lost`](Self::vehicle_lost) does for one.
    pub fn vehicles_lost(&mut self, tick: u64, vehicles: &[usize], out: &mut Vec<VirtualPointMsg>) {
        let t_s = tick as f64 * self.dt_s;
        let mut any = false;
        for &vehicle in vehicles {
            if vehicle >= self.laws.len() || self.fleet.is_lost(vehicle) {
                continue;
            }
            self.fleet.last_known[vehicle] = Some(self.virtual_point_at(vehicle, t_s));
            self.fleet.lost[vehicle] = true;
            self.laws[vehicle] = None;
            self.slot_of[vehicle] = None;
            self.reports[vehicle] = None;
            any = true;
        }
        if any && self.strategy == Strategy::LooseCoupling {
            self.reform(tick, &[], out);
        }
    }

    /// Several lost vehicles back at once (a host heard again): one re-form around all of
    /// them, as [`vehicle_rejoined`](Self::vehicle_rejoined) does for one.
    pub fn vehicles_rejoined(
        &mut self,
        tick: u64,
        vehicles: &[usize],
        out: &mut Vec<VirtualPointMsg>,
    ) {
        let back: Vec<usize> = vehicles
            .iter()
            .copied()
            .filter(|&v| v < self.laws.len() && self.fleet.is_lost(v))
            .collect();
        if back.is_empty() {
            return;
        }
        for &vehicle in &back {
            self.fleet.lost[vehicle] = false;
        }
        self.reform(tick, &back, out);
    }

    /// Issues every live vehicle's law again (a restarted coordinator does so once, in case the
    /// dead one saved a law it had no time to send); vehicles ignore a law they already fly.
    pub fn resend_laws(&mut self, tick: u64, out: &mut Vec<VirtualPointMsg>) {
        for vehicle in 0..self.laws.len() {
            if out.iter().any(|m| m.vehicle as usize == vehicle) {
                continue;
            }
            if let Some(law) = self.laws[vehicle] {
                self.emit(tick, vehicle, &law, out);
            }
        }
    }

    pub fn export_state(&self) -> CoordinatorState {
        let slot_offsets = match &self.kind {
            PlanKind::Formation(f) => f.slot_offsets.iter().map(|o| [o.x, o.y]).collect(),
            PlanKind::Follow(_) => Vec::new(),
        };
        CoordinatorState {
            vehicles: self.laws.len(),
            next_event: self.next_event,
            laws: self
                .laws
                .iter()
                .map(|l| l.as_ref().map(WireLaw::encode))
                .collect(),
            slot_of: self.slot_of.clone(),
            slot_offsets,
            assignments: self.assignments.clone(),
            seq: self.seq,
            lost: self.fleet.lost.clone(),
            last_known: self
                .fleet
                .last_known
                .iter()
                .map(|p| p.map(|p| [p.x, p.y]))
                .collect(),
            goto_issued_s: self.fleet.goto_issued_s.clone(),
        }
    }

    /// Continues from a saved state of a coordinator of the same run.
    pub fn import_state(&mut self, state: &CoordinatorState) -> Result<(), String> {
        let n = self.laws.len();
        let lengths = [
            state.laws.len(),
            state.slot_of.len(),
            state.lost.len(),
            state.last_known.len(),
            state.goto_issued_s.len(),
        ];
        if state.vehicles != n || lengths.iter().any(|&l| l != n) {
            return Err(format!(
                "the saved state is for {} vehicles, this fleet has {n}",
                state.vehicles
            ));
        }
        if state.next_event > self.timeline.len() {
            return Err(format!(
                "the saved state's timeline position {} is beyond the mission's {} events",
                state.next_event,
                self.timeline.len()
            ));
        }
        let mut laws = Vec::with_capacity(n);
        for (v, law) in state.laws.iter().enumerate() {
            laws.push(match law {
                Some(w) => Some(
                    w.decode()
                        .map_err(|e| format!("saved law of vehicle {v}: {e}"))?,
                ),
                None => None,
            });
        }
        if let PlanKind::Formation(f) = &mut self.kind {
            if state
                .slot_of
                .iter()
                .flatten()
                .any(|&s| s >= state.slot_offsets.len())
            {
                return Err("a saved slot index is beyond the saved slots".into());
            }
            f.slot_offsets = state
                .slot_offsets
                .iter()
                .map(|o| vec2(o[0], o[1]))
                .collect();
        }
        self.laws = laws;
        self.next_event = state.next_event;
        self.slot_of = state.slot_of.clone();
        self.assignments = state.assignments.clone();
        self.seq = state.seq;
        self.fleet.lost = state.lost.clone();
        self.fleet.last_known = state
            .last_known
            .iter()
            .map(|p| p.map(|p| vec2(p[0], p[1])))
            .collect();
        self.fleet.goto_issued_s = state.goto_issued_s.clone();
        Ok(())
    }

    /// Where `vehicle`'s virtual point is at `t_s` by its current law (or was, if lost).
    fn virtual_point_at(&self, vehicle: usize, t_s: f64) -> Vec2 {
        let PlanKind::Formation(plan) = &self.kind else {
            return Vec2::zeros();
        };
        match self.laws[vehicle] {
            Some(VpLaw::Loiter { centre, .. }) => centre,
            Some(VpLaw::GoTo { from, centre, .. }) => {
                // On the line, as far as it has flown at cruise speed since the law was issued.
                let issued = self.fleet.goto_issued_s[vehicle].unwrap_or_else(|| {
                    self.timeline
                        .iter()
                        .find(|(_, e)| *e == MissionEvent::Assign)
                        .map_or(0.0, |(tick, _)| *tick as f64 * self.dt_s)
                });
                let speed = self.fleet.cruise_speed_mps.unwrap_or(plan.group_speed_mps);
                let leg = centre - from;
                let flown = speed * (t_s - issued).max(0.0);
                if leg.norm() <= flown || leg.norm() == 0.0 {
                    centre
                } else {
                    from + leg * (flown / leg.norm())
                }
            }
            Some(VpLaw::Track {
                offset,
                t_start_s,
                s_start_m,
                speed_mps,
                ..
            }) => {
                track_point(
                    &plan.group_path,
                    offset,
                    t_start_s,
                    s_start_m,
                    speed_mps,
                    t_s,
                )
                .position
            }
            Some(VpLaw::Follow) | None => {
                self.fleet.last_known[vehicle].unwrap_or(plan.starts[vehicle])
            }
        }
    }

    /// The formation centre's arc length along the group path at `t_s`, and its speed.
    fn group_progress(&self, plan: &FormationPlan, t_s: f64) -> (f64, f64) {
        let length = plan.group_path.length_m();
        for v in self.fleet.alive() {
            if let Some(VpLaw::Track {
                t_start_s,
                s_start_m,
                speed_mps,
                ..
            }) = self.laws[v]
            {
                return (
                    (s_start_m + speed_mps * (t_s - t_start_s).max(0.0)).min(length),
                    speed_mps,
                );
            }
        }
        let transfer_tick = self
            .timeline
            .iter()
            .find(|(_, e)| *e == MissionEvent::Transfer)
            .map_or(0, |(tick, _)| *tick);
        let s = plan.group_speed_mps * (t_s - transfer_tick as f64 * self.dt_s).max(0.0);
        (s.min(length), plan.group_speed_mps)
    }

    /// Re-solves the live vehicles' slots after a fleet change and issues the laws that change.
    fn reform(&mut self, tick: u64, rejoiners: &[usize], out: &mut Vec<VirtualPointMsg>) {
        let t_s = tick as f64 * self.dt_s;
        let mut plan = match &self.kind {
            PlanKind::Formation(plan) => plan.clone(),
            PlanKind::Follow(_) => {
                for &v in rejoiners {
                    self.laws[v] = Some(VpLaw::Follow);
                    self.emit(tick, v, &VpLaw::Follow, out);
                }
                return;
            }
        };
        let alive: Vec<usize> = self.fleet.alive().collect();
        let configured = &self.fleet.configured_offsets;
        let count = match self.fleet.policy {
            crate::core::faults::LossPolicy::KeepShape => configured.len(),
            crate::core::faults::LossPolicy::Reform => alive.len().min(configured.len()),
        };
        plan.slot_offsets = crate::core::faults::reformed_offsets(configured, count);
        if let PlanKind::Formation(f) = &mut self.kind {
            f.slot_offsets = plan.slot_offsets.clone();
        }
        let ran = |event: MissionEvent| {
            self.timeline[..self.next_event]
                .iter()
                .any(|&(_, e)| e == event)
        };
        let (assigned, transferring) = (ran(MissionEvent::Assign), ran(MissionEvent::Transfer));
        if !assigned {
            // Before t1 every vehicle circles its start point; the assignment at t1 will see
            // the fleet as it is then.
            for &v in rejoiners {
                let law = VpLaw::Loiter {
                    centre: plan.starts[v],
                    radius_m: plan.start_radius_m,
                    turn: plan.turn,
                    stage: Stage::Start,
                };
                self.laws[v] = Some(law);
                self.emit(tick, v, &law, out);
            }
            return;
        }
        let positions: Vec<Vec2> = (0..self.laws.len())
            .map(|v| {
                if rejoiners.contains(&v) || self.laws[v].is_none() {
                    self.fleet.last_known[v].unwrap_or(plan.starts[v])
                } else {
                    self.virtual_point_at(v, t_s)
                }
            })
            .collect();
        let progress = transferring.then(|| self.group_progress(&plan, t_s));
        let slots = match progress {
            None => plan.slots_a(),
            Some((s_now, _)) => {
                let centre = plan.group_path.point_at(s_now).0;
                crate::core::formation::slots_around(centre, &plan.slot_offsets)
            }
        };
        let assignment = match self.fleet.assign_alive(&positions, &slots, self.cost) {
            Ok(a) => a,
            Err(e) => {
                tracing::error!(error = %e, "re-assignment failed; vehicles keep their current laws");
                return;
            }
        };
        for &v in &alive {
            let slot = assignment.slot_of(v);
            let law = match (slot, progress) {
                // Already at the slot (a vehicle coming back to its own hole): a line of no
                // length gives guidance nothing to follow, so it circles the slot at once.
                (Some(k), None) if (positions[v] - slots[k]).norm() < 1.0 => VpLaw::Loiter {
                    centre: slots[k],
                    radius_m: plan.serve_radius_m,
                    turn: plan.turn,
                    stage: Stage::ServeA,
                },
                (Some(k), None) => VpLaw::GoTo {
                    from: positions[v],
                    centre: slots[k],
                    radius_m: plan.serve_radius_m,
                    turn: plan.turn,
                },
                (Some(k), Some((s_now, speed))) => VpLaw::Track {
                    offset: plan.slot_offsets[k],
                    t_start_s: t_s,
                    s_start_m: s_now,
                    speed_mps: speed,
                    end_radius_m: plan.serve_b_radius_m,
                    turn: plan.turn,
                },
                (None, _) => VpLaw::Loiter {
                    centre: positions[v],
                    radius_m: plan.start_radius_m,
                    turn: plan.turn,
                    stage: Stage::Spare,
                },
            };
            self.slot_of[v] = slot;
            if !rejoiners.contains(&v) && self.laws[v].is_some_and(|old| same_anchor(&old, &law)) {
                continue;
            }
            if let VpLaw::GoTo { .. } = law {
                self.fleet.goto_issued_s[v] = Some(t_s);
            }
            self.laws[v] = Some(law);
            self.emit(tick, v, &law, out);
        }
        self.assignments.push(AssignmentEvent {
            t_s,
            positions: positions.iter().map(|p| [p.x, p.y]).collect(),
            slots: slots.iter().map(|p| [p.x, p.y]).collect(),
            pairs: assignment.pairs.iter().map(|&(v, s)| [v, s]).collect(),
            total_distance_m: assignment.total_distance_m,
            cost: assignment.cost,
        });
    }
}

/// Whether `new` sends the vehicle where `old` already does (then it needs no update).
fn same_anchor(old: &VpLaw, new: &VpLaw) -> bool {
    match (old, new) {
        (VpLaw::Track { offset: a, .. }, VpLaw::Track { offset: b, .. }) => a == b,
        (
            VpLaw::Loiter {
                centre: a,
                stage: sa,
                ..
            },
            VpLaw::Loiter {
                centre: b,
                stage: sb,
                ..
            },
        ) => a == b && sa == sb,
        (
            VpLaw::GoTo { centre: a, .. } | VpLaw::Loiter { centre: a, .. },
            VpLaw::GoTo { centre: b, .. } | VpLaw::Loiter { centre: b, .. },
        ) => a == b,
        _ => false,
    }
}

#[cfg(test)]
mod fault_tests {
    use super::*;
    use crate::core::config::Config;
    use crate::core::faults::LossPolicy;

    fn paper() -> (MissionPlan, Coordinator) {
        let config = Config::paper();
        let plan = MissionPlan::from_config(&config).unwrap();
        let c = crate::roles::setup::coordinator_for(&config, &plan);
        (plan, c)
    }

    fn run_to(c: &mut Coordinator, tick: u64) {
        let mut out = Vec::new();
        let mut next = 0;
        while next <= tick {
            next = c.on_clock(next, &mut out);
        }
    }

    #[test]
    fn a_loss_in_serve_re_forms_a_pentagon_and_moves_only_by_straight_lines() {
        let (plan, mut c) = paper();
        c.set_loss_policy(LossPolicy::Reform);
        run_to(&mut c, 300);
        let before: Vec<VpLaw> = c.laws().iter().map(|l| l.unwrap()).collect();
        let mut out = Vec::new();
        c.vehicle_lost(300, 2, &mut out);
        let PlanKind::Formation(f) = &plan.kind else {
            unreachable!()
        };
        let pentagon = crate::core::faults::reformed_offsets(&f.slot_offsets, 5);
        let mut centres = Vec::new();
        for v in [0, 1, 3, 4, 5] {
            let Some(update) = out.iter().find(|m| m.vehicle == v as u32) else {
                // A survivor already on a pentagon vertex keeps its law.
                assert_eq!(c.laws()[v], Some(before[v]));
                centres.push(before[v].centre().unwrap());
                continue;
            };
            let Ok(VpLaw::GoTo {
                from,
                centre,
                radius_m,
                ..
            }) = update.decode()
            else {
                panic!("in serve a survivor moves by a straight line: {update:?}")
            };
            assert_eq!(
                from,
                before[v].centre().unwrap(),
                "the line starts where the vehicle circles"
            );
            assert_eq!(radius_m, f.serve_radius_m);
            centres.push(centre);
        }
        for slot in &pentagon {
            let target = f.area_a + slot;
            assert!(
                centres.iter().any(|c| (c - target).norm() < 1e-9),
                "pentagon vertex {target:?} is taken"
            );
        }
        assert!(c.laws()[2].is_none());
        assert!(out.iter().all(|m| m.vehicle != 2));
        assert_eq!(c.assignments().len(), 2);
        // A repeat changes nothing.
        let mut again = Vec::new();
        c.vehicle_lost(301, 2, &mut again);
        assert!(again.is_empty());
    }

    #[test]
    fn only_loose_coupling_is_re_formed_by_the_coordinator_after_a_loss() {
        use crate::core::config::{ConsensusGraph, LeaderLoss};
        let baselines = [
            Strategy::TightVirtualStructure {
                feedback_per_m: 0.01,
            },
            Strategy::LeaderFollower {
                leader: 0,
                on_leader_loss: LeaderLoss::Hold,
                peer_timeout_s: 3.0,
            },
            Strategy::Consensus {
                graph: ConsensusGraph::Ring,
                weight: 0.5,
                peer_timeout_s: 3.0,
            },
        ];
        for strategy in [Strategy::LooseCoupling].into_iter().chain(baselines) {
            let mut config = Config::paper();
            config.strategy = strategy;
            let plan = MissionPlan::from_config(&config).unwrap();
            let mut c = crate::roles::setup::coordinator_for(&config, &plan);
            c.set_loss_policy(LossPolicy::Reform);
            run_to(&mut c, 713);
            let before = c.laws().to_vec();
            let mut out = Vec::new();
            c.vehicle_lost(713, 0, &mut out);
            if strategy == Strategy::LooseCoupling {
                // A survivor already on a pentagon vertex keeps its law.
                assert!(
                    (1..=5).contains(&out.len()),
                    "the survivors re-form mid-transfer: {out:?}"
                );
                assert_eq!(c.assignments().len(), 2);
            } else {
                assert!(out.is_empty(), "{strategy:?}: {out:?}");
                assert_eq!(c.assignments().len(), 1, "{strategy:?}");
                assert_eq!(&c.laws()[1..], &before[1..], "{strategy:?}");
                assert!(c.laws()[0].is_none());
            }
        }
    }

    #[test]
    fn keep_shape_leaves_the_survivors_alone_and_gives_the_hole_back_on_rejoin() {
        let (_, mut c) = paper();
        c.set_loss_policy(LossPolicy::KeepShape);
        run_to(&mut c, 700);
        let before = c.laws().to_vec();
        let mut out = Vec::new();
        c.vehicle_lost(700, 4, &mut out);
        assert!(out.is_empty(), "nobody moves: {out:?}");
        c.vehicle_rejoined(750, 4, &mut out);
        assert_eq!(out.len(), 1);
        assert_eq!(out[0].vehicle, 4);
        let Ok(VpLaw::Track {
            offset, t_start_s, ..
        }) = out[0].decode()
        else {
            panic!("a track law")
        };
        let Some(VpLaw::Track { offset: old, .. }) = before[4] else {
            panic!()
        };
        assert_eq!(offset, old, "the returning vehicle gets its own hole back");
        assert_eq!(t_start_s, 750.0);
    }

    #[test]
    fn a_restored_coordinator_continues_exactly_where_the_saved_one_was() {
        let (plan, mut c) = paper();
        run_to(&mut c, 300);
        let mut out = Vec::new();
        c.vehicle_lost(300, 1, &mut out);
        let state = c.export_state();
        let (_, mut restored) = paper();
        restored.import_state(&state).unwrap();
        assert_eq!(restored.export_state(), state);
        let (mut a, mut b) = (Vec::new(), Vec::new());
        let transfer = match &plan.kind {
            PlanKind::Formation(f) => f.transfer_tick,
            _ => unreachable!(),
        };
        c.on_clock(transfer, &mut a);
        restored.on_clock(transfer, &mut b);
        assert_eq!(a, b);
        assert_eq!(a.len(), 5, "the transfer starts for the five survivors");
        let mut wrong = state.clone();
        wrong.vehicles = 3;
        assert!(restored.import_state(&wrong).is_err());
    }
}
