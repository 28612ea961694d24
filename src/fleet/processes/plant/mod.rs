//! The plant process: simulated time and the airframes over iceoryx2. It drives the lockstep
//! protocol of [`crate::roles::lockstep`] through [`IpcPlantLink`], and owns the fleet's fault
//! handling: it notices dead vehicles (a command overdue by [`POLL_INTERVAL`], then a node
//! scan), flies their failsafe, takes restarted processes back, skips the coordinator while it
//! is down, and asks the launcher to carry out the scheduled kills and restarts.
mod link;

use crate::core::config::Config;
use crate::core::mission::MissionPlan;
use crate::engine::accounting::latency::LatencyRecorder;
use crate::engine::accounting::messages::Ledger;
use crate::engine::faults::FaultDriver;
use crate::engine::inproc_faults::WithFaultLog;
use crate::engine::ipc::{monotonic_ns, Endpoint, Receiver, RunScope, WaitOutcome};
use crate::fleet::processes::report::ProcessReport;
use crate::fleet::processes::{
    read_run_config, Channels, ProcessError, RoleArgs, StartedProcesses, TimeMode, CLOCK,
    CLOCK_ACK, CMD_WAKE, CONTROL, CONTROL_DONE, FLEET, PEER_TIMEOUT, POLL_INTERVAL, READY, REJOIN,
};
use crate::fleet::run::{assemble_summary, io_error, write_summary, RunError, RunFigures};
use crate::live::snapshot::LiveWriter;
use crate::output::run_dir::Recorder;
use crate::output::summary::Rejected;
use crate::output::summary::Summary;
use crate::roles::inbox::Rejections;
use crate::roles::lockstep::{run_lockstep, LockstepError, PlantLink, TickSink};
use crate::roles::messages::{
    ClockAckMsg, ClockMsg, CommandMsg, ControlMsg, FleetEventMsg, Header, ReadyMsg, RejoinMsg,
    StateMsg, COORDINATOR_ID, FLAG_END_OF_RUN, PLANT_ID,
};
use crate::roles::plant::Plant;
use crate::roles::setup::configure_plant;
use crate::roles::setup::{epsilon_of, Fleet};
use crate::roles::vehicle::VehicleSettings;
use link::IpcPlantLink;
use std::cell::RefCell;
use std::path::PathBuf;
use std::rc::Rc;
use std::time::Instant;

/// Why the flight stopped early: the link to the other processes or the recorder failed.
type FlightError =
    LockstepError<<IpcPlantLink as PlantLink>::Error, <WithFaultLog<Recorder> as TickSink>::Error>;

/// The plant process: the plant role, its link to the other processes and the run
/// directory's recorder.
struct PlantProcess {
    config: Config,
    plan: MissionPlan,
    mode: TimeMode,
    plant: Plant,
    link: IpcPlantLink,
    /// The recorder, feeding the fault log as well.
    sink: WithFaultLog<Recorder>,
    started: Instant,
    run_dir: PathBuf,
}

/// Runs the plant of the fleet in `args.run_dir`: waits for every peer, flies the mission in
/// `mode` and writes telemetry, the fault log and its report.
///
/// `started`: the processes the launcher started (None for roles started by hand, whose node
/// names are then trusted).
pub fn run_plant(
    args: &RoleArgs,
    mode: TimeMode,
    started: Option<StartedProcesses>,
) -> Result<(), ProcessError> {
    let mut process = PlantProcess::open(args, mode, started)?;
    let outcome = process.fly();
    process.finish(outcome)
}

impl PlantProcess {
    /// Builds the plant from the run's configuration, opens its channels, waits until the
    /// coordinator and every vehicle are ready, and writes a first summary.json (`completed:
    /// false`), so that a run cut short at any moment leaves a summary that says so.
    fn open(
        args: &RoleArgs,
        mode: TimeMode,
        started: Option<StartedProcesses>,
    ) -> Result<PlantProcess, ProcessError> {
        let config = read_run_config(&args.run_dir)?;
        let Fleet {
            plan, mut plant, ..
        } = Fleet::build(&config).map_err(RunError::from)?;
        if let Some(started) = &started {
            if started.vehicles.len() != plan.vehicles {
                return Err(ProcessError::Config(crate::core::config::ConfigError::Syntax {
                    source_name: "--fleet-pids".into(),
                    message: format!(
                        "{} vehicle pids for a fleet of {} vehicles: give the coordinator's pid, then one per vehicle",
                        started.vehicles.len(),
                        plan.vehicles
                    ),
                }));
            }
        }
        let settings = VehicleSettings::from_config(&plan, &config);
        configure_plant(&mut plant, &config, &settings);
        let scope = RunScope::new(&args.run_id)?;
        let opening = Instant::now();
        let endpoint = Endpoint::with_wait_mode(&scope, "plant", args.wait)?;
        let channels = Channels {
            vehicles: plan.vehicles,
        };
        let mut ready = endpoint.subscriber::<ReadyMsg>(READY, channels.many_to_one())?;
        let clock = endpoint.publisher::<ClockMsg>(CLOCK, channels.sole_publisher())?;
        let ack = endpoint.subscriber::<ClockAckMsg>(CLOCK_ACK, channels.sole_publisher())?;
        let lanes: Vec<String> = (0..plan.vehicles as u32).map(Channels::cmd).collect();
        let commands = endpoint.fan_in::<CommandMsg>(
            &lanes,
            channels.sole_publisher(),
            CMD_WAKE,
            channels.cmd_wake(),
        )?;
        let states = (0..plan.vehicles as u32)
            .map(|i| endpoint.publisher(&Channels::state(i), channels.sole_publisher()))
            .collect::<Result<Vec<_>, _>>()?;
        let rejoin = endpoint.subscriber::<RejoinMsg>(REJOIN, channels.many_to_one())?;
        let fleet = endpoint.publisher::<FleetEventMsg>(FLEET, channels.fleet_events())?;
        let control = endpoint.publisher::<ControlMsg>(CONTROL, Channels::control())?;
        let control_done =
            endpoint.subscriber::<ControlMsg>(CONTROL_DONE, Channels::control_reports())?;
        let opened_ms = opening.elapsed().as_secs_f64() * 1e3;
        let dead_at_start = wait_for_peers(&endpoint, &mut ready, plan.vehicles, started.as_ref())?;
        // Start-up cost at scale is a figure users ask for (bench fleet prints the tick rate only).
        tracing::info!(
            vehicles = plan.vehicles,
            channels_open_ms = opened_ms,
            all_ready_ms = opening.elapsed().as_secs_f64() * 1e3,
            "every peer is ready"
        );
        // The configured thinning bounds the disk a run takes (core::config::limits).
        let recorder = Recorder::with_output(&args.run_dir, epsilon_of(&config), config.output)
            .map_err(io_error(&args.run_dir))?;
        let driver = Rc::new(RefCell::new(FaultDriver::new(&config, plan.vehicles)));
        for &v in &dead_at_start {
            // Lost before tick 0: the coordinator hears of it at the first sync, as of a death
            // in flight.
            driver.borrow_mut().lose(
                &mut plant,
                v,
                Some(monotonic_ns()),
                "its process ended before the run started",
            );
        }
        let link = IpcPlantLink {
            endpoint,
            clock,
            ack,
            states,
            commands,
            ready,
            rejoin,
            fleet,
            control,
            control_done,
            mode,
            run_started: Instant::now(),
            tick_deadline: None,
            tick_len: plan.dt_s,
            tick: 0,
            t_s: 0.0,
            sent: Ledger::default(),
            latency: LatencyRecorder::default(),
            live: LiveWriter::new(&args.run_dir, "plant"),
            deadline_misses: 0,
            driver: driver.clone(),
            rejected: Rejections::default(),
            run_dir: args.run_dir.clone(),
            events: crate::output::messages::EventJournal::new(
                args.run_dir.join(crate::output::run_dir::EVENTS_JSONL),
            ),
            last_scan: None,
            vehicle_pid: started
                .as_ref()
                .map_or_else(|| vec![0; plan.vehicles], |s| s.vehicles.clone()),
            coordinator_pid: started.as_ref().map_or(0, |s| s.coordinator),
            launched: started.is_some(),
            restarts: Vec::new(),
            rejoined_later: Vec::new(),
            fleet_seq: 0,
            control_seq: 0,
            failure: None,
            last_announcements: None,
            last_answer: vec![Instant::now(); plan.vehicles],
            hung: Vec::new(),
        };
        let process = PlantProcess {
            config,
            plan,
            mode,
            plant,
            link,
            sink: WithFaultLog {
                sink: recorder,
                driver,
            },
            started: Instant::now(),
            run_dir: args.run_dir.clone(),
        };
        write_summary(&process.run_dir, &process.summary(false))?;
        Ok(process)
    }

    /// Flies every tick of the mission (the lockstep loop of `crate::roles::lockstep`).
    fn fly(&mut self) -> Result<(), FlightError> {
        run_lockstep(
            &mut self.plant,
            &mut self.link,
            &mut self.sink,
            self.plan.ticks,
            |_| true,
        )
    }

    /// The summary of what has been flown so far.
    fn summary(&self, completed: bool) -> Summary {
        let mut summary = assemble_summary(
            &self.config,
            &self.plan,
            RunFigures {
                engine: "ipc",
                mode: self.mode.name(),
                wall_time_s: self.started.elapsed().as_secs_f64(),
                completed,
                recorder: &self.sink.sink,
                assignments: Vec::new(),
                energy_j: self.plant.energy_j.clone(),
                distance_m: self.plant.distance_m.clone(),
                ledger: &self.link.sent,
                message_log: None,
                latency_ns: None,
                rejected: Rejected {
                    commands: self.plant.rejected_commands,
                    virtual_point_updates: 0,
                },
                // The processes that offer coordination messages count them; the launcher merges.
                links: None,
            },
        );
        summary.faults = self.link.driver.borrow().log.records().to_vec();
        summary
    }

    /// Tells every process the run is over and writes the fault log and the plant's report
    /// (with its summary, which the launcher merges); returns the flight's outcome.
    fn finish(mut self, outcome: Result<(), FlightError>) -> Result<(), ProcessError> {
        let completed = outcome.is_ok();
        if let Err(e) = &outcome {
            tracing::error!(error = %e, "the run stopped early");
        }
        end_run(&mut self.link, &self.plant)?;
        let missed_wakeups =
            self.link.commands.stats().missed_wakeups + self.link.ack.stats().missed_wakeups;
        if missed_wakeups > 0 {
            // Each cost one ANSWER_SLICE; a count that grows with the run would show a regression.
            tracing::info!(missed_wakeups, "wake-ups lost by iceoryx2 and recovered");
        }
        self.link.save_faults();
        let summary = self.summary(completed);
        let mut rejected_by_reason = self.plant.rejections().clone();
        rejected_by_reason.merge(&self.link.rejected);
        let report = ProcessReport {
            role: "plant".into(),
            sent: self.link.sent.clone(),
            latency: self.link.latency.buckets(),
            deadline_misses: self.link.deadline_misses,
            rejected_by_reason,
            summary: Some(summary),
            ..Default::default()
        };
        report
            .write(&self.run_dir)
            .map_err(io_error(&self.run_dir))?;
        outcome.map_err(|e| ProcessError::Peer(e.to_string()))
    }
}

/// Whether process `pid` has ended (gone, or a zombie its parent has not reaped yet).
fn process_ended(pid: u32) -> bool {
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        // The state follows the parenthesised command name, which may itself hold ") ".
        Ok(stat) => stat
            .rsplit_once(") ")
            .is_some_and(|(_, rest)| rest.starts_with('Z') || rest.starts_with('X')),
        Err(_) => true,
    }
}

/// Collects one ready message from the coordinator and from every vehicle. With a launcher
/// (`started`), a vehicle whose process ends before it is ready is not waited for: it is
/// returned, and the run flies without it (a coordinator that ends first fails the run at once).
fn wait_for_peers(
    endpoint: &Endpoint,
    ready: &mut Receiver<ReadyMsg>,
    vehicles: usize,
    started: Option<&StartedProcesses>,
) -> Result<Vec<usize>, ProcessError> {
    let mut vehicle_ready = vec![false; vehicles];
    let mut dead = vec![false; vehicles];
    let mut coordinator_ready = false;
    let deadline = Instant::now() + PEER_TIMEOUT;
    let mut last_check = Instant::now();
    let waiting = |ready: &[bool], dead: &[bool]| (0..ready.len()).any(|i| !ready[i] && !dead[i]);
    while !coordinator_ready || waiting(&vehicle_ready, &dead) {
        let left = deadline.saturating_duration_since(Instant::now());
        match endpoint.wait_any(&[&*ready], left.min(POLL_INTERVAL))? {
            WaitOutcome::Terminated => {
                return Err(ProcessError::Peer(
                    "termination requested before the run started".into(),
                ))
            }
            WaitOutcome::Timeout if left.is_zero() => {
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
            WaitOutcome::Timeout | WaitOutcome::Ready(_) => {}
        }
        ready.drain(|m| {
            if m.id == COORDINATOR_ID {
                coordinator_ready = true;
            } else if let Some(r) = vehicle_ready.get_mut(m.id as usize) {
                *r = true;
            }
        })?;
        let Some(started) = started else { continue };
        if last_check.elapsed() < POLL_INTERVAL {
            continue;
        }
        last_check = Instant::now();
        if !coordinator_ready && process_ended(started.coordinator) {
            return Err(ProcessError::Peer(format!(
                "the coordinator (pid {}) ended before the run started: see logs/coordinator.log",
                started.coordinator
            )));
        }
        for v in 0..vehicles {
            if !vehicle_ready[v] && !dead[v] && process_ended(started.vehicles[v]) {
                tracing::warn!(
                    vehicle = v,
                    pid = started.vehicles[v],
                    "a vehicle ended before the run started; the run flies without it"
                );
                dead[v] = true;
            }
        }
    }
    Ok((0..vehicles).filter(|&v| dead[v]).collect())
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
