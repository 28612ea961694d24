//! Scenario configuration: the TOML schema, defaults, validation and `--set` overrides.
//! Pure: it takes text and returns values or errors; reading files is the caller's job.
pub mod limits;
mod locate;
mod output;
mod overrides;
mod problem;
mod schema;
mod validate;

pub use output::OutputConfig;
pub use overrides::apply_overrides;
pub use problem::{Problem, Problems};
pub use schema::*;

/// The JSON Schema (draft 2020-12) of a scenario file, with every key's documentation from
/// this module's doc comments, for editors that complete and explain TOML keys (Taplo / Even
/// Better TOML read JSON Schemas).
pub fn json_schema() -> serde_json::Value {
    let mut schema = schemars::schema_for!(Config);
    schema.insert(
        "title".into(),
        serde_json::Value::String("uavbs scenario".into()),
    );
    schema.to_value()
}

/// The paper scenario, compiled in as the default configuration.
pub const PAPER_HEXAGON_TOML: &str = include_str!("../../../config/paper-hexagon.toml");

/// Why a configuration text was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ConfigError {
    /// Not TOML, an unknown key, or a value of the wrong type (toml's message names line and key).
    /// Shown as `FILE:LINE: message`, which terminals and editors turn into a link.
    #[error("{}", located(source_name, first_line_number(message), message))]
    Syntax {
        source_name: String,
        message: String,
    },
    /// Parsed, but values are out of range or inconsistent.
    #[error("{source_name}: {} invalid value(s):\n{}", .problems.len(), list(source_name, .problems))]
    Invalid {
        source_name: String,
        problems: Vec<Problem>,
    },
    /// A `--set key=value` could not be applied.
    #[error("--set {assignment}: {reason}")]
    Override { assignment: String, reason: String },
}

/// The first "line N" a parser's message names (toml's "TOML parse error at line 8, column 1").
pub fn first_line_number(message: &str) -> Option<usize> {
    message.match_indices("line ").find_map(|(at, word)| {
        let digits: String = message[at + word.len()..]
            .chars()
            .take_while(char::is_ascii_digit)
            .collect();
        digits.parse().ok()
    })
}

/// `FILE:LINE: message`, or `FILE: message` without a line.
fn located(source_name: &str, line: Option<usize>, message: &str) -> String {
    match line {
        Some(line) => format!("{source_name}:{line}: {message}"),
        None => format!("{source_name}: {message}"),
    }
}

fn list(source_name: &str, problems: &[Problem]) -> String {
    problems
        .iter()
        .map(|p| p.located(source_name))
        .collect::<Vec<_>>()
        .join("\n")
}

/// A configuration that passed validation, with the warnings it raised.
#[derive(Debug, Clone, PartialEq)]
pub struct Validated {
    pub config: Config,
    pub warnings: Vec<Problem>,
}

/// Parses and validates `text`. `source_name` (a file name) prefixes every message.
pub fn parse(source_name: &str, text: &str) -> Result<Validated, ConfigError> {
    let config: Config = toml::from_str(text).map_err(|e| ConfigError::Syntax {
        source_name: source_name.to_string(),
        message: locate::refine_syntax_error(text, &e)
            .unwrap_or_else(|| e.to_string().trim_end().to_string()),
    })?;
    let mut problems = validate::check(&config);
    locate::attach_lines(text, &mut problems.0);
    if problems.has_errors() {
        return Err(ConfigError::Invalid {
            source_name: source_name.to_string(),
            problems: problems.0,
        });
    }
    Ok(Validated {
        config,
        warnings: problems.0,
    })
}

/// Parses `text` after applying `key.path=value` overrides.
pub fn parse_with_overrides(
    source_name: &str,
    text: &str,
    overrides: &[String],
) -> Result<Validated, ConfigError> {
    let edited = apply_overrides(text, overrides)?;
    let mut result = parse(source_name, &edited);
    match &mut result {
        Ok(validated) => overrides::attribute_problems(text, overrides, &mut validated.warnings),
        Err(ConfigError::Invalid { problems, .. }) => {
            overrides::attribute_problems(text, overrides, problems)
        }
        Err(_) => {}
    }
    result
}

/// The effective configuration as TOML, every default written out.
pub fn to_toml(config: &Config) -> String {
    toml::to_string_pretty(config).expect("every config value is representable in TOML")
}

impl Config {
    /// The paper scenario.
    pub fn paper() -> Config {
        parse("paper-hexagon.toml (built in)", PAPER_HEXAGON_TOML)
            .expect("the built-in scenario is valid")
            .config
    }
}
