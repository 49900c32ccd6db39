//! The truth log: the simulator's true state (what no estimator sees) as one CSV row per
//! sample, written with the `csv` crate from one serde record type that defines the columns.

use super::{Mode, Vehicle};
use crate::error::SimError;
use crate::frames::q_ned_frd_from_q_enu_flu;
use nalgebra::Vector3;
use serde::Serialize;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

/// One row of the truth log.
#[derive(Clone, Copy, Debug)]
pub struct TruthRow {
    /// Sim boot clock, ms.
    pub time_boot_ms: u32,
    /// Position, m, ENU.
    pub p: Vector3<f64>,
    /// Velocity, m/s, ENU.
    pub v: Vector3<f64>,
    /// Lumped disturbance δ_v, m/s², ENU.
    pub delta_v: Vector3<f64>,
    /// Attitude (roll, pitch, yaw) NED/FRD, rad.
    pub rpy_ned: (f64, f64, f64),
    /// Collective thrust, N.
    pub thrust_n: f64,
    /// Mode.
    pub mode: Mode,
    /// Armed.
    pub armed: bool,
    /// Landed.
    pub landed: bool,
    /// What the reported position adds to the true one (emulated estimator resets), m, ENU.
    pub est_offset: Vector3<f64>,
}

impl TruthRow {
    pub(super) fn of(v: &Vehicle) -> Self {
        let s = v.quad.state();
        let q_ned = q_ned_frd_from_q_enu_flu(&s.q);
        TruthRow {
            time_boot_ms: v.time_boot_ms(),
            p: s.p,
            v: s.v,
            delta_v: v.quad.lumped_disturbance(),
            rpy_ned: q_ned.euler_angles(),
            thrust_n: s.thrust_n,
            mode: v.mode,
            armed: v.armed,
            landed: s.landed,
            est_offset: v.est_offset,
        }
    }
}

/// The CSV record: one field per column, in column order (the header is the field names).
#[derive(Default, Serialize)]
struct Record {
    time_boot_ms: u32,
    x: f64,
    y: f64,
    z: f64,
    vx: f64,
    vy: f64,
    vz: f64,
    delta_vx: f64,
    delta_vy: f64,
    delta_vz: f64,
    roll: f64,
    pitch: f64,
    yaw: f64,
    thrust_n: f64,
    mode: &'static str,
    armed: u8,
    landed: u8,
    est_dx: f64,
    est_dy: f64,
    est_dz: f64,
}

/// Rounds to `decimals` places (µm, µm/s, µrad are below anything the sim resolves; the
/// log stays readable).
fn round(x: f64, decimals: i32) -> f64 {
    let k = 10f64.powi(decimals);
    // + 0.0 turns a rounded −0.0 into 0.0.
    (x * k).round() / k + 0.0
}

impl From<&TruthRow> for Record {
    fn from(r: &TruthRow) -> Self {
        let r6 = |x: f64| round(x, 6);
        Record {
            time_boot_ms: r.time_boot_ms,
            x: r6(r.p.x),
            y: r6(r.p.y),
            z: r6(r.p.z),
            vx: r6(r.v.x),
            vy: r6(r.v.y),
            vz: r6(r.v.z),
            delta_vx: r6(r.delta_v.x),
            delta_vy: r6(r.delta_v.y),
            delta_vz: r6(r.delta_v.z),
            roll: r6(r.rpy_ned.0),
            pitch: r6(r.rpy_ned.1),
            yaw: r6(r.rpy_ned.2),
            thrust_n: round(r.thrust_n, 4),
            mode: r.mode.name(),
            armed: u8::from(r.armed),
            landed: u8::from(r.landed),
            est_dx: r6(r.est_offset.x),
            est_dy: r6(r.est_offset.y),
            est_dz: r6(r.est_offset.z),
        }
    }
}

/// A truth-log CSV file being written (header first, then one row per [`TruthLog::write`]).
pub struct TruthLog {
    path: PathBuf,
    w: csv::Writer<BufWriter<File>>,
    rows: u64,
}

impl std::fmt::Debug for TruthLog {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TruthLog")
            .field("path", &self.path)
            .field("rows", &self.rows)
            .finish()
    }
}

impl TruthLog {
    /// Creates (truncates) `path`, making missing parent directories, and writes the header.
    pub fn create(path: &Path) -> Result<Self, SimError> {
        let err = |source| SimError::File {
            path: path.to_path_buf(),
            source,
        };
        if let Some(dir) = path.parent()
            && !dir.as_os_str().is_empty()
        {
            std::fs::create_dir_all(dir).map_err(err)?;
        }
        let file = File::create(path).map_err(err)?;
        let mut log = TruthLog {
            path: path.to_path_buf(),
            w: csv::WriterBuilder::new()
                .has_headers(false)
                .from_writer(BufWriter::new(file)),
            rows: 0,
        };
        log.w
            .write_record(Self::columns())
            .map_err(|e| log.error(e))?;
        Ok(log)
    }

    /// The column names, in order: the field names of the record type, as the `csv` crate's
    /// serde support writes them.
    pub fn columns() -> Vec<String> {
        let mut w = csv::Writer::from_writer(Vec::new());
        // Serializing a record into memory can't fail; the header is its first line.
        let _ = w.serialize(Record::default());
        let bytes = w.into_inner().unwrap_or_default();
        let text = String::from_utf8_lossy(&bytes);
        let header = text.lines().next().unwrap_or_default();
        header.split(',').map(String::from).collect()
    }

    /// Appends one row.
    pub fn write(&mut self, row: &TruthRow) -> Result<(), SimError> {
        self.w
            .serialize(Record::from(row))
            .map_err(|e| self.error(e))?;
        self.rows += 1;
        Ok(())
    }

    /// Rows written.
    pub fn rows(&self) -> u64 {
        self.rows
    }

    /// Flushes buffered rows to the file.
    pub fn flush(&mut self) -> Result<(), SimError> {
        self.w.flush().map_err(|source| SimError::File {
            path: self.path.clone(),
            source,
        })
    }

    fn error(&self, e: csv::Error) -> SimError {
        SimError::File {
            path: self.path.clone(),
            source: std::io::Error::other(e),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::SimConfig;

    #[test]
    fn header_matches_the_record_and_rows_parse_back() {
        let dir = std::env::temp_dir().join(format!("adp-sim-truth-{}", std::process::id()));
        let path = dir.join("nested/truth.csv");
        let v = Vehicle::new(SimConfig::paper()).unwrap();
        let mut log = TruthLog::create(&path).unwrap();
        log.write(&v.truth()).unwrap();
        log.flush().unwrap();
        drop(log);
        let mut r = csv::Reader::from_path(&path).unwrap();
        let header: Vec<String> = r.headers().unwrap().iter().map(String::from).collect();
        assert_eq!(header, TruthLog::columns());
        let rows: Vec<csv::StringRecord> = r.records().map(Result::unwrap).collect();
        assert_eq!(rows.len(), 1);
        assert_eq!(rows[0].len(), header.len());
        assert_eq!(rows[0][1].parse::<f64>().unwrap(), -5.0);
        assert_eq!(&rows[0][14], "POSCTL");
        assert_eq!(&rows[0][15], "1");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
