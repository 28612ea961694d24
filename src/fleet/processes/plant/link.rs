//! [`IpcPlantLink`]: the plant's side of the lockstep protocol over iceoryx2 — states out and
//! commands in every tick, clock syncs with the coordinator when it asks, and the fault
//! handling that rides on it (overdue commands, node scans, failsafe, rejoins, the launcher's
//! kills and restarts).
use crate::core::faults::{FaultEvent, FaultKind, FaultTarget};
use crate::engine::accounting::latency::LatencyRecorder;
use crate::engine::accounting::messages::{Ledger, MessageClass};
use crate::engine::faults::{CoordinatorLink, FaultDriver, Who};
use crate::engine::ipc::{monotonic_ns, Endpoint, FanIn, PeerScan, Receiver, Sender, WaitOutcome};
use crate::fleet::processes::files::write_faults;
use crate::fleet::processes::{
    ProcessError, TimeMode, ANSWER_SLICE, ANSWER_SPIN, HUNG_AFTER, PEER_TIMEOUT, POLL_INTERVAL,
};
use crate::roles::inbox::Rejections;
use crate::roles::lockstep::PlantLink;
use crate::roles::messages::{
    ClockAckMsg, ClockMsg, CommandMsg, ControlMsg, FleetEventMsg, Header, ReadyMsg, RejoinMsg,
    StateMsg, CONTROL_COORDINATOR, CONTROL_EXITED, CONTROL_KILL, CONTROL_PLANT, CONTROL_RESTART,
    CONTROL_VEHICLE, COORDINATOR_ID, LAUNCHER_ID, PLANT_ID, PROTOCOL_VERSION,
};
use crate::roles::plant::Plant;
use crate::roles::setup::fleet_messages;
use std::cell::RefCell;
use std::mem::size_of;
use std::path::PathBuf;
use std::rc::Rc;
use std::time::{Duration, Instant};

/// How long the plant waits for the launcher to carry out a scheduled kill or restart.
const CONTROL_TIMEOUT: Duration = Duration::from_secs(10);

/// How long the plant waits for a restarted process to announce itself.
const REJOIN_TIMEOUT: Duration = Duration::from_secs(30);

/// How often the plant reads the channels on which restarted processes and the launcher speak.
const ANNOUNCEMENT_POLL: Duration = Duration::from_millis(5);

/// The plant's ports and what it measures on them.
pub struct IpcPlantLink {
    pub(super) endpoint: Endpoint,
    pub(super) clock: Sender<ClockMsg>,
    pub(super) ack: Receiver<ClockAckMsg>,
    pub(super) states: Vec<Sender<StateMsg>>,
    /// Lane i: vehicle i's commands (`cmd/{i}`, one publisher).
    pub(super) commands: FanIn<CommandMsg>,
    pub(super) ready: Receiver<ReadyMsg>,
    pub(super) rejoin: Receiver<RejoinMsg>,
    pub(super) fleet: Sender<FleetEventMsg>,
    pub(super) control: Sender<ControlMsg>,
    pub(super) control_done: Receiver<ControlMsg>,
    pub(super) mode: TimeMode,
    /// Wall-clock start of the current tick (realtime pacing).
    pub(super) run_started: Instant,
    pub(super) tick_deadline: Option<Instant>,
    pub(super) tick_len: f64,
    pub(super) tick: u64,
    pub(super) t_s: f64,
    pub sent: Ledger,
    pub latency: LatencyRecorder,
    pub(super) live: crate::live::snapshot::LiveWriter,
    pub deadline_misses: u64,
    pub driver: Rc<RefCell<FaultDriver>>,
    /// Control, ready and rejoin messages refused, by reason.
    pub rejected: Rejections,
    pub(super) run_dir: PathBuf,
    /// Each fault to events.jsonl as it is recorded.
    pub(super) events: crate::output::messages::EventJournal,
    pub(super) last_scan: Option<Instant>,
    /// pid of the current process of each vehicle and of the coordinator: the one the launcher
    /// started (0 when the roles were started by hand: then node names are trusted).
    pub(super) vehicle_pid: Vec<u32>,
    pub(super) coordinator_pid: u32,
    /// Whether the launcher told the pids: then only processes it reports as started may
    /// announce themselves.
    pub(super) launched: bool,
    /// Processes the launcher reported as restarted and the plant has not taken back yet.
    pub(super) restarts: Vec<Restarted>,
    /// Restarted processes heard while the plant could not take them back yet.
    pub(super) rejoined_later: Vec<RejoinMsg>,
    pub(super) fleet_seq: u64,
    pub(super) control_seq: u64,
    /// A transport error inside `begin_tick` (which cannot return one), reported at the next
    /// call that can.
    pub(super) failure: Option<ProcessError>,
    pub(super) last_announcements: Option<Instant>,
    /// When each vehicle's current process last answered (wall time), for the hung check.
    pub(super) last_answer: Vec<Instant>,
    /// Vehicles found hung: still sent states, their lanes still read, taken back when they
    /// answer again.
    pub(super) hung: Vec<Hung>,
}

/// A vehicle whose process lives but stopped answering.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Hung {
    pub vehicle: usize,
    /// Its last answer before it fell silent.
    pub since: Instant,
}

impl IpcPlantLink {
    fn deadline_or(&self, patience: Duration) -> Instant {
        self.tick_deadline
            .unwrap_or_else(|| Instant::now() + patience)
    }

    fn node_of(&self, who: Who) -> String {
        format!(
            "{}{}",
            self.endpoint.scope().node_prefix(),
            who.process_name()
        )
    }

    /// Lists the run's live nodes, at most once per [`POLL_INTERVAL`] (None: not due).
    fn scan(&mut self) -> Result<Option<PeerScan>, ProcessError> {
        if self.last_scan.is_some_and(|t| t.elapsed() < POLL_INTERVAL) {
            return Ok(None);
        }
        self.last_scan = Some(Instant::now());
        Ok(Some(self.endpoint.scan_peers()?))
    }

    /// The pid the plant holds for `who`'s current process (0: unknown, started by hand).
    fn pid_of(&self, who: Who) -> u32 {
        match who {
            Who::Vehicle(v) => self.vehicle_pid.get(v as usize).copied().unwrap_or(0),
            Who::Coordinator => self.coordinator_pid,
            Who::Plant => std::process::id(),
        }
    }

    /// Whether `who`'s current process still has its node (by pid, when the launcher told it).
    fn is_alive(&self, scan: &PeerScan, who: Who) -> bool {
        scan.is_alive(&self.node_of(who), self.pid_of(who))
    }

    /// Whether an announcement of process `pid` as `who` may be believed: with a launcher, only
    /// a process it reported as restarted (the `control_done` channel admits the launcher
    /// alone); without one, any.
    fn is_started(&self, who: Who, pid: u32) -> bool {
        !self.launched || self.restarts.contains(&Restarted { who, pid })
    }

    pub(super) fn save_faults(&mut self) {
        let mut driver = self.driver.borrow_mut();
        if driver.log.take_changed() {
            if let Err(e) = write_faults(&self.run_dir, driver.log.records()) {
                tracing::warn!(error = %e, "cannot save the fault log");
            }
            self.events.catch_up_faults(driver.log.records());
        }
    }

    /// Carries out one scheduled process fault through the launcher. In lockstep the fault
    /// lands at this very tick: the plant waits until the launcher reports it done, and for a
    /// restart until the new process has announced itself.
    fn execute(&mut self, event: FaultEvent) -> Result<(), ProcessError> {
        let (action, target) = match (event.kind, event.target) {
            (FaultKind::Kill, t) => (CONTROL_KILL, t),
            (FaultKind::Restart, t) => (CONTROL_RESTART, t),
            _ => return Ok(()),
        };
        let who = Who::of(target, event.id);
        let nonce = (u64::from(std::process::id()) << 32) | self.control_seq;
        let mut request = ControlMsg {
            header: Header::new(PLANT_ID, self.control_seq, self.tick),
            nonce,
            action,
            target: match target {
                FaultTarget::Vehicle => CONTROL_VEHICLE,
                FaultTarget::Coordinator => CONTROL_COORDINATOR,
                FaultTarget::Plant => CONTROL_PLANT,
            },
            id: event.id.unwrap_or(0),
            status: 0,
            done_ns: 0,
            pid: 0,
            _reserved: 0,
        };
        self.control_seq += 1;
        request.header.send_ns = monotonic_ns();
        tracing::info!(
            tick = self.tick,
            kind = event.kind.name(),
            target = who.process_name(),
            "scheduled fault"
        );
        self.control.send(&request)?;
        let deadline = Instant::now() + CONTROL_TIMEOUT;
        let reply = loop {
            let mut mine = None;
            let mut others = Vec::new();
            self.control_done.drain(|m| {
                if m.nonce == nonce {
                    mine = Some(m)
                } else {
                    others.push(m)
                }
            })?;
            for m in others {
                self.on_notice(&m);
            }
            if let Some(m) = mine {
                break Some(m);
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                break None;
            }
            if let WaitOutcome::Terminated = self.endpoint.wait_any(&[&self.control_done], left)? {
                return Err(ProcessError::Peer("termination requested".into()));
            }
        };
        let mut driver = self.driver.borrow_mut();
        let reply = match reply {
            None => {
                driver.log.failed(self.t_s, &event, "no launcher answered within 10 s: the fault schedule needs a fleet started with `uavbs run --engine ipc`");
                return Ok(());
            }
            Some(r) if r.status != ControlMsg::DONE => {
                driver
                    .log
                    .failed(self.t_s, &event, ControlMsg::status_text(r.status));
                return Ok(());
            }
            Some(r) => r,
        };
        match event.kind {
            FaultKind::Kill => driver
                .log
                .killed(self.t_s, who, "kill", Some(reply.done_ns)),
            _ => driver.log.restarted(self.t_s, who, Some(reply.done_ns)),
        }
        drop(driver);
        if event.kind == FaultKind::Restart {
            self.restarts.push(Restarted {
                who,
                pid: reply.pid,
            });
        }
        if event.kind == FaultKind::Restart {
            self.await_rejoin(who, reply.pid)?;
        }
        Ok(())
    }

    /// Waits for the restarted `who` (process `pid`) to announce itself, and takes it back.
    fn await_rejoin(&mut self, who: Who, pid: u32) -> Result<(), ProcessError> {
        let deadline = Instant::now() + REJOIN_TIMEOUT;
        loop {
            let mut heard = Vec::new();
            self.rejoin.drain(|m| heard.push(m))?;
            let found = heard.iter().any(|m| m.pid == pid && who_of_id(m.id) == who);
            for m in heard {
                self.on_rejoin(&m);
            }
            if found {
                return Ok(());
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                self.driver.borrow_mut().log.note(
                    who,
                    "the restarted process did not announce itself within 30 s",
                );
                return Ok(());
            }
            if let WaitOutcome::Terminated = self
                .endpoint
                .wait_any(&[&self.rejoin], left.min(POLL_INTERVAL))?
            {
                return Err(ProcessError::Peer("termination requested".into()));
            }
        }
    }

    /// A report of the launcher that this plant did not ask for: an action of `uavbs fault`,
    /// or a process that ended by itself.
    fn on_notice(&mut self, m: &ControlMsg) {
        if m.header.version != PROTOCOL_VERSION || m.header.sender != LAUNCHER_ID {
            self.rejected.count("control");
            return;
        }
        let who = match m.target {
            CONTROL_VEHICLE if (m.id as usize) < self.states.len() => Who::Vehicle(m.id),
            CONTROL_COORDINATOR => Who::Coordinator,
            CONTROL_PLANT => Who::Plant,
            _ => {
                self.rejected.count("control");
                return;
            }
        };
        if m.status != ControlMsg::DONE {
            return;
        }
        if m.action == CONTROL_RESTART {
            self.restarts.push(Restarted { who, pid: m.pid });
        }
        if let (Who::Vehicle(v), CONTROL_KILL | CONTROL_EXITED) = (who, m.action) {
            // A hung process that is killed or dies is a death now, not a silence.
            self.forget_hung(v as usize);
        }
        let mut driver = self.driver.borrow_mut();
        match m.action {
            CONTROL_KILL => driver.log.killed(self.t_s, who, "kill", Some(m.done_ns)),
            CONTROL_EXITED => driver.log.killed(self.t_s, who, "died", Some(m.done_ns)),
            CONTROL_RESTART => driver.log.restarted(self.t_s, who, Some(m.done_ns)),
            _ => self.rejected.count("control"),
        }
    }

    /// A restarted process announced itself (from `begin_tick`, where the plant itself is out
    /// of reach: the driver applies what needs the plant before the tick's commands).
    fn on_rejoin(&mut self, m: &RejoinMsg) {
        let who = who_of_id(m.id);
        let known = m.id == COORDINATOR_ID || (m.id as usize) < self.vehicle_pid.len();
        if m.header.version != PROTOCOL_VERSION
            || m.header.sender != m.id
            || !known
            || !self.is_started(who, m.pid)
        {
            // Forged, or from a process the launcher did not start: nothing is recorded.
            self.rejected.count("rejoin");
            return;
        }
        self.restarts
            .retain(|r| *r != Restarted { who, pid: m.pid });
        let now = Some(monotonic_ns());
        let shared = self.driver.clone();
        let mut driver = shared.borrow_mut();
        if m.id == COORDINATOR_ID {
            if m.pid == self.coordinator_pid {
                return;
            }
            self.coordinator_pid = m.pid;
            if driver.coordinator != CoordinatorLink::Down {
                driver.coordinator_down(
                    self.t_s,
                    now,
                    "a new coordinator process announced itself",
                );
            }
            driver.coordinator_back(self.t_s, now);
            tracing::info!(tick = self.tick, pid = m.pid, "the coordinator is back");
            return;
        }
        let v = m.id as usize;
        if v >= self.vehicle_pid.len() {
            self.rejected.count("rejoin");
            return;
        }
        if m.pid == self.vehicle_pid[v] && m.pid != 0 {
            return;
        }
        self.vehicle_pid[v] = m.pid;
        self.last_answer[v] = Instant::now();
        self.forget_hung(v);
        let who = Who::Vehicle(m.id);
        if driver.is_live(v) {
            // The plant had not noticed the old process's death yet.
            driver.replace(v);
            driver.log.rejoined(self.t_s, who, now);
        } else if driver.rejoin(v, self.tick) {
            driver.log.rejoined(self.t_s, who, now);
        } else {
            driver.log.note(
                who,
                "a restarted process announced itself, but the airframe was removed",
            );
        }
        tracing::info!(
            tick = self.tick,
            vehicle = v,
            pid = m.pid,
            "vehicle taken back"
        );
    }

    /// Drains the channels on which restarted processes announce themselves.
    fn drain_rejoins(&mut self) -> Result<(), ProcessError> {
        let mut heard = std::mem::take(&mut self.rejoined_later);
        self.rejoin.drain(|m| heard.push(m))?;
        // A vehicle started by hand without --restarted says "ready": that is a rejoin too
        // when the plant holds its airframe on the failsafe.
        let mut ready = Vec::new();
        self.ready.drain(|m| ready.push(m))?;
        for m in ready {
            let v = m.id as usize;
            if m.id == COORDINATOR_ID {
                continue;
            }
            if self.launched {
                // Every process of a launched fleet is the launcher's: one started by hand
                // has no place in it (and "ready" carries no pid to check).
                self.rejected.count("ready");
                continue;
            }
            if v >= self.vehicle_pid.len()
                || m.header.version != PROTOCOL_VERSION
                || m.header.sender != m.id
            {
                self.rejected.count("ready");
            } else if !self.driver.borrow().is_live(v) {
                heard.push(RejoinMsg {
                    header: m.header,
                    id: m.id,
                    pid: 0,
                });
            }
        }
        // The launcher reports a restart before the new process exists, so every restart notice
        // that belongs to these announcements is readable now.
        self.drain_notices()?;
        for m in heard {
            self.on_rejoin(&m);
        }
        Ok(())
    }

    fn drain_notices(&mut self) -> Result<(), ProcessError> {
        let mut notices = Vec::new();
        self.control_done.drain(|m| notices.push(m))?;
        for m in notices {
            self.on_notice(&m);
        }
        Ok(())
    }

    fn begin(&mut self, tick: u64, t_s: f64) -> Result<(), ProcessError> {
        let due = self.driver.borrow_mut().due(tick, t_s);
        // Announcements and the launcher's reports are rare: look at most every
        // ANNOUNCEMENT_POLL (they are not part of the lockstep protocol; the schedule's own
        // restarts are waited for in `execute`), so that a fast lockstep tick stays cheap.
        let poll = self
            .last_announcements
            .is_none_or(|t| t.elapsed() >= ANNOUNCEMENT_POLL);
        if poll || !due.is_empty() || !self.rejoined_later.is_empty() {
            self.last_announcements = Some(Instant::now());
            self.drain_notices()?;
            for event in due {
                self.execute(event)?;
            }
            self.drain_rejoins()?;
        }
        Ok(())
    }
}

/// A process the launcher reported as started in place of a dead one.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) struct Restarted {
    pub who: Who,
    pub pid: u32,
}

fn who_of_id(id: u32) -> Who {
    if id == COORDINATOR_ID {
        Who::Coordinator
    } else {
        Who::Vehicle(id)
    }
}

impl PlantLink for IpcPlantLink {
    type Error = ProcessError;

    fn begin_tick(&mut self, tick: u64, t_s: f64) {
        self.tick = tick;
        self.t_s = t_s;
        self.sent.at(t_s);
        // The plant carries no coordination traffic: it has no radio.
        self.live.tick(t_s, &self.sent, None);
        if let TimeMode::Realtime { speed } = self.mode {
            let start = self.run_started + Duration::from_secs_f64(t_s / speed);
            if let Some(wait) = start.checked_duration_since(Instant::now()) {
                std::thread::sleep(wait);
            }
            self.tick_deadline = Some(start + Duration::from_secs_f64(self.tick_len / speed));
        }
        if let Err(e) = self.begin(tick, t_s) {
            self.failure.get_or_insert(e);
        }
        self.save_faults();
    }

    fn wants_sync(&self) -> bool {
        self.driver.borrow().wants_sync()
    }

    fn sync_coordinator(&mut self, clock: &ClockMsg) -> Result<u64, ProcessError> {
        if let Some(e) = self.failure.take() {
            return Err(e);
        }
        let tick = clock.header.tick;
        if self.driver.borrow().coordinator == CoordinatorLink::Down {
            return Ok(tick + 1);
        }
        let events = fleet_messages(&self.driver.borrow().pending, self.fleet_seq, tick);
        for mut event in events {
            event.header.send_ns = monotonic_ns();
            self.fleet.send(&event)?;
            self.fleet_seq += 1;
            self.sent
                .count(MessageClass::Clock, size_of::<FleetEventMsg>());
        }
        let mut msg = *clock;
        msg.header.send_ns = monotonic_ns();
        self.clock.send(&msg)?;
        self.sent.count(MessageClass::Clock, size_of::<ClockMsg>());
        let deadline = self.deadline_or(PEER_TIMEOUT);
        let waiting_since = Instant::now();
        let patience = waiting_since + PEER_TIMEOUT;
        loop {
            while let Some(ack) = self.ack.try_recv()? {
                self.latency
                    .record(MessageClass::Clock, ack.header.send_ns, monotonic_ns());
                if ack.header.tick == tick
                    && ack.header.sender == COORDINATOR_ID
                    && ack.header.version == PROTOCOL_VERSION
                {
                    self.driver.borrow_mut().synced();
                    return Ok(ack.next_tick);
                }
            }
            let slice = deadline
                .saturating_duration_since(Instant::now())
                .min(ANSWER_SLICE);
            let outcome = self.endpoint.wait_any(&[&self.ack, &self.rejoin], slice)?;
            if let WaitOutcome::Terminated = outcome {
                return Err(ProcessError::Peer("termination requested".into()));
            }
            if let WaitOutcome::Ready(mask) = outcome {
                if mask.contains(1) {
                    let mut heard = Vec::new();
                    self.rejoin.drain(|m| heard.push(m))?;
                    let coordinator_back = heard.iter().any(|m| {
                        m.id == COORDINATOR_ID
                            && m.pid != self.coordinator_pid
                            && m.header.sender == COORDINATOR_ID
                            && self.is_started(Who::Coordinator, m.pid)
                    });
                    self.rejoined_later.extend(heard);
                    if coordinator_back {
                        // The one this clock went to is gone; the new one is synced next tick.
                        self.driver.borrow_mut().coordinator_down(self.t_s, Some(monotonic_ns()), "a new coordinator announced itself while the old one owed an acknowledgement");
                        return Ok(tick + 1);
                    }
                }
                continue;
            }
            if self.tick_deadline.is_some_and(|d| Instant::now() >= d) {
                // Realtime: late; ask again at the next tick.
                self.deadline_misses += 1;
                return Ok(tick + 1);
            }
            if waiting_since.elapsed() < POLL_INTERVAL {
                continue;
            }
            if let Some(scan) = self.scan()? {
                if !self.is_alive(&scan, Who::Coordinator) {
                    self.driver.borrow_mut().coordinator_down(
                        self.t_s,
                        Some(monotonic_ns()),
                        &format!("no acknowledgement of tick {tick} and no coordinator node; syncs skipped until it is back"),
                    );
                    tracing::warn!(
                        tick,
                        "the coordinator is gone; vehicles fly their last laws"
                    );
                    self.save_faults();
                    return Ok(tick + 1);
                }
            }
            if Instant::now() >= patience {
                return Err(ProcessError::Peer(format!(
                    "the coordinator did not acknowledge tick {tick} within {} s (is it running with --run-id {}?)",
                    PEER_TIMEOUT.as_secs(),
                    self.endpoint.scope().run_id()
                )));
            }
        }
    }

    fn send_state(&mut self, state: &StateMsg) -> Result<(), ProcessError> {
        let v = state.vehicle as usize;
        // A hung vehicle still gets its states: it answers one when it runs again.
        if !self.driver.borrow().is_live(v) && !self.hung.iter().any(|h| h.vehicle == v) {
            return Ok(());
        }
        let mut msg = *state;
        msg.header.send_ns = monotonic_ns();
        self.states[state.vehicle as usize].send_at(&msg, msg.header.send_ns)?;
        self.sent
            .count(MessageClass::SensorActuator, size_of::<StateMsg>());
        Ok(())
    }

    fn collect_commands(&mut self, plant: &mut Plant) -> Result<(), ProcessError> {
        if let Some(e) = self.failure.take() {
            return Err(e);
        }
        let driver = self.driver.clone();
        driver.borrow_mut().apply(plant);
        let deadline = self.deadline_or(PEER_TIMEOUT);
        let waiting_since = Instant::now();
        // The lanes read this tick: every live vehicle's until it answers, and the hung ones'.
        let mut owed: Vec<usize> = driver.borrow().live().collect();
        for &v in &owed {
            self.commands.await_lane(v, true);
        }
        for h in &self.hung {
            self.commands.await_lane(h.vehicle, true);
        }
        let outcome = self.collect_owed(plant, &mut owed, deadline, waiting_since);
        for &v in &owed {
            self.commands.await_lane(v, false);
        }
        outcome
    }
}

impl IpcPlantLink {
    /// Reads the lanes of `owed` (and of the hung vehicles) until every owed vehicle has
    /// answered, been found dead or hung, or (realtime) the tick's deadline has passed.
    fn collect_owed(
        &mut self,
        plant: &mut Plant,
        owed: &mut Vec<usize>,
        deadline: Instant,
        waiting_since: Instant,
    ) -> Result<(), ProcessError> {
        let driver = self.driver.clone();
        loop {
            self.read_lanes(plant, owed)?;
            self.read_hung_lanes(plant)?;
            if owed.is_empty() {
                return Ok(());
            }
            let slice = deadline
                .saturating_duration_since(Instant::now())
                .min(ANSWER_SLICE);
            let outcome = self.endpoint.wait_any_yielding(
                &[&self.commands, &self.rejoin],
                slice,
                ANSWER_SPIN,
            )?;
            if let WaitOutcome::Terminated = outcome {
                return Err(ProcessError::Peer("termination requested".into()));
            }
            if let WaitOutcome::Ready(mask) = outcome {
                if mask.contains(1) {
                    self.rejoins_while_collecting(plant)?;
                    self.release_lost(owed);
                }
                continue;
            }
            let realtime_late = self.tick_deadline.is_some_and(|d| Instant::now() >= d);
            if waiting_since.elapsed() < POLL_INTERVAL && !realtime_late {
                continue;
            }
            // Overdue: a dead vehicle's node is gone from the run (or listed dead); a live
            // process silent for HUNG_AFTER is hung.
            if let Some(scan) = self.scan()? {
                for &v in owed.iter() {
                    if !self.is_alive(&scan, Who::Vehicle(v as u32)) {
                        driver.borrow_mut().lose(
                            plant,
                            v,
                            Some(monotonic_ns()),
                            "no command and no vehicle node",
                        );
                        tracing::warn!(
                            tick = plant.tick(),
                            vehicle = v,
                            "vehicle lost; the plant flies its failsafe"
                        );
                        continue;
                    }
                    let silent = self.last_answer[v].elapsed();
                    if silent >= HUNG_AFTER {
                        driver.borrow_mut().hang(
                            plant,
                            v,
                            silent.as_secs_f64() * 1e3,
                            &format!(
                                "no command for {:.1} s although its process runs",
                                silent.as_secs_f64()
                            ),
                        );
                        tracing::warn!(
                            tick = plant.tick(),
                            vehicle = v,
                            "vehicle hung; the plant flies its failsafe until it answers"
                        );
                        self.hung.push(Hung {
                            vehicle: v,
                            since: self.last_answer[v],
                        });
                        // Its lane stays awaited: an answer takes it back.
                    }
                }
                self.release_lost(owed);
                self.save_faults();
            }
            if !owed.is_empty() && self.tick_deadline.is_some_and(|d| Instant::now() >= d) {
                // Realtime: the plant holds the last command of every late vehicle.
                self.deadline_misses += owed.len() as u64;
                return Ok(());
            }
        }
    }

    /// Stops waiting for the vehicles of `owed` that are no longer live (their lanes stay
    /// awaited only while they are hung).
    fn release_lost(&mut self, owed: &mut Vec<usize>) {
        let driver = self.driver.borrow();
        let commands = &mut self.commands;
        let hung = &self.hung;
        owed.retain(|&v| {
            let live = driver.is_live(v);
            if !live && !hung.iter().any(|h| h.vehicle == v) {
                commands.await_lane(v, false);
            }
            live
        });
    }

    /// Whether a command on lane `v` comes from vehicle v's current process (any process when
    /// the roles were started by hand); counts it refused otherwise.
    fn is_vehicles_own(&mut self, v: usize, cmd: &CommandMsg, sender_pid: u32) -> bool {
        let pid = self.vehicle_pid[v];
        if pid != 0 && sender_pid != pid {
            // A publisher that is not the launcher's process: only the lane's first publisher
            // is admitted, so this is a dead predecessor's leftover or a squatter's.
            self.rejected.count("cmd_publisher");
            return false;
        }
        if cmd.vehicle as usize != v {
            self.rejected.count("cmd_lane");
            return false;
        }
        true
    }

    /// Takes what arrived on the lanes of `owed`; a vehicle whose command is admitted is
    /// removed from it.
    fn read_lanes(&mut self, plant: &mut Plant, owed: &mut Vec<usize>) -> Result<(), ProcessError> {
        let mut k = 0;
        while k < owed.len() {
            let v = owed[k];
            let mut answered = false;
            let mut heard = false;
            while let Some(stamped) = self.commands.try_recv_from(v)? {
                let cmd = stamped.value;
                self.latency.record(
                    MessageClass::SensorActuator,
                    cmd.header.send_ns,
                    monotonic_ns(),
                );
                if !self.is_vehicles_own(v, &cmd, stamped.sender_pid) {
                    continue;
                }
                // Late or not, it runs: only silence makes a vehicle hung.
                heard = true;
                let fresh = !plant.has_command(v);
                if plant.actuate(&cmd) && fresh {
                    answered = true;
                }
            }
            if heard {
                self.last_answer[v] = Instant::now();
            }
            if answered {
                self.commands.await_lane(v, false);
                owed.swap_remove(k);
            } else {
                k += 1;
            }
        }
        Ok(())
    }

    /// A hung vehicle that sends anything from its own process runs again: it is taken back
    /// at the next tick (what it sent answered a state long gone).
    fn read_hung_lanes(&mut self, plant: &mut Plant) -> Result<(), ProcessError> {
        let mut k = 0;
        while k < self.hung.len() {
            let Hung { vehicle: v, since } = self.hung[k];
            let mut answered = false;
            while let Some(stamped) = self.commands.try_recv_from(v)? {
                answered |= self.is_vehicles_own(v, &stamped.value, stamped.sender_pid);
            }
            if !answered {
                k += 1;
                continue;
            }
            self.hung.swap_remove(k);
            self.commands.await_lane(v, false);
            self.last_answer[v] = Instant::now();
            let silent_s = since.elapsed().as_secs_f64();
            self.driver
                .borrow_mut()
                .resume(v, plant.tick(), plant.t_s(), silent_s);
            tracing::info!(
                tick = plant.tick(),
                vehicle = v,
                silent_s,
                "a hung vehicle answers again; taken back"
            );
            self.save_faults();
        }
        Ok(())
    }

    /// Forgets that `v` was hung (its process died or was replaced).
    fn forget_hung(&mut self, v: usize) {
        if let Some(k) = self.hung.iter().position(|h| h.vehicle == v) {
            self.hung.swap_remove(k);
            self.commands.await_lane(v, false);
        }
    }
}

impl IpcPlantLink {
    /// Restarted vehicles that announce themselves while the plant waits for commands: the
    /// old process of a vehicle that owes a command is dead, so the plant stops waiting for
    /// it and takes the new one back at the next tick.
    fn rejoins_while_collecting(&mut self, plant: &mut Plant) -> Result<(), ProcessError> {
        let mut heard = Vec::new();
        self.rejoin.drain(|m| heard.push(m))?;
        for m in heard {
            let v = m.id as usize;
            // A forged or foreign announcement releases nothing; `on_rejoin` counts it later.
            let genuine = m.header.version == PROTOCOL_VERSION
                && m.header.sender == m.id
                && self.is_started(who_of_id(m.id), m.pid);
            let owed = genuine
                && m.id != COORDINATOR_ID
                && v < plant.vehicles()
                && self.driver.borrow().is_live(v)
                && !plant.has_command(v)
                && m.pid != self.vehicle_pid[v];
            if owed {
                self.driver.borrow_mut().lose(
                    plant,
                    v,
                    Some(monotonic_ns()),
                    "a new process announced itself while the old one owed a command",
                );
            }
            self.rejoined_later.push(m);
        }
        Ok(())
    }
}
