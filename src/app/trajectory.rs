//! `mission.trajectory`, the user's choice of path: a named trajectory or a waypoint file,
//! parsed and read once, before anything is sent. It depends on nothing of the daemon's
//! config: the config holds one ([`super::config::Config::trajectory`]), and the mission
//! (`super::mission`) builds the plan from it and the checked config.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};

use crate::control::{Vec3, Waypoints};

/// The trajectory names `mission.trajectory` takes besides a waypoint file.
pub const TRAJECTORY_NAMES: [&str; 4] = ["paper", "hover", "circle", "figure8"];

/// `mission.trajectory`, parsed once, before anything is sent: a named trajectory, or the
/// waypoints of a file (read and checked).
#[derive(Clone, Debug, PartialEq)]
pub enum TrajectorySpec {
    /// The paper's trajectory (43) at `mission.altitude` (absolute, about the local origin).
    Paper,
    /// Hold `mission.altitude` above the take-off point.
    Hover,
    /// `mission.circle_*` about the take-off point at `mission.altitude`.
    Circle,
    /// `mission.figure8_*` about the take-off point at `mission.altitude`.
    Figure8,
    /// Waypoints from a file (absolute ENU, about the local origin).
    Waypoints {
        /// The file.
        path: PathBuf,
        /// Its waypoints (heading: the plan's, set when flown).
        waypoints: Waypoints,
    },
}

impl TrajectorySpec {
    /// `paper`, `hover`, `circle`, `figure8`, or a waypoint file (see [`waypoints_file`]; times
    /// from `waypoint_speed` where the file gives none). A name that is neither lists the valid
    /// ones.
    pub fn parse(text: &str, waypoint_speed: f64) -> Result<Self> {
        Ok(match text {
            "paper" => TrajectorySpec::Paper,
            "hover" => TrajectorySpec::Hover,
            "circle" => TrajectorySpec::Circle,
            "figure8" => TrajectorySpec::Figure8,
            file => {
                let path = Path::new(file);
                if !path.is_file() {
                    bail!(
                        "unknown trajectory `{file}`: not one of {} and not a waypoint file \
                         (CSV `x,y,z[,t]` or TOML `points = [[x,y,z], …]`)",
                        TRAJECTORY_NAMES.join(", ")
                    );
                }
                TrajectorySpec::Waypoints {
                    path: path.to_path_buf(),
                    waypoints: waypoints_file(path, waypoint_speed, 0.0)?,
                }
            }
        })
    }

    /// Whether it is flown about the take-off point (so only known once the vehicle is heard).
    pub fn is_relative(&self) -> bool {
        matches!(
            self,
            TrajectorySpec::Hover | TrajectorySpec::Circle | TrajectorySpec::Figure8
        )
    }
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
        let mut header_seen = false;
        // The csv crate splits the records (quoting, `#` comments, blank lines); rows may
        // have 3 or 4 cells, and a first row that is not numbers is a header.
        let mut rdr = csv::ReaderBuilder::new()
            .has_headers(false)
            .flexible(true)
            .comment(Some(b'#'))
            .trim(csv::Trim::All)
            .from_reader(text.as_bytes());
        for rec in rdr.records() {
            let rec = rec.with_context(|| format!("reading {}", path.display()))?;
            let line = rec.position().map_or(0, |p| p.line());
            if rec.iter().all(str::is_empty) {
                continue; // a line of blanks
            }
            let nums: Result<Vec<f64>, _> = rec.iter().map(|c| c.parse::<f64>()).collect();
            let Ok(nums) = nums else {
                if !header_seen && pts.is_empty() {
                    header_seen = true;
                    continue; // a header line
                }
                bail!("{} line {line}: not numbers", path.display());
            };
            match nums.len() {
                3 => pts.push(Vec3::new(nums[0], nums[1], nums[2])),
                4 => {
                    pts.push(Vec3::new(nums[0], nums[1], nums[2]));
                    ts.push(nums[3]);
                }
                n => bail!("{} line {line}: {n} values, want 3 or 4", path.display()),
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
    w.with_context(|| path.display().to_string())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::Reference;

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
