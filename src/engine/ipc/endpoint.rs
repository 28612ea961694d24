//! One process's presence in a run: an iceoryx2 node, the channels it opens, waiting, liveness.

use std::fmt::{self, Debug};
use std::time::{Duration, Instant};

use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;

use super::channel::{open_event, open_pubsub, Capacity, FanIn, Receiver, Sender, SAMPLE_EVENT};
use super::error::{hint_for, IpcError, Result};
use super::scope::RunScope;
use super::wait::{
    latch_termination, poll, termination_latched, PollResult, ReadyMask, WaitMode, WaitOutcome,
    Waitable,
};

/// epoll takes its timeout as an i32 of milliseconds; longer waits are done in slices.
const MAX_WAIT_SLICE: Duration = Duration::from_secs(3600);
/// Spin iterations between clock/termination checks (a poll of one receiver is ~0.1 µs).
const SPIN_CHECK_EVERY: u32 = 256;
/// Spin iterations between draining listener sockets (notifications from `Event` senders and
/// dead-peer events would otherwise pile up).
const SPIN_ABSORB_EVERY: u32 = 4096;

/// Nodes of this run seen by one [`Endpoint::scan_peers`] call.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct PeerScan {
    /// Full names of the live nodes of this run, this endpoint's own included.
    pub alive: Vec<String>,
    /// Full names of the nodes of this run whose process died; this call removed their stale
    /// resources (or found another process doing it).
    pub dead: Vec<String>,
    /// The live nodes of `alive` with the process that created each: a name proves nothing
    /// (any process of the user may take it), the pid of a process one started does.
    pub alive_nodes: Vec<LiveNode>,
}

/// A live node of the run and the process that owns it.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord)]
pub struct LiveNode {
    /// Full node name, `uavbs/{run}/{role}`.
    pub name: String,
    /// The owner's process id.
    pub pid: u32,
}

impl PeerScan {
    /// Whether process `pid` has a live node named `name` (any process, for `pid` 0).
    pub fn is_alive(&self, name: &str, pid: u32) -> bool {
        match pid {
            0 => self.alive.iter().any(|n| n == name),
            _ => self
                .alive_nodes
                .iter()
                .any(|node| node.name == name && node.pid == pid),
        }
    }
}

/// A process's presence in a run: owns one iceoryx2 node named `uavbs/{run}/{role}` and creates
/// the channel ends of that process. Owned by one thread, like the ports it creates.
///
/// Creating an endpoint installs iceoryx2's signal handlers for the whole process (they are
/// installed lazily otherwise): from then on SIGINT and SIGTERM no longer end the process; they
/// make [`wait_any`](Self::wait_any) return [`WaitOutcome::Terminated`] and
/// [`termination_requested`](Self::termination_requested) return true. Role loops must check one
/// of them; a supervisor that needs a hard stop must use SIGKILL.
pub struct Endpoint {
    scope: RunScope,
    node_name: String,
    mode: WaitMode,
    node: Node<ipc::Service>,
    /// Never has attachments: waiting on it only checks iceoryx2's signal slot (no syscall).
    probe: WaitSet<ipc::Service>,
}

impl Endpoint {
    /// An endpoint that waits with [`WaitMode::Event`].
    pub fn new(scope: &RunScope, role: &str) -> Result<Self> {
        Self::with_wait_mode(scope, role, WaitMode::Event)
    }

    /// An endpoint that waits with `mode` (which also decides whether its senders notify).
    pub fn with_wait_mode(scope: &RunScope, role: &str, mode: WaitMode) -> Result<Self> {
        let node_name = scope.node_name(role)?;
        let iceoryx_name = NodeName::new(&node_name).map_err(|e| IpcError::InvalidName {
            what: "node name",
            value: node_name.clone(),
            allowed: format!("iceoryx2 rejected it ({e:?}); use a shorter role name"),
        })?;
        let config = scope.iceoryx_config()?;
        scope.make_private(&config)?;
        let node = NodeBuilder::new()
            .name(&iceoryx_name)
            .config(&config)
            .create::<ipc::Service>()
            .map_err(|e| {
                let detail = format!("{e:?}");
                let hint = hint_for(&detail);
                IpcError::Node {
                    node: node_name.clone(),
                    detail,
                    hint,
                }
            })?;
        let wait_error = |e: &dyn Debug| {
            let detail = format!("{e:?}");
            let hint = hint_for(&detail);
            IpcError::Wait {
                node: node_name.clone(),
                detail,
                hint,
            }
        };
        let probe = WaitSetBuilder::new()
            .create::<ipc::Service>()
            .map_err(|e| wait_error(&e))?;
        let endpoint = Self {
            scope: scope.clone(),
            node_name,
            mode,
            node,
            probe,
        };
        // The first check installs iceoryx2's handlers: do it now, so that a SIGTERM between
        // here and the first wait is reported instead of killing the process.
        endpoint.termination_requested();
        Ok(endpoint)
    }

    /// Full node name, `uavbs/{run}/{role}`.
    pub fn node_name(&self) -> &str {
        &self.node_name
    }

    /// The run this endpoint belongs to.
    pub fn scope(&self) -> &RunScope {
        &self.scope
    }

    /// How this endpoint waits.
    pub fn wait_mode(&self) -> WaitMode {
        self.mode
    }

    /// A sender on `channel` (service `uavbs/{run}/{channel}`), opening or creating the channel
    /// with `caps`. In [`WaitMode::Event`] it also opens the paired event service and notifies
    /// after each sample.
    pub fn publisher<T: ZeroCopySend + Copy + Debug + 'static>(
        &self,
        channel: &str,
        caps: Capacity,
    ) -> Result<Sender<T>> {
        caps.check(channel)?;
        let service = self.scope.service_name(channel)?;
        let pubsub = open_pubsub::<T>(&self.node, &service, &caps)?;
        let event = match self.mode {
            WaitMode::Event => Some(open_event(&self.node, &service, &caps)?),
            WaitMode::Spin => None,
        };
        Sender::create(service, &pubsub, event.as_ref(), SAMPLE_EVENT)
    }

    /// A sender on `channel` (lane of a [`FanIn`]) that notifies the fan-in's shared wake-up
    /// channel `wake` instead of an event service of its own. `caps` sizes the lane (a
    /// [`Capacity::publishers`] of 1 makes it a sole-publisher channel), `wake_caps` the
    /// wake-up (every lane's sender is one of its notifiers).
    pub fn lane_publisher<T: ZeroCopySend + Copy + Debug + 'static>(
        &self,
        channel: &str,
        caps: Capacity,
        wake: &str,
        wake_caps: Capacity,
    ) -> Result<Sender<T>> {
        caps.check(channel)?;
        wake_caps.check(wake)?;
        let service = self.scope.service_name(channel)?;
        let pubsub = open_pubsub::<T>(&self.node, &service, &caps)?;
        let event = match self.mode {
            WaitMode::Event => Some(open_event(
                &self.node,
                &self.scope.service_name(wake)?,
                &wake_caps,
            )?),
            WaitMode::Spin => None,
        };
        Sender::create(service, &pubsub, event.as_ref(), SAMPLE_EVENT)
    }

    /// The receiving ends of `channels` (lanes 0, 1, … in that order) behind one wake-up
    /// listener on `wake`; see [`FanIn`]. Sizes as for [`lane_publisher`](Self::lane_publisher).
    pub fn fan_in<T: ZeroCopySend + Copy + Debug + 'static>(
        &self,
        channels: &[String],
        caps: Capacity,
        wake: &str,
        wake_caps: Capacity,
    ) -> Result<FanIn<T>> {
        wake_caps.check(wake)?;
        let mut lanes = Vec::with_capacity(channels.len());
        for channel in channels {
            caps.check(channel)?;
            let service = self.scope.service_name(channel)?;
            let pubsub = open_pubsub::<T>(&self.node, &service, &caps)?;
            lanes.push((service, pubsub));
        }
        let wake_service = self.scope.service_name(wake)?;
        let event = open_event(&self.node, &wake_service, &wake_caps)?;
        FanIn::create(lanes, wake_service, &event, &caps)
    }

    /// A receiver on `channel`, opening or creating the channel with `caps`; its buffer holds
    /// `caps.buffer` samples and it asks for `caps.history` old ones on connecting.
    pub fn subscriber<T: ZeroCopySend + Copy + Debug + 'static>(
        &self,
        channel: &str,
        caps: Capacity,
    ) -> Result<Receiver<T>> {
        caps.check(channel)?;
        let service = self.scope.service_name(channel)?;
        let pubsub = open_pubsub::<T>(&self.node, &service, &caps)?;
        let event = open_event(&self.node, &service, &caps)?;
        Receiver::create(service, &pubsub, &event, &caps)
    }

    /// Waits until one of `receivers` has buffered samples, `timeout` passes, or SIGINT/SIGTERM
    /// arrives. Returns at once if data is already buffered. With no receivers it sleeps for
    /// `timeout` (still returning on a termination signal), which paces a tick loop.
    ///
    /// [`WaitMode::Event`] sleeps in epoll on the receivers' event listeners (each receiver is
    /// registered with its thread's epoll on its first wait and stays so until dropped);
    /// [`WaitMode::Spin`] polls the buffers.
    /// Like [`wait_any`](Self::wait_any), but first yields the CPU for up to `spin` while
    /// checking the buffers, so that an answer due within microseconds (the other processes of
    /// a lockstep tick, running on this core or the other) is taken without this process
    /// falling asleep and being woken again.
    pub fn wait_any_yielding(
        &self,
        receivers: &[&dyn Waitable],
        timeout: Duration,
        spin: Duration,
    ) -> Result<WaitOutcome> {
        if !spin.is_zero() && self.mode == WaitMode::Event {
            let until = Instant::now() + spin.min(timeout);
            loop {
                let ready = pending(receivers);
                if !ready.is_empty() {
                    return Ok(WaitOutcome::Ready(ready));
                }
                if Instant::now() >= until {
                    break;
                }
                std::thread::yield_now();
            }
        }
        self.wait_any(receivers, timeout)
    }

    pub fn wait_any(&self, receivers: &[&dyn Waitable], timeout: Duration) -> Result<WaitOutcome> {
        if receivers.len() > ReadyMask::CAPACITY {
            return Err(IpcError::TooManyReceivers {
                count: receivers.len(),
                max: ReadyMask::CAPACITY,
            });
        }
        if self.termination_requested() {
            return Ok(WaitOutcome::Terminated);
        }
        let ready = pending(receivers);
        if !ready.is_empty() {
            return Ok(WaitOutcome::Ready(ready));
        }
        // `None`: the timeout is too long to represent, i.e. wait for ever.
        let deadline = Instant::now().checked_add(timeout);
        if receivers.is_empty() {
            return self.sleep(deadline);
        }
        match self.mode {
            WaitMode::Event => self.wait_event(receivers, deadline),
            WaitMode::Spin => Ok(self.wait_spin(receivers, deadline)),
        }
    }

    /// Whether SIGINT or SIGTERM has arrived in this process (since its first endpoint was
    /// created). Once true, true for good. For role loops that do not wait in `wait_any`.
    pub fn termination_requested(&self) -> bool {
        if termination_latched() {
            return true;
        }
        // On a WaitSet without attachments iceoryx2 checks its signal slot first and reports a
        // termination request; otherwise it fails with `NoAttachments`, which means "none".
        if let Ok(WaitSetRunResult::TerminationRequest) = self
            .probe
            .wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, Duration::ZERO)
        {
            latch_termination();
        }
        termination_latched()
    }

    /// Lists the nodes of this run and removes the stale resources of the dead ones, which
    /// releases their ports (so that restarted processes fit in the capacity) and makes iceoryx2
    /// send the dead-notifier event to every listener on a channel where the dead process had a
    /// sender (counted in [`ReceiverStats::peer_deaths`](super::ReceiverStats::peer_deaths)).
    ///
    /// Cost: `Node::list` reads the state of every node of the run's iceoryx2 domain (only this
    /// run's nodes, thanks to the per-run prefix), ≈77 ms for 500 nodes on the development
    /// machine. Rate-limit it (e.g. ≤ 1 Hz, or when a heartbeat is overdue or `peer_deaths`
    /// moved); never call it per tick.
    ///
    /// A dead node is reported only by the scan that finds it before its cleanup is complete.
    /// This is the only dead-node cleanup of a run: iceoryx2's own (on node creation and
    /// destruction and on service open) is off, see [`RunScope`]. A caller that must not miss
    /// a death should also compare the `alive` sets of successive scans, or rely on the
    /// launcher's `waitpid`.
    pub fn scan_peers(&self) -> Result<PeerScan> {
        let prefix = self.scope.node_prefix();
        let mut scan = PeerScan::default();
        let mut cleanup_failures = Vec::new();
        Node::<ipc::Service>::list(self.node.config(), |state| {
            match state {
                NodeState::Alive(view) => {
                    if let Some(name) = scoped_name(view.details(), &prefix) {
                        let pid = view
                            .details()
                            .as_ref()
                            .map_or(0, |d| d.process_id().value() as u32);
                        scan.alive_nodes.push(LiveNode {
                            name: name.clone(),
                            pid,
                        });
                        scan.alive.push(name);
                    }
                }
                NodeState::Dead(view) => {
                    if let Some(name) = scoped_name(view.details(), &prefix) {
                        match view.try_remove_stale_resources() {
                            Ok(())
                            | Err(iceoryx2::node::NodeCleanupFailure::ResourcesAlreadyCleanedUp)
                            | Err(iceoryx2::node::NodeCleanupFailure::AnotherInstanceIsCleaningUpTheNode) => {}
                            Err(e) => cleanup_failures.push(format!("{name}: {e:?}")),
                        }
                        scan.dead.push(name);
                    }
                }
                // Not ours to judge: other users' nodes, or half-created ones.
                NodeState::Inaccessible(_) | NodeState::Undefined(_) => {}
            }
            CallbackProgression::Continue
        })
        .map_err(|e| {
            let detail = format!("{e:?}");
            let hint = hint_for(&detail);
            IpcError::NodeList { node: self.node_name.clone(), detail, hint }
        })?;
        for failure in &cleanup_failures {
            tracing::warn!(node = %self.node_name, "cleanup of a dead peer failed: {failure}");
        }
        scan.alive.sort();
        scan.alive_nodes.sort();
        scan.dead.sort();
        Ok(scan)
    }

    /// The `dead` part of [`scan_peers`](Self::scan_peers) (same cost and caveats).
    pub fn dead_peers(&self) -> Result<Vec<String>> {
        Ok(self.scan_peers()?.dead)
    }

    fn wait_error(&self, e: &dyn Debug) -> IpcError {
        let detail = format!("{e:?}");
        let hint = hint_for(&detail);
        IpcError::Wait {
            node: self.node_name.clone(),
            detail,
            hint,
        }
    }

    fn wait_event(
        &self,
        receivers: &[&dyn Waitable],
        deadline: Option<Instant>,
    ) -> Result<WaitOutcome> {
        loop {
            let Some(slice) = remaining(deadline) else {
                return Ok(WaitOutcome::Timeout);
            };
            match poll(receivers, slice).map_err(|e| self.wait_error(&e))? {
                // Any handled signal interrupts epoll; only SIGINT/SIGTERM mean "stop".
                PollResult::Interrupted => {
                    if self.termination_requested() {
                        return Ok(WaitOutcome::Terminated);
                    }
                }
                PollResult::Woken(woken) if woken.is_empty() => {
                    // Timed out. iceoryx2 0.10 coalesces wake-ups: a notifier sends no datagram
                    // while the listener is marked "notified". A listener drain that races
                    // with a notifier can consume its datagram yet leave the mark set; from
                    // then on no notifier sends, and epoll never fires. Draining resets the
                    // mark, so every timeout drains every receiver; one that has data now had
                    // its wake-up lost (a lockstep fleet once crawled at one tick per 100 ms
                    // slice for the rest of its run).
                    for receiver in receivers {
                        receiver.absorb();
                    }
                    let ready = pending(receivers);
                    for index in ready.iter() {
                        receivers[index].missed_wakeup();
                    }
                    if !ready.is_empty() {
                        return Ok(WaitOutcome::Ready(ready));
                    }
                    continue;
                }
                PollResult::Woken(woken) => {
                    for index in woken.iter() {
                        receivers[index].absorb();
                    }
                }
            }
            let ready = pending(receivers);
            if !ready.is_empty() {
                return Ok(WaitOutcome::Ready(ready));
            }
        }
    }

    fn wait_spin(&self, receivers: &[&dyn Waitable], deadline: Option<Instant>) -> WaitOutcome {
        let mut spins: u32 = 0;
        loop {
            let ready = pending(receivers);
            if !ready.is_empty() {
                return WaitOutcome::Ready(ready);
            }
            spins = spins.wrapping_add(1);
            if spins.is_multiple_of(SPIN_CHECK_EVERY) {
                if self.termination_requested() {
                    return WaitOutcome::Terminated;
                }
                if remaining(deadline).is_none() {
                    return WaitOutcome::Timeout;
                }
            }
            if spins.is_multiple_of(SPIN_ABSORB_EVERY) {
                receivers.iter().for_each(|receiver| receiver.absorb());
            }
            std::hint::spin_loop();
        }
    }

    fn sleep(&self, deadline: Option<Instant>) -> Result<WaitOutcome> {
        while let Some(slice) = remaining(deadline) {
            // `Node::wait` checks (and clears) iceoryx2's signal slot, then nanosleeps; any
            // handled signal interrupts the sleep.
            match self.node.wait(slice) {
                Ok(()) => {}
                Err(iceoryx2::node::NodeWaitFailure::TerminationRequest) => {
                    latch_termination();
                    return Ok(WaitOutcome::Terminated);
                }
                Err(iceoryx2::node::NodeWaitFailure::Interrupt) => {
                    if self.termination_requested() {
                        return Ok(WaitOutcome::Terminated);
                    }
                }
            }
        }
        Ok(if self.termination_requested() {
            WaitOutcome::Terminated
        } else {
            WaitOutcome::Timeout
        })
    }
}

impl Debug for Endpoint {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Endpoint")
            .field("node", &self.node_name)
            .field("mode", &self.mode)
            .finish()
    }
}

/// Time left until `deadline` in one wait slice; `None` once it has passed.
fn remaining(deadline: Option<Instant>) -> Option<Duration> {
    match deadline {
        None => Some(MAX_WAIT_SLICE),
        Some(deadline) => {
            let left = deadline.saturating_duration_since(Instant::now());
            (!left.is_zero()).then(|| left.min(MAX_WAIT_SLICE))
        }
    }
}

fn pending(receivers: &[&dyn Waitable]) -> ReadyMask {
    let mut mask = 0u64;
    for (index, receiver) in receivers.iter().enumerate() {
        if receiver.has_pending() {
            mask |= 1 << index;
        }
    }
    ReadyMask(mask)
}

fn scoped_name(details: &Option<iceoryx2::node::NodeDetails>, prefix: &str) -> Option<String> {
    let name = details.as_ref()?.name().as_str();
    name.starts_with(prefix).then(|| name.to_owned())
}
