//! `uavbs sweep` and `uavbs compare`: run an experiment of `crate::experiments` and print
//! where its results went.
use super::CliError;
use crate::fleet::scenario::config_text;
use crate::output::run_dir::{default_run_dir, ExistingOutput};
use std::path::{Path, PathBuf};

/// The arguments of `uavbs sweep`.
pub struct SweepCommand<'a> {
    pub config: Option<&'a Path>,
    pub sets: &'a [String],
    pub seeds: u64,
    pub out: Option<PathBuf>,
    pub threads: usize,
    pub existing: ExistingOutput,
}

/// `uavbs sweep`: runs the grid and prints where sweep.csv went.
pub fn sweep(command: &SweepCommand) -> Result<(), CliError> {
    let (config_name, config_text) = config_text(command.config)?;
    let axes = command
        .sets
        .iter()
        .map(|s| crate::experiments::sweep::parse_axis(s))
        .collect::<Result<Vec<_>, _>>()?;
    let out = command.out.clone().unwrap_or_else(|| {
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
        seeds: command.seeds,
        out: out.clone(),
        threads: command.threads,
        existing: command.existing,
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
    let tables = crate::experiments::compare::compare(options)?;
    print!("{}", crate::experiments::compare::markdown_tables(&tables));
    println!("comparison written to {}", options.out.display());
    Ok(())
}
