//! Mission references: a smooth climb from where the vehicle stands to the trajectory's start
//! (matching its position, velocity and acceleration there, so tracking starts without a
//! step), followed by the trajectory. ENU, m, s.

use std::path::Path;

use anyhow::{Context, Result, bail};

use crate::control::{
    Circle, Figure8, Hover, PaperTrajectory, RefSample, Reference, Vec3, Waypoints,
};

use super::config::MissionConfig;

/// Quintic (minimum-jerk family) entry from rest at `p0` to the state `(p1, v1, a1)` in `T`
/// seconds, per axis: the unique 5th-order polynomial meeting position, velocity and
/// acceleration at both ends. With `v1 = a1 = 0` this is the classic min-jerk climb.
#[derive(Clone, Debug)]
pub struct Entry {
    c: [[f64; 6]; 3],
    t_end: f64,
    yaw: f64,
}

impl Entry {
    /// Build; `duration` > 0.
    pub fn new(p0: Vec3, end: &RefSample, duration: f64, yaw: f64) -> Result<Self> {
        if !(duration.is_finite() && duration > 0.0) {
            bail!("climb duration must be > 0");
        }
        let t = duration;
        let mut c = [[0.0; 6]; 3];
        for i in 0..3 {
            let (x0, v0, a0) = (p0[i], 0.0, 0.0);
            let (x1, v1, a1) = (end.p[i], end.v[i], end.a[i]);
            let (t2, t3, t4, t5) = (t * t, t * t * t, t.powi(4), t.powi(5));
            let c0 = x0;
            let c1 = v0;
            let c2 = a0 / 2.0;
            let c3 =
                (20.0 * (x1 - x0) - (8.0 * v1 + 12.0 * v0) * t - (3.0 * a0 - a1) * t2) / (2.0 * t3);
            let c4 = (30.0 * (x0 - x1) + (14.0 * v1 + 16.0 * v0) * t + (3.0 * a0 - 2.0 * a1) * t2)
                / (2.0 * t4);
            let c5 = (12.0 * (x1 - x0) - 6.0 * (v1 + v0) * t - (a0 - a1) * t2) / (2.0 * t5);
            c[i] = [c0, c1, c2, c3, c4, c5];
        }
        Ok(Entry {
            c,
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
        for i in 0..3 {
            let c = &self.c[i];
            s.p[i] = c[0] + t * (c[1] + t * (c[2] + t * (c[3] + t * (c[4] + t * c[5]))));
            s.v[i] = c[1] + t * (2.0 * c[2] + t * (3.0 * c[3] + t * (4.0 * c[4] + t * 5.0 * c[5])));
            s.a[i] = 2.0 * c[2] + t * (6.0 * c[3] + t * (12.0 * c[4] + t * 20.0 * c[5]));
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

/// Build the trajectory named in `m` (`paper`, `hover`, `circle`, `figure8` or a file).
/// `start` is where the vehicle is (ENU) — `hover` holds above it.
pub fn trajectory(m: &MissionConfig, start: Vec3, yaw: f64) -> Result<Trajectory> {
    let alt = m.altitude;
    let (reference, natural): (Box<dyn Reference + Send + Sync>, Option<f64>) =
        match m.trajectory.as_str() {
            "paper" => (Box::new(PaperTrajectory { altitude: alt }), None),
            "hover" => (
                Box::new(Hover {
                    p: Vec3::new(start.x, start.y, alt),
                    yaw,
                }),
                None,
            ),
            "circle" => (
                Box::new(Circle {
                    centre: Vec3::new(start.x, start.y, alt),
                    radius: m.circle_radius,
                    period: m.circle_period,
                    phase: 0.0,
                    yaw,
                }),
                None,
            ),
            "figure8" => (
                Box::new(Figure8 {
                    centre: Vec3::new(start.x, start.y, alt),
                    ax: m.figure8_ax,
                    ay: m.figure8_ay,
                    period: m.figure8_period,
                    yaw,
                }),
                None,
            ),
            file => {
                let w = waypoints_file(Path::new(file), m.waypoint_speed, yaw)?;
                let d = w.duration();
                (Box::new(w), d)
            }
        };
    let duration = m.duration_s.or(natural).unwrap_or(20.0);
    Ok(Trajectory {
        reference,
        duration,
        name: m.trajectory.clone(),
    })
}

/// Waypoints from a file: CSV lines `x,y,z` or `x,y,z,t` (ENU m; `t` = arrival time s,
/// increasing; `#` comments and a header line allowed), or TOML
/// `points = [[x,y,z], …]` with optional `times = [t, …]` / `speed = m/s`.
pub fn waypoints_file(path: &Path, speed: f64, yaw: f64) -> Result<Waypoints> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let is_toml = path.extension().is_some_and(|e| e == "toml");
    let (points, times, speed) = if is_toml {
        #[derive(serde::Deserialize)]
        #[serde(deny_unknown_fields)]
        struct W {
            points: Vec<[f64; 3]>,
            times: Option<Vec<f64>>,
            speed: Option<f64>,
        }
        let w: W = toml::from_str(&text).with_context(|| format!("parsing {}", path.display()))?;
        (
            w.points
                .iter()
                .map(|p| Vec3::new(p[0], p[1], p[2]))
                .collect::<Vec<_>>(),
            w.times,
            w.speed.unwrap_or(speed),
        )
    } else {
        let mut pts = Vec::new();
        let mut ts = Vec::new();
        for (i, line) in text.lines().enumerate() {
            let line = line.trim();
            if line.is_empty() || line.starts_with('#') {
                continue;
            }
            let cells: Vec<&str> = line.split(',').map(str::trim).collect();
            let nums: Result<Vec<f64>, _> = cells.iter().map(|c| c.parse::<f64>()).collect();
            let Ok(nums) = nums else {
                if i == 0 {
                    continue; // header
                }
                bail!("{} line {}: not numbers", path.display(), i + 1);
            };
            match nums.len() {
                3 => pts.push(Vec3::new(nums[0], nums[1], nums[2])),
                4 => {
                    pts.push(Vec3::new(nums[0], nums[1], nums[2]));
                    ts.push(nums[3]);
                }
                n => bail!("{} line {}: {n} values, want 3 or 4", path.display(), i + 1),
            }
        }
        let times = if ts.is_empty() { None } else { Some(ts) };
        (pts, times, speed)
    };
    if points.len() < 2 {
        bail!("{}: need at least 2 waypoints", path.display());
    }
    let w = match times {
        Some(t) => {
            if t.len() != points.len() {
                bail!("{}: every waypoint needs a time", path.display());
            }
            let d: Vec<f64> = t.windows(2).map(|w| w[1] - w[0]).collect();
            Waypoints::new(&points, &d, yaw)
        }
        None => Waypoints::with_speed(&points, speed, yaw),
    };
    w.map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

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
        // smooth in between: no wild excursion
        for k in 0..=80 {
            let s = e.sample(k as f64 * 0.1);
            assert!(s.p.z >= -1e-9 && s.p.z <= 9.0 + 1e-9);
            assert!(s.a.norm() < 3.0, "a = {}", s.a.norm());
        }
    }

    #[test]
    fn waypoint_csv_and_toml() {
        let dir = std::env::temp_dir().join(format!("adp-wp-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let csv = dir.join("w.csv");
        std::fs::write(&csv, "x,y,z\n0,0,5\n5,0,5\n# c\n5,5,5\n").unwrap();
        let w = waypoints_file(&csv, 1.0, 0.0).unwrap();
        assert!((w.duration().unwrap() - 10.0).abs() < 1e-9);
        let tml = dir.join("w.toml");
        std::fs::write(&tml, "points = [[0,0,5],[2,0,5]]\ntimes = [0, 4]\n").unwrap();
        let w = waypoints_file(&tml, 1.0, 0.0).unwrap();
        assert!((w.duration().unwrap() - 4.0).abs() < 1e-9);
        std::fs::write(&csv, "0,0,5\n").unwrap();
        assert!(waypoints_file(&csv, 1.0, 0.0).is_err());
        std::fs::remove_dir_all(dir).ok();
    }
}

/// Everything the control loop needs to fly: climb, trajectory, end hover, heading, limits.
pub struct FlyPlan {
    /// Climb from the take-off point to the trajectory's start.
    pub entry: Entry,
    /// The trajectory.
    pub traj: Trajectory,
    /// Climb length (s).
    pub climb_s: f64,
    /// End hover (s).
    pub hold_s: f64,
    /// Heading (rad, ENU).
    pub yaw: f64,
    /// Allocation limits (tilt, thrust).
    pub limits: crate::control::AllocationLimits,
}

impl FlyPlan {
    /// Build from the mission config, the take-off point and heading.
    pub fn new(
        m: &MissionConfig,
        start: Vec3,
        yaw: f64,
        limits: crate::control::AllocationLimits,
    ) -> Result<Self> {
        let traj = trajectory(m, start, yaw)?;
        let mut first = traj.reference.sample(0.0);
        first.yaw = yaw;
        let entry = Entry::new(start, &first, m.climb_s, yaw)?;
        Ok(FlyPlan {
            entry,
            traj,
            climb_s: m.climb_s,
            hold_s: m.hold_s.max(0.0),
            yaw,
            limits,
        })
    }

    /// Climb + trajectory + end hover (s).
    pub fn end_time(&self) -> f64 {
        self.climb_s + self.traj.duration + self.hold_s
    }

    /// Phase and reference at mission time `t` (s since the climb started).
    pub fn sample(&self, t: f64) -> (crate::flightlog::Phase, RefSample) {
        use crate::flightlog::Phase;
        let (phase, mut r) = if t < self.climb_s {
            (Phase::Climb, self.entry.sample(t))
        } else if t < self.climb_s + self.traj.duration {
            (Phase::Track, self.traj.reference.sample(t - self.climb_s))
        } else {
            let end = self.traj.reference.sample(self.traj.duration);
            (
                Phase::Hold,
                RefSample {
                    v: Vec3::zeros(),
                    a: Vec3::zeros(),
                    ..end
                },
            )
        };
        r.yaw = self.yaw;
        (phase, r)
    }
}
