//! One module per subcommand of `hmc`.

pub mod bench;
pub mod experiment;
pub mod merge;
pub mod paper_trials;
pub mod report;
pub mod robustness;
pub mod schemas;
pub mod simulate;
