//! Settings of the processes that are not Zenoh's: where the configuration
//! comes from, and the trial's schedule; each with the words of its flags, for
//! a child.

use crate::process::children::ToArgs;
use anyhow::{bail, Context};
use hmc_agent::Mode;
use hmc_config::{Config, TrialConfig};
use std::path::{Path, PathBuf};

/// Where the configuration comes from: the built-in paper defaults, a project
/// TOML file, and overrides on top; and the Zenoh configuration file (`.json5`
/// or `.json`), named by the same `--config` flag: the extension tells which
/// is which, and both may be given.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ConfigSources {
    /// Project configuration (FILE.toml) and/or Zenoh configuration (FILE.json5).
    pub files: Vec<PathBuf>,
    /// Project keys to override, `KEY=VALUE`.
    pub overrides: Vec<String>,
}

/// What kind of configuration file a path names, by its extension.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum FileKind {
    Project,
    Zenoh,
}

fn kind_of(path: &Path) -> anyhow::Result<FileKind> {
    match path.extension().and_then(|e| e.to_str()) {
        Some("toml") => Ok(FileKind::Project),
        Some("json5" | "json") => Ok(FileKind::Zenoh),
        _ => bail!(
            "--config {}: expected a project configuration (.toml) or a Zenoh configuration (.json5 or .json)",
            path.display()
        ),
    }
}

impl ConfigSources {
    fn only(&self, kind: FileKind) -> anyhow::Result<Option<&Path>> {
        let mut found = None;
        for path in &self.files {
            if kind_of(path)? == kind {
                if found.is_some() {
                    bail!(
                        "--config given twice for the same kind of file ({})",
                        path.display()
                    );
                }
                found = Some(path.as_path());
            }
        }
        Ok(found)
    }

    /// The project configuration file, if one was given.
    pub fn project_file(&self) -> anyhow::Result<Option<&Path>> {
        self.only(FileKind::Project)
    }

    /// The Zenoh configuration file, if one was given.
    pub fn zenoh_file(&self) -> anyhow::Result<Option<&Path>> {
        self.only(FileKind::Zenoh)
    }

    /// Loads and validates the project configuration (paper defaults without a file).
    pub fn load(&self) -> anyhow::Result<Config> {
        Config::load(self.project_file()?, &self.overrides).context("invalid configuration")
    }

    /// The project configuration if a file or an override was given, else `None`.
    pub fn project_config_if_given(&self) -> anyhow::Result<Option<Config>> {
        if self.project_file()?.is_none() && self.overrides.is_empty() {
            return Ok(None);
        }
        self.load().map(Some)
    }

    /// The Zenoh configuration file; refuses a project configuration, which
    /// `command` takes from elsewhere (the router, a worker).
    pub fn zenoh_file_only(&self, command: &str) -> anyhow::Result<Option<&Path>> {
        if let Some(path) = self.project_file()? {
            bail!(
                "{command} reads no project configuration ({}); --config takes a Zenoh configuration (.json5)",
                path.display()
            );
        }
        if !self.overrides.is_empty() {
            bail!("{command} reads no project configuration: --set has nothing to set");
        }
        self.zenoh_file()
    }

    /// Refuses a Zenoh configuration where none is used.
    pub fn refuse_zenoh_file(&self, command: &str) -> anyhow::Result<()> {
        if let Some(path) = self.zenoh_file()? {
            bail!(
                "{command} runs in one process and uses no Zenoh configuration ({})",
                path.display()
            );
        }
        Ok(())
    }
}

impl ToArgs for ConfigSources {
    fn to_args(&self) -> Vec<String> {
        let files = self
            .files
            .iter()
            .map(|f| format!("--config={}", f.display()));
        let sets = self.overrides.iter().map(|item| format!("--set={item}"));
        files.chain(sets).collect()
    }
}

/// Which learning schedule a trial follows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Learning {
    /// RLNNs off for the whole trial (the baseline).
    Off,
    /// Learning for the whole trial (the Monte Carlo setting).
    On,
    /// The paper's typical trial: off 0-10 s, learning 10-110 s, frozen after.
    Typical,
    /// Weights fixed for the whole trial (with `--load-weights`: a trained controller).
    Frozen,
}

impl Learning {
    /// Every schedule.
    pub const ALL: [Learning; 4] = [
        Learning::Off,
        Learning::On,
        Learning::Typical,
        Learning::Frozen,
    ];

    /// The value's name on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Learning::Off => "off",
            Learning::On => "on",
            Learning::Typical => "typical",
            Learning::Frozen => "frozen",
        }
    }
}

/// The schedule, duration and seed of a trial (each `None`: the configuration's).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Schedule {
    /// The learning schedule.
    pub learning: Option<Learning>,
    /// Simulated duration (s).
    pub duration: Option<f64>,
    /// Seed of the trial.
    pub seed: Option<u64>,
}

impl ToArgs for Schedule {
    fn to_args(&self) -> Vec<String> {
        let mut args = Vec::new();
        if let Some(learning) = self.learning {
            args.push(format!("--learning={}", learning.name()));
        }
        if let Some(duration) = self.duration {
            args.push(format!("--duration={duration}"));
        }
        if let Some(seed) = self.seed {
            args.push(format!("--seed={seed}"));
        }
        args
    }
}

impl Schedule {
    /// `config` with the schedule, duration and seed asked for.
    pub fn apply(&self, mut config: Config) -> anyhow::Result<Config> {
        if let Some(learning) = self.learning {
            config.trial.phases = match learning {
                Learning::Off => TrialConfig::constant_phases(Mode::Off),
                Learning::On => TrialConfig::constant_phases(Mode::Learning),
                Learning::Typical => TrialConfig::typical_phases(),
                Learning::Frozen => TrialConfig::constant_phases(Mode::Frozen),
            };
        }
        if let Some(duration) = self.duration {
            config.trial.duration_s = duration;
            config.trial.metrics_window_s = config.trial.metrics_window_s.min(duration);
        }
        if let Some(seed) = self.seed {
            config.trial.seed = seed;
        }
        config.validate().context("invalid trial arguments")?;
        Ok(config)
    }
}
