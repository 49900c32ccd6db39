//! Receive task: the only caller of `recv()`. Keeps going on parse errors (MAVLink 1 and 2
//! accepted), stops on IO errors, ignores every system but the target autopilot.

use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Instant;

use mavlink::AsyncMavConnection;
use mavlink::error::MessageReadError;

use super::{Event, PosSample, Shared};
use crate::link::VehicleFilter;
use crate::link::messages::{Telemetry, decode};

/// Run until cancelled or the transport fails.
pub async fn run(shared: Arc<Shared>) {
    let mut filter = VehicleFilter::new(shared.cfg.target_sysid);
    let mut seq = 0u64;
    loop {
        let r = tokio::select! {
            () = shared.token.cancelled() => break,
            r = shared.conn.recv() => r,
        };
        let (header, msg) = match r {
            Ok(v) => v,
            Err(MessageReadError::Parse(e)) => {
                shared.stats.rx_errors.fetch_add(1, Ordering::Relaxed);
                tracing::debug!("parse error: {e}");
                continue;
            }
            Err(MessageReadError::Io(e)) => {
                tracing::error!("link receive failed: {e}");
                shared.events.send(Event::LinkFailed(e.to_string())).ok();
                break;
            }
        };
        let sysid = header.system_id as u8;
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
        shared.stats.rx_msgs.fetch_add(1, Ordering::Relaxed);
        let Some(t) = decode(&msg) else { continue };
        let now = Instant::now();
        match t {
            Telemetry::LocalPosition {
                time_boot_ms,
                p_ned,
                v_ned,
            } => {
                seq += 1;
                shared.pos.send_replace(Some(PosSample {
                    time_boot_ms,
                    p_ned,
                    v_ned,
                    received: now,
                    seq,
                }));
            }
            Telemetry::Heartbeat {
                autopilot,
                base_mode,
                custom_mode,
                ..
            } => {
                shared.vehicle.send_modify(|v| {
                    v.last_heartbeat = Some(now);
                    v.heartbeats += 1;
                    v.custom_mode = custom_mode;
                    v.armed = base_mode & crate::link::messages::BASE_MODE_ARMED != 0;
                    v.autopilot = autopilot;
                });
            }
            Telemetry::Attitude { q, .. } => {
                shared.vehicle.send_if_modified(|v| {
                    v.q_ned_frd = Some(q);
                    false // attitude alone does not wake the supervisor
                });
            }
            Telemetry::ExtendedSysState { landed } => {
                shared.vehicle.send_if_modified(|v| {
                    let changed = v.landed != landed;
                    v.landed = landed;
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
                if severity <= 4 {
                    tracing::warn!(target: "vehicle", "{text}");
                } else {
                    tracing::info!(target: "vehicle", "{text}");
                }
            }
        }
    }
}
