//! What the engines count as they move messages: messages and bytes per class ([`messages`]),
//! one-way latency per class ([`latency`]) and a record of every coordination message
//! ([`message_log`]). Plain data, written into the run directory by the layers above.
pub mod latency;
pub mod message_log;
pub mod messages;
