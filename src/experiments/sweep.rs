//! `uavbs sweep`: a grid of in-process runs (every combination of the swept values, times a
//! number of seeds), run in parallel, summarised one row per run in `sweep.csv` — the research
//! workflow of formation error against look-ahead, gain, update rate or wind.
use crate::core::config::{self, Config, ConfigError};
use crate::fleet::run::{run_inprocess, RunError};
use crate::output::run_dir::{claim_output_dir, ExistingOutput, OutputDirError};
use crate::output::summary::Summary;
use rayon::prelude::*;
use std::path::{Path, PathBuf};

/// The CSV written into the sweep directory.
pub const SWEEP_CSV: &str = "sweep.csv";

/// The summary columns of `sweep.csv`, after `run`, one column per swept key, and `seed`. The
/// formation figures are summary.json's `formation`: over the moving structure (join +
/// transfer), with its sample count; a figure without samples is an empty cell. `transfer_*`
/// are the transfer stage's, as `uavbs compare` reports them. `link_*` are summary.json's
/// `links` over every kind of link (empty cells with ideal links): messages offered, delivered,
/// lost on the air and dropped by the queue, the worst kind's p99 delay, and the load offered
/// against the channel's capacity.
pub const SUMMARY_COLUMNS: [&str; 20] = [
    "formation_samples",
    "formation_mean_error_m",
    "formation_max_error_m",
    "mean_relative_distance_error_m",
    "eq2_within_epsilon_fraction",
    "coordination_msgs_per_vehicle_per_s",
    "energy_mean_j",
    "distance_mean_m",
    "transfer_samples",
    "transfer_mean_error_m",
    "transfer_max_error_m",
    "link_offered",
    "link_delivered",
    "link_lost",
    "link_queue_dropped",
    "link_delay_p99_ms",
    "link_offered_bytes_per_s",
    "link_capacity_bytes_per_s",
    "wall_time_s",
    "run_dir",
];

#[derive(Debug, thiserror::Error)]
pub enum SweepError {
    #[error("--set {spec}: {reason}")]
    BadSet { spec: String, reason: String },
    #[error("--seeds 0: a sweep needs at least one seed (pass --seeds 1 or more)")]
    NoSeeds,
    #[error("run {run} ({overrides}): {source}")]
    Config {
        run: usize,
        overrides: String,
        source: ConfigError,
    },
    #[error("run {run} ({overrides}): {source}")]
    Run {
        run: usize,
        overrides: String,
        source: RunError,
    },
    #[error("{path}: {source} (check that the directory is writable, or pass --out DIR)")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("--threads {threads}: {reason}")]
    Threads { threads: usize, reason: String },
    #[error("{0}")]
    Output(#[from] OutputDirError),
}

/// One swept key and the values it takes, in the order given.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SweepAxis {
    pub key: String,
    pub values: Vec<String>,
}

/// Parses `key=v1,v2,…`. Commas inside brackets or quotes belong to the value, so that arrays
/// can be swept (`mission.start_positions=[[0,0],[1,1]],[[5,5],[6,6]]`).
pub fn parse_axis(spec: &str) -> Result<SweepAxis, SweepError> {
    let bad = |reason: &str| SweepError::BadSet {
        spec: spec.to_string(),
        reason: reason.to_string(),
    };
    let (key, list) = spec
        .split_once('=')
        .ok_or_else(|| bad("expected KEY=V1,V2,… (e.g. control.lookahead_m=40,60,80)"))?;
    let key = key.trim();
    if key.is_empty() {
        return Err(bad("the key before '=' is empty"));
    }
    let mut values = Vec::new();
    let (mut depth, mut quoted, mut current) = (0i32, false, String::new());
    for c in list.chars() {
        match c {
            '"' => quoted = !quoted,
            '[' | '{' if !quoted => depth += 1,
            ']' | '}' if !quoted => depth -= 1,
            ',' if !quoted && depth == 0 => {
                values.push(std::mem::take(&mut current).trim().to_string());
                continue;
            }
            _ => {}
        }
        current.push(c);
    }
    values.push(current.trim().to_string());
    if depth != 0 || quoted {
        return Err(bad("unbalanced brackets or quotes in the value list"));
    }
    if values.iter().any(String::is_empty) {
        return Err(bad(
            "empty value in the list (values are separated by single commas)",
        ));
    }
    Ok(SweepAxis {
        key: key.to_string(),
        values,
    })
}

/// One run of the grid: a value for every axis (in axis order) and a seed.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SweepPoint {
    pub values: Vec<(String, String)>,
    pub seed: u64,
}

impl SweepPoint {
    /// The configuration overrides that make this run.
    pub fn overrides(&self) -> Vec<String> {
        self.values
            .iter()
            .map(|(k, v)| format!("{k}={v}"))
            .chain(std::iter::once(format!("scenario.seed={}", self.seed)))
            .collect()
    }
}

/// Every combination of the axes' values, times every seed: the first axis varies slowest and
/// the seed fastest. No axes give one run per seed.
pub fn expand(axes: &[SweepAxis], seeds: &[u64]) -> Vec<SweepPoint> {
    let mut combos: Vec<Vec<(String, String)>> = vec![Vec::new()];
    for axis in axes {
        combos = combos
            .into_iter()
            .flat_map(|prefix| {
                axis.values.iter().map(move |v| {
                    let mut next = prefix.clone();
                    next.push((axis.key.clone(), v.clone()));
                    next
                })
            })
            .collect();
    }
    combos
        .into_iter()
        .flat_map(|values| {
            seeds.iter().map(move |&seed| SweepPoint {
                values: values.clone(),
                seed,
            })
        })
        .collect()
}

/// What to sweep.
pub struct SweepOptions {
    /// Name of the configuration (for messages) and its TOML text.
    pub config_name: String,
    pub config_text: String,
    pub axes: Vec<SweepAxis>,
    /// Seeds `scenario.seed`, `scenario.seed + 1`, … of the base configuration.
    pub seeds: u64,
    /// The sweep directory: `sweep.csv` and one run directory per run (`run-0000`, …).
    pub out: PathBuf,
    /// Runs at a time.
    pub threads: usize,
    /// What to do when `out` already holds files.
    pub existing: ExistingOutput,
}

/// One row of `sweep.csv`.
#[derive(Debug, Clone, PartialEq)]
pub struct SweepRow {
    pub run: usize,
    pub point: SweepPoint,
    pub summary_figures: [Option<f64>; 19],
    pub run_dir: PathBuf,
}

/// The figures of [`SUMMARY_COLUMNS`] (all but `run_dir`) from a run's summary.
pub fn summary_figures(summary: &Summary) -> [Option<f64>; 19] {
    let mean = |v: &[f64]| {
        if v.is_empty() {
            0.0
        } else {
            v.iter().sum::<f64>() / v.len() as f64
        }
    };
    let formation = &summary.formation.moving;
    let transfer = summary
        .formation
        .stage(crate::core::mission::Stage::Transfer)
        .copied()
        .unwrap_or_default();
    let links = summary.links.as_ref();
    let total = |count: fn(&crate::core::link::ClassLinkSummary) -> u64| {
        links.map(|l| l.classes.values().map(|c| count(&c.counts)).sum::<u64>() as f64)
    };
    let p99 = links.and_then(|l| {
        l.classes
            .values()
            .filter_map(|c| c.counts.delay_p99_ms)
            .reduce(f64::max)
    });
    [
        Some(formation.samples as f64),
        formation.mean_position_error_m,
        formation.max_position_error_m,
        formation.mean_relative_distance_error_m,
        Some(summary.loose_coupling.within_epsilon_fraction),
        Some(
            summary
                .messages
                .get("coordination")
                .map_or(0.0, |c| c.per_vehicle_per_s),
        ),
        Some(mean(&summary.energy_j)),
        Some(mean(&summary.distance_m)),
        Some(transfer.samples as f64),
        transfer.mean_position_error_m,
        transfer.max_position_error_m,
        total(|c| c.offered),
        total(|c| c.delivered),
        total(|c| c.lost),
        total(|c| c.queue_dropped),
        p99,
        links.map(|l| l.offered_bytes_per_s),
        links.and_then(|l| l.capacity_bytes_per_s),
        Some(summary.wall_time_s),
    ]
}

/// Runs the grid and writes `sweep.csv`; rows come back in grid order whatever the thread count.
/// Every run's configuration is validated before the first run starts.
pub fn run_sweep(options: &SweepOptions) -> Result<Vec<SweepRow>, SweepError> {
    if options.seeds == 0 {
        return Err(SweepError::NoSeeds);
    }
    if let Some(axis) = options.axes.iter().find(|a| a.key == "scenario.seed") {
        return Err(SweepError::BadSet {
            spec: format!("{}=…", axis.key),
            reason: "seeds are swept with --seeds N, not --set".to_string(),
        });
    }
    let base = parse(options, 0, &[])?;
    let seeds: Vec<u64> = (0..options.seeds)
        .map(|i| base.scenario.seed.wrapping_add(i))
        .collect();
    let points = expand(&options.axes, &seeds);
    let configs = points
        .iter()
        .enumerate()
        .map(|(run, p)| parse(options, run, &p.overrides()))
        .collect::<Result<Vec<Config>, SweepError>>()?;
    claim_output_dir(&options.out, options.existing)?;
    std::fs::create_dir_all(&options.out).map_err(|source| SweepError::Io {
        path: options.out.clone(),
        source,
    })?;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(options.threads.max(1))
        .build()
        .map_err(|e| SweepError::Threads {
            threads: options.threads,
            reason: e.to_string(),
        })?;
    let rows = pool.install(|| {
        points
            .par_iter()
            .zip(configs.par_iter())
            .enumerate()
            .map(|(run, (point, config))| {
                let run_dir = options.out.join(format!("run-{run:04}"));
                let summary = if config.faults.is_empty() {
                    run_inprocess(config, &run_dir)
                } else {
                    crate::fleet::run::run_inprocess_with_faults(config, &run_dir)
                }
                .map_err(|source| SweepError::Run {
                    run,
                    overrides: point.overrides().join(" "),
                    source,
                })?;
                Ok(SweepRow {
                    run,
                    point: point.clone(),
                    summary_figures: summary_figures(&summary),
                    run_dir,
                })
            })
            .collect::<Result<Vec<SweepRow>, SweepError>>()
    })?;
    let path = options.out.join(SWEEP_CSV);
    write_csv(&path, &options.axes, &rows).map_err(|source| SweepError::Io { path, source })?;
    Ok(rows)
}

fn parse(options: &SweepOptions, run: usize, overrides: &[String]) -> Result<Config, SweepError> {
    config::parse_with_overrides(&options.config_name, &options.config_text, overrides)
        .map(|v| v.config)
        .map_err(|source| SweepError::Config {
            run,
            overrides: overrides.join(" "),
            source,
        })
}

/// `run`, the swept keys, `seed`, then [`SUMMARY_COLUMNS`].
pub fn csv_header(axes: &[SweepAxis]) -> Vec<String> {
    std::iter::once("run".to_string())
        .chain(axes.iter().map(|a| a.key.clone()))
        .chain(std::iter::once("seed".to_string()))
        .chain(SUMMARY_COLUMNS.iter().map(|c| c.to_string()))
        .collect()
}

fn write_csv(path: &Path, axes: &[SweepAxis], rows: &[SweepRow]) -> std::io::Result<()> {
    let mut w = csv::Writer::from_path(path)?;
    w.write_record(csv_header(axes))?;
    for r in rows {
        let record: Vec<String> = std::iter::once(r.run.to_string())
            .chain(r.point.values.iter().map(|(_, v)| v.clone()))
            .chain(std::iter::once(r.point.seed.to_string()))
            .chain(
                r.summary_figures
                    .iter()
                    .map(|f| f.map_or_else(String::new, |v| v.to_string())),
            )
            .chain(std::iter::once(r.run_dir.display().to_string()))
            .collect();
        w.write_record(record)?;
    }
    w.flush()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn axis(key: &str, values: &[&str]) -> SweepAxis {
        SweepAxis {
            key: key.to_string(),
            values: values.iter().map(|v| v.to_string()).collect(),
        }
    }

    #[test]
    fn axes_split_on_top_level_commas_only() {
        assert_eq!(
            parse_axis("control.lookahead_m=40, 60,80").unwrap(),
            axis("control.lookahead_m", &["40", "60", "80"])
        );
        assert_eq!(
            parse_axis("k=[[0,0],[1,1]],[2,3],\"a,b\"").unwrap(),
            axis("k", &["[[0,0],[1,1]]", "[2,3]", "\"a,b\""])
        );
        for bad in ["nokey", "=1,2", "k=1,,2", "k=[1,2", "k="] {
            assert!(
                matches!(parse_axis(bad), Err(SweepError::BadSet { .. })),
                "{bad}"
            );
        }
    }

    #[test]
    fn grid_is_the_cartesian_product_first_axis_slowest_seed_fastest() {
        let axes = [axis("a", &["1", "2"]), axis("b", &["x", "y", "z"])];
        let points = expand(&axes, &[7, 8]);
        assert_eq!(points.len(), 2 * 3 * 2);
        let as_tuples: Vec<(String, String, u64)> = points
            .iter()
            .map(|p| (p.values[0].1.clone(), p.values[1].1.clone(), p.seed))
            .collect();
        let mut expected = Vec::new();
        for a in ["1", "2"] {
            for b in ["x", "y", "z"] {
                for s in [7, 8] {
                    expected.push((a.to_string(), b.to_string(), s));
                }
            }
        }
        assert_eq!(as_tuples, expected);
        assert_eq!(points[3].overrides(), vec!["a=1", "b=y", "scenario.seed=8"]);
    }

    #[test]
    fn no_axes_give_one_run_per_seed_and_no_seeds_give_none() {
        let points = expand(&[], &[1, 2, 3]);
        assert_eq!(points.iter().map(|p| p.seed).collect::<Vec<_>>(), [1, 2, 3]);
        assert!(points.iter().all(|p| p.values.is_empty()));
        assert!(expand(&[axis("a", &["1"])], &[]).is_empty());
    }

    #[test]
    fn header_names_run_keys_seed_and_figures() {
        let h = csv_header(&[axis("control.lookahead_m", &["1"])]);
        assert_eq!(h[..3], ["run", "control.lookahead_m", "seed"]);
        assert_eq!(h.len(), 3 + SUMMARY_COLUMNS.len());
    }
}
