//! Receive task: the only caller of `recv()`. Keeps going on bad input (every rejection is
//! counted in [`super::Stats`]; MAVLink 1 and 2 accepted), stops on IO errors, ignores every
//! system but the target autopilot, and pins a UDP link to the autopilot's address when it
//! locks onto it (and again after a heartbeat loss unpinned it).

use std::sync::Arc;
use std::sync::atomic::Ordering;
use tokio::time::Instant;

use super::{Event, PosSample, Shared};
use crate::link::clock::{Tick, VehicleClock};
use crate::link::extra::Extra;
use crate::link::health::{self, LandedSource};
use crate::link::messages::{AttitudeSource, Landed, Telemetry, decode};
use crate::link::{Profile, Received, Rejection, VehicleFilter};
use mavlink::dialects::common::{MavModeFlag, MavSeverity, MavState};

/// Run until cancelled or the transport fails.
pub async fn run(shared: Arc<Shared>) {
    let mut filter = VehicleFilter::new(shared.cfg.target_sysid);
    let mut clock = VehicleClock::default();
    let mut seq = 0u64;
    let mut last_quaternion: Option<Instant> = None;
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
                observe_extra(&shared, &header, msg);
                continue;
            }
            Err(e) if shared.cfg.link.reconnect && shared.conn.can_reopen() => {
                // link.reconnect: the supervisor treats it as a heartbeat loss meanwhile.
                shared.events.send(Event::LinkDown(e.to_string())).ok();
                if !reconnect(&shared, &e).await {
                    break;
                }
                continue;
            }
            Err(e) => {
                // Reported once, by the supervisor.
                shared.events.send(Event::LinkFailed(e.to_string())).ok();
                break;
            }
        };
        let Ok(sysid) = u8::try_from(header.system_id) else {
            // MAVLink 2's 32-bit system-id extension: never the vehicle.
            shared.stats.rx_ignored.fetch_add(1, Ordering::Relaxed);
            continue;
        };
        if !filter.accept(sysid, header.component_id, &msg) {
            shared.stats.rx_ignored.fetch_add(1, Ordering::Relaxed);
            continue;
        }
        if shared.target().is_none()
            && let Some(t) = filter.target()
        {
            shared.target.store(t, Ordering::Relaxed);
            tracing::info!(sysid = t, "locked onto autopilot");
        }
        if let Some(addr) = from
            && matches!(msg, mavlink::dialects::common::MavMessage::HEARTBEAT(_))
            && shared.conn.wants_pin()
        {
            shared.conn.pin(addr);
            tracing::info!(%addr, "link pinned to the autopilot's address");
        }
        shared.stats.rx_msgs.fetch_add(1, Ordering::Relaxed);
        let Some(t) = decode(&msg) else { continue };
        let now = Instant::now();
        match t {
            Telemetry::Position {
                time_boot_ms,
                state,
            } => {
                match clock.observe(time_boot_ms) {
                    Tick::Late => {
                        // Reordered by the link: older than what the loop already has.
                        shared.stats.rx_late.fetch_add(1, Ordering::Relaxed);
                        continue;
                    }
                    Tick::Reboot { was_ms, now_ms } => {
                        // Passed on: the control loop stops on the clock going backwards.
                        tracing::warn!(was_ms, now_ms, "vehicle clock restarted");
                    }
                    Tick::First | Tick::Fresh(_) | Tick::Duplicate => {}
                }
                seq += 1;
                shared.pos.send_replace(Some(PosSample {
                    time_boot_ms,
                    boot: clock.boot(),
                    state,
                    received: now,
                    seq,
                }));
            }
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
            } => {
                // The quaternion when it streams; ATTITUDE (Euler) only without it.
                let use_it = match source {
                    AttitudeSource::Quaternion => {
                        last_quaternion = Some(now);
                        true
                    }
                    AttitudeSource::Euler => last_quaternion.is_none_or(|t| now - t > EULER_AFTER),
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
            Telemetry::ExtendedSysState { landed } => {
                shared.vehicle.send_if_modified(|v| {
                    let changed = v.landed != landed
                        || v.health.landed_source != LandedSource::ExtendedSysState;
                    v.landed = landed;
                    v.health.landed_source = LandedSource::ExtendedSysState;
                    changed
                });
            }
            Telemetry::SysStatus(bits) => {
                shared.vehicle.send_if_modified(|v| {
                    let changed = v.health.sys_status != Some(bits);
                    v.health.sys_status = Some(bits);
                    changed
                });
            }
            Telemetry::CommandAck { command, result } => {
                shared.events.send(Event::Ack { command, result }).ok();
            }
            Telemetry::ParamValue {
                name,
                value,
                param_type,
            } => {
                shared
                    .events
                    .send(Event::Param {
                        name,
                        value,
                        param_type,
                    })
                    .ok();
            }
            Telemetry::StatusText { severity, text } => {
                // EMERGENCY … WARNING: the autopilot wants attention.
                if severity as u8 <= MavSeverity::MAV_SEVERITY_WARNING as u8 {
                    tracing::warn!(target: "vehicle", "{text}");
                } else {
                    tracing::info!(target: "vehicle", "{text}");
                }
                // The supervisor quotes it (a refused arm's reason).
                shared
                    .events
                    .send(Event::StatusText { severity, text })
                    .ok();
            }
        }
    }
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
            shared.events.send(Event::LinkFailed(msg)).ok();
            false
        }
    }
}

/// An ATTITUDE (Euler) is used only when no ATTITUDE_QUATERNION came for this long.
const EULER_AFTER: std::time::Duration = std::time::Duration::from_millis(200);

/// ArduPilot's landed state from HEARTBEAT.system_status, until EXTENDED_SYS_STATE reports it
/// (ArduPilot streams EXTENDED_SYS_STATE only when asked; no stream group carries it).
fn landed_from_heartbeat(v: &mut super::VehicleView, profile: Profile, status: MavState) {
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
fn observe_extra(shared: &Shared, header: &mavlink::MavHeader, msg: Extra) {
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
            shared.vehicle.send_if_modified(|v| {
                let changed = v.health.ekf.map(|e| e.flags) != Some(r.flags);
                v.health.ekf = Some(r);
                changed
            });
        }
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
