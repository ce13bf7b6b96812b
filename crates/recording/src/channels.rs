//! The recording's channels: the wire's messages on their keys, and two of
//! the supervisor's own (the tick row and the safety events). The writer and
//! the reader both take the topics from here.

use hmc_experiments::TickRecord;
use hmc_protocol::{AgentId, Keys};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// A channel of the recording.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Channel {
    /// [`hmc_protocol::PlantState`] on `NS/plant/state`.
    State,
    /// [`hmc_protocol::ForceSample`] on `NS/plant/force/I`.
    Force(AgentId),
    /// [`hmc_protocol::Correction`] on `NS/agent/I/correction`.
    Correction(AgentId),
    /// [`TraceRow`] on `NS/supervisor/tick`.
    Tick,
    /// [`SafetyEvent`] on `NS/supervisor/safety`.
    Safety,
}

impl Channel {
    /// Every channel, in the order the writer adds them.
    pub const ALL: [Channel; 7] = [
        Channel::State,
        Channel::Force(AgentId::One),
        Channel::Force(AgentId::Two),
        Channel::Correction(AgentId::One),
        Channel::Correction(AgentId::Two),
        Channel::Tick,
        Channel::Safety,
    ];

    /// Its topic under `keys`' namespace.
    pub fn topic(self, keys: &Keys) -> String {
        match self {
            Channel::State => keys.plant_state(),
            Channel::Force(id) => keys.force(id),
            Channel::Correction(id) => keys.correction(id),
            Channel::Tick => format!("{}/supervisor/tick", keys.namespace()),
            Channel::Safety => format!("{}/supervisor/safety", keys.namespace()),
        }
    }

    /// The channel of `topic` under `keys`' namespace, if it is one.
    pub fn of_topic(topic: &str, keys: &Keys) -> Option<Channel> {
        Self::ALL.into_iter().find(|c| c.topic(keys) == topic)
    }
}

/// One control tick of a trace (`--trace FILE.csv`, ticks.csv and the
/// recording's tick channel), 100 Hz. Reads back from the CSV too
/// (`Deserialize`), for drawing figures from a recorded trace.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct TraceRow {
    /// Time (s).
    pub t_s: f64,
    /// Agents' mode.
    pub mode: String,
    /// Desired object position (m).
    pub x_m_desired_m: f64,
    /// Object position (m).
    pub x_m_m: f64,
    /// Force sensor 1 (N).
    pub f1_n: f64,
    /// Force sensor 2 (N).
    pub f2_n: f64,
    /// Internal force (N).
    pub internal_n: f64,
    /// Agent 1 correction (mm).
    pub dx1_mm: f64,
    /// Agent 1 control net output (mm).
    pub mu1_mm: f64,
    /// Agent 1 exploration width (mm).
    pub sigma1_mm: f64,
    /// Agent 1 reward.
    pub r1: f64,
    /// Agent 1 reward estimate.
    pub r_hat1: f64,
    /// Agent 2 correction (mm).
    pub dx2_mm: f64,
    /// Agent 2 control net output (mm).
    pub mu2_mm: f64,
    /// Agent 2 exploration width (mm).
    pub sigma2_mm: f64,
    /// Agent 2 reward.
    pub r2: f64,
    /// Agent 2 reward estimate.
    pub r_hat2: f64,
    /// Whether the plant held actuator 1 at `dx = 0` (real time: agent 1 missed
    /// its deadline); `dx1_mm` is then 0, what the plant applied.
    #[serde(default)]
    pub held1: bool,
    /// The same for actuator 2.
    #[serde(default)]
    pub held2: bool,
    /// Whether the tick is in the safe hold after a safety stop (both dx = 0,
    /// the reference standing still).
    #[serde(default)]
    pub hold: bool,
}

impl TraceRow {
    /// The row of `tick`, whose actuators the plant held at 0 as `held` says.
    pub fn of(r: &TickRecord, held: [bool; 2]) -> Self {
        let o = &r.observation;
        let [a1, a2] = r.agents;
        Self {
            t_s: o.time_s,
            mode: r.mode.name().to_string(),
            x_m_desired_m: o.desired_position_m,
            x_m_m: o.object_position_m,
            f1_n: o.forces.f1_n,
            f2_n: o.forces.f2_n,
            internal_n: o.forces.internal_n(),
            dx1_mm: a1.dx_mm,
            mu1_mm: a1.mu_mm,
            sigma1_mm: a1.sigma_mm,
            r1: a1.reward,
            r_hat1: a1.reward_estimate,
            dx2_mm: a2.dx_mm,
            mu2_mm: a2.mu_mm,
            sigma2_mm: a2.sigma_mm,
            r2: a2.reward,
            r_hat2: a2.reward_estimate,
            held1: held[0],
            held2: held[1],
            hold: r.hold,
        }
    }
}

impl From<&TickRecord> for TraceRow {
    /// The row of a lockstep tick (no actuator held).
    fn from(r: &TickRecord) -> Self {
        Self::of(r, [false; 2])
    }
}

/// What a [`SafetyEvent`] marks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum SafetyEventKind {
    /// The first tick of the safe hold.
    Trip,
    /// A further tick of the hold.
    Hold,
    /// The run's safety record, after its last tick.
    Record,
}

/// A message of the recording's safety channel: the trip (the first tick of
/// the safe hold), each further tick of the hold, and at the end the run's
/// safety record (tripped or not).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SafetyEvent {
    /// The tick (for the record: the tick count of the run).
    pub tick: u64,
    /// Its simulated time (s).
    pub t_s: f64,
    /// `trip`, `hold` or `record`.
    pub event: SafetyEventKind,
    /// The run's safety record (the `record` event only).
    pub record: Option<hmc_safety::SafetyReport>,
}
