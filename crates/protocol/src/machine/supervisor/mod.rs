//! The supervisor's side of a run: membership, the start-up handshake, and
//! (in [`ticks`]) every tick from the plant's tick logs.

mod state;
mod ticks;

pub use state::REPORT_LINGER;
pub use state::{
    AssembledTick, SupervisorError, SupervisorInput, SupervisorOutput, SupervisorRun,
    SupervisorSetup,
};
use state::{Phase, Running, SUPERVISED_ROLES};

use super::{same_bits, Conflict, Membership, MembershipError, Refused, Tally};
use crate::{
    AgentId, Cause, Claim, Clock, Command, CommandKind, DoneReport, Header, Members, Refusals,
    Role, Status, StatusKind,
};
use std::collections::{BTreeSet, VecDeque};
use std::time::Instant;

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
            recorded: Default::default(),
            holds: Default::default(),
        };
        run.try_members(now);
        run
    }

    /// The run's safety record so far: the second line's margins and trip.
    pub fn safety(&self) -> hmc_safety::SafetyReport {
        self.setup.safety.report()
    }

    /// The run as set up; its spec's members are the run's once they are known
    /// (from [`SupervisorOutput::Send`] of the start on).
    pub fn setup(&self) -> &SupervisorSetup {
        &self.setup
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
            Phase::Reporting(r) => Some(match r.linger_until {
                Some(linger) => linger,
                None => r.until.min(r.next_ask),
            }),
            Phase::Over => None,
        }
    }

    fn header(&self) -> Header {
        Header::new(self.setup.session, self.setup.run_id, 0)
    }

    fn refuse(&mut self, cause: Cause, detail: impl FnOnce() -> String) {
        if self.tally.add(&cause) {
            self.outputs.push_back(SupervisorOutput::Refused(Refused {
                cause,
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
            SupervisorInput::Malformed(cause, detail) => self.refuse(cause, || detail),
            SupervisorInput::Status(status) => self.on_status(status, now),
            SupervisorInput::TickLog(log) => self.on_tick_log(log, now),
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
                self.refuse(Cause::SecondClaimant(role), || {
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
            return self.refuse(Cause::NotHolder(role), || {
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
                let Role::Agent(id) = role else {
                    return;
                };
                let session = status.header.sender;
                let error = match &r.agents[id.index()] {
                    Some(first) if first != &refusals => {
                        Some(SupervisorError::Conflict(Box::new(Conflict::between(
                            "end reports",
                            role,
                            session,
                            format!("run {}", self.setup.run_id),
                            first,
                            &refusals,
                        ))))
                    }
                    Some(_) => None,
                    None => match report_fault(&refusals) {
                        Some(detail) => Some(SupervisorError::BadAgentDone { agent: id, detail }),
                        None => {
                            r.agents[id.index()] = Some(refusals);
                            if r.agents.iter().all(Option::is_some) {
                                r.linger_until.get_or_insert(now + REPORT_LINGER);
                            }
                            None
                        }
                    },
                };
                if let Some(error) = error {
                    self.fail(error);
                }
            }
            // A second, different Done is a conflict (the same is harmless).
            (
                StatusKind::Done(report),
                Phase::Reporting(state::Reporting { done: first, .. })
                | Phase::Running(Running {
                    done: Some(first), ..
                }),
            ) if role == Role::Plant && !same_bits(first, &report) => {
                let conflict =
                    done_conflict(status.header.sender, self.setup.run_id, first, &report);
                self.fail(SupervisorError::Conflict(Box::new(conflict)));
            }
            (StatusKind::Failed { message }, _) => self.fail(SupervisorError::ProcessFailed {
                role,
                tick,
                message,
            }),
            (StatusKind::Ready, Phase::Starting { ready, .. }) => {
                ready.insert(role);
                if SUPERVISED_ROLES.iter().all(|r| ready.contains(r)) {
                    self.go(now);
                }
            }
            (StatusKind::Done(report), Phase::Running(r)) if role == Role::Plant => {
                let realtime = self.setup.spec.clock == Clock::Realtime;
                let ticks = match &report.trip {
                    Some(trip) => self.setup.safety.end_after(trip.tick, self.setup.ticks),
                    None => self.setup.ticks,
                };
                let wrong = if report.ticks != ticks {
                    Some(format!(
                        "counts {} ticks; the run has {ticks}",
                        report.ticks
                    ))
                } else if report
                    .trip
                    .as_ref()
                    .is_some_and(|t| t.agent.is_some_and(|a| a != 1 && a != 2))
                {
                    Some("names a trip of an agent other than 1 or 2".to_string())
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
                        self.try_report(now);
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
        self.phase = Phase::Running(Running::new(members, now));
    }

    /// Ends the run with the agents' reports that came.
    fn finish(&mut self) {
        let Phase::Reporting(r) = std::mem::replace(&mut self.phase, Phase::Over) else {
            return;
        };
        let monitor = &self.setup.safety;
        let enabled = monitor.limits().enabled;
        let safety =
            hmc_safety::SafetyReport::new(enabled, r.done.trip.as_deref(), *monitor.margins());
        self.outputs.push_back(SupervisorOutput::Done {
            report: r.done,
            unrecorded_corrections: r.unrecorded_corrections,
            agents: r.agents,
            safety,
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
                let missing = SUPERVISED_ROLES
                    .into_iter()
                    .filter(|r| !ready.contains(r))
                    .collect();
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
            Phase::Reporting(r) if r.linger_until.is_some_and(|linger| now >= linger) => {
                self.finish();
            }
            // Both reports are in: only the linger is left.
            Phase::Reporting(r) if r.linger_until.is_some() => {}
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
                // Only the plant's logs make progress now: it owes the tick.
                let (tick, secs) = (r.next_tick, self.setup.stall.as_secs_f64());
                self.fail(SupervisorError::NoProgress {
                    tick,
                    silent: vec![Role::Plant],
                    secs,
                });
            }
            _ => {}
        }
    }
}

/// The conflict of two different `Done` reports of the plant's session.
fn done_conflict(
    session: crate::SessionId,
    run_id: u64,
    first: &DoneReport,
    second: &DoneReport,
) -> Conflict {
    Conflict::between(
        "end reports",
        Role::Plant,
        session,
        format!("run {run_id}"),
        first,
        second,
    )
}

/// Why an agent's list of refusals cannot be a report: a cause named twice,
/// an empty cause or a count of 0.
fn report_fault(refusals: &[Refusals]) -> Option<String> {
    let mut seen = BTreeSet::new();
    refusals.iter().find_map(|r| {
        if r.cause.is_empty() {
            Some("names a refusal without a cause".to_string())
        } else if r.count == 0 {
            Some(format!("counts 0 refusals of {:?}", r.cause))
        } else if !seen.insert(r.cause.as_str()) {
            Some(format!("names the cause {:?} twice", r.cause))
        } else {
            None
        }
    })
}
