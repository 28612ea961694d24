//! Argument types and value parsers shared by every binary, so that `--speed`, `--mode` and
//! `--wait` read and fail the same way everywhere.
use crate::engine::ipc::WaitMode;
use crate::fleet::processes::TimeMode;

/// The slowest realtime speed factor: a 1 s tick then lasts 100 s of wall time.
pub const MIN_SPEED_FACTOR: f64 = 0.01;
/// The fastest: beyond it a tick lasts less than the fleet's message round trip, and every
/// command would be a deadline miss.
pub const MAX_SPEED_FACTOR: f64 = 10_000.0;

/// A realtime speed factor (2 = twice real time), from [`MIN_SPEED_FACTOR`] to
/// [`MAX_SPEED_FACTOR`].
pub fn speed_factor(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if (MIN_SPEED_FACTOR..=MAX_SPEED_FACTOR).contains(&v) => Ok(v),
        _ => Err(format!(
            "`{s}` is not a speed factor: pass a number from {MIN_SPEED_FACTOR} to {MAX_SPEED_FACTOR}, e.g. --speed 10"
        )),
    }
}

/// `--origin LAT,LON[,ALT]`: a geodetic origin, range-checked as `[scenario] origin` is.
pub fn geodetic_origin(s: &str) -> Result<crate::core::geodesy::GeodeticOrigin, String> {
    let numbers: Result<Vec<f64>, _> = s.split(',').map(|p| p.trim().parse::<f64>()).collect();
    let usage = "pass LAT,LON[,ALT] in degrees and metres, e.g. --origin 48.8566,2.3522,35";
    let origin = match numbers.as_deref() {
        Ok([lat_deg, lon_deg]) => crate::core::geodesy::GeodeticOrigin {
            lat_deg: *lat_deg,
            lon_deg: *lon_deg,
            alt_m: 0.0,
        },
        Ok([lat_deg, lon_deg, alt_m]) => crate::core::geodesy::GeodeticOrigin {
            lat_deg: *lat_deg,
            lon_deg: *lon_deg,
            alt_m: *alt_m,
        },
        _ => return Err(format!("`{s}` is not an origin: {usage}")),
    };
    let mut problems = crate::core::config::Problems::default();
    origin.check("--origin", &mut problems);
    let first_problem = problems.errors().next().map(|p| p.to_string());
    match first_problem {
        Some(p) => Err(format!("`{s}`: {p}; {usage}")),
        None => Ok(origin),
    }
}

/// A positive, finite number of seconds.
pub fn positive_seconds(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 => Ok(v),
        _ => Err(format!(
            "`{s}` is not a duration: pass a positive number of seconds, e.g. 0.5"
        )),
    }
}

/// `--wait`: how a process waits for messages.
#[derive(clap::ValueEnum, Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum WaitArg {
    /// Sleep on iceoryx2 events until a message arrives (the default; leaves the cores free).
    #[default]
    Event,
    /// Busy-poll (lowest latency on idle cores; collapses when cores are contended).
    Spin,
}

impl From<WaitArg> for WaitMode {
    fn from(wait: WaitArg) -> WaitMode {
        match wait {
            WaitArg::Event => WaitMode::Event,
            WaitArg::Spin => WaitMode::Spin,
        }
    }
}

/// `--mode`: how simulated time advances in a fleet of processes.
#[derive(clap::ValueEnum, Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum ModeArg {
    /// Tick k + 1 only when every vehicle answered tick k: deterministic, as fast as possible.
    #[default]
    Lockstep,
    /// Ticks paced by the wall clock (times --speed); a late command is a deadline miss.
    Realtime,
}

impl ModeArg {
    /// The time mode with `speed` (used by realtime only).
    pub fn with_speed(self, speed: f64) -> TimeMode {
        match self {
            ModeArg::Lockstep => TimeMode::Lockstep,
            ModeArg::Realtime => TimeMode::Realtime { speed },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn speed_factors_are_positive_finite_numbers() {
        assert_eq!(speed_factor("20"), Ok(20.0));
        assert_eq!(speed_factor("0.5"), Ok(0.5));
        assert_eq!(speed_factor("0.01"), Ok(MIN_SPEED_FACTOR));
        assert_eq!(speed_factor("10000"), Ok(MAX_SPEED_FACTOR));
        for bad in [
            "0", "-1", "inf", "NaN", "fast", "", "1e-20", "0.0099", "10001", "1e300",
        ] {
            let e = speed_factor(bad).unwrap_err();
            assert!(e.contains("--speed 10"), "{bad}: {e}");
        }
    }

    #[test]
    fn modes_carry_the_speed_only_in_realtime() {
        assert_eq!(ModeArg::Lockstep.with_speed(5.0), TimeMode::Lockstep);
        assert_eq!(
            ModeArg::Realtime.with_speed(5.0),
            TimeMode::Realtime { speed: 5.0 }
        );
        assert_eq!(WaitMode::from(WaitArg::Spin), WaitMode::Spin);
    }
}
