//! Robustness of the learning coordination to the object: the tests that the
//! paper mentions at the end of section IV and leaves out "for the sake of
//! brevity".
//!
//! Two studies, both pure and in parallel over trials (rayon; results in a fixed
//! order, so the numbers do not depend on the thread count):
//!
//! - **Grid**: objects of other characteristics. Table II's mass, contact
//!   stiffness and contact damping are each scaled by a factor; every cell runs
//!   the baseline (RLNNs off) and `trials` learning trials (learning for the whole
//!   trial, seeds `0..trials`), judged over the configuration's metrics window
//!   (the last 10 s of 120 s), as the Monte Carlo study of Fig. 4 is.
//! - **Sudden changes**: learning throughout, and at `change_at_s` one parameter
//!   of the object jumps by a factor (the plant's state is kept). The RMS
//!   interaction force is taken just before the change, just after it (the
//!   transient) and at the end of the trial (re-adapted), each against the
//!   baseline run (RLNNs off) with the same change.
//!
//! What "stable" means is fixed in advance, in [`RobustnessPlan::stable_ratio`]
//! and the docs of [`GridCell::stable`] and [`ChangeResult::stable`].

mod changes;
mod grid;
mod plan;
mod study;
#[cfg(test)]
mod tests;

pub use changes::{ChangeResult, ChangeWindow};
pub use grid::GridCell;
pub use plan::{ObjectParameter, RobustnessError, RobustnessPlan};
pub use study::{in_process, TrialFn};

use crate::experiments::safety_total;
use hmc_config::Config;
use hmc_plant::ObjectParams;
use hmc_safety::Margins;
use serde::{Deserialize, Serialize};
use study::Study;

/// Everything the robustness studies found (written as `robustness.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RobustnessReport {
    /// What was run.
    pub plan: RobustnessPlan,
    /// The nominal object (Table II, or the configuration's).
    pub nominal_object: ObjectParams,
    /// Duration of every trial (s).
    pub duration_s: f64,
    /// Length of the metrics windows (s).
    pub window_s: f64,
    /// The grid of objects, mass slowest, damping fastest.
    pub grid: Vec<GridCell>,
    /// The sudden changes, the unchanged control first.
    pub changes: Vec<ChangeResult>,
}

impl RobustnessReport {
    /// The grid cells where learning is not stable.
    pub fn unstable_cells(&self) -> impl Iterator<Item = &GridCell> {
        self.grid.iter().filter(|c| !c.stable)
    }

    /// The sudden changes after which learning did not settle stably.
    pub fn unstable_changes(&self) -> impl Iterator<Item = &ChangeResult> {
        self.changes.iter().filter(|c| !c.stable)
    }

    /// Trials of both studies (baselines included) the safety layer tripped,
    /// and the margins of all of them merged; `None` if no trial finished.
    pub fn safety(&self) -> (usize, Option<Margins>) {
        let cells = self.grid.iter().map(|c| (c.tripped, c.margins));
        let changes = self.changes.iter().map(|c| (c.tripped, c.margins));
        safety_total(cells.chain(changes))
    }
}

/// Runs both studies on top of `config` (its plant, agents, trajectory,
/// duration and metrics window; its phases and object change are replaced),
/// calling `on_trial` after each trial. Every trial runs through `trial` if it is
/// given (the `hmc` binary's `--distributed`), in process otherwise (the
/// learning trials [`LANES`] at a time in SIMD lanes): the numbers are the same.
pub fn run_robustness(
    config: &Config,
    plan: &RobustnessPlan,
    trial: Option<&TrialFn>,
    on_trial: &(dyn Fn() + Sync),
) -> Result<RobustnessReport, RobustnessError> {
    plan.check(config)?;
    let study = Study {
        config,
        plan,
        trial,
        on_trial,
    };
    Ok(RobustnessReport {
        plan: plan.clone(),
        nominal_object: config.plant.object.clone(),
        duration_s: config.trial.duration_s,
        window_s: config.trial.metrics_window_s,
        grid: grid::run(&study)?,
        changes: changes::run(&study)?,
    })
}
