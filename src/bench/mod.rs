//! Benchmarks that print figures: a fleet of real processes against the in-process engine
//! ([`fleet`]), the in-process engine's cost per vehicle step ([`engine`]), and one-way
//! latency over iceoryx2 ([`ipc`]).
pub mod engine;
pub mod fleet;
pub mod ipc;
