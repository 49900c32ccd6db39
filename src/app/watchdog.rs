//! Watchdog: stale telemetry (no fresh LOCAL_POSITION_NED for the stale limit while the
//! controller flies → stop it at once, then the supervisor rides the gap through) and heartbeat
//! loss. The limit is `link.stale_telemetry_ms`, raised to 5 measured position periods on a
//! slower link ([`Shared::stale_limit`], `link::clock::stale_limit_ms`).
//!
//! While flying it sleeps until the exact moment the newest position would turn stale (not to
//! the next periodic tick), so the stale rule trips at the limit plus the timer's resolution
//! (1 ms); the periodic tick (limit / 5, at most 20 ms) covers mode changes and heartbeats.
//!
//! A position overdue by [`OVERDUE_PERIODS`] of the period measured before OFFBOARD (and at
//! least [`OVERDUE_MIN_MS`]) asks for the streams again at once, at most every
//! [`REASSERT_GAP_MS`] ([`Shared::reassert_rates`]): another client can lower the rates in
//! flight — MAVProxy re-asks ArduPilot for all its groups at 4 Hz every 15 s by default, a
//! 250 ms period the stale limit (200 ms) would not survive — and asked again the autopilot
//! sends the next position well within the limit.

use std::sync::Arc;
use std::time::Duration;

use tokio::time::Instant;

use super::state::{ControlMode, Event, SafetyTrip, Shared};

/// A position this many measured periods late is overdue.
pub const OVERDUE_PERIODS: f64 = 3.0;
/// ... and at least this late (ms of vehicle time): a fast stream's scheduling jitter is not a
/// lowered rate.
pub const OVERDUE_MIN_MS: f64 = 60.0;
/// The streams are asked for again at most this often on overdue positions (ms of vehicle
/// time).
pub const REASSERT_GAP_MS: f64 = 150.0;

/// Run until cancelled.
pub async fn run(shared: Arc<Shared>) {
    let cfg = &shared.cfg;
    let hb_timeout = cfg.wall(cfg.link.heartbeat_timeout_ms / 1000.0);
    let mut hb_lost = false;
    let tick =
        |stale: Duration| (stale / 5).clamp(Duration::from_micros(500), Duration::from_millis(20));
    let period = tick(shared.stale_limit());
    let mut flying_since: Option<Instant> = None;
    let mut last_reassert: Option<Instant> = None;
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
            if let Some(overdue) = overdue_after(&shared) {
                // (Once passed, not again: the tick and the stale moment wake it.)
                if ref_time + overdue > now {
                    wake = wake.min(ref_time + overdue);
                }
                let due = last_reassert.is_none_or(|t| {
                    now.saturating_duration_since(t) >= cfg.wall(REASSERT_GAP_MS / 1000.0)
                });
                if age > overdue && age <= stale && due && shared.reassert_rates() {
                    let ms = age.as_secs_f64() * 1000.0 * cfg.time_scale;
                    // Said once (a bursty link can make it routine); counted in the summary.
                    if last_reassert.is_some() {
                        tracing::debug!("no position for {ms:.0} ms: asking for the streams again");
                    } else {
                        tracing::warn!(
                            "no position for {ms:.0} ms (the stream ran at {:.1} Hz before OFFBOARD): \
                         asking for the streams again",
                            1e6 / shared
                                .position_period_us
                                .load(std::sync::atomic::Ordering::Relaxed)
                                as f64
                        );
                    }
                    last_reassert = Some(now);
                }
            }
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

/// How late a position may be before the streams are asked for again (wall), if the period
/// was measured: [`OVERDUE_PERIODS`] of it, at least [`OVERDUE_MIN_MS`].
fn overdue_after(shared: &Shared) -> Option<Duration> {
    let us = shared
        .position_period_us
        .load(std::sync::atomic::Ordering::Relaxed);
    if us == 0 {
        return None;
    }
    let ms = (OVERDUE_PERIODS * us as f64 / 1000.0).max(OVERDUE_MIN_MS);
    Some(shared.cfg.wall(ms / 1000.0))
}
