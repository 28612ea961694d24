//! Typed channel ends over Zenoh: a [`NetSender`] (publisher) and a [`NetReceiver`]
//! (subscriber) on the key expression `uavbs/{run}/{channel}`. Each message travels in one
//! frame of the portable wire format ([`super::wire`]), and each received frame is checked
//! before the message is handed on; the role's inbox then validates the message itself, as
//! for a local one.
//!
//! **Simulated link delay.** Where the kernel adds no delay to a test host's link (no netem),
//! the receiver adds it in wall-clock time: each message is held until its send stamp plus the
//! path's one-way delay, the sender's link delay (carried in the frame) plus the receiver's own
//! ([`crate::core::testbed::release_at_ns`]). Messages are handed on in arrival order. The
//! stamps are CLOCK_MONOTONIC, so this holds exactly for hosts on one machine (test hosts in
//! network namespaces); across machines the hold is the path's delay from arrival.
use std::collections::VecDeque;
use std::marker::PhantomData;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use zenoh::handlers::{RingChannel, RingChannelHandler};
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::qos::CongestionControl;
use zenoh::sample::Sample;
use zenoh::Wait;

use super::error::{zenoh_error, Result};
use super::wire::{decode_frame, encode_frame, FrameHeader, Portable, FORMAT_VERSION, FRAME_MAGIC};
use crate::core::testbed::release_at_ns;
use crate::engine::accounting::latency::LatencyRecorder;
use crate::engine::accounting::messages::{Ledger, MessageClass};
use crate::engine::ipc::{monotonic_ns, Stamped};
use crate::roles::inbox::Rejections;

/// Counters of a [`NetSender`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct NetSenderStats {
    /// Messages sent.
    pub sent: u64,
    /// Bytes of the messages themselves (their in-memory size, as the local transport counts).
    pub bytes: u64,
    /// Bytes handed to Zenoh: frame header and message. Zenoh's own framing (a few bytes per
    /// message, batched, over TCP/IP) comes on top.
    pub wire_bytes: u64,
}

/// Sending end of a cross-host channel. With [`CongestionControl::Drop`] it never blocks on a
/// slow receiver: Zenoh drops a message its transmit queue cannot take (counted as lost at the
/// receiver, from the sequence gap), as a full local buffer drops its oldest sample; lockstep's
/// senders ([`CongestionControl::Block`]) wait for room instead.
pub struct NetSender<T: Portable> {
    key: String,
    publisher: Publisher<'static>,
    pid: u32,
    created_ns: u64,
    /// The simulated one-way delay of this host's link, stamped on every frame.
    link_delay_ns: u64,
    frame: Vec<u8>,
    stats: NetSenderStats,
    _message: PhantomData<T>,
}

impl<T: Portable> NetSender<T> {
    pub(crate) fn create(
        session: &zenoh::Session,
        key: String,
        link_delay: Duration,
        congestion: CongestionControl,
    ) -> Result<Self> {
        // Zenoh publications are reliable by default (retransmitted on the link).
        let publisher = session
            .declare_publisher(key.clone())
            .congestion_control(congestion)
            // Coordination is latency-bound and rare: send each message at once, unbatched.
            .express(true)
            .wait()
            .map_err(|e| zenoh_error("declare a publisher on", &key, e))?;
        Ok(Self {
            key,
            publisher,
            pid: std::process::id(),
            created_ns: monotonic_ns(),
            link_delay_ns: duration_ns(link_delay),
            frame: Vec::with_capacity(super::wire::FRAME_HEADER_LEN + size_of::<T>()),
            stats: NetSenderStats::default(),
            _message: PhantomData,
        })
    }

    /// Sends `value`; returns the frame's length in bytes.
    pub fn send(&mut self, value: &T) -> Result<usize> {
        let header = FrameHeader {
            magic: FRAME_MAGIC,
            format: FORMAT_VERSION,
            sender_pid: self.pid,
            payload_len: 0,
            sender_created_ns: self.created_ns,
            seq: self.stats.sent,
            sent_at_ns: monotonic_ns(),
            sender_delay_ns: self.link_delay_ns,
        };
        let len = encode_frame(header, value, &mut self.frame);
        self.publisher
            .put(self.frame.clone())
            .wait()
            .map_err(|e| zenoh_error("send on", &self.key, e))?;
        self.stats.sent += 1;
        self.stats.bytes += size_of::<T>() as u64;
        self.stats.wire_bytes += len as u64;
        Ok(len)
    }

    /// [`send`](Self::send), counted in `ledger` under `class`: the message's size as the
    /// local transport counts it, plus its frame's bytes on the wire.
    pub fn send_counted(
        &mut self,
        value: &T,
        ledger: &mut Ledger,
        class: MessageClass,
    ) -> Result<usize> {
        let len = self.send(value)?;
        ledger.count_on_wire(class, size_of::<T>(), len);
        Ok(len)
    }

    /// Whether a receiver on another session (or this one) currently matches the key.
    pub fn has_receivers(&self) -> Result<bool> {
        self.publisher
            .matching_status()
            .wait()
            .map(|status| status.matching())
            .map_err(|e| zenoh_error("read the matching status of", &self.key, e))
    }

    /// Waits until a receiver matches, or `timeout` passes; returns whether one does.
    pub fn wait_for_receivers(&self, timeout: Duration) -> Result<bool> {
        let deadline = Instant::now() + timeout;
        loop {
            if self.has_receivers()? {
                return Ok(true);
            }
            if Instant::now() >= deadline {
                return Ok(false);
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    /// The key expression (`uavbs/{run}/{channel}`).
    pub fn key(&self) -> &str {
        &self.key
    }

    pub fn stats(&self) -> NetSenderStats {
        self.stats
    }
}

/// Counters of a [`NetReceiver`].
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct NetReceiverStats {
    /// Messages handed on.
    pub received: u64,
    /// Messages missing between two that arrived from the same sender (sequence gaps), and
    /// messages dropped while held for a simulated delay with the buffer full. A sender's
    /// messages before the first one that arrived are not counted: the clocks of two hosts
    /// cannot tell whether they were meant for this receiver.
    pub lost: u64,
    /// Bytes of the frames that arrived, refused ones included.
    pub wire_bytes: u64,
    /// Frames refused before their message was used, by reason (`frame_magic`, ...).
    pub rejected: Rejections,
}

/// Where a receiver records the one-way wall latency of what it hands on: the session's
/// recorder, under the class of the receiver's channel.
#[derive(Clone)]
pub(crate) struct LatencySink {
    pub class: MessageClass,
    pub recorder: Arc<Mutex<LatencyRecorder>>,
}

/// A valid message waiting for its simulated delay to pass.
struct Held<T> {
    release_ns: u64,
    stamped: Stamped<T>,
}

/// Receiving end of a cross-host channel. Buffers up to its capacity; when full, the oldest
/// message is dropped (counted as lost once a later one from that sender arrives, or at once
/// when it was held for a simulated delay).
pub struct NetReceiver<T: Portable> {
    key: String,
    subscriber: Subscriber<RingChannelHandler<Sample>>,
    buffer: usize,
    /// Last sequence number per sender (pid, creation time); linear: a channel has few senders.
    senders: Vec<((u32, u64), u64)>,
    /// The simulated one-way delay of this host's link, added to the sender's.
    link_delay_ns: u64,
    /// Valid messages in arrival order, each until its release time.
    held: VecDeque<Held<T>>,
    latency: Option<LatencySink>,
    stats: NetReceiverStats,
    _message: PhantomData<T>,
}

impl<T: Portable> NetReceiver<T> {
    pub(crate) fn create(
        session: &zenoh::Session,
        key: String,
        buffer: usize,
        link_delay: Duration,
        latency: Option<LatencySink>,
    ) -> Result<Self> {
        let buffer = buffer.max(1);
        let subscriber = session
            .declare_subscriber(key.clone())
            .with(RingChannel::new(buffer))
            .wait()
            .map_err(|e| zenoh_error("declare a subscriber on", &key, e))?;
        Ok(Self {
            key,
            subscriber,
            buffer,
            senders: Vec::new(),
            link_delay_ns: duration_ns(link_delay),
            held: VecDeque::new(),
            latency,
            stats: NetReceiverStats::default(),
            _message: PhantomData,
        })
    }

    /// The oldest valid message whose delay has passed, if any (refused frames are counted and
    /// skipped). Never blocks.
    pub fn try_recv_stamped(&mut self) -> Result<Option<Stamped<T>>> {
        loop {
            let now = monotonic_ns();
            if self.held.front().is_some_and(|h| h.release_ns <= now) {
                let held = self.held.pop_front().expect("a front was just seen");
                return Ok(Some(self.hand_on(held.stamped, now)));
            }
            let sample = self
                .subscriber
                .try_recv()
                .map_err(|e| zenoh_error("receive on", &self.key, e))?;
            let Some(sample) = sample else {
                return Ok(None);
            };
            self.admit(&sample, now);
        }
    }

    /// The oldest valid message, waiting up to `timeout` for one (and for its delay).
    pub fn recv_timeout(&mut self, timeout: Duration) -> Result<Option<Stamped<T>>> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(stamped) = self.try_recv_stamped()? {
                return Ok(Some(stamped));
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Ok(None);
            }
            match self.held.front() {
                // Whatever arrives meanwhile is handed on after it: sleep until it is due.
                Some(first) => {
                    let due = first.release_ns.saturating_sub(monotonic_ns());
                    std::thread::sleep(Duration::from_nanos(due).min(left));
                }
                None => {
                    let sample = self
                        .subscriber
                        .recv_timeout(left)
                        .map_err(|e| zenoh_error("receive on", &self.key, e))?;
                    match sample {
                        Some(sample) => self.admit(&sample, monotonic_ns()),
                        None => return Ok(None),
                    }
                }
            }
        }
    }

    /// The key expression (`uavbs/{run}/{channel}`).
    pub fn key(&self) -> &str {
        &self.key
    }

    pub fn stats(&self) -> NetReceiverStats {
        self.stats.clone()
    }

    /// Checks a frame that arrived at `arrived_ns` and holds its message until its release.
    fn admit(&mut self, sample: &Sample, arrived_ns: u64) {
        let bytes = sample.payload().to_bytes();
        self.stats.wire_bytes += bytes.len() as u64;
        let (header, value) = match decode_frame::<T>(&bytes) {
            Ok(decoded) => decoded,
            Err(fault) => {
                self.stats.rejected.count(fault.reason());
                return;
            }
        };
        let origin = (header.sender_pid, header.sender_created_ns);
        match self.senders.iter_mut().find(|(o, _)| *o == origin) {
            Some((_, last_seq)) => {
                if header.seq <= *last_seq {
                    self.stats.rejected.count("frame_sequence");
                    return;
                }
                self.stats.lost += header.seq - *last_seq - 1;
                *last_seq = header.seq;
            }
            None => self.senders.push((origin, header.seq)),
        }
        if self.held.len() >= self.buffer {
            self.held.pop_front();
            self.stats.lost += 1;
        }
        let path_delay_ns = header.sender_delay_ns.saturating_add(self.link_delay_ns);
        self.held.push_back(Held {
            release_ns: release_at_ns(header.sent_at_ns, arrived_ns, path_delay_ns),
            stamped: Stamped {
                value,
                seq: header.seq,
                sent_at_ns: header.sent_at_ns,
                sender_pid: header.sender_pid,
            },
        });
    }

    fn hand_on(&mut self, stamped: Stamped<T>, now_ns: u64) -> Stamped<T> {
        self.stats.received += 1;
        if let Some(sink) = &self.latency {
            // A poisoned recorder only loses samples.
            if let Ok(mut recorder) = sink.recorder.lock() {
                recorder.record(sink.class, stamped.sent_at_ns, now_ns);
            }
        }
        stamped
    }
}

fn duration_ns(d: Duration) -> u64 {
    u64::try_from(d.as_nanos()).unwrap_or(u64::MAX)
}

impl<T: Portable> std::fmt::Debug for NetSender<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("NetSender")
            .field("key", &self.key)
            .field("stats", &self.stats)
            .finish()
    }
}

impl<T: Portable> std::fmt::Debug for NetReceiver<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("NetReceiver")
            .field("key", &self.key)
            .field("stats", &self.stats)
            .finish()
    }
}
