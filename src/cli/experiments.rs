//! `uavbs sweep` and `uavbs compare`: run an experiment of `crate::experiments` and print
//! where its results went.
use super::CliError;
use crate::fleet::scenario::config_text;
use crate::output::run_dir::default_run_dir;
use std::path::{Path, PathBuf};

/// `uavbs sweep`: runs the grid and prints where sweep.csv went.
pub fn sweep(
    path: Option<&Path>,
    sets: &[String],
    seeds: u64,
    out: Option<PathBuf>,
    threads: usize,
) -> Result<(), CliError> {
    let (config_name, config_text) = config_text(path)?;
    let axes = sets
        .iter()
        .map(|s| crate::experiments::sweep::parse_axis(s))
        .collect::<Result<Vec<_>, _>>()?;
    let out = out.unwrap_or_else(|| {
        let now = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_secs())
            .unwrap_or(0);
        default_run_dir(Path::new("runs"), "sweep", now, std::process::id())
    });
    let rows = crate::experiments::sweep::run_sweep(&crate::experiments::sweep::SweepOptions {
        config_name,
        config_text,
        axes,
        seeds,
        out: out.clone(),
        threads,
    })?;
    println!(
        "{} runs; summary: {}",
        rows.len(),
        out.join(crate::experiments::sweep::SWEEP_CSV).display()
    );
    Ok(())
}

/// `uavbs compare`: flies every strategy and prints the table.
pub fn compare(options: &crate::experiments::compare::CompareOptions) -> Result<(), CliError> {
    use crate::experiments::compare::{markdown, COLUMNS};
    let rows = crate::experiments::compare::compare(options)?;
    print!("{}", markdown(&COLUMNS, &rows));
    println!("comparison written to {}", options.out.display());
    Ok(())
}
