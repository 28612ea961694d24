//! `uavbs config show|check|schema`, `uavbs report` and `uavbs export`.
use super::CliError;
use crate::core::config;
use crate::fleet::run::RunError;
use crate::fleet::scenario::load_config;
use std::path::Path;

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

/// `uavbs config check --format json`: every problem as data on stdout (warnings of a valid
/// configuration too); exit 2 when any is an error, as the text form.
pub fn config_check_json(path: &Path, overrides: &[String]) -> Result<(), CliError> {
    use crate::core::config::ConfigError;
    use crate::fleet::scenario::ScenarioError;
    use serde_json::json;
    let problem = |p: &config::Problem| {
        json!({
            "severity": if p.warning { "warning" } else { "error" },
            "key": p.key,
            "line": p.line,
            "value": p.value,
            "message": p.allowed,
        })
    };
    let loaded = crate::fleet::scenario::load_config_quietly(Some(path), overrides);
    let problems: Vec<serde_json::Value> = match &loaded {
        Ok(validated) => validated.warnings.iter().map(problem).collect(),
        Err(ScenarioError::Config(ConfigError::Invalid { problems, .. })) => {
            problems.iter().map(problem).collect()
        }
        Err(ScenarioError::Config(ConfigError::Syntax { message, .. })) => vec![json!({
            "severity": "error",
            "key": null,
            "line": config::first_line_number(message),
            "value": null,
            "message": message,
        })],
        Err(ScenarioError::Config(ConfigError::Override { assignment, reason })) => {
            vec![json!({
                "severity": "error",
                "key": assignment.split('=').next().unwrap_or_default(),
                "line": null,
                "value": assignment,
                "message": reason,
            })]
        }
        Err(other) => vec![json!({
            "severity": "error",
            "key": null,
            "line": null,
            "value": null,
            "message": other.to_string(),
        })],
    };
    let errors = problems.iter().filter(|p| p["severity"] == "error").count();
    println!(
        "{}",
        json!({
            "file": path.display().to_string(),
            "valid": loaded.is_ok(),
            "problems": problems,
        })
    );
    match loaded {
        Ok(_) => Ok(()),
        Err(_) => Err(CliError::Usage(format!(
            "{}: {errors} error(s), listed on stdout",
            path.display()
        ))),
    }
}

/// `uavbs export geojson`: writes the run's map next to its report (or to `out`).
pub fn export_geojson(
    run_dir: &Path,
    out: Option<&Path>,
    options: &crate::report::geojson::GeoJsonOptions,
) -> Result<(), CliError> {
    if !run_dir.is_dir() {
        return Err(CliError::Usage(format!(
            "{} is not a directory: pass the run directory of a `uavbs run` (its --out)",
            run_dir.display()
        )));
    }
    let collection =
        crate::report::geojson::run_geojson(run_dir, options).map_err(|e| match e {
            crate::report::ReportError::Export(message) => CliError::Usage(message),
            other => CliError::Run(RunError::Runtime(format!("export: {other}"))),
        })?;
    let path = out
        .map(Path::to_path_buf)
        .unwrap_or_else(|| run_dir.join("run.geojson"));
    let text = collection.to_string();
    std::fs::write(&path, &text).map_err(|e| {
        CliError::Run(RunError::Runtime(format!(
            "export: cannot write {}: {e}",
            path.display()
        )))
    })?;
    println!(
        "{} features, {} bytes: {}",
        collection.features.len(),
        text.len(),
        path.display()
    );
    Ok(())
}

/// `uavbs export mcap`: writes the run in Foxglove's schemas next to its report (or to `out`).
pub fn export_mcap(run_dir: &Path, out: Option<&Path>) -> Result<(), CliError> {
    if !run_dir.is_dir() {
        return Err(CliError::Usage(format!(
            "{} is not a directory: pass the run directory of a `uavbs run` (its --out)",
            run_dir.display()
        )));
    }
    let path = out
        .map(Path::to_path_buf)
        .unwrap_or_else(|| run_dir.join("run.mcap"));
    let written = crate::report::foxglove::export_mcap(run_dir, &path).map_err(|e| match e {
        crate::report::ReportError::Export(message) => CliError::Usage(message),
        other => CliError::Run(RunError::Runtime(format!("export: {other}"))),
    })?;
    let bytes = std::fs::metadata(&written).map_or(0, |m| m.len());
    println!("{bytes} bytes: {}", written.display());
    Ok(())
}

/// `uavbs report RUN_DIR`: figures and report.html from the CSV and JSON alone.
pub fn report(run_dir: &Path) -> Result<(), CliError> {
    if !run_dir.is_dir() {
        return Err(CliError::Usage(format!(
            "{} is not a directory: pass the run directory of a `uavbs run` (its --out)",
            run_dir.display()
        )));
    }
    // A fleet whose launcher was SIGKILLed left summary.json unfinished: finish it first.
    if let crate::fleet::processes::launcher::Finished::Finished { ticks } =
        crate::fleet::processes::launcher::finish_after_launcher_death(run_dir)?
    {
        println!(
            "summary.json finished from processes/*.json ({ticks} ticks flown; the launcher had died)"
        );
    }
    let out = crate::report::render_run(run_dir)
        .map_err(|e| CliError::Run(RunError::Runtime(format!("report: {e}"))))?;
    println!(
        "{} figures; report: {}",
        out.figures.len(),
        out.report_html.display()
    );
    Ok(())
}
