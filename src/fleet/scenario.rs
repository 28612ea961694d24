//! Reading a scenario for a run: the TOML text of a file (or the built-in paper scenario),
//! `--set` overrides, a `slots_csv` formation's file read relative to the scenario file, and
//! validation. The pure parsing and checking is `crate::core::config`; this adds the files.
use crate::core::config::{self, Config, ConfigError, Validated, PAPER_HEXAGON_TOML};
use std::path::{Path, PathBuf};

/// Why a scenario could not be read.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    #[error("cannot read {path}: {source} (check the path, or omit it to use the built-in paper scenario)")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{0}")]
    Config(#[from] ConfigError),
}

/// The name and text of a configuration file, or of the built-in paper scenario when `path` is
/// None.
pub fn config_text(path: Option<&Path>) -> Result<(String, String), ScenarioError> {
    Ok(match path {
        Some(p) => (
            p.display().to_string(),
            std::fs::read_to_string(p).map_err(|source| ScenarioError::Read {
                path: p.to_path_buf(),
                source,
            })?,
        ),
        None => (validated_name(None), PAPER_HEXAGON_TOML.to_string()),
    })
}

/// Reads and validates a configuration (the built-in paper scenario when `path` is None), with
/// overrides applied; prints warnings to stderr.
pub fn load_config(path: Option<&Path>, overrides: &[String]) -> Result<Validated, ScenarioError> {
    let validated = load_config_quietly(path, overrides)?;
    for w in &validated.warnings {
        eprintln!("{}", w.located(&validated_name(path)));
    }
    Ok(validated)
}

fn validated_name(path: Option<&Path>) -> String {
    match path {
        Some(p) => p.display().to_string(),
        None => "paper-hexagon.toml (built in)".to_string(),
    }
}

/// [`load_config`] without printing the warnings (the caller reports them itself).
pub fn load_config_quietly(
    path: Option<&Path>,
    overrides: &[String],
) -> Result<Validated, ScenarioError> {
    let (name, text) = config_text(path)?;
    let mut validated = config::parse_with_overrides(&name, &text, overrides)?;
    if let Some(resolved) = resolve_slot_files(&validated.config, path)? {
        // Validate again with the slots written out, so that eq. 2 and the slot count are
        // checked for them too; the run directory's config.toml then carries the slots.
        validated = config::parse(&name, &config::to_toml(&resolved))?;
    }
    Ok(validated)
}

/// Reads a `slots_csv` formation's file (relative paths from the config file's folder) and
/// returns the configuration with explicit slots, or None when there is nothing to read.
fn resolve_slot_files(
    config: &Config,
    config_path: Option<&Path>,
) -> Result<Option<Config>, ScenarioError> {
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
            ScenarioError::Config(config::ConfigError::Invalid {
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

/// The paper scenario's formation scaled to `vehicles`, as `--set` overrides: a regular polygon
/// wide enough that the serving circles (400 m) do not overlap (eq. 2), and starts on a ring
/// 3 km wider, each half a turn round from the slot it will get so that nobody starts at home.
/// Used by `uavbs bench` and by `uavbs compare --link-sweep` for fleets larger than six.
pub fn polygon_fleet_overrides(vehicles: usize) -> Vec<String> {
    let serve_radius = 400.0;
    let sides = vehicles.max(3);
    let radius = 1.2 * serve_radius / (std::f64::consts::PI / sides as f64).sin();
    let starts: Vec<String> = (0..vehicles)
        .map(|i| {
            let angle =
                std::f64::consts::TAU * (i as f64 + 0.5) / vehicles as f64 + std::f64::consts::PI;
            format!(
                "[{:.1}, {:.1}]",
                1062.0 + (radius + 3000.0) * angle.cos(),
                1062.0 + (radius + 3000.0) * angle.sin()
            )
        })
        .collect();
    vec![
        format!("mission.start_positions=[{}]", starts.join(", ")),
        format!("mission.formation.sides={sides}"),
        format!("mission.formation.radius_m={radius:.1}"),
    ]
}
