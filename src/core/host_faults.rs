//! Faults of whole hosts of a fleet across hosts, the pure part: the `[[faults.hosts]]` tables
//! of a configuration and their validation. `uavbs run --engine net --mode realtime` applies
//! them on the wall clock (the fault driver of src/fleet/net/faults.rs).
//!
//! ```toml
//! [[faults.hosts]]
//! t_s = 150.0
//! host = "air-2"             # a [[deployment.hosts]] name, or the launcher's ground, air-1, ...
//! kind = "partition"         # partition | kill | restart
//! duration_s = 30.0          # partition only: how long its link drops everything
//!
//! [[faults.hosts]]
//! t_s = 200.0
//! host = "ground"
//! kind = "kill"              # every process of the host, SIGKILL
//!
//! [[faults.hosts]]
//! t_s = 240.0
//! host = "ground"
//! kind = "restart"           # the ground host only: it resumes from its checkpoint
//! ```
use crate::core::config::{Problem, Problems};
use crate::core::deployment::Deployment;
use serde::{Deserialize, Serialize};

/// What happens to a host.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum HostFaultKind {
    /// Every packet of the host dropped, both ways, for `duration_s` simulated seconds.
    Partition {
        /// How long the host's link drops everything, in simulated seconds.
        duration_s: f64,
    },
    /// Every process of the host killed (SIGKILL to its process group).
    Kill,
    /// A killed host started again (the ground host resumes from its checkpoint).
    Restart,
}

impl HostFaultKind {
    pub fn name(self) -> &'static str {
        match self {
            HostFaultKind::Partition { .. } => "partition",
            HostFaultKind::Kill => "kill",
            HostFaultKind::Restart => "restart",
        }
    }
}

/// One scheduled host fault, `[[faults.hosts]]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct HostFault {
    /// Simulated time, from the fleet's start.
    pub t_s: f64,
    /// The host's `[[deployment.hosts]]` name (without a `[deployment]`, the launcher's
    /// `ground`, `air-1`, `air-2`, ...).
    pub host: String,
    /// What happens: partition (with `duration_s`), kill or restart.
    #[serde(flatten)]
    pub kind: HostFaultKind,
}

/// Pushes one problem per bad host fault under `key` (`faults.hosts`). With `deployment`, the
/// host names are checked against it; without, against the launcher's names when it is known
/// how many air hosts it makes (`air_hosts`), and only for form otherwise.
pub fn check_host_faults(
    key: &str,
    faults: &[HostFault],
    deployment: Option<&Deployment>,
    p: &mut Problems,
) {
    use crate::core::config::limits::TIME;
    for (i, fault) in faults.iter().enumerate() {
        let key = format!("{key}[{i}]");
        p.non_negative(&format!("{key}.t_s"), fault.t_s);
        p.at_most(&format!("{key}.t_s"), fault.t_s, TIME);
        if let HostFaultKind::Partition { duration_s } = fault.kind {
            p.positive(&format!("{key}.duration_s"), duration_s);
            p.at_most(&format!("{key}.duration_s"), duration_s, TIME);
        }
        if let Some(deployment) = deployment {
            let names = deployment.host_names();
            if !names.contains(&fault.host.as_str()) {
                p.push(Problem::error(
                    format!("{key}.host"),
                    format!("{:?}", fault.host),
                    format!(
                        "not a host of [deployment]: use one of {}",
                        names.join(", ")
                    ),
                ));
                continue;
            }
            let ground = deployment.ground().map(|g| g.name.as_str());
            if fault.kind == HostFaultKind::Restart && ground != Some(fault.host.as_str()) {
                p.push(Problem::error(
                    format!("{key}.kind"),
                    "restart",
                    format!(
                        "only the ground host ({}) can be restarted (it resumes from its checkpoint); an air host's airframes die with it",
                        ground.unwrap_or("none")
                    ),
                ));
            }
        } else if fault.host.trim().is_empty() {
            p.push(Problem::error(
                format!("{key}.host"),
                "\"\"",
                "name the host: ground, air-1, air-2, ... (or a [[deployment.hosts]] name)",
            ));
        }
    }
    check_host_sequence(key, faults, p);
}

/// Per host: a kill before each restart, nothing but a restart after a kill, and no two
/// partitions of one host at once.
fn check_host_sequence(key: &str, faults: &[HostFault], p: &mut Problems) {
    if faults.iter().any(|f| !f.t_s.is_finite()) {
        return;
    }
    let mut order: Vec<(usize, &HostFault)> = faults.iter().enumerate().collect();
    order.sort_by(|a, b| a.1.t_s.total_cmp(&b.1.t_s).then(a.0.cmp(&b.0)));
    // Host → killed since, and partitioned until.
    let mut killed: std::collections::BTreeMap<&str, f64> = Default::default();
    let mut partitioned: std::collections::BTreeMap<&str, f64> = Default::default();
    for (i, fault) in order {
        let host = fault.host.as_str();
        let at = format!("{key}[{i}]");
        match fault.kind {
            HostFaultKind::Restart => {
                if killed.remove(host).is_none() {
                    p.push(Problem::error(
                        format!("{at}.kind"),
                        "restart",
                        format!(
                            "host {host} is not killed at t_s = {}: kill it at an earlier time first",
                            fault.t_s
                        ),
                    ));
                }
            }
            _ if killed.contains_key(host) => p.push(Problem::error(
                format!("{at}.kind"),
                fault.kind.name(),
                format!(
                    "host {host} is killed since t_s = {}: restart it first",
                    killed[host]
                ),
            )),
            HostFaultKind::Kill => {
                killed.insert(host, fault.t_s);
            }
            HostFaultKind::Partition { duration_s } => {
                if partitioned
                    .get(host)
                    .is_some_and(|&until| fault.t_s < until)
                {
                    p.push(Problem::error(
                        format!("{at}.t_s"),
                        fault.t_s,
                        format!(
                            "host {host} is still partitioned until t_s = {}: start this one later",
                            partitioned[host]
                        ),
                    ));
                }
                partitioned.insert(host, fault.t_s + duration_s);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fault(t_s: f64, host: &str, kind: HostFaultKind) -> HostFault {
        HostFault {
            t_s,
            host: host.into(),
            kind,
        }
    }

    fn problems(faults: &[HostFault], deployment: Option<&Deployment>) -> Vec<String> {
        let mut p = Problems::default();
        check_host_faults("faults.hosts", faults, deployment, &mut p);
        p.errors().map(|e| e.to_string()).collect()
    }

    #[test]
    fn host_faults_parse_from_toml_with_their_kind_tag() {
        #[derive(Debug, Deserialize)]
        struct Table {
            hosts: Vec<HostFault>,
        }
        let table: Table = toml::from_str(
            "[[hosts]]\nt_s = 150.0\nhost = \"air-2\"\nkind = \"partition\"\nduration_s = 30.0\n\n[[hosts]]\nt_s = 200.0\nhost = \"ground\"\nkind = \"kill\"\n",
        )
        .unwrap();
        assert_eq!(
            table.hosts,
            [
                fault(
                    150.0,
                    "air-2",
                    HostFaultKind::Partition { duration_s: 30.0 }
                ),
                fault(200.0, "ground", HostFaultKind::Kill),
            ]
        );
        let missing = toml::from_str::<Table>(
            "[[hosts]]\nt_s = 1.0\nhost = \"air-1\"\nkind = \"partition\"\n",
        );
        assert!(missing.unwrap_err().to_string().contains("duration_s"));
    }

    #[test]
    fn a_good_schedule_passes_and_bad_ones_name_the_key_and_fix() {
        let deployment = Deployment::on_one_machine(6, 2, "tcp/127.0.0.1:7447");
        let good = [
            fault(
                100.0,
                "air-1",
                HostFaultKind::Partition { duration_s: 30.0 },
            ),
            fault(
                140.0,
                "air-1",
                HostFaultKind::Partition { duration_s: 10.0 },
            ),
            fault(200.0, "ground", HostFaultKind::Kill),
            fault(240.0, "ground", HostFaultKind::Restart),
            fault(300.0, "air-2", HostFaultKind::Kill),
        ];
        assert!(problems(&good, Some(&deployment)).is_empty());
        assert!(problems(&good, None).is_empty());

        let errors = problems(
            &[
                fault(10.0, "air-9", HostFaultKind::Kill),
                fault(20.0, "air-2", HostFaultKind::Kill),
                fault(30.0, "air-2", HostFaultKind::Restart),
                fault(40.0, "ground", HostFaultKind::Restart),
                fault(50.0, "air-1", HostFaultKind::Partition { duration_s: 0.0 }),
            ],
            Some(&deployment),
        );
        let text = errors.join("\n");
        assert!(
            text.contains("faults.hosts[0].host") && text.contains("air-9"),
            "{text}"
        );
        assert!(
            text.contains("faults.hosts[2].kind") && text.contains("only the ground host"),
            "{text}"
        );
        assert!(
            text.contains("faults.hosts[3].kind") && text.contains("not killed"),
            "{text}"
        );
        assert!(text.contains("faults.hosts[4].duration_s"), "{text}");

        let overlapping = problems(
            &[
                fault(10.0, "air-1", HostFaultKind::Partition { duration_s: 30.0 }),
                fault(20.0, "air-1", HostFaultKind::Partition { duration_s: 5.0 }),
                fault(50.0, "air-1", HostFaultKind::Kill),
                fault(60.0, "air-1", HostFaultKind::Kill),
            ],
            None,
        )
        .join("\n");
        assert!(
            overlapping.contains("faults.hosts[1].t_s") && overlapping.contains("until t_s = 40"),
            "{overlapping}"
        );
        assert!(
            overlapping.contains("faults.hosts[3].kind")
                && overlapping.contains("restart it first"),
            "{overlapping}"
        );
    }
}
