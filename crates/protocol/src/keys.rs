//! Key expressions of the system, under a namespace.

use crate::{AgentId, Role, SessionId};

/// Namespace used when none is configured.
pub const DEFAULT_NAMESPACE: &str = "hmc";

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

    /// The plant's full observation at each tick: a channel of the
    /// recording, rebuilt from the [`tick_log`](Self::tick_log).
    pub fn plant_state(&self) -> String {
        format!("{}/plant/state", self.namespace)
    }

    /// The plant's logs of its ticks (for the supervisor).
    pub fn tick_log(&self) -> String {
        format!("{}/plant/ticks", self.namespace)
    }

    /// Operators' e-stops and resets ([`crate::Estop`]), for every plant of
    /// the namespace.
    pub fn estop(&self) -> String {
        format!("{}/estop", self.namespace)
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

    /// Liveliness token of the process in `session` that claims `role`:
    /// `NS/alive/<role>/<session>`. Zenoh merges tokens of one key, so the
    /// session in the key is what makes a second claimant visible.
    pub fn alive(&self, role: Role, session: SessionId) -> String {
        format!("{}/alive/{}/{session}", self.namespace, role.key_segments())
    }

    /// Every claim of `role`.
    pub fn alive_of(&self, role: Role) -> String {
        format!("{}/alive/{}/*", self.namespace, role.key_segments())
    }

    /// Every liveliness token of the namespace.
    pub fn all_alive(&self) -> String {
        format!("{}/alive/**", self.namespace)
    }

    /// Everything under the namespace.
    pub fn everything(&self) -> String {
        format!("{}/**", self.namespace)
    }

    /// What a key under `NS/alive/` says: a claim of a role, or something foreign.
    pub fn classify_alive(&self, key: &str) -> AliveKey {
        let foreign = |why: &str| AliveKey::Foreign(format!("{key}: {why}"));
        let Some(rest) = key
            .strip_prefix(self.namespace.as_str())
            .and_then(|k| k.strip_prefix("/alive/"))
        else {
            return foreign("not under this namespace's alive/");
        };
        let Some((role, session)) = rest.rsplit_once('/') else {
            return foreign("expected <role>/<session id>");
        };
        let role = match role {
            "plant" => Role::Plant,
            "supervisor" => Role::Supervisor,
            "agent/1" => Role::Agent(AgentId::One),
            "agent/2" => Role::Agent(AgentId::Two),
            _ => return foreign("no such role (plant, agent/1, agent/2, supervisor)"),
        };
        match session.parse() {
            Ok(session) => AliveKey::Claim(Claim { role, session }),
            Err(why) => AliveKey::Foreign(format!("{key}: {why}")),
        }
    }
}

/// A process's claim of a role: its liveliness token.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Claim {
    /// The role claimed.
    pub role: Role,
    /// The claimant's session.
    pub session: SessionId,
}

/// What a liveliness key under the namespace is.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum AliveKey {
    /// A process claims a role.
    Claim(Claim),
    /// Anything else: refused and counted, never acted upon.
    Foreign(String),
}
