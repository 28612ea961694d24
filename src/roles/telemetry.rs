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
    /// The commanded lateral acceleration (eq. 12's a, as the vehicle sent it).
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
    /// The lateral acceleration flown over the step from `t_s`: airspeed × turn rate, its mean
    /// over the step (0 for an airframe out of the simulation).
    pub flown_lat_accel_mps2: f64,
}

/// A quantity of a telemetry row that is not a finite number: the simulation diverged.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NonFinite {
    /// The column, as telemetry.csv names it.
    pub quantity: &'static str,
    pub value: f64,
}

/// The numeric columns of a row, in the order [`TelemetryRow::first_non_finite`] reads them.
const NUMERIC_COLUMNS: [&str; 15] = [
    "t_s",
    "x_m",
    "y_m",
    "z_m",
    "heading_rad",
    "speed_mps",
    "lat_accel_mps2",
    "along_accel_mps2",
    "ref_x_m",
    "ref_y_m",
    "vp_x_m",
    "vp_y_m",
    "tracking_error_m",
    "airspeed_mps",
    "flown_lat_accel_mps2",
];

impl TelemetryRow {
    /// The first column of this row that holds NaN or ±∞, if any. Called for every row of every
    /// tick, so the common, finite row is decided by one sum without a branch per column.
    #[inline]
    pub fn first_non_finite(&self) -> Option<NonFinite> {
        // x − x is 0 for every finite x and NaN for ±∞ and NaN, and NaN survives any sum: the
        // probe is 0 exactly when every column is finite (a sum of finite values could overflow
        // to ∞; a sum of zeros cannot). Pairs are summed as a tree so they can share registers.
        #[allow(clippy::eq_op)] // x − x is the point: 0 or NaN, never folded away in IEEE
        let zero_or_nan = |v: f64| v - v;
        let probe = ((zero_or_nan(self.t_s) + zero_or_nan(self.x_m))
            + (zero_or_nan(self.y_m) + zero_or_nan(self.z_m)))
            + ((zero_or_nan(self.heading_rad) + zero_or_nan(self.speed_mps))
                + (zero_or_nan(self.lat_accel_mps2) + zero_or_nan(self.along_accel_mps2)))
            + (((zero_or_nan(self.ref_x_m) + zero_or_nan(self.ref_y_m))
                + (zero_or_nan(self.vp_x_m) + zero_or_nan(self.vp_y_m)))
                + ((zero_or_nan(self.tracking_error_m) + zero_or_nan(self.airspeed_mps))
                    + zero_or_nan(self.flown_lat_accel_mps2)));
        if probe == 0.0 {
            None
        } else {
            self.name_non_finite()
        }
    }

    #[cold]
    #[inline(never)]
    fn name_non_finite(&self) -> Option<NonFinite> {
        let values = [
            self.t_s,
            self.x_m,
            self.y_m,
            self.z_m,
            self.heading_rad,
            self.speed_mps,
            self.lat_accel_mps2,
            self.along_accel_mps2,
            self.ref_x_m,
            self.ref_y_m,
            self.vp_x_m,
            self.vp_y_m,
            self.tracking_error_m,
            self.airspeed_mps,
            self.flown_lat_accel_mps2,
        ];
        NUMERIC_COLUMNS
            .into_iter()
            .zip(values)
            .find(|(_, value)| !value.is_finite())
            .map(|(quantity, value)| NonFinite { quantity, value })
    }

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
            flown_lat_accel_mps2: 0.0,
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

#[cfg(test)]
mod non_finite_tests {
    use super::*;

    #[test]
    fn the_first_non_finite_column_is_named() {
        let row = TelemetryRow::blank(3.0, 1, Stage::Start);
        assert_eq!(row.first_non_finite(), None);
        let huge = TelemetryRow {
            x_m: f64::MAX,
            y_m: f64::MAX,
            ..row
        };
        assert_eq!(huge.first_non_finite(), None, "finite, however large");
        let bad = TelemetryRow {
            vp_y_m: f64::NEG_INFINITY,
            tracking_error_m: f64::NAN,
            ..row
        };
        assert_eq!(
            bad.first_non_finite(),
            Some(NonFinite {
                quantity: "vp_y_m",
                value: f64::NEG_INFINITY
            })
        );
    }

    /// Every column, each non-finite value, among finite neighbours as large as f64 allows
    /// (whose plain sum would overflow): the probe must name exactly that column.
    #[test]
    fn every_column_alone_non_finite_is_found_and_named() {
        let setters: [fn(&mut TelemetryRow) -> &mut f64; 15] = [
            |r| &mut r.t_s,
            |r| &mut r.x_m,
            |r| &mut r.y_m,
            |r| &mut r.z_m,
            |r| &mut r.heading_rad,
            |r| &mut r.speed_mps,
            |r| &mut r.lat_accel_mps2,
            |r| &mut r.along_accel_mps2,
            |r| &mut r.ref_x_m,
            |r| &mut r.ref_y_m,
            |r| &mut r.vp_x_m,
            |r| &mut r.vp_y_m,
            |r| &mut r.tracking_error_m,
            |r| &mut r.airspeed_mps,
            |r| &mut r.flown_lat_accel_mps2,
        ];
        let mut huge = TelemetryRow::blank(0.0, 0, Stage::Start);
        for set in setters {
            *set(&mut huge) = f64::MAX;
        }
        assert_eq!(huge.first_non_finite(), None);
        for (column, set) in setters.iter().enumerate() {
            for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
                let mut row = huge;
                *set(&mut row) = bad;
                let found = row
                    .first_non_finite()
                    .expect("a non-finite column is found");
                assert_eq!(found.quantity, NUMERIC_COLUMNS[column]);
                assert!(
                    found.value.is_nan() == bad.is_nan() && (bad.is_nan() || found.value == bad)
                );
            }
        }
    }
}
