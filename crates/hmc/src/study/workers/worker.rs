//! `hmc worker`: asks coordinators for leases of seeds, computes them in a
//! thread pool and hands back each trial's outcome.

use crate::node::net::{self, ZenohSettings};
use crate::node::rejects::Rejects;
use crate::node::settings::ConfigSources;
use anyhow::{bail, Context};
use hmc_config::Config;
use hmc_experiments::experiments::trial_outcome;
use hmc_protocol::{
    job_key, BatchResult, Header, JobOffer, Keys, Message, ResultAck, SeedOutcome, Task, TaskKind,
    TaskRequest, Wire,
};
use rayon::prelude::*;
use std::collections::BTreeSet;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, RecvTimeoutError};
use std::sync::Arc;
use std::time::{Duration, Instant};
use zenoh::query::ConsolidationMode;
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
/// Queries that find no coordinator before a worker gives a job up.
const MISSES_BEFORE_GONE: u32 = 3;

/// What `hmc worker` runs with.
#[derive(Debug, Clone, PartialEq)]
pub struct WorkerSettings {
    /// The Zenoh session of the worker.
    pub zenoh: ZenohSettings,
    /// A Zenoh configuration (FILE.json5); the project configuration comes with each job.
    pub config: ConfigSources,
    /// Threads to run trials on [default: every core of this host].
    pub threads: Option<u32>,
    /// Serve one job, then exit.
    pub once: bool,
    /// Exit when no job has come for this long (s) [default: wait for jobs forever].
    pub idle_timeout: Option<f64>,
}

/// What a worker needs to talk to coordinators.
struct WorkerIo<'a> {
    session: &'a Session,
    keys: Keys,
    zid: String,
    threads: u32,
    wire: Wire,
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
        get = get
            .payload(request.encode_on(io.wire))
            .encoding(Q::encoding_on(io.wire));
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
pub fn run(args: &WorkerSettings) -> anyhow::Result<()> {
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
    let session = args
        .zenoh
        .open(args.config.zenoh_file_only("hmc worker")?)?;
    let io = WorkerIo {
        session: &session,
        keys: args.zenoh.keys(),
        zid: session.zid().to_string(),
        threads,
        wire: args.zenoh.wire,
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

/// Where a worker computes the batches of one job and sends them back.
struct Batch<'a> {
    pool: &'a rayon::ThreadPool,
    config: &'a Arc<Config>,
    cancel: &'a Arc<AtomicBool>,
    computed: &'a mpsc::Sender<Computed>,
}

impl Batch<'_> {
    /// Computes the trials of `seeds` on the pool (none once cancelled).
    fn spawn(&self, lease: u64, seeds: Vec<u64>) {
        let (config, cancel, tx) = (
            self.config.clone(),
            self.cancel.clone(),
            self.computed.clone(),
        );
        self.pool.spawn(move || {
            let outcomes: Option<Vec<SeedOutcome>> = seeds
                .par_iter()
                .map(|&seed| {
                    (!cancel.load(Ordering::Relaxed))
                        .then(|| crate::node::wire::seed_outcome(&trial_outcome(&config, seed)))
                })
                .collect();
            tx.send((lease, outcomes)).ok();
        });
    }
}

impl Serving<'_> {
    /// Asks the coordinator for a batch and acts on its answer: compute it, wait
    /// `retry_ms`, stop (done), or count a miss (no answer; the coordinator is
    /// called gone after [`MISSES_BEFORE_GONE`]).
    fn ask_for_work(
        &mut self,
        task_key: &str,
        batch: &Batch,
        next_ask: &mut Instant,
        misses: &mut u32,
    ) -> anyhow::Result<()> {
        let request = TaskRequest {
            header: self.header(),
            worker: self.io.zid.clone(),
            threads: self.io.threads,
            want: self.io.threads.saturating_mul(SEEDS_PER_THREAD),
            holding: self.in_flight.iter().copied().collect(),
        };
        match ask::<TaskRequest, Task>(self.io, task_key, Some(&request))? {
            Some(Task {
                kind: TaskKind::Batch { lease, seeds },
                ..
            }) => {
                *misses = 0;
                tracing::debug!(job = %job_key(self.job), lease, trials = seeds.len(), "took a batch");
                self.in_flight.insert(lease);
                batch.spawn(lease, seeds);
            }
            Some(Task {
                kind: TaskKind::Wait { retry_ms },
                ..
            }) => {
                *misses = 0;
                *next_ask = Instant::now() + Duration::from_millis(retry_ms.min(5_000));
            }
            Some(Task {
                kind: TaskKind::Done,
                ..
            }) => self.done = true,
            None => {
                *misses += 1;
                if *misses >= MISSES_BEFORE_GONE {
                    tracing::warn!(job = %job_key(self.job), "the coordinator is gone: giving the job up");
                    self.done = true;
                }
                *next_ask = Instant::now() + Duration::from_millis(500);
            }
        }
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
            let batch = Batch {
                pool,
                config: &config,
                cancel: &cancel,
                computed: &computed_tx,
            };
            serving.ask_for_work(&task_key, &batch, &mut next_ask, &mut misses)?;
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
