//! One-way latency per message class, in HDR histograms (the `hdrhistogram` crate): recorded by
//! each receiving process from the header's CLOCK_MONOTONIC send stamp, merged by the launcher.
use crate::output::messages::MessageClass;
use crate::output::summary::LatencySummary;
use hdrhistogram::Histogram;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// 1 ns to 60 s at 3 significant digits: sub-microsecond spins and multi-second stalls alike.
const HIGHEST_NS: u64 = 60_000_000_000;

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
}
