//! Vehicle parameters before the flight ([`Supervisor::vehicle_params`]): ArduPilot's
//! GUID_OPTIONS (SET_ATTITUDE_TARGET's thrust is a thrust only with bit 3; set by the bridge on
//! an explicit opt-in, `ardupilot.set_guid_options` / `--set-guid-options`, with PARAM_SET and
//! its echo checked), the hover thrust (PX4 MPC_THR_HOVER, ArduPilot MOT_THST_HOVER) and the
//! vehicle's tilt limit (PX4 MPC_TILTMAX_AIR, ArduPilot ANGLE_MAX).

use anyhow::{Result, bail};
use mavlink::dialects::common::MavParamType;

use super::{Supervisor, Wait};
use crate::link::messages;
use crate::link::{Profile, ardupilot};

impl Supervisor {
    /// PARAM_SET `name` = `value` (as `ty`) and wait for the echo carrying it, retried;
    /// `Ok(true)` when the vehicle echoed the new value.
    async fn set_param_verified(
        &mut self,
        name: &str,
        value: f32,
        ty: MavParamType,
    ) -> Result<bool> {
        for attempt in 1..=self.shared.cfg.link.command_retries {
            self.params.remove(name);
            self.shared
                .send(messages::param_set(self.target(), name, value, ty));
            let n = name.to_string();
            let t = self.cmd_timeout();
            let r = self
                .wait(t, |s| s.params.get(&n).is_some_and(|(v, _)| *v == value))
                .await
                .map_err(|i| anyhow::Error::new(i).context(format!("setting {name}")))?;
            if let Wait::Met = r {
                return Ok(true);
            }
            match self.params.get(name) {
                Some((v, _)) => {
                    tracing::warn!(attempt, "{name}: the vehicle echoed {v}, not {value}")
                }
                None => tracing::warn!(attempt, "{name}: no PARAM_VALUE echo"),
            }
        }
        Ok(false)
    }

    /// ArduPilot: GUID_OPTIONS must have bit 3 (thrust as thrust). Set it only on the opt-in.
    async fn guid_options(&mut self) -> Result<()> {
        let (val, ty) = match self.read_param("GUID_OPTIONS").await? {
            Some(v) => v,
            None => bail!(
                "could not read ArduPilot GUID_OPTIONS (needed to check SET_ATTITUDE_TARGET's \
                 thrust semantics): no PARAM_VALUE answer"
            ),
        };
        let opts = messages::param_as_int(val, ty, false);
        let bit = ardupilot::GUID_OPTIONS_THRUST_AS_THRUST;
        if opts & bit != 0 {
            tracing::info!(
                "GUID_OPTIONS = {opts}: bit 3 set (SET_ATTITUDE_TARGET thrust is a thrust)"
            );
            return Ok(());
        }
        let want = opts | bit;
        if !self.shared.cfg.ardupilot.set_guid_options {
            bail!(
                "ArduPilot GUID_OPTIONS = {opts}: bit 3 (8, SetAttitudeTarget_ThrustAsThrust) is not \
                 set, so SET_ATTITUDE_TARGET.thrust would be read as a climb rate. Set GUID_OPTIONS \
                 to {want} (it takes effect at once, no reboot), or let the bridge set it: \
                 --set-guid-options (config ardupilot.set_guid_options = true)"
            );
        }
        tracing::info!("GUID_OPTIONS = {opts}: setting it to {want} (bit 3, --set-guid-options)");
        if !self
            .set_param_verified("GUID_OPTIONS", want as f32, ty)
            .await?
        {
            bail!("GUID_OPTIONS: PARAM_SET {want} was not confirmed by the vehicle's echo");
        }
        tracing::info!("GUID_OPTIONS = {want}: confirmed by the vehicle");
        Ok(())
    }

    /// GUID_OPTIONS (ArduPilot), the hover thrust and the vehicle's tilt limit.
    pub(super) async fn vehicle_params(&mut self) -> Result<()> {
        let cfg = self.shared.cfg.clone();
        let v = &cfg.vehicle;
        if self.profile() == Profile::Ardupilot {
            self.guid_options().await?;
        }
        let hover = match v.hover_thrust {
            Some(h) => h,
            None => {
                let name = match self.profile() {
                    Profile::Px4 => "MPC_THR_HOVER",
                    Profile::Ardupilot => "MOT_THST_HOVER",
                };
                match self.read_param(name).await? {
                    Some((val, _)) if val > 0.05 && val < 0.95 => {
                        tracing::info!("{name} = {val}");
                        val as f64
                    }
                    other => {
                        tracing::warn!(
                            "{name} unreadable or implausible ({other:?}); using {}",
                            v.hover_thrust_fallback
                        );
                        v.hover_thrust_fallback
                    }
                }
            }
        };
        self.full_scale_n = crate::app::config::max_thrust_from_hover(v, Some(hover));
        // The vehicle's own tilt limit: fly with the smaller of it and ours.
        let (name, scale) = match self.profile() {
            Profile::Px4 => ("MPC_TILTMAX_AIR", 1.0),
            Profile::Ardupilot => ("ANGLE_MAX", 0.01), // centidegrees
        };
        // Best effort, one attempt: a vehicle without the parameter keeps ours.
        match self.read_param_tries(name, 1).await? {
            Some((val, _)) if val.is_finite() && val > 0.0 => {
                let deg = val as f64 * scale;
                let flown = deg.min(v.max_tilt_deg);
                tracing::info!(
                    "{name} = {val}: {deg:.1}°, tilt limit {flown:.1}° (vehicle.max_tilt_deg {:.1}°)",
                    v.max_tilt_deg
                );
                self.vehicle_tilt_deg = Some(deg);
            }
            other => tracing::warn!(
                "{name} unreadable ({other:?}): tilt limit vehicle.max_tilt_deg = {:.1}°",
                v.max_tilt_deg
            ),
        }
        Ok(())
    }
}
