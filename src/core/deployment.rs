//! Where the roles of a fleet run when it spans several machines: the `[deployment]` table of a
//! configuration (the pure part: names, placement, endpoints and their validation). Without it
//! a fleet runs on one host.
//!
//! ```toml
//! [[deployment.hosts]]
//! name = "ground"                        # runs the coordinator
//! coordinator = true
//! listen = ["tcp/192.168.1.10:7447"]
//!
//! [[deployment.hosts]]
//! name = "air-1"                         # flies vehicles 0, 1 and 2 (their plant shard too)
//! vehicles = [0, 1, 2]
//! connect = ["tcp/192.168.1.10:7447"]
//! ```
use crate::core::config::{Problem, Problems};
use serde::{Deserialize, Serialize};

/// How endpoints start: the transports a fleet across hosts uses (TCP and UDP).
pub const TRANSPORTS: [&str; 2] = ["tcp/", "udp/"];
/// Longest host name (it becomes part of process and key names).
pub const MAX_HOST_NAME_LEN: usize = 32;

/// `[deployment]`: the hosts of a fleet across machines.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Deployment {
    /// One entry per machine (`[[deployment.hosts]]`): exactly one runs the coordinator, and
    /// every vehicle of the mission is placed on exactly one.
    pub hosts: Vec<Host>,
    /// Whether hosts also look for each other by UDP multicast on the local network. Default:
    /// off; hosts then meet only through the `listen` and `connect` endpoints written here.
    #[serde(default)]
    pub multicast_scouting: bool,
    /// Link conditions of the test hosts `uavbs run --engine net --net-hosts netns` makes, as
    /// `--link` writes them: `rate=250kbit,loss=5%,delay=50ms` for every host, `NAME:…` for
    /// one (its fields override the all-hosts ones); `--link` values come after these.
    /// Default: none (ideal links).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub links: Vec<String>,
}

/// `[[deployment.hosts]]`: one machine, what it runs and how it is reached.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Host {
    /// The name `uavbs node --host NAME` selects: 1 to 32 characters out of `A-Z a-z 0-9 _ -`.
    pub name: String,
    /// Whether this host runs the coordinator (the ground station). Default: false.
    #[serde(default)]
    pub coordinator: bool,
    /// The vehicles this host flies: their controllers and their airframes in this host's plant
    /// shard. Default: none.
    #[serde(default)]
    pub vehicles: Vec<u32>,
    /// Where this host accepts connections from the others, e.g. `tcp/192.168.1.10:7447` or
    /// `udp/192.168.1.10:7447`. Default: none (it only connects).
    #[serde(default)]
    pub listen: Vec<String>,
    /// The other hosts' listen endpoints this host connects to (retried until they answer, so
    /// hosts may start in any order). Default: none.
    #[serde(default)]
    pub connect: Vec<String>,
    /// One-way delay, ms, that this host's link adds to every message it sends and to every
    /// one it receives, applied by the receiving host in wall-clock time (a message between
    /// two hosts waits for the sum of their delays from its send stamp). For hosts whose
    /// network adds no delay of its own: test hosts in network namespaces on a kernel without
    /// netem (the launcher sets it from `links`). The stamps are CLOCK_MONOTONIC, so it is
    /// exact between hosts of one machine only. Default: none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub simulated_delay_ms: Option<f64>,
}

impl Host {
    /// [`Host::simulated_delay_ms`] as a duration (zero when none).
    pub fn simulated_delay(&self) -> std::time::Duration {
        std::time::Duration::from_secs_f64(self.simulated_delay_ms.unwrap_or(0.0).max(0.0) / 1e3)
    }
}

/// The name of the ground host of [`Deployment::on_one_machine`].
pub const GROUND_HOST: &str = "ground";

impl Deployment {
    /// A fleet of `vehicles` on one machine: the ground host listening on `ground_endpoint`
    /// and `air_hosts` air hosts (1..=vehicles) named `air-1`, `air-2`, ... connecting to it,
    /// each flying a block of consecutive vehicle ids, the blocks as even as possible.
    pub fn on_one_machine(vehicles: usize, air_hosts: usize, ground_endpoint: &str) -> Self {
        let air_hosts = air_hosts.clamp(1, vehicles.max(1));
        let mut hosts = vec![Host {
            name: GROUND_HOST.into(),
            coordinator: true,
            listen: vec![ground_endpoint.to_owned()],
            ..Host::default()
        }];
        hosts.extend((0..air_hosts).map(|k| {
            Host {
                name: format!("air-{}", k + 1),
                vehicles: (k * vehicles / air_hosts..(k + 1) * vehicles / air_hosts)
                    .map(|v| v as u32)
                    .collect(),
                connect: vec![ground_endpoint.to_owned()],
                ..Host::default()
            }
        }));
        Deployment {
            hosts,
            ..Deployment::default()
        }
    }

    /// The link conditions `links` asks for, every `HOST:` checked against the hosts.
    pub fn link_specs(
        &self,
    ) -> Result<crate::core::testbed::LinkSpecs, crate::core::testbed::LinkConditionError> {
        let specs = crate::core::testbed::LinkSpecs::parse(&self.links)?;
        specs.check_hosts(&self.host_names())?;
        Ok(specs)
    }

    /// The names of the hosts, as listed.
    pub fn host_names(&self) -> Vec<&str> {
        self.hosts.iter().map(|h| h.name.as_str()).collect()
    }

    /// The host named `name`.
    pub fn host(&self, name: &str) -> Option<&Host> {
        self.hosts.iter().find(|h| h.name == name)
    }

    /// The host that runs the coordinator.
    pub fn ground(&self) -> Option<&Host> {
        self.hosts.iter().find(|h| h.coordinator)
    }

    /// The host that flies `vehicle`.
    pub fn host_of(&self, vehicle: u32) -> Option<&Host> {
        self.hosts.iter().find(|h| h.vehicles.contains(&vehicle))
    }

    /// Reports every problem under `key` (`deployment`) for a mission of `vehicles` vehicles.
    pub fn check(&self, key: &str, vehicles: usize, problems: &mut Problems) {
        if self.hosts.is_empty() {
            problems.push(Problem::error(
                format!("{key}.hosts"),
                "[]",
                "list at least one host, one of them with coordinator = true",
            ));
            return;
        }
        let mut placed: Vec<Option<usize>> = vec![None; vehicles];
        for (i, host) in self.hosts.iter().enumerate() {
            let at = format!("{key}.hosts[{i}]");
            check_name(&at, &host.name, problems);
            if let Some(first) = self.hosts[..i].iter().position(|h| h.name == host.name) {
                problems.push(Problem::error(
                    format!("{at}.name"),
                    format!("{:?}", host.name),
                    format!("{key}.hosts[{first}] has the same name: give each host its own"),
                ));
            }
            for (j, &vehicle) in host.vehicles.iter().enumerate() {
                let field = format!("{at}.vehicles[{j}]");
                match placed.get_mut(vehicle as usize) {
                    None => problems.push(Problem::error(
                        field,
                        vehicle,
                        format!("must be a vehicle id below the fleet size {vehicles}"),
                    )),
                    Some(Some(other)) => problems.push(Problem::error(
                        field,
                        vehicle,
                        format!("already placed on {key}.hosts[{other}]: place each vehicle on one host"),
                    )),
                    Some(slot) => *slot = Some(i),
                }
            }
            if let Some(ms) = host.simulated_delay_ms {
                if !(0.0..=crate::core::testbed::MAX_DELAY_MS).contains(&ms) {
                    problems.push(Problem::error(
                        format!("{at}.simulated_delay_ms"),
                        ms,
                        format!(
                            "a delay from 0 to {} ms",
                            crate::core::testbed::MAX_DELAY_MS
                        ),
                    ));
                }
            }
            for (field, endpoints) in [("listen", &host.listen), ("connect", &host.connect)] {
                for (j, endpoint) in endpoints.iter().enumerate() {
                    if let Err(allowed) = check_endpoint(endpoint) {
                        problems.push(Problem::error(
                            format!("{at}.{field}[{j}]"),
                            format!("{endpoint:?}"),
                            allowed,
                        ));
                    }
                }
            }
        }
        for (i, link) in self.links.iter().enumerate() {
            if let Err(e) = crate::core::testbed::LinkSpecs::parse(&[link]) {
                problems.push(Problem::error(
                    format!("{key}.links[{i}]"),
                    format!("{link:?}"),
                    e.to_string(),
                ));
            }
        }
        if let Ok(specs) = crate::core::testbed::LinkSpecs::parse(&self.links) {
            if let Err(e) = specs.check_hosts(&self.host_names()) {
                problems.push(Problem::error(
                    format!("{key}.links"),
                    format!("{:?}", e.value),
                    e.to_string(),
                ));
            }
        }
        let grounds: Vec<usize> = (0..self.hosts.len())
            .filter(|&i| self.hosts[i].coordinator)
            .collect();
        if grounds.len() != 1 {
            problems.push(Problem::error(
                format!("{key}.hosts"),
                format!("{} hosts with coordinator = true", grounds.len()),
                "exactly one host runs the coordinator",
            ));
        }
        let unplaced: Vec<String> = (0..vehicles)
            .filter(|&v| placed[v].is_none())
            .map(|v| v.to_string())
            .collect();
        if !unplaced.is_empty() {
            problems.push(Problem::error(
                format!("{key}.hosts"),
                format!("vehicles {} on no host", unplaced.join(", ")),
                "place every vehicle of the mission in one host's `vehicles`",
            ));
        }
    }
}

fn check_name(at: &str, name: &str, problems: &mut Problems) {
    let ok = (1..=MAX_HOST_NAME_LEN).contains(&name.len())
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-');
    if !ok {
        problems.push(Problem::error(
            format!("{at}.name"),
            format!("{name:?}"),
            format!("1 to {MAX_HOST_NAME_LEN} characters out of A-Z a-z 0-9 _ -"),
        ));
    }
}

/// Whether `endpoint` names a transport this build has and an address; the reason if not.
pub fn check_endpoint(endpoint: &str) -> Result<(), String> {
    let Some(transport) = TRANSPORTS.iter().find(|t| endpoint.starts_with(*t)) else {
        return Err(
            "write tcp/ADDRESS:PORT or udp/ADDRESS:PORT (the TCP and UDP transports only)".into(),
        );
    };
    let address = &endpoint[transport.len()..];
    match address.rsplit_once(':') {
        Some((host, port)) if !host.is_empty() && port.parse::<u16>().is_ok() => Ok(()),
        _ => Err(format!(
            "{transport}ADDRESS:PORT needs an address and a port 0..=65535 after {transport:?}"
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn two_hosts() -> Deployment {
        Deployment {
            hosts: vec![
                Host {
                    name: "ground".into(),
                    coordinator: true,
                    vehicles: vec![],
                    listen: vec!["tcp/127.0.0.1:7447".into()],
                    connect: vec![],
                    simulated_delay_ms: None,
                },
                Host {
                    name: "air-1".into(),
                    coordinator: false,
                    vehicles: vec![0, 1, 2],
                    listen: vec![],
                    connect: vec!["tcp/127.0.0.1:7447".into()],
                    simulated_delay_ms: None,
                },
            ],
            multicast_scouting: false,
            links: vec![],
        }
    }

    fn problems(d: &Deployment, vehicles: usize) -> Vec<Problem> {
        let mut p = Problems::default();
        d.check("deployment", vehicles, &mut p);
        p.0
    }

    #[test]
    fn link_conditions_and_simulated_delays_are_checked_by_key() {
        let mut d = two_hosts();
        d.links = vec!["rate=1mbit".into(), "air-1:delay=50ms".into()];
        assert!(problems(&d, 3).is_empty());
        let specs = d.link_specs().unwrap();
        assert_eq!(specs.for_host("air-1").delay_ms, Some(50.0));
        assert_eq!(specs.for_host("ground").rate_bit_s, Some(1_000_000));

        d.links = vec!["loss=5".into(), "air-9:delay=1ms".into()];
        d.hosts[1].simulated_delay_ms = Some(-1.0);
        let keys: Vec<String> = problems(&d, 3).into_iter().map(|p| p.key).collect();
        assert_eq!(
            keys,
            [
                "deployment.hosts[1].simulated_delay_ms",
                "deployment.links[0]",
            ]
        );
        d.links = vec!["air-9:delay=1ms".into()];
        d.hosts[1].simulated_delay_ms = Some(20.0);
        let found = problems(&d, 3);
        assert_eq!(found.len(), 1);
        assert_eq!(found[0].key, "deployment.links");
        assert!(found[0].allowed.contains("air-9"), "{}", found[0].allowed);
        assert_eq!(
            d.hosts[1].simulated_delay(),
            std::time::Duration::from_millis(20)
        );
    }

    #[test]
    fn a_valid_deployment_places_every_role_once() {
        let d = two_hosts();
        assert!(problems(&d, 3).is_empty());
        assert_eq!(d.ground().unwrap().name, "ground");
        assert_eq!(d.host_of(2).unwrap().name, "air-1");
        assert!(d.host_of(3).is_none());
        let parsed: Deployment = toml::from_str(
            r#"
            [[hosts]]
            name = "ground"
            coordinator = true
            listen = ["tcp/127.0.0.1:7447"]
            [[hosts]]
            name = "air-1"
            vehicles = [0, 1, 2]
            connect = ["tcp/127.0.0.1:7447"]
            "#,
        )
        .unwrap();
        assert_eq!(parsed, d);
    }

    #[test]
    fn one_machine_places_every_vehicle_once_in_even_blocks() {
        let d = Deployment::on_one_machine(6, 4, "tcp/127.0.0.1:7447");
        assert!(problems(&d, 6).is_empty(), "{:#?}", problems(&d, 6));
        assert_eq!(
            d.host_names(),
            ["ground", "air-1", "air-2", "air-3", "air-4"]
        );
        let blocks: Vec<&[u32]> = d.hosts[1..].iter().map(|h| &h.vehicles[..]).collect();
        assert_eq!(blocks, [&[0][..], &[1, 2], &[3], &[4, 5]]);
        assert!(d.hosts[1..]
            .iter()
            .all(|h| h.connect == ["tcp/127.0.0.1:7447"] && h.listen.is_empty()));
        for (vehicles, air) in [(6, 6), (6, 1), (7, 3), (1, 5), (100, 7)] {
            let d = Deployment::on_one_machine(vehicles, air, "tcp/127.0.0.1:1");
            assert!(problems(&d, vehicles).is_empty(), "{vehicles} on {air}");
            assert_eq!(d.hosts.len(), 1 + air.min(vehicles));
            let sizes: Vec<usize> = d.hosts[1..].iter().map(|h| h.vehicles.len()).collect();
            let (min, max) = (sizes.iter().min().unwrap(), sizes.iter().max().unwrap());
            assert!(max - min <= 1, "{vehicles} on {air}: {sizes:?}");
        }
    }

    #[test]
    fn every_misplacement_is_reported_by_its_key() {
        let mut d = two_hosts();
        d.hosts[1].vehicles = vec![0, 0, 7];
        d.hosts[1].name = "air 1".into();
        d.hosts[0].listen = vec!["quic/127.0.0.1:7447".into(), "tcp/127.0.0.1".into()];
        d.hosts[1].coordinator = true;
        let found = problems(&d, 3);
        let keys: Vec<&str> = found.iter().map(|p| p.key.as_str()).collect();
        assert_eq!(
            keys,
            [
                "deployment.hosts[0].listen[0]",
                "deployment.hosts[0].listen[1]",
                "deployment.hosts[1].name",
                "deployment.hosts[1].vehicles[1]",
                "deployment.hosts[1].vehicles[2]",
                "deployment.hosts",
                "deployment.hosts",
            ],
            "{found:#?}"
        );
        assert!(found[3]
            .allowed
            .contains("already placed on deployment.hosts[1]"));
        assert!(found[4].allowed.contains("below the fleet size 3"));
        assert!(found[5].value.contains("2 hosts with coordinator"));
        assert!(found[6].value.contains("vehicles 1, 2 on no host"));
    }
}
