//! `--critic-in` / `--critic-out` (`critic_in`, `critic_out`; issue 19, item 3): the IRL
//! critic's snapshot ([`IrlSnapshot`], `format = "adp-bridge-irl/2"`) as a JSON file, so that a
//! flight starts where the last one ended.
//!
//! - [`read`]: with the rest of the config (`Config::try_from`), before anything is sent: the
//!   file read, parsed and loaded into a critic built from the configured controller (the same
//!   check the flight's load makes: format, cost, a positive-definite P, a residual reference
//!   per converged axis), or a refusal naming the file and the reason. A `/1` file (no
//!   residual reference) is read upgraded ([`IrlSnapshot::upgrade`]: its converged axes learn
//!   on from their P), and says so.
//! - [`check_out`]: the output's directory takes a new file (the same check, then nothing is
//!   created at the path itself).
//! - [`AtEnd`]: what the control task hands back when it stops (its law's critic).
//! - [`finish`]: at the end of the flight, the snapshot written with [`write_atomic`] (a
//!   temporary file in the same directory, synced, renamed over the path: a reader never sees
//!   half a file, and a failed write leaves the old file as it was), and the [`Report`] the
//!   summary prints.

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};

use crate::control::irl::{SNAPSHOT_FORMAT, SNAPSHOT_FORMAT_1};
use crate::control::{
    ControllerConfig, ControllerKind, CriticLaw, IrlCritic, IrlSnapshot, IrlStats,
};

/// A snapshot read by `--critic-in` (`critic_in`) and checked against the configured
/// controller.
#[derive(Clone, Debug, PartialEq)]
pub struct Loaded {
    /// The file it was read from.
    pub path: PathBuf,
    /// What it holds, in [`SNAPSHOT_FORMAT`] (upgraded if the file is older).
    pub snapshot: IrlSnapshot,
    /// The file's own format when it was upgraded (`adp-bridge-irl/1`), else `None`.
    pub upgraded_from: Option<String>,
}

/// The configured controller flies an IRL critic that learns, else the refusal of `key`
/// (`critic_in` / `critic_out`) for `path`.
fn check_law(c: &ControllerConfig, key: &str, path: &Path) -> Result<()> {
    let why = if c.critic.law != CriticLaw::Irl {
        "a critic snapshot is the IRL critic's: set controller.critic.law = \"irl\" (with kind = \"adp1\", basis = \"quadratic_per_axis\")"
    } else if c.kind != ControllerKind::Adp1 {
        "the IRL critic flies with controller.kind = \"adp1\" only"
    } else if !c.critic.learn {
        "controller.critic.learn = false flies u_e = 0: the critic would neither fly nor learn"
    } else {
        return Ok(());
    };
    bail!("config `{key}` = {}: {why}", path.display())
}

/// `v` as `diag(a, b, …)`.
fn diag(v: &[f64]) -> String {
    let items: Vec<String> = v.iter().map(|x| format!("{x}")).collect();
    format!("diag({})", items.join(", "))
}

/// Read `path` and check it against the controller `c` (see the module docs). Errors name the
/// key, the file and the reason.
pub fn read(path: &Path, c: &ControllerConfig) -> Result<Loaded> {
    check_law(c, "critic_in", path)?;
    let what = || format!("config `critic_in`: the critic snapshot {}", path.display());
    let text = std::fs::read_to_string(path).with_context(|| format!("{}: reading it", what()))?;
    let snapshot: IrlSnapshot = serde_json::from_str(&text).with_context(|| {
        format!(
            "{}: not a critic snapshot (JSON, format \"{SNAPSHOT_FORMAT}\")",
            what()
        )
    })?;
    if snapshot.format != SNAPSHOT_FORMAT && snapshot.format != SNAPSHOT_FORMAT_1 {
        bail!(
            "{}: its format is \"{}\", this bridge reads \"{SNAPSHOT_FORMAT}\" (and \
             \"{SNAPSHOT_FORMAT_1}\", upgraded)",
            what(),
            snapshot.format
        );
    }
    let upgraded_from = (snapshot.format != SNAPSHOT_FORMAT).then(|| snapshot.format.clone());
    let snapshot = snapshot
        .upgrade()
        .map_err(|e| anyhow::Error::new(e).context(what()))?;
    if let Some(f) = &upgraded_from {
        tracing::warn!(
            file = %path.display(),
            "critic snapshot in format {f}: it holds no residual reference, so its converged \
             axes learn on from their P (probe on) instead of being held"
        );
    }
    let mut critic = IrlCritic::new(&c.critic.irl, &c.critic.q, &c.critic.r)
        .context("config `controller.critic.irl`")?;
    if let Err(e) = critic.load(&snapshot) {
        let (q, r) = (c.critic.q.as_slice(), c.critic.r.as_slice());
        // The cost first: the likeliest mismatch, said with both costs.
        let same = |a: &[f64], b: &[f64]| {
            a.iter()
                .zip(b)
                .all(|(x, y)| (x - y).abs() <= 1e-12 * y.abs())
        };
        if !(same(&snapshot.q, q) && same(&snapshot.r, r)) {
            bail!(
                "{}: learnt for another cost (Q = {}, R = {}; controller.critic has Q = {}, R = {}): \
                 its value is another problem's, refused",
                what(),
                diag(&snapshot.q),
                diag(&snapshot.r),
                diag(q),
                diag(r)
            );
        }
        return Err(anyhow::Error::new(e).context(what()));
    }
    Ok(Loaded {
        path: path.to_path_buf(),
        snapshot,
        upgraded_from,
    })
}

/// The temporary file [`write_atomic`] writes before the rename: in `path`'s directory.
fn temp_path(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map_or_else(|| "critic".into(), |n| n.to_string_lossy().into_owned());
    path.with_file_name(format!(".{name}.tmp-{}", std::process::id()))
}

/// `path` can be written by [`write_atomic`] at the end of the flight, for the controller `c`:
/// it is not a directory or another non-file, and its directory (created if missing, as the
/// flight log's is) takes a new file. Nothing is left at `path` itself.
pub fn check_out(path: &Path, c: &ControllerConfig) -> Result<()> {
    check_law(c, "critic_out", path)?;
    let check = || -> Result<()> {
        if path.file_name().is_none() {
            bail!("it names no file");
        }
        if let Ok(m) = std::fs::metadata(path)
            && !m.is_file()
        {
            bail!("it exists and is not a regular file");
        }
        if let Some(dir) = path.parent()
            && !dir.as_os_str().is_empty()
        {
            std::fs::create_dir_all(dir)
                .with_context(|| format!("creating its directory {}", dir.display()))?;
        }
        let tmp = temp_path(path);
        std::fs::File::create(&tmp)
            .with_context(|| format!("creating {} beside it", tmp.display()))?;
        std::fs::remove_file(&tmp).with_context(|| format!("removing {}", tmp.display()))?;
        Ok(())
    };
    check().with_context(|| {
        format!(
            "config `critic_out`: cannot write the critic snapshot {}",
            path.display()
        )
    })
}

/// Write `snap` to `path` as pretty JSON, atomically: a temporary file in the same directory,
/// synced, then renamed over `path` (the old file stays whole if anything fails; the temporary
/// file is removed).
pub fn write_atomic(path: &Path, snap: &IrlSnapshot) -> Result<()> {
    let mut text = serde_json::to_string_pretty(snap).context("serializing the snapshot")?;
    text.push('\n');
    let tmp = temp_path(path);
    let write = || -> std::io::Result<()> {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(text.as_bytes())?;
        f.sync_all()?;
        drop(f);
        std::fs::rename(&tmp, path)
    };
    if let Err(e) = write() {
        std::fs::remove_file(&tmp).ok();
        return Err(anyhow::Error::new(e)
            .context(format!("writing the critic snapshot {}", path.display())));
    }
    // The rename itself on disk (best effort: not every file system syncs a directory).
    if let Some(dir) = path.parent() {
        let dir = if dir.as_os_str().is_empty() {
            Path::new(".")
        } else {
            dir
        };
        if let Ok(d) = std::fs::File::open(dir) {
            d.sync_all().ok();
        }
    }
    Ok(())
}

/// The critic of the law the control task flew, when it stopped.
#[derive(Clone, Debug, Default, PartialEq)]
pub enum AtEnd {
    /// The control task did not say (it panicked, or did not stop in time).
    #[default]
    Unknown,
    /// The law has no IRL critic (`controller.critic.law` is not `irl`).
    NoCritic,
    /// The controller never stepped.
    NeverFlew,
    /// The stability guard switched to its safer law (u_e off): the critic did not fly to the
    /// end.
    SaferLaw,
    /// The critic flew: what it learnt, and its counters.
    Flew {
        /// Its snapshot at the end.
        snapshot: Box<IrlSnapshot>,
        /// Its counters at the end.
        stats: IrlStats,
        /// When the residual guard put each axis back on u_e = 0 (s since the engagement;
        /// NaN: never).
        fallback_s: [f64; 3],
    },
}

/// What became of `--critic-out`.
#[derive(Clone, Debug, Default, PartialEq)]
pub enum Save {
    /// Not asked for.
    #[default]
    NotAsked,
    /// Written.
    Written,
    /// Not written, on purpose (why); the file was left as it was.
    Skipped(String),
    /// Writing it failed (the error, in words); the file was left as it was.
    Failed(String),
}

/// The critic's part of the flight summary: what was loaded, what flew to the end, what was
/// saved.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Report {
    /// `--critic-in`, as loaded at every engagement.
    pub loaded: Option<Loaded>,
    /// The critic when the control task stopped.
    pub at_end: AtEnd,
    /// `--critic-out`.
    pub out: Option<PathBuf>,
    /// What became of it.
    pub save: Save,
}

/// At the end of the flight: save the critic that flew to `out` if asked (not when it never
/// flew, or did not fly to the end), and say what happened. A failed write is logged by the
/// caller (it is the run's error, or logged beside the flight's own).
pub async fn finish(loaded: Option<Loaded>, out: Option<PathBuf>, at_end: AtEnd) -> Report {
    let save = match (&out, &at_end) {
        (None, _) => Save::NotAsked,
        (Some(p), AtEnd::Flew { snapshot, .. }) => {
            let (p, s) = (p.clone(), snapshot.clone());
            match tokio::task::spawn_blocking(move || write_atomic(&p, &s)).await {
                Ok(Ok(())) => Save::Written,
                Ok(Err(e)) => Save::Failed(format!("{e:#}")),
                Err(e) => Save::Failed(format!("the writer task failed: {e}")),
            }
        }
        (Some(_), AtEnd::Unknown) => {
            Save::Skipped("the control task did not report its critic (it panicked)".into())
        }
        (Some(_), AtEnd::NoCritic) => Save::Skipped("the law has no IRL critic".into()),
        (Some(_), AtEnd::NeverFlew) => Save::Skipped("the controller never flew".into()),
        (Some(_), AtEnd::SaferLaw) => Save::Skipped(
            "the stability guard switched to its safer law (u_e off): the critic did not fly \
             to the end"
                .into(),
        ),
    };
    Report {
        loaded,
        at_end,
        out,
        save,
    }
}

/// `[p11, p12, p22]` of each axis, `x [..], y [..], z [..]`.
fn p_text(p: &[[f64; 3]; 3]) -> String {
    let axes: Vec<String> = ["x", "y", "z"]
        .iter()
        .zip(p)
        .map(|(n, a)| format!("{n} [{:.4}, {:.4}, {:.4}]", a[0], a[1], a[2]))
        .collect();
    axes.join(", ")
}

/// `converged x, y; learning z`.
fn converged_text(c: &[bool; 3]) -> String {
    let pick = |want: bool| -> Vec<&str> {
        ["x", "y", "z"]
            .iter()
            .zip(c)
            .filter(|(_, c)| **c == want)
            .map(|(n, _)| *n)
            .collect()
    };
    let (done, learning) = (pick(true), pick(false));
    match (done.is_empty(), learning.is_empty()) {
        (false, true) => format!("converged {}", done.join(", ")),
        (true, false) => format!("learning {}", learning.join(", ")),
        _ => format!(
            "converged {}; learning {}",
            done.join(", "),
            learning.join(", ")
        ),
    }
}

/// ` (u_e = 0 on x from 0.13 s, …)` for the axes the residual guard put back on u_e = 0.
fn fallback_text(at: &[f64; 3]) -> String {
    let axes: Vec<String> = ["x", "y", "z"]
        .iter()
        .zip(at)
        .filter(|(_, t)| !t.is_nan())
        .map(|(n, t)| format!("{n} from {t:.2} s"))
        .collect();
    if axes.is_empty() {
        String::new()
    } else {
        format!(" (u_e = 0 on {})", axes.join(", "))
    }
}

/// `P per axis x [..], …; converged …`.
fn snapshot_text(s: &IrlSnapshot) -> String {
    format!(
        "P per axis {}; {}{}",
        p_text(&s.p),
        converged_text(&s.converged),
        residual_text(s)
    )
}

/// ` (residual reference x 0.802, z 0.430)` for the converged axes (nothing if none).
fn residual_text(s: &IrlSnapshot) -> String {
    let Some(res) = &s.residual else {
        return String::new();
    };
    let axes: Vec<String> = ["x", "y", "z"]
        .iter()
        .zip(res)
        .zip(s.converged)
        .filter(|(_, c)| *c)
        .map(|((n, r), _)| format!("{n} {r:.3}"))
        .collect();
    if axes.is_empty() {
        String::new()
    } else {
        format!(" (residual reference {})", axes.join(", "))
    }
}

impl Report {
    /// The summary's `critic:` line; `None` when there is nothing to say (no IRL critic, and
    /// neither `--critic-in` nor `--critic-out`).
    pub fn line(&self) -> Option<String> {
        if self.loaded.is_none() && self.out.is_none() && self.at_end == AtEnd::NoCritic {
            return None;
        }
        let start = match &self.loaded {
            Some(l) => format!(
                "loaded from {} ({}{})",
                l.path.display(),
                l.upgraded_from
                    .as_ref()
                    .map_or_else(String::new, |f| format!(
                        "format {f}, upgraded: converged axes learn again; "
                    )),
                snapshot_text(&l.snapshot)
            ),
            None => "started cold (K = 0)".into(),
        };
        let end = match &self.at_end {
            AtEnd::Flew {
                snapshot,
                stats,
                fallback_s,
            } => format!(
                "at the end {}; {} updates, {} fallbacks{}",
                snapshot_text(snapshot),
                stats.updates,
                stats.fallbacks,
                fallback_text(fallback_s)
            ),
            AtEnd::Unknown => "at the end: not reported".into(),
            AtEnd::NoCritic => "at the end: no IRL critic".into(),
            AtEnd::NeverFlew => "never flew".into(),
            AtEnd::SaferLaw => "at the end: the safer law (u_e off)".into(),
        };
        let save = match (&self.out, &self.save) {
            (Some(p), Save::Written) => format!("saved to {}", p.display()),
            (Some(p), Save::Skipped(why)) => {
                format!(
                    "NOT saved to {} ({why}; the file is as it was)",
                    p.display()
                )
            }
            (Some(p), Save::Failed(e)) => format!("NOT saved to {}: {e}", p.display()),
            _ => "not saved (no --critic-out)".into(),
        };
        Some(format!("critic (irl): {start}; {end}; {save}"))
    }

    /// The write's failure as an error, if it failed.
    pub fn write_error(&self) -> Option<anyhow::Error> {
        match &self.save {
            Save::Failed(e) => Some(anyhow::anyhow!("--critic-out: {e}")),
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn irl() -> ControllerConfig {
        let mut c = ControllerConfig::flight();
        c.critic.law = CriticLaw::Irl;
        c.critic.basis = crate::control::BasisKind::QuadraticPerAxis;
        c
    }

    fn snap(c: &ControllerConfig) -> IrlSnapshot {
        let mut s = IrlCritic::new(&c.critic.irl, &c.critic.q, &c.critic.r)
            .unwrap()
            .snapshot();
        s.p = [[2.0, 0.5, 1.0], [0.0; 3], [3.0, 1.0, 2.0]];
        s.converged = [true, false, true];
        s.residual = Some([0.8, 0.0, 0.43]);
        s.excitation = Some([0.02, 0.0, 0.006]);
        s
    }

    fn dir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("adp-critic-{name}-{}", std::process::id()));
        std::fs::remove_dir_all(&d).ok();
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn a_written_snapshot_reads_back_and_replaces_the_old_file_whole() {
        let c = irl();
        let d = dir("roundtrip");
        let p = d.join("c.json");
        std::fs::write(&p, "old").unwrap();
        check_out(&p, &c).unwrap();
        assert_eq!(
            std::fs::read_to_string(&p).unwrap(),
            "old",
            "the check leaves it"
        );
        let s = snap(&c);
        write_atomic(&p, &s).unwrap();
        let text = std::fs::read_to_string(&p).unwrap();
        assert!(
            text.contains("\n  \"format\": \"adp-bridge-irl/2\""),
            "{text}"
        );
        assert_eq!(read(&p, &c).unwrap().snapshot, s);
        // Only the file: no temporary file left beside it.
        let names: Vec<_> = std::fs::read_dir(&d)
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names, vec![std::ffi::OsString::from("c.json")]);
        std::fs::remove_dir_all(d).ok();
    }

    /// A `/1` file (no residual reference) is read upgraded: its converged axes learn on from
    /// their P, and the summary says so.
    #[test]
    fn an_old_format_file_is_read_upgraded() {
        let c = irl();
        let d = dir("v1");
        let p = d.join("v1.json");
        let mut old = serde_json::to_value(snap(&c)).unwrap();
        old["format"] = "adp-bridge-irl/1".into();
        old.as_object_mut().unwrap().remove("residual");
        old.as_object_mut().unwrap().remove("excitation");
        std::fs::write(&p, old.to_string()).unwrap();
        let l = read(&p, &c).unwrap();
        assert_eq!(l.upgraded_from.as_deref(), Some("adp-bridge-irl/1"));
        assert_eq!(l.snapshot.format, "adp-bridge-irl/2");
        assert_eq!(l.snapshot.converged, [false; 3]);
        assert_eq!(l.snapshot.p, snap(&c).p, "P kept as the start");
        let line = Report {
            loaded: Some(l),
            at_end: AtEnd::NeverFlew,
            ..Report::default()
        }
        .line()
        .unwrap();
        assert!(
            line.contains(
                "(format adp-bridge-irl/1, upgraded: converged axes learn again; P per axis"
            ) && line.contains("learning x, y, z)"),
            "{line}"
        );
        std::fs::remove_dir_all(d).ok();
    }

    #[test]
    fn a_failed_write_leaves_no_file_and_names_the_path() {
        let d = dir("fail");
        let p = d.join("gone").join("c.json");
        let e = format!("{:#}", write_atomic(&p, &snap(&irl())).unwrap_err());
        assert!(
            e.contains("writing the critic snapshot") && e.contains("gone/c.json"),
            "{e}"
        );
        assert!(!d.join("gone").exists());
        std::fs::remove_dir_all(d).ok();
    }

    #[test]
    fn bad_files_and_laws_are_refused_naming_the_file_and_the_reason() {
        let c = irl();
        let d = dir("refuse");
        let ok = d.join("ok.json");
        write_atomic(&ok, &snap(&c)).unwrap();
        let write = |name: &str, text: &str| {
            let p = d.join(name);
            std::fs::write(&p, text).unwrap();
            p
        };
        let other_cost = {
            let mut s = snap(&c);
            s.q = [10.0; 6];
            write("cost.json", &serde_json::to_string(&s).unwrap())
        };
        let not_pd = {
            let mut s = snap(&c);
            s.p[1] = [1.0, 2.0, 1.0];
            write("pd.json", &serde_json::to_string(&s).unwrap())
        };
        let format = {
            let mut s = snap(&c);
            s.format = "adp-bridge-irl/0".into();
            write("format.json", &serde_json::to_string(&s).unwrap())
        };
        let no_residual = {
            let mut s = snap(&c);
            s.residual = None;
            write("nores.json", &serde_json::to_string(&s).unwrap())
        };
        let cases = [
            (d.join("missing.json"), "reading it"),
            (write("bad.json", "{ not json"), "not a critic snapshot"),
            (
                write("other.json", "{\"format\": 1}"),
                "not a critic snapshot",
            ),
            (
                other_cost,
                "learnt for another cost (Q = diag(10, 10, 10, 10, 10, 10)",
            ),
            (not_pd, "positive definite"),
            (format, "its format is \"adp-bridge-irl/0\""),
            (no_residual, "critic snapshot residual`: missing"),
        ];
        for (p, want) in &cases {
            let e = format!("{:#}", read(p, &c).unwrap_err());
            assert!(
                e.contains("critic_in") && e.contains(&*p.to_string_lossy()),
                "{e}"
            );
            assert!(e.contains(want), "{}: {e}", p.display());
        }
        let mut paper = c.clone();
        paper.critic.law = CriticLaw::Paper;
        let mut off = c.clone();
        off.critic.learn = false;
        for (cfg, want) in [(&paper, "law = \"irl\""), (&off, "learn = false")] {
            let e = format!("{:#}", read(&ok, cfg).unwrap_err());
            assert!(e.contains(want) && e.contains("ok.json"), "{e}");
            let e = format!("{:#}", check_out(&ok, cfg).unwrap_err());
            assert!(e.contains("critic_out") && e.contains(want), "{e}");
        }
        let e = format!("{:#}", check_out(&d, &c).unwrap_err());
        assert!(e.contains("not a regular file"), "{e}");
        std::fs::remove_dir_all(d).ok();
    }

    #[test]
    fn the_summary_line_says_what_was_loaded_and_saved_or_why_not() {
        let c = irl();
        let s = snap(&c);
        let r = Report {
            loaded: Some(Loaded {
                path: "in.json".into(),
                snapshot: s.clone(),
                upgraded_from: None,
            }),
            at_end: AtEnd::Flew {
                snapshot: Box::new(s.clone()),
                stats: IrlStats {
                    fallbacks: 1,
                    ..IrlStats::default()
                },
                fallback_s: [f64::NAN, 0.25, f64::NAN],
            },
            out: Some("out.json".into()),
            save: Save::Written,
        };
        let l = r.line().unwrap();
        assert!(
            l.starts_with(
                "critic (irl): loaded from in.json (P per axis x [2.0000, 0.5000, 1.0000], \
                 y [0.0000, 0.0000, 0.0000], z [3.0000, 1.0000, 2.0000]; converged x, z; learning y \
                 (residual reference x 0.800, z 0.430))"
            ),
            "{l}"
        );
        assert!(
            l.ends_with("0 updates, 1 fallbacks (u_e = 0 on y from 0.25 s); saved to out.json"),
            "{l}"
        );
        assert!(r.write_error().is_none());
        let r = Report {
            save: Save::Failed("writing the critic snapshot out.json: No space".into()),
            ..r
        };
        assert!(
            r.line()
                .unwrap()
                .ends_with("NOT saved to out.json: writing the critic snapshot out.json: No space")
        );
        assert!(format!("{}", r.write_error().unwrap()).contains("No space"));
        assert_eq!(
            Report {
                at_end: AtEnd::NoCritic,
                ..Report::default()
            }
            .line(),
            None
        );
    }
}
