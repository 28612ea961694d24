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
    /// Bytes put on the network for the messages that crossed hosts (frame header included);
    /// 0 for messages that stayed on one host.
    #[serde(default)]
    pub wire_bytes: u64,
}

/// Bins of [`RateBins`] a run may fill before they are merged pairwise (width doubled).
pub const MAX_RATE_BINS: usize = 2048;
/// Width of a rate bin at the start of every run, s.
pub const FIRST_BIN_S: f64 = 1.0;

/// Messages per class in bins of simulated time: the message rate over a run. Bins start
/// [`FIRST_BIN_S`] wide and double (pairs merged) whenever a run would outgrow
/// [`MAX_RATE_BINS`], so a week-long run costs no more memory than a minute-long one, and
/// widths stay `FIRST_BIN_S · 2^k`, which lets ledgers of different processes merge exactly.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RateBins {
    /// Width of every bin, s.
    pub bin_s: f64,
    /// `counts[class][bin]`: messages counted with simulated time in `[bin·bin_s, (bin+1)·bin_s)`.
    pub counts: [Vec<u64>; 3],
}

impl Default for RateBins {
    fn default() -> Self {
        // One bin from the start: a ledger that is never told the time counts into it.
        RateBins {
            bin_s: FIRST_BIN_S,
            counts: [vec![0], vec![0], vec![0]],
        }
    }
}

impl RateBins {
    /// The bin of simulated time `t_s`, widening the bins until it fits.
    fn bin_of(&mut self, t_s: f64) -> usize {
        // The tolerance keeps `k·dt` that rounds just below a bin edge in the bin it names.
        let index = |bin_s: f64| ((t_s.max(0.0) / bin_s) + 1e-9).floor();
        while index(self.bin_s) >= MAX_RATE_BINS as f64 {
            self.coarsen();
        }
        let bin = index(self.bin_s) as usize;
        for c in &mut self.counts {
            if c.len() <= bin {
                c.resize(bin + 1, 0);
            }
        }
        bin
    }

    /// Doubles the bin width, merging neighbouring bins.
    fn coarsen(&mut self) {
        self.bin_s *= 2.0;
        for c in &mut self.counts {
            *c = c.chunks(2).map(|pair| pair.iter().sum()).collect();
        }
    }

    /// Adds `other`'s bins, at the wider of the two widths.
    pub fn merge(&mut self, other: &RateBins) {
        let mut other = other.clone();
        while other.bin_s < self.bin_s * 0.999 {
            other.coarsen();
        }
        while self.bin_s < other.bin_s * 0.999 {
            self.coarsen();
        }
        for (a, b) in self.counts.iter_mut().zip(other.counts.iter()) {
            if a.len() < b.len() {
                a.resize(b.len(), 0);
            }
            for (x, y) in a.iter_mut().zip(b) {
                *x += y;
            }
        }
    }

    /// `[t_s, messages per s]` per class, one point per bin at its centre, over the run's
    /// `sim_time_s` (bins past it, which no tick can fill, are left out). The series
    /// integrates to the class's count: `Σ rate · bin_s = count`.
    pub fn series(&self, sim_time_s: f64) -> std::collections::BTreeMap<String, Vec<[f64; 2]>> {
        let bins_in_run = ((sim_time_s / self.bin_s) - 1e-9).ceil().max(1.0) as usize;
        MessageClass::ALL
            .iter()
            .map(|&class| {
                let counts = &self.counts[class as usize];
                let bins = bins_in_run.max(last_nonzero(counts));
                let series = (0..bins)
                    .map(|i| {
                        let n = counts.get(i).copied().unwrap_or(0);
                        [(i as f64 + 0.5) * self.bin_s, n as f64 / self.bin_s]
                    })
                    .collect();
                (class.name().to_string(), series)
            })
            .collect()
    }
}

/// One past the last non-zero entry.
fn last_nonzero(counts: &[u64]) -> usize {
    counts.iter().rposition(|&n| n > 0).map_or(0, |i| i + 1)
}

/// Counts of delivered messages per class, in total and over simulated time.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Ledger {
    counts: [ClassCount; 3],
    /// Counts over simulated time (absent in reports of older builds).
    #[serde(default)]
    rate: RateBins,
    /// The bin that [`Ledger::count`] adds to, set by [`Ledger::at`].
    #[serde(skip)]
    bin: usize,
    /// The time last given to [`Ledger::at`] (to find the bin again after a merge).
    #[serde(skip)]
    t_s: f64,
}

impl Ledger {
    /// Counts one message sent at the simulated time last given to [`Ledger::at`].
    #[inline]
    pub fn count(&mut self, class: MessageClass, bytes: usize) {
        let c = &mut self.counts[class as usize];
        c.count += 1;
        c.bytes += bytes as u64;
        // `at` keeps every class's bins longer than `bin`; the fallback only guards a
        // deserialised ledger that has no bins.
        match self.rate.counts[class as usize].get_mut(self.bin) {
            Some(n) => *n += 1,
            None => self.count_slow(class),
        }
    }

    /// Counts `n` messages of `bytes` each, as `n` calls of [`Ledger::count`] would (one
    /// addition instead of one per message: a tick of a large fleet sends thousands).
    #[inline]
    pub fn count_n(&mut self, class: MessageClass, bytes: usize, n: usize) {
        if n == 0 {
            return;
        }
        let c = &mut self.counts[class as usize];
        c.count += n as u64;
        c.bytes += (bytes * n) as u64;
        match self.rate.counts[class as usize].get_mut(self.bin) {
            Some(count) => *count += n as u64,
            None => self.count_slow_n(class, n as u64),
        }
    }

    /// Counts one message that crossed hosts: as [`Ledger::count`], plus its `wire_bytes`.
    pub fn count_on_wire(&mut self, class: MessageClass, bytes: usize, wire_bytes: usize) {
        self.count(class, bytes);
        self.counts[class as usize].wire_bytes += wire_bytes as u64;
    }

    #[cold]
    fn count_slow(&mut self, class: MessageClass) {
        self.count_slow_n(class, 1);
    }

    #[cold]
    fn count_slow_n(&mut self, class: MessageClass, n: u64) {
        let c = &mut self.rate.counts[class as usize];
        c.resize(self.bin + 1, 0);
        c[self.bin] += n;
    }

    /// Sets the simulated time of the messages counted from now on (once per tick: the
    /// per-message cost of the rate series stays one increment).
    pub fn at(&mut self, t_s: f64) {
        self.t_s = t_s;
        self.bin = self.rate.bin_of(t_s);
    }

    /// Counts over simulated time.
    pub fn rate(&self) -> &RateBins {
        &self.rate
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
            a.wire_bytes += b.wire_bytes;
        }
        self.rate.merge(&other.rate);
        // Coarsening may have moved the current bin.
        self.bin = self.rate.bin_of(self.t_s);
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
    /// Bytes on the network for messages that crossed hosts (absent when none did).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub wire_bytes: u64,
}

fn is_zero(n: &u64) -> bool {
    *n == 0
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
                        wire_bytes: c.wire_bytes,
                    },
                )
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn integral(series: &[[f64; 2]], bin_s: f64) -> f64 {
        series.iter().map(|p| p[1] * bin_s).sum()
    }

    #[test]
    fn counts_land_in_the_bin_of_their_tick() {
        let mut ledger = Ledger::default();
        let dt = 0.1;
        for tick in 0..35u64 {
            // `k·dt` as the plant computes it: 30·0.1 = 3.0000000000000004, 7·0.1 < 0.7.
            ledger.at(tick as f64 * dt);
            ledger.count(MessageClass::SensorActuator, 100);
            if tick % 10 == 0 {
                ledger.count(MessageClass::Clock, 8);
            }
        }
        let series = ledger.rate().series(3.5);
        let sa: Vec<f64> = series["sensor_actuator"].iter().map(|p| p[1]).collect();
        assert_eq!(sa, vec![10.0, 10.0, 10.0, 5.0]);
        let clock: Vec<f64> = series["clock"].iter().map(|p| p[1]).collect();
        assert_eq!(clock, vec![1.0, 1.0, 1.0, 1.0]);
        let t: Vec<f64> = series["clock"].iter().map(|p| p[0]).collect();
        assert_eq!(t, vec![0.5, 1.5, 2.5, 3.5]);
        assert_eq!(ledger.get(MessageClass::SensorActuator).count, 35);
    }

    #[test]
    fn long_runs_widen_the_bins_and_keep_every_count() {
        let mut ledger = Ledger::default();
        // 5000 s at one message per second: 2048 one-second bins are not enough, 4 s bins are.
        for s in 0..5000u64 {
            ledger.at(s as f64);
            ledger.count(MessageClass::Coordination, 1);
        }
        let rate = ledger.rate();
        assert_eq!(rate.bin_s, 4.0);
        assert!(rate.counts[0].len() <= MAX_RATE_BINS);
        assert_eq!(rate.counts[0].iter().sum::<u64>(), 5000);
        let series = rate.series(5000.0);
        assert_eq!(series["coordination"].len(), 1250);
        assert!(series["coordination"].iter().all(|p| p[1] == 1.0));
    }

    #[test]
    fn ledgers_of_different_widths_merge_at_the_wider() {
        let mut short = Ledger::default();
        for s in 0..10u64 {
            short.at(s as f64);
            short.count(MessageClass::Clock, 1);
        }
        let mut long = Ledger::default();
        for s in 0..3000u64 {
            long.at(s as f64);
            long.count(MessageClass::Clock, 1);
        }
        short.merge(&long);
        assert_eq!(short.rate().bin_s, 2.0);
        assert_eq!(short.rate().counts[MessageClass::Clock as usize][0], 4);
        assert_eq!(short.rate().counts[MessageClass::Clock as usize][5], 2);
        assert_eq!(short.get(MessageClass::Clock).count, 3010);
        // Counting goes on in the bin of the time last set, at the new width.
        short.count(MessageClass::Clock, 1);
        assert_eq!(short.rate().counts[MessageClass::Clock as usize][4], 5);
    }

    #[test]
    fn a_ledger_never_told_the_time_counts_into_the_first_bin() {
        let mut ledger = Ledger::default();
        ledger.count(MessageClass::Clock, 1);
        let json = serde_json::to_string(&ledger).unwrap();
        let mut back: Ledger = serde_json::from_str(&json).unwrap();
        back.count(MessageClass::Clock, 1);
        assert_eq!(back.rate().counts[MessageClass::Clock as usize], vec![2]);
        // Reports without bins (older builds) still load and count.
        let mut old: Ledger = serde_json::from_str(&json.replace(
            &serde_json::to_string(ledger.rate()).unwrap(),
            r#"{"bin_s":1.0,"counts":[[],[],[]]}"#,
        ))
        .unwrap();
        old.count(MessageClass::Clock, 1);
        assert_eq!(old.rate().counts[MessageClass::Clock as usize], vec![1]);
    }

    proptest! {
        #[test]
        fn counting_n_at_once_equals_counting_one_by_one(
            counts in proptest::collection::vec((0u64..3000, 0usize..3, 0usize..50, 1usize..200), 1..60),
        ) {
            let mut counts = counts;
            counts.sort();
            let (mut one_by_one, mut batched) = (Ledger::default(), Ledger::default());
            for &(second, class, n, bytes) in &counts {
                one_by_one.at(second as f64);
                batched.at(second as f64);
                for _ in 0..n {
                    one_by_one.count(MessageClass::ALL[class], bytes);
                }
                batched.count_n(MessageClass::ALL[class], bytes, n);
            }
            prop_assert_eq!(one_by_one, batched);
        }

        #[test]
        fn the_rate_series_integrates_to_the_count(
            ticks in proptest::collection::vec((0u64..40_000, 0usize..3, 1u8..4), 1..300),
            dt in prop_oneof![Just(0.01), Just(0.05), Just(0.1), Just(0.25)],
        ) {
            let mut ticks = ticks;
            ticks.sort();
            let mut ledger = Ledger::default();
            for &(tick, class, n) in &ticks {
                ledger.at(tick as f64 * dt);
                for _ in 0..n {
                    ledger.count(MessageClass::ALL[class], 10);
                }
            }
            let end = (ticks.last().unwrap().0 + 1) as f64 * dt;
            let series = ledger.rate().series(end);
            for class in MessageClass::ALL {
                let total = integral(&series[class.name()], ledger.rate().bin_s);
                prop_assert!((total - ledger.get(class).count as f64).abs() < 1e-6);
                prop_assert!(series[class.name()].iter().all(|p| p[0] <= end + ledger.rate().bin_s));
            }
        }
    }
}
