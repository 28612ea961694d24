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
pub const MESSAGES_CSV: &str = "messages.csv";
pub const EVENTS_JSONL: &str = "events.jsonl";

/// What a command does with an output directory that already holds files.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ExistingOutput {
    /// Refuse it: an earlier run's files would be mixed into the new one's (the launcher merges
    /// every `processes/*.json` it finds).
    #[default]
    Refuse,
    /// Clear it first (`--force`), if it holds uavbs output.
    Clear,
}

/// Why an output directory cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum OutputDirError {
    #[error(
        "{} is not empty (an earlier run's files would be mixed into this one): choose another --out, or pass --force to clear it first",
        .dir.display()
    )]
    NotEmpty { dir: PathBuf },
    #[error(
        "--force would delete everything in {}, which holds no uavbs output (no config.toml in it or in a folder of it): clear it yourself or choose another --out",
        .dir.display()
    )]
    NotOurs { dir: PathBuf },
    #[error("{} is not a directory: choose another --out", .dir.display())]
    NotADirectory { dir: PathBuf },
    #[error("{}", write_failure(.dir, .source))]
    Io { dir: PathBuf, source: io::Error },
}

impl OutputDirError {
    /// 2 when the user must choose (another directory, or --force; a folder they may not write
    /// to is one), 1 when clearing failed otherwise.
    pub fn exit_code(&self) -> u8 {
        match self {
            OutputDirError::Io { source, .. }
                if !matches!(
                    source.kind(),
                    io::ErrorKind::PermissionDenied | io::ErrorKind::ReadOnlyFilesystem
                ) =>
            {
                1
            }
            _ => 2,
        }
    }
}

/// Makes `dir` ready to receive a new run: absent or empty is fine; a directory with files is
/// refused, or cleared with [`ExistingOutput::Clear`] when it holds uavbs output (a
/// config.toml in it or in one of its folders: a run, a sweep or a comparison).
pub fn claim_output_dir(dir: &Path, existing: ExistingOutput) -> Result<(), OutputDirError> {
    let io = |source| OutputDirError::Io {
        dir: dir.to_path_buf(),
        source,
    };
    let entries = match std::fs::read_dir(dir) {
        Ok(entries) => entries.collect::<io::Result<Vec<_>>>().map_err(io)?,
        Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(()),
        Err(_) if dir.exists() && !dir.is_dir() => {
            return Err(OutputDirError::NotADirectory {
                dir: dir.to_path_buf(),
            })
        }
        Err(e) => return Err(io(e)),
    };
    if entries.is_empty() {
        return Ok(());
    }
    if existing == ExistingOutput::Refuse {
        return Err(OutputDirError::NotEmpty {
            dir: dir.to_path_buf(),
        });
    }
    let holds_output = dir.join(CONFIG_TOML).is_file()
        || entries.iter().any(|e| e.path().join(CONFIG_TOML).is_file());
    if !holds_output {
        return Err(OutputDirError::NotOurs {
            dir: dir.to_path_buf(),
        });
    }
    for entry in entries {
        let path = entry.path();
        // file_type does not follow symbolic links: a link is removed, never its target.
        if entry.file_type().map_err(io)?.is_dir() {
            std::fs::remove_dir_all(&path).map_err(io)?;
        } else {
            std::fs::remove_file(&path).map_err(io)?;
        }
    }
    Ok(())
}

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

/// What a failed write of a run's file says: a full disk in those words, with the path and
/// what to do; anything else as the system phrases it.
pub fn write_failure(path: &Path, e: &io::Error) -> String {
    if e.kind() == io::ErrorKind::StorageFull {
        format!(
            "no space left on device writing {}: free space on that filesystem or write the run elsewhere (--out DIR)",
            path.display()
        )
    } else {
        format!("{}: {e}", path.display())
    }
}

/// Bytes an unprivileged writer may still put on the filesystem that holds `path` (or its
/// nearest existing ancestor), or None when the system cannot say.
pub fn free_bytes(path: &Path) -> Option<u64> {
    use std::os::unix::ffi::OsStrExt;
    let existing = path.ancestors().find(|p| p.exists())?;
    let existing = if existing.as_os_str().is_empty() {
        Path::new(".")
    } else {
        existing
    };
    let c_path = std::ffi::CString::new(existing.as_os_str().as_bytes()).ok()?;
    let mut stats = std::mem::MaybeUninit::<libc::statvfs>::uninit();
    // SAFETY: c_path is NUL-terminated; statvfs fills `stats` when it returns 0.
    let stats = unsafe {
        if libc::statvfs(c_path.as_ptr(), stats.as_mut_ptr()) != 0 {
            return None;
        }
        stats.assume_init()
    };
    Some((stats.f_bavail as u64).saturating_mul(stats.f_frsize as u64))
}

/// Why the recorder stopped a run.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    #[error("{}", write_failure(.path, .source))]
    Write { path: PathBuf, source: io::Error },
    /// The simulation produced NaN or ±∞: the run stops rather than report figures of it.
    #[error(
        "vehicle {vehicle} at tick {tick} (t = {t_s} s): {quantity} is {value}, the simulation diverged and the run stops \
         (check the configuration's wind, speeds, gains and step)"
    )]
    NonFinite {
        vehicle: u32,
        tick: u64,
        t_s: f64,
        quantity: &'static str,
        value: f64,
    },
}

/// Writes telemetry.csv tick by tick and accumulates the run's statistics.
pub struct Recorder {
    /// None: statistics only (benchmarks; no run directory).
    writer: Option<TelemetryWriter<BufWriter<File>>>,
    /// telemetry.csv (for messages).
    path: PathBuf,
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
        let path = run_dir.join(TELEMETRY_CSV);
        let file = File::create(&path)?;
        Ok(Recorder {
            writer: Some(TelemetryWriter::new(BufWriter::new(file))?),
            path,
            output,
            stats: StatsAccumulator::new(epsilon_m),
            ticks_recorded: 0,
        })
    }

    /// Accumulates statistics and writes nothing.
    pub fn stats_only(epsilon_m: f64) -> Recorder {
        Recorder {
            writer: None,
            path: PathBuf::new(),
            output: OutputConfig {
                telemetry_every_ticks: 0,
                messages_max_rows: 0,
            },
            stats: StatsAccumulator::new(epsilon_m),
            ticks_recorded: 0,
        }
    }
}

impl TickSink for Recorder {
    type Error = RecordError;

    fn on_tick(&mut self, rows: &[TelemetryRow]) -> Result<(), RecordError> {
        // Before anything is written or counted: no figure of a diverged simulation survives.
        if let Some((row, bad)) = rows
            .iter()
            .find_map(|r| r.first_non_finite().map(|bad| (r, bad)))
        {
            return Err(RecordError::NonFinite {
                vehicle: row.vehicle,
                tick: self.ticks_recorded,
                t_s: row.t_s,
                quantity: bad.quantity,
                value: bad.value,
            });
        }
        if let Some(writer) = &mut self.writer {
            if self.output.writes_tick(self.ticks_recorded) {
                let failed = |source| RecordError::Write {
                    path: self.path.clone(),
                    source,
                };
                for r in rows {
                    writer.write(r).map_err(&failed)?;
                }
                // Flushed per written tick so that a crashed or interrupted run keeps its rows.
                writer.flush().map_err(&failed)?;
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
    fn a_non_empty_output_is_refused_unless_cleared_and_only_uavbs_output_is_cleared() {
        let base = std::env::temp_dir().join(format!("uavbs-claim-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&base);
        let (absent, run, other) = (base.join("absent"), base.join("run"), base.join("other"));
        assert!(claim_output_dir(&absent, ExistingOutput::Refuse).is_ok());
        std::fs::create_dir_all(&run).unwrap();
        assert!(
            claim_output_dir(&run, ExistingOutput::Refuse).is_ok(),
            "empty"
        );
        std::fs::create_dir_all(run.join("processes")).unwrap();
        std::fs::write(run.join(CONFIG_TOML), "x").unwrap();
        std::fs::write(run.join("processes/vehicle-0.json"), "{}").unwrap();
        let refused = claim_output_dir(&run, ExistingOutput::Refuse).unwrap_err();
        assert!(matches!(refused, OutputDirError::NotEmpty { .. }));
        assert!(refused.to_string().contains("--force"), "{refused}");
        assert_eq!(refused.exit_code(), 2);
        claim_output_dir(&run, ExistingOutput::Clear).unwrap();
        assert_eq!(std::fs::read_dir(&run).unwrap().count(), 0);
        std::fs::create_dir_all(&other).unwrap();
        std::fs::write(other.join("notes.txt"), "mine").unwrap();
        let kept = claim_output_dir(&other, ExistingOutput::Clear).unwrap_err();
        assert!(matches!(kept, OutputDirError::NotOurs { .. }), "{kept}");
        assert!(other.join("notes.txt").exists());
        std::fs::remove_dir_all(&base).unwrap();
    }

    #[test]
    fn civil_dates_match_known_timestamps() {
        assert_eq!(civil_from_unix(0), (1970, 1, 1, 0, 0, 0));
        assert_eq!(civil_from_unix(951_782_400), (2000, 2, 29, 0, 0, 0));
        assert_eq!(civil_from_unix(1_797_168_896), (2026, 12, 13, 13, 34, 56));
    }

    #[test]
    fn an_output_folder_the_user_may_not_write_is_theirs_to_change_and_exits_2() {
        let failure = |kind| OutputDirError::Io {
            dir: PathBuf::from("/x"),
            source: io::Error::from(kind),
        };
        assert_eq!(failure(io::ErrorKind::PermissionDenied).exit_code(), 2);
        assert_eq!(failure(io::ErrorKind::ReadOnlyFilesystem).exit_code(), 2);
        assert_eq!(failure(io::ErrorKind::Other).exit_code(), 1);
    }
}
