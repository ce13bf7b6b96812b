//! Who takes part in a run: the roles of the system and the Zenoh sessions that
//! claim them.

pub use hmc_ids::AgentId;
use schemars::JsonSchema;
use serde::{Deserialize, Deserializer, Serialize, Serializer};
use std::borrow::Cow;
use std::fmt;
use std::str::FromStr;

/// A process of the system.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize, JsonSchema,
)]
pub enum Role {
    /// The plant process.
    Plant,
    /// Agent 1 or 2.
    Agent(AgentId),
    /// The supervisor.
    Supervisor,
}

impl Role {
    /// Every role of a run, in order.
    pub const ALL: [Role; 4] = [
        Role::Plant,
        Role::Agent(AgentId::One),
        Role::Agent(AgentId::Two),
        Role::Supervisor,
    ];

    /// The role's segments in key expressions (`plant`, `agent/1`, `supervisor`).
    pub fn key_segments(self) -> &'static str {
        match self {
            Self::Plant => "plant",
            Self::Agent(AgentId::One) => "agent/1",
            Self::Agent(AgentId::Two) => "agent/2",
            Self::Supervisor => "supervisor",
        }
    }
}

impl fmt::Display for Role {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Plant => write!(f, "plant"),
            Self::Agent(id) => write!(f, "agent {id}"),
            Self::Supervisor => write!(f, "supervisor"),
        }
    }
}

/// The Zenoh session of a process (its 16-byte Zenoh id, read little-endian),
/// written as 32 hex digits in keys and JSON, as an integer in postcard. Read
/// from 1 to 32 hex digits: Zenoh's own clients print the id without its
/// leading zeros (Python's `str(session.zid())`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default)]
pub struct SessionId(pub u128);

impl SessionId {
    /// The id of Zenoh's `ZenohId::to_le_bytes()`.
    pub fn from_le_bytes(bytes: [u8; 16]) -> Self {
        Self(u128::from_le_bytes(bytes))
    }
}

impl fmt::Display for SessionId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{:032x}", self.0)
    }
}

impl FromStr for SessionId {
    type Err = String;

    fn from_str(text: &str) -> Result<Self, String> {
        if !(1..=32).contains(&text.len()) || !text.bytes().all(|b| b.is_ascii_hexdigit()) {
            return Err(format!(
                "{text:?}: expected a session id of 1 to 32 hex digits"
            ));
        }
        u128::from_str_radix(text, 16)
            .map(Self)
            .map_err(|e| format!("{text:?}: {e}"))
    }
}

impl Serialize for SessionId {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        if serializer.is_human_readable() {
            serializer.collect_str(self)
        } else {
            serializer.serialize_u128(self.0)
        }
    }
}

impl<'de> Deserialize<'de> for SessionId {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        if deserializer.is_human_readable() {
            let text = String::deserialize(deserializer)?;
            text.parse().map_err(serde::de::Error::custom)
        } else {
            u128::deserialize(deserializer).map(Self)
        }
    }
}

impl JsonSchema for SessionId {
    fn schema_name() -> Cow<'static, str> {
        "SessionId".into()
    }

    fn json_schema(_: &mut schemars::SchemaGenerator) -> schemars::Schema {
        schemars::json_schema!({
            "type": "string",
            "pattern": "^[0-9a-fA-F]{1,32}$",
            "description": "Zenoh session id, 32 hex digits (1 to 32 are read: leading zeros may be left out, as Zenoh prints the id)"
        })
    }
}

/// The sessions that hold the roles of one run, as the supervisor names them
/// in its start command.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Members {
    /// The plant's session.
    pub plant: SessionId,
    /// Agent 1's and agent 2's sessions.
    pub agents: [SessionId; 2],
    /// The supervisor's session.
    pub supervisor: SessionId,
}

impl Members {
    /// The session that holds `role` in this run.
    pub fn holder(&self, role: Role) -> SessionId {
        match role {
            Role::Plant => self.plant,
            Role::Agent(id) => self.agents[id.index()],
            Role::Supervisor => self.supervisor,
        }
    }
}

/// A `u64` id as a decimal string in human-readable formats (JSON: ids beyond
/// 2^53 lose digits as JavaScript numbers) and as a number in postcard. JSON
/// readers take either form.
pub(crate) mod wide_id {
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(id: &u64, serializer: S) -> Result<S::Ok, S::Error> {
        if serializer.is_human_readable() {
            serializer.collect_str(id)
        } else {
            serializer.serialize_u64(*id)
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(deserializer: D) -> Result<u64, D::Error> {
        #[derive(Deserialize)]
        #[serde(untagged)]
        enum Either {
            Number(u64),
            Text(String),
        }
        if !deserializer.is_human_readable() {
            return u64::deserialize(deserializer);
        }
        match Either::deserialize(deserializer)? {
            Either::Number(id) => Ok(id),
            Either::Text(text) => text.parse().map_err(serde::de::Error::custom),
        }
    }
}
