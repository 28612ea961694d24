//! Benchmarks that print figures: a fleet of real processes against the in-process engine
//! ([`fleet`]), the in-process engine's cost per vehicle step ([`engine`]), and one-way
//! latency over iceoryx2 ([`ipc`]), and the cross-host transport over Zenoh ([`net`]).
pub mod engine;
pub mod fleet;
pub mod ipc;
pub mod net;
