//! Typed channel ends over Zenoh: a [`NetSender`] (publisher) and a [`NetReceiver`]
//! (subscriber) on the key expression `uavbs/{run}/{channel}`. Each message travels in one
//! frame of the portable wire format ([`super::wire`]), and each received frame is checked
//! before the message is handed on; the role's inbox then validates the message itself, as
//! for a local one.
use std::marker::PhantomData;
use std::time::{Duration, Instant};

use zenoh::handlers::{RingChannel, RingChannelHandler};
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::qos::CongestionControl;
use zenoh::sample::Sample;
use zenoh::Wait;

use super::error::{zenoh_error, Result};
use super::wire::{decode_frame, encode_frame, FrameHeader, Portable, FORMAT_VERSION, FRAME_MAGIC};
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

/// Sending end of a cross-host channel. Never blocks on a slow receiver: Zenoh drops a message
/// its transmit queue cannot take (counted as lost at the receiver, from the sequence gap), as
/// a full local buffer drops its oldest sample.
pub struct NetSender<T: Portable> {
    key: String,
    publisher: Publisher<'static>,
    pid: u32,
    created_ns: u64,
    frame: Vec<u8>,
    stats: NetSenderStats,
    _message: PhantomData<T>,
}

impl<T: Portable> NetSender<T> {
    pub(crate) fn create(
        session: &zenoh::Session,
        key: String,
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
    /// Messages missing between two that arrived from the same sender (sequence gaps). A
    /// sender's messages before the first one that arrived are not counted: the clocks of two
    /// hosts cannot tell whether they were meant for this receiver.
    pub lost: u64,
    /// Bytes of the frames that arrived, refused ones included.
    pub wire_bytes: u64,
    /// Frames refused before their message was used, by reason (`frame_magic`, ...).
    pub rejected: Rejections,
}

/// Receiving end of a cross-host channel. Buffers up to its capacity; when full, the oldest
/// message is dropped (counted as lost once a later one from that sender arrives).
pub struct NetReceiver<T: Portable> {
    key: String,
    subscriber: Subscriber<RingChannelHandler<Sample>>,
    /// Last sequence number per sender (pid, creation time); linear: a channel has few senders.
    senders: Vec<((u32, u64), u64)>,
    stats: NetReceiverStats,
    _message: PhantomData<T>,
}

impl<T: Portable> NetReceiver<T> {
    pub(crate) fn create(session: &zenoh::Session, key: String, buffer: usize) -> Result<Self> {
        let subscriber = session
            .declare_subscriber(key.clone())
            .with(RingChannel::new(buffer.max(1)))
            .wait()
            .map_err(|e| zenoh_error("declare a subscriber on", &key, e))?;
        Ok(Self {
            key,
            subscriber,
            senders: Vec::new(),
            stats: NetReceiverStats::default(),
            _message: PhantomData,
        })
    }

    /// The oldest valid message, if any (refused frames are counted and skipped). Never blocks.
    pub fn try_recv_stamped(&mut self) -> Result<Option<Stamped<T>>> {
        loop {
            let sample = self
                .subscriber
                .try_recv()
                .map_err(|e| zenoh_error("receive on", &self.key, e))?;
            let Some(sample) = sample else {
                return Ok(None);
            };
            if let Some(stamped) = self.admit(&sample) {
                return Ok(Some(stamped));
            }
        }
    }

    /// The oldest valid message, waiting up to `timeout` for one.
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
            let sample = self
                .subscriber
                .recv_timeout(left)
                .map_err(|e| zenoh_error("receive on", &self.key, e))?;
            match sample {
                Some(sample) => {
                    if let Some(stamped) = self.admit(&sample) {
                        return Ok(Some(stamped));
                    }
                }
                None => return Ok(None),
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

    fn admit(&mut self, sample: &Sample) -> Option<Stamped<T>> {
        let bytes = sample.payload().to_bytes();
        self.stats.wire_bytes += bytes.len() as u64;
        let (header, value) = match decode_frame::<T>(&bytes) {
            Ok(decoded) => decoded,
            Err(fault) => {
                self.stats.rejected.count(fault.reason());
                return None;
            }
        };
        let origin = (header.sender_pid, header.sender_created_ns);
        match self.senders.iter_mut().find(|(o, _)| *o == origin) {
            Some((_, last_seq)) => {
                if header.seq <= *last_seq {
                    self.stats.rejected.count("frame_sequence");
                    return None;
                }
                self.stats.lost += header.seq - *last_seq - 1;
                *last_seq = header.seq;
            }
            None => self.senders.push((origin, header.seq)),
        }
        self.stats.received += 1;
        Some(Stamped {
            value,
            seq: header.seq,
            sent_at_ns: header.sent_at_ns,
            sender_pid: header.sender_pid,
        })
    }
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
