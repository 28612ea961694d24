//! The three roles, written once as message-driven state machines (no I/O, no clocks): the same
//! code runs inside the in-process engine and inside each iceoryx2 process.
pub mod coordinator;
pub mod failsafe;
pub mod inbox;
pub mod lockstep;
pub mod messages;
pub mod plant;
pub mod radio;
pub mod setup;
pub mod telemetry;
pub mod vehicle;
