//! The registry: every skill package in a directory, loaded and cross-checked.

use crate::manifest::SkillKind;
use crate::skill::{MANIFEST_FILE, Skill, SkillError};
use dribble_hal::RobotKind;
use std::path::{Path, PathBuf};

/// The outcome of loading one package folder.
#[derive(Debug)]
pub struct PackageReport {
    /// The package folder.
    pub dir: PathBuf,
    /// The skill, or why it did not load.
    pub result: Result<Skill, SkillError>,
}

impl PackageReport {
    /// The skill's name: from the manifest when it parses (a package may fail later, e.g. on
    /// a hash), else the folder's name.
    pub fn name(&self) -> String {
        match &self.result {
            Ok(skill) => skill.name().to_string(),
            Err(_) => crate::Manifest::load(&self.dir.join(MANIFEST_FILE)).map_or_else(
                |_| {
                    self.dir
                        .file_name()
                        .map_or(String::new(), |n| n.to_string_lossy().into_owned())
                },
                |m| m.skill.name,
            ),
        }
    }
}

/// Why a directory of packages is not usable.
#[derive(Debug, thiserror::Error)]
pub enum RegistryError {
    /// The directory cannot be listed.
    #[error("{path}: cannot list skill packages: {source}")]
    Io {
        /// The directory.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// Some packages failed to load or disagree with each other.
    #[error("{}", problems.join("\n"))]
    Problems {
        /// One line per problem.
        problems: Vec<String>,
    },
}

/// The loaded skills, by name.
#[derive(Debug)]
pub struct Registry {
    skills: Vec<Skill>,
}

impl Registry {
    /// Load every package (a sub-folder holding `skill.toml`) under `dir`, in name order,
    /// without stopping at the first failure; `dir` may also be one package folder.
    pub fn scan(dir: &Path) -> Result<Vec<PackageReport>, RegistryError> {
        if dir.join(MANIFEST_FILE).is_file() {
            return Ok(vec![PackageReport {
                result: Skill::load(dir),
                dir: dir.to_path_buf(),
            }]);
        }
        let io = |source| RegistryError::Io {
            path: dir.to_path_buf(),
            source,
        };
        let mut folders: Vec<PathBuf> = std::fs::read_dir(dir)
            .map_err(io)?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.join(MANIFEST_FILE).is_file())
            .collect();
        folders.sort();
        Ok(folders
            .into_iter()
            .map(|dir| PackageReport {
                result: Skill::load(&dir),
                dir,
            })
            .collect())
    }

    /// Problems between packages: duplicate names, more than one high-level actor, skills the
    /// actor names that are missing (or whose package, among `unloaded`, failed to load) or
    /// not low-level, robots other than `robot` (when given) or, without one, more than one
    /// robot in the directory.
    pub fn cross_check(
        skills: &[&Skill],
        unloaded: &[String],
        robot: Option<RobotKind>,
    ) -> Vec<String> {
        let mut problems = Vec::new();
        if robot.is_none()
            && let Some(first) = skills.first()
            && skills.iter().any(|s| s.robot() != first.robot())
        {
            let listed: Vec<String> = skills
                .iter()
                .map(|s| format!("{} ({})", s.name(), s.robot()))
                .collect();
            problems.push(format!(
                "the directory mixes robots: {}; a skill directory serves one robot (check --robot go1|go2 names it)",
                listed.join(", ")
            ));
        }
        for (i, s) in skills.iter().enumerate() {
            if skills[..i].iter().any(|o| o.name() == s.name()) {
                problems.push(format!(
                    "{}: duplicate skill name '{}'",
                    s.dir().display(),
                    s.name()
                ));
            }
            if let Some(robot) = robot
                && s.robot() != robot
            {
                problems.push(format!(
                    "{}: trained for {}, the robot is {robot}",
                    s.dir().display(),
                    s.robot()
                ));
            }
        }
        let high: Vec<&&Skill> = skills
            .iter()
            .filter(|s| s.kind() == SkillKind::HighLevel)
            .collect();
        if high.len() > 1 {
            problems.push(format!("{} high-level actors; one is allowed", high.len()));
        }
        for hl in high {
            for name in hl.manifest().high_level.iter().flat_map(|h| &h.skills) {
                match skills.iter().find(|s| s.name() == name) {
                    None if unloaded.contains(name) => problems.push(format!(
                        "{}: high_level.skills names '{name}', whose package did not load (its error is above)",
                        hl.dir().display()
                    )),
                    None => problems.push(format!(
                        "{}: high_level.skills names '{name}', which is not in the directory",
                        hl.dir().display()
                    )),
                    Some(s) if !s.kind().is_low_level() => problems.push(format!(
                        "{}: high_level.skills names '{name}', a {} package, not a low-level skill",
                        hl.dir().display(),
                        s.kind().name()
                    )),
                    Some(_) => {}
                }
            }
        }
        problems
    }

    /// Load every package under `dir` for `robot`; any failure or inconsistency is an error
    /// listing every problem.
    pub fn load(dir: &Path, robot: RobotKind) -> Result<Self, RegistryError> {
        let reports = Self::scan(dir)?;
        let mut problems = Vec::new();
        let mut skills = Vec::new();
        let mut unloaded = Vec::new();
        for report in reports {
            let name = report.name();
            match report.result {
                Ok(skill) => skills.push(skill),
                Err(e) => {
                    problems.push(e.to_string());
                    unloaded.push(name);
                }
            }
        }
        problems.extend(Self::cross_check(
            &skills.iter().collect::<Vec<_>>(),
            &unloaded,
            Some(robot),
        ));
        if !problems.is_empty() {
            return Err(RegistryError::Problems { problems });
        }
        Ok(Self { skills })
    }

    /// Every skill, in name order of their folders.
    pub fn skills(&self) -> &[Skill] {
        &self.skills
    }

    /// The skill named `name`.
    pub fn get(&self, name: &str) -> Option<&Skill> {
        self.skills.iter().find(|s| s.name() == name)
    }

    /// The skill named `name`, to step it.
    pub fn get_mut(&mut self, name: &str) -> Option<&mut Skill> {
        self.skills.iter_mut().find(|s| s.name() == name)
    }

    /// Take the skills out (the runtime moves them onto its tasks).
    pub fn into_skills(self) -> Vec<Skill> {
        self.skills
    }
}
