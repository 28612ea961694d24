//! The one error type of the testbed boundary.

/// What can go wrong making, conditioning or removing a testbed. Each message names the
/// command or field, what the system said, and what to do about it.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TestbedError {
    /// Network namespaces cannot be made here (not root, no iproute2, a container without
    /// CAP_SYS_ADMIN). Tests print this and skip.
    #[error("test hosts in network namespaces are unavailable: {why}")]
    Unavailable {
        /// Why, and what would make them available.
        why: String,
    },

    /// A tool the requested conditions need is not installed.
    #[error("`{tool}` is needed for {needed_for} but is not installed: {fix}")]
    MissingTool {
        tool: &'static str,
        /// The condition or action that needs it.
        needed_for: String,
        /// How to install it.
        fix: &'static str,
    },

    /// A system command failed.
    #[error("`{command}` failed ({status}): {stderr}{}", fix_suffix(.fix))]
    Command {
        /// The command line as run.
        command: String,
        /// Its exit status.
        status: String,
        /// What it wrote on stderr (trimmed).
        stderr: String,
        /// What would fix it, when the message is recognised.
        fix: Option<String>,
    },

    /// A testbed asked for that cannot be made as asked.
    #[error("testbed {field} = {value}: {fix}")]
    Spec {
        field: &'static str,
        value: String,
        fix: String,
    },

    /// Every subnet byte is held by a live testbed.
    #[error("all 254 testbed subnets (10.231.1-254.0/24) are in use by live testbeds: remove some (`ip netns list | grep uavbs-`)")]
    NoFreeSubnet,
}

fn fix_suffix(fix: &Option<String>) -> String {
    match fix {
        Some(fix) => format!(" — {fix}"),
        None => String::new(),
    }
}

/// Results of the testbed boundary.
pub type Result<T> = std::result::Result<T, TestbedError>;
