//! Children that die with the process that started them: the ipc engine's role processes and
//! the net engine's host processes, so that a SIGKILLed launcher leaves no fleet flying.
use std::os::unix::process::CommandExt;
use std::process::Command;

/// Arranges for `command`'s child to receive `signal` when its launcher (this process) dies,
/// and to exit at once should the launcher already be gone before that took effect.
pub(crate) fn die_with_launcher(command: &mut Command, signal: libc::c_int) {
    let launcher = std::process::id();
    // SAFETY: between fork and exec the closure calls only async-signal-safe functions
    // (prctl, getppid, _exit) and allocates nothing.
    unsafe {
        command.pre_exec(move || {
            if libc::prctl(libc::PR_SET_PDEATHSIG, signal) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            // The launcher may have died before the prctl took effect.
            if libc::getppid() as u32 != launcher {
                libc::_exit(1);
            }
            Ok(())
        })
    };
}
