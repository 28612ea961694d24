//! The plant's physics: a constant-altitude 3-DOF fixed wing, advanced one control step at a time
//! with the vehicle's command held over the step.
//!
//! Two fidelities:
//! - `ideal` (the paper): per control step the heading turns by φ = atan(ΔT·a/V) (eq. 12), with no
//!   roll lag and no bank limit.
//! - `realistic`: coordinated turn ψ̇ = g·tan(bank)/V, commanded bank atan(a/g) clamped to the bank
//!   limit and reached through a first-order roll lag, integrated in `substeps` substeps.
//!
//! Both integrate position as exact constant-turn-rate arcs, not forward Euler: at ΔT = 1 s Euler
//! overshoots a 30 m guidance step by ≈ 7.7 m and diverges at 2 s (docs/decisions.md §3), while exact arcs stay
//! near the linear theory. Within an arc the airspeed may change linearly (along-track
//! acceleration); the arc is then integrated in closed form, ∫(V0 + at)·e^{i(ψ0 + ωt)} dt, so the
//! speed change is exact too. When the airspeed reaches a limit inside an arc, the arc is split at
//! that instant.
//!
//! Both models add the wind (constant + turbulence) to the air velocity: the position integrates
//! the ground velocity. The wind is held over each arc at its value at the arc's start (ideal: one
//! arc per control step; realistic: one per substep). Power follows Zeng & Zhang with the
//! air-relative velocity and acceleration, since drag depends on the airflow; with no wind it is the
//! paper's ground-frame formula.
use serde::{Deserialize, Serialize};
use std::sync::Arc;

use crate::core::config::{Problem, Problems};
use crate::core::energy::{segment_energy_j, EnergyParams, STANDARD_GRAVITY_MPS2};
use crate::core::geometry::{unit, vec2, wrap_pi, Vec2};
use crate::core::series::Series;
use crate::core::wind::{WindField, WindParams};

/// Kinematic state of one vehicle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AirframeState {
    /// Position in the local frame (x east, y north), m.
    pub position: Vec2,
    /// Altitude, m; constant in flight (dz = 0, the paper's assumption).
    pub altitude_m: f64,
    /// Air heading (direction of the air velocity), counter-clockwise from +x, rad, in (−π, π].
    pub heading_rad: f64,
    /// Airspeed, m/s.
    pub airspeed_mps: f64,
    /// Bank angle, rad, positive in a left (counter-clockwise) turn. The ideal model has no roll
    /// dynamics and leaves it as it started; the coordinated-turn bank of its last step is
    /// [`Airframe::coordinated_bank_rad`].
    pub bank_rad: f64,
    /// Ground velocity = air velocity + wind, m/s.
    pub ground_velocity: Vec2,
}

impl AirframeState {
    /// Wings-level state in still air: zero bank, ground velocity = air velocity.
    pub fn level(position: Vec2, altitude_m: f64, heading_rad: f64, airspeed_mps: f64) -> Self {
        AirframeState {
            position,
            altitude_m,
            heading_rad: wrap_pi(heading_rad),
            airspeed_mps,
            bank_rad: 0.0,
            ground_velocity: airspeed_mps * unit(heading_rad),
        }
    }

    /// Air velocity: airspeed along the air heading.
    pub fn air_velocity(&self) -> Vec2 {
        self.airspeed_mps * unit(self.heading_rad)
    }
}

/// The vehicle's command, held over one control step.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Actuation {
    /// Commanded lateral (centripetal) acceleration, m/s²; positive turns left (counter-clockwise).
    pub lat_accel_mps2: f64,
    /// Commanded along-track acceleration, m/s²; positive speeds up.
    pub along_accel_mps2: f64,
}

/// Which equations of motion the plant uses.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default, schemars::JsonSchema,
)]
#[serde(rename_all = "lowercase")]
pub enum FidelityModel {
    /// The paper's kinematics: heading += atan(ΔT·a/V) per step, no lag, no bank limit.
    #[default]
    Ideal,
    /// Coordinated turn with bank limit and first-order roll lag, in substeps.
    Realistic,
}

/// The most integration substeps per control step (the realistic model).
pub const MAX_SUBSTEPS: u32 = 1000;

/// Airframe configuration (`[airframe]` in the scenario file).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct AirframeParams {
    /// `"ideal"` (default) or `"realistic"`.
    pub model: FidelityModel,
    /// Lowest airspeed, m/s (default 18).
    pub min_airspeed_mps: f64,
    /// Highest airspeed, m/s (default 42).
    pub max_airspeed_mps: f64,
    /// Limit on |along-track acceleration|, m/s² (default 3).
    pub max_along_accel_mps2: f64,
    /// Bank limit, degrees (default 45); realistic model only.
    pub bank_limit_deg: f64,
    /// Roll time constant τ, s (default 0.5; 0 = instant roll); realistic model only.
    pub roll_time_constant_s: f64,
    /// Substeps per control step (default 10); realistic model only.
    pub substeps: u32,
    /// Wind (both models).
    pub wind: WindParams,
}

impl Default for AirframeParams {
    fn default() -> Self {
        AirframeParams {
            model: FidelityModel::Ideal,
            min_airspeed_mps: 18.0,
            max_airspeed_mps: 42.0,
            max_along_accel_mps2: 3.0,
            bank_limit_deg: 45.0,
            roll_time_constant_s: 0.5,
            substeps: 10,
            wind: WindParams::default(),
        }
    }
}

impl AirframeParams {
    /// Pushes one problem per bad value, with dotted keys under `key`.
    pub fn check(&self, key: &str, problems: &mut Problems) {
        use crate::core::config::limits::{ACCELERATION, SPEED, TIME};
        problems.positive(&format!("{key}.min_airspeed_mps"), self.min_airspeed_mps);
        problems.positive(&format!("{key}.max_airspeed_mps"), self.max_airspeed_mps);
        problems.at_most(
            &format!("{key}.max_airspeed_mps"),
            self.max_airspeed_mps,
            SPEED,
        );
        problems.at_most(
            &format!("{key}.max_along_accel_mps2"),
            self.max_along_accel_mps2,
            ACCELERATION,
        );
        problems.at_most(
            &format!("{key}.roll_time_constant_s"),
            self.roll_time_constant_s,
            TIME,
        );
        if self.min_airspeed_mps.is_finite()
            && self.max_airspeed_mps.is_finite()
            && self.max_airspeed_mps < self.min_airspeed_mps
        {
            problems.push(Problem::error(
                format!("{key}.max_airspeed_mps"),
                self.max_airspeed_mps,
                format!("must be ≥ min_airspeed_mps ({})", self.min_airspeed_mps),
            ));
        }
        problems.non_negative(
            &format!("{key}.max_along_accel_mps2"),
            self.max_along_accel_mps2,
        );
        if !(self.bank_limit_deg > 0.0 && self.bank_limit_deg < 90.0) {
            problems.push(Problem::error(
                format!("{key}.bank_limit_deg"),
                self.bank_limit_deg,
                "must be greater than 0 and less than 90 (degrees)",
            ));
        }
        problems.non_negative(
            &format!("{key}.roll_time_constant_s"),
            self.roll_time_constant_s,
        );
        if !(1..=MAX_SUBSTEPS).contains(&self.substeps) {
            problems.push(Problem::error(
                format!("{key}.substeps"),
                self.substeps,
                format!("must be between 1 and {MAX_SUBSTEPS} (each substep costs every vehicle every tick)"),
            ));
        }
        self.wind.check(&format!("{key}.wind"), problems);
    }

    fn bank_limit_rad(&self) -> f64 {
        self.bank_limit_deg.to_radians()
    }
}

/// The length of a control step: positive and finite. Checked once where it is made (a plant
/// steps thousands of airframes with the same one every tick).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepLength(f64);

impl StepLength {
    /// None unless 0 < `dt_s` < ∞.
    pub fn new(dt_s: f64) -> Option<Self> {
        // Two comparisons: `dt_s.is_finite()` compiled to integer tests on the bits.
        (dt_s > 0.0 && dt_s < f64::INFINITY).then_some(StepLength(dt_s))
    }

    pub fn seconds(self) -> f64 {
        self.0
    }
}

/// What one control step did.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StepReport {
    /// Ground path length flown in the step, m.
    pub distance_m: f64,
    /// Zeng–Zhang propulsion power integrated over the step, J.
    pub energy_j: f64,
    /// The command after limits. `lat_accel_mps2`: ideal, the command itself (no limit);
    /// realistic, g·tan(bank command after the bank limit), the value the roll loop steers to.
    /// `along_accel_mps2`: the mean along-track acceleration achieved, (V_end − V_start)/ΔT,
    /// which includes both the acceleration and the airspeed limits.
    pub applied: Actuation,
    /// The lateral acceleration flown, m/s²: airspeed × turn rate, averaged over the step
    /// (positive turns left). Below the command at coarse steps: eq. 12 turns the heading by
    /// atan(ΔT·a/V), not ΔT·a/V (≈ 3 % less on a 100 m circle at 30 m/s and ΔT = 1 s).
    pub flown_lat_accel_mps2: f64,
}

/// What airframes of one type share: parameters and energy coefficients.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Model {
    params: AirframeParams,
    energy: EnergyParams,
}

/// One simulated airframe: parameters, state and its own wind generator.
#[derive(Debug, Clone)]
pub struct Airframe {
    /// Shared by the airframes made with [`Airframe::new_like`]: a fleet of thousands then
    /// streams only the states through the caches each tick, not thousands of copies of
    /// the same ≈ 110 bytes.
    model: Arc<Model>,
    state: AirframeState,
    /// unit(state.heading_rad) (to rounding: the ideal model carries it by exact rotations)
    /// while the heading has not moved since it was taken: a step needs it at its end (the air
    /// velocity) and the next step at its start (the arc). None while a step is under way.
    heading_unit: Option<Vec2>,
    /// Ideal model: the turn rate of the last step, rad/s (its coordinated bank is derived on
    /// request, not every step: nothing in a run reads it).
    ideal_turn_rate_rps: f64,
    wind: WindField,
}

impl Airframe {
    /// Creates the airframe. The initial airspeed is clamped into the airspeed limits and, in the
    /// realistic model, the bank into the bank limit; the initial heading is wrapped to (−π, π];
    /// `initial.ground_velocity` is recomputed from the air velocity and the wind. `seed` seeds the
    /// turbulence. Energy uses the default Zeng–Zhang coefficients (see [`Airframe::with_energy`]).
    pub fn new(params: &AirframeParams, initial: AirframeState, seed: u64) -> Self {
        let model = Model {
            params: *params,
            energy: EnergyParams::default(),
        };
        Airframe::with_model(Arc::new(model), initial, seed)
    }

    /// Another airframe of this one's type (its parameters and energy coefficients, shared),
    /// starting at `initial` with turbulence seed `seed`, as [`Airframe::new`] makes it.
    pub fn new_like(&self, initial: AirframeState, seed: u64) -> Self {
        Airframe::with_model(self.model.clone(), initial, seed)
    }

    fn with_model(model: Arc<Model>, initial: AirframeState, seed: u64) -> Self {
        let params = &model.params;
        let wind = WindField::new(&params.wind, seed);
        let mut state = initial;
        state.airspeed_mps = state
            .airspeed_mps
            .max(params.min_airspeed_mps)
            .min(params.max_airspeed_mps);
        state.heading_rad = wrap_pi(state.heading_rad);
        if params.model == FidelityModel::Realistic {
            let limit = params.bank_limit_rad();
            state.bank_rad = finite_or_zero(state.bank_rad).max(-limit).min(limit);
        }
        let heading_unit = unit(state.heading_rad);
        state.ground_velocity = state.airspeed_mps * heading_unit + wind.current(state.heading_rad);
        Airframe {
            model,
            state,
            heading_unit: Some(heading_unit),
            ideal_turn_rate_rps: 0.0,
            wind,
        }
    }

    /// Replaces the energy-model coefficients used by [`Airframe::step`].
    pub fn with_energy(mut self, energy: EnergyParams) -> Self {
        Arc::make_mut(&mut self.model).energy = energy;
        self
    }

    /// Current state.
    pub fn state(&self) -> &AirframeState {
        &self.state
    }

    /// The bank of a coordinated turn at the current turn: the realistic model's bank state;
    /// in the ideal model atan(V·ψ̇/g) of the last step's turn rate (0 before the first).
    pub fn coordinated_bank_rad(&self) -> f64 {
        match self.model.params.model {
            FidelityModel::Ideal => {
                (self.state.airspeed_mps * self.ideal_turn_rate_rps / STANDARD_GRAVITY_MPS2).atan()
            }
            FidelityModel::Realistic => self.state.bank_rad,
        }
    }

    /// Parameters in use.
    pub fn params(&self) -> &AirframeParams {
        &self.model.params
    }

    /// Advances one control step of `dt_s` seconds with `command` held constant. Non-finite
    /// command components count as 0. A non-positive or non-finite `dt_s` changes nothing and
    /// reports zeros.
    pub fn step(&mut self, command: Actuation, dt_s: f64) -> StepReport {
        match StepLength::new(dt_s) {
            Some(dt) => self.step_by(command, dt),
            None => StepReport::default(),
        }
    }

    /// [`Airframe::step`] for a step length checked beforehand.
    #[inline(always)]
    pub fn step_by(&mut self, command: Actuation, dt: StepLength) -> StepReport {
        let dt_s = dt.seconds();
        let lat = finite_or_zero(command.lat_accel_mps2);
        let max_along = self.model.params.max_along_accel_mps2;
        let along = finite_or_zero(command.along_accel_mps2)
            .max(-max_along)
            .min(max_along);
        let start_speed = self.state.airspeed_mps;
        let start_unit = self.heading_unit;
        let mut report = StepReport::default();
        let (applied_lat, heading_unit) = match self.model.params.model {
            FidelityModel::Ideal => {
                let tan_turn = self.step_ideal(lat, along, dt_s, &mut report);
                // The heading turned by φ = atan(t): (cos φ, sin φ) = (1, t)/√(1 + t²), so
                // rotating the unit vector the step started with costs a square root and a
                // division instead of a sin_cos (whose glibc version also saves and restores
                // the rounding mode). It differs from unit(heading) by rounding only.
                let rotated = start_unit.map(|u| {
                    let cos_turn = 1.0 / (1.0 + tan_turn * tan_turn).sqrt();
                    let sin_turn = tan_turn * cos_turn;
                    vec2(
                        u.x * cos_turn - u.y * sin_turn,
                        u.x * sin_turn + u.y * cos_turn,
                    )
                });
                (lat, rotated)
            }
            FidelityModel::Realistic => {
                let applied = self.step_realistic(lat, along, dt_s, &mut report);
                (applied, None)
            }
        };
        self.state.heading_rad = wrap_pi(self.state.heading_rad);
        let heading_unit = heading_unit.unwrap_or_else(|| unit(self.state.heading_rad));
        self.heading_unit = Some(heading_unit);
        self.state.ground_velocity =
            self.state.airspeed_mps * heading_unit + self.wind.current(self.state.heading_rad);
        report.applied = Actuation {
            lat_accel_mps2: applied_lat,
            along_accel_mps2: (self.state.airspeed_mps - start_speed) / dt_s,
        };
        // `fly` summed ∫ airspeed·turn rate dt over the arcs; the mean over the step:
        report.flown_lat_accel_mps2 /= dt_s;
        report
    }

    /// Returns tan φ of the step's heading change φ.
    fn step_ideal(&mut self, lat: f64, along: f64, dt_s: f64, report: &mut StepReport) -> f64 {
        let speed = self.state.airspeed_mps;
        // Eq. 12: the heading change over the step; the arc turns at the constant rate φ/ΔT.
        let tan_turn = dt_s * lat / speed;
        let turn = atan_of_turn(tan_turn);
        let turn_rate = turn / dt_s;
        let heading = self.state.heading_rad;
        let mean_speed = self.fly(along, Turning { turn_rate, turn }, dt_s, report);
        // Set the heading from φ directly so that the increment is exactly eq. 12's.
        self.state.heading_rad = heading + turn;
        self.ideal_turn_rate_rps = turn_rate;
        self.wind.advance(dt_s, mean_speed);
        tan_turn
    }

    /// Returns the lateral acceleration the roll loop steers to (after the bank limit).
    /// Not inlined: the ideal model's step, which fleets fly, then keeps a small stack frame.
    #[inline(never)]
    fn step_realistic(&mut self, lat: f64, along: f64, dt_s: f64, report: &mut StepReport) -> f64 {
        let g = STANDARD_GRAVITY_MPS2;
        let limit = self.model.params.bank_limit_rad();
        let bank_command = (lat / g).atan().max(-limit).min(limit);
        let substeps = self.model.params.substeps.max(1);
        let h = dt_s / f64::from(substeps);
        let tau = self.model.params.roll_time_constant_s;
        // Exact solution of τ·ḃ = b_c − b over h: b(h) = b_c + (b0 − b_c)·e^{−h/τ}, and its mean
        // over the substep b_c + (b0 − b_c)·(τ/h)(1 − e^{−h/τ}).
        let (decay, mean_weight) = if tau > 0.0 {
            let one_minus_decay = -(-h / tau).exp_m1();
            (1.0 - one_minus_decay, tau / h * one_minus_decay)
        } else {
            (0.0, 0.0)
        };
        for _ in 0..substeps {
            let bank0 = self.state.bank_rad;
            let mean_bank = bank_command + (bank0 - bank_command) * mean_weight;
            // The substep's turn rate: the coordinated-turn rate at the mean bank and mean airspeed
            // of the substep, held constant over its arc.
            let mean_speed = mean_speed_over(self.state.airspeed_mps, along, h, &self.model.params);
            let turn_rate = g * mean_bank.tan() / mean_speed;
            let turning = Turning {
                turn_rate,
                turn: turn_rate * h,
            };
            self.fly(along, turning, h, report);
            self.state.bank_rad = bank_command + (bank0 - bank_command) * decay;
            self.wind.advance(h, mean_speed);
        }
        g * bank_command.tan()
    }

    /// Flies `duration` with along-track acceleration `along` (cut off at the airspeed limits) and
    /// constant turn rate, in the wind held at its current value: updates position, heading and
    /// airspeed, adds distance and energy to `report`, and returns the mean airspeed.
    #[inline(always)]
    fn fly(&mut self, along: f64, turning: Turning, duration: f64, report: &mut StepReport) -> f64 {
        let Turning { turn_rate, turn } = turning;
        let wind = self.wind.current(self.state.heading_rad);
        let speed0 = self.state.airspeed_mps;
        let params = &self.model.params;
        // Almost every step stays within the airspeed limits: one segment, flown directly
        // (the splitting iterator cost a twentieth of a step).
        let air_path = match speed_limit_reached(speed0, along, duration, params) {
            None => {
                let whole = Segment {
                    speed0,
                    accel: along,
                    duration,
                };
                // 0 + …: the loop's sum below, to the sign of a zero.
                0.0 + self.fly_segment(whole, turn, turn_rate, wind, report)
            }
            Some(limit) => {
                let mut air_path = 0.0;
                for segment in split_at_speed_limit(speed0, along, duration, limit)
                    .into_iter()
                    .flatten()
                {
                    // A step split at a speed limit turns by the rate times each part's duration.
                    let theta = if segment.duration == duration {
                        turn
                    } else {
                        turn_rate * segment.duration
                    };
                    air_path += self.fly_segment(segment, theta, turn_rate, wind, report);
                }
                air_path
            }
        };
        // ∫ V·ω dt over this arc (one turn rate): divided by the step length in `step_by`.
        report.flown_lat_accel_mps2 += turn_rate * air_path;
        air_path / duration
    }

    /// Flies one segment of constant acceleration turning by `theta` at `turn_rate`, in the
    /// wind `wind`; returns the air path flown.
    #[inline(always)]
    fn fly_segment(
        &mut self,
        segment: Segment,
        theta: f64,
        turn_rate: f64,
        wind: Vec2,
        report: &mut StepReport,
    ) -> f64 {
        let Segment {
            speed0,
            accel,
            duration,
        } = segment;
        let speed1 = speed0 + accel * duration;
        let heading = self.state.heading_rad;
        // Taken: the heading moves below.
        let heading_unit = self.heading_unit.take().unwrap_or_else(|| unit(heading));
        self.state.position +=
            arc_displacement_from(heading_unit, speed0, accel, theta, duration) + wind * duration;
        report.distance_m += ground_path_length(heading, speed0, accel, turn_rate, duration, wind);
        report.energy_j +=
            segment_energy_j(&self.model.energy, speed0, speed1, turn_rate, duration);
        self.state.heading_rad = heading + theta;
        self.state.airspeed_mps = speed1;
        0.5 * (speed0 + speed1) * duration
    }
}

/// How a stretch of flight turns: the rate, and the angle turned over the whole stretch (the
/// ideal model's eq. 12 angle itself: rate × duration would round it, and cost a division on
/// the path every step waits on).
#[derive(Debug, Clone, Copy)]
struct Turning {
    turn_rate: f64,
    turn: f64,
}

fn finite_or_zero(x: f64) -> f64 {
    if x.is_finite() {
        x
    } else {
        0.0
    }
}

/// A stretch of flight with constant along-track acceleration.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Segment {
    speed0: f64,
    accel: f64,
    duration: f64,
}

/// Splits `duration` at the instant the airspeed reaches a limit: accelerate up to the limit,
/// then hold it. Zero-length segments are dropped. (Not a Vec: this runs in every airframe
/// step, and a heap allocation would cost as much as the step's arithmetic.)
fn speed_segments(
    speed0: f64,
    accel: f64,
    duration: f64,
    params: &AirframeParams,
) -> impl Iterator<Item = Segment> {
    let segments = match speed_limit_reached(speed0, accel, duration, params) {
        None => [
            Some(Segment {
                speed0,
                accel,
                duration,
            }),
            None,
        ],
        Some(limit) => split_at_speed_limit(speed0, accel, duration, limit),
    };
    segments.into_iter().flatten()
}

/// [`speed_segments`] when the airspeed reaches `limit` within `duration`.
fn split_at_speed_limit(
    speed0: f64,
    accel: f64,
    duration: f64,
    limit: f64,
) -> [Option<Segment>; 2] {
    let reach = ((limit - speed0) / accel).max(0.0).min(duration);
    [
        Some(Segment {
            speed0,
            accel,
            duration: reach,
        })
        .filter(|s| s.duration > 0.0),
        Some(Segment {
            speed0: limit,
            accel: 0.0,
            duration: duration - reach,
        })
        .filter(|s| s.duration > 0.0),
    ]
}

/// The airspeed limit that accelerating at `accel` from `speed0` reaches within `duration`.
fn speed_limit_reached(
    speed0: f64,
    accel: f64,
    duration: f64,
    params: &AirframeParams,
) -> Option<f64> {
    let (min, max) = (params.min_airspeed_mps, params.max_airspeed_mps);
    let end = speed0 + accel * duration;
    if accel > 0.0 && end > max {
        Some(max)
    } else if accel < 0.0 && end < min {
        Some(min)
    } else {
        None
    }
}

/// Mean airspeed over `duration` starting at `speed0` with along-track acceleration `accel`.
fn mean_speed_over(speed0: f64, accel: f64, duration: f64, params: &AirframeParams) -> f64 {
    let path: f64 = speed_segments(speed0, accel, duration, params)
        .map(|s| (s.speed0 + 0.5 * s.accel * s.duration) * s.duration)
        .sum();
    path / duration
}

/// Air-frame displacement of flying `duration` from heading `heading` at speed V(t) = speed0 +
/// accel·t while turning at `turn_rate`: ∫ V(t)·(cos, sin)(heading + ωt) dt, in closed form.
pub fn arc_displacement(
    heading: f64,
    speed0: f64,
    accel: f64,
    turn_rate: f64,
    duration: f64,
) -> Vec2 {
    arc_displacement_from(unit(heading), speed0, accel, turn_rate * duration, duration)
}

/// [`arc_displacement`] with the initial heading given as its unit vector (cos, sin) and the
/// turn as the angle θ turned over `duration`.
#[inline(always)]
fn arc_displacement_from(
    heading_unit: Vec2,
    speed0: f64,
    accel: f64,
    theta: f64,
    duration: f64,
) -> Vec2 {
    // In the frame of the initial heading: x along it, y to its left.
    let (along, left) = if accel == 0.0 {
        // Constant speed (cruise, most of a flight): the second moments would be multiplied
        // by zero, so half the series is skipped.
        let (c0, s0) = arc_first_moments(theta);
        (speed0 * duration * c0, speed0 * duration * s0)
    } else {
        let ((c0, s0), (c1, s1)) = arc_moments(theta);
        (
            speed0 * duration * c0 + accel * duration * duration * c1,
            speed0 * duration * s0 + accel * duration * duration * s1,
        )
    };
    let (cos_h, sin_h) = (heading_unit.x, heading_unit.y);
    vec2(along * cos_h - left * sin_h, along * sin_h + left * cos_h)
}

/// Below this |θ| the moments use their Taylor series, above it their closed forms. The closed
/// forms lose digits to cancellation (≈ 1e-16/θ² relative: 2e-15 at the switch, 1e-12 at
/// θ = 0.01); the series to θ¹² is exact to rounding (first omitted term ≈ θ¹⁴/14! ≤ 1e-18
/// here) and, without a sin_cos and four divisions, cheaper. At 10 Hz a vehicle turns well
/// under 0.25 rad per step, so the closed forms are the rare case.
const SERIES_BELOW: f64 = 0.25;

/// Taylor coefficients in θ² (k = 0..6) of the four moments: sin θ/θ = Σ (−1)ᵏθ²ᵏ/(2k+1)!,
/// (1 − cos θ)/θ = θ·Σ (−1)ᵏθ²ᵏ/(2k+2)!, ∫u cos θu = Σ (−1)ᵏθ²ᵏ/((2k)!(2k+2)) and
/// ∫u sin θu = θ·Σ (−1)ᵏθ²ᵏ/((2k+1)!(2k+3)); each the correctly rounded f64 of the fraction.
const MOMENT_SERIES: [Series; 4] = [
    Series::new([
        1.0,
        -0.16666666666666666,
        0.008333333333333333,
        -0.0001984126984126984,
        2.7557319223985893e-06,
        -2.505210838544172e-08,
        1.6059043836821613e-10,
    ]),
    Series::new([
        0.5,
        -0.041666666666666664,
        0.001388888888888889,
        -2.48015873015873e-05,
        2.755731922398589e-07,
        -2.08767569878681e-09,
        1.1470745597729725e-11,
    ]),
    Series::new([
        0.5,
        -0.125,
        0.006944444444444444,
        -0.00017361111111111112,
        2.48015873015873e-06,
        -2.296443268665491e-08,
        1.4911969277048643e-10,
    ]),
    Series::new([
        0.3333333333333333,
        -0.03333333333333333,
        0.0011904761904761906,
        -2.2045855379188714e-05,
        2.505210838544172e-07,
        -1.9270852604185937e-09,
        1.0706029224547743e-11,
    ]),
];

/// The arc's moments: ∫₀¹ (cos θu, sin θu) du = (sin θ/θ, (1 − cos θ)/θ) and
/// ∫₀¹ u·(cos θu, sin θu) du = ((θ sin θ + cos θ − 1)/θ², (sin θ − θ cos θ)/θ²).
#[inline(always)]
fn arc_moments(theta: f64) -> ((f64, f64), (f64, f64)) {
    let t2 = theta * theta;
    if theta.abs() < SERIES_BELOW {
        let [c0, s0, c1, s1] = &MOMENT_SERIES;
        return (
            (c0.at(t2), theta * s0.at(t2)),
            (c1.at(t2), theta * s1.at(t2)),
        );
    }
    let (s, c) = theta.sin_cos();
    (
        (s / theta, (1.0 - c) / theta),
        ((theta * s + c - 1.0) / t2, (s - theta * c) / t2),
    )
}

/// The first moments of [`arc_moments`] alone, with the same digits.
fn arc_first_moments(theta: f64) -> (f64, f64) {
    if theta.abs() < SERIES_BELOW {
        let [c0, s0, _, _] = &MOMENT_SERIES;
        return (c0.at(theta * theta), theta * s0.at(theta * theta));
    }
    let (s, c) = theta.sin_cos();
    (s / theta, (1.0 - c) / theta)
}

/// Below this |t| [`atan_of_turn`] sums the series (at 10 Hz a step's turn is a few
/// hundredths of a radian; at the paper's 1 s steps it is above it and libm answers).
const ATAN_SERIES_BELOW: f64 = 0.0625;

/// atan t = t + t³·Σ (−1)ᵏt²⁽ᵏ⁻¹⁾/(2k + 1), k = 1..7, each coefficient the correctly rounded
/// f64 of the fraction; for |t| < 1/16 the first omitted term is below t¹⁷/17 < 4e-21·|t|.
/// The sum's rounding errors are scaled by t²/3 < 1.3e-3 before t is added: within an ulp.
const ATAN_SERIES: Series = Series::new([
    -0.3333333333333333,
    0.2,
    -0.14285714285714285,
    0.1111111111111111,
    -0.09090909090909091,
    0.07692307692307693,
    -0.06666666666666667,
]);

/// atan of a step's turn tangent (eq. 12). Every airframe step waits on it, and a call to libm
/// costs several times the series, besides making the caller spill its registers around it.
fn atan_of_turn(t: f64) -> f64 {
    // Zero goes to libm too, which keeps its sign (the series would give +0 for −0).
    if t.abs() < ATAN_SERIES_BELOW && t != 0.0 {
        let t2 = t * t;
        t + t * t2 * ATAN_SERIES.at(t2)
    } else {
        t.atan()
    }
}

/// Nodes and weights of 5-point Gauss–Legendre quadrature on [−1, 1].
const GAUSS_LEGENDRE_5: [(f64, f64); 5] = [
    (0.0, 0.568_888_888_888_888_9),
    (-0.538_469_310_105_683_1, 0.478_628_670_499_366_5),
    (0.538_469_310_105_683_1, 0.478_628_670_499_366_5),
    (-0.906_179_845_938_664, 0.236_926_885_056_189_1),
    (0.906_179_845_938_664, 0.236_926_885_056_189_1),
];

/// ∫‖V(t)·unit(heading + ωt) + wind‖ dt over the segment. In still air the integrand is the linear
/// V(t), integrated exactly; with wind it is smooth and 5-point Gauss–Legendre is accurate to
/// rounding at control-step lengths. Inlined, so that still air (the common case) is answered
/// in the caller without a call.
#[inline(always)]
fn ground_path_length(
    heading: f64,
    speed0: f64,
    accel: f64,
    turn_rate: f64,
    duration: f64,
    wind: Vec2,
) -> f64 {
    if wind == Vec2::zeros() {
        (speed0 + 0.5 * accel * duration) * duration
    } else {
        let segment = Segment {
            speed0,
            accel,
            duration,
        };
        windy_ground_path_length(heading, segment, turn_rate, wind)
    }
}

/// [`ground_path_length`] in wind, by quadrature. Not inlined: an airframe step in still air
/// then carries none of the five sin_cos and their registers.
#[inline(never)]
fn windy_ground_path_length(heading: f64, segment: Segment, turn_rate: f64, wind: Vec2) -> f64 {
    let Segment {
        speed0,
        accel,
        duration,
    } = segment;
    let half = 0.5 * duration;
    GAUSS_LEGENDRE_5
        .iter()
        .map(|&(node, weight)| {
            let t = half * (1.0 + node);
            weight * ((speed0 + accel * t) * unit(heading + turn_rate * t) + wind).norm()
        })
        .sum::<f64>()
        * half
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn at_ten_hertz_the_series_skip_their_tails_with_the_same_bits() {
        // A 10 Hz step at 30 m/s on a circle of `radius` turns by θ = 0.1·30/R, and the tangent
        // of eq. 12 is the same ΔT·a/V.
        for radius in [100.0, 200.0, 280.0, 290.0, 400.0, 1000.0, 1e4] {
            let theta: f64 = 0.1 * 30.0 / radius;
            let x = theta * theta;
            for series in &MOMENT_SERIES {
                assert!(series.skips_tail_at(x), "R = {radius}");
                assert_eq!(series.at(x).to_bits(), series.full_at(x).to_bits());
            }
            assert_eq!(
                ATAN_SERIES.skips_tail_at(x),
                radius >= 290.0,
                "R = {radius}"
            );
            assert_eq!(
                ATAN_SERIES.at(x).to_bits(),
                ATAN_SERIES.full_at(x).to_bits()
            );
        }
    }

    #[test]
    fn a_step_length_is_positive_and_finite_and_any_other_changes_nothing() {
        let command = Actuation {
            lat_accel_mps2: 2.0,
            along_accel_mps2: 1.0,
        };
        let start = AirframeState::level(vec2(1.0, 2.0), 50.0, 0.3, 30.0);
        for bad in [0.0, -0.0, -0.1, f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            assert_eq!(StepLength::new(bad), None, "{bad}");
            let mut frame = Airframe::new(&AirframeParams::default(), start, 1);
            let before = *frame.state();
            assert_eq!(frame.step(command, bad), StepReport::default(), "{bad}");
            assert_eq!(*frame.state(), before, "{bad}");
        }
        for good in [5e-324, f64::MIN_POSITIVE, 0.1, f64::MAX] {
            assert_eq!(StepLength::new(good).map(StepLength::seconds), Some(good));
        }
    }

    /// Composite Simpson integration of V(t)·unit(heading + ωt): the brute-force oracle.
    fn simpson_displacement(heading: f64, v0: f64, a: f64, w: f64, duration: f64) -> Vec2 {
        let n = 2000;
        let h = duration / n as f64;
        let f = |t: f64| (v0 + a * t) * unit(heading + w * t);
        let mut sum = f(0.0) + f(duration);
        for k in 1..n {
            sum += f(k as f64 * h) * if k % 2 == 1 { 4.0 } else { 2.0 };
        }
        sum * h / 3.0
    }

    #[test]
    fn the_turn_series_is_libm_atan_within_an_ulp_and_libm_above_it() {
        // 200,001 tangents spread over the series' range, its edge, and beyond.
        let n = 100_000;
        let mut differing = 0;
        for k in -n..=n {
            let t = ATAN_SERIES_BELOW * f64::from(k) / f64::from(n);
            let (ours, libm) = (atan_of_turn(t), t.atan());
            let ulp = f64::EPSILON * libm.abs();
            assert!(
                (ours - libm).abs() <= ulp,
                "t = {t:e}: {ours:e} vs {libm:e}"
            );
            differing += usize::from(ours != libm);
        }
        assert!(
            differing < 20_000,
            "{differing} of 200001 differ in the last bit"
        );
        for t in [0.0625, -0.0625, 0.07, 1.0, -3.0, 1e300, f64::INFINITY] {
            assert_eq!(atan_of_turn(t), t.atan(), "t = {t}");
        }
        assert!(atan_of_turn(f64::NAN).is_nan());
        assert_eq!(atan_of_turn(-0.0).to_bits(), (-0.0_f64).to_bits());
    }

    proptest! {
        #[test]
        fn closed_form_arc_matches_quadrature(
            heading in -3.2..3.2_f64, v0 in 15.0..45.0_f64, a in -3.0..3.0_f64,
            w in -1.5..1.5_f64, duration in 0.001..2.0_f64
        ) {
            let closed = arc_displacement(heading, v0, a, w, duration);
            let numeric = simpson_displacement(heading, v0, a, w, duration);
            prop_assert!((closed - numeric).norm() < 1e-9, "{:?} vs {:?}", closed, numeric);
        }

        #[test]
        fn constant_speed_arcs_equal_the_general_formula_bit_for_bit(
            heading in -3.2..3.2_f64, v0 in 15.0..45.0_f64,
            w in prop_oneof![-0.1..0.1_f64, -3.0..3.0_f64, Just(0.0)], duration in 0.001..2.0_f64
        ) {
            let theta = w * duration;
            let ((c0, s0), (c1, s1)) = arc_moments(theta);
            prop_assert_eq!(arc_first_moments(theta), (c0, s0));
            // The general formula with a zero acceleration, term for term.
            let along = v0 * duration * c0 + 0.0 * duration * duration * c1;
            let left = v0 * duration * s0 + 0.0 * duration * duration * s1;
            let (cos_h, sin_h) = (heading.cos(), heading.sin());
            let general = vec2(along * cos_h - left * sin_h, along * sin_h + left * cos_h);
            let fast = arc_displacement_from(vec2(cos_h, sin_h), v0, 0.0, theta, duration);
            prop_assert_eq!(fast, general);
        }
    }

    /// The closed forms in f64, whatever θ.
    fn closed_moments(theta: f64) -> [f64; 4] {
        let (s, c) = theta.sin_cos();
        let t2 = theta * theta;
        [
            s / theta,
            (1.0 - c) / theta,
            (theta * s + c - 1.0) / t2,
            (s - theta * c) / t2,
        ]
    }

    fn moments(theta: f64) -> [f64; 4] {
        let ((c0, s0), (c1, s1)) = arc_moments(theta);
        [c0, s0, c1, s1]
    }

    #[test]
    fn series_and_closed_forms_agree_at_the_switch() {
        for theta in [SERIES_BELOW * (1.0 - 1e-12), -SERIES_BELOW * (1.0 - 1e-12)] {
            for (series, closed) in moments(theta).into_iter().zip(closed_moments(theta)) {
                assert!(
                    (series - closed).abs() <= 4e-15 * closed.abs(),
                    "θ = {theta}: {series} vs {closed}"
                );
            }
        }
        assert_eq!(moments(0.0), [1.0, 0.0, 0.5, 0.0]);
    }

    #[test]
    fn series_agrees_with_the_closed_forms_within_their_cancellation_error() {
        // Below the switch the closed forms lose up to ≈ 1e-15/θ² relative; the series must sit
        // within that of them everywhere, and within rounding where they are still good.
        for k in 1..=250 {
            let theta = k as f64 * 1e-3;
            let bound = 4e-15 + 2e-15 / (theta * theta);
            for (series, closed) in moments(theta).into_iter().zip(closed_moments(theta)) {
                assert!(
                    (series - closed).abs() <= bound * closed.abs(),
                    "θ = {theta}: {series} vs {closed}"
                );
            }
            let negated = moments(-theta);
            let m = moments(theta);
            assert_eq!(negated, [m[0], -m[1], m[2], -m[3]], "odd and even parts");
        }
    }

    #[test]
    fn speed_limit_splits_the_segment_where_the_limit_is_reached() {
        let p = AirframeParams::default();
        // 40 m/s + 3 m/s² reaches 42 after 2/3 s.
        let segs: Vec<Segment> = speed_segments(40.0, 3.0, 1.0, &p).collect();
        assert_eq!(segs.len(), 2);
        assert!((segs[0].duration - 2.0 / 3.0).abs() < 1e-15);
        assert_eq!(
            segs[1],
            Segment {
                speed0: 42.0,
                accel: 0.0,
                duration: segs[1].duration
            }
        );
        assert_eq!(
            speed_segments(30.0, 3.0, 1.0, &p).collect::<Vec<_>>(),
            vec![Segment {
                speed0: 30.0,
                accel: 3.0,
                duration: 1.0
            }]
        );
        let at_min: Vec<Segment> = speed_segments(18.0, -3.0, 1.0, &p).collect();
        assert_eq!(
            at_min,
            vec![Segment {
                speed0: 18.0,
                accel: 0.0,
                duration: 1.0
            }]
        );
        // Mean speed: (40·2/3 + 1.5·(2/3)² + 42/3) / 1 = 41.3333.
        assert!((mean_speed_over(40.0, 3.0, 1.0, &p) - 124.0 / 3.0).abs() < 1e-12);
    }

    #[test]
    fn ground_path_with_wind_matches_fine_quadrature() {
        let (heading, v0, a, w, dur, wind) = (0.4, 30.0, 1.0, 0.3, 1.0, vec2(8.0, -5.0));
        let n = 20_000;
        let h = dur / n as f64;
        let fine: f64 = (0..n)
            .map(|k| {
                let t = (k as f64 + 0.5) * h;
                ((v0 + a * t) * unit(heading + w * t) + wind).norm() * h
            })
            .sum();
        let gl = ground_path_length(heading, v0, a, w, dur, wind);
        assert!((gl - fine).abs() < 1e-6, "{gl} vs {fine}");
    }
}
