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
