//! Weight checkpoints of both agents on disk: `DIR/agent-1.hmcw` and
//! `DIR/agent-2.hmcw`, in the versioned, checksummed format of
//! [`hmc_agent::Snapshot`] (see `docs/checkpoints.md`).

use anyhow::Context;
use hmc_agent::{Agent, AgentId, Snapshot};
use std::path::{Path, PathBuf};

/// The checkpoint file of agent `id` in `dir`.
pub fn checkpoint_path(dir: &Path, id: AgentId) -> PathBuf {
    dir.join(format!("agent-{id}.hmcw"))
}

/// Writes one agent's checkpoint to `path`, atomically.
pub fn save(path: &Path, agent: &Agent) -> anyhow::Result<()> {
    let bytes = Snapshot::encode(agent);
    crate::files::write_atomically(path, |out| Ok(out.write_all(&bytes)?))
}

/// Reads one agent's checkpoint, refusing a corrupt, truncated or foreign file
/// or one of another net size than `hidden_units`.
pub fn load(path: &Path, hidden_units: usize) -> anyhow::Result<Agent> {
    let bytes = std::fs::read(path)
        .with_context(|| format!("cannot read checkpoint {}", path.display()))?;
    Snapshot::decode(&bytes, Some(hidden_units))
        .with_context(|| format!("checkpoint {} refused", path.display()))
}

/// Saves both agents in `dir`.
pub fn save_pair(dir: &Path, agents: &[Agent; 2]) -> anyhow::Result<[PathBuf; 2]> {
    let paths = AgentId::BOTH.map(|id| checkpoint_path(dir, id));
    for (path, agent) in paths.iter().zip(agents) {
        save(path, agent)?;
    }
    Ok(paths)
}

/// Loads both agents from `dir`.
pub fn load_pair(dir: &Path, hidden_units: usize) -> anyhow::Result<[Agent; 2]> {
    Ok([
        load(&checkpoint_path(dir, AgentId::One), hidden_units)?,
        load(&checkpoint_path(dir, AgentId::Two), hidden_units)?,
    ])
}
