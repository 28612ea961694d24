//! `uavbs run` and `uavbs live`: fly a scenario into a run directory (in process or as a
//! fleet of processes, optionally under the live dashboard), and attach the dashboard to a
//! run directory.
use super::logging::log_to_file;
use super::CliError;
use crate::engine::ipc::WaitMode;
use crate::fleet::processes::launcher::{run_ipc, LaunchOptions};
use crate::fleet::processes::TimeMode;
use crate::fleet::run::{io_error, run_inprocess_threads, run_inprocess_with_faults, RunError};
use crate::fleet::scenario::load_config;
use crate::output::run_dir::default_run_dir;
use std::path::{Path, PathBuf};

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
            std::fs::create_dir_all(&logs).map_err(io_error(&logs))?;
            let path = logs.join("launcher.log");
            log_to_file(Some(&path)).map_err(io_error(&path))?;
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
            run_inprocess_with_faults(&config, &run_dir)?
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
