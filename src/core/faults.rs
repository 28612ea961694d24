//! Fault injection, the pure part: the `[faults]` table of a configuration (what fails when,
//! and what the fleet does about it), its validation, the schedule in ticks, the fate of each
//! virtual-point update under a drop/delay window, and the shape a formation re-forms into.
//!
//! ```toml
//! [faults]
//! failsafe = "circle"        # what the plant flies on an airframe whose controller died
//! failsafe_radius_m = 150.0
//!
//! [[faults.events]]
//! t_s = 300.0
//! kind = "kill"              # kill | restart | drop_updates | delay_updates
//! target = "vehicle"         # vehicle | coordinator | plant
//! id = 2
//!
//! [[faults.events]]
//! t_s = 400.0
//! kind = "drop_updates"
//! target = "coordinator"     # every update; or target = "vehicle", id = N: the updates to N
//! duration_s = 60.0
//! fraction = 0.5
//! ```
//!
//! The loss policy (keep the shape with a hole, or re-form a regular polygon of the survivors)
//! belongs to the mission: `mission.on_vehicle_loss`.
use crate::core::config::{Problem, Problems};
use crate::core::geometry::{vec2, Vec2};
use serde::{Deserialize, Serialize};

/// What the plant flies on an airframe whose onboard controller is gone.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum Failsafe {
    /// Keep flying the last command received (a circle if it was turning, a line if not).
    HoldLast,
    /// The autopilot's failsafe: circle the point where the controller was lost.
    #[default]
    Circle,
    /// The airframe leaves the simulation (it is lost); a restarted controller cannot return.
    Remove,
}

impl Failsafe {
    pub fn name(self) -> &'static str {
        match self {
            Failsafe::HoldLast => "hold_last",
            Failsafe::Circle => "circle",
            Failsafe::Remove => "remove",
        }
    }
}

/// What the coordinator does with the formation when a vehicle is lost (or rejoins).
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum LossPolicy {
    /// Keep the N-slot shape: the lost vehicle's slot stays empty (a returning vehicle, or a
    /// spare, fills it); nobody else moves.
    KeepShape,
    /// Re-form a regular polygon of the survivors (an (N−1)-gon after one loss), same centre,
    /// circumradius and first-vertex angle as the configured shape; the survivors are
    /// re-assigned to its vertices by the assignment of eq. 4–10.
    #[default]
    Reform,
}

/// What a fault event does.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum FaultKind {
    /// SIGKILL the target's process.
    Kill,
    /// Start the target's process again (it must have been killed before).
    Restart,
    /// Lose `fraction` of the virtual-point updates sent during `duration_s`.
    DropUpdates,
    /// Deliver `fraction` of the virtual-point updates sent during `duration_s` `delay_s` late.
    DelayUpdates,
}

impl FaultKind {
    pub fn name(self) -> &'static str {
        match self {
            FaultKind::Kill => "kill",
            FaultKind::Restart => "restart",
            FaultKind::DropUpdates => "drop_updates",
            FaultKind::DelayUpdates => "delay_updates",
        }
    }

    /// Whether the fault acts on a process (and needs the launcher), not on messages.
    pub fn is_process_fault(self) -> bool {
        matches!(self, FaultKind::Kill | FaultKind::Restart)
    }
}

/// Which process a fault event hits.
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    PartialOrd,
    Ord,
    Hash,
    Serialize,
    Deserialize,
    schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum FaultTarget {
    Vehicle,
    Coordinator,
    Plant,
}

impl FaultTarget {
    pub fn name(self) -> &'static str {
        match self {
            FaultTarget::Vehicle => "vehicle",
            FaultTarget::Coordinator => "coordinator",
            FaultTarget::Plant => "plant",
        }
    }
}

/// One scheduled fault, `[[faults.events]]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct FaultEvent {
    /// Simulated time of the fault (rounded to the nearest control tick).
    pub t_s: f64,
    /// What happens: kill, restart, drop_updates or delay_updates.
    pub kind: FaultKind,
    /// What it happens to: vehicle (with `id`), coordinator or plant.
    pub target: FaultTarget,
    /// Vehicle id, for `target = "vehicle"`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub id: Option<u32>,
    /// drop_updates / delay_updates: how long the window lasts.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub duration_s: Option<f64>,
    /// drop_updates / delay_updates: the share of updates affected, in (0, 1].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fraction: Option<f64>,
    /// delay_updates: how late the affected updates arrive.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub delay_s: Option<f64>,
}

/// The `[faults]` table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct FaultsConfig {
    /// What the plant flies on an orphaned airframe.
    pub failsafe: Failsafe,
    /// Radius of the `circle` failsafe.
    pub failsafe_radius_m: f64,
    /// In transfer, the formation counts as recovered once every live vehicle tracks its
    /// virtual point within this distance (in serve stages the bound is eq. 2's ε).
    pub recovery_error_m: f64,
    /// The faults, in any order (`[[faults.events]]` tables).
    pub events: Vec<FaultEvent>,
    /// Faults of whole hosts of a fleet across hosts (`[[faults.hosts]]`, `--engine net
    /// --mode realtime` only), in any order: see [`crate::core::host_faults`].
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub hosts: Vec<crate::core::host_faults::HostFault>,
}

impl Default for FaultsConfig {
    fn default() -> Self {
        FaultsConfig {
            failsafe: Failsafe::Circle,
            failsafe_radius_m: 150.0,
            recovery_error_m: 30.0,
            events: Vec::new(),
            hosts: Vec::new(),
        }
    }
}

impl FaultsConfig {
    /// Pushes one problem per bad value. `vehicles` is the fleet size (ids must be below it),
    /// `dt_s` the control interval (two events of one target must fall on different ticks).
    pub fn check(&self, key: &str, vehicles: usize, dt_s: f64, problems: &mut Problems) {
        use crate::core::config::limits::DISTANCE;
        problems.positive(&format!("{key}.failsafe_radius_m"), self.failsafe_radius_m);
        problems.at_most(
            &format!("{key}.failsafe_radius_m"),
            self.failsafe_radius_m,
            DISTANCE,
        );
        problems.positive(&format!("{key}.recovery_error_m"), self.recovery_error_m);
        problems.at_most(
            &format!("{key}.recovery_error_m"),
            self.recovery_error_m,
            DISTANCE,
        );
        for (i, e) in self.events.iter().enumerate() {
            check_event(&format!("{key}.events[{i}]"), e, vehicles, problems);
        }
        check_sequence(key, &self.events, dt_s, problems);
    }

    /// Process faults (kill, restart) in tick order; events of one tick keep file order.
    pub fn process_schedule(&self, dt_s: f64) -> Vec<(u64, FaultEvent)> {
        let mut events: Vec<(u64, FaultEvent)> = self
            .events
            .iter()
            .filter(|e| e.kind.is_process_fault())
            .map(|e| (to_tick(e.t_s, dt_s), *e))
            .collect();
        events.sort_by_key(|&(tick, _)| tick);
        events
    }

    /// The drop/delay windows, in ticks.
    pub fn update_faults(&self, dt_s: f64, seed: u64) -> UpdateFaults {
        let windows = self
            .events
            .iter()
            .filter_map(|e| {
                let effect = match e.kind {
                    FaultKind::DropUpdates => UpdateEffect::Drop,
                    FaultKind::DelayUpdates => UpdateEffect::Delay {
                        ticks: to_tick(e.delay_s.unwrap_or(0.0), dt_s).max(1),
                    },
                    _ => return None,
                };
                let from_tick = to_tick(e.t_s, dt_s);
                let to_tick = from_tick + to_tick_len(e.duration_s.unwrap_or(0.0), dt_s);
                let vehicle = if e.target == FaultTarget::Vehicle {
                    e.id
                } else {
                    None
                };
                Some(UpdateWindow {
                    from_tick,
                    to_tick,
                    vehicle,
                    fraction: e.fraction.unwrap_or(1.0),
                    effect,
                })
            })
            .collect();
        UpdateFaults { windows, seed }
    }

    /// No process, message or host fault.
    pub fn is_empty(&self) -> bool {
        self.events.is_empty() && self.hosts.is_empty()
    }
}

/// The tick a time falls on (the same rounding as the mission timeline).
pub fn to_tick(t_s: f64, dt_s: f64) -> u64 {
    (t_s / dt_s).round().max(0.0) as u64
}

fn to_tick_len(duration_s: f64, dt_s: f64) -> u64 {
    (duration_s / dt_s).round().max(1.0) as u64
}

fn check_event(key: &str, e: &FaultEvent, vehicles: usize, p: &mut Problems) {
    use crate::core::config::limits::TIME;
    p.non_negative(&format!("{key}.t_s"), e.t_s);
    p.at_most(&format!("{key}.t_s"), e.t_s, TIME);
    for (name, value) in [("duration_s", e.duration_s), ("delay_s", e.delay_s)] {
        if let Some(v) = value {
            p.at_most(&format!("{key}.{name}"), v, TIME);
        }
    }
    match (e.target, e.id) {
        (FaultTarget::Vehicle, None) => p.push(Problem::error(
            format!("{key}.id"),
            "missing",
            format!("target = \"vehicle\" needs the vehicle's id, 0..{vehicles}"),
        )),
        (FaultTarget::Vehicle, Some(id)) if id as usize >= vehicles => p.push(Problem::error(
            format!("{key}.id"),
            id,
            format!("this fleet has vehicles 0..{vehicles}: use an id below {vehicles}"),
        )),
        (FaultTarget::Coordinator | FaultTarget::Plant, Some(id)) => p.push(Problem::error(
            format!("{key}.id"),
            id,
            format!(
                "only target = \"vehicle\" takes an id; remove it for target = \"{}\"",
                e.target.name()
            ),
        )),
        _ => {}
    }
    let window = |p: &mut Problems| {
        match e.duration_s {
            Some(d) => p.positive(&format!("{key}.duration_s"), d),
            None => p.push(Problem::error(
                format!("{key}.duration_s"),
                "missing",
                format!("{} needs how long it lasts, in seconds", e.kind.name()),
            )),
        }
        match e.fraction {
            Some(f) if !(f.is_finite() && f > 0.0 && f <= 1.0) => p.push(Problem::error(
                format!("{key}.fraction"),
                f,
                "must be a share of updates in (0, 1], e.g. 0.25",
            )),
            Some(_) => {}
            None => p.push(Problem::error(
                format!("{key}.fraction"),
                "missing",
                "needs the share of updates affected, in (0, 1]",
            )),
        }
        if e.target == FaultTarget::Plant {
            p.push(Problem::error(
                format!("{key}.target"),
                "plant",
                "virtual-point updates come from the coordinator: use target = \"coordinator\" (all of them) or \"vehicle\" with an id",
            ));
        }
    };
    let no_window_fields = |p: &mut Problems| {
        for (name, present) in [
            ("duration_s", e.duration_s.is_some()),
            ("fraction", e.fraction.is_some()),
            ("delay_s", e.delay_s.is_some()),
        ] {
            if present {
                p.push(Problem::error(
                    format!("{key}.{name}"),
                    "set",
                    format!("kind = \"{}\" takes no {name}; remove it", e.kind.name()),
                ));
            }
        }
    };
    match e.kind {
        FaultKind::Kill => no_window_fields(p),
        FaultKind::Restart => {
            no_window_fields(p);
            if e.target == FaultTarget::Plant {
                p.push(Problem::error(
                    format!("{key}.target"),
                    "plant",
                    "the plant owns simulated time and cannot be restarted; restart a vehicle or the coordinator",
                ));
            }
        }
        FaultKind::DropUpdates => {
            window(p);
            if e.delay_s.is_some() {
                p.push(Problem::error(
                    format!("{key}.delay_s"),
                    "set",
                    "drop_updates takes no delay_s (use kind = \"delay_updates\")",
                ));
            }
        }
        FaultKind::DelayUpdates => {
            window(p);
            match e.delay_s {
                Some(d) => p.positive(&format!("{key}.delay_s"), d),
                None => p.push(Problem::error(
                    format!("{key}.delay_s"),
                    "missing",
                    "delay_updates needs how late updates arrive, in seconds",
                )),
            }
        }
    }
}

/// Kills and restarts of one target must alternate (kill, restart, kill, ...), one tick apart
/// at least; nothing may follow the plant's death.
fn check_sequence(key: &str, events: &[FaultEvent], dt_s: f64, p: &mut Problems) {
    if !(dt_s.is_finite() && dt_s > 0.0) || events.iter().any(|e| !e.t_s.is_finite()) {
        return;
    }
    let mut order: Vec<(usize, &FaultEvent)> = events
        .iter()
        .enumerate()
        .filter(|(_, e)| e.kind.is_process_fault())
        .collect();
    order.sort_by(|a, b| a.1.t_s.total_cmp(&b.1.t_s).then(a.0.cmp(&b.0)));
    let mut state: std::collections::BTreeMap<(FaultTarget, Option<u32>), (bool, u64)> =
        Default::default();
    let mut plant_killed_at: Option<f64> = None;
    for (i, e) in order {
        let tick = to_tick(e.t_s, dt_s);
        if let Some(t) = plant_killed_at {
            p.push(Problem::error(
                format!("{key}.events[{i}].t_s"),
                e.t_s,
                format!("the plant is killed at t_s = {t}, which ends the run: nothing can happen after it"),
            ));
            continue;
        }
        let entry = state.entry((e.target, e.id)).or_insert((false, 0));
        let (dead, since) = *entry;
        let what = match e.id {
            Some(id) => format!("{} {id}", e.target.name()),
            None => e.target.name().to_string(),
        };
        match e.kind {
            FaultKind::Kill if dead => p.push(Problem::error(
                format!("{key}.events[{i}].kind"),
                "kill",
                format!("{what} is already dead since tick {since}: restart it first"),
            )),
            FaultKind::Restart if !dead => p.push(Problem::error(
                format!("{key}.events[{i}].kind"),
                "restart",
                format!(
                    "{what} is not dead at t_s = {}: kill it at an earlier time first",
                    e.t_s
                ),
            )),
            FaultKind::Restart if tick <= since => p.push(Problem::error(
                format!("{key}.events[{i}].t_s"),
                e.t_s,
                format!(
                    "{what} is killed at tick {since}: restart it at least one control step later"
                ),
            )),
            _ => *entry = (e.kind == FaultKind::Kill, tick),
        }
        if e.target == FaultTarget::Plant && e.kind == FaultKind::Kill {
            plant_killed_at = Some(e.t_s);
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum UpdateEffect {
    Drop,
    Delay { ticks: u64 },
}

/// One drop/delay window over ticks `[from_tick, to_tick)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UpdateWindow {
    pub from_tick: u64,
    pub to_tick: u64,
    /// Only the updates to this vehicle (None: every update).
    pub vehicle: Option<u32>,
    pub fraction: f64,
    pub effect: UpdateEffect,
}

/// What happens to one virtual-point update.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fate {
    Deliver,
    Drop,
    /// Deliver at this tick instead.
    DelayUntil(u64),
}

/// The drop/delay windows of a run. The fate of an update is a pure function of the run seed
/// and the update's identity, so both engines drop the same updates.
#[derive(Debug, Clone, PartialEq)]
pub struct UpdateFaults {
    pub windows: Vec<UpdateWindow>,
    pub seed: u64,
}

impl UpdateFaults {
    pub fn is_empty(&self) -> bool {
        self.windows.is_empty()
    }

    /// The fate of the update with sender sequence `seq` to `vehicle`, sent at `tick`. The first
    /// window that selects it decides.
    pub fn fate(&self, tick: u64, vehicle: u32, seq: u64) -> Fate {
        for (w, window) in self.windows.iter().enumerate() {
            let active = tick >= window.from_tick
                && tick < window.to_tick
                && window.vehicle.is_none_or(|v| v == vehicle);
            if active && unit_hash(self.seed, w as u64, vehicle, seq) < window.fraction {
                return match window.effect {
                    UpdateEffect::Drop => Fate::Drop,
                    UpdateEffect::Delay { ticks } => Fate::DelayUntil(tick + ticks),
                };
            }
        }
        Fate::Deliver
    }
}

/// A uniform number in [0, 1) from the identity of an update (splitmix64 finaliser).
fn unit_hash(seed: u64, window: u64, vehicle: u32, seq: u64) -> f64 {
    let mut z = seed
        ^ window.wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ (u64::from(vehicle) << 40)
        ^ seq.wrapping_mul(0xD1B5_4A32_D192_ED03);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^= z >> 31;
    (z >> 11) as f64 / (1u64 << 53) as f64
}

/// The slot offsets of a formation re-formed for `count` vehicles: a regular `count`-gon whose
/// circumradius is the farthest configured slot's distance from the centre and whose first
/// vertex points where the first configured slot does. With the paper's hexagon and five
/// survivors this is the regular pentagon of circumradius 1500 m with a vertex on +x. Its sides
/// (2R·sin(π/count)) are never shorter than the configured polygon's, so eq. 2's separation
/// still holds. `count ≥ configured.len()` gives the configured offsets back.
pub fn reformed_offsets(configured: &[Vec2], count: usize) -> Vec<Vec2> {
    if count >= configured.len() {
        return configured.to_vec();
    }
    let radius = configured.iter().map(|o| o.norm()).fold(0.0, f64::max);
    let rotation = configured
        .first()
        .filter(|o| o.norm() > 0.0)
        .map_or(0.0, |o| o.y.atan2(o.x));
    (0..count)
        .map(|k| {
            let (s, c) = (rotation + std::f64::consts::TAU * k as f64 / count as f64).sin_cos();
            vec2(radius * c, radius * s)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn event(t_s: f64, kind: FaultKind, target: FaultTarget, id: Option<u32>) -> FaultEvent {
        FaultEvent {
            t_s,
            kind,
            target,
            id,
            duration_s: None,
            fraction: None,
            delay_s: None,
        }
    }

    fn problems(config: &FaultsConfig) -> Vec<String> {
        let mut p = Problems::default();
        config.check("faults", 6, 1.0, &mut p);
        p.0.iter().map(|p| p.key.clone()).collect()
    }

    #[test]
    fn a_valid_schedule_has_no_problems_and_sorts_by_tick() {
        let config = FaultsConfig {
            events: vec![
                event(300.4, FaultKind::Restart, FaultTarget::Vehicle, Some(2)),
                event(100.0, FaultKind::Kill, FaultTarget::Vehicle, Some(2)),
                event(50.0, FaultKind::Kill, FaultTarget::Coordinator, None),
                event(80.0, FaultKind::Restart, FaultTarget::Coordinator, None),
            ],
            ..Default::default()
        };
        assert!(problems(&config).is_empty(), "{:?}", problems(&config));
        let ticks: Vec<u64> = config
            .process_schedule(1.0)
            .iter()
            .map(|(t, _)| *t)
            .collect();
        assert_eq!(ticks, vec![50, 80, 100, 300]);
    }

    #[test]
    fn every_bad_event_is_named_by_its_key() {
        let config = FaultsConfig {
            failsafe_radius_m: -1.0,
            events: vec![
                event(10.0, FaultKind::Kill, FaultTarget::Vehicle, None),
                event(10.0, FaultKind::Kill, FaultTarget::Vehicle, Some(6)),
                event(10.0, FaultKind::Restart, FaultTarget::Vehicle, Some(1)),
                event(-1.0, FaultKind::Kill, FaultTarget::Coordinator, Some(0)),
                event(20.0, FaultKind::DropUpdates, FaultTarget::Plant, None),
                FaultEvent {
                    fraction: Some(1.5),
                    duration_s: Some(10.0),
                    ..event(5.0, FaultKind::DelayUpdates, FaultTarget::Coordinator, None)
                },
                event(30.0, FaultKind::Restart, FaultTarget::Plant, None),
            ],
            ..Default::default()
        };
        let keys = problems(&config);
        for key in [
            "faults.failsafe_radius_m",
            "faults.events[0].id",
            "faults.events[1].id",
            "faults.events[2].kind",
            "faults.events[3].t_s",
            "faults.events[3].id",
            "faults.events[4].duration_s",
            "faults.events[4].fraction",
            "faults.events[4].target",
            "faults.events[5].fraction",
            "faults.events[5].delay_s",
            "faults.events[6].target",
        ] {
            assert!(
                keys.iter().any(|k| k == key),
                "{key} not reported in {keys:?}"
            );
        }
    }

    #[test]
    fn kill_and_restart_must_alternate_a_tick_apart() {
        let twice = FaultsConfig {
            events: vec![
                event(10.0, FaultKind::Kill, FaultTarget::Vehicle, Some(1)),
                event(20.0, FaultKind::Kill, FaultTarget::Vehicle, Some(1)),
            ],
            ..Default::default()
        };
        assert_eq!(problems(&twice), vec!["faults.events[1].kind"]);
        let same_tick = FaultsConfig {
            events: vec![
                event(10.0, FaultKind::Kill, FaultTarget::Vehicle, Some(1)),
                event(10.2, FaultKind::Restart, FaultTarget::Vehicle, Some(1)),
            ],
            ..Default::default()
        };
        assert_eq!(problems(&same_tick), vec!["faults.events[1].t_s"]);
        let after_plant = FaultsConfig {
            events: vec![
                event(10.0, FaultKind::Kill, FaultTarget::Plant, None),
                event(20.0, FaultKind::Kill, FaultTarget::Vehicle, Some(1)),
            ],
            ..Default::default()
        };
        assert_eq!(problems(&after_plant), vec!["faults.events[1].t_s"]);
    }

    #[test]
    fn drop_fraction_is_honoured_and_deterministic() {
        let config = FaultsConfig {
            events: vec![FaultEvent {
                duration_s: Some(100.0),
                fraction: Some(0.3),
                ..event(10.0, FaultKind::DropUpdates, FaultTarget::Coordinator, None)
            }],
            ..Default::default()
        };
        let faults = config.update_faults(1.0, 7);
        assert_eq!(faults.fate(9, 0, 1), Fate::Deliver);
        assert_eq!(faults.fate(110, 0, 1), Fate::Deliver);
        let dropped = (0..20_000u64)
            .filter(|&seq| faults.fate(50, (seq % 6) as u32, seq) == Fate::Drop)
            .count();
        let share = dropped as f64 / 20_000.0;
        assert!((share - 0.3).abs() < 0.015, "dropped share {share}");
        let again = (0..20_000u64)
            .filter(|&seq| faults.fate(50, (seq % 6) as u32, seq) == Fate::Drop)
            .count();
        assert_eq!(dropped, again);
    }

    #[test]
    fn delay_windows_name_the_delivery_tick_and_vehicle_windows_spare_the_others() {
        let config = FaultsConfig {
            events: vec![FaultEvent {
                duration_s: Some(10.0),
                fraction: Some(1.0),
                delay_s: Some(5.0),
                ..event(10.0, FaultKind::DelayUpdates, FaultTarget::Vehicle, Some(3))
            }],
            ..Default::default()
        };
        let faults = config.update_faults(0.5, 1);
        assert_eq!(faults.fate(20, 3, 0), Fate::DelayUntil(30));
        assert_eq!(faults.fate(20, 2, 0), Fate::Deliver);
        assert_eq!(faults.fate(40, 3, 0), Fate::Deliver);
    }

    #[test]
    fn reformed_hexagon_is_the_regular_pentagon_of_the_same_radius() {
        let hexagon: Vec<Vec2> = (0..6)
            .map(|k| 1500.0 * crate::core::geometry::unit(std::f64::consts::TAU * k as f64 / 6.0))
            .collect();
        let pentagon = reformed_offsets(&hexagon, 5);
        assert_eq!(pentagon.len(), 5);
        for (k, p) in pentagon.iter().enumerate() {
            assert!((p.norm() - 1500.0).abs() < 1e-9);
            let angle = p.y.atan2(p.x).rem_euclid(std::f64::consts::TAU);
            assert!((angle - std::f64::consts::TAU * k as f64 / 5.0).abs() < 1e-9);
        }
        // Sides: 2R sin(π/5) ≈ 1763 m > the hexagon's 1500 m.
        assert!(
            ((pentagon[0] - pentagon[1]).norm() - 3000.0 * (std::f64::consts::PI / 5.0).sin())
                .abs()
                < 1e-9
        );
        assert_eq!(reformed_offsets(&hexagon, 6), hexagon);
        assert_eq!(reformed_offsets(&hexagon, 9), hexagon);
        assert!(reformed_offsets(&hexagon, 0).is_empty());
    }
}
