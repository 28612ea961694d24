//! Test hosts on one machine, the pure part: the link conditions a user asks for
//! (`--link rate=250kbit,loss=5%,delay=50ms`, for every host or `HOST:` for one), the names a
//! testbed gives its network namespaces (they carry the owning process id, so that the next
//! testbed finds the leftovers of a killed owner), the address plan, which kernel mechanism
//! carries each condition, and the serializable report of what was applied. The testbed that
//! runs `ip`, `tc` and `nft` is in `src/fleet/testbed/`.
//!
//! A host's conditions apply to each direction of its own link to the bridge once: what it
//! sends (uplink) and what it receives (downlink). A message from host A to host B crosses A's
//! uplink and B's downlink, so its loss is `1 − (1 − p_A)(1 − p_B)` ([`path_loss`]), its delay
//! `d_A + d_B`, and its rate the smaller of the two.
use serde::{Deserialize, Serialize};
use std::fmt;
use std::net::Ipv4Addr;

/// Every namespace of every testbed starts with this.
pub const NAMESPACE_PREFIX: &str = "uavbs-";
/// The first two bytes of every testbed address; the third is the testbed's subnet.
pub const ADDRESS_BASE: [u8; 2] = [10, 231];
/// Hosts per testbed: addresses `.1` to `.254` of its /24.
pub const MAX_HOSTS: usize = 254;
/// Slowest rate accepted (a 1500-byte frame then takes 12 s).
pub const MIN_RATE_BIT_S: u64 = 1_000;
/// Fastest rate accepted.
pub const MAX_RATE_BIT_S: u64 = 100_000_000_000;
/// Longest delay accepted, ms.
pub const MAX_DELAY_MS: f64 = 60_000.0;

/// The conditions of one host's link, each direction: `rate=250kbit,loss=5%,delay=50ms`.
/// A field left out is not impaired.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct LinkConditions {
    /// Bits per second in each direction (`rate=250kbit`; tc's units: 1 kbit = 1000 bit).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rate_bit_s: Option<u64>,
    /// Per cent of packets dropped at random in each direction (`loss=5%`), in steps of 0.01.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub loss_percent: Option<f64>,
    /// One-way delay added in each direction, ms (`delay=50ms`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub delay_ms: Option<f64>,
}

/// A `--link` value that cannot be used: the field, the value and what would be accepted.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("--link {field}={value:?}: {fix}")]
pub struct LinkConditionError {
    /// `rate`, `loss`, `delay`, the key itself, or the `HOST:` prefix.
    pub field: String,
    /// What was written.
    pub value: String,
    /// What to write instead.
    pub fix: String,
}

fn condition_error(
    field: impl Into<String>,
    value: impl Into<String>,
    fix: impl Into<String>,
) -> LinkConditionError {
    LinkConditionError {
        field: field.into(),
        value: value.into(),
        fix: fix.into(),
    }
}

impl LinkConditions {
    /// Whether nothing is impaired.
    pub fn is_ideal(&self) -> bool {
        self.rate_bit_s.is_none() && self.loss_percent.is_none() && self.delay_ms.is_none()
    }

    /// The loss as a probability, 0 when none.
    pub fn loss_probability(&self) -> f64 {
        self.loss_percent.unwrap_or(0.0) / 100.0
    }

    /// Parses `key=value,key=value` (keys `rate`, `loss`, `delay`, each at most once).
    pub fn parse(text: &str) -> Result<LinkConditions, LinkConditionError> {
        let mut conditions = LinkConditions::default();
        if text.trim().is_empty() {
            return Err(condition_error(
                "conditions",
                text,
                "write key=value pairs, e.g. rate=250kbit,loss=5%,delay=50ms",
            ));
        }
        for pair in text.split(',') {
            let pair = pair.trim();
            let Some((key, value)) = pair.split_once('=') else {
                return Err(condition_error(
                    pair,
                    "",
                    "write key=value, e.g. rate=250kbit, loss=5% or delay=50ms",
                ));
            };
            let (key, value) = (key.trim(), value.trim());
            let duplicate = || {
                condition_error(
                    key,
                    value,
                    format!("{key} is given twice: give each condition once"),
                )
            };
            match key {
                "rate" => {
                    if conditions.rate_bit_s.is_some() {
                        return Err(duplicate());
                    }
                    conditions.rate_bit_s = Some(parse_rate(value)?);
                }
                "loss" => {
                    if conditions.loss_percent.is_some() {
                        return Err(duplicate());
                    }
                    conditions.loss_percent = Some(parse_loss(value)?);
                }
                "delay" => {
                    if conditions.delay_ms.is_some() {
                        return Err(duplicate());
                    }
                    conditions.delay_ms = Some(parse_delay(value)?);
                }
                _ => return Err(condition_error(
                    key,
                    value,
                    "the conditions are rate (e.g. 250kbit), loss (e.g. 5%) and delay (e.g. 50ms)",
                )),
            }
        }
        Ok(conditions)
    }

    /// `other`'s fields where it has them, this one's elsewhere.
    pub fn overridden_by(&self, other: &LinkConditions) -> LinkConditions {
        LinkConditions {
            rate_bit_s: other.rate_bit_s.or(self.rate_bit_s),
            loss_percent: other.loss_percent.or(self.loss_percent),
            delay_ms: other.delay_ms.or(self.delay_ms),
        }
    }
}

impl fmt::Display for LinkConditions {
    /// The form [`LinkConditions::parse`] reads; `ideal` when nothing is impaired.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let mut parts = Vec::new();
        if let Some(rate) = self.rate_bit_s {
            parts.push(format!("rate={}", format_rate(rate)));
        }
        if let Some(loss) = self.loss_percent {
            parts.push(format!("loss={loss}%"));
        }
        if let Some(delay) = self.delay_ms {
            parts.push(format!("delay={delay}ms"));
        }
        if parts.is_empty() {
            write!(f, "ideal")
        } else {
            write!(f, "{}", parts.join(","))
        }
    }
}

/// `rate_bit_s` in the largest tc unit that divides it (`250kbit`, `1mbit`).
pub fn format_rate(rate_bit_s: u64) -> String {
    for (unit, scale) in [
        ("gbit", 1_000_000_000),
        ("mbit", 1_000_000),
        ("kbit", 1_000),
    ] {
        if rate_bit_s.is_multiple_of(scale) {
            return format!("{}{unit}", rate_bit_s / scale);
        }
    }
    format!("{rate_bit_s}bit")
}

/// Splits `12.5kbit` into (12.5, "kbit").
fn number_and_unit(value: &str) -> Option<(f64, &str)> {
    let end = value
        .find(|c: char| !(c.is_ascii_digit() || c == '.'))
        .unwrap_or(value.len());
    let number: f64 = value[..end].parse().ok()?;
    number.is_finite().then_some((number, value[end..].trim()))
}

fn parse_rate(value: &str) -> Result<u64, LinkConditionError> {
    let fix = "a rate in bit, kbit, mbit or gbit per second, e.g. 250kbit or 1.5mbit";
    let (number, unit) =
        number_and_unit(value).ok_or_else(|| condition_error("rate", value, fix))?;
    let scale = match unit.to_ascii_lowercase().as_str() {
        "bit" => 1.0,
        "kbit" => 1e3,
        "mbit" => 1e6,
        "gbit" => 1e9,
        "kbps" | "mbps" | "gbps" | "bps" => {
            return Err(condition_error(
                "rate",
                value,
                format!(
                    "write bits per second, e.g. {number}{} (tc reads {unit} as bytes per second)",
                    unit.to_ascii_lowercase().replace("bps", "bit")
                ),
            ))
        }
        _ => return Err(condition_error("rate", value, fix)),
    };
    let rate = (number * scale).round();
    if !(MIN_RATE_BIT_S as f64..=MAX_RATE_BIT_S as f64).contains(&rate) {
        return Err(condition_error(
            "rate",
            value,
            format!(
                "between {} and {}",
                format_rate(MIN_RATE_BIT_S),
                format_rate(MAX_RATE_BIT_S)
            ),
        ));
    }
    Ok(rate as u64)
}

fn parse_loss(value: &str) -> Result<f64, LinkConditionError> {
    let Some(number) = value.strip_suffix('%') else {
        return Err(condition_error(
            "loss",
            value,
            "a percentage with its sign, e.g. loss=5%",
        ));
    };
    let percent: f64 = number
        .trim()
        .parse()
        .ok()
        .filter(|p: &f64| p.is_finite())
        .ok_or_else(|| condition_error("loss", value, "a number from 0 to 100, then %"))?;
    if !(0.0..=100.0).contains(&percent) {
        return Err(condition_error("loss", value, "from 0% to 100%"));
    }
    let hundredths = percent * 100.0;
    if (hundredths - hundredths.round()).abs() > 1e-6 {
        return Err(condition_error(
            "loss",
            value,
            "at most two decimals (packets are dropped in steps of 0.01 %)",
        ));
    }
    Ok(percent)
}

fn parse_delay(value: &str) -> Result<f64, LinkConditionError> {
    let fix = "a delay in us, ms or s, e.g. delay=50ms";
    let (number, unit) =
        number_and_unit(value).ok_or_else(|| condition_error("delay", value, fix))?;
    let ms = match unit {
        "us" => number / 1e3,
        "ms" => number,
        "s" => number * 1e3,
        _ => return Err(condition_error("delay", value, fix)),
    };
    if ms > MAX_DELAY_MS {
        return Err(condition_error(
            "delay",
            value,
            format!("at most {} s", MAX_DELAY_MS / 1e3),
        ));
    }
    Ok(ms)
}

/// The probability that a packet from a host with `from` conditions to one with `to`
/// conditions is lost: it crosses the sender's uplink and the receiver's downlink.
pub fn path_loss(from: &LinkConditions, to: &LinkConditions) -> f64 {
    1.0 - (1.0 - from.loss_probability()) * (1.0 - to.loss_probability())
}

/// When a receiver may hand on a message that left its sender at `sent_ns` and arrived at
/// `arrived_ns` (CLOCK_MONOTONIC of one machine) over a path that adds `path_delay_ns` (the
/// sender's link delay plus the receiver's): `sent_ns + path_delay_ns`, and never later than
/// that delay after its arrival, so that a sender whose clock is another machine's cannot hold
/// a message for longer than the path's delay. Without a delay, at once.
pub fn release_at_ns(sent_ns: u64, arrived_ns: u64, path_delay_ns: u64) -> u64 {
    if path_delay_ns == 0 {
        return arrived_ns;
    }
    sent_ns
        .saturating_add(path_delay_ns)
        .min(arrived_ns.saturating_add(path_delay_ns))
}

/// Every `--link` of a command: conditions for all hosts, and per host (`NAME:conditions`),
/// whose fields override the all-hosts ones field by field.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct LinkSpecs {
    /// Conditions of every host's link.
    pub all: LinkConditions,
    /// Overrides for named hosts, in the order given.
    pub per_host: Vec<(String, LinkConditions)>,
}

impl LinkSpecs {
    /// Parses each `--link` value: `CONDITIONS` or `HOST:CONDITIONS`.
    pub fn parse<S: AsRef<str>>(values: &[S]) -> Result<LinkSpecs, LinkConditionError> {
        let mut specs = LinkSpecs::default();
        for value in values {
            let value = value.as_ref();
            match value.split_once(':') {
                Some((host, conditions)) if !host.contains('=') => {
                    let host = host.trim();
                    if host.is_empty() {
                        return Err(condition_error(
                            "HOST:",
                            value,
                            "name a host before the colon, or leave the colon out for every host",
                        ));
                    }
                    let parsed = LinkConditions::parse(conditions)?;
                    match specs.per_host.iter_mut().find(|(name, _)| name == host) {
                        Some((_, existing)) => *existing = existing.overridden_by(&parsed),
                        None => specs.per_host.push((host.to_string(), parsed)),
                    }
                }
                _ => specs.all = specs.all.overridden_by(&LinkConditions::parse(value)?),
            }
        }
        Ok(specs)
    }

    /// The conditions of host `name`.
    pub fn for_host(&self, name: &str) -> LinkConditions {
        match self.per_host.iter().find(|(host, _)| host == name) {
            Some((_, own)) => self.all.overridden_by(own),
            None => self.all,
        }
    }

    /// Refuses a `HOST:` prefix that names none of `hosts`.
    pub fn check_hosts<S: AsRef<str>>(&self, hosts: &[S]) -> Result<(), LinkConditionError> {
        for (name, _) in &self.per_host {
            if !hosts.iter().any(|h| h.as_ref() == name) {
                let known: Vec<&str> = hosts.iter().map(|h| h.as_ref()).collect();
                return Err(condition_error(
                    "HOST:",
                    name.as_str(),
                    format!("no host has that name; the hosts are {}", known.join(", ")),
                ));
            }
        }
        Ok(())
    }
}

/// What a testbed's names are made of: the process that owns it and its subnet byte (unique
/// among the live testbeds of the machine when it was made). Namespaces are
/// `uavbs-PID-SUBNET-net` (the bridge) and `uavbs-PID-SUBNET-hI` (host I).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub struct TestbedTag {
    /// The process that made the testbed and removes it.
    pub owner_pid: u32,
    /// The third byte of its addresses, 1..=254.
    pub subnet: u8,
}

/// What a testbed namespace holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NamespaceRole {
    /// The bridge every host's link joins.
    Bridge,
    /// Host `index`.
    Host(usize),
}

impl TestbedTag {
    /// `uavbs-PID-SUBNET`, the start of every name of this testbed.
    pub fn name(&self) -> String {
        format!("{NAMESPACE_PREFIX}{}-{}", self.owner_pid, self.subnet)
    }

    /// The namespace that holds the bridge.
    pub fn bridge_namespace(&self) -> String {
        format!("{}-net", self.name())
    }

    /// The namespace of host `index`.
    pub fn host_namespace(&self, index: usize) -> String {
        format!("{}-h{index}", self.name())
    }

    /// The nftables table of this testbed (in each host namespace), and its partition table.
    pub fn nft_table(&self) -> String {
        format!("uavbs_{}_{}", self.owner_pid, self.subnet)
    }

    /// The table that cuts a partitioned host's link.
    pub fn nft_partition_table(&self) -> String {
        format!("{}_cut", self.nft_table())
    }

    /// The address of host `index` (`10.231.SUBNET.index+1`).
    pub fn host_address(&self, index: usize) -> Ipv4Addr {
        assert!(index < MAX_HOSTS, "a testbed has at most {MAX_HOSTS} hosts");
        Ipv4Addr::new(
            ADDRESS_BASE[0],
            ADDRESS_BASE[1],
            self.subnet,
            (index + 1) as u8,
        )
    }

    /// The testbed and role of a namespace name, if it is one a testbed makes.
    pub fn parse_namespace(name: &str) -> Option<(TestbedTag, NamespaceRole)> {
        let rest = name.strip_prefix(NAMESPACE_PREFIX)?;
        let mut parts = rest.splitn(3, '-');
        let pid_text = parts.next()?;
        let subnet_text = parts.next()?;
        let role_text = parts.next()?;
        let canonical = |t: &str| !t.is_empty() && t.bytes().all(|b| b.is_ascii_digit());
        if !canonical(pid_text) || !canonical(subnet_text) {
            return None;
        }
        let tag = TestbedTag {
            owner_pid: pid_text.parse().ok()?,
            subnet: subnet_text.parse().ok().filter(|s| (1..=254).contains(s))?,
        };
        let role = if role_text == "net" {
            NamespaceRole::Bridge
        } else {
            let index_text = role_text.strip_prefix('h')?;
            if !canonical(index_text) {
                return None;
            }
            NamespaceRole::Host(index_text.parse().ok()?)
        };
        // Only the exact names this module makes, so that no other namespace is touched.
        let remade = match role {
            NamespaceRole::Bridge => tag.bridge_namespace(),
            NamespaceRole::Host(i) => tag.host_namespace(i),
        };
        (remade == name).then_some((tag, role))
    }

    /// The lowest subnet byte that none of `in_use` has, if one is left.
    pub fn free_subnet(in_use: impl IntoIterator<Item = u8>) -> Option<u8> {
        let mut used = [false; 256];
        for subnet in in_use {
            used[subnet as usize] = true;
        }
        (1..=254u8).find(|s| !used[*s as usize])
    }
}

impl fmt::Display for TestbedTag {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.name())
    }
}

/// The kernel facility (or the simulation) that carries a condition.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Mechanism {
    /// `tc qdisc … netem`: delay and loss in the kernel.
    Netem,
    /// `tc qdisc … tbf`: the token-bucket rate cap.
    Tbf,
    /// An nftables rule `numgen random mod 10000 < N drop`.
    Nftables,
    /// Not applied by the kernel: the simulated link model at the Zenoh link must add it.
    Simulated,
}

impl Mechanism {
    /// As summary.json writes it.
    pub fn name(self) -> &'static str {
        match self {
            Mechanism::Netem => "netem",
            Mechanism::Tbf => "tbf",
            Mechanism::Nftables => "nftables",
            Mechanism::Simulated => "simulated",
        }
    }
}

/// Which condition.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ConditionKind {
    Rate,
    Loss,
    Delay,
}

impl ConditionKind {
    /// As `--link` writes it.
    pub fn name(self) -> &'static str {
        match self {
            ConditionKind::Rate => "rate",
            ConditionKind::Loss => "loss",
            ConditionKind::Delay => "delay",
        }
    }
}

/// One condition of one host's link and what carries it (both directions).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AppliedCondition {
    pub condition: ConditionKind,
    /// As `--link` writes it: `250kbit`, `5%`, `50ms`.
    pub value: String,
    pub mechanism: Mechanism,
    /// When it starts to act (written only when not at setup).
    #[serde(default, skip_serializing_if = "ConditionStart::is_setup")]
    pub starts: ConditionStart,
}

/// When a condition of a test host's link starts to act.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ConditionStart {
    /// As the link is made, before any host runs.
    #[default]
    Setup,
    /// Once the fleet has started (the ground host's tick 0): a loss held until then, because
    /// Zenoh over UDP sends a session's handshake and declarations once, unrepeated, and a
    /// host whose declarations were lost would never hear the fleet.
    FleetStart,
}

impl ConditionStart {
    pub fn is_setup(&self) -> bool {
        *self == ConditionStart::Setup
    }
}

/// Which mechanism carries each condition of `conditions`, given whether the kernel has netem
/// and when the loss starts: the rate is always tbf's; with netem, delay and loss are netem's;
/// without it, loss is nftables' and delay is left to the simulated link model. A loss held
/// until the fleet's start is nftables' either way (rules replaced in flight).
pub fn mechanisms(
    conditions: &LinkConditions,
    netem_available: bool,
    loss_starts: ConditionStart,
) -> Vec<AppliedCondition> {
    let mut applied = Vec::new();
    if let Some(rate) = conditions.rate_bit_s {
        applied.push(AppliedCondition {
            condition: ConditionKind::Rate,
            value: format_rate(rate),
            mechanism: Mechanism::Tbf,
            starts: ConditionStart::Setup,
        });
    }
    if let Some(loss) = conditions.loss_percent {
        applied.push(AppliedCondition {
            condition: ConditionKind::Loss,
            value: format!("{loss}%"),
            mechanism: if netem_available && loss_starts.is_setup() {
                Mechanism::Netem
            } else {
                Mechanism::Nftables
            },
            starts: loss_starts,
        });
    }
    if let Some(delay) = conditions.delay_ms {
        applied.push(AppliedCondition {
            condition: ConditionKind::Delay,
            value: format!("{delay}ms"),
            mechanism: if netem_available {
                Mechanism::Netem
            } else {
                Mechanism::Simulated
            },
            starts: ConditionStart::Setup,
        });
    }
    applied
}

/// One host of a testbed as `summary.json` records it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HostReport {
    pub name: String,
    pub namespace: String,
    pub address: Ipv4Addr,
    /// The conditions asked for (`rate=…,loss=…`, or `ideal`).
    pub link: String,
    pub applied: Vec<AppliedCondition>,
}

/// A testbed as `summary.json` records it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TestbedReport {
    /// `uavbs-PID-SUBNET`.
    pub tag: String,
    /// Whether the kernel has the netem qdisc (probed once per process).
    pub netem_available: bool,
    pub hosts: Vec<HostReport>,
}

impl TestbedReport {
    /// Every condition the kernel does not apply, which the simulated link model must.
    pub fn simulated(&self) -> impl Iterator<Item = (&HostReport, &AppliedCondition)> {
        self.hosts.iter().flat_map(|h| {
            h.applied
                .iter()
                .filter(|a| a.mechanism == Mechanism::Simulated)
                .map(move |a| (h, a))
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_message_is_released_after_the_path_delay_from_its_sending() {
        let ms = 1_000_000;
        // Sent at 10 ms, arrived 1 ms later over a 50 ms path: released at 60 ms.
        assert_eq!(release_at_ns(10 * ms, 11 * ms, 50 * ms), 60 * ms);
        // Already later than the delay when it arrived: at once (at its due time, past).
        assert_eq!(release_at_ns(10 * ms, 70 * ms, 50 * ms), 60 * ms);
        // No delay: at arrival, whatever the sender's clock says.
        assert_eq!(release_at_ns(u64::MAX, 5 * ms, 0), 5 * ms);
        // A sender clock far ahead (another machine): held for the delay after arrival only.
        assert_eq!(release_at_ns(u64::MAX - ms, 5 * ms, 50 * ms), 55 * ms);
    }

    #[test]
    fn parses_the_three_conditions_in_tc_units() {
        let c = LinkConditions::parse("rate=250kbit,loss=5%,delay=50ms").unwrap();
        assert_eq!(c.rate_bit_s, Some(250_000));
        assert_eq!(c.loss_percent, Some(5.0));
        assert_eq!(c.delay_ms, Some(50.0));
        assert_eq!(c.to_string(), "rate=250kbit,loss=5%,delay=50ms");
        assert_eq!(LinkConditions::parse(&c.to_string()).unwrap(), c);
        let c = LinkConditions::parse(" rate = 1.5mbit , delay=0.2s").unwrap();
        assert_eq!(c.rate_bit_s, Some(1_500_000));
        assert_eq!(c.delay_ms, Some(200.0));
        assert_eq!(c.loss_percent, None);
        assert_eq!(
            LinkConditions::parse("delay=500us").unwrap().delay_ms,
            Some(0.5)
        );
        assert!(
            (LinkConditions::parse("loss=0.25%")
                .unwrap()
                .loss_probability()
                - 0.0025)
                .abs()
                < 1e-15
        );
        assert_eq!(LinkConditions::default().to_string(), "ideal");
    }

    #[test]
    fn errors_name_the_field_the_value_and_the_fix() {
        let cases = [
            ("rate=250", "rate", "kbit"),
            ("rate=64kbps", "rate", "64kbit"),
            ("rate=10bit", "rate", "between 1kbit"),
            ("loss=5", "loss", "with its sign"),
            ("loss=120%", "loss", "from 0% to 100%"),
            ("loss=0.125%", "loss", "two decimals"),
            ("delay=50", "delay", "us, ms or s"),
            ("delay=2min", "delay", "us, ms or s"),
            ("delay=90s", "delay", "at most 60 s"),
            ("jitter=5ms", "jitter", "rate (e.g. 250kbit)"),
            ("rate=1mbit,rate=2mbit", "rate", "twice"),
            ("rate", "rate", "key=value"),
            ("", "conditions", "key=value"),
        ];
        for (text, field, fix) in cases {
            let e = LinkConditions::parse(text).unwrap_err();
            assert_eq!(e.field, field, "{text}");
            assert!(e.fix.contains(fix), "{text}: {e}");
            assert!(
                e.to_string().starts_with(&format!("--link {field}=")),
                "{e}"
            );
        }
    }

    #[test]
    fn per_host_conditions_override_the_common_ones_field_by_field() {
        let specs =
            LinkSpecs::parse(&["rate=1mbit,loss=1%", "air-2:loss=5%", "air-2:delay=10ms"]).unwrap();
        assert_eq!(specs.for_host("ground").to_string(), "rate=1mbit,loss=1%");
        assert_eq!(
            specs.for_host("air-2").to_string(),
            "rate=1mbit,loss=5%,delay=10ms"
        );
        assert!(specs.check_hosts(&["ground", "air-2"]).is_ok());
        let e = specs.check_hosts(&["ground", "air-1"]).unwrap_err();
        assert_eq!(e.value, "air-2");
        assert!(e.fix.contains("ground, air-1"), "{e}");
        assert_eq!(
            LinkSpecs::parse(&[":rate=1mbit"]).unwrap_err().field,
            "HOST:"
        );
    }

    #[test]
    fn path_loss_compounds_uplink_and_downlink() {
        let lossy = LinkConditions::parse("loss=20%").unwrap();
        let ideal = LinkConditions::default();
        assert!((path_loss(&lossy, &ideal) - 0.2).abs() < 1e-12);
        assert!((path_loss(&ideal, &lossy) - 0.2).abs() < 1e-12);
        assert!((path_loss(&lossy, &lossy) - 0.36).abs() < 1e-12);
    }

    #[test]
    fn names_round_trip_and_nothing_else_parses() {
        let tag = TestbedTag {
            owner_pid: 4242,
            subnet: 7,
        };
        assert_eq!(tag.bridge_namespace(), "uavbs-4242-7-net");
        assert_eq!(tag.host_namespace(3), "uavbs-4242-7-h3");
        assert_eq!(tag.host_address(0), Ipv4Addr::new(10, 231, 7, 1));
        assert_eq!(tag.host_address(253), Ipv4Addr::new(10, 231, 7, 254));
        assert_eq!(
            TestbedTag::parse_namespace("uavbs-4242-7-h3"),
            Some((tag, NamespaceRole::Host(3)))
        );
        assert_eq!(
            TestbedTag::parse_namespace("uavbs-4242-7-net"),
            Some((tag, NamespaceRole::Bridge))
        );
        for other in [
            "uavbs-4242-7",
            "uavbs-4242-0-h1",
            "uavbs-4242-255-h1",
            "uavbs-4242-07-h1",
            "uavbs-4242-7-h01",
            "uavbs-4242-7-hx",
            "uavbs-x-7-h1",
            "uavbs-4242-7-h1-extra",
            "other-4242-7-h1",
            "uavbs--7-h1",
        ] {
            assert_eq!(TestbedTag::parse_namespace(other), None, "{other}");
        }
    }

    #[test]
    fn the_free_subnet_is_the_lowest_unused() {
        assert_eq!(TestbedTag::free_subnet([]), Some(1));
        assert_eq!(TestbedTag::free_subnet([1, 2, 4]), Some(3));
        assert_eq!(TestbedTag::free_subnet(1..=254), None);
    }

    #[test]
    fn without_netem_loss_is_nftables_and_delay_is_simulated() {
        let c = LinkConditions::parse("rate=250kbit,loss=5%,delay=50ms").unwrap();
        let kinds = |netem| {
            mechanisms(&c, netem, ConditionStart::Setup)
                .into_iter()
                .map(|a| (a.condition, a.mechanism))
                .collect::<Vec<_>>()
        };
        assert_eq!(
            kinds(false),
            [
                (ConditionKind::Rate, Mechanism::Tbf),
                (ConditionKind::Loss, Mechanism::Nftables),
                (ConditionKind::Delay, Mechanism::Simulated)
            ]
        );
        assert_eq!(
            kinds(true),
            [
                (ConditionKind::Rate, Mechanism::Tbf),
                (ConditionKind::Loss, Mechanism::Netem),
                (ConditionKind::Delay, Mechanism::Netem)
            ]
        );
        let json = serde_json::to_string(&mechanisms(&c, false, ConditionStart::Setup)[2]).unwrap();
        assert_eq!(
            json,
            r#"{"condition":"delay","value":"50ms","mechanism":"simulated"}"#
        );
        // A loss held until the fleet's start is the in-flight nftables rules, netem or not.
        for netem in [false, true] {
            let held = mechanisms(&c, netem, ConditionStart::FleetStart);
            assert_eq!(held[1].mechanism, Mechanism::Nftables);
            assert_eq!(
                serde_json::to_string(&held[1]).unwrap(),
                r#"{"condition":"loss","value":"5%","mechanism":"nftables","starts":"fleet_start"}"#
            );
            assert_eq!(held[2].starts, ConditionStart::Setup);
        }
    }
}
