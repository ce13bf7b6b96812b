//! The project configuration: one TOML file (`launch/paper.toml`), the same
//! values built in as defaults, `section.key=value` overrides, and validation
//! that names the key and what was expected.
//!
//! Every process of the system reads its settings through [`Config::load`], so a
//! plant, two agents and a supervisor started from the same file and overrides
//! agree on every number.

mod validate;

use hmc_agent::{AgentId, AgentParams, Mode};
use hmc_plant::{ObjectParams, PlantParams, Trajectory};
pub use hmc_safety::{Faults, Limits};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Everything a trial needs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
pub struct Config {
    /// The two actuators, the object, geometry and timing.
    pub plant: PlantParams,
    /// Settings shared by both RLNNs.
    pub agent: AgentParams,
    /// The desired object path.
    pub trajectory: Trajectory,
    /// Duration, phases and metrics window of a trial.
    pub trial: TrialConfig,
    /// The limits every tick is checked against, and the safe hold after a trip.
    pub safety: Limits,
    /// Faults the simulated plant injects (none by default).
    pub faults: Faults,
}

/// From `start_s` on (until the next phase), the agents run in `mode`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Phase {
    /// Start of the phase (s).
    pub start_s: f64,
    /// What the agents do during it.
    pub mode: Mode,
}

/// Duration, learning schedule and metrics window of one trial.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrialConfig {
    /// Simulated duration (s).
    pub duration_s: f64,
    /// Metrics are taken over the last `metrics_window_s` seconds.
    pub metrics_window_s: f64,
    /// Seed of the trial (agent `i` uses stream `i` of it).
    pub seed: u64,
    /// Phases in order of start time; the first starts at 0.
    pub phases: Vec<Phase>,
    /// A sudden change of the object's parameters during the trial (none by default).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub object_change: Option<ObjectChange>,
    /// Agents switched off for the whole trial, whatever the phase (`dx = 0`, no
    /// learning), e.g. `[2]`: the baseline controller on that actuator.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub switched_off: Vec<AgentId>,
}

impl Default for TrialConfig {
    fn default() -> Self {
        Self {
            duration_s: 120.0,
            metrics_window_s: 10.0,
            seed: 0,
            phases: Self::typical_phases(),
            object_change: None,
            switched_off: Vec::new(),
        }
    }
}

/// A sudden change of the object in the middle of a trial: from the control
/// tick nearest `at_s` on, the given parameters replace those of
/// `plant.object` (the others, and the length, stay). The plant's state is kept.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObjectChange {
    /// When the object changes (s); it takes effect at the tick nearest this time.
    pub at_s: f64,
    /// New mass `M` (kg), if it changes.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mass_kg: Option<f64>,
    /// New contact stiffness `k` (N/m), if it changes.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stiffness_n_per_m: Option<f64>,
    /// New contact damping `d` (N s/m), if it changes.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub damping_n_s_per_m: Option<f64>,
}

impl ObjectChange {
    /// The control tick at which the change takes effect (the tick nearest `at_s`).
    pub fn tick(&self, control_rate_hz: f64) -> u64 {
        (self.at_s * control_rate_hz).round() as u64
    }

    /// `object` with the changed parameters replaced.
    pub fn applied_to(&self, object: &ObjectParams) -> ObjectParams {
        ObjectParams {
            mass_kg: self.mass_kg.unwrap_or(object.mass_kg),
            stiffness_n_per_m: self.stiffness_n_per_m.unwrap_or(object.stiffness_n_per_m),
            damping_n_s_per_m: self.damping_n_s_per_m.unwrap_or(object.damping_n_s_per_m),
            length_m: object.length_m,
        }
    }
}

/// The object change of a trial, resolved: apply `object` to the plant just
/// before the observation of control tick `tick`.
#[derive(Debug, Clone, PartialEq)]
pub struct ScheduledObjectChange {
    /// Control tick at which the new object acts (its forces are the first read).
    pub tick: u64,
    /// The object from that tick on.
    pub object: ObjectParams,
}

impl TrialConfig {
    /// The paper's typical trial (Figs. 5-6): off 0-10 s, learning 10-110 s,
    /// frozen 110-120 s.
    pub fn typical_phases() -> Vec<Phase> {
        vec![
            Phase {
                start_s: 0.0,
                mode: Mode::Off,
            },
            Phase {
                start_s: 10.0,
                mode: Mode::Learning,
            },
            Phase {
                start_s: 110.0,
                mode: Mode::Frozen,
            },
        ]
    }

    /// One phase for the whole trial.
    pub fn constant_phases(mode: Mode) -> Vec<Phase> {
        vec![Phase { start_s: 0.0, mode }]
    }

    /// Agents' mode at time `t_s`.
    pub fn mode_at(&self, t_s: f64) -> Mode {
        self.phases
            .iter()
            .rev()
            .find(|phase| phase.start_s <= t_s)
            .map_or(Mode::Off, |phase| phase.mode)
    }

    /// Agents' mode at control tick `tick` (phases begin at the tick nearest
    /// their start time, so no rounding of `tick / rate` can shift a boundary).
    pub fn mode_at_tick(&self, tick: u64, control_rate_hz: f64) -> Mode {
        self.phases
            .iter()
            .rev()
            .find(|phase| (phase.start_s * control_rate_hz).round() as u64 <= tick)
            .map_or(Mode::Off, |phase| phase.mode)
    }

    /// Each agent's mode at control tick `tick`: the phase's, or off for an
    /// agent in [`TrialConfig::switched_off`].
    pub fn modes_at_tick(&self, tick: u64, control_rate_hz: f64) -> [Mode; 2] {
        let phase = self.mode_at_tick(tick, control_rate_hz);
        AgentId::BOTH.map(|id| {
            if self.switched_off.contains(&id) {
                Mode::Off
            } else {
                phase
            }
        })
    }

    /// Number of control ticks in the trial at `control_rate_hz`.
    pub fn ticks(&self, control_rate_hz: f64) -> u64 {
        (self.duration_s * control_rate_hz).round() as u64
    }

    /// The metrics window `[duration - window, duration)` (s).
    pub fn window_s(&self) -> [f64; 2] {
        [self.duration_s - self.metrics_window_s, self.duration_s]
    }
}

/// Why a configuration was refused.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("cannot read config file {path}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The file is not valid TOML.
    #[error("config file {path} is not valid TOML: {message}")]
    Syntax {
        /// The file.
        path: PathBuf,
        /// The parser's message, with line and column.
        message: String,
    },
    /// An override is not of the form `section.key=value`.
    #[error("override `{text}`: {message}")]
    Override {
        /// The override as given.
        text: String,
        /// What is wrong.
        message: String,
    },
    /// A key is unknown or its value of the wrong type.
    #[error("config key `{key}`{origin}: {message}")]
    Type {
        /// Dotted path of the key (or of its section for an unknown key).
        key: String,
        /// ` in FILE` when a file was read.
        origin: String,
        /// What serde expected.
        message: String,
    },
    /// A value is of the right type but impossible.
    #[error("config key `{key}` = {found}: expected {expected}")]
    Invalid {
        /// Dotted path of the key.
        key: String,
        /// What was expected.
        expected: String,
        /// The value found.
        found: String,
    },
}

impl Config {
    /// The paper's setup with the typical trial: exactly what `launch/paper.toml` holds.
    pub fn paper() -> Self {
        Self::default()
    }

    /// Reads `file` (or starts from the built-in paper defaults when `None`),
    /// applies `overrides` (`section.key=value`, the value in TOML syntax; a bare
    /// word is taken as a string), and validates the result.
    ///
    /// The file and the overrides are merged into the defaults at any depth: a
    /// table with one key changes that key alone. A table whose `kind` names
    /// another variant (`trajectory.kind = "start-stop"`) starts from that
    /// variant's defaults instead.
    pub fn load(file: Option<&Path>, overrides: &[String]) -> Result<Self, ConfigError> {
        let given = match file {
            Some(path) => {
                let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
                    path: path.to_path_buf(),
                    source,
                })?;
                text.parse::<toml::Table>()
                    .map_err(|e| ConfigError::Syntax {
                        path: path.to_path_buf(),
                        message: e.to_string(),
                    })?
            }
            None => toml::Table::new(),
        };
        let mut table = defaults_table();
        merge(&mut table, given);
        let origin = file
            .map(|p| format!(" in {}", p.display()))
            .unwrap_or_default();
        Self::from_table(table, overrides, &origin)
    }

    /// This configuration with `overrides` applied, as [`Config::load`]
    /// applies them, and validated.
    pub fn with_overrides(&self, overrides: &[String]) -> Result<Self, ConfigError> {
        match toml::Value::try_from(self) {
            Ok(toml::Value::Table(table)) => Self::from_table(table, overrides, ""),
            _ => unreachable!("a config always serializes to a table"),
        }
    }

    /// `table` with `overrides` merged in, read and validated (`origin` names
    /// the file the table came from, for the errors).
    fn from_table(
        mut table: toml::Table,
        overrides: &[String],
        origin: &str,
    ) -> Result<Self, ConfigError> {
        let mut set = toml::Table::new();
        for text in overrides {
            apply_override(&mut set, text)?;
        }
        merge(&mut table, set);
        let config: Config =
            serde_path_to_error::deserialize(toml::Value::Table(table)).map_err(|e| {
                ConfigError::Type {
                    key: e.path().to_string(),
                    origin: origin.to_string(),
                    message: e.inner().to_string(),
                }
            })?;
        config.validate()?;
        Ok(config)
    }

    /// The trial's object change, if any, as the tick and the new object: the
    /// one schedule that the in-process trial and the distributed plant both follow.
    pub fn scheduled_object_change(&self) -> Option<ScheduledObjectChange> {
        self.trial
            .object_change
            .as_ref()
            .map(|change| ScheduledObjectChange {
                tick: change.tick(self.plant.control_rate_hz),
                object: change.applied_to(&self.plant.object),
            })
    }

    /// This configuration as TOML text (what a process hands another).
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("a config always serializes")
    }

    /// Parses TOML text produced by [`Config::to_toml`] (or written by hand) and validates it.
    pub fn from_toml(text: &str) -> Result<Self, ConfigError> {
        let config: Config = toml::from_str(text).map_err(|e| ConfigError::Type {
            key: String::new(),
            origin: String::new(),
            message: e.to_string(),
        })?;
        config.validate()?;
        Ok(config)
    }
}

/// Where two TOML values first differ (keys in order): the dotted key and
/// both values as TOML text (`(not set)` for a missing key).
pub fn first_difference(old: &toml::Value, new: &toml::Value) -> Option<(String, String, String)> {
    difference_at("", old, new)
}

fn difference_at(
    path: &str,
    old: &toml::Value,
    new: &toml::Value,
) -> Option<(String, String, String)> {
    let shown = |value: Option<&toml::Value>| {
        value.map_or_else(|| "(not set)".to_string(), toml::Value::to_string)
    };
    match (old, new) {
        (toml::Value::Table(a), toml::Value::Table(b)) => {
            let keys: std::collections::BTreeSet<&String> = a.keys().chain(b.keys()).collect();
            keys.into_iter().find_map(|key| {
                let inner = if path.is_empty() {
                    key.clone()
                } else {
                    format!("{path}.{key}")
                };
                match (a.get(key), b.get(key)) {
                    (Some(x), Some(y)) => difference_at(&inner, x, y),
                    (x, y) => Some((inner, shown(x), shown(y))),
                }
            })
        }
        _ if old == new => None,
        _ => Some((path.to_string(), old.to_string(), new.to_string())),
    }
}

/// The built-in defaults as a TOML table.
fn defaults_table() -> toml::Table {
    match toml::Value::try_from(Config::default()) {
        Ok(toml::Value::Table(table)) => table,
        _ => unreachable!("a config always serializes to a table"),
    }
}

/// The defaults of the variant a tagged table names (`kind = "..."`), if it is
/// one of the configuration's tagged enums.
fn variant_defaults(kind: &str) -> Option<toml::Table> {
    let trajectory = match kind {
        "sinusoid" => Trajectory::paper_sinusoid(),
        "start-stop" => Trajectory::paper_start_stop(),
        _ => return None,
    };
    match toml::Value::try_from(trajectory) {
        Ok(toml::Value::Table(table)) => Some(table),
        _ => None,
    }
}

/// Merges `from` into `into` at any depth: tables merge key by key, any other
/// value (arrays too) replaces what was there. A table that switches `kind`
/// starts from the defaults of the new variant (or from nothing).
fn merge(into: &mut toml::Table, from: toml::Table) {
    if let Some(kind) = from.get("kind").and_then(toml::Value::as_str) {
        if into.get("kind").and_then(toml::Value::as_str) != Some(kind) {
            *into = variant_defaults(kind).unwrap_or_default();
        }
    }
    for (key, value) in from {
        match (into.get_mut(&key), value) {
            (Some(toml::Value::Table(old)), toml::Value::Table(new)) => merge(old, new),
            (_, value) => {
                into.insert(key, value);
            }
        }
    }
}

/// Sets `section.key=value` in `table`, creating sections as needed.
fn apply_override(table: &mut toml::Table, text: &str) -> Result<(), ConfigError> {
    let fail = |message: &str| ConfigError::Override {
        text: text.to_string(),
        message: message.to_string(),
    };
    let (key, raw) = text
        .split_once('=')
        .ok_or_else(|| fail("expected section.key=value"))?;
    let path: Vec<&str> = key.trim().split('.').map(str::trim).collect();
    if path.iter().any(|part| part.is_empty()) {
        return Err(fail("empty key component; expected section.key=value"));
    }
    let raw = raw.trim();
    let value = format!("value = {raw}")
        .parse::<toml::Table>()
        .ok()
        .and_then(|mut t| t.remove("value"))
        .unwrap_or_else(|| toml::Value::String(raw.to_string()));
    let (last, sections) = path.split_last().expect("at least one component");
    let mut current = table;
    for section in sections {
        let entry = current
            .entry(section.to_string())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
        current = entry
            .as_table_mut()
            .ok_or_else(|| fail(&format!("`{section}` is a value, not a section")))?;
    }
    current.insert(last.to_string(), value);
    Ok(())
}

#[cfg(test)]
mod tests;
