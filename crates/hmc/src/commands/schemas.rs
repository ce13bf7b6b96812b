//! `hmc schemas`: the JSON schema of every message and of the recordings'
//! tick row, for clients in other languages (the repository keeps them in
//! `schemas/`, checked by a test).

use clap::Args;
use hmc_protocol::PROTOCOL_VERSION;
use std::path::PathBuf;

/// Arguments of `hmc schemas`.
#[derive(Debug, Args)]
pub struct SchemasArgs {
    /// Directory to write `hmc.<Type>.v<N>.json` into, one file per message type (and the recordings' TraceRow).
    #[arg(long, default_value = "schemas", value_name = "DIR")]
    pub out: PathBuf,
}

/// Runs `hmc schemas`.
pub fn run(args: &SchemasArgs) -> anyhow::Result<()> {
    for (name, schema) in hmc::output::recording::schemas() {
        let path = args
            .out
            .join(format!("hmc.{name}.v{PROTOCOL_VERSION}.json"));
        hmc::output::files::write_json(&path, &schema)?;
        hmc::outln!("{}", path.display())?;
    }
    Ok(())
}
