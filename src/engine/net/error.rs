//! The one error type of the cross-host transport boundary.

/// Everything that can go wrong between a role and Zenoh. Each message names the field or key
/// involved, the value, and what to do about it.
#[derive(Debug, thiserror::Error)]
pub enum NetError {
    /// A run id, role or channel name that cannot become part of a key expression (the same
    /// rules as the local transport's names).
    #[error(transparent)]
    Name(#[from] crate::engine::ipc::IpcError),

    /// A listen or connect endpoint that is not one of the transports this build has.
    #[error("{field} endpoint {value:?} is not supported: {fix}")]
    Endpoint {
        /// `listen` or `connect`.
        field: &'static str,
        /// The rejected endpoint.
        value: String,
        /// What would have been accepted.
        fix: String,
    },

    /// The other host did not answer in time.
    #[error(
        "waited {patience_s} s for {what} on {key:?}: is the other host running, and do \
             its endpoints match this one's (`[[deployment.hosts]]` listen/connect)?"
    )]
    Timeout {
        /// What was awaited.
        what: &'static str,
        /// The key expression it was awaited on.
        key: String,
        /// How long.
        patience_s: f64,
    },

    /// The plant shards are not at the same tick: they must all sync at the ticks the
    /// coordinator asks for.
    #[error(
        "shard {shard:?} sent its clock for {got} while the other shards are at tick {expected}: \
             every air host must fly the same configuration (the same file, the same --set)"
    )]
    OutOfStep {
        /// The air host whose clock does not match.
        shard: String,
        /// The tick of the other shards.
        expected: u64,
        /// What it sent instead.
        got: String,
    },

    /// Something the cross-host engine does not carry yet.
    #[error("the cross-host engine does not carry {what} yet: fly it with --engine inproc or ipc")]
    Unsupported {
        /// What.
        what: &'static str,
    },

    /// Zenoh refused an operation (opening the session, declaring a publisher, subscriber or
    /// liveliness token, sending).
    #[error("zenoh could not {action} {key:?}: {detail}")]
    Zenoh {
        /// What was attempted ("open a session for", "declare a publisher on", ...).
        action: &'static str,
        /// The key expression (or role) involved.
        key: String,
        /// Zenoh's message.
        detail: String,
    },
}

/// Results of the cross-host transport.
pub type Result<T> = std::result::Result<T, NetError>;

pub(crate) fn zenoh_error(action: &'static str, key: &str, e: impl std::fmt::Display) -> NetError {
    NetError::Zenoh {
        action,
        key: key.to_owned(),
        detail: e.to_string(),
    }
}
