//! The experiments, pure: the trial loop that steps the plant and both agents
//! (one trial, or a batch in SIMD lanes), the metrics the paper reports, its
//! studies and figures' data, the robustness studies and the Gymnasium
//! environment core. No I/O: the `hmc` binary writes files and talks to the
//! other processes.

pub mod batch;
pub mod env;
pub mod experiments;
pub mod metrics;
pub mod paper;
pub mod robustness;
pub mod tick;
pub mod trial;

pub use experiments::{Distribution, StudySummary, TrialOutcome};
pub use metrics::{MetricsAccumulator, WindowMetrics};
pub use tick::{Guard, TickModes, TickSequence};
pub use trial::{
    fresh_agents, run_trial, run_trial_with_agents, TickRecord, TrialRecorder, TrialSummary,
    AGENT_IDS,
};
