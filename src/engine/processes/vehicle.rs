//! A vehicle process: one UAV-BS's onboard controller over iceoryx2.
use super::report::ProcessReport;
use super::{read_run_config, Channels, ProcessError, RoleArgs, CMD, POLL_INTERVAL, READY};
use crate::core::mission::MissionPlan;
use crate::engine::ipc::{monotonic_ns, Endpoint, RunScope, WaitOutcome};
use crate::output::latency::LatencyRecorder;
use crate::output::messages::{Ledger, MessageClass};
use crate::roles::messages::{
    CommandMsg, Header, ReadyMsg, StateMsg, VirtualPointMsg, FLAG_END_OF_RUN,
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
    let endpoint = Endpoint::with_wait_mode(&scope, &format!("vehicle-{id}"), args.wait)?;
    let channels = Channels {
        vehicles: plan.vehicles,
    };
    let mut states =
        endpoint.subscriber::<StateMsg>(&Channels::state(id), channels.one_to_one())?;
    let mut updates =
        endpoint.subscriber::<VirtualPointMsg>(&Channels::vp(id), channels.one_to_one())?;
    let mut commands = endpoint.publisher::<CommandMsg>(CMD, channels.many_to_one())?;
    let mut ready = endpoint.publisher::<ReadyMsg>(READY, channels.many_to_one())?;
    let mut sent = Ledger::default();
    let mut latency = LatencyRecorder::default();
    let mut started = false;
    let mut ready_seq = 0;
    'run: loop {
        if !started {
            ready.send(&ReadyMsg {
                header: Header::new(id, ready_seq, 0),
                id,
                _reserved: 0,
            })?;
            ready_seq += 1;
        }
        match endpoint.wait_any(&[&states], POLL_INTERVAL)? {
            WaitOutcome::Terminated => {
                tracing::info!(vehicle = id, "termination requested");
                break;
            }
            WaitOutcome::Timeout => continue,
            WaitOutcome::Ready(_) => {}
        }
        while let Some(state) = states.try_recv()? {
            started = true;
            if state.flags & FLAG_END_OF_RUN != 0 {
                break 'run;
            }
            latency.record(
                MessageClass::SensorActuator,
                state.header.send_ns,
                monotonic_ns(),
            );
            // Every update for this tick was published before the plant sent this state, so
            // draining now applies exactly the updates the in-process engine applies.
            updates.drain(|u| {
                latency.record(MessageClass::Coordination, u.header.send_ns, monotonic_ns());
                vehicle.on_virtual_point(&u);
            })?;
            let mut cmd = vehicle.on_state(&state);
            cmd.header.send_ns = monotonic_ns();
            commands.send(&cmd)?;
            sent.count(MessageClass::SensorActuator, size_of::<CommandMsg>());
        }
    }
    let report = ProcessReport {
        role: format!("vehicle-{id}"),
        sent,
        latency: latency.buckets(),
        rejected_updates: vehicle.rejected_updates,
        ..Default::default()
    };
    report
        .write(&args.run_dir)
        .map_err(crate::engine::run::io_error(&args.run_dir))?;
    Ok(())
}
