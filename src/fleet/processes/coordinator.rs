//! The coordinator process: mission timeline, assignment and virtual-point updates over iceoryx2.
//!
//! Restarts: after every sync that changed its state (a law, a slot, the timeline, the fleet)
//! it saves a snapshot to `RUN_DIR/coordinator.state` (written to a temporary file and renamed,
//! so a kill at any moment leaves the previous or the new snapshot) before it publishes the
//! updates. Started with `--restarted`, it resumes from that snapshot, announces itself on
//! `rejoin`, and at its first clock issues every live vehicle's law again (vehicles ignore a
//! law they already fly), then continues the timeline from the plant's current tick. iceoryx2
//! history cannot carry this: a publisher's history dies with its process.
use super::files::{read_snapshot, write_snapshot};
use super::report::ProcessReport;
use super::vehicle::log_undelivered;
use super::{
    read_run_config, Channels, Flow, Heard, Liveness, ProcessError, RoleArgs, CLOCK, CLOCK_ACK,
    FLEET, POLL_INTERVAL, READY, REJOIN,
};
use crate::core::link::Node;
use crate::core::mission::MissionPlan;
use crate::engine::accounting::latency::LatencyRecorder;
use crate::engine::accounting::message_log::{log_delivery, Delivery, MessageLog};
use crate::engine::accounting::messages::{Ledger, MessageClass};
use crate::engine::faults::SnapshotRule;
use crate::engine::ipc::{monotonic_ns, Endpoint, IpcError, Receiver, RunScope, Sender};
use crate::fleet::run::{io_error, RunError};
use crate::live::snapshot::LiveWriter;
use crate::output::messages::EventJournal;
use crate::roles::coordinator::Coordinator;
use crate::roles::failsafe::UpdateNetwork;
use crate::roles::inbox::CoordinatorInbox;
use crate::roles::messages::{
    ClockAckMsg, ClockMsg, FleetEventMsg, Header, PeerStateMsg, ReadyMsg, RejoinMsg,
    VirtualPointMsg, COORDINATOR_ID, FLAG_END_OF_RUN,
};
use crate::roles::radio::Radio;
use crate::roles::setup::configure_coordinator;
use crate::roles::setup::coordinator_for;
use std::mem::size_of;
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// How long a restarted coordinator retries for the publisher slots of its dead predecessor.
const SLOT_PATIENCE: Duration = Duration::from_secs(5);

/// The coordinator process: the coordinator role, its channels and what it has counted.
struct CoordinatorProcess {
    run_id: String,
    run_dir: PathBuf,
    vehicles: usize,
    coordinator: Coordinator,
    snapshots: SnapshotRule,
    endpoint: Endpoint,
    clock: Receiver<ClockMsg>,
    fleet: Receiver<FleetEventMsg>,
    ack: Sender<ClockAckMsg>,
    ready: Sender<ReadyMsg>,
    /// A restarted coordinator announces itself on this channel.
    rejoin: Option<Sender<RejoinMsg>>,
    vp: Vec<Sender<VirtualPointMsg>>,
    /// Tight virtual structure: every vehicle's position report.
    reports: Vec<Receiver<PeerStateMsg>>,
    network: UpdateNetwork,
    /// The radio: the updates it sends, and the reports it receives (non-ideal links only).
    radio: Option<Radio>,
    inbox: CoordinatorInbox,
    plant: Liveness,
    sent: Ledger,
    latency: LatencyRecorder,
    /// The position reports received and the messages its radio did not hand on (None:
    /// `output.messages_max_rows` = 0).
    messages: Option<MessageLog>,
    dt_s: f64,
    /// Each assignment to events.jsonl as it is made.
    events: EventJournal,
    live: LiveWriter,
    updates: Vec<VirtualPointMsg>,
    /// Whether the plant has sent a clock (until then the coordinator announces itself).
    started: bool,
    /// A restarted coordinator issues every live vehicle's law again at its first clock.
    resend: bool,
    seq: u64,
}

/// Runs the coordinator of the fleet in `args.run_dir` until the plant ends the run.
pub fn run_coordinator(args: &RoleArgs) -> Result<(), ProcessError> {
    let mut process = CoordinatorProcess::open(args)?;
    while process.step()? == Flow::Continue {}
    process.finish()
}

impl CoordinatorProcess {
    /// Reads the run's configuration (and, restarted, the snapshot to resume from) and opens
    /// the coordinator's node and channels.
    fn open(args: &RoleArgs) -> Result<CoordinatorProcess, ProcessError> {
        let config = read_run_config(&args.run_dir)?;
        let plan = MissionPlan::from_config(&config).map_err(RunError::from)?;
        let mut coordinator = coordinator_for(&config, &plan);
        configure_coordinator(&mut coordinator, &config);
        let mut snapshots = SnapshotRule::default();
        if args.restarted {
            match read_snapshot(&args.run_dir, &args.run_id) {
                Ok(Some(state)) => match coordinator.import_state(&state) {
                    Ok(()) => {
                        tracing::info!(next_event = state.next_event, "resumed from the snapshot");
                        snapshots.changed(&state);
                    }
                    Err(e) => {
                        tracing::error!(error = %e, "the snapshot does not fit this fleet; starting afresh")
                    }
                },
                Ok(None) => tracing::warn!("no snapshot of this run: starting afresh"),
                Err(e) => tracing::error!(error = %e, "cannot read the snapshot; starting afresh"),
            }
        }
        let scope = RunScope::new(&args.run_id)?;
        let endpoint = Endpoint::with_wait_mode(&scope, "coordinator", args.wait)?;
        let channels = Channels {
            vehicles: plan.vehicles,
        };
        let clock = endpoint.subscriber::<ClockMsg>(CLOCK, channels.sole_publisher())?;
        let fleet = endpoint.subscriber::<FleetEventMsg>(FLEET, channels.fleet_events())?;
        let ack = sole_publisher::<ClockAckMsg>(&endpoint, CLOCK_ACK, &channels)?;
        let ready = endpoint.publisher::<ReadyMsg>(READY, channels.many_to_one())?;
        let rejoin = match args.restarted {
            true => Some(endpoint.publisher::<RejoinMsg>(REJOIN, channels.many_to_one())?),
            false => None,
        };
        let vp: Vec<Sender<VirtualPointMsg>> = (0..plan.vehicles as u32)
            .map(|i| sole_publisher(&endpoint, &Channels::vp(i), &channels))
            .collect::<Result<_, _>>()?;
        let reports = match coordinator.listens_to_peers() {
            true => (0..plan.vehicles as u32)
                .map(|i| {
                    endpoint.subscriber::<PeerStateMsg>(&Channels::peer(i), channels.fan_out())
                })
                .collect::<Result<Vec<_>, _>>()?,
            false => Vec::new(),
        };
        let network = UpdateNetwork::new(
            config
                .faults
                .update_faults(config.control.dt_s, config.scenario.seed),
        );
        let plant = Liveness::new(&endpoint, "plant", 0);
        let mut radio = Radio::new(&config.links, config.scenario.seed, plan.dt_s);
        let max_rows = config.output.messages_max_rows;
        let messages = (max_rows > 0).then(|| MessageLog::new(max_rows));
        if let (Some(radio), Some(_)) = (radio.as_mut(), &messages) {
            radio.keep_undelivered();
        }
        let mut events = EventJournal::new(args.run_dir.join(crate::output::run_dir::EVENTS_JSONL));
        // A restarted coordinator's earlier assignments were journaled by its predecessor.
        events.skip_assignments(coordinator.assignments().len());
        Ok(CoordinatorProcess {
            run_id: args.run_id.clone(),
            run_dir: args.run_dir.clone(),
            vehicles: plan.vehicles,
            coordinator,
            snapshots,
            endpoint,
            clock,
            fleet,
            ack,
            ready,
            rejoin,
            vp,
            reports,
            network,
            radio,
            inbox: CoordinatorInbox::default(),
            plant,
            sent: Ledger::default(),
            latency: LatencyRecorder::default(),
            messages,
            dt_s: plan.dt_s,
            events,
            live: LiveWriter::new(&args.run_dir, "coordinator"),
            updates: Vec::new(),
            started: false,
            resend: args.restarted,
            seq: 0,
        })
    }

    /// One wake-up: announce itself until the run starts, wait for the plant's clock, and
    /// answer every clock that arrived.
    fn step(&mut self) -> Result<Flow, ProcessError> {
        if !self.started {
            let header = Header::new(COORDINATOR_ID, self.seq, 0);
            match self.rejoin.as_mut() {
                Some(tx) => tx.send(&RejoinMsg {
                    header,
                    id: COORDINATOR_ID,
                    pid: std::process::id(),
                })?,
                None => self.ready.send(&ReadyMsg {
                    header,
                    id: COORDINATOR_ID,
                    _reserved: 0,
                })?,
            };
        }
        // Only the plant publishes the clock: a dead notifier there is the plant's death.
        match self
            .plant
            .wait_on(&self.endpoint, &self.clock, "the coordinator")?
        {
            Heard::Terminated => return Ok(Flow::Done),
            Heard::Nothing => return Ok(Flow::Continue),
            Heard::Data => {}
        }
        while let Some(tick) = self.clock.try_recv()? {
            if !self.inbox.admit_clock(&tick) {
                continue;
            }
            self.started = true;
            self.plant.heard();
            if tick.flags & u64::from(FLAG_END_OF_RUN) != 0 {
                // The last tick's reports were sent: the radio counts them, as in process.
                if let Some(radio) = self.radio.as_mut() {
                    for rx in &mut self.reports {
                        rx.drain(|r| radio.send_peer(Node::Coordinator, r))?;
                    }
                }
                return Ok(Flow::Done);
            }
            self.sync(&tick)?;
        }
        Ok(Flow::Continue)
    }

    /// One sync the plant asked for: the peers' reports and the fleet's changes in, the
    /// timeline advanced, the snapshot saved when it changed, the updates and the
    /// acknowledgement (naming the next tick the coordinator needs) out.
    fn sync(&mut self, tick: &ClockMsg) -> Result<(), ProcessError> {
        let (coordinator, latency) = (&mut self.coordinator, &mut self.latency);
        latency.record(MessageClass::Clock, tick.header.send_ns, monotonic_ns());
        self.sent.at(tick.t_s);
        // Reports of the last tick were published before the vehicles' commands, hence
        // before this clock; vehicle-id order matches the in-process engine.
        // Over a radio each report is offered to the link it crossed, and handed on when due.
        let (radio, messages, now) = (&mut self.radio, &mut self.messages, tick.header.tick);
        for rx in &mut self.reports {
            rx.drain(|r| {
                let now_ns = monotonic_ns();
                latency.record(MessageClass::Coordination, r.header.send_ns, now_ns);
                match radio.as_mut() {
                    Some(radio) => radio.send_peer(Node::Coordinator, r),
                    None => {
                        coordinator.on_peer_state(&r);
                        log_delivery(
                            messages,
                            Delivery::peer(&r, Node::Coordinator, now).applied_at(now_ns),
                        );
                    }
                }
            })?;
        }
        if let Some(radio) = radio.as_mut() {
            let mut due = Vec::new();
            radio.take_peers(tick.header.tick, &mut due);
            let now_ns = monotonic_ns();
            for (_, r) in due {
                coordinator.on_peer_state(&r);
                log_delivery(
                    messages,
                    Delivery::peer(&r, Node::Coordinator, now).applied_at(now_ns),
                );
            }
        }
        let updates = &mut self.updates;
        updates.clear();
        // Fleet changes were published just before this clock.
        let mut events = Vec::new();
        self.fleet.drain(|m| events.push(m))?;
        for m in events {
            if let Some(event) = self.inbox.admit_fleet_event(&m, self.vehicles) {
                tracing::info!(tick = now, ?event, "fleet change");
                coordinator.on_fleet_event(now, event, updates);
            }
        }
        let next_tick = coordinator.on_clock(now, updates);
        if std::mem::take(&mut self.resend) {
            coordinator.resend_laws(now, updates);
        }
        let state = coordinator.export_state();
        if self.snapshots.changed(&state) {
            if let Err(e) = write_snapshot(&self.run_dir, &self.run_id, &state) {
                tracing::error!(error = %e, "cannot save the snapshot; a restart would start afresh");
            }
        }
        for _ in updates.iter() {
            self.sent
                .count(MessageClass::Coordination, size_of::<VirtualPointMsg>());
        }
        // Drop/delay windows: the network loses or holds some of them.
        self.network.pass(now, updates);
        // Then the radio: what it lost never goes out, what it delays goes out when due.
        let mut on_the_air = u64::MAX;
        if let Some(radio) = self.radio.as_mut() {
            for update in updates.drain(..) {
                radio.send_update(now, update);
            }
            radio.take_updates(now, updates);
            on_the_air = radio.next_update_due();
            log_undelivered(&mut self.messages, radio);
        }
        self.events
            .catch_up_assignments(self.coordinator.assignments());
        for update in updates.iter_mut() {
            update.header.send_ns = monotonic_ns();
            if let Some(tx) = self.vp.get_mut(update.vehicle as usize) {
                tx.send_at(update, update.header.send_ns)?;
            }
        }
        let mut header = Header::new(COORDINATOR_ID, self.seq, now);
        self.seq += 1;
        header.send_ns = monotonic_ns();
        self.ack.send(&ClockAckMsg {
            header,
            updates_sent: updates.len() as u32,
            _reserved: 0,
            next_tick: next_tick.min(self.network.next_release()).min(on_the_air),
        })?;
        self.sent
            .count(MessageClass::Clock, size_of::<ClockAckMsg>());
        self.live
            .tick(tick.t_s, &self.sent, self.radio.as_ref().map(Radio::model));
        Ok(())
    }

    /// Writes the coordinator's report (messages, latency, assignments, rejections).
    fn finish(mut self) -> Result<(), ProcessError> {
        if let Some(radio) = self.radio.as_mut() {
            log_undelivered(&mut self.messages, radio);
        }
        super::report::write_process_messages(
            &self.run_dir,
            "coordinator",
            self.messages.as_mut(),
            self.dt_s,
        )
        .map_err(io_error(&self.run_dir))?;
        let report = ProcessReport {
            role: "coordinator".into(),
            sent: self.sent,
            latency: self.latency.buckets(),
            assignments: self.coordinator.assignments().to_vec(),
            rejected_by_reason: self.inbox.rejected.clone(),
            links: self
                .radio
                .as_ref()
                .map(|r| r.model().records())
                .unwrap_or_default(),
            links_out_of_order: self.radio.as_ref().map_or(0, |r| r.out_of_order),
            ..Default::default()
        };
        report
            .write(&self.run_dir)
            .map_err(io_error(&self.run_dir))?;
        Ok(())
    }
}

/// A publisher on a channel that admits one: a restarted coordinator may find its dead
/// predecessor's port still registered until a scan (or iceoryx2's own cleanup) removes it.
fn sole_publisher<T: iceoryx2::prelude::ZeroCopySend + Copy + std::fmt::Debug + 'static>(
    endpoint: &Endpoint,
    channel: &str,
    channels: &Channels,
) -> Result<Sender<T>, ProcessError> {
    let give_up = Instant::now() + SLOT_PATIENCE;
    loop {
        match endpoint.publisher::<T>(channel, channels.sole_publisher()) {
            Ok(tx) => return Ok(tx),
            Err(e @ IpcError::Port { .. }) if Instant::now() < give_up => {
                tracing::info!(error = %e, "publisher slot still taken; cleaning up dead nodes and retrying");
                endpoint.scan_peers()?;
                std::thread::sleep(POLL_INTERVAL);
            }
            Err(e) => return Err(e.into()),
        }
    }
}
