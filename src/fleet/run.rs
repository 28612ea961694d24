//! A run in one process: the fleet built from its configuration, flown by the in-process
//! engine (with its fault schedule when it has one), and its run directory written.
use crate::core::config::{to_toml, Config};
use crate::core::link::LinksSummary;
use crate::core::mission::{MissionPlan, PlanError, PlanKind};
use crate::engine::accounting::latency::LatencySummary;
use crate::engine::accounting::message_log::MessageLog;
use crate::engine::accounting::messages::Ledger;
use crate::engine::inproc::InProcessLink;
use crate::engine::inproc_faults::{FaultyInProcessLink, WithFaultLog};
use crate::output::messages::{write_messages, EventJournal};
use crate::output::progress::RunProgress;
use crate::output::run_dir::{
    write_failure, Recorder, CONFIG_TOML, EVENTS_JSONL, MESSAGES_CSV, SUMMARY_JSON,
};
use crate::output::summary::{decimate, Rejected, Summary};
use crate::roles::coordinator::AssignmentEvent;
use crate::roles::lockstep::run_lockstep;
use crate::roles::lockstep::PlantLink;
use crate::roles::messages::{ClockMsg, StateMsg};
use crate::roles::plant::Plant;
use crate::roles::setup::{epsilon_of, Fleet};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error("{0}")]
    Plan(#[from] PlanError),
    #[error("{}", run_dir_failure(.path, .source))]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{0}")]
    Runtime(String),
}

fn run_dir_failure(path: &Path, source: &std::io::Error) -> String {
    if source.kind() == std::io::ErrorKind::StorageFull {
        write_failure(path, source)
    } else {
        format!(
            "run directory {}: {source} (check that the parent exists and is writable, or pass --out DIR)",
            path.display()
        )
    }
}

pub(crate) fn io_error(path: &Path) -> impl FnOnce(std::io::Error) -> RunError + '_ {
    move |source| RunError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// How often the in-process engine moves its progress bar (a clock read per update; indicatif
/// limits the redraws).
pub const PROGRESS_EVERY_TICKS: u64 = 32;

/// Creates `run_dir` and writes the effective configuration into it.
pub fn prepare_run_dir(config: &Config, run_dir: &Path) -> Result<(), RunError> {
    std::fs::create_dir_all(run_dir).map_err(io_error(run_dir))?;
    // The journal appends: an earlier run's events must not precede this one's.
    let _ = std::fs::remove_file(run_dir.join(EVENTS_JSONL));
    let path = run_dir.join(CONFIG_TOML);
    std::fs::write(&path, to_toml(config)).map_err(io_error(&path))
}

/// Writes messages.csv from `log` (when the run kept one).
pub fn write_message_log(
    run_dir: &Path,
    log: Option<&MessageLog>,
    dt_s: f64,
) -> Result<(), RunError> {
    let Some(log) = log else {
        return Ok(());
    };
    let path = run_dir.join(MESSAGES_CSV);
    write_messages(&path, &mut log.clone(), dt_s).map_err(io_error(&path))
}

/// A link whose assignments and faults go to events.jsonl as they happen: after each step of
/// the protocol that may add one, `catch_up` appends the new ones (a length comparison when
/// there are none).
struct Journaled<'a, L> {
    link: &'a mut L,
    journal: Option<&'a mut EventJournal>,
    catch_up: fn(&L, &mut EventJournal),
}

impl<L> Journaled<'_, L> {
    fn catch_up(&mut self) {
        if let Some(journal) = self.journal.as_deref_mut() {
            (self.catch_up)(self.link, journal);
        }
    }
}

impl<L: PlantLink> PlantLink for Journaled<'_, L> {
    type Error = L::Error;

    fn begin_tick(&mut self, tick: u64, t_s: f64) {
        self.link.begin_tick(tick, t_s);
        self.catch_up();
    }

    fn sync_coordinator(&mut self, clock: &ClockMsg) -> Result<u64, Self::Error> {
        let next = self.link.sync_coordinator(clock)?;
        self.catch_up();
        Ok(next)
    }

    fn wants_sync(&self) -> bool {
        self.link.wants_sync()
    }

    fn send_state(&mut self, state: &StateMsg) -> Result<(), Self::Error> {
        self.link.send_state(state)
    }

    fn send_states(&mut self, plant: &mut Plant) -> Result<(), Self::Error> {
        self.link.send_states(plant)
    }

    fn collect_commands(&mut self, plant: &mut Plant) -> Result<(), Self::Error> {
        self.link.collect_commands(plant)?;
        self.catch_up();
        Ok(())
    }
}

/// Everything that goes into summary.json besides the configuration.
pub struct RunFigures<'a> {
    pub engine: &'a str,
    pub mode: &'a str,
    pub wall_time_s: f64,
    pub completed: bool,
    pub recorder: &'a Recorder,
    pub assignments: Vec<AssignmentEvent>,
    pub energy_j: Vec<f64>,
    pub distance_m: Vec<f64>,
    pub ledger: &'a Ledger,
    /// The record of every coordination message (None: none kept).
    pub message_log: Option<&'a MessageLog>,
    pub latency_ns: Option<BTreeMap<String, LatencySummary>>,
    pub rejected: Rejected,
    /// What the radio did (None: ideal links).
    pub links: Option<LinksSummary>,
}

pub fn assemble_summary(config: &Config, plan: &MissionPlan, f: RunFigures) -> Summary {
    let sim_time_s = f.recorder.ticks_recorded as f64 * plan.dt_s;
    let group_path = match &plan.kind {
        PlanKind::Formation(p) => decimate(
            &p.group_path
                .points()
                .iter()
                .map(|v| [v.x, v.y])
                .collect::<Vec<_>>(),
            2000,
        ),
        PlanKind::Follow(_) => Vec::new(),
    };
    Summary {
        scenario: config.scenario.name.clone(),
        engine: f.engine.to_string(),
        mode: f.mode.to_string(),
        vehicles: plan.vehicles,
        dt_s: plan.dt_s,
        ticks: f.recorder.ticks_recorded,
        sim_time_s,
        wall_time_s: f.wall_time_s,
        real_time_factor: if f.wall_time_s > 0.0 {
            sim_time_s / f.wall_time_s
        } else {
            0.0
        },
        completed: f.completed,
        assignments: f.assignments,
        stages: f.recorder.stats.stages(),
        formation: f.recorder.stats.formation(),
        loose_coupling: f.recorder.stats.loose_coupling(),
        energy_j: f.energy_j,
        distance_m: f.distance_m,
        messages: f.ledger.summary(plan.vehicles, sim_time_s),
        message_log: f.message_log.map(MessageLog::summary),
        links: f.links,
        message_rate: f.ledger.rate().series(sim_time_s),
        message_rate_bin_s: Some(f.ledger.rate().bin_s),
        latency_ns: f.latency_ns,
        // Filled by the engines with a transport (the launcher's merge of the processes').
        latency_histogram_ns: BTreeMap::new(),
        rejected: f.rejected,
        deadline_misses: 0,
        note: None,
        group_path,
        // Filled by the fault-aware engines (fleet::processes::faults).
        faults: Vec::new(),
        peer_losses: Vec::new(),
        testbed: None,
    }
}

/// Every vehicle's peer losses, in the order decided (then by vehicle).
pub fn peer_losses(
    vehicles: &[crate::roles::vehicle::Vehicle],
) -> Vec<crate::roles::vehicle::PeerLoss> {
    let mut all: Vec<_> = vehicles
        .iter()
        .flat_map(|v| v.peer_losses.iter().cloned())
        .collect();
    sort_peer_losses(&mut all);
    all
}

/// Orders peer losses by the time decided, then by the deciding vehicle.
pub fn sort_peer_losses(losses: &mut [crate::roles::vehicle::PeerLoss]) {
    losses.sort_by(|a, b| {
        a.detected_s
            .total_cmp(&b.detected_s)
            .then(a.vehicle.cmp(&b.vehicle))
    });
}

pub fn write_summary(run_dir: &Path, summary: &Summary) -> Result<(), RunError> {
    let path = run_dir.join(SUMMARY_JSON);
    crate::output::atomic::write_atomically(&path, summary.to_json().as_bytes())
        .map_err(io_error(&path))
}

/// Flies the whole mission in this process and writes the run directory.
pub fn run_inprocess(config: &Config, run_dir: &Path) -> Result<Summary, RunError> {
    run_inprocess_threads(config, run_dir, 1)
}

/// Host faults fail whole machines of a fleet across hosts: an engine on one host has none.
pub fn refuse_host_faults(config: &Config, engine: &str) -> Result<(), RunError> {
    match config.faults.hosts.len() {
        0 => Ok(()),
        n => Err(RunError::Runtime(format!(
            "faults.hosts: {n} host faults, which --engine {engine} cannot apply (it runs on one host): fly with --engine net --mode realtime, or remove [[faults.hosts]]"
        ))),
    }
}

/// [`run_inprocess`] with the vehicles' control steps on `threads` threads; the results are
/// the same for every thread count.
pub fn run_inprocess_threads(
    config: &Config,
    run_dir: &Path,
    threads: usize,
) -> Result<Summary, RunError> {
    refuse_host_faults(config, "inproc")?;
    prepare_run_dir(config, run_dir)?;
    let started = Instant::now();
    let recorder = Recorder::with_output(run_dir, epsilon_of(config), config.output)
        .map_err(io_error(run_dir))?;
    let mut engine = InProcessEngine::new(config, recorder, threads)?;
    engine
        .link
        .keep_message_log(config.output.messages_max_rows);
    engine.events = Some(EventJournal::new(run_dir.join(EVENTS_JSONL)));
    let ticks = engine.plan.ticks;
    let mut progress = RunProgress::new(ticks as f64 * engine.plan.dt_s);
    engine.run_ticks_reporting(ticks, &mut progress)?;
    progress.finish();
    engine.link.log_undelivered();
    write_message_log(run_dir, engine.link.messages.as_ref(), engine.plan.dt_s)?;
    let summary = engine.summary(config, started.elapsed().as_secs_f64());
    write_summary(run_dir, &summary)?;
    Ok(summary)
}

/// A built in-process fleet that can be flown a number of ticks at a time (runs, benchmarks).
pub struct InProcessEngine {
    pub plan: MissionPlan,
    pub plant: Plant,
    pub link: InProcessLink,
    pub recorder: Recorder,
    /// Where assignments go as they happen (None: nowhere, as in benchmarks).
    pub events: Option<EventJournal>,
}

impl InProcessEngine {
    /// Builds the fleet of `config`, recording into `recorder`, control steps on `threads` threads.
    pub fn new(config: &Config, recorder: Recorder, threads: usize) -> Result<Self, RunError> {
        let Fleet {
            plan,
            mut plant,
            coordinator,
            vehicles,
        } = Fleet::build(config)?;
        let link = InProcessLink::new(coordinator, vehicles)
            .with_links(&config.links, config.scenario.seed, plan.dt_s)
            .with_threads(threads)
            .map_err(|e| RunError::Runtime(format!("--threads {threads}: {e}")))?;
        // The plant integrates the airframes on the same threads.
        plant.set_thread_pool(link.thread_pool());
        Ok(InProcessEngine {
            plan,
            plant,
            link,
            recorder,
            events: None,
        })
    }

    /// Flies `ticks` more ticks (the plant's clock may run past the mission's planned end).
    pub fn run_ticks(&mut self, ticks: u64) -> Result<(), RunError> {
        self.run_ticks_reporting(ticks, &mut RunProgress::hidden(0.0))
    }

    /// [`InProcessEngine::run_ticks`], moving `progress` along every
    /// [`PROGRESS_EVERY_TICKS`] ticks.
    pub fn run_ticks_reporting(
        &mut self,
        ticks: u64,
        progress: &mut RunProgress,
    ) -> Result<(), RunError> {
        let until = self.plant.tick() + ticks;
        let dt_s = self.plan.dt_s;
        let pool = self.link.thread_pool();
        let (plant, link, recorder) = (&mut self.plant, &mut self.link, &mut self.recorder);
        let mut link = Journaled {
            link,
            journal: self.events.as_mut(),
            catch_up: |link: &InProcessLink, journal| {
                journal.catch_up_assignments(link.coordinator.assignments())
            },
        };
        let mut run = move || {
            run_lockstep(plant, &mut link, recorder, until, |tick| {
                if tick % PROGRESS_EVERY_TICKS == 0 {
                    progress.update(tick as f64 * dt_s);
                }
                true
            })
            .map_err(|e| RunError::Runtime(e.to_string()))
        };
        match pool {
            // The tick loop runs on one of the pool's threads, so that the parallel parts of a
            // tick start there without a hand-off and `--threads N` means N threads, not a
            // waiting caller plus N workers competing for the cores.
            Some(pool) => pool.install(run),
            None => run(),
        }
    }

    /// The summary of the ticks flown so far.
    pub fn summary(&self, config: &Config, wall_time_s: f64) -> Summary {
        assemble_summary(
            config,
            &self.plan,
            RunFigures {
                engine: "inproc",
                mode: "lockstep",
                wall_time_s,
                completed: true,
                recorder: &self.recorder,
                assignments: self.link.coordinator.assignments().to_vec(),
                energy_j: self.plant.energy_j.clone(),
                distance_m: self.plant.distance_m.clone(),
                ledger: &self.link.ledger,
                message_log: self.link.messages.as_ref(),
                latency_ns: None,
                rejected: Rejected {
                    commands: self.plant.rejected_commands,
                    virtual_point_updates: self
                        .link
                        .vehicles
                        .iter()
                        .map(|v| v.rejected_updates)
                        .sum(),
                },
                links: self.link.radio.as_ref().map(|r| {
                    r.summary(
                        &config.links,
                        self.recorder.ticks_recorded as f64 * self.plan.dt_s,
                    )
                }),
            },
        )
    }
}

/// Flies `config` in this process with its `[faults]` schedule and writes the run directory
/// (summary.json is written at the start with `completed: false`, and again at the end).
pub fn run_inprocess_with_faults(config: &Config, run_dir: &Path) -> Result<Summary, RunError> {
    refuse_host_faults(config, "inproc")?;
    prepare_run_dir(config, run_dir)?;
    let started = Instant::now();
    let fleet = Fleet::build(config)?;
    let plan = fleet.plan.clone();
    let (mut link, mut plant) = FaultyInProcessLink::new(config, fleet);
    let recorder = Recorder::with_output(run_dir, epsilon_of(config), config.output)
        .map_err(io_error(run_dir))?;
    let figures =
        |link: &FaultyInProcessLink, plant: &Plant, recorder: &Recorder, completed: bool| {
            let mut summary = assemble_summary(
                config,
                &plan,
                RunFigures {
                    engine: "inproc",
                    mode: "lockstep",
                    wall_time_s: started.elapsed().as_secs_f64(),
                    completed,
                    recorder,
                    assignments: link.coordinator().assignments().to_vec(),
                    energy_j: plant.energy_j.clone(),
                    distance_m: plant.distance_m.clone(),
                    ledger: link.ledger(),
                    message_log: link.message_log(),
                    latency_ns: None,
                    rejected: Rejected {
                        commands: plant.rejected_commands,
                        virtual_point_updates: link.rejected_updates(),
                    },
                    links: link
                        .radio_summary(&config.links, recorder.ticks_recorded as f64 * plan.dt_s),
                },
            );
            summary.faults = link.driver.borrow().log.records().to_vec();
            summary.peer_losses = peer_losses(link.vehicles());
            summary
        };
    write_summary(run_dir, &figures(&link, &plant, &recorder, false))?;
    let mut sink = WithFaultLog {
        sink: recorder,
        driver: link.driver.clone(),
    };
    let killed = link.plant_killed.clone();
    let mut journal = EventJournal::new(run_dir.join(EVENTS_JSONL));
    let mut journaled = Journaled {
        link: &mut link,
        journal: Some(&mut journal),
        catch_up: |link: &FaultyInProcessLink, journal| {
            journal.catch_up_assignments(link.coordinator().assignments());
            journal.catch_up_faults(link.driver.borrow().log.records());
        },
    };
    run_lockstep(&mut plant, &mut journaled, &mut sink, plan.ticks, |_| {
        !killed.get()
    })
    .map_err(|e| RunError::Runtime(e.to_string()))?;
    link.log_undelivered();
    write_message_log(run_dir, link.message_log(), plan.dt_s)?;
    let summary = figures(&link, &plant, &sink.sink, !killed.get());
    write_summary(run_dir, &summary)?;
    Ok(summary)
}
