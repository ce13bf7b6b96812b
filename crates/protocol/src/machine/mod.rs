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
mod membership;
mod plant;
mod plant_error;
mod plant_idle;
mod supervisor;
#[cfg(test)]
mod tests;

pub use agent::{AgentEvent, AgentMachine, Answer};
pub use membership::{Membership, MembershipError};
pub use plant::{PlantError, PlantFigures, PlantInput, PlantOutput, PlantRun, PlantSetup};
pub use plant_idle::{PlantIdle, PlantIdleError, PlantIdleOutput};
pub use supervisor::{
    AssembledTick, SupervisorError, SupervisorInput, SupervisorOutput, SupervisorRun,
    SupervisorSetup, REPORT_LINGER,
};

use crate::{Cause, CommandKind, Refusals, Role, RunSpec, SessionId};
use serde::Serialize;
use std::collections::BTreeMap;

/// Two different messages from one sender where a run keeps only one (of a
/// tick, or of the run's end): proof of an impostor with a copied session id,
/// or of a bug. Identical repeats are harmless; a conflict fails the run.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("two different {what} from the {role}'s session {session} for {place} (an impostor with a copied session id, or a bug): {first}, then {second}")]
pub struct Conflict {
    /// What was sent twice, e.g. `tick logs` or `corrections`.
    pub what: &'static str,
    /// The role the sender holds.
    pub role: Role,
    /// The sender's session.
    pub session: SessionId,
    /// Where, e.g. `tick 12 of run 5` or `ticks 0..39`.
    pub place: String,
    /// The first one, as far as it differs.
    pub first: String,
    /// The second one.
    pub second: String,
}

impl Conflict {
    /// The conflict of `first` and `second`, shown by their first field that
    /// differs (`dx_mm = 0.5`).
    pub fn between<M: Serialize>(
        what: &'static str,
        role: Role,
        session: SessionId,
        place: String,
        first: &M,
        second: &M,
    ) -> Self {
        let (first, second) = first_difference(first, second);
        Self {
            what,
            role,
            session,
            place,
            first,
            second,
        }
    }
}

/// The first field in which `a` and `b` differ, as `path = value` of each.
fn first_difference<M: Serialize>(a: &M, b: &M) -> (String, String) {
    fn walk(
        path: String,
        a: &serde_json::Value,
        b: &serde_json::Value,
    ) -> Option<(String, String)> {
        use serde_json::Value;
        let at = |key: &str| match path.is_empty() {
            true => key.to_string(),
            false => format!("{path}.{key}"),
        };
        match (a, b) {
            (Value::Object(x), Value::Object(y)) if x.len() == y.len() => x
                .iter()
                .find_map(|(key, value)| walk(at(key), value, y.get(key)?)),
            (Value::Array(x), Value::Array(y)) if x.len() == y.len() => x
                .iter()
                .zip(y)
                .enumerate()
                .find_map(|(i, (p, q))| walk(format!("{path}[{i}]"), p, q)),
            _ if a == b => None,
            _ => {
                // Floats as Rust's `{}` writes them (shortest digits, no
                // exponent), the rest as JSON.
                let show = |v: &Value| {
                    let text = match v.as_f64().filter(|_| v.is_f64()) {
                        Some(x) => x.to_string(),
                        None => v.to_string(),
                    };
                    match text.char_indices().nth(120) {
                        Some((cut, _)) => format!("{path} = {}...", &text[..cut]),
                        None => format!("{path} = {text}"),
                    }
                };
                Some((show(a), show(b)))
            }
        }
    }
    let (a, b) = (serde_json::to_value(a), serde_json::to_value(b));
    match (a, b) {
        (Ok(a), Ok(b)) => walk(String::new(), &a, &b),
        _ => None,
    }
    .unwrap_or_else(|| ("(a signed zero)".into(), "(the other)".into()))
}

/// How many of the latest messages [`Taken`] keeps whole, to name the field
/// of a conflict (older ones are kept as a digest of their bits).
const KEPT_WHOLE: usize = 256;

/// What a run keeps of each message it took once per index (a tick): a
/// digest of its bits, so that a second, different one is told apart however
/// late it comes, in 8 bytes a tick (a long real-time run does not grow by
/// its messages); and the latest [`KEPT_WHOLE`] whole, to name how they differ.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Taken<M> {
    digests: Vec<Option<u64>>,
    recent: std::collections::VecDeque<(u64, M)>,
}

/// A message compared with the one taken at its index.
#[derive(Debug, PartialEq)]
pub(crate) enum Again<'a, M> {
    /// None was taken there.
    First,
    /// The same bits.
    Same,
    /// Other bits; the one taken, if it is still kept whole.
    Differs(Option<&'a M>),
}

impl<M> Default for Taken<M> {
    fn default() -> Self {
        Self {
            digests: Vec::new(),
            recent: std::collections::VecDeque::new(),
        }
    }
}

impl<M: Serialize> Taken<M> {
    /// Takes `message` at `index` if none was taken there.
    pub(crate) fn take(&mut self, index: u64, message: M) {
        let Ok(at) = usize::try_from(index) else {
            return;
        };
        if self.digests.len() <= at {
            self.digests.resize(at + 1, None);
        }
        if self.digests[at].is_none() {
            self.digests[at] = Some(digest(&message));
            if self.recent.len() == KEPT_WHOLE {
                self.recent.pop_front();
            }
            self.recent.push_back((index, message));
        }
    }

    /// `message` against the one taken at `index`.
    pub(crate) fn again(&self, index: u64, message: &M) -> Again<'_, M> {
        let Some(taken) = usize::try_from(index)
            .ok()
            .and_then(|at| self.digests.get(at).copied().flatten())
        else {
            return Again::First;
        };
        if taken == digest(message) {
            return Again::Same;
        }
        let whole = self.recent.iter().find(|(at, _)| *at == index);
        Again::Differs(whole.map(|(_, first)| first))
    }
}

/// A digest of a message's postcard bytes, hashed as they are written (no
/// copy of them on the per-tick path).
fn digest<M: Serialize>(message: &M) -> u64 {
    use std::hash::Hasher;
    struct Hashing(std::collections::hash_map::DefaultHasher);
    impl postcard::ser_flavors::Flavor for Hashing {
        type Output = u64;
        fn try_push(&mut self, byte: u8) -> postcard::Result<()> {
            self.0.write_u8(byte);
            Ok(())
        }
        fn try_extend(&mut self, bytes: &[u8]) -> postcard::Result<()> {
            self.0.write(bytes);
            Ok(())
        }
        fn finalize(self) -> postcard::Result<u64> {
            Ok(self.0.finish())
        }
    }
    postcard::serialize_with_flavor(message, Hashing(Default::default())).unwrap_or(0)
}

impl Conflict {
    /// The conflict of a message with one taken before, shown by the field
    /// that differs if the first is still kept whole, else by the second alone.
    pub(crate) fn with_taken<M: Serialize>(
        what: &'static str,
        role: Role,
        session: SessionId,
        place: String,
        first: Option<&M>,
        second: &M,
    ) -> Self {
        match first {
            Some(first) => Self::between(what, role, session, place, first, second),
            None => Self {
                what,
                role,
                session,
                place,
                first: "(an older one, kept as a digest)".into(),
                second: serde_json::to_string(second).unwrap_or_default(),
            },
        }
    }
}

/// Why a command of `sender` is not followed before a run, if it is not:
/// `sender` must be the one session among `holders` of a supervisor's token.
/// The detail of the refusal ([`Cause::NoSupervisorToken`]).
pub(crate) fn without_token(
    kind: &CommandKind,
    sender: SessionId,
    holders: impl Iterator<Item = SessionId>,
) -> Option<String> {
    let holders: Vec<SessionId> = holders.collect();
    if holders == [sender] {
        return None;
    }
    let named: Vec<String> = holders.iter().map(SessionId::to_string).collect();
    let kind = match kind {
        CommandKind::Start(_) => "Start",
        CommandKind::Go => "Go",
        CommandKind::Stop { .. } => "Stop",
        CommandKind::Report => "Report",
    };
    Some(format!(
        "{kind} from session {sender} (supervisor tokens: {})",
        match named.is_empty() {
            true => "none".to_string(),
            false => named.join(", "),
        }
    ))
}

impl Conflict {
    /// Two different start commands of run `run_id` from `supervisor`.
    pub(crate) fn of_starts(
        first: &RunSpec,
        second: &RunSpec,
        supervisor: SessionId,
        run_id: u64,
    ) -> Self {
        Self::between(
            "start commands",
            Role::Supervisor,
            supervisor,
            format!("run {run_id}"),
            first,
            second,
        )
    }
}

/// Whether two messages are the same bit for bit (their postcard bytes: a NaN
/// or a signed zero is told apart, as `==` on floats would not).
pub fn same_bits<M: Serialize>(a: &M, b: &M) -> bool {
    postcard::to_stdvec(a).ok() == postcard::to_stdvec(b).ok()
}

/// Refused inputs by cause. A machine reports the first refusal of each cause
/// as an output (for the log) and counts the rest.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Tally {
    counts: BTreeMap<String, u64>,
}

impl Tally {
    /// Counts one refusal; true if it is the first of its cause.
    pub fn add(&mut self, cause: &Cause) -> bool {
        let count = self.counts.entry(cause.to_string()).or_insert(0);
        *count += 1;
        *count == 1
    }

    /// Refusals so far.
    pub fn total(&self) -> u64 {
        self.counts.values().sum()
    }

    /// Count of one cause.
    pub fn count(&self, cause: &Cause) -> u64 {
        self.counts.get(&cause.to_string()).copied().unwrap_or(0)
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
    pub cause: Cause,
    /// What exactly was refused.
    pub detail: String,
}
