//! Key expressions of the system, under a namespace.

pub use hmc_agent::AgentId;

/// Namespace used when none is configured.
pub const DEFAULT_NAMESPACE: &str = "hmc";

/// A process of the system.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, serde::Serialize, serde::Deserialize,
)]
pub enum Role {
    /// The plant process.
    Plant,
    /// Agent 1 or 2.
    Agent(AgentId),
    /// The supervisor.
    Supervisor,
}

impl std::fmt::Display for Role {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Plant => write!(f, "plant"),
            Self::Agent(id) => write!(f, "agent {id}"),
            Self::Supervisor => write!(f, "supervisor"),
        }
    }
}

/// Every key expression, for one namespace.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Keys {
    namespace: String,
}

impl Default for Keys {
    fn default() -> Self {
        Self::new(DEFAULT_NAMESPACE)
    }
}

impl Keys {
    /// Keys under `namespace` (e.g. `hmc` or `lab/rig2`), without trailing slash.
    pub fn new(namespace: &str) -> Self {
        Self {
            namespace: namespace.trim_end_matches('/').to_string(),
        }
    }

    /// The namespace.
    pub fn namespace(&self) -> &str {
        &self.namespace
    }

    /// Force sensor of actuator `id`, published by the plant.
    pub fn force(&self, id: AgentId) -> String {
        format!("{}/plant/force/{id}", self.namespace)
    }

    /// Trajectory correction of agent `id`.
    pub fn correction(&self, id: AgentId) -> String {
        format!("{}/agent/{id}/correction", self.namespace)
    }

    /// The plant's full observation at each tick (for the supervisor).
    pub fn plant_state(&self) -> String {
        format!("{}/plant/state", self.namespace)
    }

    /// The supervisor's commands.
    pub fn command(&self) -> String {
        format!("{}/supervisor/command", self.namespace)
    }

    /// Status reports of a process (ready, done, failed).
    pub fn status(&self, role: Role) -> String {
        match role {
            Role::Plant => format!("{}/plant/status", self.namespace),
            Role::Agent(id) => format!("{}/agent/{id}/status", self.namespace),
            Role::Supervisor => format!("{}/supervisor/status", self.namespace),
        }
    }

    /// Liveliness token of a process.
    pub fn alive(&self, role: Role) -> String {
        match role {
            Role::Plant => format!("{}/alive/plant", self.namespace),
            Role::Agent(id) => format!("{}/alive/agent/{id}", self.namespace),
            Role::Supervisor => format!("{}/alive/supervisor", self.namespace),
        }
    }

    /// Every liveliness token of the namespace.
    pub fn all_alive(&self) -> String {
        format!("{}/alive/**", self.namespace)
    }

    /// Everything under the namespace.
    pub fn everything(&self) -> String {
        format!("{}/**", self.namespace)
    }

    /// Which process a liveliness token key belongs to.
    pub fn role_of_alive(&self, key: &str) -> Option<Role> {
        let rest = key.strip_prefix(&self.namespace)?.strip_prefix("/alive/")?;
        match rest {
            "plant" => Some(Role::Plant),
            "supervisor" => Some(Role::Supervisor),
            other => other
                .strip_prefix("agent/")
                .and_then(|id| id.parse().ok())
                .map(Role::Agent),
        }
    }
}
