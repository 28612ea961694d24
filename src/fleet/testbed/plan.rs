//! The commands that make a testbed and condition its links, as data: what [`super::system`]
//! runs, and what the unit tests below read without running anything.
//!
//! Layout (nothing in the root namespace):
//!
//! ```text
//!  uavbs-PID-S-h0          uavbs-PID-S-net             uavbs-PID-S-h1
//!  eth0 10.231.S.1/24 ══ h0 ─┐                 ┌─ h1 ══ eth0 10.231.S.2/24
//!  lo                        └──── br0 ────────┘          lo
//! ```
//!
//! Each `══` is a veth pair made inside the bridge namespace with its far end put straight
//! into the host's, so no interface ever appears in the root namespace.
use crate::core::testbed::{LinkConditions, TestbedTag};

/// The host-side interface in every host namespace.
pub const HOST_DEVICE: &str = "eth0";
/// The bridge in the bridge namespace.
pub const BRIDGE_DEVICE: &str = "br0";
/// The smallest token bucket: two full Ethernet frames, so a frame always fits.
pub const MIN_BURST_BYTES: u64 = 3_028;
/// The bucket holds this much of the rate, when that is more than [`MIN_BURST_BYTES`].
pub const BURST_S: f64 = 0.01;
/// The queue behind the bucket holds this much of the rate (at least two buckets).
pub const QUEUE_S: f64 = 0.1;

/// One command: a program, its arguments and what it reads on stdin.
#[derive(Debug, Clone, PartialEq)]
pub struct Step {
    pub program: &'static str,
    pub args: Vec<String>,
    pub stdin: Option<String>,
}

impl Step {
    /// `ip ARGS` in the root namespace (namespace management only).
    pub fn ip_root<S: Into<String>>(args: impl IntoIterator<Item = S>) -> Step {
        Step {
            program: "ip",
            args: args.into_iter().map(Into::into).collect(),
            stdin: None,
        }
    }

    /// `ip -n NAMESPACE ARGS`.
    pub fn ip<S: Into<String>>(namespace: &str, args: impl IntoIterator<Item = S>) -> Step {
        let mut all = vec!["-n".to_string(), namespace.to_string()];
        all.extend(args.into_iter().map(Into::into));
        Step {
            program: "ip",
            args: all,
            stdin: None,
        }
    }

    /// `tc -n NAMESPACE ARGS`.
    pub fn tc<S: Into<String>>(namespace: &str, args: impl IntoIterator<Item = S>) -> Step {
        Step {
            program: "tc",
            ..Step::ip(namespace, args)
        }
    }

    /// `nft -f -` inside `namespace`, reading `script` (nft has no namespace option).
    pub fn nft(namespace: &str, script: String) -> Step {
        Step {
            program: "ip",
            args: ["netns", "exec", namespace, "nft", "-f", "-"]
                .map(String::from)
                .to_vec(),
            stdin: Some(script),
        }
    }

    /// The command line, for error messages.
    pub fn command_line(&self) -> String {
        let mut line = self.program.to_string();
        for arg in &self.args {
            line.push(' ');
            line.push_str(arg);
        }
        if let Some(stdin) = &self.stdin {
            line.push_str(" <<< ");
            line.push_str(&stdin.split_whitespace().collect::<Vec<_>>().join(" "));
        }
        line
    }
}

/// The bridge-side end of host `index`'s veth pair.
pub fn bridge_port(index: usize) -> String {
    format!("h{index}")
}

/// The bridge namespace with its bridge up.
pub fn bridge_steps(tag: &TestbedTag) -> Vec<Step> {
    let bridge = tag.bridge_namespace();
    let bridge = bridge.as_str();
    vec![
        Step::ip_root(["netns", "add", bridge]),
        Step::ip(bridge, ["link", "set", "lo", "up"]),
        Step::ip(bridge, ["link", "add", BRIDGE_DEVICE, "type", "bridge"]),
        Step::ip(bridge, ["link", "set", BRIDGE_DEVICE, "up"]),
    ]
}

/// Host `index`: its namespace, its veth pair to the bridge, its address, loopback up.
pub fn host_steps(tag: &TestbedTag, index: usize) -> Vec<Step> {
    let bridge = tag.bridge_namespace();
    let host = tag.host_namespace(index);
    let port = bridge_port(index);
    let address = format!("{}/24", tag.host_address(index));
    let (bridge, host, port, address) = (
        bridge.as_str(),
        host.as_str(),
        port.as_str(),
        address.as_str(),
    );
    vec![
        Step::ip_root(["netns", "add", host]),
        Step::ip(
            bridge,
            [
                "link",
                "add",
                port,
                "type",
                "veth",
                "peer",
                "name",
                HOST_DEVICE,
                "netns",
                host,
            ],
        ),
        Step::ip(bridge, ["link", "set", port, "master", BRIDGE_DEVICE, "up"]),
        Step::ip(host, ["addr", "add", address, "dev", HOST_DEVICE]),
        Step::ip(host, ["link", "set", HOST_DEVICE, "up"]),
        Step::ip(host, ["link", "set", "lo", "up"]),
    ]
}

/// Token-bucket sizes for `rate_bit_s`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TokenBucket {
    pub burst_bytes: u64,
    pub limit_bytes: u64,
}

impl TokenBucket {
    pub fn for_rate(rate_bit_s: u64) -> TokenBucket {
        let bytes_per_s = rate_bit_s as f64 / 8.0;
        let burst_bytes = ((bytes_per_s * BURST_S) as u64).max(MIN_BURST_BYTES);
        let limit_bytes = ((bytes_per_s * QUEUE_S) as u64).max(2 * burst_bytes);
        TokenBucket {
            burst_bytes,
            limit_bytes,
        }
    }

    /// `tbf rate … burst … limit …`.
    fn args(&self, rate_bit_s: u64) -> Vec<String> {
        vec![
            "tbf".into(),
            "rate".into(),
            format!("{rate_bit_s}bit"),
            "burst".into(),
            self.burst_bytes.to_string(),
            "limit".into(),
            self.limit_bytes.to_string(),
        ]
    }
}

/// The qdiscs of one device (one direction of a host's link): netem at the root when the
/// kernel has it and delay or loss is asked for, with tbf beneath it for the rate; tbf alone
/// otherwise.
fn qdisc_steps(
    namespace: &str,
    device: &str,
    conditions: &LinkConditions,
    netem: bool,
) -> Vec<Step> {
    let mut steps = Vec::new();
    let mut netem_args: Vec<String> = Vec::new();
    if netem {
        if let Some(delay) = conditions.delay_ms {
            netem_args.extend(["delay".into(), format!("{delay}ms")]);
        }
        if let Some(loss) = conditions.loss_percent {
            netem_args.extend(["loss".into(), format!("{loss}%")]);
        }
    }
    let tbf = conditions
        .rate_bit_s
        .map(|rate| TokenBucket::for_rate(rate).args(rate));
    let base = ["qdisc", "add", "dev", device].map(String::from);
    if !netem_args.is_empty() {
        let mut args = base.to_vec();
        args.extend(["root", "handle", "1:", "netem"].map(String::from));
        args.extend(netem_args);
        steps.push(Step::tc(namespace, args));
        if let Some(tbf) = tbf {
            let mut args = base.to_vec();
            args.extend(["parent", "1:1", "handle", "10:"].map(String::from));
            args.extend(tbf);
            steps.push(Step::tc(namespace, args));
        }
    } else if let Some(tbf) = tbf {
        let mut args = base.to_vec();
        args.push("root".into());
        args.extend(tbf);
        steps.push(Step::tc(namespace, args));
    }
    steps
}

/// What sets host `index`'s random loss to `loss_percent`, each direction, in steps of
/// 0.01 % (`numgen random mod 10000`), in two nftables transactions that replace what was
/// there (0: no loss). What the host sends is dropped on its way into the bridge (a `netdev`
/// ingress hook on its bridge port, in the bridge namespace), not in the host's own output
/// path: a drop there fails the sender's UDP `sendto` with EPERM, which Zenoh takes for a
/// dead link and closes. What it receives is dropped at its input hook, which no sender sees.
pub fn set_loss_steps(tag: &TestbedTag, index: usize, loss_percent: f64) -> Vec<Step> {
    let threshold = (loss_percent * 100.0).round() as u32;
    let host_table = tag.nft_table();
    let port = bridge_port(index);
    let port_table = format!("{}_{port}", tag.nft_table());
    // Declaring a table first makes its delete succeed whether or not it existed.
    let mut downlink = format!("add table inet {host_table}\ndelete table inet {host_table}\n");
    let mut uplink = format!("add table netdev {port_table}\ndelete table netdev {port_table}\n");
    if threshold > 0 {
        downlink.push_str(&format!(
            "table inet {host_table} {{\n\tchain downlink {{ type filter hook input priority 0; \
             policy accept; iifname \"{HOST_DEVICE}\" numgen random mod 10000 < {threshold} drop; }}\n}}\n"
        ));
        uplink.push_str(&format!(
            "table netdev {port_table} {{\n\tchain uplink {{ type filter hook ingress device \"{port}\" \
             priority 0; policy accept; numgen random mod 10000 < {threshold} drop; }}\n}}\n"
        ));
    }
    vec![
        Step::nft(&tag.host_namespace(index), downlink),
        Step::nft(&tag.bridge_namespace(), uplink),
    ]
}

/// Everything that conditions host `index`'s link: each direction's qdiscs (the host's
/// `eth0` egress is its uplink, the bridge port's egress its downlink) and, without netem,
/// the nftables loss tables ([`set_loss_steps`]).
pub fn condition_steps(
    tag: &TestbedTag,
    index: usize,
    conditions: &LinkConditions,
    netem: bool,
) -> Vec<Step> {
    let host = tag.host_namespace(index);
    let mut steps = qdisc_steps(&host, HOST_DEVICE, conditions, netem);
    steps.extend(qdisc_steps(
        &tag.bridge_namespace(),
        &bridge_port(index),
        conditions,
        netem,
    ));
    if let (Some(loss), false) = (conditions.loss_percent, netem) {
        steps.extend(set_loss_steps(tag, index, loss));
    }
    steps
}

/// How a partition cuts a host off.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Partition {
    /// Every packet of the host's link dropped, both directions (nftables): silence, as a
    /// radio out of range; sockets see no error.
    Drop,
    /// The bridge end of the host's link down: the host loses carrier, as an unplugged cable.
    LinkDown,
}

/// What cuts host `index` off.
pub fn partition_steps(tag: &TestbedTag, index: usize, kind: Partition) -> Vec<Step> {
    match kind {
        Partition::Drop => {
            let table = tag.nft_partition_table();
            let port = bridge_port(index);
            // Ahead of the loss tables (priority −100 < 0), so that nothing gets through; what
            // the host sends is dropped in the bridge, where its sockets see no error (as
            // for the loss, [`set_loss_steps`]).
            vec![
                Step::nft(
                    &tag.host_namespace(index),
                    format!(
                        "table inet {table} {{\n\tchain downlink {{ type filter hook input \
                         priority -100; policy accept; iifname \"{HOST_DEVICE}\" drop; }}\n}}\n"
                    ),
                ),
                Step::nft(
                    &tag.bridge_namespace(),
                    format!(
                        "table netdev {table}_{port} {{\n\tchain uplink {{ type filter hook \
                         ingress device \"{port}\" priority -100; policy accept; drop; }}\n}}\n"
                    ),
                ),
            ]
        }
        Partition::LinkDown => vec![Step::ip(
            &tag.bridge_namespace(),
            ["link", "set", bridge_port(index).as_str(), "down"],
        )],
    }
}

/// What undoes [`partition_steps`].
pub fn restore_steps(tag: &TestbedTag, index: usize, kind: Partition) -> Vec<Step> {
    match kind {
        Partition::Drop => {
            let (cut, port) = (tag.nft_partition_table(), bridge_port(index));
            // Declaring each table first makes its delete succeed whether or not it exists, so
            // a restore also clears a partition that went in halfway.
            vec![
                Step::nft(
                    &tag.host_namespace(index),
                    format!("add table inet {cut}\ndelete table inet {cut}\n"),
                ),
                Step::nft(
                    &tag.bridge_namespace(),
                    format!("add table netdev {cut}_{port}\ndelete table netdev {cut}_{port}\n"),
                ),
            ]
        }
        Partition::LinkDown => vec![Step::ip(
            &tag.bridge_namespace(),
            ["link", "set", bridge_port(index).as_str(), "up"],
        )],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const TAG: TestbedTag = TestbedTag {
        owner_pid: 99,
        subnet: 5,
    };

    fn lines(steps: &[Step]) -> Vec<String> {
        steps.iter().map(Step::command_line).collect()
    }

    #[test]
    fn a_host_is_made_inside_its_namespace_and_the_bridges() {
        assert_eq!(
            lines(&host_steps(&TAG, 2)),
            [
                "ip netns add uavbs-99-5-h2",
                "ip -n uavbs-99-5-net link add h2 type veth peer name eth0 netns uavbs-99-5-h2",
                "ip -n uavbs-99-5-net link set h2 master br0 up",
                "ip -n uavbs-99-5-h2 addr add 10.231.5.3/24 dev eth0",
                "ip -n uavbs-99-5-h2 link set eth0 up",
                "ip -n uavbs-99-5-h2 link set lo up",
            ]
        );
        // Every interface command names a testbed namespace: none touches the root one.
        for step in bridge_steps(&TAG).iter().chain(&host_steps(&TAG, 0)) {
            let line = step.command_line();
            assert!(
                line.starts_with("ip netns add uavbs-99-5-")
                    || line.starts_with("ip -n uavbs-99-5-"),
                "{line}"
            );
        }
    }

    #[test]
    fn without_netem_rate_is_tbf_both_ways_and_loss_the_in_flight_tables() {
        let c = LinkConditions::parse("rate=1mbit,loss=20%,delay=50ms").unwrap();
        let steps = condition_steps(&TAG, 1, &c, false);
        assert_eq!(
            lines(&steps[..2]),
            [
                "tc -n uavbs-99-5-h1 qdisc add dev eth0 root tbf rate 1000000bit burst 3028 limit 12500",
                "tc -n uavbs-99-5-net qdisc add dev h1 root tbf rate 1000000bit burst 3028 limit 12500",
            ]
        );
        assert_eq!(steps.len(), 4, "delay is not applied without netem");
        assert_eq!(steps[2..], set_loss_steps(&TAG, 1, 20.0));
    }

    #[test]
    fn with_netem_delay_and_loss_are_netems_with_tbf_beneath() {
        let c = LinkConditions::parse("rate=250kbit,loss=5%,delay=50ms").unwrap();
        assert_eq!(
            lines(&condition_steps(&TAG, 0, &c, true)),
            [
                "tc -n uavbs-99-5-h0 qdisc add dev eth0 root handle 1: netem delay 50ms loss 5%",
                "tc -n uavbs-99-5-h0 qdisc add dev eth0 parent 1:1 handle 10: tbf rate 250000bit burst 3028 limit 6056",
                "tc -n uavbs-99-5-net qdisc add dev h0 root handle 1: netem delay 50ms loss 5%",
                "tc -n uavbs-99-5-net qdisc add dev h0 parent 1:1 handle 10: tbf rate 250000bit burst 3028 limit 6056",
            ]
        );
        assert!(condition_steps(&TAG, 0, &LinkConditions::default(), true).is_empty());
    }

    #[test]
    fn the_bucket_scales_with_the_rate_above_its_floor() {
        assert_eq!(
            TokenBucket::for_rate(100_000_000),
            TokenBucket {
                burst_bytes: 125_000,
                limit_bytes: 1_250_000
            }
        );
        let slow = TokenBucket::for_rate(64_000);
        assert_eq!(slow.burst_bytes, MIN_BURST_BYTES);
        assert_eq!(slow.limit_bytes, 2 * MIN_BURST_BYTES);
    }

    #[test]
    fn a_loss_set_in_flight_drops_the_uplink_in_the_bridge_and_the_downlink_at_input() {
        let steps = set_loss_steps(&TAG, 1, 20.0);
        assert_eq!(steps.len(), 2);
        let (host, bridge) = (&steps[0], &steps[1]);
        assert_eq!(host.args[2], TAG.host_namespace(1));
        assert_eq!(bridge.args[2], TAG.bridge_namespace());
        let host_script = host.stdin.as_deref().unwrap();
        let table = TAG.nft_table();
        assert!(host_script.starts_with(&format!(
            "add table inet {table}\ndelete table inet {table}\ntable inet {table} {{"
        )));
        assert!(host_script.contains("hook input"), "{host_script}");
        assert!(!host_script.contains("hook output"), "{host_script}");
        let bridge_script = bridge.stdin.as_deref().unwrap();
        assert!(
            bridge_script.contains("hook ingress device \"h1\""),
            "{bridge_script}"
        );
        for script in [host_script, bridge_script] {
            assert!(
                script.contains("numgen random mod 10000 < 2000 drop"),
                "{script}"
            );
        }
        let off = set_loss_steps(&TAG, 1, 0.0);
        assert!(off
            .iter()
            .all(|s| !s.stdin.as_deref().unwrap().contains("numgen")));
    }

    #[test]
    fn a_partition_is_undone_by_its_restore() {
        let cut = partition_steps(&TAG, 3, Partition::Drop);
        let scripts: Vec<&str> = cut.iter().map(|s| s.stdin.as_deref().unwrap()).collect();
        assert_eq!(cut[0].args[2], TAG.host_namespace(3));
        assert!(
            scripts[0].contains("table inet uavbs_99_5_cut") && scripts[0].contains("hook input")
        );
        assert_eq!(cut[1].args[2], TAG.bridge_namespace());
        assert!(
            scripts[1].contains("table netdev uavbs_99_5_cut_h3")
                && scripts[1].contains("hook ingress device \"h3\""),
            "{}",
            scripts[1]
        );
        assert!(scripts.iter().all(|s| !s.contains("hook output")));
        let restore: Vec<String> = restore_steps(&TAG, 3, Partition::Drop)
            .iter()
            .map(|s| s.stdin.clone().unwrap())
            .collect();
        assert_eq!(
            restore,
            [
                "add table inet uavbs_99_5_cut\ndelete table inet uavbs_99_5_cut\n",
                "add table netdev uavbs_99_5_cut_h3\ndelete table netdev uavbs_99_5_cut_h3\n"
            ]
        );
        assert_eq!(
            lines(&partition_steps(&TAG, 3, Partition::LinkDown)),
            ["ip -n uavbs-99-5-net link set h3 down"]
        );
        assert_eq!(
            lines(&restore_steps(&TAG, 3, Partition::LinkDown)),
            ["ip -n uavbs-99-5-net link set h3 up"]
        );
    }
}
