//! An agent's side of the protocol: which commands to follow and which force
//! samples to answer. The learning itself stays with the caller.

use super::{same_bits, without_token, Again, Conflict, Refused, Taken, Tally};
use crate::{
    AgentId, Cause, Command, CommandKind, ForceSample, Members, Refusals, Role, RunSpec, SessionId,
};
use std::collections::BTreeSet;

/// What an agent does after a command or a departure.
#[derive(Debug, Clone, PartialEq)]
pub enum AgentEvent {
    /// Prepare this run (build the learner), then call
    /// [`AgentMachine::prepared`].
    Prepare {
        /// The run.
        run_id: u64,
        /// Its description.
        spec: RunSpec,
    },
    /// Report `Ready` again for the run already prepared.
    AnnounceReady {
        /// The run.
        run_id: u64,
    },
    /// Report `AgentDone` with these refusals of the run.
    Report {
        /// The run.
        run_id: u64,
        /// What the agent refused since the run's start, by cause.
        refusals: Vec<Refusals>,
    },
    /// Exit normally.
    Exit,
    /// Exit with this error.
    Fail(String),
    /// The first refusal of its cause.
    Refused(Refused),
    /// Nothing to do.
    Nothing,
}

/// A force sample to answer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Answer {
    /// The run.
    pub run_id: u64,
    /// The tick.
    pub tick: u64,
    /// The reading (N).
    pub force_n: f64,
}

#[derive(Debug, Clone, PartialEq)]
struct Run {
    run_id: u64,
    members: Members,
    /// The start command as first taken: a repeat must be the same.
    spec: RunSpec,
    ticks: Option<u64>,
    next_tick: u64,
    /// The force sample answered at each tick: a second, different one from
    /// the plant's session for an answered tick is a conflict.
    answered: Taken<ForceSample>,
    /// A conflict failed the run: nothing more is answered.
    failed: bool,
    /// The end report, once asked for.
    report: Option<Vec<Refusals>>,
    /// Refusals since the run's start.
    tally: Tally,
}

/// The protocol state of one agent process, across runs.
#[derive(Debug, Clone)]
pub struct AgentMachine {
    id: AgentId,
    session: SessionId,
    run: Option<Run>,
    /// The sessions that hold a supervisor's liveliness token now.
    supervisors: BTreeSet<SessionId>,
    tally: Tally,
}

impl AgentMachine {
    /// Agent `id` in Zenoh session `session`.
    pub fn new(id: AgentId, session: SessionId) -> Self {
        Self {
            id,
            session,
            run: None,
            supervisors: BTreeSet::new(),
            tally: Tally::default(),
        }
    }

    /// A supervisor's liveliness token of `session` appeared (`alive`) or went.
    pub fn on_supervisor_token(&mut self, session: SessionId, alive: bool) {
        match alive {
            true => self.supervisors.insert(session),
            false => self.supervisors.remove(&session),
        };
    }

    /// This agent's session.
    pub fn session(&self) -> SessionId {
        self.session
    }

    /// The run taken part in, if any.
    pub fn run_id(&self) -> Option<u64> {
        self.run.as_ref().map(|run| run.run_id)
    }

    /// Refusals so far, of every run and between them.
    pub fn refusals(&self) -> &Tally {
        &self.tally
    }

    /// Counts a refusal (in the run's tally too, during a run); the event to
    /// log if it is the first of its cause.
    pub fn refuse(&mut self, cause: Cause, detail: impl FnOnce() -> String) -> AgentEvent {
        if let Some(run) = self.run.as_mut() {
            run.tally.add(&cause);
        }
        if self.tally.add(&cause) {
            AgentEvent::Refused(Refused {
                cause,
                detail: detail(),
            })
        } else {
            AgentEvent::Nothing
        }
    }

    /// A command arrived.
    pub fn on_command(&mut self, command: Command) -> AgentEvent {
        let sender = command.header.sender;
        if let Some(run) = &self.run {
            let supervisor = run.members.supervisor;
            if sender != supervisor {
                return self.refuse(Cause::NotTheSupervisor, || {
                    format!("from session {sender} (the supervisor is {supervisor})")
                });
            }
        } else if let Some(detail) =
            without_token(&command.kind, sender, self.supervisors.iter().copied())
        {
            return self.refuse(Cause::NoSupervisorToken, || detail);
        }
        match command.kind {
            CommandKind::Stop { reason } if reason.is_empty() => AgentEvent::Exit,
            CommandKind::Stop { reason } => {
                AgentEvent::Fail(format!("stopped by the supervisor: {reason}"))
            }
            CommandKind::Go => AgentEvent::Nothing,
            // The first report is the run's: what was refused from its start
            // to then. A repeated `Report` gets the same (a later refusal is
            // the process's, in its log), so that two reports never differ.
            CommandKind::Report => match &mut self.run {
                Some(run) if run.run_id == command.header.run_id => AgentEvent::Report {
                    run_id: run.run_id,
                    refusals: run
                        .report
                        .get_or_insert_with(|| run.tally.to_refusals())
                        .clone(),
                },
                _ => AgentEvent::Nothing,
            },
            CommandKind::Start(spec) => self.on_start(command.header.run_id, sender, spec),
        }
    }

    fn on_start(&mut self, run_id: u64, sender: SessionId, spec: RunSpec) -> AgentEvent {
        if let Some(run) = self.run.as_ref().filter(|run| run.run_id == run_id) {
            if !same_bits(&spec, &run.spec) {
                let conflict = Conflict::of_starts(&run.spec, &spec, sender, run_id);
                return AgentEvent::Fail(conflict.to_string());
            }
            return match run.ticks {
                Some(_) => AgentEvent::AnnounceReady { run_id },
                None => AgentEvent::Nothing,
            };
        }
        let members = spec.members;
        if members.supervisor != sender {
            return self.refuse(Cause::StartNamingAnotherSupervisor, || {
                format!(
                    "run {run_id} from session {sender} names supervisor {}",
                    members.supervisor
                )
            });
        }
        let holder = members.agents[self.id.index()];
        if holder != self.session {
            return AgentEvent::Fail(format!(
                "another process holds agent {} in run {run_id}: session {holder} (this one is {}); stop one of them",
                self.id, self.session
            ));
        }
        self.run = Some(Run {
            run_id,
            members,
            spec: spec.clone(),
            ticks: None,
            next_tick: 0,
            answered: Taken::default(),
            failed: false,
            report: None,
            tally: Tally::default(),
        });
        AgentEvent::Prepare { run_id, spec }
    }

    /// The run of the last `Prepare` is ready, with `ticks` ticks: report `Ready`.
    pub fn prepared(&mut self, ticks: u64) -> AgentEvent {
        match self.run.as_mut() {
            Some(run) => {
                run.ticks = Some(ticks);
                AgentEvent::AnnounceReady { run_id: run.run_id }
            }
            None => AgentEvent::Nothing,
        }
    }

    /// A force sample arrived: the tick to answer, or why not (the event to
    /// log; [`AgentEvent::Fail`] for a conflict with the one answered).
    pub fn on_force(&mut self, force: &ForceSample) -> Result<Answer, AgentEvent> {
        let header = force.header;
        let Some(run) = self.run.as_mut().filter(|run| run.ticks.is_some()) else {
            return Err(self.refuse(Cause::NoRun, || {
                format!("force for run {} before any start", header.run_id)
            }));
        };
        if run.failed {
            return Err(AgentEvent::Nothing);
        }
        let (plant, run_id, expected) = (run.members.plant, run.run_id, run.next_tick);
        let cause = if header.sender != plant {
            Cause::NotThePlant
        } else if header.run_id != run_id {
            Cause::OtherRun
        } else if header.tick < expected {
            if let Again::Differs(first) = run.answered.again(header.tick, force) {
                let conflict = Conflict::with_taken(
                    "force samples",
                    Role::Plant,
                    plant,
                    format!("tick {} of run {run_id}", header.tick),
                    first,
                    force,
                );
                run.failed = true;
                return Err(AgentEvent::Fail(conflict.to_string()));
            }
            Cause::StaleTick
        } else if header.tick > expected {
            Cause::FutureTick
        } else if !force.force_n.is_finite() {
            // Decoded messages cannot hold one; a caller's own can.
            Cause::NonFinite {
                message: "ForceSample",
                field: "force_n".into(),
            }
        } else {
            run.next_tick += 1;
            run.answered.take(header.tick, *force);
            return Ok(Answer {
                run_id,
                tick: header.tick,
                force_n: force.force_n,
            });
        };
        Err(self.refuse(cause, || {
            format!(
                "run {}, tick {} (expected {expected}), F = {} N, from session {} (the plant is {plant})",
                header.run_id, header.tick, force.force_n, header.sender
            )
        }))
    }

    /// A plant's liveliness token disappeared.
    pub fn on_plant_left(&mut self, session: SessionId) -> AgentEvent {
        let Some(run) = &self.run else {
            return AgentEvent::Nothing;
        };
        if session != run.members.plant {
            return AgentEvent::Nothing;
        }
        // After the last tick, or once the supervisor asked for the end report
        // (it asks only when the plant's report is in: a run ended early by a
        // safety stop), the plant's departure is the end of the run.
        match run.ticks {
            Some(ticks) if run.next_tick >= ticks => AgentEvent::Exit,
            _ if run.report.is_some() => AgentEvent::Exit,
            _ => AgentEvent::Fail(format!(
                "the plant went away during run {} (next tick {})",
                run.run_id, run.next_tick
            )),
        }
    }
}
