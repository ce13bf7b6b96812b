//! The supervisor process: waits for the plant and both agents, hands out the
//! run's configuration and seed, starts the trial, records every tick, prints
//! the summary and tells the processes to stop.

use crate::cli::{progress_bar, ConfigArgs};
use crate::net::{self, ZenohArgs};
use crate::recording::Recording;
use crate::rejects::Rejects;
use crate::run_args::{print_human, trial_config, Learning};
use anyhow::bail;
use clap::{Args, ValueEnum};
use hmc_agent::AgentId;
use hmc_config::Config;
use hmc_protocol::{
    AgentStart, Clock, Command, CommandKind, Correction, DoneReport, Header, Keys, PlantState,
    Role, RunSpec, Status, StatusKind,
};
use hmc_supervisor::{TickRecord, TrialRecorder, TrialSummary};
use std::collections::{BTreeMap, BTreeSet};
use std::path::PathBuf;
use std::sync::mpsc::{self, Receiver, RecvTimeoutError};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use zenoh::pubsub::Publisher;
use zenoh::sample::SampleKind;
use zenoh::{Session, Wait};

/// How the plant keeps time (command-line form of [`Clock`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ClockArg {
    /// The plant waits for both corrections of every tick (deterministic).
    Lockstep,
    /// The plant runs at 100 Hz of wall time, holding the latest corrections.
    Realtime,
}

/// What a distributed trial runs and where its results go.
#[derive(Debug, Clone, Args)]
pub struct TrialArgs {
    /// Learning schedule; default: the configuration's phases (the typical trial).
    #[arg(long, value_enum)]
    pub learning: Option<Learning>,
    /// Simulated duration (s); default: the configuration's (120 s).
    #[arg(long, value_name = "S")]
    pub duration: Option<f64>,
    /// Seed of the trial; default: the configuration's (0).
    #[arg(long, value_name = "N")]
    pub seed: Option<u64>,
    /// Lockstep (default) or real time.
    #[arg(long, value_enum, default_value = "lockstep")]
    pub clock: ClockArg,
    /// How long the plant waits for a correction before it calls an agent silent (ms).
    #[arg(long, default_value_t = 2000)]
    pub tick_timeout_ms: u64,
    /// How long to wait for the other processes to appear and get ready (s).
    #[arg(long, default_value_t = 30.0)]
    pub wait_timeout: f64,
    /// Directory for run.mcap, ticks.csv and summary.json.
    #[arg(long, default_value = "results/run")]
    pub out: PathBuf,
    /// Print the summary as one JSON object (as `hmc simulate --json`).
    #[arg(long)]
    pub json: bool,
}

/// Arguments of `hmc supervise`.
#[derive(Debug, Args)]
pub struct SuperviseArgs {
    #[command(flatten)]
    pub zenoh: ZenohArgs,
    #[command(flatten)]
    pub config: ConfigArgs,
    #[command(flatten)]
    pub trial: TrialArgs,
}

/// What reaches the supervisor's loop.
enum Event {
    Alive(Role),
    Left(Role),
    State(PlantState),
    Correction(AgentId, Correction),
    Status(Status),
}

/// One tick being assembled from its messages.
#[derive(Default)]
struct PartialTick {
    state: Option<PlantState>,
    corrections: [Option<Correction>; 2],
}

impl PartialTick {
    fn complete(&self) -> bool {
        self.state.is_some() && self.corrections.iter().all(Option::is_some)
    }
}

const PROCESSES: [Role; 3] = [
    Role::Plant,
    Role::Agent(AgentId::One),
    Role::Agent(AgentId::Two),
];

/// Runs `hmc supervise`: one trial across the processes.
pub fn run(args: &SuperviseArgs) -> anyhow::Result<()> {
    let config = trial_config(
        args.config.load()?,
        args.trial.learning,
        args.trial.duration,
        args.trial.seed,
    )?;
    let session = args.zenoh.open(args.config.zenoh_file()?)?;
    let summary = supervise(&session, &args.zenoh, &config, &args.trial)?;
    if args.trial.json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
    } else {
        print_human(&config, &summary);
    }
    Ok(())
}

struct SupervisorIo {
    events: Receiver<Event>,
    command: Publisher<'static>,
    rejects: Arc<Rejects>,
}

fn declare(session: &Session, zenoh: &ZenohArgs) -> anyhow::Result<SupervisorIo> {
    let keys = zenoh.keys();
    let (tx, events) = mpsc::channel();
    let rejects = Arc::new(Rejects::default());
    let fail = |what: &str, e: zenoh::Error| anyhow::anyhow!("cannot subscribe to {what}: {e}");

    let alive = tx.clone();
    let watched = keys.clone();
    session
        .liveliness()
        .declare_subscriber(keys.all_alive())
        .history(true)
        .callback(move |sample| {
            if let Some(role) = watched.role_of_alive(sample.key_expr().as_str()) {
                let event = match sample.kind() {
                    SampleKind::Put => Event::Alive(role),
                    SampleKind::Delete => Event::Left(role),
                };
                drop(alive.send(event));
            }
        })
        .background()
        .wait()
        .map_err(|e| fail("liveliness", e))?;

    let states = tx.clone();
    net::subscribe(session, keys.plant_state(), &rejects, move |state| {
        drop(states.send(Event::State(state)))
    })?;
    for id in AgentId::BOTH {
        let corrections = tx.clone();
        net::subscribe(session, keys.correction(id), &rejects, move |correction| {
            drop(corrections.send(Event::Correction(id, correction)))
        })?;
    }
    for role in PROCESSES {
        let statuses = tx.clone();
        net::subscribe(session, keys.status(role), &rejects, move |status| {
            drop(statuses.send(Event::Status(status)))
        })?;
    }

    Ok(SupervisorIo {
        events,
        command: net::declare_publisher::<Command>(session, keys.command())?,
        rejects,
    })
}

fn names(roles: &BTreeSet<String>) -> String {
    roles.iter().cloned().collect::<Vec<_>>().join(", ")
}

/// Runs one trial of `config` across the processes, then tells them to stop;
/// returns the trial's summary.
pub fn supervise(
    session: &Session,
    zenoh: &ZenohArgs,
    config: &Config,
    trial: &TrialArgs,
) -> anyhow::Result<TrialSummary> {
    let supervisor = Supervisor::new(session, zenoh)?;
    let result = supervisor.run(config, trial, AgentStart::Fresh, true, &mut |_| {});
    supervisor.stop(result.as_ref().err());
    result
}

/// A supervisor session: its subscriptions, command publisher and liveliness
/// token, for any number of trials in a row with the same processes.
pub struct Supervisor {
    io: SupervisorIo,
    keys: Keys,
    alive: Mutex<BTreeSet<Role>>,
    _token: zenoh::liveliness::LivelinessToken,
}

impl Supervisor {
    /// Declares everything on `session`.
    pub fn new(session: &Session, zenoh: &ZenohArgs) -> anyhow::Result<Self> {
        let keys = zenoh.keys();
        let io = declare(session, zenoh)?;
        let token = net::declare_alive(session, keys.alive(Role::Supervisor))?;
        Ok(Self {
            io,
            keys,
            alive: Mutex::new(BTreeSet::new()),
            _token: token,
        })
    }

    /// Runs one trial of `config`, with the agents as `agents` says, recording it
    /// under `trial.out` if `record`; `on_tick` sees every tick in order.
    pub fn run(
        &self,
        config: &Config,
        trial: &TrialArgs,
        agents: AgentStart,
        record: bool,
        on_tick: &mut dyn FnMut(&TickRecord),
    ) -> anyhow::Result<TrialSummary> {
        let mut alive = self.alive.lock().expect("supervisor lock");
        let run = Run {
            io: &self.io,
            keys: &self.keys,
            config,
            trial,
            run_id: new_run_id(),
            agents,
            record,
        };
        run.execute(&mut alive, on_tick)
    }

    /// Tells every process to stop (with the error that ended the work, if any).
    pub fn stop(&self, error: Option<&anyhow::Error>) {
        let stop = Command {
            header: Header::new(0, 0),
            kind: CommandKind::Stop {
                reason: error.map(|e| format!("{e:#}")).unwrap_or_default(),
            },
        };
        net::put(&self.io.command, &stop).ok();
        self.io.rejects.log_summary("supervisor");
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// One trial being supervised.
struct Run<'a> {
    io: &'a SupervisorIo,
    keys: &'a Keys,
    config: &'a Config,
    trial: &'a TrialArgs,
    run_id: u64,
    agents: AgentStart,
    record: bool,
}

fn new_run_id() -> u64 {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64);
    nanos ^ (u64::from(std::process::id()) << 32)
}

impl Run<'_> {
    fn execute(
        &self,
        alive: &mut BTreeSet<Role>,
        on_tick: &mut dyn FnMut(&TickRecord),
    ) -> anyhow::Result<TrialSummary> {
        let Run {
            io,
            keys,
            config,
            trial,
            run_id,
            agents,
            record,
        } = *self;
        let wait = Duration::from_secs_f64(trial.wait_timeout);

        // 1. Every process alive (known from an earlier run, or awaited).
        let deadline = Instant::now() + wait;
        while !PROCESSES.iter().all(|r| alive.contains(r)) {
            match io
                .events
                .recv_timeout(deadline.saturating_duration_since(Instant::now()))
            {
                Ok(Event::Alive(role)) => {
                    tracing::info!(%role, "alive");
                    alive.insert(role);
                }
                Ok(Event::Left(role)) => {
                    alive.remove(&role);
                }
                Ok(_) => {}
                Err(_) => {
                    let missing: BTreeSet<String> = PROCESSES
                        .iter()
                        .filter(|r| !alive.contains(*r))
                        .map(|r| r.to_string())
                        .collect();
                    bail!(
                    "not alive after {:.0} s: {} (are hmc-plant and hmc-agent --id 1/2 running, \
                     in namespace {}, and connected to this supervisor?)",
                    wait.as_secs_f64(),
                    names(&missing),
                    keys.namespace()
                );
                }
            }
        }

        // 2. Hand out the run (repeated until every process is ready).
        let spec = RunSpec {
            config_toml: config.to_toml(),
            clock: match trial.clock {
                ClockArg::Lockstep => Clock::Lockstep,
                ClockArg::Realtime => Clock::Realtime,
            },
            tick_timeout_ms: trial.tick_timeout_ms,
            agents,
        };
        let start = Command {
            header: Header::new(run_id, 0),
            kind: CommandKind::Start(spec),
        };
        let mut ready = BTreeSet::new();
        let deadline = Instant::now() + wait;
        let mut next_start = Instant::now();
        while !PROCESSES.iter().all(|r| ready.contains(r)) {
            if Instant::now() >= next_start {
                net::put(&io.command, &start)?;
                next_start = Instant::now() + Duration::from_millis(250);
            }
            if Instant::now() >= deadline {
                let missing: BTreeSet<String> = PROCESSES
                    .iter()
                    .filter(|r| !ready.contains(*r))
                    .map(|r| r.to_string())
                    .collect();
                bail!(
                    "not ready after {:.0} s: {}",
                    wait.as_secs_f64(),
                    names(&missing)
                );
            }
            match io.events.recv_timeout(Duration::from_millis(100)) {
                Ok(Event::Status(status)) if status.header.run_id == run_id => match status.kind {
                    StatusKind::Ready => {
                        ready.insert(status.role);
                    }
                    StatusKind::Failed { message } => bail!("{} failed: {message}", status.role),
                    StatusKind::Done(_) => {}
                },
                Ok(Event::Left(role)) if PROCESSES.contains(&role) => {
                    bail!("{role} went away before the run began")
                }
                _ => {}
            }
        }
        tracing::info!(run_id, seed = config.trial.seed, "every process ready: go");
        net::put(
            &io.command,
            &Command {
                header: Header::new(run_id, 0),
                kind: CommandKind::Go,
            },
        )?;

        // 3. Record every tick until the plant is done.
        let ticks = config.trial.ticks(config.plant.control_rate_hz);
        let mut recording = if record {
            Some(Recording::create(&trial.out, keys)?)
        } else {
            None
        };
        let mut recorder = TrialRecorder::new(config, config.trial.seed);
        let mut pending: BTreeMap<u64, PartialTick> = BTreeMap::new();
        let mut next_tick = 0u64;
        let mut done: Option<DoneReport> = None;
        let stall = Duration::from_millis(trial.tick_timeout_ms) + Duration::from_secs(3);
        let realtime = trial.clock == ClockArg::Realtime;
        let bar = progress_bar(ticks, "ticks");
        let mut last_progress = Instant::now();
        let mut missing_corrections = 0u64;
        // Real time: since which tick each agent has been silent, once reported.
        let mut silent_since: [Option<u64>; 2] = [None, None];
        loop {
            // Emit every tick that is complete (in real time: also those the plant
            // has moved two ticks past, whatever is missing).
            while let Some(partial) = pending.get(&next_tick) {
                let overtaken = realtime
                    && (done.is_some() || pending.contains_key(&(next_tick + 2)))
                    && partial.state.is_some();
                if !(partial.complete() || overtaken) {
                    break;
                }
                let partial = pending.remove(&next_tick).expect("present");
                let state = partial.state.expect("checked");
                missing_corrections +=
                    partial.corrections.iter().filter(|c| c.is_none()).count() as u64;
                for (i, correction) in partial.corrections.iter().enumerate() {
                    match (correction, silent_since[i]) {
                        (None, None) => {
                            tracing::warn!(
                                "agent {} silent since tick {next_tick} (t = {:.2} s): the plant holds dx = 0 for it",
                                i + 1,
                                state.time_s
                            );
                            silent_since[i] = Some(next_tick);
                        }
                        (Some(_), Some(since)) => {
                            tracing::info!(
                                "agent {} answers again at tick {next_tick} (silent since {since})",
                                i + 1
                            );
                            silent_since[i] = None;
                        }
                        _ => {}
                    }
                }
                let record = TickRecord {
                    observation: state.observation(),
                    mode: config
                        .trial
                        .mode_at_tick(next_tick, config.plant.control_rate_hz),
                    agents: partial
                        .corrections
                        .map(|c| c.map(|c| c.output()).unwrap_or_default()),
                };
                recorder.record(&record);
                on_tick(&record);
                if let Some(recording) = recording.as_mut() {
                    recording.record(
                        &record,
                        &state,
                        [
                            partial.corrections[0].as_ref(),
                            partial.corrections[1].as_ref(),
                        ],
                    )?;
                }
                next_tick += 1;
                bar.set_position(next_tick);
                last_progress = Instant::now();
            }
            if let Some(report) = &done {
                if next_tick >= report.ticks {
                    break;
                }
            }
            let event = match io.events.recv_timeout(Duration::from_millis(200)) {
                Ok(event) => event,
                Err(RecvTimeoutError::Timeout) => {
                    if last_progress.elapsed() > stall {
                        let partial = pending.get(&next_tick);
                        let mut silent = Vec::new();
                        if partial.and_then(|p| p.state).is_none() {
                            silent.push("plant".to_string());
                        }
                        for i in 0..2 {
                            if partial.and_then(|p| p.corrections[i]).is_none() {
                                silent.push(format!("agent {}", i + 1));
                            }
                        }
                        bail!(
                            "no progress for {:.1} s at tick {next_tick}: nothing from {}",
                            stall.as_secs_f64(),
                            silent.join(", ")
                        );
                    }
                    continue;
                }
                Err(RecvTimeoutError::Disconnected) => bail!("the Zenoh session closed"),
            };
            let of_run = |header: &Header, what: &str| {
                let ours = header.run_id == run_id;
                if !ours {
                    io.rejects
                        .reject("other run", format!("{what} of run {}", header.run_id));
                }
                ours && header.tick >= next_tick && header.tick < ticks
            };
            match event {
                Event::State(state) if of_run(&state.header, "plant state") => {
                    pending.entry(state.header.tick).or_default().state = Some(state);
                }
                Event::Correction(id, correction) if of_run(&correction.header, "correction") => {
                    pending
                        .entry(correction.header.tick)
                        .or_default()
                        .corrections[id.index()] = Some(correction);
                }
                Event::Status(status) if status.header.run_id == run_id => match status.kind {
                    StatusKind::Done(report) if status.role == Role::Plant => {
                        if let Some(rt) = report.realtime {
                            tracing::info!(
                                missed_ticks = rt.missed_ticks,
                                late = rt.late_corrections,
                                missing = rt.missing_corrections,
                                missed_deadlines = ?rt.missed_deadlines,
                                first_missed_tick = ?rt.first_missed_tick,
                                p50_us = rt.latency_p50_us,
                                p99_us = rt.latency_p99_us,
                                max_us = rt.latency_max_us,
                                "real-time figures of the plant"
                            );
                        }
                        done = Some(report);
                    }
                    StatusKind::Failed { message } => {
                        bail!("{} failed at tick {next_tick}: {message}", status.role)
                    }
                    _ => {}
                },
                // In real time the plant carries on without a departed agent
                // (dx = 0 for its actuator); in lockstep nothing can go on.
                Event::Left(Role::Agent(id)) if realtime && done.is_none() => {
                    tracing::error!("agent {id} went away at tick {next_tick} (its liveliness token was dropped)");
                }
                Event::Left(role) if PROCESSES.contains(&role) && done.is_none() => {
                    bail!("{role} went away at tick {next_tick} (its liveliness token was dropped)")
                }
                _ => {}
            }
        }
        bar.finish_and_clear();
        let report = done.expect("loop ends when done");
        let summary = recorder.finish(report.end_stop_steps);
        tracing::info!(
            run_id,
            ticks = report.ticks,
            wall_s = report.wall_s,
            missing_corrections,
            "run done"
        );
        if let Some(recording) = recording {
            let files = recording.finish()?;
            crate::files::write_json(&trial.out.join("summary.json"), &summary)?;
            if let Some(rt) = report.realtime {
                crate::files::write_json(&trial.out.join("realtime.json"), &rt)?;
            }
            tracing::info!(mcap = %files[0].display(), csv = %files[1].display(), "run recorded");
        }
        Ok(summary)
    }
}
