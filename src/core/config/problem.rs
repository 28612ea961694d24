//! What is wrong with a configuration value, phrased for the person who wrote the file.
use super::limits::Limit;
use std::fmt;

/// One invalid value: the dotted key that holds it, the value found, and what is allowed.
/// `line` is filled in when the problem is reported against the source text.
#[derive(Debug, Clone, PartialEq)]
pub struct Problem {
    pub key: String,
    pub value: String,
    pub allowed: String,
    pub line: Option<usize>,
    /// A warning does not stop a run (for example L > 2R on a loiter circle).
    pub warning: bool,
}

impl Problem {
    pub fn error(
        key: impl Into<String>,
        value: impl fmt::Display,
        allowed: impl Into<String>,
    ) -> Self {
        Problem {
            key: key.into(),
            value: value.to_string(),
            allowed: allowed.into(),
            line: None,
            warning: false,
        }
    }

    pub fn warning(
        key: impl Into<String>,
        value: impl fmt::Display,
        allowed: impl Into<String>,
    ) -> Self {
        Problem {
            warning: true,
            ..Problem::error(key, value, allowed)
        }
    }
}

impl Problem {
    /// `FILE:LINE: error: `key` = value: allowed`, the form compilers use, so that terminals
    /// and editors link the message to the line.
    pub fn located(&self, source_name: &str) -> String {
        let kind = if self.warning { "warning" } else { "error" };
        let place = match self.line {
            Some(line) => format!("{source_name}:{line}"),
            None => source_name.to_string(),
        };
        format!(
            "{place}: {kind}: `{}` = {}: {}",
            self.key, self.value, self.allowed
        )
    }
}

impl fmt::Display for Problem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let kind = if self.warning { "warning" } else { "error" };
        match self.line {
            Some(line) => write!(
                f,
                "{kind}: line {line}: `{}` = {}: {}",
                self.key, self.value, self.allowed
            ),
            None => write!(
                f,
                "{kind}: `{}` = {}: {}",
                self.key, self.value, self.allowed
            ),
        }
    }
}

/// Collects problems while a configuration is checked, so that all of them are reported at once.
#[derive(Debug, Default, Clone)]
pub struct Problems(pub Vec<Problem>);

/// A number as a person reads it: 1e-300 and 1e300 in exponent form rather than 300 digits.
pub fn number(value: f64) -> String {
    let magnitude = value.abs();
    if value != 0.0 && value.is_finite() && !(1e-4..1e7).contains(&magnitude) {
        format!("{value:e}")
    } else {
        value.to_string()
    }
}

impl Problems {
    pub fn push(&mut self, problem: Problem) {
        self.0.push(problem);
    }

    /// Reports `key` unless `value` is finite and strictly positive.
    pub fn positive(&mut self, key: &str, value: f64) {
        if !(value.is_finite() && value > 0.0) {
            self.push(Problem::error(
                key,
                number(value),
                "must be a finite number greater than 0",
            ));
        }
    }

    /// Reports `key` unless `value` is finite and ≥ 0.
    pub fn non_negative(&mut self, key: &str, value: f64) {
        if !(value.is_finite() && value >= 0.0) {
            self.push(Problem::error(
                key,
                number(value),
                "must be a finite number ≥ 0",
            ));
        }
    }

    /// Reports `key` unless `value` is finite.
    pub fn finite(&mut self, key: &str, value: f64) {
        if !value.is_finite() {
            self.push(Problem::error(
                key,
                number(value),
                "must be a finite number",
            ));
        }
    }

    /// Reports `key` unless `lo ≤ value ≤ hi`.
    pub fn within(&mut self, key: &str, value: f64, lo: f64, hi: f64) {
        if !(value.is_finite() && value >= lo && value <= hi) {
            self.push(Problem::error(
                key,
                number(value),
                format!("must be between {lo} and {hi}"),
            ));
        }
    }

    /// Reports `key` when the finite `value` exceeds `limit` in magnitude (a non-finite value is
    /// reported by the range checks, once).
    pub fn at_most(&mut self, key: &str, value: f64, limit: Limit) {
        if value.is_finite() && value.abs() > limit.max {
            let (side, max) = if value < 0.0 {
                ("at least", -limit.max)
            } else {
                ("at most", limit.max)
            };
            self.push(Problem::error(
                key,
                number(value),
                format!(
                    "must be {side} {} {} ({}): use a value within ±{}",
                    number(max),
                    limit.unit,
                    limit.reason,
                    number(limit.max)
                ),
            ));
        }
    }

    /// [`Problems::at_most`] for both coordinates of a point.
    pub fn point_within(&mut self, key: &str, point: &[f64; 2], limit: Limit) {
        if point.iter().all(|c| c.is_finite()) && point.iter().any(|c| c.abs() > limit.max) {
            self.push(Problem::error(
                key,
                format!("[{}, {}]", point[0], point[1]),
                format!(
                    "each coordinate must be within ±{} {} ({}): move the point closer to the origin",
                    number(limit.max),
                    limit.unit,
                    limit.reason
                ),
            ));
        }
    }

    pub fn errors(&self) -> impl Iterator<Item = &Problem> {
        self.0.iter().filter(|p| !p.warning)
    }

    pub fn has_errors(&self) -> bool {
        self.errors().next().is_some()
    }
}
