//! Waiting on several receivers at once, and the process-wide termination latch.

use std::cell::RefCell;
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd, RawFd};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Duration;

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
    use std::os::fd::RawFd;

    /// What `wait_any` needs from a receiver beyond the public [`super::Waitable`].
    pub trait WaitTarget {
        /// Process-unique id of the receiver and the file descriptor of its event listener.
        fn wait_key(&self) -> (u64, RawFd);
        /// Consume the listener's pending notifications (and count dead-peer events).
        fn absorb(&self);
        /// A wait timed out although this receiver had data.
        fn missed_wakeup(&self);
    }
}

/// A process-unique id for a new receiver (its key in the thread's poller).
pub(crate) fn next_receiver_id() -> u64 {
    static NEXT: AtomicU64 = AtomicU64::new(1);
    NEXT.fetch_add(1, Ordering::Relaxed)
}

/// What one `epoll_wait` reported.
pub(crate) enum PollResult {
    /// Bit `i` set: `receivers[i]`'s listener has notifications (possibly none set).
    Woken(ReadyMask),
    /// A signal interrupted the wait.
    Interrupted,
}

/// One epoll instance per thread on which every receiver that was ever waited on stays
/// registered until it is dropped. iceoryx2's WaitSet would need an attach and a detach
/// (`epoll_ctl` each) per receiver and call, measured at 6.6 µs per pair on the development
/// machine, more than half of a whole event-driven hop; receivers are `!Send`, so a
/// thread-local poller sees each receiver on its one thread for its whole life.
struct Poller {
    epoll: OwnedFd,
    /// Receiver id → listener fd of the registered receivers.
    registered: Vec<(u64, RawFd)>,
}

thread_local! {
    static POLLER: RefCell<Option<Poller>> = const { RefCell::new(None) };
}

impl Poller {
    fn new() -> std::io::Result<Self> {
        // SAFETY: plain syscall; the returned descriptor is checked and then owned.
        let fd = unsafe { libc::epoll_create1(libc::EPOLL_CLOEXEC) };
        if fd < 0 {
            return Err(std::io::Error::last_os_error());
        }
        // SAFETY: `fd` is a fresh descriptor that nothing else owns.
        Ok(Self {
            epoll: unsafe { OwnedFd::from_raw_fd(fd) },
            registered: Vec::new(),
        })
    }

    fn control(&self, op: libc::c_int, id: u64, fd: RawFd) -> std::io::Result<()> {
        let mut event = libc::epoll_event {
            events: libc::EPOLLIN as u32,
            u64: id,
        };
        // SAFETY: valid epoll descriptor and event struct; a bad `fd` only yields an error.
        if unsafe { libc::epoll_ctl(self.epoll.as_raw_fd(), op, fd, &mut event) } < 0 {
            return Err(std::io::Error::last_os_error());
        }
        Ok(())
    }

    fn register(&mut self, id: u64, fd: RawFd) -> std::io::Result<()> {
        if self.registered.iter().any(|&(known, _)| known == id) {
            return Ok(());
        }
        match self.control(libc::EPOLL_CTL_ADD, id, fd) {
            Ok(()) => {}
            // The fd is registered under an id that no longer owns it: take it over.
            Err(e) if e.raw_os_error() == Some(libc::EEXIST) => {
                self.control(libc::EPOLL_CTL_MOD, id, fd)?;
                self.registered.retain(|&(_, known_fd)| known_fd != fd);
            }
            Err(e) => return Err(e),
        }
        self.registered.push((id, fd));
        Ok(())
    }

    fn deregister(&mut self, id: u64) {
        if let Some(position) = self.registered.iter().position(|&(known, _)| known == id) {
            let (_, fd) = self.registered.swap_remove(position);
            // Fails only if the fd is already gone, which removed the registration as well.
            let _ = self.control(libc::EPOLL_CTL_DEL, id, fd);
        }
    }

    fn wait(
        &mut self,
        receivers: &[&dyn Waitable],
        timeout: Duration,
    ) -> std::io::Result<PollResult> {
        for receiver in receivers {
            let (id, fd) = receiver.wait_key();
            self.register(id, fd)?;
        }
        // epoll counts whole milliseconds: round up so that a wait never ends early.
        let millis = timeout.as_nanos().div_ceil(1_000_000).min(i32::MAX as u128) as i32;
        let mut events = [libc::epoll_event { events: 0, u64: 0 }; 2 * ReadyMask::CAPACITY];
        // SAFETY: the buffer holds `events.len()` entries, and the kernel writes at most that many.
        let count = unsafe {
            libc::epoll_wait(
                self.epoll.as_raw_fd(),
                events.as_mut_ptr(),
                events.len() as i32,
                millis,
            )
        };
        if count < 0 {
            let error = std::io::Error::last_os_error();
            return if error.raw_os_error() == Some(libc::EINTR) {
                Ok(PollResult::Interrupted)
            } else {
                Err(error)
            };
        }
        let mut mask = 0u64;
        for event in &events[..count as usize] {
            let id = event.u64;
            match receivers
                .iter()
                .position(|receiver| receiver.wait_key().0 == id)
            {
                Some(index) => mask |= 1 << index,
                // A receiver waited on earlier but not now: unregister it until it is waited on
                // again, or its pending notifications would wake every wait of this thread.
                None => self.deregister(id),
            }
        }
        Ok(PollResult::Woken(ReadyMask(mask)))
    }
}

/// Sleeps in this thread's poller on the listeners of `receivers`.
pub(crate) fn poll(receivers: &[&dyn Waitable], timeout: Duration) -> std::io::Result<PollResult> {
    POLLER.with(|cell| {
        let mut slot = cell.borrow_mut();
        if slot.is_none() {
            *slot = Some(Poller::new()?);
        }
        slot.as_mut()
            .expect("just created")
            .wait(receivers, timeout)
    })
}

/// Called when a receiver is dropped (on its own thread, receivers being `!Send`).
pub(crate) fn forget_receiver(id: u64) {
    // `try_with`: during thread teardown the poller may already be gone, and with it the
    // registration.
    let _ = POLLER.try_with(|cell| {
        if let Ok(mut slot) = cell.try_borrow_mut() {
            if let Some(poller) = slot.as_mut() {
                poller.deregister(id);
            }
        }
    });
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
        assert!(
            mask.contains(5) && !mask.contains(1) && !mask.contains(64) && !mask.contains(1000)
        );
        assert!(ReadyMask::default().is_empty());
        assert_eq!(ReadyMask(1 << 63).iter().collect::<Vec<_>>(), vec![63]);
    }
}
