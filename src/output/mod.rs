//! The run directory contract: telemetry.csv, summary.json and the statistics behind them,
//! messages.csv and events.jsonl.
pub mod atomic;
pub mod messages;
pub mod progress;
pub mod run_dir;
pub mod stats;
pub mod summary;
pub mod tail;
pub mod telemetry;
