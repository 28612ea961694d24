//! uavbs: formation control of fixed-wing UAV base stations (Li, Cao & Liang, "UAV-BS Formation
//! Control Method Based on Loose Coupling Structure").
//!
//! The crate is layered so that the layout tells the architecture:
//! - [`core`]: the paper's method and the physics as plain functions and types. No I/O, no clocks,
//!   no IPC. Everything here is deterministic and unit-testable against analytic oracles.
//! - [`roles`]: the three roles of the system (plant, coordinator, vehicle) written once as
//!   message-driven state machines, plus the message types they exchange.
//! - [`engine`]: what moves messages between roles: an in-process engine (one thread, direct
//!   calls) and the iceoryx2 runtime (one OS process per role).
//! - [`output`]: the run directory (telemetry.csv, summary.json) and its statistics.
pub mod bench;
pub mod cli;
pub mod core;
pub mod engine;
pub mod experiments;
pub mod fleet;
pub mod live;
pub mod output;
pub mod report;
pub mod roles;
