//! The edge between the command line and the library: reading files, choosing run directories,
//! printing results. The binaries in `bins/` parse arguments and call these.
use crate::core::config::{self, ConfigError, Validated, PAPER_HEXAGON_TOML};
use crate::engine::ipc::WaitMode;
use crate::engine::processes::launcher::{run_ipc, LaunchOptions};
use crate::engine::processes::TimeMode;
use crate::engine::run::{run_inprocess_threads, RunError};
use crate::output::run_dir::default_run_dir;
use std::path::{Path, PathBuf};

/// Errors of the command line, each with the exit code it maps to (2: the user's input is wrong).
#[derive(Debug, thiserror::Error)]
pub enum CliError {
    #[error("cannot read {path}: {source} (check the path, or omit it to use the built-in paper scenario)")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{0}")]
    Config(#[from] ConfigError),
    #[error("{0}")]
    Run(#[from] RunError),
    #[error("{0}")]
    Sweep(#[from] crate::sweep::SweepError),
    /// `--live` / `uavbs live` asked for something the live view cannot do.
    #[error("{0}")]
    Live(String),
}

impl CliError {
    pub fn exit_code(&self) -> u8 {
        match self {
            CliError::Read { .. } | CliError::Config(_) => 2,
            CliError::Run(_) => 1,
            CliError::Sweep(
                crate::sweep::SweepError::Run { .. } | crate::sweep::SweepError::Io { .. },
            ) => 1,
            CliError::Sweep(_) => 2,
            CliError::Live(_) => 2,
        }
    }
}

/// Logs go to stderr (or to [`log_to_file`]'s file), level from RUST_LOG (default: warnings and
/// errors).
pub fn init_logging() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn,iceoryx2_bb_loggers=error"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(|| LogWriter)
        .try_init();
}

/// The file this process logs to instead of stderr, while the live dashboard owns the terminal
/// (a warning printed over it would scribble on the screen until the next redraw).
static LOG_FILE: std::sync::Mutex<Option<(PathBuf, std::fs::File)>> = std::sync::Mutex::new(None);

/// Sends this process's log lines to `path` (appended) from now on; None: back to stderr.
/// Returns the file it was writing to, if any.
pub fn log_to_file(path: Option<&Path>) -> std::io::Result<Option<PathBuf>> {
    let file = match path {
        Some(p) => Some((
            p.to_path_buf(),
            std::fs::OpenOptions::new()
                .create(true)
                .append(true)
                .open(p)?,
        )),
        None => None,
    };
    let mut current = LOG_FILE.lock().unwrap_or_else(|e| e.into_inner());
    Ok(std::mem::replace(&mut *current, file).map(|(p, _)| p))
}

/// Writes a log line to the file of [`log_to_file`] if there is one, else to stderr.
struct LogWriter;

impl std::io::Write for LogWriter {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let mut current = LOG_FILE.lock().unwrap_or_else(|e| e.into_inner());
        match current.as_mut() {
            Some((_, file)) => file.write(buf),
            None => std::io::stderr().write(buf),
        }
    }

    fn flush(&mut self) -> std::io::Result<()> {
        let mut current = LOG_FILE.lock().unwrap_or_else(|e| e.into_inner());
        match current.as_mut() {
            Some((_, file)) => file.flush(),
            None => std::io::stderr().flush(),
        }
    }
}

/// The name and text of a configuration file, or of the built-in paper scenario when `path` is
/// None.
pub fn config_text(path: Option<&Path>) -> Result<(String, String), CliError> {
    Ok(match path {
        Some(p) => (
            p.display().to_string(),
            std::fs::read_to_string(p).map_err(|source| CliError::Read {
                path: p.to_path_buf(),
                source,
            })?,
        ),
        None => (
            "paper-hexagon.toml (built in)".to_string(),
            PAPER_HEXAGON_TOML.to_string(),
        ),
    })
}

/// Reads and validates a configuration (the built-in paper scenario when `path` is None), with
/// overrides applied; prints warnings to stderr.
pub fn load_config(path: Option<&Path>, overrides: &[String]) -> Result<Validated, CliError> {
    let (name, text) = config_text(path)?;
    let mut validated = config::parse_with_overrides(&name, &text, overrides)?;
    if let Some(resolved) = resolve_slot_files(&validated.config, path)? {
        // Validate again with the slots written out, so that eq. 2 and the slot count are
        // checked for them too; the run directory's config.toml then carries the slots.
        validated = config::parse(&name, &config::to_toml(&resolved))?;
    }
    for w in &validated.warnings {
        eprintln!("{name}: {w}");
    }
    Ok(validated)
}

/// Reads a `slots_csv` formation's file (relative paths from the config file's folder) and
/// returns the configuration with explicit slots, or None when there is nothing to read.
fn resolve_slot_files(
    config: &crate::core::config::Config,
    config_path: Option<&Path>,
) -> Result<Option<crate::core::config::Config>, CliError> {
    use crate::core::config::Mission;
    use crate::core::formation::{FormationError, FormationShape};
    let Mission::Formation(m) = &config.mission else {
        return Ok(None);
    };
    let FormationShape::SlotsCsv { path } = &m.formation else {
        return Ok(None);
    };
    let base = config_path
        .and_then(Path::parent)
        .unwrap_or_else(|| Path::new("."));
    let file = base.join(path);
    let offsets = m
        .formation
        .offsets_with_reader(|_| {
            std::fs::read_to_string(&file).map_err(|e| FormationError::CsvUnreadable {
                path: file.display().to_string(),
                reason: e.to_string(),
            })
        })
        .map_err(|e| {
            CliError::Config(config::ConfigError::Invalid {
                source_name: "mission.formation.path".into(),
                problems: vec![config::Problem::error(
                    "mission.formation.path",
                    path,
                    e.to_string(),
                )],
            })
        })?;
    let mut resolved = config.clone();
    if let Mission::Formation(m) = &mut resolved.mission {
        m.formation = FormationShape::Slots {
            offsets: offsets.iter().map(|o| [o.x, o.y]).collect(),
        };
    }
    Ok(Some(resolved))
}

#[derive(Debug, Clone, PartialEq)]
pub enum EngineChoice {
    InProcess,
    /// One OS process per role over iceoryx2.
    Processes {
        mode: TimeMode,
        wait: WaitMode,
    },
}

pub struct RunOptions {
    pub config: Option<PathBuf>,
    pub out: Option<PathBuf>,
    pub engine: EngineChoice,
    pub overrides: Vec<String>,
    /// Render figures and report.html into the run directory at the end.
    pub report: bool,
    /// In-process engine: threads for the vehicles' control steps (results do not depend on it).
    pub threads: usize,
    /// ipc engine: show the live terminal dashboard while the fleet flies (instead of the
    /// progress bar).
    pub live: bool,
}

/// The live view running on its own thread beside the launcher.
struct LiveThread {
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
    thread: std::thread::JoinHandle<std::io::Result<crate::live::LiveExit>>,
}

impl LiveThread {
    fn start(run_dir: &Path, speed: Option<f64>) -> Result<LiveThread, CliError> {
        use std::io::IsTerminal;
        if !std::io::stdout().is_terminal() {
            return Err(CliError::Live(
                "--live needs a terminal on stdout: run it in a terminal (or drop --live; `uavbs live RUN_DIR` attaches later)".into(),
            ));
        }
        // The dashboard owns the terminal: no progress bar under it.
        crate::output::progress::suppress(true);
        let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let (dir, flag) = (run_dir.to_path_buf(), stop.clone());
        let thread = std::thread::Builder::new()
            .name("live".into())
            .spawn(move || {
                let exit = crate::live::run_dashboard(&dir, speed, &flag)?;
                match exit {
                    // Ctrl-C in raw mode is a key, not a signal: hand it to the launcher's handler.
                    // SAFETY: raise(3) on this process; the launcher handles SIGINT by stopping the fleet.
                    crate::live::LiveExit::Interrupt => unsafe {
                        libc::raise(libc::SIGINT);
                    },
                    crate::live::LiveExit::Quit => {
                        eprintln!("live view closed; the run goes on (Ctrl-C stops it)")
                    }
                    crate::live::LiveExit::Stopped => {}
                }
                Ok(exit)
            })
            .map_err(|e| CliError::Live(format!("cannot start the live view: {e}")))?;
        Ok(LiveThread { stop, thread })
    }

    /// Closes the view (the run is over) and gives the terminal back.
    fn finish(self) {
        self.stop.store(true, std::sync::atomic::Ordering::SeqCst);
        match self.thread.join() {
            Ok(Err(e)) => tracing::warn!(error = %e, "the live view failed"),
            Err(_) => tracing::warn!("the live view panicked"),
            Ok(Ok(_)) => {}
        }
    }
}

/// `uavbs live RUN_DIR`: the dashboard of a running (or finished) run directory, until q.
pub fn live(run_dir: &Path) -> Result<(), CliError> {
    use std::io::IsTerminal;
    if !run_dir.join(crate::output::run_dir::CONFIG_TOML).exists() {
        return Err(CliError::Live(format!(
            "{} is not a run directory (no config.toml): pass the --out of a `uavbs run --engine ipc`",
            run_dir.display()
        )));
    }
    if !std::io::stdout().is_terminal() {
        return Err(CliError::Live(
            "uavbs live needs a terminal on stdout".into(),
        ));
    }
    let stop = std::sync::atomic::AtomicBool::new(false);
    crate::live::run_dashboard(run_dir, None, &stop)
        .map_err(|e| CliError::Live(format!("live view: {e}")))?;
    Ok(())
}

pub fn run(options: &RunOptions) -> Result<(), CliError> {
    let validated = load_config(options.config.as_deref(), &options.overrides)?;
    let config = validated.config;
    let run_dir = options.out.clone().unwrap_or_else(|| {
        let now = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_secs())
            .unwrap_or(0);
        default_run_dir(
            Path::new("runs"),
            &config.scenario.name,
            now,
            std::process::id(),
        )
    });
    let live = match (options.live, &options.engine) {
        (false, _) => None,
        (true, EngineChoice::Processes { mode, .. }) => {
            let speed = match mode {
                TimeMode::Realtime { speed } => Some(*speed),
                TimeMode::Lockstep => None,
            };
            let live = LiveThread::start(&run_dir, speed)?;
            let logs = run_dir.join("logs");
            std::fs::create_dir_all(&logs).map_err(crate::engine::run::io_error(&logs))?;
            let path = logs.join("launcher.log");
            log_to_file(Some(&path)).map_err(crate::engine::run::io_error(&path))?;
            Some(live)
        }
        (true, EngineChoice::InProcess) => {
            return Err(CliError::Live(
                "--live needs --engine ipc (best with --mode realtime --speed S): the in-process engine has no processes to watch".into(),
            ))
        }
    };
    let summary = match options.engine {
        // A fault schedule needs the fault-aware in-process link; without one the plain engine.
        EngineChoice::InProcess if !config.faults.is_empty() => {
            crate::engine::processes::reference::run_inprocess_with_faults(&config, &run_dir)?
        }
        EngineChoice::InProcess => run_inprocess_threads(&config, &run_dir, options.threads)?,
        EngineChoice::Processes { mode, wait } => {
            let outcome = run_ipc(
                &config,
                &run_dir,
                &LaunchOptions {
                    mode,
                    wait,
                    bin_dir: None,
                },
            );
            // Give the terminal back before anything is printed, errors included.
            if let Some(live) = live {
                live.finish();
                if let Ok(Some(path)) = log_to_file(None) {
                    let written = std::fs::metadata(&path).map_or(0, |m| m.len());
                    if written > 0 {
                        eprintln!(
                            "launcher warnings while the dashboard ran: {}",
                            path.display()
                        );
                    }
                }
            }
            outcome?
        }
    };
    if summary.engine == "ipc" {
        let m = &summary.messages;
        println!(
            "messages per vehicle per second: coordination {:.4}, sensor/actuator {:.2}; deadline misses {}",
            m.get("coordination").map_or(0.0, |c| c.per_vehicle_per_s),
            m.get("sensor_actuator").map_or(0.0, |c| c.per_vehicle_per_s),
            summary.deadline_misses
        );
    }
    println!(
        "{}: {} vehicles, {:.0} s simulated in {:.3} s ({:.0}× real time); transfer formation error mean {:.2} m, max {:.2} m",
        summary.scenario,
        summary.vehicles,
        summary.sim_time_s,
        summary.wall_time_s,
        summary.real_time_factor,
        summary.formation.mean_position_error_m,
        summary.formation.max_position_error_m
    );
    println!("run directory: {}", run_dir.display());
    if options.report {
        let report = crate::report::render_run(&run_dir)
            .map_err(|e| CliError::Run(RunError::Runtime(format!("report: {e}"))))?;
        println!("report: {}", report.report_html.display());
    }
    Ok(())
}

pub fn bench_fleet(vehicles: usize, ticks: u64, wait: WaitMode) -> Result<(), CliError> {
    let dir = std::env::temp_dir().join(format!("uavbs-bench-fleet-{}", std::process::id()));
    let result = crate::bench::fleet(vehicles, ticks, wait, &dir);
    let _ = std::fs::remove_dir_all(&dir);
    let r = result?;
    println!(
        "fleet of {} vehicle processes, {} ticks at 10 Hz: {:.0} ticks/s ({:.0}× real time) over iceoryx2; \
         in process {:.0} ticks/s; launch to results {:.2} s",
        r.vehicles, r.ticks, r.ipc_ticks_per_s, r.ipc_real_time_factor, r.inproc_ticks_per_s, r.ipc_total_s
    );
    Ok(())
}

/// `uavbs bench engine`: the in-process engine on the scaled polygon scenario at 10 Hz, with
/// telemetry off (statistics on), ticks per second, nanoseconds per vehicle step and real-time
/// factor over `ticks` ticks after one warm-up tick; with `mission`, over the whole mission,
/// phase by phase (each stage costs differently: a polyline query is not a circle's), `repeat`
/// times, each phase's fastest and median run.
pub fn bench_engine(
    vehicles: usize,
    ticks: u64,
    threads: usize,
    mission: bool,
    repeat: usize,
) -> Result<(), CliError> {
    if mission {
        let runs = (0..repeat.max(1))
            .map(|_| engine_mission_bench(vehicles, threads))
            .collect::<Result<Vec<_>, _>>()?;
        println!(
            "in-process engine, {vehicles} vehicles at 10 Hz, {threads} thread(s), whole mission, \
             fastest and median of {} run(s):",
            runs.len()
        );
        println!(
            "{:<24} {:>7} {:>10} {:>9} {:>12} {:>14}",
            "phase", "ticks", "ticks/s", "ns/step", "× real time", "median ns/step"
        );
        for PhaseSpread {
            phase,
            fastest: f,
            median_ns_per_vehicle_step,
        } in phase_spreads(&runs)
        {
            println!(
                "{:<24} {:>7} {:>10.1} {:>9.0} {:>12.1} {:>14.0}",
                phase,
                f.ticks,
                f.ticks_per_s,
                f.ns_per_vehicle_step,
                f.real_time_factor,
                median_ns_per_vehicle_step
            );
        }
        return Ok(());
    }
    let r = engine_bench(vehicles, ticks, threads)?;
    println!(
        "in-process engine, {} vehicles, {} ticks at 10 Hz, {} thread(s): {:.1} ticks/s, {:.0} ns per vehicle step, {:.1}× real time",
        r.vehicles, r.ticks, r.threads, r.ticks_per_s, r.ns_per_vehicle_step, r.real_time_factor
    );
    Ok(())
}

/// Figures of one `uavbs bench engine` measurement.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EngineBench {
    pub vehicles: usize,
    pub ticks: u64,
    pub threads: usize,
    pub ticks_per_s: f64,
    pub ns_per_vehicle_step: f64,
    pub real_time_factor: f64,
}

/// Measures the in-process engine (see [`bench_engine`]).
pub fn engine_bench(vehicles: usize, ticks: u64, threads: usize) -> Result<EngineBench, CliError> {
    let config = crate::bench::fleet_config(vehicles, ticks + 1)?;
    let mut engine = bench_engine_of(&config, threads)?;
    engine.run_ticks(1)?;
    let started = std::time::Instant::now();
    engine.run_ticks(ticks)?;
    Ok(EngineBench::timed(
        &engine,
        ticks,
        threads,
        started.elapsed().as_secs_f64(),
    ))
}

impl EngineBench {
    fn timed(
        engine: &crate::engine::run::InProcessEngine,
        ticks: u64,
        threads: usize,
        wall_s: f64,
    ) -> EngineBench {
        let wall_s = wall_s.max(1e-12);
        let vehicles = engine.plan.vehicles;
        EngineBench {
            vehicles,
            ticks,
            threads,
            ticks_per_s: ticks as f64 / wall_s,
            ns_per_vehicle_step: wall_s * 1e9 / (ticks as f64 * vehicles.max(1) as f64),
            real_time_factor: ticks as f64 * engine.plan.dt_s / wall_s,
        }
    }
}

/// The benchmark's engine: statistics on, telemetry off.
fn bench_engine_of(
    config: &crate::core::config::Config,
    threads: usize,
) -> Result<crate::engine::run::InProcessEngine, CliError> {
    let recorder =
        crate::output::run_dir::Recorder::stats_only(crate::engine::run::epsilon_of(config));
    Ok(crate::engine::run::InProcessEngine::new(
        config, recorder, threads,
    )?)
}

/// The figures of one phase of a whole-mission engine benchmark.
#[derive(Debug, Clone, PartialEq)]
pub struct PhaseBench {
    pub phase: &'static str,
    pub figures: EngineBench,
}

/// One phase over repeated mission benchmarks: its fastest run and the median time per step.
#[derive(Debug, Clone, PartialEq)]
pub struct PhaseSpread {
    pub phase: &'static str,
    pub fastest: EngineBench,
    pub median_ns_per_vehicle_step: f64,
}

/// Each phase of `runs` (results of [`engine_mission_bench`], the same phases in the same
/// order): the fastest run and the median (of the middle two for an even count). Shared hosts
/// vary by a tenth from one run to the next, so one run says little.
pub fn phase_spreads(runs: &[Vec<PhaseBench>]) -> Vec<PhaseSpread> {
    let Some(first) = runs.first() else {
        return Vec::new();
    };
    (0..first.len())
        .map(|k| {
            let mut of_phase: Vec<&EngineBench> = runs.iter().map(|r| &r[k].figures).collect();
            of_phase.sort_by(|a, b| a.ns_per_vehicle_step.total_cmp(&b.ns_per_vehicle_step));
            let middle = of_phase.len() / 2;
            let median_ns_per_vehicle_step = if of_phase.len() % 2 == 1 {
                of_phase[middle].ns_per_vehicle_step
            } else {
                0.5 * (of_phase[middle - 1].ns_per_vehicle_step
                    + of_phase[middle].ns_per_vehicle_step)
            };
            PhaseSpread {
                phase: first[k].phase,
                fastest: *of_phase[0],
                median_ns_per_vehicle_step,
            }
        })
        .collect()
}

/// Flies the scaled polygon scenario's whole mission in process and times each phase: circling
/// at the starts (before the assignment), transit and serving area A, the transfer along the
/// group path, serving area B, and the whole mission.
pub fn engine_mission_bench(vehicles: usize, threads: usize) -> Result<Vec<PhaseBench>, CliError> {
    let mut config = crate::bench::fleet_config(vehicles, 1)?;
    // The mission's own end: the transfer's length and area B's serving time.
    config.scenario.duration_s = None;
    let mut engine = bench_engine_of(&config, threads)?;
    let plan = engine.plan.clone();
    let crate::core::mission::PlanKind::Formation(f) = &plan.kind else {
        unreachable!("the bench scenario is a formation")
    };
    let transfer_end = f.transfer_tick + (f.transfer_duration_s() / plan.dt_s).ceil() as u64;
    let phases = [
        ("circling at the starts", f.assign_tick),
        ("transit, serving A", f.transfer_tick),
        ("transfer", transfer_end.min(plan.ticks)),
        ("serving B", plan.ticks),
    ];
    let mut figures = Vec::new();
    let mut total_s = 0.0;
    for (phase, until) in phases {
        let ticks = until.saturating_sub(engine.plant.tick());
        let started = std::time::Instant::now();
        engine.run_ticks(ticks)?;
        let wall_s = started.elapsed().as_secs_f64();
        total_s += wall_s;
        figures.push(PhaseBench {
            phase,
            figures: EngineBench::timed(&engine, ticks, threads, wall_s),
        });
    }
    figures.push(PhaseBench {
        phase: "whole mission",
        figures: EngineBench::timed(&engine, engine.plant.tick(), threads, total_s),
    });
    Ok(figures)
}

/// `uavbs sweep`: runs the grid and prints where sweep.csv went.
pub fn sweep(
    path: Option<&Path>,
    sets: &[String],
    seeds: u64,
    out: Option<PathBuf>,
    threads: usize,
) -> Result<(), CliError> {
    let (config_name, config_text) = config_text(path)?;
    let axes = sets
        .iter()
        .map(|s| crate::sweep::parse_axis(s))
        .collect::<Result<Vec<_>, _>>()?;
    let out = out.unwrap_or_else(|| {
        let now = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_secs())
            .unwrap_or(0);
        default_run_dir(Path::new("runs"), "sweep", now, std::process::id())
    });
    let rows = crate::sweep::run_sweep(&crate::sweep::SweepOptions {
        config_name,
        config_text,
        axes,
        seeds,
        out: out.clone(),
        threads,
    })?;
    println!(
        "{} runs; summary: {}",
        rows.len(),
        out.join(crate::sweep::SWEEP_CSV).display()
    );
    Ok(())
}

/// `uavbs report RUN_DIR`: figures and report.html from the CSV and JSON alone.
pub fn report(run_dir: &Path) -> Result<(), CliError> {
    let out = crate::report::render_run(run_dir)
        .map_err(|e| CliError::Run(RunError::Runtime(format!("report: {e}"))))?;
    println!(
        "{} figures; report: {}",
        out.figures.len(),
        out.report_html.display()
    );
    Ok(())
}

pub fn config_show(path: Option<&Path>, overrides: &[String]) -> Result<(), CliError> {
    let validated = load_config(path, overrides)?;
    print!("{}", config::to_toml(&validated.config));
    Ok(())
}

pub fn config_check(path: &Path, overrides: &[String]) -> Result<(), CliError> {
    let validated = load_config(Some(path), overrides)?;
    println!(
        "{}: valid ({} warning(s))",
        path.display(),
        validated.warnings.len()
    );
    Ok(())
}

/// `uavbs bench ipc`: with `child` (`CASE MODE RUN_ID`, hidden on the command line) this process
/// is the echoing side of one case; otherwise it measures every case and prints the table.
pub fn bench_ipc(
    options: &crate::bench_ipc::BenchIpcOptions,
    child: Option<&[String]>,
) -> Result<(), crate::bench_ipc::BenchIpcError> {
    if let Some(child) = child {
        let arg = |i: usize| child.get(i).map(String::as_str).unwrap_or("");
        return crate::bench_ipc::run_child(arg(0), arg(1), arg(2));
    }
    print!("{}", crate::bench_ipc::preamble(options));
    let rows = crate::bench_ipc::run(options)?;
    print!("{}", crate::bench_ipc::table(&rows));
    let load = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    println!("load average after: {}", load.trim());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    #[test]
    fn log_lines_go_to_the_file_while_one_is_set_and_to_stderr_after() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("launcher.log");
        assert_eq!(log_to_file(Some(&path)).unwrap(), None);
        LogWriter
            .write_all(b"a warning over the dashboard\n")
            .unwrap();
        assert_eq!(log_to_file(None).unwrap(), Some(path.clone()));
        LogWriter.write_all(b"after the dashboard\n").unwrap();
        let written = std::fs::read_to_string(&path).unwrap();
        assert!(
            written.contains("a warning over the dashboard\n"),
            "{written}"
        );
        assert!(!written.contains("after the dashboard"), "{written}");
    }
}
