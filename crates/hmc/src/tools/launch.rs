//! `hmc launch`: the whole system on loopback: the plant, both agents and the
//! supervisor as four processes with explicit endpoints and multicast scouting
//! off, supervised until the trial ends or one of them fails; with `--secure`,
//! over mutual TLS with passwords and access control in every process.

use crate::cli::{command_line, ConfigArgs, ToArgs};
use crate::node::net::{SessionArgs, ZenohArgs, ZenohMode};
use crate::node::supervisor::TrialArgs;
use crate::process::rt::RtArgs;
use crate::tools::secure::{Role, SecureRun};
use anyhow::{bail, Context};
use clap::Args;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus};
use std::time::{Duration, Instant};

/// Arguments of `hmc launch`.
#[derive(Debug, Args)]
pub struct LaunchArgs {
    /// The configuration of every process (the paper's setup is built in).
    #[command(flatten)]
    pub config: ConfigArgs,
    /// Zenoh flags for every process on top of the loopback links that launch
    /// sets up: `--connect` (a router, another host) goes to all four, `--listen`
    /// to the supervisor (where `hmc topics -e` and `hmc view -e` can connect).
    #[command(flatten, next_help_heading = "Zenoh")]
    pub zenoh: ZenohArgs,
    #[command(flatten)]
    pub trial: TrialArgs,
    /// Upper bound on the whole launch (s); every process is stopped after it
    /// [default: the trial's duration + 300 s].
    #[arg(long, value_name = "S", value_parser = crate::cli::seconds)]
    pub timeout: Option<f64>,
    /// Real-time scheduling of the plant's and agents' tick threads (passed on to them).
    #[command(flatten, next_help_heading = "Real time")]
    pub rt: crate::process::rt::RtArgs,
    /// Show every process's log on the terminal (as RUST_LOG=info does), not only
    /// in its file in the run folder (`OUT/plant.log`, `OUT/agent-1.log`, ...).
    #[arg(short, long)]
    pub verbose: bool,
    /// Serve the run live to Foxglove (`hmc view` as one more process), on
    /// 127.0.0.1:8765 or `--foxglove=HOST:PORT`.
    #[arg(long, value_name = "HOST:PORT", num_args = 0..=1, require_equals = true,
          default_missing_value = crate::tools::view::DEFAULT_ADDRESS, value_parser = crate::tools::view::parse_address)]
    pub foxglove: Option<(String, u16)>,
    /// The secured layout: throw-away keys and passwords for this run in
    /// `OUT/secure/` (a new certificate authority each run, its key never
    /// written), QUIC links with mutual TLS (each certificate's common name is
    /// its process's role), user/password authentication, and the access-control
    /// list of launch/secure/ applied by every process to its links
    /// (docs/security.md). Not with --foxglove, --connect, --listen, another
    /// --namespace or a Zenoh configuration file.
    #[arg(long)]
    pub secure: bool,
}

/// Zenoh setting of the launched processes: connect to no peer learnt of by gossip.
const NO_AUTOCONNECT: &str = "scouting/gossip/autoconnect:[]";

/// Index of the supervisor among the launched processes (plant, supervisor, agents).
const SUPERVISOR: usize = 1;

/// The directory of the running executable, where the other binaries are.
fn binary_dir() -> anyhow::Result<PathBuf> {
    let exe = std::env::current_exe().context("cannot locate the hmc executable")?;
    Ok(exe
        .parent()
        .context("executable has no directory")?
        .to_path_buf())
}

struct Process {
    name: String,
    child: Child,
    /// Its log file, if it has one.
    log: Option<PathBuf>,
    status: Option<ExitStatus>,
}

/// Where the launched processes log.
pub struct Logs<'a> {
    /// Each process logs to `DIR/NAME.log`.
    dir: &'a Path,
    /// Everything on the terminal too (`RUST_LOG=info` unless RUST_LOG is set),
    /// not only warnings and errors.
    detail: bool,
}

/// Starts `binary` of `dir` as the child `name`; with `logs`, its log goes to
/// its file (see [`Logs`]).
fn spawn(
    dir: &Path,
    binary: &str,
    name: &str,
    args: &[String],
    logs: Option<&Logs>,
) -> anyhow::Result<Process> {
    let path = dir.join(binary);
    let mut command = Command::new(&path);
    command.args(args);
    let mut log = None;
    if let Some(logs) = logs {
        let file = logs.dir.join(format!("{}.log", name.replace(' ', "-")));
        command.env(crate::cli::LOG_FILE_VAR, &file);
        if logs.detail && std::env::var_os("RUST_LOG").is_none() {
            command.env("RUST_LOG", "info");
        }
        log = Some(file);
    }
    let child = crate::process::children::spawn(command).with_context(|| {
        format!(
            "cannot start {} (is it built? `cargo build --release`)",
            path.display()
        )
    })?;
    tracing::debug!(process = name, pid = child.id(), "started");
    Ok(Process {
        name: name.to_string(),
        child,
        log,
        status: None,
    })
}

/// `hmc view` connected where the supervisor connects (the plant), listening
/// nowhere, serving Foxglove on `address`, ending with the plant.
fn spawn_viewer(
    dir: &Path,
    supervisor: &crate::node::net::ZenohArgs,
    (host, port): &(String, u16),
    logs: &Logs,
) -> anyhow::Result<Process> {
    let mut zenoh = supervisor.session.clone();
    zenoh.links.listen.clear();
    // The viewer, an inspector, reaches the other processes by gossip autoconnect.
    zenoh.links.cfg.retain(|item| item != NO_AUTOCONNECT);
    let foxglove = format!("--foxglove={host}:{port}");
    let words = command_line(&["view", &foxglove, "--exit-with-plant"], &[&zenoh]);
    spawn(dir, "hmc", "foxglove view", &words, Some(logs))
}

/// Time the viewer is given to reach the supervisor before the agents start.
const VIEWER_HEADSTART: Duration = Duration::from_millis(1000);

/// Time allowed beyond the trial's duration for start-up, a slow machine in
/// lockstep, and shutdown, unless `--timeout` says otherwise (s).
const LAUNCH_MARGIN_S: f64 = 300.0;

/// Runs `hmc launch`.
pub fn run(args: &LaunchArgs) -> anyhow::Result<()> {
    crate::process::lifecycle::install().context("cannot install the signal handlers")?;
    crate::process::lifecycle::exit_when_stuck();
    // Refuse a bad configuration here, before four processes start: the trial
    // the supervisor will run, as it will build it.
    let config = args.trial.schedule.apply(args.config.load()?)?;
    if args.zenoh.mode == Some(ZenohMode::Client) {
        bail!("hmc launch runs its processes as peers on loopback; for client mode (a router), start them yourself (docs/multihost.md)");
    }
    if args.secure {
        refuse_with_secure(args)?;
    }
    // One run per output directory, and none of an earlier run's files in it.
    let _lock = crate::output::outdir::OutputLock::acquire(&args.trial.out)?;
    crate::output::outdir::clear_run_files(&args.trial.out)?;
    let duration = config.trial.duration_s;
    let limit = args.timeout.unwrap_or(duration + LAUNCH_MARGIN_S);
    let dir = binary_dir()?;
    // Each process logs to its file in the run folder; the terminal shows their
    // warnings, the supervisor's progress line and the summary (all of it with
    // -v or RUST_LOG).
    let logs = &Logs {
        dir: &args.trial.out,
        detail: args.verbose,
    };
    let secure = args
        .secure
        .then(|| SecureRun::make(&args.trial.out.join("secure")))
        .transpose()?;
    let layout = match &secure {
        Some(run) => Layout::Secured(run),
        None => Layout::Plain,
    };
    let supervisor_config = layout.config(Role::Supervisor, &args.config);
    // The supervisor is a process of its own, started before the agents (they
    // connect to it).
    let (system, (supervisor, viewer)) = LocalSystem::start(
        layout,
        &args.zenoh,
        &args.config,
        args.rt,
        Some(logs),
        |zenoh| {
            // The viewer first, so that it hears the supervisor's start command.
            let viewer = match &args.foxglove {
                Some(address) => {
                    let (host, port) = address;
                    let url = format!("ws://{}:{port}", crate::tools::view::url_host(host));
                    tracing::info!(
                        "live view: open {url} in Foxglove (Open connection, Foxglove WebSocket)"
                    );
                    Some(spawn_viewer(&dir, zenoh, address, logs)?)
                }
                None => None,
            };
            let mut zenoh = zenoh.clone();
            zenoh
                .session
                .links
                .listen
                .extend(args.zenoh.links.listen.iter().cloned());
            if let Some(endpoint) = zenoh.links.listen.last() {
                tracing::info!(
                    "watch the run with `hmc topics --namespace {} --no-multicast-scouting -e {endpoint}` (or `hmc view -e {endpoint}`)",
                    zenoh.namespace
                );
            }
            let parts: [&dyn ToArgs; 3] = [&zenoh, &supervisor_config, &args.trial];
            let supervisor = spawn(
                &dir,
                "hmc",
                "supervisor",
                &command_line(&["supervise"], &parts),
                Some(logs),
            )?;
            if viewer.is_some() {
                // The run's start command reaches the viewer only once the plant's
                // gossip has led it to the supervisor; the supervisor sends it as soon
                // as the agents (started next) are up.
                std::thread::sleep(VIEWER_HEADSTART);
            }
            Ok((supervisor, viewer))
        },
    )?;
    let mut processes = system.into_processes();
    processes.insert(SUPERVISOR, supervisor);
    processes.extend(viewer);

    let outcome = watch(&mut processes, SUPERVISOR, Duration::from_secs_f64(limit));
    stop_all(&mut processes);
    outcome
}

/// Refuses, naming it, what `--secure` cannot be combined with.
fn refuse_with_secure(args: &LaunchArgs) -> anyhow::Result<()> {
    let links = &args.zenoh.links;
    if args.foxglove.is_some() {
        bail!("--secure cannot be combined with --foxglove (the viewer has no certificate of the run)");
    }
    if !links.connect.is_empty() || !links.listen.is_empty() {
        bail!("--secure cannot be combined with --connect or --listen (the secured processes link to each other only)");
    }
    if args.zenoh.namespace != hmc_protocol::DEFAULT_NAMESPACE {
        bail!("--secure cannot be combined with --namespace (the access-control list names the keys of `hmc`)");
    }
    if let Some(file) = args.config.zenoh_file()? {
        bail!(
            "--secure writes the Zenoh configuration of every process itself: --config {} is not taken",
            file.display()
        );
    }
    Ok(())
}

/// Waits until the supervisor ends (then gives the others 5 s to follow) or a
/// process fails or the time limit passes.
fn watch(processes: &mut [Process], supervisor: usize, limit: Duration) -> anyhow::Result<()> {
    let started = Instant::now();
    let mut grace: Option<Instant> = None;
    loop {
        if let Some(interrupt) = crate::process::lifecycle::interrupted() {
            tracing::warn!("{interrupt}: stopping every process");
            stop_with(processes, interrupt.signal);
            return Err(interrupt.into());
        }
        for p in processes.iter_mut().filter(|p| p.status.is_none()) {
            if let Some(status) = p.child.try_wait()? {
                if status.success() {
                    tracing::debug!(process = %p.name, "exited");
                } else if let Some(log) = &p.log {
                    tracing::error!(process = %p.name, %status, "failed (its log: {})", log.display());
                } else {
                    tracing::error!(process = %p.name, %status, "failed");
                }
                p.status = Some(status);
            }
        }
        let failed: Vec<String> = processes
            .iter()
            .filter_map(|p| {
                p.status
                    .filter(|s| !s.success())
                    .map(|s| format!("{} ({s})", p.name))
            })
            .collect();
        if let Some(status) = processes[supervisor].status {
            if !status.success() {
                bail!("the trial failed: {}", failed.join(", "));
            }
            if processes.iter().all(|p| p.status.is_some()) {
                if failed.is_empty() {
                    return Ok(());
                }
                bail!("the trial finished, but {} failed", failed.join(", "));
            }
            let since = *grace.get_or_insert_with(Instant::now);
            if since.elapsed() > Duration::from_secs(5) {
                tracing::warn!(
                    "processes still running 5 s after the supervisor ended: stopping them"
                );
                return Ok(());
            }
        } else if !failed.is_empty() {
            // Let the supervisor report what it saw, then stop.
            let since = *grace.get_or_insert_with(Instant::now);
            if since.elapsed() > Duration::from_secs(10) {
                bail!(
                    "{} failed; the supervisor did not end within 10 s",
                    failed.join(", ")
                );
            }
        }
        if started.elapsed() > limit {
            bail!(
                "the launch exceeded its time limit of {} s (--timeout)",
                limit.as_secs_f64()
            );
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Ends every process still running.
fn stop_all(processes: &mut [Process]) {
    for p in processes.iter_mut().filter(|p| p.status.is_none()) {
        tracing::warn!(process = %p.name, "killing");
        p.child.kill().ok();
        p.status = p.child.wait().ok();
    }
}

/// Forwards `signal` to every process still running and waits for them
/// (bounded by [`crate::process::children::STOP_GRACE`], then killed).
fn stop_with(processes: &mut [Process], signal: i32) {
    crate::process::children::stop(
        processes
            .iter_mut()
            .filter(|p| p.status.is_none())
            .map(|p| (p.name.as_str(), &mut p.child)),
        signal,
        crate::process::children::STOP_GRACE,
    );
    for p in processes.iter_mut().filter(|p| p.status.is_none()) {
        p.status = p.child.try_wait().ok().flatten();
    }
}

/// How the launched processes link up.
#[derive(Clone, Copy)]
pub enum Layout<'a> {
    /// Peers over TCP; the agents listen on loopback too, for inspectors.
    Plain,
    /// Peers over QUIC with mutual TLS, passwords and access control in every
    /// process, each with its Zenoh configuration of `run`; the agents listen
    /// nowhere.
    Secured(&'a SecureRun),
}

impl Layout<'_> {
    /// An endpoint on loopback for a process to listen on.
    fn endpoint(self) -> anyhow::Result<String> {
        match self {
            Layout::Plain => crate::node::net::loopback_endpoint(),
            Layout::Secured(_) => crate::node::net::loopback_quic_endpoint(),
        }
    }

    /// `config`, with `role`'s Zenoh configuration file if the layout has one.
    fn config(self, role: Role, config: &ConfigArgs) -> ConfigArgs {
        let mut config = config.clone();
        if let Layout::Secured(run) = self {
            config.config.push(run.zenoh_file(role));
        }
        config
    }
}

/// The plant and both agents as child processes on loopback, for a supervisor
/// that runs in this process (the experiments' `--distributed`). Dropping it
/// waits briefly for the children to exit (after the supervisor's stop), then
/// kills whatever still runs.
pub struct LocalSystem {
    processes: Vec<Process>,
}

impl LocalSystem {
    /// Starts the plant, lets `open_supervisor` start the supervisor with the
    /// returned flags (listening where the agents will connect: a session in this
    /// process, or a process of its own), then starts both agents, linked as
    /// `layout` says. Every process gets `zenoh`'s namespace, connect endpoints
    /// and `--cfg` settings on top of its loopback links, and `config`; `rt` goes
    /// to the plant and agents.
    pub fn start<T>(
        layout: Layout,
        zenoh: &ZenohArgs,
        config: &ConfigArgs,
        rt: RtArgs,
        logs: Option<&Logs>,
        open_supervisor: impl FnOnce(&ZenohArgs) -> anyhow::Result<T>,
    ) -> anyhow::Result<(Self, T)> {
        let dir = binary_dir()?;
        let plant_endpoint = layout.endpoint()?;
        let supervisor_endpoint = layout.endpoint()?;
        let flags = |connect: &[&str], listen: &[&str]| ZenohArgs {
            session: SessionArgs {
                mode: Some(ZenohMode::Peer),
                links: crate::node::net::LinkArgs {
                    connect: connect
                        .iter()
                        .map(|s| s.to_string())
                        .chain(zenoh.links.connect.iter().cloned())
                        .collect(),
                    listen: listen.iter().map(|s| s.to_string()).collect(),
                    no_multicast_scouting: true,
                    // The system's processes connect where they are told and to nothing
                    // they hear of by gossip (the links are fixed; no redundant session
                    // attempts); inspectors do autoconnect, and so reach every process.
                    cfg: [NO_AUTOCONNECT.to_string()]
                        .into_iter()
                        .chain(zenoh.links.cfg.iter().cloned())
                        .collect(),
                },
                namespace: zenoh.namespace.clone(),
            },
            wire: zenoh.wire,
        };
        let plant = command_line(
            &[],
            &[
                &flags(&[], &[&plant_endpoint]),
                &layout.config(Role::Plant, config),
                &rt,
            ],
        );
        let mut system = Self {
            processes: vec![spawn(&dir, "hmc-plant", "plant", &plant, logs)?],
        };
        let supervisor = open_supervisor(&flags(&[&plant_endpoint], &[&supervisor_endpoint]))?;
        for id in ["1", "2"] {
            // Agents connect to the plant and the supervisor only (no gossip
            // autoconnect): they have no link to each other. In the plain layout
            // they listen on loopback so that an inspector connected to any one
            // process, told of them by gossip, reaches them too (peers do not
            // forward other peers' samples); secured, nowhere.
            let listen = match layout {
                Layout::Plain => vec![crate::node::net::loopback_endpoint()?],
                Layout::Secured(_) => Vec::new(),
            };
            let listen: Vec<&str> = listen.iter().map(String::as_str).collect();
            let agent = flags(&[&plant_endpoint, &supervisor_endpoint], &listen);
            let config = layout.config(Role::agent(id)?, config);
            let words = command_line(&["--id", id], &[&agent, &config, &rt]);
            system.processes.push(spawn(
                &dir,
                "hmc-agent",
                &format!("agent {id}"),
                &words,
                logs,
            )?);
        }
        Ok((system, supervisor))
    }

    /// The processes, for a caller that watches them itself (plant, then agents).
    fn into_processes(mut self) -> Vec<Process> {
        std::mem::take(&mut self.processes)
    }
}

impl LocalSystem {
    /// The process ids of the children (for a thread that forwards signals while
    /// this system still owns, and has not reaped, them).
    pub fn pids(&self) -> Vec<u32> {
        self.processes.iter().map(|p| p.child.id()).collect()
    }
}

impl Drop for LocalSystem {
    fn drop(&mut self) {
        if let Some(interrupt) = crate::process::lifecycle::interrupted() {
            stop_with(&mut self.processes, interrupt.signal);
            return;
        }
        let deadline = Instant::now() + Duration::from_secs(5);
        while Instant::now() < deadline {
            for p in self.processes.iter_mut().filter(|p| p.status.is_none()) {
                p.status = p.child.try_wait().ok().flatten();
            }
            if self.processes.iter().all(|p| p.status.is_some()) {
                break;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        stop_all(&mut self.processes);
    }
}
