//! The in-process engine: plant, coordinator and every vehicle in one thread, messages passed by
//! direct calls. Deterministic, and the reference the iceoryx2 runtime must match byte for byte.
use crate::core::link::{LinksConfig, Node};
use crate::engine::accounting::message_log::{log_delivery, Delivery, MessageLog};
use crate::engine::accounting::messages::{Ledger, MessageClass};
use crate::roles::coordinator::Coordinator;
use crate::roles::lockstep::PlantLink;
use crate::roles::messages::{
    ClockAckMsg, ClockMsg, CommandMsg, PeerStateMsg, StateMsg, VirtualPointMsg,
};
use crate::roles::plant::Plant;
use crate::roles::radio::{Radio, Undelivered};
use crate::roles::vehicle::Vehicle;
use std::convert::Infallible;
use std::mem::size_of;
use std::sync::Arc;

/// Carries messages between the roles by calling them.
pub struct InProcessLink {
    pub coordinator: Coordinator,
    pub vehicles: Vec<Vehicle>,
    pub ledger: Ledger,
    updates: Vec<VirtualPointMsg>,
    /// This tick's states, in the order sent; the vehicles answer them all in `collect_commands`
    /// (they are independent within a tick: peer states only act from the next one).
    states: Vec<StateMsg>,
    /// The commands of parallel control steps, in state order (kept to reuse its allocation).
    commands: Vec<CommandMsg>,
    /// Each parallel control step's command and peer state, when anyone hears peer states.
    answers: Vec<(CommandMsg, Option<PeerStateMsg>)>,
    /// Peer states of this tick's control steps on one thread, before they are sent (kept to
    /// reuse its allocation).
    peers_sent: Vec<PeerStateMsg>,
    /// Peer states sent during the last tick, delivered before the next one (as over iceoryx2,
    /// where a vehicle publishes them before its command).
    peer_states: Vec<PeerStateMsg>,
    /// For each sender, the vehicles that listen to its peer states, in id order.
    listeners: Vec<Vec<u32>>,
    /// Whether any peer state is ever delivered (to the coordinator or a vehicle). When none
    /// is, sending one is a no-op (delivered and counted zero times), so parallel steps skip
    /// collecting them.
    peers_heard: bool,
    /// Runs the control steps on several threads; None: on this one.
    pool: Option<Arc<rayon::ThreadPool>>,
    /// The radio coordination messages cross; None: ideal links (messages passed on at once).
    pub radio: Option<Radio>,
    /// Peer states the radio hands on this tick (kept to reuse its allocation).
    due_peers: Vec<(Node, PeerStateMsg)>,
    /// Every coordination message delivered or lost (None: not kept, as in benchmarks).
    pub messages: Option<MessageLog>,
    /// What the radio did not hand on, on its way into `messages`.
    undelivered: Vec<Undelivered>,
}

/// Below this many states a tick's control steps run on the calling thread: handing work to
/// the pool costs microseconds, a control step tens of nanoseconds.
const PARALLEL_MIN_STATES: usize = 256;

impl InProcessLink {
    pub fn new(coordinator: Coordinator, vehicles: Vec<Vehicle>) -> Self {
        let listeners = listeners_of(&vehicles);
        let peers_heard = coordinator.listens_to_peers() || listeners.iter().any(|l| !l.is_empty());
        InProcessLink {
            coordinator,
            vehicles,
            ledger: Ledger::default(),
            updates: Vec::new(),
            states: Vec::new(),
            commands: Vec::new(),
            answers: Vec::new(),
            peers_sent: Vec::new(),
            peer_states: Vec::new(),
            listeners,
            peers_heard,
            pool: None,
            radio: None,
            due_peers: Vec::new(),
            messages: None,
            undelivered: Vec::new(),
        }
    }

    /// Keeps a record of every coordination message, at most `max_rows` of them (0: none).
    /// Call after [`InProcessLink::with_links`], so that the radio keeps its losses too.
    pub fn with_message_log(mut self, max_rows: u64) -> Self {
        self.keep_message_log(max_rows);
        self
    }

    /// [`InProcessLink::with_message_log`] on a built link.
    pub fn keep_message_log(&mut self, max_rows: u64) {
        if max_rows > 0 {
            self.messages = Some(MessageLog::new(max_rows));
            if let Some(radio) = self.radio.as_mut() {
                radio.keep_undelivered();
            }
        }
    }

    /// Records that `update` reached its vehicle's role at `tick`.
    pub(crate) fn log_update_delivered(&mut self, update: &VirtualPointMsg, tick: u64) {
        log_delivery(&mut self.messages, Delivery::update(update, tick));
    }

    /// Moves what the radio did not hand on into the message log.
    pub fn log_undelivered(&mut self) {
        let (Some(radio), Some(log)) = (self.radio.as_mut(), self.messages.as_mut()) else {
            return;
        };
        radio.take_undelivered(&mut self.undelivered);
        for u in self.undelivered.drain(..) {
            log.push(crate::engine::accounting::message_log::undelivered_record(
                &u,
            ));
        }
    }

    /// Carries coordination messages over the radio of `links` (seeded by `seed`, control
    /// step `dt_s`); ideal links leave the link as it is.
    pub fn with_links(mut self, links: &LinksConfig, seed: u64, dt_s: f64) -> Self {
        self.radio = Radio::new(links, seed, dt_s);
        self
    }

    /// Runs the vehicles' control steps on `threads` threads (1: on the caller's). Results do
    /// not depend on it: each vehicle's step reads only its own state and inbox, and commands
    /// and peer states are handed on in vehicle order.
    pub fn with_threads(mut self, threads: usize) -> Result<Self, rayon::ThreadPoolBuildError> {
        self.pool = if threads > 1 {
            Some(Arc::new(
                rayon::ThreadPoolBuilder::new()
                    .num_threads(threads)
                    .build()?,
            ))
        } else {
            None
        };
        Ok(self)
    }

    /// The pool the control steps run on (None: one thread), to share with the plant
    /// ([`Plant::set_thread_pool`]).
    pub fn thread_pool(&self) -> Option<Arc<rayon::ThreadPool>> {
        self.pool.clone()
    }

    /// Answers this tick's states in the order they were sent: each command to the plant,
    /// each peer state queued for the next tick.
    fn control_steps(&mut self, plant: &mut Plant) {
        let vehicles = self.vehicles.len();
        // A state for an unknown vehicle has no one to answer it.
        self.states.retain(|s| (s.vehicle as usize) < vehicles);
        match self.pool.clone() {
            Some(pool)
                if self.states.len() >= PARALLEL_MIN_STATES
                    && self.states.windows(2).all(|w| w[0].vehicle < w[1].vehicle) =>
            {
                self.parallel_control_steps(&pool, plant)
            }
            _ => {
                let mut states = std::mem::take(&mut self.states);
                // Every state is answered by one command, counted at once.
                self.ledger.count_n(
                    MessageClass::SensorActuator,
                    size_of::<CommandMsg>(),
                    states.len(),
                );
                for s in states.drain(..) {
                    let v = &mut self.vehicles[s.vehicle as usize];
                    let command = v.on_state(&s);
                    let peer = v.take_peer_state();
                    plant.actuate(&command);
                    if let Some(peer) = peer {
                        self.send_peer_state(peer);
                    }
                }
                self.states = states;
            }
        }
    }

    /// Senses every vehicle and runs its control step on the reading right away, handing on
    /// commands and peer states in vehicle order: what `send_states` followed by
    /// `collect_commands` do, without a buffer of states between them (a tick of a large
    /// fleet then streams through the caches once less). Needs one vehicle per airframe.
    fn answer_every_vehicle(&mut self, plant: &mut Plant) {
        let n = self.vehicles.len();
        // Every vehicle is sent its state and answers with one command.
        self.ledger
            .count_n(MessageClass::SensorActuator, size_of::<StateMsg>(), n);
        self.ledger
            .count_n(MessageClass::SensorActuator, size_of::<CommandMsg>(), n);
        match self.pool.clone() {
            Some(pool) if n >= PARALLEL_MIN_STATES => {
                use rayon::prelude::*;
                let mut outputs = self.take_outputs();
                let sensor = plant.sensor();
                let vehicles = &mut self.vehicles;
                pool.install(|| {
                    outputs.run_with(
                        vehicles
                            .par_iter_mut()
                            .enumerate()
                            .map(|(i, v)| (v, sensor.state(i))),
                    )
                });
                self.apply_outputs(plant, outputs);
            }
            _ => {
                let vehicles = &mut self.vehicles;
                let mut peers = std::mem::take(&mut self.peers_sent);
                plant.sense_and_actuate(|state, command| {
                    let v = &mut vehicles[state.vehicle as usize];
                    v.on_state_into(state, command);
                    if let Some(peer) = v.take_peer_state() {
                        peers.push(peer);
                    }
                });
                for peer in peers.drain(..) {
                    self.send_peer_state(peer);
                }
                self.peers_sent = peers;
            }
        }
    }

    /// The control steps of states with strictly increasing ids, on the pool; the commands
    /// and peer states are then handed on in state order, as on one thread.
    fn parallel_control_steps(&mut self, pool: &rayon::ThreadPool, plant: &mut Plant) {
        use rayon::prelude::*;
        let mut outputs = self.take_outputs();
        let states = &self.states;
        let vehicles = &mut self.vehicles;
        pool.install(|| {
            // Strictly increasing ids: each vehicle is borrowed once. When every vehicle has a
            // state, the i-th state is vehicle i's and the vehicles split without a list.
            if states.len() == vehicles.len() {
                outputs.run(vehicles.par_iter_mut(), states);
            } else {
                let mut refs = select_mut(vehicles, states);
                outputs.run(refs.par_iter_mut().map(|v| &mut **v), states);
            }
        });
        self.states.clear();
        // The commands are counted at once (counts within a tick do not depend on their order).
        self.ledger.count_n(
            MessageClass::SensorActuator,
            size_of::<CommandMsg>(),
            outputs.commands.len() + outputs.answers.len(),
        );
        self.apply_outputs(plant, outputs);
    }

    /// The buffers of a parallel step, reused from the last tick.
    fn take_outputs(&mut self) -> StepOutputs {
        StepOutputs {
            peers_heard: self.peers_heard,
            commands: std::mem::take(&mut self.commands),
            answers: std::mem::take(&mut self.answers),
        }
    }

    /// Actuates a parallel step's commands in vehicle order, sends its peer states, and keeps
    /// the buffers for the next tick.
    fn apply_outputs(&mut self, plant: &mut Plant, outputs: StepOutputs) {
        let StepOutputs {
            commands, answers, ..
        } = outputs;
        plant.actuate_all(&commands);
        for (command, peer) in &answers {
            plant.actuate(command);
            if let Some(peer) = peer {
                self.send_peer_state(*peer);
            }
        }
        (self.commands, self.answers) = (commands, answers);
    }

    fn send_peer_state(&mut self, peer: PeerStateMsg) {
        // Counted when sent, once per receiver, as the iceoryx2 runtime counts it.
        let listeners = usize::from(self.coordinator.listens_to_peers())
            + self.listeners.get(peer.from as usize).map_or(0, Vec::len);
        self.ledger.count_n(
            MessageClass::Coordination,
            size_of::<PeerStateMsg>(),
            listeners,
        );
        match self.radio.as_mut() {
            None => self.peer_states.push(peer),
            // One offer per receiver, in the order an ideal link delivers them.
            Some(radio) => {
                if self.coordinator.listens_to_peers() {
                    radio.send_peer(Node::Coordinator, peer);
                }
                for &j in self.listeners.get(peer.from as usize).into_iter().flatten() {
                    radio.send_peer(Node::Vehicle(j), peer);
                }
            }
        }
    }

    /// Hands on the updates of this sync (and earlier ones now due) over the radio; returns
    /// the first tick at which one still on the air falls due.
    pub(crate) fn pass_updates_over_radio(
        &mut self,
        tick: u64,
        updates: &mut Vec<VirtualPointMsg>,
    ) -> u64 {
        let Some(radio) = self.radio.as_mut() else {
            return u64::MAX;
        };
        for update in updates.drain(..) {
            radio.send_update(tick, update);
        }
        radio.take_updates(tick, updates);
        radio.next_update_due()
    }
}

/// Where parallel control steps put their answers (buffers kept between ticks).
struct StepOutputs {
    peers_heard: bool,
    /// The commands, when nobody hears peer states.
    commands: Vec<CommandMsg>,
    /// The commands and peer states, when somebody does.
    answers: Vec<(CommandMsg, Option<PeerStateMsg>)>,
}

impl StepOutputs {
    /// Runs the i-th vehicle's control step on the i-th state, in parallel, keeping the order.
    fn run<'a>(
        &mut self,
        vehicles: impl rayon::iter::IndexedParallelIterator<Item = &'a mut Vehicle>,
        states: &[StateMsg],
    ) {
        use rayon::prelude::*;
        self.run_with(vehicles.zip(states.par_iter().copied()));
    }

    /// Runs each vehicle's control step on the state paired with it, in parallel, keeping the
    /// order.
    fn run_with<'a>(
        &mut self,
        steps: impl rayon::iter::IndexedParallelIterator<Item = (&'a mut Vehicle, StateMsg)>,
    ) {
        use rayon::prelude::*;
        /// Control steps per task: enough to amortise rayon's hand-off.
        const MIN_STEPS_PER_TASK: usize = 128;
        self.commands.clear();
        self.answers.clear();
        let steps = steps.with_min_len(MIN_STEPS_PER_TASK);
        if self.peers_heard {
            self.answers.par_extend(steps.map(|(v, s)| {
                let command = v.on_state(&s);
                (command, v.take_peer_state())
            }));
        } else {
            self.commands.par_extend(steps.map(|(v, s)| {
                let command = v.on_state(&s);
                // Nobody hears it (see `InProcessLink::peers_heard`): dropped, as sending it
                // would be.
                let _ = v.take_peer_state();
                command
            }));
        }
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

/// For each sender, the vehicles that listen to its peer states, in id order.
fn listeners_of(vehicles: &[Vehicle]) -> Vec<Vec<u32>> {
    let mut listeners = vec![Vec::new(); vehicles.len()];
    for v in vehicles {
        for j in v.neighbours() {
            if let Some(l) = listeners.get_mut(j as usize) {
                l.push(v.id());
            }
        }
    }
    for l in &mut listeners {
        l.dedup();
    }
    listeners
}

impl PlantLink for InProcessLink {
    type Error = Infallible;

    fn begin_tick(&mut self, tick: u64, t_s: f64) {
        self.ledger.at(t_s);
        if self.peers_heard {
            // A vehicle that closed its ring over a lost neighbour listens to a new one.
            let mut changed = false;
            for v in &mut self.vehicles {
                changed |= v.take_neighbours_changed();
            }
            if changed {
                self.listeners = listeners_of(&self.vehicles);
            }
        }
        if let Some(radio) = self.radio.as_mut() {
            let mut due = std::mem::take(&mut self.due_peers);
            radio.take_peers(tick, &mut due);
            for (to, msg) in due.drain(..) {
                log_delivery(&mut self.messages, Delivery::peer(&msg, to, tick));
                match to {
                    Node::Coordinator => self.coordinator.on_peer_state(&msg),
                    Node::Vehicle(j) => {
                        if let Some(v) = self.vehicles.get_mut(j as usize) {
                            v.on_peer_state(&msg);
                        }
                    }
                }
            }
            self.due_peers = due;
        }
        // Sender order, like the fixed order in which a process drains its subscriptions.
        for msg in self.peer_states.drain(..) {
            if self.coordinator.listens_to_peers() {
                log_delivery(
                    &mut self.messages,
                    Delivery::peer(&msg, Node::Coordinator, tick),
                );
                self.coordinator.on_peer_state(&msg);
            }
            for &j in self.listeners.get(msg.from as usize).into_iter().flatten() {
                log_delivery(
                    &mut self.messages,
                    Delivery::peer(&msg, Node::Vehicle(j), tick),
                );
                self.vehicles[j as usize].on_peer_state(&msg);
            }
        }
        self.log_undelivered();
    }

    fn sync_coordinator(&mut self, clock: &ClockMsg) -> Result<u64, Infallible> {
        self.ledger
            .count(MessageClass::Clock, size_of::<ClockMsg>());
        let tick = clock.header.tick;
        let next_tick = self.coordinator.on_clock(tick, &mut self.updates);
        self.ledger
            .count(MessageClass::Clock, size_of::<ClockAckMsg>());
        self.ledger.count_n(
            MessageClass::Coordination,
            size_of::<VirtualPointMsg>(),
            self.updates.len(),
        );
        let mut updates = std::mem::take(&mut self.updates);
        let on_the_air = self.pass_updates_over_radio(tick, &mut updates);
        for update in updates.drain(..) {
            if let Some(vehicle) = self.vehicles.get_mut(update.vehicle as usize) {
                vehicle.on_virtual_point(&update);
                self.log_update_delivered(&update, tick);
            }
        }
        self.updates = updates;
        self.log_undelivered();
        Ok(next_tick.min(on_the_air))
    }

    fn send_state(&mut self, state: &StateMsg) -> Result<(), Infallible> {
        self.ledger
            .count(MessageClass::SensorActuator, size_of::<StateMsg>());
        self.states.push(*state);
        Ok(())
    }

    fn send_states(&mut self, plant: &mut Plant) -> Result<(), Infallible> {
        if self.states.is_empty() && plant.vehicles() == self.vehicles.len() {
            // Every vehicle answers at once, so `collect_commands` finds no state left.
            self.answer_every_vehicle(plant);
            return Ok(());
        }
        let before = self.states.len();
        plant.sense_all(&mut self.states);
        // One count per state, as `send_state` makes, in one addition.
        self.ledger.count_n(
            MessageClass::SensorActuator,
            size_of::<StateMsg>(),
            self.states.len() - before,
        );
        Ok(())
    }

    fn collect_commands(&mut self, plant: &mut Plant) -> Result<(), Infallible> {
        self.control_steps(plant);
        Ok(())
    }
}
