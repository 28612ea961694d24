//! The lockstep tick protocol, seen from the plant. Both engines run this one function; they
//! differ only in the [`PlantLink`] that carries the messages:
//!
//! 1. plant → coordinator: clock(k); the coordinator publishes the virtual-point updates due at k
//!    and acknowledges, so that every update for tick k is delivered before any state of tick k.
//!    The acknowledgement names the next tick the coordinator needs; the plant skips this step
//!    until then (the loose-coupling coordinator has nothing to do on most ticks);
//! 2. plant → each live vehicle: state(k);
//! 3. each vehicle → plant: command(k) (the plant waits for every live vehicle);
//! 4. the plant records tick k and integrates to k + 1.
use crate::roles::messages::{ClockMsg, Header, StateMsg, PLANT_ID};
use crate::roles::plant::Plant;
use crate::roles::telemetry::TelemetryRow;

/// The plant's view of the transport.
pub trait PlantLink {
    type Error: std::error::Error + Send + Sync + 'static;
    /// Called at the start of every tick (a realtime link paces the wall clock here).
    fn begin_tick(&mut self, _tick: u64, _t_s: f64) {}
    /// Announces `clock` to the coordinator; returns once its updates for that tick are out,
    /// with the next tick the coordinator asked to be woken at.
    fn sync_coordinator(&mut self, clock: &ClockMsg) -> Result<u64, Self::Error>;
    /// Whether the coordinator must be synced at this tick although it did not ask for it (the
    /// fleet changed: a vehicle was lost or rejoined, or a restarted coordinator is back).
    fn wants_sync(&self) -> bool {
        false
    }
    /// Sends one vehicle its state.
    fn send_state(&mut self, state: &StateMsg) -> Result<(), Self::Error>;
    /// Senses every vehicle and sends each its state, in vehicle order. A link that hands the
    /// states on in one batch (the in-process one) overrides this to sense them all at once.
    fn send_states(&mut self, plant: &mut Plant) -> Result<(), Self::Error> {
        for vehicle in 0..plant.vehicles() {
            let state = plant.sense(vehicle);
            self.send_state(&state)?;
        }
        Ok(())
    }
    /// Waits until every live vehicle has answered the current tick, handing each command to
    /// `plant.actuate`.
    fn collect_commands(&mut self, plant: &mut Plant) -> Result<(), Self::Error>;
}

/// Receives each completed tick (the recorder writes telemetry and statistics from it).
pub trait TickSink {
    type Error: std::error::Error + Send + Sync + 'static;
    fn on_tick(&mut self, rows: &[TelemetryRow]) -> Result<(), Self::Error>;
}

#[derive(Debug, thiserror::Error)]
pub enum LockstepError<L: std::error::Error, S: std::error::Error> {
    #[error("transport: {0}")]
    Link(L),
    #[error("recording: {0}")]
    Sink(S),
}

/// Runs ticks until `ticks` have been simulated or `keep_going` returns false.
pub fn run_lockstep<L: PlantLink, S: TickSink>(
    plant: &mut Plant,
    link: &mut L,
    sink: &mut S,
    ticks: u64,
    mut keep_going: impl FnMut(u64) -> bool,
) -> Result<(), LockstepError<L::Error, S::Error>> {
    let mut rows = Vec::with_capacity(plant.vehicles());
    let mut next_sync = 0;
    let mut syncs = 0;
    while plant.tick() < ticks && keep_going(plant.tick()) {
        let tick = plant.tick();
        link.begin_tick(tick, plant.t_s());
        if tick >= next_sync || link.wants_sync() {
            let clock = ClockMsg {
                header: Header::new(PLANT_ID, syncs, tick),
                t_s: plant.t_s(),
                flags: 0,
            };
            next_sync = link.sync_coordinator(&clock).map_err(LockstepError::Link)?;
            syncs += 1;
        }
        link.send_states(plant).map_err(LockstepError::Link)?;
        link.collect_commands(plant).map_err(LockstepError::Link)?;
        plant.advance(&mut rows);
        sink.on_tick(&rows).map_err(LockstepError::Sink)?;
    }
    Ok(())
}
