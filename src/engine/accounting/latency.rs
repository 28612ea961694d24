//! One-way latency per message class, in HDR histograms (the `hdrhistogram` crate): recorded by
//! each receiving process from the header's CLOCK_MONOTONIC send stamp, merged by the launcher.
use crate::engine::accounting::messages::MessageClass;
use hdrhistogram::Histogram;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// 1 ns to 60 s at 3 significant digits: sub-microsecond spins and multi-second stalls alike.
const HIGHEST_NS: u64 = 60_000_000_000;

/// Resolution of [`LatencyRecorder::histogram`]: ten buckets per factor of ten (each ≈ 26 %
/// wide), fine enough to show a tail, coarse enough to stay a few dozen entries.
pub const BUCKETS_PER_DECADE: u32 = 10;

/// The log bucket holding `value_ns`: the smallest `k` with `value_ns ≤ 10^(k/10)`.
fn decade_bucket(value_ns: u64) -> u32 {
    let k = ((value_ns.max(1) as f64).log10() * BUCKETS_PER_DECADE as f64 - 1e-9).ceil();
    let k = k.max(0.0) as u32;
    // Rounding of the upper bound to whole ns may leave the value just above it.
    if bucket_upper_ns(k) < value_ns {
        k + 1
    } else {
        k
    }
}

fn bucket_upper_ns(k: u32) -> u64 {
    10f64.powf(k as f64 / BUCKETS_PER_DECADE as f64).round() as u64
}

pub struct LatencyRecorder {
    histograms: [Histogram<u64>; 3],
}

impl Default for LatencyRecorder {
    fn default() -> Self {
        let h = || Histogram::new_with_bounds(1, HIGHEST_NS, 3).expect("static bounds are valid");
        LatencyRecorder {
            histograms: [h(), h(), h()],
        }
    }
}

/// Non-empty buckets of a histogram, `(value_ns, count)`: a portable form to merge across processes.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct LatencyBuckets(pub BTreeMap<String, Vec<(u64, u64)>>);

impl LatencyRecorder {
    /// Records `now_ns − sent_ns`; a stamp of 0 means "not stamped" and is skipped.
    pub fn record(&mut self, class: MessageClass, sent_ns: u64, now_ns: u64) {
        if sent_ns == 0 {
            return;
        }
        let latency = now_ns.saturating_sub(sent_ns).clamp(1, HIGHEST_NS);
        self.histograms[class as usize].saturating_record(latency);
    }

    pub fn buckets(&self) -> LatencyBuckets {
        let mut out = BTreeMap::new();
        for class in MessageClass::ALL {
            let h = &self.histograms[class as usize];
            let b: Vec<(u64, u64)> = h
                .iter_recorded()
                .map(|v| (v.value_iterated_to(), v.count_at_value()))
                .collect();
            out.insert(class.name().to_string(), b);
        }
        LatencyBuckets(out)
    }

    pub fn merge(&mut self, buckets: &LatencyBuckets) {
        for class in MessageClass::ALL {
            if let Some(b) = buckets.0.get(class.name()) {
                for &(value, count) in b {
                    self.histograms[class as usize]
                        .saturating_record_n(value.clamp(1, HIGHEST_NS), count);
                }
            }
        }
    }

    /// `[upper bound ns, count]` per class, in [`BUCKETS_PER_DECADE`] log-spaced buckets from
    /// the first to the last non-empty one (empty ones in between kept, so that each bucket
    /// spans from the previous bound): the `latency_histogram_ns` of summary.json. The counts
    /// add up to the class's samples.
    pub fn histogram(&self) -> BTreeMap<String, Vec<[u64; 2]>> {
        MessageClass::ALL
            .iter()
            .map(|&class| {
                let mut buckets: BTreeMap<u32, u64> = BTreeMap::new();
                for v in self.histograms[class as usize].iter_recorded() {
                    *buckets
                        .entry(decade_bucket(v.value_iterated_to()))
                        .or_default() += v.count_at_value();
                }
                let mut series: Vec<[u64; 2]> = Vec::new();
                if let (Some(&first), Some(&last)) =
                    (buckets.keys().next(), buckets.keys().next_back())
                {
                    for k in first..=last {
                        let (upper, n) =
                            (bucket_upper_ns(k), buckets.get(&k).copied().unwrap_or(0));
                        // Below 10 ns, neighbouring bounds round to the same whole ns.
                        match series.last_mut() {
                            Some(prev) if prev[0] == upper => prev[1] += n,
                            _ => series.push([upper, n]),
                        }
                    }
                }
                (class.name().to_string(), series)
            })
            .collect()
    }

    pub fn summary(&self) -> BTreeMap<String, LatencySummary> {
        MessageClass::ALL
            .iter()
            .map(|&class| {
                let h = &self.histograms[class as usize];
                let s = if h.is_empty() {
                    LatencySummary::default()
                } else {
                    LatencySummary {
                        samples: h.len(),
                        p50: h.value_at_quantile(0.50),
                        p99: h.value_at_quantile(0.99),
                        p999: h.value_at_quantile(0.999),
                        max: h.max(),
                    }
                };
                (class.name().to_string(), s)
            })
            .collect()
    }
}

/// One class's one-way latency in summary.json, nanoseconds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct LatencySummary {
    pub samples: u64,
    pub p50: u64,
    pub p99: u64,
    pub p999: u64,
    pub max: u64,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn merged_buckets_reproduce_the_quantiles() {
        let mut a = LatencyRecorder::default();
        for i in 1..=1000u64 {
            a.record(MessageClass::Coordination, 1_000, 1_000 + i * 1_000);
        }
        let mut merged = LatencyRecorder::default();
        merged.merge(&a.buckets());
        let s = merged.summary()["coordination"];
        assert_eq!(s.samples, 1000);
        assert!(
            (s.p50 as f64 - 500_000.0).abs() / 500_000.0 < 0.002,
            "p50 {}",
            s.p50
        );
        assert!(s.p50 <= s.p99 && s.p99 <= s.p999 && s.p999 <= s.max);
        assert!((s.max as f64 - 1_000_000.0).abs() / 1e6 < 0.002);
    }

    #[test]
    fn histogram_buckets_add_up_to_the_samples_and_hold_their_values() {
        let mut r = LatencyRecorder::default();
        let values = [
            1u64,
            2,
            9,
            10,
            11,
            999,
            1_000,
            1_001,
            12_345,
            5_000_000,
            59_000_000_000,
        ];
        for (i, &v) in values.iter().enumerate() {
            for _ in 0..=i {
                r.record(MessageClass::SensorActuator, 1_000, 1_000 + v);
            }
        }
        let h = r.histogram();
        let sa = &h["sensor_actuator"];
        let total: u64 = sa.iter().map(|b| b[1]).sum();
        assert_eq!(total, r.summary()["sensor_actuator"].samples);
        assert_eq!(total, (1..=values.len() as u64).sum::<u64>());
        // Bounds increase by ≈ 10^0.1 from one bucket to the next; 10 and 1000 are bounds.
        assert!(sa.windows(2).all(|w| w[0][0] < w[1][0]));
        assert_eq!(sa[0], [1, 1]);
        let at = |bound: u64| sa.iter().find(|b| b[0] == bound).map(|b| b[1]);
        assert_eq!(
            at(10),
            Some(3 + 4),
            "9 and 10 (HDR-exact at this size) go into (7.9, 10]"
        );
        assert!(h["clock"].is_empty());
        // Every value falls in the first bucket whose bound reaches it.
        for v in (1..2_000_000u64)
            .step_by(997)
            .chain([10, 100, 1000, 10_000])
        {
            let k = decade_bucket(v);
            assert!(
                bucket_upper_ns(k) >= v,
                "{v} above its bound {}",
                bucket_upper_ns(k)
            );
            assert!(
                k == 0 || bucket_upper_ns(k - 1) < v,
                "{v} fits bucket {}",
                k - 1
            );
        }
    }
}
