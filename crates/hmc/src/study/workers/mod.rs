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
//!
//! [`coordinator`] is the side of `hmc experiment monte-carlo --workers`, [`worker`]
//! that of `hmc worker`; the coordinator's book of leases is the protocol's
//! [`hmc_protocol::machine::Ledger`].

mod coordinator;
mod worker;

pub use coordinator::{Coordinator, CoordinatorSettings};
pub use worker::{run, WorkerSettings};
