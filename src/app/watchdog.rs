//! Watchdog: stale telemetry (no fresh LOCAL_POSITION_NED for the stale limit while the
//! controller flies → stop it at once, then the supervisor rides the gap through) and heartbeat
//! loss. The limit is `link.stale_telemetry_ms`, raised to 5 measured position periods on a
//! slower link ([`Shared::stale_limit`], `link::clock::stale_limit_ms`).
//!
//! While flying it sleeps until the exact moment the newest position would turn stale (not to
//! the next periodic tick), so the stale rule trips at the limit plus the timer's resolution
//! (1 ms); the periodic tick (limit / 5, at most 20 ms) covers mode changes and heartbeats.

use std::sync::Arc;
use std::time::Duration;

use tokio::time::Instant;

use super::state::{ControlMode, Event, SafetyTrip, Shared};

/// Run until cancelled.
pub async fn run(shared: Arc<Shared>) {
    let cfg = &shared.cfg;
    let hb_timeout = cfg.wall(cfg.link.heartbeat_timeout_ms / 1000.0);
    let mut hb_lost = false;
    let tick =
        |stale: Duration| (stale / 5).clamp(Duration::from_micros(500), Duration::from_millis(20));
    let period = tick(shared.stale_limit());
    let mut flying_since: Option<Instant> = None;
    let mut wake = Instant::now() + period;
    loop {
        tokio::select! {
            () = shared.token.cancelled() => break,
            () = tokio::time::sleep_until(wake) => {}
        }
        let now = Instant::now();
        let stale = shared.stale_limit();
        wake = now + tick(stale);
        let flying = shared.mode.borrow().is_flying();
        if flying {
            let since = *flying_since.get_or_insert(now);
            let last = shared.pos.borrow().map(|p| p.received);
            let ref_time = match last {
                Some(t) if t > since => t,
                _ => since,
            };
            let age = now.saturating_duration_since(ref_time);
            // Next check: when this position turns stale, if that comes before the tick.
            wake = wake.min(ref_time + stale + Duration::from_micros(100));
            if age > stale {
                // Stop first (never keep streaming), then tell the supervisor.
                shared.set_mode(ControlMode::Off);
                let ms = age.as_secs_f64() * 1000.0 * cfg.time_scale;
                // Reported once, by the supervisor.
                tracing::debug!("stale telemetry: {ms:.0} ms without a fresh position");
                shared.event(Event::Safety(SafetyTrip::StaleTelemetry(ms)));
                flying_since = None;
            }
        } else {
            flying_since = None;
        }
        let last_hb = shared.vehicle.borrow().last_heartbeat;
        if let Some(t) = last_hb {
            let lost = now.saturating_duration_since(t) > hb_timeout;
            if lost && !hb_lost {
                tracing::warn!("autopilot HEARTBEAT lost");
                // Let the vehicle come back from another address (a restarted SITL, a new
                // radio route); the receive task pins it again on its next HEARTBEAT.
                shared.conn.unpin();
                shared.event(Event::HeartbeatLost);
            } else if !lost && hb_lost {
                tracing::info!("autopilot HEARTBEAT back");
                shared.event(Event::HeartbeatBack);
            }
            hb_lost = lost;
        }
    }
}
