//! An agent process: one RLNN that hears only its own actuator's force sensor
//! and publishes only its own trajectory correction.

use crate::checkpoints;
use crate::cli::ConfigArgs;
use crate::net::{self, ZenohArgs};
use crate::rejects::Rejects;
use anyhow::{bail, Context};
use clap::Args;
use hmc_agent::{Agent, AgentId};
use hmc_config::Config;
use hmc_protocol::{
    AgentStart, Command, CommandKind, Correction, ForceSample, Header, Keys, Role, Status,
    StatusKind,
};
use std::path::{Path, PathBuf};
use std::sync::mpsc::{self, RecvTimeoutError};
use std::sync::{Arc, Mutex};
use std::time::Duration;
use zenoh::pubsub::Publisher;
use zenoh::sample::SampleKind;
use zenoh::{Session, Wait};

/// Arguments of `hmc-agent`.
#[derive(Debug, Args)]
pub struct AgentArgs {
    /// Which actuator this agent drives: 1 (left) or 2 (right).
    #[arg(long)]
    pub id: AgentId,
    #[command(flatten)]
    pub zenoh: ZenohArgs,
    #[command(flatten)]
    pub config: ConfigArgs,
    /// How long to wait for the supervisor's commands (s).
    #[arg(long, default_value_t = 60.0)]
    pub wait_timeout: f64,
    /// Start the first fresh run from this checkpoint instead of the seed's
    /// weights (its net size must match `agent.hidden_units` of --config, default 10).
    #[arg(long, value_name = "FILE.hmcw")]
    pub load_weights: Option<PathBuf>,
    /// Save this agent's checkpoint here after each run (and when told to stop).
    #[arg(long, value_name = "FILE.hmcw")]
    pub save_weights: Option<PathBuf>,
}

/// Writes the checkpoint of `agent` to `path`, if one was asked for.
fn save_checkpoint(path: Option<&Path>, agent: &Agent) -> anyhow::Result<()> {
    if let Some(path) = path {
        checkpoints::save(path, agent)?;
        tracing::info!(path = %path.display(), "checkpoint written");
    }
    Ok(())
}

/// What reaches the agent's main thread.
enum Event {
    Command(Command),
    PlantLeft,
}

/// The run an agent takes part in.
struct ActiveRun {
    run_id: u64,
    config: Config,
    agent: Agent,
    last_tick: Option<u64>,
}

/// Runs the agent process until the supervisor says stop.
pub fn run(args: &AgentArgs) -> anyhow::Result<()> {
    let id = args.id;
    let own_config = args.config.project_config_if_given()?;
    let mut loaded = match &args.load_weights {
        Some(path) => {
            let hidden = own_config
                .as_ref()
                .map_or(hmc_agent::AgentParams::default().hidden_units, |c| {
                    c.agent.hidden_units
                });
            Some(checkpoints::load(path, hidden)?)
        }
        None => None,
    };
    let session = args.zenoh.open(args.config.zenoh_file()?)?;
    let keys = args.zenoh.keys();
    let correction = Arc::new(net::declare_publisher::<Correction>(
        &session,
        keys.correction(id),
    )?);
    let status = net::declare_publisher::<Status>(&session, keys.status(Role::Agent(id)))?;
    let active: Arc<Mutex<Option<ActiveRun>>> = Arc::new(Mutex::new(None));
    let rejects = Arc::new(Rejects::default());
    let (tx, events) = mpsc::channel();

    subscribe_force(&session, &keys, id, &active, &correction, &rejects)?;
    let commands = tx.clone();
    net::subscribe(
        &session,
        keys.command(),
        &rejects,
        move |command: Command| drop(commands.send(Event::Command(command))),
    )?;
    session
        .liveliness()
        .declare_subscriber(keys.alive(Role::Plant))
        .callback(move |sample| {
            if sample.kind() == SampleKind::Delete {
                drop(tx.send(Event::PlantLeft));
            }
        })
        .background()
        .wait()
        .map_err(|e| anyhow::anyhow!("cannot watch the plant's liveliness: {e}"))?;
    let _alive = net::declare_alive(&session, keys.alive(Role::Agent(id)))?;
    tracing::info!(
        id = %id,
        namespace = keys.namespace(),
        "agent up, waiting for the supervisor"
    );

    let wait = Duration::from_secs_f64(args.wait_timeout);
    let report = |run_id: u64, kind: StatusKind| {
        net::put(
            &status,
            &Status {
                header: Header::new(run_id, 0),
                role: Role::Agent(id),
                kind,
            },
        )
    };
    let result = (|| loop {
        let event = match events.recv_timeout(wait) {
            Ok(event) => event,
            // During a run, commands are rare (the plant's departure is watched
            // instead); the timeout bounds only the wait for a run to begin.
            Err(RecvTimeoutError::Timeout) if active.lock().expect("agent lock").is_some() => {
                continue
            }
            Err(RecvTimeoutError::Timeout) => {
                bail!(
                    "no command from the supervisor within {:.0} s",
                    wait.as_secs_f64()
                )
            }
            Err(RecvTimeoutError::Disconnected) => bail!("the Zenoh session closed"),
        };
        match event {
            Event::PlantLeft => {
                let running = active.lock().expect("agent lock").as_ref().map(|run| {
                    let ticks = run.config.trial.ticks(run.config.plant.control_rate_hz);
                    (
                        run.run_id,
                        run.last_tick,
                        run.last_tick.is_some_and(|t| t + 1 >= ticks),
                    )
                });
                match running {
                    // The plant leaves after the last tick of a finished run: normal.
                    Some((run_id, _, true)) => {
                        tracing::info!(id = %id, run_id, "the plant finished its run and left: exiting");
                        if let Some(run) = active.lock().expect("agent lock").as_ref() {
                            save_checkpoint(args.save_weights.as_deref(), &run.agent)?;
                        }
                        return Ok(());
                    }
                    Some((run_id, tick, false)) => {
                        report(
                            run_id,
                            StatusKind::Failed {
                                message: format!("agent {id}: the plant went away"),
                            },
                        )
                        .ok();
                        bail!(
                            "the plant went away during run {run_id} (last force at tick {tick:?})"
                        );
                    }
                    None => {}
                }
            }
            Event::Command(Command {
                kind: CommandKind::Stop { reason },
                ..
            }) => {
                if let Some(run) = active.lock().expect("agent lock").as_ref() {
                    save_checkpoint(args.save_weights.as_deref(), &run.agent)?;
                }
                // A stop with a reason ends work that failed elsewhere.
                if !reason.is_empty() {
                    bail!("stopped by the supervisor: {reason}");
                }
                tracing::info!(id = %id, "stop: exiting");
                return Ok(());
            }
            Event::Command(Command {
                kind: CommandKind::Go,
                ..
            }) => {}
            Event::Command(Command {
                header,
                kind: CommandKind::Start(spec),
            }) => {
                if active
                    .lock()
                    .expect("agent lock")
                    .as_ref()
                    .is_some_and(|run| run.run_id == header.run_id)
                {
                    // A repeated start for the run already prepared: announce again.
                    report(header.run_id, StatusKind::Ready)?;
                    continue;
                }
                let config = Config::from_toml(&spec.config_toml)
                    .context("the supervisor's configuration")?;
                if let Some(own) = &own_config {
                    if own.agent != config.agent {
                        let message = format!("agent {id}: the supervisor's [agent] configuration differs from this agent's --config");
                        report(
                            header.run_id,
                            StatusKind::Failed {
                                message: message.clone(),
                            },
                        )
                        .ok();
                        bail!(message);
                    }
                }
                let previous = active.lock().expect("agent lock").take();
                if let Some(run) = &previous {
                    save_checkpoint(args.save_weights.as_deref(), &run.agent)?;
                }
                let agent = match spec.agents {
                    AgentStart::Fresh => match loaded.take() {
                        Some(agent) => {
                            tracing::info!(id = %id, "starting from the checkpoint of --load-weights");
                            agent
                        }
                        None => Agent::for_trial(&config.agent, config.trial.seed, id),
                    },
                    AgentStart::Continue => match previous {
                        Some(run) if run.agent.params() == &config.agent => run.agent,
                        other => {
                            let message = format!(
                                "agent {id}: asked to continue, but {}",
                                if other.is_some() {
                                    "the [agent] settings changed since the previous run"
                                } else {
                                    "this process has run nothing yet"
                                }
                            );
                            report(
                                header.run_id,
                                StatusKind::Failed {
                                    message: message.clone(),
                                },
                            )
                            .ok();
                            bail!(message);
                        }
                    },
                };
                *active.lock().expect("agent lock") = Some(ActiveRun {
                    run_id: header.run_id,
                    config,
                    agent,
                    last_tick: None,
                });
                net::wait_matching(&correction, Duration::from_secs(10))?;
                report(header.run_id, StatusKind::Ready)?;
                tracing::info!(id = %id, run_id = header.run_id, "ready");
            }
        }
    })();
    rejects.log_summary(&format!("agent {id}"));
    if result.is_err() {
        std::thread::sleep(Duration::from_millis(200));
    }
    result
}

/// The fast path: each force sample is answered inside the subscriber callback.
fn subscribe_force(
    session: &Session,
    keys: &Keys,
    id: AgentId,
    active: &Arc<Mutex<Option<ActiveRun>>>,
    correction: &Arc<Publisher<'static>>,
    rejects: &Arc<Rejects>,
) -> anyhow::Result<()> {
    let active = active.clone();
    let correction = correction.clone();
    let rejects = rejects.clone();
    session
        .declare_subscriber(keys.force(id))
        .callback(move |sample| {
            let force = match net::decode::<ForceSample>(&sample) {
                Ok(force) => force,
                Err(error) => return rejects.reject("malformed force", error),
            };
            let mut guard = active.lock().expect("agent lock");
            let Some(run) = guard.as_mut() else {
                return rejects.reject(
                    "no run",
                    format!("force for run {} before any start", force.header.run_id),
                );
            };
            let tick = force.header.tick;
            if force.header.run_id != run.run_id {
                return rejects.reject(
                    "other run",
                    format!("run {} instead of {}", force.header.run_id, run.run_id),
                );
            }
            // The plant publishes every tick once, in order: anything but the
            // next tick is refused (a stale or a future one).
            let expected = run.last_tick.map_or(0, |last| last + 1);
            if tick < expected {
                return rejects.reject("stale tick", format!("tick {tick}, expected {expected}"));
            }
            if tick > expected {
                return rejects.reject("future tick", format!("tick {tick}, expected {expected}"));
            }
            if !force.force_n.is_finite() {
                return rejects.reject(
                    "non-finite force",
                    format!("F = {} at tick {tick}", force.force_n),
                );
            }
            run.last_tick = Some(tick);
            let mode = run
                .config
                .trial
                .mode_at_tick(tick, run.config.plant.control_rate_hz);
            let output = run.agent.step(force.force_n, mode);
            let message = Correction::new(Header::new(run.run_id, tick), &output);
            drop(guard);
            if let Err(error) = net::put(&correction, &message) {
                tracing::error!("{error:#}");
            }
        })
        .background()
        .wait()
        .map_err(|e| anyhow::anyhow!("cannot subscribe to force {id}: {e}"))?;
    Ok(())
}
