//! The rows the plant produces: ground truth of one airframe at one tick joined with the
//! controller's diagnostics from that tick's command. The output layer writes them to
//! telemetry.csv; the fault machinery reads them to judge recovery.
use crate::core::mission::Stage;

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

impl TelemetryRow {
    /// A row of `vehicle` at `t_s` in `stage`, every figure 0, flown by its own controller: the
    /// starting point of rows built by hand (tests, tools) with struct-update syntax.
    pub fn blank(t_s: f64, vehicle: u32, stage: Stage) -> TelemetryRow {
        TelemetryRow {
            t_s,
            vehicle,
            stage,
            x_m: 0.0,
            y_m: 0.0,
            z_m: 0.0,
            heading_rad: 0.0,
            speed_mps: 0.0,
            lat_accel_mps2: 0.0,
            along_accel_mps2: 0.0,
            ref_x_m: 0.0,
            ref_y_m: 0.0,
            vp_x_m: 0.0,
            vp_y_m: 0.0,
            tracking_error_m: 0.0,
            airspeed_mps: 0.0,
            status: Status::Ok,
        }
    }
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
