//! The processes of the experiments' `--distributed`, in a namespace of this
//! process's own, and the restart policy: a trial hit by a process failure
//! runs once more on new processes, and is listed (`restarts.json`).

use super::distributed::DistributedRunner;
use hmc_config::Config;
use hmc_experiments::TrialSummary;
use hmc_protocol::AgentStart;
use std::path::{Path, PathBuf};

/// A namespace of this process's own, so that concurrent runs never meet.
pub fn namespace() -> String {
    format!("hmc-experiment-{}", std::process::id())
}

/// A trial hit by a process failure and run again on new processes.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Restart {
    /// Seed of the affected trial.
    pub seed: u64,
    /// What failed.
    pub error: String,
}

/// The processes of `--distributed`, started anew after a failure if asked.
pub struct Restartable {
    runner: std::cell::RefCell<DistributedRunner>,
    out: PathBuf,
    restart: bool,
    restarts: std::cell::RefCell<Vec<Restart>>,
}

impl Restartable {
    /// Starts the processes; `restart`: run a trial hit by a failure once more
    /// on new processes.
    pub fn start(out: &Path, restart: bool) -> anyhow::Result<Self> {
        Ok(Self {
            runner: std::cell::RefCell::new(DistributedRunner::start(&Self::namespace(0), out)?),
            out: out.to_path_buf(),
            restart,
            restarts: std::cell::RefCell::new(Vec::new()),
        })
    }

    /// A namespace of its own for each generation of processes.
    fn namespace(generation: usize) -> String {
        format!("{}-{generation}", namespace())
    }

    /// Runs the trial of `config` (seed `seed`); after a failure, with restarts
    /// on, starts new processes and runs it once more.
    pub fn run(&self, config: &Config, seed: u64) -> anyhow::Result<TrialSummary> {
        let first = self
            .runner
            .borrow()
            .run(config, AgentStart::Fresh, false, &mut |_| {});
        match first {
            Ok(summary) => Ok(summary),
            Err(error) if self.restart => {
                tracing::error!(
                    seed,
                    "trial hit by a process failure: {error:#}; restarting the processes"
                );
                self.restarts.borrow_mut().push(Restart {
                    seed,
                    error: format!("{error:#}"),
                });
                let generation = self.restarts.borrow().len();
                // New processes in a namespace of their own; then the old ones go
                // (killed if they do not exit by themselves).
                drop(self.runner.replace(DistributedRunner::start(
                    &Self::namespace(generation),
                    &self.out,
                )?));
                self.runner
                    .borrow()
                    .run(config, AgentStart::Fresh, false, &mut |_| {})
            }
            Err(error) => Err(error),
        }
    }

    /// The trials that were run again.
    pub fn restarts(&self) -> Vec<Restart> {
        self.restarts.borrow().clone()
    }
}
