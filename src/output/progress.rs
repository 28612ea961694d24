//! The progress bar of long runs (indicatif): simulated time, real-time factor and ETA. Shown
//! only when stderr is a terminal, and only once a run has taken [`SHOW_AFTER`] (a run that
//! ends sooner never draws one).
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Wall time after which a still running run gets a progress bar.
pub const SHOW_AFTER: Duration = Duration::from_millis(500);
/// Shortest wall time between two updates of the bar, s (it redraws at 10 Hz).
const REDRAW_S: f64 = 0.1;
/// How often [`TelemetryProgress`] looks at the telemetry.
const POLL: Duration = Duration::from_millis(250);

/// Turns every progress bar of this process off (the live view owns the terminal).
static SUPPRESSED: AtomicBool = AtomicBool::new(false);

pub fn suppress(suppressed: bool) {
    SUPPRESSED.store(suppressed, Ordering::SeqCst);
}

/// `sim 12.0 / 600.0 s · 35.2× real time · ETA 17 s` (the bar's message).
pub fn status_line(sim_s: f64, total_s: f64, wall_s: f64) -> String {
    let rtf = real_time_factor(sim_s, wall_s);
    let eta = match eta_s(sim_s, total_s, wall_s) {
        Some(s) => format!("ETA {}", clock(s)),
        None => "ETA -".to_string(),
    };
    format!("sim {sim_s:.1} / {total_s:.1} s · {rtf:.1}× real time · {eta}")
}

/// Simulated seconds per wall second so far (0 before any time has passed).
pub fn real_time_factor(sim_s: f64, wall_s: f64) -> f64 {
    if wall_s > 0.0 {
        sim_s / wall_s
    } else {
        0.0
    }
}

/// Wall seconds left at the pace so far (None: no pace yet).
pub fn eta_s(sim_s: f64, total_s: f64, wall_s: f64) -> Option<f64> {
    let rtf = real_time_factor(sim_s, wall_s);
    (rtf > 0.0).then(|| (total_s - sim_s).max(0.0) / rtf)
}

/// `17 s`, `3 min 05 s`, `2 h 04 min`.
fn clock(s: f64) -> String {
    let s = s.round() as u64;
    match s {
        0..=59 => format!("{s} s"),
        60..=3599 => format!("{} min {:02} s", s / 60, s % 60),
        _ => format!("{} h {:02} min", s / 3600, s / 60 % 60),
    }
}

/// A progress bar over `total_s` of simulated time, fed with the current simulated time.
pub struct RunProgress {
    bar: Option<ProgressBar>,
    total_s: f64,
    started: Instant,
    shown: bool,
    /// Wall time of the last update that reached the bar, s.
    last_update_s: f64,
}

impl RunProgress {
    /// A bar if stderr is a terminal (and no live view runs), else one that draws nothing.
    pub fn new(total_s: f64) -> RunProgress {
        let wanted = std::io::stderr().is_terminal() && !SUPPRESSED.load(Ordering::SeqCst);
        Self::with(wanted, total_s)
    }

    /// Draws nothing.
    pub fn hidden(total_s: f64) -> RunProgress {
        Self::with(false, total_s)
    }

    fn with(wanted: bool, total_s: f64) -> RunProgress {
        let bar = wanted.then(|| {
            let bar =
                ProgressBar::with_draw_target(Some(millis(total_s)), ProgressDrawTarget::hidden());
            bar.set_style(
                ProgressStyle::with_template("{bar:32.cyan/blue} {percent:>3}% {msg}")
                    .expect("the template is valid")
                    .progress_chars("█▉▊▋▌▍▎▏ "),
            );
            bar
        });
        RunProgress {
            bar,
            total_s,
            started: Instant::now(),
            shown: false,
            last_update_s: f64::NEG_INFINITY,
        }
    }

    /// Whether it draws anything at all.
    pub fn is_visible(&self) -> bool {
        self.bar.is_some()
    }

    /// Moves the bar to simulated time `sim_s` (indicatif limits the redraws).
    pub fn update(&mut self, sim_s: f64) {
        let Some(bar) = &self.bar else { return };
        let wall_s = self.started.elapsed().as_secs_f64();
        // The message is formatted at most at the redraw rate, however often this is called.
        if wall_s - self.last_update_s < REDRAW_S {
            return;
        }
        self.last_update_s = wall_s;
        if !self.shown {
            if wall_s < SHOW_AFTER.as_secs_f64() {
                return;
            }
            bar.set_draw_target(ProgressDrawTarget::stderr_with_hz(10));
            self.shown = true;
        }
        bar.set_position(millis(sim_s.min(self.total_s)));
        bar.set_message(status_line(sim_s, self.total_s, wall_s));
    }

    /// Removes the bar (the run's own summary line follows).
    pub fn finish(&mut self) {
        if let Some(bar) = self.bar.take() {
            bar.finish_and_clear();
        }
    }
}

impl Drop for RunProgress {
    fn drop(&mut self) {
        self.finish();
    }
}

fn millis(s: f64) -> u64 {
    (s.max(0.0) * 1e3).round() as u64
}

/// A progress bar for a run flown by other processes: a thread reads the simulated time of the
/// last row of `RUN_DIR/telemetry.csv` (which the plant flushes every tick) four times a second.
/// It only reads a few kB at the end of the file, so it never holds the plant up.
pub struct TelemetryProgress {
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl TelemetryProgress {
    /// Starts watching; None when there is nothing to draw on (stderr not a terminal).
    pub fn watch(run_dir: &Path, total_s: f64) -> Option<TelemetryProgress> {
        let mut progress = RunProgress::new(total_s);
        if !progress.is_visible() {
            return None;
        }
        let path: PathBuf = run_dir.join(crate::output::run_dir::TELEMETRY_CSV);
        let stop = Arc::new(AtomicBool::new(false));
        let stopped = stop.clone();
        let thread = std::thread::Builder::new()
            .name("progress".into())
            .spawn(move || {
                while !stopped.load(Ordering::SeqCst) {
                    if let Some(t) = super::tail::last_time(&path) {
                        progress.update(t);
                    }
                    std::thread::sleep(POLL);
                }
                progress.finish();
            })
            .ok()?;
        Some(TelemetryProgress {
            stop,
            thread: Some(thread),
        })
    }
}

impl Drop for TelemetryProgress {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_status_line_gives_pace_and_time_left() {
        // 120 s simulated in 4 s: 30× real time, 480 s left → 16 s.
        assert_eq!(
            status_line(120.0, 600.0, 4.0),
            "sim 120.0 / 600.0 s · 30.0× real time · ETA 16 s"
        );
        assert_eq!(
            status_line(0.0, 600.0, 0.0),
            "sim 0.0 / 600.0 s · 0.0× real time · ETA -"
        );
        assert_eq!(eta_s(10.0, 6000.0, 1.0), Some(599.0));
        assert_eq!(eta_s(700.0, 600.0, 1.0), Some(0.0));
        assert_eq!(clock(599.0), "9 min 59 s");
        assert_eq!(clock(7450.0), "2 h 04 min");
    }

    #[test]
    fn a_hidden_bar_draws_nothing_and_takes_updates() {
        let mut p = RunProgress::hidden(10.0);
        assert!(!p.is_visible());
        p.update(5.0);
        p.finish();
    }
}
