//! What is wrong with a configuration value, phrased for the person who wrote the file.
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

impl Problems {
    pub fn push(&mut self, problem: Problem) {
        self.0.push(problem);
    }

    /// Reports `key` unless `value` is finite and strictly positive.
    pub fn positive(&mut self, key: &str, value: f64) {
        if !(value.is_finite() && value > 0.0) {
            self.push(Problem::error(
                key,
                value,
                "must be a finite number greater than 0",
            ));
        }
    }

    /// Reports `key` unless `value` is finite and ≥ 0.
    pub fn non_negative(&mut self, key: &str, value: f64) {
        if !(value.is_finite() && value >= 0.0) {
            self.push(Problem::error(key, value, "must be a finite number ≥ 0"));
        }
    }

    /// Reports `key` unless `value` is finite.
    pub fn finite(&mut self, key: &str, value: f64) {
        if !value.is_finite() {
            self.push(Problem::error(key, value, "must be a finite number"));
        }
    }

    /// Reports `key` unless `lo ≤ value ≤ hi`.
    pub fn within(&mut self, key: &str, value: f64, lo: f64, hi: f64) {
        if !(value.is_finite() && value >= lo && value <= hi) {
            self.push(Problem::error(
                key,
                value,
                format!("must be between {lo} and {hi}"),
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
