//! Monte Carlo trials over several hosts: `hmc worker` processes take batches of
//! seeds from a coordinator (`hmc experiment monte-carlo --workers`) over Zenoh
//! and hand back each trial's outcome. The message types and keys are in
//! `hmc_protocol` (`JobOffer`, `TaskRequest`, `Task`, `BatchResult`, `ResultAck`).
//!
//! Pull-based load balancing: a worker asks for a batch (a lease) whenever it
//! has room, so a host with more cores simply asks more often. The coordinator
//! hands a lease's unfinished seeds out again when the worker's liveliness token
//! disappears (the process died or its host went away), when the worker asks
//! without listing it (the reply was lost) or when its deadline passes. Outcomes
//! are kept by seed and duplicates ignored, and the study is summarised in seed
//! order: the summary equals the in-process one bit for bit, whoever ran what.

use crate::cli::{seconds, ConfigArgs};
use crate::node::net::{self, ZenohArgs};
use crate::node::rejects::Rejects;
use anyhow::{bail, Context};
use clap::Args;
use hmc_config::Config;
use hmc_protocol::{
    job_key, BatchResult, Header, JobOffer, Keys, Message, ResultAck, SeedOutcome, SessionId, Task,
    TaskKind, TaskRequest, DEFAULT_NAMESPACE,
};
use hmc_supervisor::experiments::trial_outcome;
use hmc_supervisor::TrialOutcome;
use rayon::prelude::*;
use std::collections::{BTreeMap, BTreeSet};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, RecvTimeoutError};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};
use zenoh::query::{ConsolidationMode, Query};
use zenoh::sample::SampleKind;
use zenoh::{Session, Wait};

/// How long a worker's query waits for the coordinator's reply.
const QUERY_TIMEOUT: Duration = Duration::from_secs(10);
/// Batches a worker computes at once: the next one starts while the last
/// trials of the other still run, so no core idles between batches.
const BATCHES_IN_FLIGHT: usize = 2;
/// Seeds a worker asks for per thread (capped by the coordinator's `--batch-size`).
const SEEDS_PER_THREAD: u32 = 2;
/// How often an idle worker looks for a job.
const JOB_POLL: Duration = Duration::from_millis(200);
/// What the coordinator suggests when every remaining seed is leased.
const WAIT_RETRY_MS: u64 = 100;
/// Queries that find no coordinator before a worker gives a job up.
const MISSES_BEFORE_GONE: u32 = 3;
/// How long a finished coordinator keeps answering, so that the workers that
/// served it hear that the job is done.
const DONE_GRACE: Duration = Duration::from_secs(1);

// ---------------------------------------------------------------------------
// The coordinator's book-keeping (no Zenoh).

/// Seeds handed to one worker.
#[derive(Debug)]
struct Lease {
    worker: String,
    seeds: Vec<u64>,
    deadline: Instant,
}

/// Which seed has its outcome, which is leased to whom, which waits.
#[derive(Debug)]
struct Ledger {
    results: Vec<Option<TrialOutcome>>,
    remaining: u64,
    pending: BTreeSet<u64>,
    leases: BTreeMap<u64, Lease>,
    next_lease: u64,
    fresh: Vec<u64>,
    handed_out_again: u64,
    duplicates: u64,
    out_of_range: u64,
    per_worker: BTreeMap<String, u64>,
}

impl Ledger {
    fn new(trials: u64) -> Self {
        Self {
            results: (0..trials).map(|_| None).collect(),
            remaining: trials,
            pending: (0..trials).collect(),
            leases: BTreeMap::new(),
            next_lease: 0,
            fresh: Vec::new(),
            handed_out_again: 0,
            duplicates: 0,
            out_of_range: 0,
            per_worker: BTreeMap::new(),
        }
    }

    fn done(&self) -> bool {
        self.remaining == 0
    }

    /// Leases up to `want` of the lowest waiting seeds to `worker`.
    fn lease(&mut self, worker: &str, want: usize, deadline: Instant) -> Option<(u64, Vec<u64>)> {
        let seeds: Vec<u64> = self.pending.iter().copied().take(want).collect();
        if seeds.is_empty() {
            return None;
        }
        for seed in &seeds {
            self.pending.remove(seed);
        }
        let id = self.next_lease;
        self.next_lease += 1;
        self.leases.insert(
            id,
            Lease {
                worker: worker.to_string(),
                seeds: seeds.clone(),
                deadline,
            },
        );
        Some((id, seeds))
    }

    /// Ends lease `id`: its seeds without an outcome wait again. Returns how many.
    fn release(&mut self, id: u64) -> usize {
        let Some(lease) = self.leases.remove(&id) else {
            return 0;
        };
        let mut again = 0;
        for seed in lease.seeds {
            if self.results[seed as usize].is_none() {
                self.pending.insert(seed);
                again += 1;
            }
        }
        self.handed_out_again += again as u64;
        again
    }

    /// Ends every lease of `worker` but those in `keep`. Returns the seeds that wait again.
    fn release_worker_except(&mut self, worker: &str, keep: &[u64]) -> usize {
        let ids: Vec<u64> = self
            .leases
            .iter()
            .filter(|(id, lease)| lease.worker == worker && !keep.contains(id))
            .map(|(id, _)| *id)
            .collect();
        ids.into_iter().map(|id| self.release(id)).sum()
    }

    /// Ends the leases whose deadline has passed: (lease, worker, seeds waiting again).
    fn expire(&mut self, now: Instant) -> Vec<(u64, String, usize)> {
        let ids: Vec<(u64, String)> = self
            .leases
            .iter()
            .filter(|(_, lease)| lease.deadline <= now)
            .map(|(id, lease)| (*id, lease.worker.clone()))
            .collect();
        ids.into_iter()
            .map(|(id, worker)| {
                let again = self.release(id);
                (id, worker, again)
            })
            .collect()
    }

    /// Takes the outcomes of lease `lease` from `worker`; ends the lease. Returns
    /// how many were new.
    fn record(&mut self, lease: u64, worker: &str, outcomes: &[SeedOutcome]) -> u32 {
        let mut accepted = 0;
        for outcome in outcomes {
            let Some(slot) = self.results.get_mut(outcome.seed as usize) else {
                self.out_of_range += 1;
                continue;
            };
            if slot.is_some() {
                self.duplicates += 1;
                continue;
            }
            *slot = Some(crate::node::wire::trial_outcome(outcome));
            self.remaining -= 1;
            self.pending.remove(&outcome.seed);
            self.fresh.push(outcome.seed);
            *self.per_worker.entry(worker.to_string()).or_default() += 1;
            accepted += 1;
        }
        // Seeds of the lease that came without an outcome wait again.
        self.release(lease);
        accepted
    }

    /// The outcomes that came since the last call.
    fn take_fresh(&mut self) -> Vec<TrialOutcome> {
        let fresh = std::mem::take(&mut self.fresh);
        fresh
            .into_iter()
            .filter_map(|seed| self.results[seed as usize].clone())
            .collect()
    }

    /// Every outcome in seed order, once all are in.
    fn into_outcomes(self) -> Option<Vec<TrialOutcome>> {
        self.results.into_iter().collect()
    }
}

// ---------------------------------------------------------------------------
// The coordinator.

/// Flags of `hmc experiment monte-carlo` that farm the trials out to `hmc worker`
/// processes (see docs/workers.md).
#[derive(Debug, Clone, Args)]
pub struct CoordinatorArgs {
    /// Run the trials on `hmc worker` processes over Zenoh instead of in this process.
    #[arg(long)]
    pub workers: bool,
    /// Most trials handed to a worker at a time [default: two per thread of the worker].
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u32).range(1..))]
    pub batch_size: Option<u32>,
    /// Seconds a worker may hold a batch before it is handed to another worker too.
    #[arg(long, value_name = "S", default_value_t = 600.0, value_parser = seconds)]
    pub lease_timeout: f64,
    /// Fail when no worker has taken part for this long (s): none connected, or
    /// none asked for trials or held any.
    #[arg(long, value_name = "S", default_value_t = 60.0, value_parser = seconds)]
    pub worker_timeout: f64,
    /// The Zenoh session of the coordinator.
    #[command(flatten)]
    pub zenoh: ZenohArgs,
}

impl CoordinatorArgs {
    fn zenoh_flags_given(&self) -> bool {
        let z = &self.zenoh;
        z.mode.is_some()
            || !z.connect.is_empty()
            || !z.listen.is_empty()
            || z.no_multicast_scouting
            || !z.cfg.is_empty()
            || z.namespace != DEFAULT_NAMESPACE
    }
}

/// A Zenoh session that runs Monte Carlo studies on workers.
pub struct Coordinator {
    session: Session,
    keys: Keys,
    args: CoordinatorArgs,
}

/// State shared by the coordinator's loop and its Zenoh callbacks.
struct Job {
    id: u64,
    /// The coordinator's session (the sender of its replies).
    session: SessionId,
    offer: JobOffer,
    batch_size: Option<u32>,
    lease_timeout: Duration,
    keys: Keys,
    state: Mutex<JobState>,
    wake: mpsc::Sender<()>,
    rejects: Arc<Rejects>,
}

struct JobState {
    ledger: Ledger,
    alive: BTreeSet<String>,
    seen: usize,
    joined: BTreeMap<String, u32>,
    told_done: BTreeSet<String>,
    last_activity: Instant,
}

impl Job {
    fn lock(&self) -> MutexGuard<'_, JobState> {
        self.state
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner())
    }

    fn refuse(&self, query: &Query, cause: &str, detail: String) {
        self.rejects.reject(cause, &detail);
        query.reply_err(detail).wait().ok();
    }

    fn reply<M: Message>(&self, query: &Query, key: &str, message: &M) {
        if let Err(error) = query
            .reply(key.to_string(), message.encode())
            .encoding(M::encoding())
            .wait()
        {
            self.rejects
                .reject(&format!("cannot reply on {key}"), error.to_string());
        }
    }

    fn on_offer(&self, query: &Query) {
        let remaining = self.lock().ledger.remaining;
        if remaining > 0 {
            let offer = JobOffer {
                remaining,
                ..self.offer.clone()
            };
            self.reply(query, &self.keys.work_offer(self.id), &offer);
        }
    }

    fn on_task(&self, query: &Query) {
        let request = match decode_query::<TaskRequest>(query, self.id) {
            Ok(request) => request,
            Err((cause, detail)) => return self.refuse(query, cause, detail),
        };
        let kind = {
            let mut state = self.lock();
            state.last_activity = Instant::now();
            if !state.joined.contains_key(&request.worker) {
                tracing::info!(worker = %request.worker, threads = request.threads, "worker joined the job");
                state.joined.insert(request.worker.clone(), request.threads);
            }
            let lost = state
                .ledger
                .release_worker_except(&request.worker, &request.holding);
            if lost > 0 {
                tracing::warn!(worker = %request.worker, trials = lost, "a batch was lost on the way to the worker: handing its trials out again");
            }
            if state.ledger.done() {
                state.told_done.insert(request.worker.clone());
                TaskKind::Done
            } else {
                let mut want = request.want.max(1);
                if let Some(cap) = self.batch_size {
                    want = want.min(cap);
                }
                let deadline = Instant::now() + self.lease_timeout;
                match state.ledger.lease(&request.worker, want as usize, deadline) {
                    Some((lease, seeds)) => TaskKind::Batch { lease, seeds },
                    None => TaskKind::Wait {
                        retry_ms: WAIT_RETRY_MS,
                    },
                }
            }
        };
        let task = Task {
            header: Header::new(self.session, self.id, 0),
            kind,
        };
        self.reply(query, &self.keys.work_task(self.id), &task);
    }

    fn on_result(&self, query: &Query) {
        let result = match decode_query::<BatchResult>(query, self.id) {
            Ok(result) => result,
            Err((cause, detail)) => return self.refuse(query, cause, detail),
        };
        let ack = {
            let mut state = self.lock();
            state.last_activity = Instant::now();
            let accepted = state
                .ledger
                .record(result.lease, &result.worker, &result.outcomes);
            let done = state.ledger.done();
            if done {
                state.told_done.insert(result.worker.clone());
            }
            ResultAck {
                header: Header::new(self.session, self.id, 0),
                accepted,
                done,
            }
        };
        self.wake.send(()).ok();
        self.reply(query, &self.keys.work_result(self.id), &ack);
    }

    fn on_liveliness(&self, key: &str, kind: SampleKind) {
        let Some(worker) = self.keys.worker_of_alive(key) else {
            return;
        };
        let mut state = self.lock();
        match kind {
            SampleKind::Put => {
                if state.alive.insert(worker.to_string()) {
                    state.seen += 1;
                    tracing::debug!(%worker, "worker connected");
                }
            }
            SampleKind::Delete => {
                state.alive.remove(worker);
                let again = state.ledger.release_worker_except(worker, &[]);
                if again > 0 {
                    tracing::warn!(%worker, trials = again, "worker left with unfinished trials: handing them out again");
                } else {
                    tracing::info!(%worker, "worker left");
                }
            }
        }
        drop(state);
        self.wake.send(()).ok();
    }
}

/// Decodes the payload of `query` as `M` of job `job`: (cause, detail) if it is not.
fn decode_query<M: Message>(query: &Query, job: u64) -> Result<M, (&'static str, String)> {
    let Some(payload) = query.payload() else {
        return Err((
            "query without payload",
            format!("{} without payload", M::NAME),
        ));
    };
    let message =
        M::decode(&payload.to_bytes()).map_err(|e| ("malformed request", e.to_string()))?;
    if message.header().run_id != job {
        return Err((
            "other job",
            format!(
                "{} of job {}, this coordinator runs job {}",
                M::NAME,
                job_key(message.header().run_id),
                job_key(job)
            ),
        ));
    }
    Ok(message)
}

fn unix_ms() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_millis() as u64)
}

fn new_job_id() -> u64 {
    let nanos = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64);
    nanos ^ (u64::from(std::process::id()).rotate_left(32))
}

impl Coordinator {
    /// The coordinator that `args` ask for (`None` without `--workers`); refuses
    /// Zenoh flags and files without `--workers`.
    pub fn open(args: &CoordinatorArgs, config: &ConfigArgs) -> anyhow::Result<Option<Self>> {
        let file = config.zenoh_file()?;
        if !args.workers {
            if let Some(path) = file {
                bail!(
                    "--config {}: a Zenoh configuration is only used with --workers",
                    path.display()
                );
            }
            if args.zenoh_flags_given() {
                bail!("the Zenoh flags (--mode, --connect, --listen, --cfg, --namespace, ...) need --workers");
            }
            return Ok(None);
        }
        crate::process::lifecycle::install().context("cannot install the signal handlers")?;
        crate::process::lifecycle::exit_when_stuck();
        let session = args.zenoh.open(file)?;
        Ok(Some(Self {
            session,
            keys: args.zenoh.keys(),
            args: args.clone(),
        }))
    }

    /// Runs the trials of `config` (its phases as given) for seeds `0..trials`
    /// on the workers, calling `on_done` after each; the outcomes come back in
    /// seed order, as [`hmc_supervisor::experiments::run_trials`] gives them.
    pub fn run_trials(
        &self,
        config: &Config,
        trials: u64,
        on_done: &(dyn Fn(&TrialOutcome) + Sync),
    ) -> anyhow::Result<Vec<TrialOutcome>> {
        let config_toml = config.to_toml();
        let round_trip = Config::from_toml(&config_toml)
            .context("the configuration does not read back from its TOML form")?;
        if round_trip != *config {
            bail!("the configuration does not survive its TOML form exactly: workers would run other trials");
        }
        let id = new_job_id();
        let (wake, woken) = mpsc::channel();
        let rejects = Arc::new(Rejects::default());
        let sender = crate::node::wire::session_id(&self.session);
        let job = Arc::new(Job {
            id,
            session: sender,
            offer: JobOffer {
                header: Header::new(sender, id, 0),
                config_toml,
                trials,
                remaining: trials,
                started_unix_ms: unix_ms(),
            },
            batch_size: self.args.batch_size,
            lease_timeout: Duration::from_secs_f64(self.args.lease_timeout),
            keys: self.keys.clone(),
            state: Mutex::new(JobState {
                ledger: Ledger::new(trials),
                alive: BTreeSet::new(),
                seen: 0,
                joined: BTreeMap::new(),
                told_done: BTreeSet::new(),
                last_activity: Instant::now(),
            }),
            wake,
            rejects: rejects.clone(),
        });
        let keys = &self.keys;
        let session = &self.session;
        let fail = |what: String, e: zenoh::Error| anyhow::anyhow!("cannot declare {what}: {e}");

        // Declared in this order so that a worker that sees the task queryable
        // also sees where its results go; dropped (undeclared) on return.
        let watched = job.clone();
        let _liveliness = session
            .liveliness()
            .declare_subscriber(keys.all_workers_alive())
            .history(true)
            .callback(move |sample| {
                watched.on_liveliness(sample.key_expr().as_str(), sample.kind())
            })
            .wait()
            .map_err(|e| {
                fail(
                    format!("liveliness subscriber {}", keys.all_workers_alive()),
                    e,
                )
            })?;
        let mut queryables = Vec::new();
        type Handler = fn(&Job, &Query);
        for (key, handler) in [
            (keys.work_result(id), Job::on_result as Handler),
            (keys.work_task(id), Job::on_task as Handler),
            (keys.work_offer(id), Job::on_offer as Handler),
        ] {
            let served = job.clone();
            queryables.push(
                session
                    .declare_queryable(key.clone())
                    .callback(move |query| handler(&served, &query))
                    .wait()
                    .map_err(|e| fail(format!("queryable {key}"), e))?,
            );
        }
        let _alive = net::declare_alive(session, keys.coordinator_alive(id))?;
        tracing::info!(
            job = %job_key(id),
            trials,
            namespace = keys.namespace(),
            "waiting for hmc worker processes"
        );

        let started = Instant::now();
        let result = self.wait_for_outcomes(&job, &woken, on_done);
        if result.is_ok() {
            // Answer a little longer, so that the workers hear the job is done.
            let grace = Instant::now() + DONE_GRACE;
            while Instant::now() < grace {
                {
                    let state = job.lock();
                    let mut serving = state.joined.keys().filter(|w| state.alive.contains(*w));
                    if serving.all(|w| state.told_done.contains(w)) {
                        break;
                    }
                }
                std::thread::sleep(Duration::from_millis(20));
            }
        }
        drop(queryables);
        rejects.log_summary("coordinator");
        result?;

        let state = job.lock();
        let ledger = &state.ledger;
        let per_worker: Vec<String> = ledger
            .per_worker
            .iter()
            .map(|(worker, n)| format!("{worker}: {n}"))
            .collect();
        tracing::info!(
            job = %job_key(id),
            trials,
            seconds = started.elapsed().as_secs_f64(),
            workers = ledger.per_worker.len(),
            handed_out_again = ledger.handed_out_again,
            duplicates = ledger.duplicates,
            out_of_range = ledger.out_of_range,
            "job done; trials per worker: {}",
            per_worker.join(", ")
        );
        drop(state);
        let ledger = std::mem::replace(&mut job.lock().ledger, Ledger::new(0));
        ledger
            .into_outcomes()
            .context("a trial without outcome at the end of the job")
    }

    fn wait_for_outcomes(
        &self,
        job: &Job,
        woken: &mpsc::Receiver<()>,
        on_done: &(dyn Fn(&TrialOutcome) + Sync),
    ) -> anyhow::Result<()> {
        let worker_timeout = Duration::from_secs_f64(self.args.worker_timeout);
        loop {
            crate::process::lifecycle::check()?;
            match woken.recv_timeout(Duration::from_millis(100)) {
                Ok(()) | Err(RecvTimeoutError::Timeout) => {}
                Err(RecvTimeoutError::Disconnected) => bail!("the Zenoh callbacks went away"),
            }
            let (fresh, done) = {
                let mut state = job.lock();
                let now = Instant::now();
                for (lease, worker, again) in state.ledger.expire(now) {
                    tracing::warn!(
                        lease,
                        %worker,
                        trials = again,
                        "lease expired after {:.0} s: handing its trials out again",
                        job.lease_timeout.as_secs_f64()
                    );
                }
                if !state.ledger.leases.is_empty() {
                    state.last_activity = now;
                }
                let idle = state.last_activity.elapsed();
                if !state.ledger.done() && idle > worker_timeout {
                    let remaining = state.ledger.remaining;
                    let total = job.offer.trials;
                    let seconds = worker_timeout.as_secs_f64();
                    let namespace = job.keys.namespace();
                    if state.seen == 0 && state.joined.is_empty() {
                        bail!(
                            "no hmc worker came in {seconds:.0} s (--worker-timeout): start \
                             `hmc worker` on the hosts, in namespace {namespace} and connected to \
                             this process (-e/-l, see docs/workers.md)"
                        );
                    } else if state.alive.is_empty() {
                        bail!(
                            "every worker left: none for {seconds:.0} s (--worker-timeout), \
                             {remaining} of {total} trials without an outcome"
                        );
                    } else {
                        bail!(
                            "{} worker(s) connected but none asked for trials for {seconds:.0} s \
                             (--worker-timeout): busy with an older job, or another hmc version \
                             (see the workers' warnings)?",
                            state.alive.len()
                        );
                    }
                }
                (state.ledger.take_fresh(), state.ledger.done())
            };
            for outcome in &fresh {
                on_done(outcome);
            }
            if done {
                return Ok(());
            }
        }
    }
}

// ---------------------------------------------------------------------------
// The worker.

/// Arguments of `hmc worker`.
#[derive(Debug, Clone, Args)]
pub struct WorkerArgs {
    /// The Zenoh session of the worker.
    #[command(flatten)]
    pub zenoh: ZenohArgs,
    /// Zenoh configuration (FILE.json5).
    #[arg(short, long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Threads to run trials on [default: every core of this host].
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u32).range(1..))]
    pub threads: Option<u32>,
    /// Serve one job, then exit.
    #[arg(long)]
    pub once: bool,
    /// Exit when no job has come for this long (s) [default: wait for jobs forever].
    #[arg(long, value_name = "S", value_parser = seconds)]
    pub idle_timeout: Option<f64>,
}

/// What a worker needs to talk to coordinators.
struct WorkerIo<'a> {
    session: &'a Session,
    keys: Keys,
    zid: String,
    threads: u32,
    rejects: Arc<Rejects>,
}

/// Sends `request` on `key` and returns the first reply that decodes as `R`
/// (`None` when no coordinator answers). A refusal by the coordinator is an error.
fn ask<Q: Message, R: Message>(
    io: &WorkerIo<'_>,
    key: &str,
    request: Option<&Q>,
) -> anyhow::Result<Option<R>> {
    Ok(ask_all::<Q, R>(io, key, request, true)?.into_iter().next())
}

/// Every reply to a query on `key` that decodes as `R` (only the first if `first`).
fn ask_all<Q: Message, R: Message>(
    io: &WorkerIo<'_>,
    key: &str,
    request: Option<&Q>,
    first: bool,
) -> anyhow::Result<Vec<R>> {
    let mut get = io
        .session
        .get(key)
        .consolidation(ConsolidationMode::None)
        .timeout(QUERY_TIMEOUT);
    if let Some(request) = request {
        get = get.payload(request.encode()).encoding(Q::encoding());
    }
    let replies = get
        .wait()
        .map_err(|e| anyhow::anyhow!("cannot query {key}: {e}"))?;
    let deadline = Instant::now() + QUERY_TIMEOUT + Duration::from_secs(1);
    let cause = format!("malformed {}", R::NAME);
    let mut found = Vec::new();
    while let Ok(Some(reply)) = replies.recv_deadline(deadline) {
        match reply.result() {
            Ok(sample) => match net::decode::<R>(sample) {
                Ok(message) => {
                    found.push(message);
                    if first {
                        break;
                    }
                }
                Err(error) => io.rejects.reject(&cause, error),
            },
            Err(error) => bail!(
                "the coordinator refused the {}: {}",
                Q::NAME,
                String::from_utf8_lossy(&error.payload().to_bytes())
            ),
        }
    }
    Ok(found)
}

/// Runs `hmc worker`: serves jobs until `--once` or `--idle-timeout` ends it.
pub fn run(args: &WorkerArgs) -> anyhow::Result<()> {
    let threads = match args.threads {
        Some(n) => n,
        None => std::thread::available_parallelism().map_or(1, |n| n.get() as u32),
    };
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads as usize)
        .thread_name(|i| format!("hmc-worker-{i}"))
        .build()
        .context("cannot start the worker's threads")?;
    crate::process::lifecycle::install().context("cannot install the signal handlers")?;
    crate::process::lifecycle::exit_when_stuck();
    let session = args.zenoh.open(args.config.as_deref())?;
    let io = WorkerIo {
        session: &session,
        keys: args.zenoh.keys(),
        zid: session.zid().to_string(),
        threads,
        rejects: Arc::new(Rejects::default()),
    };
    let _alive = net::declare_alive(&session, io.keys.worker_alive(&io.zid))?;
    tracing::info!(
        zid = %io.zid,
        threads,
        namespace = io.keys.namespace(),
        "worker ready: waiting for jobs"
    );
    let idle_timeout = args.idle_timeout.map(Duration::from_secs_f64);
    let mut refused = BTreeSet::new();
    let mut idle_since = Instant::now();
    let result = loop {
        if let Err(interrupt) = crate::process::lifecycle::check() {
            break Err(interrupt.into());
        }
        let offers =
            match ask_all::<JobOffer, JobOffer>(&io, &io.keys.all_work_offers(), None, false) {
                Ok(offers) => offers,
                Err(error) => break Err(error),
            };
        let offer = offers
            .into_iter()
            .filter(|o| o.remaining > 0 && !refused.contains(&o.header.run_id))
            .min_by_key(|o| (o.started_unix_ms, o.header.run_id));
        match offer {
            Some(offer) => {
                let job = offer.header.run_id;
                if let Err(error) = serve(&io, &pool, &offer) {
                    tracing::error!(job = %job_key(job), "cannot serve the job: {error:#}");
                    refused.insert(job);
                }
                if args.once {
                    break Ok(());
                }
                idle_since = Instant::now();
            }
            None => {
                if idle_timeout.is_some_and(|t| idle_since.elapsed() >= t) {
                    tracing::info!(
                        "no job for {:.0} s: exiting",
                        idle_since.elapsed().as_secs_f64()
                    );
                    break Ok(());
                }
                std::thread::sleep(JOB_POLL);
            }
        }
    };
    io.rejects.log_summary("worker");
    result
}

/// How often a worker looks for a stop signal while it waits.
const STOP_POLL: Duration = Duration::from_millis(100);

/// One batch computed by the pool: its lease and its outcomes (`None` if cancelled).
type Computed = (u64, Option<Vec<SeedOutcome>>);

/// Sets the flag when dropped: batches still running end without computing.
struct CancelOnDrop(Arc<AtomicBool>);

impl Drop for CancelOnDrop {
    fn drop(&mut self) {
        self.0.store(true, Ordering::Relaxed);
    }
}

/// A worker's side of one job.
struct Serving<'a> {
    io: &'a WorkerIo<'a>,
    job: u64,
    in_flight: BTreeSet<u64>,
    done: bool,
    served: u64,
}

impl Serving<'_> {
    fn header(&self) -> Header {
        Header::new(crate::node::wire::session_id(self.io.session), self.job, 0)
    }

    /// Hands a computed batch back (unless the job is over).
    fn hand_back(&mut self, (lease, outcomes): Computed) -> anyhow::Result<()> {
        self.in_flight.remove(&lease);
        let Some(outcomes) = outcomes else {
            return Ok(());
        };
        if self.done {
            return Ok(());
        }
        let count = outcomes.len() as u64;
        let result = BatchResult {
            header: self.header(),
            worker: self.io.zid.clone(),
            lease,
            outcomes,
        };
        let key = self.io.keys.work_result(self.job);
        for _ in 0..MISSES_BEFORE_GONE {
            if let Some(ack) = ask::<BatchResult, ResultAck>(self.io, &key, Some(&result))? {
                self.served += count;
                self.done |= ack.done;
                tracing::debug!(job = %job_key(self.job), lease, trials = count, "batch handed back");
                return Ok(());
            }
            std::thread::sleep(Duration::from_millis(500));
        }
        tracing::warn!(job = %job_key(self.job), lease, "the coordinator took no result: giving the job up");
        self.done = true;
        Ok(())
    }
}

/// Serves one job until it is done or its coordinator is gone.
fn serve(io: &WorkerIo<'_>, pool: &rayon::ThreadPool, offer: &JobOffer) -> anyhow::Result<()> {
    let job = offer.header.run_id;
    let config = Arc::new(
        Config::from_toml(&offer.config_toml).context("the job's configuration is invalid")?,
    );
    tracing::info!(job = %job_key(job), trials = offer.trials, remaining = offer.remaining, "serving a job");
    let started = Instant::now();
    let cancel = Arc::new(AtomicBool::new(false));
    let _cancel = CancelOnDrop(cancel.clone());
    let (computed_tx, computed) = mpsc::channel::<Computed>();
    let task_key = io.keys.work_task(job);
    let mut serving = Serving {
        io,
        job,
        in_flight: BTreeSet::new(),
        done: false,
        served: 0,
    };
    let mut next_ask = Instant::now();
    let mut misses = 0u32;
    loop {
        crate::process::lifecycle::check()?;
        while let Ok(item) = computed.try_recv() {
            serving.hand_back(item)?;
        }
        if serving.done {
            cancel.store(true, Ordering::Relaxed);
            if serving.in_flight.is_empty() {
                break;
            }
        } else if serving.in_flight.len() < BATCHES_IN_FLIGHT && Instant::now() >= next_ask {
            let request = TaskRequest {
                header: serving.header(),
                worker: io.zid.clone(),
                threads: io.threads,
                want: io.threads.saturating_mul(SEEDS_PER_THREAD),
                holding: serving.in_flight.iter().copied().collect(),
            };
            match ask::<TaskRequest, Task>(io, &task_key, Some(&request))? {
                Some(Task {
                    kind: TaskKind::Batch { lease, seeds },
                    ..
                }) => {
                    misses = 0;
                    tracing::debug!(job = %job_key(job), lease, trials = seeds.len(), "took a batch");
                    serving.in_flight.insert(lease);
                    let (config, cancel, tx) =
                        (config.clone(), cancel.clone(), computed_tx.clone());
                    pool.spawn(move || {
                        let outcomes: Option<Vec<SeedOutcome>> = seeds
                            .par_iter()
                            .map(|&seed| {
                                (!cancel.load(Ordering::Relaxed)).then(|| {
                                    crate::node::wire::seed_outcome(&trial_outcome(&config, seed))
                                })
                            })
                            .collect();
                        tx.send((lease, outcomes)).ok();
                    });
                }
                Some(Task {
                    kind: TaskKind::Wait { retry_ms },
                    ..
                }) => {
                    misses = 0;
                    next_ask = Instant::now() + Duration::from_millis(retry_ms.min(5_000));
                }
                Some(Task {
                    kind: TaskKind::Done,
                    ..
                }) => serving.done = true,
                None => {
                    misses += 1;
                    if misses >= MISSES_BEFORE_GONE {
                        tracing::warn!(job = %job_key(job), "the coordinator is gone: giving the job up");
                        serving.done = true;
                    }
                    next_ask = Instant::now() + Duration::from_millis(500);
                }
            }
            continue;
        }
        // Wait for a batch to finish, or until the next request is due.
        // (At least every 100 ms, to see a stop signal.)
        let wait = if serving.done || serving.in_flight.len() >= BATCHES_IN_FLIGHT {
            STOP_POLL
        } else {
            next_ask
                .saturating_duration_since(Instant::now())
                .min(STOP_POLL)
        };
        match computed.recv_timeout(wait) {
            Ok(item) => serving.hand_back(item)?,
            Err(RecvTimeoutError::Timeout) => {}
            Err(RecvTimeoutError::Disconnected) => bail!("the worker's threads went away"),
        }
    }
    tracing::info!(
        job = %job_key(job),
        trials = serving.served,
        seconds = started.elapsed().as_secs_f64(),
        "job over"
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use hmc_protocol::TrialFigures;

    fn outcome(seed: u64) -> SeedOutcome {
        SeedOutcome {
            seed,
            result: if seed.is_multiple_of(2) {
                Err(format!("stopped {seed}"))
            } else {
                Ok(TrialFigures {
                    metrics: hmc_protocol::WindowFigures {
                        rms_f1_n: seed as f64,
                        rms_f2_n: 0.0,
                        rms_interaction_n: 0.5 * seed as f64,
                        peak_f1_n: 0.0,
                        peak_f2_n: 0.0,
                        peak_to_peak_f1_n: 0.0,
                        peak_to_peak_f2_n: 0.0,
                        rms_internal_n: 0.0,
                        peak_internal_n: 0.0,
                        max_position_error_mm: 0.0,
                        window_s: [0.0, 1.0],
                        samples: 1,
                    },
                    envelope_hits: 0,
                    end_stop_steps: 0,
                })
            },
        }
    }

    fn later() -> Instant {
        Instant::now() + Duration::from_secs(3600)
    }

    #[test]
    fn leases_hand_out_the_lowest_waiting_seeds_and_results_end_them() {
        let mut ledger = Ledger::new(5);
        assert_eq!(ledger.lease("a", 2, later()), Some((0, vec![0, 1])));
        assert_eq!(ledger.lease("b", 2, later()), Some((1, vec![2, 3])));
        assert_eq!(ledger.lease("a", 2, later()), Some((2, vec![4])));
        assert_eq!(ledger.lease("b", 2, later()), None, "all leased");
        assert_eq!(ledger.record(1, "b", &[outcome(2), outcome(3)]), 2);
        assert_eq!(ledger.take_fresh().len(), 2);
        assert!(ledger.take_fresh().is_empty());
        assert_eq!(ledger.record(0, "a", &[outcome(0), outcome(1)]), 2);
        assert_eq!(ledger.record(2, "a", &[outcome(4)]), 1);
        assert!(ledger.done());
        assert_eq!(ledger.per_worker["a"], 3);
        let outcomes = ledger.into_outcomes().unwrap();
        let seeds: Vec<u64> = outcomes.iter().map(|o| o.seed).collect();
        assert_eq!(seeds, [0, 1, 2, 3, 4]);
        assert_eq!(outcomes[3], crate::node::wire::trial_outcome(&outcome(3)));
    }

    #[test]
    fn a_dead_workers_seeds_wait_again_and_late_duplicates_are_ignored() {
        let mut ledger = Ledger::new(4);
        ledger.lease("a", 2, later());
        ledger.lease("b", 2, later());
        // a died: its seeds go to b.
        assert_eq!(ledger.release_worker_except("a", &[]), 2);
        assert_eq!(ledger.lease("b", 8, later()), Some((2, vec![0, 1])));
        assert_eq!(ledger.record(2, "b", &[outcome(0), outcome(1)]), 2);
        // a was not dead after all: its late outcomes change nothing.
        assert_eq!(ledger.record(0, "a", &[outcome(0), outcome(1)]), 0);
        assert_eq!(ledger.duplicates, 2);
        assert_eq!(ledger.handed_out_again, 2);
        // Out-of-range seeds are counted, not stored.
        assert_eq!(ledger.record(1, "b", &[outcome(2), outcome(99)]), 1);
        assert_eq!(ledger.out_of_range, 1);
        // The seed missing from lease 1's result waits again.
        assert_eq!(ledger.lease("b", 8, later()), Some((3, vec![3])));
        assert!(!ledger.done());
    }

    #[test]
    fn leases_not_held_any_more_or_expired_are_handed_out_again() {
        let mut ledger = Ledger::new(6);
        ledger.lease("a", 2, later());
        ledger.lease("a", 2, later());
        // a asks again holding only lease 1: lease 0's reply was lost.
        assert_eq!(ledger.release_worker_except("a", &[1]), 2);
        assert_eq!(ledger.lease("c", 1, Instant::now()), Some((2, vec![0])));
        let expired = ledger.expire(Instant::now() + Duration::from_millis(1));
        assert_eq!(expired, [(2, "c".to_string(), 1)]);
        assert_eq!(ledger.lease("b", 9, later()), Some((3, vec![0, 1, 4, 5])));
    }
}
