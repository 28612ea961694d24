//! The plant process: simulated time and the airframes over iceoryx2. It drives the lockstep
//! protocol of [`crate::roles::lockstep`] through [`IpcPlantLink`].
use super::report::ProcessReport;
use super::{
    read_run_config, Channels, ProcessError, RoleArgs, TimeMode, CLOCK, CLOCK_ACK, CMD,
    PEER_TIMEOUT, READY,
};
use crate::engine::ipc::{monotonic_ns, Endpoint, Receiver, RunScope, Sender, WaitOutcome};
use crate::engine::run::{assemble_summary, epsilon_of, io_error, Fleet, RunFigures};
use crate::output::latency::LatencyRecorder;
use crate::output::messages::{Ledger, MessageClass};
use crate::output::run_dir::Recorder;
use crate::output::summary::Rejected;
use crate::roles::lockstep::{run_lockstep, PlantLink};
use crate::roles::messages::{
    ClockAckMsg, ClockMsg, CommandMsg, Header, ReadyMsg, StateMsg, COORDINATOR_ID, FLAG_END_OF_RUN,
    PLANT_ID,
};
use crate::roles::plant::Plant;
use std::mem::size_of;
use std::time::{Duration, Instant};

/// The plant's ports and what it measures on them.
pub struct IpcPlantLink {
    endpoint: Endpoint,
    clock: Sender<ClockMsg>,
    ack: Receiver<ClockAckMsg>,
    states: Vec<Sender<StateMsg>>,
    commands: Receiver<CommandMsg>,
    mode: TimeMode,
    /// Wall-clock start of the current tick (realtime pacing).
    run_started: Instant,
    tick_deadline: Option<Instant>,
    tick_len: f64,
    pub sent: Ledger,
    pub latency: LatencyRecorder,
    pub deadline_misses: u64,
}

impl IpcPlantLink {
    fn deadline_or(&self, patience: Duration) -> Instant {
        self.tick_deadline
            .unwrap_or_else(|| Instant::now() + patience)
    }

    /// Waits for `rx` to have data; false when the deadline passed.
    fn wait_for<T: iceoryx2::prelude::ZeroCopySend + Copy + std::fmt::Debug + 'static>(
        endpoint: &Endpoint,
        rx: &Receiver<T>,
        deadline: Instant,
    ) -> Result<bool, ProcessError> {
        let left = deadline.saturating_duration_since(Instant::now());
        match endpoint.wait_any(&[rx], left)? {
            WaitOutcome::Ready(_) => Ok(true),
            WaitOutcome::Timeout => Ok(false),
            WaitOutcome::Terminated => Err(ProcessError::Peer("termination requested".into())),
        }
    }
}

impl PlantLink for IpcPlantLink {
    type Error = ProcessError;

    fn begin_tick(&mut self, _tick: u64, t_s: f64) {
        if let TimeMode::Realtime { speed } = self.mode {
            let start = self.run_started + Duration::from_secs_f64(t_s / speed);
            if let Some(wait) = start.checked_duration_since(Instant::now()) {
                std::thread::sleep(wait);
            }
            self.tick_deadline = Some(start + Duration::from_secs_f64(self.tick_len / speed));
        }
    }

    fn sync_coordinator(&mut self, clock: &ClockMsg) -> Result<u64, ProcessError> {
        let mut msg = *clock;
        msg.header.send_ns = monotonic_ns();
        self.clock.send(&msg)?;
        self.sent.count(MessageClass::Clock, size_of::<ClockMsg>());
        let deadline = self.deadline_or(PEER_TIMEOUT);
        loop {
            while let Some(ack) = self.ack.try_recv()? {
                self.latency
                    .record(MessageClass::Clock, ack.header.send_ns, monotonic_ns());
                if ack.header.tick == clock.header.tick {
                    return Ok(ack.next_tick);
                }
            }
            if !Self::wait_for(&self.endpoint, &self.ack, deadline)? {
                if self.tick_deadline.is_some() {
                    // Late: ask again at the next tick.
                    self.deadline_misses += 1;
                    return Ok(clock.header.tick + 1);
                }
                return Err(ProcessError::Peer(format!(
                    "the coordinator did not acknowledge tick {} within {} s (is it running with --run-id {}?)",
                    clock.header.tick,
                    PEER_TIMEOUT.as_secs(),
                    self.endpoint.scope().run_id()
                )));
            }
        }
    }

    fn send_state(&mut self, state: &StateMsg) -> Result<(), ProcessError> {
        let mut msg = *state;
        msg.header.send_ns = monotonic_ns();
        self.states[state.vehicle as usize].send(&msg)?;
        self.sent
            .count(MessageClass::SensorActuator, size_of::<StateMsg>());
        Ok(())
    }

    fn collect_commands(&mut self, plant: &mut Plant) -> Result<(), ProcessError> {
        let deadline = self.deadline_or(PEER_TIMEOUT);
        let mut missing = plant.vehicles();
        while missing > 0 {
            while let Some(cmd) = self.commands.try_recv()? {
                self.latency.record(
                    MessageClass::SensorActuator,
                    cmd.header.send_ns,
                    monotonic_ns(),
                );
                let index = cmd.vehicle as usize;
                let fresh = index < plant.vehicles() && !plant.has_command(index);
                if plant.actuate(&cmd) && fresh {
                    missing -= 1;
                }
            }
            if missing > 0 && !Self::wait_for(&self.endpoint, &self.commands, deadline)? {
                if self.tick_deadline.is_some() {
                    // Realtime: the plant holds the last command of every late vehicle.
                    self.deadline_misses += missing as u64;
                    return Ok(());
                }
                return Err(ProcessError::Peer(format!(
                    "{missing} vehicle(s) did not answer tick {} within {} s",
                    plant.tick(),
                    PEER_TIMEOUT.as_secs()
                )));
            }
        }
        Ok(())
    }
}

pub fn run_plant(args: &RoleArgs, mode: TimeMode) -> Result<(), ProcessError> {
    let config = read_run_config(&args.run_dir)?;
    let Fleet {
        plan, mut plant, ..
    } = Fleet::build(&config).map_err(crate::engine::run::RunError::from)?;
    let scope = RunScope::new(&args.run_id)?;
    let endpoint = Endpoint::with_wait_mode(&scope, "plant", args.wait)?;
    let channels = Channels {
        vehicles: plan.vehicles,
    };
    let mut ready = endpoint.subscriber::<ReadyMsg>(READY, channels.many_to_one())?;
    let clock = endpoint.publisher::<ClockMsg>(CLOCK, channels.one_to_one())?;
    let ack = endpoint.subscriber::<ClockAckMsg>(CLOCK_ACK, channels.one_to_one())?;
    let commands = endpoint.subscriber::<CommandMsg>(CMD, channels.many_to_one())?;
    let states = (0..plan.vehicles as u32)
        .map(|i| endpoint.publisher(&Channels::state(i), channels.one_to_one()))
        .collect::<Result<Vec<_>, _>>()?;
    wait_for_peers(&endpoint, &mut ready, plan.vehicles)?;
    let mut recorder =
        Recorder::create(&args.run_dir, epsilon_of(&config)).map_err(io_error(&args.run_dir))?;
    let mut link = IpcPlantLink {
        endpoint,
        clock,
        ack,
        states,
        commands,
        mode,
        run_started: Instant::now(),
        tick_deadline: None,
        tick_len: plan.dt_s,
        sent: Ledger::default(),
        latency: LatencyRecorder::default(),
        deadline_misses: 0,
    };
    let started = Instant::now();
    let outcome = run_lockstep(&mut plant, &mut link, &mut recorder, plan.ticks, |_| true);
    let completed = outcome.is_ok();
    if let Err(e) = &outcome {
        tracing::error!(error = %e, "the run stopped early");
    }
    end_run(&mut link, &plant)?;
    let summary = assemble_summary(
        &config,
        &plan,
        RunFigures {
            engine: "ipc",
            mode: mode.name(),
            wall_time_s: started.elapsed().as_secs_f64(),
            completed,
            recorder: &recorder,
            assignments: Vec::new(),
            energy_j: plant.energy_j.clone(),
            distance_m: plant.distance_m.clone(),
            ledger: &link.sent,
            latency_ns: None,
            rejected: Rejected {
                commands: plant.rejected_commands,
                virtual_point_updates: 0,
            },
        },
    );
    let report = ProcessReport {
        role: "plant".into(),
        sent: link.sent.clone(),
        latency: link.latency.buckets(),
        deadline_misses: link.deadline_misses,
        summary: Some(summary),
        ..Default::default()
    };
    report
        .write(&args.run_dir)
        .map_err(io_error(&args.run_dir))?;
    outcome.map_err(|e| ProcessError::Peer(e.to_string()))
}

/// Collects one ready message from the coordinator and from every vehicle.
fn wait_for_peers(
    endpoint: &Endpoint,
    ready: &mut Receiver<ReadyMsg>,
    vehicles: usize,
) -> Result<(), ProcessError> {
    let mut vehicle_ready = vec![false; vehicles];
    let mut coordinator_ready = false;
    let deadline = Instant::now() + PEER_TIMEOUT;
    while !(coordinator_ready && vehicle_ready.iter().all(|r| *r)) {
        let left = deadline.saturating_duration_since(Instant::now());
        match endpoint.wait_any(&[&*ready], left)? {
            WaitOutcome::Terminated => {
                return Err(ProcessError::Peer(
                    "termination requested before the run started".into(),
                ))
            }
            WaitOutcome::Timeout => {
                let missing: Vec<usize> = (0..vehicles).filter(|&i| !vehicle_ready[i]).collect();
                return Err(ProcessError::Peer(format!(
                    "peers did not start within {} s: coordinator {}, vehicles missing {:?}",
                    PEER_TIMEOUT.as_secs(),
                    if coordinator_ready {
                        "ready"
                    } else {
                        "missing"
                    },
                    missing
                )));
            }
            WaitOutcome::Ready(_) => {}
        }
        ready.drain(|m| {
            if m.id == COORDINATOR_ID {
                coordinator_ready = true;
            } else if let Some(r) = vehicle_ready.get_mut(m.id as usize) {
                *r = true;
            }
        })?;
    }
    Ok(())
}

/// Tells every process that the run is over.
fn end_run(link: &mut IpcPlantLink, plant: &Plant) -> Result<(), ProcessError> {
    let tick = plant.tick();
    let end = ClockMsg {
        header: Header::new(PLANT_ID, tick, tick),
        t_s: plant.t_s(),
        flags: u64::from(FLAG_END_OF_RUN),
    };
    link.clock.send(&end)?;
    for (i, tx) in link.states.iter_mut().enumerate() {
        let mut last = StateMsg {
            header: Header::new(PLANT_ID, tick, tick),
            vehicle: i as u32,
            flags: FLAG_END_OF_RUN,
            t_s: plant.t_s(),
            x_m: 0.0,
            y_m: 0.0,
            z_m: 0.0,
            heading_rad: 0.0,
            airspeed_mps: 0.0,
            ground_vx_mps: 0.0,
            ground_vy_mps: 0.0,
        };
        last.header.send_ns = monotonic_ns();
        tx.send(&last)?;
    }
    Ok(())
}
