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
pub fn report(run_dir: &Path) -> Result<(), CliError> {
    let out = crate::report::render_run(run_dir)
        .map_err(|e| CliError::Run(RunError::Runtime(format!("report: {e}"))))?;
    println!(
        "{} figures; report: {}",
        out.figures.len(),
        out.report_html.display()
    );
    Ok(())
}
