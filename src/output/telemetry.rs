//! telemetry.csv: one row per vehicle per control step, ground truth from the plant joined with
//! the controller's diagnostics from that step's command.
use crate::roles::telemetry::TelemetryRow;
use std::io::{self, Write};

pub const TELEMETRY_HEADER: &str =
    "t_s,vehicle,stage,x_m,y_m,z_m,heading_rad,speed_mps,lat_accel_mps2,along_accel_mps2,\
ref_x_m,ref_y_m,vp_x_m,vp_y_m,tracking_error_m,airspeed_mps,status";

/// Writes rows as CSV with fixed precision, so that two engines that compute the same numbers
/// write the same bytes, and the file stays a reasonable size (mm, µrad, mm/s²).
pub struct TelemetryWriter<W: Write> {
    out: W,
    line: String,
}

impl<W: Write> TelemetryWriter<W> {
    pub fn new(mut out: W) -> io::Result<Self> {
        writeln!(out, "{TELEMETRY_HEADER}")?;
        Ok(TelemetryWriter {
            out,
            line: String::with_capacity(256),
        })
    }

    pub fn write(&mut self, r: &TelemetryRow) -> io::Result<()> {
        self.line.clear();
        use std::fmt::Write as _;
        push_fixed(&mut self.line, r.t_s, 3);
        let _ = write!(self.line, ",{},", r.vehicle);
        self.line.push_str(r.stage.name());
        for (value, decimals) in [
            (r.x_m, 3),
            (r.y_m, 3),
            (r.z_m, 3),
            (r.heading_rad, 6),
            (r.speed_mps, 4),
            (r.lat_accel_mps2, 4),
            (r.along_accel_mps2, 4),
            (r.ref_x_m, 3),
            (r.ref_y_m, 3),
            (r.vp_x_m, 3),
            (r.vp_y_m, 3),
            (r.tracking_error_m, 4),
            (r.airspeed_mps, 4),
        ] {
            self.line.push(',');
            push_fixed(&mut self.line, value, decimals);
        }
        self.line.push(',');
        self.line.push_str(r.status.name());
        self.line.push('\n');
        self.out.write_all(self.line.as_bytes())
    }

    /// Pushes buffered rows to the file: after every tick, so that a run killed at any moment
    /// leaves a parseable file up to the last completed tick.
    pub fn flush(&mut self) -> io::Result<()> {
        self.out.flush()
    }
}

/// Appends `value` rounded to `decimals` places, in the shortest form that reads back as the
/// rounded number (`ryu`). Fixed-precision `format!("{:.3}")` costs several times more, and the
/// plant writes one row per vehicle per tick.
fn push_fixed(out: &mut String, value: f64, decimals: i32) {
    let scale = 10f64.powi(decimals);
    let rounded = (value * scale).round() / scale;
    if !rounded.is_finite() {
        // The contract asks for finite numbers; say plainly when one is not.
        out.push_str(if value.is_nan() {
            "NaN"
        } else if value > 0.0 {
            "inf"
        } else {
            "-inf"
        });
        return;
    }
    // +0.0 for −0.0, so that a sign flip of a vanishing value does not change the bytes.
    let rounded = if rounded == 0.0 { 0.0 } else { rounded };
    out.push_str(ryu::Buffer::new().format_finite(rounded));
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fixed_values_are_rounded_and_read_back() {
        let mut s = String::new();
        for (v, d) in [
            (1062.00049, 3),
            (-0.00001, 3),
            (1.234_567_89, 6),
            (30.0, 4),
            (-12.34567, 4),
            (1e-6, 6),
        ] {
            s.clear();
            push_fixed(&mut s, v, d);
            let back: f64 = s.parse().unwrap();
            let expected = (v * 10f64.powi(d)).round() / 10f64.powi(d);
            assert_eq!(
                back,
                if expected == 0.0 { 0.0 } else { expected },
                "{v} at {d} decimals wrote {s}"
            );
            assert!(!s.starts_with("-0"), "{s}");
        }
    }
}
