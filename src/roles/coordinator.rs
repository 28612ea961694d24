//! The coordinator role: runs the mission timeline, solves the assignment (eq. 4–10) and issues
//! virtual-point laws. In the spirit of loose coupling it never asks where vehicles are: what it
//! needs (the positions the assignment starts from) it derives from the laws it has issued.
use crate::core::assignment::{assign, AssignmentCost};
use crate::core::config::{Strategy, UpdatePolicy};
use crate::core::geometry::{vec2, Vec2};
use crate::core::mission::{track_point, FormationPlan, MissionPlan, PlanKind, Stage, VpLaw};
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
            if tick % every == 0 {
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
        let assignment = match assign(&positions, &slots, self.cost) {
            Ok(a) => a,
            Err(e) => {
                // Inputs come from a validated plan, so this means a bug; keep flying the old laws.
                tracing::error!(error = %e, "assignment failed; vehicles keep their current laws");
                return Vec::new();
            }
        };
        let mut changed = Vec::new();
        for v in 0..positions.len() {
            self.slot_of[v] = assignment.slot_of(v);
            let law = match self.slot_of[v] {
                Some(slot) => VpLaw::GoTo {
                    from: positions[v],
                    centre: slots[slot],
                    radius_m: plan.serve_radius_m,
                    turn: plan.turn,
                },
                None => VpLaw::Loiter {
                    centre: positions[v],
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
