//! Flight log: one CSV row per control step, written by a background thread so the control
//! loop only moves a row into a channel.
//!
//! Frames and units: state, reference and error are **ENU** (x East, y North, z Up), m, m/s;
//! δ̂, u_d, u_e, u are virtual accelerations (m/s², ENU); the setpoint sent is MAVLink's
//! (quaternion `q_w..q_z` body FRD → NED, normalized thrust 0..1) plus the thrust in N.
//! The file is flushed at least once a second and completely when the log is finished (or the
//! last sender is dropped), so a Ctrl-C'd flight leaves a complete file.

use std::collections::HashMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};

/// Most critic weights a row carries.
pub const MAX_WEIGHTS: usize = 32;

/// Flight phase of a row.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Phase {
    /// Smooth climb from the ground to the trajectory's start.
    Climb,
    /// Tracking the trajectory.
    Track,
    /// Holding: the bridge hovers on its own controller, or the autopilot holds (safety).
    Hold,
    /// Landing (autopilot's land mode).
    Land,
    /// After a telemetry gap: the transfer from where the vehicle held back onto the plan.
    Rejoin,
}

impl Phase {
    /// Lower-case name used in the CSV.
    pub fn as_str(self) -> &'static str {
        match self {
            Phase::Climb => "climb",
            Phase::Track => "track",
            Phase::Hold => "hold",
            Phase::Land => "land",
            Phase::Rejoin => "rejoin",
        }
    }
}

/// One control step.
#[derive(Clone, Debug)]
pub struct Row {
    /// Mission time, s (vehicle clock since the climb started).
    pub time_s: f64,
    /// Vehicle timestamp of the LOCAL_POSITION_NED the step used, ms.
    pub vehicle_time_ms: u32,
    /// Phase.
    pub phase: Phase,
    /// Step period used, s.
    pub dt: f64,
    /// Position, ENU, m.
    pub p: [f64; 3],
    /// Velocity, ENU, m/s.
    pub v: [f64; 3],
    /// Reference position, ENU, m.
    pub ref_p: [f64; 3],
    /// Reference velocity, ENU, m/s.
    pub ref_v: [f64; 3],
    /// Error e = X − X_d, ENU.
    pub e: [f64; 6],
    /// ESO disturbance estimate δ̂ (velocity rows), m/s².
    pub delta_hat: [f64; 3],
    /// Disturbance-rejection part u_d, m/s².
    pub u_d: [f64; 3],
    /// Optimal-regulation part u_e, m/s².
    pub u_e: [f64; 3],
    /// Total u, m/s².
    pub u: [f64; 3],
    /// Critic weights (first `n_weights`).
    pub weights: [f64; MAX_WEIGHTS],
    /// Number of critic weights.
    pub n_weights: usize,
    /// σ = λ_min(N).
    pub sigma: f64,
    /// Instantaneous cost terms eᵀQe and uᵀRu.
    pub cost_e: f64,
    /// uᵀRu.
    pub cost_u: f64,
    /// Critic value estimate V̂(e).
    pub value: f64,
    /// Setpoint quaternion sent, `[w, x, y, z]` body FRD → NED (NaN if none sent).
    pub q: [f64; 4],
    /// Normalized thrust sent (NaN if none sent).
    pub thrust: f64,
    /// Thrust, N.
    pub thrust_n: f64,
    /// The allocation hit the tilt limit.
    pub tilt_limited: bool,
    /// The allocation hit a thrust limit.
    pub thrust_limited: bool,
    /// A setpoint was sent for this step.
    pub sent: bool,
    /// Link statistics: messages received, parse errors, setpoints sent.
    pub rx_msgs: u64,
    /// Frames rejected as malformed (junk, bad CRC, truncated, undecodable) or of an unknown
    /// message id.
    pub rx_errors: u64,
    /// Frames rejected by the link's security: unsigned or wrongly signed (replays included)
    /// while signing is on, or from an address other than the pinned autopilot.
    pub rx_rejected: u64,
    /// Valid frames from other systems or components, ignored.
    pub rx_ignored: u64,
    /// Setpoints sent so far.
    pub tx_setpoints: u64,
    /// Measured attitude (ATTITUDE_QUATERNION) at this step, `[w, x, y, z]` body FRD → NED
    /// (NaN if none yet).
    pub q_meas: [f64; 4],
    /// The acceleration the observer was told acted over this step (m/s², ENU; see
    /// `control::inner_loop`).
    pub u_applied: [f64; 3],
    /// The acceleration commanded (m/s², ENU): `u` through the inner-loop lead
    /// (`control::LeadCompensation`), before the tilt and thrust limits.
    pub u_cmd: [f64; 3],
    /// The link delay the step compensated (s): the law acted on the state predicted this far
    /// ahead, against the reference then (`control::delay`); 0 = none.
    pub delay_s: f64,
    /// Estimator resets found so far (`control::reset`).
    pub resets: u32,
    /// The re-anchoring offset (m, ENU): reported position − the position flown on; `p` and
    /// `ref_p` are in the reported frame (the plan shifted by the resets).
    pub reset_offset: [f64; 3],
    /// The stability guard's rung (`control::guard::GuardState::code`): 0 nominal, 1 the safer
    /// law, 2 HOLD asked.
    pub guard: u8,
}

impl Default for Row {
    fn default() -> Self {
        Row {
            time_s: 0.0,
            vehicle_time_ms: 0,
            phase: Phase::Hold,
            dt: 0.0,
            p: [0.0; 3],
            v: [0.0; 3],
            ref_p: [f64::NAN; 3],
            ref_v: [f64::NAN; 3],
            e: [f64::NAN; 6],
            delta_hat: [f64::NAN; 3],
            u_d: [f64::NAN; 3],
            u_e: [f64::NAN; 3],
            u: [f64::NAN; 3],
            weights: [f64::NAN; MAX_WEIGHTS],
            n_weights: 0,
            sigma: f64::NAN,
            cost_e: f64::NAN,
            cost_u: f64::NAN,
            value: f64::NAN,
            q: [f64::NAN; 4],
            thrust: f64::NAN,
            thrust_n: f64::NAN,
            tilt_limited: false,
            thrust_limited: false,
            sent: false,
            rx_msgs: 0,
            rx_errors: 0,
            rx_rejected: 0,
            rx_ignored: 0,
            tx_setpoints: 0,
            q_meas: [f64::NAN; 4],
            u_applied: [f64::NAN; 3],
            u_cmd: [f64::NAN; 3],
            delay_s: f64::NAN,
            resets: 0,
            reset_offset: [0.0; 3],
            guard: 0,
        }
    }
}

/// One cell of the flight log: floats with 6 decimals (`nan` when not finite), counters,
/// flags as 0/1, the phase by name.
#[derive(Clone, Copy, Debug)]
enum Cell {
    F(f64),
    U(u64),
    B(bool),
    S(&'static str),
}

impl serde::Serialize for Cell {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match *self {
            Cell::F(v) if v.is_finite() => s.serialize_str(&format!("{v:.6}")),
            Cell::F(_) => s.serialize_str("nan"),
            Cell::U(v) => s.serialize_u64(v),
            Cell::B(v) => s.serialize_u8(v as u8),
            Cell::S(v) => s.serialize_str(v),
        }
    }
}

/// Every column of a row with `n_weights` critic weights, in file order: the one list both the
/// header and the rows come from.
fn columns(r: &Row, n_weights: usize) -> Vec<(std::borrow::Cow<'static, str>, Cell)> {
    use std::borrow::Cow::{Borrowed, Owned};
    type Columns = Vec<(std::borrow::Cow<'static, str>, Cell)>;
    let f3 = |c: &mut Columns, names: [&'static str; 3], v: &[f64; 3]| {
        for (n, x) in names.iter().zip(v) {
            c.push((Borrowed(*n), Cell::F(*x)));
        }
    };
    let mut c: Columns = Vec::with_capacity(80 + n_weights);
    c.push((Borrowed("time_s"), Cell::F(r.time_s)));
    c.push((
        Borrowed("vehicle_time_ms"),
        Cell::U(r.vehicle_time_ms as u64),
    ));
    c.push((Borrowed("phase"), Cell::S(r.phase.as_str())));
    c.push((Borrowed("dt"), Cell::F(r.dt)));
    f3(&mut c, ["x", "y", "z"], &r.p);
    f3(&mut c, ["vx", "vy", "vz"], &r.v);
    f3(&mut c, ["ref_x", "ref_y", "ref_z"], &r.ref_p);
    f3(&mut c, ["ref_vx", "ref_vy", "ref_vz"], &r.ref_v);
    f3(&mut c, ["e_x", "e_y", "e_z"], &[r.e[0], r.e[1], r.e[2]]);
    f3(&mut c, ["e_vx", "e_vy", "e_vz"], &[r.e[3], r.e[4], r.e[5]]);
    f3(&mut c, ["dhat_x", "dhat_y", "dhat_z"], &r.delta_hat);
    f3(&mut c, ["ud_x", "ud_y", "ud_z"], &r.u_d);
    f3(&mut c, ["ue_x", "ue_y", "ue_z"], &r.u_e);
    f3(&mut c, ["u_x", "u_y", "u_z"], &r.u);
    for i in 0..n_weights {
        let w = if i < r.n_weights {
            r.weights[i]
        } else {
            f64::NAN
        };
        c.push((Owned(format!("w{i}")), Cell::F(w)));
    }
    for (n, v) in [
        ("sigma", r.sigma),
        ("cost_e", r.cost_e),
        ("cost_u", r.cost_u),
        ("value", r.value),
        ("q_w", r.q[0]),
        ("q_x", r.q[1]),
        ("q_y", r.q[2]),
        ("q_z", r.q[3]),
        ("thrust", r.thrust),
        ("thrust_n", r.thrust_n),
    ] {
        c.push((Borrowed(n), Cell::F(v)));
    }
    for (n, v) in [
        ("tilt_limited", r.tilt_limited),
        ("thrust_limited", r.thrust_limited),
        ("sent", r.sent),
    ] {
        c.push((Borrowed(n), Cell::B(v)));
    }
    for (n, v) in [
        ("rx_msgs", r.rx_msgs),
        ("rx_errors", r.rx_errors),
        ("rx_rejected", r.rx_rejected),
        ("rx_ignored", r.rx_ignored),
        ("tx_setpoints", r.tx_setpoints),
    ] {
        c.push((Borrowed(n), Cell::U(v)));
    }
    for (n, v) in [
        ("qm_w", r.q_meas[0]),
        ("qm_x", r.q_meas[1]),
        ("qm_y", r.q_meas[2]),
        ("qm_z", r.q_meas[3]),
    ] {
        c.push((Borrowed(n), Cell::F(v)));
    }
    f3(&mut c, ["ua_x", "ua_y", "ua_z"], &r.u_applied);
    f3(&mut c, ["uc_x", "uc_y", "uc_z"], &r.u_cmd);
    c.push((Borrowed("delay_s"), Cell::F(r.delay_s)));
    c.push((Borrowed("resets"), Cell::U(u64::from(r.resets))));
    f3(
        &mut c,
        ["reset_dx", "reset_dy", "reset_dz"],
        &r.reset_offset,
    );
    c.push((Borrowed("guard"), Cell::U(r.guard as u64)));
    c
}

/// The CSV header for `n_weights` critic weights (the names of [`columns`]).
pub fn header(n_weights: usize) -> String {
    columns(&Row::default(), n_weights)
        .into_iter()
        .map(|(n, _)| n.into_owned())
        .collect::<Vec<_>>()
        .join(",")
}

/// Handle to the writer thread. Cloneable sender side: [`FlightLog::sender`].
pub struct FlightLog {
    tx: Option<mpsc::Sender<Row>>,
    join: Option<JoinHandle<Result<u64>>>,
    path: PathBuf,
}

/// Sends rows to the writer thread (never blocks).
#[derive(Clone)]
pub struct LogSender(mpsc::Sender<Row>);

impl LogSender {
    /// Queue a row; dropped silently if the writer is gone.
    pub fn send(&self, row: Row) {
        self.0.send(row).ok();
    }
}

impl FlightLog {
    /// Create `path` (and its parent directory), write the header, start the writer.
    pub fn create(path: &Path, n_weights: usize) -> Result<Self> {
        if let Some(dir) = path.parent()
            && !dir.as_os_str().is_empty()
        {
            std::fs::create_dir_all(dir)
                .with_context(|| format!("creating log directory {}", dir.display()))?;
        }
        let file = File::create(path)
            .with_context(|| format!("creating flight log {}", path.display()))?;
        let mut w = csv::Writer::from_writer(BufWriter::new(file));
        let names: Vec<_> = columns(&Row::default(), n_weights)
            .into_iter()
            .map(|(n, _)| n)
            .collect();
        w.write_record(names.iter().map(|n| n.as_ref()))?;
        w.flush()?;
        let (tx, rx) = mpsc::channel::<Row>();
        let join = std::thread::Builder::new()
            .name("flightlog".into())
            .spawn(move || writer(rx, w, n_weights))
            .context("spawning the flight-log writer")?;
        Ok(FlightLog {
            tx: Some(tx),
            join: Some(join),
            path: path.to_path_buf(),
        })
    }

    /// Check, before a flight, that `path` can be written: its directory is created if
    /// missing, and the file opened for writing (created empty if it does not exist; an existing
    /// file is left as it is until [`FlightLog::create`] truncates it).
    pub fn check_writable(path: &Path) -> Result<()> {
        let check = || -> Result<()> {
            if path.is_dir() {
                bail!("it is a directory");
            }
            if let Some(dir) = path.parent()
                && !dir.as_os_str().is_empty()
            {
                std::fs::create_dir_all(dir)
                    .with_context(|| format!("creating its directory {}", dir.display()))?;
            }
            std::fs::OpenOptions::new()
                .append(true)
                .create(true)
                .open(path)?;
            Ok(())
        };
        check().with_context(|| format!("cannot write the flight log {}", path.display()))
    }

    /// A sender for the control loop.
    pub fn sender(&self) -> LogSender {
        LogSender(self.tx.clone().expect("log not finished"))
    }

    /// The file path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Close our sender, wait until every queued row is written and flushed; rows written.
    /// Other [`LogSender`]s must be dropped first or this waits for them.
    pub fn finish(mut self) -> Result<u64> {
        self.tx.take();
        match self.join.take() {
            Some(j) => j
                .join()
                .map_err(|_| anyhow::anyhow!("flight-log writer panicked"))?,
            None => Ok(0),
        }
    }
}

impl Drop for FlightLog {
    fn drop(&mut self) {
        self.tx.take();
        if let Some(j) = self.join.take() {
            j.join().ok();
        }
    }
}

fn writer(
    rx: mpsc::Receiver<Row>,
    mut w: csv::Writer<BufWriter<File>>,
    n_weights: usize,
) -> Result<u64> {
    let mut rows = 0u64;
    let mut last_flush = Instant::now();
    const FLUSH_EVERY: Duration = Duration::from_millis(500);
    loop {
        match rx.recv_timeout(FLUSH_EVERY) {
            Ok(row) => {
                let cells: Vec<Cell> = columns(&row, n_weights)
                    .into_iter()
                    .map(|(_, c)| c)
                    .collect();
                w.serialize(&cells)?;
                rows += 1;
            }
            Err(mpsc::RecvTimeoutError::Timeout) => {}
            Err(mpsc::RecvTimeoutError::Disconnected) => break,
        }
        if last_flush.elapsed() >= FLUSH_EVERY {
            w.flush()?;
            last_flush = Instant::now();
        }
    }
    w.flush()?;
    let inner = w
        .into_inner()
        .map_err(|e| anyhow::anyhow!("finishing the flight log: {}", e.error()))?;
    inner.get_ref().sync_data().ok();
    Ok(rows)
}

/// A flight log read back: numeric columns by name, and the phase column.
#[derive(Debug, Default)]
pub struct LogData {
    /// Column names in file order.
    pub names: Vec<String>,
    /// Numeric columns (non-numeric cells are NaN).
    pub cols: HashMap<String, Vec<f64>>,
    /// The `phase` column.
    pub phase: Vec<String>,
}

impl LogData {
    /// Number of rows.
    pub fn len(&self) -> usize {
        self.phase.len()
    }
    /// True if no rows.
    pub fn is_empty(&self) -> bool {
        self.phase.is_empty()
    }
    /// A column, or an error naming it.
    pub fn col(&self, name: &str) -> Result<&[f64]> {
        self.cols
            .get(name)
            .map(|v| v.as_slice())
            .with_context(|| format!("flight log has no column `{name}`"))
    }
    /// Names of the critic-weight columns `w0, w1, …`.
    pub fn weight_names(&self) -> Vec<String> {
        self.names
            .iter()
            .filter(|n| n.starts_with('w') && n[1..].parse::<usize>().is_ok())
            .cloned()
            .collect()
    }
}

/// Read a flight log CSV (the `csv` crate: quoting, ragged rows and non-UTF-8 text are its
/// errors, with the line). Anything that is not a flight log is named as such.
pub fn read(path: &Path) -> Result<LogData> {
    let not_a_log = || {
        format!(
            "{} is not an adp-bridge flight log (a CSV file with a `phase` column)",
            path.display()
        )
    };
    let mut rdr = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .from_path(path)
        .with_context(|| format!("opening {}", path.display()))?;
    let names: Vec<String> = rdr
        .headers()
        .with_context(not_a_log)?
        .iter()
        .map(str::to_string)
        .collect();
    let phase_idx = names
        .iter()
        .position(|n| n == "phase")
        .with_context(not_a_log)?;
    let mut data = LogData {
        names: names.clone(),
        ..Default::default()
    };
    let mut cols: Vec<Vec<f64>> = vec![Vec::new(); names.len()];
    for rec in rdr.records() {
        let rec = rec.with_context(not_a_log)?;
        for (k, c) in rec.iter().enumerate() {
            if k == phase_idx {
                data.phase.push(c.to_string());
                cols[k].push(f64::NAN);
            } else {
                cols[k].push(c.parse::<f64>().unwrap_or(f64::NAN));
            }
        }
    }
    for (n, c) in names.into_iter().zip(cols) {
        data.cols.insert(n, c);
    }
    Ok(data)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_has_the_required_columns() {
        let h = header(15);
        let names: Vec<&str> = h.split(',').collect();
        for c in [
            "time_s",
            "vehicle_time_ms",
            "phase",
            "x",
            "y",
            "z",
            "vx",
            "vy",
            "vz",
            "ref_x",
            "ref_y",
            "ref_z",
            "w0",
            "w14",
            "sigma",
            "cost_e",
            "q_w",
            "thrust",
            "guard",
        ] {
            assert!(names.contains(&c), "missing {c}");
        }
        assert!(!names.contains(&"w15"));
        // one column per quantity: no second copy of the critic's cost
        assert!(!names.contains(&"cost"));
        let mut seen = std::collections::HashSet::new();
        assert!(names.iter().all(|n| seen.insert(*n)), "a column twice");
    }

    #[test]
    fn a_row_round_trips_through_the_file() {
        let dir = std::env::temp_dir().join(format!("adp-flightlog-rt-{}", std::process::id()));
        let path = dir.join("f.csv");
        let log = FlightLog::create(&path, 3).unwrap();
        let mut r = Row {
            time_s: 1.25,
            vehicle_time_ms: 4321,
            phase: Phase::Track,
            p: [1.0, -2.0, 9.5],
            tilt_limited: true,
            rx_msgs: 77,
            n_weights: 2,
            ..Row::default()
        };
        r.weights[0] = 0.5;
        r.weights[1] = -0.25;
        log.sender().send(r);
        log.finish().unwrap();
        let d = read(&path).unwrap();
        assert_eq!(d.len(), 1);
        assert_eq!(d.phase[0], "track");
        assert_eq!(d.col("time_s").unwrap()[0], 1.25);
        assert_eq!(d.col("vehicle_time_ms").unwrap()[0], 4321.0);
        assert_eq!(d.col("z").unwrap()[0], 9.5);
        assert_eq!(d.col("tilt_limited").unwrap()[0], 1.0);
        assert_eq!(d.col("rx_msgs").unwrap()[0], 77.0);
        assert_eq!(d.col("w1").unwrap()[0], -0.25);
        assert!(
            d.col("w2").unwrap()[0].is_nan(),
            "a weight the row lacks is nan"
        );
        assert!(d.col("e_x").unwrap()[0].is_nan());
        std::fs::remove_dir_all(dir).ok();
    }

    #[test]
    fn rows_reach_the_file_within_a_second_while_running() {
        let dir = std::env::temp_dir().join(format!("adp-flightlog-flush-{}", std::process::id()));
        let path = dir.join("f.csv");
        let log = FlightLog::create(&path, 0).unwrap();
        let s = log.sender();
        s.send(Row::default());
        let deadline = Instant::now() + Duration::from_secs(1);
        let mut lines = 0;
        while Instant::now() < deadline && lines < 2 {
            std::thread::sleep(Duration::from_millis(50));
            lines = std::fs::read_to_string(&path).unwrap().lines().count();
        }
        assert_eq!(lines, 2, "header + row flushed within 1 s");
        drop(s);
        log.finish().unwrap();
        std::fs::remove_dir_all(dir).ok();
    }

    #[test]
    fn write_then_read_back() {
        let dir = std::env::temp_dir().join(format!("adp-flightlog-{}", std::process::id()));
        let path = dir.join("f.csv");
        let log = FlightLog::create(&path, 3).unwrap();
        let s = log.sender();
        for k in 0..10 {
            let mut r = Row {
                time_s: k as f64 * 0.01,
                vehicle_time_ms: 1000 + k * 10,
                phase: if k < 5 { Phase::Climb } else { Phase::Track },
                n_weights: 3,
                ..Default::default()
            };
            r.p = [1.0, 2.0, k as f64];
            r.weights[..3].copy_from_slice(&[0.1, 0.2, 0.3]);
            s.send(r);
        }
        drop(s);
        assert_eq!(log.finish().unwrap(), 10);
        let d = read(&path).unwrap();
        assert_eq!(d.len(), 10);
        assert_eq!(d.phase[0], "climb");
        assert_eq!(d.phase[9], "track");
        assert_eq!(d.col("z").unwrap()[9], 9.0);
        assert_eq!(d.col("vehicle_time_ms").unwrap()[1], 1010.0);
        assert!(d.col("ref_x").unwrap()[0].is_nan());
        assert_eq!(d.weight_names(), vec!["w0", "w1", "w2"]);
        std::fs::remove_dir_all(dir).ok();
    }
}
