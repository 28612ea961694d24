//! The in-process engine: plant, coordinator and every vehicle in one thread, messages passed by
//! direct calls. Deterministic, and the reference the iceoryx2 runtime must match byte for byte.
use crate::output::messages::{Ledger, MessageClass};
use crate::roles::coordinator::Coordinator;
use crate::roles::lockstep::PlantLink;
use crate::roles::messages::{
    ClockAckMsg, ClockMsg, CommandMsg, PeerStateMsg, StateMsg, VirtualPointMsg,
};
use crate::roles::plant::Plant;
use crate::roles::vehicle::Vehicle;
use std::convert::Infallible;
use std::mem::size_of;

/// Carries messages between the roles by calling them.
pub struct InProcessLink {
    pub coordinator: Coordinator,
    pub vehicles: Vec<Vehicle>,
    pub ledger: Ledger,
    updates: Vec<VirtualPointMsg>,
    commands: Vec<CommandMsg>,
    /// Peer states sent during the last tick, delivered before the next one (as over iceoryx2,
    /// where a vehicle publishes them before its command).
    peer_states: Vec<PeerStateMsg>,
}

impl InProcessLink {
    pub fn new(coordinator: Coordinator, vehicles: Vec<Vehicle>) -> Self {
        InProcessLink {
            coordinator,
            vehicles,
            ledger: Ledger::default(),
            updates: Vec::new(),
            commands: Vec::new(),
            peer_states: Vec::new(),
        }
    }
}

impl PlantLink for InProcessLink {
    type Error = Infallible;

    fn begin_tick(&mut self, _tick: u64, _t_s: f64) {
        // Sender order, like the fixed order in which a process drains its subscriptions.
        for msg in self.peer_states.drain(..) {
            if self.coordinator.listens_to_peers() {
                self.coordinator.on_peer_state(&msg);
            }
            for vehicle in &mut self.vehicles {
                if vehicle.neighbours().any(|j| j == msg.from) {
                    vehicle.on_peer_state(&msg);
                }
            }
        }
    }

    fn sync_coordinator(&mut self, clock: &ClockMsg) -> Result<u64, Infallible> {
        self.ledger
            .count(MessageClass::Clock, size_of::<ClockMsg>());
        let next_tick = self
            .coordinator
            .on_clock(clock.header.tick, &mut self.updates);
        self.ledger
            .count(MessageClass::Clock, size_of::<ClockAckMsg>());
        for update in self.updates.drain(..) {
            self.ledger
                .count(MessageClass::Coordination, size_of::<VirtualPointMsg>());
            if let Some(vehicle) = self.vehicles.get_mut(update.vehicle as usize) {
                vehicle.on_virtual_point(&update);
            }
        }
        Ok(next_tick)
    }

    fn send_state(&mut self, state: &StateMsg) -> Result<(), Infallible> {
        self.ledger
            .count(MessageClass::SensorActuator, size_of::<StateMsg>());
        if let Some(vehicle) = self.vehicles.get_mut(state.vehicle as usize) {
            self.commands.push(vehicle.on_state(state));
            if let Some(peer) = vehicle.take_peer_state() {
                // Counted when sent, once per receiver, as the iceoryx2 runtime counts it.
                let listeners = usize::from(self.coordinator.listens_to_peers())
                    + self
                        .vehicles
                        .iter()
                        .filter(|v| v.neighbours().any(|j| j == peer.from))
                        .count();
                for _ in 0..listeners {
                    self.ledger
                        .count(MessageClass::Coordination, size_of::<PeerStateMsg>());
                }
                self.peer_states.push(peer);
            }
        }
        Ok(())
    }

    fn collect_commands(&mut self, plant: &mut Plant) -> Result<(), Infallible> {
        for cmd in self.commands.drain(..) {
            self.ledger
                .count(MessageClass::SensorActuator, size_of::<CommandMsg>());
            plant.actuate(&cmd);
        }
        Ok(())
    }
}
