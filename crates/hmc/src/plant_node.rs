//! The plant process: integrates the two actuators and the object, publishes each
//! force sensor on its own key, and applies the two agents' corrections.

use crate::cli::ConfigArgs;
use crate::latency::LatencyHistogram;
use crate::net::{self, ZenohArgs};
use crate::rejects::Rejects;
use anyhow::{bail, Context};
use clap::Args;
use hmc_agent::AgentId;
use hmc_config::{Config, ScheduledObjectChange};
use hmc_plant::Plant;
use hmc_protocol::{
    Clock, Command, CommandKind, Correction, DoneReport, ForceSample, Header, Keys, PlantState,
    RealtimeReport, Role, RunSpec, Status, StatusKind,
};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, Sender};
use std::sync::Arc;
use std::time::{Duration, Instant};
use zenoh::pubsub::Publisher;
use zenoh::sample::SampleKind;
use zenoh::{Session, Wait};

/// Arguments of `hmc-plant`.
#[derive(Debug, Args)]
pub struct PlantArgs {
    #[command(flatten)]
    pub zenoh: ZenohArgs,
    #[command(flatten)]
    pub config: ConfigArgs,
    /// How long to wait for the supervisor's commands (s).
    #[arg(long, default_value_t = 60.0)]
    pub wait_timeout: f64,
}

/// What reaches the plant's loop from its subscriptions.
enum Input {
    Command(Command),
    Correction {
        id: AgentId,
        correction: Correction,
        received: Instant,
    },
    AgentLeft(AgentId),
    AgentReady {
        id: AgentId,
        run_id: u64,
    },
}

/// The plant's Zenoh endpoints.
struct PlantIo {
    forces: [Publisher<'static>; 2],
    state: Publisher<'static>,
    status: Publisher<'static>,
    inputs: Receiver<Input>,
    rejects: Arc<Rejects>,
}

/// Runs the plant process until the supervisor says stop.
pub fn run(args: &PlantArgs) -> anyhow::Result<()> {
    let own_config = args.config.project_config_if_given()?;
    let session = args.zenoh.open(args.config.zenoh_file()?)?;
    let keys = args.zenoh.keys();
    let io = declare(&session, &keys)?;
    let _alive = net::declare_alive(&session, keys.alive(Role::Plant))?;
    tracing::info!(
        namespace = keys.namespace(),
        "plant up, waiting for the supervisor"
    );
    let wait = Duration::from_secs_f64(args.wait_timeout);
    loop {
        let (run_id, spec) = match next_command(&io.inputs, wait)? {
            Command {
                header,
                kind: CommandKind::Start(spec),
            } => (header.run_id, spec),
            Command {
                kind: CommandKind::Stop { .. },
                ..
            } => {
                tracing::info!("stop: exiting");
                return Ok(());
            }
            Command {
                kind: CommandKind::Go,
                ..
            } => continue,
        };
        match serve_run(&io, run_id, &spec, own_config.as_ref(), wait) {
            Ok(report) => {
                tracing::info!(
                    run_id,
                    ticks = report.ticks,
                    wall_s = report.wall_s,
                    "run done"
                );
                publish_status(&io, run_id, report.ticks, StatusKind::Done(report))?;
            }
            Err(error) => {
                let message = format!("{error:#}");
                tracing::error!(run_id, "{message}");
                publish_status(&io, run_id, 0, StatusKind::Failed { message }).ok();
                io.rejects.log_summary("plant");
                // Give the failure report time to leave before the session closes.
                std::thread::sleep(Duration::from_millis(200));
                return Err(error);
            }
        }
        io.rejects.log_summary("plant");
    }
}

fn declare(session: &Session, keys: &Keys) -> anyhow::Result<PlantIo> {
    let (tx, inputs) = mpsc::channel();
    let rejects = Arc::new(Rejects::default());

    let commands = tx.clone();
    net::subscribe(
        session,
        keys.command(),
        &rejects,
        move |command: Command| drop(commands.send(Input::Command(command))),
    )?;
    for id in AgentId::BOTH {
        let corrections: Sender<Input> = tx.clone();
        net::subscribe(session, keys.correction(id), &rejects, move |correction| {
            let received = Instant::now();
            drop(corrections.send(Input::Correction {
                id,
                correction,
                received,
            }))
        })?;
        let statuses = tx.clone();
        net::subscribe(
            session,
            keys.status(Role::Agent(id)),
            &rejects,
            move |status: Status| {
                if status.kind == StatusKind::Ready {
                    drop(statuses.send(Input::AgentReady {
                        id,
                        run_id: status.header.run_id,
                    }))
                }
            },
        )?;
    }

    let departures = tx;
    let watched = keys.clone();
    session
        .liveliness()
        .declare_subscriber(format!("{}/alive/agent/*", keys.namespace()))
        .callback(move |sample| {
            if sample.kind() == SampleKind::Delete {
                if let Some(Role::Agent(id)) = watched.role_of_alive(sample.key_expr().as_str()) {
                    drop(departures.send(Input::AgentLeft(id)));
                }
            }
        })
        .background()
        .wait()
        .map_err(|e| anyhow::anyhow!("cannot watch the agents' liveliness: {e}"))?;

    Ok(PlantIo {
        forces: [
            net::declare_publisher::<ForceSample>(session, keys.force(AgentId::One))?,
            net::declare_publisher::<ForceSample>(session, keys.force(AgentId::Two))?,
        ],
        state: net::declare_publisher::<PlantState>(session, keys.plant_state())?,
        status: net::declare_publisher::<Status>(session, keys.status(Role::Plant))?,
        inputs,
        rejects,
    })
}

fn publish_status(io: &PlantIo, run_id: u64, tick: u64, kind: StatusKind) -> anyhow::Result<()> {
    net::put(
        &io.status,
        &Status {
            header: Header::new(run_id, tick),
            role: Role::Plant,
            kind,
        },
    )
}

/// The next command, skipping everything else.
fn next_command(inputs: &Receiver<Input>, timeout: Duration) -> anyhow::Result<Command> {
    let deadline = Instant::now() + timeout;
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        match inputs.recv_timeout(left) {
            Ok(Input::Command(command)) => return Ok(command),
            Ok(_) => continue,
            Err(RecvTimeoutError::Timeout) => bail!(
                "no command from the supervisor within {:.0} s",
                timeout.as_secs_f64()
            ),
            Err(RecvTimeoutError::Disconnected) => bail!("the Zenoh session closed"),
        }
    }
}

/// Waits until both agents' ready reports of this run reached the plant itself.
///
/// Zenoh's matching status says only that *some* subscriber exists (a recorder
/// would do); a report received straight from agent `i` proves that its link to
/// the plant is up and that its force subscription, declared before the report
/// on the same link, is known here, so no force sample of tick 0 can be lost.
/// (The supervisor repeats its start command, and the agents their reports,
/// until everyone is ready.)
fn wait_for_agents(io: &PlantIo, run_id: u64, timeout: Duration) -> anyhow::Result<()> {
    let deadline = Instant::now() + timeout;
    let mut ready = [false; 2];
    while !ready.iter().all(|&r| r) {
        let left = deadline.saturating_duration_since(Instant::now());
        match io.inputs.recv_timeout(left) {
            Ok(Input::AgentReady { id, run_id: of }) if of == run_id => {
                ready[id.index()] = true
            }
            Ok(Input::AgentLeft(id)) => bail!("agent {id} went away before the run began"),
            Ok(Input::Command(Command {
                kind: CommandKind::Stop { .. },
                ..
            })) => {
                bail!("stopped by the supervisor before the run began")
            }
            Ok(_) => {}
            Err(RecvTimeoutError::Timeout) => {
                let missing: Vec<String> = (1..=2)
                    .filter(|&i| !ready[i - 1])
                    .map(|i| format!("agent {i}"))
                    .collect();
                bail!(
                    "no ready report from {} within {:.0} s: is it running and connected to the plant?",
                    missing.join(" and "),
                    timeout.as_secs_f64()
                );
            }
            Err(RecvTimeoutError::Disconnected) => bail!("the Zenoh session closed"),
        }
    }
    Ok(())
}

/// Prepares, announces and runs one trial.
fn serve_run(
    io: &PlantIo,
    run_id: u64,
    spec: &RunSpec,
    own_config: Option<&Config>,
    wait: Duration,
) -> anyhow::Result<DoneReport> {
    let config = Config::from_toml(&spec.config_toml).context("the supervisor's configuration")?;
    if let Some(own) = own_config {
        if own.plant != config.plant || own.trajectory != config.trajectory {
            bail!("the supervisor's plant or trajectory configuration differs from this plant's --config");
        }
    }
    let plant = Plant::new(&config.plant, config.trajectory.clone())?;
    net::wait_matching(&io.state, Duration::from_secs(10))?;
    wait_for_agents(io, run_id, wait)?;
    publish_status(io, run_id, 0, StatusKind::Ready)?;
    tracing::info!(run_id, clock = ?spec.clock, "ready");
    loop {
        match next_command(&io.inputs, wait)? {
            Command {
                header,
                kind: CommandKind::Go,
            } if header.run_id == run_id => break,
            Command {
                kind: CommandKind::Stop { .. },
                ..
            } => bail!("stopped by the supervisor before the run began"),
            _ => continue,
        }
    }
    let ticks = config.trial.ticks(config.plant.control_rate_hz);
    let timeout = Duration::from_millis(spec.tick_timeout_ms);
    let mut run = Run {
        io,
        run_id,
        plant,
        dx_max_mm: config.agent.dx_max_mm,
        object_change: config.scheduled_object_change(),
    };
    let started = Instant::now();
    let realtime = match spec.clock {
        Clock::Lockstep => {
            run.lockstep(ticks, timeout)?;
            None
        }
        Clock::Realtime => Some(run.realtime(ticks, config.plant.control_rate_hz)?),
    };
    Ok(DoneReport {
        ticks,
        end_stop_steps: run.plant.end_stop_steps(),
        wall_s: started.elapsed().as_secs_f64(),
        realtime,
    })
}

/// One trial in progress.
struct Run<'a> {
    io: &'a PlantIo,
    run_id: u64,
    plant: Plant,
    dx_max_mm: f64,
    /// The trial's sudden object change, if any (as `run_trial` applies it).
    object_change: Option<ScheduledObjectChange>,
}

/// A correction checked for this run and tick.
enum Checked {
    /// For the tick asked for.
    Current(f64),
    /// For an earlier tick.
    Stale(u64),
    /// Refused.
    Refused,
}

impl Run<'_> {
    /// Publishes both forces of the current tick (the critical path first), then
    /// the full state for the supervisor; returns when the forces left.
    fn publish_tick(&self) -> anyhow::Result<Instant> {
        let observation = self.plant.observe();
        let header = Header::new(self.run_id, observation.tick);
        let sent = Instant::now();
        for (publisher, force_n) in self
            .io
            .forces
            .iter()
            .zip([observation.forces.f1_n, observation.forces.f2_n])
        {
            net::put(
                publisher,
                &ForceSample {
                    header,
                    time_s: observation.time_s,
                    force_n,
                },
            )?;
        }
        net::put(
            &self.io.state,
            &PlantState::new(self.run_id, &observation, self.plant.end_stop_steps()),
        )?;
        Ok(sent)
    }

    /// Applies the trial's object change if `tick` is its tick: just before the
    /// tick's forces are read, as `hmc_supervisor::run_trial` does.
    fn change_object_at(&mut self, tick: u64) {
        if let Some(change) = self.object_change.as_ref().filter(|c| c.tick == tick) {
            tracing::info!(tick, object = ?change.object, "object changed");
            self.plant.set_object(&change.object);
        }
    }

    /// Checks a correction against this run, the tick expected and the envelope.
    fn check(&self, id: AgentId, c: &Correction, tick: u64) -> Checked {
        let rejects = &self.io.rejects;
        if c.header.run_id != self.run_id {
            rejects.reject(
                "other run",
                format!(
                    "agent {id}: run {} instead of {}",
                    c.header.run_id, self.run_id
                ),
            );
            Checked::Refused
        } else if c.header.tick > tick {
            rejects.reject(
                "future tick",
                format!("agent {id}: tick {} while at {tick}", c.header.tick),
            );
            Checked::Refused
        } else if !c.dx_mm.is_finite() || c.dx_mm.abs() > self.dx_max_mm {
            rejects.reject(
                "correction outside the envelope",
                format!("agent {id}: dx = {} mm", c.dx_mm),
            );
            Checked::Refused
        } else if c.header.tick < tick {
            Checked::Stale(c.header.tick)
        } else {
            Checked::Current(c.dx_mm)
        }
    }

    /// The plant owns simulated time: each tick waits for both corrections.
    fn lockstep(&mut self, ticks: u64, timeout: Duration) -> anyhow::Result<()> {
        for tick in 0..ticks {
            self.change_object_at(tick);
            self.publish_tick()?;
            let deadline = Instant::now() + timeout;
            let mut dx: [Option<f64>; 2] = [None, None];
            while dx.iter().any(Option::is_none) {
                let left = deadline.saturating_duration_since(Instant::now());
                match self.io.inputs.recv_timeout(left) {
                    Ok(Input::Correction { id, correction, .. }) => {
                        match self.check(id, &correction, tick) {
                            Checked::Current(value) => dx[id.index()] = Some(value),
                            Checked::Stale(old) => self.io.rejects.reject(
                                "stale tick",
                                format!("agent {id}: tick {old} while at {tick}"),
                            ),
                            Checked::Refused => {}
                        }
                    }
                    Ok(Input::AgentLeft(id)) => {
                        bail!("agent {id} went away (its liveliness token was dropped) at tick {tick}")
                    }
                    Ok(Input::Command(Command {
                        kind: CommandKind::Stop { reason },
                        ..
                    })) => {
                        bail!("stopped by the supervisor at tick {tick}: {reason}")
                    }
                    Ok(Input::Command(_) | Input::AgentReady { .. }) => {}
                    Err(RecvTimeoutError::Timeout) => {
                        let silent: Vec<String> = (1..=2)
                            .filter(|&i| dx[i - 1].is_none())
                            .map(|i| format!("agent {i}"))
                            .collect();
                        bail!(
                            "{} silent: no correction for tick {tick} within {} ms",
                            silent.join(" and "),
                            timeout.as_millis()
                        );
                    }
                    Err(RecvTimeoutError::Disconnected) => bail!("the Zenoh session closed"),
                }
            }
            self.plant
                .advance_tick([dx[0].unwrap_or(0.0), dx[1].unwrap_or(0.0)])?;
        }
        Ok(())
    }

    /// Paced by the wall clock: each tick publishes the forces and waits for the
    /// corrections until the middle of the period, then integrates. An agent
    /// that missed that deadline gets `dx = 0` for the period (the paper's
    /// baseline controller is the safe fallback) until it answers in time again;
    /// a late correction is never applied. An agent that goes away leaves its
    /// actuator on the fallback; the run goes on.
    fn realtime(&mut self, ticks: u64, rate_hz: f64) -> anyhow::Result<RealtimeReport> {
        let period = Duration::from_secs_f64(1.0 / rate_hz);
        let answer_window = period / 2;
        let start = Instant::now() + period;
        let mut latencies_us = LatencyHistogram::default();
        let (mut missed_ticks, mut late) = (0u64, 0u64);
        let mut missed_deadlines = [0u64; 2];
        let mut first_missed_tick: [Option<u64>; 2] = [None, None];
        let mut gone = [false; 2];
        for tick in 0..ticks {
            let scheduled = start + period.mul_f64(tick as f64);
            let now = Instant::now();
            if now < scheduled {
                std::thread::sleep(scheduled - now);
            } else if now - scheduled > answer_window {
                missed_ticks += 1;
            }
            self.change_object_at(tick);
            let sent = self.publish_tick()?;
            let deadline = sent + answer_window;
            let mut dx: [Option<f64>; 2] = [None, None];
            while (0..2).any(|i| dx[i].is_none() && !gone[i]) {
                let left = deadline.saturating_duration_since(Instant::now());
                let input = match self.io.inputs.recv_timeout(left) {
                    Ok(input) => input,
                    Err(RecvTimeoutError::Timeout) => break,
                    Err(RecvTimeoutError::Disconnected) => bail!("the Zenoh session closed"),
                };
                match input {
                    Input::Correction {
                        id,
                        correction,
                        received,
                    } => match self.check(id, &correction, tick) {
                        Checked::Current(value) => {
                            dx[id.index()] = Some(value);
                            latencies_us.record((received - sent).as_secs_f64() * 1e6);
                        }
                        Checked::Stale(_) => late += 1,
                        Checked::Refused => {}
                    },
                    Input::AgentLeft(id) => {
                        tracing::error!(id = %id, tick, "agent went away: its actuator stays on dx = 0");
                        gone[id.index()] = true;
                    }
                    Input::Command(Command {
                        kind: CommandKind::Stop { reason },
                        ..
                    }) => {
                        bail!("stopped by the supervisor at tick {tick}: {reason}")
                    }
                    Input::Command(_) | Input::AgentReady { .. } => {}
                }
            }
            for i in 0..2 {
                if dx[i].is_none() {
                    missed_deadlines[i] += 1;
                    if first_missed_tick[i].is_none() {
                        tracing::warn!(
                            agent = i + 1,
                            tick,
                            time_s = self.plant.time_s(),
                            "missed its deadline: dx = 0 from now until it answers in time"
                        );
                        first_missed_tick[i] = Some(tick);
                    }
                }
            }
            self.plant
                .advance_tick([dx[0].unwrap_or(0.0), dx[1].unwrap_or(0.0)])?;
        }
        let on_time = latencies_us.count();
        Ok(RealtimeReport {
            missed_ticks,
            late_corrections: late,
            missing_corrections: (2 * ticks).saturating_sub(on_time + late),
            missed_deadlines,
            first_missed_tick,
            latency_p50_us: latencies_us.quantile(0.5),
            latency_p99_us: latencies_us.quantile(0.99),
            latency_max_us: latencies_us.quantile(1.0),
        })
    }
}
