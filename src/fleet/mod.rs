//! A whole run, where the engines meet the run directory: [`run`] flies a fleet in this process
//! and writes its run directory; [`processes`] is the fleet of OS processes (the launcher and
//! the plant, coordinator and vehicle processes) over the iceoryx2 channel layer; [`net`] is a
//! fleet across hosts over Zenoh (one `uavbs node` per host, and their launcher); [`testbed`]
//! makes test hosts on one machine in network namespaces, their links conditioned by the
//! kernel's own tools.
mod child;
pub mod net;
pub mod processes;
pub mod run;
pub mod scenario;
pub mod testbed;
