//! The fault machinery both engines share on the plant's side: the schedule and the fleet
//! changes the plant tells the coordinator ([`FaultDriver`]), the `faults` entries of
//! summary.json with their detection and recovery times ([`FaultLog`], [`FaultRecord`]), and
//! when the coordinator's restart snapshot is due ([`SnapshotRule`]).
//!
//! # Recovery
//!
//! The formation is *in order* at a tick when every vehicle flown by its own controller is
//! serving (start, serve_a, serve_b, spare, follow) within eq. 2's ε with its circle centre
//! more than R_i + R_j from every other serving vehicle's, or tracks its moving virtual point in
//! transfer within `faults.recovery_error_m`; transit and join are not in order. A fault has
//! recovered at the start of the first stretch of [`HOLD_S`] simulated seconds in order that
//! begins at or after it; `recovered_after_s` is that start minus the fault's time.
use crate::core::config::{Config, Mission};
use crate::core::faults::{FaultEvent, FaultKind, FaultTarget};
use crate::core::geometry::vec2;
use crate::core::mission::Stage;
use crate::roles::coordinator::CoordinatorState;
use crate::roles::failsafe::FleetEvent;
use crate::roles::plant::Plant;
use crate::roles::telemetry::{Status, TelemetryRow};
use serde::{Deserialize, Serialize};

/// How long the formation must stay in order for a fault to count as recovered.
pub const HOLD_S: f64 = 10.0;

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

/// Which process a fault concerns.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Who {
    Vehicle(u32),
    Coordinator,
    Plant,
}

impl Who {
    pub fn of(target: FaultTarget, id: Option<u32>) -> Who {
        match target {
            FaultTarget::Vehicle => Who::Vehicle(id.unwrap_or(0)),
            FaultTarget::Coordinator => Who::Coordinator,
            FaultTarget::Plant => Who::Plant,
        }
    }

    pub fn target(self) -> &'static str {
        match self {
            Who::Vehicle(_) => "vehicle",
            Who::Coordinator => "coordinator",
            Who::Plant => "plant",
        }
    }

    pub fn id(self) -> Option<u32> {
        match self {
            Who::Vehicle(id) => Some(id),
            _ => None,
        }
    }

    /// The process name the launcher and the logs use (`vehicle-3`, `coordinator`, `plant`).
    pub fn process_name(self) -> String {
        match self {
            Who::Vehicle(id) => format!("vehicle-{id}"),
            Who::Coordinator => "coordinator".into(),
            Who::Plant => "plant".into(),
        }
    }

    pub fn from_process_name(name: &str) -> Option<Who> {
        match name {
            "coordinator" => Some(Who::Coordinator),
            "plant" => Some(Who::Plant),
            _ => name
                .strip_prefix("vehicle-")?
                .parse()
                .ok()
                .map(Who::Vehicle),
        }
    }
}

/// What makes the formation in order (see the module documentation).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RecoveryCriteria {
    pub epsilon_m: f64,
    pub transfer_error_m: f64,
    pub serve_radius_m: f64,
    pub serve_b_radius_m: f64,
    /// Circling the start point is in order only before the assignment is due.
    pub assign_at_s: f64,
}

impl RecoveryCriteria {
    pub fn of(config: &Config) -> Self {
        let (epsilon_m, serve_radius_m, serve_b_radius_m, assign_at_s) = match &config.mission {
            Mission::Formation(m) => (
                m.loose_coupling_epsilon_m,
                m.serve_radius_m,
                m.serve_b_radius_m,
                m.assign_at_s,
            ),
            Mission::FollowPath(_) => (10.0, 0.0, 0.0, f64::INFINITY),
        };
        RecoveryCriteria {
            epsilon_m,
            transfer_error_m: config.faults.recovery_error_m,
            serve_radius_m,
            serve_b_radius_m,
            assign_at_s,
        }
    }

    /// Whether the formation is in order at the tick of `rows`.
    pub fn in_order(&self, rows: &[TelemetryRow]) -> bool {
        let mut serving = Vec::new();
        let mut any = false;
        for r in rows.iter().filter(|r| r.status == Status::Ok) {
            any = true;
            let ok = match r.stage {
                Stage::Start if r.t_s >= self.assign_at_s => false,
                Stage::ServeA | Stage::ServeB | Stage::Start | Stage::Spare | Stage::Follow => {
                    r.tracking_error_m <= self.epsilon_m
                }
                Stage::Transfer => r.tracking_error_m <= self.transfer_error_m,
                Stage::Transit | Stage::Join | Stage::Lost => false,
            };
            if !ok {
                return false;
            }
            match r.stage {
                Stage::ServeA => serving.push((vec2(r.vp_x_m, r.vp_y_m), self.serve_radius_m)),
                Stage::ServeB => serving.push((vec2(r.vp_x_m, r.vp_y_m), self.serve_b_radius_m)),
                _ => {}
            }
        }
        for i in 0..serving.len() {
            for j in i + 1..serving.len() {
                if (serving[i].0 - serving[j].0).norm() <= serving[i].1 + serving[j].1 {
                    return false;
                }
            }
        }
        any
    }
}

/// The `faults` entries of a run, filled in as detections and recoveries happen.
#[derive(Debug, Clone)]
pub struct FaultLog {
    records: Vec<FaultRecord>,
    /// Records waiting for recovery.
    open: Vec<usize>,
    /// Records waiting for the fleet to notice (a death) or take back (a restart), with the
    /// CLOCK_MONOTONIC time of the action when known.
    awaiting: Vec<(Who, usize, Option<u64>)>,
    /// Deaths the plant noticed before it learnt when they happened.
    noticed_early: Vec<(Who, usize, u64)>,
    criteria: RecoveryCriteria,
    stretch_start: Option<f64>,
    changed: bool,
}

impl FaultLog {
    pub fn new(criteria: RecoveryCriteria) -> Self {
        FaultLog {
            records: Vec::new(),
            open: Vec::new(),
            awaiting: Vec::new(),
            noticed_early: Vec::new(),
            criteria,
            stretch_start: None,
            changed: false,
        }
    }

    pub fn records(&self) -> &[FaultRecord] {
        &self.records
    }

    /// True once after every change (the plant then saves the log).
    pub fn take_changed(&mut self) -> bool {
        std::mem::take(&mut self.changed)
    }

    fn push(&mut self, t_s: f64, kind: &str, who: Who, detail: String, recovers: bool) -> usize {
        self.records.push(FaultRecord {
            t_s,
            kind: kind.to_string(),
            target: who.target().to_string(),
            id: who.id(),
            detected_after_ms: None,
            recovered_after_s: None,
            detail,
        });
        let index = self.records.len() - 1;
        if recovers {
            self.open.push(index);
        }
        self.changed = true;
        index
    }

    /// A process was killed (by the schedule or `uavbs fault`), or ended by itself (`died`),
    /// at CLOCK_MONOTONIC `at_ns` (None in the in-process engine).
    pub fn killed(&mut self, t_s: f64, who: Who, kind: &str, at_ns: Option<u64>) {
        if let Some(k) = self.noticed_early.iter().position(|(w, _, _)| *w == who) {
            // The plant noticed before the launcher's report arrived: complete that record.
            let (_, index, noticed_ns) = self.noticed_early.remove(k);
            let record = &mut self.records[index];
            record.kind = kind.to_string();
            record.detected_after_ms = at_ns.map(|at| noticed_ns.saturating_sub(at) as f64 / 1e6);
            self.changed = true;
            return;
        }
        let index = self.push(
            t_s,
            kind,
            who,
            format!(
                "{} {}",
                who.process_name(),
                if kind == "died" {
                    "ended by itself"
                } else {
                    "killed"
                }
            ),
            who != Who::Plant,
        );
        self.awaiting.push((who, index, at_ns));
    }

    /// The fleet noticed that `who` is dead (the plant stops waiting for it) at CLOCK_MONOTONIC
    /// `now_ns` (None in process: noticed at once).
    pub fn noticed_death(&mut self, t_s: f64, who: Who, now_ns: Option<u64>, detail: &str) {
        if let Some(k) = self
            .awaiting
            .iter()
            .position(|(w, i, _)| *w == who && self.records[*i].kind != "restart")
        {
            let (_, index, at_ns) = self.awaiting.remove(k);
            let record = &mut self.records[index];
            record.detected_after_ms = match (at_ns, now_ns) {
                (Some(at), Some(now)) => Some(now.saturating_sub(at) as f64 / 1e6),
                _ => Some(0.0),
            };
            record.detail = format!("{}; {detail}", record.detail);
            self.changed = true;
            return;
        }
        // Nobody told us it was killed: it died by itself (or the launcher's word is late).
        let index = self.push(
            t_s,
            "died",
            who,
            format!("{} found dead; {detail}", who.process_name()),
            true,
        );
        if let Some(now) = now_ns {
            self.noticed_early.push((who, index, now));
        }
    }

    /// A restarted process was started at `at_ns`; [`rejoined`](Self::rejoined) completes it.
    pub fn restarted(&mut self, t_s: f64, who: Who, at_ns: Option<u64>) {
        let index = self.push(
            t_s,
            "restart",
            who,
            format!("{} restarted", who.process_name()),
            true,
        );
        self.awaiting.push((who, index, at_ns));
    }

    /// The restarted process took its place again; `detected_after_ms` of a restart is how long
    /// that took.
    pub fn rejoined(&mut self, t_s: f64, who: Who, now_ns: Option<u64>) {
        match self
            .awaiting
            .iter()
            .position(|(w, i, _)| *w == who && self.records[*i].kind == "restart")
        {
            Some(k) => {
                let (_, index, at_ns) = self.awaiting.remove(k);
                self.records[index].detected_after_ms = match (at_ns, now_ns) {
                    (Some(at), Some(now)) => Some(now.saturating_sub(at) as f64 / 1e6),
                    _ => Some(0.0),
                };
                self.records[index].detail.push_str("; taken back");
                self.changed = true;
            }
            None => {
                // Restarted by hand, not through the launcher.
                self.push(
                    t_s,
                    "restart",
                    who,
                    format!(
                        "{} came back (started outside the launcher)",
                        who.process_name()
                    ),
                    true,
                );
            }
        }
    }

    /// `who`'s process lives but stopped answering: no command for `silent_ms` of wall time
    /// (`detected_after_ms`: that silence).
    pub fn hung(&mut self, t_s: f64, who: Who, silent_ms: f64, detail: String) {
        let index = self.push(
            t_s,
            "hung",
            who,
            format!("{} alive but silent; {detail}", who.process_name()),
            true,
        );
        self.records[index].detected_after_ms = Some(silent_ms);
    }

    /// A hung `who` answered again after `silent_s` of wall time; `back`: its airframe was
    /// given back (false: removed by the failsafe).
    pub fn resumed(&mut self, t_s: f64, who: Who, silent_s: f64, back: bool) {
        self.push(
            t_s,
            "resumed",
            who,
            format!(
                "{} answered again after {silent_s:.1} s of silence; {}",
                who.process_name(),
                if back {
                    "taken back"
                } else {
                    "the airframe was removed"
                }
            ),
            back,
        );
    }

    /// A drop/delay window begins.
    pub fn window(&mut self, t_s: f64, event: &FaultEvent) {
        let who = Who::of(event.target, event.id);
        let detail = format!(
            "{:.0} % of updates{} for {} s",
            100.0 * event.fraction.unwrap_or(1.0),
            match event.delay_s {
                Some(d) => format!(" delayed by {d} s"),
                None => " dropped".into(),
            },
            event.duration_s.unwrap_or(0.0)
        );
        let index = self.push(t_s, event.kind.name(), who, detail, true);
        self.records[index].detected_after_ms = None;
    }

    /// Something the run could not do (for example a scheduled kill with no launcher to ask).
    pub fn failed(&mut self, t_s: f64, event: &FaultEvent, why: &str) {
        let who = Who::of(event.target, event.id);
        self.push(
            t_s,
            event.kind.name(),
            who,
            format!("not done: {why}"),
            false,
        );
    }

    /// Appends to the detail of the last record about `who`.
    pub fn note(&mut self, who: Who, text: &str) {
        if let Some(r) = self
            .records
            .iter_mut()
            .rev()
            .find(|r| r.target == who.target() && r.id == who.id())
        {
            r.detail = format!("{}; {text}", r.detail);
            self.changed = true;
        }
    }

    /// Feeds one completed tick (the rows of every vehicle at one time).
    pub fn on_tick(&mut self, rows: &[TelemetryRow]) {
        let Some(t_s) = rows.first().map(|r| r.t_s) else {
            return;
        };
        if self.open.is_empty() {
            self.stretch_start = None;
            return;
        }
        if self.criteria.in_order(rows) {
            self.stretch_start.get_or_insert(t_s);
        } else {
            self.stretch_start = None;
        }
        let Some(start) = self.stretch_start else {
            return;
        };
        let records = &mut self.records;
        let before = self.open.len();
        self.open.retain(|&index| {
            let from = start.max(records[index].t_s);
            if t_s - from >= HOLD_S {
                records[index].recovered_after_s = Some(from - records[index].t_s);
                false
            } else {
                true
            }
        });
        self.changed |= self.open.len() != before;
    }
}

/// Whether the coordinator can be synced.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CoordinatorLink {
    Up,
    /// Found dead; syncs are skipped (vehicles fly their last laws).
    Down,
    /// A restarted coordinator is back: sync it at once, it re-issues every law.
    Resuming,
}

/// The plant's side of fault handling, shared by both engines: the process-fault schedule,
/// who it considers live, and the fleet changes the coordinator still has to hear about.
#[derive(Debug)]
pub struct FaultDriver {
    schedule: Vec<(u64, FaultEvent)>,
    next: usize,
    windows: Vec<(u64, FaultEvent)>,
    next_window: usize,
    live: Vec<bool>,
    /// Airframes taken out of the simulation (failsafe `remove`): no restart brings them back.
    removed: Vec<bool>,
    to_revive: Vec<usize>,
    /// Live vehicles whose process was replaced before the plant noticed the old one's death.
    to_replace: Vec<usize>,
    /// Fleet changes not yet acknowledged by the coordinator, oldest first.
    pub pending: Vec<(FleetEvent, u64)>,
    pub coordinator: CoordinatorLink,
    pub log: FaultLog,
}

impl FaultDriver {
    pub fn new(config: &Config, vehicles: usize) -> Self {
        let dt_s = config.control.dt_s;
        let mut windows: Vec<(u64, FaultEvent)> = config
            .faults
            .events
            .iter()
            .filter(|e| !e.kind.is_process_fault())
            .map(|e| (crate::core::faults::to_tick(e.t_s, dt_s), *e))
            .collect();
        windows.sort_by_key(|(tick, _)| *tick);
        FaultDriver {
            schedule: config.faults.process_schedule(dt_s),
            next: 0,
            windows,
            next_window: 0,
            live: vec![true; vehicles],
            removed: vec![false; vehicles],
            to_revive: Vec::new(),
            to_replace: Vec::new(),
            pending: Vec::new(),
            coordinator: CoordinatorLink::Up,
            log: FaultLog::new(RecoveryCriteria::of(config)),
        }
    }

    /// The process faults due at `tick` (each returned once). Drop/delay windows starting now
    /// are logged here; the coordinator's side applies them.
    pub fn due(&mut self, tick: u64, t_s: f64) -> Vec<FaultEvent> {
        while let Some((at, event)) = self.windows.get(self.next_window) {
            if *at > tick {
                break;
            }
            self.log.window(t_s, event);
            self.next_window += 1;
        }
        let mut due = Vec::new();
        while let Some((at, event)) = self.schedule.get(self.next) {
            if *at > tick {
                break;
            }
            due.push(*event);
            self.next += 1;
        }
        due
    }

    /// Whether the plant waits for (and sends states to) `vehicle`.
    pub fn is_live(&self, vehicle: usize) -> bool {
        self.live.get(vehicle).copied().unwrap_or(false)
    }

    pub fn live(&self) -> impl Iterator<Item = usize> + '_ {
        (0..self.live.len()).filter(|&v| self.live[v])
    }

    /// `vehicle`'s controller is dead: the plant flies its failsafe from this tick on and tells
    /// the coordinator at the next tick.
    pub fn lose(&mut self, plant: &mut Plant, vehicle: usize, now_ns: Option<u64>, how: &str) {
        if let Some(detail) = self.take_over(plant, vehicle, how) {
            self.log
                .noticed_death(plant.t_s(), Who::Vehicle(vehicle as u32), now_ns, &detail);
        }
    }

    /// `vehicle`'s process lives but has not answered for `silent_ms` of wall time: the plant
    /// flies its failsafe as for a death, and takes it back when it answers again
    /// ([`FaultDriver::resume`]).
    pub fn hang(&mut self, plant: &mut Plant, vehicle: usize, silent_ms: f64, how: &str) {
        if let Some(detail) = self.take_over(plant, vehicle, how) {
            self.log
                .hung(plant.t_s(), Who::Vehicle(vehicle as u32), silent_ms, detail);
        }
    }

    /// A hung `vehicle` answered again at `tick`: as a rejoin (false if its airframe was
    /// removed).
    pub fn resume(&mut self, vehicle: usize, tick: u64, t_s: f64, silent_s: f64) -> bool {
        let back = self.rejoin(vehicle, tick);
        self.log
            .resumed(t_s, Who::Vehicle(vehicle as u32), silent_s, back);
        back
    }

    /// Puts `vehicle`'s airframe on the failsafe; the detail of the fault (None: not live).
    fn take_over(&mut self, plant: &mut Plant, vehicle: usize, how: &str) -> Option<String> {
        if !self.is_live(vehicle) {
            return None;
        }
        self.live[vehicle] = false;
        self.to_revive.retain(|&v| v != vehicle);
        plant.mark_lost(vehicle);
        let failsafe = plant.status(vehicle);
        self.removed[vehicle] = failsafe == Status::Lost;
        self.pending
            .push((FleetEvent::Lost(vehicle as u32), plant.tick()));
        Some(format!(
            "{how} at tick {}; airframe on failsafe ({})",
            plant.tick(),
            failsafe.name()
        ))
    }

    /// A restarted `vehicle` announced itself at `tick`: the plant sends it states from now on
    /// and gives it its airframe back before the next integration step. False if its airframe
    /// was removed (failsafe `remove`) or it is live already.
    pub fn rejoin(&mut self, vehicle: usize, tick: u64) -> bool {
        if vehicle >= self.live.len() || self.is_live(vehicle) || self.removed[vehicle] {
            return false;
        }
        self.live[vehicle] = true;
        self.to_revive.push(vehicle);
        self.pending
            .push((FleetEvent::Rejoined(vehicle as u32), tick));
        true
    }

    /// A new process of the live `vehicle` announced itself: the old one is dead. The plant
    /// loses and takes back the airframe in one go before the tick's commands.
    pub fn replace(&mut self, vehicle: usize) {
        if self.is_live(vehicle) && !self.to_replace.contains(&vehicle) {
            self.to_replace.push(vehicle);
        }
    }

    /// Applies the rejoins of this tick to the plant (call before collecting commands).
    pub fn apply(&mut self, plant: &mut Plant) {
        for vehicle in std::mem::take(&mut self.to_replace) {
            self.lose(
                plant,
                vehicle,
                Some(crate::engine::ipc::monotonic_ns()),
                "its process was replaced",
            );
            self.rejoin(vehicle, plant.tick());
        }
        for vehicle in self.to_revive.drain(..) {
            plant.revive(vehicle);
        }
    }

    /// Whether the coordinator must be synced now (a fleet change, or it is back).
    pub fn wants_sync(&self) -> bool {
        match self.coordinator {
            CoordinatorLink::Up => !self.pending.is_empty(),
            CoordinatorLink::Resuming => true,
            CoordinatorLink::Down => false,
        }
    }

    /// The coordinator acknowledged a sync that carried every pending change.
    pub fn synced(&mut self) {
        self.pending.clear();
        self.coordinator = CoordinatorLink::Up;
    }

    pub fn coordinator_down(&mut self, t_s: f64, now_ns: Option<u64>, detail: &str) {
        if self.coordinator != CoordinatorLink::Down {
            self.coordinator = CoordinatorLink::Down;
            self.log
                .noticed_death(t_s, Who::Coordinator, now_ns, detail);
        }
    }

    pub fn coordinator_back(&mut self, t_s: f64, now_ns: Option<u64>) {
        self.coordinator = CoordinatorLink::Resuming;
        self.log.rejoined(t_s, Who::Coordinator, now_ns);
    }
}

/// Saves coordinator snapshots on change only: a change of laws, slots, timeline or fleet,
/// not a bare periodic re-send (whose only trace is the sequence number; a restarted
/// coordinator's updates pass the vehicles' ordering check anyway, being of later ticks).
#[derive(Debug, Default)]
pub struct SnapshotRule {
    last: Option<CoordinatorState>,
}

impl SnapshotRule {
    /// Whether `state` must be saved.
    pub fn changed(&mut self, state: &CoordinatorState) -> bool {
        let same = self.last.as_ref().is_some_and(|last| {
            CoordinatorState {
                seq: state.seq,
                ..last.clone()
            } == *state
        });
        if !same {
            self.last = Some(state.clone());
        }
        !same
    }

    /// The last state saved.
    pub fn last(&self) -> Option<&CoordinatorState> {
        self.last.as_ref()
    }
}

/// Whether a fault kind is carried out by the launcher.
pub fn needs_launcher(event: &FaultEvent) -> bool {
    matches!(event.kind, FaultKind::Kill | FaultKind::Restart)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(
        vehicle: u32,
        t_s: f64,
        stage: Stage,
        error: f64,
        vp: [f64; 2],
        status: Status,
    ) -> TelemetryRow {
        TelemetryRow {
            speed_mps: 30.0,
            vp_x_m: vp[0],
            vp_y_m: vp[1],
            tracking_error_m: error,
            airspeed_mps: 30.0,
            status,
            ..TelemetryRow::blank(t_s, vehicle, stage)
        }
    }

    fn criteria() -> RecoveryCriteria {
        RecoveryCriteria {
            epsilon_m: 10.0,
            transfer_error_m: 30.0,
            serve_radius_m: 400.0,
            serve_b_radius_m: 100.0,
            assign_at_s: 60.0,
        }
    }

    #[test]
    fn in_order_needs_every_live_vehicle_within_its_bound_and_circles_apart() {
        let c = criteria();
        let good = [
            row(0, 0.0, Stage::ServeA, 5.0, [0.0, 0.0], Status::Ok),
            row(1, 0.0, Stage::ServeA, 9.0, [1500.0, 0.0], Status::Ok),
        ];
        assert!(c.in_order(&good));
        let overlapping = [
            good[0],
            row(1, 0.0, Stage::ServeA, 1.0, [799.0, 0.0], Status::Ok),
        ];
        assert!(!c.in_order(&overlapping));
        let off = [
            good[0],
            row(1, 0.0, Stage::ServeA, 11.0, [1500.0, 0.0], Status::Ok),
        ];
        assert!(!c.in_order(&off));
        // A vehicle on its failsafe does not count, a vehicle in transit does.
        let failsafe = [
            good[0],
            row(1, 0.0, Stage::Lost, 500.0, [1.0, 0.0], Status::Failsafe),
        ];
        assert!(c.in_order(&failsafe));
        let transit = [
            good[0],
            row(1, 0.0, Stage::Transit, 1.0, [1500.0, 0.0], Status::Ok),
        ];
        assert!(!c.in_order(&transit));
        let transfer = [row(0, 0.0, Stage::Transfer, 29.0, [0.0, 0.0], Status::Ok)];
        assert!(c.in_order(&transfer));
        assert!(!c.in_order(&[row(0, 0.0, Stage::Lost, 0.0, [0.0, 0.0], Status::Failsafe)]));
    }

    #[test]
    fn recovery_is_the_start_of_the_first_hold_in_order_after_the_fault() {
        let mut log = FaultLog::new(criteria());
        log.killed(100.0, Who::Vehicle(2), "kill", Some(1_000_000));
        log.noticed_death(100.0, Who::Vehicle(2), Some(101_500_000), "scan");
        assert_eq!(log.records()[0].detected_after_ms, Some(100.5));
        // Out of order for 20 s (transit), then in order.
        for t in 100..=140 {
            let stage = if t < 120 {
                Stage::Transit
            } else {
                Stage::ServeA
            };
            log.on_tick(&[row(0, t as f64, stage, 1.0, [0.0, 0.0], Status::Ok)]);
        }
        assert_eq!(log.records()[0].recovered_after_s, Some(20.0));
    }

    #[test]
    fn a_death_noticed_before_the_launchers_word_is_completed_by_it() {
        let mut log = FaultLog::new(criteria());
        log.noticed_death(50.0, Who::Vehicle(1), Some(2_000_000_000), "scan");
        assert_eq!(log.records()[0].kind, "died");
        log.killed(50.0, Who::Vehicle(1), "kill", Some(1_900_000_000));
        assert_eq!(log.records().len(), 1);
        assert_eq!(log.records()[0].kind, "kill");
        assert_eq!(log.records()[0].detected_after_ms, Some(100.0));
        log.restarted(60.0, Who::Vehicle(1), Some(3_000_000_000));
        log.rejoined(60.0, Who::Vehicle(1), Some(3_250_000_000));
        assert_eq!(log.records()[1].detected_after_ms, Some(250.0));
    }

    #[test]
    fn snapshots_are_saved_on_change_not_on_a_bare_resend() {
        let config = Config::paper();
        let plan = crate::core::mission::MissionPlan::from_config(&config).unwrap();
        let mut c = crate::roles::setup::coordinator_for(&config, &plan);
        let mut rule = SnapshotRule::default();
        assert!(rule.changed(&c.export_state()));
        assert!(!rule.changed(&c.export_state()));
        let mut out = Vec::new();
        c.on_clock(0, &mut out);
        assert!(rule.changed(&c.export_state()));
        let mut state = c.export_state();
        state.seq += 5;
        assert!(!rule.changed(&state));
    }

    #[test]
    fn process_names_round_trip() {
        for who in [Who::Vehicle(12), Who::Coordinator, Who::Plant] {
            assert_eq!(Who::from_process_name(&who.process_name()), Some(who));
        }
        assert_eq!(Who::from_process_name("vehicle-x"), None);
    }
}
