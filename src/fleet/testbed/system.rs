//! Running `ip`, `tc` and `nft`, and what the machine offers: root, the tools, netem.
use super::error::{Result, TestbedError};
use super::plan::Step;
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::sync::OnceLock;

/// Where `tool` is on `PATH`, if anywhere.
pub fn find_tool(tool: &str) -> Option<PathBuf> {
    let path = std::env::var_os("PATH")?;
    std::env::split_paths(&path)
        .map(|dir| dir.join(tool))
        .find(|candidate| {
            use std::os::unix::fs::PermissionsExt;
            candidate
                .metadata()
                .is_ok_and(|m| m.is_file() && m.permissions().mode() & 0o111 != 0)
        })
}

/// Why namespaces cannot be made here, if they cannot: not root, or no `ip`.
pub fn unavailable_reason() -> Option<String> {
    // SAFETY: geteuid has no preconditions and cannot fail.
    if unsafe { libc::geteuid() } != 0 {
        return Some(
            "needs root (network namespaces need CAP_SYS_ADMIN and CAP_NET_ADMIN): run as root \
             or under sudo"
                .into(),
        );
    }
    if find_tool("ip").is_none() {
        return Some("`ip` is not installed: apt-get install iproute2".into());
    }
    None
}

/// What fixes a failure whose stderr says `stderr`, when it is recognised.
fn fix_for(stderr: &str) -> Option<String> {
    let fixes = [
        ("Operation not permitted", "needs root (CAP_NET_ADMIN and CAP_SYS_ADMIN)"),
        ("Permission denied", "needs root (CAP_NET_ADMIN and CAP_SYS_ADMIN)"),
        (
            "Specified qdisc kind is unknown",
            "the kernel lacks this qdisc (CONFIG_NET_SCH_*): load its module or use a kernel that has it",
        ),
        ("exec of \"nft\" failed", "install nftables (apt-get install nftables)"),
        ("Could not process rule", "the kernel's nftables lacks this expression (CONFIG_NFT_NUMGEN?)"),
        ("File exists", "a leftover of an earlier testbed: remove it with `ip netns del NAME`"),
    ];
    fixes
        .iter()
        .find(|(pattern, _)| stderr.contains(pattern))
        .map(|(_, fix)| fix.to_string())
}

/// Runs one step; its stdout on success.
pub fn run(step: &Step) -> Result<String> {
    let command_line = step.command_line();
    let mut command = Command::new(step.program);
    command
        .args(&step.args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .stdin(if step.stdin.is_some() {
            Stdio::piped()
        } else {
            Stdio::null()
        });
    let spawn_error = |e: std::io::Error| TestbedError::Command {
        command: command_line.clone(),
        status: "not started".into(),
        stderr: e.to_string(),
        fix: Some(format!("is `{}` installed (iproute2)?", step.program)),
    };
    let mut child = command.spawn().map_err(spawn_error)?;
    if let Some(input) = &step.stdin {
        use std::io::Write;
        // A write error shows again as the command's own failure below.
        if let Some(mut stdin) = child.stdin.take() {
            let _ = stdin.write_all(input.as_bytes());
        }
    }
    let output = child.wait_with_output().map_err(spawn_error)?;
    let stderr = String::from_utf8_lossy(&output.stderr).trim().to_string();
    if output.status.success() {
        Ok(String::from_utf8_lossy(&output.stdout).into_owned())
    } else {
        Err(TestbedError::Command {
            command: command_line,
            status: output.status.to_string(),
            fix: fix_for(&stderr),
            stderr,
        })
    }
}

/// Runs `steps` in order, stopping at the first failure.
pub fn run_all(steps: &[Step]) -> Result<()> {
    steps.iter().try_for_each(|s| run(s).map(|_| ()))
}

/// Whether the kernel has netem, probed once per process on the loopback device of
/// `namespace` (a namespace of this process's own testbed, so nothing else is touched).
pub fn netem_available(namespace: &str) -> bool {
    static NETEM: OnceLock<bool> = OnceLock::new();
    *NETEM.get_or_init(|| {
        if find_tool("tc").is_none() {
            return false;
        }
        let add = Step::tc(
            namespace,
            ["qdisc", "add", "dev", "lo", "root", "netem", "delay", "1ms"],
        );
        match run(&add) {
            Ok(_) => {
                let _ = run(&Step::tc(namespace, ["qdisc", "del", "dev", "lo", "root"]));
                true
            }
            Err(e) => {
                tracing::info!(error = %e, "no netem in this kernel: delay is left to the simulated link model, loss to nftables");
                false
            }
        }
    })
}

/// Every network namespace name on the machine (`ip netns list`).
pub fn list_namespaces() -> Result<Vec<String>> {
    let out = run(&Step::ip_root(["netns", "list"]))?;
    Ok(out
        .lines()
        .filter_map(|line| line.split_whitespace().next())
        .map(str::to_string)
        .collect())
}

/// The processes inside namespace `name` (`ip netns pids`); none if it is already gone.
pub fn namespace_pids(name: &str) -> Vec<i32> {
    run(&Step::ip_root(["netns", "pids", name]))
        .map(|out| {
            out.split_whitespace()
                .filter_map(|p| p.parse().ok())
                .collect()
        })
        .unwrap_or_default()
}

/// Whether process `pid` is running (a zombie is not: it only waits to be reaped).
pub fn process_alive(pid: u32) -> bool {
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        // The state follows the parenthesised command name, which may itself hold spaces.
        Ok(stat) => stat
            .rsplit_once(')')
            .and_then(|(_, rest)| rest.split_whitespace().next())
            .is_some_and(|state| state != "Z" && state != "X"),
        Err(_) => false,
    }
}

/// Kills every process inside namespace `name`, then deletes it; the number of processes
/// killed. Its veths, qdiscs and nftables tables go with it.
pub fn remove_namespace(name: &str) -> Result<usize> {
    let pids = namespace_pids(name);
    for &pid in &pids {
        // SAFETY: kill has no memory preconditions; a pid that is gone gives ESRCH, ignored.
        unsafe {
            libc::kill(pid, libc::SIGKILL);
        }
    }
    match run(&Step::ip_root(["netns", "del", name])) {
        Ok(_) => Ok(pids.len()),
        Err(TestbedError::Command { stderr, .. }) if stderr.contains("No such file") => {
            Ok(pids.len())
        }
        Err(e) => Err(e),
    }
}
