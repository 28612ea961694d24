//! The live view of a running fleet: a terminal dashboard (ratatui + crossterm) with the fleet
//! on a map, the stage, each vehicle's tracking error and message rate.
//!
//! It only reads the run directory, never talks to the processes: the tail of telemetry.csv
//! (which the plant flushes every tick), the `live/ROLE.json` snapshots the role processes
//! rewrite twice a second ([`snapshot`]), config.toml and fleet.json. A slow or stopped view
//! therefore cannot slow the fleet. Model ([`state`]) and drawing ([`view`]) are separate.
pub mod snapshot;
pub mod state;
pub mod view;

use crate::output::run_dir::{CONFIG_TOML, SUMMARY_JSON, TELEMETRY_CSV};
use crossterm::event::{self, Event, KeyCode, KeyEventKind, KeyModifiers};
use state::Dashboard;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

/// How often the view reads the run directory and redraws.
pub const REFRESH: Duration = Duration::from_millis(200);
/// Bytes of telemetry read per refresh at least (more for large fleets: two rows per vehicle).
const TAIL_BYTES: u64 = 64 * 1024;

/// Why the dashboard ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LiveExit {
    /// The user pressed q (or Esc): only the view closes.
    Quit,
    /// The user pressed Ctrl-C: the run should stop too.
    Interrupt,
    /// The caller asked it to stop (the run ended).
    Stopped,
}

impl Dashboard {
    /// A dashboard for the run in `run_dir` (what config.toml and the plant's first
    /// summary.json say; both may still be missing right after the launch).
    pub fn for_run(run_dir: &Path, speed: Option<f64>) -> Dashboard {
        let mut d = Dashboard::default();
        d.speed = speed;
        d.read_static(run_dir);
        d
    }

    fn read_static(&mut self, run_dir: &Path) {
        if self.total_s == 0.0 {
            if let Ok(text) = std::fs::read_to_string(run_dir.join(CONFIG_TOML)) {
                if let Ok(v) = crate::core::config::parse("config.toml", &text) {
                    self.scenario = v.config.scenario.name.clone();
                    if let Ok(plan) = crate::core::mission::MissionPlan::from_config(&v.config) {
                        self.total_s = plan.ticks as f64 * plan.dt_s;
                    }
                }
            }
        }
        if self.group_path.is_empty() {
            if let Ok(text) = std::fs::read_to_string(run_dir.join(SUMMARY_JSON)) {
                if let Ok(v) = serde_json::from_str::<serde_json::Value>(&text) {
                    if let Ok(path) =
                        serde_json::from_value::<Vec<[f64; 2]>>(v["group_path"].clone())
                    {
                        self.group_path = path;
                    }
                }
            }
        }
    }

    /// Reads what changed in `run_dir` since the last refresh.
    pub fn refresh(&mut self, run_dir: &Path) {
        self.read_static(run_dir);
        let window = TAIL_BYTES.max(self.vehicles.len() as u64 * 2 * 256);
        let rows = self
            .tail
            .read_new(&run_dir.join(TELEMETRY_CSV), window)
            .unwrap_or_default();
        let snapshots = snapshot::read_snapshots(run_dir);
        self.update(&rows, &snapshots);
        self.finished = std::fs::read_to_string(run_dir.join("fleet.json"))
            .ok()
            .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
            .and_then(|v| v["finished"].as_bool())
            .unwrap_or(false);
    }
}

/// Runs the dashboard on this terminal until q, Ctrl-C or `stop`; restores the terminal on the
/// way out (panics included: ratatui's hook).
pub fn run_dashboard(
    run_dir: &Path,
    speed: Option<f64>,
    stop: &AtomicBool,
) -> std::io::Result<LiveExit> {
    lower_priority();
    let mut terminal = ratatui::try_init()?;
    let outcome = dashboard_loop(&mut terminal, run_dir, speed, stop);
    ratatui::restore();
    outcome
}

fn dashboard_loop(
    terminal: &mut ratatui::DefaultTerminal,
    run_dir: &Path,
    speed: Option<f64>,
    stop: &AtomicBool,
) -> std::io::Result<LiveExit> {
    let mut d = Dashboard::for_run(run_dir, speed);
    loop {
        d.refresh(run_dir);
        terminal.draw(|f| view::draw(f, &d))?;
        if stop.load(Ordering::SeqCst) {
            return Ok(LiveExit::Stopped);
        }
        if event::poll(REFRESH)? {
            if let Event::Key(key) = event::read()? {
                if key.kind != KeyEventKind::Press {
                    continue;
                }
                match key.code {
                    KeyCode::Char('c') if key.modifiers.contains(KeyModifiers::CONTROL) => {
                        return Ok(LiveExit::Interrupt)
                    }
                    KeyCode::Char('q') | KeyCode::Esc => return Ok(LiveExit::Quit),
                    _ => {}
                }
            }
        }
    }
}

/// Gives the calling thread the lowest CPU priority: on a machine as busy as a fleet of
/// processes can make it, the view waits, not the fleet.
fn lower_priority() {
    // SAFETY: gettid and setpriority on the calling thread only (Linux applies PRIO_PROCESS
    // with a thread id to that thread); failure just leaves the priority as it was.
    unsafe {
        let tid = libc::syscall(libc::SYS_gettid) as libc::id_t;
        libc::setpriority(libc::PRIO_PROCESS, tid, 19);
    }
}
