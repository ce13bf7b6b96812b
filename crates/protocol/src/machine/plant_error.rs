//! Why a plant run stops: the errors of [`PlantRun`](super::PlantRun).

use super::{Conflict, MembershipError};
use crate::{AgentId, SessionId};
use std::time::Duration;

/// Why a plant run stopped.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlantError {
    /// No ready report from these agents in time.
    #[error("no ready report from {} within {secs:.0} s: is it running and connected to the plant?", names(.missing))]
    NotReady {
        /// The agents without a report.
        missing: Vec<AgentId>,
        /// The wait (s).
        secs: f64,
    },
    /// No go in time.
    #[error("no go from the supervisor within {secs:.0} s")]
    NoGo {
        /// The wait (s).
        secs: f64,
    },
    /// The supervisor stopped the run.
    #[error("stopped by the supervisor {}: {reason}", at(*.tick))]
    Stopped {
        /// The tick, once ticking.
        tick: Option<u64>,
        /// The supervisor's reason.
        reason: String,
    },
    /// The holder of an agent's role went away.
    #[error("agent {agent} went away (its liveliness token was dropped) {}", at(*.tick))]
    AgentLeft {
        /// The agent.
        agent: AgentId,
        /// The tick, once ticking.
        tick: Option<u64>,
    },
    /// The supervisor's liveliness token was dropped: nobody records the run
    /// or will stop it.
    #[error("the supervisor (session {session}) went away (its liveliness token was dropped) {}: the run stops", at(*.tick))]
    SupervisorLeft {
        /// The supervisor's session.
        session: SessionId,
        /// The tick, once ticking.
        tick: Option<u64>,
    },
    /// Another process claims an agent's role before the run began.
    #[error("{0}: the run does not start")]
    Contested(MembershipError),
    /// Two different messages where the run keeps one.
    #[error("{0}")]
    Conflict(Box<Conflict>),
    /// Lockstep: no correction in time.
    #[error("{} silent: no correction for tick {tick} within {} ms", names(.agents), .timeout.as_millis())]
    Silent {
        /// The silent agents.
        agents: Vec<AgentId>,
        /// The tick.
        tick: u64,
        /// The tick timeout.
        timeout: Duration,
    },
}

fn names(ids: &[AgentId]) -> String {
    ids.iter()
        .map(|id| format!("agent {id}"))
        .collect::<Vec<_>>()
        .join(" and ")
}

fn at(tick: Option<u64>) -> String {
    tick.map_or("before the run began".to_string(), |t| {
        format!("at tick {t}")
    })
}
