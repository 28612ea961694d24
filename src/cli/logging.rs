//! Where the command line's log lines go: stderr, or a file while the live dashboard owns
//! the terminal; role processes log to stderr, which the launcher sends to logs/ROLE.log.
use std::path::{Path, PathBuf};

/// Logs go to stderr (or to [`log_to_file`]'s file), level from RUST_LOG (default: warnings and
/// errors).
pub fn init_logging() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn,iceoryx2_bb_loggers=error"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(|| LogWriter)
        .try_init();
}

/// The file this process logs to instead of stderr, while the live dashboard owns the terminal
/// (a warning printed over it would scribble on the screen until the next redraw).
static LOG_FILE: std::sync::Mutex<Option<(PathBuf, std::fs::File)>> = std::sync::Mutex::new(None);

/// Sends this process's log lines to `path` (appended) from now on; None: back to stderr.
/// Returns the file it was writing to, if any.
pub fn log_to_file(path: Option<&Path>) -> std::io::Result<Option<PathBuf>> {
    let file = match path {
        Some(p) => Some((
            p.to_path_buf(),
            std::fs::OpenOptions::new()
                .create(true)
                .append(true)
                .open(p)?,
        )),
        None => None,
    };
    let mut current = LOG_FILE.lock().unwrap_or_else(|e| e.into_inner());
    Ok(std::mem::replace(&mut *current, file).map(|(p, _)| p))
}

/// Writes a log line to the file of [`log_to_file`] if there is one, else to stderr.
struct LogWriter;

impl std::io::Write for LogWriter {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let mut current = LOG_FILE.lock().unwrap_or_else(|e| e.into_inner());
        match current.as_mut() {
            Some((_, file)) => file.write(buf),
            None => std::io::stderr().write(buf),
        }
    }

    fn flush(&mut self) -> std::io::Result<()> {
        let mut current = LOG_FILE.lock().unwrap_or_else(|e| e.into_inner());
        match current.as_mut() {
            Some((_, file)) => file.flush(),
            None => std::io::stderr().flush(),
        }
    }
}

/// Logs to stderr (the launcher sends it to logs/ROLE.log); level from RUST_LOG, default info.
pub fn init_role_logging() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(false)
        .try_init();
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    #[test]
    fn log_lines_go_to_the_file_while_one_is_set_and_to_stderr_after() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("launcher.log");
        assert_eq!(log_to_file(Some(&path)).unwrap(), None);
        LogWriter
            .write_all(b"a warning over the dashboard\n")
            .unwrap();
        assert_eq!(log_to_file(None).unwrap(), Some(path.clone()));
        LogWriter.write_all(b"after the dashboard\n").unwrap();
        let written = std::fs::read_to_string(&path).unwrap();
        assert!(
            written.contains("a warning over the dashboard\n"),
            "{written}"
        );
        assert!(!written.contains("after the dashboard"), "{written}");
    }
}
