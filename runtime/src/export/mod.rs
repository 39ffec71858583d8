//! Exports of a telemetry log to formats robotics tools read: CSV (one row per IO period),
//! MCAP with Foxglove's well-known JSON schemas ([`mcap`]) and an LCM log of the
//! walk-these-ways channels ([`lcm`]).

pub mod csv;
pub mod lcm;
pub mod mcap;
pub mod mcap_writer;

use crate::supervisor::Mode;
use crate::telemetry::{TelemetryLog, TelemetryRecord, TruthRecord};
use dribble_skills::manifest::Manifest;
use std::path::{Path, PathBuf};

/// `skill` of a record while a native skill (passive, stand-up, damping) drives the robot.
pub const NATIVE_SKILL: u8 = crate::control::NATIVE_SKILL_INDEX;

/// What the log's run description says about the run, for labels.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct RunInfo {
    /// Robot name (`go2`, `go1`), empty when not recorded.
    pub robot: String,
    /// Backend (`sim`, `lcm`, `can`), empty when not recorded.
    pub hal: String,
    /// Terrain of the simulator, empty when not recorded.
    pub terrain: String,
    /// Skill name per record `skill` index (the high-level actor's order); empty when the
    /// skills directory of the run cannot be read.
    pub skills: Vec<String>,
    /// Skills whose manifests mark them as untrained placeholders.
    pub placeholder_skills: Vec<String>,
}

impl RunInfo {
    /// Read the run description of `log` (the daemon's configuration as JSON); fields that are
    /// missing stay empty. A relative skills directory is taken from `base` (the directory the
    /// daemon ran in).
    pub fn of(log: &TelemetryLog, base: &Path) -> Self {
        let Ok(config) = serde_json::from_str::<serde_json::Value>(&log.header.run_description)
        else {
            return Self::default();
        };
        let text = |v: &serde_json::Value| v.as_str().unwrap_or_default().to_string();
        let mut info = Self {
            robot: text(&config["sim"]["robot"]),
            hal: text(&config["hal"]),
            terrain: text(&config["sim"]["terrain"]),
            ..Self::default()
        };
        if let Some(dir) = config["skills_dir"].as_str() {
            info.read_skills(&base.join(dir));
        }
        info
    }

    /// Take the skill order of the high-level actor under `dir`, and the placeholders there
    /// (manifests that do not load are left out: `dribble-rt check` reports them).
    pub fn read_skills(&mut self, dir: &Path) {
        let Ok(entries) = std::fs::read_dir(dir) else {
            return;
        };
        let mut manifests: Vec<(PathBuf, Manifest)> = entries
            .filter_map(|e| e.ok().map(|e| e.path().join("skill.toml")))
            .filter_map(|p| Manifest::load(&p).ok().map(|m| (p, m)))
            .collect();
        manifests.sort_by(|a, b| a.0.cmp(&b.0));
        for (_, m) in &manifests {
            if let Some(h) = &m.high_level {
                self.skills.clone_from(&h.skills);
            }
            if m.skill.placeholder {
                self.placeholder_skills.push(m.skill.name.clone());
            }
        }
    }

    /// The sentence announcing the placeholder skills, `None` when there are none.
    pub fn placeholder_note(&self) -> Option<String> {
        (!self.placeholder_skills.is_empty()).then(|| {
            format!(
                "placeholder skills (untrained weights, `placeholder = true` in their manifests): \
                 {}; the robot is not expected to walk or dribble with them (see skills/README.md \
                 to drop in trained models)",
                self.placeholder_skills.join(", ")
            )
        })
    }

    /// The name of record skill index `skill`.
    pub fn skill_name(&self, skill: u8) -> String {
        if skill == NATIVE_SKILL {
            return "native".into();
        }
        self.skills
            .get(usize::from(skill))
            .cloned()
            .unwrap_or_else(|| format!("skill {skill}"))
    }
}

/// The supervisor mode a record's `mode` byte names.
pub fn mode_name(mode: u8) -> &'static str {
    match mode {
        m if m == Mode::Passive as u8 => "Passive",
        m if m == Mode::StandUp as u8 => "StandUp",
        m if m == Mode::Running as u8 => "Running",
        m if m == Mode::Damping as u8 => "Damping",
        _ => "unknown",
    }
}

/// Time of a record, s since the run started.
pub fn time_s(stamp_ns: u64) -> f64 {
    stamp_ns as f64 / 1e9
}

/// The ground truth of `r` when its backend knew it (the simulator).
pub fn truth_of(r: &TelemetryRecord) -> Option<&TruthRecord> {
    r.truth.known.then_some(&r.truth)
}

/// The true ball of `r` (position m, velocity m/s, world frame), when known.
pub fn true_ball(r: &TelemetryRecord) -> Option<([f64; 3], [f64; 3])> {
    (r.truth.known && r.truth.has_ball)
        .then_some((r.truth.ball_position_m, r.truth.ball_velocity_m_s))
}

/// The ball estimate of `r`: (seen, position m, velocity m/s), base frame.
pub fn ball_estimate(r: &TelemetryRecord) -> (bool, [f64; 3], [f64; 3]) {
    let e = &r.estimate;
    (
        e.ball_seen,
        e.ball_position_base_m.map(f64::from),
        e.ball_velocity_base_m_s.map(f64::from),
    )
}
