//! Lockstep across two hosts: the coordinator on the ground host ([`GroundLink`]), the plant
//! and the vehicles' controllers on an air host ([`AirLink`], the plant's [`PlantLink`]). Only
//! coordination crosses the network — the clock at the ticks the coordinator asks for, its
//! acknowledgement, and the virtual-point updates; states and commands stay on the air host.
//! So the loose-coupling coordinator costs a handful of round trips per mission.
//!
//! Each step is the local protocol of [`crate::roles::lockstep`]: the air host sends clock(k)
//! and waits for the acknowledgement of tick k, which says how many updates the coordinator
//! sent at k; it applies exactly that many (each through the vehicle's inbox) before any
//! vehicle flies tick k, so a run with ideal links flies as the in-process engine does.
//! A message that does not arrive within the patience is an error naming the key, never a
//! silent wait.
use std::time::{Duration, Instant};

use super::channel::{NetReceiver, NetSender};
use super::error::{NetError, Result};
use super::session::NetSession;
use crate::engine::accounting::messages::{Ledger, MessageClass};
use crate::roles::coordinator::Coordinator;
use crate::roles::inbox::{CoordinatorInbox, Inbox, Rejections};
use crate::roles::lockstep::PlantLink;
use crate::roles::messages::{
    ClockAckMsg, ClockMsg, CommandMsg, Header, StateMsg, VirtualPointMsg, COORDINATOR_ID,
    FLAG_END_OF_RUN, PLANT_ID,
};
use crate::roles::plant::Plant;
use crate::roles::vehicle::Vehicle;

/// Channels of the protocol (the local engine's names).
const CLOCK: &str = "clock";
const CLOCK_ACK: &str = "clock_ack";
/// Messages a receiver buffers: a tick's updates for every vehicle, and a little more.
const BUFFER: usize = 1024;

fn update_channel(vehicle: usize) -> String {
    format!("vp/{vehicle}")
}

fn timeout(what: &'static str, key: &str, patience: Duration) -> NetError {
    NetError::Timeout {
        what,
        key: key.to_owned(),
        patience_s: patience.as_secs_f64(),
    }
}

/// The ground host's end: answers the air host's clocks with the coordinator's updates.
pub struct GroundLink {
    clock: NetReceiver<ClockMsg>,
    ack: NetSender<ClockAckMsg>,
    updates: Vec<NetSender<VirtualPointMsg>>,
    inbox: CoordinatorInbox,
    out: Vec<VirtualPointMsg>,
    /// What this host sent: the updates and the acknowledgements.
    pub ledger: Ledger,
}

impl GroundLink {
    /// The ground end for a fleet of `vehicles`.
    pub fn new(session: &NetSession, vehicles: usize) -> Result<Self> {
        Ok(Self {
            clock: session.receiver(CLOCK, BUFFER)?,
            ack: session.sender(CLOCK_ACK)?,
            updates: (0..vehicles)
                .map(|v| session.sender(&update_channel(v)))
                .collect::<Result<_>>()?,
            inbox: CoordinatorInbox::default(),
            out: Vec::new(),
            ledger: Ledger::default(),
        })
    }

    /// Serves clocks until the air host's end-of-run clock; returns how many it synced. Before
    /// the first answer it waits until the air host listens on every channel it sends on.
    pub fn serve(&mut self, coordinator: &mut Coordinator, patience: Duration) -> Result<u64> {
        let mut syncs = 0;
        loop {
            let Some(stamped) = self.clock.recv_timeout(patience)? else {
                return Err(timeout("a clock", self.clock.key(), patience));
            };
            let clock = stamped.value;
            if !self.inbox.admit_clock(&clock) {
                continue;
            }
            if clock.flags & FLAG_END_OF_RUN as u64 != 0 {
                return Ok(syncs);
            }
            if syncs == 0 {
                self.wait_for_air_host(patience)?;
            }
            let tick = clock.header.tick;
            self.ledger.at(clock.t_s);
            self.out.clear();
            let next_tick = coordinator.on_clock(tick, &mut self.out);
            for update in &self.out {
                let Some(sender) = self.updates.get_mut(update.vehicle as usize) else {
                    continue;
                };
                sender.send_counted(update, &mut self.ledger, MessageClass::Coordination)?;
            }
            let ack = ClockAckMsg {
                header: Header::new(COORDINATOR_ID, syncs, tick),
                updates_sent: self.out.len() as u32,
                _reserved: 0,
                next_tick,
            };
            self.ack
                .send_counted(&ack, &mut self.ledger, MessageClass::Clock)?;
            syncs += 1;
        }
    }

    /// Clocks refused by the coordinator's inbox, by reason.
    pub fn rejected(&self) -> &Rejections {
        &self.inbox.rejected
    }

    fn wait_for_air_host(&self, patience: Duration) -> Result<()> {
        if !self.ack.wait_for_receivers(patience)? {
            return Err(timeout("a receiver", self.ack.key(), patience));
        }
        for sender in &self.updates {
            if !sender.wait_for_receivers(patience)? {
                return Err(timeout("a receiver", sender.key(), patience));
            }
        }
        Ok(())
    }
}

/// The air host's end: the plant's link, with the vehicles' controllers on this host and the
/// coordinator across the network.
pub struct AirLink {
    clock: NetSender<ClockMsg>,
    ack: NetReceiver<ClockAckMsg>,
    updates: Vec<NetReceiver<VirtualPointMsg>>,
    pub vehicles: Vec<Vehicle>,
    inboxes: Vec<Inbox>,
    patience: Duration,
    command: CommandMsg,
    /// What this host sent: clocks, states and commands.
    pub ledger: Ledger,
    /// Clocks sent (the round trips to the ground host, the end-of-run clock included).
    pub syncs: u64,
}

impl AirLink {
    /// The air end for `vehicles` (the fleet's controllers, ids 0..N); every wait for the
    /// ground host gives up after `patience`.
    pub fn new(session: &NetSession, vehicles: Vec<Vehicle>, patience: Duration) -> Result<Self> {
        let n = vehicles.len();
        Ok(Self {
            clock: session.sender(CLOCK)?,
            ack: session.receiver(CLOCK_ACK, BUFFER)?,
            updates: (0..n)
                .map(|v| session.receiver(&update_channel(v), BUFFER))
                .collect::<Result<_>>()?,
            inboxes: (0..n as u32).map(Inbox::new).collect(),
            vehicles,
            patience,
            command: CommandMsg::default(),
            ledger: Ledger::default(),
            syncs: 0,
        })
    }

    /// Tells the ground host that the run is over (at `tick`, simulated time `t_s`).
    pub fn finish(&mut self, tick: u64, t_s: f64) -> Result<()> {
        let clock = ClockMsg {
            header: Header::new(PLANT_ID, self.syncs, tick),
            t_s,
            flags: FLAG_END_OF_RUN as u64,
        };
        self.clock
            .send_counted(&clock, &mut self.ledger, MessageClass::Clock)?;
        self.syncs += 1;
        Ok(())
    }

    /// Updates refused by the vehicles' inboxes, by reason.
    pub fn rejected(&self) -> Rejections {
        let mut all = Rejections::default();
        for inbox in &self.inboxes {
            all.merge(&inbox.rejected);
        }
        all
    }

    /// The acknowledgement of `tick` (older ones, from a previous wait, are skipped).
    fn await_ack(&mut self, tick: u64, deadline: Instant) -> Result<ClockAckMsg> {
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            let Some(stamped) = self.ack.recv_timeout(left)? else {
                return Err(timeout(
                    "clock acknowledgement",
                    self.ack.key(),
                    self.patience,
                ));
            };
            let ack = stamped.value;
            let valid = ack.header.version == crate::roles::messages::PROTOCOL_VERSION
                && ack.header.sender == COORDINATOR_ID;
            if valid && ack.header.tick == tick {
                return Ok(ack);
            }
        }
    }
}

impl PlantLink for AirLink {
    type Error = NetError;

    fn begin_tick(&mut self, _tick: u64, t_s: f64) {
        self.ledger.at(t_s);
    }

    fn sync_coordinator(&mut self, clock: &ClockMsg) -> Result<u64> {
        if self.syncs == 0 && !self.clock.wait_for_receivers(self.patience)? {
            return Err(timeout("the coordinator", self.clock.key(), self.patience));
        }
        let clock = ClockMsg {
            header: Header {
                seq: self.syncs,
                ..clock.header
            },
            ..*clock
        };
        self.clock
            .send_counted(&clock, &mut self.ledger, MessageClass::Clock)?;
        self.syncs += 1;
        let deadline = Instant::now() + self.patience;
        let ack = self.await_ack(clock.header.tick, deadline)?;
        let mut applied = 0;
        while applied < ack.updates_sent {
            let mut any = false;
            for (v, receiver) in self.updates.iter_mut().enumerate() {
                while let Some(stamped) = receiver.try_recv_stamped()? {
                    any = true;
                    applied += 1;
                    if self.inboxes[v].admit_update(&stamped.value) {
                        self.vehicles[v].on_virtual_point(&stamped.value);
                    }
                }
            }
            if !any {
                if Instant::now() >= deadline {
                    return Err(timeout("the virtual-point updates", "vp/*", self.patience));
                }
                std::thread::sleep(Duration::from_micros(50));
            }
        }
        Ok(ack.next_tick)
    }

    fn send_state(&mut self, state: &StateMsg) -> Result<()> {
        // Only reached through `send_states`' default, which this link overrides.
        let _ = state;
        Ok(())
    }

    /// Senses every vehicle and runs its controller on the reading at once (both on this host).
    fn send_states(&mut self, plant: &mut Plant) -> Result<()> {
        for v in 0..plant.vehicles().min(self.vehicles.len()) {
            let state = plant.sense(v);
            self.ledger
                .count(MessageClass::SensorActuator, size_of::<StateMsg>());
            self.vehicles[v].on_state_into(&state, &mut self.command);
            if self.vehicles[v].take_peer_state().is_some() {
                return Err(NetError::Unsupported {
                    what: "peer states (strategies other than loose coupling)",
                });
            }
            self.ledger
                .count(MessageClass::SensorActuator, size_of::<CommandMsg>());
            plant.actuate(&self.command);
        }
        Ok(())
    }

    fn collect_commands(&mut self, _plant: &mut Plant) -> Result<()> {
        Ok(())
    }
}
