//! Receive task: the only caller of `recv()`. Keeps going on bad input (every rejection is
//! counted in [`super::Stats`]; MAVLink 1 and 2 accepted), stops on IO errors, ignores every
//! system but the target autopilot, and pins a UDP link to the autopilot's address when it
//! locks onto it (and again after a heartbeat loss unpinned it).

use std::sync::Arc;
use std::sync::atomic::Ordering;
use tokio::time::Instant;

use super::state::{Event, PosSample, ResetState, Shared, VehicleView};
use crate::control::reset::{ResetDetector, ResetSource};
use crate::link::clock::{PositionPeriod, Tick, VehicleClock, stale_limit_ms};
use crate::link::extra::Extra;
use crate::link::health::{self, LandedSource};
use crate::link::messages::{AttitudeSource, Landed, Telemetry, decode};
use crate::link::{Discovery, Profile, Received, Rejection, VehicleFilter, Verdict};
use mavlink::dialects::common::{MavModeFlag, MavSeverity, MavState};

/// Run until cancelled or the transport fails.
pub async fn run(shared: Arc<Shared>) {
    let mut rx = Rx::new(&shared);
    loop {
        let r = tokio::select! {
            () = shared.token.cancelled() => break,
            r = shared.conn.recv() => r,
        };
        let (header, msg, from) = match r {
            Ok(Received::Message { header, msg, from }) => (header, msg, from),
            Ok(Received::Rejected(why)) => {
                count_rejection(&shared, why);
                continue;
            }
            Ok(Received::Extra { header, msg, .. }) => {
                observe_extra(&shared, &header, msg, &mut rx.resets, rx.pos_t_s);
                continue;
            }
            Err(e) if shared.cfg.link.reconnect && shared.conn.can_reopen() => {
                // link.reconnect: a heartbeat loss for the supervisor meanwhile (in flight: the
                // telemetry gap it rides through).
                shared.event(Event::LinkDown(e.to_string()));
                if !reconnect(&shared, &e).await {
                    break;
                }
                continue;
            }
            Err(e) => {
                // Reported once, by the supervisor.
                shared.event(Event::LinkFailed(e.to_string()));
                break;
            }
        };
        // `serve`: its triggers (commands addressed to the bridge itself), before the filter.
        if shared.take_own_command(&header, &msg) {
            continue;
        }
        if !rx.accept(&shared, &header, &msg, from) {
            shared.stats.rx_ignored.fetch_add(1, Ordering::Relaxed);
            continue;
        }
        shared.stats.rx_msgs.fetch_add(1, Ordering::Relaxed);
        if let Some(t) = decode(&msg) {
            rx.on_telemetry(&shared, t);
        }
    }
}

/// The receive task's state between messages: whom it listens to, the vehicle's clock and
/// position rate, the estimator-reset detector, and what it last logged.
struct Rx {
    filter: VehicleFilter,
    /// An ambiguous choice of autopilot was reported (once).
    refused: bool,
    clock: VehicleClock,
    period: PositionPeriod,
    /// The stale-telemetry limit in force (vehicle ms).
    stale_ms: f64,
    /// The round trip last logged (s).
    logged_rtt: Option<f64>,
    /// Positions passed on so far.
    seq: u64,
    /// When the last ATTITUDE_QUATERNION came (ATTITUDE is used only without it).
    last_quaternion: Option<Instant>,
    resets: ResetDetector,
    /// Vehicle time of the latest position (s): when a hint (lane switch) came.
    pos_t_s: f64,
}

impl Rx {
    fn new(shared: &Shared) -> Self {
        let cfg = &shared.cfg;
        let rule = Discovery {
            window_s: cfg.wall(cfg.link.discovery_s).as_secs_f64(),
            alive_s: cfg
                .wall(cfg.link.heartbeat_timeout_ms / 1000.0)
                .as_secs_f64(),
        };
        Rx {
            filter: VehicleFilter::new(cfg.target_sysid, rule),
            refused: false,
            clock: VehicleClock::default(),
            period: PositionPeriod::default(),
            stale_ms: cfg.link.stale_telemetry_ms,
            logged_rtt: None,
            seq: 0,
            last_quaternion: None,
            resets: ResetDetector::default(),
            pos_t_s: 0.0,
        }
    }

    /// Whether the message is the target autopilot's (locking onto it when it is first
    /// chosen, and pinning a UDP link to its address on its heartbeats).
    fn accept(
        &mut self,
        shared: &Shared,
        header: &mavlink::MavHeader,
        msg: &mavlink::dialects::common::MavMessage,
        from: Option<std::net::SocketAddr>,
    ) -> bool {
        let Ok(sysid) = u8::try_from(header.system_id) else {
            // MAVLink 2's 32-bit system-id extension: never the vehicle.
            return false;
        };
        let now_s = shared.start.elapsed().as_secs_f64();
        if !self.filter.accept(sysid, header.component_id, msg, now_s) {
            if !self.refused
                && let Verdict::Ambiguous(all) = self.filter.verdict()
            {
                // Reported once, by the supervisor, as the flight's error.
                self.refused = true;
                shared.event(Event::Ambiguous(all.clone()));
            }
            return false;
        }
        if shared.target().is_none()
            && let Some(t) = self.filter.target()
        {
            shared.target.store(t, Ordering::Relaxed);
            self.log_lock_on(t);
        }
        if let Some(addr) = from
            && matches!(msg, mavlink::dialects::common::MavMessage::HEARTBEAT(_))
            && shared.conn.wants_pin()
        {
            shared.conn.pin(addr);
            tracing::info!(%addr, "link pinned to the autopilot's address");
        }
        true
    }

    /// Say which autopilot it locked onto, and which others it heard that are gone.
    fn log_lock_on(&self, t: u8) {
        let heard = self.filter.heard();
        if heard.len() > 1 {
            tracing::warn!(
                sysid = t,
                "locked onto autopilot; also heard, no longer alive: {}",
                heard
                    .iter()
                    .filter(|h| h.sysid != t)
                    .map(|h| h.to_string())
                    .collect::<Vec<_>>()
                    .join(", ")
            );
        } else {
            tracing::info!(sysid = t, "locked onto autopilot");
        }
    }

    /// One decoded message of the target autopilot, into what the tasks share.
    fn on_telemetry(&mut self, shared: &Shared, t: Telemetry) {
        let now = Instant::now();
        match t {
            Telemetry::Position {
                time_boot_ms,
                state,
            } => self.on_position(shared, time_boot_ms, state, now),
            Telemetry::Heartbeat {
                autopilot,
                base_mode,
                custom_mode,
                system_status,
                ..
            } => {
                let profile = shared.cfg.profile;
                shared.vehicle.send_modify(|v| {
                    v.last_heartbeat = Some(now);
                    v.heartbeats += 1;
                    v.custom_mode = custom_mode;
                    v.armed = base_mode.contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED);
                    v.autopilot = autopilot;
                    landed_from_heartbeat(v, profile, system_status);
                });
            }
            Telemetry::Attitude {
                attitude, source, ..
            } => self.on_attitude(shared, attitude, source, now),
            Telemetry::ExtendedSysState { landed } => on_landed(shared, landed),
            Telemetry::SysStatus(bits) => on_sys_status(shared, bits),
            Telemetry::CommandAck {
                command,
                result,
                target,
            } => {
                if ack_is_ours(target, shared.our_sysid()) {
                    shared.event(Event::Ack { command, result });
                } else {
                    shared.stats.rx_for_others.fetch_add(1, Ordering::Relaxed);
                    tracing::debug!(
                        ?command,
                        ?result,
                        "COMMAND_ACK for {}/{}: another client's, ignored",
                        target.0,
                        target.1
                    );
                }
            }
            Telemetry::ParamValue {
                name,
                value,
                param_type,
            } => {
                shared.event(Event::Param {
                    name,
                    value,
                    param_type,
                });
            }
            Telemetry::Odometry {
                time_boot_ms,
                reset_counter,
            } => self.on_odometry(time_boot_ms, reset_counter),
            Telemetry::TimeSync { tc1, ts1 } => {
                let now_s = now.duration_since(shared.start).as_secs_f64();
                let rtt = {
                    let mut d = shared.delay.lock().unwrap_or_else(|e| e.into_inner());
                    d.on_timesync(tc1, ts1, now_s).and(d.round_trip_s())
                };
                if let Some(rtt) = rtt {
                    log_delay(&mut self.logged_rtt, rtt);
                }
            }
            Telemetry::StatusText { severity, text } => {
                // ArduPilot's EKF3 "EKF3 lane switch N": its position may step with it.
                if text.to_ascii_lowercase().contains("lane switch") {
                    self.resets.hint(self.pos_t_s);
                }
                on_status_text(shared, severity, text);
            }
        }
    }

    /// A position: through the vehicle's clock (late ones dropped, a reboot reset), the reset
    /// detector (re-anchored), and the delay estimator, to the control loop.
    fn on_position(
        &mut self,
        shared: &Shared,
        time_boot_ms: u32,
        state: crate::control::MeasuredState,
        now: Instant,
    ) {
        match self.clock.observe(time_boot_ms) {
            Tick::Late => {
                // Reordered by the link: older than what the loop already has.
                shared.stats.rx_late.fetch_add(1, Ordering::Relaxed);
                return;
            }
            Tick::Reboot { was_ms, now_ms } => {
                // Passed on: the control loop stops on the clock going backwards.
                tracing::warn!(was_ms, now_ms, "vehicle clock restarted");
                self.period.reset();
                self.resets = ResetDetector::default();
                shared
                    .delay
                    .lock()
                    .unwrap_or_else(|e| e.into_inner())
                    .reset_ages();
            }
            Tick::Fresh(d) => {
                self.period.observe(d);
                update_stale_limit(shared, &self.period, &mut self.stale_ms);
            }
            Tick::First | Tick::Duplicate => {}
        }
        self.seq += 1;
        self.pos_t_s = f64::from(time_boot_ms) / 1000.0;
        if let Some(r) = self.resets.observe(self.pos_t_s, &state) {
            log_reset(&r);
        }
        shared
            .delay
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .on_position(time_boot_ms, now.duration_since(shared.start).as_secs_f64());
        shared.pos.send_replace(Some(PosSample {
            time_boot_ms,
            boot: self.clock.boot(),
            state: self.resets.anchored(&state),
            reset: ResetState {
                count: self.resets.count(),
                offset: self.resets.offset(),
                last: self.resets.last(),
            },
            received: now,
            seq: self.seq,
        }));
    }

    /// The quaternion when it streams; ATTITUDE (Euler) only without it.
    fn on_attitude(
        &mut self,
        shared: &Shared,
        attitude: crate::link::messages::Attitude,
        source: AttitudeSource,
        now: Instant,
    ) {
        let use_it = match source {
            AttitudeSource::Quaternion => {
                self.last_quaternion = Some(now);
                true
            }
            AttitudeSource::Euler => self.last_quaternion.is_none_or(|t| now - t > EULER_AFTER),
        };
        shared.vehicle.send_if_modified(|v| {
            match source {
                AttitudeSource::Quaternion => v.health.attitude_quaternions += 1,
                AttitudeSource::Euler => v.health.attitude_eulers += 1,
            }
            if use_it {
                v.attitude = Some(attitude);
                v.q_received = Some(now);
            }
            false // attitude alone does not wake the supervisor
        });
    }

    /// PX4's ODOMETRY `reset_counter`: the autopilot's word on an estimator reset.
    fn on_odometry(&mut self, time_boot_ms: u32, reset_counter: u8) {
        let before = self.resets.last().map(|r| r.source);
        self.resets
            .counter(f64::from(time_boot_ms) / 1000.0, reset_counter);
        if let Some(r) = self.resets.last()
            && r.source == ResetSource::Counter
            && before != Some(ResetSource::Counter)
        {
            tracing::info!(
                "ODOMETRY reset_counter {reset_counter}: the autopilot confirms the \
                 estimator reset at {:.2} s",
                r.t_s
            );
        }
    }
}

/// Say what an estimator reset the detector found did to the flight.
fn log_reset(r: &crate::control::reset::Reset) {
    if r.delta == crate::control::Vec3::zeros() {
        tracing::info!(
            "ODOMETRY reset_counter changed with no position step (a velocity, \
             heading or sub-5 cm reset): nothing to re-anchor"
        );
    } else {
        tracing::warn!(
            "estimator reset ({}): the position estimate jumped by [{:.2}, {:.2}, {:.2}] m \
             ENU ({:.2} m) that its velocity does not explain; plan and state re-anchored \
             (offset now [{:.2}, {:.2}, {:.2}] m)",
            r.source.as_str(),
            r.delta.x,
            r.delta.y,
            r.delta.z,
            r.delta.norm(),
            r.offset.x,
            r.offset.y,
            r.offset.z
        );
    }
}

/// EXTENDED_SYS_STATE's landed state (it outranks the heartbeat's).
fn on_landed(shared: &Shared, landed: Landed) {
    shared.vehicle.send_if_modified(|v| {
        let changed =
            v.landed != landed || v.health.landed_source != LandedSource::ExtendedSysState;
        v.landed = landed;
        v.health.landed_source = LandedSource::ExtendedSysState;
        changed
    });
}

/// SYS_STATUS's sensor bits (the pre-arm check among them, once reported).
fn on_sys_status(shared: &Shared, bits: crate::link::health::SensorBits) {
    shared.vehicle.send_if_modified(|v| {
        let reported = v.health.prearm_reported || bits.reports_prearm();
        let changed = v.health.sys_status != Some(bits) || v.health.prearm_reported != reported;
        v.health.sys_status = Some(bits);
        v.health.prearm_reported = reported;
        changed
    });
}

/// The autopilot's STATUSTEXT: logged at its severity, and passed to the supervisor (which
/// quotes it: a refused arm's reason, a failsafe's).
fn on_status_text(shared: &Shared, severity: MavSeverity, text: String) {
    // EMERGENCY … WARNING: the autopilot wants attention.
    if severity as u8 <= MavSeverity::MAV_SEVERITY_WARNING as u8 {
        tracing::warn!(target: "vehicle", "{text}");
    } else {
        tracing::info!(target: "vehicle", "{text}");
    }
    shared.event(Event::StatusText { severity, text });
}

/// Reopen the dead link with backoff for up to `link.connect_timeout_s`; `false` if it never
/// came back (reported as the link's failure) or the daemon stopped.
async fn reconnect(shared: &Shared, e: &std::io::Error) -> bool {
    let budget = shared.cfg.wall(shared.cfg.link.connect_timeout_s);
    tracing::warn!("{e}: reconnecting (link.reconnect)");
    let r = tokio::select! {
        () = shared.token.cancelled() => return false,
        r = shared.conn.reopen_with_backoff(budget, |n, wait, err| {
            tracing::warn!(attempt = n, "reconnect failed ({err}); next try in {:.1} s", wait.as_secs_f64());
        }) => r,
    };
    match r {
        Ok(()) => {
            tracing::info!("link re-established");
            true
        }
        Err(last) => {
            let msg = format!(
                "{e}; not re-established within {:.0} s (last attempt: {last})",
                shared.cfg.link.connect_timeout_s
            );
            shared.event(Event::LinkFailed(msg));
            false
        }
    }
}

/// An ATTITUDE (Euler) is used only when no ATTITUDE_QUATERNION came for this long.
const EULER_AFTER: std::time::Duration = std::time::Duration::from_millis(200);

/// ArduPilot's landed state from HEARTBEAT.system_status, until EXTENDED_SYS_STATE reports it
/// (ArduPilot streams EXTENDED_SYS_STATE only when asked; no stream group carries it).
fn landed_from_heartbeat(v: &mut VehicleView, profile: Profile, status: MavState) {
    v.health.system_status = Some(status);
    if v.health.landed_source == LandedSource::ExtendedSysState {
        return;
    }
    if let Some(on_ground) = health::landed_from_heartbeat(profile, status) {
        v.landed = if on_ground {
            Landed::OnGround
        } else {
            Landed::InAir
        };
        v.health.landed_source = LandedSource::Heartbeat;
    }
}

/// A message outside the `common` dialect (ArduPilot's EKF_STATUS_REPORT), from the target
/// autopilot only.
fn observe_extra(
    shared: &Shared,
    header: &mavlink::MavHeader,
    msg: Extra,
    resets: &mut ResetDetector,
    pos_t_s: f64,
) {
    let from_target = shared
        .target()
        .is_some_and(|t| u32::from(t) == header.system_id)
        && header.component_id == crate::link::messages::AUTOPILOT_COMPID;
    if !from_target {
        shared.stats.rx_ignored.fetch_add(1, Ordering::Relaxed);
        return;
    }
    shared.stats.rx_msgs.fetch_add(1, Ordering::Relaxed);
    match msg {
        Extra::EkfStatusReport(r) => {
            // The GPS-glitch flag rising: the EKF rejects GPS and may reset onto it (a lane
            // switch or a reset when the glitch outlasts its timeout).
            let glitch = crate::link::extra::ekf::GPS_GLITCHING;
            let was = shared.vehicle.borrow().health.ekf.map(|e| e.flags & glitch);
            if r.flags & glitch != 0 && was == Some(0) {
                tracing::warn!("EKF_STATUS_REPORT: GPS glitching (an estimator reset may follow)");
                resets.hint(pos_t_s);
            }
            shared.vehicle.send_if_modified(|v| {
                let changed = v.health.ekf.map(|e| e.flags) != Some(r.flags);
                v.health.ekf = Some(r);
                changed
            });
        }
    }
}

/// Log the measured round trip when it first comes and whenever it moves by more than 10 ms
/// and 10 %.
fn log_delay(logged: &mut Option<f64>, rtt: f64) {
    let moved = logged.is_none_or(|l| (rtt - l).abs() > 0.010_f64.max(0.1 * l));
    if moved {
        tracing::info!(
            "link delay (TIMESYNC): round trip {:.0} ms, one way ≈ {:.0} ms",
            rtt * 1e3,
            rtt * 5e2
        );
        *logged = Some(rtt);
    }
}

/// The stale limit from the measured position period (`link::clock::stale_limit_ms`),
/// published to the watchdog and the control loop; logged when it moves by more than 10 %.
fn update_stale_limit(shared: &Shared, period: &PositionPeriod, current_ms: &mut f64) {
    let cfg = &shared.cfg;
    let ms = stale_limit_ms(cfg.link.stale_telemetry_ms, period.period_ms());
    if (ms - *current_ms).abs() > 0.1 * *current_ms {
        tracing::info!(
            "stale-telemetry limit {ms:.0} ms (link.stale_telemetry_ms {:.0} ms; measured position period {:.0} ms)",
            cfg.link.stale_telemetry_ms,
            period.period_ms().unwrap_or(f64::NAN)
        );
        *current_ms = ms;
        shared
            .stale_limit_us
            .store(cfg.wall(ms / 1000.0).as_micros() as u64, Ordering::Relaxed);
    }
}

fn count_rejection(shared: &Shared, why: Rejection) {
    let s = &shared.stats;
    let c = match why {
        Rejection::Malformed => &s.rx_errors,
        Rejection::UnknownId(id) => {
            tracing::trace!(id, "unknown message id");
            &s.rx_unknown
        }
        Rejection::Unsigned => &s.rx_unsigned,
        Rejection::BadSignature => &s.rx_bad_signature,
        Rejection::ForeignAddress => &s.rx_foreign_addr,
    };
    // Log the first of each kind at warn (a misconfigured peer), then count silently.
    if c.fetch_add(1, Ordering::Relaxed) == 0 {
        match why {
            Rejection::Unsigned => {
                tracing::warn!("dropping unsigned input (signing required); counting the rest")
            }
            Rejection::BadSignature => {
                tracing::warn!("dropping a wrongly signed or replayed frame; counting the rest")
            }
            Rejection::ForeignAddress => tracing::warn!(
                "dropping a datagram from an address other than the autopilot's; counting the rest"
            ),
            _ => tracing::debug!(?why, "rejected input; counting the rest"),
        }
    }
}
/// Does a COMMAND_ACK addressed to `target` answer the bridge (system `our_sysid`, component
/// [`crate::link::messages::OUR_COMPID`])? Yes when it names no one (`0`: MAVLink 1, or an
/// autopilot that does not fill the extension) or names us (component 0: the whole system).
/// Behind a router the bridge sees the autopilot's answers to a GCS too: those must not
/// satisfy a command of ours.
fn ack_is_ours(target: (u8, u8), our_sysid: u8) -> bool {
    let (sys, comp) = target;
    sys == 0 || (sys == our_sysid && (comp == 0 || comp == crate::link::messages::OUR_COMPID))
}

#[cfg(test)]
mod tests {
    use super::ack_is_ours;
    use crate::link::messages::OUR_COMPID;

    #[test]
    fn only_acks_for_us_or_for_no_one_answer_the_bridge() {
        assert!(ack_is_ours((0, 0), 1), "MAVLink 1 / not filled");
        assert!(ack_is_ours((1, OUR_COMPID), 1));
        assert!(ack_is_ours((1, 0), 1), "the whole system");
        assert!(!ack_is_ours((255, 190), 1), "a GCS's");
        assert!(!ack_is_ours((1, 1), 1), "the autopilot's own component");
        assert!(
            !ack_is_ours((1, OUR_COMPID), 2),
            "another system's onboard computer"
        );
    }
}
