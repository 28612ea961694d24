//! The transport between role processes: typed channels over iceoryx2 0.10.0 shared memory.
//!
//! A process creates one [`Endpoint`] (one iceoryx2 node named `uavbs/{run}/{role}`), and from
//! it [`Sender`]s and [`Receiver`]s on named channels. A channel `c` of run `r` is the
//! publish-subscribe service `uavbs/r/c` plus the event service of the same name (iceoryx2 keeps
//! services of different messaging patterns apart, as in its own examples). The run id is in
//! every name, and each run is also an iceoryx2 domain of its own (file prefix `uavbs_{run}_`
//! instead of `iox2_`), so that fleets on one machine never see, list or clean up each other
//! ([`RunScope`]).
//!
//! ```no_run
//! use std::time::Duration;
//! use iceoryx2::prelude::ZeroCopySend;
//! use uavbs::engine::ipc::{Capacity, Endpoint, RunScope, WaitOutcome};
//!
//! #[derive(Debug, Clone, Copy, ZeroCopySend)]
//! #[repr(C)]
//! struct VirtualPoint { vehicle: u32, x: f64, y: f64 }
//!
//! # fn main() -> Result<(), uavbs::engine::ipc::IpcError> {
//! let scope = RunScope::new("r1")?;
//! let endpoint = Endpoint::new(&scope, "vehicle-0")?;
//! let caps = Capacity::all_to_all(8, 16);
//! let mut tx = endpoint.publisher::<VirtualPoint>("vp", caps)?;
//! let mut rx = endpoint.subscriber::<VirtualPoint>("vp", caps)?;
//! tx.send(&VirtualPoint { vehicle: 0, x: 1.0, y: 2.0 })?;
//! match endpoint.wait_any(&[&rx], Duration::from_millis(100))? {
//!     WaitOutcome::Ready(_) => { rx.drain(|vp| println!("{vp:?}"))?; }
//!     WaitOutcome::Timeout => {}
//!     WaitOutcome::Terminated => return Ok(()),
//! }
//! # Ok(())
//! # }
//! ```
//!
//! # Behaviour worth knowing (iceoryx2 0.10.0, read from its source and measured)
//!
//! - **Never blocks on a slow or dead receiver.** Channels use safe overflow: a full subscriber
//!   buffer drops its *oldest* sample. (A blocking `RetryUntilDelivered` send can hang for good
//!   once its subscriber died.) Losses are counted at the receiver from per-sender sequence
//!   numbers in iceoryx2's user header ([`ReceiverStats::lost`] says exactly what is counted).
//! - **Capacity is fixed by the first opener.** iceoryx2 creates a service with the first
//!   opener's sizes and refuses later openers that ask for more (defaults would be 2 publishers,
//!   8 subscribers, 20 nodes). Every process passes the same [`Capacity`] for a channel, so that
//!   the start order does not matter.
//! - **Signals.** iceoryx2 installs a handler that records SIGINT, SIGTERM and a dozen other
//!   non-fatal signals (SIGQUIT, SIGTSTP, SIGUSR1/2, SIGCONT, ...) in one process-wide slot that
//!   each check clears. An [`Endpoint`] installs it at creation; from then on SIGTERM/SIGINT do
//!   not end the process, SIGTSTP does not stop it, and the roles must return when
//!   [`WaitOutcome::Terminated`] or [`Endpoint::termination_requested`] says so. Any of those
//!   signals interrupts a wait (iceoryx2's WaitSet reports `Interrupt` then, also for SIGTERM,
//!   and `TerminationRequest` only for a signal that came before the wait); this module tells
//!   SIGINT/SIGTERM apart from the rest and latches them for the whole process.
//! - **Waiting.** [`WaitMode::Event`] sleeps in one epoll per thread on which each receiver
//!   stays registered from its first wait until it is dropped. iceoryx2's WaitSet would need an
//!   attach and a detach per receiver and call (6.6 µs per pair measured here, against ≈8 µs for
//!   a whole one-way hop). A listener drain costs O(event-id range): iceoryx2's default range
//!   of 256 ids makes it ≈1.5 µs, the 8 ids used here ≈0.9 µs.
//! - **Dead processes.** A SIGKILLed process's node shows as `NodeState::Dead` in `Node::list`
//!   within milliseconds, but nothing is announced until someone removes its stale resources
//!   ([`Endpoint::scan_peers`], or iceoryx2 itself whenever a process of the run creates or
//!   drops a node or opens a service). That cleanup fires the dead-notifier event on the dead process's channels
//!   ([`ReceiverStats::peer_deaths`]). A restarted process with the same names works without
//!   manual cleanup. `Node::list` is slow (≈77 ms for 500 nodes): rate-limit scans. A SIGKILLed
//!   run leaves files behind; [`RunScope::remove_leftovers`] removes them after the run.
//! - **Permissions.** iceoryx2 0.10.0 has no run-time permission setting. Unless built with its
//!   `dev_permissions` feature (this crate does not enable it), it creates shared memory,
//!   sockets and files owner-only (0600), with one exception: the per-domain management
//!   segment in `/dev/shm` (`…node.0_10_0.global_mgmt`, the node-id counter) is created
//!   read-write for everyone. So every endpoint first creates that segment owner-only itself
//!   ([`RunScope`]), and a run's iceoryx2 root is the user's private directory
//!   `/tmp/uavbs-{uid}` (0700, checked) instead of the shared `/tmp/iceoryx2`. All processes
//!   of a fleet must run as the same user.
//! - **Ports are `!Send`:** an endpoint and its channel ends belong to the thread that made them.
//! - **Configuration:** `config/iceoryx2.toml` in the working directory, if present, is read by
//!   iceoryx2 for its global settings (paths, prefixes); every per-channel setting is passed
//!   explicitly here and does not depend on it.
mod channel;
mod endpoint;
mod error;
mod scope;
mod wait;

pub use channel::{
    monotonic_ns, Capacity, FanIn, Receiver, ReceiverStats, Sender, SenderStats, Stamped,
    MAX_CAPACITY,
};
pub use endpoint::{Endpoint, LiveNode, PeerScan};
pub use error::{IpcError, Result};
pub use scope::{
    ensure_private_root, new_run_id, private_root, RunScope, MAX_CHANNEL_LEN, MAX_ROLE_LEN,
    MAX_RUN_ID_LEN,
};
pub use wait::{ReadyMask, WaitMode, WaitOutcome, Waitable};
