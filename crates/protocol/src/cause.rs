//! Why a sample was refused: one variant per cause, each with one stable
//! name (its `Display`), the words that the wire's [`Refusals`](crate::Refusals),
//! the logs, `refusals.json`, the tests and the Python agent use.

use crate::Role;
use std::fmt;

/// The cause of a refusal.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Cause {
    /// A payload that does not decode as its type, or names another encoding
    /// or protocol version: `malformed <Type>`.
    Malformed(&'static str),
    /// A payload longer than any message of its type: `oversized <Type>`.
    Oversized(&'static str),
    /// A NaN or an infinity in a float field: `non-finite value in <Type>.<field>`.
    NonFinite {
        /// The message type.
        message: &'static str,
        /// The field's path, e.g. `ticks[3].state.f1_n`.
        field: String,
    },
    /// A liveliness token under `NS/alive/` that names no role and session.
    ForeignToken,
    /// A run's message from a session that does not hold the sender's role.
    NotHolder(Role),
    /// A claimant of a role held by another session in the run.
    SecondClaimant(Role),
    /// A message of another run.
    OtherRun,
    /// A message for a tick already past (the same as the one taken).
    StaleTick,
    /// A message for a tick not yet reached.
    FutureTick,
    /// A correction that is not finite or beyond the envelope.
    OutsideEnvelope,
    /// The same correction again for the tick being collected.
    DuplicateCorrection,
    /// A correction before the first tick was published.
    CorrectionBeforeRun,
    /// During or after a run, a command from another session than its supervisor.
    NotTheSupervisor,
    /// Before a run, a command from a session without the supervisor's token.
    NoSupervisorToken,
    /// A start whose sender is not the supervisor it names.
    StartNamingAnotherSupervisor,
    /// A force sample from another session than the run's plant.
    NotThePlant,
    /// A force sample before any run was prepared.
    NoRun,
    /// A tick log whose ticks are not numbered one by one within the run.
    TickLogNumbering,
    /// A tick log that overlaps recorded ticks without repeating them.
    TickLogOverlap,
    /// A tick log beyond the logs kept ahead of the next tick.
    TickLogTooFarAhead,
}

impl fmt::Display for Cause {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Malformed(message) => write!(f, "malformed {message}"),
            Self::Oversized(message) => write!(f, "oversized {message}"),
            Self::NonFinite { message, field } => {
                write!(f, "non-finite value in {message}.{field}")
            }
            Self::NotHolder(role) => write!(f, "not the holder of {role}"),
            Self::SecondClaimant(role) => write!(f, "second claimant of {role}"),
            plain => f.write_str(plain.fixed_name().expect("a cause without parameters")),
        }
    }
}

impl Cause {
    /// The name of a cause without parameters.
    fn fixed_name(&self) -> Option<&'static str> {
        Some(match self {
            Self::ForeignToken => "foreign liveliness token",
            Self::OtherRun => "other run",
            Self::StaleTick => "stale tick",
            Self::FutureTick => "future tick",
            Self::OutsideEnvelope => "correction outside the envelope",
            Self::DuplicateCorrection => "duplicate correction",
            Self::CorrectionBeforeRun => "correction before the run began",
            Self::NotTheSupervisor => "command from a session that is not the supervisor",
            Self::NoSupervisorToken => "command from a session without the supervisor's token",
            Self::StartNamingAnotherSupervisor => "start naming another supervisor",
            Self::NotThePlant => "not the plant",
            Self::NoRun => "no run",
            Self::TickLogNumbering => "tick log with a gap or repeat",
            Self::TickLogOverlap => "tick log overlapping recorded ticks",
            Self::TickLogTooFarAhead => "tick log too far ahead",
            Self::Malformed(_)
            | Self::Oversized(_)
            | Self::NonFinite { .. }
            | Self::NotHolder(_)
            | Self::SecondClaimant(_) => return None,
        })
    }

    /// Every cause, its name as a pattern (`<Type>`, `<role>` stand for the
    /// parameters), who refuses it and what it means: the table of
    /// docs/protocol.md (a test keeps the page current).
    pub fn catalogue() -> Vec<(String, &'static str, &'static str)> {
        let pattern = |cause: Cause| match cause {
            Cause::Malformed(_) => "malformed <Type>".to_string(),
            Cause::Oversized(_) => "oversized <Type>".to_string(),
            Cause::NonFinite { .. } => "non-finite value in <Type>.<field>".to_string(),
            Cause::NotHolder(_) => "not the holder of <role>".to_string(),
            Cause::SecondClaimant(_) => "second claimant of <role>".to_string(),
            plain => plain.to_string(),
        };
        let role = Role::Plant;
        [
            (Cause::Malformed("T"), "every process", "a payload that does not decode as its type, or names another encoding or protocol version"),
            (Cause::Oversized("T"), "every process", "a payload over the type's limit (64 KiB for a run's messages), refused by its length"),
            (Cause::NonFinite { message: "T", field: String::new() }, "every process", "a NaN or an infinity in a float field (postcard; JSON has none and is malformed)"),
            (Cause::ForeignToken, "every process", "a liveliness token under `NS/alive/` that names no role and session"),
            (Cause::NotHolder(role), "plant, supervisor", "a run's message from a session that does not hold the sender's role"),
            (Cause::SecondClaimant(role), "plant, supervisor", "a claimant of a role held by another session, once the run is under way"),
            (Cause::OtherRun, "every process", "a message of another run"),
            (Cause::StaleTick, "plant (lockstep), agents", "a message for a tick already past, the same as the one taken (a different one fails the run)"),
            (Cause::FutureTick, "plant, agents", "a message for a tick not yet reached"),
            (Cause::OutsideEnvelope, "plant", "a correction beyond `agent.dx_max_mm`"),
            (Cause::DuplicateCorrection, "plant", "the same correction again for a tick that has one (a different one fails the run)"),
            (Cause::CorrectionBeforeRun, "plant", "a correction before tick 0 was published"),
            (Cause::NotTheSupervisor, "plant, agents", "during or after a run, a command from another session than its supervisor"),
            (Cause::NoSupervisorToken, "plant, agents", "before the first run, a command from a session that is not the one holder of a supervisor's token"),
            (Cause::StartNamingAnotherSupervisor, "agents", "a start whose sender is not the supervisor it names"),
            (Cause::NotThePlant, "agents", "a force sample from another session than the run's plant"),
            (Cause::NoRun, "agents", "a force sample before any run was prepared"),
            (Cause::TickLogNumbering, "supervisor", "a tick log whose ticks are not numbered one by one, or reach beyond the run"),
            (Cause::TickLogOverlap, "supervisor", "a tick log that overlaps recorded ticks and goes beyond them"),
            (Cause::TickLogTooFarAhead, "supervisor", "a tick log beyond the 8 kept ahead of the next tick"),
        ]
        .into_iter()
        .map(|(cause, who, what)| (pattern(cause), who, what))
        .collect()
    }

    /// The catalogue as the Markdown table of docs/protocol.md.
    pub fn catalogue_table() -> String {
        let mut table = String::from("| cause | refused by | what |\n|---|---|---|\n");
        for (name, who, what) in Self::catalogue() {
            table.push_str(&format!("| `{name}` | {who} | {what} |\n"));
        }
        table
    }
}

#[cfg(test)]
mod tests {
    use super::Cause;
    use crate::{AgentId, Role};

    #[test]
    fn every_cause_has_its_one_name() {
        let names: Vec<String> = [
            Cause::Malformed("Correction"),
            Cause::NonFinite {
                message: "ForceSample",
                field: "force_n".into(),
            },
            Cause::NotHolder(Role::Agent(AgentId::One)),
            Cause::SecondClaimant(Role::Plant),
            Cause::NoSupervisorToken,
        ]
        .iter()
        .map(Cause::to_string)
        .collect();
        assert_eq!(
            names,
            [
                "malformed Correction",
                "non-finite value in ForceSample.force_n",
                "not the holder of agent 1",
                "second claimant of plant",
                "command from a session without the supervisor's token",
            ]
        );
        let catalogue = Cause::catalogue();
        assert_eq!(catalogue.len(), 20, "one row per variant");
        let mut patterns: Vec<&String> = catalogue.iter().map(|(name, ..)| name).collect();
        patterns.sort();
        patterns.dedup();
        assert_eq!(patterns.len(), 20, "every name once");
    }

    /// docs/protocol.md lists every cause, as the catalogue writes it.
    #[test]
    fn the_protocol_page_lists_every_cause() {
        let page = include_str!("../../../docs/protocol.md");
        let table = Cause::catalogue_table();
        assert!(
            page.contains(&table),
            "docs/protocol.md's table of causes is not the catalogue's; it should read:\n{table}"
        );
    }
}
