//! Realtime across hosts: every host paces its ticks to its own wall clock, nobody waits for
//! anybody once the fleet has started.
//!
//! - **Start**: the ground host waits until the liveliness token of every air host is up and
//!   every update channel has its receiver, then announces the start once (channel `start`)
//!   with tick 0's instant on its wall clock (CLOCK_REALTIME). An air host whose wall clock
//!   agrees to within [`MAX_CLOCK_OFFSET`] (the namespaces of one machine share it; hosts
//!   disciplined by GPS, PTP or NTP agree to well under that) counts its ticks from that
//!   instant, so every host's tick k begins at the same moment and an update is as late as
//!   its link makes it; otherwise it counts from the announcement's arrival, trailing the
//!   ground host by the announcement's one-way latency (node.json `realtime.start`).
//! - **Ground** ([`GroundRealtime`]): runs the coordinator at its own ticks and sends an update
//!   when a law changes; an air host whose token goes is, for the coordinator, all of its
//!   vehicles lost ([`Coordinator::vehicles_lost`]: the survivors re-form once, by the loss
//!   policy),
//!   its token back is all of them rejoined.
//! - **Air** ([`AirRealtimeLink`]): a [`PlantLink`] that sleeps until each tick's instant and
//!   applies every update that arrived before it; each update's latency is measured both on the
//!   wall clock (frame's send stamp to the tick that applied it) and in ticks late (the
//!   coordinator's tick in the header to the shard's). A shard that loses the ground host keeps
//!   flying the laws it holds; when the ground host's token is back it sends its clock, from
//!   which a restarted coordinator takes up the mission's time.
//! - **Peer states** (the tight virtual structure): every air host sends its vehicles' position
//!   reports to the ground host every tick on its `peers/{shard}` channel
//!   ([`PeerFrame::State`]); the coordinator takes, at each of its ticks, every report that
//!   arrived before it (the latest of each vehicle wins), and answers every vehicle every tick
//!   as loose coupling's updates go. Vehicle-to-vehicle strategies are refused in realtime
//!   (`fleet::net::realtime`).
//! - **Arrivals**: while a host sleeps until its next tick it keeps taking in what arrives
//!   (every [`ARRIVAL_POLL`]), so the one-way latency of each message is measured at its
//!   arrival, not at the tick that uses it; what arrived is applied at the next tick.
use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};

use super::channel::{NetReceiver, NetReceiverStats, NetSender};
use super::error::{NetError, Result};
use super::liveness::{PeerChange, PeerWatch};
use super::lockstep::{clock_channel, peer_channel, update_channel, PeerFrame, Shard};
use super::session::NetSession;
use crate::engine::accounting::messages::{Ledger, MessageClass};
use crate::engine::ipc::{monotonic_ns, Stamped};
use crate::roles::coordinator::Coordinator;
use crate::roles::inbox::{Inbox, Rejections};
use crate::roles::lockstep::PlantLink;
use crate::roles::messages::{
    ClockMsg, CommandMsg, Header, PeerStateMsg, StateMsg, VirtualPointMsg, COORDINATOR_ID,
    FLAG_END_OF_RUN, PLANT_ID,
};
use crate::roles::plant::Plant;
use crate::roles::vehicle::Vehicle;

/// The channel of the ground host's start announcement.
const START_CHANNEL: &str = "start";
/// Messages a receiver buffers.
const BUFFER: usize = 1024;
/// How long a restarted ground host waits for the air hosts' tokens after the first clock:
/// longer than Zenoh's longest reconnection period (4 s), since each air host reconnects on
/// its own schedule.
const REJOIN_GRACE: Duration = Duration::from_secs(10);
/// How often a waiting host looks at the liveliness tokens again.
const POLL: Duration = Duration::from_millis(10);
/// How often a host sleeping until its next tick takes in what arrived: the resolution of
/// the measured one-way latency.
pub const ARRIVAL_POLL: Duration = Duration::from_millis(1);

/// The largest difference between the ground host's wall clock and an air host's that the air
/// host takes for one clock: more than a tick period of any useful speed, far less than an
/// unsynchronised clock is off.
pub const MAX_CLOCK_OFFSET: Duration = Duration::from_secs(1);

/// The ground host's start announcement.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StartMsg {
    pub header: Header,
    /// Tick 0's instant on the ground host's wall clock, ns since the Unix epoch.
    pub tick0_unix_ns: u64,
}

/// Now on the wall clock (CLOCK_REALTIME), ns since the Unix epoch.
pub fn unix_now_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

/// Which instant an air host counted its ticks from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StartClock {
    /// Tick 0's instant on the ground host's wall clock, which agreed with this host's.
    Shared,
    /// The announcement's arrival: the clocks disagreed by more than [`MAX_CLOCK_OFFSET`].
    Arrival,
}

/// How an air host's ticks were set against the ground host's.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StartRecord {
    pub clock: StartClock,
    /// The announcement's arrival less its tick 0 on the two wall clocks: its one-way
    /// latency where the clocks agree (negative: the ground host's clock is ahead).
    pub announcement_age_ms: f64,
}

/// Tick 0's instant for an air host that took in, at `arrived` (`arrived_unix_ns` on its wall
/// clock), an announcement of tick 0 at `tick0_unix_ns` on the ground host's.
pub fn tick0_of(
    arrived: Instant,
    arrived_unix_ns: u64,
    tick0_unix_ns: u64,
) -> (Instant, StartRecord) {
    let age_ns = arrived_unix_ns as i128 - tick0_unix_ns as i128;
    let age = Duration::from_nanos(age_ns.unsigned_abs().min(u64::MAX as u128) as u64);
    let record = |clock| StartRecord {
        clock,
        announcement_age_ms: age_ns as f64 / 1e6,
    };
    let shared = match age <= MAX_CLOCK_OFFSET {
        true if age_ns >= 0 => arrived.checked_sub(age),
        true => arrived.checked_add(age),
        false => None,
    };
    match shared {
        Some(tick0) => (tick0, record(StartClock::Shared)),
        None => (arrived, record(StartClock::Arrival)),
    }
}

/// Simulated time against the wall clock: tick k is due `k · dt_s / speed` after the start.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pace {
    pub dt_s: f64,
    pub speed: f64,
}

impl Pace {
    /// Wall time of one tick.
    pub fn period(&self) -> Duration {
        Duration::from_secs_f64(self.dt_s / self.speed)
    }

    /// When tick `tick` is due, counted from `start` (the instant of tick 0).
    pub fn due(&self, start: Instant, tick: u64) -> Instant {
        start + Duration::from_secs_f64(tick as f64 * self.dt_s / self.speed)
    }

    /// The instant tick 0 was due, for a host that learns at `now` that tick `tick` is due.
    pub fn start_of(&self, now: Instant, tick: u64) -> Instant {
        let behind = Duration::from_secs_f64(tick as f64 * self.dt_s / self.speed);
        now.checked_sub(behind).unwrap_or(now)
    }

    /// The last tick due at `now`.
    pub fn tick_at(&self, start: Instant, now: Instant) -> u64 {
        let elapsed = now.saturating_duration_since(start).as_secs_f64();
        (elapsed * self.speed / self.dt_s).floor() as u64
    }
}

/// A liveliness change of another host, as one host saw it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PeerRecord {
    /// The host whose token changed.
    pub host: String,
    /// `lost` or `joined`.
    pub change: String,
    /// The observer's tick and simulated time when it saw the change.
    pub tick: u64,
    pub t_s: f64,
    /// CLOCK_MONOTONIC of the observation (comparable between processes of one machine).
    pub at_ns: u64,
    /// The vehicles this made lost or took back (ground host; empty on an air host).
    #[serde(default)]
    pub vehicles: Vec<u32>,
}

fn change_name(change: PeerChange) -> &'static str {
    match change {
        PeerChange::Joined => "joined",
        PeerChange::Lost => "lost",
    }
}

/// Latency of the updates an air host applied.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct UpdateLatency {
    /// Updates applied.
    pub applied: u64,
    /// Wall time from the frame's send stamp to the start of the tick that applied it
    /// (CLOCK_MONOTONIC of two hosts: meaningful where they share a machine).
    pub wall_ms_p50: f64,
    pub wall_ms_max: f64,
    /// Ticks between the coordinator's tick in the update's header and the shard's tick that
    /// applied it (negative: the shard trails the ground host).
    pub ticks_late_min: i64,
    pub ticks_late_max: i64,
    /// How many updates arrived 0, 1, 2, ... ticks late (negative ones count as 0).
    pub ticks_late_counts: Vec<u64>,
    /// Wall time from the frame's send stamp to its arrival at this host (the one-way
    /// latency, a simulated link delay and any queueing included).
    #[serde(default)]
    pub one_way: OneWayLatency,
}

/// One-way wall latency of a stream of messages, from the sender's stamp to the arrival
/// (CLOCK_MONOTONIC of two hosts: meaningful where they share a machine), to within
/// [`ARRIVAL_POLL`] and the scheduling of a sleeping host.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct OneWayLatency {
    pub messages: u64,
    pub p50_ms: f64,
    pub p99_ms: f64,
    pub max_ms: f64,
}

impl OneWayLatency {
    fn of(samples_ms: &[f64]) -> Self {
        let mut sorted = samples_ms.to_vec();
        sorted.sort_by(f64::total_cmp);
        let at = |q: f64| {
            let index = ((sorted.len() as f64 * q) as usize).min(sorted.len().saturating_sub(1));
            sorted.get(index).copied().unwrap_or(0.0)
        };
        OneWayLatency {
            messages: sorted.len() as u64,
            p50_ms: at(0.5),
            p99_ms: at(0.99),
            max_ms: sorted.last().copied().unwrap_or(0.0),
        }
    }
}

/// What a host's receivers of one message class took in: `lost` counts the gaps in each
/// sender's sequence numbers between frames that arrived (so a run's losses can be set
/// against what the senders sent).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct ReceivedCounts {
    pub received: u64,
    pub lost: u64,
    pub wire_bytes: u64,
    /// Frames refused before use (bad magic, format, length, an old sequence number).
    pub rejected: u64,
}

/// [`ReceivedCounts`] by message class name (`coordination`, `clock`).
pub type ReceivedByClass = BTreeMap<String, ReceivedCounts>;

fn add_received(into: &mut ReceivedByClass, class: MessageClass, stats: &NetReceiverStats) {
    let counts = into.entry(class.name().to_owned()).or_default();
    counts.received += stats.received;
    counts.lost += stats.lost;
    counts.wire_bytes += stats.wire_bytes;
    counts.rejected += stats.rejected.total();
}

/// A message taken in while its host slept, until the tick that applies it.
struct Arrived<T> {
    stamped: Stamped<T>,
    one_way_ms: f64,
}

/// Takes in everything `receiver` has handed on so far, stamping its one-way latency.
fn take_arrivals<T: super::wire::Portable>(
    receiver: &mut NetReceiver<T>,
    into: &mut Vec<Arrived<T>>,
) -> Result<()> {
    while let Some(stamped) = receiver.try_recv_stamped()? {
        let one_way_ms = monotonic_ns().saturating_sub(stamped.sent_at_ns) as f64 / 1e6;
        into.push(Arrived {
            stamped,
            one_way_ms,
        });
    }
    Ok(())
}

#[derive(Debug, Default)]
struct LatencySamples {
    wall_ms: Vec<f64>,
    ticks_late: Vec<i64>,
    one_way_ms: Vec<f64>,
}

impl LatencySamples {
    fn summary(&self) -> UpdateLatency {
        let mut wall = self.wall_ms.clone();
        wall.sort_by(f64::total_cmp);
        let mut counts = Vec::new();
        for &late in &self.ticks_late {
            let slot = late.max(0) as usize;
            if counts.len() <= slot {
                counts.resize(slot + 1, 0);
            }
            counts[slot] += 1;
        }
        UpdateLatency {
            applied: wall.len() as u64,
            wall_ms_p50: wall.get(wall.len() / 2).copied().unwrap_or(0.0),
            wall_ms_max: wall.last().copied().unwrap_or(0.0),
            ticks_late_min: self.ticks_late.iter().copied().min().unwrap_or(0),
            ticks_late_max: self.ticks_late.iter().copied().max().unwrap_or(0),
            ticks_late_counts: counts,
            one_way: OneWayLatency::of(&self.one_way_ms),
        }
    }
}

/// Whether the ground host starts the fleet or takes back a fleet in flight.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GroundStart {
    /// Wait for every air host, announce the start, fly from tick 0.
    Fresh,
    /// A restarted ground host: learn the mission's tick from the first air host's clock,
    /// then issue every live vehicle's law again.
    Restarted,
}

struct ShardState {
    shard: Shard,
    clock: NetReceiver<ClockMsg>,
    /// Its vehicles' position reports, when the coordinator listens to them.
    peers: Option<NetReceiver<PeerFrame>>,
    lost: bool,
    /// Its last clock said it flew the whole mission: its token going is its end, not a loss
    /// (a restarted ground host trails the shards, so they may end first).
    finished: bool,
}

/// The ground host's realtime loop around the coordinator.
pub struct GroundRealtime {
    shards: Vec<ShardState>,
    /// Vehicle id → the sender of its updates.
    updates: Vec<Option<NetSender<VirtualPointMsg>>>,
    start: NetSender<StartMsg>,
    watch: PeerWatch,
    pace: Pace,
    out: Vec<VirtualPointMsg>,
    /// Position reports taken in since the coordinator's last tick.
    reports: Vec<Arrived<PeerFrame>>,
    /// One-way latency of every position report heard.
    report_one_way_ms: Vec<f64>,
    /// What this host sent: the start announcement and the updates.
    pub ledger: Ledger,
    /// Every air host lost or taken back, when the coordinator saw it.
    pub peers: Vec<PeerRecord>,
    /// The tick the loop started at (0, or where a restarted ground host took the fleet back).
    pub first_tick: u64,
    /// Ticks at which it sent at least one update.
    pub update_ticks: u64,
    /// When tick 0 was due on this host.
    pub started_at: Option<Instant>,
}

impl GroundRealtime {
    /// The ground end for `shards`; with `listens_to_peers` (the tight virtual structure) it
    /// hears their vehicles' position reports too.
    pub fn new(
        session: &NetSession,
        shards: &[Shard],
        pace: Pace,
        listens_to_peers: bool,
    ) -> Result<Self> {
        let mut updates: Vec<Option<NetSender<VirtualPointMsg>>> = Vec::new();
        let mut states = Vec::with_capacity(shards.len());
        for shard in shards {
            for &vehicle in &shard.vehicles {
                let slot = vehicle as usize;
                if updates.len() <= slot {
                    updates.resize_with(slot + 1, || None);
                }
                updates[slot] = Some(session.sender(&update_channel(vehicle))?);
            }
            states.push(ShardState {
                shard: shard.clone(),
                clock: session.receiver(&clock_channel(&shard.name), BUFFER)?,
                peers: match listens_to_peers {
                    true => Some(session.receiver(&peer_channel(&shard.name), BUFFER)?),
                    false => None,
                },
                lost: false,
                finished: false,
            });
        }
        Ok(Self {
            shards: states,
            updates,
            start: session.sender(START_CHANNEL)?,
            watch: session.watch_peers()?,
            pace,
            out: Vec::new(),
            reports: Vec::new(),
            report_one_way_ms: Vec::new(),
            ledger: Ledger::default(),
            peers: Vec::new(),
            first_tick: 0,
            update_ticks: 0,
            started_at: None,
        })
    }

    /// Flies the coordinator until tick `ticks`; `on_change` is called after every tick at
    /// which the coordinator's state changed (a law, a loss, a rejoin), before its updates go
    /// out, so that a checkpoint never lags what the fleet was told.
    pub fn serve(
        &mut self,
        coordinator: &mut Coordinator,
        ticks: u64,
        how: GroundStart,
        patience: Duration,
        mut on_change: impl FnMut(&Coordinator),
    ) -> Result<()> {
        let (start, first_tick) = match how {
            GroundStart::Fresh => (self.start_fleet(patience)?, 0),
            GroundStart::Restarted => self.rejoin_fleet(coordinator, patience)?,
        };
        self.started_at = Some(start);
        self.first_tick = first_tick;
        let mut resend = how == GroundStart::Restarted;
        let mut next = 0;
        let mut tick = first_tick;
        while tick < ticks {
            self.sleep_taking_reports(self.pace.due(start, tick))?;
            // What the restart's view of the fleet issued is sent at the first tick.
            let changed_fleet = self.apply_peer_changes(coordinator, tick)? || !self.out.is_empty();
            self.hear_reports(coordinator)?;
            if tick >= next || changed_fleet {
                next = coordinator.on_clock(tick, &mut self.out);
            }
            if std::mem::take(&mut resend) {
                coordinator.resend_laws(tick, &mut self.out);
            }
            if !self.out.is_empty() || changed_fleet {
                on_change(coordinator);
            }
            self.send_updates(tick)?;
            self.out.clear();
            // Never behind the wall clock: a slow tick skips the ones whose time has passed.
            let now_due = self.pace.tick_at(start, Instant::now());
            tick = (tick + 1).max(now_due.min(ticks));
        }
        Ok(())
    }

    /// What this host's receivers took in, by class: the shards' clocks and, under the tight
    /// virtual structure, their position reports (coordination).
    pub fn received(&self) -> ReceivedByClass {
        let mut received = ReceivedByClass::new();
        for shard in &self.shards {
            add_received(&mut received, MessageClass::Clock, &shard.clock.stats());
            if let Some(peers) = &shard.peers {
                add_received(&mut received, MessageClass::Coordination, &peers.stats());
            }
        }
        received
    }

    /// One-way latency of the position reports heard (None: the coordinator hears none).
    pub fn report_latency(&self) -> Option<OneWayLatency> {
        self.shards
            .iter()
            .any(|s| s.peers.is_some())
            .then(|| OneWayLatency::of(&self.report_one_way_ms))
    }

    /// Sleeps until `due`, taking in the position reports that arrive meanwhile.
    fn sleep_taking_reports(&mut self, due: Instant) -> Result<()> {
        if self.shards.iter().all(|s| s.peers.is_none()) {
            sleep_until(due);
            return Ok(());
        }
        loop {
            self.take_reports()?;
            let now = Instant::now();
            if now >= due {
                return Ok(());
            }
            std::thread::sleep((due - now).min(ARRIVAL_POLL));
        }
    }

    fn take_reports(&mut self) -> Result<()> {
        for shard in &mut self.shards {
            if let Some(peers) = shard.peers.as_mut() {
                take_arrivals(peers, &mut self.reports)?;
            }
        }
        Ok(())
    }

    /// Hands the coordinator every position report that arrived before this tick, in arrival
    /// order; it keeps the latest of each vehicle (one publisher per shard keeps a vehicle's
    /// reports in order), so a report lost on the way leaves the one before in force.
    fn hear_reports(&mut self, coordinator: &mut Coordinator) -> Result<()> {
        self.take_reports()?;
        for arrived in self.reports.drain(..) {
            self.report_one_way_ms.push(arrived.one_way_ms);
            if let PeerFrame::State(report) = arrived.stamped.value {
                coordinator.on_peer_state(&report);
            }
        }
        Ok(())
    }

    /// Air hosts' liveliness changes since the last tick, applied to the coordinator; returns
    /// whether any changed the fleet.
    fn apply_peer_changes(&mut self, coordinator: &mut Coordinator, tick: u64) -> Result<bool> {
        let t_s = tick as f64 * self.pace.dt_s;
        let mut changed = false;
        // Tokens first, then clocks: a shard's last clock is queued before its token goes,
        // so a token seen gone finds the clock that explains it.
        let events = self.watch.poll();
        for shard in &mut self.shards {
            // Other clocks come from shards that saw this host come back: only a restart
            // needs them.
            while let Some(stamped) = shard.clock.try_recv_stamped()? {
                if stamped.value.flags & u64::from(FLAG_END_OF_RUN) != 0 {
                    shard.finished = true;
                }
            }
        }
        for event in events {
            let Some(shard) = self.shards.iter_mut().find(|s| s.shard.name == event.role) else {
                continue;
            };
            let lost = event.change == PeerChange::Lost;
            if shard.lost == lost {
                continue;
            }
            shard.lost = lost;
            if lost && shard.finished {
                tracing::info!(host = %event.role, tick, "air host ended its flight");
                continue;
            }
            changed = true;
            let vehicles: Vec<usize> = shard.shard.vehicles.iter().map(|&v| v as usize).collect();
            match lost {
                true => coordinator.vehicles_lost(tick, &vehicles, &mut self.out),
                false => coordinator.vehicles_rejoined(tick, &vehicles, &mut self.out),
            }
            tracing::info!(host = %event.role, change = change_name(event.change), tick, "air host");
            self.peers.push(PeerRecord {
                host: event.role.clone(),
                change: change_name(event.change).into(),
                tick,
                t_s,
                at_ns: monotonic_ns(),
                vehicles: shard.shard.vehicles.clone(),
            });
        }
        Ok(changed)
    }

    fn send_updates(&mut self, tick: u64) -> Result<()> {
        if !self.out.is_empty() {
            self.update_ticks += 1;
        }
        self.ledger.at(tick as f64 * self.pace.dt_s);
        for update in &mut self.out {
            let Some(Some(sender)) = self.updates.get_mut(update.vehicle as usize) else {
                continue;
            };
            update.header.send_ns = monotonic_ns();
            sender.send_counted(update, &mut self.ledger, MessageClass::Coordination)?;
        }
        Ok(())
    }

    /// Waits for every air host's token and every update channel's receiver, then announces
    /// the start; returns the instant of tick 0.
    fn start_fleet(&mut self, patience: Duration) -> Result<Instant> {
        let deadline = Instant::now() + patience;
        loop {
            self.watch.poll();
            let missing: Vec<&str> = self
                .shards
                .iter()
                .map(|s| s.shard.name.as_str())
                .filter(|name| !self.watch.alive().contains(*name))
                .collect();
            if missing.is_empty() {
                break;
            }
            if Instant::now() >= deadline {
                return Err(NetError::Timeout {
                    what: "the liveliness tokens of air hosts",
                    key: missing.join(", "),
                    patience_s: patience.as_secs_f64(),
                });
            }
            std::thread::sleep(POLL);
        }
        let left = deadline.saturating_duration_since(Instant::now());
        let waits = self
            .updates
            .iter()
            .flatten()
            .map(|s| (s.key(), s.wait_for_receivers(left)))
            .chain([(self.start.key(), self.start.wait_for_receivers(left))]);
        for (key, matched) in waits {
            if !matched? {
                return Err(NetError::Timeout {
                    what: "a receiver",
                    key: key.to_owned(),
                    patience_s: patience.as_secs_f64(),
                });
            }
        }
        let mut header = Header::new(COORDINATOR_ID, 0, 0);
        header.send_ns = monotonic_ns();
        let start = Instant::now();
        let tick0_unix_ns = unix_now_ns();
        self.start.send_counted(
            &StartMsg {
                header,
                tick0_unix_ns,
            },
            &mut self.ledger,
            MessageClass::Clock,
        )?;
        Ok(start)
    }

    /// A restarted ground host: the air hosts send their clocks when they see this host's
    /// token, and the first gives the mission's tick. The air hosts whose tokens are not up
    /// within [`REJOIN_GRACE`] after it are lost (they went while this host was down; a token's
    /// return takes them back), and those the checkpoint had lost but whose tokens are up are
    /// taken back. Returns the instant of tick 0 on this host's clock and the tick to continue
    /// at.
    fn rejoin_fleet(
        &mut self,
        coordinator: &mut Coordinator,
        patience: Duration,
    ) -> Result<(Instant, u64)> {
        let deadline = Instant::now() + patience;
        let (at, tick) = loop {
            let mut first = None;
            for shard in &mut self.shards {
                while let Some(stamped) = shard.clock.try_recv_stamped()? {
                    if stamped.value.header.sender == PLANT_ID {
                        first.get_or_insert((Instant::now(), stamped.value.header.tick));
                    }
                }
            }
            if let Some(first) = first {
                break first;
            }
            if Instant::now() >= deadline {
                return Err(NetError::Timeout {
                    what: "a clock from an air host (a restarted ground host learns the mission's time from it)",
                    key: clock_channel("*"),
                    patience_s: patience.as_secs_f64(),
                });
            }
            std::thread::sleep(POLL);
        };
        let start = self.pace.start_of(at, tick);
        let grace = Instant::now() + REJOIN_GRACE;
        loop {
            // Events are dropped here: `alive` is what the fleet is, and later events change it.
            for event in self.watch.poll() {
                tracing::debug!(role = %event.role, change = change_name(event.change), "token while taking the fleet back");
            }
            let all_up = self
                .shards
                .iter()
                .all(|s| self.watch.alive().contains(&s.shard.name));
            if all_up || Instant::now() >= grace {
                break;
            }
            std::thread::sleep(POLL);
        }
        let t_s = tick as f64 * self.pace.dt_s;
        tracing::info!(alive = ?self.watch.alive(), tick, "fleet taken back");
        for shard in &mut self.shards {
            let vehicles: Vec<usize> = shard.shard.vehicles.iter().map(|&v| v as usize).collect();
            let was_lost = vehicles.iter().all(|&v| coordinator.is_lost(v));
            let up = self.watch.alive().contains(&shard.shard.name);
            shard.lost = !up;
            let change = match (was_lost, up) {
                (false, false) => {
                    coordinator.vehicles_lost(tick, &vehicles, &mut self.out);
                    "lost"
                }
                (true, true) => {
                    coordinator.vehicles_rejoined(tick, &vehicles, &mut self.out);
                    "joined"
                }
                _ => continue,
            };
            self.peers.push(PeerRecord {
                host: shard.shard.name.clone(),
                change: change.into(),
                tick,
                t_s,
                at_ns: monotonic_ns(),
                vehicles: shard.shard.vehicles.clone(),
            });
        }
        // The laws issued again at the first tick must find their receivers.
        for shard in self.shards.iter().filter(|s| !s.lost) {
            for &vehicle in &shard.shard.vehicles {
                if let Some(Some(sender)) = self.updates.get(vehicle as usize) {
                    sender.wait_for_receivers(REJOIN_GRACE)?;
                }
            }
        }
        Ok((start, tick))
    }
}

/// An air host's realtime link: paces the shard's ticks and applies the updates that arrived.
pub struct AirRealtimeLink {
    clock: NetSender<ClockMsg>,
    start: NetReceiver<StartMsg>,
    /// Airframe index → the receiver of its vehicle's updates.
    updates: Vec<NetReceiver<VirtualPointMsg>>,
    /// Airframe index → the updates taken in since the last tick.
    arrived: Vec<Vec<Arrived<VirtualPointMsg>>>,
    /// This shard's channel of position reports to the ground host (the tight virtual
    /// structure).
    reports: Option<NetSender<PeerFrame>>,
    /// Airframe index → its vehicle's controller.
    pub vehicles: Vec<Vehicle>,
    inboxes: Vec<Inbox>,
    watch: PeerWatch,
    ground: String,
    pace: Pace,
    command: CommandMsg,
    started_at: Option<Instant>,
    /// When the start announcement arrived: ticks due before it are caught up at once, not
    /// deadline misses (they were due before this host could know of them).
    announced_at: Option<Instant>,
    /// How tick 0 was set, once the start announcement came.
    pub start_record: Option<StartRecord>,
    tick: u64,
    samples: LatencySamples,
    /// The ground host came back and has not had this shard's clock yet.
    owe_clock: bool,
    /// A send that failed in `begin_tick` (which cannot fail), reported at the next step.
    failed: Option<NetError>,
    /// What this host sent: its clocks (to a returning ground host), states and commands.
    pub ledger: Ledger,
    /// Ticks that began more than one period after they were due.
    pub deadline_misses: u64,
    /// The latest start of a tick after its due instant.
    pub max_lateness_ms: f64,
    /// The ground host lost and back, as this shard saw it.
    pub peers: Vec<PeerRecord>,
    /// Clocks sent to the ground host.
    pub clocks_sent: u64,
}

impl AirRealtimeLink {
    /// The link of shard `shard` (the air host's name) for the controllers `vehicles`, whose
    /// coordinator runs on the host named `ground`; with `reports_to_ground` (the tight
    /// virtual structure) it sends the vehicles' position reports there every tick.
    pub fn new(
        session: &NetSession,
        shard: &str,
        ground: &str,
        vehicles: Vec<Vehicle>,
        pace: Pace,
        reports_to_ground: bool,
    ) -> Result<Self> {
        Ok(Self {
            clock: session.sender(&clock_channel(shard))?,
            start: session.receiver(START_CHANNEL, 4)?,
            updates: vehicles
                .iter()
                .map(|v| session.receiver(&update_channel(v.id()), BUFFER))
                .collect::<Result<_>>()?,
            arrived: vehicles.iter().map(|_| Vec::new()).collect(),
            reports: match reports_to_ground {
                true => Some(session.sender(&peer_channel(shard))?),
                false => None,
            },
            inboxes: vehicles.iter().map(|v| Inbox::new(v.id())).collect(),
            vehicles,
            watch: session.watch_peers()?,
            ground: ground.to_owned(),
            pace,
            command: CommandMsg::default(),
            started_at: None,
            announced_at: None,
            start_record: None,
            tick: 0,
            samples: LatencySamples::default(),
            owe_clock: false,
            failed: None,
            ledger: Ledger::default(),
            deadline_misses: 0,
            max_lateness_ms: 0.0,
            peers: Vec::new(),
            clocks_sent: 0,
        })
    }

    /// Waits for the ground host's start announcement; returns tick 0's instant
    /// ([`tick0_of`]: the ground host's where the wall clocks agree, else the arrival).
    pub fn wait_for_start(&mut self, patience: Duration) -> Result<Instant> {
        let deadline = Instant::now() + patience;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            let Some(stamped) = self.start.recv_timeout(left)? else {
                return Err(NetError::Timeout {
                    what: "the start announcement",
                    key: self.start.key().to_owned(),
                    patience_s: patience.as_secs_f64(),
                });
            };
            if stamped.value.header.sender == COORDINATOR_ID {
                let (now, now_unix_ns) = (Instant::now(), unix_now_ns());
                let (tick0, record) = tick0_of(now, now_unix_ns, stamped.value.tick0_unix_ns);
                if record.clock == StartClock::Arrival {
                    tracing::warn!(age_ms = record.announcement_age_ms, "the start announcement's age on the two wall clocks is beyond MAX_CLOCK_OFFSET (clocks apart, or an announcement that late): ticks counted from its arrival");
                }
                self.started_at = Some(tick0);
                self.announced_at = Some(now);
                self.start_record = Some(record);
                // The ground host is up: its token's arrival is not a return.
                self.watch.poll();
                return Ok(tick0);
            }
        }
    }

    /// The applied updates' latency.
    pub fn latency(&self) -> UpdateLatency {
        self.samples.summary()
    }

    /// Updates refused by the vehicles' inboxes, by reason.
    pub fn rejected(&self) -> Rejections {
        let mut all = Rejections::default();
        for inbox in &self.inboxes {
            all.merge(&inbox.rejected);
        }
        all
    }

    /// What this host's receivers took in, by class: the updates (coordination) and the
    /// start announcement (clock).
    pub fn received(&self) -> ReceivedByClass {
        let mut received = ReceivedByClass::new();
        for receiver in &self.updates {
            add_received(&mut received, MessageClass::Coordination, &receiver.stats());
        }
        add_received(&mut received, MessageClass::Clock, &self.start.stats());
        received
    }

    fn take_updates(&mut self) -> Result<()> {
        for (receiver, arrived) in self.updates.iter_mut().zip(&mut self.arrived) {
            take_arrivals(receiver, arrived)?;
        }
        Ok(())
    }

    /// Sleeps until `due`, taking in the updates that arrive meanwhile.
    fn sleep_taking_updates(&mut self, due: Instant) -> Result<()> {
        loop {
            self.take_updates()?;
            let now = Instant::now();
            if now >= due {
                return Ok(());
            }
            std::thread::sleep((due - now).min(ARRIVAL_POLL));
        }
    }

    /// Applies every update that arrived before this tick, in arrival order.
    fn apply_updates(&mut self) -> Result<()> {
        self.take_updates()?;
        let now = monotonic_ns();
        for (v, arrived) in self.arrived.iter_mut().enumerate() {
            for Arrived {
                stamped,
                one_way_ms,
            } in arrived.drain(..)
            {
                self.samples
                    .wall_ms
                    .push(now.saturating_sub(stamped.sent_at_ns) as f64 / 1e6);
                self.samples
                    .ticks_late
                    .push(self.tick as i64 - stamped.value.header.tick as i64);
                self.samples.one_way_ms.push(one_way_ms);
                if self.inboxes[v].admit_update(&stamped.value) {
                    self.vehicles[v].on_virtual_point(&stamped.value);
                }
            }
        }
        Ok(())
    }

    /// The ground host lost or back; back, it gets this shard's clock (a restarted one learns
    /// the mission's time from it).
    fn watch_ground(&mut self, t_s: f64) -> Result<()> {
        for event in self.watch.poll() {
            if event.role != self.ground {
                continue;
            }
            tracing::info!(
                change = change_name(event.change),
                tick = self.tick,
                "ground host"
            );
            self.peers.push(PeerRecord {
                host: event.role.clone(),
                change: change_name(event.change).into(),
                tick: self.tick,
                t_s,
                at_ns: monotonic_ns(),
                vehicles: Vec::new(),
            });
            self.owe_clock = event.change == PeerChange::Joined;
        }
        // Its token comes before its receivers: the clock waits until one listens.
        if self.owe_clock && self.clock.has_receivers()? {
            self.owe_clock = false;
            self.send_clock(t_s)?;
        }
        Ok(())
    }

    /// Tells the ground host, if one listens, that this shard flew the whole mission, so that
    /// its token going at its exit is not a loss. Called once, after the last tick.
    pub fn finish(&mut self, t_s: f64) -> Result<()> {
        if self.clock.has_receivers()? {
            self.send_clock_flagged(t_s, u64::from(FLAG_END_OF_RUN))?;
        }
        Ok(())
    }

    fn send_clock(&mut self, t_s: f64) -> Result<()> {
        self.send_clock_flagged(t_s, 0)
    }

    fn send_clock_flagged(&mut self, t_s: f64, flags: u64) -> Result<()> {
        let mut header = Header::new(PLANT_ID, self.clocks_sent, self.tick);
        header.send_ns = monotonic_ns();
        let clock = ClockMsg { header, t_s, flags };
        self.clock
            .send_counted(&clock, &mut self.ledger, MessageClass::Clock)?;
        self.clocks_sent += 1;
        Ok(())
    }

    fn step_checks(&mut self, t_s: f64) -> Result<()> {
        self.apply_updates()?;
        self.watch_ground(t_s)
    }
}

impl PlantLink for AirRealtimeLink {
    type Error = NetError;

    fn begin_tick(&mut self, tick: u64, t_s: f64) {
        self.tick = tick;
        self.ledger.at(t_s);
        if let Some(start) = self.started_at {
            let due = self.pace.due(start, tick);
            let now = Instant::now();
            if now < due {
                if let Err(e) = self.sleep_taking_updates(due) {
                    self.failed.get_or_insert(e);
                }
            } else if self.announced_at.is_none_or(|at| due >= at) {
                let late = now - due;
                self.max_lateness_ms = self.max_lateness_ms.max(late.as_secs_f64() * 1e3);
                if late > self.pace.period() {
                    self.deadline_misses += 1;
                }
            }
        }
        if let Err(e) = self.step_checks(t_s) {
            self.failed.get_or_insert(e);
        }
    }

    /// Never waits for the ground host: the updates were applied at the start of the tick.
    fn sync_coordinator(&mut self, _clock: &ClockMsg) -> Result<u64> {
        Ok(u64::MAX)
    }

    fn send_state(&mut self, _state: &StateMsg) -> Result<()> {
        Ok(())
    }

    /// Senses every airframe of the shard and runs its vehicle's controller on the reading at
    /// once (both on this host).
    fn send_states(&mut self, plant: &mut Plant) -> Result<()> {
        if let Some(e) = self.failed.take() {
            return Err(e);
        }
        for airframe in 0..plant.vehicles().min(self.vehicles.len()) {
            let mut state = plant.sense(airframe);
            let vehicle = &mut self.vehicles[airframe];
            state.vehicle = vehicle.id();
            self.ledger
                .count(MessageClass::SensorActuator, size_of::<StateMsg>());
            vehicle.on_state_into(&state, &mut self.command);
            let report = vehicle.take_peer_state();
            if let (Some(report), Some(sender)) = (report, self.reports.as_mut()) {
                let wire = sender.send(&PeerFrame::State(report))?;
                self.ledger.count_on_wire(
                    MessageClass::Coordination,
                    size_of::<PeerStateMsg>(),
                    wire,
                );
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

fn sleep_until(due: Instant) {
    let now = Instant::now();
    if due > now {
        std::thread::sleep(due - now);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tick0_is_the_ground_hosts_where_the_wall_clocks_agree() {
        let arrived = Instant::now() + Duration::from_secs(10);
        let ms = 1_000_000u64;
        let unix = 1_800_000_000_000 * ms;
        // Arrived 3 ms after tick 0 on a shared clock: tick 0 was 3 ms before the arrival.
        let (tick0, record) = tick0_of(arrived, unix + 3 * ms, unix);
        assert_eq!(arrived - tick0, Duration::from_millis(3));
        assert_eq!(record.clock, StartClock::Shared);
        assert!((record.announcement_age_ms - 3.0).abs() < 1e-9);
        // The ground host's clock 2 ms ahead: tick 0 is 2 ms after the arrival.
        let (tick0, record) = tick0_of(arrived, unix, unix + 2 * ms);
        assert_eq!(tick0 - arrived, Duration::from_millis(2));
        assert!((record.announcement_age_ms + 2.0).abs() < 1e-9);
        // Clocks further apart than MAX_CLOCK_OFFSET, either way: the arrival.
        let off = MAX_CLOCK_OFFSET.as_nanos() as u64 + 1;
        for (at, stamp) in [(unix + off, unix), (unix, unix + off)] {
            let (tick0, record) = tick0_of(arrived, at, stamp);
            assert_eq!(tick0, arrived);
            assert_eq!(record.clock, StartClock::Arrival);
        }
    }

    #[test]
    fn pace_maps_ticks_to_wall_time_and_back() {
        let pace = Pace {
            dt_s: 1.0,
            speed: 20.0,
        };
        assert_eq!(pace.period(), Duration::from_millis(50));
        let start = Instant::now();
        assert_eq!(pace.due(start, 40) - start, Duration::from_secs(2));
        assert_eq!(
            pace.tick_at(start, start + Duration::from_millis(2_049)),
            40
        );
        assert_eq!(
            pace.tick_at(start, start + Duration::from_millis(2_051)),
            41
        );
        let later = start + Duration::from_secs(10);
        assert_eq!(pace.start_of(later, 100), later - Duration::from_secs(5));
    }

    #[test]
    fn latency_summary_counts_ticks_late_and_takes_the_median() {
        let samples = LatencySamples {
            wall_ms: vec![3.0, 1.0, 2.0, 40.0],
            ticks_late: vec![0, 1, 1, -1],
            one_way_ms: vec![0.5, 2.5, 1.5, 30.0],
        };
        let s = samples.summary();
        assert_eq!(s.applied, 4);
        assert_eq!(s.wall_ms_p50, 3.0);
        assert_eq!(s.wall_ms_max, 40.0);
        assert_eq!((s.ticks_late_min, s.ticks_late_max), (-1, 1));
        assert_eq!(s.ticks_late_counts, vec![2, 2]);
        assert_eq!(
            s.one_way,
            OneWayLatency {
                messages: 4,
                p50_ms: 2.5,
                p99_ms: 30.0,
                max_ms: 30.0,
            }
        );
        assert_eq!(OneWayLatency::of(&[]), OneWayLatency::default());
    }
}
