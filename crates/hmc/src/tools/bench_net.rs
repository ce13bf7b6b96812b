//! `hmc bench-net`: what the distributed system costs per tick, printed (a
//! benchmark, not a test).
//!
//! For each set of Zenoh options it measures, with the same configuration:
//!
//! 1. the raw Zenoh pattern of the lockstep loop: this process publishes one
//!    message to each of two replier processes per tick and waits for both
//!    answers (subscriber callbacks feeding a std channel, as in the plant); each
//!    replier answers inside its subscriber callback (as the agents do);
//! 2. the real system in lockstep: `hmc launch` (plant, both agents and the
//!    supervisor as processes, learning on), timed by the plant's tick loop
//!    (the `wall_s` of its `run done` log line).
//!
//! The raw pattern sends a `ForceSample` each way (2 messages out, 2 back per
//! tick); the real system also publishes the plant state, integrates the plant,
//! steps and trains both RLNNs, and its supervisor hears and records every
//! message. Rounds run over all option sets in turn; the summary shows the best
//! round of each measurement, as `hmc bench` does.
//!
//! The repliers are this binary again, started with the hidden `--replier`
//! flag; they exit by themselves when the benchmark's liveliness token goes
//! away or after a silence, and are killed at the end anyway.

use crate::cli::command_line;
use crate::node::net::{self, SessionArgs, ZenohArgs, ZenohMode};
use crate::node::supervisor::TrialArgs;
use crate::run_args::{Learning, ScheduleArgs};
use anyhow::{bail, Context};
use clap::{Args, ValueEnum};
use hmc_protocol::{AgentId, ForceSample, Header, Wire};
use hmc_supervisor::experiments::quantile;
use std::io::{Read, Write};
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{self, RecvTimeoutError};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};
use zenoh::sample::SampleKind;
use zenoh::Wait;

/// The figures' target: the real system at most this many times the raw pattern per tick.
const TARGET_RATIO: f64 = 1.2;
/// The figures' target: this many seconds of tick loop for 12,000 ticks.
const TARGET_S_PER_12K: f64 = 3.0;
/// How long one tick of the raw pattern may wait for its answers.
const TICK_TIMEOUT: Duration = Duration::from_secs(2);
/// How long to wait for the repliers to come up and be routed.
const STARTUP_TIMEOUT: Duration = Duration::from_secs(15);
/// A replier with nothing to answer for this long exits.
const REPLIER_IDLE: Duration = Duration::from_secs(30);

/// Arguments of `hmc bench-net`.
#[derive(Debug, Args)]
pub struct BenchNetArgs {
    /// Measured ticks of each measurement (the lockstep trial lasts this many control ticks).
    #[arg(long, default_value_t = 12_000)]
    pub ticks: u64,
    /// Unmeasured ticks of the raw pattern before the measured ones.
    #[arg(long, default_value_t = 1_000)]
    pub warmup: u64,
    /// Zenoh option sets to try, in this order (comma-separated).
    #[arg(
        long,
        value_enum,
        value_delimiter = ',',
        default_values_t = [Variant::Default, Variant::NoQos, Variant::Lowlatency, Variant::NoBatching]
    )]
    pub options: Vec<Variant>,
    /// Another Zenoh configuration key for every process of every measurement (repeatable).
    #[arg(long = "cfg", value_name = "KEY:VALUE")]
    pub cfg: Vec<String>,
    /// Rounds over all option sets; the summary shows each measurement's best round.
    #[arg(long, default_value_t = 2)]
    pub repeat: u32,
    /// Encoding of every message of the measurement: postcard or json.
    #[arg(long, default_value_t = Wire::Postcard, value_name = "postcard|json")]
    pub wire: Wire,
    /// Measure only the raw pattern (skip `hmc launch`).
    #[arg(long)]
    pub raw_only: bool,
    /// Internal: be replier 1 or 2 of the raw pattern (the benchmark starts them).
    #[arg(long, hide = true)]
    pub replier: Option<AgentId>,
    /// Internal: the benchmark's endpoint, for a replier.
    #[arg(long, hide = true, requires = "replier")]
    pub endpoint: Option<String>,
    /// Internal: the key-expression namespace of the raw pattern, for a replier.
    #[arg(long, hide = true, requires = "replier")]
    pub namespace: Option<String>,
}

/// A set of Zenoh options to measure.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Variant {
    /// Zenoh's defaults (hmc's own default is `lowlatency`).
    Default,
    /// `transport/unicast/qos/enabled:false` (one priority queue instead of eight).
    NoQos,
    /// `transport/unicast/lowlatency:true` with the `transport/unicast/qos/enabled:false` it requires.
    Lowlatency,
    /// `transport/link/tx/queue/batching/enabled:false` (no adaptive batching).
    NoBatching,
}

impl Variant {
    /// The variant's name on the command line.
    fn name(self) -> &'static str {
        match self {
            Variant::Default => "default",
            Variant::NoQos => "no-qos",
            Variant::Lowlatency => "lowlatency",
            Variant::NoBatching => "no-batching",
        }
    }

    /// The Zenoh keys of the variant, as `--cfg` values.
    fn keys(self) -> &'static [&'static str] {
        match self {
            // hmc's processes default to the low-latency transport: the other
            // variants turn it off explicitly.
            Variant::Default => &[
                "transport/unicast/lowlatency:false",
                "transport/unicast/qos/enabled:true",
            ],
            Variant::NoQos => &[
                "transport/unicast/lowlatency:false",
                "transport/unicast/qos/enabled:false",
            ],
            Variant::Lowlatency => &[
                "transport/unicast/lowlatency:true",
                "transport/unicast/qos/enabled:false",
            ],
            Variant::NoBatching => &[
                "transport/unicast/lowlatency:false",
                "transport/unicast/qos/enabled:true",
                "transport/link/tx/queue/batching/enabled:false",
            ],
        }
    }
}

/// Runs `hmc bench-net` (or one replier of it, with `--replier`).
pub fn run(args: &BenchNetArgs) -> anyhow::Result<()> {
    if let Some(id) = args.replier {
        let endpoint = args
            .endpoint
            .as_deref()
            .context("--replier needs --endpoint")?;
        let namespace = args
            .namespace
            .as_deref()
            .context("--replier needs --namespace")?;
        return replier(id, endpoint, namespace, &args.cfg, args.wire);
    }
    if args.ticks == 0 {
        bail!("--ticks must be at least 1");
    }
    if args.options.is_empty() {
        bail!("--options: name at least one option set");
    }
    let exe = std::env::current_exe().context("cannot locate the hmc executable")?;
    let rate_hz = hmc_config::Config::load(None, &[])
        .context("the built-in configuration")?
        .plant
        .control_rate_hz;
    let out_root = tempfile::Builder::new()
        .prefix("hmc-bench-net-")
        .tempdir()
        .context("a scratch directory for the launches")?;

    let target_s = TARGET_S_PER_12K * args.ticks as f64 / 12_000.0;
    crate::outln!(
        "hmc bench-net: {} measured ticks per measurement (raw pattern after {} warm-up ticks); \
         loopback TCP, peer mode, multicast scouting off",
        args.ticks,
        args.warmup
    )?;
    crate::outln!(
        "machine: {} cores, load average {} at start",
        std::thread::available_parallelism().map_or(0, |n| n.get()),
        load_average()
    )?;
    crate::outln!(
        "wire: {}; encoding and decoding the 5 messages of a lockstep tick costs {}",
        args.wire,
        Wire::ALL
            .map(|wire| format!("{:.2} us in {wire}", codec_us_per_tick(wire)))
            .join(", ")
    )?;
    if !args.cfg.is_empty() {
        crate::outln!("extra Zenoh keys everywhere: {}", args.cfg.join(" "))?;
    }

    // Rounds outside, option sets inside: a burst of load from elsewhere on the
    // machine then spreads over every option set instead of spoiling one.
    let mut rows: Vec<Row> = args
        .options
        .iter()
        .map(|&variant| Row {
            variant,
            raw: Vec::new(),
            lockstep: Vec::new(),
        })
        .collect();
    for round in 1..=args.repeat.max(1) {
        for row in &mut rows {
            let out = out_root
                .path()
                .join(format!("{}-{round}", row.variant.name()));
            measure(
                row,
                round,
                args,
                &Setup {
                    exe: &exe,
                    rate_hz,
                    out: &out,
                },
            )?;
        }
    }
    drop(out_root);

    print_summary(&rows, args, target_s)
}

/// Where and how one measurement runs.
struct Setup<'a> {
    exe: &'a Path,
    rate_hz: f64,
    /// The launch's output directory.
    out: &'a Path,
}

/// Measures one option set once: the raw pattern, then (unless `--raw-only`)
/// the lockstep launch; prints both and keeps them in `row`.
fn measure(row: &mut Row, round: u32, args: &BenchNetArgs, setup: &Setup) -> anyhow::Result<()> {
    let variant = row.variant;
    let cfg: Vec<String> = variant
        .keys()
        .iter()
        .map(|s| s.to_string())
        .chain(args.cfg.iter().cloned())
        .collect();
    crate::outln!(
        "\n[{}, round {round}] {}",
        variant.name(),
        variant.keys().join(" ")
    )?;
    let raw = raw_pattern(setup.exe, args, &cfg)
        .with_context(|| format!("raw pattern, options {}", variant.name()))?;
    crate::outln!(
        "  raw:      {} ticks in {:.3} s: mean {:.0} us, p50 {:.0} us, p99 {:.0} us, max {:.0} us per tick",
        args.ticks, raw.total_s, raw.mean_us, raw.p50_us, raw.p99_us, raw.max_us
    )?;
    std::io::stdout().flush().ok();
    if !args.raw_only {
        let figures = lockstep(setup.exe, args, setup.rate_hz, setup.out, &cfg)
            .with_context(|| format!("lockstep (hmc launch), options {}", variant.name()))?;
        crate::outln!(
            "  lockstep: {} ticks in {:.3} s: {:.0} us per tick ({:.1} s for the whole launch); {:.2}x this round's raw",
            figures.ticks,
            figures.wall_s,
            figures.per_tick_us(),
            figures.launch_s,
            figures.per_tick_us() / raw.mean_us
        )?;
        if let Some(note) = &figures.after_run {
            crate::outln!("  note: {note}")?;
        }
        std::io::stdout().flush().ok();
        row.lockstep.push(figures);
    }
    row.raw.push(raw);
    Ok(())
}

/// CPU time to encode and decode, once each, what crosses the wire at one
/// lockstep tick (two forces, two corrections, the plant state) on `wire`: the
/// best of 5 rounds of 12,000 ticks (us per tick).
fn codec_us_per_tick(wire: Wire) -> f64 {
    use hmc_protocol::{Applied, Correction, Message, PlantState};
    fn through<M: Message>(message: &M, wire: Wire, encoding: &str) -> M {
        let bytes = message.encode_on(std::hint::black_box(wire));
        M::decode_as(encoding, &bytes).expect("the bench's messages decode")
    }
    let header = Header::new(hmc_protocol::SessionId(u128::MAX / 3), u64::MAX / 7, 0);
    let mut force = ForceSample {
        header,
        time_s: 0.0,
        force_n: 1.0 / 3.0,
    };
    let mut correction = Correction {
        header,
        dx_mm: -0.123_456_789,
        mu_mm: 0.2,
        sigma_mm: 0.75,
        reward: 0.61,
        reward_estimate: 0.58,
        clipped: false,
    };
    let mut state = PlantState {
        header,
        time_s: 0.0,
        desired_position_m: 0.6,
        object_position_m: 0.599_87,
        object_velocity_m_s: 1e-3,
        f1_n: 2.5,
        f2_n: -2.25,
        end_stop_steps: 0,
        previous_tick: Applied::default(),
    };
    let encodings = (
        ForceSample::encoding_on(wire),
        Correction::encoding_on(wire),
        PlantState::encoding_on(wire),
    );
    (0..5)
        .map(|_| {
            let started = Instant::now();
            for tick in 0..12_000u64 {
                let t = tick as f64 * 0.01;
                (force.header.tick, force.time_s) = (tick, t);
                (correction.header.tick, state.header.tick, state.time_s) = (tick, tick, t);
                for _ in 0..2 {
                    std::hint::black_box(through(&force, wire, &encodings.0));
                    std::hint::black_box(through(&correction, wire, &encodings.1));
                }
                std::hint::black_box(through(&state, wire, &encodings.2));
            }
            started.elapsed().as_secs_f64() * 1e6 / 12_000.0
        })
        .fold(f64::INFINITY, f64::min)
}

/// Prints the best round of every option set against the targets.
fn print_summary(rows: &[Row], args: &BenchNetArgs, target_s: f64) -> anyhow::Result<()> {
    crate::outln!(
        "\nsummary: the best of {} round(s) of each (per tick: mean; lockstep = the plant's tick loop in `hmc launch`)",
        args.repeat.max(1)
    )?;
    crate::outln!(
        "{:<12} {:>8} {:>12} {:>11} {:>11} {:>13} {:>13} {:>7}",
        "options",
        "raw s",
        "raw us/tick",
        "raw p99 us",
        "lockstep s",
        "lock us/tick",
        "lockstep/raw",
        "target"
    )?;
    for row in rows {
        let raw = row
            .raw
            .iter()
            .min_by(|a, b| a.total_s.total_cmp(&b.total_s))
            .expect("one round at least");
        let lockstep = row
            .lockstep
            .iter()
            .min_by(|a, b| a.per_tick_us().total_cmp(&b.per_tick_us()));
        let (wall, per_tick, ratio, met) = match lockstep {
            Some(l) => {
                let ratio = l.per_tick_us() / raw.mean_us;
                let met = ratio <= TARGET_RATIO && l.wall_s <= target_s;
                (
                    format!("{:.3}", l.wall_s),
                    format!("{:.0}", l.per_tick_us()),
                    format!("{ratio:.2}x"),
                    if met { "met" } else { "missed" },
                )
            }
            None => ("-".into(), "-".into(), "-".into(), "-"),
        };
        crate::outln!(
            "{:<12} {:>8.3} {:>12.0} {:>11.0} {:>11} {:>13} {:>13} {:>7}",
            row.variant.name(),
            raw.total_s,
            raw.mean_us,
            raw.p99_us,
            wall,
            per_tick,
            ratio,
            met
        )?;
    }
    crate::outln!(
        "target: lockstep/raw <= {TARGET_RATIO:.1}x per tick and lockstep <= {target_s:.2} s for {} ticks ({:.0} us per tick)",
        args.ticks,
        target_s / args.ticks as f64 * 1e6
    )?;
    Ok(())
}

/// Every round's figures of one option set.
struct Row {
    variant: Variant,
    raw: Vec<RawFigures>,
    lockstep: Vec<LockstepFigures>,
}

/// The figures of the raw pattern.
struct RawFigures {
    total_s: f64,
    mean_us: f64,
    p50_us: f64,
    p99_us: f64,
    max_us: f64,
}

/// The figures of one `hmc launch`.
struct LockstepFigures {
    /// Ticks the plant ran.
    ticks: u64,
    /// The plant's tick loop (s).
    wall_s: f64,
    /// The whole launch, start-up and shut-down included (s).
    launch_s: f64,
    /// What went wrong after the tick loop, if anything.
    after_run: Option<String>,
}

impl LockstepFigures {
    fn per_tick_us(&self) -> f64 {
        self.wall_s / self.ticks.max(1) as f64 * 1e6
    }
}

/// The Zenoh arguments of one process of the raw pattern.
fn zenoh_args(
    namespace: &str,
    listen: Option<&str>,
    connect: Option<&str>,
    cfg: &[String],
    wire: Wire,
) -> ZenohArgs {
    let mut all = Vec::new();
    if listen.is_none() {
        // A replier listens nowhere: it only connects to the benchmark, as the agents do.
        all.push("listen/endpoints:[]".to_string());
    }
    all.extend(cfg.iter().cloned());
    ZenohArgs {
        session: SessionArgs {
            mode: Some(ZenohMode::Peer),
            links: crate::node::net::LinkArgs {
                connect: connect.into_iter().map(str::to_string).collect(),
                listen: listen.into_iter().map(str::to_string).collect(),
                no_multicast_scouting: true,
                cfg: all,
            },
            namespace: namespace.to_string(),
        },
        wire,
    }
}

fn request_key(namespace: &str, id: AgentId) -> String {
    format!("{namespace}/request/{id}")
}

fn reply_key(namespace: &str, id: AgentId) -> String {
    format!("{namespace}/reply/{id}")
}

fn publisher_alive_key(namespace: &str) -> String {
    format!("{namespace}/alive/publisher")
}

fn replier_alive_key(namespace: &str, id: AgentId) -> String {
    format!("{namespace}/alive/replier/{id}")
}

/// Child processes killed when dropped (on every path out).
struct Children(Vec<(String, Child)>);

impl Children {
    /// Waits up to `timeout` for every child to exit by itself, then kills the rest.
    fn finish(&mut self, timeout: Duration) {
        let deadline = Instant::now() + timeout;
        for (name, child) in &mut self.0 {
            let left = deadline.saturating_duration_since(Instant::now());
            if let Ok(None) = crate::process::children::wait_or_kill(child, left) {
                tracing::warn!(process = %name, "did not exit by itself: killed it");
            }
        }
    }
}

impl Drop for Children {
    fn drop(&mut self) {
        for (_, child) in &mut self.0 {
            if matches!(child.try_wait(), Ok(None)) {
                child.kill().ok();
            }
            child.wait().ok();
        }
    }
}

/// What reaches the raw pattern's loop.
enum Event {
    /// A replier's liveliness token appeared.
    Ready(AgentId),
    /// A replier's answer for a tick.
    Answer(AgentId, u64),
}

/// Measures the raw pattern: two replier processes, one message to each per tick.
fn raw_pattern(exe: &Path, args: &BenchNetArgs, cfg: &[String]) -> anyhow::Result<RawFigures> {
    let (ticks, warmup, wire) = (args.ticks, args.warmup, args.wire);
    let namespace = format!("hmc-bench-net/{}", std::process::id());
    let endpoint = net::loopback_endpoint()?;
    let session = zenoh_args(&namespace, Some(&endpoint), None, cfg, wire).open(None)?;
    let events = subscribe_raw(&session, &namespace)?;
    let requests = [
        net::declare_publisher(&session, request_key(&namespace, AgentId::One), wire)?,
        net::declare_publisher(&session, request_key(&namespace, AgentId::Two), wire)?,
    ];
    let alive = net::declare_alive(&session, publisher_alive_key(&namespace))?;
    let mut children = start_repliers(exe, &endpoint, &namespace, cfg, wire)?;
    wait_for_repliers(&events, &mut children)?;
    for publisher in &requests {
        net::wait_matching(publisher, STARTUP_TIMEOUT)?;
    }

    let run_id = u64::from(std::process::id());
    let mut per_tick_us = Vec::with_capacity(ticks as usize);
    let mut measured_from = Instant::now();
    for tick in 0..warmup + ticks {
        if tick == warmup {
            measured_from = Instant::now();
        }
        let sent = Instant::now();
        raw_tick(&requests, &events, run_id, tick)?;
        if tick >= warmup {
            per_tick_us.push(sent.elapsed().as_secs_f64() * 1e6);
        }
    }
    let total_s = measured_from.elapsed().as_secs_f64();

    // The repliers leave when the token goes; the session closes after them.
    alive
        .undeclare()
        .wait()
        .map_err(|e| anyhow::anyhow!("cannot undeclare the liveliness token: {e}"))?;
    children.finish(Duration::from_secs(5));
    drop(children);
    session.close().wait().ok();
    Ok(RawFigures::of(per_tick_us, total_s))
}

/// The repliers' answers and liveliness, as events.
fn subscribe_raw(
    session: &zenoh::Session,
    namespace: &str,
) -> anyhow::Result<mpsc::Receiver<Event>> {
    let (tx, events) = mpsc::channel();
    for id in AgentId::BOTH {
        let answers = tx.clone();
        session
            .declare_subscriber(reply_key(namespace, id))
            .callback(move |sample| {
                if let Ok(answer) = net::decode::<ForceSample>(&sample) {
                    drop(answers.send(Event::Answer(id, answer.header.tick)));
                }
            })
            .background()
            .wait()
            .map_err(|e| anyhow::anyhow!("cannot subscribe to reply {id}: {e}"))?;
    }
    let prefix = format!("{namespace}/alive/replier/");
    session
        .liveliness()
        .declare_subscriber(format!("{prefix}*"))
        .history(true)
        .callback(move |sample| {
            if sample.kind() == SampleKind::Put {
                let id = sample.key_expr().as_str().strip_prefix(prefix.as_str());
                if let Some(id) = id.and_then(|id| id.parse::<AgentId>().ok()) {
                    drop(tx.send(Event::Ready(id)));
                }
            }
        })
        .background()
        .wait()
        .map_err(|e| anyhow::anyhow!("cannot watch the repliers' liveliness: {e}"))?;
    Ok(events)
}

/// Starts both repliers (`hmc bench-net --replier N`), connected to `endpoint`.
fn start_repliers(
    exe: &Path,
    endpoint: &str,
    namespace: &str,
    cfg: &[String],
    wire: Wire,
) -> anyhow::Result<Children> {
    let mut children = Children(Vec::new());
    for id in ["1", "2"] {
        let mut command = Command::new(exe);
        command.args([
            "bench-net",
            "--replier",
            id,
            "--endpoint",
            endpoint,
            "--namespace",
            namespace,
        ]);
        command.arg(format!("--wire={wire}"));
        for item in cfg {
            command.arg(format!("--cfg={item}"));
        }
        // Zenoh's start-up lines of each replier are noise here.
        let log_filter = std::env::var("RUST_LOG").unwrap_or_else(|_| "warn".to_string());
        command.env("RUST_LOG", log_filter).stdin(Stdio::null());
        let child = crate::process::children::spawn(command)
            .with_context(|| format!("cannot start replier {id} ({})", exe.display()))?;
        children.0.push((format!("replier {id}"), child));
    }
    Ok(children)
}

/// Waits until both repliers' tokens are up (or one of them exited).
fn wait_for_repliers(
    events: &mpsc::Receiver<Event>,
    children: &mut Children,
) -> anyhow::Result<()> {
    let deadline = Instant::now() + STARTUP_TIMEOUT;
    let mut ready = [false; 2];
    while !ready.iter().all(|&r| r) {
        let left = deadline.saturating_duration_since(Instant::now());
        match events.recv_timeout(left) {
            Ok(Event::Ready(id)) => ready[id.index()] = true,
            Ok(_) => {}
            Err(RecvTimeoutError::Timeout) => bail!(
                "the repliers did not come up within {} s",
                STARTUP_TIMEOUT.as_secs()
            ),
            Err(RecvTimeoutError::Disconnected) => bail!("the Zenoh session closed"),
        }
        for (name, child) in &mut children.0 {
            if let Some(status) = child.try_wait()? {
                bail!("{name} exited before it was ready ({status})");
            }
        }
    }
    Ok(())
}

/// One tick of the raw pattern: both requests out, both answers back.
fn raw_tick(
    requests: &[net::Out<ForceSample>; 2],
    events: &mpsc::Receiver<Event>,
    run_id: u64,
    tick: u64,
) -> anyhow::Result<()> {
    let sent = Instant::now();
    for publisher in requests {
        net::put(
            publisher,
            &ForceSample {
                header: Header::new(hmc_protocol::SessionId::default(), run_id, tick),
                time_s: tick as f64 * 0.01,
                force_n: 1.0,
            },
        )?;
    }
    let deadline = sent + TICK_TIMEOUT;
    let mut answered = [false; 2];
    while !answered.iter().all(|&a| a) {
        let left = deadline.saturating_duration_since(Instant::now());
        match events.recv_timeout(left) {
            Ok(Event::Answer(id, of_tick)) if of_tick == tick => {
                answered[id.index()] = true;
            }
            Ok(_) => {}
            Err(RecvTimeoutError::Timeout) => bail!(
                "no answer from replier(s) {:?} for tick {tick} within {} ms",
                AgentId::BOTH
                    .into_iter()
                    .filter(|id| !answered[id.index()])
                    .map(AgentId::number)
                    .collect::<Vec<_>>(),
                TICK_TIMEOUT.as_millis()
            ),
            Err(RecvTimeoutError::Disconnected) => bail!("the Zenoh session closed"),
        }
    }
    Ok(())
}

impl RawFigures {
    /// The figures of the measured ticks' times (us) and their total (s).
    fn of(mut per_tick_us: Vec<f64>, total_s: f64) -> Self {
        let mean_us = per_tick_us.iter().sum::<f64>() / per_tick_us.len().max(1) as f64;
        per_tick_us.sort_by(f64::total_cmp);
        let percentile = |q| match per_tick_us.is_empty() {
            true => 0.0,
            false => quantile(&per_tick_us, q),
        };
        Self {
            total_s,
            mean_us,
            p50_us: percentile(0.5),
            p99_us: percentile(0.99),
            max_us: percentile(1.0),
        }
    }
}

/// One replier of the raw pattern: answers each request inside the subscriber
/// callback, on its own reply key, until the benchmark goes away.
fn replier(
    id: AgentId,
    endpoint: &str,
    namespace: &str,
    cfg: &[String],
    wire: Wire,
) -> anyhow::Result<()> {
    let session = zenoh_args(namespace, None, Some(endpoint), cfg, wire).open(None)?;
    let reply = Arc::new(net::declare_publisher::<ForceSample>(
        &session,
        reply_key(namespace, id),
        wire,
    )?);
    let answered = Arc::new(AtomicU64::new(0));
    let (publisher, count) = (reply.clone(), answered.clone());
    session
        .declare_subscriber(request_key(namespace, id))
        .callback(move |sample| {
            if let Ok(request) = net::decode::<ForceSample>(&sample) {
                if let Err(error) = net::put(&publisher, &request) {
                    tracing::error!("{error:#}");
                }
                count.fetch_add(1, Ordering::Relaxed);
            }
        })
        .background()
        .wait()
        .map_err(|e| anyhow::anyhow!("cannot subscribe to request {id}: {e}"))?;
    let (tx, events) = mpsc::channel();
    session
        .liveliness()
        .declare_subscriber(publisher_alive_key(namespace))
        .history(true)
        .callback(move |sample| {
            tx.send(sample.kind()).ok();
        })
        .background()
        .wait()
        .map_err(|e| anyhow::anyhow!("cannot watch the benchmark's liveliness: {e}"))?;
    net::wait_matching(&reply, STARTUP_TIMEOUT)?;
    let _alive = net::declare_alive(&session, replier_alive_key(namespace, id))?;

    let started = Instant::now();
    let mut seen = false;
    let (mut last_count, mut last_change) = (0, Instant::now());
    loop {
        match events.recv_timeout(Duration::from_millis(200)) {
            Ok(SampleKind::Put) => seen = true,
            Ok(SampleKind::Delete) => return Ok(()),
            Err(RecvTimeoutError::Timeout) => {}
            Err(RecvTimeoutError::Disconnected) => bail!("the Zenoh session closed"),
        }
        if !seen && started.elapsed() > STARTUP_TIMEOUT {
            bail!(
                "replier {id}: the benchmark did not appear within {} s",
                STARTUP_TIMEOUT.as_secs()
            );
        }
        let count = answered.load(Ordering::Relaxed);
        if count != last_count {
            (last_count, last_change) = (count, Instant::now());
        } else if last_change.elapsed() > REPLIER_IDLE {
            bail!(
                "replier {id}: no request for {} s, giving up",
                REPLIER_IDLE.as_secs()
            );
        }
    }
}

/// Runs `hmc launch` for `ticks` control ticks in lockstep with learning on and
/// reads the plant's tick-loop wall time from its log.
fn lockstep(
    exe: &Path,
    args: &BenchNetArgs,
    rate_hz: f64,
    out: &Path,
    cfg: &[String],
) -> anyhow::Result<LockstepFigures> {
    let ticks = args.ticks;
    // The launch's own limit, generous: 5 ms per tick plus a minute of start-up.
    let limit_s = 60.0 + ticks as f64 * 0.005;
    let trial = TrialArgs {
        schedule: ScheduleArgs {
            learning: Some(Learning::On),
            duration: Some(ticks as f64 / rate_hz),
            seed: None,
        },
        json: true,
        out: out.to_path_buf(),
        ..TrialArgs::default()
    };
    let zenoh = ZenohArgs {
        session: SessionArgs {
            links: crate::node::net::LinkArgs {
                cfg: cfg.to_vec(),
                ..Default::default()
            },
            ..SessionArgs::default()
        },
        wire: args.wire,
    };
    let timeout = format!("--timeout={limit_s}");
    let mut command = Command::new(exe);
    command.args(command_line(&["launch", &timeout], &[&trial, &zenoh]));
    let started = Instant::now();
    command
        .env("RUST_LOG", "hmc=info")
        .env("NO_COLOR", "1")
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    let mut child = crate::process::children::spawn(command)
        .with_context(|| format!("cannot start {} launch", exe.display()))?;
    let stdout = drain(child.stdout.take().context("launch stdout")?);
    let stderr = drain(child.stderr.take().context("launch stderr")?);
    let limit = Duration::from_secs_f64(limit_s + 15.0);
    let status = crate::process::children::wait_or_kill(&mut child, limit)
        .context("waiting for hmc launch")?
        .with_context(|| format!("hmc launch did not end within {:.0} s", limit.as_secs_f64()));
    let launch_s = started.elapsed().as_secs_f64();
    let _summary = stdout.join().ok();
    let log = stderr.join().unwrap_or_default();
    let status = status?;
    let (done, after_run) = launch_outcome(out, status, &log)?;
    if done.ticks != ticks {
        tracing::warn!(
            asked = ticks,
            ran = done.ticks,
            "the plant ran another number of ticks"
        );
    }
    Ok(LockstepFigures {
        ticks: done.ticks,
        wall_s: done.wall_s,
        launch_s,
        after_run,
    })
}

/// What a finished `hmc launch` left: the plant's done report (from the file the
/// supervisor writes) and, if the launch failed after the run, why.
fn launch_outcome(
    out: &Path,
    status: std::process::ExitStatus,
    log: &str,
) -> anyhow::Result<(hmc_protocol::DoneReport, Option<String>)> {
    let done_file = out.join(crate::node::supervisor::DONE_FILE);
    let done: hmc_protocol::DoneReport = match std::fs::read(&done_file) {
        Ok(bytes) => serde_json::from_slice(&bytes)
            .with_context(|| format!("{} is not a done report", done_file.display()))?,
        Err(error) => {
            let lines: Vec<&str> = log.lines().collect();
            let tail = lines[lines.len().saturating_sub(15)..].join("\n");
            bail!(
                "hmc launch ({status}) left no {} ({error}); the end of its log:\n{tail}",
                done_file.display()
            );
        }
    };
    // The tick loop ran to its end: its time stands even if a process failed
    // while shutting down, but say so.
    let after_run = if status.success() {
        None
    } else {
        // The processes' own last words (`error: ...`), once each.
        let mut errors: Vec<&str> = Vec::new();
        for line in log.lines().filter(|line| line.starts_with("error:")) {
            if !errors.contains(&line) {
                errors.push(line);
            }
        }
        Some(format!(
            "hmc launch exited with {status} after the run: {}",
            errors.join(" | ")
        ))
    };
    Ok((done, after_run))
}

/// Reads a pipe to its end on a thread (so that neither pipe fills up).
fn drain(mut pipe: impl Read + Send + 'static) -> JoinHandle<String> {
    std::thread::spawn(move || {
        let mut text = String::new();
        pipe.read_to_string(&mut text).ok();
        text
    })
}

/// The first three fields of `/proc/loadavg`, or "unknown".
fn load_average() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .ok()
        .map(|text| {
            text.split_whitespace()
                .take(3)
                .collect::<Vec<_>>()
                .join(" ")
        })
        .unwrap_or_else(|| "unknown".to_string())
}
