//! What the robustness studies run: the plan, its checks, the object's
//! parameters it scales, and why a study could not be run.

use hmc_config::{Config, ConfigError, ObjectChange};
use hmc_plant::ObjectParams;
use serde::{Deserialize, Serialize};

/// Why a study could not be run.
#[derive(Debug, thiserror::Error)]
pub enum RobustnessError {
    /// The plan itself is impossible.
    #[error("robustness plan: `{field}` = {found}: expected {expected}")]
    Plan {
        /// The field of [`RobustnessPlan`].
        field: &'static str,
        /// What was expected.
        expected: String,
        /// The value found.
        found: String,
    },
    /// A configuration derived from the base configuration is invalid (the
    /// base configuration names the key).
    #[error("{what}")]
    Config {
        /// Which cell or change.
        what: String,
        /// The validation error.
        #[source]
        source: ConfigError,
    },
}

/// One of the object's parameters that the studies scale.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ObjectParameter {
    /// Mass `M`.
    Mass,
    /// Contact stiffness `k`.
    Stiffness,
    /// Contact damping `d`.
    Damping,
}

impl ObjectParameter {
    /// All three, in the order mass, stiffness, damping.
    pub const ALL: [Self; 3] = [Self::Mass, Self::Stiffness, Self::Damping];

    /// The parameter's name as written in the outputs.
    pub fn name(self) -> &'static str {
        match self {
            Self::Mass => "mass",
            Self::Stiffness => "stiffness",
            Self::Damping => "damping",
        }
    }

    /// `object` with this parameter multiplied by `factor`.
    pub fn scaled(self, object: &ObjectParams, factor: f64) -> ObjectParams {
        let mut object = object.clone();
        match self {
            Self::Mass => object.mass_kg *= factor,
            Self::Stiffness => object.stiffness_n_per_m *= factor,
            Self::Damping => object.damping_n_s_per_m *= factor,
        }
        object
    }

    /// The change at `at_s` that multiplies this parameter of `object` by `factor`.
    pub fn change(self, object: &ObjectParams, at_s: f64, factor: f64) -> ObjectChange {
        let scaled = self.scaled(object, factor);
        ObjectChange {
            at_s,
            mass_kg: (self == Self::Mass).then_some(scaled.mass_kg),
            stiffness_n_per_m: (self == Self::Stiffness).then_some(scaled.stiffness_n_per_m),
            damping_n_s_per_m: (self == Self::Damping).then_some(scaled.damping_n_s_per_m),
        }
    }
}

/// What the robustness studies run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RobustnessPlan {
    /// Learning trials per grid cell and per change (seeds `0..trials`).
    pub trials: u64,
    /// Factors on Table II's mass for the grid.
    pub mass_factors: Vec<f64>,
    /// Factors on Table II's contact stiffness for the grid.
    pub stiffness_factors: Vec<f64>,
    /// Factors on Table II's contact damping for the grid.
    pub damping_factors: Vec<f64>,
    /// When the object changes in the sudden-change study (s).
    pub change_at_s: f64,
    /// Factors of the sudden changes, each applied to each parameter in turn.
    pub change_factors: Vec<f64>,
    /// Learning counts as stable only if the mean RMS interaction force after
    /// learning is below this fraction of the baseline's.
    pub stable_ratio: f64,
}

impl Default for RobustnessPlan {
    /// The study of the reproduction: mass x {0.25, 0.5, 1, 2, 4}, stiffness and
    /// damping x {0.5, 1, 2}; changes x {0.25, 0.5, 2, 4} at 60 s; 20 trials;
    /// stable below 50 % of the baseline.
    fn default() -> Self {
        Self {
            trials: 20,
            mass_factors: vec![0.25, 0.5, 1.0, 2.0, 4.0],
            stiffness_factors: vec![0.5, 1.0, 2.0],
            damping_factors: vec![0.5, 1.0, 2.0],
            change_at_s: 60.0,
            change_factors: vec![0.25, 0.5, 2.0, 4.0],
            stable_ratio: 0.5,
        }
    }
}

impl RobustnessPlan {
    /// The grid's cells as `(mass, stiffness, damping)` factors, damping fastest.
    pub fn grid_factors(&self) -> Vec<[f64; 3]> {
        let mut cells = Vec::new();
        for &m in &self.mass_factors {
            for &k in &self.stiffness_factors {
                for &d in &self.damping_factors {
                    cells.push([m, k, d]);
                }
            }
        }
        cells
    }

    /// The sudden changes: first the unchanged control (`None`, factor 1), then
    /// every factor for the mass, the stiffness and the damping in turn.
    pub fn changes(&self) -> Vec<(Option<ObjectParameter>, f64)> {
        let mut changes = vec![(None, 1.0)];
        for parameter in ObjectParameter::ALL {
            changes.extend(self.change_factors.iter().map(|&f| (Some(parameter), f)));
        }
        changes
    }

    /// Trials the grid runs, baselines included.
    pub fn grid_trials(&self) -> u64 {
        self.grid_factors().len() as u64 * (self.trials + 1)
    }

    /// Trials the sudden-change study runs, baselines included.
    pub fn change_trials(&self) -> u64 {
        self.changes().len() as u64 * (self.trials + 1)
    }

    /// Checks the plan against the base configuration.
    pub fn check(&self, config: &Config) -> Result<(), RobustnessError> {
        let fail = |field, expected: &str, found: String| RobustnessError::Plan {
            field,
            expected: expected.to_string(),
            found,
        };
        if self.trials == 0 {
            return Err(fail("trials", "at least 1", "0".into()));
        }
        for (field, factors) in [
            ("mass_factors", &self.mass_factors),
            ("stiffness_factors", &self.stiffness_factors),
            ("damping_factors", &self.damping_factors),
            ("change_factors", &self.change_factors),
        ] {
            if let Some(bad) = factors.iter().find(|f| !(f.is_finite() && **f > 0.0)) {
                return Err(fail(field, "finite factors > 0", bad.to_string()));
            }
        }
        if !(self.stable_ratio.is_finite() && self.stable_ratio > 0.0) {
            return Err(fail(
                "stable_ratio",
                "a finite number > 0",
                self.stable_ratio.to_string(),
            ));
        }
        let window = config.trial.metrics_window_s;
        let duration = config.trial.duration_s;
        let at = self.change_at_s;
        if !(at.is_finite() && at >= window && at + window <= duration) {
            return Err(fail(
                "change_at_s",
                &format!(
                    "a time with a whole metrics window ({window} s) before it and after it, \
                     within the {duration}-s trial"
                ),
                at.to_string(),
            ));
        }
        Ok(())
    }
}
