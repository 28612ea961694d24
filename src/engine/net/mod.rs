//! The cross-host transport: typed channels over Zenoh 1.10 pub/sub, for roles on different
//! machines. It sits behind the same seam as [`ipc`](crate::engine::ipc): a channel `c` of run
//! `r` is the key expression `uavbs/r/c` (the local service name), its messages are the same
//! role messages with their versioned header, and a receiver hands on
//! [`Stamped`](crate::engine::ipc::Stamped) values that the role's inbox validates as it does
//! local ones.
//!
//! - **Wire format**: [`wire`] — a fixed 48-byte frame header, then the message, every field
//!   little-endian at full width; a frame whose magic, format or length does not match is
//!   refused and counted by reason, never used.
//! - **Endpoints**: only those given ([`NetEndpoints`]); multicast scouting is off, and the
//!   default listener on every interface is replaced by the explicit list. The build has the
//!   TCP and UDP transports only.
//! - **Liveness**: each [`NetSession`] holds its role's liveliness token; a [`PeerWatch`] sees
//!   a role lost when its session closes, its process dies or its host stops answering.
//! - **Accounting**: [`NetSender::send_counted`] counts each message in the run's
//!   [`Ledger`](crate::engine::accounting::messages::Ledger) at its in-memory size, as the local
//!   transport does, plus its frame's bytes on the wire (`wire_bytes`).
//! - **Clocks**: the `sent_at_ns` stamp is the sender host's CLOCK_MONOTONIC; latency from it
//!   is meaningful only between processes of one host (as on loopback).
//!
//! - **Lockstep across hosts**: [`GroundLink`] serves the coordinator to K plant shards,
//!   [`AirLink`] is the link of one shard, on the air host that flies its vehicles; only each
//!   shard's clock at the coordinator's ticks, its acknowledgement and the updates cross.
//! - **Realtime across hosts**: [`GroundRealtime`] and [`AirRealtimeLink`] pace each host to
//!   its own wall clock from one start announcement; liveliness tokens make a lost air host
//!   lost vehicles for the coordinator; under the tight virtual structure the shards' position
//!   reports go to the ground host every tick (module `realtime`).
//!
//! Zenoh runs its own threads; the channel ends here are plain blocking calls, so the roles'
//! loops stay synchronous.
mod channel;
mod error;
mod liveness;
mod lockstep;
mod realtime;
mod session;
pub mod wire;

pub use channel::{NetReceiver, NetReceiverStats, NetSender, NetSenderStats};
pub use error::{NetError, Result};
pub use liveness::{PeerChange, PeerEvent, PeerWatch};
pub use lockstep::{AirLink, GroundLink, PeerFrame, PeerRoutes, Shard};
pub use realtime::{
    tick0_of, unix_now_ns, AirRealtimeLink, GroundRealtime, GroundStart, OneWayLatency, Pace,
    PeerRecord, ReceivedByClass, ReceivedCounts, StartClock, StartMsg, StartRecord, UpdateLatency,
    ARRIVAL_POLL, MAX_CLOCK_OFFSET,
};
pub use session::{NetEndpoints, NetMode, NetSession};
