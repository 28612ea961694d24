//! `uavbs compare`: the same scenario flown with every formation strategy (and a sweep of update
//! rates for the paper's), on the same runtime, airframes and transport, and what each costs.
use crate::core::config::{self, Config, ConfigError};
use crate::core::mission::Stage;
use crate::engine::ipc::WaitMode;
use crate::fleet::processes::launcher::{run_ipc, LaunchOptions};
use crate::fleet::processes::TimeMode;
use crate::fleet::run::{run_inprocess, RunError};
use crate::fleet::scenario::{config_text, ScenarioError};
use crate::output::run_dir::{claim_output_dir, ExistingOutput, OutputDirError};
use crate::output::stats::{FormationFigures, FormationWindow};
use crate::output::summary::Summary;
use plotters::prelude::*;
use std::path::{Path, PathBuf};

/// One configuration to fly: a label and the overrides that select it.
#[derive(Debug, Clone, PartialEq)]
pub struct Variant {
    pub label: String,
    pub overrides: Vec<String>,
}

fn variant(label: &str, overrides: &[&str]) -> Variant {
    Variant {
        label: label.to_string(),
        overrides: overrides.iter().map(|s| s.to_string()).collect(),
    }
}

/// The strategies compared, ours first.
pub fn default_variants() -> Vec<Variant> {
    vec![
        variant(
            "loose coupling, event-driven",
            &["updates.policy=event", "strategy.kind=loose_coupling"],
        ),
        variant(
            "loose coupling, periodic 0.1 Hz",
            &[
                "updates.policy=periodic",
                "updates.rate_hz=0.1",
                "strategy.kind=loose_coupling",
            ],
        ),
        variant(
            "loose coupling, periodic 1 Hz",
            &[
                "updates.policy=periodic",
                "updates.rate_hz=1.0",
                "strategy.kind=loose_coupling",
            ],
        ),
        variant(
            "tight virtual structure",
            &[
                "updates.policy=event",
                "strategy.kind=tight_virtual_structure",
            ],
        ),
        variant(
            "leader-follower, hold",
            &[
                "updates.policy=event",
                "strategy.kind=leader_follower",
                "strategy.on_leader_loss=hold",
            ],
        ),
        variant(
            "leader-follower, elect",
            &[
                "updates.policy=event",
                "strategy.kind=leader_follower",
                "strategy.on_leader_loss=elect",
            ],
        ),
        variant(
            "consensus, ring",
            &[
                "updates.policy=event",
                "strategy.kind=consensus",
                "strategy.graph=ring",
            ],
        ),
        variant(
            "consensus, complete graph",
            &[
                "updates.policy=event",
                "strategy.kind=consensus",
                "strategy.graph=complete",
            ],
        ),
    ]
}

/// A strategy "holds the formation" when, over the common window (the moving structure), every
/// vehicle that joined stays within this of its virtual point from then on (the transfer part of
/// the window: the join's error is the distance still to catch up, not the formation's).
pub const HOLDS_FORMATION_MAX_ERROR_M: f64 = 100.0;

/// One cell of a comparison table: what a person reads (markdown, html) and what a script
/// reads (the CSV: a plain number, `true`/`false`, or empty where there is no figure).
#[derive(Debug, Clone, PartialEq)]
pub struct Cell {
    pub text: String,
    pub csv: String,
}

impl Cell {
    fn text(text: impl Into<String>) -> Cell {
        let text = text.into();
        Cell {
            csv: text.clone(),
            text,
        }
    }

    /// A figure with `decimals` places, or `missing` (text) and empty (CSV) without one.
    fn number(value: Option<f64>, decimals: usize, missing: &str) -> Cell {
        match value {
            Some(v) => Cell::text(format!("{v:.decimals$}")),
            None => Cell {
                text: missing.to_string(),
                csv: String::new(),
            },
        }
    }

    fn metres(value: Option<f64>) -> Cell {
        Cell::number(value, 2, "n/a")
    }

    fn count(n: u64) -> Cell {
        Cell::text(n.to_string())
    }

    fn flag(value: bool, text: String) -> Cell {
        Cell {
            text,
            csv: value.to_string(),
        }
    }
}

/// The strategy table's columns as a person reads them; [`CSV_COLUMNS`] names the same columns
/// in comparison.csv.
pub const COLUMNS: [&str; 11] = [
    "strategy",
    "coordination msgs/vehicle/s",
    "coordination bytes/s",
    "sensor+actuator msgs/vehicle/s",
    "formation error mean, join+transfer (m)",
    "formation error max, join+transfer (m)",
    "relative distance error mean, join+transfer (m)",
    "join+transfer samples",
    "error max once joined (m)",
    "coordination latency p99 (µs)",
    "holds formation",
];

/// comparison.csv's header: snake_case, units in the name.
pub const CSV_COLUMNS: [&str; 11] = [
    "strategy",
    "coordination_msgs_per_vehicle_per_s",
    "coordination_bytes_per_s",
    "sensor_actuator_msgs_per_vehicle_per_s",
    "formation_error_mean_m",
    "formation_error_max_m",
    "relative_distance_error_mean_m",
    "window_samples",
    "error_max_once_joined_m",
    "coordination_latency_p99_us",
    "holds_formation",
];

pub const LOSS_COLUMNS: [&str; 13] = [
    "strategy",
    "loss",
    "at (s)",
    "vehicle killed",
    "the leader",
    "detected by the plant after (ms)",
    "the neighbours' answer",
    "in order again after (s)",
    "error mean after the loss (m)",
    "error max after the loss (m)",
    "samples after the loss",
    "error max once joined (m)",
    "holds formation",
];

/// losses.csv's header. The loss and the vehicle each take two columns there.
pub const LOSS_CSV_COLUMNS: [&str; 13] = [
    "strategy",
    "loss_phase",
    "loss_at_s",
    "vehicle_killed",
    "killed_leader",
    "detected_after_ms",
    "neighbours_answer",
    "recovered_after_s",
    "error_mean_after_m",
    "error_max_after_m",
    "samples_after",
    "error_max_once_joined_m",
    "holds_formation",
];

/// One variant flown as configured, and once per loss.
#[derive(Debug, Clone)]
pub struct Flown {
    pub variant: Variant,
    pub summary: Summary,
    pub losses: Vec<LossRun>,
}

/// When a loss run kills its vehicle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LossEvent {
    /// `serve` or `transfer`.
    pub phase: &'static str,
    /// The leader under leader–follower, vehicle 0 otherwise.
    pub vehicle: u32,
    pub is_leader: bool,
    pub t_s: f64,
}

/// A run with one vehicle lost: which one, and what the fleet made of it.
#[derive(Debug, Clone)]
pub struct LossRun {
    pub event: LossEvent,
    pub summary: Summary,
    /// Formation figures over the common window from the kill on (from telemetry.csv).
    pub after: FormationFigures,
}

/// The two losses each strategy is flown with: in serve, halfway between the assignment and the
/// start of the transfer (when no strategy needs anyone), and midway through the transfer (or at
/// `transfer_loss_at_s`) — of the leader under leader–follower, of vehicle 0 otherwise. A
/// mission without those stages has one loss, at a third of the run.
pub fn loss_events(
    config: &Config,
    transfer_loss_at_s: Option<f64>,
) -> Result<Vec<LossEvent>, RunError> {
    let plan = crate::core::mission::MissionPlan::from_config(config)?;
    let (vehicle, is_leader) = match config.strategy {
        config::Strategy::LeaderFollower { leader, .. } => (leader, true),
        _ => (0, false),
    };
    let event = |phase, t_s| LossEvent {
        phase,
        vehicle,
        is_leader,
        t_s,
    };
    Ok(match &plan.kind {
        crate::core::mission::PlanKind::Formation(f) => {
            let transfer_s = f.transfer_tick as f64 * plan.dt_s;
            let midway = transfer_s + 0.5 * f.transfer_duration_s();
            // On a control step: a kill takes effect at a tick.
            let midway = (midway / plan.dt_s).floor() * plan.dt_s;
            vec![
                event(
                    "serve",
                    0.5 * (f.assign_tick + f.transfer_tick) as f64 * plan.dt_s,
                ),
                event("transfer", transfer_loss_at_s.unwrap_or(midway)),
            ]
        }
        crate::core::mission::PlanKind::Follow(_) => {
            vec![event("run", plan.ticks as f64 * plan.dt_s / 3.0)]
        }
    })
}

/// The `[[faults.events]]` table that kills `vehicle` at `t_s`.
pub fn kill_event_toml(vehicle: u32, t_s: f64) -> String {
    format!("\n[[faults.events]]\nt_s = {t_s:?}\nkind = \"kill\"\ntarget = \"vehicle\"\nid = {vehicle}\n")
}

/// The transfer stage's formation figures (none when no vehicle reached it).
fn transfer_figures(s: &Summary) -> FormationFigures {
    s.formation
        .stage(Stage::Transfer)
        .copied()
        .unwrap_or_default()
}

fn holds_formation(s: &Summary) -> bool {
    transfer_figures(s)
        .max_position_error_m
        .is_some_and(|max| max < HOLDS_FORMATION_MAX_ERROR_M)
}

fn holds_cell(s: &Summary) -> Cell {
    let holds = holds_formation(s);
    let text = match holds {
        true => "yes".into(),
        false => format!("no (max error once joined ≥ {HOLDS_FORMATION_MAX_ERROR_M} m)"),
    };
    Cell::flag(holds, text)
}

/// Position error over the common window from `from_s` on, from a run's telemetry.csv: the
/// rows of vehicles flown by their own controller in `join` or `transfer` (the relative
/// distance figures are left empty).
pub fn window_figures_after(telemetry: &Path, from_s: f64) -> Result<FormationFigures, String> {
    let mut reader =
        csv::Reader::from_path(telemetry).map_err(|e| format!("{}: {e}", telemetry.display()))?;
    let headers = reader
        .headers()
        .map_err(|e| format!("{}: {e}", telemetry.display()))?
        .clone();
    let column = |name: &str| {
        headers
            .iter()
            .position(|h| h == name)
            .ok_or_else(|| format!("{}: no column {name}", telemetry.display()))
    };
    let (t, stage, error, status) = (
        column("t_s")?,
        column("stage")?,
        column("tracking_error_m")?,
        column("status")?,
    );
    let window = FormationWindow::MOVING_STRUCTURE;
    let (mut figures, mut sum) = (FormationFigures::default(), 0.0);
    for record in reader.records() {
        let record = record.map_err(|e| format!("{}: {e}", telemetry.display()))?;
        let in_window = window.stages.iter().any(|s| s.name() == &record[stage]);
        let t_s: f64 = record[t].parse().map_err(|e| format!("t_s: {e}"))?;
        if !in_window || &record[status] != "ok" || t_s < from_s {
            continue;
        }
        let e: f64 = record[error]
            .parse()
            .map_err(|e| format!("tracking_error_m: {e}"))?;
        figures.samples += 1;
        sum += e;
        figures.max_position_error_m = Some(figures.max_position_error_m.map_or(e, |m| m.max(e)));
    }
    if figures.samples > 0 {
        figures.mean_position_error_m = Some(sum / figures.samples as f64);
    }
    Ok(figures)
}

/// How the survivors answered the loss, from `peer_losses` (baselines) or the fault record.
fn answer_text(loss: &LossRun) -> String {
    let decided = &loss.summary.peer_losses;
    if decided.is_empty() {
        return match loss.summary.faults.iter().find(|f| f.kind == "kill") {
            Some(_) if loss.summary.assignments.len() > 1 => "coordinator re-formed".into(),
            Some(_) => "none: the shape keeps a hole".into(),
            None => "no loss".into(),
        };
    }
    let first = &decided[0];
    match first.response.as_str() {
        "elect" => {
            // The election is done when the last follower has heard the new leader.
            let done = decided
                .iter()
                .filter(|r| r.response == "elect")
                .map(|r| r.new_peer_heard_s)
                .try_fold(f64::NEG_INFINITY, |m, h| h.map(|h| m.max(h)));
            let since = first.last_heard_s.unwrap_or(first.detected_s);
            match (first.new_peer, done) {
                (Some(v), Some(done)) => format!(
                    "elected v{v}: detected {:.0} s, all following {:.0} s after the last state heard",
                    first.detected_s - since,
                    done - since
                ),
                (Some(v), None) => format!("elected v{v}, not heard by every follower"),
                (None, _) => "nobody left to elect".into(),
            }
        }
        "hold" => format!(
            "followers hold the last state (detected {:.0} s after it)",
            first.detected_s - first.last_heard_s.unwrap_or(first.detected_s)
        ),
        _ => {
            let ring = decided.iter().filter(|r| r.response == "ring").count();
            let drop = decided.iter().filter(|r| r.response == "drop").count();
            format!(
                "{ring} ring closed, {drop} dropped (detected {:.0} s after the last state)",
                first.detected_s - first.last_heard_s.unwrap_or(first.detected_s)
            )
        }
    }
}

/// The comparison table, one row per flown variant (pure: summaries in, text cells out).
pub fn table_rows(results: &[Flown]) -> Vec<Vec<Cell>> {
    results
        .iter()
        .map(
            |Flown {
                 variant: v,
                 summary: s,
                 ..
             }| {
                let coordination = s.messages.get("coordination").copied();
                let window = s.formation.moving;
                let sensor = s.messages.get("sensor_actuator").copied();
                let p99 = s
                    .latency_ns
                    .as_ref()
                    .and_then(|l| l.get("coordination"))
                    .filter(|l| l.samples > 0)
                    .map(|l| l.p99 as f64 / 1e3);
                vec![
                    Cell::text(v.label.clone()),
                    Cell::number(
                        Some(coordination.map_or(0.0, |c| c.per_vehicle_per_s)),
                        4,
                        "",
                    ),
                    Cell::number(Some(coordination.map_or(0.0, |c| c.bytes_per_s)), 1, ""),
                    Cell::number(Some(sensor.map_or(0.0, |c| c.per_vehicle_per_s)), 2, ""),
                    Cell::metres(window.mean_position_error_m),
                    Cell::metres(window.max_position_error_m),
                    Cell::metres(window.mean_relative_distance_error_m),
                    Cell::count(window.samples),
                    Cell::metres(transfer_figures(s).max_position_error_m),
                    Cell::number(p99, 1, "n/a (in process)"),
                    holds_cell(s),
                ]
            },
        )
        .collect()
}

/// The loss table, one row per loss run (pure).
pub fn loss_rows(results: &[Flown]) -> Vec<Vec<Cell>> {
    let mut rows = Vec::new();
    for flown in results {
        for loss in &flown.losses {
            let e = loss.event;
            let kill = loss
                .summary
                .faults
                .iter()
                .find(|f| f.kind == "kill" && f.id == Some(e.vehicle));
            rows.push(vec![
                Cell::text(flown.variant.label.clone()),
                Cell::text(e.phase),
                Cell::number(Some(e.t_s), 0, ""),
                Cell {
                    text: format!("v{}", e.vehicle),
                    csv: e.vehicle.to_string(),
                },
                Cell::flag(e.is_leader, if e.is_leader { "yes" } else { "no" }.into()),
                Cell::number(kill.and_then(|k| k.detected_after_ms), 0, "not detected"),
                Cell::text(answer_text(loss)),
                Cell::number(kill.and_then(|k| k.recovered_after_s), 1, "never"),
                Cell::metres(loss.after.mean_position_error_m),
                Cell::metres(loss.after.max_position_error_m),
                Cell::count(loss.after.samples),
                Cell::metres(transfer_figures(&loss.summary).max_position_error_m),
                holds_cell(&loss.summary),
            ]);
        }
    }
    rows
}

/// Markdown rendering of the table (printed, and pasted into the README).
pub fn markdown(columns: &[&str], rows: &[Vec<Cell>]) -> String {
    let mut out = format!(
        "| {} |\n|{}\n",
        columns.join(" | "),
        "---|".repeat(columns.len())
    );
    for row in rows {
        let cells: Vec<&str> = row.iter().map(|c| c.text.as_str()).collect();
        out.push_str(&format!("| {} |\n", cells.join(" | ")));
    }
    out
}

/// Messages per vehicle per second against formation error, one point per strategy (none for
/// a strategy whose vehicles never reached the transfer: it has no error to plot).
pub fn cost_vs_error_svg(results: &[Flown]) -> Result<String, String> {
    let points: Vec<(String, f64, f64)> = results
        .iter()
        .filter_map(
            |Flown {
                 variant: v,
                 summary: s,
                 ..
             }| {
                let rate = s
                    .messages
                    .get("coordination")
                    .map_or(0.0, |c| c.per_vehicle_per_s)
                    .max(1e-4);
                let error = s.formation.moving.mean_position_error_m?;
                Some((v.label.clone(), rate, error.max(1e-2)))
            },
        )
        .collect();
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (900, 560)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| e.to_string())?;
        let x_max = points.iter().map(|p| p.1).fold(1.0, f64::max) * 3.0;
        let y_max = points.iter().map(|p| p.2).fold(1.0, f64::max) * 3.0;
        let mut chart = ChartBuilder::on(&root)
            .caption(
                "Coordination traffic vs formation error (join+transfer)",
                ("sans-serif", 22),
            )
            .margin(20)
            .x_label_area_size(50)
            .y_label_area_size(70)
            .build_cartesian_2d((1e-4..x_max).log_scale(), (1e-2..y_max).log_scale())
            .map_err(|e| e.to_string())?;
        chart
            .configure_mesh()
            .x_desc("coordination messages per vehicle per second (log)")
            .y_desc("mean position error over join+transfer, m (log)")
            .draw()
            .map_err(|e| e.to_string())?;
        for (i, (label, x, y)) in points.iter().enumerate() {
            let color = Palette99::pick(i).to_rgba();
            chart
                .draw_series(std::iter::once(Circle::new((*x, *y), 6, color.filled())))
                .map_err(|e| e.to_string())?
                .label(label.clone())
                .legend(move |(px, py)| Circle::new((px, py), 5, color.filled()));
        }
        chart
            .configure_series_labels()
            .border_style(BLACK)
            .background_style(WHITE.mix(0.9))
            .draw()
            .map_err(|e| e.to_string())?;
        root.present().map_err(|e| e.to_string())?;
    }
    Ok(svg)
}

/// Why a comparison failed.
#[derive(Debug, thiserror::Error)]
pub enum CompareError {
    #[error("{0}")]
    Scenario(#[from] ScenarioError),
    #[error("{0}")]
    Config(#[from] ConfigError),
    #[error("{0}")]
    Run(#[from] RunError),
    #[error(
        "cannot write {path}: {source} (check that the folder is writable, or pass --out DIR)"
    )]
    Write {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{0}")]
    Figure(String),
    #[error("{0}")]
    Output(#[from] OutputDirError),
}

impl CompareError {
    /// 2 for what the user must change (the scenario, or an --out where the reports cannot
    /// be written), 1 for a run or a figure that failed.
    pub fn exit_code(&self) -> u8 {
        match self {
            CompareError::Scenario(_) | CompareError::Config(_) | CompareError::Write { .. } => 2,
            CompareError::Run(_) | CompareError::Figure(_) => 1,
            CompareError::Output(e) => e.exit_code(),
        }
    }
}

pub struct CompareOptions {
    pub config: Option<PathBuf>,
    pub out: PathBuf,
    pub ipc: bool,
    pub overrides: Vec<String>,
    /// What to do when `out` already holds files (earlier variants' processes/*.json would be
    /// merged into the new runs).
    pub existing: ExistingOutput,
    /// When the second loss run kills its vehicle (default: midway through the transfer).
    pub loss_at_s: Option<f64>,
    /// Also fly the link sweep ([`crate::experiments::link_sweep`]): `link_sweep.csv` and its
    /// three figures in the report.
    pub link_sweep: bool,
}

/// What `compare` returns: the strategy table and the loss table, as text cells.
#[derive(Debug, Clone)]
pub struct Tables {
    pub strategies: Vec<Vec<Cell>>,
    pub losses: Vec<Vec<Cell>>,
}

/// Flies every variant into `out/<n>-<label>/`, and again once per loss into
/// `out/<n>-<label>-loss-<phase>/` (over processes, or in process with `ipc` false), writes
/// `comparison.csv`, `losses.csv`, `comparison.md`, `cost_vs_error.svg` and
/// `comparison.html`, and returns the tables. With `link_sweep`, also flies the link sweep in
/// process into `out/link-sweep/` and adds `link_sweep.csv` and its figures.
pub fn compare(options: &CompareOptions) -> Result<Tables, CompareError> {
    let (name, base_text) = config_text(options.config.as_deref())?;
    // A --set that cannot work fails before --force clears anything.
    config::parse_with_overrides(&name, &base_text, &options.overrides)?;
    claim_output_dir(&options.out, options.existing)?;
    std::fs::create_dir_all(&options.out).map_err(|source| CompareError::Write {
        path: options.out.clone(),
        source,
    })?;
    let mut results = Vec::new();
    for (i, v) in default_variants().into_iter().enumerate() {
        let mut overrides = options.overrides.clone();
        overrides.extend(v.overrides.iter().cloned());
        let config: Config = config::parse_with_overrides(&name, &base_text, &overrides)?.config;
        let dir = options.out.join(format!("{i}-{}", slug(&v.label)));
        eprintln!("compare: flying {} → {}", v.label, dir.display());
        let summary = fly(&config, &dir, options.ipc, false)?;
        let mut losses = Vec::new();
        for event in loss_events(&config, options.loss_at_s)? {
            let loss_text = format!("{base_text}{}", kill_event_toml(event.vehicle, event.t_s));
            let loss_config = config::parse_with_overrides(&name, &loss_text, &overrides)?.config;
            let loss_dir = options
                .out
                .join(format!("{i}-{}-loss-{}", slug(&v.label), event.phase));
            eprintln!(
                "compare: flying {} with vehicle {} killed at {:.0} s → {}",
                v.label,
                event.vehicle,
                event.t_s,
                loss_dir.display()
            );
            let summary = fly(&loss_config, &loss_dir, options.ipc, true)?;
            let telemetry = loss_dir.join(crate::output::run_dir::TELEMETRY_CSV);
            let after =
                window_figures_after(&telemetry, event.t_s).map_err(CompareError::Figure)?;
            losses.push(LossRun {
                event,
                summary,
                after,
            });
        }
        results.push(Flown {
            variant: v,
            summary,
            losses,
        });
    }
    let tables = Tables {
        strategies: table_rows(&results),
        losses: loss_rows(&results),
    };
    let link_figures = if options.link_sweep {
        let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
        let rows = crate::experiments::link_sweep::run_link_sweep(
            &name,
            &base_text,
            &options.overrides,
            &options.out,
            threads,
        )?;
        crate::experiments::link_sweep::figures(&rows)?
    } else {
        Vec::new()
    };
    write_outputs(&options.out, &tables, &results, link_figures)?;
    Ok(tables)
}

/// The `--set` overrides of `--link PRESET` or `--link KEY=VALUE,…` (keys of `[links]`:
/// `--link preset=lte,loss.p=0.2,latency_ms=100`).
pub fn link_overrides(spec: &str) -> Result<Vec<String>, String> {
    let spec = spec.trim();
    if spec.is_empty() {
        return Err(
            "--link: empty; give a preset (telemetry_radio, wifi_mesh, lte, satellite, ideal) or KEY=VALUE,… over [links] (e.g. preset=lte,loss.p=0.2)"
                .into(),
        );
    }
    if !spec.contains('=') {
        return Ok(vec![format!("links.preset={spec}")]);
    }
    spec.split(',')
        .map(|pair| match pair.split_once('=') {
            Some((key, value)) if !key.trim().is_empty() => {
                Ok(format!("links.{}={}", key.trim(), value.trim()))
            }
            _ => Err(format!(
                "--link {spec}: `{pair}` is not KEY=VALUE (e.g. preset=lte,loss.p=0.2)"
            )),
        })
        .collect()
}

fn fly(config: &Config, dir: &Path, ipc: bool, faults: bool) -> Result<Summary, RunError> {
    // A rate-limited channel that several processes send on has one exact model only in
    // process (docs/links.md): those variants fly there, with the same fates.
    let ipc = ipc
        && config
            .links
            .process_engine_problem(&config.strategy)
            .is_none();
    if ipc {
        run_ipc(
            config,
            dir,
            &LaunchOptions {
                mode: TimeMode::Lockstep,
                wait: WaitMode::Event,
                bin_dir: None,
            },
        )
    } else if faults {
        crate::fleet::run::run_inprocess_with_faults(config, dir)
    } else {
        run_inprocess(config, dir)
    }
}

fn write_csv(path: &Path, columns: &[&str], rows: &[Vec<Cell>]) -> Result<(), CompareError> {
    let err = |e: csv::Error| CompareError::Write {
        path: path.to_path_buf(),
        source: e.into(),
    };
    let mut writer = csv::Writer::from_path(path).map_err(err)?;
    writer.write_record(columns).map_err(err)?;
    for row in rows {
        writer
            .write_record(row.iter().map(|c| c.csv.as_str()))
            .map_err(err)?;
    }
    writer.flush().map_err(|source| CompareError::Write {
        path: path.to_path_buf(),
        source,
    })
}

/// The strategy table, then the loss table, in markdown.
pub fn markdown_tables(tables: &Tables) -> String {
    format!(
        "{}\nWith one vehicle lost:\n\n{}",
        markdown(&COLUMNS, &tables.strategies),
        markdown(&LOSS_COLUMNS, &tables.losses)
    )
}

fn write_outputs(
    out: &Path,
    tables: &Tables,
    results: &[Flown],
    link_figures: Vec<(String, String)>,
) -> Result<(), CompareError> {
    let io = |path: PathBuf| move |source| CompareError::Write { path, source };
    let rows = &tables.strategies;
    write_csv(&out.join("comparison.csv"), &CSV_COLUMNS, rows)?;
    write_csv(&out.join("losses.csv"), &LOSS_CSV_COLUMNS, &tables.losses)?;
    let md_path = out.join("comparison.md");
    std::fs::write(&md_path, markdown_tables(tables)).map_err(io(md_path))?;
    let svg = cost_vs_error_svg(results)
        .map_err(|e| CompareError::Figure(format!("plotting the comparison: {e}")))?;
    let svg_path = out.join("cost_vs_error.svg");
    std::fs::write(&svg_path, &svg).map_err(io(svg_path))?;
    let mut figures = vec![("cost_vs_error.svg".to_string(), svg)];
    figures.extend(link_figures);
    crate::report::render_comparison(
        out,
        "Formation strategies compared",
        &COLUMNS,
        &rows
            .iter()
            .map(|r| r.iter().map(|c| c.text.clone()).collect())
            .collect::<Vec<Vec<String>>>(),
        &figures,
    )
    .map_err(|e| match e {
        crate::report::ReportError::Io { path, source } => CompareError::Write { path, source },
        other => CompareError::Figure(format!("writing comparison.html: {other}")),
    })?;
    Ok(())
}

pub(crate) fn slug(label: &str) -> String {
    let mut s: String = label
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() {
                c.to_ascii_lowercase()
            } else {
                '-'
            }
        })
        .collect();
    while s.contains("--") {
        s = s.replace("--", "-");
    }
    s.trim_matches('-').to_string()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reports_that_cannot_be_written_name_the_file_and_exit_2() {
        let tmp = tempfile::tempdir().unwrap();
        let gone = tmp.path().join("removed");
        let tables = Tables {
            strategies: Vec::new(),
            losses: Vec::new(),
        };
        let error = write_outputs(&gone, &tables, &[], Vec::new()).unwrap_err();
        assert!(matches!(error, CompareError::Write { .. }), "{error}");
        let text = error.to_string();
        assert!(
            text.contains(&gone.join("comparison.csv").display().to_string()),
            "{text}"
        );
        assert!(text.contains("--out DIR"), "{text}");
        assert_eq!(error.exit_code(), 2);
    }

    #[test]
    fn slugs_are_file_names() {
        assert_eq!(
            slug("loose coupling, periodic 0.1 Hz"),
            "loose-coupling-periodic-0-1-hz"
        );
    }

    #[test]
    fn link_specs_become_overrides_of_links() {
        assert_eq!(link_overrides("lte").unwrap(), ["links.preset=lte"]);
        assert_eq!(
            link_overrides("preset=satellite, loss.p=0.2").unwrap(),
            ["links.preset=satellite", "links.loss.p=0.2"]
        );
        for bad in ["", "preset=lte,,", "=3"] {
            assert!(link_overrides(bad).is_err(), "{bad:?}");
        }
    }

    #[test]
    fn markdown_has_a_row_per_result_and_a_separator() {
        let md = markdown(
            &["a", "b"],
            &[vec![Cell::text("1"), Cell::number(None, 2, "n/a")]],
        );
        assert_eq!(md, "| a | b |\n|---|---|\n| 1 | n/a |\n");
    }
}
