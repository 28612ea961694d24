//! The messages the roles exchange. Fixed-size `#[repr(C)]` so that the iceoryx2 runtime sends
//! them zero-copy; the in-process engine passes the very same structs; across hosts they are
//! serialised field by field in declaration order, little-endian (`src/engine/net/wire.rs`).
//!
//! Who sends what:
//! - plant → vehicle i: [`StateMsg`] (its onboard navigation sensor), every tick;
//! - vehicle i → plant: [`CommandMsg`] (its actuators, plus its controller's diagnostics), every tick;
//! - coordinator → vehicle i: [`VirtualPointMsg`] (coordination traffic), only when the law changes;
//! - plant ↔ coordinator: [`ClockMsg`] / [`ClockAckMsg`], the simulator's clock, every tick.
use crate::core::geometry::{vec2, Turn, Vec2};
use crate::core::mission::{Stage, VpLaw};
use iceoryx2::prelude::ZeroCopySend;
use serde::{Deserialize, Serialize};

/// Set in `flags` of the plant's last clock and state messages: the run is over, exit.
pub const FLAG_END_OF_RUN: u32 = 1;

/// Bumped whenever a message layout changes; receivers drop other versions.
pub const PROTOCOL_VERSION: u32 = 1;

/// Sender id of the plant and the coordinator; vehicles use their own id.
pub const PLANT_ID: u32 = u32::MAX;
pub const COORDINATOR_ID: u32 = u32::MAX - 1;

#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend, Serialize, Deserialize)]
#[repr(C)]
pub struct Header {
    pub version: u32,
    pub sender: u32,
    /// Per-sender, per-channel sequence number, from 0.
    pub seq: u64,
    /// Simulation tick the message belongs to.
    pub tick: u64,
    /// CLOCK_MONOTONIC nanoseconds at send (0 in the in-process engine, which has no transport
    /// latency to measure).
    pub send_ns: u64,
}

impl Header {
    pub fn new(sender: u32, seq: u64, tick: u64) -> Header {
        Header {
            version: PROTOCOL_VERSION,
            sender,
            seq,
            tick,
            send_ns: 0,
        }
    }
}

/// The vehicle's own state as its navigation sensor reports it.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[repr(C)]
pub struct StateMsg {
    pub header: Header,
    pub vehicle: u32,
    /// [`FLAG_END_OF_RUN`] on the last message of a run.
    pub flags: u32,
    pub t_s: f64,
    pub x_m: f64,
    pub y_m: f64,
    pub z_m: f64,
    pub heading_rad: f64,
    pub airspeed_mps: f64,
    pub ground_vx_mps: f64,
    pub ground_vy_mps: f64,
}

impl StateMsg {
    pub fn position(&self) -> Vec2 {
        vec2(self.x_m, self.y_m)
    }

    pub fn ground_velocity(&self) -> Vec2 {
        vec2(self.ground_vx_mps, self.ground_vy_mps)
    }
}

/// The controller's output for one tick: actuator demands and what it computed on the way.
/// (Default: protocol version 0, which every receiver refuses; a placeholder for buffers.)
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend, Serialize, Deserialize)]
#[repr(C)]
pub struct CommandMsg {
    pub header: Header,
    pub vehicle: u32,
    /// [`Stage::code`].
    pub stage: u32,
    pub lat_accel_mps2: f64,
    pub along_accel_mps2: f64,
    pub ref_x_m: f64,
    pub ref_y_m: f64,
    pub vp_x_m: f64,
    pub vp_y_m: f64,
    pub tracking_error_m: f64,
}

/// Law kinds on the wire.
pub const LAW_LOITER: u32 = 1;
pub const LAW_GOTO: u32 = 2;
pub const LAW_TRACK: u32 = 3;
pub const LAW_FOLLOW: u32 = 4;

/// A virtual-point update: the law a vehicle's virtual point follows from now on.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[repr(C)]
pub struct VirtualPointMsg {
    pub header: Header,
    pub vehicle: u32,
    pub law: u32,
    /// [`Stage::code`] for loiter laws.
    pub stage: u32,
    /// +1 counter-clockwise, −1 clockwise.
    pub turn: i32,
    /// Loiter/GoTo: the circle centre. Track: the slot offset.
    pub point_x_m: f64,
    pub point_y_m: f64,
    /// GoTo: where the straight line starts.
    pub from_x_m: f64,
    pub from_y_m: f64,
    /// Loiter/GoTo: circle radius; Track: circle radius at the end of the group path.
    pub radius_m: f64,
    pub t_start_s: f64,
    pub s_start_m: f64,
    pub speed_mps: f64,
}

impl VirtualPointMsg {
    pub fn encode(header: Header, vehicle: u32, law: &VpLaw) -> VirtualPointMsg {
        let mut m = VirtualPointMsg {
            header,
            vehicle,
            law: 0,
            stage: 0,
            turn: 1,
            point_x_m: 0.0,
            point_y_m: 0.0,
            from_x_m: 0.0,
            from_y_m: 0.0,
            radius_m: 0.0,
            t_start_s: 0.0,
            s_start_m: 0.0,
            speed_mps: 0.0,
        };
        match *law {
            VpLaw::Loiter {
                centre,
                radius_m,
                turn,
                stage,
            } => {
                m.law = LAW_LOITER;
                m.stage = stage.code();
                (m.point_x_m, m.point_y_m, m.radius_m, m.turn) =
                    (centre.x, centre.y, radius_m, turn.sign() as i32);
            }
            VpLaw::GoTo {
                from,
                centre,
                radius_m,
                turn,
            } => {
                m.law = LAW_GOTO;
                (m.point_x_m, m.point_y_m, m.radius_m, m.turn) =
                    (centre.x, centre.y, radius_m, turn.sign() as i32);
                (m.from_x_m, m.from_y_m) = (from.x, from.y);
            }
            VpLaw::Track {
                offset,
                t_start_s,
                s_start_m,
                speed_mps,
                end_radius_m,
                turn,
            } => {
                m.law = LAW_TRACK;
                (m.point_x_m, m.point_y_m, m.radius_m, m.turn) =
                    (offset.x, offset.y, end_radius_m, turn.sign() as i32);
                (m.t_start_s, m.s_start_m, m.speed_mps) = (t_start_s, s_start_m, speed_mps);
            }
            VpLaw::Follow => m.law = LAW_FOLLOW,
        }
        m
    }

    /// The law this message carries, or why it cannot be applied.
    pub fn decode(&self) -> Result<VpLaw, &'static str> {
        let numbers = [
            self.point_x_m,
            self.point_y_m,
            self.from_x_m,
            self.from_y_m,
            self.radius_m,
            self.t_start_s,
            self.s_start_m,
            self.speed_mps,
        ];
        if numbers.iter().any(|v| !v.is_finite()) {
            return Err("non-finite number");
        }
        let turn = match self.turn {
            1 => Turn::Ccw,
            -1 => Turn::Cw,
            _ => return Err("turn must be +1 or -1"),
        };
        let point = vec2(self.point_x_m, self.point_y_m);
        match self.law {
            LAW_LOITER | LAW_GOTO if self.radius_m <= 0.0 => Err("radius must be positive"),
            LAW_LOITER => {
                let stage = Stage::from_code(self.stage).ok_or("unknown stage")?;
                Ok(VpLaw::Loiter {
                    centre: point,
                    radius_m: self.radius_m,
                    turn,
                    stage,
                })
            }
            LAW_GOTO => Ok(VpLaw::GoTo {
                from: vec2(self.from_x_m, self.from_y_m),
                centre: point,
                radius_m: self.radius_m,
                turn,
            }),
            LAW_TRACK if self.radius_m <= 0.0 || self.speed_mps < 0.0 => {
                Err("track law needs radius > 0 and speed ≥ 0")
            }
            LAW_TRACK => Ok(VpLaw::Track {
                offset: point,
                t_start_s: self.t_start_s,
                s_start_m: self.s_start_m,
                speed_mps: self.speed_mps,
                end_radius_m: self.radius_m,
                turn,
            }),
            LAW_FOLLOW => Ok(VpLaw::Follow),
            _ => Err("unknown law kind"),
        }
    }
}

/// The plant tells the coordinator which tick is about to be simulated.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[repr(C)]
pub struct ClockMsg {
    pub header: Header,
    pub t_s: f64,
    /// [`FLAG_END_OF_RUN`] on the last message of a run.
    pub flags: u64,
}

/// The coordinator has published every virtual-point update for this tick.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[repr(C)]
pub struct ClockAckMsg {
    pub header: Header,
    pub updates_sent: u32,
    pub _reserved: u32,
    /// The next tick the coordinator needs to be woken at (`u64::MAX`: none scheduled).
    pub next_tick: u64,
}

#[cfg(test)]
impl CommandMsg {
    /// A valid command of `vehicle` (its `seq`-th, for `tick`), for unit tests.
    pub(crate) fn for_test(vehicle: u32, seq: u64, tick: u64) -> CommandMsg {
        CommandMsg {
            header: Header::new(vehicle, seq, tick),
            vehicle,
            stage: Stage::ServeA.code(),
            lat_accel_mps2: 1.0,
            along_accel_mps2: 0.0,
            ref_x_m: 0.0,
            ref_y_m: 0.0,
            vp_x_m: 0.0,
            vp_y_m: 0.0,
            tracking_error_m: 0.0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_law_round_trips_through_the_wire_format() {
        let laws = [
            VpLaw::Loiter {
                centre: vec2(1.0, 2.0),
                radius_m: 100.0,
                turn: Turn::Cw,
                stage: Stage::ServeB,
            },
            VpLaw::GoTo {
                from: vec2(-5.0, 3.0),
                centre: vec2(1.0, 2.0),
                radius_m: 400.0,
                turn: Turn::Ccw,
            },
            VpLaw::Track {
                offset: vec2(1500.0, 0.0),
                t_start_s: 600.0,
                s_start_m: 12.0,
                speed_mps: 30.0,
                end_radius_m: 100.0,
                turn: Turn::Ccw,
            },
            VpLaw::Follow,
        ];
        for law in laws {
            let msg = VirtualPointMsg::encode(Header::new(COORDINATOR_ID, 0, 0), 3, &law);
            assert_eq!(msg.decode(), Ok(law));
        }
    }

    #[test]
    fn corrupted_laws_are_refused() {
        let law = VpLaw::Loiter {
            centre: vec2(1.0, 2.0),
            radius_m: 100.0,
            turn: Turn::Cw,
            stage: Stage::Start,
        };
        let good = VirtualPointMsg::encode(Header::new(COORDINATOR_ID, 0, 0), 0, &law);
        assert!(VirtualPointMsg {
            point_x_m: f64::NAN,
            ..good
        }
        .decode()
        .is_err());
        assert!(VirtualPointMsg {
            radius_m: -1.0,
            ..good
        }
        .decode()
        .is_err());
        assert!(VirtualPointMsg { law: 77, ..good }.decode().is_err());
        assert!(VirtualPointMsg { turn: 0, ..good }.decode().is_err());
        assert!(VirtualPointMsg {
            stage: 1000,
            ..good
        }
        .decode()
        .is_err());
    }
}

/// A process announces that its ports are open (sent until the plant starts the run, so that
/// the order in which processes start does not matter).
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[repr(C)]
pub struct ReadyMsg {
    pub header: Header,
    /// [`COORDINATOR_ID`] or a vehicle id.
    pub id: u32,
    pub _reserved: u32,
}

/// A vehicle's state as it tells its peers (baseline strategies only: the tight virtual
/// structure's position reports to the coordinator, the leader's broadcast, consensus exchanges).
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[repr(C)]
pub struct PeerStateMsg {
    pub header: Header,
    pub from: u32,
    /// 1 while the sender tracks a moving virtual point along the group path (its offset and
    /// state then say where the formation centre is), 0 otherwise.
    pub tracking: u32,
    pub t_s: f64,
    pub x_m: f64,
    pub y_m: f64,
    pub vx_mps: f64,
    pub vy_mps: f64,
    /// The sender's slot offset from the formation centre (what followers and neighbours
    /// subtract to recover the centre it implies).
    pub offset_x_m: f64,
    pub offset_y_m: f64,
}

impl PeerStateMsg {
    pub fn is_valid(&self) -> bool {
        self.header.version == PROTOCOL_VERSION
            && self.header.sender == self.from
            && [
                self.t_s,
                self.x_m,
                self.y_m,
                self.vx_mps,
                self.vy_mps,
                self.offset_x_m,
                self.offset_y_m,
            ]
            .iter()
            .all(|v| v.is_finite())
    }
}

/// [`FleetEventMsg::event`]: the plant found the vehicle's process dead (its airframe flies the
/// failsafe).
pub const FLEET_VEHICLE_LOST: u32 = 1;
/// [`FleetEventMsg::event`]: a restarted process of the vehicle took its airframe back.
pub const FLEET_VEHICLE_REJOINED: u32 = 2;

/// The plant tells the coordinator that the fleet changed (sent just before a clock, which the
/// plant then sends even if the coordinator did not ask for that tick). Re-sent until a clock
/// after it is acknowledged, so the coordinator must treat repeats as no-ops.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[repr(C)]
pub struct FleetEventMsg {
    pub header: Header,
    pub vehicle: u32,
    /// [`FLEET_VEHICLE_LOST`] or [`FLEET_VEHICLE_REJOINED`].
    pub event: u32,
    /// The tick at which the plant noticed the change.
    pub noticed_tick: u64,
}

/// A restarted process (vehicle, or the coordinator with [`COORDINATOR_ID`]) announces itself
/// to the plant, repeatedly until it hears from the plant. Unlike [`ReadyMsg`] it means "a new
/// incarnation of this role is waiting to be taken back".
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[repr(C)]
pub struct RejoinMsg {
    pub header: Header,
    pub id: u32,
    /// The new process's pid: tells two incarnations apart.
    pub pid: u32,
}

/// [`ControlMsg::action`].
pub const CONTROL_KILL: u32 = 1;
pub const CONTROL_RESTART: u32 = 2;
/// Launcher report only: a process ended without being told to.
pub const CONTROL_EXITED: u32 = 3;
/// [`ControlMsg::target`].
pub const CONTROL_VEHICLE: u32 = 1;
pub const CONTROL_COORDINATOR: u32 = 2;
pub const CONTROL_PLANT: u32 = 3;

/// Sender id of `uavbs fault` and of the launcher on the control channels.
pub const CONTROL_CLIENT_ID: u32 = u32::MAX - 2;
pub const LAUNCHER_ID: u32 = u32::MAX - 3;

/// A request to the launcher (from the plant's fault schedule or from `uavbs fault`), or the
/// launcher's report that it carried one out (then `done_ns` and `status` are set).
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[repr(C)]
pub struct ControlMsg {
    pub header: Header,
    /// Chosen by the requester; the launcher's report repeats it.
    pub nonce: u64,
    /// [`CONTROL_KILL`] or [`CONTROL_RESTART`].
    pub action: u32,
    /// [`CONTROL_VEHICLE`], [`CONTROL_COORDINATOR`] or [`CONTROL_PLANT`].
    pub target: u32,
    /// Vehicle id (ignored for the other targets).
    pub id: u32,
    /// Report: 0 done, otherwise a [`ControlMsg::status_text`] code.
    pub status: u32,
    /// Report: CLOCK_MONOTONIC when the action was complete (a killed process reaped, a
    /// restarted one spawned).
    pub done_ns: u64,
    /// Report: pid of the process killed or started.
    pub pid: u32,
    pub _reserved: u32,
}

impl ControlMsg {
    pub const DONE: u32 = 0;
    pub const NOT_RUNNING: u32 = 1;
    pub const STILL_RUNNING: u32 = 2;
    pub const SPAWN_FAILED: u32 = 3;
    pub const INVALID: u32 = 4;

    pub fn status_text(status: u32) -> &'static str {
        match status {
            ControlMsg::DONE => "done",
            ControlMsg::NOT_RUNNING => "the process is not running (nothing to kill)",
            ControlMsg::STILL_RUNNING => {
                "the process is still running: kill it before restarting it"
            }
            ControlMsg::SPAWN_FAILED => "the launcher could not start the process (see its log)",
            _ => "invalid request (unknown action or target, or vehicle id out of range)",
        }
    }
}
