//! `hmc replay`: the flags of verifying, re-running and playing back a recording.

use clap::Args;
use hmc::cli::zenoh::ZenohArgs;
use hmc::cli::ConfigArgs;
use hmc::tools::replay::{ReplayAction, ReplaySettings};
use hmc_agent::AgentId;
use std::path::PathBuf;

/// Arguments of `hmc replay`.
#[derive(Debug, Args)]
#[command(group = clap::ArgGroup::new("action").required(true).args(["verify", "agent", "publish"]))]
pub struct ReplayArgs {
    /// The recording: a run's run.mcap (or the run.mcap.partial of a run that
    /// died, verified up to its last flush).
    pub file: PathBuf,
    /// Recompute the run from the recording (each agent from the recorded
    /// configuration and seed on the forces it received, the plant model on
    /// the corrections it applied) and compare every message bit for bit:
    /// exit 0 if the recording is what the processes computed, else exit 1
    /// naming the first tick, message and field that differ.
    #[arg(long)]
    pub verify: bool,
    /// With --verify: the plant is not hmc's model (a rig, another
    /// simulator): take its states as recorded and verify the agents only.
    #[arg(long, requires = "verify")]
    pub agents_only: bool,
    /// Re-run this agent (1 or 2) open loop on its recorded forces, with the
    /// --set changes, and write replay.csv and replay.png beside each other.
    #[arg(long, value_name = "I")]
    pub agent: Option<AgentId>,
    /// With --agent: change one open-loop key (agent.*, trial.seed,
    /// trial.phases, trial.switched_off), e.g. `--set agent.hidden_units=6`
    /// (repeatable). Other keys are refused: they would have changed the forces.
    #[arg(long = "set", value_name = "KEY=VALUE", requires = "agent")]
    pub set: Vec<String>,
    /// With --agent: the folder for replay.csv and replay.png.
    #[arg(long, default_value = "replay", requires = "agent")]
    pub out: PathBuf,
    /// Publish the recorded messages (force samples, corrections, the
    /// plant's tick logs) on their keys under --namespace, on their recorded
    /// spacing, for `hmc echo`, `hmc view` or Foxglove. Refused where any
    /// hmc process is alive in the namespace.
    #[arg(long)]
    pub publish: bool,
    /// With --publish: play R times as fast as recorded.
    #[arg(long, value_name = "R", default_value_t = 1.0, value_parser = factor, requires = "publish", conflicts_with = "max")]
    pub rate: f64,
    /// With --publish: as fast as possible.
    #[arg(long, requires = "publish")]
    pub max: bool,
    /// With --publish: how long to wait for a subscriber (s).
    #[arg(long, default_value_t = 10.0, value_parser = hmc::cli::seconds, requires = "publish")]
    pub wait_timeout: f64,
    #[command(flatten, next_help_heading = "Zenoh (with --publish)")]
    pub zenoh: ZenohArgs,
    #[command(flatten)]
    pub config: ConfigArgs,
}

/// A speed factor: a positive finite number.
fn factor(text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(r) if r.is_finite() && r > 0.0 => Ok(r),
        Ok(_) => Err(format!(
            "{text}: expected a positive speed factor (1 = as recorded)"
        )),
        Err(e) => Err(format!("{text}: {e}")),
    }
}

impl ReplayArgs {
    /// The settings asked for.
    pub fn settings(&self) -> ReplaySettings {
        let action = if self.verify {
            ReplayAction::Verify {
                agents_only: self.agents_only,
            }
        } else if let Some(agent) = self.agent {
            ReplayAction::WhatIf {
                agent,
                set: self.set.clone(),
                out: self.out.clone(),
            }
        } else {
            ReplayAction::Publish {
                rate: (!self.max).then_some(self.rate),
                zenoh: self.zenoh.settings(),
                config: self.config.sources(),
                wait_timeout: self.wait_timeout,
            }
        };
        ReplaySettings {
            file: self.file.clone(),
            action,
        }
    }
}
