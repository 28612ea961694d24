//! `uavbs config show|check` and `uavbs report`.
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

/// `uavbs report RUN_DIR`: figures and report.html from the CSV and JSON alone.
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

pub fn report(run_dir: &Path) -> Result<(), CliError> {
    if !run_dir.is_dir() {
        return Err(CliError::Usage(format!(
            "{} is not a directory: pass the run directory of a `uavbs run` (its --out)",
            run_dir.display()
        )));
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
