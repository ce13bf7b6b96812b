//! The plant between runs (and before the first): which command starts the
//! next run, or why none will.

use super::plant::note_claim;
use super::{
    same_bits, without_token, Conflict, Membership, PlantInput, PlantRun, PlantSetup, Refused,
    Tally,
};
use crate::{Cause, Command, CommandKind, Estop, Role, RunSpec, SessionId};
use std::time::{Duration, Instant};

/// What the plant does between runs.
#[derive(Debug, Clone, PartialEq)]
pub enum PlantIdleOutput {
    /// Set up run `run_id` as `spec` describes (it names this plant), then
    /// serve it with [`PlantIdle::run`].
    Start {
        /// The run.
        run_id: u64,
        /// Its description.
        spec: RunSpec,
    },
    /// Told to stop without a reason: exit normally.
    Exit,
    /// A start refused while the safety stop is latched: report the run
    /// failed with this message, and wait on.
    Latched {
        /// The run refused.
        run_id: u64,
        /// Why, naming the latched stop and how to clear it.
        message: String,
    },
    /// Something to log: an e-stop latched, or a reset.
    Notice(String),
    /// The first refusal of its cause.
    Refused(Refused),
    /// No run will come.
    Failed(PlantIdleError),
}

/// Why the plant stops between runs.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlantIdleError {
    /// No command in time.
    #[error("no command from the supervisor within {secs:.0} s")]
    NoCommand {
        /// The wait (s).
        secs: f64,
    },
    /// A stop with a reason.
    #[error("stopped by the supervisor: {reason}")]
    Stopped {
        /// The supervisor's reason.
        reason: String,
    },
    /// The supervisor of the last run went away.
    #[error("the supervisor (session {session}) went away between runs (its liveliness token was dropped)")]
    SupervisorLeft {
        /// The supervisor's session.
        session: SessionId,
    },
    /// A repeated start of the last run differs from the first.
    #[error("{0}")]
    Conflict(Box<Conflict>),
    /// A start names another session as the plant.
    #[error("the supervisor names another plant (session {named}) for run {run_id}; this one is {this}: is a second plant running?")]
    OtherPlant {
        /// The run.
        run_id: u64,
        /// The plant the start names.
        named: SessionId,
        /// This plant's session.
        this: SessionId,
    },
}

/// The plant between runs (and before the first): which command starts the
/// next run, or why none will; it keeps the agents' claims for the next run.
#[derive(Debug, Clone)]
pub struct PlantIdle {
    session: SessionId,
    wait: Duration,
    until: Instant,
    /// The last run served, and its supervisor.
    last: Option<(u64, SessionId)>,
    /// The start command of the last run served, or of the run to set up.
    spec: Option<RunSpec>,
    claims: Membership,
    tally: Tally,
    /// The latched safety stop (of the last run, or an e-stop since).
    latched: Option<String>,
}

impl PlantIdle {
    /// The plant of session `session` at `now`, before any run, waiting up to
    /// `wait` for a command.
    pub fn new(session: SessionId, wait: Duration, now: Instant) -> Self {
        Self {
            session,
            wait,
            until: now + wait,
            last: None,
            spec: None,
            claims: Membership::default(),
            tally: Tally::default(),
            latched: None,
        }
    }

    /// The plant once `run` has ended, at `now`: it waits the run's `wait` for
    /// a command of the run's supervisor.
    pub fn after(run: &PlantRun, now: Instant) -> Self {
        let setup = run.setup();
        Self {
            session: setup.members.plant,
            wait: setup.wait,
            until: now + setup.wait,
            last: Some((setup.run_id, setup.members.supervisor)),
            spec: run.spec.clone(),
            claims: run.claims.clone(),
            tally: Tally::default(),
            latched: run.trip().map(ToString::to_string),
        }
    }

    /// The run `setup` describes (after a [`PlantIdleOutput::Start`]), set up
    /// at `now` with the claims known so far.
    pub fn run(&self, setup: PlantSetup, now: Instant) -> PlantRun {
        let mut run = PlantRun::new(setup, &self.claims, now);
        run.spec = self.spec.clone();
        run
    }

    /// The latched safety stop, if any.
    pub fn latched(&self) -> Option<&str> {
        self.latched.as_deref()
    }

    /// Refusals between these runs.
    pub fn refusals(&self) -> &Tally {
        &self.tally
    }

    /// When to call [`poll`](Self::poll) at the latest.
    pub fn timeout(&self) -> Instant {
        self.until
    }

    /// The wait's end, once `now` is past it.
    pub fn poll(&self, now: Instant) -> Option<PlantIdleOutput> {
        let secs = self.wait.as_secs_f64();
        (now >= self.until).then_some(PlantIdleOutput::Failed(PlantIdleError::NoCommand { secs }))
    }

    fn refuse(&mut self, cause: Cause, detail: impl FnOnce() -> String) -> Option<PlantIdleOutput> {
        self.tally.add(&cause).then(|| {
            PlantIdleOutput::Refused(Refused {
                cause,
                detail: detail(),
            })
        })
    }

    /// Feeds what arrived: what to do, if anything.
    pub fn handle(&mut self, input: PlantInput) -> Option<PlantIdleOutput> {
        note_claim(&mut self.claims, &input);
        match input {
            PlantInput::Command(command) => self.on_command(command),
            PlantInput::Release(claim)
                if claim.role == Role::Supervisor
                    && self.last.is_some_and(|(_, s)| s == claim.session) =>
            {
                Some(PlantIdleOutput::Failed(PlantIdleError::SupervisorLeft {
                    session: claim.session,
                }))
            }
            PlantInput::Malformed(cause, detail) => self.refuse(cause, || detail),
            PlantInput::Estop(estop) => Some(self.on_estop(estop)),
            // The agents' late reports and corrections, claims: nothing to do.
            PlantInput::Correction(..)
            | PlantInput::Status(_)
            | PlantInput::Claim(_)
            | PlantInput::Release(_) => None,
        }
    }

    fn on_estop(&mut self, estop: Estop) -> PlantIdleOutput {
        let from = estop.header.sender;
        if estop.reset {
            return PlantIdleOutput::Notice(match self.latched.take() {
                Some(stop) => {
                    format!("reset from session {from}: cleared the latched stop ({stop})")
                }
                None => format!("reset from session {from}: no stop was latched"),
            });
        }
        let stop = format!("operator e-stop from session {from} between runs");
        let notice = format!("{stop}: latched, the next start is refused until a reset");
        self.latched.get_or_insert(stop);
        PlantIdleOutput::Notice(notice)
    }

    fn on_command(&mut self, command: Command) -> Option<PlantIdleOutput> {
        let sender = command.header.sender;
        let run_id = command.header.run_id;
        if let Some((last, supervisor)) = self.last {
            if sender != supervisor {
                return self.refuse(Cause::NotTheSupervisor, || {
                    format!(
                        "{:?} from session {sender} (the supervisor is {supervisor})",
                        command.kind
                    )
                });
            }
            if let CommandKind::Start(spec) = &command.kind {
                if run_id == last {
                    // A repeated start of the run just served: the same, or a conflict.
                    let first = self
                        .spec
                        .as_ref()
                        .filter(|first| !same_bits(spec, *first))?;
                    let conflict = Conflict::of_starts(first, spec, sender, run_id);
                    return Some(PlantIdleOutput::Failed(PlantIdleError::Conflict(Box::new(
                        conflict,
                    ))));
                }
            }
        } else if let Some(detail) = without_token(
            &command.kind,
            sender,
            self.claims.claimants(Role::Supervisor),
        ) {
            return self.refuse(Cause::NoSupervisorToken, || detail);
        }
        match command.kind {
            CommandKind::Start(spec) if spec.members.plant != self.session => {
                Some(PlantIdleOutput::Failed(PlantIdleError::OtherPlant {
                    run_id,
                    named: spec.members.plant,
                    this: self.session,
                }))
            }
            CommandKind::Start(_) if self.latched.is_some() => {
                let stop = self.latched.as_deref().unwrap_or_default();
                Some(PlantIdleOutput::Latched {
                    run_id,
                    message: format!(
                        "refused run {run_id}: the plant's safety stop is latched ({stop}); `hmc estop --reset` clears it, or restart the plant"
                    ),
                })
            }
            CommandKind::Start(spec) => {
                self.spec = Some(spec.clone());
                Some(PlantIdleOutput::Start { run_id, spec })
            }
            CommandKind::Stop { reason } if reason.is_empty() => Some(PlantIdleOutput::Exit),
            CommandKind::Stop { reason } => {
                Some(PlantIdleOutput::Failed(PlantIdleError::Stopped { reason }))
            }
            // The agents' business.
            CommandKind::Go | CommandKind::Report => None,
        }
    }
}
