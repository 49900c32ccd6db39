//! Pre-flight readiness: wait, visibly, until the vehicle can be armed ([`Supervisor::wait_ready`]:
//! what `link::health::missing` lists — ArduPilot's EKF on an absolute position, a fresh
//! position, the pre-arm checks —, a progress line whenever that changes and every 5 s, a
//! timeout that names what never came), and arm with the autopilot's own reason quoted when it
//! refuses ([`Supervisor::arm_quoting_refusal`]).

use std::collections::VecDeque;
use std::time::Duration;

use anyhow::{Result, bail};
use mavlink::dialects::common::MavSeverity;
use tokio::time::Instant;

use super::{Interrupt, Supervisor, Wait};
use crate::link::health::{self, Missing, PositionState};

/// How long reports the vehicle may never send (SYS_STATUS, EKF_STATUS_REPORT) are waited for
/// before readiness goes on without them (vehicle s).
const REPORT_GRACE_S: f64 = 3.0;
/// How long the pre-arm bit is waited for when no SYS_STATUS has carried it yet (vehicle s):
/// long enough for PX4 to pass its checks after boot (it sets the bit then), short enough that
/// an autopilot that never reports it (older PX4, other stacks) is not waited for until
/// `link.ready_timeout_s`. After it, the ARM command's answer speaks.
const PREARM_GRACE_S: f64 = 15.0;
/// Progress line period while waiting (vehicle s).
const PROGRESS_EVERY_S: f64 = 5.0;

/// The autopilot's recent STATUSTEXTs (newest last), to quote.
#[derive(Debug, Default)]
pub(crate) struct StatusTexts {
    v: VecDeque<(Instant, MavSeverity, String)>,
}

impl StatusTexts {
    const KEEP: usize = 32;

    /// Keep `text` (the oldest is dropped past [`Self::KEEP`]).
    pub(crate) fn push(&mut self, severity: MavSeverity, text: String) {
        if self.v.len() == Self::KEEP {
            self.v.pop_front();
        }
        self.v.push_back((Instant::now(), severity, text));
    }

    /// Texts since `t0` that explain a refusal: ArduPilot's "PreArm: …" / "Arm: …", PX4's
    /// "Arming denied…" / "Preflight Fail…", or anything at WARNING or worse.
    pub(crate) fn reasons_since(&self, t0: Instant) -> Vec<String> {
        let mut out: Vec<String> = Vec::new();
        for (t, sev, text) in &self.v {
            if *t < t0 || out.contains(text) {
                continue;
            }
            if is_reason(text) || (*sev as u8) <= MavSeverity::MAV_SEVERITY_WARNING as u8 {
                out.push(text.clone());
            }
        }
        out
    }

    /// The text since `t0` that says why the autopilot took the vehicle over: the newest
    /// naming a failsafe ("Battery Failsafe", PX4's "Failsafe activated: …"), else the newest
    /// at WARNING or worse.
    pub(crate) fn handover_reason(&self, t0: Instant) -> Option<String> {
        self.failsafe_since(t0).or_else(|| {
            self.v
                .iter()
                .rev()
                .find(|(t, sev, _)| {
                    *t >= t0 && (*sev as u8) <= MavSeverity::MAV_SEVERITY_WARNING as u8
                })
                .map(|(_, _, text)| text.clone())
        })
    }

    /// The newest text since `t0` naming a failsafe.
    pub(crate) fn failsafe_since(&self, t0: Instant) -> Option<String> {
        self.v
            .iter()
            .rev()
            .find(|(t, _, text)| *t >= t0 && text.to_ascii_lowercase().contains("failsafe"))
            .map(|(_, _, text)| text.clone())
    }

    /// The newest "PreArm: …" text, if any.
    pub(crate) fn last_prearm(&self) -> Option<&str> {
        self.v
            .iter()
            .rev()
            .find(|(_, _, t)| t.starts_with("PreArm"))
            .map(|(_, _, t)| t.as_str())
    }
}

fn is_reason(text: &str) -> bool {
    let t = text.to_ascii_lowercase();
    [
        "prearm",
        "arm:",
        "arming denied",
        "preflight fail",
        "not ready",
    ]
    .iter()
    .any(|k| t.contains(k))
}

fn join(m: &[Missing]) -> String {
    m.iter()
        .map(|x| x.to_string())
        .collect::<Vec<_>>()
        .join("; ")
}

impl Supervisor {
    /// The position stream's state (fresh = newer than the stale limit and finite).
    fn position_state(&self) -> PositionState {
        let stale = self.wall(self.shared.cfg.link.stale_telemetry_ms / 1000.0);
        match *self.shared.pos.borrow() {
            None => PositionState::Never,
            Some(p) if p.received.elapsed() <= stale && p.state.is_finite() => PositionState::Fresh,
            Some(_) => PositionState::Stale,
        }
    }

    /// What the vehicle still lacks before arming (an armed vehicle, taken over, is not asked
    /// for its pre-arm checks).
    /// `prearm_grace_over`: a pre-arm bit no SYS_STATUS ever carried is no longer waited for.
    fn still_missing(&self, grace_over: bool, prearm_grace_over: bool) -> Vec<Missing> {
        let v = self.view();
        let mut m = health::missing(self.profile(), &v.health, self.position_state(), grace_over);
        if v.armed || (prearm_grace_over && v.health.prearm_unreported()) {
            m.retain(|x| *x != Missing::PreArm);
        }
        m
    }

    /// Wait until the vehicle is ready to arm (`link.ready_timeout_s`), saying what it waits
    /// for whenever that changes and every 5 s; the timeout names what never came (and the
    /// autopilot's last "PreArm:" text).
    pub(super) async fn wait_ready(&mut self) -> Result<()> {
        let cfg = self.shared.cfg.clone();
        let start = Instant::now();
        let deadline = start + self.wall(cfg.link.ready_timeout_s);
        let grace_end = start + self.wall(REPORT_GRACE_S);
        let prearm_grace_end = start + self.wall(PREARM_GRACE_S);
        let mut warned_prearm = false;
        let every = self.wall(PROGRESS_EVERY_S);
        let poll = self.wall(0.25);
        let mut said = String::new();
        let mut said_at = start;
        let mut warned_unreported = false;
        loop {
            let now = Instant::now();
            let grace_over = now >= grace_end;
            let prearm_grace_over = now >= prearm_grace_end;
            if prearm_grace_over && !warned_prearm && self.view().health.prearm_unreported() {
                warned_prearm = true;
                tracing::warn!(
                    "the vehicle's SYS_STATUS has not carried the pre-arm bit \
                     (MAV_SYS_STATUS_PREARM_CHECK) in {PREARM_GRACE_S:.0} s: not waited for; \
                     the ARM command's answer will say whether its checks pass"
                );
            }
            let missing = self.still_missing(grace_over, prearm_grace_over);
            let secs = start.elapsed().as_secs_f64() * cfg.time_scale;
            if missing.is_empty() {
                if grace_over && !warned_unreported {
                    self.warn_unreported();
                }
                self.log_ready(secs);
                return Ok(());
            }
            if grace_over && !warned_unreported {
                warned_unreported = true;
                self.warn_unreported();
            }
            let line = join(&missing);
            if now >= deadline {
                let said = match self.texts.last_prearm() {
                    Some(t) => format!(" (the autopilot last said: \"{t}\")"),
                    None => String::new(),
                };
                bail!(
                    "the vehicle was not ready to arm within {:.0} s (link.ready_timeout_s): still \
                     waiting for {line}{said}",
                    cfg.link.ready_timeout_s
                );
            }
            if line != said || now.duration_since(said_at) >= every {
                let prearm = self
                    .texts
                    .last_prearm()
                    .map(|t| format!(" — the autopilot says \"{t}\""))
                    .unwrap_or_default();
                tracing::info!("waiting for the vehicle to be ready ({secs:.0} s): {line}{prearm}");
                said = line;
                said_at = now;
            }
            let left = deadline.saturating_duration_since(now);
            let mut step = left.min(poll);
            for end in [grace_end, prearm_grace_end] {
                if now < end {
                    step = step.min(end - now);
                }
            }
            match self
                .wait(step.max(Duration::from_millis(1)), |s| {
                    s.still_missing(grace_over, prearm_grace_over).is_empty()
                })
                .await
            {
                Ok(Wait::Met | Wait::Timeout) => {}
                Err(Interrupt::Safety(_)) => {} // nothing flies yet
                Err(i) => return Err(anyhow::Error::new(i).context("waiting for the vehicle")),
            }
        }
    }

    fn warn_unreported(&self) {
        let v = self.view();
        for name in health::reports(self.profile()) {
            let seen = match *name {
                "SYS_STATUS" => v.health.sys_status.is_some(),
                "EKF_STATUS_REPORT" => v.health.ekf.is_some(),
                _ => true,
            };
            if !seen {
                tracing::warn!(
                    "the vehicle sends no {name}: not waited for (arming will say if a check fails)"
                );
            }
        }
    }

    fn log_ready(&self, secs: f64) {
        let v = self.view();
        let mut parts = vec!["a fresh position".to_string()];
        if let Some(e) = v.health.ekf {
            parts.insert(
                0,
                format!(
                    "EKF {} (flags {:#06x})",
                    crate::link::extra::ekf::describe(e.flags & health::EKF_NEEDED),
                    e.flags
                ),
            );
        }
        if v.health.sys_status.is_some_and(|s| s.prearm_ok()) {
            parts.push("pre-arm checks passed".into());
        }
        tracing::info!("vehicle ready ({secs:.1} s): {}", parts.join(", "));
    }

    /// Arm, confirmed in HEARTBEAT; on a refusal the error quotes what the autopilot said
    /// about it (STATUSTEXT: ArduPilot "PreArm: …"/"Arm: …", PX4 "Arming denied: …").
    pub(super) async fn arm_quoting_refusal(&mut self) -> Result<()> {
        let t0 = Instant::now();
        let r = self.arm_confirmed(true).await;
        let Err(e) = r else { return Ok(()) };
        if super::interrupt(&e).is_some() {
            return Err(e);
        }
        // ArduPilot sends its reason just after the COMMAND_ACK: give it a moment.
        let mut reasons = self.texts.reasons_since(t0);
        if reasons.is_empty() {
            let _ = self
                .wait(self.wall(0.5), |s| !s.texts.reasons_since(t0).is_empty())
                .await;
            reasons = self.texts.reasons_since(t0);
        }
        if reasons.is_empty() {
            return Err(e.context("the autopilot gave no reason (no STATUSTEXT)"));
        }
        let quoted = reasons
            .iter()
            .map(|r| format!("\"{r}\""))
            .collect::<Vec<_>>()
            .join(", ");
        Err(e.context(format!("the autopilot said: {quoted}")))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn refusal_reasons_are_picked_and_deduplicated() {
        let mut t = StatusTexts::default();
        let t0 = Instant::now();
        t.push(
            MavSeverity::MAV_SEVERITY_INFO,
            "EKF3 IMU0 origin set".into(),
        );
        t.push(
            MavSeverity::MAV_SEVERITY_CRITICAL,
            "Arm: Gyros inconsistent".into(),
        );
        t.push(
            MavSeverity::MAV_SEVERITY_CRITICAL,
            "Arm: Gyros inconsistent".into(),
        );
        t.push(MavSeverity::MAV_SEVERITY_INFO, "PreArm: Need 3D Fix".into());
        assert_eq!(
            t.reasons_since(t0),
            vec!["Arm: Gyros inconsistent", "PreArm: Need 3D Fix"]
        );
        assert_eq!(t.last_prearm(), Some("PreArm: Need 3D Fix"));
        // A hand-over's reason: a failsafe text first, else the newest warning.
        assert_eq!(
            t.handover_reason(t0).as_deref(),
            Some("Arm: Gyros inconsistent")
        );
        t.push(MavSeverity::MAV_SEVERITY_INFO, "Battery Failsafe".into());
        t.push(
            MavSeverity::MAV_SEVERITY_WARNING,
            "Mode change failed".into(),
        );
        assert_eq!(t.handover_reason(t0).as_deref(), Some("Battery Failsafe"));
        assert_eq!(
            t.handover_reason(Instant::now() + Duration::from_secs(1)),
            None
        );
        for i in 0..40 {
            t.push(MavSeverity::MAV_SEVERITY_INFO, format!("chatter {i}"));
        }
        assert_eq!(t.v.len(), StatusTexts::KEEP);
        assert_eq!(t.last_prearm(), None);
    }
}
