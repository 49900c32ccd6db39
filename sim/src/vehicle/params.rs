//! The PARAM protocol (PARAM_REQUEST_LIST / _READ / _SET → PARAM_VALUE) and the parameter
//! table: the PX4 parameters the emulation acts on, and the ones MAVSDK, QGroundControl and
//! MAVProxy read on connect, with the defaults of the PX4 v1.17 SITL in `../shared/px4-sih`
//! (read from it with PARAM_REQUEST_LIST). Names are sorted, as PX4 sends them; integers are
//! encoded bytewise in the float field (MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE), as on
//! PX4.
//!
//! A parameter is *live* when the emulation reads it (a [`Param`]); the others are stored and
//! echoed (setting them works, like on PX4, but nothing in the simulator uses them: battery,
//! calibration ids, RC input mode, airframe). Read-only ones (the vehicle's identity) echo
//! their value unchanged.

use super::{Outgoing, Vehicle};
use crate::config::SimConfig;
use crate::poscontrol::PosControlParams;
use mavlink::dialects::common::*;

/// How a parameter travels in PARAM_VALUE.param_value.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Kind {
    /// REAL32.
    Real,
    /// INT32, bytewise in the float.
    Int,
}

/// The parameters the emulation reads.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Param {
    ComDisarmLand,
    ComDisarmPrflt,
    ComFailActT,
    ComOblRcAct,
    ComOfLossT,
    ComRcLossT,
    GfAction,
    GfMaxHorDist,
    GfMaxVerDist,
    McOrbitRadMax,
    MavCompId,
    MavSysId,
    MavType,
    MisTakeoffAlt,
    MpcAccHor,
    MpcLandAlt1,
    MpcLandAlt2,
    MpcLandSpeed,
    MpcManYMax,
    MpcThrHover,
    MpcThrMax,
    MpcThrMin,
    MpcTiltmaxAir,
    MpcTkoSpeed,
    MpcVelManual,
    MpcXyCruise,
    MpcXyP,
    MpcXyVelDAcc,
    MpcXyVelIAcc,
    MpcXyVelMax,
    MpcXyVelPAcc,
    MpcYawrautoMax,
    MpcZP,
    MpcZVelDAcc,
    MpcZVelIAcc,
    MpcZVelMaxDn,
    MpcZVelMaxUp,
    MpcZVelPAcc,
    MpcZVAutoDn,
    MpcZVAutoUp,
    NavAccRad,
    NavMcAltRad,
    NavRclAct,
    RtlMinDist,
    RtlReturnAlt,
}

impl Param {
    const COUNT: usize = Param::RtlReturnAlt as usize + 1;

    /// The position-controller gain this parameter is, if any.
    fn pos_control(self, pc: &mut PosControlParams) -> Option<&mut f64> {
        Some(match self {
            Param::MpcXyP => &mut pc.xy_p,
            Param::MpcZP => &mut pc.z_p,
            Param::MpcXyVelPAcc => &mut pc.xy_vel_p,
            Param::MpcXyVelIAcc => &mut pc.xy_vel_i,
            Param::MpcXyVelDAcc => &mut pc.xy_vel_d,
            Param::MpcZVelPAcc => &mut pc.z_vel_p,
            Param::MpcZVelIAcc => &mut pc.z_vel_i,
            Param::MpcZVelDAcc => &mut pc.z_vel_d,
            Param::MpcXyVelMax => &mut pc.xy_vel_max,
            Param::MpcZVelMaxUp => &mut pc.z_vel_max_up,
            Param::MpcZVelMaxDn => &mut pc.z_vel_max_dn,
            Param::MpcTiltmaxAir => &mut pc.tilt_max_deg,
            Param::MpcThrMin => &mut pc.thr_min,
            Param::MpcThrMax => &mut pc.thr_max,
            Param::MpcYawrautoMax => &mut pc.yaw_rate_max_deg,
            _ => return None,
        })
    }
}

/// One parameter: name, type, PX4 default, the range a PARAM_SET is clamped to, and which
/// emulation value it is (if any).
#[derive(Clone, Copy, Debug)]
pub(super) struct Def {
    pub name: &'static str,
    pub kind: Kind,
    default: f64,
    min: f64,
    max: f64,
    live: Option<Param>,
    read_only: bool,
}

const fn real(name: &'static str, default: f64, min: f64, max: f64, live: Option<Param>) -> Def {
    Def {
        name,
        kind: Kind::Real,
        default,
        min,
        max,
        live,
        read_only: false,
    }
}

const fn int(name: &'static str, default: i32, min: i32, max: i32, live: Option<Param>) -> Def {
    Def {
        name,
        kind: Kind::Int,
        default: default as f64,
        min: min as f64,
        max: max as f64,
        live,
        read_only: false,
    }
}

const fn read_only(d: Def) -> Def {
    Def {
        read_only: true,
        ..d
    }
}

const I32: i32 = i32::MAX;

/// The table, sorted by name (checked by a test). Defaults: PX4 v1.17 SITL, SIH airframe
/// 10040 (`../shared/px4-sih`); live ones are overwritten from the config at start.
pub(super) const DEFS: &[Def] = &[
    int("BAT1_N_CELLS", 4, 1, 50, None),
    real("BAT1_V_CHARGED", 4.05, 3.0, 5.0, None),
    real("BAT1_V_EMPTY", 3.6, 2.5, 4.5, None),
    int("CAL_ACC0_ID", 1_310_988, 0, I32, None),
    int("CAL_GYRO0_ID", 1_310_988, 0, I32, None),
    int("CAL_MAG0_ID", 197_388, 0, I32, None),
    real(
        "COM_DISARM_LAND",
        2.0,
        -1.0,
        20.0,
        Some(Param::ComDisarmLand),
    ),
    real(
        "COM_DISARM_PRFLT",
        10.0,
        -1.0,
        20.0,
        Some(Param::ComDisarmPrflt),
    ),
    real("COM_FAIL_ACT_T", 5.0, 0.0, 25.0, Some(Param::ComFailActT)),
    int("COM_LOW_BAT_ACT", 3, 0, 3, None),
    int("COM_OBL_RC_ACT", 0, 0, 7, Some(Param::ComOblRcAct)),
    real("COM_OF_LOSS_T", 1.0, 0.0, 60.0, Some(Param::ComOfLossT)),
    int("COM_RC_IN_MODE", 1, 0, 4, None),
    real("COM_RC_LOSS_T", 0.5, 0.0, 35.0, Some(Param::ComRcLossT)),
    int("GF_ACTION", 2, 0, 5, Some(Param::GfAction)),
    real(
        "GF_MAX_HOR_DIST",
        0.0,
        0.0,
        10_000.0,
        Some(Param::GfMaxHorDist),
    ),
    real(
        "GF_MAX_VER_DIST",
        0.0,
        0.0,
        10_000.0,
        Some(Param::GfMaxVerDist),
    ),
    read_only(int("MAV_COMP_ID", 1, 1, 250, Some(Param::MavCompId))),
    read_only(int("MAV_SYS_ID", 1, 1, 250, Some(Param::MavSysId))),
    read_only(int("MAV_TYPE", 2, 0, 30, Some(Param::MavType))),
    real(
        "MC_ORBIT_RAD_MAX",
        1000.0,
        1.0,
        10_000.0,
        Some(Param::McOrbitRadMax),
    ),
    real(
        "MIS_TAKEOFF_ALT",
        2.5,
        -10.0,
        1000.0,
        Some(Param::MisTakeoffAlt),
    ),
    real("MPC_ACC_HOR", 3.0, 2.0, 15.0, Some(Param::MpcAccHor)),
    real("MPC_LAND_ALT1", 10.0, 0.0, 122.0, Some(Param::MpcLandAlt1)),
    real("MPC_LAND_ALT2", 5.0, 0.0, 122.0, Some(Param::MpcLandAlt2)),
    real("MPC_LAND_SPEED", 0.7, 0.1, 5.0, Some(Param::MpcLandSpeed)),
    real("MPC_MAN_Y_MAX", 150.0, 0.0, 400.0, Some(Param::MpcManYMax)),
    real("MPC_THR_HOVER", 0.5, 0.05, 1.0, Some(Param::MpcThrHover)),
    real("MPC_THR_MAX", 1.0, 0.0, 1.0, Some(Param::MpcThrMax)),
    real("MPC_THR_MIN", 0.12, 0.0, 1.0, Some(Param::MpcThrMin)),
    real(
        "MPC_TILTMAX_AIR",
        45.0,
        20.0,
        89.0,
        Some(Param::MpcTiltmaxAir),
    ),
    real("MPC_TKO_SPEED", 1.5, 0.1, 5.0, Some(Param::MpcTkoSpeed)),
    real("MPC_VEL_MANUAL", 10.0, 3.0, 20.0, Some(Param::MpcVelManual)),
    real("MPC_XY_CRUISE", 5.0, 3.0, 20.0, Some(Param::MpcXyCruise)),
    real("MPC_XY_P", 0.95, 0.01, 2.0, Some(Param::MpcXyP)),
    real("MPC_XY_VEL_D_ACC", 0.2, 0.0, 2.0, Some(Param::MpcXyVelDAcc)),
    real(
        "MPC_XY_VEL_I_ACC",
        0.4,
        0.0,
        60.0,
        Some(Param::MpcXyVelIAcc),
    ),
    real("MPC_XY_VEL_MAX", 12.0, 0.1, 20.0, Some(Param::MpcXyVelMax)),
    real("MPC_XY_VEL_P_ACC", 1.8, 0.1, 5.0, Some(Param::MpcXyVelPAcc)),
    real(
        "MPC_YAWRAUTO_MAX",
        45.0,
        5.0,
        360.0,
        Some(Param::MpcYawrautoMax),
    ),
    real("MPC_Z_P", 1.0, 0.01, 2.0, Some(Param::MpcZP)),
    real("MPC_Z_VEL_D_ACC", 0.0, 0.0, 2.0, Some(Param::MpcZVelDAcc)),
    real("MPC_Z_VEL_I_ACC", 2.0, 0.0, 3.0, Some(Param::MpcZVelIAcc)),
    real("MPC_Z_VEL_MAX_DN", 1.5, 0.5, 4.0, Some(Param::MpcZVelMaxDn)),
    real("MPC_Z_VEL_MAX_UP", 3.0, 0.5, 8.0, Some(Param::MpcZVelMaxUp)),
    real("MPC_Z_VEL_P_ACC", 4.0, 2.0, 15.0, Some(Param::MpcZVelPAcc)),
    real("MPC_Z_V_AUTO_DN", 1.5, 0.5, 4.0, Some(Param::MpcZVAutoDn)),
    real("MPC_Z_V_AUTO_UP", 3.0, 0.5, 8.0, Some(Param::MpcZVAutoUp)),
    real("NAV_ACC_RAD", 2.0, 0.05, 200.0, Some(Param::NavAccRad)),
    int("NAV_DLL_ACT", 0, 0, 6, None),
    real("NAV_MC_ALT_RAD", 0.8, 0.05, 200.0, Some(Param::NavMcAltRad)),
    int("NAV_RCL_ACT", 2, 0, 6, Some(Param::NavRclAct)),
    real("RTL_DESCEND_ALT", 10.0, 0.0, 500.0, None),
    real("RTL_LAND_DELAY", 0.0, -1.0, 300.0, None),
    real("RTL_MIN_DIST", 10.0, 0.5, 100.0, Some(Param::RtlMinDist)),
    real(
        "RTL_RETURN_ALT",
        30.0,
        0.0,
        150.0,
        Some(Param::RtlReturnAlt),
    ),
    int("SYS_AUTOCONFIG", 0, 0, 2, None),
    int("SYS_AUTOSTART", 10040, 0, 9_999_999, None),
    int("SYS_HITL", 0, -1, 2, None),
];

/// The live parameter values.
#[derive(Clone, Debug)]
pub(super) struct Params {
    values: Vec<f64>,
    /// `Param` → index into `DEFS`.
    index: [usize; Param::COUNT],
}

impl Params {
    /// PX4's defaults, with the live values the config sets.
    pub fn new(cfg: &SimConfig) -> Self {
        let mut index = [usize::MAX; Param::COUNT];
        for (i, d) in DEFS.iter().enumerate() {
            if let Some(p) = d.live {
                index[p as usize] = i;
            }
        }
        let mut params = Params {
            values: DEFS.iter().map(|d| d.default).collect(),
            index,
        };
        let px4 = &cfg.px4;
        params.put(Param::MisTakeoffAlt, px4.mis_takeoff_alt);
        params.put(Param::ComOfLossT, px4.com_of_loss_t);
        params.put(Param::ComOblRcAct, f64::from(px4.com_obl_rc_act));
        params.put(
            Param::MpcThrHover,
            px4.mpc_thr_hover.unwrap_or(cfg.vehicle.hover_thrust),
        );
        params.put(Param::ComDisarmLand, px4.com_disarm_land);
        params.put(Param::ComDisarmPrflt, px4.com_disarm_prflt);
        params.put(Param::MpcTkoSpeed, px4.mpc_tko_speed);
        params.put(Param::MpcLandSpeed, px4.mpc_land_speed);
        params.put(Param::MavSysId, f64::from(cfg.sysid));
        params.put(Param::MavCompId, f64::from(cfg.compid));
        let mut pc = cfg.position_control.clone();
        for (value, d) in params.values.iter_mut().zip(DEFS) {
            if let Some(v) = d.live.and_then(|p| p.pos_control(&mut pc)) {
                *value = *v;
            }
        }
        params
    }

    /// The value of a live parameter.
    pub fn get(&self, p: Param) -> f64 {
        self.values[self.index[p as usize]]
    }

    fn put(&mut self, p: Param, v: f64) {
        self.values[self.index[p as usize]] = v;
    }

    fn by_name(name: &str) -> Option<usize> {
        DEFS.binary_search_by(|d| d.name.cmp(name)).ok()
    }
}

/// The NUL-padded name in a PARAM_* message.
fn name_of(id: &mavlink::types::CharArray<16>) -> Option<&str> {
    let bytes: &[u8; 16] = id;
    let end = bytes.iter().position(|b| *b == 0).unwrap_or(bytes.len());
    std::str::from_utf8(&bytes[..end]).ok()
}

impl Vehicle {
    pub(super) fn param_list(&self, out: &mut Vec<Outgoing>) {
        for i in 0..DEFS.len() {
            out.push(self.param_value(i));
        }
    }

    pub(super) fn param_read(&self, r: &PARAM_REQUEST_READ_DATA, out: &mut Vec<Outgoing>) {
        let idx = if r.param_index >= 0 {
            Some(r.param_index as usize).filter(|i| *i < DEFS.len())
        } else {
            name_of(&r.param_id).and_then(Params::by_name)
        };
        if let Some(i) = idx {
            out.push(self.param_value(i));
        }
    }

    /// PARAM_SET: stores the value (clamped to the parameter's range; non-finite values and
    /// read-only parameters are left unchanged) and broadcasts PARAM_VALUE, as PX4 does.
    pub(super) fn param_set(&mut self, s: &PARAM_SET_DATA, out: &mut Vec<Outgoing>) {
        let Some(i) = name_of(&s.param_id).and_then(Params::by_name) else {
            return;
        };
        let d = DEFS[i];
        let v = match d.kind {
            Kind::Real => f64::from(s.param_value),
            Kind::Int => f64::from(s.param_value.to_bits() as i32),
        };
        if v.is_finite() && !d.read_only {
            let v = v.clamp(d.min, d.max);
            let v = if d.kind == Kind::Int { v.round() } else { v };
            self.apply_param(i, v);
        }
        let mut pv = self.param_value(i);
        pv.route = super::Route::All;
        out.push(pv);
    }

    /// Sets parameter `i` to `v` and applies it where the emulation keeps its own copy (the
    /// position controller's gains); refused if the controller would reject it.
    fn apply_param(&mut self, i: usize, v: f64) {
        if let Some(p) = DEFS[i].live {
            let mut pc = self.pc.params.clone();
            if let Some(field) = p.pos_control(&mut pc) {
                *field = v;
                if pc.validate().is_err() {
                    return;
                }
                self.pc.params = pc;
            }
        }
        self.params.values[i] = v;
    }

    fn param_value(&self, i: usize) -> Outgoing {
        let d = DEFS[i];
        let v = self.params.values[i];
        let (value, ty) = match d.kind {
            Kind::Real => (v as f32, MavParamType::MAV_PARAM_TYPE_REAL32),
            Kind::Int => (
                f32::from_bits(v as i32 as u32),
                MavParamType::MAV_PARAM_TYPE_INT32,
            ),
        };
        Outgoing::reply(MavMessage::PARAM_VALUE(PARAM_VALUE_DATA {
            param_value: value,
            param_count: DEFS.len() as u16,
            param_index: i as u16,
            param_id: d.name.into(),
            param_type: ty,
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn table_is_sorted_unique_and_names_every_live_parameter_once() {
        for w in DEFS.windows(2) {
            assert!(w[0].name < w[1].name, "{} before {}", w[0].name, w[1].name);
        }
        let params = Params::new(&SimConfig::default());
        for (k, i) in params.index.iter().enumerate() {
            assert!(*i < DEFS.len(), "Param #{k} has no table entry");
            assert_eq!(DEFS[*i].live.map(|p| p as usize), Some(k));
        }
        for d in DEFS {
            assert!(d.name.len() <= 16, "{}: PX4 names fit 16 bytes", d.name);
            assert!(d.min <= d.default && d.default <= d.max, "{}", d.name);
        }
    }

    #[test]
    fn config_values_are_the_live_ones() {
        let mut cfg = SimConfig::default();
        cfg.px4.mis_takeoff_alt = 7.0;
        cfg.position_control.xy_p = 1.3;
        cfg.sysid = 3;
        let p = Params::new(&cfg);
        assert_eq!(p.get(Param::MisTakeoffAlt), 7.0);
        assert_eq!(p.get(Param::MpcXyP), 1.3);
        assert_eq!(p.get(Param::MavSysId), 3.0);
        assert_eq!(p.get(Param::MpcThrHover), cfg.vehicle.hover_thrust);
    }
}
