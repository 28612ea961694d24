//! `uavbs compare --link-sweep`: each formation strategy flown in process over a small grid of
//! radio conditions — Bernoulli loss, fixed latency, and the telemetry radio at two fleet sizes
//! and two control periods — one row per (strategy, condition) in `link_sweep.csv`, and the
//! three figures of the comparison report: error vs loss, error vs latency, offered load vs
//! capacity.
use crate::core::config::{self, Config};
use crate::core::mission::Stage;
use crate::experiments::compare::{default_variants, CompareError, Variant};
use crate::fleet::run::run_inprocess;
use crate::output::summary::Summary;
use crate::report::figures::{
    strategy_lines_svg, LinePoint, StrategyLine, StrategyPlot, Threshold,
};
use rayon::prelude::*;
use std::path::{Path, PathBuf};

/// The CSV written into the comparison folder.
pub const LINK_SWEEP_CSV: &str = "link_sweep.csv";
/// The run directories, under the comparison folder.
pub const LINK_SWEEP_DIR: &str = "link-sweep";

/// Bernoulli loss on every link (no latency, no rate limit).
pub const LOSSES: [f64; 4] = [0.0, 0.05, 0.2, 0.5];
/// Fixed one-way latency on every link (no jitter, no loss).
pub const LATENCIES_MS: [f64; 4] = [0.0, 100.0, 300.0, 1000.0];
/// Fleet sizes of the load conditions, on the scaled polygon of `uavbs bench`.
pub const LOAD_FLEETS: [usize; 2] = [6, 24];
/// Control periods of the load conditions: the paper's and 10 Hz.
pub const LOAD_DT_S: [f64; 2] = [1.0, 0.1];
/// The radio of the load conditions: the smallest capacity of the presets.
pub const LOAD_PRESET: &str = "telemetry_radio";

/// A point "holds" in the error figures when fewer than this share of the reference run's
/// vehicle-ticks are missing from the transfer: below it, vehicles were left behind and the
/// transfer error covers only those that came (bench/runs/2026-12-22-vm-links.md).
pub const TRANSFERRED_SHARE: f64 = 0.95;

/// The strategies of the link sweep: one variant of each kind of `uavbs compare`, and the
/// paper's with its laws re-sent at 1 Hz (the repair of a lost law).
pub fn strategies() -> Vec<Variant> {
    const LABELS: [&str; 5] = [
        "loose coupling, event-driven",
        "loose coupling, periodic 1 Hz",
        "tight virtual structure",
        "leader-follower, hold",
        "consensus, ring",
    ];
    default_variants()
        .into_iter()
        .filter(|v| LABELS.contains(&v.label.as_str()))
        .collect()
}

/// Which figure a condition belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SweptAxis {
    Loss,
    Latency,
    Load,
}

impl SweptAxis {
    pub fn name(self) -> &'static str {
        match self {
            SweptAxis::Loss => "loss",
            SweptAxis::Latency => "latency",
            SweptAxis::Load => "load",
        }
    }
}

/// One radio condition of the grid.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinkCondition {
    pub axis: SweptAxis,
    pub loss_p: f64,
    pub latency_ms: f64,
    /// Load conditions only: the fleet size and control period (the others fly the scenario's).
    pub fleet: Option<(usize, f64)>,
}

impl LinkCondition {
    /// The `--set` overrides that make this condition, after the comparison's own.
    pub fn overrides(&self) -> Vec<String> {
        match (self.axis, self.fleet) {
            (SweptAxis::Loss, _) => vec![format!("links.loss.p={}", self.loss_p)],
            (SweptAxis::Latency, _) => vec![format!("links.latency_ms={}", self.latency_ms)],
            (SweptAxis::Load, fleet) => {
                let (vehicles, dt_s) = fleet.unwrap_or((6, 1.0));
                let mut o = crate::fleet::scenario::polygon_fleet_overrides(vehicles);
                // One telemetry row per simulated second, as at the paper's period.
                let every = (1.0 / dt_s).round().max(1.0) as u64;
                o.extend([
                    format!("control.dt_s={dt_s}"),
                    format!("links.preset={LOAD_PRESET}"),
                    format!("output.telemetry_every_ticks={every}"),
                ]);
                o
            }
        }
    }

    /// The name of the condition on the load figure's axis.
    fn load_name(&self) -> String {
        let (vehicles, dt_s) = self.fleet.unwrap_or((6, 1.0));
        format!("N = {vehicles}, ΔT = {dt_s} s")
    }
}

/// Every condition, in CSV order: loss, latency, load.
pub fn conditions() -> Vec<LinkCondition> {
    let base = |axis| LinkCondition {
        axis,
        loss_p: 0.0,
        latency_ms: 0.0,
        fleet: None,
    };
    let loss = LOSSES.iter().map(|&p| LinkCondition {
        loss_p: p,
        ..base(SweptAxis::Loss)
    });
    let latency = LATENCIES_MS.iter().map(|&ms| LinkCondition {
        latency_ms: ms,
        ..base(SweptAxis::Latency)
    });
    let load = LOAD_FLEETS.iter().flat_map(|&n| {
        LOAD_DT_S.iter().map(move |&dt| LinkCondition {
            fleet: Some((n, dt)),
            ..base(SweptAxis::Load)
        })
    });
    loss.chain(latency).chain(load).collect()
}

/// One row of `link_sweep.csv`: a strategy flown under a condition.
#[derive(Debug, Clone, PartialEq)]
pub struct LinkSweepRow {
    pub strategy: String,
    pub condition: LinkCondition,
    pub vehicles: usize,
    pub dt_s: f64,
    pub seed: u64,
    pub link_preset: String,
    pub transfer_samples: u64,
    pub transfer_mean_error_m: Option<f64>,
    pub transfer_max_error_m: Option<f64>,
    /// The transfer samples against the same strategy's first condition of the same axis
    /// (loss 0, latency 0); None on the load axis, whose conditions differ in fleet and period.
    pub transfer_samples_of_reference: Option<f64>,
    /// `uavbs compare`'s criterion: transfer max error under 100 m.
    pub holds_formation: bool,
    pub link_offered: u64,
    pub link_lost: u64,
    pub link_queue_dropped: u64,
    pub offered_bytes_per_s: Option<f64>,
    pub capacity_bytes_per_s: Option<f64>,
    pub run_dir: PathBuf,
}

impl LinkSweepRow {
    /// Offered load as a percentage of the channel's capacity (None: unlimited channel).
    pub fn offered_percent_of_capacity(&self) -> Option<f64> {
        match (self.offered_bytes_per_s, self.capacity_bytes_per_s) {
            (Some(offered), Some(cap)) if cap > 0.0 => Some(100.0 * offered / cap),
            _ => None,
        }
    }

    /// The transfer error is the formation's: nobody was left behind.
    pub fn everyone_transferred(&self) -> bool {
        self.transfer_samples_of_reference
            .is_none_or(|share| share >= TRANSFERRED_SHARE)
    }
}

pub const CSV_COLUMNS: [&str; 20] = [
    "strategy",
    "axis",
    "loss_p",
    "latency_ms",
    "vehicles",
    "dt_s",
    "link_preset",
    "seed",
    "transfer_samples",
    "transfer_samples_of_reference",
    "transfer_mean_error_m",
    "transfer_max_error_m",
    "holds_formation",
    "link_offered",
    "link_lost",
    "link_queue_dropped",
    "offered_bytes_per_s",
    "capacity_bytes_per_s",
    "offered_percent_of_capacity",
    "run_dir",
];

fn row_of(
    strategy: &str,
    condition: LinkCondition,
    config: &Config,
    summary: &Summary,
    run_dir: PathBuf,
) -> LinkSweepRow {
    let transfer = summary
        .formation
        .stage(Stage::Transfer)
        .copied()
        .unwrap_or_default();
    let links = summary.links.as_ref();
    let total = |count: fn(&crate::core::link::ClassLinkSummary) -> u64| {
        links.map_or(0, |l| l.classes.values().map(|c| count(&c.counts)).sum())
    };
    LinkSweepRow {
        strategy: strategy.to_string(),
        condition,
        vehicles: summary.vehicles,
        dt_s: config.control.dt_s,
        seed: config.scenario.seed,
        link_preset: links.map_or_else(|| "ideal".to_string(), |l| l.preset.clone()),
        transfer_samples: transfer.samples,
        transfer_mean_error_m: transfer.mean_position_error_m,
        transfer_max_error_m: transfer.max_position_error_m,
        transfer_samples_of_reference: None,
        holds_formation: transfer
            .max_position_error_m
            .is_some_and(|m| m < crate::experiments::compare::HOLDS_FORMATION_MAX_ERROR_M),
        link_offered: total(|c| c.offered),
        link_lost: total(|c| c.lost),
        link_queue_dropped: total(|c| c.queue_dropped),
        offered_bytes_per_s: links.map(|l| l.offered_bytes_per_s),
        capacity_bytes_per_s: links.and_then(|l| l.capacity_bytes_per_s),
        run_dir,
    }
}

/// Flies every strategy under every condition, in process on `threads` threads, into
/// `out/link-sweep/NNN-…`; rows in CSV order (strategy, then condition) whatever the thread
/// count. Every configuration is validated before the first run.
pub fn run_link_sweep(
    config_name: &str,
    base_text: &str,
    overrides: &[String],
    out: &Path,
    threads: usize,
) -> Result<Vec<LinkSweepRow>, CompareError> {
    let mut jobs = Vec::new();
    for strategy in strategies() {
        for condition in conditions() {
            let mut o = overrides.to_vec();
            o.extend(strategy.overrides.iter().cloned());
            o.extend(condition.overrides());
            let config = config::parse_with_overrides(config_name, base_text, &o)?.config;
            let dir = out.join(LINK_SWEEP_DIR).join(format!(
                "{:03}-{}-{}",
                jobs.len(),
                crate::experiments::compare::slug(&strategy.label),
                crate::experiments::compare::slug(&condition_slug(&condition))
            ));
            jobs.push((strategy.label.clone(), condition, config, dir));
        }
    }
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads.max(1))
        .build()
        .map_err(|e| {
            CompareError::Figure(format!("link sweep: starting {threads} threads: {e}"))
        })?;
    eprintln!(
        "compare: link sweep, {} in-process runs → {}",
        jobs.len(),
        out.join(LINK_SWEEP_DIR).display()
    );
    let mut rows = pool.install(|| {
        jobs.par_iter()
            .map(|(label, condition, config, dir)| {
                let summary = run_inprocess(config, dir)?;
                Ok(row_of(label, *condition, config, &summary, dir.clone()))
            })
            .collect::<Result<Vec<_>, CompareError>>()
    })?;
    fill_references(&mut rows);
    write_csv(&out.join(LINK_SWEEP_CSV), &rows)?;
    Ok(rows)
}

fn condition_slug(c: &LinkCondition) -> String {
    match c.axis {
        SweptAxis::Loss => format!("loss {}", c.loss_p),
        SweptAxis::Latency => format!("latency {} ms", c.latency_ms),
        SweptAxis::Load => {
            let (n, dt) = c.fleet.unwrap_or((6, 1.0));
            format!("load n{n} dt {dt}")
        }
    }
}

/// `transfer_samples_of_reference` of the loss and latency rows.
fn fill_references(rows: &mut [LinkSweepRow]) {
    let reference: Vec<Option<u64>> = rows
        .iter()
        .map(|r| {
            rows.iter()
                .find(|q| {
                    q.strategy == r.strategy
                        && q.condition.axis == r.condition.axis
                        && r.condition.axis != SweptAxis::Load
                })
                .map(|q| q.transfer_samples)
        })
        .collect();
    for (row, reference) in rows.iter_mut().zip(reference) {
        row.transfer_samples_of_reference = reference
            .filter(|&n| n > 0)
            .map(|n| row.transfer_samples as f64 / n as f64);
    }
}

/// The CSV cells of a row, in [`CSV_COLUMNS`] order (empty: no figure).
pub fn csv_record(r: &LinkSweepRow) -> Vec<String> {
    let opt = |v: Option<f64>| v.map_or_else(String::new, |v| v.to_string());
    vec![
        r.strategy.clone(),
        r.condition.axis.name().to_string(),
        r.condition.loss_p.to_string(),
        r.condition.latency_ms.to_string(),
        r.vehicles.to_string(),
        r.dt_s.to_string(),
        r.link_preset.clone(),
        r.seed.to_string(),
        r.transfer_samples.to_string(),
        opt(r.transfer_samples_of_reference),
        opt(r.transfer_mean_error_m),
        opt(r.transfer_max_error_m),
        r.holds_formation.to_string(),
        r.link_offered.to_string(),
        r.link_lost.to_string(),
        r.link_queue_dropped.to_string(),
        opt(r.offered_bytes_per_s),
        opt(r.capacity_bytes_per_s),
        opt(r.offered_percent_of_capacity()),
        r.run_dir.display().to_string(),
    ]
}

fn write_csv(path: &Path, rows: &[LinkSweepRow]) -> Result<(), CompareError> {
    let err = |e: csv::Error| CompareError::Write {
        path: path.to_path_buf(),
        source: e.into(),
    };
    let mut writer = csv::Writer::from_path(path).map_err(err)?;
    writer.write_record(CSV_COLUMNS).map_err(err)?;
    for row in rows {
        writer.write_record(csv_record(row)).map_err(err)?;
    }
    writer.flush().map_err(|source| CompareError::Write {
        path: path.to_path_buf(),
        source,
    })
}

/// The file names of the three figures, in report order.
pub const FIGURES: [&str; 3] = [
    "error_vs_loss.svg",
    "error_vs_latency.svg",
    "offered_load_vs_capacity.svg",
];

/// The three figures as `(file name, svg)`, in [`FIGURES`] order (pure).
pub fn figures(rows: &[LinkSweepRow]) -> Result<Vec<(String, String)>, CompareError> {
    let labels: Vec<String> = strategies().into_iter().map(|v| v.label).collect();
    let lines = |axis: SweptAxis, point: &dyn Fn(&LinkSweepRow) -> Option<LinePoint>| {
        labels
            .iter()
            .map(|label| StrategyLine {
                label: label.clone(),
                points: rows
                    .iter()
                    .filter(|r| &r.strategy == label && r.condition.axis == axis)
                    .filter_map(point)
                    .collect(),
            })
            .collect::<Vec<_>>()
    };
    let holds = || {
        Some(Threshold {
            y: crate::experiments::compare::HOLDS_FORMATION_MAX_ERROR_M,
            label: format!(
                "holds: under {} m",
                crate::experiments::compare::HOLDS_FORMATION_MAX_ERROR_M
            ),
        })
    };
    let error_point = |x: fn(&LinkCondition) -> f64| {
        move |r: &LinkSweepRow| {
            Some(LinePoint {
                x: x(&r.condition),
                y: r.transfer_max_error_m?,
                complete: r.everyone_transferred(),
            })
        }
    };
    let left_behind = format!(
        "hollow: under {:.0} % transferred",
        100.0 * TRANSFERRED_SHARE
    );
    let load_conditions: Vec<LinkCondition> = conditions()
        .into_iter()
        .filter(|c| c.axis == SweptAxis::Load)
        .collect();
    let load_point = |r: &LinkSweepRow| {
        let x = load_conditions.iter().position(|c| *c == r.condition)? as f64;
        Some(LinePoint {
            x,
            // A log axis: a strategy that offers (almost) nothing sits at its floor.
            y: r.offered_percent_of_capacity()?.max(1e-3),
            complete: r.link_queue_dropped == 0,
        })
    };
    let plots = [
        StrategyPlot {
            title: "Transfer error against message loss".into(),
            x_desc: "loss probability on every link (Bernoulli)".into(),
            y_desc: "transfer max position error (m)".into(),
            lines: lines(SweptAxis::Loss, &error_point(|c| c.loss_p)),
            threshold: holds(),
            log_y: false,
            x_categories: vec![],
            incomplete_label: left_behind.clone(),
        },
        StrategyPlot {
            title: "Transfer error against latency".into(),
            x_desc: "one-way latency on every link (ms)".into(),
            y_desc: "transfer max position error (m)".into(),
            lines: lines(SweptAxis::Latency, &error_point(|c| c.latency_ms)),
            threshold: holds(),
            log_y: false,
            x_categories: vec![],
            incomplete_label: left_behind,
        },
        StrategyPlot {
            title: format!("Offered load against the capacity of the radio ({LOAD_PRESET})"),
            x_desc: "fleet size and control period".into(),
            y_desc: "offered load, % of the channel's capacity (log)".into(),
            lines: lines(SweptAxis::Load, &load_point),
            threshold: Some(Threshold {
                y: 100.0,
                label: "the channel's capacity".into(),
            }),
            log_y: true,
            x_categories: load_conditions.iter().map(|c| c.load_name()).collect(),
            incomplete_label: "hollow: the queue dropped".into(),
        },
    ];
    FIGURES
        .iter()
        .zip(plots.iter())
        .map(|(name, plot)| {
            strategy_lines_svg(plot)
                .map(|svg| (name.to_string(), svg))
                .map_err(|e| CompareError::Figure(format!("plotting {name}: {e}")))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_grid_is_a_few_dozen_runs_of_five_strategies() {
        assert_eq!(strategies().len(), 5);
        assert_eq!(conditions().len(), 12);
        let loads: Vec<_> = conditions().iter().filter_map(|c| c.fleet).collect();
        assert_eq!(loads, [(6, 1.0), (6, 0.1), (24, 1.0), (24, 0.1)]);
    }

    #[test]
    fn conditions_set_only_their_own_link_value() {
        let c = conditions();
        assert_eq!(c[2].overrides(), ["links.loss.p=0.2"]);
        assert_eq!(c[6].overrides(), ["links.latency_ms=300"]);
        let load = c[11].overrides();
        assert!(load.contains(&"control.dt_s=0.1".to_string()), "{load:?}");
        assert!(load.contains(&"links.preset=telemetry_radio".to_string()));
        assert!(load.contains(&"mission.formation.sides=24".to_string()));
        assert!(load.contains(&"output.telemetry_every_ticks=10".to_string()));
    }
}
