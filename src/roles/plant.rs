//! The plant role: the physical world. It owns simulated time and the airframes, reports each
//! vehicle's state (its navigation sensor) and applies each vehicle's command (its actuators).
use crate::core::airframe::{
    Actuation, Airframe, AirframeParams, AirframeState, StepLength, StepReport,
};
use crate::core::config::Config;
use crate::core::energy::EnergyParams;
use crate::core::faults::Failsafe;
use crate::core::geometry::{vec2, Turn};
use crate::core::mission::{MissionPlan, PlanKind, Stage};
use crate::roles::failsafe::PlantFaults;
use crate::roles::inbox::{admit_command_in, Rejections};
use crate::roles::messages::{CommandMsg, Header, StateMsg, PLANT_ID};
use crate::roles::telemetry::{Status, TelemetryRow};
use crate::roles::vehicle::VehicleSettings;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

/// Below this many airframes a tick is integrated on the calling thread: handing work to the
/// pool costs microseconds, an airframe step tens of nanoseconds.
const PARALLEL_MIN_AIRFRAMES: usize = 256;
/// Airframe steps per parallel task: enough to amortise rayon's hand-off.
const MIN_STEPS_PER_TASK: usize = 128;

#[derive(Debug)]
pub struct Plant {
    dt_s: f64,
    tick: u64,
    /// tick·ΔT, kept with the tick: every reading carries it, and converting the tick to a
    /// float for each of them was half a percent of a vehicle step's instructions.
    t_s: f64,
    airframes: Vec<Airframe>,
    /// Each vehicle's command for the current tick and the last one it flew (held when a
    /// command is late, in realtime mode).
    commands: Vec<CommandSlots>,
    pub energy_j: Vec<f64>,
    pub distance_m: Vec<f64>,
    /// Commands refused (wrong vehicle id, stale tick, non-finite numbers).
    pub rejected_commands: u64,
    /// Ticks at which a vehicle's command had not arrived and its last one was held.
    pub held_commands: u64,
    seq: u64,
    /// Who flies each airframe, the failsafe autopilots, command validation.
    faults: PlantFaults,
    /// Integrates the airframes on several threads; None: on this one. Results do not depend
    /// on it (each airframe's step reads only its own state and command).
    pool: Option<Arc<rayon::ThreadPool>>,
}

impl Plant {
    pub fn new(plan: &MissionPlan, config: &Config) -> Plant {
        Plant::with_states(
            plan.dt_s,
            &config.airframe,
            config.energy,
            config.scenario.seed,
            Plant::initial_states(plan, config),
        )
    }

    /// The plant shard of a fleet across hosts: the airframes of `vehicles` only (global
    /// ids, each below the plan's fleet size), numbered 0.. in that order, each starting as in
    /// the whole fleet's plant and drawing the same turbulence stream, so that every airframe
    /// flies as it would there.
    pub fn shard(plan: &MissionPlan, config: &Config, vehicles: &[u32]) -> Plant {
        let all = Plant::initial_states(plan, config);
        Plant::with_numbered_states(
            plan.dt_s,
            &config.airframe,
            config.energy,
            config.scenario.seed,
            vehicles
                .iter()
                .map(|&v| (v as usize, all[v as usize]))
                .collect(),
        )
    }

    /// Where each vehicle of `plan` starts.
    fn initial_states(plan: &MissionPlan, config: &Config) -> Vec<AirframeState> {
        let v = config.control.cruise_speed_mps;
        let z = config.control.altitude_m;
        match &plan.kind {
            // Each vehicle starts on its start circle, flying its tangent.
            PlanKind::Formation(f) => f
                .starts
                .iter()
                .map(|s| {
                    let heading = match f.turn {
                        Turn::Ccw => std::f64::consts::FRAC_PI_2,
                        Turn::Cw => -std::f64::consts::FRAC_PI_2,
                    };
                    AirframeState::level(s + vec2(f.start_radius_m, 0.0), z, heading, v)
                })
                .collect(),
            PlanKind::Follow(f) => vec![AirframeState::level(
                f.initial_position,
                z,
                f.initial_heading_rad,
                f.initial_speed_mps,
            )],
        }
    }

    pub fn with_states(
        dt_s: f64,
        params: &AirframeParams,
        energy: EnergyParams,
        seed: u64,
        initial: Vec<AirframeState>,
    ) -> Plant {
        let numbered = initial.into_iter().enumerate().collect();
        Plant::with_numbered_states(dt_s, params, energy, seed, numbered)
    }

    /// Airframes from their initial states, each with the turbulence stream of the vehicle
    /// number it is paired with (its index in the whole fleet).
    fn with_numbered_states(
        dt_s: f64,
        params: &AirframeParams,
        energy: EnergyParams,
        seed: u64,
        initial: Vec<(usize, AirframeState)>,
    ) -> Plant {
        let n = initial.len();
        // Each airframe gets its own turbulence stream, derived from the run seed.
        let seed_of = |i: usize| {
            seed.wrapping_mul(0x9E37_79B9_7F4A_7C15)
                .wrapping_add(i as u64)
        };
        let mut airframes: Vec<Airframe> = Vec::with_capacity(n);
        for (i, s) in initial {
            // All of the fleet's airframes share the first one's parameters.
            let airframe = match airframes.first() {
                Some(first) => first.new_like(s, seed_of(i)),
                None => Airframe::new(params, s, seed_of(i)).with_energy(energy),
            };
            airframes.push(airframe);
        }
        Plant {
            dt_s,
            tick: 0,
            t_s: 0.0,
            airframes,
            commands: vec![CommandSlots::default(); n],
            energy_j: vec![0.0; n],
            distance_m: vec![0.0; n],
            rejected_commands: 0,
            held_commands: 0,
            seq: 0,
            faults: PlantFaults::new(n),
            pool: None,
        }
    }

    /// Integrates the airframes on `pool` from now on (None: on the calling thread); the
    /// results are the same.
    pub fn set_thread_pool(&mut self, pool: Option<Arc<rayon::ThreadPool>>) {
        self.pool = pool;
    }

    pub fn tick(&self) -> u64 {
        self.tick
    }

    pub fn t_s(&self) -> f64 {
        self.t_s
    }

    pub fn vehicles(&self) -> usize {
        self.airframes.len()
    }

    pub fn airframe(&self, vehicle: usize) -> &Airframe {
        &self.airframes[vehicle]
    }

    /// The navigation sensor reading of `vehicle` at the current tick.
    pub fn sense(&mut self, vehicle: usize) -> StateMsg {
        let msg = self.state_msg(vehicle, self.seq);
        self.seq += 1;
        msg
    }

    /// The navigation sensor reading of every vehicle at the current tick, in vehicle order,
    /// appended to `states`: the same messages as [`Plant::sense`] called for each vehicle in
    /// turn (on the thread pool when there is one and the fleet is large).
    pub fn sense_all(&mut self, states: &mut Vec<StateMsg>) {
        let first_seq = self.seq;
        let n = self.airframes.len();
        match &self.pool {
            Some(pool) if n >= PARALLEL_MIN_AIRFRAMES => pool.install(|| {
                use rayon::prelude::*;
                let this = &*self;
                states.par_extend(
                    (0..n)
                        .into_par_iter()
                        .with_min_len(MIN_STEPS_PER_TASK)
                        .map(|i| this.state_msg(i, first_seq + i as u64)),
                );
            }),
            _ => states.extend((0..n).map(|i| self.state_msg(i, first_seq + i as u64))),
        }
        self.seq += n as u64;
    }

    /// Reserves the sequence numbers of one reading of every vehicle, as [`Plant::sense_all`]
    /// takes them, and returns the reader of those states (to read them where they are used,
    /// from several threads, instead of through a buffer).
    pub fn sensor(&mut self) -> Sensor<'_> {
        let first_seq = self.seq;
        self.seq += self.airframes.len() as u64;
        Sensor {
            plant: self,
            first_seq,
        }
    }

    /// Senses every vehicle in turn and actuates the command `control` answers its state
    /// with: the same as [`Plant::sense_all`] followed by [`Plant::actuate`] of each answer in
    /// vehicle order (a reading depends on no command of the current tick), in one pass.
    pub fn sense_and_actuate(&mut self, mut control: impl FnMut(&StateMsg, &mut CommandMsg)) {
        // Each command is actuated one vehicle late, from where `control` wrote it: reading it
        // right away stalls on its stores (the checks load two fields at a time, written one
        // at a time), which cost 4 % of a vehicle step. The order of admission is unchanged,
        // and no reading depends on a command of the current tick.
        let mut latest_two = [CommandMsg::default(); 2];
        for vehicle in 0..self.airframes.len() {
            let state = self.sense(vehicle);
            control(&state, &mut latest_two[vehicle % 2]);
            if vehicle > 0 {
                self.actuate(&latest_two[(vehicle - 1) % 2]);
            }
        }
        if let Some(last) = self.airframes.len().checked_sub(1) {
            self.actuate(&latest_two[last % 2]);
        }
    }

    /// `vehicle`'s state at the current tick as a message with sequence number `seq`.
    fn state_msg(&self, vehicle: usize, seq: u64) -> StateMsg {
        let s = self.airframes[vehicle].state();
        StateMsg {
            header: Header::new(PLANT_ID, seq, self.tick),
            vehicle: vehicle as u32,
            flags: 0,
            t_s: self.t_s(),
            x_m: s.position.x,
            y_m: s.position.y,
            z_m: s.altitude_m,
            heading_rad: s.heading_rad,
            airspeed_mps: s.airspeed_mps,
            ground_vx_mps: s.ground_velocity.x,
            ground_vy_mps: s.ground_velocity.y,
        }
    }

    /// Takes a vehicle's command for the current tick. Returns false (and counts it) when the
    /// command is for another tick, an unknown vehicle, or carries non-finite numbers.
    #[inline(always)]
    pub fn actuate(&mut self, cmd: &CommandMsg) -> bool {
        let index = cmd.vehicle as usize;
        // Also refuses other protocol versions, replays and commands for airframes whose
        // controller the plant has declared dead (counted by reason in `rejections`).
        if self
            .faults
            .admit_command(cmd, self.tick, self.airframes.len())
            .is_err()
        {
            self.rejected_commands += 1;
            return false;
        }
        self.commands[index].set_pending(cmd);
        true
    }

    /// [`Plant::actuate`] of each of `commands` in order; on the thread pool when there is one,
    /// the fleet is large and `commands[i]` is vehicle i's (each then touches only its own
    /// vehicle's order and pending slots, so the order of admission does not matter; the
    /// results are the same).
    pub fn actuate_all(&mut self, commands: &[CommandMsg]) {
        let n = self.airframes.len();
        let one_each = commands.len() == n
            && commands
                .iter()
                .enumerate()
                .all(|(i, c)| c.vehicle as usize == i);
        let pool = match &self.pool {
            Some(pool) if one_each && n >= PARALLEL_MIN_AIRFRAMES => pool.clone(),
            _ => {
                for command in commands {
                    self.actuate(command);
                }
                return;
            }
        };
        let tick = self.tick;
        let (status, order, rejections) = self.faults.admission(n);
        // Rare (a controller's own commands pass), so one lock for all of them costs nothing.
        let refused = Mutex::new(Vec::new());
        pool.install(|| {
            use rayon::prelude::*;
            (commands, &mut self.commands[..], order)
                .into_par_iter()
                .with_min_len(MIN_STEPS_PER_TASK)
                .enumerate()
                .for_each(|(i, (command, slots, order))| {
                    match admit_command_in(command, tick, n, status[i], order) {
                        Ok(()) => slots.set_pending(command),
                        Err(reason) => refused
                            .lock()
                            .unwrap_or_else(|poisoned| poisoned.into_inner())
                            .push(reason),
                    }
                });
        });
        let refused = refused
            .into_inner()
            .unwrap_or_else(|poisoned| poisoned.into_inner());
        for reason in &refused {
            rejections.count(reason);
        }
        self.rejected_commands += refused.len() as u64;
    }

    /// Whether every vehicle in `vehicles` has a command for the current tick.
    pub fn has_command(&self, vehicle: usize) -> bool {
        self.commands[vehicle].pending().is_some()
    }

    /// Integrates one control step. Every vehicle flies its command for this tick, or holds its
    /// last one when none arrived. Replaces `rows` with this tick's telemetry rows, row i
    /// vehicle i's (state at the start of the step, joined with the command flown).
    pub fn advance(&mut self, rows: &mut Vec<TelemetryRow>) {
        self.fly_failsafes();
        let tick = TickContext {
            t_s: self.t_s(),
            dt: StepLength::new(self.dt_s),
            faults: &self.faults,
            held: AtomicU64::new(0),
        };
        // The last tick's rows (the same number, in a run) are overwritten in place: a row
        // handed back by value was copied into the vector right after its fields were stored,
        // which stalled on the stores.
        rows.resize(
            self.airframes.len(),
            TelemetryRow::blank(0.0, 0, Stage::Spare),
        );
        let airframes = (
            &mut self.airframes,
            &mut self.commands,
            &mut self.energy_j,
            &mut self.distance_m,
        );
        match &self.pool {
            Some(pool) if airframes.0.len() >= PARALLEL_MIN_AIRFRAMES => pool.install(|| {
                use rayon::prelude::*;
                rows.par_iter_mut()
                    .zip(airframes.into_par_iter())
                    .with_min_len(MIN_STEPS_PER_TASK)
                    .enumerate()
                    .for_each(|(i, (row, v))| tick.step(i, v, row));
            }),
            _ => {
                let (airframes, commands, energy_j, distance_m) = airframes;
                rows.iter_mut()
                    .zip(airframes)
                    .zip(commands)
                    .zip(energy_j)
                    .zip(distance_m)
                    .enumerate()
                    .for_each(|(i, ((((row, a), c), e), d))| tick.step(i, (a, c, e, d), row));
            }
        }
        self.held_commands += tick.held.into_inner();
        self.tick += 1;
        self.t_s = self.tick as f64 * self.dt_s;
    }
}

/// The navigation sensor readings of one tick (see [`Plant::sensor`]).
pub struct Sensor<'a> {
    plant: &'a Plant,
    first_seq: u64,
}

impl Sensor<'_> {
    /// Vehicle `vehicle`'s reading: the message [`Plant::sense_all`] would have put at index
    /// `vehicle`.
    pub fn state(&self, vehicle: usize) -> StateMsg {
        self.plant
            .state_msg(vehicle, self.first_seq + vehicle as u64)
    }

    /// How many vehicles there are.
    pub fn vehicles(&self) -> usize {
        self.plant.airframes.len()
    }
}

/// One airframe's share of a tick: its airframe, commands, energy and distance.
type AirframeSlots<'a> = (
    &'a mut Airframe,
    &'a mut CommandSlots,
    &'a mut f64,
    &'a mut f64,
);

/// A vehicle's command for the current tick, if one arrived, and the last one it flew. Two
/// slots that swap roles when the command of the tick is flown: a command is copied once, when
/// it is admitted (copying it on to "last" every step was a fiftieth of a vehicle step).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct CommandSlots {
    slots: [Option<CommandMsg>; 2],
    /// Whether the second slot holds the last command flown (the other is the pending one).
    last_in_second: bool,
}

impl CommandSlots {
    fn pending_slot(&self) -> usize {
        usize::from(!self.last_in_second)
    }

    fn pending(&self) -> Option<&CommandMsg> {
        self.slots[self.pending_slot()].as_ref()
    }

    fn last(&self) -> Option<&CommandMsg> {
        self.slots[usize::from(self.last_in_second)].as_ref()
    }

    fn set_pending(&mut self, command: &CommandMsg) {
        self.slots[self.pending_slot()] = Some(*command);
    }

    fn clear_pending(&mut self) {
        self.slots[self.pending_slot()] = None;
    }

    /// The pending command (if any) was flown: it becomes the last one, and nothing is pending.
    fn flown(&mut self) {
        if self.pending().is_some() {
            self.last_in_second = !self.last_in_second;
            self.clear_pending();
        }
    }
}

/// What every airframe's step of one tick reads (shared by the threads).
struct TickContext<'a> {
    t_s: f64,
    /// None when the plant's step length is not positive and finite: nothing flies.
    dt: Option<StepLength>,
    faults: &'a PlantFaults,
    /// Commands held this tick (a count, so the order of the additions does not matter).
    held: AtomicU64,
}

impl TickContext<'_> {
    /// Flies vehicle `i` through the tick; writes its telemetry row.
    fn step(&self, i: usize, slots: AirframeSlots, row: &mut TelemetryRow) {
        let (airframe, commands, energy_j, distance_m) = slots;
        let status = self.faults.status(i);
        // Borrowed, not copied: a command is a hundred bytes, read here a dozen times.
        let cmd = match commands.pending() {
            Some(c) => Some(c),
            None => {
                if status == Status::Ok {
                    self.held.fetch_add(1, Ordering::Relaxed);
                }
                commands.last().filter(|_| status != Status::Lost)
            }
        };
        let s = airframe.state();
        let stage = match status {
            Status::Ok => cmd
                .and_then(|c| Stage::from_code(c.stage))
                .unwrap_or(Stage::Spare),
            Status::Failsafe | Status::Lost => Stage::Lost,
        };
        let actuation = cmd
            .map(|c| Actuation {
                lat_accel_mps2: c.lat_accel_mps2,
                along_accel_mps2: c.along_accel_mps2,
            })
            .unwrap_or_default();
        *row = TelemetryRow {
            t_s: self.t_s,
            vehicle: i as u32,
            stage,
            x_m: s.position.x,
            y_m: s.position.y,
            z_m: s.altitude_m,
            heading_rad: s.heading_rad,
            speed_mps: s.ground_velocity.norm(),
            lat_accel_mps2: actuation.lat_accel_mps2,
            along_accel_mps2: actuation.along_accel_mps2,
            ref_x_m: cmd.map_or(s.position.x, |c| c.ref_x_m),
            ref_y_m: cmd.map_or(s.position.y, |c| c.ref_y_m),
            vp_x_m: cmd.map_or(s.position.x, |c| c.vp_x_m),
            vp_y_m: cmd.map_or(s.position.y, |c| c.vp_y_m),
            tracking_error_m: cmd.map_or(0.0, |c| c.tracking_error_m),
            airspeed_mps: s.airspeed_mps,
            status,
            flown_lat_accel_mps2: 0.0,
        };
        if status == Status::Lost {
            // Out of the simulation: it neither flies nor spends energy, and a command that
            // arrived is dropped.
            commands.clear_pending();
            return;
        }
        let report = match self.dt {
            Some(dt) => airframe.step_by(actuation, dt),
            None => StepReport::default(),
        };
        row.flown_lat_accel_mps2 = report.flown_lat_accel_mps2;
        *energy_j += report.energy_j;
        *distance_m += report.distance_m;
        commands.flown();
    }
}

/// Faults: losing and reviving controllers, and the failsafe the plant flies meanwhile.
impl Plant {
    /// Chooses what the plant flies on an airframe whose controller died (see
    /// [`Failsafe`]); `settings` are the run's controller settings (the `circle` failsafe is the
    /// vehicles' own guidance law around a fixed centre), `turn` the mission's circling sense.
    pub fn configure_failsafe(
        &mut self,
        failsafe: Failsafe,
        radius_m: f64,
        turn: Turn,
        settings: VehicleSettings,
    ) {
        self.faults.configure(failsafe, radius_m, turn, settings);
    }

    /// Who flies `vehicle`'s airframe.
    pub fn status(&self, vehicle: usize) -> Status {
        self.faults.status(vehicle)
    }

    /// Whether `vehicle`'s own controller flies it, i.e. whether the plant waits for its command.
    pub fn is_live(&self, vehicle: usize) -> bool {
        self.faults.is_live(vehicle)
    }

    pub fn live_vehicles(&self) -> usize {
        self.faults.live_count()
    }

    /// The controller of `vehicle` is dead: from this tick on the plant flies the failsafe and
    /// stops waiting for its commands. False if it was not live.
    pub fn mark_lost(&mut self, vehicle: usize) -> bool {
        let Some(airframe) = self.airframes.get(vehicle) else {
            return false;
        };
        let s = airframe.state();
        let (position, heading) = (s.position, s.heading_rad);
        self.commands[vehicle].clear_pending();
        self.faults.mark_lost(vehicle, position, heading)
    }

    /// A restarted controller takes `vehicle`'s airframe back (from the next command on).
    /// False unless the airframe was flying on the failsafe.
    pub fn revive(&mut self, vehicle: usize) -> bool {
        self.faults.revive(vehicle)
    }

    /// Commands refused, by reason.
    pub fn rejections(&self) -> &Rejections {
        &self.faults.rejected
    }

    /// Runs the failsafe autopilots: each one's command becomes its airframe's command.
    fn fly_failsafes(&mut self) {
        for i in 0..self.airframes.len() {
            if self.faults.status(i) != Status::Failsafe {
                continue;
            }
            let state = self.state_msg(i, 0);
            if let Some(pilot) = self.faults.pilot(i) {
                self.commands[i].set_pending(&pilot.on_state(&state));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::geometry::vec2;

    fn plant(vehicles: usize) -> Plant {
        let initial = (0..vehicles)
            .map(|i| AirframeState::level(vec2(i as f64 * 500.0, 0.0), 50.0, 0.0, 30.0))
            .collect();
        Plant::with_states(
            0.1,
            &AirframeParams::default(),
            EnergyParams::default(),
            1,
            initial,
        )
    }

    #[test]
    fn a_late_command_holds_the_last_one_flown_and_a_lost_vehicles_command_is_dropped() {
        let mut plant = plant(2);
        let command = |vehicle: u32, tick: u64, lat: f64| {
            let mut c = CommandMsg::for_test(vehicle, tick, tick);
            c.lat_accel_mps2 = lat;
            c
        };
        let mut flown = Vec::new();
        let mut tick = |plant: &mut Plant, commands: &[CommandMsg]| {
            for c in commands {
                assert!(plant.actuate(c));
            }
            let pending: Vec<bool> = (0..2).map(|v| plant.has_command(v)).collect();
            let mut rows = Vec::new();
            plant.advance(&mut rows);
            flown.push((
                pending,
                rows.iter().map(|r| r.lat_accel_mps2).collect::<Vec<_>>(),
            ));
        };
        tick(&mut plant, &[command(0, 0, 1.5), command(1, 0, -2.0)]);
        tick(&mut plant, &[command(1, 1, -2.5)]);
        tick(&mut plant, &[]);
        tick(&mut plant, &[command(0, 3, 0.5), command(1, 3, 3.0)]);
        // Vehicle 1's command of tick 4 is admitted, then its controller is declared lost.
        assert!(plant.actuate(&command(1, 4, 9.0)));
        assert!(plant.mark_lost(1));
        assert!(!plant.has_command(1));
        tick(&mut plant, &[]);
        assert_eq!(
            flown,
            [
                (vec![true, true], vec![1.5, -2.0]),
                (vec![false, true], vec![1.5, -2.5]),
                (vec![false, false], vec![1.5, -2.5]),
                (vec![true, true], vec![0.5, 3.0]),
                // Vehicle 0 holds 0.5; vehicle 1's failsafe (no autopilot configured: hold
                // the last command) flies the last command it flew, not the dropped 9.0.
                (vec![false, false], vec![0.5, 3.0]),
            ]
        );
        assert_eq!(plant.status(1), Status::Failsafe);
        // Held while live: vehicle 0 at ticks 1, 2 and 4, vehicle 1 at tick 2.
        assert_eq!(plant.held_commands, 4);
    }

    /// Both plants hold the same commands, and fly the same tick.
    fn assert_same_tick(a: &mut Plant, b: &mut Plant, what: &str) {
        assert_eq!(a.commands, b.commands, "{what}");
        let (mut rows_a, mut rows_b) = (Vec::new(), Vec::new());
        a.advance(&mut rows_a);
        b.advance(&mut rows_b);
        assert_eq!(rows_a, rows_b, "{what}");
    }

    #[test]
    fn sensing_and_actuating_in_one_pass_equals_sensing_all_then_actuating_each() {
        // Vehicle v's answer at tick k: a command for itself, some of them refused.
        let answer = |state: &StateMsg| {
            let (v, tick) = (state.vehicle, state.header.tick);
            let mut c = CommandMsg::for_test(v, tick, tick);
            c.lat_accel_mps2 = state.x_m / 1e3 + 0.1 * f64::from(v);
            match (v + tick as u32) % 7 {
                1 => c.along_accel_mps2 = f64::INFINITY,
                3 => c.header.tick = tick + 1,
                _ => {}
            }
            c
        };
        for vehicles in [0, 1, 2, 5] {
            let (mut one_pass, mut reference) = (plant(vehicles), plant(vehicles));
            for _ in 0..4 {
                let mut sensed = Vec::new();
                one_pass.sense_and_actuate(|state, command| {
                    sensed.push(*state);
                    *command = answer(state);
                });
                let mut states = Vec::new();
                reference.sense_all(&mut states);
                for state in &states {
                    reference.actuate(&answer(state));
                }
                assert_eq!(sensed, states, "{vehicles} vehicles");
                assert_same_tick(
                    &mut one_pass,
                    &mut reference,
                    &format!("{vehicles} vehicles"),
                );
            }
            assert_eq!(one_pass.rejections(), reference.rejections());
            assert_eq!(one_pass.rejected_commands, reference.rejected_commands);
            if vehicles == 5 {
                // Refused when (vehicle + tick) % 7 is 1 or 3: 6 of the 20 commands.
                assert_eq!(one_pass.rejected_commands, 6);
            }
        }
    }

    #[test]
    fn a_tick_replaces_whatever_rows_it_is_given() {
        let mut reference = plant(3);
        let mut fresh = Vec::new();
        reference.advance(&mut fresh);
        assert_eq!(fresh.len(), 3);
        assert_eq!(
            fresh.iter().map(|r| r.x_m).collect::<Vec<_>>(),
            [0.0, 500.0, 1000.0]
        );
        for stale in [0, 2, 3, 7] {
            let mut rows = vec![TelemetryRow::blank(1.0, 9, Stage::Lost); stale];
            let mut p = plant(3);
            p.advance(&mut rows);
            assert_eq!(rows, fresh, "{stale} stale rows");
        }
    }

    #[test]
    fn admitting_a_tick_on_the_pool_equals_admitting_it_in_order() {
        let vehicles = 700;
        let pool = Arc::new(
            rayon::ThreadPoolBuilder::new()
                .num_threads(2)
                .build()
                .unwrap(),
        );
        let mut serial = plant(vehicles);
        let mut parallel = plant(vehicles);
        parallel.set_thread_pool(Some(pool));
        serial.mark_lost(5);
        parallel.mark_lost(5);
        for tick in 0..3u64 {
            let commands: Vec<CommandMsg> = (0..vehicles as u32)
                .map(|v| {
                    let mut c = CommandMsg::for_test(v, tick, tick);
                    match (v + tick as u32) % 50 {
                        1 => c.lat_accel_mps2 = f64::NAN,
                        2 => c.header.tick = tick + 1,
                        4 => c.stage = 250,
                        _ => {}
                    }
                    c
                })
                .collect();
            // Without a pool: one command after the other, the reference.
            serial.actuate_all(&commands);
            parallel.actuate_all(&commands);
            if tick == 1 {
                // Replayed: refused as out of sequence.
                serial.actuate_all(&commands);
                parallel.actuate_all(&commands);
            }
            assert_same_tick(&mut serial, &mut parallel, &format!("tick {tick}"));
        }
        assert_eq!(serial.rejections(), parallel.rejections());
        assert!(
            serial.rejected_commands > 100,
            "{}",
            serial.rejected_commands
        );
        for reason in [
            "non_finite",
            "stale_tick",
            "sequence",
            "out_of_range",
            "not_alive",
        ] {
            assert!(serial.rejections().get(reason) > 0, "{reason}");
        }
    }
}
