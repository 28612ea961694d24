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
//!
//! **Peer states** (the strategies other than loose coupling) go where the in-process engine
//! delivers them, at the same tick: a vehicle's state of tick k reaches its listeners — the
//! coordinator under the tight virtual structure, other vehicles under leader–follower and
//! consensus — before their step of tick k + 1. Listeners on the vehicle's own host get it
//! there; for the others each shard publishes on one channel, `peers/{shard}`, a
//! [`PeerFrame::State`] per state that someone off the host hears, then a
//! [`PeerFrame::TickEnd`] for every tick it flies. A listening host drains a shard's channel up
//! to the end of tick k − 1 before its step k (the ground host before the coordinator's clock
//! of tick k), so it never waits on a state that was not sent. Under the tight virtual
//! structure the coordinator answers every step, so every step is a round trip to the ground
//! host; under leader–follower and consensus the shards wait on each other's tick ends.
use std::time::{Duration, Instant};

use super::channel::{NetReceiver, NetSender};
use super::error::{NetError, Result};
use super::session::NetSession;
use crate::core::config::Strategy;
use crate::core::deployment::Deployment;
use crate::engine::accounting::messages::{Ledger, MessageClass};
use crate::roles::coordinator::Coordinator;
use crate::roles::inbox::{CoordinatorInbox, Inbox, Rejections};
use crate::roles::lockstep::PlantLink;
use crate::roles::messages::{
    ClockAckMsg, ClockMsg, CommandMsg, Header, PeerStateMsg, StateMsg, VirtualPointMsg,
    COORDINATOR_ID, FLAG_END_OF_RUN, PLANT_ID,
};
use crate::roles::plant::Plant;
use crate::roles::vehicle::Vehicle;
use serde::{Deserialize, Serialize};

/// Messages a receiver buffers: a tick's updates for every vehicle, and a little more.
const BUFFER: usize = 1024;

/// The channel of shard `shard`'s clocks.
pub(super) fn clock_channel(shard: &str) -> String {
    format!("clock/{shard}")
}

/// The channel of the acknowledgements to shard `shard`.
fn ack_channel(shard: &str) -> String {
    format!("clock_ack/{shard}")
}

pub(super) fn update_channel(vehicle: u32) -> String {
    format!("vp/{vehicle}")
}

/// The channel of the peer states shard `shard`'s vehicles send off their host.
pub(super) fn peer_channel(shard: &str) -> String {
    format!("peers/{shard}")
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

/// What a shard's peer channel carries, in the order sent (one publisher per channel, so
/// receivers see them in that order).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum PeerFrame {
    /// A vehicle's state, for its listeners off its host.
    State(PeerStateMsg),
    /// The shard has sent every state of `tick` (the clock's tick); later frames are of later
    /// ticks.
    TickEnd(ClockMsg),
}

/// Who hears whose peer states across the shards of a deployment, as the strategy says at
/// the start of a run (neighbours change only after a loss, and faults do not cross hosts).
#[derive(Debug, Clone)]
pub struct PeerRoutes {
    shards: Vec<Shard>,
    /// The host that runs the coordinator.
    ground: Option<String>,
    coordinator_listens: bool,
    /// Vehicle id → the vehicles that listen to its state, in id order.
    listeners: Vec<Vec<u32>>,
    /// Vehicle id → the index of the shard that flies it.
    shard_of: Vec<Option<usize>>,
}

impl PeerRoutes {
    /// The routes of `strategy` over `deployment`'s shards, for a fleet of `vehicles`.
    pub fn of_deployment(strategy: &Strategy, vehicles: u32, deployment: &Deployment) -> Self {
        let ground = deployment.ground().map(|h| h.name.as_str());
        Self::new(strategy, vehicles, Shard::of_deployment(deployment), ground)
    }

    /// The routes of `strategy` over `shards`, for a fleet of `vehicles`, with the
    /// coordinator on host `ground`.
    pub fn new(
        strategy: &Strategy,
        vehicles: u32,
        shards: Vec<Shard>,
        ground: Option<&str>,
    ) -> Self {
        let mut listeners = vec![Vec::new(); vehicles as usize];
        for id in 0..vehicles {
            for from in strategy.neighbours(id, vehicles) {
                if let Some(l) = listeners.get_mut(from as usize) {
                    l.push(id);
                }
            }
        }
        let mut shard_of = vec![None; vehicles as usize];
        for (index, shard) in shards.iter().enumerate() {
            for &v in &shard.vehicles {
                if let Some(slot) = shard_of.get_mut(v as usize) {
                    *slot = Some(index);
                }
            }
        }
        Self {
            shards,
            ground: ground.map(str::to_owned),
            coordinator_listens: strategy.coordinator_listens(),
            listeners,
            shard_of,
        }
    }

    /// The vehicles that listen to `vehicle`'s state.
    pub fn listeners(&self, vehicle: u32) -> &[u32] {
        self.listeners
            .get(vehicle as usize)
            .map_or(&[], Vec::as_slice)
    }

    /// How many receive `vehicle`'s state — the coordinator if it listens, and each listening
    /// vehicle — which is what the in-process engine counts when it is sent.
    pub fn receivers(&self, vehicle: u32) -> usize {
        usize::from(self.coordinator_listens) + self.listeners(vehicle).len()
    }

    /// Whether anyone off shard `shard`'s host hears `vehicle`'s state.
    fn heard_off_host(&self, shard: usize, vehicle: u32) -> bool {
        self.coordinator_listens
            || self
                .listeners(vehicle)
                .iter()
                .any(|&l| self.shard_of[l as usize] != Some(shard))
    }

    /// The shards (indices) whose channels shard `shard` listens on: those that fly a vehicle
    /// one of its own vehicles listens to.
    pub fn sources(&self, shard: usize) -> Vec<usize> {
        let mut sources: Vec<usize> = (0..self.shards.len())
            .filter(|&other| other != shard)
            .filter(|&other| {
                self.shards[other].vehicles.iter().any(|&from| {
                    self.listeners(from)
                        .iter()
                        .any(|&l| self.shard_of[l as usize] == Some(shard))
                })
            })
            .collect();
        sources.dedup();
        sources
    }

    /// The hosts other than its own that listen on shard `shard`'s channel (each is sent a
    /// copy of every frame): the ground host if the coordinator listens, and every shard that
    /// has it among its sources.
    pub fn remote_hosts(&self, shard: usize) -> Vec<&str> {
        let own = self.shards[shard].name.as_str();
        let mut hosts: Vec<&str> = Vec::new();
        if self.coordinator_listens {
            if let Some(ground) = self.ground.as_deref() {
                hosts.push(ground);
            }
        }
        for other in 0..self.shards.len() {
            if self.sources(other).contains(&shard) {
                hosts.push(&self.shards[other].name);
            }
        }
        hosts.retain(|h| *h != own);
        hosts.sort_unstable();
        hosts.dedup();
        hosts
    }

    /// Whether shard `shard` publishes on its channel at all.
    fn publishes(&self, shard: usize) -> bool {
        self.coordinator_listens
            || self.shards[shard]
                .vehicles
                .iter()
                .any(|&v| self.heard_off_host(shard, v))
    }

    fn shard_index(&self, name: &str) -> Option<usize> {
        self.shards.iter().position(|s| s.name == name)
    }
}

/// A listening end of one shard's peer channel: hands on its states up to a tick's end.
struct PeerSource {
    receiver: NetReceiver<PeerFrame>,
    /// Tick ends received: every state of the ticks before this one is in.
    ends: u64,
}

impl PeerSource {
    /// Hands every state up to the end of tick `tick - 1` to `deliver` (nothing at tick 0).
    fn drain_until(
        &mut self,
        tick: u64,
        deadline: Instant,
        patience: Duration,
        mut deliver: impl FnMut(&PeerStateMsg),
    ) -> Result<()> {
        while self.ends < tick {
            let left = deadline.saturating_duration_since(Instant::now());
            let Some(stamped) = self.receiver.recv_timeout(left)? else {
                return Err(timeout("a peer tick end", self.receiver.key(), patience));
            };
            match stamped.value {
                PeerFrame::State(state) => deliver(&state),
                PeerFrame::TickEnd(clock) if clock.header.tick == self.ends => self.ends += 1,
                PeerFrame::TickEnd(clock) => {
                    return Err(NetError::OutOfStep {
                        shard: self.receiver.key().to_owned(),
                        expected: self.ends,
                        got: format!("the end of tick {}", clock.header.tick),
                    })
                }
            }
        }
        Ok(())
    }
}

/// The ground host's side of one shard.
struct ShardEnd {
    name: String,
    clock: NetReceiver<ClockMsg>,
    ack: NetSender<ClockAckMsg>,
    inbox: CoordinatorInbox,
    /// Its vehicles' position reports, when the coordinator listens to them.
    peers: Option<PeerSource>,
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
    /// The ground end for `shards` (each vehicle on at most one of them); with
    /// `listens_to_peers` (the tight virtual structure) it hears their vehicles' position
    /// reports too.
    pub fn new(session: &NetSession, shards: &[Shard], listens_to_peers: bool) -> Result<Self> {
        let mut updates: Vec<Option<(NetSender<VirtualPointMsg>, usize)>> = Vec::new();
        let mut ends = Vec::with_capacity(shards.len());
        for (index, shard) in shards.iter().enumerate() {
            for &vehicle in &shard.vehicles {
                let slot = vehicle as usize;
                if updates.len() <= slot {
                    updates.resize_with(slot + 1, || None);
                }
                updates[slot] = Some((session.lockstep_sender(&update_channel(vehicle))?, index));
            }
            ends.push(ShardEnd {
                name: shard.name.clone(),
                clock: session.receiver(&clock_channel(&shard.name), BUFFER)?,
                ack: session.lockstep_sender(&ack_channel(&shard.name))?,
                inbox: CoordinatorInbox::default(),
                peers: match listens_to_peers {
                    true => Some(PeerSource {
                        receiver: session.receiver(&peer_channel(&shard.name), BUFFER)?,
                        ends: 0,
                    }),
                    false => None,
                },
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
            self.hear_reports(coordinator, tick, patience)?;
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

    /// Hands the coordinator every position report sent before `tick`, shard by shard (it
    /// keeps the latest of each vehicle, so the order does not matter).
    fn hear_reports(
        &mut self,
        coordinator: &mut Coordinator,
        tick: u64,
        patience: Duration,
    ) -> Result<()> {
        let deadline = Instant::now() + patience;
        for shard in &mut self.shards {
            if let Some(peers) = shard.peers.as_mut() {
                peers.drain_until(tick, deadline, patience, |state| {
                    coordinator.on_peer_state(state)
                })?;
            }
        }
        Ok(())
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
    /// Where the vehicles' peer states go and come from.
    peers: AirPeers,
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
    /// airframes in the plant shard's order, with the peer states of `routes`; every wait for
    /// another host gives up after `patience`.
    pub fn new(
        session: &NetSession,
        shard: &str,
        vehicles: Vec<Vehicle>,
        routes: PeerRoutes,
        patience: Duration,
    ) -> Result<Self> {
        // Listen to the other shards before this one's first clock: the ground host answers
        // it only when every shard is up, so no shard sends a state before it is heard here.
        let peers = AirPeers::new(session, shard, &vehicles, routes)?;
        Ok(Self {
            peers,
            clock: session.lockstep_sender(&clock_channel(shard))?,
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
        let tick = plant.tick();
        self.peers
            .deliver(tick, &mut self.vehicles, self.patience)?;
        for airframe in 0..plant.vehicles().min(self.vehicles.len()) {
            let mut state = plant.sense(airframe);
            let vehicle = &mut self.vehicles[airframe];
            state.vehicle = vehicle.id();
            self.ledger
                .count(MessageClass::SensorActuator, size_of::<StateMsg>());
            vehicle.on_state_into(&state, &mut self.command);
            if let Some(peer) = vehicle.take_peer_state() {
                self.peers.sent.push(peer);
            }
            self.ledger
                .count(MessageClass::SensorActuator, size_of::<CommandMsg>());
            // The plant checks that a command comes from the airframe it is for, in its own
            // numbering.
            self.command.vehicle = airframe as u32;
            self.command.header.sender = airframe as u32;
            plant.actuate(&self.command);
        }
        self.peers
            .send(tick, plant.t_s(), &mut self.ledger, self.patience)
    }

    fn collect_commands(&mut self, _plant: &mut Plant) -> Result<()> {
        Ok(())
    }
}

/// An air host's peer states: those of its vehicles, to their listeners here and elsewhere,
/// and those its vehicles listen to from other shards.
struct AirPeers {
    routes: PeerRoutes,
    /// Global vehicle id → its airframe index here (None: flown elsewhere).
    local: Vec<Option<usize>>,
    /// This shard's channel, when anyone off the host listens on it.
    out: Option<NetSender<PeerFrame>>,
    /// The hosts that get a copy of each frame sent on `out`.
    remote_hosts: usize,
    /// The channels of the shards whose vehicles this shard's vehicles listen to.
    sources: Vec<PeerSource>,
    /// This tick's states, in vehicle order, until they are sent.
    sent: Vec<PeerStateMsg>,
    /// Last tick's states for listeners on this host, delivered before the next step.
    queued: Vec<PeerStateMsg>,
    /// Tick ends sent (the sequence number of the next one).
    tick_ends: u64,
}

impl AirPeers {
    fn new(
        session: &NetSession,
        shard: &str,
        vehicles: &[Vehicle],
        routes: PeerRoutes,
    ) -> Result<Self> {
        let mut local = vec![None; routes.listeners.len()];
        for (airframe, v) in vehicles.iter().enumerate() {
            if let Some(slot) = local.get_mut(v.id() as usize) {
                *slot = Some(airframe);
            }
        }
        let index = routes.shard_index(shard);
        let (out, remote_hosts, sources) = match index {
            Some(index) => {
                let sources = routes
                    .sources(index)
                    .into_iter()
                    .map(|source| {
                        Ok(PeerSource {
                            receiver: session
                                .receiver(&peer_channel(&routes.shards[source].name), BUFFER)?,
                            ends: 0,
                        })
                    })
                    .collect::<Result<Vec<_>>>()?;
                let out = match routes.publishes(index) {
                    true => Some(session.lockstep_sender(&peer_channel(shard))?),
                    false => None,
                };
                (out, routes.remote_hosts(index).len(), sources)
            }
            // Not a shard of the deployment: nobody else hears its vehicles.
            None => (None, 0, Vec::new()),
        };
        Ok(Self {
            routes,
            local,
            out,
            remote_hosts,
            sources,
            sent: Vec::new(),
            queued: Vec::new(),
            tick_ends: 0,
        })
    }

    /// Hands the vehicles every state they hear that was sent before `tick`: those from
    /// this host, then each source shard's up to its end of tick `tick - 1`.
    fn deliver(&mut self, tick: u64, vehicles: &mut [Vehicle], patience: Duration) -> Result<()> {
        let (routes, local) = (&self.routes, &self.local);
        let mut hand_on = |state: &PeerStateMsg| {
            for &listener in routes.listeners(state.from) {
                if let Some(Some(airframe)) = local.get(listener as usize) {
                    vehicles[*airframe].on_peer_state(state);
                }
            }
        };
        for state in self.queued.drain(..) {
            hand_on(&state);
        }
        let deadline = Instant::now() + patience;
        for source in &mut self.sources {
            source.drain_until(tick, deadline, patience, &mut hand_on)?;
        }
        Ok(())
    }

    /// Sends this tick's states: counted once per receiver when sent (as the in-process
    /// engine counts them), queued for listeners here, and on the channel, with the tick's
    /// end, for the hosts that listen to this shard.
    fn send(&mut self, tick: u64, t_s: f64, ledger: &mut Ledger, patience: Duration) -> Result<()> {
        let Some(out) = self.out.as_mut() else {
            for state in self.sent.drain(..) {
                count_peer_state(ledger, self.routes.receivers(state.from), 0);
                self.queued.push(state);
            }
            return Ok(());
        };
        if self.tick_ends == 0 && !out.wait_for_receivers(patience)? {
            return Err(timeout("a peer-state listener", out.key(), patience));
        }
        for state in self.sent.drain(..) {
            let mut wire = 0;
            if self.routes.coordinator_listens
                || self
                    .routes
                    .listeners(state.from)
                    .iter()
                    .any(|&l| self.local.get(l as usize).is_none_or(Option::is_none))
            {
                wire = out.send(&PeerFrame::State(state))? * self.remote_hosts;
            }
            count_peer_state(ledger, self.routes.receivers(state.from), wire);
            self.queued.push(state);
        }
        let end = ClockMsg {
            header: Header::new(PLANT_ID, self.tick_ends, tick),
            t_s,
            flags: 0,
        };
        let len = out.send(&PeerFrame::TickEnd(end))?;
        ledger.count_on_wire(
            MessageClass::Clock,
            size_of::<ClockMsg>(),
            len * self.remote_hosts,
        );
        self.tick_ends += 1;
        Ok(())
    }
}

/// Counts a peer state once for each of its `receivers` at its in-memory size, with the
/// `wire_bytes` of its copies that crossed hosts.
fn count_peer_state(ledger: &mut Ledger, receivers: usize, wire_bytes: usize) {
    if receivers == 0 {
        return;
    }
    ledger.count_on_wire(
        MessageClass::Coordination,
        size_of::<PeerStateMsg>(),
        wire_bytes,
    );
    ledger.count_n(
        MessageClass::Coordination,
        size_of::<PeerStateMsg>(),
        receivers - 1,
    );
}
