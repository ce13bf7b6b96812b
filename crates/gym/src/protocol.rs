//! What the Python agent (`hmc_gym.serve`) takes from the protocol and agent
//! crates instead of spelling it again: the protocol's version, an agent's
//! key expressions, the reward of eq. (6), and the encoding and decoding of
//! every message (the Python package has no codec of its own).

use hmc_agent::AgentId;
use hmc_protocol::{Keys, Role, SessionId, Wire};
use pyo3::exceptions::{PyKeyError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict};

/// Paper eq. (6) for a measured force (N), as the Rust agent computes it.
#[pyfunction]
pub fn reward(force_n: f64) -> f64 {
    hmc_agent::reward(force_n)
}

/// The key expressions agent `agent` (1 or 2) uses under `namespace`, by
/// name: `correction`, `status`, `force`, `command`, `alive_prefix`,
/// `alive_plant`, `alive_supervisor`, and `alive` (its own token's key with
/// `{session}` for the session id).
#[pyfunction]
pub fn agent_keys<'py>(
    py: Python<'py>,
    namespace: &str,
    agent: u8,
) -> PyResult<Bound<'py, PyDict>> {
    let id = match agent {
        1 => AgentId::One,
        2 => AgentId::Two,
        _ => {
            return Err(PyValueError::new_err(format!(
                "agent={agent}: expected 1 or 2"
            )))
        }
    };
    let keys = Keys::new(namespace);
    let role = Role::Agent(id);
    let own = keys.alive(role, SessionId(0));
    let prefix = own.trim_end_matches(&SessionId(0).to_string()).to_string();
    let out = PyDict::new(py);
    out.set_item("correction", keys.correction(id))?;
    out.set_item("status", keys.status(role))?;
    out.set_item("force", keys.force(id))?;
    out.set_item("command", keys.command())?;
    out.set_item("alive_prefix", format!("{}/alive/", keys.namespace()))?;
    out.set_item("alive_plant", keys.alive_of(Role::Plant))?;
    out.set_item("alive_supervisor", keys.alive_of(Role::Supervisor))?;
    out.set_item("alive", format!("{prefix}{{session}}"))?;
    Ok(out)
}

/// The bytes on `wire` (`"postcard"` or `"json"`) of the message of type
/// `type_name` that `json` (its JSON text) describes, as the Rust processes
/// encode it. Raises ValueError for a type or a value the protocol does not have.
#[pyfunction]
#[pyo3(signature = (type_name, json, wire = "postcard"))]
pub fn encode<'py>(
    py: Python<'py>,
    type_name: &str,
    json: &str,
    wire: &str,
) -> PyResult<Bound<'py, PyBytes>> {
    let wire: Wire = wire.parse().map_err(PyValueError::new_err)?;
    let value: serde_json::Value =
        serde_json::from_str(json).map_err(|e| PyValueError::new_err(format!("json: {e}")))?;
    let bytes = hmc_protocol::encode_as(type_name, &value, wire).ok_or_else(|| {
        PyValueError::new_err(format!(
            "{type_name}: not a message of the protocol, or json is not of its shape"
        ))
    })?;
    Ok(PyBytes::new(py, &bytes))
}

/// The message of type `type_name` in `payload`, a sample's bytes with the
/// sample's `encoding`, decoded and checked as the Rust processes receive it,
/// as the JSON wire's dict. A refused payload raises ValueError with the
/// arguments `(cause, detail)`: what hmc-agent counts it under and logs.
/// Raises KeyError for a type the protocol does not have.
#[pyfunction]
pub fn decode<'py>(
    py: Python<'py>,
    type_name: &str,
    encoding: &str,
    payload: &[u8],
) -> PyResult<Bound<'py, PyAny>> {
    let value = hmc_protocol::decode_json_as(type_name, encoding, payload)
        .ok_or_else(|| PyKeyError::new_err(format!("{type_name}: not a message of the protocol")))?
        .map_err(|error| PyValueError::new_err((error.cause().to_string(), error.to_string())))?;
    py.import("json")?
        .call_method1("loads", (value.to_string(),))
}
