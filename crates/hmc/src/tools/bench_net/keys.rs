//! The raw pattern's key expressions, under the benchmark's own namespace.

use hmc_protocol::AgentId;

pub(super) fn request_key(namespace: &str, id: AgentId) -> String {
    format!("{namespace}/request/{id}")
}

pub(super) fn reply_key(namespace: &str, id: AgentId) -> String {
    format!("{namespace}/reply/{id}")
}

pub(super) fn publisher_alive_key(namespace: &str) -> String {
    format!("{namespace}/alive/publisher")
}

pub(super) fn replier_alive_key(namespace: &str, id: AgentId) -> String {
    format!("{namespace}/alive/replier/{id}")
}
