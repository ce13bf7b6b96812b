//! The flags of the system's processes: the plant's and the agents' (the
//! binaries `hmc-plant` and `hmc-agent`), the trial's of `hmc supervise` and
//! `hmc launch`, and the real-time flags.

use super::zenoh::ZenohArgs;
use super::ConfigArgs;
use crate::cli::run_args::ScheduleArgs;
use crate::node::agent::AgentSettings;
use crate::node::plant::PlantSettings;
use crate::node::supervisor::{TrialSettings, OUT_DIR, TICK_TIMEOUT_MS, WAIT_TIMEOUT_S};
use crate::process::rt::RtSettings;
use clap::{Args, ValueEnum};
use hmc_agent::AgentId;
use hmc_protocol::Clock;
use std::path::PathBuf;

/// Arguments of `hmc-plant`.
#[derive(Debug, Args)]
pub struct PlantArgs {
    #[command(flatten)]
    pub zenoh: ZenohArgs,
    #[command(flatten)]
    pub config: ConfigArgs,
    /// How long to wait for a start (before the first run and between runs),
    /// then for the agents' ready reports and the go (s); the plant fails after it.
    #[arg(long, default_value_t = 60.0, value_parser = super::seconds)]
    pub wait_timeout: f64,
}

impl PlantArgs {
    /// The plant's settings.
    pub fn settings(&self) -> PlantSettings {
        PlantSettings {
            zenoh: self.zenoh.settings(),
            config: self.config.sources(),
            wait_timeout: self.wait_timeout,
        }
    }
}

/// Arguments of `hmc-agent`.
#[derive(Debug, Args)]
pub struct AgentArgs {
    /// Which actuator this agent drives: 1 (left) or 2 (right).
    #[arg(long)]
    pub id: AgentId,
    #[command(flatten)]
    pub zenoh: ZenohArgs,
    #[command(flatten)]
    pub config: ConfigArgs,
    /// How long to wait for the first start command (s); the agent fails
    /// after it. Between runs it waits until the plant leaves or a stop comes.
    #[arg(long, default_value_t = 60.0, value_parser = super::seconds)]
    pub wait_timeout: f64,
    /// Start the first fresh run from this checkpoint instead of the seed's
    /// weights (its net size must match `agent.hidden_units` of --config, default 10).
    #[arg(long, value_name = "FILE.hmcw")]
    pub load_weights: Option<PathBuf>,
    /// Save this agent's checkpoint here after each run (and when told to stop).
    #[arg(long, value_name = "FILE.hmcw")]
    pub save_weights: Option<PathBuf>,
    /// For the system tests only: answer every force sample this many ms late
    /// (an agent of known latency). Hidden from --help.
    #[arg(long, hide = true, default_value_t = 0, value_name = "MS")]
    pub test_answer_delay_ms: u64,
}

impl AgentArgs {
    /// The agent's settings.
    pub fn settings(&self) -> AgentSettings {
        AgentSettings {
            id: self.id,
            zenoh: self.zenoh.settings(),
            config: self.config.sources(),
            wait_timeout: self.wait_timeout,
            load_weights: self.load_weights.clone(),
            save_weights: self.save_weights.clone(),
            test_answer_delay_ms: self.test_answer_delay_ms,
        }
    }
}

/// How the plant keeps time (command-line form of [`Clock`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ClockArg {
    /// The plant waits for both corrections of every tick (deterministic).
    Lockstep,
    /// The plant ticks on the wall clock at the control rate; a correction
    /// that misses its deadline (half a period) gets dx = 0 for that tick.
    Realtime,
}

/// What a distributed trial runs and where its results go.
#[derive(Debug, Clone, PartialEq, Args)]
pub struct TrialArgs {
    #[command(flatten)]
    pub schedule: ScheduleArgs,
    /// Lockstep (default) or real time.
    #[arg(long, value_enum, default_value_t = ClockArg::Lockstep)]
    pub clock: ClockArg,
    /// Lockstep: how long the plant waits for a tick's correction before the
    /// run fails, naming the silent agent (ms).
    #[arg(long, default_value_t = TICK_TIMEOUT_MS, value_parser = clap::value_parser!(u64).range(1..))]
    pub tick_timeout_ms: u64,
    /// How long to wait for the other processes to appear and get ready (s).
    #[arg(long, default_value_t = WAIT_TIMEOUT_S, value_parser = super::seconds)]
    pub wait_timeout: f64,
    /// Directory for run.mcap, ticks.csv and summary.json.
    #[arg(long, default_value = OUT_DIR)]
    pub out: PathBuf,
    /// Print the summary as one JSON object (as `hmc simulate --json`).
    #[arg(long)]
    pub json: bool,
}

impl TrialArgs {
    /// The trial's settings (the schedule and `--json` apart).
    pub fn settings(&self) -> TrialSettings {
        TrialSettings {
            clock: match self.clock {
                ClockArg::Lockstep => Clock::Lockstep,
                ClockArg::Realtime => Clock::Realtime,
            },
            tick_timeout_ms: self.tick_timeout_ms,
            wait_timeout: self.wait_timeout,
            out: self.out.clone(),
        }
    }
}

/// The real-time flags of the plant and the agents (and `hmc launch`, which
/// passes them on).
#[derive(Debug, Clone, Copy, Default, PartialEq, Args)]
pub struct RtArgs {
    /// Run the tick-critical threads under SCHED_FIFO at this priority (1-99;
    /// needs CAP_SYS_NICE or an rtprio limit, else a warning and normal priority).
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u8).range(1..=99))]
    pub rt_priority: Option<u8>,
    /// Lock all of the process's memory in RAM (mlockall; needs CAP_IPC_LOCK or
    /// a memlock limit, else a warning).
    #[arg(long)]
    pub lock_memory: bool,
}

impl RtArgs {
    /// The real-time settings asked for.
    pub fn settings(&self) -> RtSettings {
        RtSettings {
            rt_priority: self.rt_priority,
            lock_memory: self.lock_memory,
        }
    }
}
