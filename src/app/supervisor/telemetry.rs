//! Telemetry streams before the flight: ask for them ([`Supervisor::request_telemetry`]:
//! SET_MESSAGE_INTERVAL, and where the autopilot refuses or does not answer, ArduPilot's stream
//! groups — REQUEST_DATA_STREAM, what its MAVx_ rate parameters set — saying so), then measure
//! what really arrives during the setpoint warm-up ([`Supervisor::check_rates`]) and refuse to
//! fly when the position stream is too slow for the stale-telemetry limit.

use tokio::time::Instant;

use anyhow::{Result, bail};
use mavlink::dialects::common::MavResult;

use super::Supervisor;
use crate::app::config::RateRequest;
use crate::app::state::PosSample;
use crate::app::summary::StreamSetup;
use crate::link::Profile;
use crate::link::budget::min_position_hz;
use crate::link::clock::STALE_CAP_MS;
use crate::link::messages::{self, Command, DataStream};
use crate::link::ratewatch::{RateNews, RateWatch, StreamMark};

/// While the position stream stays low, the bridge asks for its rates again at most this often
/// (s of vehicle time): once at the drop, then again while it lasts.
const REASSERT_EVERY_S: f64 = 2.0;

/// One stream [`Supervisor::request_telemetry`] asks for.
struct WantedStream {
    /// The message's name (log lines, errors).
    name: &'static str,
    /// The message id.
    id: u32,
    /// The rate asked (Hz).
    hz: f64,
    /// The ArduPilot stream group that carries it (REQUEST_DATA_STREAM), if one does.
    group: Option<DataStream>,
    /// Needed to fly: `link.require_rate_ack` makes its refusal fatal.
    needed: bool,
}

impl Supervisor {
    /// SET_MESSAGE_INTERVAL for `id` at `hz`: its final answer, retried only while there is
    /// none (a refusal is an answer: asking again would only repeat it).
    async fn ask_interval(&mut self, name: &str, id: u32, hz: f64) -> Result<Option<MavResult>> {
        let patience = self.acked();
        let what = format!("SET_MESSAGE_INTERVAL {name} {hz} Hz");
        let seq0 = self.ack_seq;
        let r = self
            .command_until(
                &what,
                Command::SetMessageInterval { id, hz },
                patience,
                |_, ack| ack.is_some(),
                |_| false,
            )
            .await;
        match r {
            Ok(_) => Ok(self.ack_since(id_of_interval(), seq0)),
            Err(e) if super::interrupt(&e).is_some() => Err(e),
            Err(_) => Ok(None),
        }
    }

    /// Ask for the streams the flight needs: LOCAL_POSITION_NED and ATTITUDE_QUATERNION at
    /// `link.telemetry_rate_hz`, EXTENDED_SYS_STATE (landed state) at 5 Hz, on PX4 ODOMETRY
    /// (its estimator's `reset_counter`) at the link budget's rate (`link::budget`: the
    /// position rate, at most 10 Hz on a limited link) and, on ArduPilot, its readiness reports
    /// (SYS_STATUS, EKF_STATUS_REPORT) at 2 Hz. A refused or unanswered request falls back, on ArduPilot, to the stream group that carries the message
    /// (REQUEST_DATA_STREAM; ATTITUDE stands in for the quaternion, HEARTBEAT.system_status
    /// for the landed state); `link.require_rate_ack` makes it fatal instead. Said in the log.
    pub(super) async fn request_telemetry(&mut self) -> Result<()> {
        let groups_only = self.shared.cfg.link.rate_request == RateRequest::StreamGroups;
        for want in self.wanted_streams() {
            let setup = if groups_only {
                self.ask_group_only(&want)
            } else {
                self.ask_stream(&want).await?
            };
            self.telemetry.record(want.name, setup);
        }
        Ok(())
    }

    /// The streams [`Self::request_telemetry`] asks for, on this autopilot.
    fn wanted_streams(&self) -> Vec<WantedStream> {
        let hz = self.shared.cfg.link.telemetry_rate_hz;
        let want = |name, id, rate, group, needed| WantedStream {
            name,
            id,
            hz: rate,
            group,
            needed,
        };
        let mut wanted = vec![
            want(
                "LOCAL_POSITION_NED",
                messages::MSG_LOCAL_POSITION_NED,
                hz,
                Some(DataStream::Position),
                true,
            ),
            want(
                "ATTITUDE_QUATERNION",
                messages::MSG_ATTITUDE_QUATERNION,
                hz,
                Some(DataStream::Extra1),
                true,
            ),
            want(
                "EXTENDED_SYS_STATE",
                messages::MSG_EXTENDED_SYS_STATE,
                5.0,
                None,
                false,
            ),
        ];
        match self.profile() {
            // PX4: its estimator's reset counter (`control::reset`); not needed to fly.
            // (None on a link too slow for it: resets are then found from position steps.)
            Profile::Px4 => {
                let odo = self.shared.budget.odometry_hz;
                if odo > 0.0 {
                    wanted.push(want("ODOMETRY", messages::MSG_ODOMETRY, odo, None, false));
                }
            }
            Profile::Ardupilot => {
                wanted.push(want(
                    "SYS_STATUS",
                    messages::MSG_SYS_STATUS,
                    2.0,
                    Some(DataStream::ExtendedStatus),
                    false,
                ));
                wanted.push(want(
                    "EKF_STATUS_REPORT",
                    messages::MSG_EKF_STATUS_REPORT,
                    2.0,
                    Some(DataStream::Extra3),
                    false,
                ));
            }
        }
        wanted
    }

    /// `link.rate_request = "stream_groups"` (checked with the config: ArduPilot only): only
    /// the stream group that carries `want`, if one does; no SET_MESSAGE_INTERVAL.
    fn ask_group_only(&mut self, want: &WantedStream) -> StreamSetup {
        if let Some(g) = want.group {
            self.shared
                .send(messages::request_data_stream(self.target(), g, want.hz));
        }
        StreamSetup {
            requested_hz: want.hz,
            interval_asked: false,
            answer: None,
            fallback: want.group,
        }
    }

    /// SET_MESSAGE_INTERVAL for `want`; if not accepted, fatal for a needed stream under
    /// `link.require_rate_ack`, else [`Self::fall_back`].
    async fn ask_stream(&mut self, want: &WantedStream) -> Result<StreamSetup> {
        let answer = self.ask_interval(want.name, want.id, want.hz).await?;
        let mut setup = StreamSetup {
            requested_hz: want.hz,
            interval_asked: true,
            answer,
            fallback: None,
        };
        if answer == Some(MavResult::MAV_RESULT_ACCEPTED) {
            return Ok(setup);
        }
        let said = match answer {
            Some(r) => format!("refused ({r:?})"),
            None => "not answered".into(),
        };
        if want.needed && self.shared.cfg.link.require_rate_ack {
            bail!(
                "SET_MESSAGE_INTERVAL {} {} Hz {said} and link.require_rate_ack = true: not flying",
                want.name,
                want.hz
            );
        }
        setup.fallback = self.fall_back(want, &said);
        Ok(setup)
    }

    /// A stream SET_MESSAGE_INTERVAL did not set (`said`: how it was answered): on ArduPilot,
    /// ask for its stream group instead (the group asked, if any); else say that the autopilot
    /// keeps its default rate.
    fn fall_back(&mut self, want: &WantedStream, said: &str) -> Option<DataStream> {
        let (name, rate) = (want.name, want.hz);
        match (self.profile() == Profile::Ardupilot, want.group) {
            (true, Some(g)) => {
                tracing::warn!(
                    "SET_MESSAGE_INTERVAL {name} {said}: asking ArduPilot for its stream group {g:?} \
                     at {rate:.0} Hz instead (REQUEST_DATA_STREAM)"
                );
                self.shared
                    .send(messages::request_data_stream(self.target(), g, rate));
                Some(g)
            }
            (true, None) => {
                tracing::warn!(
                    "SET_MESSAGE_INTERVAL {name} {said}: no stream group carries it; the landed \
                     state comes from HEARTBEAT.system_status"
                );
                None
            }
            (false, _) => {
                tracing::warn!(
                    "SET_MESSAGE_INTERVAL {name} {said}: the autopilot keeps its default rate"
                );
                None
            }
        }
    }

    /// Measure the streams between two positions `p0`, `p1` (the warm-up) and refuse to fly on
    /// a position stream too slow for `link.stale_telemetry_ms` ([`min_position_hz`]). `att0`:
    /// the attitude counts (quaternion, Euler) when `p0` was taken.
    pub(super) fn check_rates(
        &mut self,
        p0: Option<PosSample>,
        p1: Option<PosSample>,
        att0: (u64, u64),
        wall_s: f64,
    ) -> Result<()> {
        let cfg = &self.shared.cfg;
        let secs = wall_s * cfg.time_scale;
        if secs <= 0.0 {
            return Ok(());
        }
        // Positions: n intervals over the span of their own timestamps (vehicle time, exact
        // for a steady stream, unaffected by how late this task woke up); the wall window
        // when the span is unusable (a reboot in between).
        let pos_hz = match (p0, p1) {
            (Some(a), Some(b)) => {
                let n = (b.seq - a.seq) as f64;
                let span_s = (f64::from(b.time_boot_ms) - f64::from(a.time_boot_ms)) / 1000.0;
                if a.boot == b.boot && span_s > 0.0 {
                    n / span_s
                } else {
                    n / secs
                }
            }
            _ => 0.0,
        };
        let h = self.view().health;
        let q_hz = (h.attitude_quaternions - att0.0) as f64 / secs;
        let e_hz = (h.attitude_eulers - att0.1) as f64 / secs;
        self.telemetry.measured = Some((pos_hz, q_hz, e_hz));
        self.rates = Some(RateWatch::new(pos_hz));
        let need = min_position_hz(cfg.link.stale_telemetry_ms, cfg.link.dt_max_ms);
        tracing::info!("{}", self.telemetry.line());
        if pos_hz < need {
            bail!(
                "LOCAL_POSITION_NED arrives at {pos_hz:.1} Hz ({}): too slow (the bridge needs \
                 ≥ {need:.0} Hz: one position per longest control step, link.dt_max_ms = {:.0} \
                 ms, and four per stale-telemetry limit, link.stale_telemetry_ms = {:.0} ms \
                 raised to at most {:.0} ms on a slow link); not flying",
                self.telemetry.position.how(),
                cfg.link.dt_max_ms,
                cfg.link.stale_telemetry_ms,
                cfg.link.stale_telemetry_ms.max(STALE_CAP_MS)
            );
        }
        if q_hz == 0.0 && e_hz == 0.0 {
            tracing::warn!(
                "no attitude telemetry (ATTITUDE_QUATERNION or ATTITUDE): the observer will be \
                 told the commanded attitude (observer_fallback_steps in the summary)"
            );
        } else if q_hz == 0.0 {
            tracing::warn!(
                "ATTITUDE_QUATERNION does not stream: the observer is told the measured attitude \
                 from ATTITUDE (Euler, {e_hz:.1} Hz)"
            );
        }
        Ok(())
    }
}

impl Supervisor {
    /// In flight: the position stream against the rate measured before OFFBOARD
    /// ([`RateWatch`]). A drop is said (what arrives, what was measured, who may have lowered
    /// it) and the streams are asked for again; its return is said with how long it lasted.
    pub(super) fn watch_rates(&mut self) {
        let Some(p) = *self.shared.pos.borrow() else {
            return;
        };
        let Some(w) = self.rates.as_mut() else {
            return;
        };
        let news = w.observe(StreamMark {
            seq: p.seq,
            time_boot_ms: p.time_boot_ms,
            boot: p.boot,
        });
        let f = &mut self.telemetry.in_flight;
        f.drops = w.drops();
        f.lowest_hz = w.lowest_hz();
        match news {
            Some(RateNews::Dropped { hz, expected }) => {
                tracing::warn!(
                    "LOCAL_POSITION_NED arrives at {hz:.1} Hz in flight, {expected:.1} Hz before \
                     OFFBOARD: another client or the autopilot lowered it (a router's or GCS's \
                     stream-rate request, e.g. MAVProxy's REQUEST_DATA_STREAM at 4 Hz every 15 s \
                     unless --streamrate -1; PX4's MAV_x_RATE budget); asking for the rates again"
                );
                self.reassert_rates();
            }
            Some(RateNews::StillLow { hz }) => {
                let due = self
                    .last_reassert
                    .is_none_or(|t| t.elapsed() >= self.shared.cfg.wall(REASSERT_EVERY_S));
                if due {
                    tracing::warn!(
                        "LOCAL_POSITION_NED still at {hz:.1} Hz in flight: asking for the rates again"
                    );
                    self.reassert_rates();
                }
            }
            Some(RateNews::Back { hz, after_s }) => {
                self.telemetry.in_flight.backs += 1;
                tracing::info!("LOCAL_POSITION_NED back at {hz:.1} Hz after {after_s:.1} s low");
            }
            None => {}
        }
    }

    /// Ask for the flight's streams again, as before OFFBOARD but without waiting for the
    /// answers (the control loop is flying): SET_MESSAGE_INTERVAL for the position and the
    /// attitude, and the stream group where ArduPilot's groups carried one.
    fn reassert_rates(&mut self) {
        let hz = self.shared.cfg.link.telemetry_rate_hz;
        let target = self.target();
        let streams = [
            (messages::MSG_LOCAL_POSITION_NED, &self.telemetry.position),
            (messages::MSG_ATTITUDE_QUATERNION, &self.telemetry.attitude),
        ]
        .map(|(id, s)| (id, s.interval_asked, s.fallback));
        for (id, interval_asked, fallback) in streams {
            if interval_asked {
                self.shared
                    .send(Command::SetMessageInterval { id, hz }.message(target));
            }
            if let Some(g) = fallback {
                self.shared
                    .send(messages::request_data_stream(target, g, hz));
            }
        }
        self.telemetry.in_flight.reasserts += 1;
        self.last_reassert = Some(Instant::now());
    }
}

fn id_of_interval() -> u32 {
    mavlink::dialects::common::MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL as u32
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::app::summary::TelemetryReport;

    #[test]
    fn the_position_rate_floor_follows_the_stale_limit() {
        // The step bounds it: 10 Hz for 100 ms steps (a 10 Hz link flies), 20 Hz for 50 ms.
        assert_eq!(min_position_hz(200.0, 100.0), 10.0);
        assert_eq!(min_position_hz(200.0, 50.0), 20.0);
        // Steps allowed longer than the stale cap: four positions per limit bound it.
        assert_eq!(min_position_hz(200.0, 2000.0), 4.0);
        assert_eq!(min_position_hz(2000.0, 2000.0), 2.0);
    }

    #[test]
    fn the_summary_line_says_where_the_attitude_came_from() {
        let mut t = TelemetryReport {
            position: StreamSetup {
                requested_hz: 100.0,
                interval_asked: true,
                answer: Some(MavResult::MAV_RESULT_ACCEPTED),
                fallback: None,
            },
            attitude: StreamSetup {
                requested_hz: 100.0,
                interval_asked: true,
                answer: Some(MavResult::MAV_RESULT_DENIED),
                fallback: Some(DataStream::Extra1),
            },
            measured: Some((99.0, 0.0, 10.0)),
            in_flight: Default::default(),
        };
        let l = t.line();
        assert!(
            l.contains("LOCAL_POSITION_NED 99.0 Hz (SET_MESSAGE_INTERVAL 100 Hz ACCEPTED)"),
            "{l}"
        );
        assert!(l.contains("ATTITUDE (Euler) 10.0 Hz — ATTITUDE_QUATERNION not streamed (SET_MESSAGE_INTERVAL DENIED, then REQUEST_DATA_STREAM Extra1 100 Hz)"), "{l}");
        t.measured = Some((99.0, 0.0, 0.0));
        assert!(t.line().contains("attitude NONE"));
        assert!(t.in_flight_line().contains("held its rate"));
        t.in_flight = crate::app::summary::InFlightRates {
            drops: 1,
            lowest_hz: Some(4.0),
            reasserts: 2,
            backs: 1,
        };
        assert_eq!(
            t.in_flight_line(),
            "telemetry in flight: the position stream dropped 1 time(s) (lowest 4.0 Hz); the \
             bridge asked for its rates again 2 time(s); back 1 time(s)"
        );
    }
}
