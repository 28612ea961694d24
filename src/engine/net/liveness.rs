//! Who of a run is alive across hosts: Zenoh liveliness tokens, one per role session. A token
//! disappears when its session closes, when its process dies (the operating system closes the
//! links at once) or when its host stops answering (Zenoh's lease, 10 s by default); each is a
//! lost peer, as a dead iceoryx2 node is on one host. Nothing heartbeats on top of Zenoh.
use std::collections::BTreeSet;
use std::time::Duration;

use zenoh::handlers::FifoChannelHandler;
use zenoh::pubsub::Subscriber;
use zenoh::sample::{Sample, SampleKind};
use zenoh::Wait;

use super::error::{zenoh_error, Result};
use crate::engine::ipc::RunScope;

/// A role appeared or disappeared.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PeerEvent {
    /// The role name its session declared (`coordinator`, `vehicle-3`, ...).
    pub role: String,
    pub change: PeerChange,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PeerChange {
    Joined,
    Lost,
}

/// The live roles of a run, updated from liveliness changes (including this process's own).
pub struct PeerWatch {
    subscriber: Subscriber<FifoChannelHandler<Sample>>,
    prefix: String,
    alive: BTreeSet<String>,
}

impl PeerWatch {
    pub(crate) fn create(session: &zenoh::Session, scope: &RunScope) -> Result<Self> {
        let prefix = scope.node_prefix();
        let key = format!("{prefix}*");
        // `history`: tokens declared before this watch are reported as joined too.
        let subscriber = session
            .liveliness()
            .declare_subscriber(key.clone())
            .history(true)
            .wait()
            .map_err(|e| zenoh_error("watch the liveliness tokens", &key, e))?;
        Ok(Self {
            subscriber,
            prefix,
            alive: BTreeSet::new(),
        })
    }

    /// The changes seen since the last call, oldest first. Never blocks.
    pub fn poll(&mut self) -> Vec<PeerEvent> {
        let mut events = Vec::new();
        while let Ok(Some(sample)) = self.subscriber.try_recv() {
            events.extend(self.apply(&sample));
        }
        events
    }

    /// The next change, waiting up to `timeout`.
    pub fn next(&mut self, timeout: Duration) -> Option<PeerEvent> {
        let deadline = std::time::Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(std::time::Instant::now());
            let sample = self.subscriber.recv_timeout(left).ok().flatten()?;
            if let Some(event) = self.apply(&sample) {
                return Some(event);
            }
        }
    }

    /// Roles alive as of the last [`poll`](Self::poll) or [`next`](Self::next).
    pub fn alive(&self) -> &BTreeSet<String> {
        &self.alive
    }

    fn apply(&mut self, sample: &Sample) -> Option<PeerEvent> {
        let role = sample
            .key_expr()
            .as_str()
            .strip_prefix(&self.prefix)?
            .to_owned();
        let change = match sample.kind() {
            SampleKind::Put => PeerChange::Joined,
            SampleKind::Delete => PeerChange::Lost,
        };
        let changed = match change {
            PeerChange::Joined => self.alive.insert(role.clone()),
            PeerChange::Lost => self.alive.remove(&role),
        };
        changed.then_some(PeerEvent { role, change })
    }
}
