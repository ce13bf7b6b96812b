//! The supervisor's side of a run: membership, the start-up handshake, and the
//! assembly of every tick from the plant's state and both corrections.

use super::{Membership, MembershipError, Refused, Tally};
use crate::{
    AgentId, Applied, Claim, Clock, Command, CommandKind, Correction, DoneReport, Header, Members,
    PlantState, Refusals, Role, RunSpec, SessionId, Status, StatusKind,
};
use std::collections::{BTreeMap, BTreeSet, VecDeque};
use std::time::{Duration, Instant};

/// The processes that report ready before a run can go.
const WORKERS: [Role; 3] = [
    Role::Plant,
    Role::Agent(AgentId::One),
    Role::Agent(AgentId::Two),
];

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
}

/// What reaches the supervisor.
#[derive(Debug, Clone, PartialEq)]
pub enum SupervisorInput {
    /// A liveliness token appeared.
    Claim(Claim),
    /// A liveliness token disappeared.
    Release(Claim),
    /// The plant's state of a tick.
    State(PlantState),
    /// A correction from the key of an agent.
    Correction(AgentId, Correction),
    /// A status report.
    Status(Status),
    /// A sample that did not decode, or a foreign key: `(cause, detail)`.
    Malformed(String, String),
}

/// One tick, complete as far as it will get.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AssembledTick {
    /// The plant's state at the tick.
    pub state: PlantState,
    /// Each agent's correction, if it arrived.
    pub corrections: [Option<Correction>; 2],
    /// What the plant applied over the tick.
    pub applied: Applied,
}

/// What the supervisor does next.
#[derive(Debug, Clone, PartialEq)]
pub enum SupervisorOutput {
    /// Publish this command.
    Send(Command),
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
        /// Corrections that never reached the supervisor (its recording has
        /// no agent output for them); not the plant's `missing_corrections`.
        unrecorded_corrections: u64,
        /// Each agent's refusals of the run, from its end report; `None` for
        /// one that did not report within [`SupervisorSetup::reports`].
        agents: [Option<Vec<Refusals>>; 2],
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
    /// Lockstep: the plant applied another correction than its agent sent.
    #[error("the plant reports dx = {applied_mm} mm applied for agent {agent} over tick {tick}, but agent {agent} sent {sent_mm} mm")]
    WrongApplied {
        /// The tick.
        tick: u64,
        /// The agent.
        agent: AgentId,
        /// What the plant reports it applied (mm; 0 when held).
        applied_mm: f64,
        /// What the agent sent (mm).
        sent_mm: f64,
    },
    /// The plant's report of the finished run does not fit the run.
    #[error("the plant's report of the finished run {0}")]
    BadDone(String),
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

fn roles(roles: &[Role]) -> String {
    roles
        .iter()
        .map(Role::to_string)
        .collect::<Vec<_>>()
        .join(", ")
}

fn at(tick: Option<u64>) -> String {
    tick.map_or("before the run began".to_string(), |t| {
        format!("at tick {t}")
    })
}

/// Lockstep: the error if what the plant reports it applied over `tick`
/// is not, bit for bit, what each agent sent for it.
fn wrong_applied(
    tick: u64,
    applied: &Applied,
    corrections: &[Option<Correction>; 2],
) -> Option<SupervisorError> {
    AgentId::BOTH.into_iter().find_map(|agent| {
        let i = agent.index();
        let sent_mm = corrections[i]?.dx_mm;
        let applied_mm = applied.dx_mm[i];
        (applied.held[i] || applied_mm.to_bits() != sent_mm.to_bits()).then_some(
            SupervisorError::WrongApplied {
                tick,
                agent,
                applied_mm,
                sent_mm,
            },
        )
    })
}

/// The most corrections of one agent for one tick that the supervisor keeps
/// beside the first (from the holder's session: a repeat, or one forged for a
/// future tick that the plant refused).
const OTHER_CORRECTIONS: usize = 4;

#[derive(Debug, Clone, Default, PartialEq)]
struct PartialTick {
    state: Option<PlantState>,
    corrections: [Option<Correction>; 2],
    /// Other corrections for the tick, from each agent's holder.
    others: Vec<(AgentId, Correction)>,
}

impl PartialTick {
    /// Keeps a correction of agent `id`: the first, or (up to
    /// [`OTHER_CORRECTIONS`]) one of another value.
    fn offer(&mut self, id: AgentId, correction: Correction) {
        let slot = &mut self.corrections[id.index()];
        match slot {
            None => *slot = Some(correction),
            Some(first) if first.dx_mm.to_bits() == correction.dx_mm.to_bits() => {}
            Some(_) => {
                let kept = self.others.iter().filter(|(other, _)| *other == id).count();
                if kept < OTHER_CORRECTIONS {
                    self.others.push((id, correction));
                }
            }
        }
    }

    /// Whether each agent's correction of the value in `applied` came (and
    /// none was held).
    fn holds(&self, applied: &Applied) -> bool {
        AgentId::BOTH.into_iter().all(|id| {
            let i = id.index();
            let matches = |c: &Correction| c.dx_mm.to_bits() == applied.dx_mm[i].to_bits();
            !applied.held[i]
                && (self.corrections[i].as_ref().is_some_and(matches)
                    || self.others.iter().any(|(o, c)| *o == id && matches(c)))
        })
    }

    /// Takes, for each agent the plant did not hold, the correction whose
    /// value is the one the plant applied, if it came.
    fn settle(&mut self, applied: &Applied) {
        for id in AgentId::BOTH {
            let i = id.index();
            let matches = |c: &Correction| c.dx_mm.to_bits() == applied.dx_mm[i].to_bits();
            if applied.held[i] || self.corrections[i].as_ref().is_none_or(matches) {
                continue;
            }
            if let Some(at) = self
                .others
                .iter()
                .position(|(other, c)| *other == id && matches(c))
            {
                self.corrections[i] = Some(self.others.swap_remove(at).1);
            }
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
enum Phase {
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
struct Reporting {
    members: Members,
    done: DoneReport,
    unrecorded_corrections: u64,
    agents: [Option<Vec<Refusals>>; 2],
    until: Instant,
    next_ask: Instant,
}

#[derive(Debug, Clone, PartialEq)]
struct Running {
    members: Members,
    pending: BTreeMap<u64, PartialTick>,
    next_tick: u64,
    done: Option<DoneReport>,
    last_progress: Instant,
    unrecorded_corrections: u64,
    held_since: [Option<u64>; 2],
}

impl Running {
    /// What the plant applied over tick `k` of `ticks`, once known: from the
    /// next tick's state, or for the last tick from the plant's report.
    fn applied_over(&self, k: u64, ticks: u64) -> Option<Applied> {
        match k + 1 == ticks {
            true => self.done.as_ref().map(|done| done.last_tick),
            false => self
                .pending
                .get(&(k + 1))
                .and_then(|p| p.state)
                .map(|next| next.previous_tick),
        }
    }
}

/// One supervised run.
#[derive(Debug, Clone)]
pub struct SupervisorRun {
    setup: SupervisorSetup,
    membership: Membership,
    phase: Phase,
    tally: Tally,
    outputs: VecDeque<SupervisorOutput>,
}

impl SupervisorRun {
    /// A run set up at `now`, with the claims known so far (the supervisor's
    /// own is added).
    pub fn new(setup: SupervisorSetup, mut membership: Membership, now: Instant) -> Self {
        membership.claim(Claim {
            role: Role::Supervisor,
            session: setup.session,
        });
        let mut run = Self {
            phase: Phase::AwaitMembers {
                until: now + setup.wait,
            },
            setup,
            membership,
            tally: Tally::default(),
            outputs: VecDeque::new(),
        };
        run.try_members(now);
        run
    }

    /// The claims known now (for the next run).
    pub fn membership(&self) -> &Membership {
        &self.membership
    }

    /// Refusals so far.
    pub fn refusals(&self) -> &Tally {
        &self.tally
    }

    /// Whether the run has ended.
    pub fn is_over(&self) -> bool {
        self.phase == Phase::Over && self.outputs.is_empty()
    }

    /// When to call [`poll`](Self::poll) again at the latest.
    pub fn timeout(&self) -> Option<Instant> {
        match &self.phase {
            Phase::AwaitMembers { until } => Some(*until),
            Phase::Starting {
                until, next_start, ..
            } => Some((*until).min(*next_start)),
            Phase::Running(r) => Some(r.last_progress + self.setup.stall),
            Phase::Reporting(r) => Some(r.until.min(r.next_ask)),
            Phase::Over => None,
        }
    }

    fn header(&self) -> Header {
        Header::new(self.setup.session, self.setup.run_id, 0)
    }

    fn refuse(&mut self, cause: &str, detail: impl FnOnce() -> String) {
        if self.tally.add(cause) {
            self.outputs.push_back(SupervisorOutput::Refused(Refused {
                cause: cause.to_string(),
                detail: detail(),
            }));
        }
    }

    fn fail(&mut self, error: SupervisorError) {
        self.phase = Phase::Over;
        self.outputs.push_back(SupervisorOutput::Failed(error));
    }

    fn tick(&self) -> Option<u64> {
        match &self.phase {
            Phase::Running(r) => Some(r.next_tick),
            Phase::Reporting(_) => Some(self.setup.ticks),
            _ => None,
        }
    }

    fn members(&self) -> Option<Members> {
        match &self.phase {
            Phase::Starting { members, .. } => Some(*members),
            Phase::Running(r) => Some(r.members),
            Phase::Reporting(r) => Some(r.members),
            _ => None,
        }
    }

    /// Moves on from waiting for members if every role has its one holder.
    fn try_members(&mut self, now: Instant) {
        if !matches!(self.phase, Phase::AwaitMembers { .. }) {
            return;
        }
        match self.membership.members() {
            Ok(members) => {
                self.setup.spec.members = members;
                self.phase = Phase::Starting {
                    members,
                    ready: BTreeSet::new(),
                    until: now + self.setup.wait,
                    next_start: now,
                };
            }
            Err(error @ MembershipError::Contested { .. }) => {
                self.fail(SupervisorError::Contested(error))
            }
            Err(MembershipError::Missing(_)) => {}
        }
    }

    /// Stops the run on request: sends the stop and ends.
    pub fn interrupt(&mut self, reason: &str) {
        if self.phase == Phase::Over {
            return;
        }
        let ticks = self.tick().unwrap_or(0);
        self.outputs.push_back(SupervisorOutput::Send(Command {
            header: self.header(),
            kind: CommandKind::Stop {
                reason: reason.to_string(),
            },
        }));
        self.outputs
            .push_back(SupervisorOutput::Interrupted { ticks });
        self.phase = Phase::Over;
    }

    /// Feeds what arrived at `now`.
    pub fn handle(&mut self, input: SupervisorInput, now: Instant) {
        match input {
            SupervisorInput::Claim(claim) => {
                self.membership.claim(claim);
                self.on_claim(claim, now);
            }
            SupervisorInput::Release(claim) => {
                self.membership.release(claim);
                self.on_release(claim);
            }
            _ if self.phase == Phase::Over => {}
            SupervisorInput::Malformed(cause, detail) => self.refuse(&cause, || detail),
            SupervisorInput::Status(status) => self.on_status(status, now),
            SupervisorInput::State(state) => {
                if self.accept(Role::Plant, &state.header, "plant state") {
                    self.with_pending(state.header.tick, now, |p| p.state = Some(state));
                }
            }
            SupervisorInput::Correction(id, correction) => {
                if self.accept(Role::Agent(id), &correction.header, "correction") {
                    self.with_pending(correction.header.tick, now, |p| p.offer(id, correction));
                }
            }
        }
    }

    fn on_claim(&mut self, claim: Claim, now: Instant) {
        match &self.phase {
            Phase::AwaitMembers { .. } => self.try_members(now),
            Phase::Starting { members, .. } if members.holder(claim.role) != claim.session => {
                let error = self
                    .membership
                    .members()
                    .err()
                    .unwrap_or(MembershipError::Contested {
                        role: claim.role,
                        sessions: vec![members.holder(claim.role), claim.session],
                    });
                self.fail(SupervisorError::Contested(error));
            }
            Phase::Running(r) if r.members.holder(claim.role) != claim.session => {
                let (role, holder) = (claim.role, r.members.holder(claim.role));
                self.refuse(&format!("second claimant of {role}"), || {
                    format!(
                        "session {} claims {role}, held by {holder} in this run: its messages are refused",
                        claim.session
                    )
                });
            }
            _ => {}
        }
    }

    fn on_release(&mut self, claim: Claim) {
        let Some(members) = self.members() else {
            return;
        };
        if claim.role == Role::Supervisor || members.holder(claim.role) != claim.session {
            return;
        }
        // Every tick is recorded: a missing report only ends the wait for it.
        if matches!(self.phase, Phase::Reporting(_)) {
            return;
        }
        let tick = self.tick();
        if let Phase::Running(r) = &self.phase {
            if r.done.is_some() {
                return;
            }
            // In real time the plant carries on without a departed agent.
            if self.setup.spec.clock == Clock::Realtime && matches!(claim.role, Role::Agent(_)) {
                self.outputs.push_back(SupervisorOutput::Notice(format!(
                    "{} went away at tick {} (its liveliness token was dropped); the plant holds dx = 0 for it",
                    claim.role, r.next_tick
                )));
                return;
            }
        }
        self.fail(SupervisorError::Left {
            role: claim.role,
            tick,
        });
    }

    /// Whether a run message with `header` from the key of `role` is accepted.
    fn accept(&mut self, role: Role, header: &Header, what: &str) -> bool {
        let Phase::Running(r) = &self.phase else {
            return false;
        };
        let holder = r.members.holder(role);
        let next = r.next_tick;
        if header.sender != holder {
            self.refuse(&format!("not the holder of {role}"), || {
                format!("{what} from session {} ({role} is {holder})", header.sender)
            });
            false
        } else if header.run_id != self.setup.run_id {
            let run_id = self.setup.run_id;
            self.refuse("other run", || {
                format!("{what} of run {} (this run is {run_id})", header.run_id)
            });
            false
        } else if header.tick >= self.setup.ticks {
            let ticks = self.setup.ticks;
            self.refuse("future tick", || {
                format!("{what} for tick {} of {ticks}", header.tick)
            });
            false
        } else {
            // Ticks already recorded are repeats: nothing to do.
            header.tick >= next
        }
    }

    fn with_pending(&mut self, tick: u64, now: Instant, update: impl FnOnce(&mut PartialTick)) {
        if let Phase::Running(r) = &mut self.phase {
            update(r.pending.entry(tick).or_default());
        }
        self.emit_ticks(now);
    }

    fn on_status(&mut self, status: Status, now: Instant) {
        let Some(members) = self.members() else {
            return;
        };
        let role = status.role;
        if role == Role::Supervisor || status.header.run_id != self.setup.run_id {
            return;
        }
        if status.header.sender != members.holder(role) {
            let holder = members.holder(role);
            // Before the go, a report from another session of a role proves a
            // second process of that role, whatever the tokens said so far.
            if matches!(self.phase, Phase::Starting { .. }) {
                let mut sessions = vec![holder, status.header.sender];
                sessions.sort();
                return self.fail(SupervisorError::Contested(MembershipError::Contested {
                    role,
                    sessions,
                }));
            }
            return self.refuse(&format!("not the holder of {role}"), || {
                format!(
                    "status from session {} ({role} is {holder})",
                    status.header.sender
                )
            });
        }
        let tick = self.tick();
        match (status.kind, &mut self.phase) {
            // Every tick is recorded: a failure now only ends the wait for a report.
            (StatusKind::Failed { message }, Phase::Reporting(_)) => {
                self.outputs.push_back(SupervisorOutput::Notice(format!(
                    "{role} failed after the run's last tick: {message}"
                )));
            }
            (StatusKind::AgentDone { refusals }, Phase::Reporting(r)) => {
                if let Role::Agent(id) = role {
                    r.agents[id.index()].get_or_insert(refusals);
                    if r.agents.iter().all(Option::is_some) {
                        self.finish();
                    }
                }
            }
            (StatusKind::Failed { message }, _) => self.fail(SupervisorError::ProcessFailed {
                role,
                tick,
                message,
            }),
            (StatusKind::Ready, Phase::Starting { ready, .. }) => {
                ready.insert(role);
                if WORKERS.iter().all(|r| ready.contains(r)) {
                    self.go(now);
                }
            }
            (StatusKind::Done(report), Phase::Running(r)) if role == Role::Plant => {
                let (ticks, realtime) =
                    (self.setup.ticks, self.setup.spec.clock == Clock::Realtime);
                let wrong = if report.ticks != ticks {
                    Some(format!(
                        "counts {} ticks; the run has {ticks}",
                        report.ticks
                    ))
                } else if report.realtime.is_some() != realtime {
                    Some(match realtime {
                        true => "lacks the real-time figures of a real-time run".to_string(),
                        false => "has real-time figures in a lockstep run".to_string(),
                    })
                } else {
                    None
                };
                match wrong {
                    Some(wrong) => self.fail(SupervisorError::BadDone(wrong)),
                    None => {
                        r.done = Some(report);
                        self.emit_ticks(now);
                    }
                }
            }
            _ => {}
        }
    }

    fn go(&mut self, now: Instant) {
        let Phase::Starting { members, .. } = self.phase.clone() else {
            return;
        };
        self.outputs.push_back(SupervisorOutput::Send(Command {
            header: self.header(),
            kind: CommandKind::Go,
        }));
        // The stall clock starts with the go.
        let last_progress = now;
        self.phase = Phase::Running(Running {
            members,
            pending: BTreeMap::new(),
            next_tick: 0,
            done: None,
            last_progress,
            unrecorded_corrections: 0,
            held_since: [None; 2],
        });
    }

    /// Emits every tick that is complete as far as it will get: its state, what
    /// the plant applied over it (from the next state, or the plant's report
    /// for the last tick) and both corrections, or in real time whatever came
    /// by the time the plant is two ticks further.
    fn emit_ticks(&mut self, now: Instant) {
        let realtime = self.setup.spec.clock == Clock::Realtime;
        let ticks = self.setup.ticks;
        let Phase::Running(r) = &mut self.phase else {
            return;
        };
        loop {
            let k = r.next_tick;
            if k >= ticks {
                break;
            }
            let Some(state) = r.pending.get(&k).and_then(|p| p.state) else {
                break;
            };
            let Some(applied) = r.applied_over(k, ticks) else {
                break;
            };
            let partial = &r.pending[&k];
            // Lockstep: complete once each agent's correction of the value the
            // plant applied came (a wrong value shows at the stall).
            let complete = match realtime {
                true => partial.corrections.iter().all(Option::is_some),
                false => partial.holds(&applied),
            };
            let overtaken = realtime
                && (r.done.is_some() || r.pending.get(&(k + 2)).is_some_and(|p| p.state.is_some()));
            if !(complete || overtaken) {
                break;
            }
            let mut partial = r.pending.remove(&k).unwrap_or_default();
            partial.settle(&applied);
            r.unrecorded_corrections +=
                partial.corrections.iter().filter(|c| c.is_none()).count() as u64;
            for id in AgentId::BOTH {
                let i = id.index();
                match (applied.held[i], r.held_since[i]) {
                    (true, None) => {
                        r.held_since[i] = Some(k);
                        self.outputs.push_back(SupervisorOutput::Notice(format!(
                            "agent {id} silent since tick {k} (t = {:.2} s): the plant holds dx = 0 for it",
                            state.time_s
                        )));
                    }
                    (false, Some(since)) => {
                        r.held_since[i] = None;
                        self.outputs.push_back(SupervisorOutput::Notice(format!(
                            "agent {id} answers again at tick {k} (silent since {since})"
                        )));
                    }
                    _ => {}
                }
            }
            self.outputs
                .push_back(SupervisorOutput::Tick(AssembledTick {
                    state,
                    corrections: partial.corrections,
                    applied,
                }));
            r.next_tick += 1;
            r.last_progress = now;
        }
        if r.next_tick >= ticks {
            if let Some(done) = r.done.take() {
                self.phase = Phase::Reporting(Reporting {
                    members: r.members,
                    done,
                    unrecorded_corrections: r.unrecorded_corrections,
                    agents: [None, None],
                    until: now + self.setup.reports,
                    next_ask: now,
                });
            }
        }
    }

    /// Ends the run with the agents' reports that came.
    fn finish(&mut self) {
        let Phase::Reporting(r) = std::mem::replace(&mut self.phase, Phase::Over) else {
            return;
        };
        self.outputs.push_back(SupervisorOutput::Done {
            report: r.done,
            unrecorded_corrections: r.unrecorded_corrections,
            agents: r.agents,
        });
    }

    /// The next thing to do at `now`: runs the timers first.
    pub fn poll(&mut self, now: Instant) -> Option<SupervisorOutput> {
        if self.outputs.is_empty() {
            self.on_time(now);
        }
        self.outputs.pop_front()
    }

    fn on_time(&mut self, now: Instant) {
        let secs = self.setup.wait.as_secs_f64();
        match &mut self.phase {
            Phase::AwaitMembers { until } if now >= *until => {
                if let Err(error) = self.membership.members() {
                    self.fail(SupervisorError::Membership { error, secs });
                }
            }
            Phase::Starting { ready, until, .. } if now >= *until => {
                let missing = WORKERS.into_iter().filter(|r| !ready.contains(r)).collect();
                self.fail(SupervisorError::NotReady { missing, secs });
            }
            Phase::Starting { next_start, .. } if now >= *next_start => {
                *next_start = now + self.setup.start_every;
                let start = Command {
                    header: self.header(),
                    kind: CommandKind::Start(self.setup.spec.clone()),
                };
                self.outputs.push_back(SupervisorOutput::Send(start));
            }
            Phase::Reporting(r) if now >= r.until => {
                let secs = self.setup.reports.as_secs_f64();
                for id in AgentId::BOTH {
                    if r.agents[id.index()].is_none() {
                        self.outputs.push_back(SupervisorOutput::Notice(format!(
                            "agent {id} did not report its refusals within {secs:.1} s of the plant's end: they are unknown"
                        )));
                    }
                }
                self.finish();
            }
            Phase::Reporting(r) if now >= r.next_ask => {
                r.next_ask = now + self.setup.start_every;
                let report = Command {
                    header: self.header(),
                    kind: CommandKind::Report,
                };
                self.outputs.push_back(SupervisorOutput::Send(report));
            }
            Phase::Running(r) if now >= r.last_progress + self.setup.stall => {
                let k = r.next_tick;
                let partial = r.pending.get(&k);
                let applied = r.applied_over(k, self.setup.ticks);
                // Lockstep: the plant applied a value its agent did not send.
                if let (Some(partial), Some(applied), Clock::Lockstep) =
                    (partial, applied, self.setup.spec.clock)
                {
                    let mut partial = partial.clone();
                    partial.settle(&applied);
                    if let Some(error) = wrong_applied(k, &applied, &partial.corrections) {
                        return self.fail(error);
                    }
                }
                let mut silent = Vec::new();
                // The plant owes the tick's state, and what it applied over it.
                if partial.and_then(|p| p.state).is_none() || applied.is_none() {
                    silent.push(Role::Plant);
                }
                for id in AgentId::BOTH {
                    if partial.and_then(|p| p.corrections[id.index()]).is_none() {
                        silent.push(Role::Agent(id));
                    }
                }
                let secs = self.setup.stall.as_secs_f64();
                self.fail(SupervisorError::NoProgress {
                    tick: k,
                    silent,
                    secs,
                });
            }
            _ => {}
        }
    }
}
