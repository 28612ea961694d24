//! What the engines count as they move messages: messages and bytes per class ([`messages`])
//! and one-way latency per class ([`latency`]). Plain counters, written into the run directory
//! by the layers above.
pub mod latency;
pub mod messages;
