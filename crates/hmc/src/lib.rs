//! Shared pieces of the hmc binaries: command-line configuration arguments,
//! logging, progress bars and crash-safe output files. The physics, the learner
//! and the experiments live in the pure libraries; this crate wires them to the
//! terminal, the file system and (for the distributed processes) Zenoh.

pub mod agent_node;
pub mod checkpoints;
pub mod children;
pub mod cli;
pub mod distributed;
pub mod figures;
pub mod files;
pub mod inspect;
pub mod journal;
pub mod latency;
pub mod launch;
pub mod lifecycle;
pub mod net;
pub mod outdir;
pub mod paper_figures;
pub mod plant_node;
pub mod recording;
pub mod rejects;
pub mod router;
pub mod rows;
pub mod rt;
pub mod run_args;
pub mod shards;
pub mod supervisor_node;
pub mod view;
pub mod wire;
pub mod workers;
