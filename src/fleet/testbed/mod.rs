//! Test hosts on one machine: a [`Testbed`] of K hosts, each a network namespace joined to a
//! bridge namespace by a veth pair, with a private address (`10.231.S.I+1/24`) that exists only
//! inside those namespaces, and its link conditioned by the kernel's own tools (`tc` tbf for
//! the rate, netem where the kernel has it, nftables for loss where it does not). Programs run
//! inside host `i` through [`TestHost::command`].
//!
//! ```no_run
//! use uavbs::core::testbed::LinkConditions;
//! use uavbs::fleet::testbed::{Testbed, TestbedSpec};
//! let link = LinkConditions::parse("rate=250kbit,loss=5%")?;
//! let testbed = Testbed::new(&TestbedSpec::uniform(3, link))?;
//! let ground = testbed.host(0);
//! let mut node = ground.command("uavbs");
//! node.args(["node", "--host", ground.name.as_str(), "fleet.toml"]);
//! // ... every namespace, veth, qdisc and table goes when `testbed` drops.
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! Names carry the owning process id (`uavbs-PID-S-hI`, [`TestbedTag`]). Cleanup:
//! - **Drop** (or [`Testbed::remove`]) kills what still runs inside the namespaces and
//!   deletes them; the veths, qdiscs and nftables tables live inside them and go too.
//! - **SIGINT/SIGTERM/SIGHUP** with [`OnSignal::RemoveAndExit`] (the default): a watcher thread
//!   removes every such testbed of the process, then ends it as the signal would. A command
//!   that handles those signals itself (forwarding them to its children first) asks for
//!   [`OnSignal::OwnerDrops`] and drops the testbed on its way out.
//! - **After a SIGKILL**: every [`Testbed::new`] first removes the testbeds whose owner is no
//!   longer alive ([`sweep_leftovers`]).
//!
//! Nothing here listens or sends in the root namespace: every interface and address is made
//! inside the testbed's namespaces.
mod error;
mod plan;
mod system;

pub use crate::core::testbed::{
    ConditionStart, LinkConditions, LinkSpecs, Mechanism, TestbedReport, TestbedTag, MAX_HOSTS,
};
pub use error::{Result, TestbedError};
pub use plan::{Partition, BRIDGE_DEVICE, HOST_DEVICE};

use crate::core::testbed::{mechanisms, HostReport, NamespaceRole};
use std::ffi::OsStr;
use std::net::Ipv4Addr;
use std::process::Command;
use std::sync::{Mutex, OnceLock};
use std::time::{Duration, Instant};

/// What happens to the process's testbeds on SIGINT, SIGTERM or SIGHUP.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum OnSignal {
    /// Remove them at once and end the process as the signal would.
    #[default]
    RemoveAndExit,
    /// Nothing: the owner handles the signal itself and drops the testbed.
    OwnerDrops,
}

/// One host of a testbed to make.
#[derive(Debug, Clone, PartialEq)]
pub struct HostSpec {
    /// Its name (a deployment's host name, or `hI`).
    pub name: String,
    /// Its link's conditions, each direction.
    pub link: LinkConditions,
}

/// The testbed to make.
#[derive(Debug, Clone, PartialEq)]
pub struct TestbedSpec {
    pub hosts: Vec<HostSpec>,
    pub on_signal: OnSignal,
    /// When the hosts' loss starts: as the links are made, or held until
    /// [`Testbed::start_held_loss`] (nftables either way).
    pub loss_starts: ConditionStart,
}

impl TestbedSpec {
    /// `hosts` hosts named `h0`, `h1`, …, every link with `link`.
    pub fn uniform(hosts: usize, link: LinkConditions) -> TestbedSpec {
        TestbedSpec {
            hosts: (0..hosts)
                .map(|i| HostSpec {
                    name: format!("h{i}"),
                    link,
                })
                .collect(),
            on_signal: OnSignal::default(),
            loss_starts: ConditionStart::Setup,
        }
    }

    /// One host per name, each with its conditions from `links` (`--link` values); refuses a
    /// `HOST:` that names none of them.
    pub fn named<S: AsRef<str>>(
        names: &[S],
        links: &LinkSpecs,
    ) -> std::result::Result<TestbedSpec, crate::core::testbed::LinkConditionError> {
        links.check_hosts(names)?;
        Ok(TestbedSpec {
            hosts: names
                .iter()
                .map(|n| HostSpec {
                    name: n.as_ref().to_string(),
                    link: links.for_host(n.as_ref()),
                })
                .collect(),
            on_signal: OnSignal::default(),
            loss_starts: ConditionStart::Setup,
        })
    }
}

/// One host of a live testbed.
#[derive(Debug, Clone, PartialEq)]
pub struct TestHost {
    pub name: String,
    /// Its network namespace (`uavbs-PID-S-hI`).
    pub namespace: String,
    /// Its address on the testbed's bridge, on [`HOST_DEVICE`].
    pub address: Ipv4Addr,
    pub link: LinkConditions,
}

impl TestHost {
    /// `ip netns exec NAMESPACE PROGRAM`: a command that runs `program` inside this host
    /// (`ip` execs it, so the child's pid is the program's). Add its arguments, then spawn.
    pub fn command(&self, program: impl AsRef<OsStr>) -> Command {
        let mut command = Command::new("ip");
        command
            .args(["netns", "exec", &self.namespace])
            .arg(program);
        command
    }

    /// The words in front of a program that run it inside this host.
    pub fn exec_prefix(&self) -> [String; 4] {
        ["ip", "netns", "exec", &self.namespace].map(String::from)
    }

    /// A Zenoh endpoint on this host's address: `tcp/10.231.S.I:PORT`.
    pub fn endpoint(&self, transport: &str, port: u16) -> String {
        format!("{transport}/{}:{port}", self.address)
    }
}

/// How long setup and teardown took, and what the sweep found.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Timings {
    pub setup: Duration,
    pub sweep: SweepReport,
}

/// The leftovers of dead owners that were removed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SweepReport {
    pub namespaces: usize,
    pub processes: usize,
}

/// A live testbed; dropping it removes everything it made.
#[derive(Debug)]
pub struct Testbed {
    tag: TestbedTag,
    hosts: Vec<TestHost>,
    report: TestbedReport,
    loss_starts: ConditionStart,
    partitions: Mutex<Vec<Option<Partition>>>,
    timings: Timings,
    removed: bool,
}

/// The testbeds of this process that the signal watcher removes.
static WATCHED: Mutex<Vec<TestbedTag>> = Mutex::new(Vec::new());
/// Held while a testbed picks its subnet and makes its bridge namespace, so that two testbeds
/// of one process never share a subnet.
static ALLOCATION: Mutex<()> = Mutex::new(());

fn lock<T>(mutex: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    // A panic while holding one of these leaves nothing half-updated worth refusing.
    mutex.lock().unwrap_or_else(|p| p.into_inner())
}

impl Testbed {
    /// Makes the testbed: removes dead owners' leftovers, picks a free subnet, makes the
    /// bridge and every host, conditions every link. On failure it removes what it made.
    pub fn new(spec: &TestbedSpec) -> Result<Testbed> {
        let started = Instant::now();
        if let Some(why) = system::unavailable_reason() {
            return Err(TestbedError::Unavailable { why });
        }
        check_spec(spec)?;
        let sweep = sweep_leftovers()?;
        if spec.on_signal == OnSignal::RemoveAndExit {
            install_signal_watcher()?;
        }
        let tag = {
            let _allocating = lock(&ALLOCATION);
            let in_use = system::list_namespaces()?
                .iter()
                .filter_map(|n| TestbedTag::parse_namespace(n))
                .map(|(tag, _)| tag.subnet)
                .collect::<Vec<_>>();
            let subnet = TestbedTag::free_subnet(in_use).ok_or(TestbedError::NoFreeSubnet)?;
            let tag = TestbedTag {
                owner_pid: std::process::id(),
                subnet,
            };
            if spec.on_signal == OnSignal::RemoveAndExit {
                lock(&WATCHED).push(tag);
            }
            match system::run_all(&plan::bridge_steps(&tag)) {
                Ok(()) => tag,
                Err(e) => {
                    forget_and_remove(&tag);
                    return Err(unavailable_if_refused(e));
                }
            }
        };
        match Testbed::build(tag, spec) {
            Ok(mut testbed) => {
                testbed.timings = Timings {
                    setup: started.elapsed(),
                    sweep,
                };
                Ok(testbed)
            }
            Err(e) => {
                forget_and_remove(&tag);
                Err(e)
            }
        }
    }

    fn build(tag: TestbedTag, spec: &TestbedSpec) -> Result<Testbed> {
        let netem = system::netem_available(&tag.bridge_namespace());
        let held = !spec.loss_starts.is_setup();
        for (index, host) in spec.hosts.iter().enumerate() {
            system::run_all(&plan::host_steps(&tag, index))?;
            check_tools(&host.name, &host.link, netem && !held)?;
            let at_setup = LinkConditions {
                loss_percent: host.link.loss_percent.filter(|_| !held),
                ..host.link
            };
            system::run_all(&plan::condition_steps(&tag, index, &at_setup, netem))?;
        }
        let hosts: Vec<TestHost> = spec
            .hosts
            .iter()
            .enumerate()
            .map(|(index, host)| TestHost {
                name: host.name.clone(),
                namespace: tag.host_namespace(index),
                address: tag.host_address(index),
                link: host.link,
            })
            .collect();
        let report = TestbedReport {
            tag: tag.name(),
            netem_available: netem,
            hosts: hosts
                .iter()
                .map(|h| HostReport {
                    name: h.name.clone(),
                    namespace: h.namespace.clone(),
                    address: h.address,
                    link: h.link.to_string(),
                    applied: mechanisms(&h.link, netem, spec.loss_starts),
                })
                .collect(),
        };
        for (_, applied) in report.simulated() {
            tracing::info!(condition = ?applied.condition, value = %applied.value, "not applied by the kernel (no netem): the simulated link model must apply it");
        }
        Ok(Testbed {
            tag,
            loss_starts: spec.loss_starts,
            partitions: Mutex::new(vec![None; hosts.len()]),
            hosts,
            report,
            timings: Timings::default(),
            removed: false,
        })
    }

    /// The names of this testbed.
    pub fn tag(&self) -> TestbedTag {
        self.tag
    }

    pub fn hosts(&self) -> &[TestHost] {
        &self.hosts
    }

    /// Host `index` (panics past the last).
    pub fn host(&self, index: usize) -> &TestHost {
        &self.hosts[index]
    }

    /// The namespace of the bridge.
    pub fn bridge_namespace(&self) -> String {
        self.tag.bridge_namespace()
    }

    /// What was applied by which mechanism, for `summary.json`.
    pub fn report(&self) -> &TestbedReport {
        &self.report
    }

    /// How long setup took, and the leftovers it removed first.
    pub fn timings(&self) -> Timings {
        self.timings
    }

    /// Cuts host `index` off the bridge until [`Testbed::restore`]; refuses a host already
    /// cut off.
    pub fn partition(&self, index: usize, kind: Partition) -> Result<()> {
        self.check_index(index)?;
        if kind == Partition::Drop && system::find_tool("nft").is_none() {
            return Err(missing_nft("a partition by dropping (Partition::Drop)"));
        }
        let mut partitions = lock(&self.partitions);
        if let Some(current) = partitions[index] {
            return Err(TestbedError::Spec {
                field: "partition",
                value: format!("host {index} ({current:?})"),
                fix: "restore it before partitioning it again".into(),
            });
        }
        if let Err(e) = system::run_all(&plan::partition_steps(&self.tag, index, kind)) {
            // A cut made in one namespace and not the other would be a half partition that
            // nothing records: undo what went in (the restore steps succeed either way).
            let _ = system::run_all(&plan::restore_steps(&self.tag, index, kind));
            return Err(e);
        }
        partitions[index] = Some(kind);
        Ok(())
    }

    /// Joins host `index` to the bridge again; nothing when it is not cut off.
    pub fn restore(&self, index: usize) -> Result<()> {
        self.check_index(index)?;
        let mut partitions = lock(&self.partitions);
        if let Some(kind) = partitions[index] {
            system::run_all(&plan::restore_steps(&self.tag, index, kind))?;
            partitions[index] = None;
        }
        Ok(())
    }

    /// Sets host `index`'s random loss (each direction of its link, nftables) to
    /// `loss_percent` from now on, replacing the loss its spec gave it; 0 removes it
    /// ([`plan::set_loss_steps`]: no sender sees an error for a dropped packet). For links
    /// that must come up clean and lose only in flight: Zenoh over UDP sends its session
    /// handshake and declarations once, unrepeated. Refused where netem carries the host's
    /// spec loss (it would be applied twice).
    pub fn set_loss(&self, index: usize, loss_percent: f64) -> Result<()> {
        self.check_index(index)?;
        if !(0.0..=100.0).contains(&loss_percent) {
            return Err(TestbedError::Spec {
                field: "loss",
                value: format!("{loss_percent}%"),
                fix: "a loss from 0 to 100 per cent".into(),
            });
        }
        let netem_loss = self.report.netem_available && self.loss_starts.is_setup();
        if netem_loss && self.hosts[index].link.loss_percent.is_some() {
            return Err(TestbedError::Spec {
                field: "loss",
                value: format!("host {index} ({}) has a netem loss", self.hosts[index].name),
                fix: "give the host no loss in its spec, then set it in flight".into(),
            });
        }
        if system::find_tool("nft").is_none() {
            return Err(missing_nft("a loss set in flight (Testbed::set_loss)"));
        }
        system::run_all(&plan::set_loss_steps(&self.tag, index, loss_percent))
    }

    /// Starts the loss each host's spec gives, where [`TestbedSpec::loss_starts`] held it
    /// (nothing otherwise): the launcher calls it at the fleet's start.
    pub fn start_held_loss(&self) -> Result<()> {
        if self.loss_starts.is_setup() {
            return Ok(());
        }
        for (index, host) in self.hosts.iter().enumerate() {
            if let Some(loss) = host.link.loss_percent {
                self.set_loss(index, loss)?;
            }
        }
        Ok(())
    }

    /// Whether host `index` is cut off, and how.
    pub fn partitioned(&self, index: usize) -> Option<Partition> {
        lock(&self.partitions).get(index).copied().flatten()
    }

    fn check_index(&self, index: usize) -> Result<()> {
        if index < self.hosts.len() {
            Ok(())
        } else {
            Err(TestbedError::Spec {
                field: "host",
                value: index.to_string(),
                fix: format!("a host index below {}", self.hosts.len()),
            })
        }
    }

    /// Removes the testbed now: kills what still runs in its namespaces, deletes them (and
    /// with them their veths, qdiscs and tables); how long it took.
    pub fn remove(mut self) -> Result<Duration> {
        self.removed = true;
        let started = Instant::now();
        lock(&WATCHED).retain(|t| *t != self.tag);
        remove_tag(&self.tag)?;
        Ok(started.elapsed())
    }
}

impl Drop for Testbed {
    fn drop(&mut self) {
        if !self.removed {
            lock(&WATCHED).retain(|t| *t != self.tag);
            if let Err(e) = remove_tag(&self.tag) {
                tracing::warn!(testbed = %self.tag, error = %e, "could not remove the testbed");
            }
        }
    }
}

fn check_spec(spec: &TestbedSpec) -> Result<()> {
    if spec.hosts.is_empty() || spec.hosts.len() > MAX_HOSTS {
        return Err(TestbedError::Spec {
            field: "hosts",
            value: spec.hosts.len().to_string(),
            fix: format!("1 to {MAX_HOSTS} hosts (one /24)"),
        });
    }
    for (i, host) in spec.hosts.iter().enumerate() {
        if let Some(first) = spec.hosts[..i].iter().position(|h| h.name == host.name) {
            return Err(TestbedError::Spec {
                field: "hosts",
                value: format!("{:?}", host.name),
                fix: format!("host {first} has the same name: give each host its own"),
            });
        }
    }
    Ok(())
}

fn missing_nft(needed_for: &str) -> TestbedError {
    TestbedError::MissingTool {
        tool: "nft",
        needed_for: needed_for.to_string(),
        fix: "apt-get install nftables (or dnf install nftables)",
    }
}

/// Refuses conditions whose tools are missing, before any of them is applied.
fn check_tools(host: &str, link: &LinkConditions, netem: bool) -> Result<()> {
    let needs_tc = link.rate_bit_s.is_some() || (netem && !link.is_ideal());
    if needs_tc && system::find_tool("tc").is_none() {
        return Err(TestbedError::MissingTool {
            tool: "tc",
            needed_for: format!("host {host}'s link ({link})"),
            fix: "apt-get install iproute2",
        });
    }
    if link.loss_percent.is_some() && !netem && system::find_tool("nft").is_none() {
        return Err(missing_nft(&format!("loss on host {host}'s link ({link})")));
    }
    Ok(())
}

/// A refusal to make a namespace at all means namespaces are unavailable here.
fn unavailable_if_refused(e: TestbedError) -> TestbedError {
    let refused = matches!(&e, TestbedError::Command { stderr, .. }
        if stderr.contains("Operation not permitted")
            || stderr.contains("Permission denied")
            || stderr.contains("mount --make-shared"));
    if refused {
        TestbedError::Unavailable { why: e.to_string() }
    } else {
        e
    }
}

fn forget_and_remove(tag: &TestbedTag) {
    lock(&WATCHED).retain(|t| t != tag);
    if let Err(e) = remove_tag(tag) {
        tracing::warn!(testbed = %tag, error = %e, "could not remove a testbed that failed to build");
    }
}

/// Removes every namespace of `tag`, hosts before the bridge.
fn remove_tag(tag: &TestbedTag) -> Result<SweepReport> {
    let mut names: Vec<(NamespaceRole, String)> = system::list_namespaces()?
        .into_iter()
        .filter_map(|n| match TestbedTag::parse_namespace(&n) {
            Some((t, role)) if t == *tag => Some((role, n)),
            _ => None,
        })
        .collect();
    names.sort_by_key(|(role, _)| matches!(role, NamespaceRole::Bridge));
    let mut report = SweepReport::default();
    let mut first_error = None;
    for (_, name) in names {
        match system::remove_namespace(&name) {
            Ok(killed) => {
                report.namespaces += 1;
                report.processes += killed;
            }
            Err(e) => {
                first_error.get_or_insert(e);
            }
        }
    }
    match first_error {
        Some(e) => Err(e),
        None => Ok(report),
    }
}

/// Removes the testbeds whose owner is no longer alive (killed with SIGKILL, or crashed):
/// their namespaces, what still runs inside them, and so their veths, qdiscs and tables.
pub fn sweep_leftovers() -> Result<SweepReport> {
    if let Some(why) = system::unavailable_reason() {
        return Err(TestbedError::Unavailable { why });
    }
    let mut dead: Vec<TestbedTag> = system::list_namespaces()?
        .iter()
        .filter_map(|n| TestbedTag::parse_namespace(n))
        .map(|(tag, _)| tag)
        .filter(|tag| !system::process_alive(tag.owner_pid))
        .collect();
    dead.sort();
    dead.dedup();
    let mut total = SweepReport::default();
    for tag in dead {
        let removed = remove_tag(&tag)?;
        tracing::info!(testbed = %tag, namespaces = removed.namespaces, processes = removed.processes, "removed the leftovers of a testbed whose owner is gone");
        total.namespaces += removed.namespaces;
        total.processes += removed.processes;
    }
    Ok(total)
}

/// The names of every testbed namespace on the machine (any owner).
pub fn testbed_namespaces() -> Result<Vec<String>> {
    Ok(system::list_namespaces()?
        .into_iter()
        .filter(|n| TestbedTag::parse_namespace(n).is_some())
        .collect())
}

/// Starts, once per process, the thread that removes the watched testbeds on SIGINT, SIGTERM
/// or SIGHUP and then ends the process as the signal would.
fn install_signal_watcher() -> Result<()> {
    static INSTALLED: OnceLock<std::result::Result<(), String>> = OnceLock::new();
    let installed = INSTALLED.get_or_init(|| {
        use signal_hook::consts::{SIGHUP, SIGINT, SIGTERM};
        let mut signals = signal_hook::iterator::Signals::new([SIGINT, SIGTERM, SIGHUP])
            .map_err(|e| e.to_string())?;
        std::thread::Builder::new()
            .name("testbed-signals".into())
            .spawn(move || {
                if let Some(signal) = signals.forever().next() {
                    let tags: Vec<TestbedTag> = lock(&WATCHED).drain(..).collect();
                    for tag in tags {
                        if let Err(e) = remove_tag(&tag) {
                            eprintln!("uavbs: could not remove testbed {tag}: {e}");
                        }
                    }
                    // Ends the process as the signal's default action would.
                    let _ = signal_hook::low_level::emulate_default_handler(signal);
                    std::process::exit(128 + signal);
                }
            })
            .map(|_| ())
            .map_err(|e| e.to_string())
    });
    installed.clone().map_err(|why| TestbedError::Spec {
        field: "on_signal",
        value: "RemoveAndExit".into(),
        fix: format!("the signal watcher could not start ({why}): use OnSignal::OwnerDrops and drop the testbed on a signal"),
    })
}
