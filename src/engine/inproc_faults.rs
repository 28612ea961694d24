//! The in-process engine with faults: the same roles, the same lockstep protocol and the same
//! [`FaultDriver`] as the plant process, but a kill is "drop the role from the link at tick k"
//! and a restart is "put a fresh one back". With the same schedule it flies the same telemetry
//! as the process fleet, which is what the fault tests compare against.
use crate::core::config::Config;
use crate::core::faults::{FaultKind, FaultTarget};
use crate::engine::accounting::messages::MessageClass;
use crate::engine::faults::{CoordinatorLink, FaultDriver, SnapshotRule, Who};
use crate::engine::inproc::InProcessLink;
use crate::roles::coordinator::{Coordinator, CoordinatorState};
use crate::roles::failsafe::UpdateNetwork;
use crate::roles::inbox::Inbox;
use crate::roles::lockstep::{PlantLink, TickSink};
use crate::roles::messages::{ClockAckMsg, ClockMsg, FleetEventMsg, StateMsg, VirtualPointMsg};
use crate::roles::plant::Plant;
use crate::roles::setup::{
    configure_coordinator, configure_plant, coordinator_for, hold_until_told, Fleet,
};
use crate::roles::telemetry::TelemetryRow;
use crate::roles::vehicle::{Vehicle, VehicleSettings};
use std::cell::{Cell, RefCell};
use std::convert::Infallible;
use std::mem::size_of;
use std::rc::Rc;

/// The in-process link with faults.
pub struct FaultyInProcessLink {
    inner: InProcessLink,
    config: Config,
    settings: VehicleSettings,
    /// Whether each vehicle's "process" exists.
    running: Vec<bool>,
    /// Vehicles restarted and not yet given a law.
    fresh: Vec<bool>,
    coordinator_running: bool,
    /// The coordinator's last saved state (what a restarted one resumes from).
    snapshots: SnapshotRule,
    saved: Option<CoordinatorState>,
    resend_on_next_sync: bool,
    network: UpdateNetwork,
    inboxes: Vec<Inbox>,
    updates: Vec<VirtualPointMsg>,
    fleet_seq: u64,
    pub driver: Rc<RefCell<FaultDriver>>,
    /// Set when the schedule kills the plant: the run ends there.
    pub plant_killed: Rc<Cell<bool>>,
}

impl FaultyInProcessLink {
    pub fn new(config: &Config, fleet: Fleet) -> (Self, Plant) {
        let Fleet {
            plan,
            mut plant,
            mut coordinator,
            vehicles,
        } = fleet;
        let settings = VehicleSettings::from_config(&plan, config);
        configure_coordinator(&mut coordinator, config);
        configure_plant(&mut plant, config, &settings);
        let n = plan.vehicles;
        let link = FaultyInProcessLink {
            inner: InProcessLink::new(coordinator, vehicles)
                .with_links(&config.links, config.scenario.seed, plan.dt_s)
                .with_message_log(config.output.messages_max_rows),
            config: config.clone(),
            settings,
            running: vec![true; n],
            fresh: vec![false; n],
            coordinator_running: true,
            snapshots: SnapshotRule::default(),
            saved: None,
            resend_on_next_sync: false,
            network: UpdateNetwork::new(
                config
                    .faults
                    .update_faults(config.control.dt_s, config.scenario.seed),
            ),
            inboxes: (0..n as u32).map(Inbox::new).collect(),
            updates: Vec::new(),
            fleet_seq: 0,
            driver: Rc::new(RefCell::new(FaultDriver::new(config, n))),
            plant_killed: Rc::new(Cell::new(false)),
        };
        (link, plant)
    }

    pub fn coordinator(&self) -> &Coordinator {
        &self.inner.coordinator
    }

    pub fn ledger(&self) -> &crate::engine::accounting::messages::Ledger {
        &self.inner.ledger
    }

    /// Moves what the radio did not hand on into the message log.
    pub fn log_undelivered(&mut self) {
        self.inner.log_undelivered();
    }

    /// Every coordination message delivered or lost so far (None: not kept).
    pub fn message_log(&self) -> Option<&crate::engine::accounting::message_log::MessageLog> {
        self.inner.messages.as_ref()
    }

    /// `summary.json` `links` (None: ideal links).
    pub fn radio_summary(
        &self,
        links: &crate::core::link::LinksConfig,
        sim_time_s: f64,
    ) -> Option<crate::core::link::LinksSummary> {
        self.inner
            .radio
            .as_ref()
            .map(|r| r.summary(links, sim_time_s))
    }

    pub fn vehicles(&self) -> &[Vehicle] {
        &self.inner.vehicles
    }

    pub fn rejected_updates(&self) -> u64 {
        self.inner
            .vehicles
            .iter()
            .map(|v| v.rejected_updates)
            .sum::<u64>()
            + self.inboxes.iter().map(|i| i.rejected.total()).sum::<u64>()
    }

    fn execute(
        &mut self,
        kind: FaultKind,
        target: FaultTarget,
        id: Option<u32>,
        tick: u64,
        t_s: f64,
    ) {
        let mut driver = self.driver.borrow_mut();
        match (kind, target) {
            (FaultKind::Kill, FaultTarget::Vehicle) => {
                let v = id.unwrap_or(0) as usize;
                self.running[v] = false;
                driver.log.killed(t_s, Who::Vehicle(v as u32), "kill", None);
            }
            (FaultKind::Restart, FaultTarget::Vehicle) => {
                let v = id.unwrap_or(0) as usize;
                self.running[v] = true;
                self.fresh[v] = true;
                self.inner.vehicles[v] = Vehicle::new(v as u32, self.settings.clone());
                self.inboxes[v] = Inbox::new(v as u32);
                driver.log.restarted(t_s, Who::Vehicle(v as u32), None);
                if driver.rejoin(v, tick) {
                    driver.log.rejoined(t_s, Who::Vehicle(v as u32), None);
                } else {
                    driver.log.note(
                        Who::Vehicle(v as u32),
                        "its airframe was removed: nothing to take back",
                    );
                }
            }
            (FaultKind::Kill, FaultTarget::Coordinator) => {
                self.coordinator_running = false;
                self.saved = self.snapshots.last().cloned();
                // Its radio's queue dies with it, as the coordinator process's does.
                if let Some(radio) = self.inner.radio.as_mut() {
                    radio.clear_updates();
                }
                driver.log.killed(t_s, Who::Coordinator, "kill", None);
            }
            (FaultKind::Restart, FaultTarget::Coordinator) => {
                driver.log.restarted(t_s, Who::Coordinator, None);
                let plan = crate::core::mission::MissionPlan::from_config(&self.config)
                    .expect("a running fleet's config compiles");
                let mut coordinator = coordinator_for(&self.config, &plan);
                configure_coordinator(&mut coordinator, &self.config);
                if let Some(state) = &self.saved {
                    if let Err(e) = coordinator.import_state(state) {
                        tracing::error!(error = %e, "the coordinator's snapshot does not fit; it starts afresh");
                    }
                }
                self.inner.coordinator = coordinator;
                self.coordinator_running = true;
                self.resend_on_next_sync = true;
                self.network = UpdateNetwork::new(
                    self.config
                        .faults
                        .update_faults(self.config.control.dt_s, self.config.scenario.seed),
                );
                driver.coordinator_back(t_s, None);
            }
            (FaultKind::Kill, FaultTarget::Plant) => {
                self.plant_killed.set(true);
                driver.log.killed(t_s, Who::Plant, "kill", None);
            }
            _ => {}
        }
    }
}

impl PlantLink for FaultyInProcessLink {
    type Error = Infallible;

    fn begin_tick(&mut self, tick: u64, t_s: f64) {
        self.inner.begin_tick(tick, t_s);
        let due = self.driver.borrow_mut().due(tick, t_s);
        for event in due {
            self.execute(event.kind, event.target, event.id, tick, t_s);
        }
    }

    fn wants_sync(&self) -> bool {
        self.driver.borrow().wants_sync()
    }

    fn sync_coordinator(&mut self, clock: &ClockMsg) -> Result<u64, Infallible> {
        let tick = clock.header.tick;
        let mut driver = self.driver.borrow_mut();
        if driver.coordinator == CoordinatorLink::Down {
            return Ok(tick + 1);
        }
        for _ in &driver.pending {
            self.inner
                .ledger
                .count(MessageClass::Clock, size_of::<FleetEventMsg>());
            self.fleet_seq += 1;
        }
        self.inner
            .ledger
            .count(MessageClass::Clock, size_of::<ClockMsg>());
        if !self.coordinator_running {
            driver.coordinator_down(clock.t_s, None, "no acknowledgement of the clock");
            return Ok(tick + 1);
        }
        self.updates.clear();
        let coordinator = &mut self.inner.coordinator;
        for (event, _) in &driver.pending {
            coordinator.on_fleet_event(tick, *event, &mut self.updates);
        }
        let next = coordinator.on_clock(tick, &mut self.updates);
        if std::mem::take(&mut self.resend_on_next_sync) {
            coordinator.resend_laws(tick, &mut self.updates);
        }
        self.snapshots.changed(&coordinator.export_state());
        self.inner
            .ledger
            .count(MessageClass::Clock, size_of::<ClockAckMsg>());
        for _ in &self.updates {
            self.inner
                .ledger
                .count(MessageClass::Coordination, size_of::<VirtualPointMsg>());
        }
        // The fault schedule's windows first (they stand for the coordinator's own network
        // stack), then the radio.
        self.network.pass(tick, &mut self.updates);
        let on_the_air = self.inner.pass_updates_over_radio(tick, &mut self.updates);
        for update in self.updates.drain(..) {
            let v = update.vehicle as usize;
            if v < self.running.len() && self.running[v] && self.inboxes[v].admit_update(&update) {
                self.inner.vehicles[v].on_virtual_point(&update);
                self.inner.log_update_delivered(&update, tick);
            }
        }
        self.inner.log_undelivered();
        driver.synced();
        Ok(next.min(self.network.next_release()).min(on_the_air))
    }

    fn send_state(&mut self, state: &StateMsg) -> Result<(), Infallible> {
        let v = state.vehicle as usize;
        if !self.driver.borrow().is_live(v) {
            return Ok(());
        }
        if self.running[v] {
            if self.fresh[v] {
                hold_until_told(&mut self.inner.vehicles[v], state, &self.config);
            }
            self.inner.send_state(state)
        } else {
            // Sent to a process that is gone.
            self.inner
                .ledger
                .count(MessageClass::SensorActuator, size_of::<StateMsg>());
            Ok(())
        }
    }

    fn collect_commands(&mut self, plant: &mut Plant) -> Result<(), Infallible> {
        let mut driver = self.driver.borrow_mut();
        driver.apply(plant);
        self.inner.collect_commands(plant)?;
        let silent: Vec<usize> = driver
            .live()
            .filter(|&v| !self.running[v] && !plant.has_command(v))
            .collect();
        for v in silent {
            driver.lose(plant, v, None, "no command (its process is gone)");
        }
        Ok(())
    }
}

/// Feeds every completed tick to the fault log as well as to `sink`.
pub struct WithFaultLog<S> {
    pub sink: S,
    pub driver: Rc<RefCell<FaultDriver>>,
}

impl<S: TickSink> TickSink for WithFaultLog<S> {
    type Error = S::Error;

    fn on_tick(&mut self, rows: &[TelemetryRow]) -> Result<(), S::Error> {
        self.sink.on_tick(rows)?;
        self.driver.borrow_mut().log.on_tick(rows);
        Ok(())
    }
}
