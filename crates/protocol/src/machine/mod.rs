//! The protocol of a run, as pure state machines: no sockets, no threads, no
//! clock of their own. The caller feeds each machine what arrived (with the
//! time it arrived), takes its outputs from `poll(now)` and calls it again by
//! `timeout()`; the node processes of `hmc` only move Zenoh samples in and
//! publications out. Every edge of the protocol is therefore testable here,
//! without a network (see the tests of each machine and `tests.rs`).
//!
//! | machine | where it runs | what it decides |
//! |---|---|---|
//! | [`Membership`] | supervisor, plant | which session holds each role; refuses a second claimant |
//! | [`SupervisorRun`] | supervisor | start-up handshake, tick assembly, stalls, interruption, the wait for the agents' end reports |
//! | [`PlantRun`] | plant | agents' ready reports, go, tick gating, correction acceptance, real-time deadlines, `dx = 0` for a missed one |
//! | [`PlantIdle`] | plant | between runs: which command starts the next run, stop, the last supervisor's departure, a start naming another plant |
//! | [`AgentMachine`] | agent | start, ready, which force samples to answer, the end report, stop |
//! | [`Ledger`] | Monte Carlo coordinator | which worker holds which seeds, what waits again, which outcome counts |
//!
//! A run, as every process sees it (states in `docs/protocol.md`):
//!
//! 1. Every process declares its liveliness token `NS/alive/<role>/<session>`.
//!    The supervisor waits until each role has exactly one claimant; a second
//!    claimant of a role stops it with an error naming both sessions.
//! 2. The supervisor repeats `Start(RunSpec)` (which names the members) every
//!    250 ms. Each agent prepares and reports `Ready`; the plant reports `Ready`
//!    once both agents' reports reached it directly.
//! 3. `Go`. The plant publishes the forces and state of tick 0, waits for both
//!    corrections (lockstep) or until half a period has passed (real time),
//!    integrates, and so on. Every receiver accepts a run's messages only from
//!    the session that holds the sender's role.
//! 4. The plant reports `Done` (or `Failed`). Once every tick is recorded the
//!    supervisor asks the agents for their end reports (`Report`, repeated
//!    every 250 ms) and waits a bounded time for each one's `AgentDone` (its
//!    refusals of the run); an agent that does not answer is named, not
//!    waited for. Then it sends `Stop` (or the next run's `Start`).

mod agent;
mod ledger;
mod membership;
mod plant;
mod plant_idle;
mod supervisor;
#[cfg(test)]
mod tests;

pub use agent::{AgentEvent, AgentMachine, Answer};
pub use ledger::Ledger;
pub use membership::{Membership, MembershipError};
pub use plant::{PlantError, PlantFigures, PlantInput, PlantOutput, PlantRun, PlantSetup};
pub use plant_idle::{PlantIdle, PlantIdleError, PlantIdleOutput};
pub use supervisor::{
    AssembledTick, SupervisorError, SupervisorInput, SupervisorOutput, SupervisorRun,
    SupervisorSetup,
};

use crate::Refusals;
use std::collections::BTreeMap;

/// Refused inputs by cause. A machine reports the first refusal of each cause
/// as an output (for the log) and counts the rest.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Tally {
    counts: BTreeMap<String, u64>,
}

impl Tally {
    /// Counts one refusal; true if it is the first of its cause.
    pub fn add(&mut self, cause: &str) -> bool {
        let count = self.counts.entry(cause.to_string()).or_insert(0);
        *count += 1;
        *count == 1
    }

    /// Refusals so far.
    pub fn total(&self) -> u64 {
        self.counts.values().sum()
    }

    /// Count of one cause.
    pub fn count(&self, cause: &str) -> u64 {
        self.counts.get(cause).copied().unwrap_or(0)
    }

    /// The counts, as reports carry them.
    pub fn to_refusals(&self) -> Vec<Refusals> {
        self.counts
            .iter()
            .map(|(cause, &count)| Refusals {
                cause: cause.clone(),
                count,
            })
            .collect()
    }
}

/// A refusal worth a log line: the first of its cause.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Refused {
    /// The cause (the key of the tally).
    pub cause: String,
    /// What exactly was refused.
    pub detail: String,
}
