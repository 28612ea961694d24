//! Argument types and value parsers shared by every binary, so that `--speed`, `--mode` and
//! `--wait` read and fail the same way everywhere.
use crate::engine::ipc::WaitMode;
use crate::fleet::processes::TimeMode;

/// A realtime speed factor: a finite number above 0 (2 = twice real time).
pub fn speed_factor(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 => Ok(v),
        _ => Err(format!(
            "`{s}` is not a speed factor: pass a number greater than 0, e.g. --speed 10"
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
        for bad in ["0", "-1", "inf", "NaN", "fast", ""] {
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
