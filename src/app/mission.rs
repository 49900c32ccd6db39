//! Mission references: a smooth climb from where the vehicle stands to the trajectory's start
//! (matching its position, velocity and acceleration there, so tracking starts without a
//! step), followed by the trajectory. ENU, m, s.

use anyhow::{Context, Result, bail};

use crate::control::{Circle, Figure8, Hover, PaperTrajectory, RefSample, Reference, Vec3};

use super::config::{Config, Geofence, MissionConfig};
use super::trajectory::TrajectorySpec;

/// One axis of a quintic (minimum-jerk family) transfer over `[t0, t1]`: the unique
/// 5th-order polynomial meeting position, velocity and acceleration at both ends; constant
/// (at its start state) before `t0`, and extrapolating nothing after `t1` (holds the end).
#[derive(Clone, Copy, Debug)]
struct AxisQuintic {
    t0: f64,
    t1: f64,
    c: [f64; 6],
}

impl AxisQuintic {
    fn new(t0: f64, t1: f64, s0: (f64, f64, f64), s1: (f64, f64, f64)) -> Self {
        let t = t1 - t0;
        let (x0, v0, a0) = s0;
        let (x1, v1, a1) = s1;
        let (t2, t3, t4, t5) = (t * t, t * t * t, t.powi(4), t.powi(5));
        let c3 =
            (20.0 * (x1 - x0) - (8.0 * v1 + 12.0 * v0) * t - (3.0 * a0 - a1) * t2) / (2.0 * t3);
        let c4 = (30.0 * (x0 - x1) + (14.0 * v1 + 16.0 * v0) * t + (3.0 * a0 - 2.0 * a1) * t2)
            / (2.0 * t4);
        let c5 = (12.0 * (x1 - x0) - 6.0 * (v1 + v0) * t - (a0 - a1) * t2) / (2.0 * t5);
        AxisQuintic {
            t0,
            t1,
            c: [x0, v0, a0 / 2.0, c3, c4, c5],
        }
    }

    fn eval(&self, t: f64) -> (f64, f64, f64) {
        let c = &self.c;
        if t <= self.t0 {
            // Before the start: the start state, moving with v0 (0 for every use here).
            return (c[0], c[1], 2.0 * c[2]);
        }
        let t = t.min(self.t1) - self.t0;
        let p = c[0] + t * (c[1] + t * (c[2] + t * (c[3] + t * (c[4] + t * c[5]))));
        let v = c[1] + t * (2.0 * c[2] + t * (3.0 * c[3] + t * (4.0 * c[4] + t * 5.0 * c[5])));
        let a = 2.0 * c[2] + t * (6.0 * c[3] + t * (12.0 * c[4] + t * 20.0 * c[5]));
        (p, v, a)
    }
}

/// A 3-axis quintic transfer, used for the climb from the ground into the trajectory (which
/// may start moving: the paper's starts at 3.14 m/s north) and for the stop at its end.
#[derive(Clone, Debug)]
pub struct Entry {
    axes: [AxisQuintic; 3],
    t_end: f64,
    yaw: f64,
}

impl Entry {
    /// Climb from rest at `p0` to the state of `end` in `duration` s: z over the whole
    /// climb; x and y over its last 60 % (a run-up), so the vehicle first rises, then
    /// accelerates into the trajectory without a velocity step.
    pub fn new(p0: Vec3, end: &RefSample, duration: f64, yaw: f64) -> Result<Self> {
        if !(duration.is_finite() && duration > 0.0) {
            bail!("climb duration must be > 0");
        }
        let half = 0.4 * duration;
        let ax = |i: usize, t0: f64| {
            AxisQuintic::new(
                t0,
                duration,
                (p0[i], 0.0, 0.0),
                (end.p[i], end.v[i], end.a[i]),
            )
        };
        Ok(Entry {
            axes: [ax(0, half), ax(1, half), ax(2, 0.0)],
            t_end: duration,
            yaw,
        })
    }

    /// Stop from the state of `start` to rest in `duration` s, at the point a constant
    /// deceleration would reach (`p + v·T/2`).
    pub fn stop(start: &RefSample, duration: f64, yaw: f64) -> Result<Self> {
        if !(duration.is_finite() && duration > 0.0) {
            bail!("stop duration must be > 0");
        }
        let ax = |i: usize| {
            AxisQuintic::new(
                0.0,
                duration,
                (start.p[i], start.v[i], start.a[i]),
                (start.p[i] + start.v[i] * duration / 2.0, 0.0, 0.0),
            )
        };
        Ok(Entry {
            axes: [ax(0), ax(1), ax(2)],
            t_end: duration,
            yaw,
        })
    }

    /// From rest at `p0` to the state of `end` in `duration` s, every axis over the whole of it
    /// (the rejoin after a gap: the vehicle holds, the plan is moving).
    pub fn transfer(p0: Vec3, end: &RefSample, duration: f64, yaw: f64) -> Result<Self> {
        if !(duration.is_finite() && duration > 0.0) {
            bail!("rejoin duration must be > 0");
        }
        let ax = |i: usize| {
            AxisQuintic::new(
                0.0,
                duration,
                (p0[i], 0.0, 0.0),
                (end.p[i], end.v[i], end.a[i]),
            )
        };
        Ok(Entry {
            axes: [ax(0), ax(1), ax(2)],
            t_end: duration,
            yaw,
        })
    }
}

impl Reference for Entry {
    fn sample(&self, t: f64) -> RefSample {
        let t = t.clamp(0.0, self.t_end);
        let mut s = RefSample {
            yaw: self.yaw,
            ..Default::default()
        };
        for (i, a) in self.axes.iter().enumerate() {
            let (p, v, acc) = a.eval(t);
            s.p[i] = p;
            s.v[i] = v;
            s.a[i] = acc;
        }
        s
    }
    fn duration(&self) -> Option<f64> {
        Some(self.t_end)
    }
}

/// The trajectory part, relative to the local origin (ENU), and its length (s).
pub struct Trajectory {
    /// The reference.
    pub reference: Box<dyn Reference + Send + Sync>,
    /// How long it is flown (s).
    pub duration: f64,
    /// Name for logs.
    pub name: String,
}

/// Build the trajectory `spec` with the parameters of `m`. `start` is where the vehicle is
/// (ENU) — `hover`, `circle` and `figure8` are flown about it.
pub fn trajectory(spec: &TrajectorySpec, m: &MissionConfig, start: Vec3, yaw: f64) -> Trajectory {
    let alt = m.altitude;
    let (reference, natural): (Box<dyn Reference + Send + Sync>, Option<f64>) = match spec {
        TrajectorySpec::Paper => (Box::new(PaperTrajectory { altitude: alt }), None),
        TrajectorySpec::Hover => (
            Box::new(Hover {
                p: Vec3::new(start.x, start.y, alt),
                yaw,
            }),
            None,
        ),
        TrajectorySpec::Circle => (
            Box::new(Circle {
                centre: Vec3::new(start.x, start.y, alt),
                radius: m.circle_radius,
                period: m.circle_period,
                phase: 0.0,
                yaw,
            }),
            None,
        ),
        TrajectorySpec::Figure8 => (
            Box::new(Figure8 {
                centre: Vec3::new(start.x, start.y, alt),
                ax: m.figure8_ax,
                ay: m.figure8_ay,
                period: m.figure8_period,
                yaw,
            }),
            None,
        ),
        TrajectorySpec::Waypoints { waypoints, .. } => {
            let d = waypoints.duration();
            (Box::new(waypoints.clone()), d)
        }
    };
    let duration = m.duration_s.or(natural).unwrap_or(20.0);
    Trajectory {
        reference,
        duration,
        name: m.trajectory.clone(),
    }
}

/// Check the plan against the geofence before anything is sent, as far as it does not depend on
/// the take-off point: every point of an absolute trajectory (paper, waypoints) and its end
/// stop; for one flown about the take-off point, its altitude and whether its extent fits in
/// the fence at all. (The whole plan, climb included, is checked again once the start is
/// known: [`FlyPlan::first_breach`].)
pub fn check_plan_geofence(
    spec: &TrajectorySpec,
    m: &MissionConfig,
    fence: &Geofence,
    limits: crate::control::AllocationLimits,
) -> Result<()> {
    if !fence.enabled {
        return Ok(());
    }
    let width = |i: usize| fence.max[i] - fence.min[i];
    let (ex, ey) = match spec {
        TrajectorySpec::Circle => (m.circle_radius, m.circle_radius),
        TrajectorySpec::Figure8 => (m.figure8_ax, m.figure8_ay),
        _ => (0.0, 0.0),
    };
    if spec.is_relative() {
        if !(m.altitude >= fence.min[2] && m.altitude <= fence.max[2]) {
            bail!(
                "mission.altitude = {} m is outside the geofence (z in [{}, {}] m)",
                m.altitude,
                fence.min[2],
                fence.max[2]
            );
        }
        if 2.0 * ex > width(0) || 2.0 * ey > width(1) {
            bail!(
                "the {} trajectory ({:.1} × {:.1} m) does not fit in the geofence ({:.1} × {:.1} m)",
                m.trajectory,
                2.0 * ex,
                2.0 * ey,
                width(0),
                width(1)
            );
        }
        return Ok(());
    }
    let plan = FlyPlan::new(m, spec, Vec3::zeros(), 0.0, limits, limits.max_thrust_n)?;
    if let Some((t, p)) = plan.first_breach(fence, plan.climb_s) {
        bail!(
            "the {} trajectory leaves the geofence at ENU ({:.2}, {:.2}, {:.2}) m, {:.1} s into it",
            m.trajectory,
            p[0],
            p[1],
            p[2],
            t - plan.climb_s
        );
    }
    Ok(())
}

/// The checked config's plan against its geofence: [`check_plan_geofence`] on the configured
/// trajectory and the vehicle's limits. Run before anything is sent (`cli::FlyArgs::config`,
/// and again by every run, `run::run_on_with`): the plan is built from a checked config, the
/// config knows nothing of plans.
pub fn check_config_plan(cfg: &Config) -> Result<()> {
    let v = &cfg.vehicle;
    let full_scale_n = super::config::max_thrust_from_hover(v, v.hover_thrust);
    let limits = super::config::limits(v, full_scale_n).context("config `vehicle`")?;
    check_plan_geofence(&cfg.trajectory, &cfg.mission, &cfg.geofence, limits)
}

/// Everything the control loop needs to fly: climb, trajectory, end hover, heading, limits.
pub struct FlyPlan {
    /// Climb from the take-off point to the trajectory's start.
    pub entry: Entry,
    /// The trajectory.
    pub traj: Trajectory,
    /// Climb length (s).
    pub climb_s: f64,
    /// End: stop smoothly and hover (s).
    pub hold_s: f64,
    /// The smooth stop at the trajectory's end.
    pub stop: Option<Entry>,
    /// Heading (rad, ENU).
    pub yaw: f64,
    /// Allocation limits (tilt, thrust).
    pub limits: crate::control::AllocationLimits,
    /// Full-scale collective thrust (N): normalized thrust = thrust / this.
    pub full_scale_n: f64,
}

impl FlyPlan {
    /// Build from the mission config, its parsed trajectory, the take-off point and heading, the
    /// allocation limits and the full-scale thrust (N).
    pub fn new(
        m: &MissionConfig,
        spec: &TrajectorySpec,
        start: Vec3,
        yaw: f64,
        limits: crate::control::AllocationLimits,
        full_scale_n: f64,
    ) -> Result<Self> {
        let traj = trajectory(spec, m, start, yaw);
        let mut first = traj.reference.sample(0.0);
        first.yaw = yaw;
        let entry = Entry::new(start, &first, m.climb_s, yaw)?;
        let mut last = traj.reference.sample(traj.duration);
        last.yaw = yaw;
        let stop = if m.hold_s > 0.0 {
            Some(Entry::stop(&last, m.hold_s, yaw)?)
        } else {
            None
        };
        Ok(FlyPlan {
            entry,
            stop,
            traj,
            climb_s: m.climb_s,
            hold_s: m.hold_s.max(0.0),
            yaw,
            limits,
            full_scale_n,
        })
    }

    /// Climb + trajectory + end hover (s).
    pub fn end_time(&self) -> f64 {
        self.climb_s + self.traj.duration + self.hold_s
    }

    /// The first sample of the plan from mission time `from` on (every 50 ms, and the end) that
    /// lies outside `fence`: (mission time s, ENU position m).
    pub fn first_breach(&self, fence: &Geofence, from: f64) -> Option<(f64, [f64; 3])> {
        let end = self.end_time();
        let n = ((end - from) / 0.05).ceil().max(0.0) as usize;
        (0..=n)
            .map(|k| (from + k as f64 * 0.05).min(end))
            .map(|t| {
                let p = self.sample(t).1.p;
                (t, [p.x, p.y, p.z])
            })
            .find(|(_, p)| !fence.contains(p))
    }

    /// Phase and reference at mission time `t` (s since the climb started).
    pub fn sample(&self, t: f64) -> (crate::offline::flightlog::Phase, RefSample) {
        use crate::offline::flightlog::Phase;
        let (phase, mut r) = if t < self.climb_s {
            (Phase::Climb, self.entry.sample(t))
        } else if t < self.climb_s + self.traj.duration {
            (Phase::Track, self.traj.reference.sample(t - self.climb_s))
        } else {
            let t_hold = t - self.climb_s - self.traj.duration;
            let r = match &self.stop {
                Some(stop) => stop.sample(t_hold),
                None => {
                    let end = self.traj.reference.sample(self.traj.duration);
                    RefSample {
                        v: Vec3::zeros(),
                        a: Vec3::zeros(),
                        ..end
                    }
                }
            };
            (Phase::Hold, r)
        };
        r.yaw = self.yaw;
        (phase, r)
    }
}

/// One stretch of the plan flown without a gap: the first from the take-off (the plan from its
/// start), each later one after a telemetry gap from where the vehicle holds — a quintic
/// [`Entry::transfer`] onto the plan at `from_t + rejoin_s`, then the plan from there. The plan's
/// clock stands still during the gap: nothing of the trajectory is skipped but the stretch the
/// transfer replaces.
pub struct Leg {
    /// The plan.
    pub plan: std::sync::Arc<FlyPlan>,
    /// Plan time (s) at which this leg starts.
    pub from_t: f64,
    /// The rejoin transfer (none for the first leg) and its length (s).
    pub rejoin: Option<(Entry, f64)>,
    /// Start the leg's clock only once the vehicle reports the offboard mode (a resumed leg is
    /// streamed while the autopilot still holds, before OFFBOARD is re-entered).
    pub wait_offboard: bool,
    /// 0 for the first leg, n for the n-th resume.
    pub resume: u32,
}

impl Leg {
    /// The plan from its start.
    pub fn first(plan: std::sync::Arc<FlyPlan>) -> Self {
        Leg {
            plan,
            from_t: 0.0,
            rejoin: None,
            wait_offboard: false,
            resume: 0,
        }
    }

    /// Resume number `resume` of `plan`, stopped at plan time `from_t`, from rest at `p0`: a
    /// transfer of `rejoin_s` onto the plan at `from_t + rejoin_s` (clamped to its end).
    pub fn rejoin(
        plan: std::sync::Arc<FlyPlan>,
        from_t: f64,
        p0: Vec3,
        rejoin_s: f64,
        resume: u32,
    ) -> Result<Self> {
        let join_t = (from_t + rejoin_s).min(plan.end_time());
        let len = (join_t - from_t).max(0.5);
        let (_, target) = plan.sample(join_t);
        let entry = Entry::transfer(p0, &target, len, plan.yaw)?;
        Ok(Leg {
            plan,
            from_t: join_t - len,
            rejoin: Some((entry, len)),
            wait_offboard: true,
            resume,
        })
    }

    /// Phase and reference `tau` s into the leg, and the plan time then.
    pub fn sample(&self, tau: f64) -> (crate::offline::flightlog::Phase, RefSample, f64) {
        let t = self.from_t + tau;
        if let Some((entry, len)) = &self.rejoin
            && tau < *len
        {
            return (
                crate::offline::flightlog::Phase::Rejoin,
                entry.sample(tau),
                t,
            );
        }
        let (phase, r) = self.plan.sample(t);
        (phase, r, t)
    }

    /// Flown to the plan's end `tau` s into the leg.
    pub fn done(&self, tau: f64) -> bool {
        self.from_t + tau >= self.plan.end_time()
    }

    /// The first point of the leg (every 50 ms) outside `fence`: (s into the leg, ENU m).
    pub fn first_breach(&self, fence: &Geofence) -> Option<(f64, [f64; 3])> {
        let len = self.plan.end_time() - self.from_t;
        let n = (len / 0.05).ceil().max(0.0) as usize;
        (0..=n)
            .map(|k| (k as f64 * 0.05).min(len))
            .map(|tau| {
                let p = self.sample(tau).1.p;
                (tau, [p.x, p.y, p.z])
            })
            .find(|(_, p)| !fence.contains(p))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_rejoin_leg_meets_the_plan_smoothly() {
        let m = MissionConfig {
            trajectory: "circle".into(),
            duration_s: Some(20.0),
            ..MissionConfig::default()
        };
        let limits = crate::control::AllocationLimits {
            mass: 2.0,
            gravity: 9.8,
            max_tilt_rad: 0.7,
            min_thrust_n: 0.0,
            max_thrust_n: 39.2,
        };
        let plan = std::sync::Arc::new(
            FlyPlan::new(
                &m,
                &TrajectorySpec::Circle,
                Vec3::zeros(),
                0.0,
                limits,
                39.2,
            )
            .unwrap(),
        );
        // Stopped 5 s into the circle; the vehicle held 0.8 m off the plan.
        let stop_t = plan.climb_s + 5.0;
        let p0 = plan.sample(stop_t).1.p + Vec3::new(0.8, 0.0, 0.0);
        let leg = Leg::rejoin(plan.clone(), stop_t, p0, 3.0, 1).unwrap();
        let (ph, r0, t0) = leg.sample(0.0);
        assert_eq!(ph, crate::offline::flightlog::Phase::Rejoin);
        assert!((r0.p - p0).norm() < 1e-12 && r0.v.norm() < 1e-12 && r0.a.norm() < 1e-12);
        assert!((t0 - stop_t).abs() < 1e-12, "the plan's clock stood still");
        // Continuous in p, v, a where the transfer hands over to the plan.
        let (_, a, _) = leg.sample(3.0 - 1e-9);
        let (ph1, b, t1) = leg.sample(3.0);
        assert_eq!(ph1, crate::offline::flightlog::Phase::Track);
        assert!((t1 - (stop_t + 3.0)).abs() < 1e-12);
        assert!(
            (a.p - b.p).norm() < 1e-6 && (a.v - b.v).norm() < 1e-6 && (a.a - b.a).norm() < 1e-5
        );
        // A modest transfer: no acceleration beyond what the plan itself asks plus a little.
        for k in 0..=30 {
            assert!(leg.sample(k as f64 * 0.1).1.a.norm() < 4.0);
        }
        assert!(!leg.done(0.0) && leg.done(plan.end_time() - stop_t));
        assert!(leg.first_breach(&Geofence::default()).is_none());
        // Near the end: the transfer is clamped to the plan's end.
        let late = Leg::rejoin(plan.clone(), plan.end_time() - 1.0, p0, 3.0, 2).unwrap();
        assert!(late.done(late.rejoin.as_ref().unwrap().1));
    }

    #[test]
    fn entry_meets_both_ends() {
        let traj = PaperTrajectory { altitude: 9.0 };
        let end = traj.sample(0.0);
        let e = Entry::new(Vec3::zeros(), &end, 8.0, 0.0).unwrap();
        let s0 = e.sample(0.0);
        assert!(s0.p.norm() < 1e-12 && s0.v.norm() < 1e-12 && s0.a.norm() < 1e-12);
        let s1 = e.sample(8.0);
        assert!((s1.p - end.p).norm() < 1e-9);
        assert!((s1.v - end.v).norm() < 1e-9);
        assert!((s1.a - end.a).norm() < 1e-9);
        // smooth in between: no wild excursion; rises first, runs up in the second half
        for k in 0..=80 {
            let s = e.sample(k as f64 * 0.1);
            assert!(s.p.z >= -1e-9 && s.p.z <= 9.0 + 1e-9);
            assert!(s.a.norm() < 3.0, "a = {}", s.a.norm());
            assert!(s.p.y.abs() < 3.5, "y = {}", s.p.y);
            if k <= 32 {
                assert!(s.p.xy().norm() < 1e-12);
            }
        }
        // and the stop comes to rest at p + v T/2
        let st = Entry::stop(&end, 2.0, 0.0).unwrap();
        let s2 = st.sample(2.0);
        assert!(s2.v.norm() < 1e-9 && s2.a.norm() < 1e-9);
        assert!((s2.p - (end.p + end.v)).norm() < 1e-9);
        assert!((st.sample(0.0).v - end.v).norm() < 1e-12);
    }

    #[test]
    fn a_plan_that_leaves_the_geofence_is_refused_before_anything_is_sent() {
        let check = |c: super::super::RawConfig| {
            let cfg = Config::try_from(c).expect("the config itself is fine");
            check_config_plan(&cfg).map_err(|e| format!("{e:#}"))
        };
        assert_eq!(check(super::super::RawConfig::default()), Ok(()));
        let mut c = super::super::RawConfig::default();
        c.geofence.max[2] = 5.0; // the paper's trajectory flies at 9 m
        assert!(check(c).unwrap_err().contains("leaves the geofence"));
        let mut c = super::super::RawConfig::default();
        c.mission.trajectory = "hover".into();
        c.mission.altitude = 50.0;
        assert!(check(c).unwrap_err().contains("geofence"));
        let mut c = super::super::RawConfig::default();
        c.mission.trajectory = "circle".into();
        c.mission.circle_radius = 50.0;
        assert!(check(c).unwrap_err().contains("does not fit"));
    }
}
