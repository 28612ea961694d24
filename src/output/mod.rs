//! The run directory contract: telemetry.csv, summary.json and the statistics behind them.
pub mod atomic;
pub mod progress;
pub mod run_dir;
pub mod stats;
pub mod summary;
pub mod tail;
pub mod telemetry;
