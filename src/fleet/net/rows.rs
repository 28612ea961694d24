//! `rows.bin`: a plant shard's telemetry rows at full precision, for the launcher to merge into
//! the run's telemetry.csv and statistics exactly as the in-process engine computes them
//! (telemetry.csv rounds). A fixed little-endian layout: an 8-byte magic, a format version,
//! the shard's vehicle count, then per tick one row per vehicle of the shard.
use crate::core::mission::Stage;
use crate::roles::lockstep::TickSink;
use crate::roles::telemetry::{Status, TelemetryRow};
use std::io::{self, BufReader, BufWriter, Read, Write};
use std::path::{Path, PathBuf};

pub const ROWS_BIN: &str = "rows.bin";
const MAGIC: &[u8; 8] = b"UAVBSROW";
const FORMAT: u32 = 1;
/// t_s, 14 more numbers and flown_lat_accel_mps2, then vehicle, stage and status.
const ROW_LEN: usize = 16 * 8 + 4 + 1 + 1;

fn status_code(status: Status) -> u8 {
    match status {
        Status::Ok => 0,
        Status::Failsafe => 1,
        Status::Lost => 2,
    }
}

fn status_of(code: u8) -> Option<Status> {
    [Status::Ok, Status::Failsafe, Status::Lost]
        .get(code as usize)
        .copied()
}

fn numbers(r: &TelemetryRow) -> [f64; 16] {
    [
        r.t_s,
        r.x_m,
        r.y_m,
        r.z_m,
        r.heading_rad,
        r.speed_mps,
        r.lat_accel_mps2,
        r.along_accel_mps2,
        r.ref_x_m,
        r.ref_y_m,
        r.vp_x_m,
        r.vp_y_m,
        r.tracking_error_m,
        r.airspeed_mps,
        r.flown_lat_accel_mps2,
        0.0,
    ]
}

fn encode(r: &TelemetryRow, out: &mut [u8; ROW_LEN]) {
    for (i, value) in numbers(r).iter().enumerate() {
        out[i * 8..i * 8 + 8].copy_from_slice(&value.to_le_bytes());
    }
    out[128..132].copy_from_slice(&r.vehicle.to_le_bytes());
    out[132] = r.stage.code() as u8;
    out[133] = status_code(r.status);
}

fn decode(b: &[u8; ROW_LEN]) -> Option<TelemetryRow> {
    let f = |i: usize| f64::from_le_bytes(b[i * 8..i * 8 + 8].try_into().expect("8 bytes"));
    Some(TelemetryRow {
        t_s: f(0),
        vehicle: u32::from_le_bytes(b[128..132].try_into().expect("4 bytes")),
        stage: Stage::from_code(u32::from(b[132]))?,
        x_m: f(1),
        y_m: f(2),
        z_m: f(3),
        heading_rad: f(4),
        speed_mps: f(5),
        lat_accel_mps2: f(6),
        along_accel_mps2: f(7),
        ref_x_m: f(8),
        ref_y_m: f(9),
        vp_x_m: f(10),
        vp_y_m: f(11),
        tracking_error_m: f(12),
        airspeed_mps: f(13),
        status: status_of(b[133])?,
        flown_lat_accel_mps2: f(14),
    })
}

fn invalid(path: &Path, what: String) -> io::Error {
    io::Error::new(
        io::ErrorKind::InvalidData,
        format!("{}: {what}", path.display()),
    )
}

/// Writes a shard's rows tick by tick, each row with its vehicle's global id.
pub struct RowsWriter {
    out: BufWriter<std::fs::File>,
    /// Airframe index → global vehicle id.
    ids: Vec<u32>,
    buffer: [u8; ROW_LEN],
}

impl RowsWriter {
    pub fn create(path: &Path, ids: Vec<u32>) -> io::Result<Self> {
        let mut out = BufWriter::new(std::fs::File::create(path)?);
        out.write_all(MAGIC)?;
        out.write_all(&FORMAT.to_le_bytes())?;
        out.write_all(&(ids.len() as u32).to_le_bytes())?;
        Ok(Self {
            out,
            ids,
            buffer: [0; ROW_LEN],
        })
    }

    /// Writes out the rows buffered so far.
    pub fn flush(&mut self) -> io::Result<()> {
        self.out.flush()
    }

    pub fn finish(mut self) -> io::Result<()> {
        self.out.flush()
    }
}

impl TickSink for RowsWriter {
    type Error = io::Error;

    /// `rows` are the shard plant's (airframe i's row at i).
    fn on_tick(&mut self, rows: &[TelemetryRow]) -> io::Result<()> {
        for (row, &id) in rows.iter().zip(&self.ids) {
            let row = TelemetryRow {
                vehicle: id,
                ..*row
            };
            encode(&row, &mut self.buffer);
            self.out.write_all(&self.buffer)?;
        }
        Ok(())
    }
}

/// Reads a shard's rows back one tick at a time.
pub struct RowsReader {
    input: BufReader<std::fs::File>,
    path: PathBuf,
    /// Rows per tick.
    pub vehicles: usize,
}

impl RowsReader {
    pub fn open(path: &Path) -> io::Result<Self> {
        let mut input = BufReader::new(std::fs::File::open(path)?);
        let mut head = [0u8; 16];
        input.read_exact(&mut head)?;
        if &head[..8] != MAGIC {
            return Err(invalid(path, "not a rows.bin of uavbs node".into()));
        }
        let format = u32::from_le_bytes(head[8..12].try_into().expect("4 bytes"));
        if format != FORMAT {
            return Err(invalid(
                path,
                format!("format {format}, this build reads {FORMAT}: run every host with the same uavbs"),
            ));
        }
        let vehicles = u32::from_le_bytes(head[12..16].try_into().expect("4 bytes")) as usize;
        Ok(Self {
            input,
            path: path.to_path_buf(),
            vehicles,
        })
    }

    /// Appends the next tick's rows to `rows`; false at the end of the file.
    pub fn next_tick(&mut self, rows: &mut Vec<TelemetryRow>) -> io::Result<bool> {
        let mut buffer = [0u8; ROW_LEN];
        for i in 0..self.vehicles {
            match self.input.read_exact(&mut buffer) {
                Ok(()) => {}
                Err(e) if e.kind() == io::ErrorKind::UnexpectedEof && i == 0 => return Ok(false),
                Err(e) => return Err(e),
            }
            let row = decode(&buffer).ok_or_else(|| {
                invalid(&self.path, "a row with an unknown stage or status".into())
            })?;
            rows.push(row);
        }
        Ok(true)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_come_back_bit_for_bit_with_their_global_ids() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join(ROWS_BIN);
        let mut writer = RowsWriter::create(&path, vec![4, 1]).unwrap();
        let row = |t: f64, stage, status| TelemetryRow {
            x_m: 0.1 + t,
            heading_rad: -std::f64::consts::PI / 3.0,
            flown_lat_accel_mps2: 1e-300,
            status,
            ..TelemetryRow::blank(t, 9, stage)
        };
        let ticks = [
            [
                row(0.0, Stage::Join, Status::Ok),
                row(0.0, Stage::Spare, Status::Failsafe),
            ],
            [
                row(1.0, Stage::Lost, Status::Lost),
                row(1.0, Stage::Transfer, Status::Ok),
            ],
        ];
        for tick in &ticks {
            writer.on_tick(tick).unwrap();
        }
        writer.finish().unwrap();
        let mut reader = RowsReader::open(&path).unwrap();
        assert_eq!(reader.vehicles, 2);
        for tick in &ticks {
            let mut rows = Vec::new();
            assert!(reader.next_tick(&mut rows).unwrap());
            let expected: Vec<TelemetryRow> = tick
                .iter()
                .zip([4, 1])
                .map(|(r, id)| TelemetryRow { vehicle: id, ..*r })
                .collect();
            assert_eq!(rows, expected);
        }
        assert!(!reader.next_tick(&mut Vec::new()).unwrap());
        std::fs::write(&path, b"UAVBSROW\x02\0\0\0\x01\0\0\0").unwrap();
        let refused = RowsReader::open(&path).err().unwrap().to_string();
        assert!(refused.contains("format 2"), "{refused}");
    }
}
