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
    /// This tick's states, in the order sent; the vehicles answer them all in `collect_commands`
    /// (they are independent within a tick: peer states only act from the next one).
    states: Vec<StateMsg>,
    commands: Vec<CommandMsg>,
    /// Each control step's command and peer state (kept to reuse its allocation).
    answers: Vec<(CommandMsg, Option<PeerStateMsg>)>,
    /// Peer states sent during the last tick, delivered before the next one (as over iceoryx2,
    /// where a vehicle publishes them before its command).
    peer_states: Vec<PeerStateMsg>,
    /// For each sender, the vehicles that listen to its peer states, in id order.
    listeners: Vec<Vec<u32>>,
    /// Runs the control steps on several threads; None: on this one.
    pool: Option<rayon::ThreadPool>,
}

impl InProcessLink {
    pub fn new(coordinator: Coordinator, vehicles: Vec<Vehicle>) -> Self {
        let mut listeners = vec![Vec::new(); vehicles.len()];
        for v in &vehicles {
            for j in v.neighbours() {
                if let Some(l) = listeners.get_mut(j as usize) {
                    l.push(v.id());
                }
            }
        }
        for l in &mut listeners {
            l.dedup();
        }
        InProcessLink {
            coordinator,
            vehicles,
            ledger: Ledger::default(),
            updates: Vec::new(),
            states: Vec::new(),
            commands: Vec::new(),
            answers: Vec::new(),
            peer_states: Vec::new(),
            listeners,
            pool: None,
        }
    }

    /// Runs the vehicles' control steps on `threads` threads (1: on the caller's). Results do
    /// not depend on it: each vehicle's step reads only its own state and inbox, and commands
    /// and peer states are handed on in vehicle order.
    pub fn with_threads(mut self, threads: usize) -> Result<Self, rayon::ThreadPoolBuildError> {
        self.pool = if threads > 1 {
            Some(
                rayon::ThreadPoolBuilder::new()
                    .num_threads(threads)
                    .build()?,
            )
        } else {
            None
        };
        Ok(self)
    }

    /// Answers this tick's states: commands into `self.commands`, peer states queued, in the
    /// order the states were sent.
    fn control_steps(&mut self) {
        let vehicles = self.vehicles.len();
        // A state for an unknown vehicle has no one to answer it.
        self.states.retain(|s| (s.vehicle as usize) < vehicles);
        let in_order = self.states.windows(2).all(|w| w[0].vehicle < w[1].vehicle);
        let mut answers = std::mem::take(&mut self.answers);
        answers.clear();
        match &self.pool {
            Some(pool) if in_order => {
                use rayon::prelude::*;
                // Strictly increasing ids: each vehicle is borrowed once, in disjoint chunks.
                let states = &self.states;
                let vehicles = &mut self.vehicles;
                pool.install(|| {
                    let mut refs = select_mut(vehicles, states);
                    answers.par_extend(
                        refs.par_iter_mut()
                            .zip(states.par_iter())
                            .map(|(v, s)| (v.on_state(s), v.take_peer_state())),
                    );
                });
            }
            _ => answers.extend(self.states.iter().map(|s| {
                let v = &mut self.vehicles[s.vehicle as usize];
                (v.on_state(s), v.take_peer_state())
            })),
        }
        self.states.clear();
        for &(command, peer) in &answers {
            self.commands.push(command);
            if let Some(peer) = peer {
                // Counted when sent, once per receiver, as the iceoryx2 runtime counts it.
                let listeners = usize::from(self.coordinator.listens_to_peers())
                    + self.listeners.get(peer.from as usize).map_or(0, Vec::len);
                for _ in 0..listeners {
                    self.ledger
                        .count(MessageClass::Coordination, size_of::<PeerStateMsg>());
                }
                self.peer_states.push(peer);
            }
        }
        self.answers = answers;
    }
}

/// Mutable references to the vehicles `states` address, in their order (ids strictly increasing).
fn select_mut<'a>(vehicles: &'a mut [Vehicle], states: &[StateMsg]) -> Vec<&'a mut Vehicle> {
    let mut out = Vec::with_capacity(states.len());
    let mut rest = vehicles;
    let mut base = 0;
    for s in states {
        let skip = s.vehicle as usize - base;
        let (_, tail) = std::mem::take(&mut rest).split_at_mut(skip);
        let (one, tail) = tail.split_at_mut(1);
        out.push(&mut one[0]);
        rest = tail;
        base = s.vehicle as usize + 1;
    }
    out
}

impl PlantLink for InProcessLink {
    type Error = Infallible;

    fn begin_tick(&mut self, _tick: u64, _t_s: f64) {
        // Sender order, like the fixed order in which a process drains its subscriptions.
        for msg in self.peer_states.drain(..) {
            if self.coordinator.listens_to_peers() {
                self.coordinator.on_peer_state(&msg);
            }
            for &j in self.listeners.get(msg.from as usize).into_iter().flatten() {
                self.vehicles[j as usize].on_peer_state(&msg);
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
        self.states.push(*state);
        Ok(())
    }

    fn collect_commands(&mut self, plant: &mut Plant) -> Result<(), Infallible> {
        self.control_steps();
        for cmd in self.commands.drain(..) {
            self.ledger
                .count(MessageClass::SensorActuator, size_of::<CommandMsg>());
            plant.actuate(&cmd);
        }
        Ok(())
    }
}
