//! The coordinator process: mission timeline, assignment and virtual-point updates over iceoryx2.
use super::report::ProcessReport;
use super::{
    read_run_config, Channels, ProcessError, RoleArgs, CLOCK, CLOCK_ACK, POLL_INTERVAL, READY,
};
use crate::core::mission::MissionPlan;
use crate::engine::ipc::{monotonic_ns, Endpoint, RunScope, Sender, WaitOutcome};
use crate::engine::run::coordinator_for;
use crate::output::latency::LatencyRecorder;
use crate::output::messages::{Ledger, MessageClass};
use crate::roles::messages::{
    ClockAckMsg, ClockMsg, Header, PeerStateMsg, ReadyMsg, VirtualPointMsg, COORDINATOR_ID,
    FLAG_END_OF_RUN,
};
use std::mem::size_of;

pub fn run_coordinator(args: &RoleArgs) -> Result<(), ProcessError> {
    let config = read_run_config(&args.run_dir)?;
    let plan = MissionPlan::from_config(&config).map_err(crate::engine::run::RunError::from)?;
    let mut coordinator = coordinator_for(&config, &plan);
    let scope = RunScope::new(&args.run_id)?;
    let endpoint = Endpoint::with_wait_mode(&scope, "coordinator", args.wait)?;
    let channels = Channels {
        vehicles: plan.vehicles,
    };
    let mut clock = endpoint.subscriber::<ClockMsg>(CLOCK, channels.one_to_one())?;
    let mut ack = endpoint.publisher::<ClockAckMsg>(CLOCK_ACK, channels.one_to_one())?;
    let mut ready = endpoint.publisher::<ReadyMsg>(READY, channels.many_to_one())?;
    let mut vp: Vec<Sender<VirtualPointMsg>> = (0..plan.vehicles as u32)
        .map(|i| endpoint.publisher(&Channels::vp(i), channels.one_to_one()))
        .collect::<Result<_, _>>()?;
    // Tight virtual structure: every vehicle's position report.
    let mut reports = match coordinator.listens_to_peers() {
        true => (0..plan.vehicles as u32)
            .map(|i| endpoint.subscriber::<PeerStateMsg>(&Channels::peer(i), channels.fan_out()))
            .collect::<Result<Vec<_>, _>>()?,
        false => Vec::new(),
    };
    let mut sent = Ledger::default();
    let mut latency = LatencyRecorder::default();
    let mut updates = Vec::new();
    let mut started = false;
    let mut seq = 0;
    'run: loop {
        if !started {
            ready.send(&ReadyMsg {
                header: Header::new(COORDINATOR_ID, seq, 0),
                id: COORDINATOR_ID,
                _reserved: 0,
            })?;
        }
        match endpoint.wait_any(&[&clock], POLL_INTERVAL)? {
            WaitOutcome::Terminated => break,
            WaitOutcome::Timeout => continue,
            WaitOutcome::Ready(_) => {}
        }
        while let Some(tick) = clock.try_recv()? {
            started = true;
            if tick.flags & u64::from(FLAG_END_OF_RUN) != 0 {
                break 'run;
            }
            latency.record(MessageClass::Clock, tick.header.send_ns, monotonic_ns());
            // Reports of the last tick were published before the vehicles' commands, hence
            // before this clock; vehicle-id order matches the in-process engine.
            for rx in &mut reports {
                rx.drain(|r| {
                    latency.record(MessageClass::Coordination, r.header.send_ns, monotonic_ns());
                    coordinator.on_peer_state(&r);
                })?;
            }
            updates.clear();
            let next_tick = coordinator.on_clock(tick.header.tick, &mut updates);
            for update in &mut updates {
                update.header.send_ns = monotonic_ns();
                if let Some(tx) = vp.get_mut(update.vehicle as usize) {
                    tx.send(update)?;
                    sent.count(MessageClass::Coordination, size_of::<VirtualPointMsg>());
                }
            }
            let mut header = Header::new(COORDINATOR_ID, seq, tick.header.tick);
            seq += 1;
            header.send_ns = monotonic_ns();
            ack.send(&ClockAckMsg {
                header,
                updates_sent: updates.len() as u32,
                _reserved: 0,
                next_tick,
            })?;
            sent.count(MessageClass::Clock, size_of::<ClockAckMsg>());
        }
    }
    let report = ProcessReport {
        role: "coordinator".into(),
        sent,
        latency: latency.buckets(),
        assignments: coordinator.assignments().to_vec(),
        ..Default::default()
    };
    report
        .write(&args.run_dir)
        .map_err(crate::engine::run::io_error(&args.run_dir))?;
    Ok(())
}
