//! Studies that span processes or hosts: trials across the real processes
//! (`--distributed`), Monte Carlo over `hmc worker`s and in array-job shards, and
//! what makes a study resumable (its journal, the agents' checkpoints).

pub mod checkpoints;
pub mod distributed;
pub mod journal;
pub mod shards;
pub mod workers;
