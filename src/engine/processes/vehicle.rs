//! A vehicle process: one UAV-BS's onboard controller over iceoryx2.
use super::reference::hold_until_told;
use super::report::ProcessReport;
use super::{
    read_run_config, Channels, Heard, Liveness, ProcessError, RoleArgs, CMD, READY, REJOIN,
};
use crate::core::mission::MissionPlan;
use crate::engine::ipc::{monotonic_ns, Endpoint, RunScope};
use crate::output::latency::LatencyRecorder;
use crate::output::messages::{Ledger, MessageClass};
use crate::roles::failsafe::Inbox;
use crate::roles::messages::{
    CommandMsg, Header, PeerStateMsg, ReadyMsg, RejoinMsg, StateMsg, VirtualPointMsg,
    FLAG_END_OF_RUN,
};
use crate::roles::vehicle::{Vehicle, VehicleSettings};
use std::mem::size_of;

pub fn run_vehicle(args: &RoleArgs, id: u32) -> Result<(), ProcessError> {
    let config = read_run_config(&args.run_dir)?;
    let plan = MissionPlan::from_config(&config).map_err(crate::engine::run::RunError::from)?;
    if id as usize >= plan.vehicles {
        return Err(ProcessError::Config(
            crate::core::config::ConfigError::Syntax {
                source_name: "--id".into(),
                message: format!(
                    "vehicle id {id} is out of range: this fleet has vehicles 0..{}",
                    plan.vehicles
                ),
            },
        ));
    }
    let mut vehicle = Vehicle::new(id, VehicleSettings::from_config(&plan, &config));
    let scope = RunScope::new(&args.run_id)?;
    let opening = std::time::Instant::now();
    let endpoint = Endpoint::with_wait_mode(&scope, &format!("vehicle-{id}"), args.wait)?;
    let channels = Channels {
        vehicles: plan.vehicles,
    };
    let mut states =
        endpoint.subscriber::<StateMsg>(&Channels::state(id), channels.sole_publisher())?;
    let mut updates =
        endpoint.subscriber::<VirtualPointMsg>(&Channels::vp(id), channels.sole_publisher())?;
    // A restarted vehicle asks the plant to take its airframe back.
    let mut rejoin = match args.restarted {
        true => Some(endpoint.publisher::<RejoinMsg>(REJOIN, channels.many_to_one())?),
        false => None,
    };
    let mut inbox = Inbox::new(id);
    // The coordinator is watcher 0.
    let mut plant = Liveness::new(&endpoint, "plant", id as usize + 1);
    let mut commands = endpoint.publisher::<CommandMsg>(CMD, channels.many_to_one())?;
    let mut ready = endpoint.publisher::<ReadyMsg>(READY, channels.many_to_one())?;
    // Baseline strategies: this vehicle's own state to its peers, and its neighbours' states.
    let mut peer_out = match config.strategy.broadcasts(id) {
        true => Some(endpoint.publisher::<PeerStateMsg>(&Channels::peer(id), channels.fan_out())?),
        false => None,
    };
    let mut peers_in = vehicle
        .neighbours()
        .map(|j| endpoint.subscriber::<PeerStateMsg>(&Channels::peer(j), channels.fan_out()))
        .collect::<Result<Vec<_>, _>>()?;
    tracing::debug!(
        ms = opening.elapsed().as_secs_f64() * 1e3,
        "node and channels open"
    );
    let mut sent = Ledger::default();
    let mut latency = LatencyRecorder::default();
    let mut live = crate::live::snapshot::LiveWriter::new(&args.run_dir, &format!("vehicle-{id}"));
    let mut started = false;
    let mut ready_seq = 0;
    'run: loop {
        if !started {
            let header = Header::new(id, ready_seq, 0);
            match rejoin.as_mut() {
                Some(tx) => tx.send(&RejoinMsg {
                    header,
                    id,
                    pid: std::process::id(),
                })?,
                None => ready.send(&ReadyMsg {
                    header,
                    id,
                    _reserved: 0,
                })?,
            };
            ready_seq += 1;
        }
        // Only the plant publishes states: a dead notifier there is the plant's death.
        match plant.wait_on(&endpoint, &states, &format!("vehicle {id}"))? {
            Heard::Terminated => {
                tracing::info!(vehicle = id, "termination requested");
                break;
            }
            Heard::Nothing => continue,
            Heard::Data => {}
        }
        while let Some(state) = states.try_recv()? {
            if !inbox.admit_state(&state) {
                continue;
            }
            started = true;
            plant.heard();
            if state.flags & FLAG_END_OF_RUN != 0 {
                break 'run;
            }
            latency.record(
                MessageClass::SensorActuator,
                state.header.send_ns,
                monotonic_ns(),
            );
            sent.at(state.t_s);
            // Every update for this tick was published before the plant sent this state, so
            // draining now applies exactly the updates the in-process engine applies.
            updates.drain(|u| {
                latency.record(MessageClass::Coordination, u.header.send_ns, monotonic_ns());
                if inbox.admit_update(&u) {
                    vehicle.on_virtual_point(&u);
                }
            })?;
            // Neighbours published before their commands of the last tick, so they are all here;
            // draining in neighbour-id order matches the in-process engine's order.
            for rx in &mut peers_in {
                rx.drain(|p| {
                    latency.record(MessageClass::Coordination, p.header.send_ns, monotonic_ns());
                    vehicle.on_peer_state(&p);
                })?;
            }
            if args.restarted {
                // Until the coordinator gives it a slot, circle where it is.
                hold_until_told(&mut vehicle, &state, &config);
            }
            let mut cmd = vehicle.on_state(&state);
            if let (Some(tx), Some(mut peer)) = (peer_out.as_mut(), vehicle.take_peer_state()) {
                peer.header.send_ns = monotonic_ns();
                let reached = tx.send(&peer)?;
                for _ in 0..reached {
                    sent.count(MessageClass::Coordination, size_of::<PeerStateMsg>());
                }
            }
            cmd.header.send_ns = monotonic_ns();
            commands.send_at(&cmd, cmd.header.send_ns)?;
            sent.count(MessageClass::SensorActuator, size_of::<CommandMsg>());
            live.tick(state.t_s, &sent);
        }
    }
    let missed_wakeups = states.stats().missed_wakeups;
    if missed_wakeups > 0 {
        tracing::info!(missed_wakeups, "wake-ups lost by iceoryx2 and recovered");
    }
    let report = ProcessReport {
        role: format!("vehicle-{id}"),
        sent,
        latency: latency.buckets(),
        rejected_updates: vehicle.rejected_updates + inbox.rejected.total(),
        rejected_by_reason: inbox.rejected.clone(),
        ..Default::default()
    };
    report
        .write(&args.run_dir)
        .map_err(crate::engine::run::io_error(&args.run_dir))?;
    Ok(())
}
