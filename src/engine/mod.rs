//! What moves messages between the roles. [`inproc`] calls them directly in one thread
//! ([`inproc_faults`]: with a fault schedule); [`ipc`] is the iceoryx2 channel layer the role
//! processes of one host talk over; [`net`] carries the same channels across hosts on Zenoh. Both count what they move ([`accounting`]) and carry out faults with
//! the same machinery ([`faults`]). Nothing here writes a run directory: that is the layer above.
pub mod accounting;
pub mod faults;
pub mod inproc;
pub mod inproc_faults;
pub mod ipc;
pub mod net;
