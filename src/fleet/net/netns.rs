//! The hosts of `uavbs run --engine net` on test hosts: each host in its own network namespace
//! of a [`Testbed`] (`--net-hosts netns`, the default), its Zenoh endpoints on the namespaces'
//! addresses, its link conditioned as `--link` and `deployment.links` ask. The starter owns
//! the testbed for the run: dropping it (at the end of the run, on an error, after Ctrl-C or
//! SIGTERM, which the launcher turns into an orderly stop) kills what still runs inside and
//! removes every namespace, veth, qdisc and nftables table; a launcher killed with SIGKILL
//! leaves them to the next testbed's sweep.
//!
//! Delay where the kernel has no netem is reported `simulated`: the starter writes it into
//! each host's `simulated_delay_ms`, and the receiving end of every cross-host channel holds
//! each message for the path's delay ([`crate::engine::net`]).
use super::launcher::{HostStarter, Placement};
use crate::core::deployment::{Deployment, Host};
use crate::core::testbed::{ConditionKind, LinkSpecs, Mechanism, TestbedReport};
use crate::fleet::run::RunError;
use crate::fleet::testbed::{OnSignal, Partition, Testbed, TestbedError, TestbedSpec};
use std::ffi::OsString;
use std::net::Ipv4Addr;
use std::path::Path;
use std::process::Command;
use std::sync::Mutex;

/// The Zenoh port a host listens on in its own namespace when its endpoint says none (port 0
/// or a deployment the launcher made): every namespace has its own ports, so one port serves.
pub const TEST_HOST_PORT: u16 = 7447;

/// Runs every host in its own network namespace of a testbed made for the run.
#[derive(Debug, Default)]
pub struct TestHosts {
    testbed: Mutex<Option<Testbed>>,
}

impl TestHosts {
    pub fn new() -> TestHosts {
        TestHosts::default()
    }

    /// Removes the testbed now (it goes on drop otherwise).
    pub fn remove(&self) {
        let testbed = self.lock().take();
        if let Some(testbed) = testbed {
            if let Err(e) = testbed.remove() {
                tracing::warn!(error = %e, "could not remove the test hosts");
            }
        }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Option<Testbed>> {
        // A panic while holding it leaves nothing half-made worth refusing.
        self.testbed.lock().unwrap_or_else(|p| p.into_inner())
    }
}

impl HostStarter for TestHosts {
    fn deployment(&self, placement: &Placement) -> Result<Deployment, RunError> {
        let names: Vec<&str> = placement.deployment.host_names();
        let links = LinkSpecs::parse(&placement.links)
            .and_then(|specs| specs.check_hosts(&names).map(|()| specs))
            .map_err(|e| RunError::Runtime(e.to_string()))?;
        let mut testbed = self.lock();
        if testbed.is_none() {
            let spec = TestbedSpec {
                on_signal: OnSignal::OwnerDrops,
                loss_starts: placement.loss_starts,
                ..TestbedSpec::named(&names, &links)
                    .map_err(|e| RunError::Runtime(e.to_string()))?
            };
            *testbed = Some(Testbed::new(&spec).map_err(unavailable_hint)?);
        }
        let testbed = testbed.as_ref().expect("made above");
        let addresses: Vec<Ipv4Addr> = testbed.hosts().iter().map(|h| h.address).collect();
        let mut deployment = readdress(&placement.deployment, &addresses)?;
        deployment.links = placement.links.clone();
        apply_simulated_delays(&mut deployment, testbed.report());
        Ok(deployment)
    }

    fn command(&self, host: &Host, program: &Path, args: &[OsString]) -> Command {
        let testbed = self.lock();
        let test_host = testbed
            .as_ref()
            .and_then(|t| t.hosts().iter().find(|h| h.name == host.name));
        let mut command = match test_host {
            Some(test_host) => test_host.command(program),
            // Only reached for a host the deployment did not place, which run_net never asks.
            None => Command::new(program),
        };
        command.args(args);
        command
    }

    fn testbed(&self) -> Option<TestbedReport> {
        self.lock().as_ref().map(|t| t.report().clone())
    }

    fn fleet_started(&self) -> Result<(), String> {
        let testbed = self.lock();
        let testbed = testbed
            .as_ref()
            .ok_or_else(|| "the test hosts are not made yet".to_string())?;
        testbed.start_held_loss().map_err(|e| e.to_string())
    }

    fn can_partition(&self) -> bool {
        true
    }

    /// The host's link drops everything (`Partition::Drop`: nftables at its input and at its
    /// bridge port), or carries again.
    fn partition(&self, index: usize, cut: bool) -> Result<(), String> {
        let testbed = self.lock();
        let testbed = testbed
            .as_ref()
            .ok_or_else(|| "the test hosts are not made yet".to_string())?;
        let done = match cut {
            true => testbed.partition(index, Partition::Drop),
            false => testbed.restore(index),
        };
        done.map_err(|e| e.to_string())
    }
}

fn unavailable_hint(e: TestbedError) -> RunError {
    match e {
        TestbedError::Unavailable { .. } => RunError::Runtime(format!(
            "{e}; or run the hosts as plain processes on 127.0.0.1 with --net-hosts loopback (no --link)"
        )),
        e => RunError::Runtime(format!("making the test hosts: {e}")),
    }
}

/// Each host's delay that the kernel does not apply, as its `simulated_delay_ms`; none where
/// netem carries it (or nothing delays the host).
pub fn apply_simulated_delays(deployment: &mut Deployment, report: &TestbedReport) {
    for host in &mut deployment.hosts {
        let simulated = report
            .hosts
            .iter()
            .find(|h| h.name == host.name)
            .and_then(|h| {
                h.applied.iter().find(|a| {
                    a.condition == ConditionKind::Delay && a.mechanism == Mechanism::Simulated
                })
            });
        host.simulated_delay_ms = simulated.and_then(|a| {
            a.value
                .strip_suffix("ms")
                .and_then(|ms| ms.parse::<f64>().ok())
        });
    }
}

/// `placement` with host `i` on `addresses[i]`: each listen endpoint `T/ADDR:PORT` becomes
/// `T/addresses[i]:PORT` (port 0: [`TEST_HOST_PORT`]), and each connect endpoint that is
/// another host's listen endpoint becomes that host's new one. A connect endpoint that is no
/// host's listen endpoint is refused, by its key.
pub fn readdress(placement: &Deployment, addresses: &[Ipv4Addr]) -> Result<Deployment, RunError> {
    let mut moved: Vec<(String, String)> = Vec::new();
    let mut deployment = placement.clone();
    for (host, address) in deployment.hosts.iter_mut().zip(addresses) {
        for endpoint in &mut host.listen {
            let new = moved_endpoint(endpoint, *address).ok_or_else(|| {
                RunError::Runtime(format!(
                    "deployment.hosts ({:?}) listen endpoint {endpoint:?}: write TRANSPORT/ADDRESS:PORT",
                    host.name
                ))
            })?;
            moved.push((endpoint.clone(), new.clone()));
            *endpoint = new;
        }
    }
    for (i, host) in deployment.hosts.iter_mut().enumerate() {
        for (j, endpoint) in host.connect.iter_mut().enumerate() {
            let Some((_, new)) = moved.iter().find(|(old, _)| old == endpoint) else {
                return Err(RunError::Runtime(format!(
                    "deployment.hosts[{i}].connect[{j}] = {endpoint:?} is no host's listen endpoint: on test hosts every connect endpoint must be one of the deployment's listen endpoints (each is moved to its host's namespace address)"
                )));
            };
            *endpoint = new.clone();
        }
    }
    Ok(deployment)
}

fn moved_endpoint(endpoint: &str, address: Ipv4Addr) -> Option<String> {
    let (transport, rest) = endpoint.split_once('/')?;
    let (_, port) = rest.rsplit_once(':')?;
    let port = match port.parse::<u16>().ok()? {
        0 => TEST_HOST_PORT,
        port => port,
    };
    Some(format!("{transport}/{address}:{port}"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::testbed::{mechanisms, ConditionStart};
    use crate::core::testbed::{HostReport, LinkConditions};

    #[test]
    fn hosts_move_to_their_namespace_addresses_and_connect_follows_listen() {
        let placement = Deployment::on_one_machine(6, 2, "tcp/127.0.0.1:0");
        let addresses: Vec<Ipv4Addr> = (1..=3).map(|i| Ipv4Addr::new(10, 231, 7, i)).collect();
        let moved = readdress(&placement, &addresses).unwrap();
        assert_eq!(moved.hosts[0].listen, ["tcp/10.231.7.1:7447"]);
        assert_eq!(moved.hosts[1].connect, ["tcp/10.231.7.1:7447"]);
        assert_eq!(moved.hosts[2].connect, ["tcp/10.231.7.1:7447"]);
        assert_eq!(moved.hosts[2].vehicles, placement.hosts[2].vehicles);

        let mut stray = placement.clone();
        stray.hosts[2].connect = vec!["udp/192.168.1.9:7000".into()];
        let err = readdress(&stray, &addresses).unwrap_err().to_string();
        assert!(
            err.contains("deployment.hosts[2].connect[0] = \"udp/192.168.1.9:7000\""),
            "{err}"
        );
    }

    #[test]
    fn only_delays_the_kernel_does_not_apply_are_simulated() {
        let mut deployment = Deployment::on_one_machine(2, 2, "tcp/127.0.0.1:0");
        let link = |text: &str| LinkConditions::parse(text).unwrap();
        let report = |netem: bool| TestbedReport {
            tag: "uavbs-1-1".into(),
            netem_available: netem,
            hosts: [
                ("ground", "delay=50ms"),
                ("air-1", "rate=1mbit"),
                ("air-2", "delay=2.5ms,loss=1%"),
            ]
            .iter()
            .enumerate()
            .map(|(i, (name, text))| HostReport {
                name: name.to_string(),
                namespace: format!("uavbs-1-1-h{i}"),
                address: Ipv4Addr::new(10, 231, 1, i as u8 + 1),
                link: text.to_string(),
                applied: mechanisms(&link(text), netem, ConditionStart::Setup),
            })
            .collect(),
        };
        apply_simulated_delays(&mut deployment, &report(false));
        let delays: Vec<Option<f64>> = deployment
            .hosts
            .iter()
            .map(|h| h.simulated_delay_ms)
            .collect();
        assert_eq!(delays, [Some(50.0), None, Some(2.5)]);
        apply_simulated_delays(&mut deployment, &report(true));
        assert!(deployment
            .hosts
            .iter()
            .all(|h| h.simulated_delay_ms.is_none()));
    }
}
