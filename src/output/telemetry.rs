//! telemetry.csv: one row per vehicle per control step, ground truth from the plant joined with
//! the controller's diagnostics from that step's command.
use crate::core::mission::Stage;
use std::io::{self, Write};

pub const TELEMETRY_HEADER: &str =
    "t_s,vehicle,stage,x_m,y_m,z_m,heading_rad,speed_mps,lat_accel_mps2,along_accel_mps2,\
ref_x_m,ref_y_m,vp_x_m,vp_y_m,tracking_error_m,airspeed_mps,status";

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TelemetryRow {
    pub t_s: f64,
    pub vehicle: u32,
    pub stage: Stage,
    pub x_m: f64,
    pub y_m: f64,
    pub z_m: f64,
    pub heading_rad: f64,
    /// Ground speed.
    pub speed_mps: f64,
    pub lat_accel_mps2: f64,
    pub along_accel_mps2: f64,
    pub ref_x_m: f64,
    pub ref_y_m: f64,
    pub vp_x_m: f64,
    pub vp_y_m: f64,
    pub tracking_error_m: f64,
    pub airspeed_mps: f64,
    /// Who flies the airframe: its own controller, the plant's failsafe, or nobody (lost).
    pub status: Status,
}

/// The `status` column: who is flying an airframe.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum Status {
    /// Its own onboard controller (a live vehicle process).
    #[default]
    Ok,
    /// The controller is gone; the plant flies the configured failsafe.
    Failsafe,
    /// The airframe is out of the simulation (failsafe `remove`): its row keeps the last state.
    Lost,
}

impl Status {
    pub fn name(self) -> &'static str {
        match self {
            Status::Ok => "ok",
            Status::Failsafe => "failsafe",
            Status::Lost => "lost",
        }
    }
}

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
        use std::fmt::Write as _;
        self.line.clear();
        let _ = writeln!(
            self.line,
            "{:.3},{},{},{:.3},{:.3},{:.3},{:.6},{:.4},{:.4},{:.4},{:.3},{:.3},{:.3},{:.3},{:.4},{:.4},{}",
            r.t_s,
            r.vehicle,
            r.stage.name(),
            r.x_m,
            r.y_m,
            r.z_m,
            r.heading_rad,
            r.speed_mps,
            r.lat_accel_mps2,
            r.along_accel_mps2,
            r.ref_x_m,
            r.ref_y_m,
            r.vp_x_m,
            r.vp_y_m,
            r.tracking_error_m,
            r.airspeed_mps,
            r.status.name()
        );
        self.out.write_all(self.line.as_bytes())
    }

    /// Pushes buffered rows to the file: after every tick, so that a run killed at any moment
    /// leaves a parseable file up to the last completed tick.
    pub fn flush(&mut self) -> io::Result<()> {
        self.out.flush()
    }
}
