//! The edge between the command line and the library: reading files, choosing run directories,
//! printing results. The binaries in `bins/` parse arguments and call these.
use crate::core::config::{self, ConfigError, Validated, PAPER_HEXAGON_TOML};
use crate::engine::ipc::WaitMode;
use crate::engine::processes::launcher::{run_ipc, LaunchOptions};
use crate::engine::processes::TimeMode;
use crate::engine::run::{run_inprocess, RunError};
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
}

impl CliError {
    pub fn exit_code(&self) -> u8 {
        match self {
            CliError::Read { .. } | CliError::Config(_) => 2,
            CliError::Run(_) => 1,
        }
    }
}

/// Logs go to stderr, level from RUST_LOG (default: warnings and errors).
pub fn init_logging() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn,iceoryx2_bb_loggers=error"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .try_init();
}

/// Reads and validates a configuration (the built-in paper scenario when `path` is None), with
/// overrides applied; prints warnings to stderr.
pub fn load_config(path: Option<&Path>, overrides: &[String]) -> Result<Validated, CliError> {
    let (name, text) = match path {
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
    };
    let validated = config::parse_with_overrides(&name, &text, overrides)?;
    for w in &validated.warnings {
        eprintln!("{name}: {w}");
    }
    Ok(validated)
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
    let summary = match options.engine {
        // A fault schedule needs the fault-aware in-process link; without one the plain engine.
        EngineChoice::InProcess if !config.faults.is_empty() => {
            crate::engine::processes::reference::run_inprocess_with_faults(&config, &run_dir)?
        }
        EngineChoice::InProcess => run_inprocess(&config, &run_dir)?,
        EngineChoice::Processes { mode, wait } => run_ipc(
            &config,
            &run_dir,
            &LaunchOptions {
                mode,
                wait,
                bin_dir: None,
            },
        )?,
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
