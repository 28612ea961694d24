//! The one error type of the transport boundary.

/// Everything that can go wrong between a role and iceoryx2. Each message names the node or
/// service involved and says what to do about it.
#[derive(Debug, thiserror::Error)]
pub enum IpcError {
    /// A run id, role name or channel name that cannot become part of an iceoryx2 name.
    #[error("invalid {what} {value:?}: {allowed}")]
    InvalidName {
        /// Which name: "run id", "role name" or "channel name".
        what: &'static str,
        /// The rejected text.
        value: String,
        /// What would have been accepted.
        allowed: String,
    },

    /// A [`Capacity`](super::Capacity) field outside its range.
    #[error("channel {channel:?}: capacity.{field} = {value} is invalid: {allowed}")]
    InvalidCapacity {
        /// The channel the capacity was given for.
        channel: String,
        /// The field name (`publishers`, `subscribers`, `nodes`, `buffer`, `history`).
        field: &'static str,
        /// The rejected value.
        value: usize,
        /// The allowed range.
        allowed: String,
    },

    /// The iceoryx2 node of an endpoint could not be created.
    #[error("cannot create iceoryx2 node {node:?}: {detail}. {hint}")]
    Node {
        /// Full node name (`uavbs/{run}/{role}`).
        node: String,
        /// The iceoryx2 error.
        detail: String,
        /// What to do.
        hint: &'static str,
    },

    /// A publish-subscribe or event service could not be opened or created.
    #[error("cannot open or create {pattern} service {service:?}: {detail}. {hint}")]
    Service {
        /// Full service name (`uavbs/{run}/{channel}`).
        service: String,
        /// "publish-subscribe" or "event".
        pattern: &'static str,
        /// The iceoryx2 error.
        detail: String,
        /// What to do.
        hint: &'static str,
    },

    /// A publisher, subscriber, notifier or listener could not be created on an open service.
    #[error("cannot create a {port} on service {service:?}: {detail}. {hint}")]
    Port {
        /// Full service name.
        service: String,
        /// "publisher", "subscriber", "notifier" or "listener".
        port: &'static str,
        /// The iceoryx2 error.
        detail: String,
        /// What to do.
        hint: &'static str,
    },

    /// Loaning, sending or notifying failed.
    #[error("send on service {service:?} failed: {detail}. {hint}")]
    Send {
        /// Full service name.
        service: String,
        /// The iceoryx2 error.
        detail: String,
        /// What to do.
        hint: &'static str,
    },

    /// Receiving failed.
    #[error("receive on service {service:?} failed: {detail}. {hint}")]
    Receive {
        /// Full service name.
        service: String,
        /// The iceoryx2 error.
        detail: String,
        /// What to do.
        hint: &'static str,
    },

    /// Waiting (WaitSet creation, attachment or the wait itself) failed.
    #[error("waiting on node {node:?} failed: {detail}. {hint}")]
    Wait {
        /// Full node name of the waiting endpoint.
        node: String,
        /// The iceoryx2 error.
        detail: String,
        /// What to do.
        hint: &'static str,
    },

    /// `Node::list` failed while scanning for dead peers.
    #[error("listing iceoryx2 nodes from {node:?} failed: {detail}. {hint}")]
    NodeList {
        /// Full node name of the scanning endpoint.
        node: String,
        /// The iceoryx2 error.
        detail: String,
        /// What to do.
        hint: &'static str,
    },

    /// The run's private iceoryx2 directory, or its management segment, cannot be made the
    /// fleet user's only.
    #[error("cannot keep the run's IPC files private at {path}: {detail}. {hint}")]
    Private {
        /// The directory or shared-memory object.
        path: String,
        /// What is wrong with it.
        detail: String,
        /// What to do.
        hint: String,
    },

    /// More receivers were passed to one `wait_any` call than its ready mask can hold.
    #[error("wait_any got {count} receivers but takes at most {max}: split them over several endpoints or merge channels")]
    TooManyReceivers {
        /// Receivers passed.
        count: usize,
        /// The limit (bits of [`ReadyMask`](super::ReadyMask)).
        max: usize,
    },
}

/// Result alias of the transport boundary.
pub type Result<T> = std::result::Result<T, IpcError>;

/// Turns an iceoryx2 error into a hint for the operator. iceoryx2 has one error enum per call;
/// their variant names are consistent, so matching on the name covers all of them at once.
pub(crate) fn hint_for(detail: &str) -> &'static str {
    const RULES: &[(&str, &str)] = &[
        (
            "ExceedsMaxNumberOfNodes",
            "more processes opened this service than Capacity.nodes allows: size Capacity.nodes from the fleet (every process that opens the channel counts) and restart the run with a new run id",
        ),
        (
            "BufferSizeExceeds",
            "the service exists with a smaller Capacity.buffer than requested: every process of a run must pass the same Capacity for a channel; restart the run with a new run id",
        ),
        (
            "HistoryRequestExceeds",
            "the service exists with a smaller Capacity.history than requested: every process of a run must pass the same Capacity for a channel; restart the run with a new run id",
        ),
        (
            "ExceedsMaxSupported",
            "more ports than the service was created for: raise Capacity.publishers / Capacity.subscribers and restart the run with a new run id (the first process to open a channel fixes its capacity)",
        ),
        (
            "DoesNotSupport",
            "the service exists with a smaller capacity than requested: every process of a run must pass the same Capacity for a channel; restart the run with a new run id",
        ),
        (
            "Incompatible",
            "the service exists with another payload type or settings: every process of a run must use the same message type, Capacity and uavbs build for a channel",
        ),
        (
            "VersionMismatch",
            "the service was created by another iceoryx2 version: all processes must link the same build of uavbs",
        ),
        (
            "InsufficientPermissions",
            "iceoryx2 resources are owner-only: run every process of the fleet as the same user",
        ),
        (
            "Corrupted",
            "stale resources of a crashed run: start with a new run id, or remove the stale files (iox2_* in /dev/shm and /tmp/iceoryx2) when no fleet is running",
        ),
        (
            "HangsInCreation",
            "another process died while creating this service: start with a new run id, or remove the stale files (iox2_* in /dev/shm and /tmp/iceoryx2) when no fleet is running",
        ),
        (
            "IsBeingCreatedByAnotherInstance",
            "another process is creating the same service right now: retry",
        ),
        ("SystemInFlux", "services of this name are created and removed at a high rate: retry"),
        ("Interrupt", "a signal interrupted the call: shut down if it was SIGINT/SIGTERM, otherwise retry"),
        (
            "ExceedsMaxLoans",
            "all samples of the publisher are loaned: this is a bug in the transport, please report it",
        ),
        (
            "OutOfMemory",
            "the publisher's data segment is exhausted: subscribers hold too many samples; raise Capacity.buffer or read faster",
        ),
    ];
    RULES
        .iter()
        .find(|(key, _)| detail.contains(key))
        .map(|(_, hint)| *hint)
        .unwrap_or("see the iceoryx2 error above; IOX2_LOG_LEVEL=debug (with RUST_LOG=debug) shows iceoryx2's own log")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn capacity_mismatch_gets_the_restart_hint() {
        let hint = hint_for("PublishSubscribeOpenError(DoesNotSupportRequestedAmountOfPublishers)");
        assert!(hint.contains("same Capacity"), "{hint}");
    }

    #[test]
    fn node_limit_hint_is_preferred_over_the_generic_port_hint() {
        let hint = hint_for("PublishSubscribeOpenError(ExceedsMaxNumberOfNodes)");
        assert!(hint.contains("Capacity.nodes"), "{hint}");
    }

    #[test]
    fn unknown_errors_get_a_generic_hint() {
        assert!(hint_for("SomethingNew").contains("IOX2_LOG_LEVEL"));
    }
}
