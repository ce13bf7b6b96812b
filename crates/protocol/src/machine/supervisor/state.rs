//! What the supervisor's machine is made of: its setup, inputs, outputs and
//! errors, and the state of a run in each phase. The handshake is in the
//! module above, the ticks in `ticks`.

use super::super::{Conflict, Membership, MembershipError, Refused, Taken, Tally};
use crate::{
    AgentId, Applied, Cause, Claim, Command, Correction, DoneReport, LoggedTick, Members,
    PlantState, Refusals, Role, RunSpec, SessionId, Status, TickLog,
};
use hmc_safety::{Monitor, SafetyReport};
use std::collections::{BTreeMap, BTreeSet, VecDeque};
use std::time::{Duration, Instant};

/// The processes that report ready before a run can go.
pub(super) const SUPERVISED_ROLES: [Role; 3] = [
    Role::Plant,
    Role::Agent(AgentId::One),
    Role::Agent(AgentId::Two),
];

/// How long the supervisor still listens once both agents' end reports are
/// in: a second, different report from an agent's session (an impostor's that
/// came first, then the agent's own) fails the run instead of being missed.
pub const REPORT_LINGER: Duration = Duration::from_millis(50);

/// What a supervised run is set up with.
#[derive(Debug, Clone, PartialEq)]
pub struct SupervisorSetup {
    /// The supervisor's own session.
    pub session: SessionId,
    /// The run.
    pub run_id: u64,
    /// What to run (its members are filled in when known).
    pub spec: RunSpec,
    /// Ticks of the trial.
    pub ticks: u64,
    /// How long to wait for the processes to appear, then to get ready.
    pub wait: Duration,
    /// How long without a completed tick before the run is declared stalled.
    pub stall: Duration,
    /// How often the start command is repeated until everyone is ready (and
    /// the report command until both agents answered).
    pub start_every: Duration,
    /// How long to wait for the agents' end reports once the plant's came.
    pub reports: Duration,
    /// The second line: the same safety monitor as the plant's (fresh), run
    /// over the ticks the plant logged.
    pub safety: Monitor,
}

/// What reaches the supervisor.
#[derive(Debug, Clone, PartialEq)]
pub enum SupervisorInput {
    /// A liveliness token appeared.
    Claim(Claim),
    /// A liveliness token disappeared.
    Release(Claim),
    /// The plant's log of a run of ticks.
    TickLog(TickLog),
    /// A status report.
    Status(Status),
    /// A sample that did not decode, or a foreign key: `(cause, detail)`.
    Malformed(Cause, String),
}

/// One tick, complete as far as it will get.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AssembledTick {
    /// The plant's state at the tick.
    pub state: PlantState,
    /// Each agent's correction as the plant logged it: the one applied, or
    /// (held, real time) one that came late; `None` if none came.
    pub corrections: [Option<Correction>; 2],
    /// What the plant applied over the tick.
    pub applied: Applied,
}

/// What the supervisor does next.
#[derive(Debug, Clone, PartialEq)]
pub enum SupervisorOutput {
    /// Publish this command.
    Send(Command),
    /// Publish an e-stop to the plant (it did not trip when it should have).
    Estop,
    /// Record this tick (ticks come in order, each once).
    Tick(AssembledTick),
    /// Worth a log line.
    Notice(String),
    /// The first refusal of its cause.
    Refused(Refused),
    /// The run ended normally.
    Done {
        /// The plant's report.
        report: DoneReport,
        /// Corrections missing from the plant's tick logs (its recording has
        /// no agent output for them); not the plant's `missing_corrections`.
        unrecorded_corrections: u64,
        /// Each agent's refusals of the run, from its end report; `None` for
        /// one that did not report within [`SupervisorSetup::reports`].
        agents: [Option<Vec<Refusals>>; 2],
        /// The run's safety record: the margins of the second line, and the
        /// plant's trip.
        safety: SafetyReport,
    },
    /// Stopped on request after `ticks` recorded ticks (the stop was sent).
    Interrupted {
        /// Ticks recorded.
        ticks: u64,
    },
    /// The run cannot go on.
    Failed(SupervisorError),
}

/// Why a supervised run stopped.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SupervisorError {
    /// The members could not be found (missing ones after the wait, or a
    /// contested role at once).
    #[error("{error} after {secs:.0} s")]
    Membership {
        /// Why.
        error: MembershipError,
        /// How long it waited.
        secs: f64,
    },
    /// A second claimant of a role appeared before the run began.
    #[error("{0}: the run does not start")]
    Contested(MembershipError),
    /// Not every process reported ready.
    #[error("not ready after {secs:.0} s: {}", roles(.missing))]
    NotReady {
        /// Who did not.
        missing: Vec<Role>,
        /// The wait (s).
        secs: f64,
    },
    /// A process reported failure.
    #[error("{role} failed {}: {message}", at(*.tick))]
    ProcessFailed {
        /// Who.
        role: Role,
        /// The tick, once running.
        tick: Option<u64>,
        /// Its message.
        message: String,
    },
    /// A member's token disappeared.
    #[error("{role} went away {} (its liveliness token was dropped)", at(*.tick))]
    Left {
        /// Who.
        role: Role,
        /// The tick, once running.
        tick: Option<u64>,
    },
    /// The plant applied another correction than the one it logged.
    #[error("the plant reports dx = {applied_mm} mm applied for agent {agent} over tick {tick}, but the correction of agent {agent} it logged says {sent_mm} mm")]
    WrongApplied {
        /// The tick.
        tick: u64,
        /// The agent.
        agent: AgentId,
        /// What the plant reports it applied (mm; 0 when held).
        applied_mm: f64,
        /// What the logged correction says (mm).
        sent_mm: f64,
    },
    /// A tick of the plant's log that contradicts the run.
    #[error("the plant's log of tick {tick} {detail}")]
    BadLog {
        /// The tick.
        tick: u64,
        /// What is wrong.
        detail: String,
    },
    /// The plant's report of the finished run does not fit the run.
    #[error("the plant's report of the finished run {0}")]
    BadDone(String),
    /// The plant did not trip (or hold) when its limits said so: the
    /// supervisor sent it an e-stop.
    #[error("the plant did not trip at tick {tick} ({cause}): the supervisor sent it an e-stop")]
    PlantDidNotTrip {
        /// The tick it should have held from.
        tick: u64,
        /// What should have tripped it.
        cause: String,
    },
    /// An agent's end report that cannot be one.
    #[error("the end report of agent {agent} {detail}")]
    BadAgentDone {
        /// The agent.
        agent: AgentId,
        /// What is wrong.
        detail: String,
    },
    /// Two different messages from one sender where the run keeps one.
    #[error("{0}")]
    Conflict(Box<Conflict>),
    /// No tick completed for too long.
    #[error("no progress for {secs:.1} s at tick {tick}: nothing from {}", roles(.silent))]
    NoProgress {
        /// The tick waited for.
        tick: u64,
        /// Whose messages are missing.
        silent: Vec<Role>,
        /// The stall limit (s).
        secs: f64,
    },
}

pub(super) fn roles(roles: &[Role]) -> String {
    roles
        .iter()
        .map(Role::to_string)
        .collect::<Vec<_>>()
        .join(", ")
}

pub(super) fn at(tick: Option<u64>) -> String {
    tick.map_or("before the run began".to_string(), |t| {
        format!("at tick {t}")
    })
}

#[derive(Debug, Clone, PartialEq)]
pub(super) enum Phase {
    AwaitMembers {
        until: Instant,
    },
    Starting {
        members: Members,
        ready: BTreeSet<Role>,
        until: Instant,
        next_start: Instant,
    },
    Running(Running),
    Reporting(Reporting),
    Over,
}

/// The plant's report is in and every tick recorded: waiting for the agents'.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct Reporting {
    pub(super) members: Members,
    pub(super) done: DoneReport,
    pub(super) unrecorded_corrections: u64,
    pub(super) agents: [Option<Vec<Refusals>>; 2],
    pub(super) until: Instant,
    pub(super) next_ask: Instant,
    /// Once both agents' reports are in: when the run ends ([`REPORT_LINGER`]).
    pub(super) linger_until: Option<Instant>,
}

/// One supervised run.
#[derive(Debug, Clone)]
pub struct SupervisorRun {
    pub(super) setup: SupervisorSetup,
    pub(super) membership: Membership,
    pub(super) phase: Phase,
    pub(super) tally: Tally,
    pub(super) outputs: VecDeque<SupervisorOutput>,
    /// Every tick recorded: a repeat of one is compared with it.
    pub(super) recorded: Taken<LoggedTick>,
    /// What the plant's `Done` is checked against.
    pub(super) holds: Holds,
}

/// What the recorded ticks say of the run's end: the last tick, and each
/// agent's ticks held at 0 and the first of them.
#[derive(Debug, Clone, Default)]
pub(super) struct Holds {
    pub(super) last: Option<LoggedTick>,
    pub(super) held: [u64; 2],
    pub(super) first_held: [Option<u64>; 2],
}

/// The run is under way: ticks are recorded as the plant's logs come.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct Running {
    pub(super) members: Members,
    /// The next tick to record.
    pub(super) next_tick: u64,
    /// Logs that came before the ones before them, by first tick.
    pub(super) ahead: BTreeMap<u64, TickLog>,
    /// The plant's report, once it came.
    pub(super) done: Option<DoneReport>,
    pub(super) last_progress: Instant,
    pub(super) unrecorded_corrections: u64,
    /// Since when each agent is held at 0, while it is.
    pub(super) held_since: [Option<u64>; 2],
}

impl Running {
    /// Running from `now` (the go), with `members`.
    pub(super) fn new(members: Members, now: Instant) -> Self {
        Self {
            members,
            next_tick: 0,
            ahead: BTreeMap::new(),
            done: None,
            last_progress: now,
            unrecorded_corrections: 0,
            held_since: [None; 2],
        }
    }
}
