//! The roles of a fleet built from its configuration, and the settings each role takes from
//! it: shared by every engine, so that a fleet in one process and a fleet of processes start
//! from the same state.
use crate::core::config::{Config, Mission};
use crate::core::mission::{MissionPlan, PlanError};
use crate::roles::coordinator::Coordinator;
use crate::roles::failsafe::FleetEvent;
use crate::roles::messages::{ClockMsg, FleetEventMsg, Header, StateMsg, PLANT_ID};
use crate::roles::plant::Plant;
use crate::roles::vehicle::{Vehicle, VehicleSettings};

/// The roles of one fleet, built from a configuration.
pub struct Fleet {
    pub plan: MissionPlan,
    pub plant: Plant,
    pub coordinator: Coordinator,
    pub vehicles: Vec<Vehicle>,
}

impl Fleet {
    pub fn build(config: &Config) -> Result<Fleet, PlanError> {
        let plan = MissionPlan::from_config(config)?;
        let plant = Plant::new(&plan, config);
        let coordinator = coordinator_for(config, &plan);
        let settings = std::sync::Arc::new(VehicleSettings::from_config(&plan, config));
        let vehicles = (0..plan.vehicles as u32)
            .map(|id| Vehicle::with_shared_settings(id, settings.clone()))
            .collect();
        Ok(Fleet {
            plan,
            plant,
            coordinator,
            vehicles,
        })
    }
}

/// The roles an air host of a fleet across hosts runs: its plant shard and the controllers of
/// its vehicles (the coordinator runs on the ground host).
pub struct FleetShard {
    pub plan: MissionPlan,
    /// The airframes of `vehicles`, numbered 0.. in that order.
    pub plant: Plant,
    /// Airframe i's controller, with its vehicle's global id.
    pub vehicles: Vec<Vehicle>,
}

impl FleetShard {
    /// The shard of `config`'s fleet that flies `vehicles` (global ids below the fleet size,
    /// as a validated `[deployment]` places them).
    pub fn build(config: &Config, vehicles: &[u32]) -> Result<FleetShard, PlanError> {
        let plan = MissionPlan::from_config(config)?;
        let plant = Plant::shard(&plan, config, vehicles);
        let settings = std::sync::Arc::new(VehicleSettings::from_config(&plan, config));
        let vehicles = vehicles
            .iter()
            .map(|&id| Vehicle::with_shared_settings(id, settings.clone()))
            .collect();
        Ok(FleetShard {
            plan,
            plant,
            vehicles,
        })
    }
}

pub fn coordinator_for(config: &Config, plan: &MissionPlan) -> Coordinator {
    let cost = match &config.mission {
        Mission::Formation(m) => m.assignment,
        Mission::FollowPath(_) => Default::default(),
    };
    Coordinator::new(
        plan,
        cost,
        config.updates,
        config.strategy,
        config.error_feedback.min_speed_mps,
    )
}

pub fn epsilon_of(config: &Config) -> f64 {
    match &config.mission {
        Mission::Formation(m) => m.loose_coupling_epsilon_m,
        Mission::FollowPath(_) => 10.0,
    }
}

/// What the coordinator does with a fleet from the configuration: its loss policy.
pub fn configure_coordinator(coordinator: &mut Coordinator, config: &Config) {
    if let Mission::Formation(m) = &config.mission {
        coordinator.set_loss_policy(m.on_vehicle_loss);
    }
    coordinator.set_cruise_speed(config.control.cruise_speed_mps);
}

/// What the plant flies on orphaned airframes, from the configuration.
pub fn configure_plant(plant: &mut Plant, config: &Config, settings: &VehicleSettings) {
    let turn = match &config.mission {
        Mission::Formation(m) => m.turn,
        Mission::FollowPath(_) => Default::default(),
    };
    plant.configure_failsafe(
        config.faults.failsafe,
        config.faults.failsafe_radius_m,
        turn,
        settings.clone(),
    );
}

/// A restarted vehicle that has no law yet circles where it is, like the plant's failsafe,
/// until the coordinator gives it a slot.
pub fn hold_until_told(vehicle: &mut Vehicle, state: &StateMsg, config: &Config) {
    if vehicle.law().is_some() {
        return;
    }
    let turn = match &config.mission {
        Mission::Formation(m) => m.turn,
        Mission::FollowPath(_) => Default::default(),
    };
    let radius = config.faults.failsafe_radius_m;
    let side = crate::core::geometry::vec2(-state.heading_rad.sin(), state.heading_rad.cos())
        * turn.sign();
    vehicle.set_law(crate::core::mission::VpLaw::Loiter {
        centre: state.position() + radius * side,
        radius_m: radius,
        turn,
        stage: crate::core::mission::Stage::Spare,
    });
}

/// A clock message of the plant (for links that need to build one outside the lockstep loop).
pub fn clock_for(tick: u64, seq: u64, t_s: f64) -> ClockMsg {
    ClockMsg {
        header: Header::new(PLANT_ID, seq, tick),
        t_s,
        flags: 0,
    }
}

/// The fleet event messages of a set of pending changes.
pub fn fleet_messages(
    pending: &[(FleetEvent, u64)],
    first_seq: u64,
    tick: u64,
) -> Vec<FleetEventMsg> {
    pending
        .iter()
        .enumerate()
        .map(|(k, (event, noticed))| {
            event.encode(Header::new(PLANT_ID, first_seq + k as u64, tick), *noticed)
        })
        .collect()
}
