//! The run directory: where a run's files go, and the recorder that fills telemetry.csv while the
//! run goes on.
use crate::core::config::OutputConfig;
use crate::output::stats::StatsAccumulator;
use crate::output::telemetry::TelemetryWriter;
use crate::roles::lockstep::TickSink;
use crate::roles::telemetry::TelemetryRow;
use std::fs::File;
use std::io::{self, BufWriter};
use std::path::{Path, PathBuf};

pub const TELEMETRY_CSV: &str = "telemetry.csv";
pub const SUMMARY_JSON: &str = "summary.json";
pub const CONFIG_TOML: &str = "config.toml";

/// `runs/<scenario>-<UTC date-time>-<pid>` under `base`: unique, sortable, readable.
pub fn default_run_dir(base: &Path, scenario: &str, unix_time_s: u64, pid: u32) -> PathBuf {
    let (y, mo, d, h, mi, s) = civil_from_unix(unix_time_s);
    base.join(format!(
        "{scenario}-{y:04}{mo:02}{d:02}-{h:02}{mi:02}{s:02}-{pid}"
    ))
}

/// UTC calendar date and time of a Unix timestamp (Howard Hinnant's days-from-civil inverse).
fn civil_from_unix(t: u64) -> (i64, u32, u32, u32, u32, u32) {
    let days = (t / 86_400) as i64;
    let secs = (t % 86_400) as u32;
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = (doy - (153 * mp + 2) / 5 + 1) as u32;
    let month = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
    let year = yoe + era * 400 + i64::from(month <= 2);
    (year, month, day, secs / 3600, secs / 60 % 60, secs % 60)
}

/// Writes telemetry.csv tick by tick and accumulates the run's statistics.
pub struct Recorder {
    /// None: statistics only (benchmarks; no run directory).
    writer: Option<TelemetryWriter<BufWriter<File>>>,
    output: OutputConfig,
    pub stats: StatsAccumulator,
    pub ticks_recorded: u64,
}

impl Recorder {
    /// Writes every tick's rows.
    pub fn create(run_dir: &Path, epsilon_m: f64) -> io::Result<Recorder> {
        Recorder::with_output(run_dir, epsilon_m, OutputConfig::default())
    }

    /// Writes the rows of the ticks `output` selects; the statistics see every tick.
    pub fn with_output(
        run_dir: &Path,
        epsilon_m: f64,
        output: OutputConfig,
    ) -> io::Result<Recorder> {
        let file = File::create(run_dir.join(TELEMETRY_CSV))?;
        Ok(Recorder {
            writer: Some(TelemetryWriter::new(BufWriter::new(file))?),
            output,
            stats: StatsAccumulator::new(epsilon_m),
            ticks_recorded: 0,
        })
    }

    /// Accumulates statistics and writes nothing.
    pub fn stats_only(epsilon_m: f64) -> Recorder {
        Recorder {
            writer: None,
            output: OutputConfig {
                telemetry_every_ticks: 0,
            },
            stats: StatsAccumulator::new(epsilon_m),
            ticks_recorded: 0,
        }
    }
}

impl TickSink for Recorder {
    type Error = io::Error;

    fn on_tick(&mut self, rows: &[TelemetryRow]) -> io::Result<()> {
        if let Some(writer) = &mut self.writer {
            if self.output.writes_tick(self.ticks_recorded) {
                for r in rows {
                    writer.write(r)?;
                }
                // Flushed per written tick so that a crashed or interrupted run keeps its rows.
                writer.flush()?;
            }
        }
        self.stats.add_tick(rows);
        self.ticks_recorded += 1;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn civil_dates_match_known_timestamps() {
        assert_eq!(civil_from_unix(0), (1970, 1, 1, 0, 0, 0));
        assert_eq!(civil_from_unix(951_782_400), (2000, 2, 29, 0, 0, 0));
        assert_eq!(civil_from_unix(1_797_168_896), (2026, 12, 13, 13, 34, 56));
    }
}
