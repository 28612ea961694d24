//! `[output]`: what a run writes besides its statistics. Large fleets produce one telemetry row
//! per vehicle per tick (10,000 vehicles at 10 Hz is 100,000 rows a simulated second), so scale
//! runs thin or switch off the CSV; the statistics in summary.json always see every tick.
use super::Problems;
use serde::{Deserialize, Serialize};

/// The `[output]` table of a configuration.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct OutputConfig {
    /// Write the telemetry rows of every n-th tick (ticks 0, n, 2n, …) to telemetry.csv.
    /// 1 (default): every tick; 0: no rows (the file keeps its header).
    pub telemetry_every_ticks: u64,
    /// Rows messages.csv may hold: one per coordination message, in time order; the ones
    /// past it are counted in summary.json's `message_log.left_out` and not written.
    /// 1000000 (default) is about 75 MB; 0: no messages.csv.
    pub messages_max_rows: u64,
}

impl Default for OutputConfig {
    fn default() -> Self {
        OutputConfig {
            telemetry_every_ticks: 1,
            messages_max_rows: 1_000_000,
        }
    }
}

impl OutputConfig {
    /// Whether the rows of `tick` go to telemetry.csv.
    pub fn writes_tick(&self, tick: u64) -> bool {
        self.telemetry_every_ticks != 0 && tick.is_multiple_of(self.telemetry_every_ticks)
    }

    /// Every u64 is a meaningful value; kept for the uniform `check` interface of config tables.
    pub fn check(&self, _key: &str, _problems: &mut Problems) {}
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn thinning_selects_every_nth_tick_and_zero_selects_none() {
        let every = |n| OutputConfig {
            telemetry_every_ticks: n,
            ..OutputConfig::default()
        };
        assert!((0..20).all(|t| every(1).writes_tick(t)));
        let tenth: Vec<u64> = (0..35).filter(|&t| every(10).writes_tick(t)).collect();
        assert_eq!(tenth, vec![0, 10, 20, 30]);
        assert!((0..20).all(|t| !every(0).writes_tick(t)));
        assert_eq!(OutputConfig::default(), every(1));
    }
}
