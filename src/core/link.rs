//! Radio links in simulated time: what a coordination message meets between its sender and its
//! receiver — a shared radio channel of limited rate with a finite queue, loss (independent or
//! in bursts), and propagation latency with jitter. Pure and deterministic: the fate of every
//! message is a function of the configuration, the seed and the messages offered on its own
//! directed link (each directed link draws from its own random stream), so two engines that
//! offer the same messages see the same fates.
//!
//! ```toml
//! [links]
//! preset = "telemetry_radio"      # ideal (default) | telemetry_radio | wifi_mesh | lte | satellite
//! latency_ms = 40.0               # any number below overrides the preset's
//! loss = { kind = "gilbert_elliott", p_good_to_bad = 0.05, p_bad_to_good = 0.25 }
//! rate_kbit_s = 57.6              # the channel all coordination traffic shares; 0: unlimited
//! queue_bytes = 2048
//!
//! [links.peer]                    # vehicle → vehicle only (the baselines' state broadcasts)
//! loss = { kind = "bernoulli", p = 0.1 }
//! ```
//!
//! The order of events for one message: it joins the channel's queue (dropped when the bytes
//! already waiting plus its own exceed `queue_bytes`), is transmitted at the channel's rate
//! after everything ahead of it, may be lost on the air (it used its airtime all the same),
//! and arrives `latency + jitter` after its transmission ends. Jitter is exponential with mean
//! `jitter_ms` (random access and retransmission delays); a message overtaken by a later one on
//! the same link is refused as out of order by the receiver, as a real one would be.
use crate::core::config::{Problem, Problems};
use hdrhistogram::Histogram;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rustc_hash::FxHashMap;
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, VecDeque};

/// `[links]`: the radio between the coordinator and the vehicles, and between vehicles.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct LinksConfig {
    /// The numbers to start from.
    pub preset: LinkPreset,
    /// One-way latency after transmission, ms.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub latency_ms: Option<f64>,
    /// Mean of the exponential extra delay.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub jitter_ms: Option<f64>,
    /// How messages are lost on the air: a Bernoulli probability, or a table (docs/links.md).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub loss: Option<LossModel>,
    /// The shared channel's rate; 0 means unlimited.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rate_kbit_s: Option<f64>,
    /// Bytes that may wait for the channel; a message that does not fit is dropped.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub queue_bytes: Option<u64>,
    /// Whether one channel carries every link (the default) or each kind of link has its own.
    #[serde(skip_serializing_if = "ChannelSharing::is_shared")]
    pub channels: ChannelSharing,
    /// Overrides for coordinator → vehicle (virtual-point updates).
    #[serde(skip_serializing_if = "LinkOverrides::is_empty")]
    pub downlink: LinkOverrides,
    /// Overrides for vehicle → coordinator (the tight structure's position reports).
    #[serde(skip_serializing_if = "LinkOverrides::is_empty")]
    pub uplink: LinkOverrides,
    /// Overrides for vehicle → vehicle (leader–follower and consensus state broadcasts).
    #[serde(skip_serializing_if = "LinkOverrides::is_empty")]
    pub peer: LinkOverrides,
}

/// How the links share the rate.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum ChannelSharing {
    /// One half-duplex channel, one queue, for every directed link: a radio whose ends take
    /// turns on one frequency.
    #[default]
    Shared,
    /// Downlink, uplink and peer traffic each on a channel of their own at the rate, each with
    /// its own queue: a full-duplex link, such as a rate cap on each direction of the ground
    /// host's network link (the test hosts' `tbf`).
    PerKind,
}

impl ChannelSharing {
    pub fn is_shared(&self) -> bool {
        *self == ChannelSharing::Shared
    }
}

/// Named link conditions. Replace them with measurements of the radio you fly.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum LinkPreset {
    /// No latency, no loss, no rate limit: coordination as over shared memory.
    #[default]
    Ideal,
    /// A SiK-firmware 433/915 MHz telemetry radio (3DR, Holybro, RFD900 class): 57.6 kbit/s,
    /// the serial rate these radios are set to by default (their air rate defaults to
    /// 64 kbit/s); 30 ms latency + 20 ms mean jitter for their TDM frames; bursty loss of ≈ 4 %
    /// (mean burst 4 messages); a 2 KiB queue. The latency and loss are typical, not measured.
    TelemetryRadio,
    /// An 802.11s mesh at a robust long-range rate (6 Mbit/s, the lowest OFDM rate of
    /// 802.11a/g): 5 ms + 5 ms jitter, ≈ 1 % bursty loss, a 64 KiB queue. Typical, not measured.
    WifiMesh,
    /// A cellular (LTE) uplink: 5 Mbit/s, 50 ms + 20 ms jitter, 0.5 % independent loss (after
    /// the radio layer's own retransmissions), a 256 KiB queue. Typical, not measured.
    Lte,
    /// A geostationary satellite link: ≥ 239 ms one way from the altitude alone (2 × 35,786 km
    /// at the speed of light), 280 ms with processing, 50 ms jitter, 64 kbit/s, 1 % loss, a
    /// 16 KiB queue.
    Satellite,
}

/// Any subset of a link's numbers, over the preset's.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct LinkOverrides {
    /// One-way latency after transmission, ms.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub latency_ms: Option<f64>,
    /// Mean of the exponential extra delay.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub jitter_ms: Option<f64>,
    /// How messages are lost on the air: a Bernoulli probability, or a table (docs/links.md).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub loss: Option<LossModel>,
    /// The shared channel's rate; 0 means unlimited. Set in `[links]` only: one channel
    /// carries every directed link.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rate_kbit_s: Option<f64>,
    /// Bytes that may wait for the channel; a message that does not fit is dropped.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub queue_bytes: Option<u64>,
}

impl LinkOverrides {
    pub fn is_empty(&self) -> bool {
        *self == LinkOverrides::default()
    }

    fn over(&self, base: LinkParams) -> LinkParams {
        LinkParams {
            latency_s: self.latency_ms.map_or(base.latency_s, |ms| ms * 1e-3),
            jitter_s: self.jitter_ms.map_or(base.jitter_s, |ms| ms * 1e-3),
            loss: self.loss.unwrap_or(base.loss),
            rate_bit_s: self
                .rate_kbit_s
                .map_or(base.rate_bit_s, |k| (k > 0.0).then_some(k * 1e3)),
            queue_bytes: self.queue_bytes.unwrap_or(base.queue_bytes),
        }
    }
}

/// How messages are lost on the air. Written as a table with `kind`, or shorter: a bare
/// number is a Bernoulli probability (`loss = 0.05`), and a table without `kind` is read by its
/// keys (`p` alone: Bernoulli; `p_good_to_bad`: Gilbert–Elliott), so that
/// `--set links.loss.p=0.2` works on a config that names no loss.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(
    tag = "kind",
    rename_all = "snake_case",
    deny_unknown_fields,
    try_from = "LossSpec"
)]
pub enum LossModel {
    #[default]
    None,
    /// Each message independently with probability `p`.
    Bernoulli { p: f64 },
    /// Gilbert–Elliott: a good and a bad state, switching once per message with the given
    /// probabilities, losing `loss_good` and `loss_bad` of the messages in each. Mean burst
    /// length (with the defaults 0 and 1) is 1 / p_bad_to_good; the loss rate is
    /// p_good_to_bad / (p_good_to_bad + p_bad_to_good).
    GilbertElliott {
        p_good_to_bad: f64,
        p_bad_to_good: f64,
        /// Default 0.
        loss_good: f64,
        /// Default 1.
        loss_bad: f64,
    },
}

impl schemars::JsonSchema for LossModel {
    fn schema_name() -> std::borrow::Cow<'static, str> {
        "LossModel".into()
    }

    fn json_schema(_: &mut schemars::SchemaGenerator) -> schemars::Schema {
        schemars::json_schema!({
            "description": "How messages are lost on the air: a probability (Bernoulli), or a table with `kind` (none, bernoulli, gilbert_elliott); without `kind` the keys say which.",
            "oneOf": [
                {
                    "description": "Each message lost independently with this probability.",
                    "type": "number"
                },
                {
                    "description": "A loss model by its keys.",
                    "type": "object",
                    "additionalProperties": false,
                    "properties": {
                        "kind": {
                            "description": "none, bernoulli or gilbert_elliott.",
                            "type": "string",
                            "enum": ["none", "bernoulli", "gilbert_elliott"]
                        },
                        "p": {
                            "description": "Bernoulli: the probability of losing a message.",
                            "type": "number"
                        },
                        "p_good_to_bad": {
                            "description": "Gilbert–Elliott: per-message probability of entering the bad state.",
                            "type": "number"
                        },
                        "p_bad_to_good": {
                            "description": "Gilbert–Elliott: per-message probability of leaving it (1 / mean burst length).",
                            "type": "number"
                        },
                        "loss_good": {
                            "description": "Gilbert–Elliott: loss in the good state (default 0).",
                            "type": "number"
                        },
                        "loss_bad": {
                            "description": "Gilbert–Elliott: loss in the bad state (default 1).",
                            "type": "number"
                        }
                    }
                }
            ]
        })
    }
}

/// What `[links] loss` may be written as (see [`LossModel`]): a bare probability or a table.
enum LossSpec {
    Probability(f64),
    Table(LossTable),
}

#[derive(Default)]
struct LossTable {
    kind: Option<String>,
    p: Option<f64>,
    p_good_to_bad: Option<f64>,
    p_bad_to_good: Option<f64>,
    loss_good: Option<f64>,
    loss_bad: Option<f64>,
}

impl<'de> Deserialize<'de> for LossSpec {
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<LossSpec, D::Error> {
        struct Visitor;
        impl<'de> serde::de::Visitor<'de> for Visitor {
            type Value = LossSpec;

            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a loss probability (loss = 0.05) or a table (loss = { kind = \"gilbert_elliott\", p_good_to_bad = 0.05, p_bad_to_good = 0.25 })")
            }

            fn visit_f64<E: serde::de::Error>(self, v: f64) -> Result<LossSpec, E> {
                Ok(LossSpec::Probability(v))
            }

            fn visit_i64<E: serde::de::Error>(self, v: i64) -> Result<LossSpec, E> {
                Ok(LossSpec::Probability(v as f64))
            }

            fn visit_u64<E: serde::de::Error>(self, v: u64) -> Result<LossSpec, E> {
                Ok(LossSpec::Probability(v as f64))
            }

            fn visit_map<A: serde::de::MapAccess<'de>>(
                self,
                mut map: A,
            ) -> Result<LossSpec, A::Error> {
                use serde::de::Error;
                let mut t = LossTable::default();
                while let Some(key) = map.next_key::<String>()? {
                    let slot = match key.as_str() {
                        "kind" => {
                            t.kind = Some(map.next_value()?);
                            continue;
                        }
                        "p" => &mut t.p,
                        "p_good_to_bad" => &mut t.p_good_to_bad,
                        "p_bad_to_good" => &mut t.p_bad_to_good,
                        "loss_good" => &mut t.loss_good,
                        "loss_bad" => &mut t.loss_bad,
                        other => {
                            return Err(A::Error::custom(format!(
                                "unknown loss key `{other}`: use kind, p (bernoulli), or p_good_to_bad, p_bad_to_good, loss_good, loss_bad (gilbert_elliott)"
                            )))
                        }
                    };
                    *slot = Some(map.next_value()?);
                }
                Ok(LossSpec::Table(t))
            }
        }
        deserializer.deserialize_any(Visitor)
    }
}

impl TryFrom<LossSpec> for LossModel {
    type Error = String;

    fn try_from(spec: LossSpec) -> Result<LossModel, String> {
        let t = match spec {
            LossSpec::Probability(p) => return Ok(LossModel::Bernoulli { p }),
            LossSpec::Table(t) => t,
        };
        let kind = match t.kind.as_deref() {
            Some(kind) => kind,
            None if t.p_good_to_bad.is_some() || t.p_bad_to_good.is_some() => "gilbert_elliott",
            None if t.p.is_some() => "bernoulli",
            None => "none",
        };
        let stray = |names: &[(&str, bool)]| {
            names
                .iter()
                .find(|(_, set)| *set)
                .map(|(name, _)| format!("loss kind `{kind}` has no key `{name}`: remove it"))
        };
        let ge_keys = [
            ("p_good_to_bad", t.p_good_to_bad.is_some()),
            ("p_bad_to_good", t.p_bad_to_good.is_some()),
            ("loss_good", t.loss_good.is_some()),
            ("loss_bad", t.loss_bad.is_some()),
        ];
        match kind {
            "none" => match stray(&[[("p", t.p.is_some())].as_slice(), &ge_keys].concat()) {
                Some(e) => Err(e),
                None => Ok(LossModel::None),
            },
            "bernoulli" => {
                if let Some(e) = stray(&ge_keys) {
                    return Err(e);
                }
                let p = t.p.ok_or("loss kind `bernoulli` needs `p`, the probability of losing a message (e.g. p = 0.05)")?;
                Ok(LossModel::Bernoulli { p })
            }
            "gilbert_elliott" => {
                if let Some(e) = stray(&[("p", t.p.is_some())]) {
                    return Err(e);
                }
                let need = |v: Option<f64>, name: &str| {
                    v.ok_or(format!(
                        "loss kind `gilbert_elliott` needs `{name}` (e.g. p_good_to_bad = 0.05, p_bad_to_good = 0.25)"
                    ))
                };
                Ok(LossModel::GilbertElliott {
                    p_good_to_bad: need(t.p_good_to_bad, "p_good_to_bad")?,
                    p_bad_to_good: need(t.p_bad_to_good, "p_bad_to_good")?,
                    loss_good: t.loss_good.unwrap_or(0.0),
                    loss_bad: t.loss_bad.unwrap_or(1.0),
                })
            }
            other => Err(format!(
                "unknown loss kind `{other}`: use none, bernoulli or gilbert_elliott"
            )),
        }
    }
}

impl LossModel {
    /// The long-run fraction of messages lost.
    pub fn loss_rate(&self) -> f64 {
        match *self {
            LossModel::None => 0.0,
            LossModel::Bernoulli { p } => p,
            LossModel::GilbertElliott {
                p_good_to_bad,
                p_bad_to_good,
                loss_good,
                loss_bad,
            } => {
                let bad = p_good_to_bad / (p_good_to_bad + p_bad_to_good);
                (1.0 - bad) * loss_good + bad * loss_bad
            }
        }
    }
}

/// One directed link's numbers, resolved from the preset and the overrides.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinkParams {
    pub latency_s: f64,
    pub jitter_s: f64,
    pub loss: LossModel,
    /// None: unlimited.
    pub rate_bit_s: Option<f64>,
    pub queue_bytes: u64,
}

impl LinkPreset {
    pub fn name(self) -> &'static str {
        match self {
            LinkPreset::Ideal => "ideal",
            LinkPreset::TelemetryRadio => "telemetry_radio",
            LinkPreset::WifiMesh => "wifi_mesh",
            LinkPreset::Lte => "lte",
            LinkPreset::Satellite => "satellite",
        }
    }

    pub fn params(self) -> LinkParams {
        let bursty = |rate: f64, burst: f64| {
            // A burst of mean length `burst` and a long-run loss of `rate`.
            let p_bad_to_good = 1.0 / burst;
            LossModel::GilbertElliott {
                p_good_to_bad: rate * p_bad_to_good / (1.0 - rate),
                p_bad_to_good,
                loss_good: 0.0,
                loss_bad: 1.0,
            }
        };
        let (latency_ms, jitter_ms, loss, rate_kbit_s, queue_bytes) = match self {
            LinkPreset::Ideal => (0.0, 0.0, LossModel::None, 0.0, 0),
            LinkPreset::TelemetryRadio => (30.0, 20.0, bursty(0.04, 4.0), 57.6, 2048),
            LinkPreset::WifiMesh => (5.0, 5.0, bursty(0.01, 3.0), 6000.0, 65536),
            LinkPreset::Lte => (
                50.0,
                20.0,
                LossModel::Bernoulli { p: 0.005 },
                5000.0,
                262144,
            ),
            LinkPreset::Satellite => (280.0, 50.0, LossModel::Bernoulli { p: 0.01 }, 64.0, 16384),
        };
        LinkParams {
            latency_s: latency_ms * 1e-3,
            jitter_s: jitter_ms * 1e-3,
            loss,
            rate_bit_s: (rate_kbit_s > 0.0).then_some(rate_kbit_s * 1e3),
            queue_bytes,
        }
    }
}

/// Who sends or receives over the radio.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Node {
    Coordinator,
    Vehicle(u32),
}

/// The kind of a directed link, which selects its overrides.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LinkKind {
    Downlink,
    Uplink,
    Peer,
}

impl LinkKind {
    /// The name its messages are counted under in `summary.json` `links`.
    pub fn name(self) -> &'static str {
        match self {
            LinkKind::Downlink => "downlink",
            LinkKind::Uplink => "uplink",
            LinkKind::Peer => "peer",
        }
    }

    pub fn of(from: Node, to: Node) -> LinkKind {
        match (from, to) {
            (Node::Coordinator, _) => LinkKind::Downlink,
            (Node::Vehicle(_), Node::Coordinator) => LinkKind::Uplink,
            (Node::Vehicle(_), Node::Vehicle(_)) => LinkKind::Peer,
        }
    }
}

impl LinksConfig {
    /// The overrides `[links]` itself sets, for every directed link.
    pub fn all(&self) -> LinkOverrides {
        LinkOverrides {
            latency_ms: self.latency_ms,
            jitter_ms: self.jitter_ms,
            loss: self.loss,
            rate_kbit_s: self.rate_kbit_s,
            queue_bytes: self.queue_bytes,
        }
    }

    /// The numbers of the links of `kind`.
    pub fn params(&self, kind: LinkKind) -> LinkParams {
        let all = self.all().over(self.preset.params());
        let own = match kind {
            LinkKind::Downlink => &self.downlink,
            LinkKind::Uplink => &self.uplink,
            LinkKind::Peer => &self.peer,
        };
        // The channel is shared: its rate and queue come from `[links]` alone.
        LinkParams {
            rate_bit_s: all.rate_bit_s,
            queue_bytes: all.queue_bytes,
            ..own.over(all)
        }
    }

    /// Whether every link is ideal (the engines then bypass the model entirely).
    pub fn is_ideal(&self) -> bool {
        let ideal = LinkPreset::Ideal.params();
        [LinkKind::Downlink, LinkKind::Uplink, LinkKind::Peer]
            .into_iter()
            .all(|kind| self.params(kind) == ideal)
    }

    /// Why the process engine cannot fly these links with `strategy`, if it cannot: there each
    /// process models the links it sends or receives on, so a rate-limited channel shared by
    /// several senders (every strategy but loose coupling, where only the coordinator talks)
    /// has no one place that sees all its traffic. The in-process engine models it exactly.
    pub fn process_engine_problem(
        &self,
        strategy: &crate::core::config::Strategy,
    ) -> Option<String> {
        let shared = self.params(LinkKind::Downlink).rate_bit_s.is_some();
        let one_sender = matches!(strategy, crate::core::config::Strategy::LooseCoupling);
        (shared && !one_sender).then(|| {
            format!(
                "links.rate_kbit_s: with strategy {} several processes share the radio channel, and the process engine models it per process; run it with --engine inproc (the same fates, one shared channel), or set links.rate_kbit_s=0",
                strategy.name()
            )
        })
    }

    pub fn check(&self, key: &str, problems: &mut Problems) {
        let non_negative = |field: &str, value: Option<f64>, problems: &mut Problems| {
            if let Some(v) = value {
                if !(v.is_finite() && v >= 0.0) {
                    problems.push(Problem::error(
                        format!("{key}.{field}"),
                        v,
                        "a finite number ≥ 0",
                    ));
                }
            }
        };
        for (name, o) in [
            ("", &self.all()),
            ("downlink.", &self.downlink),
            ("uplink.", &self.uplink),
            ("peer.", &self.peer),
        ] {
            non_negative(&format!("{name}latency_ms"), o.latency_ms, problems);
            non_negative(&format!("{name}jitter_ms"), o.jitter_ms, problems);
            non_negative(&format!("{name}rate_kbit_s"), o.rate_kbit_s, problems);
            if let Some(loss) = o.loss {
                check_loss(&format!("{key}.{name}loss"), &loss, problems);
            }
            if !name.is_empty() {
                for (field, set) in [
                    ("rate_kbit_s", o.rate_kbit_s.is_some()),
                    ("queue_bytes", o.queue_bytes.is_some()),
                ] {
                    if set {
                        problems.push(Problem::error(
                            format!("{key}.{name}{field}"),
                            "set",
                            format!(
                                "remove it: the channels' rate and queue are set in [{key}] only (links.channels = \"per_kind\" gives each kind its own channel at that rate)"
                            ),
                        ));
                    }
                }
            }
        }
    }
}

fn check_loss(key: &str, loss: &LossModel, problems: &mut Problems) {
    let mut probability = |field: &str, v: f64| {
        if !(0.0..=1.0).contains(&v) {
            problems.push(Problem::error(
                format!("{key}.{field}"),
                v,
                "a probability in [0, 1]",
            ));
        }
    };
    match *loss {
        LossModel::None => {}
        LossModel::Bernoulli { p } => probability("p", p),
        LossModel::GilbertElliott {
            p_good_to_bad,
            p_bad_to_good,
            loss_good,
            loss_bad,
        } => {
            probability("p_good_to_bad", p_good_to_bad);
            probability("p_bad_to_good", p_bad_to_good);
            probability("loss_good", loss_good);
            probability("loss_bad", loss_bad);
            if p_good_to_bad + p_bad_to_good <= 0.0 {
                problems.push(Problem::error(
                    format!("{key}.p_bad_to_good"),
                    p_bad_to_good,
                    "above 0 (or p_good_to_bad above 0): a chain that never switches has no long-run loss rate",
                ));
            }
        }
    }
}

/// A message offered to the radio.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Offer {
    /// Simulated time at which the sender hands it to its radio.
    pub at_s: f64,
    pub from: Node,
    pub to: Node,
    /// The accounting class it is counted under (`coordination`, ...).
    pub class: &'static str,
    pub bytes: u32,
}

/// What the radio did with a message.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Fate {
    /// It arrives at `at_s` (simulated time).
    Delivered { at_s: f64 },
    /// Transmitted and lost on the air.
    Lost,
    /// No room in the channel's queue.
    QueueFull,
}

/// The shared channel: one transmission at a time at `rate_bit_s`, FIFO, with at most
/// `queue_bytes` waiting.
#[derive(Debug, Clone)]
struct Channel {
    rate_bit_s: f64,
    queue_bytes: u64,
    /// Admitted messages still waiting to start: (transmission start, bytes), in order.
    pending: VecDeque<(f64, u64)>,
    /// The bytes of `pending`, kept with it so that an offer costs O(1), not O(queue).
    waiting_bytes: u64,
    free_at_s: f64,
}

impl Channel {
    /// The transmission interval of a message of `bytes` arriving at `at_s`, or None when the
    /// bytes already waiting leave no room for it.
    fn transmit(&mut self, at_s: f64, bytes: u64) -> Option<(f64, f64)> {
        while let Some(&(start, started_bytes)) = self.pending.front() {
            if start > at_s {
                break;
            }
            self.pending.pop_front();
            self.waiting_bytes -= started_bytes;
        }
        let start = self.free_at_s.max(at_s);
        if start > at_s && self.waiting_bytes + bytes > self.queue_bytes {
            return None;
        }
        let end = start + bytes as f64 * 8.0 / self.rate_bit_s;
        if start > at_s {
            self.pending.push_back((start, bytes));
            self.waiting_bytes += bytes;
        }
        self.free_at_s = end;
        Some((start, end))
    }
}

/// One directed link's random stream and loss state.
#[derive(Debug, Clone)]
struct LinkState {
    params: LinkParams,
    rng: ChaCha8Rng,
    bad: bool,
}

impl LinkState {
    fn lost(&mut self) -> bool {
        match self.params.loss {
            LossModel::None => false,
            LossModel::Bernoulli { p } => self.rng.gen::<f64>() < p,
            LossModel::GilbertElliott {
                p_good_to_bad,
                p_bad_to_good,
                loss_good,
                loss_bad,
            } => {
                let switch = if self.bad {
                    p_bad_to_good
                } else {
                    p_good_to_bad
                };
                if self.rng.gen::<f64>() < switch {
                    self.bad = !self.bad;
                }
                let loss = if self.bad { loss_bad } else { loss_good };
                self.rng.gen::<f64>() < loss
            }
        }
    }

    fn jitter_s(&mut self) -> f64 {
        if self.params.jitter_s > 0.0 {
            // Exponential by inversion: −mean·ln(1 − u), u in [0, 1).
            -self.params.jitter_s * (1.0 - self.rng.gen::<f64>()).ln()
        } else {
            0.0
        }
    }
}

/// The longest delay the histograms resolve (one hour); longer ones count as one hour.
const MAX_DELAY_US: u64 = 3_600_000_000;

/// What the radio did with one class of messages.
#[derive(Debug, Clone)]
pub struct ClassLinkStats {
    pub offered: u64,
    pub delivered: u64,
    pub lost: u64,
    pub queue_dropped: u64,
    pub bytes_offered: u64,
    /// Delivery delay (offer to arrival) of the delivered messages, microseconds.
    delay_us: Histogram<u64>,
}

impl Default for ClassLinkStats {
    fn default() -> Self {
        ClassLinkStats {
            offered: 0,
            delivered: 0,
            lost: 0,
            queue_dropped: 0,
            bytes_offered: 0,
            delay_us: Histogram::new_with_bounds(1, MAX_DELAY_US, 3)
                .expect("bounds 1 µs to 1 h at 3 significant figures are valid"),
        }
    }
}

/// A class's figures for summary.json.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct ClassLinkSummary {
    pub offered: u64,
    pub delivered: u64,
    pub lost: u64,
    pub queue_dropped: u64,
    pub bytes_offered: u64,
    /// None when nothing was delivered.
    pub delay_p50_ms: Option<f64>,
    pub delay_p99_ms: Option<f64>,
    pub delay_max_ms: Option<f64>,
}

/// A class's counts and delay histogram as a process writes them, for the launcher to merge
/// with the other processes' (percentiles cannot be merged, histograms can).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct ClassLinkRecord {
    pub offered: u64,
    pub delivered: u64,
    pub lost: u64,
    pub queue_dropped: u64,
    pub bytes_offered: u64,
    /// `[delay µs, messages]` per histogram bucket.
    pub delay_us: Vec<[u64; 2]>,
}

impl ClassLinkStats {
    pub fn record(&self) -> ClassLinkRecord {
        ClassLinkRecord {
            offered: self.offered,
            delivered: self.delivered,
            lost: self.lost,
            queue_dropped: self.queue_dropped,
            bytes_offered: self.bytes_offered,
            delay_us: self
                .delay_us
                .iter_recorded()
                .map(|v| [v.value_iterated_to(), v.count_at_value()])
                .collect(),
        }
    }

    pub fn absorb(&mut self, r: &ClassLinkRecord) {
        self.offered += r.offered;
        self.delivered += r.delivered;
        self.lost += r.lost;
        self.queue_dropped += r.queue_dropped;
        self.bytes_offered += r.bytes_offered;
        for &[value, count] in &r.delay_us {
            self.delay_us.saturating_record_n(value, count);
        }
    }

    pub fn summary(&self) -> ClassLinkSummary {
        let ms = |q: f64| {
            (!self.delay_us.is_empty()).then(|| self.delay_us.value_at_quantile(q) as f64 * 1e-3)
        };
        ClassLinkSummary {
            offered: self.offered,
            delivered: self.delivered,
            lost: self.lost,
            queue_dropped: self.queue_dropped,
            bytes_offered: self.bytes_offered,
            delay_p50_ms: ms(0.5),
            delay_p99_ms: ms(0.99),
            delay_max_ms: (!self.delay_us.is_empty()).then(|| self.delay_us.max() as f64 * 1e-3),
        }
    }
}

/// The radio of one fleet: every directed link and the channels they share.
#[derive(Debug, Clone)]
pub struct LinkModel {
    config: LinksConfig,
    seed: u64,
    /// None without a rate; one channel, or one per [`LinkKind`] (`links.channels`).
    channels: Vec<Channel>,
    links: FxHashMap<(Node, Node), LinkState>,
    /// Per class; read out through sorted maps, so the hash order never shows.
    stats: FxHashMap<&'static str, ClassLinkStats>,
}

impl LinkModel {
    pub fn new(config: LinksConfig, seed: u64) -> LinkModel {
        let shared = config.params(LinkKind::Downlink);
        let count = match config.channels {
            ChannelSharing::Shared => 1,
            ChannelSharing::PerKind => 3,
        };
        let channels = shared.rate_bit_s.map_or(Vec::new(), |rate_bit_s| {
            let channel = Channel {
                rate_bit_s,
                queue_bytes: shared.queue_bytes,
                pending: VecDeque::new(),
                waiting_bytes: 0,
                free_at_s: f64::NEG_INFINITY,
            };
            vec![channel; count]
        });
        LinkModel {
            config,
            seed,
            channels,
            links: FxHashMap::default(),
            stats: FxHashMap::default(),
        }
    }

    pub fn is_ideal(&self) -> bool {
        self.config.is_ideal()
    }

    /// The fate of `offer`. Offers must come in non-decreasing time.
    pub fn offer(&mut self, offer: &Offer) -> Fate {
        let stats = self.stats.entry(offer.class).or_default();
        stats.offered += 1;
        stats.bytes_offered += u64::from(offer.bytes);
        let channel = match self.config.channels {
            ChannelSharing::Shared => 0,
            ChannelSharing::PerKind => LinkKind::of(offer.from, offer.to) as usize,
        };
        let transmitted_s = match self.channels.get_mut(channel) {
            Some(channel) => match channel.transmit(offer.at_s, u64::from(offer.bytes)) {
                Some((_, end)) => end,
                None => {
                    stats.queue_dropped += 1;
                    return Fate::QueueFull;
                }
            },
            None => offer.at_s,
        };
        let (config, seed) = (self.config, self.seed);
        let link = self
            .links
            .entry((offer.from, offer.to))
            .or_insert_with(|| LinkState {
                params: config.params(LinkKind::of(offer.from, offer.to)),
                rng: ChaCha8Rng::seed_from_u64(link_seed(seed, offer.from, offer.to)),
                bad: false,
            });
        if link.lost() {
            stats.lost += 1;
            return Fate::Lost;
        }
        let at_s = transmitted_s + link.params.latency_s + link.jitter_s();
        stats.delivered += 1;
        let delay_us = ((at_s - offer.at_s) * 1e6).round().max(0.0) as u64;
        stats.delay_us.saturating_record(delay_us);
        Fate::Delivered { at_s }
    }

    /// Per class, counts and histograms to merge with other processes' ([`LinksSummary::of`]).
    pub fn records(&self) -> BTreeMap<String, ClassLinkRecord> {
        self.stats
            .iter()
            .map(|(class, s)| (class.to_string(), s.record()))
            .collect()
    }

    /// Per class: what was offered and what became of it.
    pub fn summary(&self) -> BTreeMap<String, ClassLinkSummary> {
        self.stats
            .iter()
            .map(|(class, s)| (class.to_string(), s.summary()))
            .collect()
    }
}

/// `summary.json` `links`: what the radio did with the coordination traffic, per kind of link
/// (`downlink`, `uplink`, `peer`). Present only when the links are not ideal.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct LinksSummary {
    pub preset: String,
    /// How the links share the rate (written only when each kind has its own channel).
    #[serde(default, skip_serializing_if = "ChannelSharing::is_shared")]
    pub channels: ChannelSharing,
    /// The radio's capacity: the shared channel's, or every channel in use together (each
    /// class's own is in `classes`); None: unlimited.
    pub capacity_bytes_per_s: Option<f64>,
    /// Every class together, over simulated time.
    pub offered_bytes_per_s: f64,
    /// Delivered, but after a later message of the same link, so refused by the receiver.
    pub out_of_order: u64,
    pub classes: BTreeMap<String, LinkClassFigures>,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct LinkClassFigures {
    #[serde(flatten)]
    pub counts: ClassLinkSummary,
    pub offered_bytes_per_s: f64,
    /// Its own channel's capacity, where each kind has one (`links.channels = "per_kind"`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub capacity_bytes_per_s: Option<f64>,
}

impl LinksSummary {
    /// The figures of `records` (one map per process, or one for the whole fleet) over a run of
    /// `sim_time_s`.
    pub fn of<'a>(
        config: &LinksConfig,
        records: impl IntoIterator<Item = &'a BTreeMap<String, ClassLinkRecord>>,
        out_of_order: u64,
        sim_time_s: f64,
    ) -> LinksSummary {
        let mut merged: BTreeMap<String, ClassLinkStats> = BTreeMap::new();
        for map in records {
            for (class, r) in map {
                merged.entry(class.clone()).or_default().absorb(r);
            }
        }
        let per_s = |bytes: u64| {
            if sim_time_s > 0.0 {
                bytes as f64 / sim_time_s
            } else {
                0.0
            }
        };
        let channel_bytes_per_s = config
            .params(LinkKind::Downlink)
            .rate_bit_s
            .map(|r| r / 8.0);
        let (capacity_bytes_per_s, class_capacity) = match config.channels {
            ChannelSharing::Shared => (channel_bytes_per_s, None),
            ChannelSharing::PerKind => {
                let in_use = merged.values().filter(|s| s.offered > 0).count().max(1);
                let total = channel_bytes_per_s.map(|c| c * in_use as f64);
                (total, channel_bytes_per_s)
            }
        };
        LinksSummary {
            preset: config.preset.name().to_string(),
            channels: config.channels,
            capacity_bytes_per_s,
            offered_bytes_per_s: per_s(merged.values().map(|s| s.bytes_offered).sum()),
            out_of_order,
            classes: merged
                .iter()
                .map(|(class, s)| {
                    (
                        class.clone(),
                        LinkClassFigures {
                            counts: s.summary(),
                            offered_bytes_per_s: per_s(s.bytes_offered),
                            capacity_bytes_per_s: class_capacity,
                        },
                    )
                })
                .collect(),
        }
    }
}

/// A directed link's own seed: the run's seed mixed with both ends (splitmix64 steps), so that
/// a link's fates do not depend on what other links carry.
fn link_seed(seed: u64, from: Node, to: Node) -> u64 {
    let code = |n: Node| match n {
        Node::Coordinator => 0u64,
        Node::Vehicle(i) => u64::from(i) + 1,
    };
    let mut x = seed ^ 0x9E37_79B9_7F4A_7C15;
    for part in [code(from), code(to)] {
        x = x.wrapping_add(part).wrapping_add(0x9E37_79B9_7F4A_7C15);
        x = (x ^ (x >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        x = (x ^ (x >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        x ^= x >> 31;
    }
    x
}

#[cfg(test)]
mod tests {
    use super::*;

    fn offer(at_s: f64, from: Node, to: Node, bytes: u32) -> Offer {
        Offer {
            at_s,
            from,
            to,
            class: "coordination",
            bytes,
        }
    }

    fn with(all: LinkOverrides) -> LinksConfig {
        LinksConfig {
            latency_ms: all.latency_ms,
            jitter_ms: all.jitter_ms,
            loss: all.loss,
            rate_kbit_s: all.rate_kbit_s,
            queue_bytes: all.queue_bytes,
            ..LinksConfig::default()
        }
    }

    #[test]
    fn an_ideal_link_delivers_everything_at_once() {
        let config = LinksConfig::default();
        assert!(config.is_ideal());
        let mut model = LinkModel::new(config, 7);
        for k in 0..1000 {
            let t = k as f64 * 0.1;
            let fate = model.offer(&offer(t, Node::Coordinator, Node::Vehicle(k % 6), 112));
            assert_eq!(fate, Fate::Delivered { at_s: t });
        }
        let s = model.summary()["coordination"];
        assert_eq!(
            (s.offered, s.delivered, s.lost, s.queue_dropped),
            (1000, 1000, 0, 0)
        );
        assert_eq!(s.delay_max_ms, Some(0.0));
        assert!(!with(LinkOverrides {
            latency_ms: Some(1.0),
            ..Default::default()
        })
        .is_ideal());
    }

    /// Loss rate and mean burst length of a Gilbert–Elliott link over 10⁵ messages, against
    /// the chain's stationary values.
    #[test]
    fn gilbert_elliott_loss_rate_and_burst_length_match_their_configuration() {
        for (p_good_to_bad, p_bad_to_good, seed) in [(0.05, 0.2, 1), (0.01, 0.5, 2), (0.1, 0.1, 3)]
        {
            let loss = LossModel::GilbertElliott {
                p_good_to_bad,
                p_bad_to_good,
                loss_good: 0.0,
                loss_bad: 1.0,
            };
            let mut model = LinkModel::new(
                with(LinkOverrides {
                    loss: Some(loss),
                    ..Default::default()
                }),
                seed,
            );
            let (mut lost, mut bursts, mut in_burst) = (0u64, 0u64, false);
            let n = 100_000;
            for k in 0..n {
                let gone = model.offer(&offer(k as f64, Node::Coordinator, Node::Vehicle(0), 64))
                    == Fate::Lost;
                lost += u64::from(gone);
                bursts += u64::from(gone && !in_burst);
                in_burst = gone;
            }
            let rate = lost as f64 / n as f64;
            let expected = loss.loss_rate();
            assert!(
                (rate / expected - 1.0).abs() < 0.05,
                "loss rate {rate} against {expected}"
            );
            let burst = lost as f64 / bursts as f64;
            let expected_burst = 1.0 / p_bad_to_good;
            assert!(
                (burst / expected_burst - 1.0).abs() < 0.05,
                "mean burst {burst} against {expected_burst}"
            );
        }
    }

    #[test]
    fn bernoulli_loss_matches_its_probability() {
        let mut model = LinkModel::new(
            with(LinkOverrides {
                loss: Some(LossModel::Bernoulli { p: 0.2 }),
                ..Default::default()
            }),
            9,
        );
        let n = 100_000;
        let lost = (0..n)
            .filter(|&k| {
                model.offer(&offer(k as f64, Node::Vehicle(1), Node::Vehicle(2), 64)) == Fate::Lost
            })
            .count();
        let rate = lost as f64 / n as f64;
        assert!((rate - 0.2).abs() < 0.01, "{rate}");
    }

    /// A channel offered twice its rate: bytes transmitted in any 1 s window never exceed the
    /// rate (plus the one message straddling the window's start), what does not fit the queue
    /// is counted as dropped, and delivered plus dropped is everything offered.
    #[test]
    fn the_rate_cap_holds_in_every_second_and_queue_drops_are_counted() {
        let rate_kbit_s = 8.0; // 1000 bytes per second
        let mut model = LinkModel::new(
            with(LinkOverrides {
                rate_kbit_s: Some(rate_kbit_s),
                queue_bytes: Some(500),
                ..Default::default()
            }),
            3,
        );
        let mut ends = Vec::new();
        let mut dropped = 0;
        let mut longest_s: f64 = 0.0;
        // 100 bytes every 50 ms: 2000 bytes per second offered.
        for k in 0..2000 {
            let t = k as f64 * 0.05;
            match model.offer(&offer(t, Node::Vehicle(k % 4), Node::Coordinator, 100)) {
                Fate::Delivered { at_s } => {
                    ends.push(at_s);
                    longest_s = longest_s.max(at_s - t);
                }
                Fate::QueueFull => dropped += 1,
                Fate::Lost => unreachable!("no loss configured"),
            }
        }
        let s = model.summary()["coordination"];
        assert_eq!(s.queue_dropped, dropped);
        assert_eq!(s.delivered + s.queue_dropped, 2000);
        assert!(dropped > 900, "half the load cannot fit: {dropped} dropped");
        // Deliveries end transmissions at ≤ 1000 bytes per second in every window.
        for w in 0..100 {
            let (from, to) = (w as f64, w as f64 + 1.0);
            let bytes = ends.iter().filter(|&&e| e > from && e <= to).count() * 100;
            assert!(bytes <= 1000 + 100, "window {w}: {bytes} bytes");
        }
        // The queue bounds the wait: 500 bytes ahead at most, 0.5 s, plus its own 0.1 s; the
        // histogram reports it to its 3 significant figures.
        assert!(longest_s <= 0.6 + 1e-9, "{longest_s}");
        assert!(
            (s.delay_max_ms.unwrap() / (longest_s * 1e3) - 1.0).abs() < 1e-3,
            "{s:?}"
        );
    }

    #[test]
    fn per_kind_channels_carry_each_direction_at_the_full_rate() {
        // 1000 bytes per second; a 100-byte update and a 100-byte report offered together.
        let rated = |channels| LinksConfig {
            channels,
            ..with(LinkOverrides {
                rate_kbit_s: Some(8.0),
                queue_bytes: Some(10_000),
                ..Default::default()
            })
        };
        let arrivals = |channels| {
            let mut model = LinkModel::new(rated(channels), 1);
            let mut at = Vec::new();
            for (from, to) in [
                (Node::Coordinator, Node::Vehicle(0)),
                (Node::Vehicle(0), Node::Coordinator),
                (Node::Vehicle(0), Node::Vehicle(1)),
                (Node::Coordinator, Node::Vehicle(1)),
            ] {
                match model.offer(&offer(0.0, from, to, 100)) {
                    Fate::Delivered { at_s } => at.push(at_s),
                    other => panic!("{other:?}"),
                }
            }
            at
        };
        // Shared: one after another, 0.1 s each.
        let shared = arrivals(ChannelSharing::Shared);
        for (got, want) in shared.iter().zip([0.1, 0.2, 0.3, 0.4]) {
            assert!((got - want).abs() < 1e-12, "{shared:?}");
        }
        // Per kind: downlink, uplink and peer each at once; the second update waits for the
        // first only.
        let per_kind = arrivals(ChannelSharing::PerKind);
        for (got, want) in per_kind.iter().zip([0.1, 0.1, 0.1, 0.2]) {
            assert!((got - want).abs() < 1e-12, "{per_kind:?}");
        }
        // The capacity reported: the one channel, or each kind's and the channels in use
        // together (downlink and uplink here).
        let summary_of = |channels| {
            let config = rated(channels);
            let mut model = LinkModel::new(config, 1);
            // Counted by kind, as the radio counts them.
            for (from, to) in [
                (Node::Coordinator, Node::Vehicle(0)),
                (Node::Vehicle(0), Node::Coordinator),
            ] {
                let kind = LinkKind::of(from, to).name();
                model.offer(&Offer {
                    class: kind,
                    ..offer(0.0, from, to, 100)
                });
            }
            LinksSummary::of(&config, [&model.records()], 0, 10.0)
        };
        let shared = summary_of(ChannelSharing::Shared);
        assert_eq!(shared.capacity_bytes_per_s, Some(1000.0));
        assert!(shared
            .classes
            .values()
            .all(|c| c.capacity_bytes_per_s.is_none()));
        let per_kind = summary_of(ChannelSharing::PerKind);
        assert_eq!(per_kind.capacity_bytes_per_s, Some(2000.0));
        assert_eq!(per_kind.classes.len(), 2);
        assert!(per_kind
            .classes
            .values()
            .all(|c| c.capacity_bytes_per_s == Some(1000.0)));
    }

    #[test]
    fn latency_and_jitter_delay_every_message_by_at_least_the_latency() {
        let mut model = LinkModel::new(
            with(LinkOverrides {
                latency_ms: Some(50.0),
                jitter_ms: Some(10.0),
                ..Default::default()
            }),
            5,
        );
        let n = 20_000;
        let mut total = 0.0;
        for k in 0..n {
            let t = k as f64;
            let Fate::Delivered { at_s } =
                model.offer(&offer(t, Node::Coordinator, Node::Vehicle(3), 64))
            else {
                panic!("no loss configured")
            };
            assert!(at_s - t >= 0.050 - 1e-12);
            total += at_s - t;
        }
        let mean_ms = total / n as f64 * 1e3;
        assert!((mean_ms - 60.0).abs() < 0.5, "mean delay {mean_ms} ms");
        let s = model.summary()["coordination"];
        let p50 = s.delay_p50_ms.unwrap();
        let theory = 50.0 + 10.0 * std::f64::consts::LN_2;
        assert!(
            (p50 - theory).abs() < 0.5,
            "median {p50} ms against {theory}: {s:?}"
        );
    }

    /// A link's fates depend on its own messages only: interleaving another link's traffic
    /// changes nothing on it (so engines that order their sends differently agree).
    #[test]
    fn each_directed_link_draws_from_its_own_stream() {
        let config = with(LinkOverrides {
            loss: Some(LossModel::Bernoulli { p: 0.3 }),
            jitter_ms: Some(20.0),
            ..Default::default()
        });
        let fates = |interleave: bool| {
            let mut model = LinkModel::new(config, 11);
            let mut out = Vec::new();
            for k in 0..500 {
                if interleave {
                    model.offer(&offer(k as f64, Node::Coordinator, Node::Vehicle(2), 64));
                }
                out.push(model.offer(&offer(k as f64, Node::Coordinator, Node::Vehicle(1), 64)));
            }
            out
        };
        assert_eq!(fates(false), fates(true));
        let other_seed = {
            let mut model = LinkModel::new(config, 12);
            (0..500)
                .map(|k| model.offer(&offer(k as f64, Node::Coordinator, Node::Vehicle(1), 64)))
                .collect::<Vec<_>>()
        };
        assert_ne!(fates(false), other_seed);
    }

    #[test]
    fn presets_resolve_and_overrides_apply_per_kind() {
        let config = LinksConfig {
            preset: LinkPreset::TelemetryRadio,
            peer: LinkOverrides {
                loss: Some(LossModel::Bernoulli { p: 0.1 }),
                ..Default::default()
            },
            ..Default::default()
        };
        let down = config.params(LinkKind::Downlink);
        assert_eq!(down.rate_bit_s, Some(57_600.0));
        assert!((down.loss.loss_rate() - 0.04).abs() < 1e-12);
        let peer = config.params(LinkKind::Peer);
        assert_eq!(peer.loss, LossModel::Bernoulli { p: 0.1 });
        assert_eq!(peer.latency_s, down.latency_s);
        for preset in [
            LinkPreset::WifiMesh,
            LinkPreset::Lte,
            LinkPreset::Satellite,
            LinkPreset::TelemetryRadio,
        ] {
            let p = preset.params();
            assert!(p.latency_s > 0.0 && p.rate_bit_s.is_some() && p.queue_bytes > 0);
        }
        assert!(LinkPreset::Satellite.params().latency_s >= 2.0 * 35_786e3 / 299_792_458.0);
    }

    #[test]
    fn invalid_links_are_refused_with_their_key() {
        let config: LinksConfig = toml::from_str(
            "latency_ms = -1\nloss = { kind = \"bernoulli\", p = 1.5 }\n[peer]\nrate_kbit_s = 5\n",
        )
        .unwrap();
        let mut problems = Problems::default();
        config.check("links", &mut problems);
        let keys: Vec<&str> = problems.errors().map(|p| p.key.as_str()).collect();
        assert_eq!(
            keys,
            ["links.latency_ms", "links.loss.p", "links.peer.rate_kbit_s"],
            "{problems:?}"
        );
    }
}
