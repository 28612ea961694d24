//! Lockstep across hosts: the coordinator on the ground host ([`GroundLink`]) and K plant
//! shards on the air hosts ([`AirLink`], each shard's [`PlantLink`]). A shard flies the
//! airframes of its host's vehicles and runs their controllers, so states and commands stay on
//! the host; only coordination crosses the network — each shard's clock at the ticks the
//! coordinator asks for, its acknowledgement, and the virtual-point updates. So the
//! loose-coupling coordinator costs a handful of round trips per mission.
//!
//! Each step is the local protocol of [`crate::roles::lockstep`]: every shard sends clock(k)
//! and waits for the acknowledgement of tick k, which says how many updates the coordinator
//! sent to that shard at k; it applies exactly that many (each through the vehicle's inbox)
//! before any of its vehicles flies tick k. The ground host runs the coordinator once per tick,
//! when the clocks of all shards are in; all shards sync at the same ticks, since they all get
//! the same `next_tick` back. So a run with ideal links flies as the in-process engine does.
//! A message that does not arrive within the patience is an error naming the key, never a
//! silent wait.
use std::time::{Duration, Instant};

use super::channel::{NetReceiver, NetSender};
use super::error::{NetError, Result};
use super::session::NetSession;
use crate::core::deployment::Deployment;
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

/// Messages a receiver buffers: a tick's updates for every vehicle, and a little more.
const BUFFER: usize = 1024;

/// The channel of shard `shard`'s clocks.
fn clock_channel(shard: &str) -> String {
    format!("clock/{shard}")
}

/// The channel of the acknowledgements to shard `shard`.
fn ack_channel(shard: &str) -> String {
    format!("clock_ack/{shard}")
}

fn update_channel(vehicle: u32) -> String {
    format!("vp/{vehicle}")
}

fn timeout(what: &'static str, key: &str, patience: Duration) -> NetError {
    NetError::Timeout {
        what,
        key: key.to_owned(),
        patience_s: patience.as_secs_f64(),
    }
}

/// One plant shard as the ground host sees it: its name (the air host's, which names its
/// channels) and the global ids of the vehicles it flies.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Shard {
    pub name: String,
    pub vehicles: Vec<u32>,
}

impl Shard {
    /// The shards of a deployment: one per host that flies vehicles, in the order listed.
    pub fn of_deployment(deployment: &Deployment) -> Vec<Shard> {
        deployment
            .hosts
            .iter()
            .filter(|h| !h.vehicles.is_empty())
            .map(|h| Shard {
                name: h.name.clone(),
                vehicles: h.vehicles.clone(),
            })
            .collect()
    }
}

/// The ground host's side of one shard.
struct ShardEnd {
    name: String,
    clock: NetReceiver<ClockMsg>,
    ack: NetSender<ClockAckMsg>,
    inbox: CoordinatorInbox,
    /// Updates sent to this shard at the current tick.
    updates_sent: u32,
    /// Acknowledgements sent (the sequence number of the next one).
    acks: u64,
}

/// The ground host's end: answers the shards' clocks with the coordinator's updates.
pub struct GroundLink {
    shards: Vec<ShardEnd>,
    /// Vehicle id → the sender of its updates and the index of the shard that flies it.
    updates: Vec<Option<(NetSender<VirtualPointMsg>, usize)>>,
    out: Vec<VirtualPointMsg>,
    /// What this host sent: the updates and the acknowledgements.
    pub ledger: Ledger,
    /// When every shard listened: every host is up from then on.
    pub connected_at: Option<Instant>,
}

impl GroundLink {
    /// The ground end for `shards` (each vehicle on at most one of them).
    pub fn new(session: &NetSession, shards: &[Shard]) -> Result<Self> {
        let mut updates: Vec<Option<(NetSender<VirtualPointMsg>, usize)>> = Vec::new();
        let mut ends = Vec::with_capacity(shards.len());
        for (index, shard) in shards.iter().enumerate() {
            for &vehicle in &shard.vehicles {
                let slot = vehicle as usize;
                if updates.len() <= slot {
                    updates.resize_with(slot + 1, || None);
                }
                updates[slot] = Some((session.sender(&update_channel(vehicle))?, index));
            }
            ends.push(ShardEnd {
                name: shard.name.clone(),
                clock: session.receiver(&clock_channel(&shard.name), BUFFER)?,
                ack: session.sender(&ack_channel(&shard.name))?,
                inbox: CoordinatorInbox::default(),
                updates_sent: 0,
                acks: 0,
            });
        }
        Ok(Self {
            shards: ends,
            updates,
            out: Vec::new(),
            ledger: Ledger::default(),
            connected_at: None,
        })
    }

    /// Serves clocks until every shard's end-of-run clock; returns how many ticks it synced
    /// (each a round trip to every shard). Before the first answer it waits until every shard
    /// listens on every channel it sends on.
    pub fn serve(&mut self, coordinator: &mut Coordinator, patience: Duration) -> Result<u64> {
        let mut syncs = 0;
        loop {
            let mut tick: Option<(u64, f64)> = None;
            let mut ended = Vec::new();
            for index in 0..self.shards.len() {
                let clock = self.next_clock(index, patience)?;
                if clock.flags & FLAG_END_OF_RUN as u64 != 0 {
                    ended.push(index);
                    continue;
                }
                match tick {
                    None => tick = Some((clock.header.tick, clock.t_s)),
                    Some((expected, _)) if expected != clock.header.tick => {
                        return Err(self.out_of_step(index, expected, clock.header.tick));
                    }
                    Some(_) => {}
                }
            }
            let Some((tick, t_s)) = tick else {
                return Ok(syncs);
            };
            if let Some(&index) = ended.first() {
                return Err(self.out_of_step(index, tick, u64::MAX));
            }
            if syncs == 0 {
                self.wait_for_air_hosts(patience)?;
                self.connected_at = Some(Instant::now());
            }
            self.ledger.at(t_s);
            self.out.clear();
            let next_tick = coordinator.on_clock(tick, &mut self.out);
            for shard in &mut self.shards {
                shard.updates_sent = 0;
            }
            for update in &self.out {
                let Some(Some((sender, shard))) = self.updates.get_mut(update.vehicle as usize)
                else {
                    continue;
                };
                sender.send_counted(update, &mut self.ledger, MessageClass::Coordination)?;
                self.shards[*shard].updates_sent += 1;
            }
            for shard in &mut self.shards {
                let ack = ClockAckMsg {
                    header: Header::new(COORDINATOR_ID, shard.acks, tick),
                    updates_sent: shard.updates_sent,
                    _reserved: 0,
                    next_tick,
                };
                shard
                    .ack
                    .send_counted(&ack, &mut self.ledger, MessageClass::Clock)?;
                shard.acks += 1;
            }
            syncs += 1;
        }
    }

    /// Clocks refused by the coordinator's inboxes, by reason.
    pub fn rejected(&self) -> Rejections {
        let mut all = Rejections::default();
        for shard in &self.shards {
            all.merge(&shard.inbox.rejected);
        }
        all
    }

    /// Shard `index`'s next valid clock.
    fn next_clock(&mut self, index: usize, patience: Duration) -> Result<ClockMsg> {
        let shard = &mut self.shards[index];
        loop {
            let Some(stamped) = shard.clock.recv_timeout(patience)? else {
                return Err(timeout("a clock", shard.clock.key(), patience));
            };
            if shard.inbox.admit_clock(&stamped.value) {
                return Ok(stamped.value);
            }
        }
    }

    /// Shard `index` sent a clock for `got` (`u64::MAX`: its end of run) where the others
    /// are at `expected`.
    fn out_of_step(&self, index: usize, expected: u64, got: u64) -> NetError {
        let got = match got {
            u64::MAX => "its end of run".to_owned(),
            tick => format!("tick {tick}"),
        };
        NetError::OutOfStep {
            shard: self.shards[index].name.clone(),
            expected,
            got,
        }
    }

    fn wait_for_air_hosts(&self, patience: Duration) -> Result<()> {
        for shard in &self.shards {
            if !shard.ack.wait_for_receivers(patience)? {
                return Err(timeout("a receiver", shard.ack.key(), patience));
            }
        }
        for (sender, _) in self.updates.iter().flatten() {
            if !sender.wait_for_receivers(patience)? {
                return Err(timeout("a receiver", sender.key(), patience));
            }
        }
        Ok(())
    }
}

/// An air host's end: the link of its plant shard, with the controllers of the shard's
/// vehicles on this host and the coordinator across the network. The shard's plant numbers
/// its airframes 0..n; this link gives each reading its vehicle's global id on the way to the
/// controller and each command its airframe's index on the way back.
pub struct AirLink {
    clock: NetSender<ClockMsg>,
    ack: NetReceiver<ClockAckMsg>,
    /// Airframe index → the receiver of its vehicle's updates.
    updates: Vec<NetReceiver<VirtualPointMsg>>,
    /// Airframe index → its vehicle's controller (which knows its global id).
    pub vehicles: Vec<Vehicle>,
    inboxes: Vec<Inbox>,
    patience: Duration,
    command: CommandMsg,
    /// What this host sent: clocks, states and commands.
    pub ledger: Ledger,
    /// Clocks sent (the round trips to the ground host, the end-of-run clock included).
    pub syncs: u64,
    /// When the first acknowledgement came: every host is up from then on.
    pub connected_at: Option<Instant>,
}

impl AirLink {
    /// The end of shard `shard` (the air host's name) for `vehicles`, the controllers of its
    /// airframes in the plant shard's order; every wait for the ground host gives up after
    /// `patience`.
    pub fn new(
        session: &NetSession,
        shard: &str,
        vehicles: Vec<Vehicle>,
        patience: Duration,
    ) -> Result<Self> {
        Ok(Self {
            clock: session.sender(&clock_channel(shard))?,
            ack: session.receiver(&ack_channel(shard), BUFFER)?,
            updates: vehicles
                .iter()
                .map(|v| session.receiver(&update_channel(v.id()), BUFFER))
                .collect::<Result<_>>()?,
            inboxes: vehicles.iter().map(|v| Inbox::new(v.id())).collect(),
            vehicles,
            patience,
            command: CommandMsg::default(),
            ledger: Ledger::default(),
            syncs: 0,
            connected_at: None,
        })
    }

    /// Tells the ground host that the run is over (at `tick`, simulated time `t_s`).
    pub fn finish(&mut self, tick: u64, t_s: f64) -> Result<()> {
        if self.syncs == 0 && !self.clock.wait_for_receivers(self.patience)? {
            return Err(timeout("the coordinator", self.clock.key(), self.patience));
        }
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
        self.connected_at.get_or_insert_with(Instant::now);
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

    /// Senses every airframe of the shard and runs its vehicle's controller on the reading at
    /// once (both on this host).
    fn send_states(&mut self, plant: &mut Plant) -> Result<()> {
        for airframe in 0..plant.vehicles().min(self.vehicles.len()) {
            let mut state = plant.sense(airframe);
            let vehicle = &mut self.vehicles[airframe];
            state.vehicle = vehicle.id();
            self.ledger
                .count(MessageClass::SensorActuator, size_of::<StateMsg>());
            vehicle.on_state_into(&state, &mut self.command);
            if vehicle.take_peer_state().is_some() {
                return Err(NetError::Unsupported {
                    what: "peer states (strategies other than loose coupling)",
                });
            }
            self.ledger
                .count(MessageClass::SensorActuator, size_of::<CommandMsg>());
            // The plant checks that a command comes from the airframe it is for, in its own
            // numbering.
            self.command.vehicle = airframe as u32;
            self.command.header.sender = airframe as u32;
            plant.actuate(&self.command);
        }
        Ok(())
    }

    fn collect_commands(&mut self, _plant: &mut Plant) -> Result<()> {
        Ok(())
    }
}
