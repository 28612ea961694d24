//! `uavbs run` and `uavbs live`: fly a scenario into a run directory (in process or as a
//! fleet of processes, optionally under the live dashboard), and attach the dashboard to a
//! run directory.
use super::logging::log_to_file;
use super::CliError;
use crate::core::mission::Stage;
use crate::engine::ipc::WaitMode;
use crate::fleet::net::launcher::{run_net, Loopback, NetLaunchOptions, NetRun};
use crate::fleet::net::netns::TestHosts;
use crate::fleet::processes::launcher::{run_ipc, LaunchOptions};
use crate::fleet::processes::TimeMode;
use crate::fleet::run::{io_error, run_inprocess_threads, run_inprocess_with_faults, RunError};
use crate::fleet::scenario::load_config;
use crate::output::run_dir::{claim_output_dir, default_run_dir, ExistingOutput};
use std::path::{Path, PathBuf};

#[derive(Debug, Clone, PartialEq)]
pub enum EngineChoice {
    InProcess,
    /// One OS process per role over iceoryx2.
    Processes {
        mode: TimeMode,
        wait: WaitMode,
    },
    /// One `uavbs node` process per host over Zenoh on this machine, in lockstep or realtime.
    Net {
        /// Air hosts of the deployment made when the configuration has none.
        air_hosts: Option<usize>,
        /// Each host in its own network namespace (`--net-hosts netns`), or plain children on
        /// 127.0.0.1.
        test_hosts: bool,
        /// `--link` values.
        links: Vec<String>,
        /// `--transport`: the Zenoh link of the deployment the launcher makes.
        transport: Option<crate::fleet::net::launcher::HostTransport>,
        /// None: lockstep; Some: realtime, with `[[faults.hosts]]` applied.
        realtime: Option<crate::fleet::net::launcher::RealtimeLaunch>,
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
    /// What to do when the run directory already holds files.
    pub existing: ExistingOutput,
    /// Record RUN_DIR/run.mcap while the run goes on.
    pub mcap: bool,
    /// Serve the run live on a Foxglove WebSocket server at this address.
    pub foxglove: Option<std::net::SocketAddr>,
}

/// The Foxglove channels of a running run, fed from its run directory on their own thread.
struct FoxgloveThread {
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
    thread: std::thread::JoinHandle<Result<Option<PathBuf>, crate::report::ReportError>>,
}

impl FoxgloveThread {
    fn start(
        config: &crate::core::config::Config,
        run_dir: &Path,
        options: &RunOptions,
    ) -> Result<Option<FoxgloveThread>, CliError> {
        use crate::report::foxglove::{follow_run, FoxglovePublisher, FoxgloveSinks};
        if !options.mcap && options.foxglove.is_none() {
            return Ok(None);
        }
        std::fs::create_dir_all(run_dir).map_err(io_error(run_dir))?;
        let sinks = FoxgloveSinks {
            mcap: options.mcap.then(|| run_dir.join("run.mcap")),
            websocket: options.foxglove,
        };
        let publisher = FoxglovePublisher::open(config, &sinks).map_err(|e| match e {
            crate::report::ReportError::Export(message) => CliError::Usage(message),
            other => CliError::Run(RunError::Runtime(format!("foxglove: {other}"))),
        })?;
        if let (Some(address), Some(port)) = (options.foxglove, publisher.websocket_port()) {
            println!(
                "foxglove: serving on ws://{}:{port} (Foxglove: Open connection)",
                address.ip()
            );
        }
        let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let (dir, flag) = (run_dir.to_path_buf(), stop.clone());
        let thread = std::thread::Builder::new()
            .name("foxglove".into())
            .spawn(move || follow_run(publisher, &dir, &flag))
            .map_err(|e| RunError::Runtime(format!("cannot start the Foxglove thread: {e}")))?;
        Ok(Some(FoxgloveThread { stop, thread }))
    }

    /// Publishes the rest of the run and closes the file and the server.
    fn finish(self) -> Result<Option<PathBuf>, CliError> {
        self.stop.store(true, std::sync::atomic::Ordering::SeqCst);
        match self.thread.join() {
            Ok(result) => {
                result.map_err(|e| CliError::Run(RunError::Runtime(format!("foxglove: {e}"))))
            }
            Err(_) => Err(CliError::Run(RunError::Runtime(
                "foxglove: the publishing thread panicked".into(),
            ))),
        }
    }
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
            return Err(CliError::Usage(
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
            .map_err(|e| RunError::Runtime(format!("cannot start the live view: {e}")))?;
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

/// Below this much free space, a failed fleet is reported as a full disk: the role processes
/// that hit ENOSPC could not even log it, and the launcher only sees the plant's exit.
const NEARLY_FULL_BYTES: u64 = 1 << 20;

/// Says "no space left on device" for a run that failed on a (nearly) full filesystem, with the
/// run directory and the free space, before the launcher's own account.
fn explain_full_disk(run_dir: &Path, error: RunError) -> RunError {
    let message = error.to_string();
    match crate::output::run_dir::free_bytes(run_dir) {
        Some(free) if free < NEARLY_FULL_BYTES && !message.contains("no space left") => {
            RunError::Runtime(format!(
                "no space left on device: the filesystem of {} has {free} bytes free; free space or write the run elsewhere (--out DIR). {message}",
                run_dir.display()
            ))
        }
        _ => error,
    }
}

/// The hosts of a finished run across hosts and what crossed between them.
fn print_net_run(run: &NetRun) {
    let hosts = &run.deployment.hosts;
    let messages = &run.summary.messages;
    let count = |class: &str| {
        messages
            .get(class)
            .map_or((0, 0), |c| (c.count, c.wire_bytes))
    };
    let (coordination, coordination_wire) = count("coordination");
    let (clock, clock_wire) = count("clock");
    println!(
        "{} hosts ({} with vehicles); across them: {coordination} coordination messages ({coordination_wire} B on the wire), {clock} clock messages ({clock_wire} B); launch to run directory {:.3} s",
        hosts.len(),
        hosts.iter().filter(|h| !h.vehicles.is_empty()).count(),
        run.launch_wall_time_s
    );
    match &run.summary.testbed {
        Some(testbed) => println!("test hosts {}: {}", testbed.tag, links_line(testbed)),
        None => println!("hosts: plain processes on 127.0.0.1"),
    }
    if let Some(vp) = run
        .summary
        .latency_ns
        .as_ref()
        .and_then(|l| l.get("coordination"))
        .filter(|l| l.samples > 0)
    {
        println!(
            "coordination one-way latency: p50 {:.3} ms, p99 {:.3} ms, max {:.3} ms ({} messages)",
            vp.p50 as f64 / 1e6,
            vp.p99 as f64 / 1e6,
            vp.max as f64 / 1e6,
            vp.samples
        );
    }
}

/// Each host's conditions and what applied them: `ground delay=50ms (simulated), air-1 ideal`.
fn links_line(testbed: &crate::core::testbed::TestbedReport) -> String {
    testbed
        .hosts
        .iter()
        .map(|h| {
            let applied: Vec<String> = h
                .applied
                .iter()
                .map(|a| {
                    format!(
                        "{}={} ({})",
                        a.condition.name(),
                        a.value,
                        a.mechanism.name()
                    )
                })
                .collect();
            match applied.is_empty() {
                true => format!("{} ({}) ideal", h.name, h.address),
                false => format!("{} ({}) {}", h.name, h.address, applied.join(",")),
            }
        })
        .collect::<Vec<_>>()
        .join(", ")
}

/// `uavbs live RUN_DIR`: the dashboard of a running (or finished) run directory, until q.
pub fn live(run_dir: &Path) -> Result<(), CliError> {
    use std::io::IsTerminal;
    if !run_dir.join(crate::output::run_dir::CONFIG_TOML).exists() {
        return Err(CliError::Usage(format!(
            "{} is not a run directory (no config.toml): pass the --out of a `uavbs run --engine ipc`",
            run_dir.display()
        )));
    }
    if !std::io::stdout().is_terminal() {
        return Err(CliError::Usage(
            "uavbs live needs a terminal on stdout".into(),
        ));
    }
    let stop = std::sync::atomic::AtomicBool::new(false);
    crate::live::run_dashboard(run_dir, None, &stop)
        .map_err(|e| RunError::Runtime(format!("live view: {e}")))?;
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
    claim_output_dir(&run_dir, options.existing)?;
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
        (true, EngineChoice::InProcess | EngineChoice::Net { .. }) => {
            return Err(CliError::Usage(
                "--live needs --engine ipc (best with --mode realtime --speed S): the in-process and net engines have no dashboard feed".into(),
            ))
        }
    };
    let foxglove = FoxgloveThread::start(&config, &run_dir, options)?;
    let summary = match options.engine {
        // A fault schedule needs the fault-aware in-process link; without one the plain engine.
        EngineChoice::InProcess if !config.faults.is_empty() => {
            run_inprocess_with_faults(&config, &run_dir)
        }
        EngineChoice::InProcess => run_inprocess_threads(&config, &run_dir, options.threads),
        EngineChoice::Net {
            air_hosts,
            test_hosts,
            ref links,
            transport,
            realtime,
        } => {
            let options = NetLaunchOptions {
                air_hosts,
                links: links.clone(),
                transport,
                realtime,
                ..NetLaunchOptions::default()
            };
            // What the hosts cannot fly is a usage error, before any host starts.
            crate::fleet::net::node::check_supported(&config, options.node_mode())?;
            // The test hosts live as long as this starter: removed when it drops, whether
            // the run ended, failed or was stopped by a signal.
            let launched = if test_hosts {
                run_net(&config, &run_dir, &options, &TestHosts::new())
            } else {
                run_net(&config, &run_dir, &options, &Loopback)
            };
            launched.map(|run| {
                print_net_run(&run);
                run.summary
            })
        }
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
            outcome.map_err(|e| explain_full_disk(&run_dir, e))
        }
    };
    // The recording is closed (and the server stopped) whether or not the run succeeded.
    let recorded = foxglove.map(FoxgloveThread::finish).transpose();
    let summary = summary?;
    if let Some(Some(path)) = recorded? {
        println!("mcap: {}", path.display());
    }
    if summary.engine == "ipc" {
        let m = &summary.messages;
        println!(
            "messages per vehicle per second: coordination {:.4}, sensor/actuator {:.2}; deadline misses {}",
            m.get("coordination").map_or(0.0, |c| c.per_vehicle_per_s),
            m.get("sensor_actuator").map_or(0.0, |c| c.per_vehicle_per_s),
            summary.deadline_misses
        );
    }
    let formation = &summary.formation;
    let transfer = formation
        .stage(Stage::Transfer)
        .map_or_else(|| "no samples".to_string(), |f| f.position_error_text());
    println!(
        "{}: {} vehicles, {:.0} s simulated in {:.3} s ({:.0}× real time); formation error over {}: {}; transfer: {}",
        summary.scenario,
        summary.vehicles,
        summary.sim_time_s,
        summary.wall_time_s,
        summary.real_time_factor,
        formation.window,
        formation.moving.position_error_text(),
        transfer
    );
    println!("run directory: {}", run_dir.display());
    if options.report {
        let report = crate::report::render_run(&run_dir)
            .map_err(|e| CliError::Run(RunError::Runtime(format!("report: {e}"))))?;
        println!("report: {}", report.report_html.display());
    }
    Ok(())
}
