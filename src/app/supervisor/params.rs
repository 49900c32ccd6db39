//! Vehicle parameters before the flight ([`Supervisor::vehicle_params`]): ArduPilot's
//! GUID_OPTIONS (SET_ATTITUDE_TARGET's thrust is a thrust only with bit 3; set by the bridge on
//! an explicit opt-in, `ardupilot.set_guid_options` / `--set-guid-options`, with PARAM_SET and
//! its echo checked), the hover thrust (PX4 MPC_THR_HOVER, ArduPilot MOT_THST_HOVER) and the
//! vehicle's tilt limit (PX4 MPC_TILTMAX_AIR, ArduPilot ANGLE_MAX).

use anyhow::{Result, bail};
use mavlink::dialects::common::MavParamType;

use super::Supervisor;
use super::retry::{Patience, Request, Retried};
use crate::link::messages;
use crate::link::{Profile, ardupilot};

/// PARAM_REQUEST_READ of one parameter, confirmed by its PARAM_VALUE.
struct ParamRead<'a> {
    name: &'a str,
}

impl Request for ParamRead<'_> {
    type Sent = ();

    /// Forget the last value heard, so that only an answer to this read counts.
    fn send(&mut self, s: &mut Supervisor) {
        s.params.remove(self.name);
        s.shared
            .send(messages::param_request_read(s.target(), self.name));
    }

    fn confirmed(&self, s: &Supervisor, _: Option<&()>) -> bool {
        s.params.contains_key(self.name)
    }
}

/// PARAM_SET of one parameter, confirmed by the PARAM_VALUE echo carrying the new value.
struct ParamWrite<'a> {
    name: &'a str,
    value: f32,
    ty: MavParamType,
}

impl Request for ParamWrite<'_> {
    type Sent = ();

    /// Forget the last value heard, so that only the echo of this write counts.
    fn send(&mut self, s: &mut Supervisor) {
        s.params.remove(self.name);
        s.shared.send(messages::param_set(
            s.target(),
            self.name,
            self.value,
            self.ty,
        ));
    }

    fn confirmed(&self, s: &Supervisor, _: Option<&()>) -> bool {
        s.params
            .get(self.name)
            .is_some_and(|(v, _)| *v == self.value)
    }

    fn missed(&mut self, s: &Supervisor, _: &(), attempt: u32) {
        let (name, value) = (self.name, self.value);
        match s.params.get(name) {
            Some((v, _)) => {
                tracing::warn!(attempt, "{name}: the vehicle echoed {v}, not {value}")
            }
            None => tracing::warn!(attempt, "{name}: no PARAM_VALUE echo"),
        }
    }
}

impl Supervisor {
    /// Read a parameter by name; retried; `None` if the vehicle never answers.
    async fn read_param(&mut self, name: &str) -> Result<Option<(f32, MavParamType)>> {
        let patience = self.acked();
        self.read_param_with(name, patience).await
    }

    /// [`Self::read_param`] with one attempt: for a parameter the vehicle may not have.
    async fn read_param_once(&mut self, name: &str) -> Result<Option<(f32, MavParamType)>> {
        let patience = self.acked().with_attempts(1);
        self.read_param_with(name, patience).await
    }

    /// [`Self::read_param`] with `patience`.
    async fn read_param_with(
        &mut self,
        name: &str,
        patience: Patience,
    ) -> Result<Option<(f32, MavParamType)>> {
        let what = format!("reading {name}");
        match self.retry(&what, patience, &mut ParamRead { name }).await? {
            Retried::Confirmed(_) => Ok(self.params.get(name).copied()),
            Retried::Exhausted(_) => Ok(None),
        }
    }

    /// PARAM_SET `name` = `value` (as `ty`) and wait for the echo carrying it, retried;
    /// `Ok(true)` when the vehicle echoed the new value.
    async fn set_param_verified(
        &mut self,
        name: &str,
        value: f32,
        ty: MavParamType,
    ) -> Result<bool> {
        let what = format!("setting {name}");
        let patience = self.acked();
        let mut req = ParamWrite { name, value, ty };
        let r = self.retry(&what, patience, &mut req).await?;
        Ok(matches!(r, Retried::Confirmed(_)))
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
        match self.read_param_once(name).await? {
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
