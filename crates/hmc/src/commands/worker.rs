//! `hmc worker`, and the flags of `hmc experiment monte-carlo` that farm its
//! trials out to workers.

use clap::Args;
use hmc::cli::zenoh::ZenohArgs;
use hmc::cli::ConfigArgs;
use hmc::study::workers::{CoordinatorSettings, WorkerSettings};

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
    #[arg(long, value_name = "S", default_value_t = 600.0, value_parser = hmc::cli::seconds)]
    pub lease_timeout: f64,
    /// Fail when no worker has taken part for this long (s): none connected, or
    /// none asked for trials or held any.
    #[arg(long, value_name = "S", default_value_t = 60.0, value_parser = hmc::cli::seconds)]
    pub worker_timeout: f64,
    /// The Zenoh session of the coordinator.
    #[command(flatten)]
    pub zenoh: ZenohArgs,
}

impl CoordinatorArgs {
    /// The coordinator's settings.
    pub fn settings(&self) -> CoordinatorSettings {
        CoordinatorSettings {
            workers: self.workers,
            batch_size: self.batch_size,
            lease_timeout: self.lease_timeout,
            worker_timeout: self.worker_timeout,
            zenoh: self.zenoh.settings(),
        }
    }
}

/// Arguments of `hmc worker`.
#[derive(Debug, Clone, Args)]
pub struct WorkerArgs {
    /// The Zenoh session of the worker.
    #[command(flatten)]
    pub zenoh: ZenohArgs,
    /// A Zenoh configuration (FILE.json5); the project configuration comes with each job.
    #[command(flatten)]
    pub config: ConfigArgs,
    /// Threads to run trials on [default: every core of this host].
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u32).range(1..))]
    pub threads: Option<u32>,
    /// Serve one job, then exit.
    #[arg(long)]
    pub once: bool,
    /// Exit when no job has come for this long (s) [default: wait for jobs forever].
    #[arg(long, value_name = "S", value_parser = hmc::cli::seconds)]
    pub idle_timeout: Option<f64>,
}

impl WorkerArgs {
    /// The worker's settings.
    pub fn settings(&self) -> WorkerSettings {
        WorkerSettings {
            zenoh: self.zenoh.settings(),
            config: self.config.sources(),
            threads: self.threads,
            once: self.once,
            idle_timeout: self.idle_timeout,
        }
    }
}
