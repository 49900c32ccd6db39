//! PX4's navigator, as far as a client can see it: AUTO.MISSION flown item by item by the
//! sim's position controller (NAV_TAKEOFF, NAV_WAYPOINT, NAV_LOITER_TIME/UNLIM, NAV_LAND,
//! NAV_RETURN_TO_LAUNCH, NAV_DELAY, DO_CHANGE_SPEED, DO_JUMP; other DO_/CONDITION_ items are
//! passed over), MISSION_CURRENT and MISSION_ITEM_REACHED, Return (climb to RTL_RETURN_ALT
//! when farther than RTL_MIN_DIST from home, fly back at MPC_XY_CRUISE, land), DO_REPOSITION,
//! DO_ORBIT, and the geofence monitor with PX4's breach actions (GF_ACTION, Hold by default).
//!
//! Motion between two points is a [`Leg`]: a setpoint that travels the straight line at the
//! cruise speed (accelerating and braking at MPC_ACC_HOR), with the velocity as feed-forward,
//! so the position controller follows it like PX4's trajectory generator (not its jerk
//! limits).

use super::mission::Item;
use super::modes::Mode;
use super::params::Param;
use super::{Outgoing, Vehicle, text};
use crate::frames::{wrap_pi, yaw_enu_from_ned, yaw_enu_of};
use crate::poscontrol::TrajectorySetpoint;
use crate::quadrotor::QuadState;
use mavlink::dialects::common::*;
use nalgebra::Vector3;

/// How often PX4 repeats MISSION_ITEM_REACHED (with each MISSION_CURRENT) after the first.
const REACHED_REPEATS: u8 = 10;

/// Where a mission stands (MISSION_CURRENT.mission_state, less the plan-level states).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub(super) enum Progress {
    #[default]
    NotStarted,
    Active,
    Complete,
}

/// What the current mission item is doing.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
enum Phase {
    /// Not begun: the next pass sets it up.
    #[default]
    Start,
    /// Climbing vertically before the first waypoint (the mission started on the ground).
    ImplicitTakeoff,
    /// Flying the leg to the item's position.
    Travel,
    /// At the item, until the time (s) given.
    Hold(f64),
    /// At a loiter-unlimited item.
    HoldForever,
    /// Descending at a NAV_LAND item.
    Descend,
}

/// What a mission pass reads once, at its start: every item it runs sees the same state,
/// time and limits.
#[derive(Clone, Copy, Debug)]
struct Pass {
    /// The vehicle's state.
    s: QuadState,
    /// Sim time, s.
    now: f64,
    /// Motion limits for legs.
    lim: Limits,
    /// The position controller's period, s (a leg advances by it each pass).
    dt: f64,
    /// NAV_MC_ALT_RAD, m: vertical acceptance.
    acc_alt: f64,
}

/// What running a mission item did this pass.
#[derive(Clone, Copy, Debug)]
enum ItemStep {
    /// Done with (or jumped from): run the next current item in the same pass.
    Next,
    /// This pass's setpoint.
    Setpoint(TrajectorySetpoint),
}

/// A straight line travelled by the setpoint.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct Leg {
    from: Vector3<f64>,
    to: Vector3<f64>,
    /// Cruise speed, m/s (horizontal; vertical limited by MPC_Z_V_AUTO_UP/DN).
    speed: f64,
    /// Distance travelled along the line, m, and the current speed, m/s.
    s: f64,
    v: f64,
    yaw: Option<f64>,
    /// A lower climb-rate limit than MPC_Z_V_AUTO_UP (takeoffs: MPC_TKO_SPEED), m/s.
    climb: Option<f64>,
}

/// Motion limits for legs.
#[derive(Clone, Copy, Debug)]
struct Limits {
    up: f64,
    down: f64,
    acc: f64,
}

impl Leg {
    fn new(from: Vector3<f64>, to: Vector3<f64>, speed: f64, yaw: Option<f64>) -> Self {
        let d = to - from;
        // Face the direction of travel (PX4's MPC_YAW_MODE 0) unless told otherwise.
        let yaw = yaw.or_else(|| (d.xy().norm() > 1.0).then(|| d.y.atan2(d.x)));
        Leg {
            from,
            to,
            speed: speed.max(0.1),
            s: 0.0,
            v: 0.0,
            yaw,
            climb: None,
        }
    }

    /// The same leg climbing no faster than `rate` m/s.
    fn climbing_at(self, rate: f64) -> Self {
        Leg {
            climb: Some(rate),
            ..self
        }
    }

    fn done(&self) -> bool {
        self.s >= (self.to - self.from).norm() - 1e-9
    }

    /// Advances the setpoint by `dt` and returns it.
    fn advance(&mut self, dt: f64, lim: Limits) -> TrajectorySetpoint {
        let d = self.to - self.from;
        let len = d.norm();
        if len < 1e-6 || self.done() {
            self.s = len;
            return TrajectorySetpoint {
                pos: [Some(self.to.x), Some(self.to.y), Some(self.to.z)],
                yaw: self.yaw,
                ..TrajectorySetpoint::default()
            };
        }
        let u = d / len;
        let (h, vz) = (u.xy().norm(), u.z);
        let mut vmax = self.speed;
        if h > 1e-9 {
            vmax = vmax.min(self.speed / h);
        }
        if vz > 1e-9 {
            vmax = vmax.min(self.climb.unwrap_or(lim.up).min(lim.up) / vz);
        } else if vz < -1e-9 {
            vmax = vmax.min(lim.down / -vz);
        }
        let remaining = len - self.s;
        let brake = (2.0 * lim.acc * remaining).sqrt();
        let v_before = self.v;
        self.v = (self.v + lim.acc * dt).min(vmax).min(brake);
        self.s = (self.s + self.v * dt).min(len);
        let p = self.from + u * self.s;
        let v = u * self.v;
        // The setpoint's own acceleration as feed-forward, so the vehicle keeps up with it
        // instead of lagging and then overshooting the cruise speed.
        let a = u * ((self.v - v_before) / dt);
        TrajectorySetpoint {
            pos: [Some(p.x), Some(p.y), Some(p.z)],
            vel: [Some(v.x), Some(v.y), Some(v.z)],
            acc: [Some(a.x), Some(a.y), Some(a.z)],
            yaw: self.yaw,
            yaw_rate: None,
        }
    }
}

/// RTL's stages.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Rtl {
    Climb(Leg),
    Return(Leg),
    Land,
}

/// A DO_ORBIT in progress.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct Orbit {
    centre: Vector3<f64>,
    radius: f64,
    /// Angular rate, rad/s, ENU (positive = counter-clockwise seen from above).
    rate: f64,
    speed: f64,
    angle: f64,
    yaw_mode: u8,
    initial_yaw: f64,
}

/// The navigator's state.
#[derive(Clone, Debug, Default)]
pub(super) struct Nav {
    /// The current mission item.
    pub current: u16,
    pub progress: Progress,
    /// The mission is non-empty and every position in it is inside the geofence.
    pub valid: bool,
    phase: Phase,
    leg: Option<Leg>,
    /// DO_CHANGE_SPEED, m/s (None: MPC_XY_CRUISE).
    cruise: Option<f64>,
    /// Last item reached and how many repeats are left.
    reached: Option<(u16, u8)>,
    /// DO_JUMP repeats left, per item.
    jumps: Vec<(u16, i32)>,
    rtl: Option<Rtl>,
    pub orbit: Option<Orbit>,
    pub reposition: Option<Leg>,
    /// Outside the geofence (the breach action fires once per excursion).
    pub breached: bool,
    /// The home position, ENU m: where the vehicle was at boot, then where it last armed on
    /// the ground (PX4's COM_HOME_EN). RTL returns here; relative altitudes start here.
    pub home: Vector3<f64>,
    /// MISSION_ITEM_REACHED of this navigator pass (PX4 sends the last one of a cycle only).
    pending_reached: Option<u16>,
}

impl Nav {
    /// A navigator with no plan, home at `home` (ENU).
    pub fn at_home(home: Vector3<f64>) -> Self {
        Nav {
            home,
            ..Nav::default()
        }
    }
}

impl Vehicle {
    fn limits(&self) -> Limits {
        Limits {
            up: self.params.get(Param::MpcZVAutoUp),
            down: self.params.get(Param::MpcZVAutoDn),
            acc: self.params.get(Param::MpcAccHor),
        }
    }

    fn cruise(&self) -> f64 {
        self.nav
            .cruise
            .unwrap_or_else(|| self.params.get(Param::MpcXyCruise))
    }

    /// Descent speed at height `z` (m): MPC_Z_V_AUTO_DN above MPC_LAND_ALT1, MPC_LAND_SPEED
    /// below MPC_LAND_ALT2, linear between (PX4's landing slow-down).
    pub(super) fn descent_speed(&self, z: f64) -> f64 {
        let fast = self.params.get(Param::MpcZVAutoDn);
        let slow = self.params.get(Param::MpcLandSpeed);
        let (a1, a2) = (
            self.params.get(Param::MpcLandAlt1),
            self.params.get(Param::MpcLandAlt2),
        );
        if z >= a1 {
            fast
        } else if z <= a2 || a1 <= a2 {
            slow
        } else {
            slow + (fast - slow) * (z - a2) / (a1 - a2)
        }
    }

    /// DO_CHANGE_SPEED (command or mission item): the cruise speed from now on (None:
    /// MPC_XY_CRUISE), also for the leg being flown.
    pub(super) fn change_speed(&mut self, v: Option<f64>) {
        self.nav.cruise = v;
        let speed = self.cruise();
        for leg in [self.nav.leg.as_mut(), self.nav.reposition.as_mut()]
            .into_iter()
            .flatten()
        {
            leg.speed = speed;
        }
    }

    /// An item is reached: MISSION_ITEM_REACHED at the end of this pass (when several items
    /// complete in one pass, PX4 reports the last), then repeated with the next
    /// MISSION_CURRENTs.
    fn reached(&mut self, seq: u16, _out: &mut [Outgoing]) {
        self.nav.pending_reached = Some(seq);
    }

    fn flush_reached(&mut self, out: &mut Vec<Outgoing>) {
        if let Some(seq) = self.nav.pending_reached.take() {
            out.push(Outgoing::all(MavMessage::MISSION_ITEM_REACHED(
                MISSION_ITEM_REACHED_DATA { seq },
            )));
            self.nav.reached = Some((seq, REACHED_REPEATS));
        }
    }

    /// The repeat of the last MISSION_ITEM_REACHED that goes with a MISSION_CURRENT, if due.
    pub(super) fn reached_repeat(&mut self) -> Option<MavMessage> {
        let (seq, n) = self.nav.reached?;
        if n == 0 {
            return None;
        }
        self.nav.reached = Some((seq, n - 1));
        Some(MavMessage::MISSION_ITEM_REACHED(
            MISSION_ITEM_REACHED_DATA { seq },
        ))
    }

    /// MISSION_CURRENT as PX4 fills it: no plan → seq 0, total 65535; an infeasible plan →
    /// seq 65535; mission_mode 1 in AUTO.MISSION, else 2.
    pub(super) fn mission_current(&self) -> MavMessage {
        let n = self.plans.mission.len() as u16;
        let (seq, total, state) = if n == 0 {
            (0, u16::MAX, MissionState::MISSION_STATE_NO_MISSION)
        } else if !self.nav.valid {
            (u16::MAX, n, MissionState::MISSION_STATE_NO_MISSION)
        } else {
            let state = match self.nav.progress {
                Progress::NotStarted => MissionState::MISSION_STATE_NOT_STARTED,
                Progress::Complete => MissionState::MISSION_STATE_COMPLETE,
                Progress::Active if self.mode == Mode::AutoMission => {
                    MissionState::MISSION_STATE_ACTIVE
                }
                Progress::Active => MissionState::MISSION_STATE_PAUSED,
            };
            (self.nav.current.min(n - 1), n, state)
        };
        MavMessage::MISSION_CURRENT(MISSION_CURRENT_DATA {
            seq,
            total,
            mission_state: state,
            mission_mode: if self.mode == Mode::AutoMission { 1 } else { 2 },
            mission_id: 0,
            fence_id: 0,
            rally_points_id: 0,
        })
    }

    /// A new mission was stored: start over at item 0.
    pub(super) fn mission_replaced(&mut self, _out: &mut [Outgoing]) {
        self.nav.current = 0;
        self.nav.progress = if self.mode == Mode::AutoMission {
            Progress::Active
        } else {
            Progress::NotStarted
        };
        self.nav.phase = Phase::Start;
        self.nav.leg = None;
        self.nav.jumps.clear();
    }

    /// Checks the mission against the geofence (PX4's feasibility check): every position in
    /// it must be inside.
    pub(super) fn check_mission(&mut self, out: &mut Vec<Outgoing>) {
        let home = &self.cfg.home;
        let fence = &self.plans.fence;
        let mut bad = None;
        for (i, it) in self.plans.mission.iter().enumerate() {
            let [x, y, _] = it.local(home, 0.0);
            if let (Some(x), Some(y)) = (x, y)
                && !fence.allows(x, y)
            {
                bad = Some(i);
                break;
            }
        }
        self.nav.valid = !self.plans.mission.is_empty() && bad.is_none();
        if let Some(i) = bad {
            out.push(text(
                MavSeverity::MAV_SEVERITY_WARNING,
                &format!("Geofence violation for waypoint {i}"),
            ));
            out.push(text(
                MavSeverity::MAV_SEVERITY_CRITICAL,
                "Mission check failed",
            ));
        }
        if !self.nav.valid && self.mode == Mode::AutoMission {
            self.set_mode(Mode::AutoLoiter, out);
        }
    }

    /// MISSION_SET_CURRENT / DO_SET_MISSION_CURRENT.
    pub(super) fn set_mission_current(&mut self, seq: u16, out: &mut Vec<Outgoing>) -> MavResult {
        if usize::from(seq) >= self.plans.mission.len() {
            out.push(text(
                MavSeverity::MAV_SEVERITY_ERROR,
                "Mission item out of range",
            ));
            return MavResult::MAV_RESULT_DENIED;
        }
        self.nav.current = seq;
        self.nav.phase = Phase::Start;
        self.nav.leg = None;
        if self.nav.progress == Progress::Complete {
            self.nav.progress = Progress::NotStarted;
        }
        out.push(Outgoing::all(self.mission_current()));
        MavResult::MAV_RESULT_ACCEPTED
    }

    /// Entering or leaving a mode: what the navigator must set up or put away.
    pub(super) fn navigator_mode_change(&mut self, from: Mode, to: Mode) {
        if from == to {
            return;
        }
        self.nav.reposition = None;
        self.nav.orbit = None;
        self.nav.rtl = None;
        if to == Mode::AutoMission {
            if self.nav.progress == Progress::Complete {
                self.nav.current = 0;
                self.nav.jumps.clear();
            }
            self.nav.progress = Progress::Active;
            self.nav.phase = Phase::Start;
            self.nav.leg = None;
        }
        if to == Mode::AutoRtl {
            self.nav.rtl = Some(self.rtl_plan());
        }
    }

    /// RTL from where the vehicle is now: back to home (where it armed, not the local origin).
    fn rtl_plan(&self) -> Rtl {
        let p = self.quad.state().p;
        let home = self.nav.home;
        let dist = (p.xy() - home.xy()).norm();
        let ret = self.params.get(Param::RtlReturnAlt);
        let alt = if dist > self.params.get(Param::RtlMinDist) {
            p.z.max(ret)
        } else {
            p.z
        };
        if dist < 1.0 {
            return Rtl::Land;
        }
        let top = Vector3::new(p.x, p.y, alt);
        if alt > p.z + 0.5 {
            Rtl::Climb(Leg::new(p, top, self.cruise(), None))
        } else {
            Rtl::Return(Leg::new(
                p,
                Vector3::new(home.x, home.y, p.z),
                self.cruise(),
                None,
            ))
        }
    }

    /// The setpoint of a descent at the current horizontal position `xy`.
    fn descend(&self, x: f64, y: f64) -> TrajectorySetpoint {
        let z = self.quad.state().p.z;
        TrajectorySetpoint {
            pos: [Some(x), Some(y), None],
            vel: [None, None, Some(-self.descent_speed(z))],
            yaw: self.hold.yaw,
            ..TrajectorySetpoint::default()
        }
    }

    /// RTL's setpoint this pass.
    pub(super) fn rtl_setpoint(&mut self) -> TrajectorySetpoint {
        let dt = self.pc_period;
        let lim = self.limits();
        let rtl = self.nav.rtl.unwrap_or_else(|| self.rtl_plan());
        let (next, sp) = match rtl {
            Rtl::Climb(mut leg) => {
                let sp = leg.advance(dt, lim);
                if leg.done() && (self.quad.state().p.z - leg.to.z).abs() < 0.8 {
                    let home = Vector3::new(self.nav.home.x, self.nav.home.y, leg.to.z);
                    (Rtl::Return(Leg::new(leg.to, home, self.cruise(), None)), sp)
                } else {
                    (Rtl::Climb(leg), sp)
                }
            }
            Rtl::Return(mut leg) => {
                let sp = leg.advance(dt, lim);
                if leg.done() && (self.quad.state().p.xy() - self.nav.home.xy()).norm() < 1.0 {
                    (Rtl::Land, sp)
                } else {
                    (Rtl::Return(leg), sp)
                }
            }
            Rtl::Land => (Rtl::Land, self.descend(self.nav.home.x, self.nav.home.y)),
        };
        self.nav.rtl = Some(next);
        sp
    }

    /// Hold (AUTO_LOITER): the hold point, or the DO_REPOSITION leg toward a new one.
    pub(super) fn loiter_setpoint(&mut self) -> TrajectorySetpoint {
        let lim = self.limits();
        let dt = self.pc_period;
        match self.nav.reposition.as_mut() {
            Some(leg) => {
                let sp = leg.advance(dt, lim);
                if leg.done() {
                    self.hold = TrajectorySetpoint::hold(
                        &leg.to,
                        leg.yaw.unwrap_or_else(|| yaw_enu_of(&self.quad.state().q)),
                    );
                    self.nav.reposition = None;
                }
                sp
            }
            None => self.hold,
        }
    }

    /// DO_REPOSITION: fly to a global position and hold there (PX4: stays in / switches to
    /// Hold). A target outside the geofence is acknowledged and ignored, as on PX4.
    pub(super) fn reposition(
        &mut self,
        target: [Option<f64>; 3],
        speed: f64,
        yaw_ned_deg: f32,
        out: &mut Vec<Outgoing>,
    ) -> MavResult {
        if !self.armed {
            return MavResult::MAV_RESULT_TEMPORARILY_REJECTED;
        }
        let p = self.quad.state().p;
        let to = Vector3::new(
            target[0].unwrap_or(p.x),
            target[1].unwrap_or(p.y),
            target[2].unwrap_or(p.z),
        );
        if !self.fence_allows(&to) {
            out.push(text(
                MavSeverity::MAV_SEVERITY_CRITICAL,
                "Reposition is outside geofence",
            ));
            return MavResult::MAV_RESULT_ACCEPTED;
        }
        let yaw = yaw_ned_deg
            .is_finite()
            .then(|| yaw_enu_from_ned(f64::from(yaw_ned_deg).to_radians()));
        let speed = if speed > 0.0 { speed } else { self.cruise() };
        self.set_mode(Mode::AutoLoiter, out);
        self.nav.reposition = Some(Leg::new(p, to, speed, yaw));
        MavResult::MAV_RESULT_ACCEPTED
    }

    /// DO_ORBIT: circle `centre` (None components: the vehicle's position) at `radius` m
    /// (positive: clockwise) and `speed` m/s.
    pub(super) fn orbit(
        &mut self,
        centre: [Option<f64>; 3],
        radius: f32,
        speed: f32,
        yaw_mode: f32,
        out: &mut Vec<Outgoing>,
    ) -> MavResult {
        let s = *self.quad.state();
        if !self.armed || s.landed {
            return MavResult::MAV_RESULT_TEMPORARILY_REJECTED;
        }
        let r = if radius.is_finite() {
            f64::from(radius)
        } else {
            10.0
        };
        if !(1.0..=self.params.get(Param::McOrbitRadMax)).contains(&r.abs()) {
            return MavResult::MAV_RESULT_DENIED;
        }
        let v = if speed.is_finite() && speed != 0.0 {
            f64::from(speed)
        } else {
            1.0
        };
        let c = Vector3::new(
            centre[0].unwrap_or(s.p.x),
            centre[1].unwrap_or(s.p.y),
            centre[2].unwrap_or(s.p.z),
        );
        let clockwise = (r > 0.0) == (v > 0.0);
        let rate = v.abs() / r.abs() * if clockwise { -1.0 } else { 1.0 };
        let d = s.p - c;
        let angle = if d.xy().norm() > 0.1 {
            d.y.atan2(d.x)
        } else {
            0.0
        };
        self.set_mode(Mode::Orbit, out);
        self.nav.orbit = Some(Orbit {
            centre: c,
            radius: r.abs(),
            rate,
            speed: v.abs(),
            angle,
            yaw_mode: if yaw_mode.is_finite() {
                yaw_mode as u8
            } else {
                0
            },
            initial_yaw: yaw_enu_of(&s.q),
        });
        MavResult::MAV_RESULT_ACCEPTED
    }

    /// The orbit's setpoint this pass.
    pub(super) fn orbit_setpoint(&mut self) -> TrajectorySetpoint {
        let dt = self.pc_period;
        let p = self.quad.state().p;
        let Some(o) = self.nav.orbit.as_mut() else {
            return self.hold;
        };
        o.angle = wrap_pi(o.angle + o.rate * dt);
        let (c, sn) = (o.angle.cos(), o.angle.sin());
        let pos = o.centre + Vector3::new(c, sn, 0.0) * o.radius;
        let tangent = Vector3::new(-sn, c, 0.0) * o.rate.signum();
        let vel = tangent * o.speed;
        let yaw = match o.yaw_mode {
            0 => Some((o.centre.y - p.y).atan2(o.centre.x - p.x)),
            1 => Some(o.initial_yaw),
            3 => Some(tangent.y.atan2(tangent.x)),
            _ => None,
        };
        TrajectorySetpoint {
            pos: [Some(pos.x), Some(pos.y), Some(o.centre.z)],
            vel: [Some(vel.x), Some(vel.y), None],
            acc: [None; 3],
            yaw,
            yaw_rate: None,
        }
    }

    /// Whether `p` (ENU) is inside the stored fence and the GF_MAX_* limits around home.
    pub(super) fn fence_allows(&self, p: &Vector3<f64>) -> bool {
        let hor = self.params.get(Param::GfMaxHorDist);
        let ver = self.params.get(Param::GfMaxVerDist);
        let home = self.nav.home;
        self.plans.fence.allows(p.x, p.y)
            && !(hor > 0.0 && (p.xy() - home.xy()).norm() > hor)
            && !(ver > 0.0 && p.z - home.z > ver)
    }

    /// The geofence monitor (armed and flying): GF_ACTION on the way out, once per excursion.
    pub(super) fn geofence_monitor(&mut self, out: &mut Vec<Outgoing>) {
        let s = *self.quad.state();
        let fenced = !self.plans.fence.is_empty()
            || self.params.get(Param::GfMaxHorDist) > 0.0
            || self.params.get(Param::GfMaxVerDist) > 0.0;
        if !fenced || !self.armed || s.landed {
            self.nav.breached = false;
            return;
        }
        let outside = !self.fence_allows(&s.p);
        if outside && !self.nav.breached {
            let action = self.params.get(Param::GfAction) as i32;
            let what = match action {
                0 => None,
                1 => Some("Geofence breached"),
                3 => Some("Geofence breached: returning"),
                4 => Some("Geofence breached: terminating"),
                5 => Some("Geofence breached: landing"),
                _ => Some("Geofence breached: holding"),
            };
            if let Some(w) = what {
                out.push(text(MavSeverity::MAV_SEVERITY_CRITICAL, w));
            }
            match action {
                0 | 1 => {}
                3 => self.set_mode(Mode::AutoRtl, out),
                4 => self.disarm(out, "Flight termination"),
                5 => self.set_mode(Mode::AutoLand, out),
                _ => self.set_mode(Mode::AutoLoiter, out),
            }
            if action >= 2 && self.armed {
                self.failsafe = true;
                self.stats.failsafes += 1;
                self.pending_heartbeat = true;
            }
        }
        self.nav.breached = outside;
    }

    /// The position of mission item `it` with unset components filled from `p`.
    fn item_target(&self, it: &Item, p: &Vector3<f64>) -> Vector3<f64> {
        let [x, y, z] = it.local(&self.cfg.home, self.nav.home.z);
        Vector3::new(x.unwrap_or(p.x), y.unwrap_or(p.y), z.unwrap_or(p.z))
    }

    fn next_item(&mut self) {
        self.nav.current = self.nav.current.saturating_add(1);
        self.nav.phase = Phase::Start;
        self.nav.leg = None;
    }

    fn mission_done(&mut self, out: &mut Vec<Outgoing>) {
        let n = self.plans.mission.len() as u16;
        self.nav.current = n.saturating_sub(1);
        self.nav.progress = Progress::Complete;
        let p = self.quad.state().p;
        let yaw = yaw_enu_of(&self.quad.state().q);
        self.set_mode(Mode::AutoLoiter, out);
        self.hold = TrajectorySetpoint::hold(&p, yaw);
    }

    /// AUTO.MISSION's setpoint this pass: runs the items (non-NAV ones at once, up to 64 per
    /// pass so a DO_JUMP loop without a NAV item can't hang).
    pub(super) fn mission_setpoint(&mut self, out: &mut Vec<Outgoing>) -> TrajectorySetpoint {
        let sp = self.mission_pass(out);
        self.flush_reached(out);
        sp
    }

    /// One pass of AUTO.MISSION: the items from the current one on, until one gives a
    /// setpoint (at most 64 items).
    fn mission_pass(&mut self, out: &mut Vec<Outgoing>) -> TrajectorySetpoint {
        let pass = Pass {
            s: *self.quad.state(),
            now: self.time(),
            lim: self.limits(),
            dt: self.pc_period,
            acc_alt: self.params.get(Param::NavMcAltRad),
        };
        if self.nav.progress == Progress::Complete {
            // Landed at the end of the mission: stay down until the auto-disarm.
            return self.descend(pass.s.p.x, pass.s.p.y);
        }
        for _ in 0..64 {
            if self.mode != Mode::AutoMission {
                return self.hold;
            }
            let Some(it) = self
                .plans
                .mission
                .get(usize::from(self.nav.current))
                .copied()
            else {
                self.mission_done(out);
                return self.hold;
            };
            if let ItemStep::Setpoint(sp) = self.run_item(&it, &pass, out) {
                return sp;
            }
        }
        self.hold
    }

    /// The current item `it`, this pass: DO_ and CONDITION_ items act at once, NAV items fly.
    fn run_item(&mut self, it: &Item, pass: &Pass, out: &mut Vec<Outgoing>) -> ItemStep {
        let seq = self.nav.current;
        use MavCmd::*;
        match it.command {
            MAV_CMD_DO_CHANGE_SPEED => {
                let v = f64::from(it.params[1]);
                self.change_speed((v.is_finite() && v > 0.0).then_some(v));
                self.finish_item(seq, out)
            }
            MAV_CMD_DO_JUMP => {
                self.jump(it, seq);
                ItemStep::Next
            }
            MAV_CMD_NAV_RETURN_TO_LAUNCH => {
                self.reached(seq, out);
                self.nav.progress = Progress::Complete;
                self.set_mode(Mode::AutoRtl, out);
                ItemStep::Setpoint(self.rtl_setpoint())
            }
            MAV_CMD_NAV_WAYPOINT
            | MAV_CMD_NAV_LOITER_TIME
            | MAV_CMD_NAV_LOITER_UNLIM
            | MAV_CMD_NAV_TAKEOFF
            | MAV_CMD_NAV_LAND
            | MAV_CMD_NAV_DELAY => self.fly_item(it, seq, pass, out),
            // DO_ and CONDITION_ items the simulator has nothing to do for.
            _ => self.finish_item(seq, out),
        }
    }

    /// Item `seq` is done: report it reached and go on to the next within this pass.
    fn finish_item(&mut self, seq: u16, out: &mut [Outgoing]) -> ItemStep {
        self.reached(seq, out);
        self.next_item();
        ItemStep::Next
    }

    /// DO_JUMP at `seq`: to item param1, param2 times (negative: for ever), then on.
    fn jump(&mut self, it: &Item, seq: u16) {
        let target = it.params[0] as i64;
        let repeat = it.params[1] as i32;
        let k = match self.nav.jumps.iter().position(|j| j.0 == seq) {
            Some(k) => k,
            None => {
                self.nav.jumps.push((seq, repeat));
                self.nav.jumps.len() - 1
            }
        };
        let valid = target >= 0 && (target as usize) < self.plans.mission.len();
        let left = &mut self.nav.jumps[k].1;
        if valid && (*left > 0 || repeat < 0) {
            *left -= 1;
            self.nav.current = target as u16;
            self.nav.phase = Phase::Start;
            self.nav.leg = None;
        } else {
            self.next_item();
        }
    }

    /// The NAV item `it` (number `seq`): set up on the first pass, then follow its leg (or
    /// wait, for a delay) and move to the item's next phase when it gets there.
    fn fly_item(&mut self, it: &Item, seq: u16, pass: &Pass, out: &mut [Outgoing]) -> ItemStep {
        if self.nav.phase == Phase::Start {
            self.start_item(it, pass);
        }
        let Some(mut leg) = self.nav.leg else {
            // Holding (delay) with no leg.
            if let Phase::Hold(until) = self.nav.phase
                && pass.now >= until
            {
                return self.finish_item(seq, out);
            }
            return ItemStep::Setpoint(self.hold);
        };
        let sp = leg.advance(pass.dt, pass.lim);
        self.nav.leg = Some(leg);
        let dz = (pass.s.p.z - leg.to.z).abs();
        match self.nav.phase {
            Phase::ImplicitTakeoff if leg.done() && dz < pass.acc_alt => {
                self.nav.phase = Phase::Start;
                self.nav.leg = None;
            }
            Phase::Travel if self.arrived(it, &leg, pass) => {
                return self.arrive(it, seq, sp, pass.now, out);
            }
            Phase::Hold(until) if pass.now >= until => return self.finish_item(seq, out),
            Phase::Descend => {
                if pass.s.landed {
                    self.reached(seq, out);
                    self.nav.progress = Progress::Complete;
                    self.nav.current = seq;
                }
                return ItemStep::Setpoint(self.descend(leg.to.x, leg.to.y));
            }
            _ => {}
        }
        ItemStep::Setpoint(sp)
    }

    /// The first pass of the NAV item `it`: its leg (or its hold, for a delay) and phase.
    fn start_item(&mut self, it: &Item, pass: &Pass) {
        use MavCmd::*;
        let s = &pass.s;
        let target = self.item_target(it, &s.p);
        match it.command {
            MAV_CMD_NAV_TAKEOFF => {
                let z = if f64::from(it.z).is_finite() {
                    target.z
                } else {
                    self.params.get(Param::MisTakeoffAlt)
                };
                self.nav.leg = Some(self.climb(&s.p, z));
                self.nav.phase = Phase::Travel;
            }
            MAV_CMD_NAV_DELAY => {
                let d = f64::from(it.params[0]);
                self.hold = TrajectorySetpoint::hold(&s.p, yaw_enu_of(&s.q));
                self.nav.phase = Phase::Hold(pass.now + if d > 0.0 { d } else { 0.0 });
            }
            _ if s.landed => {
                // Mission started on the ground: climb first (PX4 takes off to the
                // first waypoint's altitude, at least MIS_TAKEOFF_ALT).
                let z = target.z.max(self.params.get(Param::MisTakeoffAlt));
                self.nav.leg = Some(self.climb(&s.p, z));
                self.nav.phase = Phase::ImplicitTakeoff;
            }
            MAV_CMD_NAV_LAND => {
                let to = Vector3::new(target.x, target.y, s.p.z);
                self.nav.leg = Some(Leg::new(s.p, to, self.cruise(), None));
                self.nav.phase = Phase::Travel;
            }
            _ => {
                let yaw = f64::from(it.params[3]);
                let yaw = yaw.is_finite().then(|| yaw_enu_from_ned(yaw.to_radians()));
                self.nav.leg = Some(Leg::new(s.p, target, self.cruise(), yaw));
                self.nav.phase = Phase::Travel;
            }
        }
    }

    /// A vertical climb from `p` to height `z` at MPC_TKO_SPEED.
    fn climb(&self, p: &Vector3<f64>, z: f64) -> Leg {
        let to = Vector3::new(p.x, p.y, z);
        let v = self.params.get(Param::MpcTkoSpeed);
        Leg::new(*p, to, self.cruise(), None).climbing_at(v)
    }

    /// Whether the vehicle is at the end of `leg` flying item `it`: the setpoint there, within
    /// NAV_MC_ALT_RAD vertically and (but for a takeoff) the acceptance radius horizontally.
    fn arrived(&self, it: &Item, leg: &Leg, pass: &Pass) -> bool {
        use MavCmd::*;
        let radius = match it.command {
            MAV_CMD_NAV_WAYPOINT if it.params[1] > 0.0 => f64::from(it.params[1]),
            _ => self.params.get(Param::NavAccRad),
        };
        let dz = (pass.s.p.z - leg.to.z).abs();
        let dxy = (pass.s.p.xy() - leg.to.xy()).norm();
        leg.done() && dz < pass.acc_alt && (it.command == MAV_CMD_NAV_TAKEOFF || dxy < radius)
    }

    /// At item `it`'s position at time `now`: descend (land), loiter, hold for its time (all
    /// with the leg's setpoint `sp` this pass), or go on.
    fn arrive(
        &mut self,
        it: &Item,
        seq: u16,
        sp: TrajectorySetpoint,
        now: f64,
        out: &mut [Outgoing],
    ) -> ItemStep {
        use MavCmd::*;
        match it.command {
            MAV_CMD_NAV_LAND => self.nav.phase = Phase::Descend,
            MAV_CMD_NAV_LOITER_UNLIM => {
                self.reached(seq, out);
                self.nav.phase = Phase::HoldForever;
            }
            MAV_CMD_NAV_WAYPOINT | MAV_CMD_NAV_LOITER_TIME if it.params[0] > 0.0 => {
                self.nav.phase = Phase::Hold(now + f64::from(it.params[0]));
            }
            _ => return self.finish_item(seq, out),
        }
        ItemStep::Setpoint(sp)
    }
}
