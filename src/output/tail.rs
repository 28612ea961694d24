//! Reading the end of a growing telemetry.csv without disturbing its writer: open, seek, read,
//! close. Nothing is locked, so the plant never waits for a reader.
use std::io::{Read, Seek, SeekFrom};
use std::path::Path;

/// One telemetry row as the live view needs it (the columns it shows).
#[derive(Debug, Clone, PartialEq)]
pub struct LiveRow {
    pub t_s: f64,
    pub vehicle: u32,
    pub stage: String,
    pub x_m: f64,
    pub y_m: f64,
    pub vp_x_m: f64,
    pub vp_y_m: f64,
    pub tracking_error_m: f64,
    pub status: String,
}

/// Column positions of the fields of [`LiveRow`], found by name in the header.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Columns {
    t_s: usize,
    vehicle: usize,
    stage: usize,
    x_m: usize,
    y_m: usize,
    vp_x_m: usize,
    vp_y_m: usize,
    tracking_error_m: usize,
    /// Absent in telemetry of builds before fault handling.
    status: Option<usize>,
}

impl Columns {
    /// Finds the columns in a header line; None when one the view needs is missing.
    pub fn from_header(header: &str) -> Option<Columns> {
        let names: Vec<&str> = header.trim_end().split(',').collect();
        let at = |name: &str| names.iter().position(|n| *n == name);
        Some(Columns {
            t_s: at("t_s")?,
            vehicle: at("vehicle")?,
            stage: at("stage")?,
            x_m: at("x_m")?,
            y_m: at("y_m")?,
            vp_x_m: at("vp_x_m")?,
            vp_y_m: at("vp_y_m")?,
            tracking_error_m: at("tracking_error_m")?,
            status: at("status"),
        })
    }

    /// Parses one data line; None for a malformed (or half-written) one.
    pub fn parse(&self, line: &str) -> Option<LiveRow> {
        let fields: Vec<&str> = line.trim_end().split(',').collect();
        let num = |i: usize| fields.get(i)?.parse::<f64>().ok();
        Some(LiveRow {
            t_s: num(self.t_s)?,
            vehicle: fields.get(self.vehicle)?.parse().ok()?,
            stage: fields.get(self.stage)?.to_string(),
            x_m: num(self.x_m)?,
            y_m: num(self.y_m)?,
            vp_x_m: num(self.vp_x_m)?,
            vp_y_m: num(self.vp_y_m)?,
            tracking_error_m: num(self.tracking_error_m)?,
            status: match self.status {
                Some(i) => fields.get(i)?.to_string(),
                None => "ok".to_string(),
            },
        })
    }
}

/// The complete lines among `bytes`, the last `bytes.len()` bytes of a file of which `start`
/// bytes come before them: a first line cut by the window (when `start > 0`) and a last line
/// still being written (no newline yet) are left out.
pub fn complete_lines(bytes: &[u8], start: u64) -> Vec<&str> {
    let text = match std::str::from_utf8(bytes) {
        Ok(t) => t,
        // A window may cut a multi-byte character; telemetry is ASCII, but be safe.
        Err(e) => std::str::from_utf8(&bytes[..e.valid_up_to()]).unwrap_or_default(),
    };
    let Some(end) = text.rfind('\n') else {
        return Vec::new();
    };
    let mut lines: Vec<&str> = text[..end].split('\n').collect();
    if start > 0 && !lines.is_empty() {
        lines.remove(0);
    }
    lines
}

/// The header and the rows in the last `window` bytes of the telemetry file at `path`.
pub fn read_tail(path: &Path, window: u64) -> std::io::Result<(Option<Columns>, Vec<LiveRow>)> {
    let mut file = std::fs::File::open(path)?;
    let mut header = Vec::with_capacity(256);
    (&mut file).take(1024).read_to_end(&mut header)?;
    let header_line = complete_lines(&header, 0).first().map(|s| s.to_string());
    let Some(columns) = header_line.as_deref().and_then(Columns::from_header) else {
        return Ok((None, Vec::new()));
    };
    let len = file.seek(SeekFrom::End(0))?;
    let start = len.saturating_sub(window);
    file.seek(SeekFrom::Start(start))?;
    let mut bytes = Vec::with_capacity((len - start) as usize);
    file.take(len - start).read_to_end(&mut bytes)?;
    let rows = complete_lines(&bytes, start)
        .into_iter()
        .filter_map(|l| columns.parse(l))
        .collect();
    Ok((Some(columns), rows))
}

/// Follows a growing telemetry file: each [`TailReader::read_new`] returns only the rows
/// completed since the last call (at most the last `window` bytes of them), so a refresh costs
/// what the plant wrote since, not the whole file.
#[derive(Debug, Clone, Default)]
pub struct TailReader {
    columns: Option<Columns>,
    /// Bytes of the file already returned (up to the end of the last complete row).
    offset: u64,
}

impl TailReader {
    /// The complete rows written since the last call.
    pub fn read_new(&mut self, path: &Path, window: u64) -> std::io::Result<Vec<LiveRow>> {
        let mut file = std::fs::File::open(path)?;
        let len = file.seek(SeekFrom::End(0))?;
        if len < self.offset {
            // A new run reused the directory: start over.
            *self = TailReader::default();
        }
        if self.columns.is_none() {
            file.seek(SeekFrom::Start(0))?;
            let mut header = Vec::with_capacity(256);
            (&mut file).take(1024).read_to_end(&mut header)?;
            let Some(line) = complete_lines(&header, 0).first().map(|s| s.to_string()) else {
                return Ok(Vec::new());
            };
            self.columns = Columns::from_header(&line);
            if self.columns.is_none() {
                return Ok(Vec::new());
            }
            self.offset = line.len() as u64 + 1;
        }
        let start = self.offset.max(len.saturating_sub(window));
        file.seek(SeekFrom::Start(start))?;
        let mut bytes = Vec::with_capacity((len - start) as usize);
        file.take(len - start).read_to_end(&mut bytes)?;
        let Some(end) = bytes.iter().rposition(|&b| b == b'\n') else {
            return Ok(Vec::new());
        };
        // Cut only when the window skipped rows (then the first line may be partial).
        let lines = complete_lines(&bytes[..=end], u64::from(start > self.offset));
        self.offset = start + end as u64 + 1;
        let columns = self.columns.expect("set above");
        Ok(lines.into_iter().filter_map(|l| columns.parse(l)).collect())
    }
}

/// Simulated time of the last complete row of the telemetry at `path` (None: no row yet).
pub fn last_time(path: &Path) -> Option<f64> {
    let (_, rows) = read_tail(path, 4096).ok()?;
    rows.last().map(|r| r.t_s)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::output::telemetry::TELEMETRY_HEADER;

    fn row(t: f64, v: u32) -> String {
        format!(
            "{t},{v},transit,{},{},100,0,20,0,0,0,0,{},{},{},20,ok",
            10.0 * t,
            v,
            1.0 + t,
            2.0,
            0.5 * t
        )
    }

    #[test]
    fn the_current_header_has_every_column_the_view_needs() {
        let c = Columns::from_header(TELEMETRY_HEADER).unwrap();
        let r = c.parse(&row(1.5, 3)).unwrap();
        assert_eq!(
            (r.t_s, r.vehicle, r.x_m, r.vp_x_m, r.tracking_error_m),
            (1.5, 3, 15.0, 2.5, 0.75)
        );
        assert_eq!((r.stage.as_str(), r.status.as_str()), ("transit", "ok"));
        assert!(Columns::from_header("t_s,vehicle,stage").is_none());
        assert!(c.parse("1.0,2,transit,oops").is_none());
    }

    #[test]
    fn cut_lines_at_both_ends_of_the_window_are_dropped() {
        let text = "aaa\nbbb\nccc\ndd";
        assert_eq!(
            complete_lines(text.as_bytes(), 0),
            vec!["aaa", "bbb", "ccc"]
        );
        assert_eq!(complete_lines(&text.as_bytes()[1..], 1), vec!["bbb", "ccc"]);
        assert!(complete_lines(b"no newline", 5).is_empty());
    }

    #[test]
    fn the_tail_of_a_file_being_written_has_only_whole_rows() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("telemetry.csv");
        let mut text = format!("{TELEMETRY_HEADER}\n");
        for k in 0..200 {
            for v in 0..3 {
                text.push_str(&row(k as f64 * 0.1, v));
                text.push('\n');
            }
        }
        // The writer is in the middle of a row.
        text.push_str("20.0,0,tran");
        std::fs::write(&path, &text).unwrap();
        let (columns, rows) = read_tail(&path, 1000).unwrap();
        assert!(columns.is_some());
        assert!(!rows.is_empty() && rows.len() < 20);
        let last = rows.last().unwrap();
        assert_eq!((last.vehicle, (last.t_s * 10.0).round()), (2, 199.0));
        assert_eq!(last_time(&path), Some(last.t_s));
        // A window larger than the file reads everything after the header.
        let (_, all) = read_tail(&path, 1 << 20).unwrap();
        assert_eq!(all.len(), 600);
    }

    #[test]
    fn the_follower_returns_each_complete_row_once() {
        use std::io::Write;
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("telemetry.csv");
        let mut file = std::fs::File::create(&path).unwrap();
        let mut reader = TailReader::default();
        assert!(
            reader.read_new(&path, 1 << 20).unwrap().is_empty(),
            "empty file"
        );
        write!(
            file,
            "{TELEMETRY_HEADER}\n{}\n{}",
            row(0.0, 0),
            &row(0.0, 1)[..10]
        )
        .unwrap();
        let first = reader.read_new(&path, 1 << 20).unwrap();
        assert_eq!(first.len(), 1, "the half-written row waits");
        write!(file, "{}\n{}\n", &row(0.0, 1)[10..], row(1.0, 0)).unwrap();
        let next = reader.read_new(&path, 1 << 20).unwrap();
        assert_eq!(
            next.iter().map(|r| (r.t_s, r.vehicle)).collect::<Vec<_>>(),
            vec![(0.0, 1), (1.0, 0)]
        );
        assert!(
            reader.read_new(&path, 1 << 20).unwrap().is_empty(),
            "nothing new"
        );
        // Far behind: only the last window is read, from a whole row on.
        for k in 2..300 {
            writeln!(file, "{}", row(k as f64, 0)).unwrap();
        }
        let late = reader.read_new(&path, 2000).unwrap();
        assert!(!late.is_empty() && late.len() < 2000 / 40, "{}", late.len());
        assert_eq!(late.last().unwrap().t_s, 299.0);
        assert!(late.windows(2).all(|w| w[1].t_s == w[0].t_s + 1.0));
    }
}
