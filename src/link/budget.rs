//! The link's byte budget (issue 22): what the streams and the setpoints need on the wire, the
//! rates that fit a link of known capacity, and a refusal, naming the rates, when the slowest
//! rate the controller accepts does not fit. Pure: the caller passes the capacity and the rates.
//!
//! Capacity: a serial link's is its baud rate ÷ 10 (8N1: ten bits a byte), each way; UDP and TCP
//! are unlimited unless `link.bytes_per_s` says otherwise (a radio behind a UDP bridge). A
//! share of it ([`Wanted::margin`]) is kept free for what the budget does not count (a GCS's
//! parameter download, STATUSTEXT bursts, retries).
//!
//! Costs, MAVLink 2 without signing (a 10-byte header and a 2-byte CRC: 12 bytes on top of the
//! payload at its longest; signing adds 13): down, per position `LOCAL_POSITION_NED` (40) and
//! `ATTITUDE_QUATERNION` (60), on PX4 `ODOMETRY` (245, for its reset counter: on a limited
//! link only in what the core streams leave, at most [`ODOMETRY_LIMITED_HZ`]), and at fixed rates HEARTBEAT 1 Hz, SYS_STATUS
//! 2 Hz, EXTENDED_SYS_STATE 5 Hz and the TIMESYNC answers 4 Hz plus [`ALLOWANCE_DOWN`]; up, per
//! setpoint `SET_ATTITUDE_TARGET` (51: rust-mavlink drops the unused `thrust_body` extension's
//! trailing zeros) and at fixed rates HEARTBEAT 1 Hz and TIMESYNC 4 Hz plus [`ALLOWANCE_UP`].
//!
//! Rates: position and attitude first — the highest of the configured rate and [`LADDER_HZ`]
//! below it that fits both ways with its setpoints; if none at or above the slowest rate the
//! stale-telemetry rule accepts fits, the flight is refused before anything is sent — then
//! ODOMETRY at the highest of [`ODOMETRY_LADDER_HZ`] that still fits (0: off; the bridge then
//! finds resets from the position's steps, as on autopilots that do not stream it).

use std::fmt;

use super::clock::STALE_CAP_MS;

/// A MAVLink 2 frame's bytes on top of its payload (header 10, CRC 2).
pub const MAV2_OVERHEAD: f64 = 12.0;
/// The signature's bytes (link id 1, timestamp 6, signature 6).
pub const SIGNATURE: f64 = 13.0;
/// Payloads at their longest (bytes).
pub const LOCAL_POSITION_NED: f64 = 28.0;
/// See [`LOCAL_POSITION_NED`].
pub const ATTITUDE_QUATERNION: f64 = 48.0;
/// See [`LOCAL_POSITION_NED`].
pub const ODOMETRY: f64 = 233.0;
/// The bridge's own setpoint (the `thrust_body` extension is all zeros: truncated).
pub const SET_ATTITUDE_TARGET: f64 = 39.0;
/// See [`LOCAL_POSITION_NED`].
pub const HEARTBEAT: f64 = 9.0;
/// See [`LOCAL_POSITION_NED`].
pub const SYS_STATUS: f64 = 43.0;
/// See [`LOCAL_POSITION_NED`].
pub const EXTENDED_SYS_STATE: f64 = 2.0;
/// See [`LOCAL_POSITION_NED`].
pub const TIMESYNC: f64 = 18.0;
/// Down, bytes/s not in a stream: acks, STATUSTEXT, parameter values.
pub const ALLOWANCE_DOWN: f64 = 150.0;
/// Up, bytes/s not in a stream: commands, parameter reads.
pub const ALLOWANCE_UP: f64 = 100.0;
/// The rates tried below the configured one (Hz).
pub const LADDER_HZ: [f64; 6] = [100.0, 50.0, 40.0, 25.0, 20.0, 10.0];
/// ODOMETRY's rate on a limited link (Hz): its reset counter, not the control loop's input.
pub const ODOMETRY_LIMITED_HZ: f64 = 10.0;

/// The slowest position stream the bridge flies on (Hz): one position per longest control step
/// (`link.dt_max_ms`) and four per stale-telemetry limit (one lost position never trips it). The
/// limit grows with the measured period up to [`STALE_CAP_MS`] (or `link.stale_telemetry_ms`
/// if larger, `link::clock::stale_limit_ms`), so it is the cap that bounds the rate here.
pub fn min_position_hz(stale_telemetry_ms: f64, dt_max_ms: f64) -> f64 {
    (4000.0 / stale_telemetry_ms.max(STALE_CAP_MS)).max(1000.0 / dt_max_ms)
}

/// What the link carries each way (bytes/s); `None`: unlimited.
#[derive(Clone, Debug, PartialEq)]
pub struct Capacity {
    /// Bytes/s each way, if known.
    pub bytes_per_s: Option<f64>,
    /// Where the figure comes from, for the log ("serial 115200 baud", "link.bytes_per_s").
    pub source: String,
}

impl Capacity {
    /// The capacity of `address` (`serial:DEV:BAUD` → BAUD ÷ 10), unless `bytes_per_s` is
    /// given (`link.bytes_per_s`), which wins.
    pub fn of(address: &str, bytes_per_s: Option<f64>) -> Capacity {
        if let Some(b) = bytes_per_s {
            return Capacity {
                bytes_per_s: Some(b),
                source: format!("link.bytes_per_s = {b:.0}"),
            };
        }
        let baud = address
            .strip_prefix("serial:")
            .and_then(|rest| rest.rsplit_once(':'))
            .and_then(|(_, b)| b.parse::<u32>().ok())
            .filter(|b| *b > 0);
        match baud {
            Some(b) => Capacity {
                bytes_per_s: Some(f64::from(b) / 10.0),
                source: format!("serial {b} baud"),
            },
            None => Capacity {
                bytes_per_s: None,
                source: "unlimited (set link.bytes_per_s for a radio)".into(),
            },
        }
    }
}

/// What the flight asks for.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Wanted {
    /// The configured position and attitude rate (Hz): the ceiling.
    pub ceiling_hz: f64,
    /// The slowest rate the stale-telemetry rule accepts (Hz).
    pub min_hz: f64,
    /// Setpoints at a fixed rate (Hz); `None`: one per position.
    pub fixed_setpoint_hz: Option<f64>,
    /// The autopilot streams ODOMETRY for its reset counter (PX4).
    pub odometry: bool,
    /// MAVLink 2 signing on (13 bytes a frame).
    pub signed: bool,
    /// Share of the capacity kept free, in `[0, 0.9)`.
    pub margin: f64,
}

/// The rates chosen and what they cost.
#[derive(Clone, Debug, PartialEq)]
pub struct Plan {
    /// The capacity planned against.
    pub capacity: Capacity,
    /// LOCAL_POSITION_NED and ATTITUDE_QUATERNION (Hz).
    pub rate_hz: f64,
    /// Setpoints (Hz).
    pub setpoint_hz: f64,
    /// ODOMETRY (Hz; 0 when not asked).
    pub odometry_hz: f64,
    /// What was asked when it was lowered to fit (Hz).
    pub lowered_from: Option<f64>,
    /// Bytes/s down (vehicle → bridge) and up.
    pub down_bps: f64,
    /// See [`Plan::down_bps`].
    pub up_bps: f64,
    /// The share kept free.
    pub margin: f64,
}

/// The slowest acceptable rate does not fit.
#[derive(Clone, Debug, PartialEq)]
pub struct TooSlow {
    /// The capacity.
    pub capacity: Capacity,
    /// The slowest rate the controller accepts (Hz).
    pub min_hz: f64,
    /// Bytes/s it needs down and up.
    pub need_down: f64,
    /// See [`TooSlow::need_down`].
    pub need_up: f64,
    /// Bytes/s usable each way (the margin kept free).
    pub usable: f64,
    /// The fastest position rate that would fit (Hz; 0 if not even one).
    pub fits_hz: f64,
    /// The share kept free.
    pub margin: f64,
}

fn frame(payload: f64, signed: bool) -> f64 {
    payload + MAV2_OVERHEAD + if signed { SIGNATURE } else { 0.0 }
}

/// Bytes/s down and up at position rate `f` (Hz), setpoints at `sp` (Hz), ODOMETRY at `odo`.
pub fn cost(f: f64, sp: f64, odo: f64, signed: bool) -> (f64, f64) {
    let fr = |p| frame(p, signed);
    let down = f * (fr(LOCAL_POSITION_NED) + fr(ATTITUDE_QUATERNION))
        + odo * fr(ODOMETRY)
        + fr(HEARTBEAT)
        + 2.0 * fr(SYS_STATUS)
        + 5.0 * fr(EXTENDED_SYS_STATE)
        + 4.0 * fr(TIMESYNC)
        + ALLOWANCE_DOWN;
    let up = sp * fr(SET_ATTITUDE_TARGET) + fr(HEARTBEAT) + 4.0 * fr(TIMESYNC) + ALLOWANCE_UP;
    (down, up)
}

/// ODOMETRY's rates tried on a limited link after the core streams fit (Hz; 0: off, resets
/// then found from the position's steps alone).
pub const ODOMETRY_LADDER_HZ: [f64; 5] = [ODOMETRY_LIMITED_HZ, 5.0, 2.0, 1.0, 0.0];

/// The rates for `w` on `cap` (see the module docs): position and attitude first (with the
/// setpoints they drive), then ODOMETRY in what is left.
pub fn plan(cap: &Capacity, w: &Wanted) -> Result<Plan, TooSlow> {
    let margin = if w.margin.is_finite() {
        w.margin.clamp(0.0, 0.9)
    } else {
        0.0
    };
    let sp = |f: f64| w.fixed_setpoint_hz.unwrap_or(f);
    let made = |f: f64, odo: f64, lowered_from: Option<f64>| {
        let (down, up) = cost(f, sp(f), odo, w.signed);
        Plan {
            capacity: cap.clone(),
            rate_hz: f,
            setpoint_hz: sp(f),
            odometry_hz: odo,
            lowered_from,
            down_bps: down,
            up_bps: up,
            margin,
        }
    };
    let Some(bytes) = cap.bytes_per_s else {
        let odo = if w.odometry { w.ceiling_hz } else { 0.0 };
        return Ok(made(w.ceiling_hz, odo, None));
    };
    let usable = bytes * (1.0 - margin);
    let fits = |f: f64, odo: f64| {
        let (d, u) = cost(f, sp(f), odo, w.signed);
        d <= usable && u <= usable
    };
    let candidates = std::iter::once(w.ceiling_hz).chain(
        LADDER_HZ
            .iter()
            .copied()
            .filter(|f| *f < w.ceiling_hz && *f >= w.min_hz),
    );
    for f in candidates {
        if f >= w.min_hz && fits(f, 0.0) {
            let odo = if w.odometry {
                ODOMETRY_LADDER_HZ
                    .iter()
                    .map(|o| o.min(f))
                    .find(|o| fits(f, *o))
                    .unwrap_or(0.0)
            } else {
                0.0
            };
            return Ok(made(f, odo, (f < w.ceiling_hz).then_some(w.ceiling_hz)));
        }
    }
    let (need_down, need_up) = cost(w.min_hz, sp(w.min_hz), 0.0, w.signed);
    // The fastest whole rate that would fit (for the message).
    let fits_hz = (1..=w.min_hz.ceil() as u32)
        .rev()
        .map(f64::from)
        .find(|f| fits(*f, 0.0))
        .unwrap_or(0.0);
    Err(TooSlow {
        capacity: cap.clone(),
        min_hz: w.min_hz,
        need_down,
        need_up,
        usable,
        fits_hz,
        margin,
    })
}

impl Plan {
    /// The start-up line.
    pub fn line(&self) -> String {
        let share = |b: f64| match self.capacity.bytes_per_s {
            Some(c) if c > 0.0 => format!(" ({:.0} % of the link)", 100.0 * b / c),
            _ => String::new(),
        };
        let cap = match self.capacity.bytes_per_s {
            Some(c) => format!("{} = {:.1} kB/s each way", self.capacity.source, c / 1000.0),
            None => self.capacity.source.clone(),
        };
        let lowered = match self.lowered_from {
            Some(f) => format!(" (asked {f:.0} Hz: lowered to fit)"),
            None => String::new(),
        };
        let odo = if self.odometry_hz > 0.0 {
            format!(", ODOMETRY at {:.0} Hz", self.odometry_hz)
        } else {
            String::new()
        };
        let kept = if self.capacity.bytes_per_s.is_some() {
            format!(
                "; {:.0} % kept free (link.budget_margin)",
                100.0 * self.margin
            )
        } else {
            String::new()
        };
        format!(
            "link budget: {cap}: LOCAL_POSITION_NED and ATTITUDE_QUATERNION at {:.0} Hz{lowered}, \
             setpoints at {:.0} Hz{odo}; down {:.1} kB/s{}, up {:.1} kB/s{}{kept}",
            self.rate_hz,
            self.setpoint_hz,
            self.down_bps / 1000.0,
            share(self.down_bps),
            self.up_bps / 1000.0,
            share(self.up_bps),
        )
    }
}

impl fmt::Display for TooSlow {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let c = self.capacity.bytes_per_s.unwrap_or(f64::INFINITY);
        write!(
            f,
            "link budget: {} = {:.2} kB/s each way: LOCAL_POSITION_NED and ATTITUDE_QUATERNION \
             at {:.0} Hz (the slowest the stale-telemetry rule accepts: link.stale_telemetry_ms, \
             link.dt_max_ms) with setpoints at the same rate need {:.2} kB/s down and {:.2} kB/s \
             up with heartbeat, status and TIMESYNC; {:.2} kB/s is usable ({:.0} % kept free): \
             at most {:.0} Hz. Not flying: use a faster link (PX4 recommends 921600 baud for an \
             onboard link) or set link.bytes_per_s",
            self.capacity.source,
            c / 1000.0,
            self.min_hz,
            self.need_down / 1000.0,
            self.need_up / 1000.0,
            self.usable / 1000.0,
            100.0 * self.margin,
            self.fits_hz,
        )
    }
}

impl std::error::Error for TooSlow {}

#[cfg(test)]
mod tests {
    use super::*;

    fn wanted(ceiling_hz: f64, odometry: bool) -> Wanted {
        Wanted {
            ceiling_hz,
            min_hz: 20.0,
            fixed_setpoint_hz: None,
            odometry,
            signed: false,
            margin: 0.2,
        }
    }

    #[test]
    fn capacity_from_the_address_or_the_config() {
        let c = Capacity::of("serial:/dev/ttyAMA0:115200", None);
        assert_eq!(c.bytes_per_s, Some(11_520.0));
        assert_eq!(c.source, "serial 115200 baud");
        assert_eq!(Capacity::of("udpin:0.0.0.0:14540", None).bytes_per_s, None);
        assert_eq!(Capacity::of("serial:/dev/ttyS0:x", None).bytes_per_s, None);
        let c = Capacity::of("udpin:0.0.0.0:14540", Some(3000.0));
        assert_eq!(c.bytes_per_s, Some(3000.0));
        assert!(c.source.contains("link.bytes_per_s"));
    }

    #[test]
    fn frames_are_payload_plus_twelve_and_signing_thirteen() {
        // One position and its attitude: (28 + 12) + (48 + 12) = 100 B.
        let (d0, _) = cost(0.0, 0.0, 0.0, false);
        let (d1, u1) = cost(1.0, 1.0, 0.0, false);
        assert!((d1 - d0 - 100.0).abs() < 1e-9);
        let (_, u0) = cost(0.0, 0.0, 0.0, false);
        assert!((u1 - u0 - 51.0).abs() < 1e-9);
        let (s1, _) = cost(1.0, 1.0, 0.0, true);
        let (s0, _) = cost(0.0, 0.0, 0.0, true);
        assert!((s1 - s0 - 126.0).abs() < 1e-9);
    }

    #[test]
    fn rates_fit_each_baud_rate_or_the_flight_is_refused() {
        let at = |baud: u32, odo: bool| {
            plan(
                &Capacity::of(&format!("serial:/dev/x:{baud}"), None),
                &wanted(100.0, odo),
            )
        };
        // 921600: everything at 100 Hz, ODOMETRY at 10 Hz on a limited link.
        let p = at(921_600, true).unwrap();
        assert_eq!(
            (p.rate_hz, p.setpoint_hz, p.odometry_hz),
            (100.0, 100.0, 10.0)
        );
        assert_eq!(p.lowered_from, None);
        // 115200 (9.2 kB/s usable): 100 Hz needs 10.7 kB/s down → 50 Hz.
        let p = at(115_200, false).unwrap();
        assert_eq!((p.rate_hz, p.lowered_from), (50.0, Some(100.0)));
        assert!(p.down_bps <= 0.8 * 11_520.0 && p.up_bps <= 0.8 * 11_520.0);
        let line = p.line();
        assert!(
            line.contains("serial 115200 baud = 11.5 kB/s each way")
                && line.contains("at 50 Hz (asked 100 Hz: lowered to fit)")
                && line.contains("% of the link")
                && line.contains("20 % kept free"),
            "{line}"
        );
        // 57600 (4.6 kB/s usable): 40 Hz; on PX4 ODOMETRY gets what is left (0.1 kB/s: off).
        assert_eq!(at(57_600, false).unwrap().rate_hz, 40.0);
        let p = at(57_600, true).unwrap();
        assert_eq!((p.rate_hz, p.odometry_hz), (40.0, 0.0));
        assert!(!p.line().contains("ODOMETRY"), "{}", p.line());
        // 115200 on PX4: 50 Hz, ODOMETRY 10 Hz fits beside it (5.5 + 2.6 of 9.2 kB/s).
        let p = at(115_200, true).unwrap();
        assert_eq!((p.rate_hz, p.odometry_hz), (50.0, 10.0));
        // 19200 (1.5 kB/s usable): not even 20 Hz → refused, naming the rates.
        let e = at(19_200, false).unwrap_err();
        assert!(e.fits_hz > 0.0 && e.fits_hz < 20.0, "{e:?}");
        let m = e.to_string();
        assert!(
            m.contains("serial 19200 baud") && m.contains("at 20 Hz") && m.contains("Not flying"),
            "{m}"
        );
    }

    #[test]
    fn unlimited_links_keep_the_configured_rate_and_fixed_setpoints_count() {
        let p = plan(
            &Capacity::of("udpin:0.0.0.0:14540", None),
            &wanted(100.0, true),
        )
        .unwrap();
        assert_eq!((p.rate_hz, p.odometry_hz), (100.0, 100.0));
        assert!(!p.line().contains("% of the link"), "{}", p.line());
        // A fixed setpoint rate is what goes up, whatever the position rate.
        let mut w = wanted(50.0, false);
        w.fixed_setpoint_hz = Some(20.0);
        let p = plan(&Capacity::of("serial:/dev/x:921600", None), &w).unwrap();
        assert_eq!((p.rate_hz, p.setpoint_hz), (50.0, 20.0));
        // A ceiling below the ladder's steps is kept when it fits.
        let p = plan(
            &Capacity::of("serial:/dev/x:921600", None),
            &wanted(30.0, false),
        )
        .unwrap();
        assert_eq!(p.rate_hz, 30.0);
    }
}
