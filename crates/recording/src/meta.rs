//! The recording's description of its run: the MCAP metadata record
//! [`METADATA_NAME`], written before the first message so that a partial
//! recording has it too. Every value is text (MCAP metadata is a map of
//! strings); [`RunMeta::from_map`] names the key it cannot read.

use hmc_protocol::{AgentStart, Clock, Members, SessionId, Wire};
use std::collections::BTreeMap;
use std::str::FromStr;

/// The name of the metadata record that describes a run.
pub const METADATA_NAME: &str = "hmc.run";

/// What made a recorded run: enough to recompute it.
#[derive(Debug, Clone, PartialEq)]
pub struct RunMeta {
    /// The project configuration as the run used it (TOML).
    pub config_toml: String,
    /// The trial's seed (also in the configuration).
    pub seed: u64,
    /// Lockstep or real time.
    pub clock: Clock,
    /// The plant's wait for a correction (ms).
    pub tick_timeout_ms: u64,
    /// Where the agents' weights came from.
    pub agents: AgentStart,
    /// The wire's encoding.
    pub wire: Wire,
    /// The protocol version of the run's messages.
    pub protocol_version: u16,
    /// The version of hmc that recorded it.
    pub hmc_version: String,
    /// The run's id.
    pub run_id: u64,
    /// The Zenoh namespace of its keys.
    pub namespace: String,
    /// The sessions that held the roles.
    pub members: Members,
}

/// A metadata record that does not describe a run.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("the recording's `{METADATA_NAME}` metadata, key `{key}`: {problem}")]
pub struct MetaError {
    /// The key.
    pub key: String,
    /// What is wrong with it.
    pub problem: String,
}

const CLOCKS: [(Clock, &str); 2] = [(Clock::Lockstep, "lockstep"), (Clock::Realtime, "realtime")];
const STARTS: [(AgentStart, &str); 2] = [
    (AgentStart::Fresh, "fresh"),
    (AgentStart::Continue, "continue"),
];

fn name_of<T: PartialEq + Copy>(table: &[(T, &'static str)], value: T) -> &'static str {
    table
        .iter()
        .find(|(v, _)| *v == value)
        .map_or("?", |(_, name)| name)
}

impl RunMeta {
    /// The record's entries.
    pub fn to_map(&self) -> BTreeMap<String, String> {
        let m = &self.members;
        [
            ("config_toml", self.config_toml.clone()),
            ("seed", self.seed.to_string()),
            ("clock", name_of(&CLOCKS, self.clock).into()),
            ("tick_timeout_ms", self.tick_timeout_ms.to_string()),
            ("agents", name_of(&STARTS, self.agents).into()),
            ("wire", self.wire.name().into()),
            ("protocol_version", self.protocol_version.to_string()),
            ("hmc_version", self.hmc_version.clone()),
            ("run_id", self.run_id.to_string()),
            ("namespace", self.namespace.clone()),
            ("session.plant", m.plant.to_string()),
            ("session.agent_1", m.agents[0].to_string()),
            ("session.agent_2", m.agents[1].to_string()),
            ("session.supervisor", m.supervisor.to_string()),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_string(), v))
        .collect()
    }

    /// Reads the record's entries (each key must be there; others are ignored).
    pub fn from_map(map: &BTreeMap<String, String>) -> Result<Self, MetaError> {
        let text = |key: &str| {
            map.get(key).cloned().ok_or_else(|| MetaError {
                key: key.into(),
                problem: "missing".into(),
            })
        };
        fn parsed<T: FromStr>(key: &str, text: String, expected: &str) -> Result<T, MetaError> {
            text.parse().map_err(|_| MetaError {
                key: key.into(),
                problem: format!("expected {expected}, found {text:?}"),
            })
        }
        fn named<T: Copy>(key: &str, found: String, table: &[(T, &str)]) -> Result<T, MetaError> {
            table
                .iter()
                .find(|(_, name)| *name == found)
                .map(|(v, _)| *v)
                .ok_or_else(|| MetaError {
                    key: key.into(),
                    problem: format!(
                        "expected one of {:?}, found {found:?}",
                        table.iter().map(|(_, n)| *n).collect::<Vec<_>>()
                    ),
                })
        }
        let integer = |key: &str| parsed::<u64>(key, text(key)?, "an unsigned integer");
        let session = |key: &str| parsed::<SessionId>(key, text(key)?, "a session id (hex)");
        let wire = text("wire")?;
        Ok(Self {
            config_toml: text("config_toml")?,
            seed: integer("seed")?,
            clock: named("clock", text("clock")?, &CLOCKS)?,
            tick_timeout_ms: integer("tick_timeout_ms")?,
            agents: named("agents", text("agents")?, &STARTS)?,
            wire: parsed("wire", wire, "`postcard` or `json`")?,
            protocol_version: parsed(
                "protocol_version",
                text("protocol_version")?,
                "a version number",
            )?,
            hmc_version: text("hmc_version")?,
            run_id: integer("run_id")?,
            namespace: text("namespace")?,
            members: Members {
                plant: session("session.plant")?,
                agents: [session("session.agent_1")?, session("session.agent_2")?],
                supervisor: session("session.supervisor")?,
            },
        })
    }
}
