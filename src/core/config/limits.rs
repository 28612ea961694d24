//! What a run can simulate. A value that passes these bounds gives a run that ends, in bounded
//! ticks, memory and disk, with finite numbers; `uavbs config check` refuses the rest, naming the
//! key, the value, the limit and what to do instead. docs/limits.md lists them for users.

/// An upper bound on the magnitude of a configuration value, with why it exists.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limit {
    pub max: f64,
    pub unit: &'static str,
    pub reason: &'static str,
}

/// Every speed: cruise, group, initial, airspeed and error-feedback limits, each wind component
/// and the turbulence intensity.
pub const SPEED: Limit = Limit {
    max: 340.0,
    unit: "m/s",
    reason: "the speed of sound at sea level; a fixed-wing UAV-BS is subsonic",
};

/// Every coordinate and length: positions, centres, path vertices, radii, offsets, look-ahead,
/// altitude.
pub const DISTANCE: Limit = Limit {
    max: 1e7,
    unit: "m",
    reason: "10,000 km, a quarter of the Earth's circumference: the flat local frame means nothing beyond it",
};

/// Every time: durations, the mission timeline, fault times and windows.
pub const TIME: Limit = Limit {
    max: 1e6,
    unit: "s",
    reason: "11.6 days of simulated flight",
};

/// Every acceleration limit (controller and airframe).
pub const ACCELERATION: Limit = Limit {
    max: 1000.0,
    unit: "m/s²",
    reason: "about 100 g, beyond any airframe",
};

/// The shortest control step (1 kHz).
pub const MIN_DT_S: f64 = 1e-3;

/// The longest control step: a vehicle at cruise speed must not cross a whole serving circle
/// between two commands.
pub const MAX_DT_S: f64 = 60.0;

/// The most ticks a run may have (at the paper's ΔT = 1 s, 115 days; at 0.1 s, 11.6 days).
pub const MAX_TICKS: u64 = 10_000_000;

/// The most vehicles a fleet may have: every vehicle costs the plant, the coordinator's
/// assignment and the statistics memory (5 million took 4.9 GB before this bound).
pub const MAX_VEHICLES: usize = 100_000;

/// The most control steps of all vehicles together (vehicles × ticks): the run's CPU time.
pub const MAX_VEHICLE_STEPS: u64 = 10_000_000_000;

/// The most rows telemetry.csv may receive (vehicles × written ticks): the run's disk.
pub const MAX_TELEMETRY_ROWS: u64 = 100_000_000;

/// The longest scenario name, in bytes: it names the run directory, with a 25-byte time and pid
/// suffix, within the 255 bytes a file name may have.
pub const MAX_NAME_BYTES: usize = 200;
