//! `uavbs bench fleet`: lockstep fleets of N real vehicle processes, ticks per second and
//! real-time factor at 10 Hz control, with the in-process engine measured in the same run as
//! the baseline.
use crate::core::config::{self, Config};
use crate::engine::ipc::WaitMode;
use crate::fleet::processes::launcher::{run_ipc, LaunchOptions};
use crate::fleet::processes::TimeMode;
use crate::fleet::run::{run_inprocess, RunError};
use std::path::Path;

/// The paper scenario scaled to `vehicles`: a regular polygon wide enough that the serving
/// circles do not overlap (eq. 2), starts on a wider ring, 10 Hz control, `ticks` ticks.
pub fn fleet_config(vehicles: usize, ticks: u64) -> Result<Config, config::ConfigError> {
    fleet_config_with(vehicles, ticks, &[])
}

/// [`fleet_config`] with further `key=value` overrides applied after its own (e.g. a strategy).
pub fn fleet_config_with(
    vehicles: usize,
    ticks: u64,
    extra_overrides: &[&str],
) -> Result<Config, config::ConfigError> {
    let dt = 0.1;
    let mut overrides = crate::fleet::scenario::polygon_fleet_overrides(vehicles);
    overrides.extend([
        format!("control.dt_s={dt}"),
        format!("scenario.duration_s={}", ticks as f64 * dt),
        format!("scenario.name=bench-fleet-{vehicles}"),
    ]);
    overrides.extend(extra_overrides.iter().map(|o| o.to_string()));
    Ok(config::parse_with_overrides("bench fleet", config::PAPER_HEXAGON_TOML, &overrides)?.config)
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FleetBench {
    pub vehicles: usize,
    pub ticks: u64,
    /// Plant run loop only (start-up and shutdown excluded).
    pub ipc_ticks_per_s: f64,
    pub ipc_real_time_factor: f64,
    /// Launch to merged run directory, start-up and shutdown of every process included.
    pub ipc_total_s: f64,
    pub inproc_ticks_per_s: f64,
}

pub fn fleet(
    vehicles: usize,
    ticks: u64,
    wait: WaitMode,
    work_dir: &Path,
) -> Result<FleetBench, RunError> {
    let config = fleet_config(vehicles, ticks).map_err(|e| RunError::Runtime(e.to_string()))?;
    let started = std::time::Instant::now();
    let ipc = run_ipc(
        &config,
        &work_dir.join("ipc"),
        &LaunchOptions {
            mode: TimeMode::Lockstep,
            wait,
            bin_dir: None,
        },
    )?;
    let ipc_total_s = started.elapsed().as_secs_f64();
    let inproc = run_inprocess(&config, &work_dir.join("inproc"))?;
    Ok(FleetBench {
        vehicles,
        ticks: ipc.ticks,
        ipc_ticks_per_s: ipc.ticks as f64 / ipc.wall_time_s,
        ipc_real_time_factor: ipc.real_time_factor,
        ipc_total_s,
        inproc_ticks_per_s: inproc.ticks as f64 / inproc.wall_time_s,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scaled_fleets_validate_and_keep_circles_apart() {
        for n in [3, 6, 100, 500] {
            let c = fleet_config(n, 100).unwrap();
            let plan = crate::core::mission::MissionPlan::from_config(&c).unwrap();
            assert_eq!(plan.vehicles, n);
            assert_eq!(plan.ticks, 100);
        }
    }
}
