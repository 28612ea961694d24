//! Typed channel ends: a [`Sender`] (publisher + notifier) and a [`Receiver`] (subscriber +
//! listener) on one pair of same-named publish-subscribe and event services.

use std::cell::Cell;
use std::fmt::{self, Debug};
use std::os::fd::RawFd;

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::event::PortFactory as EventFactory;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;

use super::error::{hint_for, IpcError, Result};
use super::wait::sealed::WaitTarget;
use super::wait::{forget_receiver, next_receiver_id, Waitable};

/// Event id a [`Sender`] notifies after each sample.
pub(crate) const SAMPLE_EVENT: EventId = EventId::new(0);
/// Event id iceoryx2 emits to the listeners of a channel when a dead process's notifier on that
/// channel is cleaned up.
pub(crate) const PEER_DEAD_EVENT: EventId = EventId::new(1);
/// Largest event id of our event services (room for later events, the bitset stays tiny).
const EVENT_ID_MAX: usize = 7;
/// A sample is copied out of shared memory and released before the next is taken: 2 borrows
/// suffice; fixed so that every process requests the same value.
const MAX_BORROWED_SAMPLES: usize = 2;
/// Upper limit for each [`Capacity`] field: catches unit mistakes before iceoryx2 sizes memory.
pub const MAX_CAPACITY: usize = 65_536;

/// Sizes of one channel, chosen by the caller from the fleet size. The first process to open a
/// channel creates it with these values; every later process must pass the same values
/// (iceoryx2 refuses to open a service that is smaller than requested).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Capacity {
    /// Publishers (= event notifiers) the channel admits over all processes.
    pub publishers: usize,
    /// Subscribers (= event listeners) the channel admits over all processes.
    pub subscribers: usize,
    /// Processes (iceoryx2 nodes) that may have the channel open at once; count every process
    /// that publishes or subscribes, plus restarts that overlap their predecessor's cleanup.
    pub nodes: usize,
    /// Samples each subscriber buffers. When full, the oldest unread sample is overwritten
    /// (safe overflow): senders never block, and receivers count what they lost.
    pub buffer: usize,
    /// Newest samples a late subscriber receives on connecting (0 = none); at most `buffer`.
    pub history: usize,
}

impl Capacity {
    /// Every one of `processes` processes both publishes and subscribes once on the channel.
    pub fn all_to_all(processes: usize, buffer: usize) -> Self {
        Self {
            publishers: processes,
            subscribers: processes,
            nodes: processes,
            buffer,
            history: 0,
        }
    }

    /// Reports the first field out of range, naming the channel.
    pub fn check(&self, channel: &str) -> Result<()> {
        let fields = [
            ("publishers", self.publishers),
            ("subscribers", self.subscribers),
            ("nodes", self.nodes),
            ("buffer", self.buffer),
        ];
        for (field, value) in fields {
            if !(1..=MAX_CAPACITY).contains(&value) {
                return Err(IpcError::InvalidCapacity {
                    channel: channel.to_owned(),
                    field,
                    value,
                    allowed: format!("must be 1..={MAX_CAPACITY}"),
                });
            }
        }
        if self.history > self.buffer {
            return Err(IpcError::InvalidCapacity {
                channel: channel.to_owned(),
                field: "history",
                value: self.history,
                allowed: format!("must be 0..=buffer ({})", self.buffer),
            });
        }
        Ok(())
    }
}

/// Travels in iceoryx2's user header in front of every payload.
#[derive(Debug, Clone, Copy, Default, ZeroCopySend)]
#[repr(C)]
pub(crate) struct WireHeader {
    /// Per-sender sequence number, from 0.
    seq: u64,
    /// CLOCK_MONOTONIC at the sender's creation: tells a receiver whether it existed before the
    /// sender's first sample (then sample 0 was meant for it).
    sender_created_ns: u64,
    /// CLOCK_MONOTONIC when the sample was sent.
    sent_at_ns: u64,
}

/// A received value with its transport metadata.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stamped<T> {
    /// The payload.
    pub value: T,
    /// Sequence number of the value at its sender (0, 1, 2, ...).
    pub seq: u64,
    /// [`monotonic_ns`] at the sender when it was sent; `monotonic_ns() - sent_at_ns` is the
    /// one-way latency (one clock for all processes of a machine).
    pub sent_at_ns: u64,
    /// The process that owns the sending port: iceoryx2 makes a port's id from its creator's
    /// pid, so a receiver can tell which process published a sample, whatever its payload says.
    pub sender_pid: u32,
}

/// CLOCK_MONOTONIC in nanoseconds: comparable between processes on one machine, unlike
/// `std::time::Instant`, which cannot be sent.
pub fn monotonic_ns() -> u64 {
    let mut now = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `now` is a valid, writable timespec; CLOCK_MONOTONIC always exists on Linux.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut now) };
    debug_assert_eq!(rc, 0);
    (now.tv_sec as u64) * 1_000_000_000 + now.tv_nsec as u64
}

/// Counters of a [`Sender`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SenderStats {
    /// Samples sent.
    pub sent: u64,
    /// Sum over sends of the receivers each reached (a send to 3 receivers adds 3).
    pub deliveries: u64,
    /// Sum over sends of the listeners woken (event mode; equals `deliveries` unless a
    /// receiver is being created or died).
    pub wakeups: u64,
}

/// Counters of a [`Receiver`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ReceiverStats {
    /// Samples taken out with `try_recv`/`drain`.
    pub received: u64,
    /// Samples that were overwritten in this receiver's buffer before it read them, counted
    /// from gaps in each sender's sequence numbers. It is exact for senders created after this
    /// receiver; for a sender that existed before, losses before the first sample this receiver
    /// got from it are not counted (they cannot be told apart from samples sent before the
    /// connection), and losses at the tail are counted only once a later sample arrives.
    pub lost: u64,
    /// Dead-notifier events seen on this channel: a process with a sender on this channel died
    /// and someone (e.g. [`Endpoint::scan_peers`](super::Endpoint::scan_peers)) cleaned it up.
    pub peer_deaths: u64,
    /// Waits that timed out although data had arrived: the sender's wake-up was lost (see
    /// `Endpoint::wait_any`); each was recovered at the end of its wait slice.
    pub missed_wakeups: u64,
}

/// Sending end of a channel. Each [`send`](Self::send) copies the value into a loaned
/// shared-memory sample (the transport itself is zero-copy), then wakes the receivers' listeners.
/// Owned by one thread (iceoryx2 ports are `!Send`).
///
/// A receiver reads samples through its connection to the sender, which it makes when it next
/// polls (`try_recv`, `has_pending`, `wait_any`). Samples outlive a dropped sender only on
/// receivers that had connected: a sender that is created, sends and is dropped before a
/// receiver polls loses those samples there, although `send` counted that receiver as reached.
/// A process that sends a last message before it exits must wait for an answer first.
pub struct Sender<T: ZeroCopySend + Copy + Debug + 'static> {
    service: String,
    publisher: Publisher<ipc::Service, T, WireHeader>,
    /// `None` in [`WaitMode::Spin`](super::WaitMode::Spin): spinning receivers need no wake-up,
    /// and the notify syscall would dominate the latency being measured.
    notifier: Option<Notifier<ipc::Service>>,
    created_ns: u64,
    stats: SenderStats,
}

impl<T: ZeroCopySend + Copy + Debug + 'static> Sender<T> {
    pub(crate) fn create(
        service: String,
        pubsub: &PubSubFactory<ipc::Service, T, WireHeader>,
        event: Option<&EventFactory<ipc::Service>>,
        event_id: EventId,
    ) -> Result<Self> {
        // Taken before the publisher exists, so that any receiver with an earlier creation time
        // was registered before this sender's first sample.
        let created_ns = monotonic_ns();
        let publisher = pubsub
            .publisher_builder()
            .max_loaned_samples(1)
            .create()
            .map_err(|e| port_error(&service, "publisher", e))?;
        let notifier = match event {
            Some(event) => Some(
                event
                    .notifier_builder()
                    .default_event_id(event_id)
                    .create()
                    .map_err(|e| port_error(&service, "notifier", e))?,
            ),
            None => None,
        };
        Ok(Self {
            service,
            publisher,
            notifier,
            created_ns,
            stats: SenderStats::default(),
        })
    }

    /// Sends a copy of `value`; returns how many receivers it reached. Never blocks: a full
    /// receiver buffer drops its oldest sample (that receiver counts it as lost).
    pub fn send(&mut self, value: &T) -> Result<usize> {
        self.send_at(value, monotonic_ns())
    }

    /// [`send`](Self::send) with the send time the caller already read (and stamped into the
    /// value's own header): one clock read per message instead of two on the hot paths.
    pub fn send_at(&mut self, value: &T, sent_at_ns: u64) -> Result<usize> {
        let mut sample = self
            .publisher
            .loan_uninit()
            .map_err(|e| send_error(&self.service, e))?;
        *sample.user_header_mut() = WireHeader {
            seq: self.stats.sent,
            sender_created_ns: self.created_ns,
            sent_at_ns,
        };
        let reached = sample
            .write_payload(*value)
            .send()
            .map_err(|e| send_error(&self.service, e))?;
        self.stats.sent += 1;
        self.stats.deliveries += reached as u64;
        let Some(notifier) = &self.notifier else {
            return Ok(reached);
        };
        let woken = notifier
            .notify()
            .map_err(|e| send_error(&self.service, e))?;
        self.stats.wakeups += woken as u64;
        Ok(reached)
    }

    /// Full service name (`uavbs/{run}/{channel}`).
    pub fn service(&self) -> &str {
        &self.service
    }

    /// Counters since creation.
    pub fn stats(&self) -> SenderStats {
        self.stats
    }
}

impl<T: ZeroCopySend + Copy + Debug + 'static> Debug for Sender<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Sender")
            .field("service", &self.service)
            .field("notifies", &self.notifier.is_some())
            .field("stats", &self.stats)
            .finish()
    }
}

/// Last sequence number seen from one sender.
#[derive(Debug, Clone, Copy)]
struct SenderTrack {
    origin: u128,
    last_seq: u64,
}

/// The subscriber half of a receiving end: takes samples out of shared memory and counts what
/// was lost. A [`Receiver`] pairs one with its own wake-up listener; a [`FanIn`] shares one
/// listener among many.
struct Inlet<T: ZeroCopySend + Copy + Debug + 'static> {
    service: String,
    subscriber: Subscriber<ipc::Service, T, WireHeader>,
    created_ns: u64,
    /// Linear search: a channel has few senders, and this beats hashing 128-bit ids.
    senders: Vec<SenderTrack>,
    received: u64,
    lost: u64,
    /// A sample `peek` took out of shared memory; the next `try_recv` returns it.
    peeked: Cell<Option<Taken<T>>>,
}

/// A sample copied out of shared memory, with what the bookkeeping needs.
#[derive(Debug, Clone, Copy)]
struct Taken<T> {
    header: WireHeader,
    value: T,
    origin: u128,
}

/// The pid inside an iceoryx2 port id (a `UniqueSystemId`: seconds, nanoseconds, pid, counter
/// as four u32 in memory order).
fn pid_of_origin(origin: u128) -> u32 {
    let bytes = origin.to_ne_bytes();
    u32::from_ne_bytes([bytes[8], bytes[9], bytes[10], bytes[11]])
}

impl<T: ZeroCopySend + Copy + Debug + 'static> Inlet<T> {
    fn create(
        service: String,
        pubsub: &PubSubFactory<ipc::Service, T, WireHeader>,
        caps: &Capacity,
    ) -> Result<Self> {
        let subscriber = pubsub
            .subscriber_builder()
            .buffer_size(caps.buffer)
            .history_request(caps.history)
            .create()
            .map_err(|e| port_error(&service, "subscriber", e))?;
        Ok(Self {
            service,
            subscriber,
            created_ns: 0,
            senders: Vec::new(),
            received: 0,
            lost: 0,
            peeked: Cell::new(None),
        })
    }

    fn try_recv_stamped(&mut self) -> Result<Option<Stamped<T>>> {
        let taken = match self.peeked.take() {
            Some(taken) => taken,
            None => match self.take_sample()? {
                Some(taken) => taken,
                None => return Ok(None),
            },
        };
        self.account(taken.origin, &taken.header);
        Ok(Some(Stamped {
            value: taken.value,
            seq: taken.header.seq,
            sent_at_ns: taken.header.sent_at_ns,
            sender_pid: pid_of_origin(taken.origin),
        }))
    }

    /// The oldest sample, copied out of shared memory (and released there at once).
    fn take_sample(&self) -> Result<Option<Taken<T>>> {
        match self.subscriber.receive() {
            Ok(Some(sample)) => Ok(Some(Taken {
                header: *sample.user_header(),
                value: *sample.payload(),
                origin: sample.origin().value(),
            })),
            Ok(None) => Ok(None),
            Err(e) => {
                let detail = format!("{e:?}");
                let hint = hint_for(&detail);
                Err(IpcError::Receive {
                    service: self.service.clone(),
                    detail,
                    hint,
                })
            }
        }
    }

    /// Whether a sample is buffered. Taking the sample now, rather than asking iceoryx2 whether
    /// there is one and taking it in `try_recv`, spares the caller a second pass over the
    /// connections (≈ 70 ns) on the path from arrival to use: a sixth of a busy-polled one-way
    /// trip.
    fn peek(&self) -> bool {
        if self.peeked.get().is_some() {
            return true;
        }
        match self.take_sample() {
            Ok(Some(taken)) => {
                self.peeked.set(Some(taken));
                true
            }
            Ok(None) => false,
            // Report "pending", so that the caller's try_recv surfaces the error instead of
            // waiting forever.
            Err(_) => true,
        }
    }

    fn account(&mut self, origin: u128, header: &WireHeader) {
        self.received += 1;
        match self.senders.iter_mut().find(|track| track.origin == origin) {
            Some(track) => {
                // `seq <= last_seq` cannot come from one publisher; ignore rather than underflow.
                if header.seq > track.last_seq {
                    self.lost += header.seq - track.last_seq - 1;
                    track.last_seq = header.seq;
                }
            }
            None => {
                if header.sender_created_ns > self.created_ns {
                    // Every sample of this sender was meant for us: the ones before this one
                    // were overwritten.
                    self.lost += header.seq;
                }
                self.senders.push(SenderTrack {
                    origin,
                    last_seq: header.seq,
                });
            }
        }
    }
}

/// Reads all pending notifications of `listener` so that its socket stops signalling; returns
/// the dead-peer events among them.
fn drain_listener(listener: &Listener<ipc::Service>) -> u64 {
    let mut deaths = 0;
    // A failed try_wait only means the notifications stay pending; the next wait retries.
    let _ = listener.try_wait(|activation| {
        if activation.id == PEER_DEAD_EVENT {
            deaths += activation.count;
        }
    });
    deaths
}

/// Receiving end of a channel. Owned by one thread (iceoryx2 ports are `!Send`).
pub struct Receiver<T: ZeroCopySend + Copy + Debug + 'static> {
    /// Key in the thread's poller (see `wait::poll`).
    id: u64,
    listener_fd: RawFd,
    inlet: Inlet<T>,
    listener: Listener<ipc::Service>,
    /// A `Cell` because `wait_any` sees receivers only through `&dyn Waitable`.
    peer_deaths: Cell<u64>,
    missed_wakeups: Cell<u64>,
}

impl<T: ZeroCopySend + Copy + Debug + 'static> Receiver<T> {
    pub(crate) fn create(
        service: String,
        pubsub: &PubSubFactory<ipc::Service, T, WireHeader>,
        event: &EventFactory<ipc::Service>,
        caps: &Capacity,
    ) -> Result<Self> {
        let mut inlet = Inlet::create(service, pubsub, caps)?;
        let listener = event
            .listener_builder()
            .create()
            .map_err(|e| port_error(&inlet.service, "listener", e))?;
        // SAFETY: only reads the number; iceoryx2 keeps this descriptor open and unchanged for
        // the listener's lifetime, which the receiver's `Drop` outlives in the poller.
        let listener_fd = unsafe { listener.file_descriptor().native_handle() };
        // Taken after the subscriber is registered: see `WireHeader::sender_created_ns`.
        inlet.created_ns = monotonic_ns();
        Ok(Self {
            id: next_receiver_id(),
            listener_fd,
            inlet,
            listener,
            peer_deaths: Cell::new(0),
            missed_wakeups: Cell::new(0),
        })
    }

    /// Takes the oldest buffered value, if any. Never blocks.
    pub fn try_recv(&mut self) -> Result<Option<T>> {
        Ok(self.try_recv_stamped()?.map(|stamped| stamped.value))
    }

    /// Like [`try_recv`](Self::try_recv), with sequence number, send time and sender.
    pub fn try_recv_stamped(&mut self) -> Result<Option<Stamped<T>>> {
        self.inlet.try_recv_stamped()
    }

    /// Calls `f` with every buffered value, oldest first; returns how many there were.
    pub fn drain(&mut self, mut f: impl FnMut(T)) -> Result<usize> {
        let mut count = 0;
        while let Some(value) = self.try_recv()? {
            f(value);
            count += 1;
        }
        Ok(count)
    }

    /// Counters since creation (consumes pending listener events first, so that
    /// `peer_deaths` is current).
    pub fn stats(&self) -> ReceiverStats {
        self.absorb_events();
        ReceiverStats {
            received: self.inlet.received,
            lost: self.inlet.lost,
            peer_deaths: self.peer_deaths.get(),
            missed_wakeups: self.missed_wakeups.get(),
        }
    }

    /// Full service name (`uavbs/{run}/{channel}`).
    pub fn service(&self) -> &str {
        &self.inlet.service
    }

    /// Reads all pending notifications so that the listener's socket stops signalling, and
    /// counts dead-peer events.
    fn absorb_events(&self) {
        let deaths = drain_listener(&self.listener);
        if deaths > 0 {
            self.peer_deaths.set(self.peer_deaths.get() + deaths);
        }
    }
}

impl<T: ZeroCopySend + Copy + Debug + 'static> Drop for Receiver<T> {
    fn drop(&mut self) {
        // Before the fields drop: the listener's descriptor must still be open for the
        // poller to unregister it.
        forget_receiver(self.id);
    }
}

impl<T: ZeroCopySend + Copy + Debug + 'static> Debug for Receiver<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Receiver")
            .field("service", &self.inlet.service)
            .field("received", &self.inlet.received)
            .field("lost", &self.inlet.lost)
            .field("peer_deaths", &self.peer_deaths.get())
            .finish()
    }
}

impl<T: ZeroCopySend + Copy + Debug + 'static> WaitTarget for Receiver<T> {
    fn wait_key(&self) -> (u64, RawFd) {
        (self.id, self.listener_fd)
    }

    fn absorb(&self) {
        self.absorb_events();
    }

    fn missed_wakeup(&self) {
        self.missed_wakeups.set(self.missed_wakeups.get() + 1);
    }
}

impl<T: ZeroCopySend + Copy + Debug + 'static> Waitable for Receiver<T> {
    fn has_pending(&self) -> bool {
        self.inlet.peek()
    }

    fn service(&self) -> &str {
        &self.inlet.service
    }
}

/// The receiving ends of many channels that share one wake-up: lane `i` is its own
/// publish-subscribe service (so that it can admit a single publisher), and every lane's sender
/// notifies the one event service of the fan-in. One listener instead of one per lane: a wait
/// watches one descriptor however many lanes there are (a [`ReadyMask`](super::ReadyMask)
/// holds 64).
///
/// A wait reports the fan-in ready when a lane it [`awaits`](Self::await_lane) has a sample;
/// lanes not awaited are never looked at (a dead sender's leftovers or a stranger's samples
/// there cannot keep a wait busy).
pub struct FanIn<T: ZeroCopySend + Copy + Debug + 'static> {
    id: u64,
    listener_fd: RawFd,
    wake_service: String,
    lanes: Vec<Inlet<T>>,
    listener: Listener<ipc::Service>,
    awaited: Vec<bool>,
    /// Where the last search for a pending lane stopped: the next one starts there, so that
    /// early lanes do not always win.
    cursor: Cell<usize>,
    peer_deaths: Cell<u64>,
    missed_wakeups: Cell<u64>,
}

impl<T: ZeroCopySend + Copy + Debug + 'static> FanIn<T> {
    pub(crate) fn create(
        lanes: Vec<(String, PubSubFactory<ipc::Service, T, WireHeader>)>,
        wake_service: String,
        event: &EventFactory<ipc::Service>,
        caps: &Capacity,
    ) -> Result<Self> {
        let mut inlets = lanes
            .into_iter()
            .map(|(service, pubsub)| Inlet::create(service, &pubsub, caps))
            .collect::<Result<Vec<_>>>()?;
        let listener = event
            .listener_builder()
            .create()
            .map_err(|e| port_error(&wake_service, "listener", e))?;
        // SAFETY: as in `Receiver::create`.
        let listener_fd = unsafe { listener.file_descriptor().native_handle() };
        let created_ns = monotonic_ns();
        for inlet in &mut inlets {
            inlet.created_ns = created_ns;
        }
        Ok(Self {
            id: next_receiver_id(),
            listener_fd,
            wake_service,
            awaited: vec![false; inlets.len()],
            lanes: inlets,
            listener,
            cursor: Cell::new(0),
            peer_deaths: Cell::new(0),
            missed_wakeups: Cell::new(0),
        })
    }

    /// Number of lanes.
    pub fn lanes(&self) -> usize {
        self.lanes.len()
    }

    /// Whether a wait should look at `lane` (false: its samples stay where they are).
    pub fn await_lane(&mut self, lane: usize, awaited: bool) {
        if let Some(slot) = self.awaited.get_mut(lane) {
            *slot = awaited;
        }
    }

    /// Takes the oldest buffered value of `lane`, if any (awaited or not). Never blocks.
    pub fn try_recv_from(&mut self, lane: usize) -> Result<Option<Stamped<T>>> {
        match self.lanes.get_mut(lane) {
            Some(inlet) => inlet.try_recv_stamped(),
            None => Ok(None),
        }
    }

    /// Counters since creation, summed over the lanes (`peer_deaths`: dead-notifier events on
    /// the shared wake-up).
    pub fn stats(&self) -> ReceiverStats {
        self.absorb_events();
        ReceiverStats {
            received: self.lanes.iter().map(|l| l.received).sum(),
            lost: self.lanes.iter().map(|l| l.lost).sum(),
            peer_deaths: self.peer_deaths.get(),
            missed_wakeups: self.missed_wakeups.get(),
        }
    }

    fn absorb_events(&self) {
        let deaths = drain_listener(&self.listener);
        if deaths > 0 {
            self.peer_deaths.set(self.peer_deaths.get() + deaths);
        }
    }
}

impl<T: ZeroCopySend + Copy + Debug + 'static> Drop for FanIn<T> {
    fn drop(&mut self) {
        forget_receiver(self.id);
    }
}

impl<T: ZeroCopySend + Copy + Debug + 'static> Debug for FanIn<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("FanIn")
            .field("wake", &self.wake_service)
            .field("lanes", &self.lanes.len())
            .finish()
    }
}

impl<T: ZeroCopySend + Copy + Debug + 'static> WaitTarget for FanIn<T> {
    fn wait_key(&self) -> (u64, RawFd) {
        (self.id, self.listener_fd)
    }

    fn absorb(&self) {
        self.absorb_events();
    }

    fn missed_wakeup(&self) {
        self.missed_wakeups.set(self.missed_wakeups.get() + 1);
    }
}

impl<T: ZeroCopySend + Copy + Debug + 'static> Waitable for FanIn<T> {
    fn has_pending(&self) -> bool {
        let n = self.lanes.len();
        let start = self.cursor.get();
        for k in 0..n {
            let lane = (start + k) % n;
            if self.awaited[lane] && self.lanes[lane].peek() {
                self.cursor.set(lane);
                return true;
            }
        }
        false
    }

    fn service(&self) -> &str {
        &self.wake_service
    }
}

pub(crate) fn open_pubsub<T: ZeroCopySend + Copy + Debug + 'static>(
    node: &Node<ipc::Service>,
    service: &str,
    caps: &Capacity,
) -> Result<PubSubFactory<ipc::Service, T, WireHeader>> {
    let name = service_name(service)?;
    node.service_builder(&name)
        .publish_subscribe::<T>()
        .user_header::<WireHeader>()
        .enable_safe_overflow(true)
        .max_publishers(caps.publishers)
        .max_subscribers(caps.subscribers)
        .max_nodes(caps.nodes)
        .subscriber_max_buffer_size(caps.buffer)
        .history_size(caps.history)
        .subscriber_max_borrowed_samples(MAX_BORROWED_SAMPLES)
        .open_or_create()
        .map_err(|e| service_error(service, "publish-subscribe", e))
}

pub(crate) fn open_event(
    node: &Node<ipc::Service>,
    service: &str,
    caps: &Capacity,
) -> Result<EventFactory<ipc::Service>> {
    let name = service_name(service)?;
    node.service_builder(&name)
        .event()
        .max_notifiers(caps.publishers)
        .max_listeners(caps.subscribers)
        .max_nodes(caps.nodes)
        .event_id_max_value(EVENT_ID_MAX)
        .notifier_dead_event(PEER_DEAD_EVENT)
        .open_or_create()
        .map_err(|e| service_error(service, "event", e))
}

fn service_name(service: &str) -> Result<ServiceName> {
    ServiceName::new(service).map_err(|e| IpcError::InvalidName {
        what: "service name",
        value: service.to_owned(),
        allowed: format!("iceoryx2 rejected it ({e:?}); use a shorter channel name"),
    })
}

fn service_error(service: &str, pattern: &'static str, e: impl Debug) -> IpcError {
    let detail = format!("{e:?}");
    let hint = hint_for(&detail);
    IpcError::Service {
        service: service.to_owned(),
        pattern,
        detail,
        hint,
    }
}

fn port_error(service: &str, port: &'static str, e: impl Debug) -> IpcError {
    let detail = format!("{e:?}");
    let hint = hint_for(&detail);
    IpcError::Port {
        service: service.to_owned(),
        port,
        detail,
        hint,
    }
}

fn send_error(service: &str, e: impl Debug) -> IpcError {
    let detail = format!("{e:?}");
    let hint = hint_for(&detail);
    IpcError::Send {
        service: service.to_owned(),
        detail,
        hint,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn capacity_check_names_channel_field_and_range() {
        let ok = Capacity::all_to_all(8, 16);
        ok.check("vp").unwrap();
        let err = Capacity { nodes: 0, ..ok }
            .check("vp")
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("\"vp\"") && err.contains("capacity.nodes = 0") && err.contains("1..="),
            "{err}"
        );
        let err = Capacity { history: 17, ..ok }
            .check("vp")
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("capacity.history = 17") && err.contains("buffer (16)"),
            "{err}"
        );
        let err = Capacity {
            buffer: MAX_CAPACITY + 1,
            ..ok
        }
        .check("vp")
        .unwrap_err()
        .to_string();
        assert!(err.contains("capacity.buffer"), "{err}");
    }

    #[test]
    fn monotonic_clock_does_not_go_back() {
        let a = monotonic_ns();
        let b = monotonic_ns();
        assert!(b >= a && a > 0);
    }
}
