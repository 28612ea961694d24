//! The two ends of one ping-pong case: the payloads ([`Probe`]: 64 bytes, or a virtual-point
//! update), and the ports each implementation sends and receives them on ([`Side`]: raw
//! iceoryx2, this project's transport, or the virtual-point channel as the roles use it).
use super::{raw, BenchIpcError, Implementation, Result, CAPS};
use crate::engine::accounting::latency::LatencyRecorder;
use crate::engine::accounting::messages::{Ledger, MessageClass};
use crate::engine::ipc::{
    monotonic_ns, Endpoint, Receiver, RunScope, Sender, WaitMode, WaitOutcome,
};
use crate::roles::messages::{Header, VirtualPointMsg, COORDINATOR_ID, LAW_LOITER};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;
use std::fmt::Debug;
use std::mem::size_of;
use std::time::{Duration, Instant};

/// Exactly 64 bytes of payload.
#[derive(Debug, Clone, Copy, Default, ZeroCopySend)]
#[repr(C)]
pub(super) struct Ping64 {
    seq: u64,
    stop: u64,
    pad: [u64; 6],
}

/// A message that can carry a ping: a sequence number and a stop mark.
pub(super) trait Probe: ZeroCopySend + Copy + Debug + 'static {
    fn probe(seq: u64, stop: bool) -> Self;
    fn seq(&self) -> u64;
    fn is_stop(&self) -> bool;
}

impl Probe for Ping64 {
    fn probe(seq: u64, stop: bool) -> Self {
        Ping64 {
            seq,
            stop: u64::from(stop),
            pad: [0; 6],
        }
    }

    fn seq(&self) -> u64 {
        self.seq
    }

    fn is_stop(&self) -> bool {
        self.stop != 0
    }
}

impl Probe for VirtualPointMsg {
    /// A loiter law, as the coordinator sends most often; the stop mark is tick `u64::MAX`,
    /// which no run reaches.
    fn probe(seq: u64, stop: bool) -> Self {
        VirtualPointMsg {
            header: Header::new(COORDINATOR_ID, seq, if stop { u64::MAX } else { seq }),
            vehicle: 0,
            law: LAW_LOITER,
            stage: 0,
            turn: 1,
            point_x_m: 100.0,
            point_y_m: -50.0,
            from_x_m: 0.0,
            from_y_m: 0.0,
            radius_m: 150.0,
            t_start_s: 0.0,
            s_start_m: 0.0,
            speed_mps: 20.0,
        }
    }

    fn seq(&self) -> u64 {
        self.header.seq
    }

    fn is_stop(&self) -> bool {
        self.header.tick == u64::MAX
    }
}

/// One side of the ping-pong, whichever implementation carries it.
pub(super) trait Side<M> {
    fn send(&mut self, message: &M) -> Result<()>;
    /// Blocks (by the side's waiting mode) until a message arrives; `None` on timeout.
    fn recv(&mut self, timeout: Duration) -> Result<Option<M>>;
}

/// Raw iceoryx2 ports; the listener stays attached to the WaitSet for the whole run, the way a
/// hand-written single-purpose loop would do it.
pub(super) struct RawSide<'a, 'g, M: Probe> {
    pub(super) publisher: &'a Publisher<ipc::Service, M, ()>,
    pub(super) subscriber: &'a Subscriber<ipc::Service, M, ()>,
    /// Event mode only.
    pub(super) event: Option<RawEvent<'a, 'g>>,
}

pub(super) struct RawEvent<'a, 'g> {
    notifier: &'a Notifier<ipc::Service>,
    listener: &'a Listener<ipc::Service>,
    waitset: &'a WaitSet<ipc::Service>,
    guard: &'g WaitSetGuard<'a, 'a, ipc::Service>,
}

/// Builds the raw ports and lends them to `f`.
pub(super) fn with_raw_side<M: Probe>(
    id: &str,
    mode: WaitMode,
    outgoing: &str,
    incoming: &str,
    f: &mut dyn FnMut(&mut dyn Side<M>) -> Result<()>,
) -> Result<()> {
    let node = NodeBuilder::new()
        .create::<ipc::Service>()
        .map_err(raw("creating the node"))?;
    let name = |channel: &str| {
        ServiceName::new(&format!("uavbs-raw/{id}/{channel}")).map_err(raw("naming a service"))
    };
    let (out_name, in_name) = (name(outgoing)?, name(incoming)?);
    let pubsub = |name: &ServiceName| {
        node.service_builder(name)
            .publish_subscribe::<M>()
            .max_publishers(CAPS.publishers)
            .max_subscribers(CAPS.subscribers)
            .subscriber_max_buffer_size(CAPS.buffer)
            .open_or_create()
            .map_err(raw("opening a publish-subscribe service"))
    };
    let publisher = pubsub(&out_name)?
        .publisher_builder()
        .create()
        .map_err(raw("creating the publisher"))?;
    let subscriber = pubsub(&in_name)?
        .subscriber_builder()
        .buffer_size(CAPS.buffer)
        .create()
        .map_err(raw("creating the subscriber"))?;
    match mode {
        WaitMode::Spin => f(&mut RawSide {
            publisher: &publisher,
            subscriber: &subscriber,
            event: None,
        }),
        WaitMode::Event => {
            // The same event-id range as `uavbs::engine::ipc` (iceoryx2's default of 255 makes
            // every listener drain walk 256 counters), so that the comparison isolates the layer.
            let event = |name: &ServiceName| {
                node.service_builder(name)
                    .event()
                    .event_id_max_value(7)
                    .open_or_create()
                    .map_err(raw("opening an event service"))
            };
            let notifier = event(&out_name)?
                .notifier_builder()
                .create()
                .map_err(raw("creating the notifier"))?;
            let listener = event(&in_name)?
                .listener_builder()
                .create()
                .map_err(raw("creating the listener"))?;
            let waitset = WaitSetBuilder::new()
                .create::<ipc::Service>()
                .map_err(raw("creating the WaitSet"))?;
            let guard = waitset
                .attach_notification(&listener)
                .map_err(raw("attaching the listener"))?;
            let event = RawEvent {
                notifier: &notifier,
                listener: &listener,
                waitset: &waitset,
                guard: &guard,
            };
            f(&mut RawSide {
                publisher: &publisher,
                subscriber: &subscriber,
                event: Some(event),
            })
        }
    }
}

impl<M: Probe> Side<M> for RawSide<'_, '_, M> {
    fn send(&mut self, message: &M) -> Result<()> {
        self.publisher
            .loan_uninit()
            .map_err(raw("loaning a sample"))?
            .write_payload(*message)
            .send()
            .map_err(raw("sending"))?;
        if let Some(event) = &self.event {
            event.notifier.notify().map_err(raw("notifying"))?;
        }
        Ok(())
    }

    fn recv(&mut self, timeout: Duration) -> Result<Option<M>> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(sample) = self.subscriber.receive().map_err(raw("receiving"))? {
                return Ok(Some(*sample));
            }
            let now = Instant::now();
            if now >= deadline {
                return Ok(None);
            }
            match &self.event {
                None => std::hint::spin_loop(),
                Some(event) => {
                    let run = event
                        .waitset
                        .wait_and_process_once_with_timeout(
                            |attachment| {
                                if attachment.has_event_from(event.guard) {
                                    let _ = event.listener.try_wait(|_| {});
                                }
                                CallbackProgression::Continue
                            },
                            deadline - now,
                        )
                        .map_err(raw("waiting"))?;
                    // Any non-fatal signal (SIGCHLD, SIGCONT, ...) interrupts the wait: wait
                    // again, as the project's transport does; only SIGINT/SIGTERM end it.
                    if matches!(run, WaitSetRunResult::TerminationRequest) {
                        return Err(BenchIpcError::Protocol("terminated by a signal".into()));
                    }
                }
            }
        }
    }
}

/// The project's transport: one endpoint, one sender, one receiver.
pub(super) struct OurSide<M: Probe> {
    pub(super) endpoint: Endpoint,
    pub(super) tx: Sender<M>,
    pub(super) rx: Receiver<M>,
}

impl<M: Probe> OurSide<M> {
    pub(super) fn new(
        id: &str,
        mode: WaitMode,
        role: &str,
        outgoing: &str,
        incoming: &str,
    ) -> Result<Self> {
        let scope = RunScope::new(id)?;
        let endpoint = Endpoint::with_wait_mode(&scope, role, mode)?;
        let rx = endpoint.subscriber::<M>(incoming, CAPS)?;
        let tx = endpoint.publisher::<M>(outgoing, CAPS)?;
        Ok(Self { endpoint, tx, rx })
    }
}

impl<M: Probe> Side<M> for OurSide<M> {
    fn send(&mut self, message: &M) -> Result<()> {
        self.tx.send(message)?;
        Ok(())
    }

    fn recv(&mut self, timeout: Duration) -> Result<Option<M>> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(value) = self.rx.try_recv()? {
                return Ok(Some(value));
            }
            let left = deadline.saturating_duration_since(Instant::now());
            match self.endpoint.wait_any(&[&self.rx], left)? {
                WaitOutcome::Ready(_) => {}
                WaitOutcome::Timeout => return Ok(None),
                WaitOutcome::Terminated => {
                    return Err(BenchIpcError::Protocol("terminated by a signal".into()))
                }
            }
        }
    }
}

/// The virtual-point channel with the per-message work of the role processes: the coordinator
/// counts each update in its [`Ledger`] and stamps `header.send_ns` right before sending; the
/// vehicle records each received update's one-way latency in its [`LatencyRecorder`].
pub(super) struct VirtualPointSide {
    pub(super) channel: OurSide<VirtualPointMsg>,
    pub(super) sent: Ledger,
    pub(super) latency: LatencyRecorder,
}

impl Side<VirtualPointMsg> for VirtualPointSide {
    fn send(&mut self, message: &VirtualPointMsg) -> Result<()> {
        self.sent
            .count(MessageClass::Coordination, size_of::<VirtualPointMsg>());
        let mut update = *message;
        update.header.send_ns = monotonic_ns();
        self.channel.tx.send_at(&update, update.header.send_ns)?;
        Ok(())
    }

    fn recv(&mut self, timeout: Duration) -> Result<Option<VirtualPointMsg>> {
        let received = self.channel.recv(timeout)?;
        if let Some(update) = &received {
            self.latency.record(
                MessageClass::Coordination,
                update.header.send_ns,
                monotonic_ns(),
            );
        }
        Ok(received)
    }
}

/// `(role, outgoing channel, incoming channel)` of the parent or the child.
pub(super) fn ends(parent: bool) -> (&'static str, &'static str, &'static str) {
    match parent {
        true => ("parent", "ping", "pong"),
        false => ("child", "pong", "ping"),
    }
}

/// Builds this process's side of a case and lends it to `f`.
pub(super) fn with_side<M: Probe>(
    implementation: Implementation,
    mode: WaitMode,
    id: &str,
    parent: bool,
    f: &mut dyn FnMut(&mut dyn Side<M>) -> Result<()>,
) -> Result<()> {
    let (role, outgoing, incoming) = ends(parent);
    match implementation {
        Implementation::Raw => with_raw_side(id, mode, outgoing, incoming, f),
        Implementation::Ours => f(&mut OurSide::new(id, mode, role, outgoing, incoming)?),
    }
}
