//! The coordinator: hands out leases of seeds to the workers that ask, keeps
//! their outcomes in its ledger and summarises the study in seed order.

use crate::node::net::{self, ZenohSettings};
use crate::node::rejects::Rejects;
use crate::node::settings::ConfigSources;
use anyhow::{bail, Context};
use hmc_config::Config;
use hmc_experiments::TrialOutcome;
use hmc_protocol::machine::Ledger;
use hmc_protocol::{
    job_key, BatchResult, Header, JobOffer, Keys, Message, ResultAck, SessionId, Task, TaskKind,
    TaskRequest, Wire,
};
use std::collections::{BTreeMap, BTreeSet};
use std::sync::mpsc::{self, RecvTimeoutError};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};
use zenoh::query::Query;
use zenoh::sample::SampleKind;
use zenoh::{Session, Wait};

/// What the coordinator suggests when every remaining seed is leased.
const WAIT_RETRY_MS: u64 = 100;
/// How long a finished coordinator keeps answering, so that the workers that
/// served it hear that the job is done.
const DONE_GRACE: Duration = Duration::from_secs(1);

/// How `hmc experiment monte-carlo` farms the trials out to `hmc worker`
/// processes (see docs/workers.md).
#[derive(Debug, Clone, PartialEq)]
pub struct CoordinatorSettings {
    /// Run the trials on `hmc worker` processes over Zenoh instead of in this process.
    pub workers: bool,
    /// Most trials handed to a worker at a time [default: two per thread of the worker].
    pub batch_size: Option<u32>,
    /// Seconds a worker may hold a batch before it is handed to another worker too.
    pub lease_timeout: f64,
    /// Fail when no worker has taken part for this long (s): none connected, or
    /// none asked for trials or held any.
    pub worker_timeout: f64,
    /// The Zenoh session of the coordinator.
    pub zenoh: ZenohSettings,
}

impl CoordinatorSettings {
    fn zenoh_flags_given(&self) -> bool {
        let z = &self.zenoh;
        *z != ZenohSettings::default()
    }
}

/// A Zenoh session that runs Monte Carlo studies on workers.
pub struct Coordinator {
    session: Session,
    keys: Keys,
    args: CoordinatorSettings,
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
    /// The encoding of the coordinator's replies.
    wire: Wire,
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
            .reply(key.to_string(), message.encode_on(self.wire))
            .encoding(M::encoding_on(self.wire))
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
    let encoding = query.encoding().map(|e| e.to_string()).unwrap_or_default();
    let message = M::decode_as(&encoding, &payload.to_bytes())
        .map_err(|e| ("malformed request", e.to_string()))?;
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

impl Coordinator {
    /// The coordinator that `args` ask for (`None` without `--workers`); refuses
    /// Zenoh flags and files without `--workers`.
    pub fn open(
        args: &CoordinatorSettings,
        config: &ConfigSources,
    ) -> anyhow::Result<Option<Self>> {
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
    /// seed order, as [`hmc_experiments::experiments::run_trials`] gives them.
    pub fn run_trials(
        &self,
        config: &Config,
        trials: u64,
        on_done: &(dyn Fn(&TrialOutcome) + Sync),
    ) -> anyhow::Result<Vec<TrialOutcome>> {
        let (wake, woken) = mpsc::channel();
        let job = self.new_job(config, trials, wake)?;
        let served = self.serve(&job)?;
        tracing::info!(
            job = %job_key(job.id),
            trials,
            namespace = self.keys.namespace(),
            "waiting for hmc worker processes"
        );
        let started = Instant::now();
        let result = self.wait_for_outcomes(&job, &woken, on_done);
        if result.is_ok() {
            linger(&job);
        }
        drop(served);
        job.rejects.log_summary("coordinator");
        result?;
        finish(&job, started)
    }

    /// The job of `trials` seeds of `config`, refused if the configuration does
    /// not survive its TOML form (the workers would run other trials).
    fn new_job(
        &self,
        config: &Config,
        trials: u64,
        wake: mpsc::Sender<()>,
    ) -> anyhow::Result<Arc<Job>> {
        let config_toml = config.to_toml();
        let round_trip = Config::from_toml(&config_toml)
            .context("the configuration does not read back from its TOML form")?;
        if round_trip != *config {
            bail!("the configuration does not survive its TOML form exactly: workers would run other trials");
        }
        let id = crate::process::fresh_id();
        let sender = crate::node::wire::session_id(&self.session);
        Ok(Arc::new(Job {
            id,
            session: sender,
            offer: JobOffer {
                header: Header::new(sender, id, 0),
                config_toml,
                trials,
                remaining: trials,
                started_unix_ms: crate::process::unix_time().as_millis() as u64,
            },
            batch_size: self.args.batch_size,
            lease_timeout: Duration::from_secs_f64(self.args.lease_timeout),
            keys: self.keys.clone(),
            wire: self.args.zenoh.wire,
            state: Mutex::new(JobState {
                ledger: Ledger::new(trials),
                alive: BTreeSet::new(),
                seen: 0,
                joined: BTreeMap::new(),
                told_done: BTreeSet::new(),
                last_activity: Instant::now(),
            }),
            wake,
            rejects: Arc::new(Rejects::default()),
        }))
    }

    /// Declares what the workers of `job` talk to; undeclared when dropped.
    fn serve(&self, job: &Arc<Job>) -> anyhow::Result<Served> {
        let keys = &self.keys;
        let session = &self.session;
        let fail = |what: String, e: zenoh::Error| anyhow::anyhow!("cannot declare {what}: {e}");
        // Declared in this order so that a worker that sees the task queryable
        // also sees where its results go.
        let watched = job.clone();
        let liveliness = session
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
            (keys.work_result(job.id), Job::on_result as Handler),
            (keys.work_task(job.id), Job::on_task as Handler),
            (keys.work_offer(job.id), Job::on_offer as Handler),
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
        let alive = net::declare_alive(session, keys.coordinator_alive(job.id))?;
        Ok(Served {
            _queryables: queryables,
            _alive: alive,
            _liveliness: liveliness,
        })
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
                if state.ledger.has_leases() {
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
                (
                    state
                        .ledger
                        .take_fresh()
                        .iter()
                        .map(crate::node::wire::trial_outcome)
                        .collect::<Vec<_>>(),
                    state.ledger.done(),
                )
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

/// What a coordinator declares for one job, undeclared when dropped: first the
/// queryables and the token (workers see the job end), then the liveliness subscriber.
struct Served {
    _queryables: Vec<zenoh::query::Queryable<()>>,
    _alive: zenoh::liveliness::LivelinessToken,
    _liveliness: zenoh::pubsub::Subscriber<()>,
}

/// Answers a little longer once the job is done, so that the workers hear it.
fn linger(job: &Job) {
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

/// Logs who ran what and takes the outcomes, in seed order.
fn finish(job: &Job, started: Instant) -> anyhow::Result<Vec<TrialOutcome>> {
    let mut state = job.lock();
    let ledger = &state.ledger;
    let per_worker: Vec<String> = ledger
        .per_worker
        .iter()
        .map(|(worker, n)| format!("{worker}: {n}"))
        .collect();
    tracing::info!(
        job = %job_key(job.id),
        trials = job.offer.trials,
        seconds = started.elapsed().as_secs_f64(),
        workers = ledger.per_worker.len(),
        handed_out_again = ledger.handed_out_again,
        duplicates = ledger.duplicates,
        out_of_range = ledger.out_of_range,
        "job done; trials per worker: {}",
        per_worker.join(", ")
    );
    let ledger = std::mem::replace(&mut state.ledger, Ledger::new(0));
    let outcomes = ledger
        .into_outcomes()
        .context("a trial without outcome at the end of the job")?;
    Ok(outcomes
        .iter()
        .map(crate::node::wire::trial_outcome)
        .collect())
}
