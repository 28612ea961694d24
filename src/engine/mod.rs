//! What moves messages between the roles. [`inproc`] calls them directly in one thread; [`ipc`]
//! runs each role as its own OS process over iceoryx2. [`run`] is the shared front: it builds the
//! roles from a configuration, drives them and writes the run directory.
pub mod inproc;
pub mod ipc;
pub mod processes;
pub mod run;
