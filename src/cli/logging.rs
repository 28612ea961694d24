//! Where the command line's log lines go: stderr, or a file while the live dashboard owns
//! the terminal; role processes log to stderr, which the launcher sends to logs/ROLE.log.
use std::path::{Path, PathBuf};

/// The default filter: warnings and errors, but none from the Foxglove server's per-client
/// poller, which logs one error for every message still queued to a client that has gone
/// (thousands when a viewer is closed mid-run; the run itself is unaffected).
const DEFAULT_FILTER: &str =
    "warn,iceoryx2_bb_loggers=error,foxglove::websocket::connected_client::poller=off";

/// Logs go to stderr (or to [`log_to_file`]'s file), level from RUST_LOG (default
/// [`DEFAULT_FILTER`]).
pub fn init_logging() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(DEFAULT_FILTER));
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

    #[test]
    fn the_default_filter_keeps_warnings_and_drops_the_foxglove_pollers_errors() {
        #[derive(Clone, Default)]
        struct Lines(std::sync::Arc<std::sync::Mutex<Vec<u8>>>);
        impl Write for Lines {
            fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
                self.0.lock().unwrap().extend_from_slice(buf);
                Ok(buf.len())
            }
            fn flush(&mut self) -> std::io::Result<()> {
                Ok(())
            }
        }
        let lines = Lines::default();
        let writer = lines.clone();
        let subscriber = tracing_subscriber::fmt()
            .with_env_filter(tracing_subscriber::EnvFilter::new(DEFAULT_FILTER))
            .with_writer(move || writer.clone())
            .with_ansi(false)
            .finish();
        tracing::subscriber::with_default(subscriber, || {
            tracing::warn!(target: "uavbs::fleet", "a vehicle is late");
            tracing::info!(target: "uavbs::fleet", "a vehicle flies");
            tracing::error!(
                target: "foxglove::websocket::connected_client::poller",
                "Error sending message to client 127.0.0.1:39862: Broken pipe"
            );
            tracing::error!(target: "foxglove::websocket::server", "cannot bind");
        });
        let written = String::from_utf8(lines.0.lock().unwrap().clone()).unwrap();
        assert!(written.contains("a vehicle is late"), "{written}");
        assert!(written.contains("cannot bind"), "{written}");
        assert!(!written.contains("a vehicle flies"), "{written}");
        assert!(!written.contains("Broken pipe"), "{written}");
    }
}
