//! The arguments every role binary (`uavbs-plant`, `uavbs-coordinator`, `uavbs-vehicle`)
//! shares.
use super::parsers::WaitArg;
use crate::fleet::processes::RoleArgs;
use std::path::PathBuf;

#[derive(clap::Args, Debug, Clone)]
pub struct CommonArgs {
    /// Run id shared by every process of one fleet (the launcher prints it; any short name works
    /// when starting processes by hand).
    #[arg(long)]
    pub run_id: String,
    /// Run directory holding config.toml; outputs are written there.
    #[arg(long)]
    pub run_dir: PathBuf,
    /// How to wait for messages: event (WaitSet, default) or spin (busy-poll, for latency experiments).
    #[arg(long, value_enum, default_value_t = WaitArg::Event)]
    pub wait: WaitArg,
    /// This process replaces a dead one of the same role in a running fleet: a vehicle asks
    /// the plant to take its airframe back, the coordinator resumes from RUN_DIR/coordinator.state.
    #[arg(long)]
    pub restarted: bool,
}

impl CommonArgs {
    pub fn role_args(&self) -> RoleArgs {
        let wait = self.wait.into();
        RoleArgs {
            run_id: self.run_id.clone(),
            run_dir: self.run_dir.clone(),
            wait,
            restarted: self.restarted,
        }
    }
}

impl super::Failure for crate::fleet::processes::ProcessError {
    fn exit_code(&self) -> u8 {
        crate::fleet::processes::ProcessError::exit_code(self)
    }
}
