//! Send task (every message but the setpoint, which the control loop sends itself on the hot
//! path) and the 1 Hz HEARTBEAT (compid 191, ONBOARD_CONTROLLER, autopilot INVALID).

use std::sync::Arc;
use std::sync::atomic::Ordering;

use mavlink::Message as _;
use mavlink::dialects::common::MavMessage;
use tokio::sync::mpsc;

use super::state::Shared;
use crate::link::messages;

/// Drain the outgoing queue until cancelled.
pub async fn run(shared: Arc<Shared>, mut rx: mpsc::Receiver<MavMessage>) {
    loop {
        let msg = tokio::select! {
            () = shared.token.cancelled() => break,
            m = rx.recv() => match m { Some(m) => m, None => break },
        };
        send(&shared, &msg).await;
    }
    // Flush what the supervisor queued last (e.g. the land command on shutdown).
    while let Ok(msg) = rx.try_recv() {
        send(&shared, &msg).await;
    }
}

async fn send(shared: &Shared, msg: &MavMessage) {
    let r = shared.conn.send(&shared.header(), msg).await;
    if r.is_ok() {
        shared.stats.tx_other.fetch_add(1, Ordering::Relaxed);
    }
    shared.note_send(msg.message_name(), &r);
}

/// TIMESYNC requests to the locked autopilot, 4 per second (vehicle time): the round trip the
/// delay compensation predicts over (`link::latency`).
pub async fn timesync(shared: Arc<Shared>) {
    let mut tick = tokio::time::interval(shared.cfg.wall(0.25));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    loop {
        tokio::select! {
            () = shared.token.cancelled() => break,
            _ = tick.tick() => {
                let Some(target) = shared.target() else { continue };
                let ts1 = crate::link::latency::LinkDelay::request_ts1(shared.elapsed());
                send(&shared, &messages::timesync_request(target, ts1)).await;
            }
        }
    }
}

/// 1 Hz (vehicle time) HEARTBEAT. On a UDP listener not yet locked onto an autopilot nothing
/// is sent: whoever spoke last may be a foreign system (`link::discovery`).
pub async fn heartbeat(shared: Arc<Shared>) {
    let mut tick = tokio::time::interval(shared.cfg.wall(1.0));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let hb = messages::heartbeat();
    loop {
        tokio::select! {
            () = shared.token.cancelled() => break,
            _ = tick.tick() => {
                if shared.target().is_none() && shared.conn.wants_pin() {
                    continue;
                }
                send(&shared, &hb).await
            }
        }
    }
}
