//! A vehicle process: one UAV-BS's onboard controller over iceoryx2.
use super::report::ProcessReport;
use super::{
    read_run_config, Channels, Flow, Heard, Liveness, ProcessError, RoleArgs, CMD_WAKE, READY,
    REJOIN,
};
use crate::core::config::{Config, ConfigError};
use crate::core::link::Node;
use crate::core::mission::MissionPlan;
use crate::engine::accounting::latency::LatencyRecorder;
use crate::engine::accounting::message_log::{
    log_delivery, undelivered_record, Delivery, MessageLog,
};
use crate::engine::accounting::messages::{Ledger, MessageClass};
use crate::engine::ipc::{monotonic_ns, Endpoint, Receiver, RunScope, Sender};
use crate::fleet::run::{io_error, RunError};
use crate::live::snapshot::LiveWriter;
use crate::roles::inbox::Inbox;
use crate::roles::messages::{
    CommandMsg, Header, PeerStateMsg, ReadyMsg, RejoinMsg, StateMsg, VirtualPointMsg,
    FLAG_END_OF_RUN,
};
use crate::roles::radio::Radio;
use crate::roles::setup::hold_until_told;
use crate::roles::vehicle::{Vehicle, VehicleSettings};
use std::mem::size_of;

/// One vehicle process: its controller, its channels and what it has counted so far.
struct VehicleProcess {
    id: u32,
    /// The fleet's size (channel capacities are sized by it).
    vehicles: usize,
    restarted: bool,
    config: Config,
    vehicle: Vehicle,
    endpoint: Endpoint,
    states: Receiver<StateMsg>,
    updates: Receiver<VirtualPointMsg>,
    /// A restarted vehicle asks the plant to take its airframe back on this channel.
    rejoin: Option<Sender<RejoinMsg>>,
    ready: Sender<ReadyMsg>,
    commands: Sender<CommandMsg>,
    /// Baseline strategies: this vehicle's own state to its peers, and its neighbours' states.
    peer_out: Option<Sender<PeerStateMsg>>,
    peers_in: Vec<(u32, Receiver<PeerStateMsg>)>,
    /// The radio its neighbours' states cross (non-ideal links only): each is offered to its
    /// link on receipt and handed on when due.
    radio: Option<Radio>,
    inbox: Inbox,
    plant: Liveness,
    sent: Ledger,
    latency: LatencyRecorder,
    /// The coordination messages received (None: `output.messages_max_rows` = 0).
    messages: Option<MessageLog>,
    dt_s: f64,
    live: LiveWriter,
    /// Whether the plant has sent a state (until then the vehicle announces itself).
    started: bool,
    ready_seq: u64,
}

/// Environment variable `ID:MS` that makes vehicle ID wait MS milliseconds before it opens
/// its node, so that tests can kill it during start-up (tests/hardening.rs); unset in normal
/// use.
pub const START_DELAY_ENV: &str = "UAVBS_TEST_VEHICLE_START_DELAY";

/// The start-up delay [`START_DELAY_ENV`] asks of vehicle `id` (at most 60 s).
fn start_delay(id: u32) -> Option<std::time::Duration> {
    let value = std::env::var(START_DELAY_ENV).ok()?;
    let (who, ms) = value.split_once(':')?;
    let ms: u64 = ms.parse().ok()?;
    (who.parse::<u32>().ok()? == id).then(|| std::time::Duration::from_millis(ms.min(60_000)))
}

/// Runs vehicle `id` of the fleet in `args.run_dir` until the plant ends the run.
pub fn run_vehicle(args: &RoleArgs, id: u32) -> Result<(), ProcessError> {
    if let Some(delay) = start_delay(id) {
        std::thread::sleep(delay);
    }
    let mut process = VehicleProcess::open(args, id)?;
    while process.step()? == Flow::Continue {}
    process.finish(&args.run_dir)
}

impl VehicleProcess {
    /// Reads the run's configuration and opens the vehicle's node and channels.
    fn open(args: &RoleArgs, id: u32) -> Result<VehicleProcess, ProcessError> {
        let config = read_run_config(&args.run_dir)?;
        let plan = MissionPlan::from_config(&config).map_err(RunError::from)?;
        if id as usize >= plan.vehicles {
            return Err(ProcessError::Config(ConfigError::Syntax {
                source_name: "--id".into(),
                message: format!(
                    "vehicle id {id} is out of range: this fleet has vehicles 0..{}",
                    plan.vehicles
                ),
            }));
        }
        let vehicle = Vehicle::new(id, VehicleSettings::from_config(&plan, &config));
        let scope = RunScope::new(&args.run_id)?;
        let opening = std::time::Instant::now();
        let endpoint = Endpoint::with_wait_mode(&scope, &format!("vehicle-{id}"), args.wait)?;
        let channels = Channels {
            vehicles: plan.vehicles,
        };
        let states =
            endpoint.subscriber::<StateMsg>(&Channels::state(id), channels.sole_publisher())?;
        let updates =
            endpoint.subscriber::<VirtualPointMsg>(&Channels::vp(id), channels.sole_publisher())?;
        let rejoin = match args.restarted {
            true => Some(endpoint.publisher::<RejoinMsg>(REJOIN, channels.many_to_one())?),
            false => None,
        };
        // The coordinator is watcher 0.
        let plant = Liveness::new(&endpoint, "plant", id as usize + 1);
        // Its own lane: iceoryx2 admits one publisher, so no other process can speak for it.
        let commands = endpoint.lane_publisher::<CommandMsg>(
            &Channels::cmd(id),
            channels.sole_publisher(),
            CMD_WAKE,
            channels.cmd_wake(),
        )?;
        let ready = endpoint.publisher::<ReadyMsg>(READY, channels.many_to_one())?;
        let peer_out = match config.strategy.may_broadcast(id) {
            true => {
                Some(endpoint.publisher::<PeerStateMsg>(&Channels::peer(id), channels.fan_out())?)
            }
            false => None,
        };
        let peers_in = vehicle
            .neighbours()
            .map(|j| {
                Ok::<_, ProcessError>((
                    j,
                    endpoint.subscriber::<PeerStateMsg>(&Channels::peer(j), channels.fan_out())?,
                ))
            })
            .collect::<Result<Vec<_>, _>>()?;
        let mut radio = Radio::new(&config.links, config.scenario.seed, plan.dt_s);
        let max_rows = config.output.messages_max_rows;
        let messages = (max_rows > 0).then(|| MessageLog::new(max_rows));
        if let (Some(radio), Some(_)) = (radio.as_mut(), &messages) {
            radio.keep_undelivered();
        }
        tracing::debug!(
            ms = opening.elapsed().as_secs_f64() * 1e3,
            "node and channels open"
        );
        Ok(VehicleProcess {
            id,
            vehicles: plan.vehicles,
            restarted: args.restarted,
            config,
            vehicle,
            endpoint,
            states,
            updates,
            rejoin,
            ready,
            commands,
            peer_out,
            peers_in,
            radio,
            inbox: Inbox::new(id),
            plant,
            sent: Ledger::default(),
            latency: LatencyRecorder::default(),
            messages,
            dt_s: plan.dt_s,
            live: LiveWriter::new(&args.run_dir, &format!("vehicle-{id}")),
            started: false,
            ready_seq: 0,
        })
    }

    /// One wake-up: announce itself until the run starts, wait for the plant, and answer every
    /// state that arrived with a command.
    fn step(&mut self) -> Result<Flow, ProcessError> {
        let id = self.id;
        if !self.started {
            let header = Header::new(id, self.ready_seq, 0);
            match self.rejoin.as_mut() {
                Some(tx) => tx.send(&RejoinMsg {
                    header,
                    id,
                    pid: std::process::id(),
                })?,
                None => self.ready.send(&ReadyMsg {
                    header,
                    id,
                    _reserved: 0,
                })?,
            };
            self.ready_seq += 1;
        }
        // Only the plant publishes states: a dead notifier there is the plant's death.
        match self
            .plant
            .wait_on(&self.endpoint, &self.states, &format!("vehicle {id}"))?
        {
            Heard::Terminated => {
                tracing::info!(vehicle = id, "termination requested");
                return Ok(Flow::Done);
            }
            Heard::Nothing => return Ok(Flow::Continue),
            Heard::Data => {}
        }
        while let Some(state) = self.states.try_recv()? {
            if !self.inbox.admit_state(&state) {
                continue;
            }
            self.started = true;
            self.plant.heard();
            if state.flags & FLAG_END_OF_RUN != 0 {
                self.offer_last_peer_states()?;
                return Ok(Flow::Done);
            }
            self.answer(&state)?;
        }
        Ok(Flow::Continue)
    }

    /// The control step of one admitted state: apply what arrived for this tick, compute the
    /// command, send it (and the vehicle's own state to its peers).
    fn answer(&mut self, state: &StateMsg) -> Result<(), ProcessError> {
        let (vehicle, inbox, latency) = (&mut self.vehicle, &mut self.inbox, &mut self.latency);
        latency.record(
            MessageClass::SensorActuator,
            state.header.send_ns,
            monotonic_ns(),
        );
        self.sent.at(state.t_s);
        let (messages, tick, id) = (&mut self.messages, state.header.tick, self.id);
        // Every update for this tick was published before the plant sent this state, so
        // draining now applies exactly the updates the in-process engine applies.
        self.updates.drain(|u| {
            let now = monotonic_ns();
            latency.record(MessageClass::Coordination, u.header.send_ns, now);
            if inbox.admit_update(&u) {
                vehicle.on_virtual_point(&u);
                log_delivery(messages, Delivery::update(&u, tick).applied_at(now));
            }
        })?;
        // Neighbours published before their commands of the last tick, so they are all here;
        // draining in neighbour-id order matches the in-process engine's order.
        let radio = &mut self.radio;
        for (_, rx) in &mut self.peers_in {
            rx.drain(|p| {
                let now = monotonic_ns();
                latency.record(MessageClass::Coordination, p.header.send_ns, now);
                match radio.as_mut() {
                    Some(radio) => radio.send_peer(Node::Vehicle(id), p),
                    None => {
                        vehicle.on_peer_state(&p);
                        log_delivery(
                            messages,
                            Delivery::peer(&p, Node::Vehicle(id), tick).applied_at(now),
                        );
                    }
                }
            })?;
        }
        if let Some(radio) = radio.as_mut() {
            let mut due = Vec::new();
            radio.take_peers(state.header.tick, &mut due);
            let now = monotonic_ns();
            for (_, p) in due {
                vehicle.on_peer_state(&p);
                log_delivery(
                    messages,
                    Delivery::peer(&p, Node::Vehicle(id), tick).applied_at(now),
                );
            }
            log_undelivered(messages, radio);
        }
        if self.restarted {
            // Until the coordinator gives it a slot, circle where it is.
            hold_until_told(vehicle, state, &self.config);
        }
        let mut cmd = vehicle.on_state(state);
        if let (Some(tx), Some(mut peer)) = (self.peer_out.as_mut(), vehicle.take_peer_state()) {
            peer.header.send_ns = monotonic_ns();
            let reached = tx.send(&peer)?;
            for _ in 0..reached {
                self.sent
                    .count(MessageClass::Coordination, size_of::<PeerStateMsg>());
            }
        }
        if vehicle.take_neighbours_changed() {
            self.listen_to_new_neighbours()?;
        }
        cmd.header.send_ns = monotonic_ns();
        self.commands.send_at(&cmd, cmd.header.send_ns)?;
        self.sent
            .count(MessageClass::SensorActuator, size_of::<CommandMsg>());
        self.live
            .tick(state.t_s, &self.sent, self.radio.as_ref().map(Radio::model));
        Ok(())
    }

    /// Offers the neighbours' states of the last tick to the radio (they arrive after the
    /// run, but were sent, and the in-process engine counts them when sent).
    fn offer_last_peer_states(&mut self) -> Result<(), ProcessError> {
        let (radio, id) = (&mut self.radio, self.id);
        if let Some(radio) = radio.as_mut() {
            for (_, rx) in &mut self.peers_in {
                rx.drain(|p| radio.send_peer(Node::Vehicle(id), p))?;
            }
        }
        Ok(())
    }

    /// Follows the vehicle's neighbours after it re-formed its graph: subscribes to the new
    /// ones (before this tick's command, so before any of them publishes the next tick's state)
    /// and lets go of the lost.
    fn listen_to_new_neighbours(&mut self) -> Result<(), ProcessError> {
        let channels = Channels {
            vehicles: self.vehicles,
        };
        let wanted: Vec<u32> = self.vehicle.neighbours().collect();
        self.peers_in.retain(|(j, _)| wanted.contains(j));
        for j in wanted {
            if self.peers_in.iter().all(|(k, _)| *k != j) {
                let rx = self
                    .endpoint
                    .subscriber::<PeerStateMsg>(&Channels::peer(j), channels.fan_out())?;
                let at = self.peers_in.partition_point(|(k, _)| *k < j);
                self.peers_in.insert(at, (j, rx));
                tracing::info!(
                    vehicle = self.id,
                    neighbour = j,
                    "listening to a new neighbour"
                );
            }
        }
        Ok(())
    }

    /// Writes the vehicle's report (messages sent, latency, rejections) into the run directory.
    fn finish(mut self, run_dir: &std::path::Path) -> Result<(), ProcessError> {
        let missed_wakeups = self.states.stats().missed_wakeups;
        if missed_wakeups > 0 {
            tracing::info!(missed_wakeups, "wake-ups lost by iceoryx2 and recovered");
        }
        let role = format!("vehicle-{}", self.id);
        let mut messages = self.messages;
        if let (Some(radio), Some(log)) = (self.radio.as_mut(), messages.as_mut()) {
            log_undelivered_into(log, radio);
        }
        super::report::write_process_messages(run_dir, &role, messages.as_mut(), self.dt_s)
            .map_err(io_error(run_dir))?;
        let report = ProcessReport {
            role,
            sent: self.sent,
            latency: self.latency.buckets(),
            rejected_updates: self.vehicle.rejected_updates + self.inbox.rejected.total(),
            rejected_by_reason: self.inbox.rejected.clone(),
            links: self
                .radio
                .as_ref()
                .map(|r| r.model().records())
                .unwrap_or_default(),
            links_out_of_order: self.radio.as_ref().map_or(0, |r| r.out_of_order),
            peer_losses: self.vehicle.peer_losses.clone(),
            ..Default::default()
        };
        report.write(run_dir).map_err(io_error(run_dir))?;
        Ok(())
    }
}

/// Moves what `radio` did not hand on into `log` (when there is one).
pub(super) fn log_undelivered(log: &mut Option<MessageLog>, radio: &mut Radio) {
    if let Some(log) = log.as_mut() {
        log_undelivered_into(log, radio);
    }
}

fn log_undelivered_into(log: &mut MessageLog, radio: &mut Radio) {
    let mut undelivered = Vec::new();
    radio.take_undelivered(&mut undelivered);
    for u in &undelivered {
        log.push(undelivered_record(u));
    }
}
