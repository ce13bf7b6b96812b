//! One module per subcommand of `hmc`.

pub mod bench;
pub mod experiment;
pub mod simulate;
