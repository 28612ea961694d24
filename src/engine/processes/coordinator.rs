//! The coordinator process: mission timeline, assignment and virtual-point updates over iceoryx2.
//!
//! Restarts: after every sync that changed its state (a law, a slot, the timeline, the fleet)
//! it saves a snapshot to `RUN_DIR/coordinator.state` (written to a temporary file and renamed,
//! so a kill at any moment leaves the previous or the new snapshot) before it publishes the
//! updates. Started with `--restarted`, it resumes from that snapshot, announces itself on
//! `rejoin`, and at its first clock issues every live vehicle's law again (vehicles ignore a
//! law they already fly), then continues the timeline from the plant's current tick. iceoryx2
//! history cannot carry this: a publisher's history dies with its process.
use super::faults::{read_snapshot, write_snapshot, SnapshotRule};
use super::reference::configure_coordinator;
use super::report::ProcessReport;
use super::{
    read_run_config, Channels, Heard, Liveness, ProcessError, RoleArgs, CLOCK, CLOCK_ACK, FLEET,
    POLL_INTERVAL, READY, REJOIN,
};
use crate::core::mission::MissionPlan;
use crate::engine::ipc::{monotonic_ns, Endpoint, IpcError, RunScope, Sender};
use crate::engine::run::coordinator_for;
use crate::output::latency::LatencyRecorder;
use crate::output::messages::{Ledger, MessageClass};
use crate::roles::failsafe::{CoordinatorInbox, UpdateNetwork};
use crate::roles::messages::{
    ClockAckMsg, ClockMsg, FleetEventMsg, Header, PeerStateMsg, ReadyMsg, RejoinMsg,
    VirtualPointMsg, COORDINATOR_ID, FLAG_END_OF_RUN,
};
use std::mem::size_of;
use std::time::{Duration, Instant};

/// How long a restarted coordinator retries for the publisher slots of its dead predecessor.
const SLOT_PATIENCE: Duration = Duration::from_secs(5);

pub fn run_coordinator(args: &RoleArgs) -> Result<(), ProcessError> {
    let config = read_run_config(&args.run_dir)?;
    let plan = MissionPlan::from_config(&config).map_err(crate::engine::run::RunError::from)?;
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
    let mut clock = endpoint.subscriber::<ClockMsg>(CLOCK, channels.sole_publisher())?;
    let mut fleet = endpoint.subscriber::<FleetEventMsg>(FLEET, channels.fleet_events())?;
    let mut ack = sole_publisher::<ClockAckMsg>(&endpoint, CLOCK_ACK, &channels)?;
    let mut ready = endpoint.publisher::<ReadyMsg>(READY, channels.many_to_one())?;
    let mut rejoin = match args.restarted {
        true => Some(endpoint.publisher::<RejoinMsg>(REJOIN, channels.many_to_one())?),
        false => None,
    };
    let mut vp: Vec<Sender<VirtualPointMsg>> = (0..plan.vehicles as u32)
        .map(|i| sole_publisher(&endpoint, &Channels::vp(i), &channels))
        .collect::<Result<_, _>>()?;
    // Tight virtual structure: every vehicle's position report.
    let mut reports = match coordinator.listens_to_peers() {
        true => (0..plan.vehicles as u32)
            .map(|i| endpoint.subscriber::<PeerStateMsg>(&Channels::peer(i), channels.fan_out()))
            .collect::<Result<Vec<_>, _>>()?,
        false => Vec::new(),
    };
    let mut network = UpdateNetwork::new(
        config
            .faults
            .update_faults(config.control.dt_s, config.scenario.seed),
    );
    let mut inbox = CoordinatorInbox::default();
    let mut plant = Liveness::new(&endpoint, "plant", 0);
    let mut sent = Ledger::default();
    let mut latency = LatencyRecorder::default();
    let mut live = crate::live::snapshot::LiveWriter::new(&args.run_dir, "coordinator");
    let mut updates = Vec::new();
    let mut started = false;
    let mut resend = args.restarted;
    let mut seq = 0;
    'run: loop {
        if !started {
            let header = Header::new(COORDINATOR_ID, seq, 0);
            match rejoin.as_mut() {
                Some(tx) => tx.send(&RejoinMsg {
                    header,
                    id: COORDINATOR_ID,
                    pid: std::process::id(),
                })?,
                None => ready.send(&ReadyMsg {
                    header,
                    id: COORDINATOR_ID,
                    _reserved: 0,
                })?,
            };
        }
        // Only the plant publishes the clock: a dead notifier there is the plant's death.
        match plant.wait_on(&endpoint, &clock, "the coordinator")? {
            Heard::Terminated => break,
            Heard::Nothing => continue,
            Heard::Data => {}
        }
        while let Some(tick) = clock.try_recv()? {
            if !inbox.admit_clock(&tick) {
                continue;
            }
            started = true;
            plant.heard();
            if tick.flags & u64::from(FLAG_END_OF_RUN) != 0 {
                break 'run;
            }
            latency.record(MessageClass::Clock, tick.header.send_ns, monotonic_ns());
            sent.at(tick.t_s);
            // Reports of the last tick were published before the vehicles' commands, hence
            // before this clock; vehicle-id order matches the in-process engine.
            for rx in &mut reports {
                rx.drain(|r| {
                    latency.record(MessageClass::Coordination, r.header.send_ns, monotonic_ns());
                    coordinator.on_peer_state(&r);
                })?;
            }
            updates.clear();
            let now = tick.header.tick;
            // Fleet changes were published just before this clock.
            let mut events = Vec::new();
            fleet.drain(|m| events.push(m))?;
            for m in events {
                if let Some(event) = inbox.admit_fleet_event(&m, plan.vehicles) {
                    tracing::info!(tick = now, ?event, "fleet change");
                    coordinator.on_fleet_event(now, event, &mut updates);
                }
            }
            let next_tick = coordinator.on_clock(now, &mut updates);
            if std::mem::take(&mut resend) {
                coordinator.resend_laws(now, &mut updates);
            }
            let state = coordinator.export_state();
            if snapshots.changed(&state) {
                if let Err(e) = write_snapshot(&args.run_dir, &args.run_id, &state) {
                    tracing::error!(error = %e, "cannot save the snapshot; a restart would start afresh");
                }
            }
            for _ in &updates {
                sent.count(MessageClass::Coordination, size_of::<VirtualPointMsg>());
            }
            // Drop/delay windows: the network loses or holds some of them.
            network.pass(now, &mut updates);
            for update in &mut updates {
                update.header.send_ns = monotonic_ns();
                if let Some(tx) = vp.get_mut(update.vehicle as usize) {
                    tx.send_at(update, update.header.send_ns)?;
                }
            }
            let mut header = Header::new(COORDINATOR_ID, seq, now);
            seq += 1;
            header.send_ns = monotonic_ns();
            ack.send(&ClockAckMsg {
                header,
                updates_sent: updates.len() as u32,
                _reserved: 0,
                next_tick: next_tick.min(network.next_release()),
            })?;
            sent.count(MessageClass::Clock, size_of::<ClockAckMsg>());
            live.tick(tick.t_s, &sent);
        }
    }
    let report = ProcessReport {
        role: "coordinator".into(),
        sent,
        latency: latency.buckets(),
        assignments: coordinator.assignments().to_vec(),
        rejected_by_reason: inbox.rejected.clone(),
        ..Default::default()
    };
    report
        .write(&args.run_dir)
        .map_err(crate::engine::run::io_error(&args.run_dir))?;
    Ok(())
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
