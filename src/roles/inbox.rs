//! The validation every received message passes before a role acts on it: protocol version,
//! sender, addressee or id range, finite numbers, a known stage or law, and (tick, sequence)
//! order per sender, which refuses replays but lets a restarted sender through. A refused
//! message is counted by reason ([`Rejections`]), never applied, never a panic.
use crate::core::mission::Stage;
use crate::roles::failsafe::FleetEvent;
use crate::roles::messages::{
    ClockMsg, CommandMsg, FleetEventMsg, Header, StateMsg, VirtualPointMsg, COORDINATOR_ID,
    PLANT_ID, PROTOCOL_VERSION,
};
use crate::roles::telemetry::Status;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Messages refused, by reason (`version`, `sender`, `sequence`, `non_finite`, `out_of_range`,
/// `stale_tick`, `not_alive`, `invalid_law`, ...). Never applied, never a panic.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Rejections(pub BTreeMap<String, u64>);

impl Rejections {
    pub fn count(&mut self, reason: &str) {
        *self.0.entry(reason.to_string()).or_insert(0) += 1;
    }

    pub fn total(&self) -> u64 {
        self.0.values().sum()
    }

    pub fn get(&self, reason: &str) -> u64 {
        self.0.get(reason).copied().unwrap_or(0)
    }

    pub fn merge(&mut self, other: &Rejections) {
        for (reason, n) in &other.0 {
            *self.0.entry(reason.clone()).or_insert(0) += n;
        }
    }
}

/// Per-sender ordering: a message must come after the last one accepted from the same sender,
/// in (tick, sequence) order. A restarted sender starts its sequence again but at a later tick,
/// so it passes; a replayed or reordered message does not.
#[derive(Debug, Clone, Default)]
pub struct Ordering {
    last: Vec<Option<(u64, u64)>>,
}

/// The last (tick, sequence) accepted from one sender (see [`Ordering`]).
pub type OrderSlot = Option<(u64, u64)>;

/// Whether `header` comes after `last` (and if so, it becomes the last).
fn admit_in_order(last: &mut OrderSlot, header: &Header) -> bool {
    let key = (header.tick, header.seq);
    if last.is_some_and(|last| key <= last) {
        return false;
    }
    *last = Some(key);
    true
}

impl Ordering {
    pub fn admit(&mut self, slot: usize, header: &Header) -> bool {
        if self.last.len() <= slot {
            self.last.resize(slot + 1, None);
        }
        admit_in_order(&mut self.last[slot], header)
    }

    /// The slots of senders `0..senders`, to admit from several threads at once (one slot each).
    pub fn slots_mut(&mut self, senders: usize) -> &mut [OrderSlot] {
        if self.last.len() < senders {
            self.last.resize(senders, None);
        }
        &mut self.last[..senders]
    }

    /// Forgets a sender (its next message may start anywhere).
    pub fn forget(&mut self, slot: usize) {
        if let Some(last) = self.last.get_mut(slot) {
            *last = None;
        }
    }
}

fn all_finite(values: &[f64]) -> bool {
    // |v| < ∞ fails for ±∞ and NaN; folded without short-circuits (branch-free).
    values
        .iter()
        .fold(true, |all, v| all & (v.abs() < f64::INFINITY))
}

/// Validation of what a vehicle process receives: its own state from the plant and its own
/// virtual-point updates from the coordinator.
#[derive(Debug, Clone)]
pub struct Inbox {
    id: u32,
    order: Ordering,
    pub rejected: Rejections,
}

impl Inbox {
    pub fn new(id: u32) -> Self {
        Inbox {
            id,
            order: Ordering::default(),
            rejected: Rejections::default(),
        }
    }

    fn refuse(&mut self, reason: &'static str) -> bool {
        self.rejected.count(reason);
        tracing::warn!(vehicle = self.id, reason, "dropped an invalid message");
        false
    }

    /// Whether `msg` may be flown: version, sender, addressee, finite numbers, order.
    pub fn admit_state(&mut self, msg: &StateMsg) -> bool {
        if msg.header.version != PROTOCOL_VERSION {
            return self.refuse("version");
        }
        if msg.header.sender != PLANT_ID {
            return self.refuse("sender");
        }
        if msg.vehicle != self.id {
            return self.refuse("out_of_range");
        }
        let numbers = [
            msg.t_s,
            msg.x_m,
            msg.y_m,
            msg.z_m,
            msg.heading_rad,
            msg.airspeed_mps,
            msg.ground_vx_mps,
            msg.ground_vy_mps,
        ];
        if !all_finite(&numbers) {
            return self.refuse("non_finite");
        }
        if !self.order.admit(0, &msg.header) {
            return self.refuse("sequence");
        }
        true
    }

    /// Whether `msg` may be applied: version, sender, addressee, a decodable law, order.
    pub fn admit_update(&mut self, msg: &VirtualPointMsg) -> bool {
        if msg.header.version != PROTOCOL_VERSION {
            return self.refuse("version");
        }
        if msg.header.sender != COORDINATOR_ID {
            return self.refuse("sender");
        }
        if msg.vehicle != self.id {
            return self.refuse("out_of_range");
        }
        if msg.decode().is_err() {
            return self.refuse("invalid_law");
        }
        if !self.order.admit(1, &msg.header) {
            return self.refuse("sequence");
        }
        true
    }
}

/// Validation of what the coordinator receives from the plant.
#[derive(Debug, Clone, Default)]
pub struct CoordinatorInbox {
    order: Ordering,
    pub rejected: Rejections,
}

impl CoordinatorInbox {
    fn refuse(&mut self, reason: &'static str) -> bool {
        self.rejected.count(reason);
        tracing::warn!(reason, "coordinator dropped an invalid message");
        false
    }

    pub fn admit_clock(&mut self, msg: &ClockMsg) -> bool {
        if msg.header.version != PROTOCOL_VERSION {
            return self.refuse("version");
        }
        if msg.header.sender != PLANT_ID {
            return self.refuse("sender");
        }
        if !msg.t_s.is_finite() {
            return self.refuse("non_finite");
        }
        if !self.order.admit(0, &msg.header) {
            return self.refuse("sequence");
        }
        true
    }

    /// The event a valid fleet message carries.
    pub fn admit_fleet_event(
        &mut self,
        msg: &FleetEventMsg,
        vehicles: usize,
    ) -> Option<FleetEvent> {
        if msg.header.version != PROTOCOL_VERSION {
            self.refuse("version");
            return None;
        }
        if msg.header.sender != PLANT_ID {
            self.refuse("sender");
            return None;
        }
        if msg.vehicle as usize >= vehicles {
            self.refuse("out_of_range");
            return None;
        }
        if !self.order.admit(1, &msg.header) {
            self.refuse("sequence");
            return None;
        }
        match FleetEvent::decode(msg) {
            Some(event) => Some(event),
            None => {
                self.refuse("out_of_range");
                None
            }
        }
    }
}

/// Every reason a command is refused: [`check_command`], then the order of its sender's
/// commands (`slot`, the last one admitted from it), which it then becomes.
pub fn admit_command_in(
    cmd: &CommandMsg,
    tick: u64,
    vehicles: usize,
    status: Status,
    slot: &mut OrderSlot,
) -> Result<(), &'static str> {
    check_command(cmd, tick, vehicles, status)?;
    if admit_in_order(slot, &cmd.header) {
        Ok(())
    } else {
        Err("sequence")
    }
}

/// What a command must be to be flown, besides coming in order: this protocol, a known vehicle
/// sending for itself, finite numbers, a known stage, the current `tick`, and a vehicle whose
/// controller is live (`status`). Returns the rejection reason.
fn check_command(
    cmd: &CommandMsg,
    tick: u64,
    vehicles: usize,
    status: Status,
) -> Result<(), &'static str> {
    // Every condition at once, without short-circuits, for the common case (every command of
    // a healthy fleet): choosing among the reasons cost a tenth of a vehicle step.
    let fine = (cmd.header.version == PROTOCOL_VERSION)
        & ((cmd.vehicle as usize) < vehicles)
        & (cmd.header.sender == cmd.vehicle)
        & all_finite(&command_numbers(cmd))
        & ((cmd.stage as usize) < Stage::ALL.len())
        & (cmd.header.tick == tick)
        & (status == Status::Ok);
    if fine {
        Ok(())
    } else {
        rejection_reason(cmd, tick, vehicles, status)
    }
}

/// The numbers of a command, which must be finite.
fn command_numbers(cmd: &CommandMsg) -> [f64; 7] {
    [
        cmd.lat_accel_mps2,
        cmd.along_accel_mps2,
        cmd.ref_x_m,
        cmd.ref_y_m,
        cmd.vp_x_m,
        cmd.vp_y_m,
        cmd.tracking_error_m,
    ]
}

/// Why [`check_command`] refuses `cmd`: the first condition it fails, in the order listed there.
#[cold]
#[inline(never)]
fn rejection_reason(
    cmd: &CommandMsg,
    tick: u64,
    vehicles: usize,
    status: Status,
) -> Result<(), &'static str> {
    if cmd.header.version != PROTOCOL_VERSION {
        Err("version")
    } else if cmd.vehicle as usize >= vehicles {
        Err("out_of_range")
    } else if cmd.header.sender != cmd.vehicle {
        Err("sender")
    } else if !all_finite(&command_numbers(cmd)) {
        Err("non_finite")
    } else if Stage::from_code(cmd.stage).is_none() {
        Err("out_of_range")
    } else if cmd.header.tick != tick {
        Err("stale_tick")
    } else if status != Status::Ok {
        Err("not_alive")
    } else {
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::geometry::{vec2, Turn};
    use crate::core::mission::VpLaw;

    fn command(vehicle: u32, seq: u64, tick: u64) -> CommandMsg {
        CommandMsg::for_test(vehicle, seq, tick)
    }

    #[test]
    fn the_common_case_check_agrees_with_the_reasons_on_every_combination_of_faults() {
        // Eight ways to spoil a command; every subset of them, each field non-finite in turn.
        let (vehicles, tick) = (5, 7);
        let mut checked = 0;
        for faults in 0u32..1 << 8 {
            for field in 0..7 {
                let mut c = command(3, 1, tick);
                let mut status = Status::Ok;
                let has = |k: u32| faults & (1 << k) != 0;
                if has(0) {
                    c.header.version = PROTOCOL_VERSION + 1;
                }
                if has(1) {
                    c.vehicle = vehicles as u32 + field;
                }
                if has(2) {
                    c.header.sender = c.vehicle + 1;
                } else {
                    c.header.sender = c.vehicle;
                }
                if has(3) {
                    let value = [f64::NAN, f64::INFINITY, f64::NEG_INFINITY][field as usize % 3];
                    *[
                        &mut c.lat_accel_mps2,
                        &mut c.along_accel_mps2,
                        &mut c.ref_x_m,
                        &mut c.ref_y_m,
                        &mut c.vp_x_m,
                        &mut c.vp_y_m,
                        &mut c.tracking_error_m,
                    ][field as usize] = value;
                }
                if has(4) {
                    c.stage = Stage::ALL.len() as u32 + field;
                }
                if has(5) {
                    c.header.tick = tick + 1;
                }
                if has(6) {
                    status = Status::Failsafe;
                }
                if has(7) {
                    status = Status::Lost;
                }
                let verdict = check_command(&c, tick, vehicles, status);
                assert_eq!(
                    verdict,
                    rejection_reason(&c, tick, vehicles, status),
                    "faults {faults:08b}, field {field}"
                );
                assert_eq!(verdict.is_ok(), faults == 0, "faults {faults:08b}");
                checked += 1;
            }
        }
        assert_eq!(checked, 256 * 7);
    }

    #[test]
    fn the_vehicle_inbox_refuses_forged_replayed_and_corrupt_messages() {
        let mut inbox = Inbox::new(3);
        let law = VpLaw::Loiter {
            centre: vec2(1.0, 2.0),
            radius_m: 100.0,
            turn: Turn::Ccw,
            stage: Stage::ServeA,
        };
        let good = VirtualPointMsg::encode(Header::new(COORDINATOR_ID, 10, 60), 3, &law);
        assert!(inbox.admit_update(&good));
        assert!(!inbox.admit_update(&good), "a replay");
        assert!(!inbox.admit_update(&VirtualPointMsg {
            header: Header::new(7, 11, 61),
            ..good
        }));
        assert!(!inbox.admit_update(&VirtualPointMsg {
            vehicle: 4,
            header: Header::new(COORDINATOR_ID, 12, 61),
            ..good
        }));
        assert!(!inbox.admit_update(&VirtualPointMsg {
            radius_m: f64::NAN,
            header: Header::new(COORDINATOR_ID, 13, 61),
            ..good
        }));
        // A restarted coordinator numbers from its snapshot, at a later tick: accepted.
        assert!(inbox.admit_update(&VirtualPointMsg {
            header: Header::new(COORDINATOR_ID, 3, 70),
            ..good
        }));
        assert_eq!(
            inbox.rejected.0.clone().into_iter().collect::<Vec<_>>(),
            vec![
                ("invalid_law".into(), 1),
                ("out_of_range".into(), 1),
                ("sender".into(), 1),
                ("sequence".into(), 1)
            ]
        );
    }
}
