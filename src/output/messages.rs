//! Message accounting: what each class of traffic costs. `coordination` is the traffic the paper's
//! low-communication claim is about (between coordinator and vehicles); `sensor_actuator` stands for
//! the wiring inside one aircraft (plant ↔ its vehicle); `clock` is the simulator's own time sync.
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum MessageClass {
    Coordination,
    SensorActuator,
    Clock,
}

impl MessageClass {
    pub const ALL: [MessageClass; 3] = [
        MessageClass::Coordination,
        MessageClass::SensorActuator,
        MessageClass::Clock,
    ];

    pub fn name(self) -> &'static str {
        match self {
            MessageClass::Coordination => "coordination",
            MessageClass::SensorActuator => "sensor_actuator",
            MessageClass::Clock => "clock",
        }
    }
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct ClassCount {
    pub count: u64,
    pub bytes: u64,
    pub lost: u64,
}

/// Counts of delivered messages per class.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Ledger {
    counts: [ClassCount; 3],
}

impl Ledger {
    pub fn count(&mut self, class: MessageClass, bytes: usize) {
        let c = &mut self.counts[class as usize];
        c.count += 1;
        c.bytes += bytes as u64;
    }

    pub fn lost(&mut self, class: MessageClass) {
        self.counts[class as usize].lost += 1;
    }

    pub fn get(&self, class: MessageClass) -> ClassCount {
        self.counts[class as usize]
    }

    pub fn merge(&mut self, other: &Ledger) {
        for (a, b) in self.counts.iter_mut().zip(other.counts.iter()) {
            a.count += b.count;
            a.bytes += b.bytes;
            a.lost += b.lost;
        }
    }
}

/// The `messages` section of summary.json for one class.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ClassSummary {
    pub count: u64,
    pub bytes: u64,
    pub per_vehicle_per_s: f64,
    pub bytes_per_s: f64,
    pub lost: u64,
}

impl Ledger {
    pub fn summary(
        &self,
        vehicles: usize,
        sim_time_s: f64,
    ) -> std::collections::BTreeMap<String, ClassSummary> {
        let per = |x: u64| {
            if vehicles > 0 && sim_time_s > 0.0 {
                x as f64 / (vehicles as f64 * sim_time_s)
            } else {
                0.0
            }
        };
        MessageClass::ALL
            .iter()
            .map(|&class| {
                let c = self.get(class);
                let bytes_per_s = if sim_time_s > 0.0 {
                    c.bytes as f64 / sim_time_s
                } else {
                    0.0
                };
                (
                    class.name().to_string(),
                    ClassSummary {
                        count: c.count,
                        bytes: c.bytes,
                        per_vehicle_per_s: per(c.count),
                        bytes_per_s,
                        lost: c.lost,
                    },
                )
            })
            .collect()
    }
}
