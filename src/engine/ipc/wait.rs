//! Waiting on several receivers at once, and the process-wide termination latch.

use std::sync::atomic::{AtomicBool, Ordering};

/// How [`Endpoint::wait_any`](super::Endpoint::wait_any) waits, and whether the endpoint's
/// senders wake receivers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum WaitMode {
    /// Sleep in a WaitSet (epoll) on the receivers' event listeners; senders notify after each
    /// sample. The default: it costs no CPU while idle and stays fast when cores are contended.
    #[default]
    Event,
    /// Busy-poll the receivers' buffers; senders skip the notification. Only for latency
    /// experiments in which every process of the run spins: an `Event` receiver would not be
    /// woken by a `Spin` sender (it sees the data only when its timeout ends), and spinning
    /// collapses when processes outnumber cores.
    Spin,
}

/// Which receivers of a [`wait_any`](super::Endpoint::wait_any) call have data: bit `i` stands
/// for `receivers[i]`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ReadyMask(pub u64);

impl ReadyMask {
    /// Receivers one call can take.
    pub const CAPACITY: usize = 64;

    /// Whether `receivers[index]` has data.
    pub fn contains(&self, index: usize) -> bool {
        index < Self::CAPACITY && self.0 & (1 << index) != 0
    }

    /// Indices of the receivers with data, ascending.
    pub fn iter(&self) -> impl Iterator<Item = usize> + '_ {
        (0..Self::CAPACITY).filter(|&i| self.contains(i))
    }

    /// Number of receivers with data.
    pub fn count(&self) -> usize {
        self.0.count_ones() as usize
    }

    /// No receiver has data.
    pub fn is_empty(&self) -> bool {
        self.0 == 0
    }
}

/// Why [`wait_any`](super::Endpoint::wait_any) returned.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WaitOutcome {
    /// These receivers have buffered samples.
    Ready(ReadyMask),
    /// The timeout passed without data.
    Timeout,
    /// SIGINT or SIGTERM arrived (now or earlier): shut down. Stays reported on every later
    /// call of every endpoint of this process.
    Terminated,
}

/// Implemented by every [`Receiver`](super::Receiver); lets `wait_any` take receivers of
/// different payload types in one slice. Sealed: the transport needs the receivers' listeners.
pub trait Waitable: sealed::WaitTarget {
    /// Whether samples are buffered (a shared-memory check, no syscall).
    fn has_pending(&self) -> bool;
    /// Full service name of the channel.
    fn service(&self) -> &str;
}

pub(crate) mod sealed {
    use iceoryx2::port::listener::Listener;
    use iceoryx2::prelude::ipc;

    /// What `wait_any` needs from a receiver beyond the public [`super::Waitable`].
    pub trait WaitTarget {
        /// The event listener the WaitSet sleeps on.
        fn listener(&self) -> &Listener<ipc::Service>;
        /// Consume the listener's pending notifications (and count dead-peer events).
        fn absorb(&self);
    }
}

/// iceoryx2 keeps the last signal in a process-wide slot that its checks clear when they read
/// it, so that only the first check sees a SIGTERM. This latch keeps the answer for all later
/// checks and for every endpoint of the process.
static TERMINATION_LATCH: AtomicBool = AtomicBool::new(false);

pub(crate) fn latch_termination() {
    TERMINATION_LATCH.store(true, Ordering::SeqCst);
}

pub(crate) fn termination_latched() -> bool {
    TERMINATION_LATCH.load(Ordering::SeqCst)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ready_mask_reports_its_bits() {
        let mask = ReadyMask(0b1010_0001);
        assert_eq!(mask.iter().collect::<Vec<_>>(), vec![0, 5, 7]);
        assert_eq!(mask.count(), 3);
        assert!(mask.contains(5) && !mask.contains(1) && !mask.contains(64) && !mask.contains(1000));
        assert!(ReadyMask::default().is_empty());
        assert_eq!(ReadyMask(1 << 63).iter().collect::<Vec<_>>(), vec![63]);
    }
}
