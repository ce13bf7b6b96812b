//! Monte Carlo trials over several hosts: what a coordinator (`hmc experiment
//! monte-carlo --workers`) and its `hmc worker` processes say to each other.
//!
//! Pull-based: a worker looks for jobs with a query on `NS/work/*/offer`, asks
//! the job's coordinator for a batch of seeds with a query on
//! `NS/work/<job>/task` whenever it has room, and hands the batch's outcomes
//! back with a query on `NS/work/<job>/result`, whose reply acknowledges them.
//! Every batch is a lease of the coordinator: handed out again when its worker's
//! liveliness token (`NS/alive/worker/<zid>`) disappears, when the worker asks
//! again without listing it, or when its deadline passes. Outcomes are
//! idempotent by seed, so a batch computed twice does no harm. The header's
//! `run_id` is the job id, its `tick` is 0.

use crate::{Header, Keys};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// A job as its coordinator offers it (the reply on `NS/work/<job>/offer`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct JobOffer {
    /// Job id (`run_id`).
    pub header: Header,
    /// The project configuration of every trial, as TOML, phases included; each
    /// trial sets its own seed.
    pub config_toml: String,
    /// Trials of the job (seeds `0..trials`).
    pub trials: u64,
    /// Trials without an outcome yet.
    pub remaining: u64,
    /// When the coordinator started the job (ms since the Unix epoch): workers
    /// serve the oldest job first.
    pub started_unix_ms: u64,
}

/// A worker's request for work (the payload of a query on `NS/work/<job>/task`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct TaskRequest {
    /// Job id.
    pub header: Header,
    /// The worker's Zenoh id (the last part of its liveliness token).
    pub worker: String,
    /// Threads the worker runs trials on.
    pub threads: u32,
    /// Most seeds the worker wants in this batch.
    pub want: u32,
    /// Leases the worker is still computing; any other lease the coordinator
    /// has for it was lost on the way and is handed out again.
    pub holding: Vec<u64>,
}

/// What the coordinator gives.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub enum TaskKind {
    /// Run these seeds.
    Batch {
        /// Lease id, to be named in the [`BatchResult`].
        lease: u64,
        /// Seeds of the batch, in increasing order.
        seeds: Vec<u64>,
    },
    /// Every remaining seed is leased to some worker: ask again later.
    Wait {
        /// Suggested delay before the next request (ms).
        retry_ms: u64,
    },
    /// Every seed has its outcome: the job is over.
    Done,
}

/// The coordinator's reply to a [`TaskRequest`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Task {
    /// Job id.
    pub header: Header,
    /// The work, or why there is none.
    pub kind: TaskKind,
}

/// The figures of a trial over its metrics window, as the wire carries them
/// (the metrics of hmc-experiments convert to and from this in `hmc`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct WindowFigures {
    /// RMS of `F1` (N).
    pub rms_f1_n: f64,
    /// RMS of `F2` (N).
    pub rms_f2_n: f64,
    /// Mean of the two RMS values (N).
    pub rms_interaction_n: f64,
    /// Peak of `|F1|` (N).
    pub peak_f1_n: f64,
    /// Peak of `|F2|` (N).
    pub peak_f2_n: f64,
    /// Peak-to-peak of `F1` (N).
    pub peak_to_peak_f1_n: f64,
    /// Peak-to-peak of `F2` (N).
    pub peak_to_peak_f2_n: f64,
    /// RMS of the internal force (N).
    pub rms_internal_n: f64,
    /// Peak of the absolute internal force (N).
    pub peak_internal_n: f64,
    /// Largest position error (mm).
    pub max_position_error_mm: f64,
    /// The window `[start, end)` (s).
    pub window_s: [f64; 2],
    /// Control ticks in the window.
    pub samples: u64,
}

/// The figures of a finished trial.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct TrialFigures {
    /// Figures over the metrics window.
    pub metrics: WindowFigures,
    /// Corrections cut to the envelope, both agents together.
    pub envelope_hits: u64,
    /// Integration steps against an end stop.
    pub end_stop_steps: u64,
    /// Whether the safety layer tripped, and the margins it saw.
    pub safety: hmc_safety::SafetyReport,
}

/// One seed's outcome, as a worker sends it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SeedOutcome {
    /// Seed of the trial.
    pub seed: u64,
    /// The figures, or the plant's error.
    pub result: Result<TrialFigures, String>,
}

/// The outcomes of a batch (the payload of a query on `NS/work/<job>/result`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct BatchResult {
    /// Job id.
    pub header: Header,
    /// The worker's Zenoh id.
    pub worker: String,
    /// The lease of the batch.
    pub lease: u64,
    /// One outcome per seed of the batch.
    pub outcomes: Vec<SeedOutcome>,
}

/// The coordinator's acknowledgement of a [`BatchResult`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ResultAck {
    /// Job id.
    pub header: Header,
    /// Outcomes that were new (the others had come already).
    pub accepted: u32,
    /// Every seed of the job has its outcome.
    pub done: bool,
}

/// A job id as it appears in key expressions (16 hex digits).
pub fn job_key(job: u64) -> String {
    format!("{job:016x}")
}

impl Keys {
    /// Queryable of a job's coordinator that answers with its [`JobOffer`].
    pub fn work_offer(&self, job: u64) -> String {
        format!("{}/work/{}/offer", self.namespace(), job_key(job))
    }

    /// Every job's offer (what a worker queries to find work).
    pub fn all_work_offers(&self) -> String {
        format!("{}/work/*/offer", self.namespace())
    }

    /// Queryable that hands out batches of a job ([`TaskRequest`] -> [`Task`]).
    pub fn work_task(&self, job: u64) -> String {
        format!("{}/work/{}/task", self.namespace(), job_key(job))
    }

    /// Queryable that takes a job's outcomes ([`BatchResult`] -> [`ResultAck`]).
    pub fn work_result(&self, job: u64) -> String {
        format!("{}/work/{}/result", self.namespace(), job_key(job))
    }

    /// Liveliness token of a worker.
    pub fn worker_alive(&self, zid: &str) -> String {
        format!("{}/alive/worker/{zid}", self.namespace())
    }

    /// Every worker's liveliness token.
    pub fn all_workers_alive(&self) -> String {
        format!("{}/alive/worker/*", self.namespace())
    }

    /// The worker's Zenoh id of a worker liveliness token key.
    pub fn worker_of_alive<'k>(&self, key: &'k str) -> Option<&'k str> {
        key.strip_prefix(self.namespace())?
            .strip_prefix("/alive/worker/")
            .filter(|zid| !zid.is_empty() && !zid.contains('/'))
    }

    /// Liveliness token of a job's coordinator.
    pub fn coordinator_alive(&self, job: u64) -> String {
        format!("{}/alive/coordinator/{}", self.namespace(), job_key(job))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{AliveKey, DecodeError, Message, SessionId, PROTOCOL_VERSION};

    fn figures() -> TrialFigures {
        TrialFigures {
            metrics: WindowFigures {
                rms_f1_n: 0.1 + 0.2,
                rms_f2_n: f64::MIN_POSITIVE,
                rms_interaction_n: 1.0 / 3.0,
                peak_f1_n: f64::MAX,
                peak_f2_n: -0.0,
                peak_to_peak_f1_n: f64::EPSILON,
                peak_to_peak_f2_n: -f64::MAX,
                rms_internal_n: 2.5,
                peak_internal_n: 3.5,
                max_position_error_mm: 1e-300,
                window_s: [110.0, 120.0],
                samples: 1000,
            },
            envelope_hits: 3,
            end_stop_steps: 0,
            safety: crate::tests::safety_report(),
        }
    }

    fn bits(value: &impl Serialize) -> Vec<u8> {
        postcard::to_stdvec(value).unwrap()
    }

    #[test]
    fn every_work_message_round_trips_bit_for_bit() {
        let header = Header::new(SessionId(7), 0xdead_beef, 0);
        let result = BatchResult {
            header,
            worker: "a1b2".into(),
            lease: 7,
            outcomes: vec![
                SeedOutcome {
                    seed: 4,
                    result: Ok(figures()),
                },
                SeedOutcome {
                    seed: 5,
                    result: Err("object left its range".into()),
                },
            ],
        };
        // Compare the bytes of a second encoding (the sign of -0.0).
        let decoded = BatchResult::decode(&result.encode()).unwrap();
        assert_eq!(bits(&decoded), bits(&result));
        // A non-finite figure is refused, naming it.
        let mut nan = result.clone();
        if let Ok(figures) = &mut nan.outcomes[0].result {
            figures.metrics.peak_to_peak_f1_n = f64::NAN;
        }
        let error = BatchResult::decode(&nan.encode()).unwrap_err().to_string();
        assert!(
            error.contains(
                "non-finite value in BatchResult.outcomes[0].result.Ok.metrics.peak_to_peak_f1_n"
            ),
            "{error}"
        );
        let offer = JobOffer {
            header,
            config_toml: "[trial]\nseed = 0\n".into(),
            trials: 10_000,
            remaining: 9_000,
            started_unix_ms: 1_700_000_000_000,
        };
        assert_eq!(JobOffer::decode(&offer.encode()).unwrap(), offer);
        let request = TaskRequest {
            header,
            worker: "a1b2".into(),
            threads: 64,
            want: 128,
            holding: vec![1, 2],
        };
        assert_eq!(TaskRequest::decode(&request.encode()).unwrap(), request);
        for kind in [
            TaskKind::Batch {
                lease: 3,
                seeds: vec![0, 1, 9],
            },
            TaskKind::Wait { retry_ms: 100 },
            TaskKind::Done,
        ] {
            let task = Task { header, kind };
            assert_eq!(Task::decode(&task.encode()).unwrap(), task);
        }
        let ack = ResultAck {
            header,
            accepted: 2,
            done: true,
        };
        assert_eq!(ResultAck::decode(&ack.encode()).unwrap(), ack);
    }

    #[test]
    fn garbage_and_other_versions_are_refused_not_panicked_on() {
        for bytes in [&[][..], &[1], &[1, 0, 0xff, 0xff], &[0xff; 40]] {
            assert!(BatchResult::decode(bytes).is_err());
            assert!(TaskRequest::decode(bytes).is_err());
            assert!(Task::decode(bytes).is_err());
        }
        let mut ack = ResultAck {
            header: Header::new(SessionId(7), 1, 0),
            accepted: 0,
            done: false,
        };
        ack.header.protocol_version = PROTOCOL_VERSION + 1;
        assert!(matches!(
            ResultAck::decode(&ack.encode()),
            Err(DecodeError::Version { .. })
        ));
    }

    #[test]
    fn work_keys_live_under_the_namespace() {
        let keys = Keys::new("lab/rig2");
        assert_eq!(keys.work_task(0xab), "lab/rig2/work/00000000000000ab/task");
        assert_eq!(keys.all_work_offers(), "lab/rig2/work/*/offer");
        assert_eq!(keys.worker_alive("f00d"), "lab/rig2/alive/worker/f00d");
        assert_eq!(
            keys.worker_of_alive("lab/rig2/alive/worker/f00d"),
            Some("f00d")
        );
        assert_eq!(keys.worker_of_alive("lab/rig2/alive/plant"), None);
        assert_eq!(keys.worker_of_alive("other/alive/worker/f00d"), None);
        // Workers are no process of the lockstep system.
        assert_eq!(
            keys.classify_alive("lab/rig2/alive/worker/f00d"),
            AliveKey::Work
        );
    }
}
