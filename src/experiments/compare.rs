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
use crate::output::stats::{metres_or_na, FormationFigures};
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
            "leader-follower",
            &["updates.policy=event", "strategy.kind=leader_follower"],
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

/// A strategy "holds the formation" when its transfer-stage position error stays below this.
pub const HOLDS_FORMATION_MAX_ERROR_M: f64 = 100.0;

pub const COLUMNS: [&str; 15] = [
    "strategy",
    "coordination msgs/vehicle/s",
    "coordination bytes/s",
    "sensor+actuator msgs/vehicle/s",
    "transfer error mean (m)",
    "transfer error max (m)",
    "relative distance error mean (m)",
    "coordination latency p99 (µs)",
    "holds formation",
    "transfer samples",
    "loss: vehicle killed",
    "loss: detected after (ms)",
    "loss: in order again after (s)",
    "loss: transfer error max (m)",
    "loss: holds formation",
];

/// One variant flown twice: as configured, and with one vehicle process killed.
#[derive(Debug, Clone)]
pub struct Flown {
    pub variant: Variant,
    pub summary: Summary,
    pub loss: LossRun,
}

/// The run with one vehicle lost: which one, and what the fleet made of it.
#[derive(Debug, Clone)]
pub struct LossRun {
    /// The vehicle killed: the leader under leader–follower, vehicle 0 otherwise.
    pub vehicle: u32,
    pub is_leader: bool,
    pub t_s: f64,
    pub summary: Summary,
}

/// Which vehicle the loss run kills, and when: halfway between the assignment and the start of
/// the transfer (time to notice, re-form and settle before the formation moves), or at a third
/// of the run for missions without those stages.
pub fn loss_event(config: &Config) -> Result<(u32, bool, f64), RunError> {
    let plan = crate::core::mission::MissionPlan::from_config(config)?;
    let t_s = match &plan.kind {
        crate::core::mission::PlanKind::Formation(f) => {
            0.5 * (f.assign_tick + f.transfer_tick) as f64 * plan.dt_s
        }
        crate::core::mission::PlanKind::Follow(_) => plan.ticks as f64 * plan.dt_s / 3.0,
    };
    Ok(match config.strategy {
        config::Strategy::LeaderFollower { leader, .. } => (leader, true, t_s),
        _ => (0, false, t_s),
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

fn holds_text(s: &Summary) -> String {
    match holds_formation(s) {
        true => "yes".into(),
        false => format!("no (max error ≥ {HOLDS_FORMATION_MAX_ERROR_M} m)"),
    }
}

/// The comparison table, one row per flown variant (pure: summaries in, text cells out).
pub fn table_rows(results: &[Flown]) -> Vec<Vec<String>> {
    results
        .iter()
        .map(
            |Flown {
                 variant: v,
                 summary: s,
                 loss,
             }| {
                let coordination = s.messages.get("coordination").copied();
                let transfer = transfer_figures(s);
                let sensor = s.messages.get("sensor_actuator").copied();
                let p99 = s
                    .latency_ns
                    .as_ref()
                    .and_then(|l| l.get("coordination"))
                    .filter(|l| l.samples > 0)
                    .map(|l| l.p99 as f64 / 1e3);
                let kill = loss
                    .summary
                    .faults
                    .iter()
                    .find(|f| f.kind == "kill" && f.id == Some(loss.vehicle));
                let mut row = vec![
                    v.label.clone(),
                    format!("{:.4}", coordination.map_or(0.0, |c| c.per_vehicle_per_s)),
                    format!("{:.1}", coordination.map_or(0.0, |c| c.bytes_per_s)),
                    format!("{:.2}", sensor.map_or(0.0, |c| c.per_vehicle_per_s)),
                    metres_or_na(transfer.mean_position_error_m),
                    metres_or_na(transfer.max_position_error_m),
                    metres_or_na(transfer.mean_relative_distance_error_m),
                    p99.map_or("n/a (in process)".to_string(), |v| format!("{v:.1}")),
                    holds_text(s),
                    transfer.samples.to_string(),
                ];
                row.extend([
                    format!(
                        "v{}{} at {:.0} s",
                        loss.vehicle,
                        if loss.is_leader { " (leader)" } else { "" },
                        loss.t_s
                    ),
                    kill.and_then(|k| k.detected_after_ms)
                        .map_or("not detected".into(), |ms| format!("{ms:.0}")),
                    kill.and_then(|k| k.recovered_after_s)
                        .map_or("never".into(), |s| format!("{s:.1}")),
                    metres_or_na(transfer_figures(&loss.summary).max_position_error_m),
                    holds_text(&loss.summary),
                ]);
                row
            },
        )
        .collect()
}

/// Markdown rendering of the table (printed, and pasted into the README).
pub fn markdown(columns: &[&str], rows: &[Vec<String>]) -> String {
    let mut out = format!(
        "| {} |\n|{}\n",
        columns.join(" | "),
        "---|".repeat(columns.len())
    );
    for row in rows {
        out.push_str(&format!("| {} |\n", row.join(" | ")));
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
                let error = transfer_figures(s).mean_position_error_m?;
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
                "Coordination traffic vs transfer formation error",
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
            .y_desc("mean position error in transfer, m (log)")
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
    /// 2 for a scenario that cannot work, 1 for a run or an output that failed.
    pub fn exit_code(&self) -> u8 {
        match self {
            CompareError::Scenario(_) | CompareError::Config(_) => 2,
            CompareError::Run(_) | CompareError::Write { .. } | CompareError::Figure(_) => 1,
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
}

/// Flies every variant into `out/<n>-<label>/`, and again with one vehicle process killed into
/// `out/<n>-<label>-loss/` (always over processes: a kill needs them), writes
/// `comparison.csv`, `comparison.md`, `cost_vs_error.svg` and `comparison.html`, and returns
/// the table.
pub fn compare(options: &CompareOptions) -> Result<Vec<Vec<String>>, CompareError> {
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
        let summary = fly(&config, &dir, options.ipc)?;
        let (vehicle, is_leader, t_s) = loss_event(&config)?;
        let loss_text = format!("{base_text}{}", kill_event_toml(vehicle, t_s));
        let loss_config = config::parse_with_overrides(&name, &loss_text, &overrides)?.config;
        let loss_dir = options.out.join(format!("{i}-{}-loss", slug(&v.label)));
        eprintln!(
            "compare: flying {} with vehicle {vehicle} killed at {t_s:.0} s → {}",
            v.label,
            loss_dir.display()
        );
        let loss = LossRun {
            vehicle,
            is_leader,
            t_s,
            summary: fly(&loss_config, &loss_dir, true)?,
        };
        results.push(Flown {
            variant: v,
            summary,
            loss,
        });
    }
    let rows = table_rows(&results);
    write_outputs(&options.out, &rows, &results)?;
    Ok(rows)
}

fn fly(config: &Config, dir: &Path, ipc: bool) -> Result<Summary, RunError> {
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
    } else {
        run_inprocess(config, dir)
    }
}

fn write_outputs(out: &Path, rows: &[Vec<String>], results: &[Flown]) -> Result<(), CompareError> {
    let io = |path: PathBuf| move |source| CompareError::Write { path, source };
    let csv_path = out.join("comparison.csv");
    let mut writer = csv::Writer::from_path(&csv_path).map_err(|e| CompareError::Write {
        path: csv_path.clone(),
        source: e.into(),
    })?;
    let write_err = |e: csv::Error| CompareError::Write {
        path: out.join("comparison.csv"),
        source: e.into(),
    };
    writer.write_record(COLUMNS).map_err(write_err)?;
    for row in rows {
        writer.write_record(row).map_err(write_err)?;
    }
    writer.flush().map_err(io(csv_path))?;
    let md_path = out.join("comparison.md");
    std::fs::write(&md_path, markdown(&COLUMNS, rows)).map_err(io(md_path))?;
    let svg = cost_vs_error_svg(results)
        .map_err(|e| CompareError::Figure(format!("plotting the comparison: {e}")))?;
    let svg_path = out.join("cost_vs_error.svg");
    std::fs::write(&svg_path, &svg).map_err(io(svg_path))?;
    crate::report::render_comparison(
        out,
        "Formation strategies compared",
        &COLUMNS,
        rows,
        &[("cost_vs_error.svg".to_string(), svg)],
    )
    .map_err(|e| CompareError::Figure(format!("writing comparison.html: {e}")))?;
    Ok(())
}

fn slug(label: &str) -> String {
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
    fn slugs_are_file_names() {
        assert_eq!(
            slug("loose coupling, periodic 0.1 Hz"),
            "loose-coupling-periodic-0-1-hz"
        );
    }

    #[test]
    fn markdown_has_a_row_per_result_and_a_separator() {
        let md = markdown(&["a", "b"], &[vec!["1".into(), "2".into()]]);
        assert_eq!(md, "| a | b |\n|---|---|\n| 1 | 2 |\n");
    }
}
